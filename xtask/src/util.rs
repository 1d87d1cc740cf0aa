//! Helpers shared by the subcommands: tracing set-up, run metadata, atomic writes, the output
//! guard.

use std::io::Write;

use anyhow::Context;
use std::path::{Path, PathBuf};

pub use nf_io::Output;

/// Largest `--epochs` of every training command (the papers' runs use at most 2000).
pub const MAX_EPOCHS: u64 = 100_000;

/// A clap parser of a `usize` in `lo..=hi`, checked when the command line is parsed, so that a
/// number that sizes an allocation or a loop can never be absurd (`--steps 100000000`).
pub fn bounded(lo: u64, hi: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(lo..=hi)
}

/// Size of a run, spelled `--preset smoke|quick|full` on every command that has one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum Preset {
    /// Seconds to a few minutes: proves the pipeline runs end to end (CI).
    Smoke,
    /// Minutes on 2 cores, with a documented accuracy cost.
    Quick,
    /// The papers' configurations (hours).
    Full,
}

impl From<Preset> for experiments::Size {
    fn from(p: Preset) -> Self {
        match p {
            Preset::Smoke => experiments::Size::Smoke,
            Preset::Quick => experiments::Size::Quick,
            Preset::Full => experiments::Size::Full,
        }
    }
}

/// `--preset`, and the older spellings `--smoke`, `--quick`, `--full` as hidden aliases that
/// print a one-line deprecation note (flattened into the commands that had them).
#[derive(clap::Args, Clone, Copy, Debug, Default)]
pub struct SizeArgs {
    /// Size of the run: smoke (seconds, CI), quick (minutes on 2 cores) or full (the papers').
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Deprecated spelling of `--preset smoke`.
    #[arg(long, hide = true, conflicts_with_all = ["preset", "quick", "full"])]
    pub smoke: bool,
    /// Deprecated spelling of `--preset quick`.
    #[arg(long, hide = true, conflicts_with_all = ["preset", "smoke", "full"])]
    pub quick: bool,
    /// Deprecated spelling of `--preset full`.
    #[arg(long, hide = true, conflicts_with_all = ["preset", "smoke", "quick"])]
    pub full: bool,
}

impl SizeArgs {
    /// The size asked for (an old spelling prints its deprecation note), or `None`.
    pub fn given(&self) -> Option<Preset> {
        let old = [
            (self.smoke, Preset::Smoke, "--smoke"),
            (self.quick, Preset::Quick, "--quick"),
            (self.full, Preset::Full, "--full"),
        ];
        for (set, preset, flag) in old {
            if set {
                let name = format!("{preset:?}").to_lowercase();
                eprintln!("note: `{flag}` is deprecated; spell it `--preset {name}`");
                return Some(preset);
            }
        }
        self.preset
    }

    /// The size asked for, or `default`.
    pub fn or(&self, default: Preset) -> Preset {
        self.given().unwrap_or(default)
    }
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

/// The progress callback handed to the `experiments` crate: one line to stderr.
pub fn progress_line(line: &str) {
    eprintln!("{line}");
}

/// The output guard of every command ([`nf_io::check_outputs`]): refuses, before any work, an
/// output that is or lies inside an input (or around one), two outputs that are one file, and
/// outputs of the wrong kind. `inputs` are every file and folder the command reads.
pub fn check_outputs(inputs: &[&Path], outputs: &[Output<'_>]) -> anyhow::Result<()> {
    Ok(nf_io::check_outputs(inputs, outputs)?)
}

/// Whether `err` is (or wraps) the "broken pipe" error of a closed stdout.
pub fn is_broken_pipe(err: &std::io::Error) -> bool {
    err.kind() == std::io::ErrorKind::BrokenPipe
}

/// Runs `print` on a locked stdout (write with `writeln!`, never `println!`, which panics on
/// a closed pipe) and flushes it. A reader that went away (`cargo xtask fk --list-joints |
/// head`) ends the output quietly: the broken pipe maps to `Ok`, the command's clean exit.
pub fn print_stdout(
    print: impl FnOnce(&mut std::io::StdoutLock<'static>) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    print_quietly(std::io::stdout().lock(), print)
}

/// [`print_stdout`] on any writer.
fn print_quietly<W: Write>(
    mut out: W,
    print: impl FnOnce(&mut W) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    match print(&mut out).and_then(|()| out.flush()) {
        Err(e) if is_broken_pipe(&e) => Ok(()),
        other => other.context("writing to stdout"),
    }
}

/// Locks the output folder `dir` for this command (`<dir>.lock`, released when the guard is
/// dropped); a lock held by a running command is refused naming it, a stale one is reported
/// and broken only with `break_stale` (`--break-lock`, `--restart`).
pub fn lock_output(
    dir: &Path,
    label: &str,
    break_stale: bool,
) -> anyhow::Result<nf_io::FolderLock> {
    let lock = if break_stale {
        nf_io::lock_folder_breaking_stale(dir, label)
    } else {
        nf_io::lock_folder(dir, label)
    };
    lock.map_err(|e| match e {
        nf_io::LockError::Stale { .. } => {
            anyhow::anyhow!("{e}; pass --break-lock (or --restart) to break it")
        }
        e => anyhow::Error::new(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Accepts `room` bytes, then fails every write with `kind`.
    struct Closing {
        room: usize,
        kind: std::io::ErrorKind,
    }

    impl Write for Closing {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.room == 0 {
                return Err(std::io::Error::from(self.kind));
            }
            let n = buf.len().min(self.room);
            self.room -= n;
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_pipe_ends_printing_quietly_and_other_errors_are_reported() {
        let lines = |out: &mut Closing| {
            for i in 0..1000 {
                writeln!(out, "line {i}")?;
            }
            Ok(())
        };
        let pipe = Closing {
            room: 20,
            kind: std::io::ErrorKind::BrokenPipe,
        };
        print_quietly(pipe, lines).unwrap();
        let full = Closing {
            room: 20,
            kind: std::io::ErrorKind::StorageFull,
        };
        let err = print_quietly(full, lines).unwrap_err();
        assert!(format!("{err:#}").contains("writing to stdout"), "{err:#}");
    }
}
