//! Checkpoints of part models through [`nf_core::checkpoint`]: a folder with
//! `model.safetensors` (hypernetwork, latents, twists, scales) and `model.json` beside it (the
//! nf-core envelope — format, version, hash of the weights — around this crate's description:
//! kind tag, name, training configuration, epochs done, loss history, and the stretches of
//! training that produced it, [`crate::TrainingRun`], absent in checkpoints written before they
//! were recorded).
//!
//! Writes are atomic (nf-core: temporary files + rename, weights first, then the config that
//! records their hash); loads are all-or-nothing (every tensor's name, dtype and shape is checked
//! before any variable is assigned) and refuse a model of another kind with a message naming it.
//!
//! Resuming: a checkpoint written during training also holds the complete optimiser state
//! (the [`nf_core::OptimizerState`] of the [`nf_core::FusedAdam`] and of the
//! [`nf_core::HeadAdam`]: first and second moments of every variable as tensors
//! `optimiser.rest.{i}.m|v` and `optimiser.heads.{i}.m|v` in the same safetensors file, so
//! the one hash and the atomic write cover them; step counts, shapes and hyper-parameters in
//! the description's `optimiser` field). [`load`] restores weights, epoch count, history and
//! optimiser together (all-or-nothing), so a run interrupted and resumed makes the same updates
//! as a straight run over the same epochs. The moments triple the file (weights, m, v).
//!
//! Older checkpoints (description version 2, written before the optimiser state was saved)
//! still load: weights, epochs and history are restored, and a `tracing` warning says that
//! Adam's moments and step counts restart at the epoch the run resumes from. A model saved
//! without an optimiser (never trained, or loaded from such an old checkpoint and saved
//! again before training) is written without the `optimiser` field.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Var};
use nf_core::{OptimizerMeta, OptimizerState};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result, TensorContext};
use crate::train::{EpochStats, PartModel, TrainingRun};

/// The value of `kind` in the description of a part model.
pub const KIND: &str = "grasp-transfer-part-model";

/// Version of the description; 1 was this crate's own pre-nf-core format, 2 the same as 3
/// without the optimiser state.
const VERSION: u32 = 3;

/// The last version without the optimiser state (still read, see the module docs).
const VERSION_WITHOUT_OPTIMISER: u32 = 2;

/// Name prefix of the [`nf_core::FusedAdam`]'s moment tensors.
const REST: &str = "optimiser.rest.";
/// Name prefix of the [`nf_core::HeadAdam`]'s moment tensors.
const HEADS: &str = "optimiser.heads.";

/// Name of the weights file inside a model folder (the config is `model.json` beside it).
const WEIGHTS: &str = "model.safetensors";

#[derive(Serialize, Deserialize)]
struct Meta {
    kind: String,
    version: u32,
    name: String,
    train_config: TrainConfig,
    epochs_done: usize,
    history: Vec<EpochStats>,
    /// Absent in checkpoints written before the stretches of training were recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    runs: Vec<TrainingRun>,
    /// The optimiser's non-tensor state; absent in version 2 and for a model saved without
    /// an optimiser.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    optimiser: Option<OptimiserMeta>,
}

/// Step counts, shapes and hyper-parameters of both optimisers.
#[derive(Serialize, Deserialize)]
struct OptimiserMeta {
    rest: OptimizerMeta,
    heads: OptimizerMeta,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |cause| Error::Io {
        path: path.to_path_buf(),
        cause,
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::BadModelFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn named_vars(model: &PartModel) -> Vec<(String, Var)> {
    let mut v = model.net.named_vars();
    v.push(("latents".into(), model.latents.clone()));
    v.push(("twists".into(), model.twists.clone()));
    v.push(("scales".into(), model.scales.clone()));
    v
}

/// Saves `model` into the folder `dir` (created if missing), with its optimiser state if it
/// has one (while or after training; see the module docs).
pub fn save(model: &PartModel, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let weights = dir.join(WEIGHTS);
    let save_err = |reason: String| Error::SaveModel {
        path: weights.clone(),
        reason,
    };
    let mut vars = named_vars(model);
    let optimiser = match &model.adam {
        Some(adam) => {
            let rest = adam
                .rest
                .state()
                .map_err(|e| save_err(format!("optimiser state: {e}")))?;
            let heads = adam
                .heads
                .state()
                .map_err(|e| save_err(format!("head optimiser state: {e}")))?;
            for (prefix, state) in [(REST, &rest), (HEADS, &heads)] {
                for (name, t) in &state.tensors {
                    // The state's tensors are variables already: no copy.
                    let var = Var::from_tensor(t)
                        .map_err(|e| save_err(format!("optimiser tensor `{name}`: {e}")))?;
                    vars.push((format!("{prefix}{name}"), var));
                }
            }
            Some(OptimiserMeta {
                rest: rest.meta,
                heads: heads.meta,
            })
        }
        None => None,
    };
    let meta = Meta {
        kind: KIND.into(),
        version: VERSION,
        name: model.name.clone(),
        train_config: model.train_config.clone(),
        epochs_done: model.epochs_done,
        history: model.history.clone(),
        runs: model.runs.clone(),
        optimiser,
    };
    nf_core::checkpoint::save_vars(&weights, &vars, &meta).map_err(|e| save_err(e.to_string()))
}

/// Zero placeholders `(prefix + "{i}.m" | "{i}.v", (n_i,))` for the moment tensors that
/// `meta` describes, to be filled by [`nf_core::checkpoint::load_vars`].
fn placeholders(prefix: &str, meta: &OptimizerMeta, device: &Device) -> Result<Vec<(String, Var)>> {
    let mut out = vec![];
    for (i, v) in meta.vars.iter().enumerate() {
        let n: usize = v.shape.iter().product();
        for which in ["m", "v"] {
            let name = format!("{i}.{which}");
            let var = Var::zeros(n, DType::F32, device).ctx("optimiser placeholder")?;
            out.push((format!("{prefix}{name}"), var));
        }
    }
    Ok(out)
}

/// The state of one optimiser from its loaded placeholders (names without `prefix`).
fn loaded_state(prefix: &str, vars: &[(String, Var)], meta: &OptimizerMeta) -> OptimizerState {
    OptimizerState {
        tensors: vars
            .iter()
            .filter_map(|(name, var)| {
                let name = name.strip_prefix(prefix)?;
                Some((name.to_string(), var.as_tensor().clone()))
            })
            .collect(),
        meta: meta.clone(),
    }
}

/// Loads a model saved by [`save`] from the folder `dir` (or from its `model.json` or
/// `model.safetensors`).
pub fn load(dir: &Path, device: &Device) -> Result<PartModel> {
    let dir: PathBuf = if dir.is_file() {
        dir.parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    } else {
        dir.to_path_buf()
    };
    let weights = dir.join(WEIGHTS);
    let meta_path = nf_core::checkpoint::config_path(&weights);
    if !meta_path.exists() {
        return Err(bad(
            &dir,
            "it has no `model.json` (expected a folder written by training)",
        ));
    }
    // The envelope first (format, version), then the kind, then the description itself, so a
    // checkpoint of another model says what it is instead of a missing-field error.
    let value: serde_json::Value = nf_core::checkpoint::read_config(&weights).map_err(|e| {
        let raw = std::fs::read(&meta_path).map_err(io(&meta_path));
        let old = raw
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v.get("kind").and_then(|k| k.as_str()) == Some(KIND));
        if old {
            bad(
                &meta_path,
                "it was written by grasp-transfer's pre-nf-core checkpoint format (version 1); retrain it",
            )
        } else {
            bad(&meta_path, e.to_string())
        }
    })?;
    let kind = value.get("kind").and_then(|k| k.as_str()).unwrap_or("");
    if kind != KIND {
        return Err(bad(
            &meta_path,
            format!("its kind is `{kind}`, expected `{KIND}`"),
        ));
    }
    let meta: Meta = serde_json::from_value(value)
        .map_err(|e| bad(&meta_path, format!("not a part-model description ({e})")))?;
    if meta.version != VERSION && meta.version != VERSION_WITHOUT_OPTIMISER {
        return Err(bad(
            &meta_path,
            format!(
                "description version {}, this code reads versions {VERSION_WITHOUT_OPTIMISER} and {VERSION}",
                meta.version
            ),
        ));
    }
    if meta.version == VERSION_WITHOUT_OPTIMISER && meta.optimiser.is_some() {
        return Err(bad(
            &meta_path,
            format!("description version {VERSION_WITHOUT_OPTIMISER} with an optimiser state"),
        ));
    }
    let mut model = PartModel::new(&meta.name, &meta.train_config, device)?;
    let mut vars = named_vars(&model);
    let n_model = vars.len();
    if let Some(o) = &meta.optimiser {
        vars.extend(placeholders(REST, &o.rest, device)?);
        vars.extend(placeholders(HEADS, &o.heads, device)?);
    }
    // One check of every tensor (model and moments) before anything is assigned.
    nf_core::checkpoint::load_vars(&weights, &vars, &meta)
        .map_err(|e| bad(&weights, format!("cannot read the weights ({e})")))?;
    match &meta.optimiser {
        Some(o) => {
            // The model is ours until we return it, so a refused state leaves no half-loaded
            // model behind: the caller gets the error only.
            let mut adam = model.make_adam()?;
            let moments = &vars[n_model..];
            adam.rest
                .load_state(&loaded_state(REST, moments, &o.rest))
                .map_err(|e| {
                    bad(
                        &weights,
                        format!("optimiser state does not fit the model ({e})"),
                    )
                })?;
            adam.heads
                .load_state(&loaded_state(HEADS, moments, &o.heads))
                .map_err(|e| {
                    bad(
                        &weights,
                        format!("head optimiser state does not fit the model ({e})"),
                    )
                })?;
            model.adam = Some(adam);
        }
        None if meta.epochs_done > 0 => tracing::warn!(
            "`{}` holds no optimiser state (description version {}): resuming restarts Adam's moments and step counts at epoch {}",
            meta_path.display(),
            meta.version,
            meta.epochs_done
        ),
        None => {}
    }
    model.epochs_done = meta.epochs_done;
    model.history = meta.history;
    model.runs = meta.runs;
    Ok(model)
}
