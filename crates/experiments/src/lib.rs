//! The evaluation protocols and benchmark generators of the workspace's reproductions, as a
//! library: a user can re-run an evaluation on their own model and get the results as data.
//!
//! - [`grasp`]: the grasp test-view protocol ([`grasp::ViewProtocol`], one for the dataset
//!   generator and the evaluation), the procedural grasp-transfer dataset, the evaluation of
//!   trained part models on held-out and other-category objects, and its report.
//! - [`nfmp`]: the two simulated NFMP benchmark tasks (reach-into-hole, between-walls), their
//!   Panda demonstrations (scenes ray-cast from boxes, Cartesian paths, IK), and the
//!   NFMP-versus-baselines report.
//! - [`thesis`]: the thesis' figures for the shared parts (spectral bias, coarse-to-fine
//!   alignment of an SE(2) auto-decoder).
//! - [`figure`]: the reports' figures: plots (plotters, SVG, their data as CSV) and pictures
//!   (PNG panels with captions in an SVG).
//!
//! The principal functions are [`grasp::run_and_report`] (evaluate trained part models, yours
//! or the reproduction's, and write the report), [`nfmp::reproduce`] and [`thesis::reproduce`]:
//! each takes the run's settings (a [`Reproduction`] or [`grasp::evaluate::EvalSettings`]) and
//! a progress callback, writes its report under the output folder and returns an [`Outcome`].
//! This crate parses no command lines, reads no environment and prints nothing: progress goes
//! through the callback, one line per call, and results are returned as `serde` data.

pub mod config;
mod error;
pub mod figure;
pub mod grasp;
pub mod nfmp;
pub mod thesis;

use std::path::PathBuf;

pub use error::{Error, Result};

/// How much compute a run may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Size {
    /// Seconds to a few minutes: proves the pipeline runs end to end (CI).
    Smoke,
    /// Minutes on 2 cores, with a documented accuracy cost.
    Quick,
    /// The papers' configurations (hours).
    Full,
}

/// The settings of one reproduction run.
#[derive(Clone, Debug)]
pub struct Reproduction {
    /// Size of the run.
    pub size: Size,
    /// Root of the outputs; each reproduction writes into its own sub-folder
    /// (`thesis/`, `grasp-transfer/`, `nfmp/`).
    pub out_root: PathBuf,
    /// Seed of every random choice.
    pub seed: u64,
    /// Size of grasp transfer's whole-object self-alignment experiment.
    pub alignment: Size,
    /// The code version recorded in the reports (e.g. a git commit); the caller finds it.
    pub commit: String,
    /// A user's TOML file read over the size's preset (`--config`), in the layout of the
    /// reproduction's preset file (`presets/thesis-<size>.toml`, `presets/nfmp-<size>.toml`,
    /// grasp-transfer's `presets/<size>.toml`); the report embeds it with the preset. `None`
    /// runs the preset.
    pub config: Option<PathBuf>,
}

/// What a reproduction reports when it finishes.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The Markdown report.
    pub report: PathBuf,
    /// One line for the summary table.
    pub summary: String,
    /// Every number of the run as data: the record also written beside the report
    /// (`results.json`, or `thesis.json` for the thesis), config, seed and commit included.
    pub results: serde_json::Value,
}

/// A progress callback: called with one human-readable line at a time.
pub type Progress<'a> = &'a mut dyn FnMut(&str);
