//! Training of a part model (method spec §3–4): hypernetwork, latents and per-instance poses
//! optimised jointly with Adam; the ball of local samples is re-selected every epoch under each
//! instance's current pose.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use candle_core::Tensor;
use nalgebra::Matrix3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use nf_core::checkpoint::CommitStep;

use crate::config::ModelConfig;
use crate::dataset::PartDataset;
use crate::error::{Error, Result, TensorContext};
use crate::part_model::{EpochStats, PartModel, TrainingRun};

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
    train_with_faults(model, dataset, checkpoint, progress, &mut |_| {
        ControlFlow::Continue(())
    })
}

/// [`train`] with a fault hook on every checkpoint commit, for tests of crashes: `faults` is
/// called after each [`CommitStep`] of each save, and `Break` stops the save there as a
/// `kill -9` would (training then returns the save's error).
pub fn train_with_faults(
    model: &mut PartModel,
    dataset: &PartDataset,
    checkpoint: Option<&Path>,
    progress: &mut dyn FnMut(&EpochStats) -> bool,
    faults: &mut dyn FnMut(CommitStep) -> ControlFlow<()>,
) -> Result<()> {
    let cfg = model.train_config.clone();
    if dataset.instances.len() < cfg.instances {
        return Err(Error::NotEnoughInstances {
            need: cfg.instances,
            have: dataset.instances.len(),
        });
    }
    if cfg.batch_size == 0 || cfg.batch_size > cfg.instances || cfg.samples_per_instance < 16 {
        return Err(Error::BatchShape {
            batch_size: cfg.batch_size,
            instances: cfg.instances,
            samples_per_instance: cfg.samples_per_instance,
            min_samples: 16,
        });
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
        // A model whose training was extended past its first epoch count keeps that count's
        // schedule (all bands open at half of it), so no band closes again.
        let schedule_epochs = model.schedule_epochs.unwrap_or(cfg.epochs);
        let alpha = ModelConfig::schedule(schedule_epochs).alpha(epoch as f64, cfg.model.pe_bands);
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
            return Err(Error::Diverged {
                stage: "training",
                unit: "epoch",
                step: epoch,
                loss: stats.loss,
            });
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
                crate::checkpoint::save_with_faults(model, path, faults)?;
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
    use crate::config::TrainConfig;
    use candle_core::Device;
    use nf_core::FusedAdam;
    use nf_core::ParamGroup;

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
