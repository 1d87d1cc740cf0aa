//! Checkpoints of part models: a folder with `model.json` (kind tag, name, configuration,
//! epochs done, loss history) and `weights.safetensors` (hypernetwork, latents, twists, scales
//! and the Adam moments, so training resumes without losing finished epochs).
//! Both files are written atomically (temporary file + rename).
//! Local to this crate until `nf-core`'s checkpoints land.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::train::{EpochStats, PartModel};

/// The value of `kind` in `model.json`.
pub const KIND: &str = "grasp-transfer-part-model";

#[derive(Serialize, Deserialize)]
struct Meta {
    kind: String,
    version: u32,
    name: String,
    train_config: TrainConfig,
    epochs_done: usize,
    adam_step: usize,
    history: Vec<EpochStats>,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |cause| Error::Io {
        path: path.to_path_buf(),
        cause,
    }
}

fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name()
            .map(|s| s.to_string_lossy())
            .unwrap_or_default(),
        std::process::id()
    ));
    write(&tmp)?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Saves `model` into the folder `dir` (created if missing).
pub fn save(model: &PartModel, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut tensors: HashMap<String, Tensor> = HashMap::new();
    for (name, v) in model.net.named_vars() {
        tensors.insert(name, v.as_tensor().clone());
    }
    tensors.insert("latents".into(), model.latents.as_tensor().clone());
    tensors.insert("twists".into(), model.twists.as_tensor().clone());
    tensors.insert("scales".into(), model.scales.as_tensor().clone());
    let mut adam_step = 0;
    if let Some(adam) = &model.adam {
        adam_step = adam.step;
        for (k, t) in adam.state() {
            tensors.insert(k, t);
        }
    }
    let weights = dir.join("weights.safetensors");
    write_atomic(&weights, |tmp| {
        candle_core::safetensors::save(&tensors, tmp).map_err(|e| Error::Tensor {
            context: format!("saving `{}`", tmp.display()),
            cause: e,
        })
    })?;
    let meta = Meta {
        kind: KIND.into(),
        version: 1,
        name: model.name.clone(),
        train_config: model.train_config.clone(),
        epochs_done: model.epochs_done,
        adam_step,
        history: model.history.clone(),
    };
    let json = serde_json::to_vec_pretty(&meta)
        .map_err(|e| Error::Invalid(format!("serialising model metadata: {e}")))?;
    let meta_path = dir.join("model.json");
    write_atomic(&meta_path, |tmp| {
        std::fs::write(tmp, &json).map_err(io(tmp))
    })
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::BadModelFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Loads a model saved by [`save`] from the folder `dir` (or from its `model.json`).
pub fn load(dir: &Path, device: &Device) -> Result<PartModel> {
    let dir: PathBuf = if dir.is_file() {
        dir.parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    } else {
        dir.to_path_buf()
    };
    let meta_path = dir.join("model.json");
    if !meta_path.exists() {
        return Err(bad(
            &dir,
            "it has no `model.json` (expected a folder written by training)",
        ));
    }
    let text = std::fs::read(&meta_path).map_err(io(&meta_path))?;
    let meta: Meta = serde_json::from_slice(&text)
        .map_err(|e| bad(&meta_path, format!("not a model description ({e})")))?;
    if meta.kind != KIND {
        return Err(bad(
            &meta_path,
            format!("its kind is `{}`, expected `{KIND}`", meta.kind),
        ));
    }
    let weights = dir.join("weights.safetensors");
    let tensors = candle_core::safetensors::load(&weights, device)
        .map_err(|e| bad(&weights, format!("cannot read the weights ({e})")))?;
    let mut model = PartModel::new(&meta.name, &meta.train_config, device)?;
    let set = |name: &str, var: &candle_core::Var| -> Result<()> {
        let t = tensors
            .get(name)
            .ok_or_else(|| bad(&weights, format!("tensor `{name}` is missing")))?;
        if t.dims() != var.dims() {
            return Err(bad(
                &weights,
                format!(
                    "tensor `{name}` has shape {:?}, the configuration expects {:?}",
                    t.dims(),
                    var.dims()
                ),
            ));
        }
        var.set(t)
            .map_err(|e| bad(&weights, format!("tensor `{name}`: {e}")))
    };
    for (name, v) in model.net.named_vars() {
        set(&name, &v)?;
    }
    set("latents", &model.latents)?;
    set("twists", &model.twists)?;
    set("scales", &model.scales)?;
    model.epochs_done = meta.epochs_done;
    model.history = meta.history;
    let mut adam = model.make_adam()?;
    adam.load_state(&tensors, meta.adam_step);
    model.adam = Some(adam);
    Ok(model)
}
