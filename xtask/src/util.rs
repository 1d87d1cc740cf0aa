//! Helpers shared by the subcommands: tracing set-up, run metadata, atomic writes.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;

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

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let file_name = path
        .file_name()
        .with_context(|| format!("`{}` has no file name", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    {
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("creating `{}`", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("writing `{}`", tmp.display()))?;
        f.sync_all().ok();
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming `{}` to `{}`", tmp.display(), path.display()))?;
    Ok(())
}

/// The progress callback handed to the `experiments` crate: one line to stderr.
pub fn progress_line(line: &str) {
    eprintln!("{line}");
}

/// Refuses to write an output over one of the inputs.
pub fn ensure_not_input(out: &Path, inputs: &[&Path]) -> anyhow::Result<()> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    if let Some(o) = canon(out) {
        for i in inputs {
            if canon(i).as_ref() == Some(&o) {
                anyhow::bail!(
                    "output `{}` is also an input; refusing to overwrite it",
                    out.display()
                );
            }
        }
    }
    Ok(())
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
