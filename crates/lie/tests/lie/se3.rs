//! SE(3): exp against the matrix exponential of the 4×4 twist matrix, log/exp round trips at the special angles,
//! Jacobians against central finite differences, the adjoint identity, geodesic interpolation, validated construction.

use lie::{Isometry3, LieError, Matrix4, Matrix6, Point3, Quaternion, Vector3, Vector6, se3, so3};
use proptest::prelude::*;

use crate::{
    SPECIAL_ANGLES, pose_distance, random_pose, random_twist_with_angle, random_vector, rng,
};

#[test]
fn exp_matches_the_matrix_exponential() {
    let mut rng = rng(11);
    let mut angles = SPECIAL_ANGLES.to_vec();
    angles.extend([5.0, 10.0]);
    for &theta in &angles {
        for _ in 0..5 {
            let xi = random_twist_with_angle(&mut rng, theta);
            // nalgebra's Padé scaling-and-squaring exponential of the 4×4 matrix: an independent algorithm.
            let truth = se3::hat(&xi).exp();
            let got = se3::to_matrix(&se3::exp(&xi));
            let err = (got - truth).abs().max();
            assert!(err < 1e-11, "θ = {theta}: |exp(ξ) − expm(ξ^)| = {err:e}");
        }
    }
}

#[test]
fn exp_uses_rodrigues_for_rotation_and_the_left_jacobian_for_translation() {
    let mut rng = rng(12);
    for &theta in &SPECIAL_ANGLES {
        let xi = random_twist_with_angle(&mut rng, theta);
        let (omega, t) = (se3::rotation_part(&xi), se3::translation_part(&xi));
        let pose = se3::exp(&xi);
        let r = pose.rotation.to_rotation_matrix();
        assert!((r.matrix() - so3::exp(&omega).matrix()).abs().max() < 1e-12);
        assert!(
            (r.matrix().transpose() * r.matrix() - lie::Matrix3::identity())
                .abs()
                .max()
                < 1e-12
        );
        assert!((pose.translation.vector - so3::left_jacobian(&omega) * t).norm() < 1e-14);
    }
}

#[test]
fn log_inverts_exp_at_the_special_angles() {
    let mut rng = rng(13);
    for &theta in &SPECIAL_ANGLES {
        for _ in 0..10 {
            let xi = random_twist_with_angle(&mut rng, theta);
            let pose = se3::exp(&xi);
            let back = se3::log(&pose);
            if theta == std::f64::consts::PI {
                // At θ = π the logarithm is ambiguous (ω vs −ω): compare the poses.
                let err = pose_distance(&se3::exp(&back), &pose);
                assert!(err < 1e-12, "θ = π: exp(log(T)) differs from T by {err:e}");
            } else {
                let err = (back - xi).norm();
                assert!(err < 1e-8, "θ = {theta}: |log(exp(ξ)) − ξ| = {err:e}");
            }
        }
    }
}

#[test]
fn exp_inverts_log_on_random_poses() {
    let mut rng = rng(14);
    for _ in 0..200 {
        let a_from_b = random_pose(&mut rng);
        let err = pose_distance(&se3::exp(&se3::log(&a_from_b)), &a_from_b);
        assert!(err < 1e-12, "{err:e}");
    }
}

#[test]
fn adjoint_conjugates_twists() {
    let mut rng = rng(15);
    for _ in 0..50 {
        let a_from_b = random_pose(&mut rng);
        let xi = random_twist_with_angle(&mut rng, 1.0);
        let conjugated = a_from_b * se3::exp(&xi) * a_from_b.inverse();
        let err = (se3::adjoint(&a_from_b) * xi - se3::log(&conjugated)).norm();
        assert!(err < 1e-11, "{err:e}");
    }
    // Ad is a homomorphism: Ad(T1 T2) = Ad(T1) Ad(T2), Ad(T⁻¹) = Ad(T)⁻¹.
    let (t1, t2) = (random_pose(&mut rng), random_pose(&mut rng));
    assert!(
        (se3::adjoint(&(t1 * t2)) - se3::adjoint(&t1) * se3::adjoint(&t2))
            .abs()
            .max()
            < 1e-12
    );
    assert!(
        (se3::adjoint(&t1.inverse()) * se3::adjoint(&t1) - Matrix6::identity())
            .abs()
            .max()
            < 1e-12
    );
}

const FD_STEP: f64 = 1e-6;

/// Central finite differences of log(exp(ξ ± ε eᵢ) exp(ξ)⁻¹) (left) or log(exp(ξ)⁻¹ exp(ξ ± ε eᵢ)) (right).
fn jacobian_fd(xi: &Vector6<f64>, left: bool) -> Matrix6<f64> {
    let inv = se3::exp(xi).inverse();
    let relative = |x: &Vector6<f64>| {
        if left {
            se3::log(&(se3::exp(x) * inv))
        } else {
            se3::log(&(inv * se3::exp(x)))
        }
    };
    let mut j = Matrix6::zeros();
    for col in 0..6 {
        let e = Vector6::ith(col, FD_STEP);
        let column = (relative(&(xi + e)) - relative(&(xi - e))) / (2.0 * FD_STEP);
        j.set_column(col, &column);
    }
    j
}

#[test]
fn jacobians_match_central_finite_differences() {
    let mut rng = rng(16);
    for &theta in &[0.0, 1e-8, 1e-4, 0.3, 1.0, 1.9, 2.1, 3.0] {
        for _ in 0..3 {
            let xi = random_twist_with_angle(&mut rng, theta);
            let err_l = (se3::left_jacobian(&xi) - jacobian_fd(&xi, true))
                .abs()
                .max();
            let err_r = (se3::right_jacobian(&xi) - jacobian_fd(&xi, false))
                .abs()
                .max();
            assert!(err_l < 1e-7, "θ = {theta}: left Jacobian vs FD {err_l:e}");
            assert!(err_r < 1e-7, "θ = {theta}: right Jacobian vs FD {err_r:e}");
        }
    }
}

#[test]
fn log_derivative_under_left_perturbation_is_the_inverse_left_jacobian() {
    let mut rng = rng(17);
    for &theta in &[0.0, 1e-4, 0.5, 2.5] {
        let xi = random_twist_with_angle(&mut rng, theta);
        let pose = se3::exp(&xi);
        let mut fd = Matrix6::zeros();
        for col in 0..6 {
            let e = Vector6::ith(col, FD_STEP);
            let column = (se3::log(&(se3::exp(&e) * pose)) - se3::log(&(se3::exp(&-e) * pose)))
                / (2.0 * FD_STEP);
            fd.set_column(col, &column);
        }
        let err = (se3::left_jacobian_inv(&xi) - fd).abs().max();
        assert!(err < 1e-7, "θ = {theta}: {err:e}");
        let err_inv = (se3::left_jacobian_inv(&xi) * se3::left_jacobian(&xi) - Matrix6::identity())
            .abs()
            .max();
        assert!(err_inv < 1e-12);
        let err_rinv = (se3::right_jacobian_inv(&xi) * se3::right_jacobian(&xi)
            - Matrix6::identity())
        .abs()
        .max();
        assert!(err_rinv < 1e-12);
    }
}

#[test]
fn interpolation_hits_the_endpoints_and_halves_the_motion() {
    let mut rng = rng(18);
    for _ in 0..50 {
        let a_from_start = random_pose(&mut rng);
        let a_from_end = a_from_start * se3::exp(&random_twist_with_angle(&mut rng, 2.5));
        assert!(
            pose_distance(
                &se3::interpolate(&a_from_start, &a_from_end, 0.0),
                &a_from_start
            ) < 1e-12
        );
        assert!(
            pose_distance(
                &se3::interpolate(&a_from_start, &a_from_end, 1.0),
                &a_from_end
            ) < 1e-12
        );
        // The midpoint M halves the relative motion: (start⁻¹ M)² = start⁻¹ end, i.e. M start⁻¹ M = end.
        let mid = se3::interpolate(&a_from_start, &a_from_end, 0.5);
        assert!(pose_distance(&(mid * a_from_start.inverse() * mid), &a_from_end) < 1e-11);
        // Constant twist: the step from s = 0.25 to 0.5 equals the step from 0.5 to 0.75.
        let q1 = se3::interpolate(&a_from_start, &a_from_end, 0.25);
        let q3 = se3::interpolate(&a_from_start, &a_from_end, 0.75);
        assert!(pose_distance(&(q1.inverse() * mid), &(mid.inverse() * q3)) < 1e-11);
    }
    // A pure translation is interpolated linearly.
    let start = Isometry3::translation(1.0, 2.0, 3.0);
    let end = Isometry3::translation(3.0, -2.0, 5.0);
    let p = se3::interpolate(&start, &end, 0.25);
    assert!((p.translation.vector - Vector3::new(1.5, 1.0, 3.5)).norm() < 1e-14);
}

#[test]
fn matrices_and_quaternions_round_trip() {
    let mut rng = rng(19);
    for _ in 0..20 {
        let a_from_b = random_pose(&mut rng);
        let m = se3::to_matrix(&a_from_b);
        let back = se3::from_matrix(&m).expect("a pose's own matrix is valid");
        assert!(pose_distance(&back, &a_from_b) < 1e-14);
        let (q, t) = se3::to_quat_translation(&a_from_b);
        let back =
            se3::from_quat_translation(q.quaternion(), &t).expect("a unit quaternion is valid");
        assert!(pose_distance(&back, &a_from_b) < 1e-15);
        // Composition, inversion and action on points agree with 4×4 matrix algebra.
        let b_from_c = random_pose(&mut rng);
        let a_from_c = se3::compose(&a_from_b, &b_from_c);
        assert!(
            (se3::to_matrix(&a_from_c) - m * se3::to_matrix(&b_from_c))
                .abs()
                .max()
                < 1e-12
        );
        assert!(
            (se3::to_matrix(&se3::inverse(&a_from_b)) - m.try_inverse().unwrap())
                .abs()
                .max()
                < 1e-12
        );
        let p_b = Point3::from(random_vector(&mut rng, 1.0));
        let p_a = m * p_b.to_homogeneous();
        assert!((se3::transform_point(&a_from_b, &p_b).to_homogeneous() - p_a).norm() < 1e-12);
        let v_b = random_vector(&mut rng, 1.0);
        assert!(
            (se3::transform_vector(&a_from_b, &v_b) - m.fixed_view::<3, 3>(0, 0) * v_b).norm()
                < 1e-12
        );
    }
}

#[test]
fn from_matrix_rejects_bad_matrices_with_clear_messages() {
    let m = se3::to_matrix(&se3::exp(&Vector6::new(0.3, 0.2, -0.1, 1.0, 2.0, 3.0)));

    let mut bad_row = m;
    bad_row[(3, 3)] = 2.0;
    let err = se3::from_matrix(&bad_row).unwrap_err();
    assert!(matches!(err, LieError::BadHomogeneousRow { .. }));
    assert!(
        err.to_string()
            .starts_with("last row of the homogeneous matrix is [0.0, 0.0, 0.0, 2.0]"),
        "{err}"
    );

    let mut sheared = m;
    sheared[(0, 1)] += 0.1;
    let err = se3::from_matrix(&sheared).unwrap_err();
    assert!(matches!(err, LieError::NotOrthonormal { .. }));
    assert!(err.to_string().contains("not orthonormal"), "{err}");

    let mut reflected = m;
    for row in 0..3 {
        reflected[(row, 2)] = -reflected[(row, 2)];
    }
    assert!(matches!(
        se3::from_matrix(&reflected),
        Err(LieError::Reflection { .. })
    ));

    let mut infinite = m;
    infinite[(2, 3)] = f64::INFINITY;
    assert!(matches!(
        se3::from_matrix(&infinite),
        Err(LieError::NonFiniteMatrix { row: 2, col: 3, .. })
    ));

    // Within an explicit tolerance a slightly sheared matrix is accepted and comes back a rotation.
    let mut nearly = m;
    nearly[(0, 1)] += 1e-4;
    assert!(se3::from_matrix(&nearly).is_err());
    let pose = se3::from_matrix_with_tolerance(&nearly, 1e-3).expect("within 1e-3");
    let r = pose.rotation.to_rotation_matrix();
    assert!(
        (r.matrix().transpose() * r.matrix() - lie::Matrix3::identity())
            .abs()
            .max()
            < 1e-14
    );
    assert_eq!(
        se3::to_matrix(&pose).row(3),
        Matrix4::<f64>::identity().row(3)
    );
}

#[test]
fn from_quat_translation_rejects_bad_quaternions() {
    let t = Vector3::new(1.0, 2.0, 3.0);
    let err = se3::from_quat_translation(&Quaternion::new(2.0, 0.0, 0.0, 0.0), &t).unwrap_err();
    assert!(matches!(err, LieError::NotUnitQuaternion { norm, .. } if (norm - 2.0).abs() < 1e-15));
    let err = se3::from_quat_translation(&Quaternion::new(0.0, 0.0, 0.0, 0.0), &t).unwrap_err();
    assert!(matches!(err, LieError::NotUnitQuaternion { .. }));
    let err =
        se3::from_quat_translation(&Quaternion::new(f64::NAN, 0.0, 0.0, 0.0), &t).unwrap_err();
    assert!(matches!(err, LieError::NonFinitePose { .. }));
    let err = se3::from_quat_translation(
        &Quaternion::new(1.0, 0.0, 0.0, 0.0),
        &Vector3::new(0.0, f64::NAN, 0.0),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("pose contains a non-finite value"),
        "{err}"
    );
    // A quaternion stored in f32 is accepted and normalised.
    let q = Quaternion::new(0.5f32 as f64, 0.5, 0.5, (0.5f64 + 1e-7) as f32 as f64);
    let pose = se3::from_quat_translation(&q, &t).expect("f32-rounded unit quaternion");
    assert!((pose.rotation.norm() - 1.0).abs() < 1e-15);
}

#[test]
fn non_finite_twists_and_poses_are_errors() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for i in 0..6 {
            let mut xi = Vector6::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6);
            xi[i] = bad;
            let err = se3::try_exp(&xi).unwrap_err();
            assert!(matches!(err, LieError::NonFiniteTwist { .. }), "{err:?}");
        }
    }
    let err = se3::try_exp(&Vector6::new(0.0, 0.0, 0.0, f64::NAN, 0.0, 0.0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "twist <omega, t> contains a non-finite value: [0.0, 0.0, 0.0, NaN, 0.0, 0.0]"
    );
    let bad_pose = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(matches!(
        se3::try_log(&bad_pose),
        Err(LieError::NonFinitePose { .. })
    ));
}

#[test]
#[should_panic(expected = "lie::se3::exp: twist <omega, t> contains a non-finite value")]
fn exp_of_a_nan_twist_panics_with_a_message() {
    let _ = se3::exp(&Vector6::new(0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0));
}

#[test]
fn hat_and_vee_are_inverse() {
    let xi = Vector6::new(0.1, -0.2, 0.3, 1.0, -2.0, 3.0);
    let m = se3::hat(&xi);
    assert_eq!(se3::vee(&m), xi);
    assert_eq!(m.row(3), Matrix4::<f64>::zeros().row(3));
    assert_eq!(m[(0, 3)], 1.0);
    assert_eq!(m[(2, 1)], 0.1);
}

proptest! {
    #[test]
    fn log_exp_round_trip(w in prop::array::uniform3(-1.8..1.8f64), t in prop::array::uniform3(-5.0..5.0f64)) {
        let xi = Vector6::new(w[0], w[1], w[2], t[0], t[1], t[2]);
        prop_assume!(Vector3::from(w).norm() < std::f64::consts::PI - 1e-3);
        let back = se3::log(&se3::exp(&xi));
        prop_assert!((back - xi).norm() < 1e-9, "{} vs {}", back, xi);
    }

    #[test]
    fn exp_of_negated_twist_is_the_inverse(w in prop::array::uniform3(-3.0..3.0f64), t in prop::array::uniform3(-5.0..5.0f64)) {
        let xi = Vector6::new(w[0], w[1], w[2], t[0], t[1], t[2]);
        prop_assert!(pose_distance(&se3::exp(&-xi), &se3::exp(&xi).inverse()) < 1e-12);
    }
}
