//! The one error type of this crate: the errors of the crates it composes, IO on named files, and
//! invalid experiment data, each wrapped with what was being done when it happened.

use std::path::{Path, PathBuf};

/// Everything that can go wrong while running an experiment or writing its report.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A step failed; `context` says which (e.g. "building the handle training set").
    #[error("{context}: {source}")]
    Context {
        /// What was being done.
        context: String,
        /// Why it failed.
        source: Box<Error>,
    },
    /// Experiment data that breaks a precondition (a view that sees nothing, an empty series).
    #[error("{0}")]
    Invalid(String),
    /// Reading or creating a file or folder failed.
    #[error("{action} `{path}`: {source}")]
    Io {
        /// What was being done (`creating`, `reading`, ...).
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// An atomic write failed (the message names the file).
    #[error(transparent)]
    Write(#[from] nf_io::Error),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// Grasp transfer failed.
    #[error(transparent)]
    Grasp(#[from] grasp_transfer::Error),
    /// A physics trial failed.
    #[error(transparent)]
    Physics(#[from] grasp_sim::Error),
    /// NFMP failed.
    #[error(transparent)]
    Nfmp(#[from] nfmp::Error),
    /// Geometry (meshes, clouds, cameras) failed.
    #[error(transparent)]
    Sdf(#[from] sdf_data::Error),
    /// Kinematics or the robot description failed.
    #[error(transparent)]
    Robot(#[from] robot_io::Error),
    /// A checkpoint of nf-core failed.
    #[error(transparent)]
    Checkpoint(#[from] nf_core::CheckpointError),
    /// Serialising a report to JSON failed.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// Encoding a PNG failed.
    #[error("png: {0}")]
    Png(String),
}

/// Result of this crate's operations.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An [`Error::Io`] for `path`.
    pub(crate) fn io(action: &'static str, path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            action,
            path: path.to_path_buf(),
            source,
        }
    }
}

impl From<png::EncodingError> for Error {
    fn from(e: png::EncodingError) -> Self {
        Error::Png(e.to_string())
    }
}

/// `anyhow`-style context on results and options whose error converts into [`Error`].
pub(crate) trait Context<T> {
    /// Wraps the error with `context`.
    fn context(self, context: impl std::fmt::Display) -> Result<T>;
    /// Wraps the error with the context `f` returns (computed only on failure).
    fn with_context<C: std::fmt::Display>(self, f: impl FnOnce() -> C) -> Result<T>;
}

impl<T, E: Into<Error>> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl std::fmt::Display) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: context.to_string(),
            source: Box::new(e.into()),
        })
    }
    fn with_context<C: std::fmt::Display>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.map_err(|e| Error::Context {
            context: f().to_string(),
            source: Box::new(e.into()),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl std::fmt::Display) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(context.to_string()))
    }
    fn with_context<C: std::fmt::Display>(self, f: impl FnOnce() -> C) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(f().to_string()))
    }
}

/// Returns an [`Error::Invalid`] with a formatted message.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::Error::Invalid(format!($($arg)*)))
    };
}

/// Returns an [`Error::Invalid`] with a formatted message unless `cond` holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        let holds: bool = $cond;
        if !holds {
            $crate::error::bail!($($arg)*);
        }
    };
}

pub(crate) use {bail, ensure};
