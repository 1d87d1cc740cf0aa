//! The one error type of this crate: every message names the file (or the input) and the data at fault.

use std::path::PathBuf;

/// Everything that can go wrong reading, checking or writing geometry and datasets.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file does not exist.
    #[error("file `{path}` not found")]
    NotFound {
        /// The missing file.
        path: PathBuf,
    },
    /// Any other operating-system error while reading or writing a file.
    #[error("i/o error on `{path}`: {source}")]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file extension names no format this crate reads or writes.
    #[error("unknown format of `{path}`: extension `{extension}` (expected {expected})")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// Its extension (empty when it has none).
        extension: String,
        /// The extensions that are understood.
        expected: &'static str,
    },
    /// The file's content does not follow its format.
    #[error("malformed `{path}` at line {line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 for binary content or the whole file).
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A header announces more data than the file can hold.
    #[error(
        "`{path}` announces {claimed} {what} needing at least {needed_bytes} bytes, but only {available_bytes} bytes follow the header"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What was announced (e.g. `triangles`).
        what: &'static str,
        /// How many were announced.
        claimed: u64,
        /// Minimum number of bytes that many would need.
        needed_bytes: u64,
        /// Bytes actually present.
        available_bytes: u64,
    },
    /// A face refers to a vertex that does not exist.
    #[error(
        "`{path}`: face {face} refers to vertex {index}, but there are only {n_vertices} vertices"
    )]
    FaceIndexOutOfRange {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// 0-based face number.
        face: usize,
        /// The offending index.
        index: i64,
        /// Number of vertices.
        n_vertices: usize,
    },
    /// A vertex or point coordinate is NaN or infinite.
    #[error("`{path}`: {what} {index} has a non-finite coordinate ({x}, {y}, {z})")]
    NonFinite {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// `vertex`, `point` or `normal`.
        what: &'static str,
        /// 0-based index.
        index: usize,
        /// x coordinate.
        x: f64,
        /// y coordinate.
        y: f64,
        /// z coordinate.
        z: f64,
    },
    /// A mesh has no triangles (or a cloud no points).
    #[error("`{path}` contains no {what}")]
    Empty {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// `faces` or `points`.
        what: &'static str,
    },
    /// A mesh failed the watertightness check.
    #[error("mesh is not watertight: {reason}")]
    NotWatertight {
        /// The first defect found, with the edge or face involved.
        reason: String,
    },
    /// Arguments that cannot be used (negative radius, zero voxel size, …).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// A dataset file written by another format version.
    #[error("`{path}` has dataset format version {found}, this build reads version {expected}")]
    VersionMismatch {
        /// The file.
        path: PathBuf,
        /// Version found in the file.
        found: u32,
        /// Version this code reads.
        expected: u32,
    },
    /// A dataset array has the wrong shape or type.
    #[error("`{path}`: array `{name}` has shape {found:?}, expected {expected}")]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// Array name.
        name: String,
        /// Shape found.
        found: Vec<usize>,
        /// Shape expected, in words.
        expected: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an I/O error, turning "not found" into [`Error::NotFound`].
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        let path = path.into();
        if source.kind() == std::io::ErrorKind::NotFound {
            Error::NotFound { path }
        } else {
            Error::Io { path, source }
        }
    }

    /// A parse error at `line` (1-based; 0 = binary/whole file).
    pub(crate) fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
}

/// Placeholder path used for in-memory data in error messages.
pub(crate) fn memory_path() -> PathBuf {
    PathBuf::from("<memory>")
}
