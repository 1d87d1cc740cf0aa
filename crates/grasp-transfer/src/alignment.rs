//! The self-alignment experiment of the official work (spec §4.3, §6 "Object Pose Alignment"):
//! whole objects of one category, each moved by a random SE(3) perturbation, train one model
//! whose per-instance poses undo the perturbations; the Chamfer distance to the clean objects
//! is measured before and after applying the learned poses.
//!
//! Chamfer distance (DeepSDF style, as the official evaluation): mean squared nearest-neighbour
//! distance a→b plus b→a, here in unit-sphere units on `chamfer_points` surface samples each.
//! The learned poses align the instances to a common canonical frame, which differs from the
//! clean frame by one common transform; it is removed with instance 0's known perturbation
//! (`clean_from_canonical = (P₀ D₀)⁻¹`), and instance 0 is left out of the averages.
//! Quirk 3 fixed: only computed entries are averaged.

use std::time::Instant;

use candle_core::Device;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdf_data::{Category, CloudDistance};

use crate::config::TrainConfig;
use crate::dataset::PartDataset;
use crate::error::{Error, Result};
use crate::part_model::{EpochStats, PartModel};
use crate::parts::{PoolConfig, perturbed_object_instance};
use crate::train::train;

/// Settings of one self-alignment run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlignmentConfig {
    /// Training (paper: 64 objects, latent 256, 2000 epochs, batch 4, 8000 samples, no scale).
    pub train: TrainConfig,
    /// Largest rotation of the perturbation, degrees.
    pub max_angle_deg: f64,
    /// Largest shift of the perturbation, unit-sphere units.
    pub max_shift: f64,
    /// Sample pools per object.
    pub pools: PoolConfig,
    /// Surface points per side of the Chamfer distance (paper: 30 000).
    pub chamfer_points: usize,
}

impl AlignmentConfig {
    /// The paper's whole-object run (spec §4.3): 64 objects, latent 256, 2000 epochs, batch 4
    /// (16 steps per epoch), 8000 samples per object, latent learning rate 1e-3, Chamfer on
    /// 30 000 points a side. About 3 h per run on 2 cores (`docs/experiments.md`).
    pub fn full() -> Self {
        crate::presets::PresetName::Full.preset().alignment
    }

    /// Seconds per run: 6 objects, 100 epochs of the quick model.
    pub fn quick() -> Self {
        crate::presets::PresetName::Quick.preset().alignment
    }

    /// The pipeline only (CI): 3 objects, the smoke model. Too short to align anything.
    pub fn smoke() -> Self {
        crate::presets::PresetName::Smoke.preset().alignment
    }

    /// Whole-object settings on top of a part-training preset: ball radius 1.5 (the whole
    /// object), poses learned, scales not, latent ×2.
    pub fn from_preset(mut train: TrainConfig, pools: PoolConfig, chamfer_points: usize) -> Self {
        train.radius = 1.5;
        train.learn_pose = true;
        train.learn_scale = false;
        train.model.latent_dim *= 2;
        Self {
            train,
            max_angle_deg: 30.0,
            max_shift: 0.1,
            pools,
            chamfer_points,
        }
    }
}

/// Outcome of one run.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct AlignmentResult {
    /// Category name.
    pub category: String,
    /// Seed.
    pub seed: u64,
    /// Chamfer distance of each instance (1..n) before alignment.
    pub chamfer_before: Vec<f64>,
    /// The same after applying the learned poses.
    pub chamfer_after: Vec<f64>,
    /// Training epochs that ran (fewer than configured when `progress` stopped it).
    #[serde(default)]
    pub epochs: usize,
    /// Wall-clock seconds (sampling + training + evaluation).
    pub seconds: f64,
}

/// Symmetric Chamfer distance (mean squared nearest-neighbour distances both ways).
pub fn chamfer(a: &[Point3<f64>], b: &[Point3<f64>]) -> Result<f64> {
    let geometry = |source| Error::Geometry {
        context: "chamfer",
        source,
    };
    let ta = CloudDistance::new(a).map_err(geometry)?;
    let tb = CloudDistance::new(b).map_err(geometry)?;
    let ab: f64 = tb.distances(a).iter().map(|d| d * d).sum::<f64>() / a.len() as f64;
    let ba: f64 = ta.distances(b).iter().map(|d| d * d).sum::<f64>() / b.len() as f64;
    Ok(ab + ba)
}

fn random_perturbation(rng: &mut ChaCha8Rng, max_angle_deg: f64, max_shift: f64) -> Isometry3<f64> {
    let unit = |rng: &mut ChaCha8Rng| -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let n = v.norm();
            if n > 1e-3 && n <= 1.0 {
                return v / n;
            }
        }
    };
    let angle = rng.random_range(0.0..=max_angle_deg).to_radians();
    let axis = unit(rng);
    let shift = unit(rng) * rng.random_range(0.0..=max_shift);
    Isometry3::from_parts(
        Translation3::from(shift),
        UnitQuaternion::from_scaled_axis(axis * angle),
    )
}

/// Runs the experiment on `config.train.instances` objects of `category` drawn from `seed`.
pub fn self_alignment(
    category: Category,
    config: &AlignmentConfig,
    seed: u64,
) -> Result<AlignmentResult> {
    self_alignment_with_progress(category, config, seed, &mut |_| true)
}

/// [`self_alignment`], calling `progress` after every training epoch. When it returns `false`
/// training stops there and the Chamfer distances are measured with the poses learned so far
/// ([`AlignmentResult::epochs`] says how many epochs ran).
pub fn self_alignment_with_progress(
    category: Category,
    config: &AlignmentConfig,
    seed: u64,
    progress: &mut dyn FnMut(&EpochStats) -> bool,
) -> Result<AlignmentResult> {
    let start = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = config.train.instances;
    if n < 2 {
        return Err(Error::TooFewInstances { got: n });
    }
    let mut instances = Vec::with_capacity(n);
    let mut clean = Vec::with_capacity(n);
    let mut perturbations = Vec::with_capacity(n);
    for _ in 0..n {
        let obj = sdf_data::generate(category, &mut rng);
        let d = random_perturbation(&mut rng, config.max_angle_deg, config.max_shift);
        let (inst, c) = perturbed_object_instance(&obj, &d, &config.pools, &mut rng)?;
        instances.push(inst);
        clean.push(c);
        perturbations.push(d);
    }
    let dataset = PartDataset::new(instances)?;
    let mut tc = config.train.clone();
    tc.seed = seed;
    let mut model = PartModel::new(category.name(), &tc, &Device::Cpu)?;
    train(&mut model, &dataset, None, progress)?;
    let poses = model.poses()?;
    let rigid = |p: &crate::dataset::InstancePose| {
        Isometry3::from_parts(
            Translation3::from(p.translation),
            UnitQuaternion::from_matrix(&p.rotation),
        )
    };
    let clean_from_canonical = (rigid(&poses[0]) * perturbations[0]).inverse();
    let take = |v: &[Point3<f64>]| -> Vec<Point3<f64>> {
        let step = (v.len() / config.chamfer_points.max(1)).max(1);
        v.iter().step_by(step).copied().collect()
    };
    let mut before = Vec::new();
    let mut after = Vec::new();
    for i in 1..n {
        let perturbed: Vec<Point3<f64>> = take(
            &dataset.instances[i]
                .surface
                .iter()
                .map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect::<Vec<_>>(),
        );
        let truth = take(&clean[i]);
        let m = clean_from_canonical * rigid(&poses[i]);
        let realigned: Vec<Point3<f64>> = perturbed.iter().map(|p| m * p).collect();
        before.push(chamfer(&perturbed, &truth)?);
        after.push(chamfer(&realigned, &truth)?);
    }
    Ok(AlignmentResult {
        category: category.name().to_string(),
        seed,
        chamfer_before: before,
        chamfer_after: after,
        epochs: model.epochs_done,
        seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learned_poses_undo_part_of_the_perturbations() {
        // The quick run on whole mugs, one seed: the learned poses must bring the perturbed
        // objects closer to their clean poses than they started (the independent truth is the
        // perturbations drawn by the experiment itself, not the model). With pose learning
        // switched off the distance grows instead (0.0087 → 0.0140).
        let cfg = AlignmentConfig::quick();
        let r = self_alignment(Category::Mug, &cfg, 10).unwrap();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (before, after) = (mean(&r.chamfer_before), mean(&r.chamfer_after));
        assert_eq!(r.chamfer_before.len(), cfg.train.instances - 1);
        assert_eq!(r.epochs, cfg.train.epochs);
        assert!(
            after < 0.75 * before,
            "Chamfer {before} before, {after} after"
        );
    }

    #[test]
    fn chamfer_of_a_shifted_cloud_is_twice_the_squared_shift() {
        // Independent truth: a dense line shifted perpendicular to itself by d has every nearest
        // neighbour at distance d, so both directed means are d².
        let a: Vec<Point3<f64>> = (0..200)
            .map(|k| Point3::new(k as f64 * 0.001, 0.0, 0.0))
            .collect();
        let b: Vec<Point3<f64>> = a.iter().map(|p| p + Vector3::new(0.0, 0.05, 0.0)).collect();
        let c = chamfer(&a, &b).unwrap();
        assert!((c - 2.0 * 0.05f64.powi(2)).abs() < 1e-12, "{c}");
        assert_eq!(chamfer(&a, &a).unwrap(), 0.0);
    }
}
