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
    /// An output of a command is one of its inputs, lies inside an input folder, or is a folder
    /// around an input.
    #[error(
        "output `{output}` {relation} `{input}` (`{output_resolved}` and `{input_resolved}`); refusing to write it"
    )]
    OutputIsInput {
        /// The output as given.
        output: PathBuf,
        /// The input as given.
        input: PathBuf,
        /// `is the input`, `lies inside the input` or `is a folder around the input`.
        relation: &'static str,
        /// The output resolved through its existing ancestors.
        output_resolved: PathBuf,
        /// The input resolved the same way.
        input_resolved: PathBuf,
    },
    /// Two outputs of one command are the same file.
    #[error(
        "outputs `{first}` and `{second}` are one file (`{resolved}`): each output is given twice"
    )]
    OutputTwice {
        /// The first output as given.
        first: PathBuf,
        /// The second output as given.
        second: PathBuf,
        /// Both resolved.
        resolved: PathBuf,
    },
    /// A file output names an existing folder, or a folder output an existing file.
    #[error("output `{output}` (`{resolved}`) must be {expected} but is {found}")]
    OutputKind {
        /// The output as given.
        output: PathBuf,
        /// The output resolved.
        resolved: PathBuf,
        /// `a file` or `a folder`.
        expected: &'static str,
        /// What is there.
        found: &'static str,
    },

    /// A CSV file is malformed or has the wrong shape.
    #[error("`{path}`{}: {message}", line_text(*.line))]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the problem is not on one line).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A file is larger than its reader's documented limit.
    #[error("`{path}` is {bytes} bytes, over the limit of {limit} bytes for this file")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (or the bytes read before the reader stopped).
        bytes: u64,
        /// The limit.
        limit: u64,
    },
}

/// Result of this crate's operations.
pub type Result<T> = std::result::Result<T, Error>;

/// ` line N` for a 1-based line, nothing for 0 (a problem of the whole file).
fn line_text(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(" line {line}")
    }
}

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

/// For crates whose own error type carries a path and a `std::io::Error`: the OS error of an
/// [`Error::Io`] as it is, every other error as `InvalidInput` with this crate's message.
impl From<Error> for std::io::Error {
    fn from(e: Error) -> Self {
        match e {
            Error::Io { source, .. } => source,
            other => std::io::Error::new(std::io::ErrorKind::InvalidInput, other.to_string()),
        }
    }
}
