//! The tensor exp map (feature `tensor`) against the f64 [`lie::se3::exp`], and its gradient against central finite
//! differences of the f64 map, including twists with θ = 0 and θ = 1e-4 and across the series threshold θ² = 1.

use candle_core::{DType, Device, Tensor, Var};
use lie::{Isometry3, Point3, Vector6, se3, tensor};
use rand::Rng;

use crate::{random_pose, random_twist_with_angle, random_vector, rng};

/// Twists covering θ = 0, tiny angles, both sides of the series threshold, large angles and π.
fn test_twists() -> Vec<Vector6<f64>> {
    let mut rng = rng(31);
    let mut twists = vec![
        Vector6::zeros(),
        Vector6::new(0.0, 0.0, 0.0, 0.3, -0.2, 0.5),
    ];
    for theta in [
        0.0,
        1e-8,
        1e-4,
        1e-2,
        0.5,
        0.999,
        1.0,
        1.001,
        2.0,
        3.0,
        std::f64::consts::PI,
    ] {
        twists.push(random_twist_with_angle(&mut rng, theta));
    }
    twists
}

fn to_tensor(twists: &[Vector6<f64>], dtype: DType) -> Tensor {
    let data: Vec<f64> = twists
        .iter()
        .flat_map(|x| x.iter().copied().collect::<Vec<_>>())
        .collect();
    Tensor::from_vec(data, (twists.len(), 6), &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap()
}

/// The 3×4 block of an f64 pose, row-major.
fn block(pose: &Isometry3<f64>) -> [f64; 12] {
    let m = se3::to_matrix(pose);
    std::array::from_fn(|k| m[(k / 4, k % 4)])
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn tensor_exp_matches_the_f64_exp() {
    let twists = test_twists();
    for (dtype, tol) in [(DType::F32, 1e-5), (DType::F64, 1e-13)] {
        let out = tensor::se3_exp(&to_tensor(&twists, dtype)).unwrap();
        assert_eq!(out.dims(), &[twists.len(), 3, 4]);
        let got: Vec<f64> = out
            .to_dtype(DType::F64)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (i, xi) in twists.iter().enumerate() {
            let want = block(&se3::exp(xi));
            let err = max_abs_diff(&got[12 * i..12 * i + 12], &want);
            assert!(err < tol, "{dtype:?}, twist {xi}: |tensor − f64| = {err:e}");
        }
        // The inverse is exp(−ξ) = exp(ξ)⁻¹, and invert_rot_trans agrees with it.
        let inv: Vec<f64> = tensor::se3_exp_inverse(&to_tensor(&twists, dtype))
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let inv2: Vec<f64> = tensor::invert_rot_trans(&out)
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (i, xi) in twists.iter().enumerate() {
            let want = block(&se3::exp(xi).inverse());
            assert!(max_abs_diff(&inv[12 * i..12 * i + 12], &want) < tol * 10.0);
            assert!(max_abs_diff(&inv2[12 * i..12 * i + 12], &want) < tol * 10.0);
        }
    }
}

/// Loss L(ξ) = Σ weights ⊙ [R | p](ξ) computed by the f64 nalgebra exp map.
fn loss_f64(twists: &[Vector6<f64>], weights: &[f64]) -> f64 {
    twists
        .iter()
        .enumerate()
        .map(|(i, xi)| {
            block(&se3::exp(xi))
                .iter()
                .zip(&weights[12 * i..])
                .map(|(a, w)| a * w)
                .sum::<f64>()
        })
        .sum()
}

#[test]
fn gradient_matches_central_finite_differences_including_theta_zero() {
    let twists = test_twists();
    let mut rng = rng(32);
    let weights: Vec<f64> = (0..12 * twists.len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let w = Tensor::from_vec(weights.clone(), (twists.len(), 3, 4), &Device::Cpu).unwrap();

    let var = Var::from_tensor(&to_tensor(&twists, DType::F64)).unwrap();
    let loss = tensor::se3_exp(var.as_tensor())
        .unwrap()
        .mul(&w)
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = loss.backward().unwrap();
    let grad: Vec<f64> = grads
        .get(&var)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();

    let eps = 1e-6;
    for i in 0..twists.len() {
        for k in 0..6 {
            let mut plus = twists.clone();
            plus[i][k] += eps;
            let mut minus = twists.clone();
            minus[i][k] -= eps;
            let fd = (loss_f64(&plus, &weights) - loss_f64(&minus, &weights)) / (2.0 * eps);
            let g = grad[6 * i + k];
            assert!(g.is_finite(), "twist {}: gradient {k} is {g}", twists[i]);
            assert!(
                (g - fd).abs() < 1e-7,
                "twist {} (θ = {:e}), component {k}: autograd {g} vs FD {fd}",
                twists[i],
                twists[i].fixed_rows::<3>(0).norm()
            );
        }
    }
}

#[test]
fn f32_gradient_is_finite_and_close_at_theta_zero() {
    let twists = [
        Vector6::zeros(),
        Vector6::new(1e-4, 0.0, 0.0, 0.1, 0.2, 0.3),
    ];
    let var = Var::from_tensor(&to_tensor(&twists, DType::F32)).unwrap();
    let points = Tensor::new(&[[[1.0f32, 2.0, 3.0]], [[-1.0, 0.5, 2.0]]], &Device::Cpu).unwrap();
    let moved =
        tensor::transform_points(&tensor::se3_exp(var.as_tensor()).unwrap(), &points).unwrap();
    let grads = moved.sum_all().unwrap().backward().unwrap();
    let grad: Vec<f32> = grads
        .get(&var)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    // Analytic at ξ = 0: d(R x + p)/dω = −[x], d/dt = I; summed over output coordinates:
    // ∂/∂ω = (1,1,1)ᵀ(−[x]) = x × (1,1,1), ∂/∂t = (1, 1, 1).
    let x = [1.0f32, 2.0, 3.0];
    let want = [x[1] - x[2], x[2] - x[0], x[0] - x[1], 1.0, 1.0, 1.0];
    for k in 0..6 {
        assert!(
            (grad[k] - want[k]).abs() < 1e-5,
            "component {k}: {} vs {}",
            grad[k],
            want[k]
        );
    }
    assert!(grad.iter().all(|g| g.is_finite()));
}

#[test]
fn transform_points_matches_nalgebra_and_its_gradient_matches_fd() {
    let mut rng = rng(33);
    let poses: Vec<Isometry3<f64>> = (0..4).map(|_| random_pose(&mut rng)).collect();
    let n = 5;
    let points: Vec<Vec<Point3<f64>>> = (0..4)
        .map(|_| {
            (0..n)
                .map(|_| Point3::from(random_vector(&mut rng, 1.0)))
                .collect()
        })
        .collect();
    let flat: Vec<f64> = points
        .iter()
        .flatten()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    let pts = Tensor::from_vec(flat, (4, n, 3), &Device::Cpu).unwrap();
    let rt = tensor::rot_trans_from_isometries(&poses, DType::F64, &Device::Cpu).unwrap();
    let moved = tensor::transform_points(&rt, &pts)
        .unwrap()
        .to_vec3::<f64>()
        .unwrap();
    for b in 0..4 {
        for j in 0..n {
            let want = poses[b] * points[b][j];
            let got = &moved[b][j];
            assert!((want - Point3::new(got[0], got[1], got[2])).norm() < 1e-14);
        }
    }
    // Round trip through the tensor crossing, validated.
    let back = tensor::isometries_from_rot_trans(&rt).unwrap();
    for (a, b) in back.iter().zip(&poses) {
        assert!(crate::pose_distance(a, b) < 1e-14);
    }
    // Gradient of Σ transform(exp(ξ), x) w.r.t. ξ against FD of the f64 maps.
    let twists: Vec<Vector6<f64>> = poses.iter().map(se3::log).collect();
    let var = Var::from_tensor(
        &tensor::twists_from_isometries(&poses, DType::F64, &Device::Cpu).unwrap(),
    )
    .unwrap();
    let out = tensor::transform_points(&tensor::se3_exp(var.as_tensor()).unwrap(), &pts).unwrap();
    let grad: Vec<f64> = out
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap()
        .get(&var)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let loss = |b: usize, xi: &Vector6<f64>| -> f64 {
        let pose = se3::exp(xi);
        points[b]
            .iter()
            .map(|p| (pose * p).coords.norm_squared())
            .sum()
    };
    let eps = 1e-6;
    for b in 0..4 {
        for k in 0..6 {
            let (mut plus, mut minus) = (twists[b], twists[b]);
            plus[k] += eps;
            minus[k] -= eps;
            let fd = (loss(b, &plus) - loss(b, &minus)) / (2.0 * eps);
            assert!(
                (grad[6 * b + k] - fd).abs() < 1e-6,
                "pose {b}, component {k}: {} vs {fd}",
                grad[6 * b + k]
            );
        }
    }
}

#[test]
fn bad_shapes_and_dtypes_are_errors() {
    let dev = Device::Cpu;
    let e = tensor::se3_exp(&Tensor::zeros((3, 5), DType::F32, &dev).unwrap()).unwrap_err();
    assert!(e.to_string().contains("expected (batch, 6)"), "{e}");
    assert!(tensor::se3_exp(&Tensor::zeros((3, 6), DType::U32, &dev).unwrap()).is_err());
    let rt = Tensor::zeros((2, 3, 4), DType::F32, &dev).unwrap();
    let e = tensor::transform_points(&rt, &Tensor::zeros((3, 4, 3), DType::F32, &dev).unwrap())
        .unwrap_err();
    assert!(e.to_string().contains("expected (2, n, 3)"), "{e}");
    let e = tensor::transform_points(&rt, &Tensor::zeros((2, 4, 3), DType::F64, &dev).unwrap())
        .unwrap_err();
    assert!(e.to_string().contains("F64"), "{e}");
    assert!(
        tensor::transform_points(&Tensor::zeros((2, 3, 3), DType::F32, &dev).unwrap(), &rt)
            .is_err()
    );
    // A block that is not a rotation is rejected at the crossing back to f64.
    let e = tensor::isometries_from_rot_trans(&rt).unwrap_err();
    assert!(
        e.to_string()
            .contains("pose 0 of the batch: rotation block is not orthonormal"),
        "{e}"
    );
}
