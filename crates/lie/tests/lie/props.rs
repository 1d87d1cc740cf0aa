//! Property tests of the group identities (proptest): exp ∘ log = id on random poses and rotations,
//! composition with the inverse, the inverse of a composition, associativity, and the adjoint
//! (T exp(ξ) T⁻¹ = exp(Ad_T ξ), Ad_{AB} = Ad_A Ad_B, Ad_{T⁻¹} = Ad_T⁻¹). The poses come from
//! nalgebra's own quaternion and translation types, not from this crate's exp map.

use lie::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6, se3, so3};
use proptest::prelude::*;

use super::pose_distance;

/// A pose from a (not necessarily unit) quaternion and a translation, built by nalgebra alone.
fn pose(q: [f64; 4], t: [f64; 3]) -> Option<Isometry3<f64>> {
    let q = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
    (q.norm() > 1e-3).then(|| {
        Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::new_normalize(q),
        )
    })
}

fn quat() -> impl Strategy<Value = [f64; 4]> {
    prop::array::uniform4(-1.0..1.0f64)
}

fn trans() -> impl Strategy<Value = [f64; 3]> {
    prop::array::uniform3(-3.0..3.0f64)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn se3_exp_of_log_is_the_identity(q in quat(), t in trans()) {
        let Some(a) = pose(q, t) else { return Ok(()) };
        let back = se3::exp(&se3::log(&a));
        prop_assert!(pose_distance(&back, &a) < 1e-9, "{} vs {}", back, a);
    }

    #[test]
    fn so3_exp_of_log_is_the_identity(q in quat()) {
        let Some(a) = pose(q, [0.0; 3]) else { return Ok(()) };
        let r = a.rotation.to_rotation_matrix();
        let back = so3::exp(&so3::log(&r));
        prop_assert!((back.matrix() - r.matrix()).abs().max() < 1e-9);
    }

    #[test]
    fn composition_with_the_inverse_is_the_identity(q in quat(), t in trans()) {
        let Some(a) = pose(q, t) else { return Ok(()) };
        let id = Isometry3::identity();
        prop_assert!(pose_distance(&se3::compose(&a, &se3::inverse(&a)), &id) < 1e-12);
        prop_assert!(pose_distance(&se3::compose(&se3::inverse(&a), &a), &id) < 1e-12);
        // The log of the identity reached through a composition is zero.
        prop_assert!(se3::log(&se3::compose(&a, &se3::inverse(&a))).norm() < 1e-12);
    }

    #[test]
    fn inverse_of_a_composition_reverses_the_order(
        qa in quat(), ta in trans(), qb in quat(), tb in trans(), qc in quat(), tc in trans()
    ) {
        let (Some(a), Some(b), Some(c)) = (pose(qa, ta), pose(qb, tb), pose(qc, tc)) else {
            return Ok(());
        };
        let lhs = se3::inverse(&se3::compose(&a, &b));
        let rhs = se3::compose(&se3::inverse(&b), &se3::inverse(&a));
        prop_assert!(pose_distance(&lhs, &rhs) < 1e-12);
        let left = se3::compose(&se3::compose(&a, &b), &c);
        let right = se3::compose(&a, &se3::compose(&b, &c));
        prop_assert!(pose_distance(&left, &right) < 1e-11);
        // Points: (a b) p = a (b p), against nalgebra's matrices.
        let p = nalgebra::Point3::new(tc[0], tb[1], ta[2]);
        let via = se3::transform_point(&se3::compose(&a, &b), &p);
        let m = a.to_homogeneous() * b.to_homogeneous() * p.to_homogeneous();
        prop_assert!((via.coords - m.xyz()).norm() < 1e-11);
    }

    #[test]
    fn adjoint_conjugates_the_exp_map(
        q in quat(), t in trans(), w in prop::array::uniform3(-2.0..2.0f64), v in trans()
    ) {
        let Some(a) = pose(q, t) else { return Ok(()) };
        let xi = se3::twist(&Vector3::from(w), &Vector3::from(v));
        let conj = se3::compose(&se3::compose(&a, &se3::exp(&xi)), &se3::inverse(&a));
        let via_ad = se3::exp(&(se3::adjoint(&a) * xi));
        prop_assert!(pose_distance(&conj, &via_ad) < 1e-9, "{} vs {}", conj, via_ad);
    }

    #[test]
    fn adjoint_is_a_homomorphism(qa in quat(), ta in trans(), qb in quat(), tb in trans()) {
        let (Some(a), Some(b)) = (pose(qa, ta), pose(qb, tb)) else { return Ok(()) };
        let ab = se3::adjoint(&se3::compose(&a, &b));
        let prod = se3::adjoint(&a) * se3::adjoint(&b);
        prop_assert!((ab - prod).abs().max() < 1e-11);
        let inv = se3::adjoint(&se3::inverse(&a));
        let id = inv * se3::adjoint(&a);
        prop_assert!((id - nalgebra::Matrix6::<f64>::identity()).abs().max() < 1e-11);
        // Ad_T of a pure twist direction equals the conjugated hat matrix (T hat(ξ) T⁻¹).
        let xi = Vector6::new(0.3, -0.2, 0.1, 1.0, 2.0, -1.0);
        let lhs = se3::hat(&(se3::adjoint(&a) * xi));
        let rhs = a.to_homogeneous() * se3::hat(&xi) * a.inverse().to_homogeneous();
        prop_assert!((lhs - rhs).abs().max() < 1e-11);
    }
}
