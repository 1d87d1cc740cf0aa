//! SDF scenes with joint-space motions (the official `NFSMP_Shape` of real experiment 2;
//! spec `method-nfmp.md` §1.5, §2.3, §3, §6.2–6.3; issue 15 item 2).
//!
//! The scene is a signed distance field over 3-D points, sdf(x) = T(x + D_z(x)): a shared
//! template T (3 → 1, L = 8) warped by a generated low-frequency deformation D_z (3 → 3,
//! L = 2); the motion is the image model's joint-space field, q(t) = M_z(t) + q̄ (L = 8,
//! weights generated from z, the training set's mean joint values q̄ added as in
//! [`crate::TrainConfig::joint_offset`]). Training fits both on surface points (target 0) and
//! volume points (target 5 × the signed distance, clipped above at 1) with an L1 loss; a new
//! scene's code is the convex blend of the training codes that minimises the same L1 loss on
//! that scene's samples alone ([`fit_shape_code`]), and the motion field then gives its
//! trajectory. Points are in metres in the scene's frame; times as in [`crate::NfmpModel`].
//!
//! [`ShapeTrainConfig::official`] and [`ShapeInferConfig::default`] are the official values;
//! the reproduction trains with the code weight 1e4 and fits from the nearest training code
//! ([`nearest_code`], [`ShapeInferConfig::start_logit`]), measured in the crate README
//! (deviation 9).

use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::VarMap;
use nf_core::{
    Field, FusedAdam, HyperNetwork, HyperNetworkConfig, ParamGroup, RateSchedule, field,
    fused::mse, hypernetwork, seeded_var_builder,
};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::demo::Trajectory;
use crate::error::{Error, Result};
use crate::model::field_cfg;

/// One demonstration with an SDF scene: surface points (on the object), volume points with
/// their signed distances (negative inside, m), and the joint trajectory.
#[derive(Clone, Debug)]
pub struct ShapeDemo {
    /// Points on the surface (m).
    pub surface: Vec<[f64; 3]>,
    /// Points of the volume and their signed distance (m).
    pub volume: Vec<([f64; 3], f64)>,
    /// The joint trajectory.
    pub trajectory: Trajectory,
}

/// The shape of an SDF-scene model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapeConfig {
    /// Code size (128 official).
    pub latent_dim: usize,
    /// Field width (256 official).
    pub hidden: usize,
    /// Hypernetwork head width (64 official).
    pub hyper_hidden: usize,
    /// Bands of the SDF template (8).
    pub sdf_bands: usize,
    /// Bands of the deformation (2).
    pub deform_bands: usize,
    /// Bands of the motion field (8).
    pub motion_bands: usize,
    /// Joints.
    pub dof: usize,
    /// Training demonstrations (one code each).
    pub n_train: usize,
    /// First and last time stamp of the training trajectories.
    pub t_range: (f64, f64),
    /// Added to the motion field's output (the training set's mean joint values, rad).
    pub joint_offset: Vec<f64>,
}

/// Training settings (official values in [`ShapeTrainConfig::official`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeTrainConfig {
    /// Field width (256).
    pub hidden: usize,
    /// Code size (128).
    pub latent_dim: usize,
    /// Hypernetwork head width (64).
    pub hyper_hidden: usize,
    /// Epochs (1500), ⌊demos / batch⌋ steps each.
    pub epochs: usize,
    /// Demonstrations per step (1).
    pub batch_size: usize,
    /// Surface points per demonstration and step, with replacement (5000).
    pub surface_points: usize,
    /// Volume points per demonstration and step, with replacement (5000).
    pub volume_points: usize,
    /// Trajectory samples per demonstration and step (100).
    pub steps_per_demo: usize,
    /// Adam learning rate of the networks (1e-3).
    pub lr_networks: f64,
    /// Adam learning rate of the codes (1e-4).
    pub lr_embeddings: f64,
    /// Weight of the SDF L1 (3e4).
    pub w_sdf: f64,
    /// Weight of the motion MSE (1e5).
    pub w_motion: f64,
    /// Weight of mean(z²) (1e6).
    pub w_code: f64,
    /// Multiplier of the epoch in the coarse-to-fine schedule (1 official).
    pub c2f_scale: f64,
}

impl ShapeTrainConfig {
    /// The official values (spec §1.5, §3): 1500 epochs of batch 1, 5000 + 5000 SDF points
    /// and 100 trajectory samples per step, loss 3e4·L1(sdf) + 1e5·MSE(q) + 1e6·mean(z²)
    /// (the deformation's norm is computed but unused in the official notebook: no term).
    pub fn official() -> Self {
        Self {
            hidden: 256,
            latent_dim: 128,
            hyper_hidden: 64,
            epochs: 1500,
            batch_size: 1,
            surface_points: 5000,
            volume_points: 5000,
            steps_per_demo: 100,
            lr_networks: 1e-3,
            lr_embeddings: 1e-4,
            w_sdf: 3e4,
            w_motion: 1e5,
            w_code: 1e6,
            c2f_scale: 1.0,
        }
    }

    fn validate(&self) -> Result<()> {
        use crate::config::{MAX_HIDDEN, MAX_HYPER_HIDDEN, MAX_ITERATIONS, MAX_LATENT_DIM};
        use crate::config::{MAX_POINTS_PER_STEP as P, count, real};
        count("shape hidden width", self.hidden, 1, MAX_HIDDEN)?;
        count("shape latent size", self.latent_dim, 1, MAX_LATENT_DIM)?;
        count(
            "shape hypernetwork width",
            self.hyper_hidden,
            1,
            MAX_HYPER_HIDDEN,
        )?;
        count("shape epochs", self.epochs, 1, MAX_ITERATIONS)?;
        count("shape batch size", self.batch_size, 1, 1 << 16)?;
        count("shape surface points", self.surface_points, 1, P)?;
        count("shape volume points", self.volume_points, 0, P)?;
        count("shape steps per demonstration", self.steps_per_demo, 1, P)?;
        real("shape network learning rate", self.lr_networks, true)?;
        real("shape embedding learning rate", self.lr_embeddings, true)?;
        for (name, v) in [
            ("shape sdf weight", self.w_sdf),
            ("shape motion weight", self.w_motion),
            ("shape code weight", self.w_code),
            ("shape coarse-to-fine scale", self.c2f_scale),
        ] {
            real(name, v, false)?;
        }
        Ok(())
    }
}

/// A trained (or fresh) SDF-scene model.
pub struct ShapeModel {
    config: ShapeConfig,
    device: Device,
    _varmap: VarMap,
    template: Field,
    deform: Field,
    motion: Field,
    hyper_deform: HyperNetwork,
    hyper_motion: HyperNetwork,
    embeddings: Var,
    network_vars: Vec<Var>,
}

impl std::fmt::Debug for ShapeModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShapeModel")
            .field("config", &self.config)
            .finish()
    }
}

impl ShapeModel {
    /// A model with fresh weights from `rng` and every code zero.
    pub fn new(config: &ShapeConfig, rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        if config.latent_dim == 0 || config.hidden == 0 || config.n_train == 0 || config.dof == 0 {
            return Err(Error::ZeroSized {
                what: "shape model",
                settings: format!("{config:?}"),
            });
        }
        if !config.joint_offset.is_empty() && config.joint_offset.len() != config.dof {
            return Err(Error::JointOffsetLength {
                values: config.joint_offset.len(),
                dof: config.dof,
            });
        }
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, rng, DType::F32, device);
        let h = config.hidden;
        let template = field(&field_cfg(3, 1, config.sdf_bands, h), vb.pp("template"))?;
        let deform = field(&field_cfg(3, 3, config.deform_bands, h), vb.pp("deform"))?;
        let motion = field(
            &field_cfg(1, config.dof, config.motion_bands, h),
            vb.pp("motion"),
        )?;
        let hcfg = HyperNetworkConfig {
            latent_dim: config.latent_dim,
            hidden: vec![config.hyper_hidden; 3],
        };
        let hyper_deform =
            hypernetwork(&hcfg, &deform.config().layer_dims(), vb.pp("hyper_deform"))?;
        let hyper_motion =
            hypernetwork(&hcfg, &motion.config().layer_dims(), vb.pp("hyper_motion"))?;
        let emb = vb.get_with_hints(
            (config.n_train, config.latent_dim),
            "embeddings",
            candle_nn::Init::Const(0.0),
        )?;
        let embeddings = nf_core::var_of(&emb)?;
        let network_vars = crate::model::network_vars(&varmap);
        Ok(Self {
            config: config.clone(),
            device: device.clone(),
            _varmap: varmap,
            template,
            deform,
            motion,
            hyper_deform,
            hyper_motion,
            embeddings,
            network_vars,
        })
    }

    /// The shape.
    pub fn config(&self) -> &ShapeConfig {
        &self.config
    }

    /// The training codes `(n_train, latent)`.
    pub fn embeddings(&self) -> &Var {
        &self.embeddings
    }

    /// The coarse-to-fine α of the SDF, deformation and motion fields at (scaled) `epoch`.
    pub fn alphas_at(&self, epoch: f64) -> [f64; 3] {
        let c = &self.config;
        let main = RateSchedule::default();
        [
            main.alpha(epoch, c.sdf_bands),
            RateSchedule::deformation(c.sdf_bands, c.deform_bands).alpha(epoch, c.deform_bands),
            main.alpha(epoch, c.motion_bands),
        ]
    }

    /// Every band on.
    pub fn full_alphas(&self) -> [f64; 3] {
        let c = &self.config;
        [
            c.sdf_bands as f64,
            c.deform_bands as f64,
            c.motion_bands as f64,
        ]
    }

    /// The (scaled, clipped) SDF `(B, N, 1)` of codes `z` `(B, latent)` at points `x` `(B, N, 3)`.
    pub fn sdf(&self, z: &Tensor, x: &Tensor, a_s: f64, a_d: f64) -> Result<Tensor> {
        let params = self.hyper_deform.forward(z)?;
        let dx = self.deform.forward_generated(&params, x, a_d)?;
        Ok(self.template.forward(&x.add(&dx)?, a_s)?)
    }

    /// Joint values `(B, T, dof)` of codes `z` `(B, latent)` at centred times `t` `(B, T, 1)`.
    pub fn motion(&self, z: &Tensor, t: &Tensor, alpha: f64) -> Result<Tensor> {
        let params = self.hyper_motion.forward(z)?;
        let q = self.motion.forward_generated(&params, t, alpha)?;
        if self.config.joint_offset.is_empty() {
            return Ok(q);
        }
        let off: Vec<f32> = self.config.joint_offset.iter().map(|&v| v as f32).collect();
        let off = Tensor::from_vec(off, (1, 1, self.config.dof), &self.device)?;
        Ok(q.broadcast_add(&off)?)
    }

    /// The trajectory of `code` at the training trajectories' time stamps `t` (s).
    pub fn trajectory(&self, code: &[f32], t: &[f64]) -> Result<Trajectory> {
        let c = &self.config;
        let (t0, t1) = c.t_range;
        let tc: Vec<f32> = t
            .iter()
            .map(|&v| ((v - t0) / (t1 - t0).max(f64::MIN_POSITIVE) - 0.5) as f32)
            .collect();
        let z = Tensor::from_vec(code.to_vec(), (1, c.latent_dim), &self.device)?;
        let tt = Tensor::from_vec(tc, (1, t.len(), 1), &self.device)?;
        let [_, _, a_m] = self.full_alphas();
        let q = self.motion(&z, &tt, a_m)?.squeeze(0)?.to_vec2::<f32>()?;
        let flat: Vec<f64> = q.iter().flatten().map(|&v| v as f64).collect();
        Trajectory::new(t.to_vec(), flat, c.dof)
    }

    /// The SDF (m, unscaled: the field's value / 5) of `code` at `points`.
    pub fn sdf_at(&self, code: &[f32], points: &[[f64; 3]]) -> Result<Vec<f32>> {
        let c = &self.config;
        let z = Tensor::from_vec(code.to_vec(), (1, c.latent_dim), &self.device)?;
        let flat: Vec<f32> = points.iter().flatten().map(|&v| v as f32).collect();
        let x = Tensor::from_vec(flat, (1, points.len(), 3), &self.device)?;
        let [a_s, a_d, _] = self.full_alphas();
        let v = self
            .sdf(&z, &x, a_s, a_d)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(v.into_iter().map(|s| s / SDF_SCALE as f32).collect())
    }
}

/// The official scaling of the SDF targets: × 5, then clipped above at 1 (0.2 m).
pub const SDF_SCALE: f64 = 5.0;

/// The target of a volume point of signed distance `d` (m): min(5·d, 1).
pub fn sdf_target(d: f64) -> f32 {
    (SDF_SCALE * d).min(1.0) as f32
}

fn check_demos(demos: &[ShapeDemo]) -> Result<()> {
    let first = demos.first().ok_or(Error::EmptyTrainingSet)?;
    let (steps, dof) = (first.trajectory.steps(), first.trajectory.dof());
    for (i, d) in demos.iter().enumerate() {
        let bad = |m: String| Error::ShapeMismatch {
            what: "shape demonstration",
            expected: format!(
                "surface points, volume points and a {steps}-step trajectory of {dof} joints, finite"
            ),
            found: format!("demonstration {i}: {m}"),
        };
        if d.surface.is_empty() || d.volume.is_empty() {
            return Err(bad(format!(
                "{} surface and {} volume points",
                d.surface.len(),
                d.volume.len()
            )));
        }
        if d.trajectory.steps() != steps || d.trajectory.dof() != dof {
            return Err(bad(format!(
                "{} steps of {} joints",
                d.trajectory.steps(),
                d.trajectory.dof()
            )));
        }
        let finite = d.surface.iter().flatten().all(|v| v.is_finite())
            && d.volume
                .iter()
                .all(|(p, s)| s.is_finite() && p.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(bad("a point or distance that is not finite".into()));
        }
    }
    Ok(())
}

/// Random SDF samples of one demonstration: `s` surface points (target 0) then `v` volume
/// points (target [`sdf_target`]); points `(s + v) × 3` and targets.
fn sample_sdf(d: &ShapeDemo, s: usize, v: usize, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
    let mut pts = Vec::with_capacity((s + v) * 3);
    let mut tgt = Vec::with_capacity(s + v);
    for _ in 0..s {
        pts.extend(d.surface[rng.random_range(0..d.surface.len())].map(|x| x as f32));
    }
    tgt.extend(std::iter::repeat_n(0.0f32, s));
    for _ in 0..v {
        let (p, dist) = d.volume[rng.random_range(0..d.volume.len())];
        pts.extend(p.map(|x| x as f32));
        tgt.push(sdf_target(dist));
    }
    (pts, tgt)
}

/// What a shape-model training did.
#[derive(Clone, Debug, Serialize)]
pub struct ShapeTrainReport {
    /// Mean scaled losses per epoch: (total, sdf, motion).
    pub epochs: Vec<[f64; 3]>,
    /// Wall time (s).
    pub seconds: f64,
}

/// Trains a shape model on `demos`: each epoch visits every demonstration once in random
/// order, `batch_size` per step; loss w_sdf·L1(sdf) + w_motion·MSE(q) + w_code·mean(z²), Adam
/// at two learning rates.
pub fn train_shape(
    demos: &[ShapeDemo],
    cfg: &ShapeTrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<(ShapeModel, ShapeTrainReport)> {
    let start = std::time::Instant::now();
    cfg.validate()?;
    check_demos(demos)?;
    let first = &demos[0].trajectory;
    let t = first.t();
    let dof = first.dof();
    let mut offset = vec![0.0; dof];
    for d in demos {
        for row in d.trajectory.q().chunks_exact(dof) {
            for (o, v) in offset.iter_mut().zip(row) {
                *o += v / (demos.len() * first.steps()) as f64;
            }
        }
    }
    let mcfg = ShapeConfig {
        latent_dim: cfg.latent_dim,
        hidden: cfg.hidden,
        hyper_hidden: cfg.hyper_hidden,
        sdf_bands: 8,
        deform_bands: 2,
        motion_bands: 8,
        dof,
        n_train: demos.len(),
        t_range: (t[0], t[t.len() - 1]),
        joint_offset: offset,
    };
    let model = ShapeModel::new(&mcfg, rng, device)?;
    let times: Vec<Vec<f32>> = demos
        .iter()
        .map(|d| {
            let (t0, t1) = mcfg.t_range;
            d.trajectory
                .t()
                .iter()
                .map(|&v| ((v - t0) / (t1 - t0).max(f64::MIN_POSITIVE) - 0.5) as f32)
                .collect()
        })
        .collect();
    let mut opt = FusedAdam::new(vec![
        ParamGroup::new(model.network_vars.clone(), cfg.lr_networks),
        ParamGroup::new(vec![model.embeddings.clone()], cfg.lr_embeddings),
    ])?;
    let mut order: Vec<usize> = (0..demos.len()).collect();
    let batch = cfg.batch_size.clamp(1, demos.len());
    let mut report = ShapeTrainReport {
        epochs: Vec::with_capacity(cfg.epochs),
        seconds: 0.0,
    };
    for epoch in 0..cfg.epochs {
        let alphas = model.alphas_at(epoch as f64 * cfg.c2f_scale);
        order.shuffle(rng);
        let mut sums = [0.0f64; 3];
        let chunks = order.chunks_exact(batch).count().max(1);
        for idx in order.chunks_exact(batch) {
            let losses = shape_step(&model, idx, demos, &times, cfg, alphas, rng)?;
            let vals = [&losses[0], &losses[1], &losses[2]]
                .map(|t| t.to_scalar::<f32>().map(|v| v as f64));
            for (s, v) in sums.iter_mut().zip(vals) {
                *s += v?;
            }
            crate::error::finite(sums[0], "shape training", "epoch", epoch)?;
            opt.backward_step(&losses[0])?;
        }
        report.epochs.push(sums.map(|s| s / chunks as f64));
    }
    report.seconds = start.elapsed().as_secs_f64();
    Ok((model, report))
}

/// The losses (total, scaled SDF L1, scaled motion MSE) of one step on demonstrations `idx`.
fn shape_step(
    model: &ShapeModel,
    idx: &[usize],
    demos: &[ShapeDemo],
    times: &[Vec<f32>],
    cfg: &ShapeTrainConfig,
    [a_s, a_d, a_m]: [f64; 3],
    rng: &mut ChaCha8Rng,
) -> Result<[Tensor; 3]> {
    let dev = &model.device;
    let b = idx.len();
    let n = cfg.surface_points + cfg.volume_points;
    let dof = model.config.dof;
    let (mut pts, mut tgt) = (Vec::new(), Vec::new());
    let (mut ts, mut qs) = (Vec::new(), Vec::new());
    for &i in idx {
        let (p, t) = sample_sdf(&demos[i], cfg.surface_points, cfg.volume_points, rng);
        pts.extend(p);
        tgt.extend(t);
        let q = demos[i].trajectory.q();
        for _ in 0..cfg.steps_per_demo {
            let k = rng.random_range(0..times[i].len());
            ts.push(times[i][k]);
            qs.extend(q[k * dof..(k + 1) * dof].iter().map(|&v| v as f32));
        }
    }
    let ids = Tensor::from_vec(idx.iter().map(|&i| i as u32).collect::<Vec<_>>(), b, dev)?;
    let z = model.embeddings.as_tensor().index_select(&ids, 0)?;
    let x = Tensor::from_vec(pts, (b, n, 3), dev)?;
    let y = Tensor::from_vec(tgt, (b, n, 1), dev)?;
    let l_sdf = ((model.sdf(&z, &x, a_s, a_d)? - y)?.abs()?.mean_all()? * cfg.w_sdf)?;
    let t = Tensor::from_vec(ts, (b, cfg.steps_per_demo, 1), dev)?;
    let q = Tensor::from_vec(qs, (b, cfg.steps_per_demo, dof), dev)?;
    let l_motion = (mse(&model.motion(&z, &t, a_m)?, &q)? * cfg.w_motion)?;
    let l_code = (z.sqr()?.mean_all()? * cfg.w_code)?;
    let total = ((&l_sdf + &l_motion)? + l_code)?;
    Ok([total, l_sdf, l_motion])
}

/// Settings of the scene fit of a new SDF scene ([`fit_shape_code`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapeInferConfig {
    /// Adam steps on the logits (200).
    pub steps: usize,
    /// Adam learning rate (0.1).
    pub lr: f64,
    /// Surface points per step (5000).
    pub surface_points: usize,
    /// Volume points per step (5000).
    pub volume_points: usize,
    /// Coarse-to-fine replay: epoch = scale · step (5).
    pub c2f_scale: f64,
    /// Start logit of the training code nearest the scene (smallest [`scene_losses`]); 0 is
    /// the official uniform start (a deviation as the image model's
    /// [`crate::InferConfig::start_logit`], see the crate README).
    #[serde(default)]
    pub start_logit: f64,
}

impl ShapeInferConfig {
    fn validate(&self) -> Result<()> {
        use crate::config::{MAX_ITERATIONS, MAX_POINTS_PER_STEP as P, count, real};
        count("shape fit steps", self.steps, 0, MAX_ITERATIONS)?;
        count("shape fit surface points", self.surface_points, 1, P)?;
        count("shape fit volume points", self.volume_points, 0, P)?;
        real("shape fit learning rate", self.lr, true)?;
        real("shape fit coarse-to-fine scale", self.c2f_scale, false)?;
        real("shape fit start logit", self.start_logit, false)
    }
}

impl Default for ShapeInferConfig {
    /// The image model's official fit applied to the SDF loss (the official notebook has no
    /// novel-scene test; spec §6.3): 200 steps at lr 0.1, 5000 + 5000 points, replay × 5.
    fn default() -> Self {
        Self {
            steps: 200,
            lr: 0.1,
            surface_points: 5000,
            volume_points: 5000,
            c2f_scale: 5.0,
            start_logit: 0.0,
        }
    }
}

/// The convex weights softmax(a) of the training codes whose blend minimises the scaled L1
/// SDF loss on `scene`'s samples (from uniform weights, or [`ShapeInferConfig::start_logit`]
/// on the nearest code; Adam on the logits only); returns (weights, code).
/// `scene.trajectory` is not used.
pub fn fit_shape_code(
    model: &ShapeModel,
    scene: &ShapeDemo,
    cfg: &ShapeInferConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<f32>, Vec<f32>)> {
    cfg.validate()?;
    check_scene(scene)?;
    let dev = &model.device;
    let n_train = model.config.n_train;
    let mut start = vec![0.0f32; n_train];
    if cfg.start_logit != 0.0 {
        let (k, _) = nearest_code(model, scene)?;
        start[k] = cfg.start_logit as f32;
    }
    let logits = Var::from_tensor(&Tensor::from_vec(start, (1, n_train), dev)?)?;
    let e = model.embeddings.as_tensor().detach();
    let mut opt = FusedAdam::new(vec![ParamGroup::new(vec![logits.clone()], cfg.lr)])?;
    let n = cfg.surface_points + cfg.volume_points;
    for it in 0..cfg.steps {
        let [a_s, a_d, _] = model.alphas_at(cfg.c2f_scale * it as f64);
        let z = candle_nn::ops::softmax(logits.as_tensor(), D::Minus1)?.matmul(&e)?;
        let (p, t) = sample_sdf(scene, cfg.surface_points, cfg.volume_points, rng);
        let x = Tensor::from_vec(p, (1, n, 3), dev)?;
        let y = Tensor::from_vec(t, (1, n, 1), dev)?;
        let loss = ((model.sdf(&z, &x, a_s, a_d)? - y)?.abs()?.mean_all()? * 3e4)?;
        let v = loss.to_scalar::<f32>()?;
        crate::error::finite(v as f64, "shape scene fit", "step", it)?;
        opt.backward_step(&loss)?;
    }
    let w = candle_nn::ops::softmax(logits.as_tensor(), D::Minus1)?;
    let z = w.matmul(&e)?;
    Ok((w.to_vec2::<f32>()?.remove(0), z.to_vec2::<f32>()?.remove(0)))
}

fn check_scene(scene: &ShapeDemo) -> Result<()> {
    let finite = scene.surface.iter().flatten().all(|v| v.is_finite())
        && scene
            .volume
            .iter()
            .all(|(p, d)| d.is_finite() && p.iter().all(|v| v.is_finite()));
    if scene.surface.is_empty() || scene.volume.is_empty() || !finite {
        return Err(Error::ShapeMismatch {
            what: "shape scene",
            expected: "surface and volume points, finite".into(),
            found: format!(
                "{} surface and {} volume points{}",
                scene.surface.len(),
                scene.volume.len(),
                if finite { "" } else { ", one not finite" }
            ),
        });
    }
    Ok(())
}

/// The SDF loss of every training code on every sample of `scene` (all bands on): the mean
/// over its surface points (target 0) and volume points (target [`sdf_target`]) of the
/// absolute error of the scaled field, one value per training code.
pub fn scene_losses(model: &ShapeModel, scene: &ShapeDemo) -> Result<Vec<f64>> {
    check_scene(scene)?;
    let dev = &model.device;
    let mut pts: Vec<f32> = scene.surface.iter().flatten().map(|&v| v as f32).collect();
    let mut tgt = vec![0.0f32; scene.surface.len()];
    for (p, d) in &scene.volume {
        pts.extend(p.map(|v| v as f32));
        tgt.push(sdf_target(*d));
    }
    let n = tgt.len();
    let x = Tensor::from_vec(pts, (1, n, 3), dev)?;
    let y = Tensor::from_vec(tgt, (1, n, 1), dev)?;
    let [a_s, a_d, _] = model.full_alphas();
    let e = model.embeddings.as_tensor();
    (0..model.config.n_train)
        .map(|k| {
            let z = e.narrow(0, k, 1)?;
            let l = (model.sdf(&z, &x, a_s, a_d)? - &y)?.abs()?.mean_all()?;
            Ok(l.to_scalar::<f32>()? as f64)
        })
        .collect()
}

/// The training code with the smallest [`scene_losses`] on `scene`, and that loss: the
/// retrieval baseline (its demonstration's trajectory) and the start of [`fit_shape_code`].
pub fn nearest_code(model: &ShapeModel, scene: &ShapeDemo) -> Result<(usize, f64)> {
    let l = scene_losses(model, scene)?;
    Ok(l.iter()
        .copied()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, f64::NAN)))
}
