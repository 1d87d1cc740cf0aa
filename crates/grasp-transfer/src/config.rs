//! Configurations: model size, training and transfer, each with the paper's `full()` values and
//! reduced `quick()` / `smoke()` presets for a 2-core CPU (method spec §9 cheat-sheet); the
//! numbers live in `presets/{smoke,quick,full}.toml` ([`crate::presets`]).

use serde::{Deserialize, Serialize};

use crate::presets::PresetName;

use crate::error::{Error, Result};

/// Most Adam steps of a transfer ([`TransferConfig::steps`]; paper: 100).
pub const MAX_TRANSFER_STEPS: usize = 100_000;
/// Most hypotheses one transfer fits together (paper: 32 per candidate; the full automatic
/// search: 256).
pub const MAX_HYPOTHESES: usize = 4096;
/// Most sample points of all hypotheses in one step (hypotheses × (surface + free-space
/// samples per step)): 2²¹, 8 × the full automatic search. Each costs a row of every hidden
/// layer's activations.
pub const MAX_POINTS_PER_STEP: usize = 1 << 21;
/// Most points the hypotheses hold together (hypotheses × (cloud points after subsampling +
/// free-space samples)): 2²⁶, 12 bytes each.
pub const MAX_HYPOTHESIS_POINTS: usize = 1 << 26;
/// Most cloud points kept, and most free-space samples ([`TransferConfig::max_points`],
/// [`TransferConfig::free_space_samples`]); their product (the brute-force unsigned distances)
/// is at most 10⁹.
pub const MAX_CLOUD_POINTS: usize = 1_000_000;
/// Finest marching-cubes grid of the local surface ([`TransferConfig::mesh_resolution`]).
pub const MAX_MESH_RESOLUTION: usize = 256;

/// `value` must lie in `lo..=hi`.
fn count(field: &'static str, value: usize, lo: usize, hi: usize) -> Result<()> {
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
fn real(field: &'static str, value: f64, strict: bool) -> Result<()> {
    if value.is_finite() && (value > 0.0 || (!strict && value == 0.0)) {
        Ok(())
    } else {
        Err(Error::NotPositive {
            field,
            value,
            bound: if strict { "> 0" } else { ">= 0" },
        })
    }
}

/// Shape of the part model (method spec §2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Width of the per-instance latent code (paper: 128).
    pub latent_dim: usize,
    /// Hidden width of the generated SDF MLP (paper: 256).
    pub hidden: usize,
    /// Number of hidden→hidden layers of the SDF MLP (paper: 3, i.e. 33→256→256→256→256→1).
    pub hidden_layers: usize,
    /// Hidden width of every hypernetwork head (paper: 256, two hidden layers).
    pub hyper_hidden: usize,
    /// Number of positional-encoding frequency bands L (paper: 5).
    pub pe_bands: usize,
}

impl ModelConfig {
    /// The paper's model: latent 128, SDF MLP 33→256→256→256→256→1, heads 128→256→256→numel, L = 5.
    pub fn full() -> Self {
        PresetName::Full.preset().train.model
    }

    /// A narrower model for CPU runs (same depth and encoding; width 64, latent 32).
    pub fn quick() -> Self {
        PresetName::Quick.preset().train.model
    }

    /// The smallest model that still has every part (CI).
    pub fn smoke() -> Self {
        PresetName::Smoke.preset().train.model
    }

    /// Input width of the SDF MLP: xyz plus 2·L·3 encoding features (33 for L = 5).
    pub fn input_dim(&self) -> usize {
        3 + 6 * self.pe_bands
    }
}

/// Training of one part model (method spec §4.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The model shape.
    pub model: ModelConfig,
    /// Number of training instances (paper: 64).
    pub instances: usize,
    /// Epochs (paper: 2000); the coarse-to-fine schedule is stretched over them.
    pub epochs: usize,
    /// Instances per step (paper: 16).
    pub batch_size: usize,
    /// Samples per instance per step (paper: 2000 = ½ surface, ¼ positive, ¼ negative).
    pub samples_per_instance: usize,
    /// Radius of the local ball in unit-sphere units (paper: 0.5).
    pub radius: f64,
    /// Adam learning rate of the hypernetwork (paper: 1e-4).
    pub lr_hyper: f64,
    /// Adam learning rate of the latent codes (paper: 1e-4).
    pub lr_latent: f64,
    /// Adam learning rate of the se(3) twists and per-axis scales (paper: 1e-3).
    pub lr_pose: f64,
    /// Whether poses and scales are learned (paper: yes for handle/rim, no for cuboid).
    pub learn_pose: bool,
    /// Whether the per-axis scales are learned with the poses (paper: yes for parts, no for
    /// the whole-object alignment, `affine=False`).
    #[serde(default = "yes")]
    pub learn_scale: bool,
    /// Weight of the clamped L1 SDF term (paper: 3000).
    pub w_sdf: f64,
    /// Weight of the mean squared latent (paper: 1e4).
    pub w_latent: f64,
    /// Standard deviation of the initial latent codes (paper: 0.01).
    pub latent_init_std: f64,
    /// Save a checkpoint every this many epochs (0: only at the end).
    pub checkpoint_every: usize,
    /// Seed of every random choice in training.
    pub seed: u64,
}

impl TrainConfig {
    /// The paper's configuration: 64 instances, 2000 epochs, batch 16, 2000 samples.
    pub fn full() -> Self {
        PresetName::Full.preset().train
    }

    /// A few minutes on 2 cores: 16 instances, 250 epochs of batch 8, 1000 samples, narrow model.
    /// Learning rates are raised ×5 (hypernetwork, latents) and ×3 (pose) because there are
    /// ~16× fewer steps than in the paper.
    pub fn quick() -> Self {
        PresetName::Quick.preset().train
    }

    /// Seconds: 4 instances, 30 epochs, smallest model (proves the pipeline runs, not accuracy).
    pub fn smoke() -> Self {
        PresetName::Smoke.preset().train
    }
}

fn yes() -> bool {
    true
}

fn normal_only() -> Vec<SearchApproach> {
    vec![SearchApproach::Normal]
}

/// An approach axis of the automatic search at a centre `c` of the cloud (the gripper
/// approaches along +x of its frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchApproach {
    /// Along the inward surface normal: the least-variance direction of the 24 nearest points,
    /// signed towards the cloud's centroid.
    Normal,
    /// Towards the cloud's centroid from `c`: the approach of a part that sticks out of the
    /// object (a handle's outermost point), where a thin part's local normal is unreliable.
    Centroid,
    /// Along the two other principal directions of the 24 nearest points, both signs each.
    Tangents,
}

fn support_range() -> (f64, f64) {
    (0.02, 0.5)
}

/// Transfer onto a point cloud (method spec §5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferConfig {
    /// Random similarity starts per base frame (paper: 16).
    pub restarts: usize,
    /// Adam steps (paper: 100).
    pub steps: usize,
    /// Adam learning rate on latent, pose and scale (paper: 1e-2).
    pub lr: f64,
    /// Standard deviation of the random start twists (paper: 0.2).
    pub init_twist_std: f64,
    /// Range of the random start scales (paper: 0.5 to 2).
    pub init_scale_range: (f64, f64),
    /// Free-space samples with unsigned-distance targets (paper: 2000).
    pub free_space_samples: usize,
    /// Enlargement of the normalised bounding box for free-space samples (paper: 0.3; not downwards).
    pub free_space_margin: f64,
    /// Observed points per hypothesis per step (paper: 500).
    pub surface_per_step: usize,
    /// Free-space points per hypothesis per step (paper: 500).
    pub free_per_step: usize,
    /// Radius of the local ball (paper: 0.5).
    pub radius: f64,
    /// Weight of the clamped L1 term (paper: 3000).
    pub w_sdf: f64,
    /// Weight of the mean squared latent (paper: 1e5).
    pub w_latent: f64,
    /// Weight of the scale prior (a − 1)² (paper: 250).
    pub w_scale: f64,
    /// Clouds with more points are randomly subsampled to this many (speed; not in the paper).
    pub max_points: usize,
    /// Fewest points accepted.
    pub min_points: usize,
    /// Plausible largest bounding-box side of the cloud in metres.
    pub extent_range_m: (f64, f64),
    /// Automatic candidate search (used when no candidate frame is given): candidate centres.
    pub search_centres: usize,
    /// Automatic candidate search: random orientations per centre.
    pub search_orientations: usize,
    /// Automatic candidate search: hypotheses kept after successive halving (then fitted to the end).
    pub search_keep: usize,
    /// Automatic candidate search: orient each centre's hypotheses by the cloud's normal there
    /// (approach = inward normal, `search_orientations` rolls about it) instead of uniformly
    /// random rotations.
    #[serde(default = "yes")]
    pub search_normal_aligned: bool,
    /// Automatic candidate search, normal-aligned: the approach axes tried at each centre, each
    /// with `search_orientations` rolls about it ([`SearchApproach`]; duplicates within 15° of
    /// an earlier one are dropped). Empty or absent: the inward normal alone.
    #[serde(default = "normal_only")]
    pub search_approach: Vec<SearchApproach>,
    /// Automatic candidate search: the plausible share of the (subsampled) cloud inside a
    /// hypothesis' local ball, `(min, max)`. Hypotheses outside are ranked after all others, in
    /// pruning and selection: a ball that grazes the cloud fits a few points perfectly, and one
    /// scaled up over the whole object is no local surface. `(0, 1)` turns it off.
    #[serde(default = "support_range")]
    pub search_support: (f64, f64),
    /// How many grasps to return (best first, after removing near-duplicates and collisions).
    pub top_k: usize,
    /// Whether grasps whose open gripper collides with the cloud are removed.
    pub filter_collisions: bool,
    /// Marching-cubes resolution of the reconstructed local surface (0: no mesh).
    pub mesh_resolution: usize,
    /// Level of the reconstructed local surface (official notebook: 0.035).
    pub mesh_level: f32,
    /// Seed of every random choice in transfer.
    pub seed: u64,
    /// Candidate frames (issue 16): hypotheses kept per candidate frame after successive
    /// halving (by the selection score) during the first `prune_share` of the steps; 0
    /// (official): every hypothesis is fitted to the end.
    #[serde(default)]
    pub candidate_keep: usize,
    /// Observed and free-space points per hypothesis and step while hypotheses are still
    /// being pruned (search or candidates), each; 0 (official): `surface_per_step` and
    /// `free_per_step` throughout.
    #[serde(default)]
    pub pruning_per_step: usize,
    /// Share of the steps over which successive halving prunes, evenly spaced (0.5 by default,
    /// the automatic search's value).
    #[serde(default = "half")]
    pub prune_share: f64,
    /// Automatic candidate search: fresh draws of `surface_per_step` + `free_per_step` points
    /// whose scores are averaged in the final selection (1 by default; candidate frames always
    /// get the official single pass).
    #[serde(default = "one")]
    pub search_selection_draws: usize,
}

fn one() -> usize {
    1
}

fn half() -> f64 {
    0.5
}

impl TransferConfig {
    /// Checks every value: counts positive and at most the documented limits
    /// ([`MAX_TRANSFER_STEPS`], [`MAX_HYPOTHESES`], [`MAX_POINTS_PER_STEP`], …), the learning
    /// rate, radius and start scales finite and > 0, weights finite and >= 0, ranges ordered.
    /// [`crate::transfer`] calls it before anything else, and checks the hypotheses of its
    /// candidates against the same limits.
    pub fn validate(&self) -> Result<()> {
        count("restarts", self.restarts, 1, MAX_HYPOTHESES)?;
        count("steps", self.steps, 1, MAX_TRANSFER_STEPS)?;
        count(
            "surface samples per step",
            self.surface_per_step,
            1,
            MAX_POINTS_PER_STEP,
        )?;
        count(
            "free-space samples per step",
            self.free_per_step,
            0,
            MAX_POINTS_PER_STEP,
        )?;
        count(
            "free-space samples",
            self.free_space_samples,
            1,
            MAX_CLOUD_POINTS,
        )?;
        count("cloud points kept", self.max_points, 1, MAX_CLOUD_POINTS)?;
        count(
            "cloud points kept × free-space samples",
            self.max_points.saturating_mul(self.free_space_samples),
            1,
            1_000_000_000,
        )?;
        count("fewest points", self.min_points, 1, usize::MAX)?;
        count("search centres", self.search_centres, 1, MAX_HYPOTHESES)?;
        count(
            "search orientations",
            self.search_orientations,
            1,
            MAX_HYPOTHESES,
        )?;
        count("search keep", self.search_keep, 1, MAX_HYPOTHESES)?;
        count("candidate keep", self.candidate_keep, 0, MAX_HYPOTHESES)?;
        count(
            "pruning samples per step",
            self.pruning_per_step,
            0,
            MAX_POINTS_PER_STEP,
        )?;
        real("prune share", self.prune_share, true)?;
        if self.prune_share > 1.0 {
            return Err(Error::PruneShare {
                value: self.prune_share,
            });
        }
        count("top k", self.top_k, 1, MAX_HYPOTHESES)?;
        count("search selection draws", self.search_selection_draws, 1, 64)?;
        count(
            "mesh resolution",
            self.mesh_resolution,
            0,
            MAX_MESH_RESOLUTION,
        )?;
        real("learning rate", self.lr, true)?;
        real("start twist deviation", self.init_twist_std, false)?;
        real("smallest start scale", self.init_scale_range.0, true)?;
        real("largest start scale", self.init_scale_range.1, true)?;
        if self.init_scale_range.0 > self.init_scale_range.1 {
            return Err(Error::RangeOutOfOrder {
                field: "start scales",
                lo: self.init_scale_range.0,
                hi: self.init_scale_range.1,
                rule: "are not ordered (smallest first)",
            });
        }
        real("free-space margin", self.free_space_margin, false)?;
        real("local ball radius", self.radius, true)?;
        real("sdf weight", self.w_sdf, false)?;
        real("latent weight", self.w_latent, false)?;
        real("scale weight", self.w_scale, false)?;
        real("smallest extent", self.extent_range_m.0, true)?;
        real("largest extent", self.extent_range_m.1, true)?;
        if self.extent_range_m.0 >= self.extent_range_m.1 {
            return Err(Error::RangeOutOfOrder {
                field: "extent range (m)",
                lo: self.extent_range_m.0,
                hi: self.extent_range_m.1,
                rule: "is empty (smallest first)",
            });
        }
        let (lo, hi) = self.search_support;
        if !(0.0..=1.0).contains(&lo) || !(0.0..=1.0).contains(&hi) || lo > hi {
            return Err(Error::RangeOutOfOrder {
                field: "search support",
                lo,
                hi,
                rule: "must be shares of the cloud, 0 <= min <= max <= 1",
            });
        }
        if !self.mesh_level.is_finite() {
            return Err(Error::MeshLevelNotFinite {
                value: f64::from(self.mesh_level),
            });
        }
        // The automatic search's hypotheses, and one candidate's.
        let auto = 2usize
            .saturating_mul(self.search_centres)
            .saturating_mul(self.search_orientations);
        self.check_hypotheses(auto, "the automatic search")?;
        self.check_hypotheses(2usize.saturating_mul(self.restarts), "one candidate frame")
    }

    /// Checks `hypotheses` fitted together against [`MAX_HYPOTHESES`],
    /// [`MAX_POINTS_PER_STEP`] and [`MAX_HYPOTHESIS_POINTS`]; `what` names where they come from.
    pub fn check_hypotheses(&self, hypotheses: usize, what: &str) -> Result<()> {
        let per_step = hypotheses.saturating_mul(self.surface_per_step + self.free_per_step);
        let held = hypotheses.saturating_mul(self.max_points + self.free_space_samples);
        if hypotheses > MAX_HYPOTHESES
            || per_step > MAX_POINTS_PER_STEP
            || held > MAX_HYPOTHESIS_POINTS
        {
            return Err(Error::TooManyHypotheses {
                source_of: what.to_string(),
                hypotheses,
                per_step,
                held,
                max_hypotheses: MAX_HYPOTHESES,
                max_per_step: MAX_POINTS_PER_STEP,
                max_held: MAX_HYPOTHESIS_POINTS,
            });
        }
        Ok(())
    }

    /// The paper's procedure: 16 restarts × 2 flips per candidate, 100 Adam steps at 1e-2.
    pub fn full() -> Self {
        PresetName::Full.preset().transfer
    }

    /// A cheaper fit for a 2-core CPU: 8 restarts per base frame (16 hypotheses per candidate),
    /// 80 steps, 200 + 200 points per hypothesis and step, a smaller automatic search.
    pub fn quick() -> Self {
        PresetName::Quick.preset().transfer
    }

    /// Seconds (CI): 4 restarts, 20 steps.
    pub fn smoke() -> Self {
        PresetName::Smoke.preset().transfer
    }

    /// A fast query on a candidate frame (issue 16), from the embedded
    /// `presets/fast-transfer.toml`: the official 32 hypotheses and model, pruned by successive
    /// halving with few points per step while pruning, fewer steps at a larger rate. Chosen by
    /// measurement (`cargo xtask bench tasks`, `docs/performance.md`).
    pub fn fast() -> Self {
        crate::presets::fast_transfer()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_presets_are_valid() {
        for c in [
            TransferConfig::full(),
            TransferConfig::quick(),
            TransferConfig::smoke(),
            TransferConfig::fast(),
        ] {
            c.validate().unwrap();
        }
    }

    fn refused(edit: impl Fn(&mut TransferConfig), needle: &str) {
        let mut c = TransferConfig::quick();
        edit(&mut c);
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains(needle), "{needle}: {msg}");
    }

    #[test]
    fn values_out_of_range_are_refused() {
        refused(|c| c.steps = 0, "steps is 0");
        refused(|c| c.steps = 100_000_000, "steps is 100000000");
        refused(|c| c.restarts = 0, "restarts is 0");
        refused(|c| c.restarts = 100_000, "restarts is 100000");
        refused(
            |c| c.restarts = 3000,
            "one candidate frame makes 6000 hypotheses",
        );
        refused(|c| c.surface_per_step = 0, "surface samples per step is 0");
        refused(|c| c.free_space_samples = 0, "free-space samples is 0");
        refused(
            |c| c.max_points = 10_000_000,
            "cloud points kept is 10000000",
        );
        refused(|c| c.search_centres = 1000, "automatic search makes 8000");
        refused(|c| c.mesh_resolution = 100_000, "mesh resolution is 100000");
        refused(|c| c.lr = 0.0, "learning rate is 0");
        refused(|c| c.lr = f64::NAN, "learning rate is NaN");
        refused(|c| c.radius = -0.5, "radius is -0.5");
        refused(|c| c.w_latent = f64::INFINITY, "latent weight is inf");
        refused(|c| c.init_scale_range = (2.0, 0.5), "not ordered");
        refused(
            |c| c.init_scale_range = (0.0, 2.0),
            "smallest start scale is 0",
        );
        refused(|c| c.extent_range_m = (1.0, 1.0), "extent range");
        refused(|c| c.search_support = (0.5, 2.0), "search support");
        refused(|c| c.mesh_level = f32::NAN, "mesh level");
        refused(|c| c.prune_share = 0.0, "prune share is 0");
        refused(|c| c.prune_share = 1.5, "prune share is 1.5");
        refused(|c| c.prune_share = f64::NAN, "prune share is NaN");
        refused(|c| c.candidate_keep = 100_000, "candidate keep is 100000");
    }
}
