//! Atomic single-file writes on `tempfile`'s named temporary files.
//!
//! The temporary file lives in the destination's own folder (a rename is atomic only within one
//! file system), is flushed to disk, and is persisted over the destination by one `rename(2)`.
//! `tempfile` removes the temporary file when it is dropped without being persisted, so every
//! error path (and a panic that unwinds) cleans up; only a `kill -9` between creation and rename
//! can leave one behind, named `.<file>.tmp<random>` so that it is recognisable and never
//! mistaken for the output.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result, io};

/// Writes `bytes` to `path` atomically, creating the parent folders if needed.
///
/// Readers of `path` see either the old content or the new, never a mixture.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Like [`write_atomic`], with the content produced by `write` into a buffered writer.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::NoFileName {
            path: path.to_path_buf(),
        })?
        .to_string_lossy()
        .into_owned();
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(io("creating", dir))?;
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{file_name}.tmp"))
        .tempfile_in(dir)
        .map_err(io("creating a temporary file in", dir))?;
    {
        let mut w = std::io::BufWriter::new(tmp.as_file());
        write(&mut w).map_err(io("writing", path))?;
        w.flush().map_err(io("writing", path))?;
    }
    // `tempfile` creates its files private (0600); an output is an ordinary file: keep the
    // destination's mode where it exists, 0644 otherwise.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map(|m| m.permissions().mode() & 0o7777)
            .unwrap_or(0o644);
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(mode))
            .map_err(io("setting the mode of", path))?;
    }
    tmp.as_file().sync_all().map_err(io("flushing", path))?;
    tmp.persist(path)
        .map_err(|e| io("renaming into", path)(e.error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp"))
            .collect()
    }

    #[test]
    fn writes_and_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/out.txt");
        write_atomic(&p, b"one").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"one");
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(leftovers(p.parent().unwrap()).is_empty());
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        write_atomic(&p, b"old").unwrap();
        let err = write_atomic_with(&p, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("out.txt"), "{err}");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert!(
            leftovers(dir.path()).is_empty(),
            "{:?}",
            leftovers(dir.path())
        );
    }

    #[test]
    fn a_panic_while_writing_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        write_atomic(&p, b"old").unwrap();
        let unwound = std::panic::catch_unwind(|| {
            let _ = write_atomic_with(&p, |w| {
                w.write_all(b"half")?;
                panic!("the producer panics half-way");
            });
        });
        assert!(unwound.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert!(
            leftovers(dir.path()).is_empty(),
            "{:?}",
            leftovers(dir.path())
        );
    }

    #[test]
    fn a_destination_under_a_file_fails_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("plain");
        std::fs::write(&file, b"keep").unwrap();
        let err = write_atomic(&file.join("out.txt"), b"x").unwrap_err();
        assert!(err.to_string().contains("plain"), "{err}");
        assert_eq!(std::fs::read(&file).unwrap(), b"keep");
        assert!(leftovers(dir.path()).is_empty());
    }

    #[cfg(unix)]
    #[test]
    fn outputs_are_ordinary_files_and_keep_an_existing_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        write_atomic(&p, b"one").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&p), 0o644);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(mode(&p), 0o640);
    }

    #[test]
    fn a_path_without_file_name_is_refused() {
        assert!(matches!(
            write_atomic(Path::new("/"), b"x"),
            Err(Error::NoFileName { .. })
        ));
    }

    #[test]
    fn writing_over_a_folder_fails_and_keeps_it() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("keep");
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(sub.join("inner"), b"x").unwrap();
        assert!(write_atomic(&sub, b"y").is_err());
        assert_eq!(std::fs::read(sub.join("inner")).unwrap(), b"x");
        assert!(leftovers(dir.path()).is_empty());
    }
}
