//! Model folders: a checkpoint committed as one unit.
//!
//! A model folder holds one **generation** of a model at a time:
//!
//! - `model.<g>.safetensors`: every variable (and, for trainers that save it, the optimiser
//!   state), as in [`super::save_vars`];
//! - `model.<g>.json`: the caller's config, as JSON;
//! - `manifest.json`: `{"format": "nf-core-model", "version": 1, "generation": g, "files":
//!   {"config": {"file", "bytes", "fnv1a64"}, "weights": {…}}}`, the length and 64-bit FNV-1a
//!   hash of every file of the generation.
//!
//! [`save_dir`] writes the new generation's files under their new names (the previous
//! generation's stay untouched), then **commits** by writing the manifest atomically
//! ([`nf_io::write_atomic`]: a temporary file renamed over the old manifest), and only then
//! removes the previous generation's files. A crash at any moment therefore leaves either the
//! previous complete model (manifest not yet replaced) or the new one; files of a generation
//! that was never committed are removed by the next save. A save that fails (disk full, …)
//! removes what it wrote and leaves the previous model.
//!
//! [`Checkpoint::open`] reads the manifest, checks the length of every file **before reading
//! it** and its hash after, and parses the config only once every file matches, so a flipped
//! byte anywhere, the config included, is refused naming the file ([`CheckpointError::FileChanged`])
//! before anything is built from the config. The caller then bounds the sizes the config asks
//! for against the weights actually present ([`Checkpoint::tensor_shapes`]) before allocating
//! a model, and assigns the weights with [`Checkpoint::load_vars`] (all or nothing).
//!
//! Older checkpoints, the pair `model.safetensors` + `model.json` of [`super::save`] (in a
//! folder, or any `<name>.safetensors` file), still open: their weights are checked against the
//! hash in the config file; the config file itself carries no hash in that layout.
//!
//! Limits (documented, checked before reading): manifest [`MAX_MANIFEST_BYTES`], config
//! [`super::MAX_CONFIG_BYTES`], weights [`super::MAX_WEIGHTS_BYTES`].

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Component, Path, PathBuf};

use candle_core::Var;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::{
    CheckpointError, MAX_CONFIG_BYTES, MAX_WEIGHTS_BYTES, Result, check_and_assign, fnv1a64, hex64,
    read_bounded, read_envelope, rename, sync_file, temp_path, unique_names,
};

/// File name of the manifest inside a model folder.
pub const MANIFEST: &str = "manifest.json";
/// The `format` field of a manifest.
pub const UNIT_FORMAT: &str = "nf-core-model";
/// The manifest version this code writes and reads.
pub const UNIT_VERSION: u32 = 1;
/// Largest manifest that is read (1 MiB).
pub const MAX_MANIFEST_BYTES: u64 = 1 << 20;

/// Weights file of the older layout inside a folder.
const LEGACY_WEIGHTS: &str = "model.safetensors";
/// Config file of the older layout inside a folder.
const LEGACY_CONFIG: &str = "model.json";

/// The steps of [`save_dir_with`], reported to its fault hook after each one completes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommitStep {
    /// The new weights are written to a temporary file (not yet under their name).
    WeightsTemporary,
    /// The new weights are under their generation's name.
    Weights,
    /// The new config is under its generation's name.
    Config,
    /// The manifest names the new generation: it is committed.
    Manifest,
    /// The previous generation's files (and leftovers) are removed.
    Cleanup,
}

impl CommitStep {
    /// Every step, in order.
    pub const ALL: [CommitStep; 5] = [
        CommitStep::WeightsTemporary,
        CommitStep::Weights,
        CommitStep::Config,
        CommitStep::Manifest,
        CommitStep::Cleanup,
    ];
}

#[derive(Serialize, Deserialize, Clone, Debug)]
struct Manifest {
    format: String,
    version: u32,
    generation: u64,
    files: ManifestFiles,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
struct ManifestFiles {
    config: FileEntry,
    weights: FileEntry,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
struct FileEntry {
    file: String,
    bytes: u64,
    fnv1a64: String,
}

/// A checkpoint whose files have been read and checked; nothing is built from it yet.
pub struct Checkpoint {
    dir: PathBuf,
    weights_path: PathBuf,
    config_path: PathBuf,
    generation: Option<u64>,
    config: serde_json::Value,
    weights: Vec<u8>,
}

impl std::fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Checkpoint")
            .field("weights_path", &self.weights_path)
            .field("config_path", &self.config_path)
            .field("generation", &self.generation)
            .finish()
    }
}

fn weights_name(generation: u64) -> String {
    format!("model.{generation}.safetensors")
}

fn config_name(generation: u64) -> String {
    format!("model.{generation}.json")
}

/// The generation of a file name `model.<g>.safetensors` / `model.<g>.json`.
fn generation_of(name: &str) -> Option<u64> {
    let rest = name.strip_prefix("model.")?;
    let digits = rest
        .strip_suffix(".safetensors")
        .or_else(|| rest.strip_suffix(".json"))?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// A temporary file left by an interrupted save (ours or `nf_io::write_atomic`'s).
fn is_leftover_temporary(name: &str) -> bool {
    (name.starts_with(".model.") || name.starts_with(".manifest.json.")) && name.contains(".tmp")
}

fn file_names(dir: &Path) -> Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).map_err(|source| CheckpointError::Read {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut names = Vec::new();
    for e in entries {
        let e = e.map_err(|source| CheckpointError::Read {
            path: dir.to_path_buf(),
            source,
        })?;
        names.push(e.file_name().to_string_lossy().into_owned());
    }
    names.sort();
    Ok(names)
}

/// What a folder holds, for a trainer deciding whether it may write there.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Contents {
    /// Nothing of value: the folder is missing or empty, or holds only the leftovers of a save
    /// that never committed (uncommitted generation files, temporary files).
    Nothing,
    /// A checkpoint (a manifest, or the older pair): open it with [`Checkpoint::open`].
    Checkpoint,
    /// Files that are no checkpoint of ours (the first few names).
    Foreign(Vec<String>),
}

/// What `dir` holds; see [`Contents`].
pub fn folder_contents(dir: &Path) -> Result<Contents> {
    if !dir.exists() {
        return Ok(Contents::Nothing);
    }
    if !dir.is_dir() {
        return Ok(Contents::Foreign(vec![dir.display().to_string()]));
    }
    let names = file_names(dir)?;
    if names
        .iter()
        .any(|n| n == MANIFEST || n == LEGACY_WEIGHTS || n == LEGACY_CONFIG)
    {
        return Ok(Contents::Checkpoint);
    }
    let foreign: Vec<String> = names
        .into_iter()
        .filter(|n| generation_of(n).is_none() && !is_leftover_temporary(n))
        .take(5)
        .collect();
    Ok(if foreign.is_empty() {
        Contents::Nothing
    } else {
        Contents::Foreign(foreign)
    })
}

/// Moves the folder (or file) `path` aside to `<path>.old-<UTC time stamp>` (with `-2`, `-3`, …
/// if taken) and returns the new name. Nothing is deleted.
pub fn move_aside(path: &Path) -> Result<PathBuf> {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let base = format!(
        "{}.old-{}",
        path.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into()),
        nf_io::utc_stamp(secs)
    );
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    for k in 1..1000 {
        let name = if k == 1 {
            base.clone()
        } else {
            format!("{base}-{k}")
        };
        let to = parent.join(name);
        // `rename` would replace an empty folder of that name: never reuse a name that exists.
        if to.symlink_metadata().is_ok() {
            continue;
        }
        return rename(path, &to).map(|()| to);
    }
    Err(CheckpointError::Write {
        path: path.to_path_buf(),
        source: std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "999 folders of this name were moved aside already",
        ),
    })
}

/// Saves every variable of `vars` (names unique) and `config` as the next generation of the
/// model folder `dir` (created if missing); see the module docs for the commit protocol.
pub fn save_dir<S: AsRef<str>, C: Serialize>(
    dir: &Path,
    vars: &[(S, Var)],
    config: &C,
) -> Result<()> {
    save_dir_with(dir, vars, config, &mut |_| ControlFlow::Continue(()))
}

/// [`save_dir`] with a fault hook for tests: called after every [`CommitStep`]; returning
/// `Break` stops the save right there, as a `kill -9` would (nothing is cleaned up), and the
/// save returns [`CheckpointError::Interrupted`].
pub fn save_dir_with<S: AsRef<str>, C: Serialize>(
    dir: &Path,
    vars: &[(S, Var)],
    config: &C,
    faults: &mut dyn FnMut(CommitStep) -> ControlFlow<()>,
) -> Result<()> {
    let manifest_path = dir.join(MANIFEST);
    let named = unique_names(&manifest_path, vars)?;
    std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let generation = file_names(dir)?
        .iter()
        .filter_map(|n| generation_of(n))
        .max()
        .unwrap_or(0)
        + 1;
    let weights_path = dir.join(weights_name(generation));
    let config_path = dir.join(config_name(generation));
    let mut config_text =
        serde_json::to_vec_pretty(config).map_err(|e| CheckpointError::Config {
            path: config_path.clone(),
            reason: e.to_string(),
        })?;
    config_text.push(b'\n');
    let tensors: std::collections::HashMap<&str, candle_core::Tensor> = named
        .iter()
        .map(|(name, var)| (*name, var.as_tensor().clone()))
        .collect();

    let interrupted = |step| CheckpointError::Interrupted {
        dir: dir.to_path_buf(),
        step,
    };
    let weights_tmp = temp_path(&weights_path)?;
    // Everything before the manifest: on an error, remove what this save wrote.
    let written = (|| -> Result<std::result::Result<(FileEntry, FileEntry), CommitStep>> {
        candle_core::safetensors::save(&tensors, &weights_tmp).map_err(|source| {
            CheckpointError::Tensor {
                path: weights_path.clone(),
                name: "*".into(),
                source: Box::new(source),
            }
        })?;
        sync_file(&weights_tmp)?;
        if faults(CommitStep::WeightsTemporary).is_break() {
            return Ok(Err(CommitStep::WeightsTemporary));
        }
        let bytes = std::fs::read(&weights_tmp).map_err(|source| CheckpointError::Read {
            path: weights_tmp.clone(),
            source,
        })?;
        let weights = FileEntry {
            file: weights_name(generation),
            bytes: bytes.len() as u64,
            fnv1a64: hex64(fnv1a64(&bytes)),
        };
        drop(bytes);
        rename(&weights_tmp, &weights_path)?;
        if faults(CommitStep::Weights).is_break() {
            return Ok(Err(CommitStep::Weights));
        }
        nf_io::write_atomic(&config_path, &config_text).map_err(|e| CheckpointError::Write {
            path: config_path.clone(),
            source: std::io::Error::other(e.to_string()),
        })?;
        if faults(CommitStep::Config).is_break() {
            return Ok(Err(CommitStep::Config));
        }
        let config = FileEntry {
            file: config_name(generation),
            bytes: config_text.len() as u64,
            fnv1a64: hex64(fnv1a64(&config_text)),
        };
        sync_dir(dir);
        Ok(Ok((weights, config)))
    })();
    let (weights, config) = match written {
        Ok(Ok(entries)) => entries,
        Ok(Err(step)) => return Err(interrupted(step)),
        Err(e) => {
            for p in [&weights_tmp, &weights_path, &config_path] {
                let _ = std::fs::remove_file(p);
            }
            return Err(e);
        }
    };
    let manifest = Manifest {
        format: UNIT_FORMAT.into(),
        version: UNIT_VERSION,
        generation,
        files: ManifestFiles { config, weights },
    };
    let mut text = serde_json::to_vec_pretty(&manifest).map_err(|e| CheckpointError::Config {
        path: manifest_path.clone(),
        reason: e.to_string(),
    })?;
    text.push(b'\n');
    if let Err(e) = nf_io::write_atomic(&manifest_path, &text) {
        for p in [&weights_path, &config_path] {
            let _ = std::fs::remove_file(p);
        }
        return Err(CheckpointError::Write {
            path: manifest_path,
            source: std::io::Error::other(e.to_string()),
        });
    }
    sync_dir(dir);
    if faults(CommitStep::Manifest).is_break() {
        return Err(interrupted(CommitStep::Manifest));
    }
    // Committed. Remove the previous generations, the older layout's pair (superseded by this
    // generation) and the temporary files of interrupted saves; a failure here loses nothing.
    for name in file_names(dir)? {
        let old_generation = generation_of(&name).is_some_and(|g| g != generation);
        if old_generation
            || name == LEGACY_WEIGHTS
            || name == LEGACY_CONFIG
            || is_leftover_temporary(&name)
        {
            let _ = std::fs::remove_file(dir.join(&name));
        }
    }
    if faults(CommitStep::Cleanup).is_break() {
        return Err(interrupted(CommitStep::Cleanup));
    }
    Ok(())
}

/// Flushes a folder's entries (the renames) to disk; best effort (not every platform can).
fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

impl Checkpoint {
    /// Opens and checks a checkpoint: a model folder (its manifest), a folder with the older
    /// pair `model.safetensors` + `model.json`, or a weights file `<name>.safetensors` of the
    /// older layout (`<name>.json` beside it). A path to a file inside a model folder opens
    /// the folder.
    ///
    /// Every file is checked (length before reading, then hash) before the config is parsed.
    pub fn open(path: &Path) -> Result<Self> {
        if path.is_dir() {
            if path.join(MANIFEST).exists() {
                return Self::open_unit(path);
            }
            if path.join(LEGACY_WEIGHTS).exists() || path.join(LEGACY_CONFIG).exists() {
                return Self::open_legacy(&path.join(LEGACY_WEIGHTS));
            }
            return Err(CheckpointError::NoCheckpoint {
                path: path.to_path_buf(),
            });
        }
        if !path.exists() {
            return Err(CheckpointError::Read {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let parent = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        if parent.join(MANIFEST).exists() {
            return Self::open_unit(parent);
        }
        let is_json = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"));
        let weights = if is_json {
            path.with_extension("safetensors")
        } else {
            path.to_path_buf()
        };
        Self::open_legacy(&weights)
    }

    fn open_unit(dir: &Path) -> Result<Self> {
        let manifest_path = dir.join(MANIFEST);
        let text = read_bounded(&manifest_path, MAX_MANIFEST_BYTES)?;
        let bad = |reason: String| CheckpointError::BadManifest {
            path: manifest_path.clone(),
            reason,
        };
        let manifest: Manifest = serde_json::from_slice(&text).map_err(|e| bad(e.to_string()))?;
        if manifest.format != UNIT_FORMAT {
            return Err(bad(format!(
                "format is `{}`, expected `{UNIT_FORMAT}`",
                manifest.format
            )));
        }
        if manifest.version != UNIT_VERSION {
            return Err(bad(format!(
                "version is {}, this code reads version {UNIT_VERSION}",
                manifest.version
            )));
        }
        let read_entry = |entry: &FileEntry, limit: u64| -> Result<(PathBuf, Vec<u8>)> {
            let mut parts = Path::new(&entry.file).components();
            let plain = matches!(parts.next(), Some(Component::Normal(_)))
                && parts.next().is_none()
                && entry.file != MANIFEST;
            if !plain {
                return Err(bad(format!(
                    "file `{}` is not a plain file name inside the folder",
                    entry.file
                )));
            }
            let path = dir.join(&entry.file);
            let changed = |reason: String| CheckpointError::FileChanged {
                path: path.clone(),
                manifest: manifest_path.clone(),
                reason,
            };
            let len = std::fs::metadata(&path)
                .map_err(|source| CheckpointError::Read {
                    path: path.clone(),
                    source,
                })?
                .len();
            if len != entry.bytes {
                return Err(changed(format!(
                    "it has {len} bytes, the manifest records {}",
                    entry.bytes
                )));
            }
            let bytes = read_bounded(&path, limit)?;
            let found = hex64(fnv1a64(&bytes));
            if bytes.len() as u64 != entry.bytes || found != entry.fnv1a64 {
                return Err(changed(format!(
                    "its FNV-1a hash is {found}, the manifest records {}",
                    entry.fnv1a64
                )));
            }
            Ok((path, bytes))
        };
        let (config_path, config_bytes) = read_entry(&manifest.files.config, MAX_CONFIG_BYTES)?;
        let (weights_path, weights) = read_entry(&manifest.files.weights, MAX_WEIGHTS_BYTES)?;
        let config =
            serde_json::from_slice(&config_bytes).map_err(|e| CheckpointError::CorruptConfig {
                path: config_path.clone(),
                reason: e.to_string(),
            })?;
        let checkpoint = Self {
            dir: dir.to_path_buf(),
            weights_path,
            config_path,
            generation: Some(manifest.generation),
            config,
            weights,
        };
        checkpoint.parsed()?;
        Ok(checkpoint)
    }

    fn open_legacy(weights_path: &Path) -> Result<Self> {
        let config_path = super::checked_config_path(weights_path)?;
        let envelope = read_envelope(&config_path)?;
        let weights = read_bounded(weights_path, MAX_WEIGHTS_BYTES)?;
        let checkpoint = Self {
            dir: weights_path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."))
                .to_path_buf(),
            weights_path: weights_path.to_path_buf(),
            config_path: config_path.clone(),
            generation: None,
            config: envelope.config,
            weights,
        };
        checkpoint.parsed()?;
        let found = hex64(fnv1a64(&checkpoint.weights));
        if found != envelope.weights_fnv1a64 {
            return Err(CheckpointError::Inconsistent {
                weights: weights_path.to_path_buf(),
                config: config_path,
                expected: envelope.weights_fnv1a64,
                found,
            });
        }
        Ok(checkpoint)
    }

    fn parsed(&self) -> Result<candle_core::safetensors::SliceSafetensors<'_>> {
        candle_core::safetensors::SliceSafetensors::new(&self.weights).map_err(|e| {
            CheckpointError::CorruptWeights {
                path: self.weights_path.clone(),
                reason: e.to_string(),
            }
        })
    }

    /// The folder the checkpoint is in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The weights file.
    pub fn weights_path(&self) -> &Path {
        &self.weights_path
    }

    /// The config file.
    pub fn config_path(&self) -> &Path {
        &self.config_path
    }

    /// The generation of a model folder; `None` for the older layout.
    pub fn generation(&self) -> Option<u64> {
        self.generation
    }

    /// The stored config as JSON.
    pub fn config_value(&self) -> &serde_json::Value {
        &self.config
    }

    /// The stored config, deserialised.
    pub fn config<C: DeserializeOwned>(&self) -> Result<C> {
        serde_json::from_value(self.config.clone()).map_err(|e| CheckpointError::Config {
            path: self.config_path.clone(),
            reason: e.to_string(),
        })
    }

    /// Shape of every tensor in the weights file, by name (from its header; nothing allocated),
    /// so that a caller can check the sizes a config asks for before building a model.
    pub fn tensor_shapes(&self) -> Result<BTreeMap<String, Vec<usize>>> {
        Ok(self
            .parsed()?
            .tensors()
            .into_iter()
            .map(|(name, view)| (name, view.shape().to_vec()))
            .collect())
    }

    /// Loads the weights into `vars` (names unique), which must have been built from a config
    /// equal to `config`: the checks of [`super::load`], all or nothing.
    pub fn load_vars<S: AsRef<str>, C: Serialize>(
        &self,
        vars: &[(S, Var)],
        config: &C,
    ) -> Result<()> {
        let named = unique_names(&self.weights_path, vars)?;
        let file = self.parsed()?;
        check_and_assign(
            &self.weights_path,
            &self.config_path,
            &file,
            &self.config,
            &named,
            config,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};

    fn vars(width: usize, value: f32) -> Vec<(String, Var)> {
        let dev = Device::Cpu;
        let w: Vec<f32> = (0..3 * width).map(|i| value + i as f32).collect();
        vec![
            (
                "w".into(),
                Var::from_tensor(&Tensor::from_vec(w, (3, width), &dev).unwrap()).unwrap(),
            ),
            (
                "b".into(),
                Var::from_tensor(&Tensor::full(value, width, &dev).unwrap()).unwrap(),
            ),
        ]
    }

    fn cfg(width: usize, tag: &str) -> serde_json::Value {
        serde_json::json!({"width": width, "tag": tag})
    }

    fn values(vars: &[(String, Var)]) -> Vec<Vec<f32>> {
        vars.iter()
            .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    }

    /// The value of `b` in the checkpoint at `dir`, which must open and load.
    fn stored_value(dir: &Path) -> f32 {
        let c = Checkpoint::open(dir).unwrap();
        let width = c.config_value()["width"].as_u64().unwrap() as usize;
        let into = vars(width, -1.0);
        c.load_vars(&into, c.config_value()).unwrap();
        values(&into)[1][0]
    }

    fn names(dir: &Path) -> Vec<String> {
        file_names(dir).unwrap()
    }

    #[test]
    fn round_trip_and_replacement_leave_one_generation() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m");
        save_dir(&m, &vars(4, 1.0), &cfg(4, "a")).unwrap();
        assert_eq!(
            names(&m),
            ["manifest.json", "model.1.json", "model.1.safetensors"]
        );
        assert_eq!(stored_value(&m), 1.0);
        save_dir(&m, &vars(4, 2.0), &cfg(4, "b")).unwrap();
        assert_eq!(
            names(&m),
            ["manifest.json", "model.2.json", "model.2.safetensors"]
        );
        let c = Checkpoint::open(&m).unwrap();
        assert_eq!(c.generation(), Some(2));
        assert_eq!(c.config_value()["tag"], "b");
        assert_eq!(
            c.tensor_shapes().unwrap(),
            BTreeMap::from([("b".to_string(), vec![4]), ("w".to_string(), vec![3, 4])])
        );
        assert_eq!(stored_value(&m), 2.0);
        // A path to a file inside the folder opens the folder.
        assert_eq!(
            Checkpoint::open(&m.join("model.2.json"))
                .unwrap()
                .generation(),
            Some(2)
        );
    }

    #[test]
    fn a_crash_at_every_step_leaves_the_previous_or_the_new_model() {
        for (k, step) in CommitStep::ALL.into_iter().enumerate() {
            let dir = tempfile::tempdir().unwrap();
            let m = dir.path().join("m");
            save_dir(&m, &vars(4, 1.0), &cfg(4, "old")).unwrap();
            let err = save_dir_with(&m, &vars(4, 2.0), &cfg(4, "new"), &mut |s| {
                if s == step {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })
            .unwrap_err();
            assert!(
                matches!(err, CheckpointError::Interrupted { step: s, .. } if s == step),
                "{err}"
            );
            // Before the manifest: the old model; from the manifest on: the new one.
            let committed = k >= 3;
            assert_eq!(
                stored_value(&m),
                if committed { 2.0 } else { 1.0 },
                "crash after {step:?}"
            );
            assert_eq!(folder_contents(&m).unwrap(), Contents::Checkpoint);
            // The next save commits and removes every leftover.
            save_dir(&m, &vars(4, 3.0), &cfg(4, "next")).unwrap();
            assert_eq!(stored_value(&m), 3.0);
            assert_eq!(names(&m).len(), 3, "{step:?}: {:?}", names(&m));
        }
    }

    #[test]
    fn a_crash_in_the_first_save_leaves_nothing_of_value() {
        for step in &CommitStep::ALL[..3] {
            let dir = tempfile::tempdir().unwrap();
            let m = dir.path().join("m");
            let _ = save_dir_with(&m, &vars(4, 1.0), &cfg(4, "a"), &mut |s| {
                if s == *step {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            });
            assert!(!names(&m).is_empty());
            assert_eq!(folder_contents(&m).unwrap(), Contents::Nothing, "{step:?}");
            assert!(matches!(
                Checkpoint::open(&m),
                Err(CheckpointError::NoCheckpoint { .. })
            ));
        }
    }

    #[test]
    fn a_failed_save_removes_what_it_wrote_and_keeps_the_old_model() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m");
        save_dir(&m, &vars(4, 1.0), &cfg(4, "a")).unwrap();
        let before = names(&m);
        // Duplicate names are refused before anything is written.
        let mut dup = vars(4, 2.0);
        dup.push(dup[0].clone());
        assert!(matches!(
            save_dir(&m, &dup, &cfg(4, "b")),
            Err(CheckpointError::DuplicateName { .. })
        ));
        // A config that cannot be serialised (a map with non-string keys).
        let bad: BTreeMap<(u8, u8), u8> = BTreeMap::from([((1, 2), 3)]);
        assert!(save_dir(&m, &vars(4, 2.0), &bad).is_err());
        assert_eq!(names(&m), before);
        assert_eq!(stored_value(&m), 1.0);
    }

    #[test]
    fn one_flipped_byte_in_any_file_is_refused_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m");
        save_dir(&m, &vars(4, 1.0), &cfg(4, "a")).unwrap();
        for name in ["model.1.json", "model.1.safetensors"] {
            let path = m.join(name);
            let good = std::fs::read(&path).unwrap();
            let mut bad = good.clone();
            // A byte in the config's number, or in the last tensor's data.
            let at = if name.ends_with("json") {
                good.iter().position(|&b| b == b'4').unwrap()
            } else {
                good.len() - 1
            };
            bad[at] ^= 0x01;
            std::fs::write(&path, &bad).unwrap();
            let err = Checkpoint::open(&m).unwrap_err();
            assert!(
                matches!(err, CheckpointError::FileChanged { .. })
                    && err.to_string().contains(name)
                    && err.to_string().contains("hash"),
                "{err}"
            );
            // Same length check: a longer file is refused before it is read.
            let mut longer = good.clone();
            longer.push(b' ');
            std::fs::write(&path, &longer).unwrap();
            let err = Checkpoint::open(&m).unwrap_err().to_string();
            assert!(err.contains("bytes, the manifest records"), "{err}");
            std::fs::write(&path, &good).unwrap();
        }
        assert_eq!(stored_value(&m), 1.0);
        // A manifest naming a file outside the folder.
        let manifest = m.join(MANIFEST);
        let text = std::fs::read_to_string(&manifest)
            .unwrap()
            .replace("model.1.json", "../model.1.json");
        std::fs::write(&manifest, text).unwrap();
        let err = Checkpoint::open(&m).unwrap_err().to_string();
        assert!(err.contains("not a plain file name"), "{err}");
        std::fs::write(&manifest, b"{").unwrap();
        assert!(matches!(
            Checkpoint::open(&m),
            Err(CheckpointError::BadManifest { .. })
        ));
    }

    #[test]
    fn the_older_pair_still_opens_and_is_replaced_by_a_generation() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m");
        std::fs::create_dir_all(&m).unwrap();
        super::super::save_vars(&m.join("model.safetensors"), &vars(4, 5.0), &cfg(4, "old"))
            .unwrap();
        assert_eq!(folder_contents(&m).unwrap(), Contents::Checkpoint);
        let c = Checkpoint::open(&m).unwrap();
        assert_eq!(c.generation(), None);
        assert_eq!(stored_value(&m), 5.0);
        // A single-file weights path of the older layout.
        let single = dir.path().join("x.safetensors");
        super::super::save_vars(&single, &vars(2, 7.0), &cfg(2, "x")).unwrap();
        assert_eq!(stored_value(&single), 7.0);
        assert_eq!(stored_value(&dir.path().join("x.json")), 7.0);
        // Flipped weights of the older layout are refused by its weights hash.
        let mut bytes = std::fs::read(&single).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&single, &bytes).unwrap();
        assert!(matches!(
            Checkpoint::open(&single),
            Err(CheckpointError::Inconsistent { .. })
        ));
        // Saving a generation over the older pair supersedes it.
        save_dir(&m, &vars(4, 6.0), &cfg(4, "new")).unwrap();
        assert_eq!(
            names(&m),
            ["manifest.json", "model.1.json", "model.1.safetensors"]
        );
        assert_eq!(stored_value(&m), 6.0);
    }

    #[test]
    fn folder_contents_and_moving_aside() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m");
        assert_eq!(folder_contents(&m).unwrap(), Contents::Nothing);
        std::fs::create_dir_all(&m).unwrap();
        assert_eq!(folder_contents(&m).unwrap(), Contents::Nothing);
        std::fs::write(m.join("points.csv"), b"1,2,3\n").unwrap();
        assert_eq!(
            folder_contents(&m).unwrap(),
            Contents::Foreign(vec!["points.csv".into()])
        );
        std::fs::remove_file(m.join("points.csv")).unwrap();
        save_dir(&m, &vars(4, 1.0), &cfg(4, "a")).unwrap();
        let first = move_aside(&m).unwrap();
        assert!(!m.exists());
        assert!(
            first
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("m.old-")
        );
        assert_eq!(stored_value(&first), 1.0);
        // A second move in the same second gets its own name; nothing is replaced.
        save_dir(&m, &vars(4, 2.0), &cfg(4, "b")).unwrap();
        let second = move_aside(&m).unwrap();
        assert_ne!(first, second);
        assert_eq!(stored_value(&first), 1.0);
        assert_eq!(stored_value(&second), 2.0);
    }
}
