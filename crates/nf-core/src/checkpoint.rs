//! Checkpoints: every variable of a model as safetensors, plus the model's config as JSON.
//!
//! A checkpoint is two files side by side:
//!
//! - the **weights**, `<name>.safetensors` (the path the caller passes), one tensor per variable,
//!   in the variable's own dtype and shape (bit-exact: the bytes are the tensor's bytes);
//! - the **config**, the same path with the extension `json`: a small envelope
//!   `{"format": "nf-core-checkpoint", "version": 1, "weights_file", "weights_fnv1a64", "config"}`
//!   around the caller's `serde` config.
//!
//! The envelope carries a 64-bit FNV-1a hash of the weights file, so a weights file and a config
//! file that do not come from the same [`save`] (a crash between the two renames, a file copied over
//! from another run, a flipped bit) are refused with [`CheckpointError::Inconsistent`] instead of
//! loading silently.
//!
//! Writes are atomic: each file is written to a temporary file in the same folder, flushed, and renamed
//! over its destination (weights first, then config).
//! Loads are all-or-nothing: every tensor is checked (names, dtypes, shapes, then the config) before
//! any variable is assigned, so a failed [`load`] leaves the model exactly as it was.
//!
//! The usual round trip: build a model with its variables in a [`candle_nn::VarMap`], train it,
//! [`save`] it; later [`read_config`] to rebuild the same architecture, then [`load`] into it.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use candle_core::{DType, Tensor, Var};
use candle_nn::VarMap;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// The `format` field of every checkpoint config file.
pub const CHECKPOINT_FORMAT: &str = "nf-core-checkpoint";
/// The envelope version this code writes and reads.
pub const CHECKPOINT_VERSION: u32 = 1;
/// Largest config file that is read (64 MiB); a bigger one is refused before it is read.
pub const MAX_CONFIG_BYTES: u64 = 64 << 20;
/// Largest weights file that is read (16 GiB); a bigger one is refused before it is read.
pub const MAX_WEIGHTS_BYTES: u64 = 16 << 30;

mod unit;

pub use unit::{
    Checkpoint, CommitStep, Contents, MANIFEST, MAX_MANIFEST_BYTES, UNIT_FORMAT, UNIT_VERSION,
    folder_contents, move_aside, save_dir, save_dir_with,
};

/// Everything that can go wrong saving or loading a checkpoint; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read (missing, permissions, …).
    #[error("reading `{path}`: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file or temporary file could not be written or renamed.
    #[error("writing `{path}`: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The weights path would make the config path equal to it.
    #[error("weights path `{path}` ends in `.json`; the config file beside it would overwrite it")]
    WeightsPathIsJson {
        /// The path given as weights path.
        path: PathBuf,
    },
    /// The weights file is not a valid safetensors file (truncated, garbage, unsupported dtype).
    #[error("`{path}` is not a valid safetensors file: {reason}")]
    CorruptWeights {
        /// The weights file.
        path: PathBuf,
        /// What the parser said.
        reason: String,
    },
    /// The config file is not a checkpoint envelope (bad JSON, wrong format or version, missing field).
    #[error("`{path}` is not a valid checkpoint config: {reason}")]
    CorruptConfig {
        /// The config file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The weights file is not the one the config file was written with.
    #[error(
        "`{weights}` does not belong to `{config}`: the weights hash to {found} but the config records {expected} (the two files come from different saves, or the weights were modified)"
    )]
    Inconsistent {
        /// The weights file.
        weights: PathBuf,
        /// The config file.
        config: PathBuf,
        /// Hash recorded in the config (hex).
        expected: String,
        /// Hash of the weights file as read (hex).
        found: String,
    },
    /// Variables of the model that the checkpoint does not hold.
    #[error("`{path}` lacks tensors the model has: {}", names.join(", "))]
    MissingTensors {
        /// The weights file.
        path: PathBuf,
        /// The missing names, sorted.
        names: Vec<String>,
    },
    /// Tensors in the checkpoint that the model does not have.
    #[error("`{path}` holds tensors the model does not have: {}", names.join(", "))]
    UnexpectedTensors {
        /// The weights file.
        path: PathBuf,
        /// The unexpected names, sorted.
        names: Vec<String>,
    },
    /// A tensor's shape differs between checkpoint and model (the first such tensor, in name order).
    #[error("tensor `{name}` has shape {found:?} in `{path}` but the model expects {expected:?}")]
    ShapeMismatch {
        /// The weights file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// Shape of the model's variable.
        expected: Vec<usize>,
        /// Shape stored in the file.
        found: Vec<usize>,
    },
    /// A tensor's dtype differs between checkpoint and model (the first such tensor, in name order).
    #[error("tensor `{name}` has dtype {found} in `{path}` but the model expects {expected}")]
    DtypeMismatch {
        /// The weights file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// Dtype of the model's variable.
        expected: String,
        /// Dtype stored in the file.
        found: String,
    },
    /// The stored config differs from the model's config.
    #[error(
        "config in `{path}` differs from the model's at `{field}`: checkpoint has {found}, model has {expected}"
    )]
    ConfigMismatch {
        /// The config file.
        path: PathBuf,
        /// JSON path of the first difference (`hidden.1`, `encoding.n_freqs`, or `` for the root).
        field: String,
        /// The model's value, as JSON.
        expected: String,
        /// The checkpoint's value, as JSON.
        found: String,
    },
    /// The config could not be converted to or from JSON.
    #[error("config for `{path}`: {reason}")]
    Config {
        /// The config file.
        path: PathBuf,
        /// What serde said.
        reason: String,
    },
    /// Two variables share a name in a named list.
    #[error("two variables are named `{name}`; checkpoint `{path}` needs unique names")]
    DuplicateName {
        /// The checkpoint's weights file.
        path: PathBuf,
        /// The repeated name.
        name: String,
    },
    /// A file is larger than this code reads.
    #[error("`{path}` has {bytes} bytes, more than the {limit} this code reads")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its length.
        bytes: u64,
        /// The limit.
        limit: u64,
    },
    /// The path holds no checkpoint at all.
    #[error(
        "`{path}` holds no checkpoint: no `manifest.json` (a model folder) and no `model.safetensors` + `model.json` (the older layout)"
    )]
    NoCheckpoint {
        /// The folder or file given.
        path: PathBuf,
    },
    /// The manifest of a model folder is not valid.
    #[error("`{path}` is not a valid model manifest: {reason}")]
    BadManifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file of a model folder is not the one its manifest recorded (edited, damaged, replaced).
    #[error("`{path}` is not the file that `{manifest}` recorded: {reason}")]
    FileChanged {
        /// The file.
        path: PathBuf,
        /// The manifest.
        manifest: PathBuf,
        /// What differs (length or hash, recorded and found).
        reason: String,
    },
    /// A test's fault hook stopped a save at `step` (a simulated crash: nothing was cleaned up).
    #[error("saving `{dir}` was interrupted after step {step:?}")]
    Interrupted {
        /// The model folder.
        dir: PathBuf,
        /// The last step that completed.
        step: CommitStep,
    },
    /// A tensor operation failed (device transfer, serialisation).
    #[error("tensor `{name}` of `{path}`: {source}")]
    Tensor {
        /// The weights file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// candle's error.
        source: Box<candle_core::Error>,
    },
}

/// Result of checkpoint operations.
pub type Result<T> = std::result::Result<T, CheckpointError>;

/// The config file that goes with a weights file: the same path with the extension `json`.
pub fn config_path(weights_path: &Path) -> PathBuf {
    weights_path.with_extension("json")
}

/// Saves every variable of `vars` to `weights_path` and `config` beside it ([`config_path`]).
///
/// Tensor names are the `VarMap`'s names. Both files are written atomically.
pub fn save<C: Serialize>(weights_path: &Path, vars: &VarMap, config: &C) -> Result<()> {
    save_vars(weights_path, &varmap_entries(vars), config)
}

/// Saves a named list of variables (names must be unique) and `config`; see [`save`].
pub fn save_vars<S: AsRef<str>, C: Serialize>(
    weights_path: &Path,
    vars: &[(S, Var)],
    config: &C,
) -> Result<()> {
    let config_file = checked_config_path(weights_path)?;
    let named = unique_names(weights_path, vars)?;
    let config_value = serde_json::to_value(config).map_err(|e| CheckpointError::Config {
        path: config_file.clone(),
        reason: e.to_string(),
    })?;

    let tensors: std::collections::HashMap<&str, Tensor> = named
        .iter()
        .map(|(name, var)| (*name, var.as_tensor().clone()))
        .collect();
    let weights_tmp = temp_path(weights_path)?;
    let result = (|| {
        // candle writes the header and the raw bytes of each tensor (made contiguous, on the CPU).
        candle_core::safetensors::save(&tensors, &weights_tmp).map_err(|source| {
            CheckpointError::Tensor {
                path: weights_path.to_path_buf(),
                name: "*".into(),
                source: Box::new(source),
            }
        })?;
        sync_file(&weights_tmp)?;
        let bytes = std::fs::read(&weights_tmp).map_err(|source| CheckpointError::Read {
            path: weights_tmp.clone(),
            source,
        })?;
        let envelope = serde_json::json!({
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "weights_file": weights_path.file_name().map(|n| n.to_string_lossy().into_owned()),
            "weights_fnv1a64": hex64(fnv1a64(&bytes)),
            "config": config_value,
        });
        let mut text =
            serde_json::to_vec_pretty(&envelope).map_err(|e| CheckpointError::Config {
                path: config_file.clone(),
                reason: e.to_string(),
            })?;
        text.push(b'\n');
        let config_tmp = temp_path(&config_file)?;
        let written = write_file(&config_tmp, &text);
        if let Err(e) = written {
            let _ = std::fs::remove_file(&config_tmp);
            return Err(e);
        }
        rename(&weights_tmp, weights_path)?;
        rename(&config_tmp, &config_file).inspect_err(|_| {
            let _ = std::fs::remove_file(&config_tmp);
        })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&weights_tmp);
    }
    result
}

/// Reads the config stored with `weights_path`, to rebuild the model before [`load`]ing into it.
///
/// Checks the envelope's format and version, not the weights.
pub fn read_config<C: DeserializeOwned>(weights_path: &Path) -> Result<C> {
    let config_file = checked_config_path(weights_path)?;
    let envelope = read_envelope(&config_file)?;
    serde_json::from_value(envelope.config).map_err(|e| CheckpointError::Config {
        path: config_file,
        reason: e.to_string(),
    })
}

/// Loads the checkpoint at `weights_path` into the variables of `vars`, which must have been built
/// from a config equal to `config`.
///
/// Checks, in this order, and fails with the first problem found: the config file's envelope, the
/// weights file's integrity (safetensors header, then the hash recorded in the config), the tensor names
/// (missing, then unexpected), dtypes, shapes, and finally the config itself (compared as JSON).
/// Nothing is assigned unless every check passes.
pub fn load<C: Serialize>(weights_path: &Path, vars: &VarMap, config: &C) -> Result<()> {
    load_vars(weights_path, &varmap_entries(vars), config)
}

/// Loads into a named list of variables; see [`load`].
pub fn load_vars<S: AsRef<str>, C: Serialize>(
    weights_path: &Path,
    vars: &[(S, Var)],
    config: &C,
) -> Result<()> {
    let config_file = checked_config_path(weights_path)?;
    let named = unique_names(weights_path, vars)?;
    let envelope = read_envelope(&config_file)?;
    let bytes = read_bounded(weights_path, MAX_WEIGHTS_BYTES)?;
    let file = candle_core::safetensors::SliceSafetensors::new(&bytes).map_err(|e| {
        CheckpointError::CorruptWeights {
            path: weights_path.to_path_buf(),
            reason: e.to_string(),
        }
    })?;
    let found_hash = hex64(fnv1a64(&bytes));
    if found_hash != envelope.weights_fnv1a64 {
        return Err(CheckpointError::Inconsistent {
            weights: weights_path.to_path_buf(),
            config: config_file,
            expected: envelope.weights_fnv1a64,
            found: found_hash,
        });
    }
    check_and_assign(
        weights_path,
        &config_file,
        &file,
        &envelope.config,
        &named,
        config,
    )
}

/// Checks every tensor of `file` against the model's variables `named` and the stored config
/// against the model's, then assigns (all or nothing; see [`load`]).
fn check_and_assign<C: Serialize>(
    weights_path: &Path,
    config_file: &Path,
    file: &candle_core::safetensors::SliceSafetensors<'_>,
    stored_config: &serde_json::Value,
    named: &BTreeMap<&str, &Var>,
    config: &C,
) -> Result<()> {
    let views: BTreeMap<String, _> = file.tensors().into_iter().collect();

    let model_names: BTreeSet<&str> = named.keys().copied().collect();
    let missing: Vec<String> = model_names
        .iter()
        .filter(|n| !views.contains_key(**n))
        .map(|n| n.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(CheckpointError::MissingTensors {
            path: weights_path.to_path_buf(),
            names: missing,
        });
    }
    let unexpected: Vec<String> = views
        .keys()
        .filter(|n| !model_names.contains(n.as_str()))
        .cloned()
        .collect();
    if !unexpected.is_empty() {
        return Err(CheckpointError::UnexpectedTensors {
            path: weights_path.to_path_buf(),
            names: unexpected,
        });
    }
    for (name, var) in named {
        let view = &views[*name];
        let expected = var.dtype();
        match DType::try_from(view.dtype()) {
            Ok(found) if found == expected => {}
            found => {
                return Err(CheckpointError::DtypeMismatch {
                    path: weights_path.to_path_buf(),
                    name: name.to_string(),
                    expected: expected.as_str().to_string(),
                    found: match found {
                        Ok(d) => d.as_str().to_string(),
                        Err(_) => format!("{:?}", view.dtype()),
                    },
                });
            }
        }
    }
    for (name, var) in named {
        let view = &views[*name];
        if view.shape() != var.dims() {
            return Err(CheckpointError::ShapeMismatch {
                path: weights_path.to_path_buf(),
                name: name.to_string(),
                expected: var.dims().to_vec(),
                found: view.shape().to_vec(),
            });
        }
    }
    let expected_config = serde_json::to_value(config).map_err(|e| CheckpointError::Config {
        path: config_file.to_path_buf(),
        reason: e.to_string(),
    })?;
    if let Some((field, expected, found)) = first_difference(&expected_config, stored_config) {
        return Err(CheckpointError::ConfigMismatch {
            path: config_file.to_path_buf(),
            field,
            expected,
            found,
        });
    }

    // Every check passed: convert all tensors first, then assign, so an unexpected failure in the
    // conversion still leaves the model untouched.
    let tensor_err = |name: &str, source| CheckpointError::Tensor {
        path: weights_path.to_path_buf(),
        name: name.to_string(),
        source: Box::new(source),
    };
    let mut loaded = Vec::with_capacity(named.len());
    for (name, var) in named {
        let tensor = candle_core::safetensors::Load::load(&views[*name], var.device())
            .map_err(|e| tensor_err(name, e))?;
        loaded.push((*name, *var, tensor));
    }
    for (name, var, tensor) in loaded {
        var.set(&tensor).map_err(|e| tensor_err(name, e))?;
    }
    Ok(())
}

/// The envelope of a config file.
#[derive(serde::Deserialize)]
struct Envelope {
    format: String,
    version: u32,
    weights_fnv1a64: String,
    config: serde_json::Value,
}

fn read_envelope(config_file: &Path) -> Result<Envelope> {
    let text = read_bounded(config_file, MAX_CONFIG_BYTES)?;
    let corrupt = |reason: String| CheckpointError::CorruptConfig {
        path: config_file.to_path_buf(),
        reason,
    };
    let envelope: Envelope = serde_json::from_slice(&text).map_err(|e| corrupt(e.to_string()))?;
    if envelope.format != CHECKPOINT_FORMAT {
        return Err(corrupt(format!(
            "format is `{}`, expected `{CHECKPOINT_FORMAT}`",
            envelope.format
        )));
    }
    if envelope.version != CHECKPOINT_VERSION {
        return Err(corrupt(format!(
            "version is {}, this code reads version {CHECKPOINT_VERSION}",
            envelope.version
        )));
    }
    Ok(envelope)
}

fn checked_config_path(weights_path: &Path) -> Result<PathBuf> {
    let is_json = weights_path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if is_json {
        return Err(CheckpointError::WeightsPathIsJson {
            path: weights_path.to_path_buf(),
        });
    }
    Ok(config_path(weights_path))
}

fn varmap_entries(vars: &VarMap) -> Vec<(String, Var)> {
    // A poisoned lock only means another thread panicked while holding it; the map itself is intact.
    let data = vars.data().lock().unwrap_or_else(|e| e.into_inner());
    data.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
}

fn unique_names<'a, S: AsRef<str>>(
    weights_path: &Path,
    vars: &'a [(S, Var)],
) -> Result<BTreeMap<&'a str, &'a Var>> {
    let mut named = BTreeMap::new();
    for (name, var) in vars {
        if named.insert(name.as_ref(), var).is_some() {
            return Err(CheckpointError::DuplicateName {
                path: weights_path.to_path_buf(),
                name: name.as_ref().to_string(),
            });
        }
    }
    Ok(named)
}

/// Reads a whole file of at most `limit` bytes; a larger one is refused before it is read.
fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let read_err = |source| CheckpointError::Read {
        path: path.to_path_buf(),
        source,
    };
    let len = std::fs::metadata(path).map_err(read_err)?.len();
    if len > limit {
        return Err(CheckpointError::TooLarge {
            path: path.to_path_buf(),
            bytes: len,
            limit,
        });
    }
    std::fs::read(path).map_err(read_err)
}

/// The first place where two JSON values differ: (path, expected, found), or `None` if equal
/// (object keys in sorted order; `path` is dotted, `` for the root).
pub fn first_difference(
    expected: &serde_json::Value,
    found: &serde_json::Value,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    fn join(prefix: &str, key: &str) -> String {
        if prefix.is_empty() {
            key.to_string()
        } else {
            format!("{prefix}.{key}")
        }
    }
    fn walk(prefix: &str, e: &Value, f: &Value) -> Option<(String, String, String)> {
        match (e, f) {
            (Value::Object(a), Value::Object(b)) => {
                let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
                keys.into_iter().find_map(|k| {
                    let path = join(prefix, k);
                    match (a.get(k), b.get(k)) {
                        (Some(x), Some(y)) => walk(&path, x, y),
                        (Some(x), None) => Some((path, x.to_string(), "nothing".into())),
                        (None, Some(y)) => Some((path, "nothing".into(), y.to_string())),
                        (None, None) => None,
                    }
                })
            }
            (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a
                .iter()
                .zip(b)
                .enumerate()
                .find_map(|(i, (x, y))| walk(&join(prefix, &i.to_string()), x, y)),
            _ if e == f => None,
            _ => Some((prefix.to_string(), e.to_string(), f.to_string())),
        }
    }
    walk("", expected, found)
}

/// 64-bit FNV-1a: a fast non-cryptographic hash, enough to tell two saves apart (also the
/// fingerprint the reports print for a preset file).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn hex64(h: u64) -> String {
    format!("{h:016x}")
}

/// A fresh temporary path in the same folder as `path` (so the rename stays on one file system).
fn temp_path(path: &Path) -> Result<PathBuf> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| CheckpointError::Write {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "path has no file name"),
    })?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    Ok(dir.join(format!(
        ".{}.tmp-{}-{n}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let err = |source| CheckpointError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::create(path).map_err(err)?;
    f.write_all(bytes).map_err(err)?;
    f.sync_all().map_err(err)
}

fn sync_file(path: &Path) -> Result<()> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|source| CheckpointError::Write {
            path: path.to_path_buf(),
            source,
        })
}

fn rename(from: &Path, to: &Path) -> Result<()> {
    std::fs::rename(from, to).map_err(|source| CheckpointError::Write {
        path: to.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[derive(Serialize, serde::Deserialize, PartialEq, Debug, Clone)]
    struct Cfg {
        width: usize,
        n_freqs: usize,
        hidden: Vec<usize>,
    }

    fn cfg(width: usize) -> Cfg {
        Cfg {
            width,
            n_freqs: 4,
            hidden: vec![width, width],
        }
    }

    /// A model with two f32 weights whose shapes depend on `width`, an f64 scalar table and a u32 index table.
    fn model(width: usize, seed: f32) -> VarMap {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let values = |n: usize, s: f32| -> Vec<f32> {
            (0..n).map(|i| ((i as f32 + 1.0) * s).sin() * 1e3).collect()
        };
        let mut data = vm.data().lock().unwrap();
        let w0 = Tensor::from_vec(values(3 * width, seed), (3, width), &dev).unwrap();
        let w1 = Tensor::from_vec(values(width, seed + 0.5), (width, 1), &dev).unwrap();
        let s = Tensor::from_vec(vec![seed as f64 * std::f64::consts::PI, -0.0], 2, &dev).unwrap();
        let idx = Tensor::from_vec(vec![7u32, u32::MAX], 2, &dev).unwrap();
        data.insert("layer0.weight".into(), Var::from_tensor(&w0).unwrap());
        data.insert("layer1.weight".into(), Var::from_tensor(&w1).unwrap());
        data.insert("scale".into(), Var::from_tensor(&s).unwrap());
        data.insert("index".into(), Var::from_tensor(&idx).unwrap());
        drop(data);
        vm
    }

    /// Raw bytes of every variable, by name: bit-exact comparison (NaN payloads and -0.0 included).
    fn bits(vm: &VarMap) -> BTreeMap<String, Vec<u8>> {
        varmap_entries(vm)
            .into_iter()
            .map(|(name, var)| {
                let t = var.as_tensor().flatten_all().unwrap();
                let bytes = match t.dtype() {
                    DType::F32 => t
                        .to_vec1::<f32>()
                        .unwrap()
                        .iter()
                        .flat_map(|x| x.to_bits().to_le_bytes())
                        .collect(),
                    DType::F64 => t
                        .to_vec1::<f64>()
                        .unwrap()
                        .iter()
                        .flat_map(|x| x.to_bits().to_le_bytes())
                        .collect(),
                    DType::U32 => t
                        .to_vec1::<u32>()
                        .unwrap()
                        .iter()
                        .flat_map(|x| x.to_le_bytes())
                        .collect(),
                    d => panic!("test model has no {d:?} variables"),
                };
                (name, bytes)
            })
            .collect()
    }

    fn set_special_values(vm: &VarMap) {
        // Values a lossy path (text, f64 round trip of f32) would alter.
        let special = [
            f32::from_bits(0x7fc0_1234),
            -0.0,
            f32::MIN_POSITIVE / 3.0,
            f32::INFINITY,
            1.0 + f32::EPSILON,
            -f32::MAX,
        ];
        let data = vm.data().lock().unwrap();
        let w0 = &data["layer0.weight"];
        let (r, c) = w0.dims2().unwrap();
        let mut v: Vec<f32> = w0.flatten_all().unwrap().to_vec1().unwrap();
        v[..special.len()].copy_from_slice(&special);
        w0.set(&Tensor::from_vec(v, (r, c), &Device::Cpu).unwrap())
            .unwrap();
    }

    #[test]
    fn round_trip_is_bit_exact_and_leaves_no_temporary_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.safetensors");
        let saved = model(5, 0.3);
        set_special_values(&saved);
        save(&path, &saved, &cfg(5)).unwrap();
        let into = model(5, 1.7);
        assert_ne!(bits(&saved), bits(&into));
        assert_eq!(read_config::<Cfg>(&path).unwrap(), cfg(5));
        load(&path, &into, &cfg(5)).unwrap();
        assert_eq!(bits(&saved), bits(&into));

        // Saving again over the same checkpoint replaces both files; only they remain.
        let other = model(5, 2.9);
        save(&path, &other, &cfg(5)).unwrap();
        load(&path, &into, &cfg(5)).unwrap();
        assert_eq!(bits(&other), bits(&into));
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["model.json", "model.safetensors"]);
    }

    #[test]
    fn named_list_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("list.safetensors");
        let a = model(3, 0.1);
        let b = model(3, 0.9);
        let list = |vm: &VarMap| -> Vec<(String, Var)> {
            let mut v = varmap_entries(vm);
            v.sort_by(|x, y| x.0.cmp(&y.0));
            v
        };
        save_vars(&path, &list(&a), &"any serde config").unwrap();
        load_vars(&path, &list(&b), &"any serde config").unwrap();
        assert_eq!(bits(&a), bits(&b));

        let dup = vec![list(&a)[0].clone(), list(&a)[0].clone()];
        let err = save_vars(&path, &dup, &()).unwrap_err();
        assert!(
            matches!(err, CheckpointError::DuplicateName { .. }),
            "{err}"
        );
    }

    fn saved(width: usize) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        save(&path, &model(width, 0.3), &cfg(width)).unwrap();
        (dir, path)
    }

    #[test]
    fn different_architecture_names_the_tensor_and_both_shapes() {
        let (_dir, path) = saved(5);
        let into = model(8, 1.0);
        let before = bits(&into);
        let err = load(&path, &into, &cfg(8)).unwrap_err();
        match &err {
            CheckpointError::ShapeMismatch {
                name,
                expected,
                found,
                ..
            } => {
                assert_eq!(name, "layer0.weight");
                assert_eq!(expected, &[3, 8]);
                assert_eq!(found, &[3, 5]);
            }
            e => panic!("expected a shape mismatch, got {e}"),
        }
        let msg = err.to_string();
        for part in ["layer0.weight", "[3, 5]", "[3, 8]", "m.safetensors"] {
            assert!(msg.contains(part), "`{msg}` lacks `{part}`");
        }
        assert_eq!(
            bits(&into),
            before,
            "a failed load must not touch the model"
        );
    }

    #[test]
    fn missing_and_unexpected_tensors() {
        let (_dir, path) = saved(4);
        let bigger = model(4, 1.0);
        let extra = Var::from_tensor(&Tensor::zeros(2, DType::F32, &Device::Cpu).unwrap()).unwrap();
        bigger
            .data()
            .lock()
            .unwrap()
            .insert("layer2.bias".into(), extra);
        let err = load(&path, &bigger, &cfg(4)).unwrap_err();
        match &err {
            CheckpointError::MissingTensors { names, .. } => assert_eq!(names, &["layer2.bias"]),
            e => panic!("expected missing tensors, got {e}"),
        }
        assert!(err.to_string().contains("layer2.bias"));

        let smaller = model(4, 1.0);
        smaller.data().lock().unwrap().remove("scale");
        let err = load(&path, &smaller, &cfg(4)).unwrap_err();
        match &err {
            CheckpointError::UnexpectedTensors { names, .. } => assert_eq!(names, &["scale"]),
            e => panic!("expected unexpected tensors, got {e}"),
        }
    }

    #[test]
    fn wrong_dtype() {
        let (_dir, path) = saved(4);
        let into = model(4, 1.0);
        let as_f32 = Tensor::zeros(2, DType::F32, &Device::Cpu).unwrap();
        into.data()
            .lock()
            .unwrap()
            .insert("scale".into(), Var::from_tensor(&as_f32).unwrap());
        let err = load(&path, &into, &cfg(4)).unwrap_err();
        match &err {
            CheckpointError::DtypeMismatch {
                name,
                expected,
                found,
                ..
            } => {
                assert_eq!(name, "scale");
                assert_eq!(expected, "f32");
                assert_eq!(found, "f64");
            }
            e => panic!("expected a dtype mismatch, got {e}"),
        }
    }

    #[test]
    fn config_mismatch_names_the_field() {
        let (_dir, path) = saved(4);
        let into = model(4, 1.0);
        let mut other = cfg(4);
        other.n_freqs = 6;
        other.hidden[1] = 9;
        let err = load(&path, &into, &other).unwrap_err();
        match &err {
            CheckpointError::ConfigMismatch {
                field,
                expected,
                found,
                ..
            } => {
                // Keys are compared in sorted order: `hidden` before `n_freqs`.
                assert_eq!(field, "hidden.1");
                assert_eq!(expected, "9");
                assert_eq!(found, "4");
            }
            e => panic!("expected a config mismatch, got {e}"),
        }
        assert!(err.to_string().contains("m.json"), "{err}");
        #[derive(Serialize)]
        struct Renamed {
            width: usize,
        }
        let err = load(&path, &into, &Renamed { width: 4 }).unwrap_err();
        assert!(
            matches!(&err, CheckpointError::ConfigMismatch { field, .. } if field == "hidden"),
            "{err}"
        );
    }

    #[test]
    fn truncated_and_garbage_weights_fail_cleanly() {
        let (_dir, path) = saved(6);
        let bytes = std::fs::read(&path).unwrap();
        let into = model(6, 1.0);
        for keep in [0, 7, 8 + 10, bytes.len() / 2, bytes.len() - 1] {
            std::fs::write(&path, &bytes[..keep]).unwrap();
            let err = load(&path, &into, &cfg(6)).unwrap_err();
            assert!(
                matches!(err, CheckpointError::CorruptWeights { .. }),
                "{keep} bytes: {err}"
            );
            assert!(err.to_string().contains("m.safetensors"));
        }
        std::fs::write(&path, vec![0xffu8; 4096]).unwrap();
        let err = load(&path, &into, &cfg(6)).unwrap_err();
        assert!(
            matches!(err, CheckpointError::CorruptWeights { .. }),
            "{err}"
        );
    }

    #[test]
    fn weights_from_another_save_are_refused() {
        let (dir, path) = saved(4);
        let other = dir.path().join("other.safetensors");
        save(&other, &model(4, 2.0), &cfg(4)).unwrap();
        std::fs::copy(&other, &path).unwrap();
        let err = load(&path, &model(4, 1.0), &cfg(4)).unwrap_err();
        assert!(matches!(err, CheckpointError::Inconsistent { .. }), "{err}");

        // One flipped bit in a tensor's data: the header still parses, the hash does not match.
        let mut bytes = std::fs::read(&other).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&other, &bytes).unwrap();
        let err = load(&other, &model(4, 1.0), &cfg(4)).unwrap_err();
        assert!(matches!(err, CheckpointError::Inconsistent { .. }), "{err}");
    }

    #[test]
    fn bad_config_files() {
        let (_dir, path) = saved(4);
        let json = config_path(&path);
        let into = model(4, 1.0);
        std::fs::write(&json, b"{ not json").unwrap();
        let err = load(&path, &into, &cfg(4)).unwrap_err();
        assert!(
            matches!(err, CheckpointError::CorruptConfig { .. }),
            "{err}"
        );
        assert!(err.to_string().contains("m.json"));

        std::fs::write(
            &json,
            br#"{"format":"other","version":1,"weights_fnv1a64":"0","config":{}}"#,
        )
        .unwrap();
        let err = read_config::<Cfg>(&path).unwrap_err();
        assert!(err.to_string().contains("format is `other`"), "{err}");

        std::fs::remove_file(&json).unwrap();
        let err = load(&path, &into, &cfg(4)).unwrap_err();
        assert!(matches!(err, CheckpointError::Read { .. }), "{err}");

        let err = save(&json, &into, &cfg(4)).unwrap_err();
        assert!(
            matches!(err, CheckpointError::WeightsPathIsJson { .. }),
            "{err}"
        );
    }

    #[test]
    fn json_difference_finder() {
        use serde_json::json;
        assert_eq!(
            first_difference(&json!({"a": [1, 2]}), &json!({"a": [1, 2]})),
            None
        );
        assert_eq!(
            first_difference(&json!({"a": [1, 2]}), &json!({"a": [1, 2, 3]})),
            Some(("a".into(), "[1,2]".into(), "[1,2,3]".into()))
        );
        assert_eq!(
            first_difference(&json!({"a": {"b": 1.5}}), &json!({"a": {"b": 2.5}})),
            Some(("a.b".into(), "1.5".into(), "2.5".into()))
        );
        assert_eq!(
            first_difference(&json!(1), &json!("1")),
            Some(("".into(), "1".into(), "\"1\"".into()))
        );
    }

    #[test]
    fn fnv_matches_published_vectors() {
        // Test vectors from the FNV reference (draft-eastlake-fnv): "" and "a".
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
