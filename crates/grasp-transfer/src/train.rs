//! Training of a part model (method spec §3–4): hypernetwork, latents and per-instance poses
//! optimised jointly with Adam; the ball of local samples is re-selected every epoch under each
//! instance's current pose.

use std::path::Path;
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use nalgebra::{Isometry3, Matrix3, Vector3};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use nf_core::AdamConfig;
use nf_core::ParamGroup;
use nf_core::{FusedAdam, HeadAdam};

use crate::config::{ModelConfig, TrainConfig};
use crate::dataset::{InstancePose, PartDataset};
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

/// One uninterrupted stretch of training: what one call of [`train`] added to a model.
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
    /// Label recorded in [`TrainingRun::label`] by the next call of [`train`]; not saved.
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
        let d = Normal::new(0.0, config.latent_init_std).map_err(|e| {
            Error::Invalid(format!("latent_init_std {}: {e}", config.latent_init_std))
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

/// Trains `model` on `dataset` until `model.train_config.epochs`, continuing from
/// `model.epochs_done` (a loaded checkpoint resumes where it stopped, with the optimiser state
/// it saved: the same updates as an uninterrupted run). Every epoch reports to
/// `progress`, which returns `false` to stop early (the model is then checkpointed and can be
/// resumed); every `checkpoint_every` epochs (and at the end or stop) the model is saved to
/// `checkpoint` if given.
pub fn train(
    model: &mut PartModel,
    dataset: &PartDataset,
    checkpoint: Option<&Path>,
    progress: &mut dyn FnMut(&EpochStats) -> bool,
) -> Result<()> {
    let cfg = model.train_config.clone();
    if dataset.instances.len() < cfg.instances {
        return Err(Error::Invalid(format!(
            "training needs {} instances but the dataset has {}",
            cfg.instances,
            dataset.instances.len()
        )));
    }
    if cfg.batch_size == 0 || cfg.batch_size > cfg.instances || cfg.samples_per_instance < 16 {
        return Err(Error::Invalid(format!(
            "batch size {} must be in 1..={} and samples per instance {} at least 16",
            cfg.batch_size, cfg.instances, cfg.samples_per_instance
        )));
    }
    if model.adam.is_none() {
        model.adam = Some(model.make_adam()?);
    }
    let device = model.latents.device().clone();
    let n = cfg.samples_per_instance;
    if model.epochs_done < cfg.epochs {
        model.runs.push(TrainingRun {
            first_epoch: model.epochs_done,
            epochs: 0,
            label: model.run_label.clone(),
        });
    }
    for epoch in model.epochs_done..cfg.epochs {
        let start = Instant::now();
        // One RNG per epoch, derived from the seed: a resumed run draws the same samples.
        let mut rng = ChaCha8Rng::seed_from_u64(
            cfg.seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(epoch as u64 + 1)),
        );
        let poses = model.poses()?;
        let mut order: Vec<usize> = (0..cfg.instances).collect();
        order.shuffle(&mut rng);
        let alpha = ModelConfig::schedule(cfg.epochs).alpha(epoch as f64, cfg.model.pe_bands);
        let mut sums = [0.0f64; 4];
        let mut steps = 0usize;
        for chunk in order.chunks_exact(cfg.batch_size) {
            let mut coords = Vec::with_capacity(chunk.len() * n * 3);
            let mut targets = Vec::with_capacity(chunk.len() * n);
            for &i in chunk {
                let b = dataset.sample(i, &poses[i], n, cfg.radius, &mut rng);
                coords.extend(b.coords);
                targets.extend(b.targets);
            }
            let b = chunk.len();
            let coords = Tensor::from_vec(coords, (b, n, 3), &device).ctx("coords")?;
            let targets = Tensor::from_vec(targets, (b, n), &device).ctx("targets")?;
            let idx: Vec<u32> = chunk.iter().map(|&i| i as u32).collect();
            let idx = Tensor::from_vec(idx, b, &device).ctx("idx")?;
            let (total, sdf, lat, tr) = model.step_loss(&idx, &coords, &targets, alpha)?;
            let grads = total.backward().ctx("backward")?;
            model
                .adam
                .as_mut()
                .unwrap_or_else(|| unreachable!("the optimiser was created above"))
                .rest
                .step(&grads)
                .ctx("adam step")?;
            for (s, t) in sums.iter_mut().zip([&total, &sdf, &lat, &tr]) {
                *s += t.to_scalar::<f32>().ctx("loss value")? as f64;
            }
            steps += 1;
        }
        let k = steps.max(1) as f64;
        let stats = EpochStats {
            epoch,
            loss: sums[0] / k,
            sdf: sums[1] / k,
            latent: sums[2] / k,
            translation: sums[3] / k,
            seconds: start.elapsed().as_secs_f64(),
        };
        if !stats.loss.is_finite() {
            return Err(Error::Invalid(format!(
                "training diverged at epoch {epoch}: loss {}",
                stats.loss
            )));
        }
        model.epochs_done = epoch + 1;
        model.history.push(stats.clone());
        if let Some(run) = model.runs.last_mut() {
            run.epochs += 1;
        }
        let go_on = progress(&stats);
        if let Some(path) = checkpoint {
            let every = cfg.checkpoint_every;
            if (every > 0 && model.epochs_done.is_multiple_of(every))
                || model.epochs_done == cfg.epochs
                || !go_on
            {
                crate::checkpoint::save(model, path)?;
            }
        }
        if !go_on {
            break;
        }
    }
    Ok(())
}

/// Mean absolute rotation angle (rad) of the instances' learned rigid poses relative to
/// instance 0: a measure of how much self-alignment moved the local surfaces.
pub fn pose_spread(model: &PartModel) -> Result<f64> {
    let poses = model.poses()?;
    let r0: Matrix3<f64> = poses[0].rotation;
    let mut s = 0.0;
    for p in &poses {
        let r = r0.transpose() * p.rotation;
        let c = ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
        s += c.acos();
    }
    Ok(s / poses.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn head_adam_steps_like_one_fused_adam_over_everything() {
        // Independent path: the same model stepped by one FusedAdam over all variables with
        // candle's gradients (no fused head op). Two steps, same data.
        let cfg = TrainConfig::smoke();
        let dev = Device::Cpu;
        let mut a = PartModel::new("a", &cfg, &dev).unwrap();
        let b = PartModel::new("b", &cfg, &dev).unwrap();
        a.adam = Some(a.make_adam().unwrap());
        let mut all = vec![ParamGroup::new(
            b.net.named_vars().into_iter().map(|(_, v)| v).collect(),
            cfg.lr_hyper,
        )];
        all.push(ParamGroup::new(vec![b.latents.clone()], cfg.lr_latent));
        all.push(ParamGroup::new(
            vec![b.twists.clone(), b.scales.clone()],
            cfg.lr_pose,
        ));
        let mut plain = FusedAdam::new(all).unwrap();
        let n = 64;
        let coords: Vec<f32> = (0..4 * n * 3)
            .map(|k| ((k as f32) * 0.37).sin() * 0.4)
            .collect();
        let targets: Vec<f32> = (0..4 * n)
            .map(|k| ((k as f32) * 0.11).cos() * 0.2)
            .collect();
        let coords = Tensor::from_vec(coords, (4, n, 3), &dev).unwrap();
        let targets = Tensor::from_vec(targets, (4, n), &dev).unwrap();
        let idx = Tensor::from_vec(vec![0u32, 1, 2, 3], 4, &dev).unwrap();
        for _ in 0..2 {
            let (la, ..) = a.step_loss(&idx, &coords, &targets, 5.0).unwrap();
            let ga = la.backward().unwrap();
            a.adam.as_mut().unwrap().rest.step(&ga).unwrap();
            let (lb, ..) = b.step_loss(&idx, &coords, &targets, 5.0).unwrap();
            plain.step(&lb.backward().unwrap()).unwrap();
            let (va, vb) = (
                la.to_scalar::<f32>().unwrap(),
                lb.to_scalar::<f32>().unwrap(),
            );
            assert!((va - vb).abs() <= 1e-5 * vb.abs(), "loss {va} vs {vb}");
        }
        let moved = |m: &PartModel| -> Vec<f32> {
            m.net
                .named_vars()
                .iter()
                .flat_map(|(_, v)| {
                    v.as_tensor()
                        .flatten_all()
                        .unwrap()
                        .to_vec1::<f32>()
                        .unwrap()
                })
                .collect()
        };
        let (wa, wb) = (moved(&a), moved(&b));
        let fresh = moved(&PartModel::new("c", &cfg, &dev).unwrap());
        let diff = wa
            .iter()
            .zip(&wb)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        let step = wb
            .iter()
            .zip(&fresh)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(step > 1e-4, "the weights did not move ({step})");
        assert!(
            diff < 1e-3 * step,
            "head adam {diff} apart, steps of {step}"
        );
    }
}
