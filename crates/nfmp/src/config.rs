//! Configurations: the model's shape ([`NfmpConfig`]), training ([`TrainConfig`]) and inference ([`InferConfig`]).
//!
//! Defaults are the official code's values (spec `method-nfmp.md` §2–4); the reduced CPU settings
//! are built by the caller (e.g. `cargo xtask reproduce-paper nfmp --quick`) and recorded beside their results.

use serde::{Deserialize, Serialize};

/// The model's architecture and the data shape it was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NfmpConfig {
    /// Embedding size (128).
    pub latent_dim: usize,
    /// Width of the 4 hidden layers of every field (256).
    pub hidden: usize,
    /// Width of the 3 hidden layers of every hypernetwork head (64).
    pub hyper_hidden: usize,
    /// Frequency bands of the scene template field (8).
    pub scene_bands: usize,
    /// Frequency bands of the deformation field (2).
    pub deform_bands: usize,
    /// Frequency bands of the motion field (8).
    pub motion_bands: usize,
    /// Joints of the trajectories.
    pub dof: usize,
    /// Scene image width (pixels).
    pub width: usize,
    /// Scene image height (pixels).
    pub height: usize,
    /// Number of training demonstrations (rows of the embedding table).
    pub n_train: usize,
    /// Time steps of the training trajectories (the default output resolution).
    pub steps: usize,
    /// First time stamp of the training trajectories (output time axis).
    pub t_start: f64,
    /// Last time stamp of the training trajectories (output time axis).
    pub t_end: f64,
    /// Per-joint offset (rad) added to the motion field's output: q(t) = M_z(t) + offset.
    /// Training sets it to the mean joint value of the training trajectories, so the field
    /// learns the variation around it instead of first having to move its generated biases by
    /// up to ~2.4 rad at lr 1e-3 (a deviation from the official code, which has no offset; see
    /// the crate README). Empty (the default, and older checkpoints) means no offset.
    #[serde(default)]
    pub joint_offset: Vec<f64>,
}

impl NfmpConfig {
    /// The official architecture (128-d codes, 256-wide fields, 64-wide heads, L = 8 / 2 / 8) for data of this shape.
    pub fn official(dof: usize, width: usize, height: usize, n_train: usize, steps: usize) -> Self {
        Self {
            latent_dim: 128,
            hidden: 256,
            hyper_hidden: 64,
            scene_bands: 8,
            deform_bands: 2,
            motion_bands: 8,
            dof,
            width,
            height,
            n_train,
            steps,
            t_start: 0.0,
            t_end: 1.0,
            joint_offset: Vec::new(),
        }
    }
}

/// The loss weights (spec §3.1, Sim column).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    /// × MSE of the RGB values (centred, value/255 − 0.5): 3e4.
    pub scene: f64,
    /// × MSE of the joint values (rad²): 1e5.
    pub motion: f64,
    /// × mean ‖Δx‖₂ of the deformation: 0.1.
    pub deformation: f64,
    /// × mean(z²) of the batch's codes: 1e6.
    pub code: f64,
}

impl Default for LossWeights {
    /// The official weights (`presets/official.toml`).
    fn default() -> Self {
        crate::presets::Preset::official().train.loss
    }
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Field width (256 official; smaller on CPU).
    pub hidden: usize,
    /// Embedding size (128).
    pub latent_dim: usize,
    /// Hypernetwork head width (64).
    pub hyper_hidden: usize,
    /// Epochs (1500 official).
    pub epochs: usize,
    /// Demonstrations per step (3 for 9 demos, 9 for 27: three steps per epoch); 0 means ⌈n/3⌉.
    pub batch_size: usize,
    /// Random pixels per scene per step, with replacement (8192 official).
    pub pixels_per_scene: usize,
    /// Trajectory samples per demonstration per step, with replacement (100 official).
    pub steps_per_demo: usize,
    /// Adam learning rate of every network, including the Lipschitz bounds (1e-3).
    pub lr_networks: f64,
    /// Adam learning rate of the embeddings (1e-4).
    pub lr_embeddings: f64,
    /// Loss weights.
    pub loss: LossWeights,
    /// Multiplier of the epoch in the coarse-to-fine schedule α = 2L·epoch·scale/1000 (1 official;
    /// `1500/epochs` replays the official schedule over a shorter run).
    pub c2f_scale: f64,
    /// Run validation (full inference on the training scenes, scored by the trajectory error) every this many epochs…
    pub validate_every: usize,
    /// …from this epoch on (1000 official: 1020, 1040, …, 1480); the final epoch is always validated.
    pub validate_after: usize,
    /// Inference settings used by validation.
    pub validation: InferConfig,
    /// Add the training set's mean joint values to the motion field's output
    /// ([`NfmpConfig::joint_offset`]; true by default, false is the official code).
    #[serde(default = "yes")]
    pub joint_offset: bool,
}

fn yes() -> bool {
    true
}

impl TrainConfig {
    /// The official settings (one restart; spec §3.2), except [`TrainConfig::joint_offset`],
    /// which is on (set it to false for the official motion field).
    pub fn official() -> Self {
        crate::presets::Preset::official().train
    }
}

/// Inference settings (spec §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InferConfig {
    /// Adam steps on the logits (200).
    pub steps: usize,
    /// Adam learning rate (0.1).
    pub lr: f64,
    /// Random pixels per scene per step (8192).
    pub pixels_per_scene: usize,
    /// Epoch multiplier replayed in the coarse-to-fine schedule: epoch = scale · step (5 official,
    /// so every band is on from step 100 of 200); use `1000/steps` for a shorter fit.
    pub c2f_scale: f64,
    /// Scenes fitted together per Adam step (40 official; memory bound).
    pub batch: usize,
    /// Output time steps of the trajectory (0: the training resolution).
    pub out_steps: usize,
    /// Start of the logits: 0 (official) starts every scene at uniform weights (the mean
    /// code); a value s > 0 first renders every training code with all bands on, and starts
    /// each scene's logits at s for the training code whose rendering is closest to the scene
    /// (full-image MSE) and 0 elsewhere. A deviation from the official code: with small objects
    /// that move farther than their size between training scenes, the photometric loss of a
    /// blend has no gradient towards a far-away match, and the uniform start converges to a
    /// wrong blend (see the crate README).
    #[serde(default)]
    pub start_logit: f64,
}

impl InferConfig {
    /// The official settings.
    pub fn official() -> Self {
        crate::presets::Preset::official().infer
    }
}
