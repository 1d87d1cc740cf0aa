//! The part model: the hypernetwork SDF of one local surface with every training instance's
//! latent, twist and scale, its loss, and its optimiser (trained in `train.rs`, saved and
//! loaded in `checkpoint.rs`; neither imports the other).

use candle_core::{Device, Tensor, Var};
use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use nf_core::AdamConfig;
use nf_core::ParamGroup;
use nf_core::{FusedAdam, HeadAdam};

use crate::config::TrainConfig;
use crate::dataset::InstancePose;
use crate::error::{Error, Result, TensorContext};
use crate::model::{FieldNet, f64_from_tensor, tensor_from_f64, to_canonical};

/// Losses of one epoch (means over its steps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Epoch index, 0-based.
    pub epoch: usize,
    /// Total loss.
    pub loss: f64,
    /// 3000 · clamped L1.
    pub sdf: f64,
    /// 1e4 · mean z².
    pub latent: f64,
    /// Translation hinge.
    pub translation: f64,
    /// Wall-clock seconds of the epoch.
    pub seconds: f64,
}

/// One uninterrupted stretch of training: what one call of [`train`](fn@crate::train) added to a model.
/// A model resumed from checkpoints lists every stretch, so a report can say which software
/// trained which epochs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingRun {
    /// First epoch it trained (0-based).
    pub first_epoch: usize,
    /// Epochs it finished (in a loaded checkpoint: up to that checkpoint).
    pub epochs: usize,
    /// [`PartModel::run_label`] at the time, e.g. the commit and thread count of the trainer.
    pub label: String,
}

/// The training optimiser: Adam over the spec's groups, the hypernetwork heads' last-layer
/// weights (98 % of the parameters) stepped inside the backward by nf-core's [`HeadAdam`]
/// (same update, same learning rate, no stored gradient), everything else by [`FusedAdam`].
/// Both states go into the checkpoint (`checkpoint.rs`).
pub(crate) struct Optimiser {
    pub(crate) rest: FusedAdam,
    pub(crate) heads: HeadAdam,
}

/// A trained (or training) part model: the hypernetwork, every instance's latent, twist and
/// scale, and the canonical grasp.
pub struct PartModel {
    /// Which part (`handle`, `rim`, `cuboid`, or a user name).
    pub name: String,
    /// The configuration it was trained with.
    pub train_config: TrainConfig,
    /// The field.
    pub net: FieldNet,
    /// Latent codes `(instances, latent_dim)`.
    pub latents: Var,
    /// se(3) twists ⟨ω, u⟩ `(instances, 6)`.
    pub twists: Var,
    /// Per-axis scales `(instances, 3)`.
    pub scales: Var,
    /// Epochs finished.
    pub epochs_done: usize,
    /// Loss history, one entry per finished epoch.
    pub history: Vec<EpochStats>,
    /// The stretches of training that produced it, oldest first (empty for a model loaded
    /// from a checkpoint written before they were recorded).
    pub runs: Vec<TrainingRun>,
    /// The epoch count whose coarse-to-fine schedule training follows, when it differs from
    /// `train_config.epochs`: set when a finished model's training is extended to more epochs
    /// (it keeps its first count's schedule, so that no band closes again); `None` otherwise.
    pub schedule_epochs: Option<usize>,
    /// Label recorded in [`TrainingRun::label`] by the next call of [`train`](fn@crate::train); not saved.
    /// Defaults to this crate's name and version; a caller that knows more (a commit) sets it.
    pub run_label: String,
    /// Optimiser state: present while and after training, and after loading a checkpoint that
    /// holds one (see `checkpoint.rs`); `None` for a fresh model or one loaded from a
    /// checkpoint without it (training then starts fresh moments).
    pub(crate) adam: Option<Optimiser>,
}

impl PartModel {
    /// A freshly initialised model for `config` (latents N(0, σ²), twists 0, scales 1).
    pub fn new(name: &str, config: &TrainConfig, device: &Device) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let net = FieldNet::new(&config.model, &mut rng, device)?;
        let d = Normal::new(0.0, config.latent_init_std).map_err(|_| Error::LatentInitStd {
            value: config.latent_init_std,
        })?;
        let n = config.instances;
        let z: Vec<f64> = (0..n * config.model.latent_dim)
            .map(|_| d.sample(&mut rng))
            .collect();
        let latents =
            Var::from_tensor(&tensor_from_f64(&z, &[n, config.model.latent_dim], device)?)
                .ctx("latents")?;
        let twists = Var::from_tensor(
            &Tensor::zeros((n, 6), candle_core::DType::F32, device).ctx("twists")?,
        )
        .ctx("twists")?;
        let scales =
            Var::from_tensor(&Tensor::ones((n, 3), candle_core::DType::F32, device).ctx("scales")?)
                .ctx("scales")?;
        Ok(Self {
            name: name.to_string(),
            train_config: config.clone(),
            net,
            latents,
            twists,
            scales,
            epochs_done: 0,
            history: Vec::new(),
            runs: Vec::new(),
            schedule_epochs: None,
            run_label: concat!("grasp-transfer ", env!("CARGO_PKG_VERSION")).to_string(),
            adam: None,
        })
    }

    /// Number of instances.
    pub fn num_instances(&self) -> usize {
        self.latents.dims()[0]
    }

    /// Current pose of every instance (part frame → canonical frame).
    pub fn poses(&self) -> Result<Vec<InstancePose>> {
        let xi = f64_from_tensor(self.twists.as_tensor())?;
        let a = f64_from_tensor(self.scales.as_tensor())?;
        Ok((0..self.num_instances())
            .map(|i| {
                let t = self.canonical_from_part_rigid_of(&xi[6 * i..6 * i + 6]);
                InstancePose {
                    rotation: *t.rotation.to_rotation_matrix().matrix(),
                    translation: t.translation.vector,
                    scale: Vector3::new(a[3 * i], a[3 * i + 1], a[3 * i + 2]),
                }
            })
            .collect())
    }

    fn canonical_from_part_rigid_of(&self, xi: &[f64]) -> Isometry3<f64> {
        lie::se3::exp(&nalgebra::Vector6::from_column_slice(&xi[..6]))
    }

    /// The demonstrated grasp in the canonical frame: `canonical_from_grasp = exp(ξ₀)`, instance
    /// 0's learned rigid pose without scale (method spec §2.1 NOTE, §5 step 1).
    pub fn canonical_from_grasp(&self) -> Result<Isometry3<f64>> {
        let xi = f64_from_tensor(&self.twists.as_tensor().narrow(0, 0, 1).ctx("twist 0")?)?;
        Ok(self.canonical_from_part_rigid_of(&xi))
    }

    /// Translation hinge `mean_i g(‖t_i‖)`, `g(d) = d` for `d < 0.5`, else `100 d`, over the
    /// instances `idx`.
    fn translation_hinge(&self, twists: &Tensor) -> Result<Tensor> {
        let (_, t) = lie::tensor::se3_exp_parts(twists).ctx("se3 exp")?;
        let d = (t.sqr().ctx("t2")?.sum(1).ctx("sum")? + 1e-12)
            .ctx("eps")?
            .sqrt()
            .ctx("sqrt")?;
        let far = d.ge(0.5).ctx("ge")?.to_dtype(d.dtype()).ctx("mask")?;
        let weight = ((far * 99.0).ctx("w")? + 1.0).ctx("w1")?;
        (d * weight).ctx("hinge")?.mean_all().ctx("hinge mean")
    }

    /// Loss of one step on instances `idx` with samples `coords` `(b, n, 3)` and `targets`
    /// `(b, n)`, mask parameter `alpha`. Returns (total, sdf, latent, translation).
    pub(crate) fn step_loss(
        &self,
        idx: &Tensor,
        coords: &Tensor,
        targets: &Tensor,
        alpha: f64,
    ) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
        let cfg = &self.train_config;
        let z = self.latents.as_tensor().index_select(idx, 0).ctx("z")?;
        let xi = self.twists.as_tensor().index_select(idx, 0).ctx("xi")?;
        let a = self.scales.as_tensor().index_select(idx, 0).ctx("a")?;
        let x = to_canonical(coords, &xi, &a)?;
        // With the optimiser's head Adam the backward of this loss steps the heads' last layers.
        let heads = self.adam.as_ref().map(|o| &o.heads);
        let f = self.net.sdf_training(&z, &x, alpha, heads)?;
        // mean |clamp₀.₅(f) − clamp₀.₅(s)| (spec §3), one fused op for f32 CPU tensors.
        let sdf = nf_core::fused::clamped_l1(&f, targets, 0.5).ctx("clamped l1")?;
        let sdf = (sdf * cfg.w_sdf).ctx("w_sdf")?;
        let lat = (z.sqr().ctx("z2")?.mean_all().ctx("zmean")? * cfg.w_latent).ctx("w_lat")?;
        let tr = self.translation_hinge(&xi)?;
        let total = ((&sdf + &lat).ctx("sum")? + &tr).ctx("sum")?;
        Ok((total, sdf, lat, tr))
    }

    /// Adam over the spec's groups (§4.1): hypernetwork `lr_hyper`, latents `lr_latent`,
    /// twists and scales `lr_pose` (only those that are learned).
    pub(crate) fn make_adam(&self) -> Result<Optimiser> {
        let cfg = &self.train_config;
        let heads = HeadAdam::new(self.net.hypernetwork(), AdamConfig::with_lr(cfg.lr_hyper))
            .ctx("head adam")?;
        let in_heads: std::collections::HashSet<_> =
            heads.vars().iter().map(|v| v.as_tensor().id()).collect();
        let hyper: Vec<Var> = self
            .net
            .named_vars()
            .into_iter()
            .map(|(_, v)| v)
            .filter(|v| !in_heads.contains(&v.as_tensor().id()))
            .collect();
        let mut groups = vec![
            ParamGroup::new(hyper, cfg.lr_hyper),
            ParamGroup::new(vec![self.latents.clone()], cfg.lr_latent),
        ];
        if cfg.learn_pose {
            let mut pose = vec![self.twists.clone()];
            if cfg.learn_scale {
                pose.push(self.scales.clone());
            }
            groups.push(ParamGroup::new(pose, cfg.lr_pose));
        }
        let rest = FusedAdam::new(groups).ctx("adam")?;
        Ok(Optimiser { rest, heads })
    }
}
