//! The f64 geometry of method A: unit-sphere normalisation, the 180° flip, the SE(3) exp map on
//! the ⟨ω, u⟩ twist used by the model, stripping scale by polar decomposition, and the grasp
//! error metrics.
//!
//! Grasp frame convention (official code, `get_gripper_simple_mesh`): the gripper approaches
//! along +x of the grasp frame and its fingers close along z. A parallel-jaw gripper is
//! symmetric under a rotation of 180° about its approach axis, so rotation errors are taken
//! modulo `Rx(π)`.

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

/// A similarity transform `x ↦ s·(x + τ)` as used for the unit-sphere normalisation
/// (method spec §1.3): `normalised = scale · (world + offset)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UnitSphere {
    /// Offset τ added before scaling (minus the centre), metres.
    pub offset: Vector3<f64>,
    /// Scale s (1 / radius of the enclosing ball about the centre), per metre.
    pub scale: f64,
}

impl UnitSphere {
    /// Normalisation of a point cloud about its **mean** (`compute_unit_sphere_transform_pcd`).
    /// Returns `None` for an empty cloud or one whose points all coincide.
    pub fn of_cloud(points: &[Point3<f64>]) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let mean = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
        let radius = points
            .iter()
            .map(|p| (p.coords - mean).norm())
            .fold(0.0, f64::max);
        (radius > 0.0 && radius.is_finite()).then(|| Self {
            offset: -mean,
            scale: 1.0 / radius,
        })
    }

    /// Normalisation of a mesh about its **bounding-box centre** (`compute_unit_sphere_transform`).
    pub fn of_vertices_bbox(points: &[Point3<f64>]) -> Option<Self> {
        let (lo, hi) = bbox(points)?;
        let centre = (lo.coords + hi.coords) / 2.0;
        let radius = points
            .iter()
            .map(|p| (p.coords - centre).norm())
            .fold(0.0, f64::max);
        (radius > 0.0 && radius.is_finite()).then(|| Self {
            offset: -centre,
            scale: 1.0 / radius,
        })
    }

    /// Maps a world point into the normalised frame.
    pub fn apply(&self, p: &Point3<f64>) -> Point3<f64> {
        Point3::from((p.coords + self.offset) * self.scale)
    }

    /// The 4×4 matrix `normalised_from_world`.
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity() * self.scale;
        m[(3, 3)] = 1.0;
        let t = self.offset * self.scale;
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        m
    }

    /// The 4×4 matrix `world_from_normalised`.
    pub fn inverse_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity() / self.scale;
        m[(3, 3)] = 1.0;
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-self.offset));
        m
    }

    /// Maps a rigid frame given in the world to the normalised frame (rotation kept,
    /// origin normalised).
    pub fn frame_to_normalised(&self, world_from_frame: &Isometry3<f64>) -> Isometry3<f64> {
        let origin = self.apply(&Point3::from(world_from_frame.translation.vector));
        Isometry3::from_parts(Translation3::from(origin.coords), world_from_frame.rotation)
    }
}

/// Axis-aligned bounding box, `None` when empty.
pub fn bbox(points: &[Point3<f64>]) -> Option<(Point3<f64>, Point3<f64>)> {
    let first = points.first()?;
    let mut lo = *first;
    let mut hi = *first;
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    Some((lo, hi))
}

/// The 180° rotation about x that swaps the two fingers of a parallel-jaw gripper.
pub fn flip_x() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// SE(3) exp of the twist ξ = ⟨ω, u⟩ (rotation first, method spec §2.2):
/// `R = exp([ω])`, `t = V u` with `V = I + B[ω] + C[ω]²` — [`lie::se3::exp`] on an array, the
/// f64 twin of the batched [`lie::tensor::se3_exp`] the model uses.
pub fn se3_exp(xi: &[f64; 6]) -> Isometry3<f64> {
    lie::se3::exp(&nalgebra::Vector6::from_column_slice(xi))
}

/// The rigid part of a 4×4 similarity/affine matrix: rotation from the polar decomposition
/// `A = R·S` of the 3×3 block (closest rotation, via SVD, with the determinant sign fixed),
/// translation kept (method spec §5 step 6).
pub fn strip_scale(m: &Matrix4<f64>) -> Isometry3<f64> {
    let a: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let svd = a.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Isometry3::translation(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
    };
    let mut r = u * v_t;
    if r.determinant() < 0.0 {
        let mut d = Matrix3::identity();
        d[(2, 2)] = -1.0;
        r = u * d * v_t;
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rotation)
}

/// Distance between two frames' origins, metres.
pub fn translation_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

/// Angle of `a⁻¹ b`, radians, without any symmetry.
pub fn rotation_angle(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

/// Rotation error of a parallel-jaw grasp, radians, modulo the gripper's 180° symmetry about its
/// approach axis x: `min(∠(a, b), ∠(a, b·Rx(π)))`.
pub fn grasp_rotation_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    let flipped = b * flip_x();
    rotation_angle(a, b).min(rotation_angle(a, &flipped))
}

/// Matrix of a rigid transform.
pub fn iso_matrix(a: &Isometry3<f64>) -> Matrix4<f64> {
    a.to_homogeneous()
}

/// A candidate frame near `frame`, as the evaluation perturbs the ground truth: `frame` rotated
/// by exactly `angle_deg` about a random axis (in the frame's own coordinates) and shifted by
/// exactly `shift_m` along a random direction. Axis and direction are uniform on the sphere
/// (rejection sampling from the unit ball); every random number comes from `rng`.
pub fn perturb<R: rand::Rng + ?Sized>(
    frame: &Isometry3<f64>,
    rng: &mut R,
    angle_deg: f64,
    shift_m: f64,
) -> Isometry3<f64> {
    let mut unit = || loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if let Some(u) = v.try_normalize(1e-6).filter(|_| v.norm() <= 1.0) {
            return u;
        }
    };
    let r = UnitQuaternion::from_scaled_axis(unit() * angle_deg.to_radians());
    let t = unit() * shift_m;
    Isometry3::from_parts(
        Translation3::from(frame.translation.vector + t),
        frame.rotation * r,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn perturb_moves_by_exactly_the_asked_angle_and_shift() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let frame = se3_exp(&[0.3, -0.2, 0.5, 0.1, 0.2, -0.3]);
        for (deg, m) in [(10.0, 0.01), (45.0, 0.2), (0.0, 0.0)] {
            let p = perturb(&frame, &mut rng, deg, m);
            assert_relative_eq!(rotation_angle(&p, &frame).to_degrees(), deg, epsilon = 1e-9);
            assert_relative_eq!(translation_error(&p, &frame), m, epsilon = 1e-12);
        }
    }

    #[test]
    fn unit_sphere_round_trip_and_radius() {
        let pts = vec![
            Point3::new(1.0, 2.0, 3.0),
            Point3::new(1.2, 2.0, 3.0),
            Point3::new(1.0, 2.4, 3.1),
        ];
        let n = UnitSphere::of_cloud(&pts).unwrap();
        let r = pts
            .iter()
            .map(|p| n.apply(p).coords.norm())
            .fold(0.0, f64::max);
        assert_relative_eq!(r, 1.0, epsilon = 1e-12);
        let mean: Vector3<f64> = pts.iter().map(|p| n.apply(p).coords).sum::<Vector3<f64>>() / 3.0;
        assert!(mean.norm() < 1e-12);
        let m = n.matrix();
        let mi = n.inverse_matrix();
        assert_relative_eq!(m * mi, Matrix4::identity(), epsilon = 1e-12);
        let p = pts[2];
        let q = m * p.to_homogeneous();
        assert_relative_eq!(q.xyz(), n.apply(&p).coords, epsilon = 1e-12);
        assert!(UnitSphere::of_cloud(&[]).is_none());
        assert!(UnitSphere::of_cloud(&[p, p]).is_none());
    }

    #[test]
    fn se3_exp_matches_nalgebra_closed_form() {
        // Independent truth: R from nalgebra's axis-angle; t = V u with V = Σ [ω]^k/(k+1)!
        // summed as a power series to high order.
        for xi in [
            [0.3, -0.2, 0.5, 0.1, 0.4, -0.3],
            [1e-6, 2e-6, -1e-6, 0.2, 0.0, 0.1],
            [2.0, 1.0, -1.5, -0.3, 0.2, 0.7],
        ] {
            let g = se3_exp(&xi);
            let w = Vector3::new(xi[0], xi[1], xi[2]);
            let wx = w.cross_matrix();
            let mut v = Matrix3::zeros();
            let mut term = Matrix3::identity();
            let mut fact = 1.0;
            for k in 0..40 {
                fact *= (k + 1) as f64;
                v += term / fact;
                term *= wx;
            }
            let t = v * Vector3::new(xi[3], xi[4], xi[5]);
            assert_relative_eq!(g.translation.vector, t, epsilon = 1e-10);
            let r = Rotation3::from_scaled_axis(w);
            assert_relative_eq!(
                g.rotation.to_rotation_matrix().matrix(),
                r.matrix(),
                epsilon = 1e-10
            );
        }
    }

    #[test]
    fn strip_scale_recovers_rotation_of_similarity() {
        let iso = se3_exp(&[0.4, -1.1, 0.3, 0.2, -0.5, 0.9]);
        let mut m = iso.to_homogeneous();
        for r in 0..3 {
            for c in 0..3 {
                m[(r, c)] *= 2.7;
            }
        }
        let back = strip_scale(&m);
        assert_relative_eq!(back.to_homogeneous(), iso.to_homogeneous(), epsilon = 1e-10);
        // A reflection-free result even for an improper input.
        let mut refl = Matrix4::identity();
        refl[(0, 0)] = -1.0;
        let r = strip_scale(&refl);
        assert_relative_eq!(
            r.rotation.to_rotation_matrix().matrix().determinant(),
            1.0,
            epsilon = 1e-12
        );
    }

    #[test]
    fn grasp_rotation_error_is_flip_symmetric() {
        let a = se3_exp(&[0.3, 0.1, -0.2, 0.0, 0.0, 0.0]);
        let b = a * flip_x();
        assert!(rotation_angle(&a, &b) > 3.0);
        assert!(grasp_rotation_error(&a, &b) < 1e-9);
        // Symmetric in its arguments.
        let c = se3_exp(&[0.1, 0.5, 0.2, 0.0, 0.0, 0.0]);
        assert_relative_eq!(
            grasp_rotation_error(&a, &c),
            grasp_rotation_error(&c, &a),
            epsilon = 1e-12
        );
        // A small rotation about z is not absorbed by the symmetry.
        let d = a * Isometry3::rotation(Vector3::new(0.0, 0.0, 0.1));
        assert_relative_eq!(grasp_rotation_error(&a, &d), 0.1, epsilon = 1e-9);
        // 180° about z is a different grasp (approach reversed).
        let e = a * Isometry3::rotation(Vector3::new(0.0, 0.0, std::f64::consts::PI));
        assert!(grasp_rotation_error(&a, &e) > 3.0);
        assert_relative_eq!(
            translation_error(
                &Isometry3::translation(0.0, 0.0, 0.0),
                &Isometry3::translation(0.003, 0.004, 0.0)
            ),
            0.005,
            epsilon = 1e-15
        );
    }
}
