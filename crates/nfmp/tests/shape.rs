//! SDF scenes with joint-space motions (`nfmp::shape`, issue 15 item 2) on a toy task with a
//! known answer: spheres whose centre moves along x, each with a 2-joint trajectory that
//! depends on it; the signed distance of a sphere is closed-form.

use nfmp::shape::{
    ShapeDemo, ShapeInferConfig, ShapeTrainConfig, fit_shape_code, nearest_code, sdf_target,
    train_shape,
};
use nfmp::{Trajectory, mean_joint_error_deg};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const R: f64 = 0.08;
const DEV: candle_core::Device = candle_core::Device::Cpu;

/// Width 32, 8-d codes, 800 epochs of batch 1 (3200 steps), 128 + 256 SDF points per step,
/// the code weight 1e4 of the reproduction (official 1e6).
fn tiny_train_config() -> ShapeTrainConfig {
    let mut cfg = ShapeTrainConfig::official();
    cfg.hidden = 32;
    cfg.latent_dim = 8;
    cfg.hyper_hidden = 16;
    cfg.epochs = 800;
    cfg.c2f_scale = 1500.0 / 800.0;
    cfg.batch_size = 1;
    cfg.surface_points = 128;
    cfg.volume_points = 256;
    cfg.steps_per_demo = 20;
    cfg.w_code = 1e4;
    cfg
}

/// A sphere of radius 0.08 m at (cx, 0, 0.1): 400 surface points, 800 volume points in
/// [−0.15, 0.15]² × [0, 0.3] with their exact signed distances (the official box,
/// [−0.3, 0.3]² × [−0.01, 0.59], put most points where the target is clipped at 1 and left
/// the loss on a plateau for hundreds of epochs; the outer spheres reach 0.05 m past it in x,
/// where their surface points still pin them); q1 = 0.4 + 2cx·sin(πt), q2 = −0.2 + 3cx·t
/// over 20 steps.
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
                rng.random_range(-0.15..0.15),
                rng.random_range(-0.15..0.15),
                rng.random_range(0.0..0.3),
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

/// Trains the tiny model with `seed` on four spheres 0.08 m apart (their radius) and checks
/// the known answers: each training code's SDF is nearer its own sphere's analytic SDF than any
/// other training sphere's, and the scene-only fit of each training scene (nearest-code start)
/// puts its largest weight on its own code and recovers its trajectory (< 3°).
fn tiny_model_round_trip(seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres = [-0.12, -0.04, 0.04, 0.12];
    let demos: Vec<ShapeDemo> = centres.iter().map(|&c| demo(c, &mut rng)).collect();
    let (model, report) = train_shape(&demos, &tiny_train_config(), &mut rng, &DEV).unwrap();
    let (first, last) = (report.epochs[0][0], report.epochs.last().unwrap()[0]);
    assert!(last < 0.1 * first, "loss {first} → {last}");
    let codes = model.embeddings().as_tensor().to_vec2::<f32>().unwrap();
    let icfg = ShapeInferConfig {
        surface_points: 128,
        volume_points: 256,
        start_logit: 4.0,
        ..ShapeInferConfig::default()
    };
    for (i, d) in demos.iter().enumerate() {
        // Near the surface (|d| < 0.1 m, where the scaled target is not clipped).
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
                    let truth =
                        ((p[0] - c).powi(2) + p[1] * p[1] + (p[2] - 0.1).powi(2)).sqrt() - R;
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
        assert!(
            own < 0.5 * others && own < 0.02,
            "sphere {i}: mean SDF error {own} m to its own, {others} to the nearest other"
        );
        // Retrieval: the training code with the smallest SDF loss on the scene is its own.
        let (near, _) = nearest_code(&model, d).unwrap();
        assert_eq!(near, i, "sphere {i}: nearest code {near}");
        // From its samples alone, the scene gets its own code and trajectory back.
        let (w, code) = fit_shape_code(&model, d, &icfg, &mut rng).unwrap();
        let best = (0..w.len()).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap();
        let traj = model.trajectory(&code, d.trajectory.t()).unwrap();
        let e = mean_joint_error_deg(&traj, &d.trajectory).unwrap();
        assert!(best == i && e < 3.0, "sphere {i}: weights {w:?}, {e:.2}°");
    }
}

// Seeds 1, 2 and 3 (4, 5 and 7 passed too with this code, 24 Dec); before the code weight 1e4,
// the volume box around the spheres and the nearest-code start (crate README, deviations),
// seeds 3 and 7 failed at width 64 and batch 4, and every seed at width 32 and batch 1.
#[test]
fn a_tiny_model_reproduces_its_spheres_seed_1() {
    tiny_model_round_trip(1);
}

#[test]
fn a_tiny_model_reproduces_its_spheres_seed_2() {
    tiny_model_round_trip(2);
}

#[test]
fn a_tiny_model_reproduces_its_spheres_seed_3() {
    tiny_model_round_trip(3);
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
    let mut cfg = tiny_train_config();
    cfg.epochs = 0;
    let e = train_shape(&demos[..1], &cfg, &mut rng, &dev).unwrap_err();
    assert!(e.to_string().contains("shape epochs"), "{e}");
    // A scene without volume points, or with a NaN, and a negative start logit are refused.
    let mut cfg = tiny_train_config();
    cfg.epochs = 1;
    let good = vec![demo(0.0, &mut rng), demo(0.1, &mut rng)];
    let (model, _) = train_shape(&good, &cfg, &mut rng, &dev).unwrap();
    let mut scene = good[0].clone();
    scene.volume.clear();
    let e = fit_shape_code(&model, &scene, &ShapeInferConfig::default(), &mut rng).unwrap_err();
    assert!(e.to_string().contains("0 volume points"), "{e}");
    let mut scene = good[0].clone();
    scene.surface[3][1] = f64::NAN;
    let e = nearest_code(&model, &scene).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    let icfg = ShapeInferConfig {
        start_logit: -1.0,
        ..ShapeInferConfig::default()
    };
    let e = fit_shape_code(&model, &good[0], &icfg, &mut rng).unwrap_err();
    assert!(e.to_string().contains("start logit"), "{e}");
}
