//! The rigid-motion group SE(3) and its Lie algebra se(3): exp, log, adjoint, Jacobians, geodesic interpolation,
//! conversions from and to 4×4 matrices and quaternion + translation.
//!
//! Poses are [`Isometry3<f64>`] named `a_from_b`; twists are [`Vector6<f64>`] ξ = ⟨ω, t⟩, rotation first
//! (the thesis' β = ⟨ω, t⟩, thesis §3.2; official code `camera.py`, `Lie.se3_to_SE3`).
//!
//! # The exp map
//! With θ = ‖ω‖, W = \[ω\] and the coefficients
//! A = sin θ / θ, B = (1 − cos θ) / θ², C = (θ − sin θ) / θ³ (Taylor series in θ² for small θ):
//!
//! R = I + A W + B W²,  V = I + B W + C W²,  exp(ξ) = (R, V t).
//!
//! V is the left Jacobian of SO(3), [`so3::left_jacobian`]`(ω)` = ∫₀¹ exp(s W) ds.
//! **Misprint in the thesis:** it prints the last coefficient as (1 − sin θ)/θ³; that does not even tend to a finite
//! limit at θ = 0. The official implementation and this crate use (θ − sin θ)/θ³, and the tests check V against
//! a numerical integral of exp(s W) and against finite differences of the SO(3) exp map.
//!
//! # Jacobians
//! The left Jacobian J_l(ξ) satisfies exp(ξ + δ) ≈ exp(J_l(ξ) δ) exp(ξ); the right Jacobian
//! J_r(ξ) = J_l(−ξ) satisfies exp(ξ + δ) ≈ exp(ξ) exp(J_r(ξ) δ). In the ⟨ω, t⟩ order
//! J_l(ξ) = \[\[J_l(ω), 0\], \[Q(ω, t), J_l(ω)\]\] with Barfoot & Furgale's Q block
//! (T. D. Barfoot, P. T. Furgale, "Associating uncertainty with three-dimensional poses", IEEE T-RO 2014, eq. 102,
//! rows and columns reordered to rotation first).

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Point3, Quaternion, Translation3, Vector3, Vector6,
};
use nalgebra::{Unit, UnitQuaternion};

use crate::LieError;
use crate::coefficients;
use crate::so3;

/// Default tolerance of [`from_matrix`] on |RᵀR − I| and on the last row; the same value as
/// [`so3::DEFAULT_ORTHONORMALITY_TOLERANCE`].
pub const DEFAULT_MATRIX_TOLERANCE: f64 = so3::DEFAULT_ORTHONORMALITY_TOLERANCE;

/// Tolerance of [`from_quat_translation`] on |‖q‖ − 1| (loose enough for quaternions stored in `f32`).
pub const DEFAULT_QUATERNION_NORM_TOLERANCE: f64 = 1e-5;

/// The rotation part ω of a twist ⟨ω, t⟩.
pub fn rotation_part(xi: &Vector6<f64>) -> Vector3<f64> {
    xi.fixed_rows::<3>(0).into_owned()
}

/// The translation part t of a twist ⟨ω, t⟩.
pub fn translation_part(xi: &Vector6<f64>) -> Vector3<f64> {
    xi.fixed_rows::<3>(3).into_owned()
}

/// The twist ⟨ω, t⟩ from its rotation and translation parts.
pub fn twist(omega: &Vector3<f64>, t: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(omega.x, omega.y, omega.z, t.x, t.y, t.z)
}

/// The 4×4 matrix of a twist: \[\[ \[ω\], t \], \[0, 0\]\]; its matrix exponential is [`to_matrix`]`(`[`exp`]`(ξ))`.
pub fn hat(xi: &Vector6<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&so3::hat(&rotation_part(xi)));
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&translation_part(xi));
    m
}

/// The twist of a 4×4 se(3) matrix, the inverse of [`hat`] (the rotation block's skew-symmetric part is used).
pub fn vee(m: &Matrix4<f64>) -> Vector6<f64> {
    let omega = so3::vee(&m.fixed_view::<3, 3>(0, 0).into_owned());
    let t = m.fixed_view::<3, 1>(0, 3).into_owned();
    twist(&omega, &t)
}

/// The pose exp(ξ) of a twist ξ = ⟨ω, t⟩: rotation exp(\[ω\]), translation V t (see the module docs).
///
/// Exact at θ = 0 (Taylor series). The rotation is built as the unit quaternion [`so3::exp_quaternion`], which equals
/// R = I + A \[ω\] + B \[ω\]² (checked by the tests), because [`Isometry3`] stores a quaternion.
///
/// # Panics
/// If `xi` contains NaN or ±∞: a non-finite twist has no pose, and a NaN pose would poison everything downstream silently.
/// Use [`try_exp`] where the twist comes from data or an optimiser that may diverge.
pub fn exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    match try_exp(xi) {
        Ok(pose) => pose,
        Err(e) => panic!("lie::se3::exp: {e}"),
    }
}

/// The pose exp(ξ), or an error if the twist contains NaN or ±∞.
pub fn try_exp(xi: &Vector6<f64>) -> Result<Isometry3<f64>, LieError> {
    if !xi.iter().all(|x| x.is_finite()) {
        return Err(LieError::NonFiniteTwist {
            twist: [xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]],
        });
    }
    let omega = rotation_part(xi);
    let rotation = so3::try_exp_quaternion(&omega)?;
    let translation = so3::left_jacobian(&omega) * translation_part(xi);
    Ok(Isometry3::from_parts(
        Translation3::from(translation),
        rotation,
    ))
}

/// The twist ξ = log(T) with rotation angle θ = ‖ω‖ ∈ \[0, π\], so that [`exp`]`(log(T)) = T`.
///
/// Robust at θ = 0 and θ = π. At exactly θ = π the rotation part is determined only up to sign; either
/// logarithm may be returned (both exponentiate to `a_from_b`).
///
/// # Panics
/// If the pose contains NaN or ±∞; see [`try_log`].
pub fn log(a_from_b: &Isometry3<f64>) -> Vector6<f64> {
    match try_log(a_from_b) {
        Ok(xi) => xi,
        Err(e) => panic!("lie::se3::log: {e}"),
    }
}

/// The twist log(T), or an error if the pose contains NaN or ±∞.
pub fn try_log(a_from_b: &Isometry3<f64>) -> Result<Vector6<f64>, LieError> {
    check_finite_pose(a_from_b)?;
    let omega = so3::log_quaternion(&a_from_b.rotation);
    let t = so3::left_jacobian_inv(&omega) * a_from_b.translation.vector;
    Ok(twist(&omega, &t))
}

/// The adjoint matrix Ad_T of a pose, acting on twists ⟨ω, t⟩: T exp(ξ) T⁻¹ = exp(Ad_T ξ).
///
/// Ad_T = \[\[R, 0\], \[\[p\] R, R\]\] for T = (R, p).
pub fn adjoint(a_from_b: &Isometry3<f64>) -> Matrix6<f64> {
    let r = a_from_b.rotation.to_rotation_matrix().into_inner();
    let p = a_from_b.translation.vector;
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(so3::hat(&p) * r));
    ad
}

/// The Q block of the SE(3) left Jacobian (Barfoot & Furgale 2014, eq. 102).
fn q_block(omega: &Vector3<f64>, t: &Vector3<f64>) -> Matrix3<f64> {
    let theta_sq = omega.norm_squared();
    let w = so3::hat(omega);
    let p = so3::hat(t);
    let wp = w * p;
    let pw = p * w;
    let wpw = wp * w;
    let ww = w * w;
    p * 0.5
        + (wp + pw + wpw) * coefficients::c(theta_sq)
        + (ww * p + pw * w - wpw * 3.0) * coefficients::q2(theta_sq)
        + (wpw * w + ww * p * w) * coefficients::q3(theta_sq)
}

/// The left Jacobian J_l(ξ) of SE(3): exp(ξ + δ) ≈ exp(J_l(ξ) δ) exp(ξ).
///
/// In the ⟨ω, t⟩ order J_l(ξ) = \[\[J_l(ω), 0\], \[Q(ω, t), J_l(ω)\]\]. Pure algebra: non-finite input gives non-finite output.
pub fn left_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
    let omega = rotation_part(xi);
    let j = so3::left_jacobian(&omega);
    let q = q_block(&omega, &translation_part(xi));
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&j);
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&q);
    out
}

/// The inverse left Jacobian of SE(3): \[\[J⁻¹, 0\], \[−J⁻¹ Q J⁻¹, J⁻¹\]\] with J = J_l(ω); valid for θ < 2π.
///
/// The derivative of [`log`] under a left perturbation: log(exp(δ) T) ≈ log(T) + J_l⁻¹(log T) δ.
pub fn left_jacobian_inv(xi: &Vector6<f64>) -> Matrix6<f64> {
    let omega = rotation_part(xi);
    let j_inv = so3::left_jacobian_inv(&omega);
    let q = q_block(&omega, &translation_part(xi));
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&j_inv);
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&j_inv);
    out.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-(j_inv * q * j_inv)));
    out
}

/// The right Jacobian J_r(ξ) = J_l(−ξ) of SE(3): exp(ξ + δ) ≈ exp(ξ) exp(J_r(ξ) δ).
pub fn right_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
    left_jacobian(&-xi)
}

/// The inverse right Jacobian J_r⁻¹(ξ) = J_l⁻¹(−ξ) of SE(3).
pub fn right_jacobian_inv(xi: &Vector6<f64>) -> Matrix6<f64> {
    left_jacobian_inv(&-xi)
}

/// The point on the SE(3) geodesic from `a_from_start` (s = 0) to `a_from_end` (s = 1):
/// `a_from_start * exp(s * log(a_from_start⁻¹ * a_from_end))`.
///
/// This is the constant-twist (screw) motion, not separate rotation and translation interpolation; s outside \[0, 1\]
/// extrapolates. When the relative rotation is exactly π the geodesic is not unique and one of the two is returned.
///
/// # Panics
/// If either pose or `s` is non-finite.
pub fn interpolate(
    a_from_start: &Isometry3<f64>,
    a_from_end: &Isometry3<f64>,
    s: f64,
) -> Isometry3<f64> {
    let start_from_end = a_from_start.inverse() * a_from_end;
    a_from_start * exp(&(log(&start_from_end) * s))
}

/// A pose from a raw homogeneous 4×4 matrix, validated: finite, last row \[0, 0, 0, 1\] and rotation block orthonormal
/// with determinant +1, both within [`DEFAULT_MATRIX_TOLERANCE`].
///
/// The rotation is re-orthonormalised (through its quaternion).
pub fn from_matrix(m: &Matrix4<f64>) -> Result<Isometry3<f64>, LieError> {
    from_matrix_with_tolerance(m, DEFAULT_MATRIX_TOLERANCE)
}

/// [`from_matrix`] with an explicit tolerance on |RᵀR − I| and on the last row.
pub fn from_matrix_with_tolerance(
    m: &Matrix4<f64>,
    tolerance: f64,
) -> Result<Isometry3<f64>, LieError> {
    so3::check_finite_matrix(m)?;
    let row = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    let row_error = row[0]
        .abs()
        .max(row[1].abs())
        .max(row[2].abs())
        .max((row[3] - 1.0).abs());
    // Written so that a NaN tolerance also rejects.
    let row_ok = row_error <= tolerance;
    if !row_ok {
        return Err(LieError::BadHomogeneousRow { row, tolerance });
    }
    let rotation =
        so3::quaternion_from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned(), tolerance)?;
    let translation = m.fixed_view::<3, 1>(0, 3).into_owned();
    Ok(Isometry3::from_parts(
        Translation3::from(translation),
        rotation,
    ))
}

/// The homogeneous 4×4 matrix of a pose.
pub fn to_matrix(a_from_b: &Isometry3<f64>) -> Matrix4<f64> {
    a_from_b.to_homogeneous()
}

/// A pose from a quaternion (nalgebra's `Quaternion::new(w, i, j, k)`, real part first) and a translation, validated:
/// finite, and |‖q‖ − 1| ≤ [`DEFAULT_QUATERNION_NORM_TOLERANCE`]; the quaternion is then normalised.
pub fn from_quat_translation(
    q: &Quaternion<f64>,
    t: &Vector3<f64>,
) -> Result<Isometry3<f64>, LieError> {
    let quaternion = [q.w, q.i, q.j, q.k];
    if !(quaternion.iter().all(|x| x.is_finite()) && t.iter().all(|x| x.is_finite())) {
        return Err(LieError::NonFinitePose {
            quaternion,
            translation: [t.x, t.y, t.z],
        });
    }
    let norm = q.norm();
    let norm_ok = (norm - 1.0).abs() <= DEFAULT_QUATERNION_NORM_TOLERANCE;
    if !norm_ok {
        return Err(LieError::NotUnitQuaternion {
            quaternion,
            norm,
            tolerance: DEFAULT_QUATERNION_NORM_TOLERANCE,
        });
    }
    Ok(Isometry3::from_parts(
        Translation3::from(*t),
        Unit::new_normalize(*q),
    ))
}

/// The rotation (unit quaternion) and translation of a pose.
pub fn to_quat_translation(a_from_b: &Isometry3<f64>) -> (UnitQuaternion<f64>, Vector3<f64>) {
    (a_from_b.rotation, a_from_b.translation.vector)
}

/// Composition `a_from_c = a_from_b * b_from_c` (the same as nalgebra's `*`; the names check the frames).
pub fn compose(a_from_b: &Isometry3<f64>, b_from_c: &Isometry3<f64>) -> Isometry3<f64> {
    a_from_b * b_from_c
}

/// The inverse pose `b_from_a` of `a_from_b` (the same as nalgebra's `inverse()`).
pub fn inverse(a_from_b: &Isometry3<f64>) -> Isometry3<f64> {
    a_from_b.inverse()
}

/// A point in frame a from the same point in frame b: `p_a = a_from_b * p_b` = R p_b + t.
pub fn transform_point(a_from_b: &Isometry3<f64>, p_b: &Point3<f64>) -> Point3<f64> {
    a_from_b * p_b
}

/// A direction (free vector) in frame a from frame b: R v_b (no translation).
pub fn transform_vector(a_from_b: &Isometry3<f64>, v_b: &Vector3<f64>) -> Vector3<f64> {
    a_from_b * v_b
}

fn check_finite_pose(a_from_b: &Isometry3<f64>) -> Result<(), LieError> {
    let q = a_from_b.rotation.quaternion();
    let quaternion = [q.w, q.i, q.j, q.k];
    let t = a_from_b.translation.vector;
    if quaternion.iter().all(|x| x.is_finite()) && t.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(LieError::NonFinitePose {
            quaternion,
            translation: [t.x, t.y, t.z],
        })
    }
}
