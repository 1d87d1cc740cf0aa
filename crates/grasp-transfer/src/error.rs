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
    /// A count of the transfer configuration lies outside its range.
    #[error("transfer {field} is {value}, expected {lo} to {hi}")]
    CountOutOfRange {
        /// The setting, in words.
        field: &'static str,
        /// Its value.
        value: usize,
        /// Smallest allowed.
        lo: usize,
        /// Largest allowed.
        hi: usize,
    },
    /// A real setting of the transfer configuration is NaN, infinite or below its bound.
    #[error("transfer {field} is {value}, expected a finite number {bound}")]
    NotPositive {
        /// The setting, in words.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The bound it must meet (`> 0` or `>= 0`).
        bound: &'static str,
    },
    /// A (smallest, largest) pair of the transfer configuration is not ordered or not inside
    /// the allowed interval.
    #[error("transfer {field} ({lo}, {hi}) {rule}")]
    RangeOutOfOrder {
        /// The setting, in words.
        field: &'static str,
        /// Its first (smallest) value.
        lo: f64,
        /// Its second (largest) value.
        hi: f64,
        /// What is wrong and what the pair must satisfy.
        rule: &'static str,
    },
    /// The transfer mesh level is NaN or infinite.
    #[error("transfer mesh level is {value}, expected a finite number")]
    MeshLevelNotFinite {
        /// The level.
        value: f64,
    },
    /// A transfer would fit more hypotheses or points at once than the limits allow.
    #[error(
        "{source_of} makes {hypotheses} hypotheses with {per_step} samples per step and {held} points held; the limits are {max_hypotheses} hypotheses, {max_per_step} samples per step and {max_held} points"
    )]
    TooManyHypotheses {
        /// Where the hypotheses come from ("the automatic search", "3 candidate frames").
        source_of: String,
        /// Hypotheses fitted together.
        hypotheses: usize,
        /// Samples drawn per optimiser step.
        per_step: usize,
        /// Points the hypotheses hold together.
        held: usize,
        /// [`crate::config::MAX_HYPOTHESES`].
        max_hypotheses: usize,
        /// [`crate::config::MAX_POINTS_PER_STEP`].
        max_per_step: usize,
        /// [`crate::config::MAX_HYPOTHESIS_POINTS`].
        max_held: usize,
    },
    /// The latent initialisation spread is not a valid standard deviation.
    #[error("latent_init_std is {value}, expected a finite number")]
    LatentInitStd {
        /// The value.
        value: f64,
    },
    /// The training configuration asks for more instances than the dataset holds.
    #[error("training needs {need} instances but the dataset has {have}")]
    NotEnoughInstances {
        /// Instances the configuration trains.
        need: usize,
        /// Instances in the dataset.
        have: usize,
    },
    /// The training batch does not fit the instances or has too few samples.
    #[error(
        "batch size {batch_size} must be in 1..={instances} and samples per instance {samples_per_instance} at least {min_samples}"
    )]
    BatchShape {
        /// Instances per batch.
        batch_size: usize,
        /// Instances trained.
        instances: usize,
        /// Samples per instance and batch.
        samples_per_instance: usize,
        /// The fewest samples per instance.
        min_samples: usize,
    },
    /// An optimisation produced a NaN or infinite loss.
    #[error("{stage} diverged at {unit} {step}: loss {loss}")]
    Diverged {
        /// What was being optimised ("training", "transfer").
        stage: &'static str,
        /// "epoch" or "step".
        unit: &'static str,
        /// The epoch or step.
        step: usize,
        /// The loss.
        loss: f64,
    },
    /// A part dataset holds no instances.
    #[error("part dataset has no instances")]
    EmptyDataset,
    /// A part-dataset instance has no surface or no SDF samples.
    #[error("instance {index} has {surface} surface and {sdf} sdf samples; both must be non-empty")]
    EmptyInstance {
        /// Index of the instance.
        index: usize,
        /// Surface samples.
        surface: usize,
        /// SDF samples.
        sdf: usize,
    },
    /// A part-dataset instance has another number of SDF values than points.
    #[error("instance {index} has {points} sdf points but {values} values")]
    SdfValueCount {
        /// Index of the instance.
        index: usize,
        /// SDF points.
        points: usize,
        /// SDF values.
        values: usize,
    },
    /// A part-dataset instance holds a NaN or infinite sample.
    #[error("instance {index} has non-finite samples")]
    NonFiniteSample {
        /// Index of the instance.
        index: usize,
    },
    /// Tensors or vectors handed to the model do not have the shapes it needs.
    #[error("{what}: expected {expected}, found {found}")]
    ShapeMismatch {
        /// The operation and its argument.
        what: &'static str,
        /// The shape needed.
        expected: String,
        /// The shape given.
        found: String,
    },
    /// A candidate frame has a NaN or infinite entry.
    #[error("candidate frame {index} is not finite")]
    NonFiniteCandidate {
        /// Index of the candidate.
        index: usize,
    },
    /// An object of this category has no part of this kind.
    #[error("a {category} has no {part} part")]
    NoSuchPart {
        /// The object's category.
        category: &'static str,
        /// The part asked for.
        part: &'static str,
    },
    /// Self-alignment got fewer than two instances.
    #[error("self-alignment needs at least 2 instances, got {got}")]
    TooFewInstances {
        /// Instances given.
        got: usize,
    },
    /// The hypernetwork's variable map is poisoned (a thread panicked while holding it).
    #[error("the hypernetwork's variable map is poisoned")]
    Poisoned,
    /// A geometric operation of `sdf-data` failed (sampling a mesh, a degenerate cloud, an
    /// empty distance tree).
    #[error("{context}: {source}")]
    Geometry {
        /// What was being done.
        context: &'static str,
        /// The sdf-data error.
        #[source]
        source: sdf_data::Error,
    },
    /// The local surface's grid or isosurface could not be built.
    #[error("{context}: {source}")]
    Grid {
        /// What was being done.
        context: &'static str,
        /// The nf-core error.
        #[source]
        source: nf_core::GridError,
    },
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
