//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in training, transfer and checkpoint IO.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A tensor operation failed (a shape mismatch is a bug; the context says where).
    #[error("tensor operation failed in {context}: {cause}")]
    Tensor {
        /// Where it happened.
        context: String,
        /// The candle error.
        cause: candle_core::Error,
    },
    /// The point cloud has fewer points than the fit needs.
    #[error("point cloud has {got} points; at least {need} are needed")]
    TooFewPoints {
        /// Points in the cloud.
        got: usize,
        /// The minimum.
        need: usize,
    },
    /// A point has a NaN or infinite coordinate.
    #[error("point {index} of the cloud is not finite: ({x}, {y}, {z})")]
    NonFinitePoint {
        /// Index in the cloud.
        index: usize,
        /// Coordinates.
        x: f64,
        /// Coordinates.
        y: f64,
        /// Coordinates.
        z: f64,
    },
    /// The cloud's extent is not that of a tabletop object in metres.
    #[error(
        "point cloud extent is {extent_m:.4} (largest bounding-box side); expected {min_m} to {max_m} metres{hint}"
    )]
    ImplausibleExtent {
        /// Largest bounding-box side.
        extent_m: f64,
        /// Smallest plausible extent.
        min_m: f64,
        /// Largest plausible extent.
        max_m: f64,
        /// A guess at the cause (", is it in millimetres?").
        hint: String,
    },
    /// A candidate frame lies farther from the cloud than any hypothesis' local ball reaches.
    #[error(
        "candidate frame {index} is {distance_m:.4} m from the nearest point of the cloud; the model's local surface reaches {reach_m:.4} m at most (is the frame in the cloud's world frame and in metres?)"
    )]
    CandidateFarFromCloud {
        /// Index of the candidate.
        index: usize,
        /// Distance from the frame's origin to the nearest cloud point, metres.
        distance_m: f64,
        /// The largest distance accepted, metres.
        reach_m: f64,
    },
    /// A file could not be read or written.
    #[error("cannot access `{path}`: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A checkpoint is not a grasp-transfer part model, or is damaged.
    #[error("`{path}` is not a grasp-transfer part model: {reason}")]
    BadModelFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A part model could not be saved.
    #[error("cannot save the part model to `{path}`: {reason}")]
    SaveModel {
        /// The weights file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// Training would overwrite a checkpoint it must not (see `open_for_training`).
    #[error("`{dir}`: {problem}; nothing was written")]
    CheckpointInTheWay {
        /// The checkpoint folder.
        dir: PathBuf,
        /// What is in the way.
        problem: String,
    },
    /// A folder of the user's meshes or its demonstration is unusable
    /// ([`crate::user_data::UserDataError`] names the file and the field).
    #[error(transparent)]
    UserData(Box<crate::user_data::UserDataError>),
    /// A configuration or dataset value is out of range.
    #[error("invalid input: {0}")]
    Invalid(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Attaches a context string to candle errors.
pub(crate) trait TensorContext<T> {
    /// Wraps the error with `context`.
    fn ctx(self, context: &str) -> Result<T>;
}

impl<T> TensorContext<T> for candle_core::Result<T> {
    fn ctx(self, context: &str) -> Result<T> {
        self.map_err(|cause| Error::Tensor {
            context: context.to_string(),
            cause,
        })
    }
}
