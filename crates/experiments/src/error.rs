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
    /// A user's configuration file does not parse or does not fit the configuration, at a place.
    #[error("config `{origin}` line {line}, column {column} (`{text}`): {message}")]
    ConfigAt {
        /// The file (or a description of the text).
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The line's text, trimmed.
        text: String,
        /// What the TOML reader said.
        message: String,
    },
    /// A user's configuration file does not fit the configuration (no place known).
    #[error("config `{origin}`: {message}")]
    Config {
        /// The file (or a description of the text).
        origin: String,
        /// What the TOML reader said.
        message: String,
    },
    /// A preset could not be written as TOML (a bug: presets are plain data).
    #[error("writing the preset as toml: {0}")]
    PresetToToml(#[from] toml::ser::Error),
    /// A preset's text does not parse (a bug: presets are checked by the tests).
    #[error("the preset does not parse: {message}")]
    PresetParse {
        /// What the TOML reader said.
        message: String,
    },
    /// A figure of zero width or height was asked for.
    #[error("figure size {width}x{height} is empty")]
    FigureSize {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
    },
    /// plotters could not draw a figure.
    #[error("drawing the figure `{figure}`: {message}")]
    Figure {
        /// The figure's file stem.
        figure: String,
        /// plotters' message.
        message: String,
    },
    /// A figure's data could not be written as CSV.
    #[error("writing the data of the figure `{figure}` as csv: {message}")]
    Csv {
        /// The figure.
        figure: String,
        /// The csv crate's message.
        message: String,
    },
    /// A picture's bytes do not match its size.
    #[error("a {width}x{height} RGB picture needs {} bytes, got {bytes}", width * height * 3)]
    PictureSize {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
        /// Bytes given.
        bytes: usize,
    },
    /// A figure was asked for with nothing to draw.
    #[error("no {what} to draw")]
    NothingToDraw {
        /// What is missing ("scenes").
        what: &'static str,
    },
    /// An optimisation of an experiment produced a NaN or infinite loss.
    #[error("`{name}`: loss is {loss} at step {step}")]
    Diverged {
        /// The run (field or method name).
        name: String,
        /// The step.
        step: usize,
        /// The loss.
        loss: f64,
    },
    /// The linear fit of the task parameters is singular.
    #[error("singular task-parameter design: pivot {pivot} of {k} is {value:e}")]
    SingularDesign {
        /// The column.
        pivot: usize,
        /// Columns of the design.
        k: usize,
        /// The pivot's magnitude.
        value: f64,
    },
    /// A demonstration without the task parameters the experiment needs.
    #[error("demonstration `{demo}` has no task parameters")]
    MissingTaskParams {
        /// The demonstration's name.
        demo: String,
    },
    /// A distractor scene too full to place one more object by the placement rule.
    #[error(
        "{task} scene {params:?}: no place for distractor {} found in {tries} candidates",
        placed + 1
    )]
    DistractorPlacement {
        /// The task.
        task: String,
        /// The scene's task parameters.
        params: Vec<f64>,
        /// Objects already placed.
        placed: usize,
        /// Candidates drawn.
        tries: usize,
    },
    /// A procedural mesh without vertices.
    #[error("the procedural {category} mesh is empty")]
    EmptyMesh {
        /// The object's category.
        category: &'static str,
    },
    /// An object of this category has no part of this kind.
    #[error("a {category} has no {part} part")]
    NoSuchPart {
        /// The object's category.
        category: &'static str,
        /// The part asked for.
        part: &'static str,
    },
    /// A view protocol with no view or a negative shift or jitter.
    #[error(
        "invalid view protocol: {views} views, shift {max_shift_m} m, jitter {azimuth_jitter_rad} rad; needs at least one view and non-negative shift and jitter"
    )]
    ViewProtocol {
        /// Views per object.
        views: usize,
        /// Largest shift, metres.
        max_shift_m: f64,
        /// Azimuth jitter, radians.
        azimuth_jitter_rad: f64,
    },
    /// A rendered view sees nothing of the object.
    #[error("{name}: view {view} sees nothing of the object (writing `{dir}`)")]
    EmptyView {
        /// The object.
        name: String,
        /// Index of the view.
        view: usize,
        /// The folder being written.
        dir: PathBuf,
    },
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
    /// A part model's configuration names no training object to take the demonstration from.
    #[error("the {part} model has no training object to take the demonstration from")]
    NoDemonstration {
        /// The part.
        part: &'static str,
    },
    /// The whole-object baseline was asked for without its model.
    #[error("the whole-object baseline of the {part} part needs its model")]
    MissingWholeModel {
        /// The part.
        part: &'static str,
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
    /// An iso-surface grid of nf-core was refused.
    #[error(transparent)]
    Grid(#[from] nf_core::GridError),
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

/// [`Error::Diverged`] unless `loss` is finite.
pub(crate) fn finite_loss(name: &str, step: usize, loss: f64) -> Result<()> {
    if loss.is_finite() {
        Ok(())
    } else {
        Err(Error::Diverged {
            name: name.to_string(),
            step,
            loss,
        })
    }
}
