//! Checkpoints of part models: a model folder of [`nf_core::checkpoint`] (weights, moments and
//! description committed together by a manifest that hashes every file; see
//! [`nf_core::checkpoint::save_dir`]). The weights file holds the hypernetwork, latents, twists
//! and scales; the config file this crate's description: kind tag, name, training
//! configuration, epochs done, loss history, and the stretches of training that produced it,
//! [`crate::TrainingRun`], absent in checkpoints written before they were recorded.
//!
//! A crash at any moment of a save leaves the previous complete checkpoint or the new one;
//! loads check every file's length and hash, then bound the sizes the description asks for
//! against the tensors actually stored (limits [`MAX_INSTANCES`], [`MAX_WIDTH`],
//! [`MAX_LAYERS`], [`MAX_BANDS`]; shapes of the latents, twists, scales and optimiser moments
//! exact, the hypernetwork's element count exact) **before** a model is allocated; then every
//! tensor's name, dtype and shape is checked before any variable is assigned, and a model of
//! another kind is refused with a message naming it.
//!
//! Resuming: a checkpoint written during training also holds the complete optimiser state
//! (the [`nf_core::OptimizerState`] of the [`nf_core::FusedAdam`] and of the
//! [`nf_core::HeadAdam`]: first and second moments of every variable as tensors
//! `optimiser.rest.{i}.m|v` and `optimiser.heads.{i}.m|v` in the same safetensors file, so
//! the one hash and the atomic commit cover them; step counts, shapes and hyper-parameters in
//! the description's `optimiser` field). [`load`] restores weights, epoch count, history and
//! optimiser together (all-or-nothing), so a run interrupted and resumed makes the same updates
//! as a straight run over the same epochs. The moments triple the file (weights, m, v).
//!
//! [`open_for_training`] decides what a trainer may do with a folder: start (nothing there),
//! resume (an unfinished run of the same name and configuration), leave (finished), extend
//! (a finished model asked for more epochs), or **refuse** (a checkpoint that does not load,
//! another part, another configuration, files that are no checkpoint), unless told to restart,
//! which moves the old folder aside ([`nf_core::checkpoint::move_aside`]) and never deletes it.
//!
//! Older checkpoints still load: the pair `model.safetensors` + `model.json` written before
//! model folders (description versions 2 and 3; its config file carries no hash), and
//! description version 2, written before the optimiser state was saved (weights, epochs and
//! history are restored, and a `tracing` warning says that Adam's moments and step counts
//! restart at the epoch the run resumes from). A model saved without an optimiser (never
//! trained, or loaded from such an old checkpoint and saved again before training) is written
//! without the `optimiser` field.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Var};
use nf_core::checkpoint::{Checkpoint, CommitStep, Contents};
use nf_core::{OptimizerMeta, OptimizerState};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result, TensorContext};
use crate::part_model::{EpochStats, PartModel, TrainingRun};

/// Most training instances a checkpoint may describe.
pub const MAX_INSTANCES: usize = 1 << 20;
/// Largest latent size, field width or hypernetwork width a checkpoint may describe.
pub const MAX_WIDTH: usize = 1 << 14;
/// Most hidden layers a checkpoint may describe.
pub const MAX_LAYERS: usize = 64;
/// Most positional-encoding bands a checkpoint may describe.
pub const MAX_BANDS: usize = 32;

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
    /// [`PartModel::schedule_epochs`]; absent when it is `None`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    schedule_epochs: Option<usize>,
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
    save_with_faults(model, dir, &mut |_| ControlFlow::Continue(()))
}

/// [`save`] with the fault hook of [`nf_core::checkpoint::save_dir_with`] (tests of crashes).
pub fn save_with_faults(
    model: &PartModel,
    dir: &Path,
    faults: &mut dyn FnMut(CommitStep) -> ControlFlow<()>,
) -> Result<()> {
    let save_err = |reason: String| Error::SaveModel {
        path: dir.to_path_buf(),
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
        schedule_epochs: model.schedule_epochs,
    };
    nf_core::checkpoint::save_dir_with(dir, &vars, &meta, faults)
        .map_err(|e| save_err(e.to_string()))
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

/// Loads a model saved by [`save`] from the folder `dir` (or from a file inside it), or a
/// checkpoint of the older layout (`model.safetensors` + `model.json`).
pub fn load(dir: &Path, device: &Device) -> Result<PartModel> {
    let dir: PathBuf = if dir.is_file() {
        dir.parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    } else {
        dir.to_path_buf()
    };
    if !dir.join(nf_core::checkpoint::MANIFEST).exists() && !dir.join("model.json").exists() {
        return Err(bad(
            &dir,
            "it has no `manifest.json` and no `model.json` (expected a folder written by training)",
        ));
    }
    // Every file's length and hash first, then the envelope, then the kind, then the
    // description itself, so a checkpoint of another model says what it is instead of a
    // missing-field error.
    let checkpoint = Checkpoint::open(&dir).map_err(|e| {
        let meta_path = dir.join("model.json");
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
            bad(&dir, e.to_string())
        }
    })?;
    let meta_path = checkpoint.config_path().to_path_buf();
    let weights = checkpoint.weights_path().to_path_buf();
    let value = checkpoint.config_value();
    let kind = value.get("kind").and_then(|k| k.as_str()).unwrap_or("");
    if kind != KIND {
        return Err(bad(
            &meta_path,
            format!("its kind is `{kind}`, expected `{KIND}`"),
        ));
    }
    let meta: Meta = checkpoint
        .config()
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
    // Nothing is allocated until the sizes the description asks for match the stored tensors.
    check_sizes(
        &meta,
        &checkpoint
            .tensor_shapes()
            .map_err(|e| bad(&weights, e.to_string()))?,
    )
    .map_err(|reason| bad(&weights, reason))?;
    let mut model = PartModel::new(&meta.name, &meta.train_config, device)?;
    let mut vars = named_vars(&model);
    let n_model = vars.len();
    if let Some(o) = &meta.optimiser {
        vars.extend(placeholders(REST, &o.rest, device)?);
        vars.extend(placeholders(HEADS, &o.heads, device)?);
    }
    // One check of every tensor (model and moments) before anything is assigned.
    checkpoint
        .load_vars(&vars, &meta)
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
    model.schedule_epochs = meta.schedule_epochs;
    Ok(model)
}

/// Checks the sizes `meta` asks for against the documented limits and the tensors stored
/// (`shapes`, from the weights file's header), so that building the model allocates no more
/// than the file holds.
fn check_sizes(
    meta: &Meta,
    shapes: &BTreeMap<String, Vec<usize>>,
) -> std::result::Result<(), String> {
    let cfg = &meta.train_config;
    let m = &cfg.model;
    for (field, value, limit) in [
        ("instances", cfg.instances, MAX_INSTANCES),
        ("model.latent_dim", m.latent_dim, MAX_WIDTH),
        ("model.hidden", m.hidden, MAX_WIDTH),
        ("model.hyper_hidden", m.hyper_hidden, MAX_WIDTH),
        ("model.hidden_layers", m.hidden_layers, MAX_LAYERS),
        ("model.pe_bands", m.pe_bands, MAX_BANDS),
    ] {
        if value > limit {
            return Err(format!(
                "the description asks for {field} = {value}, more than the limit {limit}"
            ));
        }
    }
    let exact = |name: &str, expected: Vec<usize>| -> std::result::Result<(), String> {
        match shapes.get(name) {
            Some(found) if *found == expected => Ok(()),
            Some(found) => Err(format!(
                "tensor `{name}` has shape {found:?} but the description asks for {expected:?}"
            )),
            None => Err(format!("tensor `{name}` is missing")),
        }
    };
    exact("latents", vec![cfg.instances, m.latent_dim])?;
    exact("twists", vec![cfg.instances, 6])?;
    exact("scales", vec![cfg.instances, 3])?;
    let expected = m.hyper_config().param_count(&m.field_config().layer_dims());
    let found: usize = shapes
        .iter()
        .filter(|(name, _)| name.starts_with("hyper."))
        .map(|(_, shape)| shape.iter().product::<usize>())
        .sum();
    if found != expected {
        return Err(format!(
            "the hypernetwork's tensors hold {found} values but the description's model asks for {expected}"
        ));
    }
    if let Some(o) = &meta.optimiser {
        for (prefix, om) in [(REST, &o.rest), (HEADS, &o.heads)] {
            for (i, v) in om.vars.iter().enumerate() {
                let n = v
                    .shape
                    .iter()
                    .try_fold(1usize, |a, &d| a.checked_mul(d))
                    .ok_or_else(|| format!("optimiser variable {i} has an overflowing shape"))?;
                for which in ["m", "v"] {
                    exact(&format!("{prefix}{i}.{which}"), vec![n])?;
                }
            }
        }
    }
    Ok(())
}

/// How [`open_for_training`] found the folder, and so what training does.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Start {
    /// No model there (or only the leftovers of a save that never committed): a fresh model.
    Fresh,
    /// An unfinished run of the same name and configuration: training resumes at `epoch`.
    Resume {
        /// Epochs done.
        epoch: usize,
    },
    /// A finished model of the same name and configuration: nothing to train.
    Finished,
    /// A finished model of the same name and configuration with fewer epochs than asked:
    /// training continues from its last epoch (keeping its coarse-to-fine schedule, see
    /// [`PartModel::schedule_epochs`]).
    Extend {
        /// Epochs the model had.
        from: usize,
    },
}

/// What [`open_for_training`] returns: the model to train, how it was found, and where the
/// old folder went if it was moved aside.
pub struct Opened {
    /// The model (fresh or loaded).
    pub model: PartModel,
    /// What was in the folder.
    pub start: Start,
    /// The old folder's new name, after a restart that moved it aside.
    pub moved_aside: Option<PathBuf>,
}

/// Opens the checkpoint folder `dir` for training the part `name` with `config`.
///
/// Refuses ([`Error::CheckpointInTheWay`], naming the folder and the problem, nothing
/// written) a checkpoint that does not load, one of another part, one of another
/// configuration (naming the first field that differs, both values; more epochs than a
/// finished model had is not another configuration but an extension, fewer are), an unfinished
/// run asked for another epoch count, and a folder of files that are no checkpoint. With
/// `restart`, any of those (and any model) is moved aside to `<dir>.old-<UTC time>` instead,
/// never deleted, and training starts afresh.
pub fn open_for_training(
    dir: &Path,
    name: &str,
    config: &TrainConfig,
    restart: bool,
    device: &Device,
) -> Result<Opened> {
    let in_the_way = |problem: String| Error::CheckpointInTheWay {
        dir: dir.to_path_buf(),
        problem,
    };
    let contents =
        nf_core::checkpoint::folder_contents(dir).map_err(|e| in_the_way(e.to_string()))?;
    let fresh = |moved_aside| -> Result<Opened> {
        Ok(Opened {
            model: PartModel::new(name, config, device)?,
            start: Start::Fresh,
            moved_aside,
        })
    };
    if contents == Contents::Nothing {
        return fresh(None);
    }
    if restart {
        let aside = nf_core::checkpoint::move_aside(dir).map_err(|e| Error::SaveModel {
            path: dir.to_path_buf(),
            reason: format!("moving the old folder aside: {e}"),
        })?;
        return fresh(Some(aside));
    }
    if let Contents::Foreign(names) = &contents {
        return Err(in_the_way(format!(
            "it holds files that are no checkpoint ({}); training writes only into a missing or empty folder or a model folder",
            names.join(", ")
        )));
    }
    let mut model = load(dir, device)
        .map_err(|e| in_the_way(format!("it holds a checkpoint that does not load ({e})")))?;
    if model.name != name {
        return Err(in_the_way(format!(
            "it holds the part model `{}`, not `{name}` (field `name`: checkpoint has \"{}\", asked \"{name}\")",
            model.name, model.name
        )));
    }
    let mut same_epochs = config.clone();
    same_epochs.epochs = model.train_config.epochs;
    if same_epochs != model.train_config {
        let asked = serde_json::to_value(&same_epochs).unwrap_or_default();
        let stored = serde_json::to_value(&model.train_config).unwrap_or_default();
        let (field, asked, stored) = nf_core::checkpoint::first_difference(&asked, &stored)
            .unwrap_or_else(|| ("?".into(), "?".into(), "?".into()));
        return Err(in_the_way(format!(
            "it holds another configuration: field `train_config.{field}` is {stored} in the checkpoint, {asked} asked"
        )));
    }
    let (had, asked) = (model.train_config.epochs, config.epochs);
    let finished = model.epochs_done >= had;
    let start = if asked == had {
        if finished {
            Start::Finished
        } else {
            Start::Resume {
                epoch: model.epochs_done,
            }
        }
    } else if asked > had && finished {
        model.schedule_epochs.get_or_insert(had);
        model.train_config.epochs = asked;
        Start::Extend { from: had }
    } else if asked > had {
        return Err(in_the_way(format!(
            "it holds an unfinished run of {had} epochs (at epoch {}), asked {asked}: finish it with {had} epochs first (field `train_config.epochs`)",
            model.epochs_done
        )));
    } else {
        return Err(in_the_way(format!(
            "it holds a model of {had} epochs, asked {asked}: fewer epochs are another configuration (field `train_config.epochs`: checkpoint has {had}, asked {asked})"
        )));
    };
    Ok(Opened {
        model,
        start,
        moved_aside: None,
    })
}
