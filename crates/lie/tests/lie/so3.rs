//! SO(3): Rodrigues against nalgebra's axis-angle, log round trips at the special angles, the left Jacobian against
//! ∫₀¹ exp(s[ω]) ds and central finite differences, and validated construction.

use lie::{LieError, Matrix3, Rotation3, Vector3, so3};
use proptest::prelude::*;

use crate::{SPECIAL_ANGLES, random_axis, random_vector, rng};

fn orthonormality_error(r: &Matrix3<f64>) -> f64 {
    (r.transpose() * r - Matrix3::identity()).abs().max()
}

#[test]
fn hat_is_the_cross_product_and_vee_inverts_it() {
    let mut rng = rng(1);
    for _ in 0..20 {
        let w = random_vector(&mut rng, 3.0);
        let v = random_vector(&mut rng, 3.0);
        assert!((so3::hat(&w) * v - w.cross(&v)).norm() < 1e-14);
        assert_eq!(so3::vee(&so3::hat(&w)), w);
        assert_eq!(so3::hat(&w).transpose(), -so3::hat(&w));
    }
}

#[test]
fn exp_matches_nalgebra_axis_angle_and_stays_orthonormal() {
    let mut rng = rng(2);
    let mut angles = SPECIAL_ANGLES.to_vec();
    angles.extend([4.0, 7.0, 10.0, 100.0]);
    for &theta in &angles {
        for _ in 0..5 {
            let axis = random_axis(&mut rng);
            let r = so3::exp(&(axis * theta));
            let truth = Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(axis), theta);
            let err = (r.matrix() - truth.matrix()).abs().max();
            assert!(err < 1e-12, "θ = {theta}: |R - R_axis_angle| = {err:e}");
            let ortho = orthonormality_error(r.matrix());
            assert!(ortho < 1e-12, "θ = {theta}: |RᵀR − I| = {ortho:e}");
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
            // The quaternion form is a second algorithm for the same rotation.
            let rq = so3::exp_quaternion(&(axis * theta)).to_rotation_matrix();
            let err_q = (rq.matrix() - r.matrix()).abs().max();
            assert!(
                err_q < 1e-12,
                "θ = {theta}: quaternion vs Rodrigues {err_q:e}"
            );
        }
    }
}

#[test]
fn log_inverts_exp_at_the_special_angles() {
    let mut rng = rng(3);
    for &theta in &SPECIAL_ANGLES {
        for _ in 0..10 {
            let omega = random_axis(&mut rng) * theta;
            let back = so3::log(&so3::exp(&omega));
            let err = (back - omega).norm();
            if theta == std::f64::consts::PI {
                // ω and −ω are the same rotation at θ = π.
                let err_neg = (back + omega).norm();
                assert!(
                    err.min(err_neg) < 1e-9,
                    "θ = π: log gave {back}, ω = {omega}"
                );
            } else {
                assert!(
                    err < 1e-9 * theta.max(1e-3),
                    "θ = {theta}: |log(exp(ω)) − ω| = {err:e}"
                );
            }
            assert!(back.norm() <= std::f64::consts::PI + 1e-12);
        }
    }
}

#[test]
fn log_at_pi_about_each_axis_exponentiates_back() {
    for axis in [
        Vector3::x(),
        Vector3::y(),
        Vector3::z(),
        Vector3::new(1.0, -1.0, 1.0).normalize(),
    ] {
        let r = so3::exp(&(axis * std::f64::consts::PI));
        let w = so3::log(&r);
        assert!((w.norm() - std::f64::consts::PI).abs() < 1e-12);
        assert!((so3::exp(&w).matrix() - r.matrix()).abs().max() < 1e-12);
    }
}

#[test]
fn exp_inverts_log_on_random_rotations() {
    let mut rng = rng(4);
    for _ in 0..200 {
        let r = crate::random_pose(&mut rng).rotation.to_rotation_matrix();
        let back = so3::exp(&so3::log(&r));
        assert!((back.matrix() - r.matrix()).abs().max() < 1e-12);
    }
}

/// ∫₀¹ exp(s[ω]) ds by composite Simpson's rule on 400 intervals (error ≈ θ⁴ h⁴ / 180).
fn integral_of_exp(omega: &Vector3<f64>) -> Matrix3<f64> {
    let n = 400;
    let h = 1.0 / n as f64;
    let mut sum = Matrix3::zeros();
    for i in 0..=n {
        let weight = if i == 0 || i == n {
            1.0
        } else if i % 2 == 1 {
            4.0
        } else {
            2.0
        };
        sum += Rotation3::from_scaled_axis(omega * (i as f64 * h)).into_inner() * weight;
    }
    sum * (h / 3.0)
}

#[test]
fn left_jacobian_is_the_integral_of_exp() {
    let mut rng = rng(5);
    for &theta in &[
        0.0,
        1e-8,
        1e-4,
        0.1,
        0.5,
        0.999,
        1.0,
        1.001,
        2.0,
        3.0,
        std::f64::consts::PI,
        5.0,
    ] {
        let omega = random_axis(&mut rng) * theta;
        let err = (so3::left_jacobian(&omega) - integral_of_exp(&omega))
            .abs()
            .max();
        assert!(err < 1e-10, "θ = {theta}: |J_l − ∫exp| = {err:e}");
    }
}

#[test]
fn the_thesis_coefficient_is_a_misprint() {
    // The thesis prints C = (1 − sin θ)/θ³; with it V is not the integral of exp (and blows up as θ → 0).
    // (The two coefficients coincide at θ = 1, so test away from it.)
    let omega = Vector3::new(0.1, -0.2, 0.2);
    let theta = omega.norm();
    let w = so3::hat(&omega);
    let b = (1.0 - theta.cos()) / (theta * theta);
    let v_thesis = Matrix3::identity() + w * b + w * w * ((1.0 - theta.sin()) / theta.powi(3));
    let v_true = Matrix3::identity() + w * b + w * w * ((theta - theta.sin()) / theta.powi(3));
    let truth = integral_of_exp(&omega);
    assert!((v_true - truth).abs().max() < 1e-10);
    assert!((v_thesis - truth).abs().max() > 0.1);
    assert!((so3::left_jacobian(&omega) - v_true).abs().max() < 1e-14);
}

const FD_STEP: f64 = 1e-6;

/// Column i of the left Jacobian by central differences: log(exp(ω ± ε eᵢ) exp(ω)⁻¹) / 2ε.
fn left_jacobian_fd(omega: &Vector3<f64>) -> Matrix3<f64> {
    let r_inv = so3::exp(omega).inverse();
    Matrix3::from_fn(|row, col| {
        let e = Vector3::ith(col, FD_STEP);
        let plus = so3::log(&(so3::exp(&(omega + e)) * r_inv));
        let minus = so3::log(&(so3::exp(&(omega - e)) * r_inv));
        (plus[row] - minus[row]) / (2.0 * FD_STEP)
    })
}

/// Column i of the right Jacobian by central differences: log(exp(ω)⁻¹ exp(ω ± ε eᵢ)) / 2ε.
fn right_jacobian_fd(omega: &Vector3<f64>) -> Matrix3<f64> {
    let r_inv = so3::exp(omega).inverse();
    Matrix3::from_fn(|row, col| {
        let e = Vector3::ith(col, FD_STEP);
        let plus = so3::log(&(r_inv * so3::exp(&(omega + e))));
        let minus = so3::log(&(r_inv * so3::exp(&(omega - e))));
        (plus[row] - minus[row]) / (2.0 * FD_STEP)
    })
}

#[test]
fn jacobians_match_central_finite_differences() {
    let mut rng = rng(6);
    for &theta in &[0.0, 1e-8, 1e-4, 0.3, 1.0, 2.0, 3.0] {
        let omega = random_axis(&mut rng) * theta;
        let err_l = (so3::left_jacobian(&omega) - left_jacobian_fd(&omega))
            .abs()
            .max();
        let err_r = (so3::right_jacobian(&omega) - right_jacobian_fd(&omega))
            .abs()
            .max();
        assert!(err_l < 1e-7, "θ = {theta}: left Jacobian vs FD {err_l:e}");
        assert!(err_r < 1e-7, "θ = {theta}: right Jacobian vs FD {err_r:e}");
        assert!(
            (so3::right_jacobian(&omega) - so3::left_jacobian(&omega).transpose())
                .abs()
                .max()
                < 1e-14
        );
    }
}

#[test]
fn inverse_jacobians_invert() {
    let mut rng = rng(7);
    for &theta in &[
        0.0,
        1e-8,
        1e-4,
        0.2,
        0.316,
        0.317,
        1.0,
        3.0,
        std::f64::consts::PI,
        5.0,
        6.0,
    ] {
        let omega = random_axis(&mut rng) * theta;
        let err_l = (so3::left_jacobian_inv(&omega) * so3::left_jacobian(&omega)
            - Matrix3::identity())
        .abs()
        .max();
        let err_r = (so3::right_jacobian_inv(&omega) * so3::right_jacobian(&omega)
            - Matrix3::identity())
        .abs()
        .max();
        assert!(err_l < 1e-12, "θ = {theta}: J_l⁻¹ J_l − I = {err_l:e}");
        assert!(err_r < 1e-12, "θ = {theta}: J_r⁻¹ J_r − I = {err_r:e}");
    }
}

#[test]
fn from_matrix_accepts_rotations_and_rejects_the_rest() {
    let r = so3::exp(&Vector3::new(0.4, -1.2, 0.7));
    // A rotation rounded to f32 is accepted and comes back orthonormal.
    let rounded = r.matrix().map(|x| x as f32 as f64);
    let back = so3::from_matrix(&rounded).expect("an f32-rounded rotation is a rotation");
    assert!(orthonormality_error(back.matrix()) < 1e-14);
    assert!((back.matrix() - r.matrix()).abs().max() < 1e-6);

    match so3::from_matrix(&(r.matrix() * 1.01)) {
        Err(LieError::NotOrthonormal { max_error, .. }) => assert!(max_error > 0.01),
        other => panic!("scaled matrix: {other:?}"),
    }
    let reflection = r.matrix() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
    let err = so3::from_matrix(&reflection).unwrap_err();
    assert!(
        matches!(err, LieError::Reflection { determinant } if (determinant + 1.0).abs() < 1e-12)
    );
    assert!(err.to_string().contains("determinant"), "{err}");

    let mut nan = *r.matrix();
    nan[(1, 2)] = f64::NAN;
    let err = so3::from_matrix(&nan).unwrap_err();
    assert!(
        matches!(err, LieError::NonFiniteMatrix { row: 1, col: 2, .. }),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        "3x3 matrix contains a non-finite value at row 1, column 2: NaN"
    );
}

#[test]
fn non_finite_rotation_vectors_are_errors() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let w = Vector3::new(0.1, bad, 0.0);
        assert!(matches!(
            so3::try_exp(&w),
            Err(LieError::NonFiniteRotationVector { .. })
        ));
        assert!(so3::try_exp_quaternion(&w).is_err());
    }
    let bad = Rotation3::from_matrix_unchecked(Matrix3::from_element(f64::NAN));
    assert!(so3::try_log(&bad).is_err());
}

#[test]
#[should_panic(expected = "lie::so3::exp: rotation vector contains a non-finite value")]
fn exp_of_a_nan_rotation_vector_panics_with_a_message() {
    let _ = so3::exp(&Vector3::new(f64::NAN, 0.0, 0.0));
}

proptest! {
    #[test]
    fn log_exp_round_trip(x in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64, theta in 0.0..3.1f64) {
        let v = Vector3::new(x, y, z);
        prop_assume!(v.norm() > 1e-3);
        let omega = v.normalize() * theta;
        let r = so3::exp(&omega);
        prop_assert!(orthonormality_error(r.matrix()) < 1e-12);
        prop_assert!((so3::log(&r) - omega).norm() < 1e-10);
    }
}
