//! Helpers shared by the subcommands: tracing set-up, run metadata, atomic writes, the output
//! guard.

use std::path::{Path, PathBuf};

pub use nf_io::Output;

/// Largest `--epochs` of every training command (the papers' runs use at most 2000).
pub const MAX_EPOCHS: u64 = 100_000;

/// A clap parser of a `usize` in `lo..=hi`, checked when the command line is parsed, so that a
/// number that sizes an allocation or a loop can never be absurd (`--steps 100000000`).
pub fn bounded(lo: u64, hi: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(lo..=hi)
}

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// Root of the workspace (the parent of `xtask/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// `git rev-parse --short HEAD` of the workspace, with `-dirty` if the tree has changes, or `unknown`.
pub fn git_commit() -> String {
    let root = workspace_root();
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(&root)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "--short=12", "HEAD"]) {
        Some(hash) => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .map(|s| !s.is_empty())
                .unwrap_or(false);
            if dirty { format!("{hash}-dirty") } else { hash }
        }
        None => "unknown".to_string(),
    }
}

/// Writes `bytes` to `path` atomically ([`nf_io::write_atomic`]: a temporary file in the same
/// folder, persisted by one rename, removed on every failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    Ok(nf_io::write_atomic(path, bytes)?)
}

/// The output guard of every command ([`nf_io::check_outputs`]): refuses, before any work, an
/// output that is or lies inside an input (or around one), two outputs that are one file, and
/// outputs of the wrong kind. `inputs` are every file and folder the command reads.
pub fn check_outputs(inputs: &[&Path], outputs: &[Output<'_>]) -> anyhow::Result<()> {
    Ok(nf_io::check_outputs(inputs, outputs)?)
}
