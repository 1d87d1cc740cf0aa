//! Checkpoints of part models through [`nf_core::checkpoint`]: a folder with
//! `model.safetensors` (hypernetwork, latents, twists, scales) and `model.json` beside it (the
//! nf-core envelope — format, version, hash of the weights — around this crate's description:
//! kind tag, name, training configuration, epochs done, loss history).
//!
//! Writes are atomic (nf-core: temporary files + rename, weights first, then the config that
//! records their hash); loads are all-or-nothing (every tensor's name, dtype and shape is checked
//! before any variable is assigned) and refuse a model of another kind with a message naming it.
//!
//! Resuming: the weights and the epoch count are restored, so no finished epoch is lost; the
//! Adam moments are not stored ([`nf_core::fused::FusedAdam`] and [`nf_core::fused::HeadAdam`]
//! expose no state), so a resumed
//! run restarts Adam's moments and bias correction at the epoch it resumes from.

use std::path::{Path, PathBuf};

use candle_core::{Device, Var};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::train::{EpochStats, PartModel};

/// The value of `kind` in the description of a part model.
pub const KIND: &str = "grasp-transfer-part-model";

/// Version of the description; 1 was this crate's own pre-nf-core format.
const VERSION: u32 = 2;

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

/// Saves `model` into the folder `dir` (created if missing).
pub fn save(model: &PartModel, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let meta = Meta {
        kind: KIND.into(),
        version: VERSION,
        name: model.name.clone(),
        train_config: model.train_config.clone(),
        epochs_done: model.epochs_done,
        history: model.history.clone(),
    };
    let weights = dir.join(WEIGHTS);
    nf_core::checkpoint::save_vars(&weights, &named_vars(model), &meta).map_err(|e| {
        Error::SaveModel {
            path: weights.clone(),
            reason: e.to_string(),
        }
    })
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
    if meta.version != VERSION {
        return Err(bad(
            &meta_path,
            format!(
                "description version {}, this code reads version {VERSION}",
                meta.version
            ),
        ));
    }
    let mut model = PartModel::new(&meta.name, &meta.train_config, device)?;
    nf_core::checkpoint::load_vars(&weights, &named_vars(&model), &meta)
        .map_err(|e| bad(&weights, format!("cannot read the weights ({e})")))?;
    model.epochs_done = meta.epochs_done;
    model.history = meta.history;
    Ok(model)
}
