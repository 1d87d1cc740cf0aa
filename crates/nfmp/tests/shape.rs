//! SDF scenes with joint-space motions (`nfmp::shape`, issue 15 item 2) on a toy task with a
//! known answer: spheres whose centre moves along x, each with a 2-joint trajectory that
//! depends on it; the signed distance of a sphere is closed-form.

use nfmp::shape::{
    ShapeDemo, ShapeInferConfig, ShapeTrainConfig, fit_shape_code, sdf_target, train_shape,
};
use nfmp::{Trajectory, mean_joint_error_deg};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const R: f64 = 0.08;

/// A sphere of radius 0.08 m at (cx, 0, 0.1): 400 surface points, 800 volume points in
/// [−0.3, 0.3]² × [−0.1, 0.5] with their exact signed distances; q1 = 0.4 + 2cx·sin(πt),
/// q2 = −0.2 + 3cx·t over 20 steps.
fn demo(cx: f64, rng: &mut ChaCha8Rng) -> ShapeDemo {
    let c = [cx, 0.0, 0.1];
    let surface = (0..400)
        .map(|_| {
            let v: [f64; 3] = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            [0, 1, 2].map(|i| c[i] + R * v[i] / n)
        })
        .collect();
    let volume = (0..800)
        .map(|_| {
            let p = [
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.1..0.5),
            ];
            let d = ((0..3).map(|i| (p[i] - c[i]).powi(2)).sum::<f64>()).sqrt() - R;
            (p, d)
        })
        .collect();
    let n = 20;
    let t: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
    let q = t
        .iter()
        .flat_map(|&t| {
            [
                0.4 + 2.0 * cx * (std::f64::consts::PI * t).sin(),
                -0.2 + 3.0 * cx * t,
            ]
        })
        .collect();
    ShapeDemo {
        surface,
        volume,
        trajectory: Trajectory::new(t, q, 2).unwrap(),
    }
}

#[test]
fn the_target_scales_by_five_and_clips_above_at_one() {
    assert_eq!(sdf_target(0.0), 0.0);
    assert!((sdf_target(0.1) - 0.5).abs() < 1e-7);
    assert_eq!(sdf_target(0.5), 1.0);
    // Negative distances (inside) are not clipped.
    assert!((sdf_target(-0.3) + 1.5).abs() < 1e-7);
}

#[test]
fn a_tiny_model_reproduces_its_spheres_and_finds_each_from_its_samples() {
    let mut rng = ChaCha8Rng::seed_from_u64(std::env::var("SEED").map_or(2, |v| v.parse().unwrap()));
    let centres: Vec<f64> = if std::env::var("ONE").is_ok() { vec![0.0, 0.5] } else { vec![-0.12, -0.04, 0.04, 0.12] };
    let demos: Vec<ShapeDemo> = centres.iter().map(|&c| demo(c, &mut rng)).collect();
    let mut cfg = ShapeTrainConfig::official();
    cfg.hidden = 32;
    cfg.latent_dim = 8;
    cfg.hyper_hidden = 16;
    cfg.epochs = 800;
    cfg.batch_size = 1;
    cfg.surface_points = 128;
    cfg.volume_points = 256;
    cfg.steps_per_demo = 20;
    if let Ok(v) = std::env::var("HID") { cfg.hidden = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("LRE") { cfg.lr_embeddings = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("BATCH") { cfg.batch_size = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("WCODE") { cfg.w_code = v.parse().unwrap(); }
    if let Ok(v) = std::env::var("EP") { cfg.epochs = v.parse().unwrap(); cfg.c2f_scale = 1500.0 / cfg.epochs as f64; }
    cfg.c2f_scale = 1500.0 / 800.0;
    let dev = candle_core::Device::Cpu;
    let (model, report) = train_shape(&demos, &cfg, &mut rng, &dev).unwrap();
    eprintln!("DEBUG {:?}", report.epochs.iter().step_by(50).collect::<Vec<_>>());
    let (first, last) = (report.epochs[0][0], report.epochs.last().unwrap()[0]);
    assert!(last < 0.1 * first, "loss {first} → {last}");
    let codes = model.embeddings().as_tensor().to_vec2::<f32>().unwrap();
    let icfg = ShapeInferConfig {
        surface_points: 128,
        volume_points: 256,
        ..ShapeInferConfig::default()
    };
    for (i, d) in demos.iter().enumerate() {
        // The training code's SDF, near the surface (|d| < 0.1 m, where the scaled target is
        // not clipped), is nearer its own sphere's than any other training sphere's.
        let pts: Vec<[f64; 3]> = d
            .volume
            .iter()
            .filter(|(_, s)| s.abs() < 0.1)
            .map(|(p, _)| *p)
            .collect();
        let pred = model.sdf_at(&codes[i], &pts).unwrap();
        let err_to = |c: f64| {
            pts.iter()
                .zip(&pred)
                .map(|(p, &v)| {
                    let truth = ((p[0] - c).powi(2) + p[1] * p[1] + (p[2] - 0.1).powi(2)).sqrt() - R;
                    (v as f64 - truth).abs()
                })
                .sum::<f64>()
                / pts.len() as f64
        };
        let own = err_to(centres[i]);
        let others = centres
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, &c)| err_to(c))
            .fold(f64::INFINITY, f64::min);
        eprintln!("DEBUG sphere {i}: {own} own, {others} others");
        assert!(own < 0.5 * others, "sphere {i}: mean SDF error {own} m to its own, {others} to the nearest other");
        // From its samples alone, the scene gets its own code and trajectory back.
        let (w, code) = fit_shape_code(&model, d, &icfg, &mut rng).unwrap();
        let best = (0..w.len()).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap();
        let traj = model.trajectory(&code, d.trajectory.t()).unwrap();
        let e = mean_joint_error_deg(&traj, &d.trajectory).unwrap();
        assert!(best == i && e < 3.0, "sphere {i}: weights {w:?}, {e:.2}°");
    }
}

#[test]
fn bad_demonstrations_are_errors_naming_them() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let dev = candle_core::Device::Cpu;
    let mut demos = vec![demo(0.0, &mut rng), demo(0.1, &mut rng)];
    demos[1].surface.clear();
    let e = train_shape(&demos, &ShapeTrainConfig::official(), &mut rng, &dev).unwrap_err();
    assert!(e.to_string().contains("demonstration 1"), "{e}");
    let mut demos = vec![demo(0.0, &mut rng), demo(0.1, &mut rng)];
    demos[0].volume[5].1 = f64::NAN;
    let e = train_shape(&demos, &ShapeTrainConfig::official(), &mut rng, &dev).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
}
