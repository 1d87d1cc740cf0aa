//! The one integration-test binary of `lie`: every map against an independent truth (matrix exponential, numerical
//! integration, central finite differences, nalgebra's own axis-angle and quaternion code, algebraic identities).

mod props;
mod se3;
mod so3;
#[cfg(feature = "tensor")]
mod tensor;

use lie::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The rotation angles every round-trip test covers, including both ends and the series thresholds.
pub const SPECIAL_ANGLES: [f64; 12] = [
    0.0,
    1e-12,
    1e-8,
    1e-4,
    1e-2,
    0.5,
    1.0,
    2.0,
    3.0,
    std::f64::consts::PI - 1e-6,
    std::f64::consts::PI - 1e-9,
    std::f64::consts::PI,
];

/// A seeded RNG for one test.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A uniformly random unit vector (normalised Gaussian).
pub fn random_axis(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::from_fn(|_, _| StandardNormal.sample(rng));
        let n: f64 = v.norm();
        if n > 1e-3 {
            return v / n;
        }
    }
}

/// A random vector with entries uniform in [−scale, scale].
pub fn random_vector(rng: &mut ChaCha8Rng, scale: f64) -> Vector3<f64> {
    Vector3::from_fn(|_, _| rng.random_range(-scale..=scale))
}

/// A random twist with rotation angle exactly `theta` (random axis) and translation part in [−1, 1]³.
pub fn random_twist_with_angle(rng: &mut ChaCha8Rng, theta: f64) -> Vector6<f64> {
    let omega = random_axis(rng) * theta;
    let t = random_vector(rng, 1.0);
    lie::se3::twist(&omega, &t)
}

/// A random pose from nalgebra's own quaternion type: a uniformly random rotation (normalised Gaussian 4-vector)
/// and a translation in [−2, 2]³, generated without this crate.
pub fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let q = nalgebra::Quaternion::from_vector(nalgebra::Vector4::from_fn(|_, _| {
        StandardNormal.sample(rng)
    }));
    let rotation = UnitQuaternion::new_normalize(q);
    let translation = Translation3::from(random_vector(rng, 2.0));
    Isometry3::from_parts(translation, rotation)
}

/// Largest absolute entry difference of two poses as 4×4 matrices.
pub fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.to_homogeneous() - b.to_homogeneous()).abs().max()
}
