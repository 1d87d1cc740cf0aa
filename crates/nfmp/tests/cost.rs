//! The cost field of multi-valued motions (`nfmp::cost`, issue 15 item 1) on a toy task with
//! a known answer: three scenes, each demonstrated by two paths that pass a point obstacle on
//! either side (y > 0 and y < 0), the obstacle's distance from the straight line growing
//! with the scene.

use nfmp::SceneImage;
use nfmp::cost::{
    CostInferConfig, CostTrainConfig, MultiPathDemo, PathConfig, cost_at, cost_target,
    fit_scene_code, generate_path, mean_path_distance, train_cost,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const STEPS: usize = 100;

fn min_jerk(t: f64) -> f64 {
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// From (0, 0, 0.1) to (0.6, 0, 0.1), bulging to y = side·(0.15 + 0.1·s) at the middle.
fn path(s: f64, side: f64) -> Vec<[f64; 3]> {
    (0..STEPS)
        .map(|k| {
            let t = k as f64 / (STEPS - 1) as f64;
            let x = 0.6 * min_jerk(t);
            let y = side * (0.15 + 0.1 * s) * (std::f64::consts::PI * t).sin();
            [x, y, 0.1]
        })
        .collect()
}

/// A 16 × 16 image: a red region left of a vertical edge at column 3 + 10·s (anti-aliased),
/// grey to its right, a blue strip below; the scene of the image model's toy tests.
fn scene(s: f64) -> SceneImage {
    let edge = 3.0 + 10.0 * s;
    let mut rgb = Vec::with_capacity(16 * 16 * 3);
    for r in 0..16 {
        for c in 0..16 {
            let a = (edge - c as f64).clamp(0.0, 1.0);
            let mix = |fg: f64, bg: f64| ((a * fg + (1.0 - a) * bg) * 255.0).round() as u8;
            if r >= 12 {
                rgb.extend([60, 80, 170]);
            } else {
                rgb.extend([mix(0.8, 0.45), mix(0.2, 0.45), mix(0.2, 0.5)]);
            }
        }
    }
    SceneImage::new(16, 16, rgb).unwrap()
}

fn demos() -> Vec<MultiPathDemo> {
    [0.0, 0.5, 1.0]
        .iter()
        .map(|&s| MultiPathDemo {
            scene: scene(s),
            paths: vec![path(s, 1.0), path(s, -1.0)],
        })
        .collect()
}

fn tiny_config() -> CostTrainConfig {
    let mut cfg = CostTrainConfig::official();
    cfg.hidden = 32;
    cfg.latent_dim = 8;
    cfg.hyper_hidden = 16;
    cfg.epochs = 600;
    cfg.c2f_scale = 1200.0 / 600.0;
    cfg.pixels_per_scene = 256;
    cfg.batch_size = 3;
    cfg
}

#[test]
fn the_target_is_four_times_the_distance_clipped_at_one() {
    let clean = [[0.0f32, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]];
    assert_eq!(cost_target([0.0, 0.0, 0.0, 0.0], &clean), 0.0);
    // 0.1 from the first point in t and 0.05 in z: 4·√(0.0125) ≈ 0.447.
    let v = cost_target([0.1, 0.0, 0.0, 0.05], &clean);
    assert!((v - 4.0 * 0.0125f32.sqrt()).abs() < 1e-6, "{v}");
    // The nearest point counts, and far points clip at 1.
    assert!((cost_target([0.0, 0.9, 0.0, 0.0], &clean) - 0.4).abs() < 1e-6);
    assert_eq!(cost_target([0.0, 0.5, 3.0, 0.0], &clean), 1.0);
}

#[test]
fn the_cost_field_is_zero_on_both_paths_and_the_optimiser_reaches_each_mode_from_its_side() {
    // One training serves every check (the tests run in debug builds too).
    let demos = demos();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let dev = candle_core::Device::Cpu;
    let (model, report) = train_cost(&demos, &tiny_config(), &mut rng, &dev).unwrap();
    let first = report.epochs[0][0];
    let last = report.epochs.last().unwrap()[0];
    assert!(last < 0.1 * first, "total loss {first} → {last}");
    let codes = model.embeddings().as_tensor().to_vec2::<f32>().unwrap();
    let cfg = PathConfig::default();
    for (i, d) in demos.iter().enumerate() {
        // Near zero on both demonstrated paths, near 1 on a path 0.3 m above them.
        let on: Vec<(usize, [f64; 3])> = d
            .paths
            .iter()
            .flat_map(|p| p.iter().copied().enumerate())
            .collect();
        let off: Vec<(usize, [f64; 3])> = on.iter().map(|&(k, p)| (k, [p[0], p[1], 0.4])).collect();
        let mean_abs = |v: Vec<f32>| v.iter().map(|c| c.abs() as f64).sum::<f64>() / v.len() as f64;
        let c_on = mean_abs(cost_at(&model, &codes[i], &on).unwrap());
        let c_off = mean_abs(cost_at(&model, &codes[i], &off).unwrap());
        assert!(
            c_on < 0.1 && c_off > 0.6,
            "scene {i}: cost {c_on} on, {c_off} off"
        );
        // From each side's guide (its path at step 49), the generated path follows that side
        // and ends closer to it than the initial straight-line-then-stop path.
        for (m, own) in d.paths.iter().enumerate() {
            let other = &d.paths[1 - m];
            let out = generate_path(&model, &codes[i], own[0], own[49], &cfg).unwrap();
            let init = init_path(own[0], own[49]);
            let (d_own, d_other) = (
                mean_path_distance(&out, own),
                mean_path_distance(&out, other),
            );
            let d_init = mean_path_distance(&init, own);
            assert!(
                d_own < 0.5 * d_other && d_own < 0.8 * d_init,
                "scene {i} mode {m}: {d_own:.4} m to its path, {d_other:.4} to the other, {d_init:.4} from the start"
            );
            assert!(out[49][1].signum() == own[49][1].signum());
        }
    }
    training_scenes_are_fitted_to_their_own_codes(&model, &demos, &mut rng);
}

/// The initialisation of `generate_path`: constant velocity to `guide` over 50 increments,
/// then at rest.
fn init_path(start: [f64; 3], guide: [f64; 3]) -> Vec<[f64; 3]> {
    (0..STEPS)
        .map(|k| {
            let f = (k.min(50)) as f64 / 50.0;
            [0, 1, 2].map(|i| start[i] + f * (guide[i] - start[i]))
        })
        .collect()
}

/// Each training scene, fitted on its image alone, lands on its own code.
fn training_scenes_are_fitted_to_their_own_codes(
    model: &nfmp::cost::CostModel,
    demos: &[MultiPathDemo],
    rng: &mut ChaCha8Rng,
) {
    // The official fit: uniform start, 200 steps.
    let icfg = CostInferConfig {
        pixels_per_scene: 256,
        ..CostInferConfig::default()
    };
    for (i, d) in demos.iter().enumerate() {
        let (w, code) = fit_scene_code(model, &d.scene, &icfg, rng).unwrap();
        assert_eq!(code.len(), 8);
        let best = (0..w.len()).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap();
        assert_eq!(best, i, "scene {i}: weights {w:?}");
        assert!(w[i] > 0.9, "scene {i}: weights {w:?}");
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let mut d = demos();
    d[1].paths[0].pop();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let dev = candle_core::Device::Cpu;
    let e = train_cost(&d, &tiny_config(), &mut rng, &dev).unwrap_err();
    assert!(e.to_string().contains("scene 1"), "{e}");
    let mut d = demos();
    d[2].paths[1][3][0] = f64::NAN;
    let e = train_cost(&d, &tiny_config(), &mut rng, &dev).unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    let e = train_cost(&[], &tiny_config(), &mut rng, &dev).unwrap_err();
    assert!(matches!(e, nfmp::Error::EmptyTrainingSet), "{e}");
}
