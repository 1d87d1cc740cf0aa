//! The local-surface dataset (method spec §1.4): per training instance a pool of surface points
//! and signed-distance samples in the **part frame** (unit-sphere normalised object, then
//! expressed in the demonstrated grasp frame); per step, samples are drawn from those inside a
//! ball of radius r around the origin **after** mapping by the instance's current pose.

use nalgebra::{Matrix3, Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

/// One training instance in its part frame (unit-sphere units).
#[derive(Clone, Debug, Default)]
pub struct PartInstance {
    /// Points on the surface (target SDF 0).
    pub surface: Vec<[f32; 3]>,
    /// Points with signed distances (negative inside).
    pub sdf_points: Vec<[f32; 3]>,
    /// Signed distance of each of `sdf_points`, unit-sphere units.
    pub sdf_values: Vec<f32>,
}

/// A learned pose `x ↦ a ⊙ (R x + t)` (part frame → canonical frame), in f64.
#[derive(Clone, Copy, Debug)]
pub struct InstancePose {
    /// Rotation R.
    pub rotation: Matrix3<f64>,
    /// Translation t.
    pub translation: Vector3<f64>,
    /// Per-axis scale a.
    pub scale: Vector3<f64>,
}

impl InstancePose {
    /// The identity pose.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            scale: Vector3::repeat(1.0),
        }
    }

    /// Maps a part-frame point to the canonical frame.
    pub fn apply(&self, p: &[f32; 3]) -> Vector3<f64> {
        let x = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        (self.rotation * x + self.translation).component_mul(&self.scale)
    }

    /// The factor by which signed distances grow under this pose: the geometric mean of the
    /// per-axis scales (exact for isotropic scale). See the crate docs, quirk 1.
    pub fn sdf_scale(&self) -> f64 {
        (self.scale.x * self.scale.y * self.scale.z).abs().cbrt()
    }
}

/// The training set of one part model.
#[derive(Clone, Debug)]
pub struct PartDataset {
    /// Instances; instance 0 carries the demonstration.
    pub instances: Vec<PartInstance>,
}

/// Which samples an instance contributes to a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Part-frame coordinates, `n·3` values.
    pub coords: Vec<f32>,
    /// Targets in the canonical frame's units, `n` values.
    pub targets: Vec<f32>,
}

impl PartDataset {
    /// Checks the instances: at least one, non-empty pools, matching lengths, finite values.
    pub fn new(instances: Vec<PartInstance>) -> Result<Self> {
        if instances.is_empty() {
            return Err(Error::EmptyDataset);
        }
        for (i, inst) in instances.iter().enumerate() {
            if inst.surface.is_empty() || inst.sdf_points.is_empty() {
                return Err(Error::EmptyInstance {
                    index: i,
                    surface: inst.surface.len(),
                    sdf: inst.sdf_points.len(),
                });
            }
            if inst.sdf_points.len() != inst.sdf_values.len() {
                return Err(Error::SdfValueCount {
                    index: i,
                    points: inst.sdf_points.len(),
                    values: inst.sdf_values.len(),
                });
            }
            let finite = inst
                .surface
                .iter()
                .chain(inst.sdf_points.iter())
                .all(|p| p.iter().all(|v| v.is_finite()))
                && inst.sdf_values.iter().all(|v| v.is_finite());
            if !finite {
                return Err(Error::NonFiniteSample { index: i });
            }
        }
        Ok(Self { instances })
    }

    /// Draws `n` samples of instance `i` inside the ball of `radius` under `pose`
    /// (method spec §1.4 `__getitem__`): n/2 surface, n/4 positive, n/4 negative, with
    /// replacement; if fewer than n/16 positive samples are inside, n/2 negative instead, and
    /// then if fewer than n/16 negative, n/2 positive. An empty selection falls back to the
    /// whole pool (the official code would index an empty set). Targets are multiplied by
    /// [`InstancePose::sdf_scale`].
    pub fn sample(
        &self,
        i: usize,
        pose: &InstancePose,
        n: usize,
        radius: f64,
        rng: &mut ChaCha8Rng,
    ) -> Batch {
        let inst = &self.instances[i];
        let inside = |p: &[f32; 3]| pose.apply(p).norm() < radius;
        let surf: Vec<usize> = (0..inst.surface.len())
            .filter(|&k| inside(&inst.surface[k]))
            .collect();
        let mut pos = Vec::new();
        let mut neg = Vec::new();
        for k in 0..inst.sdf_points.len() {
            if inside(&inst.sdf_points[k]) {
                if inst.sdf_values[k] > 0.0 {
                    pos.push(k);
                } else {
                    neg.push(k);
                }
            }
        }
        let n_surf = n / 2;
        let (mut n_pos, mut n_neg) = (n / 4, n - n_surf - n / 4);
        if pos.len() < n / 16 {
            n_pos = 0;
            n_neg = n - n_surf;
        }
        if neg.len() < n / 16 {
            n_neg = 0;
            n_pos = n - n_surf;
        }
        let all_surf: Vec<usize>;
        let surf = if surf.is_empty() {
            all_surf = (0..inst.surface.len()).collect();
            &all_surf
        } else {
            &surf
        };
        let all_sdf: Vec<usize>;
        let (pos, neg, n_pos, n_neg) =
            if (n_pos > 0 && pos.is_empty()) || (n_neg > 0 && neg.is_empty()) {
                all_sdf = (0..inst.sdf_points.len()).collect();
                (&all_sdf, &all_sdf, n_pos, n_neg)
            } else {
                (&pos, &neg, n_pos, n_neg)
            };
        let k = pose.sdf_scale() as f32;
        let mut coords = Vec::with_capacity(3 * n);
        let mut targets = Vec::with_capacity(n);
        for _ in 0..n_surf {
            let p = inst.surface[surf[rng.random_range(0..surf.len())]];
            coords.extend_from_slice(&p);
        }
        targets.extend(std::iter::repeat_n(0.0, n_surf));
        for (set, count) in [(pos, n_pos), (neg, n_neg)] {
            for _ in 0..count {
                let j = set[rng.random_range(0..set.len())];
                coords.extend_from_slice(&inst.sdf_points[j]);
                targets.push(inst.sdf_values[j] * k);
            }
        }
        Batch { coords, targets }
    }
}

/// Converts points to the `[f32; 3]` storage of [`PartInstance`].
pub fn to_f32_points(points: &[Point3<f64>]) -> Vec<[f32; 3]> {
    points
        .iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn instance() -> PartInstance {
        // Surface points on a line through the origin, sdf samples left/right of it.
        let surface = (0..100)
            .map(|k| [k as f32 * 0.02 - 1.0, 0.0, 0.0])
            .collect();
        let mut sdf_points = Vec::new();
        let mut sdf_values = Vec::new();
        for k in 0..100 {
            let x = k as f32 * 0.02 - 1.0;
            sdf_points.push([x, 0.1, 0.0]);
            sdf_values.push(0.1);
            sdf_points.push([x, -0.1, 0.0]);
            sdf_values.push(-0.1);
        }
        PartInstance {
            surface,
            sdf_points,
            sdf_values,
        }
    }

    #[test]
    fn samples_stay_in_the_ball_and_follow_the_mixture() {
        let ds = PartDataset::new(vec![instance()]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut pose = InstancePose::identity();
        pose.translation = Vector3::new(0.5, 0.0, 0.0); // ball centred at x = −0.5 in the part frame
        pose.scale = Vector3::repeat(2.0);
        let b = ds.sample(0, &pose, 64, 0.5, &mut rng);
        assert_eq!(b.targets.len(), 64);
        for (k, p) in b.coords.chunks(3).enumerate() {
            let x = [p[0], p[1], p[2]];
            assert!(pose.apply(&x).norm() < 0.5, "sample {k} outside the ball");
        }
        assert_eq!(b.targets.iter().filter(|&&t| t == 0.0).count(), 32);
        // Targets are scaled by the pose's scale (2): ±0.2.
        assert_eq!(
            b.targets
                .iter()
                .filter(|&&t| (t - 0.2).abs() < 1e-6)
                .count(),
            16
        );
        assert_eq!(
            b.targets
                .iter()
                .filter(|&&t| (t + 0.2).abs() < 1e-6)
                .count(),
            16
        );
    }

    #[test]
    fn rejects_bad_instances() {
        assert!(PartDataset::new(vec![]).is_err());
        let mut bad = instance();
        bad.sdf_values.pop();
        assert!(PartDataset::new(vec![bad]).is_err());
        let mut nan = instance();
        nan.surface[3][1] = f32::NAN;
        assert!(PartDataset::new(vec![nan]).is_err());
    }
}
