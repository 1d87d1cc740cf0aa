//! Integration tests of `nf-core`: an auto-decoder of 2-D circle SDFs with test-time
//! optimisation of a held-out circle (the interpolation claim of thesis §2.2), and a
//! convex-hull fit that recovers known mixing weights (thesis Eq. 4.2).

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarMap;
use nf_core::{
    Adam, ConvexHull, EmbeddingInit, FieldConfig, HyperNetworkConfig, ParamGroup, embedding_table,
    field, hypernetwork, l2_regulariser, seeded_var_builder, test_time_optimise, zero_codes,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `n` points uniform in [−1, 1]², `(n, 2)`, as f32.
fn square_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f32; 2]> {
    (0..n)
        .map(|_| {
            [
                rng.random_range(-1.0f32..1.0),
                rng.random_range(-1.0f32..1.0),
            ]
        })
        .collect()
}

/// Points `(B, N, 2)` and exact circle SDFs |x| − r `(B, N, 1)` for radii `radii`.
fn circle_batch(pts: &[[f32; 2]], radii: &[f32], dev: &Device) -> Result<(Tensor, Tensor)> {
    let (b, n) = (radii.len(), pts.len());
    let mut xs = Vec::with_capacity(b * n * 2);
    let mut ys = Vec::with_capacity(b * n);
    for &r in radii {
        for p in pts {
            xs.extend_from_slice(p);
            ys.push((p[0] * p[0] + p[1] * p[1]).sqrt() - r);
        }
    }
    Ok((
        Tensor::from_vec(xs, (b, n, 2), dev)?,
        Tensor::from_vec(ys, (b, n, 1), dev)?,
    ))
}

#[test]
fn auto_decoder_fits_circles_and_test_time_optimisation_interpolates() -> Result<()> {
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let varmap = VarMap::new();
    let vb = seeded_var_builder(&varmap, &mut rng, DType::F32, &dev);
    // Training radii 0.20, 0.25, …, 0.55; held-out 0.375 lies midway between two of them.
    let radii: Vec<f32> = (0..8).map(|i| 0.2 + 0.05 * i as f32).collect();
    let held_out = 0.375f32;
    let latent = 4;
    let fcfg = FieldConfig {
        in_dim: 2,
        out_dim: 1,
        hidden: vec![32, 32],
        n_bands: 0,
        lipschitz: false,
    };
    let sdf = field(&fcfg, vb.pp("sdf"))?;
    let hcfg = HyperNetworkConfig {
        latent_dim: latent,
        hidden: vec![32],
    };
    let hyper = hypernetwork(&hcfg, &fcfg.layer_dims(), vb.pp("hyper"))?;
    let codes = embedding_table(
        8,
        latent,
        EmbeddingInit::Normal { std: 0.1 },
        vb.pp("codes"),
    )?;
    let mut opt = Adam::new(vec![
        ParamGroup::new(hyper.vars()?, 1e-3),
        ParamGroup::new(vec![codes.var()?], 1e-2),
    ])?;
    let idx: Vec<u32> = (0..8).collect();
    let steps = std::env::var("NF_CIRCLE_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(400);
    for _ in 0..steps {
        let pts = square_points(&mut rng, 256);
        let (x, y) = circle_batch(&pts, &radii, &dev)?;
        let z = codes.lookup(&idx)?;
        let pred = sdf.forward_generated(&hyper.forward(&z)?, &x, 0.0)?;
        let loss = ((pred - y)?.abs()?.mean_all()? + (l2_regulariser(&z)? * 1e-3)?)?;
        opt.backward_step(&loss)?;
    }
    // Training error on fresh points.
    let eval_pts = square_points(&mut rng, 2000);
    let (x, y) = circle_batch(&eval_pts, &radii, &dev)?;
    let pred = sdf.forward_generated(&hyper.forward(&codes.lookup(&idx)?)?, &x, 0.0)?;
    let train_err = (pred - y)?.abs()?.mean_all()?.to_scalar::<f32>()?;
    println!("mean |sdf error| over the 8 training circles: {train_err:.4}");
    assert!(train_err < 0.015, "training fit error {train_err}");

    // Test-time optimisation: only a fresh zero code, network frozen.
    let frozen_before = hyper.vars()?[0]
        .as_tensor()
        .flatten_all()?
        .to_vec1::<f32>()?;
    let z = zero_codes(1, latent, DType::F32, &dev)?;
    let mut tto_rng = ChaCha8Rng::seed_from_u64(7);
    let traj = test_time_optimise(vec![ParamGroup::new(vec![z.clone()], 1e-2)], 300, |_| {
        let pts = square_points(&mut tto_rng, 256);
        let (x, y) = circle_batch(&pts, &[held_out], &dev)?;
        let pred = sdf.forward_generated(&hyper.forward(z.as_tensor())?, &x, 0.0)?;
        (pred - y)?.abs()?.mean_all()
    })?;
    let (x, y) = circle_batch(&eval_pts, &[held_out], &dev)?;
    let pred = sdf.forward_generated(&hyper.forward(z.as_tensor())?, &x, 0.0)?;
    let held_err = (&pred - &y)?.abs()?.mean_all()?.to_scalar::<f32>()?;
    // Radius implied by the fitted field: mean over points of |x| − f(x).
    let norms = x.sqr()?.sum_keepdim(2)?.sqrt()?;
    let r_hat = (norms - pred)?.mean_all()?.to_scalar::<f32>()?;
    println!(
        "held-out r = {held_out}: loss {:.4} -> {:.4}, mean |sdf error| {held_err:.4}, implied radius {r_hat:.4}",
        traj[0],
        traj[traj.len() - 1]
    );
    assert!(traj[traj.len() - 1] < 0.5 * traj[0]);
    assert_eq!(
        hyper.vars()?[0]
            .as_tensor()
            .flatten_all()?
            .to_vec1::<f32>()?,
        frozen_before
    );
    assert!(held_err < 0.01, "held-out fit error {held_err}");
    // Interpolation, not snapping: closer to 0.375 than to either neighbour 0.35 / 0.40.
    assert!((r_hat - held_out).abs() < 0.0125, "implied radius {r_hat}");
    Ok(())
}

#[test]
fn convex_hull_fit_recovers_known_mixing_weights() -> Result<()> {
    // Five affinely independent codes in ℝ⁴ and an injective linear "decoder" A (8×4):
    // y = A·z has the unique convex solution w* for observations y* = A·(w*ᵀE).
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let gauss = |rng: &mut ChaCha8Rng, n: usize| -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-1.0f64..1.0)).collect()
    };
    let basis = Tensor::from_vec(gauss(&mut rng, 20), (5, 4), &dev)?;
    let a = Tensor::from_vec(gauss(&mut rng, 32), (4, 8), &dev)?;
    let w_true = [0.05f64, 0.1, 0.2, 0.25, 0.4];
    let target = Tensor::new(&[w_true], &dev)?.matmul(&basis)?.matmul(&a)?;
    let hull = ConvexHull::new(&basis, 1)?;
    let traj = test_time_optimise(
        vec![ParamGroup::new(vec![hull.logits().clone()], 0.1)],
        600,
        |_| (hull.codes()?.matmul(&a)? - &target)?.sqr()?.mean_all(),
    )?;
    let w = hull.weights()?.to_vec2::<f64>()?[0].clone();
    let err = w
        .iter()
        .zip(w_true)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "convex hull: loss {:.2e} -> {:.2e}, weights {w:?}, max error {err:.2e}",
        traj[0], traj[600]
    );
    assert!(err < 1e-6, "mixing weights {w:?} vs {w_true:?}");
    Ok(())
}
