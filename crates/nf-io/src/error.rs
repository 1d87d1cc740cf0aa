//! The one error type of this crate; every message names the file.

use std::path::PathBuf;

/// Everything that can go wrong in this crate's file operations.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An OS operation on `path` failed.
    #[error("{action} `{path}`: {source}")]
    Io {
        /// What was being done (`creating`, `writing`, `renaming into`, ...).
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The destination path has no file name (`/`, `..`, an empty path).
    #[error("`{path}` has no file name to write to")]
    NoFileName {
        /// The path given.
        path: PathBuf,
    },
}

/// Result of this crate's operations.
pub type Result<T> = std::result::Result<T, Error>;

/// `map_err` helper: an [`Error::Io`] for `path`.
pub(crate) fn io<'a>(
    action: &'static str,
    path: &'a std::path::Path,
) -> impl FnOnce(std::io::Error) -> Error + 'a {
    move |source| Error::Io {
        action,
        path: path.to_path_buf(),
        source,
    }
}
