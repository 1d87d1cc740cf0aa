//! The crate's one error type: bad demonstration files, bad images, bad model files.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing demonstrations, scenes and models.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file or folder could not be read or written.
    #[error("{action} `{path}`: {source}")]
    Io {
        /// What was being done ("reading", "writing", "listing").
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A PNG could not be decoded.
    #[error("decoding png `{path}`: {message}")]
    PngDecode {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// A PNG header announces more pixels than a scene image may have.
    #[error(
        "`{path}` announces {width}x{height} pixels, more than the limit of {max_pixels} pixels for a scene image"
    )]
    ImageTooLarge {
        /// The file.
        path: PathBuf,
        /// Announced columns.
        width: u32,
        /// Announced rows.
        height: u32,
        /// The limit ([`crate::MAX_SCENE_PIXELS`]).
        max_pixels: u64,
    },
    /// A PNG could not be encoded.
    #[error("encoding png `{path}`: {message}")]
    PngEncode {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        message: String,
    },
    /// A PNG is not 8-bit RGB.
    #[error("`{path}` is {found}; scene images must be 8-bit RGB")]
    ImageFormat {
        /// The file.
        path: PathBuf,
        /// What the file holds (colour type and bit depth).
        found: String,
    },
    /// An image has another size than expected (the model's, or the other demonstrations').
    #[error("`{path}` is {width}x{height} pixels; expected {expected_width}x{expected_height}")]
    ImageSize {
        /// The file (or a description of the in-memory image).
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The expected width.
        expected_width: usize,
        /// The expected height.
        expected_height: usize,
    },
    /// A pixel buffer does not have width × height × 3 bytes.
    #[error("pixel buffer has {len} bytes; a {width}x{height} rgb image needs {expected}")]
    PixelBuffer {
        /// Bytes given.
        len: usize,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// A CSV file (trajectory, task parameters) is malformed, too large or unreadable: the
    /// workspace's file layer's error, naming the file and the line.
    #[error(transparent)]
    File(#[from] nf_io::Error),
    /// A trajectory file is unusable as a whole (too few rows or columns, time not increasing).
    #[error("`{path}`: {message}")]
    Trajectory {
        /// The file (or a description of the in-memory trajectory).
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A demonstration folder is incomplete or inconsistent with the others.
    #[error("demonstration `{path}`: {message}")]
    Demo {
        /// The demonstration folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A folder holds no demonstrations.
    #[error(
        "`{path}` holds no demonstrations (expected sub-folders with scene.png and trajectory.csv)"
    )]
    NoDemos {
        /// The folder.
        path: PathBuf,
    },
    /// A model file is not an NFMP model or does not match this build.
    #[error("model `{path}`: {message}")]
    Model {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Training would overwrite a model it must not (see `open_for_training`).
    #[error("`{dir}`: {problem}; nothing was written")]
    ModelInTheWay {
        /// The output folder.
        dir: PathBuf,
        /// What is in the way.
        problem: String,
    },
    /// Retrieval was given another number of training demonstrations than the model has codes.
    #[error("retrieval: {demos} training demonstrations for a model of {codes} codes")]
    RetrievalTrainingCount {
        /// Training demonstrations given.
        demos: usize,
        /// Codes of the model.
        codes: usize,
    },
    /// A model's joint names do not match its number of joints.
    #[error("{} joint names {names:?} for a model of {dof} joints", names.len())]
    JointNames {
        /// The names.
        names: Vec<String>,
        /// The model's joints.
        dof: usize,
    },
    /// A tensor operation failed.
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    /// A count of a configuration lies outside its range.
    #[error("{field} is {value}, expected {lo} to {hi}")]
    CountOutOfRange {
        /// The setting, in words ("training epochs").
        field: &'static str,
        /// Its value.
        value: usize,
        /// Smallest allowed.
        lo: usize,
        /// Largest allowed.
        hi: usize,
    },
    /// A real setting is NaN, infinite or below its bound.
    #[error("{field} is {value}, expected a finite number {bound}")]
    NotPositive {
        /// The setting, in words ("inference start logit").
        field: &'static str,
        /// Its value.
        value: f64,
        /// The bound it must meet (`> 0` or `>= 0`).
        bound: &'static str,
    },
    /// A share setting is NaN or outside [0, 1].
    #[error("{field} is {value}, expected a share in [0, 1]")]
    NotAShare {
        /// The setting, in words ("inference variance sampling share").
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The inference settings used by validation are refused.
    #[error("validation settings: {source}")]
    ValidationSettings {
        /// Why.
        #[source]
        source: Box<Error>,
    },
    /// A setting that sizes a network or a batch is zero.
    #[error("zero-sized {what} setting in {settings}")]
    ZeroSized {
        /// Which configuration ("model", "cnmp").
        what: &'static str,
        /// The whole configuration, debug-printed.
        settings: String,
    },
    /// The joint offset has another length than the joints.
    #[error("joint offset of {values} values for {dof} joints")]
    JointOffsetLength {
        /// Values given.
        values: usize,
        /// Joints of the model.
        dof: usize,
    },
    /// The joint offset holds a NaN or infinite value.
    #[error("joint offset is not finite: {offset:?}")]
    JointOffsetNotFinite {
        /// The offset.
        offset: Vec<f64>,
    },
    /// A baseline was fitted to no demonstrations.
    #[error("no demonstrations to fit")]
    EmptyTrainingSet,
    /// Task parameters of another length than the model was fitted with.
    #[error("{given} task parameters given; the model was fitted with {fitted}")]
    TaskParamCount {
        /// Parameters given.
        given: usize,
        /// Parameters of the fit.
        fitted: usize,
    },
    /// Tensors handed to the model do not have the shapes it needs.
    #[error("{what}: expected {expected}, found {found}")]
    ShapeMismatch {
        /// The operation and its argument.
        what: &'static str,
        /// The shape needed.
        expected: String,
        /// The shape given.
        found: String,
    },
    /// An optimisation produced a NaN or infinite loss.
    #[error("{stage} loss became {loss} at {unit} {step}")]
    Diverged {
        /// What was being optimised ("training", "cnmp", "scene").
        stage: &'static str,
        /// "epoch", "iteration" or "inference step".
        unit: &'static str,
        /// The epoch, iteration or step.
        step: usize,
        /// The loss.
        loss: f64,
    },
    /// ProMP's covariance is not positive definite.
    #[error("matrix not positive definite at pivot {pivot} ({value})")]
    NotPositiveDefinite {
        /// The pivot.
        pivot: usize,
        /// The value found there.
        value: f64,
    },
    /// ProMP was configured with no basis function.
    #[error("promp needs at least one basis function")]
    NoBasisFunctions,
    /// A CNMP layer has no bias (a bug in building the network).
    #[error("cnmp layer {layer} has no bias")]
    MissingBias {
        /// Index of the layer.
        layer: usize,
    },
    /// The scene images do not suit the CNN-conditioned CNMP.
    #[error(
        "cnn-cnmp needs square images whose size is a multiple of a power-of-two size of at least 8; got {width}x{height} for size {size}"
    )]
    CnnImageSize {
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// The CNN input size asked for.
        size: usize,
    },
}

/// `loss` when it is finite, else [`Error::Diverged`] at `step` (`unit`) of `stage`: the check
/// every optimisation loop makes before its Adam step.
pub(crate) fn finite(
    loss: f64,
    stage: &'static str,
    unit: &'static str,
    step: usize,
) -> Result<f64> {
    if loss.is_finite() {
        Ok(loss)
    } else {
        Err(Error::Diverged {
            stage,
            unit,
            step,
            loss,
        })
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn io(
    action: &'static str,
    path: &std::path::Path,
) -> impl FnOnce(std::io::Error) -> Error {
    let path = path.to_path_buf();
    move |source| Error::Io {
        action,
        path,
        source,
    }
}
