//! Configurations: the model's shape ([`NfmpConfig`]), training ([`TrainConfig`]) and inference ([`InferConfig`]).
//!
//! Defaults are the official code's values (spec `method-nfmp.md` §2–4); the reduced CPU settings
//! are built by the caller (e.g. `cargo xtask reproduce-paper nfmp --preset quick`) and recorded beside their results.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::SceneField;

/// Most iterations of any loop a configuration sets (training epochs, inference steps).
pub const MAX_ITERATIONS: usize = 1_000_000;
/// Most output time steps of a generated trajectory ([`InferConfig::out_steps`]; the
/// benchmarks' trajectories have 100).
pub const MAX_OUT_STEPS: usize = 10_000;
/// Most sampled points (pixels or time steps) in one step of training or inference, summed
/// over the scenes of the step: 2²¹, 6.4 × the official inference step (40 scenes × 8192
/// pixels). Each one costs a row of every hidden layer's activations.
pub const MAX_POINTS_PER_STEP: usize = 1 << 21;
/// Widest field ([`TrainConfig::hidden`]; official 256). The hypernetwork heads generate every
/// weight of a field, so their size grows with the square of this width.
pub const MAX_HIDDEN: usize = 512;
/// Widest hypernetwork head ([`TrainConfig::hyper_hidden`]; official 64).
pub const MAX_HYPER_HIDDEN: usize = 256;
/// Largest embedding ([`TrainConfig::latent_dim`]; official 128).
pub const MAX_LATENT_DIM: usize = 1024;

/// `value` must lie in `lo..=hi`.
pub(crate) fn count(field: &'static str, value: usize, lo: usize, hi: usize) -> Result<()> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(Error::CountOutOfRange {
            field,
            value,
            lo,
            hi,
        })
    }
}

/// `value` must be finite and > 0 (`strict`) or >= 0.
pub(crate) fn real(field: &'static str, value: f64, strict: bool) -> Result<()> {
    let ok = value.is_finite() && if strict { value > 0.0 } else { value >= 0.0 };
    if ok {
        Ok(())
    } else {
        Err(Error::NotPositive {
            field,
            value,
            bound: if strict { "> 0" } else { ">= 0" },
        })
    }
}

/// `value` must be a share: finite and in [0, 1].
fn share(field: &'static str, value: f64) -> Result<()> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(Error::NotAShare { field, value })
    }
}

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
    /// Names of the joints, one per output of the motion field (training copies them from the
    /// demonstrations' trajectory headers; inferred trajectories carry them). Empty (older
    /// checkpoints) means `q1`, …, `q<dof>`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub joint_names: Vec<String>,
    /// The scene field ([`SceneField`]: the official template and deformation, or an ablation
    /// of thesis Fig. 4.2). Absent (older checkpoints) means the default, which is not written.
    #[serde(default, skip_serializing_if = "SceneField::is_default")]
    pub scene_field: SceneField,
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
            joint_names: Vec::new(),
            scene_field: SceneField::TemplateDeformation,
        }
    }

    /// The joint names ([`NfmpConfig::joint_names`], or `q1`, …, `q<dof>` when empty).
    pub fn joint_names(&self) -> Vec<String> {
        if self.joint_names.is_empty() {
            crate::demo::default_joint_names(self.dof)
        } else {
            self.joint_names.clone()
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
    /// The scene field of the trained model ([`NfmpConfig::scene_field`]): the official
    /// template and deformation (the default, not written), or an ablation of thesis Fig. 4.2.
    #[serde(default, skip_serializing_if = "SceneField::is_default")]
    pub scene_field: SceneField,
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
    /// Weight (× [`LossWeights::motion`]) of the motion loss on blended codes: each step pairs
    /// every code of the batch with another one of it, z = w·z_i + (1 − w)·z_j with w ~ U(0, 1),
    /// and fits M_z to the same blend of the two trajectories, w·q_i + (1 − w)·q_j (at the
    /// step indices of demonstration i). 0, the default, is the official code (no term); a
    /// deviation that makes the motion between two codes follow their demonstrations' blend
    /// (issue 20: without it the motion field between codes is untrained).
    #[serde(default)]
    pub blend_motion: f64,
    /// Share λ ∈ [0, 1] of the scene pixels drawn in proportion to their colour variance
    /// across the training scenes (pixel i with p_i = (1 − λ)/N + λ·v_i/Σv), the rest
    /// uniformly. 0, the default, is the official uniform sampling. A deviation (issue 20):
    /// with a small object that moves between the scenes, uniform sampling spends almost every
    /// pixel on the background every scene shares, and the model learns slowly what tells the
    /// scenes apart.
    #[serde(default)]
    pub variance_sampling: f64,
    /// With [`TrainConfig::variance_sampling`] > 0, weight each drawn pixel's squared error by
    /// 1/(N·p_i), so that the scene loss stays an unbiased estimate of the official full-image
    /// MSE (only the variance of its estimate changes). False (the default): the plain mean
    /// over the draws, whose expectation is the MSE reweighted by N·p_i (a documented change of
    /// the loss: the pixels that differ between the scenes weigh more).
    #[serde(default)]
    pub variance_unbiased: bool,
    /// Weight of the anchor of the template: each step adds weight·mean‖D_{z_0}(x)‖² over the
    /// step's pixels x of its first scene, z_0 the code of the first demonstration, so the
    /// template on the image is that demonstration's scene and every other scene is a warp
    /// of it. 0, the default, is the official code (no term). A deviation (issue 20, measured
    /// on the user-style folder): unanchored, the template learns the object at every training
    /// position and the deformation only hides the copies a scene lacks, so blended codes
    /// cross-fade the copies instead of moving one. Measured there (`docs/experiments.md`,
    /// "The template anchor"): weight 1e3 brought NFMP below retrieval with one seed of three
    /// and broke the training scenes with another, so no preset turns it on.
    #[serde(default)]
    pub deform_anchor: f64,
}

fn yes() -> bool {
    true
}

impl TrainConfig {
    /// Checks every value: widths, epochs and sample counts positive and at most the documented
    /// limits ([`MAX_HIDDEN`], [`MAX_ITERATIONS`], [`MAX_POINTS_PER_STEP`], …), learning rates,
    /// loss weights and the schedule finite (rates > 0), and the validation's [`InferConfig`].
    /// [`crate::train`] calls it before anything else.
    pub fn validate(&self) -> Result<()> {
        count("training hidden width", self.hidden, 1, MAX_HIDDEN)?;
        count("training latent size", self.latent_dim, 1, MAX_LATENT_DIM)?;
        count(
            "training hypernetwork width",
            self.hyper_hidden,
            1,
            MAX_HYPER_HIDDEN,
        )?;
        count("training epochs", self.epochs, 1, MAX_ITERATIONS)?;
        count(
            "training batch size",
            self.batch_size,
            0,
            MAX_POINTS_PER_STEP,
        )?;
        count(
            "training pixels per scene",
            self.pixels_per_scene,
            1,
            MAX_POINTS_PER_STEP,
        )?;
        count(
            "training steps per demonstration",
            self.steps_per_demo,
            1,
            MAX_POINTS_PER_STEP,
        )?;
        let per_step = self.batch_size.max(1);
        count(
            "training pixels per step (batch size × pixels per scene)",
            per_step.saturating_mul(self.pixels_per_scene),
            1,
            MAX_POINTS_PER_STEP,
        )?;
        count(
            "training time steps per step (batch size × steps per demonstration)",
            per_step.saturating_mul(self.steps_per_demo),
            1,
            MAX_POINTS_PER_STEP,
        )?;
        real("training network learning rate", self.lr_networks, true)?;
        real("training embedding learning rate", self.lr_embeddings, true)?;
        real("scene loss weight", self.loss.scene, false)?;
        real("motion loss weight", self.loss.motion, false)?;
        real("deformation loss weight", self.loss.deformation, false)?;
        real("code loss weight", self.loss.code, false)?;
        real("training coarse-to-fine scale", self.c2f_scale, false)?;
        real("blended-code motion weight", self.blend_motion, false)?;
        real("deformation anchor weight", self.deform_anchor, false)?;
        share("training variance sampling share", self.variance_sampling)?;
        self.validation
            .validate()
            .map_err(|e| Error::ValidationSettings {
                source: Box::new(e),
            })
    }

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
    /// With a start logit s > 0, also consider every pair of training codes as a start (logits
    /// s on both, 0 elsewhere), and start each scene at whichever single code or pair renders
    /// closest to it (full-image MSE). False (the default) considers single codes only. A
    /// deviation (issue 20): an unseen scene between two training scenes is often explained
    /// best by a blend of both, which a start on one of them does not reach.
    #[serde(default)]
    pub start_pairs: bool,
    /// Pixels of the nearest-code start (with `start_logit` > 0): 0 (official) compares every
    /// training code's rendering with the scene on every pixel; n > 0 on one fixed random set
    /// of n pixels (the same for every code and scene), which costs n / (width·height) of it.
    #[serde(default)]
    pub start_pixels: usize,
    /// Adam steps after the `steps` ones, on `finish_pixels` pixels per scene, with every
    /// coarse-to-fine band on (0, official: none). A fast fit takes many cheap steps on few
    /// pixels and finishes with a few on many.
    #[serde(default)]
    pub finish_steps: usize,
    /// Random pixels per scene in each finishing step (0: `pixels_per_scene`).
    #[serde(default)]
    pub finish_pixels: usize,
    /// Share λ ∈ [0, 1] of the pixels of each fitting step drawn in proportion to their colour
    /// variance across the renderings of the training codes (all bands on), the rest uniformly
    /// (as [`TrainConfig::variance_sampling`], which uses the training images; inference has
    /// only the model). 0, the default, is the official uniform sampling.
    #[serde(default)]
    pub variance_sampling: f64,
    /// With [`InferConfig::variance_sampling`] > 0, weight each drawn pixel's squared error by
    /// 1/(N·p_i) (an unbiased estimate of the full-image MSE); false (the default) the plain
    /// mean over the draws (the MSE reweighted by N·p_i).
    #[serde(default)]
    pub variance_unbiased: bool,
    /// Restarts ranked by the scene loss (with a start logit > 0): 0 (the default) fits once
    /// from the nearest training code; k > 0 fits from each of the k training codes whose
    /// renderings are closest to the scene and keeps, of the k fitted blends and their k
    /// starts, the one with the smallest full-image scene loss (every pixel, all bands on,
    /// unweighted). A deviation (issue 20): the sampled, coarse-to-fine fit can end at a blend
    /// that renders worse than its start; k fits cost k times one.
    #[serde(default)]
    pub restarts: usize,
    /// Free codes (the ablation of thesis Fig. 4.3; issue 15 item 4): false (official) fits
    /// convex weights of the training codes; true fits each scene's code itself, unconstrained,
    /// from the convex fit's start (the nearest training code with `start_logit` > 0, else the
    /// mean code), with `steps`, `pixels_per_scene` and `c2f_scale` as the convex fit and Adam
    /// at [`InferConfig::free_code_lr`]; the convex fit's other options (pairs, restarts,
    /// variance sampling, stages) do not apply, and [`crate::Inference::weights`] is empty.
    #[serde(default)]
    pub free_code: bool,
    /// Adam learning rate of a free code (1e-3; the training codes learn at 1e-4).
    #[serde(default = "default_free_code_lr")]
    pub free_code_lr: f64,
    /// The cross-fade fit (issue 20): 0 (official) fits the weights by the photometric loss of
    /// the rendering of the blended code; b > 0 instead takes the convex weights w whose
    /// cross-fade of the training codes' renderings, Σ w_i R_i, is closest to the scene after
    /// both are blurred by a Gaussian of σ = b × the image width pixels (an exact convex
    /// quadratic program; no random pixels). A deviation: with objects that move farther than
    /// their size between training scenes, the rendering of a blend of codes is a cross-fade of
    /// the training scenes, and the sharp photometric loss prefers mixtures far in motion
    /// (crate README). Takes precedence over the start, pair, restart and staged options;
    /// [`InferConfig::crossfade_refine`] refines the result with the official fit. The
    /// reproduction uses 1/16 (4 px on 64 × 64 images).
    #[serde(default)]
    pub crossfade_blur: f64,
    /// With [`InferConfig::crossfade_blur`] > 0: false (the default) keeps the cross-fade
    /// weights; true starts the official fit (`steps`, `lr`, `pixels_per_scene`, `c2f_scale`)
    /// at their logits (weights below 1e-4 at ln 1e-4).
    #[serde(default)]
    pub crossfade_refine: bool,
}

fn default_free_code_lr() -> f64 {
    1e-3
}

impl InferConfig {
    /// Checks every value: steps, pixels and batch positive and at most [`MAX_ITERATIONS`] and
    /// [`MAX_POINTS_PER_STEP`] (pixels × batch), output steps at most [`MAX_OUT_STEPS`], the
    /// learning rate finite and > 0, the schedule and the start logit finite and >= 0.
    /// [`crate::infer`] and [`crate::infer_many`] call it before anything else.
    pub fn validate(&self) -> Result<()> {
        count("inference steps", self.steps, 1, MAX_ITERATIONS)?;
        count(
            "inference pixels per scene",
            self.pixels_per_scene,
            1,
            MAX_POINTS_PER_STEP,
        )?;
        count("inference batch", self.batch, 1, MAX_POINTS_PER_STEP)?;
        count(
            "inference pixels per step (batch × pixels per scene)",
            self.batch.saturating_mul(self.pixels_per_scene),
            1,
            MAX_POINTS_PER_STEP,
        )?;
        count("inference output steps", self.out_steps, 0, MAX_OUT_STEPS)?;
        count(
            "inference start pixels",
            self.start_pixels,
            0,
            MAX_POINTS_PER_STEP,
        )?;
        count(
            "inference finishing steps",
            self.finish_steps,
            0,
            MAX_ITERATIONS,
        )?;
        count(
            "inference finishing pixels per step (batch × finishing pixels)",
            self.batch.saturating_mul(self.finish_pixels),
            0,
            MAX_POINTS_PER_STEP,
        )?;
        count("inference restarts", self.restarts, 0, MAX_ITERATIONS)?;
        real("inference learning rate", self.lr, true)?;
        real("inference coarse-to-fine scale", self.c2f_scale, false)?;
        real("inference start logit", self.start_logit, false)?;
        real("inference free-code learning rate", self.free_code_lr, true)?;
        share(
            "inference cross-fade blur (a share of the image width)",
            self.crossfade_blur,
        )?;
        share("inference variance sampling share", self.variance_sampling)
    }

    /// The official settings.
    pub fn official() -> Self {
        crate::presets::Preset::official().infer
    }

    /// A fast query (issue 16), parsed from the embedded `presets/fast-infer.toml`: the
    /// official uniform start, 60 Adam steps on 512 pixels per scene with the coarse-to-fine
    /// schedule compressed into their first half, and 3 finishing steps on 4096 pixels with
    /// every band on. Chosen by measurement (`cargo xtask bench tasks`, `docs/performance.md`).
    pub fn fast() -> Self {
        crate::presets::fast_infer()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_official_and_reduced_settings_are_valid() {
        TrainConfig::official().validate().unwrap();
        InferConfig::official().validate().unwrap();
        InferConfig::fast().validate().unwrap();
    }

    fn refused_infer(edit: impl Fn(&mut InferConfig), needle: &str) {
        let mut c = InferConfig::official();
        edit(&mut c);
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains(needle), "{needle}: {msg}");
    }

    fn refused_train(edit: impl Fn(&mut TrainConfig), needle: &str) {
        let mut c = TrainConfig::official();
        edit(&mut c);
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains(needle), "{needle}: {msg}");
    }

    #[test]
    fn inference_settings_out_of_range_are_refused() {
        // The issue's `nfmp-infer --steps 100000000` (it aborted allocating the trajectory).
        refused_infer(|c| c.out_steps = 100_000_000, "output steps is 100000000");
        refused_infer(|c| c.steps = 0, "inference steps is 0");
        refused_infer(|c| c.steps = MAX_ITERATIONS + 1, "inference steps");
        refused_infer(|c| c.lr = 0.0, "learning rate is 0");
        refused_infer(|c| c.lr = f64::NAN, "learning rate is NaN");
        refused_infer(|c| c.lr = f64::INFINITY, "learning rate is inf");
        refused_infer(|c| c.pixels_per_scene = 0, "pixels per scene is 0");
        refused_infer(|c| c.batch = 0, "inference batch is 0");
        refused_infer(|c| c.pixels_per_scene = 1 << 20, "batch × pixels");
        refused_infer(|c| c.start_logit = -1.0, "start logit is -1");
        refused_infer(|c| c.c2f_scale = f64::NAN, "coarse-to-fine");
        refused_infer(|c| c.finish_pixels = 1 << 20, "finishing pixels");
        refused_infer(|c| c.start_pixels = 1 << 22, "start pixels is 4194304");
        refused_infer(
            |c| c.variance_sampling = 1.5,
            "inference variance sampling share is 1.5",
        );
        refused_infer(|c| c.variance_sampling = f64::NAN, "share is NaN");
        refused_infer(|c| c.crossfade_blur = -0.1, "image width) is -0.1");
        refused_infer(|c| c.crossfade_blur = f64::NAN, "image width) is NaN");
        refused_infer(|c| c.crossfade_blur = 2.0, "image width) is 2");
    }

    #[test]
    fn training_settings_out_of_range_are_refused() {
        refused_train(|c| c.epochs = 0, "training epochs is 0");
        refused_train(|c| c.epochs = usize::MAX, "training epochs");
        refused_train(|c| c.hidden = 0, "hidden width is 0");
        refused_train(|c| c.hidden = 100_000, "hidden width is 100000");
        refused_train(|c| c.hyper_hidden = 4096, "hypernetwork width");
        refused_train(|c| c.latent_dim = 0, "latent size is 0");
        refused_train(|c| c.pixels_per_scene = 0, "pixels per scene is 0");
        refused_train(|c| c.steps_per_demo = 0, "steps per demonstration is 0");
        refused_train(|c| c.batch_size = 1 << 20, "batch size × pixels");
        refused_train(|c| c.lr_networks = -1e-3, "network learning rate is -0.001");
        refused_train(
            |c| c.lr_embeddings = f64::NAN,
            "embedding learning rate is NaN",
        );
        refused_train(|c| c.loss.code = f64::INFINITY, "code loss weight");
        refused_train(|c| c.validation.steps = 0, "validation settings: ");
        refused_train(
            |c| c.blend_motion = -1.0,
            "blended-code motion weight is -1",
        );
        refused_train(
            |c| c.variance_sampling = -0.1,
            "training variance sampling share is -0.1",
        );
    }
}
