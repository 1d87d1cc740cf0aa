//! Training (spec §3): all networks and the codes jointly, on
//! 3e4·MSE(rgb) + 1e5·MSE(q) + 0.1·mean‖Δx‖₂ + 1e6·mean(z²) (batch codes only),
//! Adam (no weight decay) at 1e-3 for the networks (Lipschitz bounds included) and 1e-4 for the codes,
//! shuffled batches with drop-last, coarse-to-fine α = 2L·epoch/1000 (deformation: epoch × L/L₂).
//! Model selection as the official code: every k epochs after a given epoch, full inference on the
//! training scenes scored by the trajectory error; the best state is kept.

use candle_core::{D, Device, Tensor};
use nf_core::ParamGroup;
use nf_core::{FusedAdam, fused::mse};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::{NfmpConfig, TrainConfig};
use crate::data::{
    DemoData, PixelSampler, SceneData, draw_pixels, pixel_coords, sample_steps, scene_mse,
};
use crate::demo::{Demonstration, check_consistent};
use crate::error::{Result, finite};
use crate::infer::{alphas_at, fit_weights, generate};
use crate::metric::mean_joint_error_deg;
use crate::model::NfmpModel;

/// One logged epoch: the mean over its steps of each loss term (scaled as in the total).
#[derive(Clone, Debug, Serialize)]
pub struct EpochLog {
    /// Epoch index.
    pub epoch: usize,
    /// Total loss.
    pub total: f64,
    /// 3e4·MSE(rgb).
    pub scene: f64,
    /// 1e5·MSE(q).
    pub motion: f64,
    /// 0.1·mean‖Δx‖.
    pub deformation: f64,
    /// 1e6·mean(z²).
    pub code: f64,
    /// The blended-code motion term, 1e5·blend_motion·MSE(q) (0 when off).
    pub blend: f64,
    /// The template's anchor, deform_anchor·mean‖D_{z_0}(x)‖² (0 when off).
    pub anchor: f64,
}

/// What happened during training.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// Per-epoch losses.
    pub epochs: Vec<EpochLog>,
    /// (epoch, mean joint error in degrees of inference on the training scenes) at each validation.
    pub validations: Vec<(usize, f64)>,
    /// The epoch whose state was kept.
    pub best_epoch: usize,
    /// Its validation error (degrees).
    pub best_validation_deg: f64,
    /// Wall time (s).
    pub seconds: f64,
}

/// Progress events for the caller (the library prints nothing).
#[derive(Clone, Debug)]
pub enum Progress<'a> {
    /// An epoch finished.
    Epoch(&'a EpochLog),
    /// A validation finished: (epoch, error in degrees).
    Validation(usize, f64),
}

/// Trains an NFMP model on `demos` (scene images and trajectories; task parameters are ignored).
pub fn train(
    demos: &[Demonstration],
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<(NfmpModel, TrainReport)> {
    let trained = train_until(demos, cfg, rng, device, &mut |p| {
        progress(p);
        true
    })?;
    Ok(trained.expect("train_until stops early only when its progress callback returns false"))
}

/// The model's configuration for `demos` (checked consistent): the official one at their sizes,
/// with `cfg`'s widths, their time span, joint offsets and joint names.
fn model_config(demos: &[Demonstration], cfg: &TrainConfig) -> NfmpConfig {
    let first = &demos[0];
    let t0 = first.trajectory.t();
    let mut mcfg = NfmpConfig::official(
        first.trajectory.dof(),
        first.scene.width,
        first.scene.height,
        demos.len(),
        first.trajectory.steps(),
    );
    mcfg.hidden = cfg.hidden;
    mcfg.latent_dim = cfg.latent_dim;
    mcfg.hyper_hidden = cfg.hyper_hidden;
    mcfg.scene_field = cfg.scene_field;
    mcfg.t_start = t0[0];
    mcfg.t_end = t0[t0.len() - 1];
    if cfg.joint_offset {
        mcfg.joint_offset = joint_means(demos);
    }
    // Names other than the defaults `q1`, … are kept, so that inferred trajectories carry them.
    if first.trajectory.joint_names() != crate::demo::default_joint_names(mcfg.dof).as_slice() {
        mcfg.joint_names = first.trajectory.joint_names().to_vec();
    }
    mcfg
}

/// [`train`] that the caller can stop: `progress` returns whether to go on, and `false` stops
/// the run at the end of that epoch (or validation) with `Ok(None)`; nothing is returned or
/// written of the unfinished model (the caller's model folder, if any, is untouched).
/// With a callback that always returns `true` it is [`train`], draw for draw.
pub fn train_until(
    demos: &[Demonstration],
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
    device: &Device,
    progress: &mut dyn FnMut(Progress<'_>) -> bool,
) -> Result<Option<(NfmpModel, TrainReport)>> {
    let start = std::time::Instant::now();
    cfg.validate()?;
    check_consistent(demos, std::path::Path::new("<training set>"))?;
    let n = demos.len();
    let batch = if cfg.batch_size == 0 {
        n.div_ceil(3)
    } else {
        cfg.batch_size.min(n)
    };
    let mcfg = model_config(demos, cfg);
    let model = NfmpModel::new(&mcfg, rng, device)?;
    let data: Vec<DemoData> = demos
        .iter()
        .map(|d| DemoData::new(&d.scene, &d.trajectory))
        .collect();
    let coords = pixel_coords(mcfg.width, mcfg.height);
    let sampler = (cfg.variance_sampling > 0.0).then(|| {
        let images: Vec<&[[f32; 3]]> = data.iter().map(|d| d.scene.rgb.as_slice()).collect();
        PixelSampler::from_variance(&images, cfg.variance_sampling, cfg.variance_unbiased)
    });
    // torch Adam (β = (0.9, 0.999), ε = 1e-8, no weight decay), one group per learning rate.
    let mut opt = FusedAdam::new(vec![
        ParamGroup::new(model.network_vars(), cfg.lr_networks),
        ParamGroup::new(vec![model.embeddings().clone()], cfg.lr_embeddings),
    ])?;
    let w = cfg.loss;
    let mut order: Vec<usize> = (0..n).collect();
    let mut report = TrainReport {
        epochs: Vec::new(),
        validations: Vec::new(),
        best_epoch: 0,
        best_validation_deg: f64::INFINITY,
        seconds: 0.0,
    };
    let mut best = None;
    for epoch in 0..cfg.epochs {
        let (a_s, a_d, a_m) = alphas_at(&model, epoch as f64 * cfg.c2f_scale);
        order.shuffle(rng);
        let mut sums = [0.0f64; 7];
        let mut steps = 0;
        for idx in order.chunks_exact(batch) {
            let ds: Vec<&DemoData> = idx.iter().map(|&i| &data[i]).collect();
            let ss: Vec<&SceneData> = ds.iter().map(|d| &d.scene).collect();
            let (x, y, pw) = draw_pixels(
                &ss,
                &coords,
                cfg.pixels_per_scene,
                sampler.as_ref(),
                rng,
                device,
            )?;
            let (t, q) = sample_steps(&ds, mcfg.dof, cfg.steps_per_demo, rng, device)?;
            let ids = Tensor::from_vec(
                idx.iter().map(|&i| i as u32).collect::<Vec<_>>(),
                idx.len(),
                device,
            )?;
            let z = model.embeddings().as_tensor().index_select(&ids, 0)?;
            let (rgb, dx) = model.scene(&z, &x, a_s, a_d)?;
            let qh = model.motion(&z, &t, a_m)?;
            let l_scene = (scene_mse(&rgb, &y, pw.as_ref())? * w.scene)?;
            let l_motion = (mse(&qh, &q)? * w.motion)?;
            let l_def = ((dx.sqr()?.sum(D::Minus1)? + 1e-12)?.sqrt()?.mean_all()? * w.deformation)?;
            let l_code = (z.sqr()?.mean_all()? * w.code)?;
            let l_blend = if cfg.blend_motion > 0.0 && idx.len() > 1 {
                let (zb, tb, qb) = blended(&ds, &z, mcfg.dof, cfg.steps_per_demo, rng, device)?;
                let qbh = model.motion(&zb, &tb, a_m)?;
                (mse(&qbh, &qb)? * (w.motion * cfg.blend_motion))?
            } else {
                Tensor::zeros((), candle_core::DType::F32, device)?
            };
            let l_anchor = if cfg.deform_anchor > 0.0 {
                // D_{z_0} on this step's pixels of its first scene (any points of the image do).
                let z0 = model.embeddings().as_tensor().narrow(0, 0, 1)?;
                let d0 = model.deformation(&z0, &x.narrow(0, 0, 1)?, a_d)?;
                (d0.sqr()?.sum(D::Minus1)?.mean_all()? * cfg.deform_anchor)?
            } else {
                Tensor::zeros((), candle_core::DType::F32, device)?
            };
            let total =
                (((((&l_scene + &l_motion)? + &l_def)? + &l_code)? + &l_blend)? + &l_anchor)?;
            let vals = [
                &total, &l_scene, &l_motion, &l_def, &l_code, &l_blend, &l_anchor,
            ]
            .map(|t| t.to_scalar::<f32>().map(|v| v as f64));
            for (s, v) in sums.iter_mut().zip(vals) {
                *s += v?;
            }
            finite(sums[0], "training", "epoch", epoch)?;
            opt.backward_step(&total)?;
            steps += 1;
        }
        let k = steps.max(1) as f64;
        let log = EpochLog {
            epoch,
            total: sums[0] / k,
            scene: sums[1] / k,
            motion: sums[2] / k,
            deformation: sums[3] / k,
            code: sums[4] / k,
            blend: sums[5] / k,
            anchor: sums[6] / k,
        };
        if !progress(Progress::Epoch(&log)) {
            return Ok(None);
        }
        report.epochs.push(log);
        let last = epoch + 1 == cfg.epochs;
        let due = cfg.validate_every > 0
            && epoch + 1 > cfg.validate_after
            && (epoch + 1 - cfg.validate_after).is_multiple_of(cfg.validate_every);
        if due || last {
            let err = validate(&model, demos, &data, &coords, cfg, rng)?;
            if !progress(Progress::Validation(epoch, err)) {
                return Ok(None);
            }
            report.validations.push((epoch, err));
            if err < report.best_validation_deg {
                report.best_validation_deg = err;
                report.best_epoch = epoch;
                best = Some(model.snapshot()?);
            }
        }
    }
    if let Some(s) = best {
        model.restore(&s)?;
    }
    report.seconds = start.elapsed().as_secs_f64();
    Ok(Some((model, report)))
}

/// Blended codes of a batch and their targets: each code `k` of `z` `(B, latent)` paired with
/// another code `j ≠ k` of the batch, weight w ~ U(0, 1): codes w·z_k + (1 − w)·z_j `(B, latent)`,
/// times of demonstration k at `per_demo` random step indices `(B, T, 1)`, and the same blend
/// of both demonstrations' joints at those indices `(B, T, dof)`.
fn blended(
    ds: &[&DemoData],
    z: &Tensor,
    dof: usize,
    per_demo: usize,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<(Tensor, Tensor, Tensor)> {
    use rand::Rng;
    let b = ds.len();
    let partner: Vec<usize> = (0..b)
        .map(|k| (k + 1 + rng.random_range(0..b - 1)) % b)
        .collect();
    let ws: Vec<f32> = (0..b).map(|_| rng.random_range(0.0..1.0)).collect();
    let mut t = Vec::with_capacity(b * per_demo);
    let mut q = Vec::with_capacity(b * per_demo * dof);
    for k in 0..b {
        let (dk, dj, w) = (ds[k], ds[partner[k]], ws[k]);
        let steps = dk.t.len().min(dj.t.len());
        for _ in 0..per_demo {
            let i = rng.random_range(0..steps);
            t.push(dk.t[i]);
            let (a, c) = (&dk.q[i * dof..(i + 1) * dof], &dj.q[i * dof..(i + 1) * dof]);
            q.extend(a.iter().zip(c).map(|(a, c)| w * a + (1.0 - w) * c));
        }
    }
    let pid = Tensor::from_vec(
        partner.iter().map(|&j| j as u32).collect::<Vec<_>>(),
        b,
        device,
    )?;
    let wt = Tensor::from_vec(ws.clone(), (b, 1), device)?;
    let zb = (z.broadcast_mul(&wt)? + z.index_select(&pid, 0)?.broadcast_mul(&(1.0 - &wt)?)?)?;
    Ok((
        zb,
        Tensor::from_vec(t, (b, per_demo, 1), device)?,
        Tensor::from_vec(q, (b, per_demo, dof), device)?,
    ))
}

/// Mean of every joint over all steps of all demonstrations (rad).
fn joint_means(demos: &[Demonstration]) -> Vec<f64> {
    let dof = demos[0].trajectory.dof();
    let mut sum = vec![0.0; dof];
    let mut count = 0usize;
    for d in demos {
        for row in d.trajectory.q().chunks_exact(dof) {
            for (s, v) in sum.iter_mut().zip(row) {
                *s += v;
            }
            count += 1;
        }
    }
    sum.into_iter().map(|s| s / count.max(1) as f64).collect()
}

/// Full inference on the training scenes; mean trajectory error (degrees).
fn validate(
    model: &NfmpModel,
    demos: &[Demonstration],
    data: &[DemoData],
    coords: &[[f32; 2]],
    cfg: &TrainConfig,
    rng: &mut ChaCha8Rng,
) -> Result<f64> {
    let mut errs = Vec::with_capacity(demos.len());
    let vcfg = &cfg.validation;
    for (chunk_d, chunk_s) in demos
        .chunks(vcfg.batch.max(1))
        .zip(data.chunks(vcfg.batch.max(1)))
    {
        let ss: Vec<&SceneData> = chunk_s.iter().map(|d| &d.scene).collect();
        let (w, _) = fit_weights(model, &ss, coords, vcfg, rng)?;
        let z = w.matmul(&model.embeddings().as_tensor().detach())?;
        let trajs = generate(model, &z, model.config().steps)?;
        for (tr, d) in trajs.iter().zip(chunk_d) {
            errs.push(mean_joint_error_deg(tr, &d.trajectory)?);
        }
    }
    Ok(errs.iter().sum::<f64>() / errs.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn blended_targets_are_the_same_blend_as_the_codes() {
        // Two demonstrations with constant joints 0 and 1 (two joints each), codes (1, 0) and
        // (0, 1): a blend w·z_0 + (1 − w)·z_1 = (w, 1 − w) must have target joints w·0 + (1 − w)·1
        // for the first code, and the second (partner: the first) w′·1 + (1 − w′)·0.
        let dev = Device::Cpu;
        let mk = |v: f32| DemoData {
            scene: SceneData { rgb: vec![] },
            t: vec![-0.5, 0.0, 0.5],
            q: vec![v; 6],
        };
        let (a, b) = (mk(0.0), mk(1.0));
        let z = Tensor::from_vec(vec![1f32, 0.0, 0.0, 1.0], (2, 2), &dev).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (zb, t, q) = blended(&[&a, &b], &z, 2, 4, &mut rng, &dev).unwrap();
        let zb = zb.to_vec2::<f32>().unwrap();
        let q = q.to_vec3::<f32>().unwrap();
        assert_eq!(t.dims(), &[2, 4, 1]);
        for step in &q[0] {
            for v in step {
                assert!((v - zb[0][1]).abs() < 1e-6, "{v} vs {:?}", zb[0]);
            }
        }
        // The second code's blend is w′·z_1 + (1 − w′)·z_0 = (1 − w′, w′), its target w′·1.
        for step in &q[1] {
            for v in step {
                assert!((v - zb[1][1]).abs() < 1e-6, "{v} vs {:?}", zb[1]);
            }
        }
        // The blend is convex: both weights in [0, 1], summing to 1.
        for row in &zb {
            assert!(
                (row[0] + row[1] - 1.0).abs() < 1e-6
                    && row.iter().all(|&w| (0.0..=1.0).contains(&w))
            );
        }
    }
}
