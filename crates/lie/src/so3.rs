//! The rotation group SO(3) and its Lie algebra so(3): hat/vee, exp (Rodrigues), log, Jacobians, validated construction.
//!
//! A rotation vector ω ∈ ℝ³ has angle θ = ‖ω‖ and axis ω/θ; \[ω\] = [`hat`]`(ω)` is its skew-symmetric matrix,
//! \[ω\] v = ω × v.
//!
//! * exp: R = I + A \[ω\] + B \[ω\]², with A = sin θ / θ and B = (1 − cos θ) / θ² (Rodrigues' formula).
//! * left Jacobian: J_l(ω) = I + B \[ω\] + C \[ω\]², C = (θ − sin θ) / θ³; it is also the V matrix of the SE(3) exp map,
//!   and equals ∫₀¹ exp(s \[ω\]) ds.
//! * inverse left Jacobian: J_l⁻¹(ω) = I − ½ \[ω\] + D \[ω\]², D = (1 − (θ/2) cot(θ/2)) / θ².
//! * right Jacobian: J_r(ω) = J_l(−ω) = J_l(ω)ᵀ.
//!
//! All coefficients are evaluated as Taylor series in θ² for small θ, so every function is exact at θ = 0.
//! The perturbation convention of the Jacobians is stated in the crate docs: exp(ω + δ) ≈ exp(J_l(ω) δ) exp(ω)
//! ≈ exp(ω) exp(J_r(ω) δ).

use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};

use crate::LieError;
use crate::coefficients;

/// Default tolerance of [`from_matrix`] on the largest entry of |RᵀR − I|.
///
/// Loose enough for rotation matrices stored in `f32` (entry error ≈ 6e-8), tight enough to reject a scaled or sheared matrix.
pub const DEFAULT_ORTHONORMALITY_TOLERANCE: f64 = 1e-5;

/// The skew-symmetric matrix \[ω\] of a rotation vector: \[ω\] v = ω × v.
pub fn hat(omega: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(
        0.0, -omega.z, omega.y, //
        omega.z, 0.0, -omega.x, //
        -omega.y, omega.x, 0.0,
    )
}

/// The rotation vector of a skew-symmetric matrix, the inverse of [`hat`].
///
/// For a matrix that is not exactly skew-symmetric it returns the vector of its skew-symmetric part ½(M − Mᵀ).
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// The rotation exp(\[ω\]) by Rodrigues' formula R = I + A \[ω\] + B \[ω\]² (series for small θ, exact at θ = 0).
///
/// # Panics
/// If `omega` contains NaN or ±∞ (a non-finite rotation vector has no rotation; returning a NaN matrix would hide the bug).
/// Use [`try_exp`] for input that may be non-finite.
pub fn exp(omega: &Vector3<f64>) -> Rotation3<f64> {
    match try_exp(omega) {
        Ok(r) => r,
        Err(e) => panic!("lie::so3::exp: {e}"),
    }
}

/// The rotation exp(\[ω\]), or an error if `omega` contains NaN or ±∞.
pub fn try_exp(omega: &Vector3<f64>) -> Result<Rotation3<f64>, LieError> {
    check_finite(omega)?;
    let theta_sq = omega.norm_squared();
    let w = hat(omega);
    let r = Matrix3::identity() + w * coefficients::a(theta_sq) + w * w * coefficients::b(theta_sq);
    Ok(Rotation3::from_matrix_unchecked(r))
}

/// The unit quaternion exp(ω) = (cos(θ/2), sin(θ/2) ω/θ), exact at θ = 0.
///
/// Equal to the rotation [`exp`] returns (a second algorithm, used by `se3::exp` because [`nalgebra::Isometry3`] stores a quaternion).
///
/// # Panics
/// If `omega` contains NaN or ±∞; see [`try_exp_quaternion`].
pub fn exp_quaternion(omega: &Vector3<f64>) -> UnitQuaternion<f64> {
    match try_exp_quaternion(omega) {
        Ok(q) => q,
        Err(e) => panic!("lie::so3::exp_quaternion: {e}"),
    }
}

/// The unit quaternion exp(ω), or an error if `omega` contains NaN or ±∞.
pub fn try_exp_quaternion(omega: &Vector3<f64>) -> Result<UnitQuaternion<f64>, LieError> {
    check_finite(omega)?;
    let theta_sq = omega.norm_squared();
    let imag = omega * coefficients::half_angle_sinc(theta_sq);
    let real = (0.5 * theta_sq.sqrt()).cos();
    Ok(UnitQuaternion::new_normalize(Quaternion::new(
        real, imag.x, imag.y, imag.z,
    )))
}

/// The rotation vector ω = log(R) with θ = ‖ω‖ ∈ \[0, π\].
///
/// Robust at θ = 0 (series, no division by sin θ) and at θ = π (computed from the quaternion, no 0/0); at exactly
/// θ = π both ω and −ω are logarithms and either may be returned.
///
/// # Panics
/// If the matrix contains NaN or ±∞; see [`try_log`].
pub fn log(r: &Rotation3<f64>) -> Vector3<f64> {
    match try_log(r) {
        Ok(w) => w,
        Err(e) => panic!("lie::so3::log: {e}"),
    }
}

/// The rotation vector log(R), or an error if the matrix contains NaN or ±∞.
///
/// The matrix is trusted to be a rotation (a [`Rotation3`] is one by construction); use [`from_matrix`] to validate raw data.
pub fn try_log(r: &Rotation3<f64>) -> Result<Vector3<f64>, LieError> {
    check_finite_matrix(r.matrix())?;
    // Shepperd's branch-on-the-largest-diagonal method (nalgebra) is accurate for every angle, including π.
    let q = UnitQuaternion::from_rotation_matrix(r);
    Ok(log_quaternion(&q))
}

/// The rotation vector ω = log(q) of a unit quaternion, θ = ‖ω‖ ∈ \[0, π\] (q and −q give the same ω except at θ = π).
///
/// Non-finite input gives non-finite output; a [`UnitQuaternion`] built through this crate's constructors is finite.
pub fn log_quaternion(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    // q and −q are the same rotation: take the representative with w ≥ 0 so that θ = 2 atan2(‖v‖, w) ≤ π.
    let (w, v) = if q.w < 0.0 {
        (-q.w, -q.imag())
    } else {
        (q.w, q.imag())
    };
    let n_sq = v.norm_squared();
    // θ/‖v‖ = 2 atan2(‖v‖, w)/‖v‖ → 2/w (1 − n²/(3w²) + n⁴/(5w⁴)) for small ‖v‖ (then w ≈ 1); truncation error ~ n⁶.
    let factor = if n_sq < 1e-10 {
        let x = n_sq / (w * w);
        2.0 / w * (1.0 - x / 3.0 + x * x / 5.0)
    } else {
        let n = n_sq.sqrt();
        2.0 * n.atan2(w) / n
    };
    v * factor
}

/// The left Jacobian J_l(ω) = I + B \[ω\] + C \[ω\]² = ∫₀¹ exp(s \[ω\]) ds, with exp(ω + δ) ≈ exp(J_l(ω) δ) exp(ω).
///
/// This is the V matrix of the SE(3) exp map. Pure algebra: non-finite input gives non-finite output.
pub fn left_jacobian(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta_sq = omega.norm_squared();
    let w = hat(omega);
    Matrix3::identity() + w * coefficients::b(theta_sq) + w * w * coefficients::c(theta_sq)
}

/// The inverse left Jacobian J_l⁻¹(ω) = I − ½ \[ω\] + D \[ω\]², D = (1 − (θ/2) cot(θ/2)) / θ².
///
/// Exact at θ = 0 and at θ = π; singular at θ = 2π (the only θ ≤ 2π where J_l is singular), so use it on θ < 2π
/// (a [`log`] always returns θ ≤ π). Pure algebra: non-finite input gives non-finite output.
pub fn left_jacobian_inv(omega: &Vector3<f64>) -> Matrix3<f64> {
    let theta_sq = omega.norm_squared();
    let w = hat(omega);
    Matrix3::identity() - w * 0.5 + w * w * coefficients::d(theta_sq)
}

/// The right Jacobian J_r(ω) = J_l(−ω), with exp(ω + δ) ≈ exp(ω) exp(J_r(ω) δ).
pub fn right_jacobian(omega: &Vector3<f64>) -> Matrix3<f64> {
    left_jacobian(&-omega)
}

/// The inverse right Jacobian J_r⁻¹(ω) = J_l⁻¹(−ω).
pub fn right_jacobian_inv(omega: &Vector3<f64>) -> Matrix3<f64> {
    left_jacobian_inv(&-omega)
}

/// A rotation from a raw 3×3 matrix, validated: finite, orthonormal within [`DEFAULT_ORTHONORMALITY_TOLERANCE`],
/// determinant +1.
///
/// The result is re-orthonormalised (through its quaternion), so it is a rotation to machine precision.
pub fn from_matrix(m: &Matrix3<f64>) -> Result<Rotation3<f64>, LieError> {
    from_matrix_with_tolerance(m, DEFAULT_ORTHONORMALITY_TOLERANCE)
}

/// [`from_matrix`] with an explicit tolerance on the largest entry of |RᵀR − I|.
pub fn from_matrix_with_tolerance(
    m: &Matrix3<f64>,
    tolerance: f64,
) -> Result<Rotation3<f64>, LieError> {
    Ok(quaternion_from_matrix(m, tolerance)?.to_rotation_matrix())
}

/// The validated unit quaternion of a raw 3×3 matrix (shared by [`from_matrix`] and `se3::from_matrix`).
pub(crate) fn quaternion_from_matrix(
    m: &Matrix3<f64>,
    tolerance: f64,
) -> Result<UnitQuaternion<f64>, LieError> {
    check_finite_matrix(m)?;
    let max_error = (m.transpose() * m - Matrix3::identity()).abs().max();
    // Written so that a NaN tolerance also rejects.
    let orthonormal = max_error <= tolerance;
    if !orthonormal {
        return Err(LieError::NotOrthonormal {
            max_error,
            tolerance,
        });
    }
    let determinant = m.determinant();
    if determinant < 0.0 {
        return Err(LieError::Reflection { determinant });
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m));
    Ok(Unit::new_normalize(q.into_inner()))
}

fn check_finite(omega: &Vector3<f64>) -> Result<(), LieError> {
    if omega.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(LieError::NonFiniteRotationVector {
            omega: [omega.x, omega.y, omega.z],
        })
    }
}

/// The first non-finite entry of a matrix as an error.
pub(crate) fn check_finite_matrix<const R: usize, const C: usize>(
    m: &nalgebra::SMatrix<f64, R, C>,
) -> Result<(), LieError> {
    for row in 0..R {
        for col in 0..C {
            let value = m[(row, col)];
            if !value.is_finite() {
                return Err(LieError::NonFiniteMatrix {
                    rows: R,
                    cols: C,
                    row,
                    col,
                    value,
                });
            }
        }
    }
    Ok(())
}
