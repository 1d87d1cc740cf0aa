//! Where NFMP's interpolation breaks (issue 20), measured on one task: trains NFMP with the
//! quick reproduction settings (overridable), then prints
//!
//! - `direct`: the training codes used directly on their own trajectories (the motion fit);
//! - `train-infer`: scene-only inference on the training scenes;
//! - on the first unseen split: NFMP inference, nearest-demonstration retrieval, the oracle
//!   blend (softmax weights fitted on the true trajectory through the motion field: the best any
//!   scene fit could reach), the demonstrations' blend with NFMP's fitted weights and with the
//!   oracle's, and the scene loss of the fitted and of the oracle blend;
//! - (a) for every pair of training scenes adjacent on the grid and w ∈ {0.25, 0.5, 0.75}: the
//!   motion of the code blend w·z_i + (1 − w)·z_j against the demonstrations' blend and against the
//!   true trajectory of the in-between scene (parameters blended the same way).
//!
//! `cargo run --release -p experiments --example nfmp_generalise -- <user|reach_into_hole|between_walls|around_obstacle>`
//! Variables: `EPOCHS` (preset 600), `HIDDEN` (64), `CODE` (code weight, 1e6), `BLEND`
//! (blended-code motion weight, preset), `START` (start logit, preset), `PAIRS` (1: also start
//! from pairs of codes), `SEED` (0), `VARS` (variance sampling share of training, validation
//! and inference, preset), `UNBIASED` (1: importance-weighted, unbiased scene loss), `PIXELS`
//! (training pixels per scene), `IPIXELS` (inference and validation pixels per scene), `ISTEPS`
//! (inference and validation steps, schedule compressed to them), `C2F` (inference and
//! validation coarse-to-fine scale; 1000 turns every band on from the first step), `RESTARTS`
//! (inference restarts ranked by the scene loss), `FREE` (a learning rate: fit free codes at
//! inference instead of convex weights, thesis Fig. 4.3), `ANCHOR` (the template's anchor weight
//! in training, `TrainConfig::deform_anchor`), `DUMP` (a folder: the user folder's pair-blend
//! renderings and true scenes as PNG), `SAVE` (a folder: save the trained model),
//! `LOAD` (a model folder: skip training, infer with it; the RNG then starts at inference).

use candle_core::{D, Device, Tensor, Var};
use experiments::Size;
use experiments::nfmp::generate::Generator;
use experiments::nfmp::{Task, mode_config, user_folder};
use nf_core::{FusedAdam, ParamGroup, fused::mse};
use nfmp::{Demonstration, NfmpModel, Trajectory, mean_joint_error_deg};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn env_f(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

/// 3e4·MSE of two 8-bit RGB images in [0, 1] units (the scale of the scene loss).
fn image_loss(a: &[u8], b: &[u8]) -> f64 {
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| ((x as f64 - y as f64) / 255.0).powi(2))
        .sum();
    3e4 * sum / a.len().max(1) as f64
}

/// Pixels within 0.15 (per channel, [0, 1] units) of the user folder's disc colour.
fn disc_pixels(rgb: &[u8]) -> usize {
    let disc = [0.85f64, 0.20, 0.15];
    rgb.chunks_exact(3)
        .filter(|p| {
            p.iter()
                .zip(disc)
                .all(|(&v, d)| (v as f64 / 255.0 - d).abs() < 0.15)
        })
        .count()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Σ w_i q_i over the training trajectories.
fn demo_blend(train: &[Demonstration], w: &[f32]) -> Trajectory {
    let t = train[0].trajectory.t().to_vec();
    let mut q = vec![0.0; train[0].trajectory.q().len()];
    for (d, &wi) in train.iter().zip(w) {
        for (a, b) in q.iter_mut().zip(d.trajectory.q()) {
            *a += wi as f64 * b;
        }
    }
    Trajectory::new(t, q, train[0].trajectory.dof()).expect("same shape")
}

/// Softmax weights fitted by Adam (lr 0.1, 300 steps) on the motion MSE to `truth`.
fn oracle(model: &NfmpModel, truth: &Trajectory) -> Result<Vec<f32>, Box<dyn std::error::Error>> {
    let dev = model.device();
    let n = model.config().n_train;
    let dof = truth.dof();
    let steps = truth.steps();
    let logits = Var::zeros((1, n), candle_core::DType::F32, dev)?;
    let mut opt = FusedAdam::new(vec![ParamGroup::new(vec![logits.clone()], 0.1)])?;
    let e = model.embeddings().as_tensor().detach();
    let t = Tensor::from_vec(nfmp::uniform_times(steps), (1, steps, 1), dev)?;
    let q = Tensor::from_vec(
        truth.q().iter().map(|&v| v as f32).collect::<Vec<_>>(),
        (1, steps, dof),
        dev,
    )?;
    let (_, _, a_m) = model.full_alphas();
    for _ in 0..300 {
        let w = candle_nn::ops::softmax(logits.as_tensor(), D::Minus1)?;
        let z = w.matmul(&e)?;
        let loss = (mse(&model.motion(&z, &t, a_m)?, &q)? * 1e5)?;
        opt.backward_step(&loss)?;
    }
    let w = candle_nn::ops::softmax(logits.as_tensor(), D::Minus1)?;
    Ok(w.to_vec2::<f32>()?.remove(0))
}

/// 3e4·MSE over every pixel between the (8-bit) rendering of code `z` and `scene`.
fn full_loss(
    model: &NfmpModel,
    z: &Tensor,
    scene: &nfmp::SceneImage,
) -> Result<f64, Box<dyn std::error::Error>> {
    let r = nfmp::centred_rgb(&nfmp::render_scene(model, z)?);
    let s = nfmp::centred_rgb(scene);
    let se: f64 = r
        .iter()
        .zip(&s)
        .map(|(a, b)| (0..3).map(|c| ((a[c] - b[c]) as f64).powi(2)).sum::<f64>())
        .sum();
    Ok(3e4 * se / (3 * r.len()).max(1) as f64)
}

fn gen_traj(model: &NfmpModel, z: &Tensor) -> Result<Trajectory, Box<dyn std::error::Error>> {
    Ok(nfmp::generate(model, z, 0)?.remove(0))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let which = std::env::args().nth(1).unwrap_or_else(|| "user".into());
    let g = Generator::new()?;
    let task = Task::ALL.iter().copied().find(|t| t.name() == which);
    let (train, test): (Vec<Demonstration>, Vec<Demonstration>) = match task {
        None => (user_folder::demos(3), user_folder::demos(4)),
        Some(t) => {
            let mut s = g.task(t, 64)?;
            // `SPLIT=2` scores the 5-per-axis split instead of the 4-per-axis one.
            let k = if env_f("SPLIT") == Some(2.0) { 2 } else { 1 };
            let test = s.remove(k).demos;
            let mut train = s.remove(0).demos;
            if env_f("CORNERS").is_some_and(|c| c > 0.0) {
                // The corner scenes only (issue 15 item 5, the few-demonstration regime).
                let keep = t.corner_indices(t.grids().0);
                train = keep.iter().map(|&i| train[i].clone()).collect();
            }
            (train, test)
        }
    };
    let truth = |p: &[f64]| -> Result<Trajectory, Box<dyn std::error::Error>> {
        Ok(match task {
            None => user_folder::trajectory([p[0], p[1]]),
            Some(t) => g.trajectory(t, p)?,
        })
    };
    let mode = mode_config(Size::Quick);
    let mut cfg = mode.nfmp.clone();
    let mut icfg = mode.infer.clone();
    if let Some(e) = env_f("EPOCHS") {
        let e = e as usize;
        cfg.c2f_scale = 1500.0 / e as f64;
        cfg.validate_every = (e / 6).max(1);
        cfg.validate_after = e / 2;
        cfg.epochs = e;
    }
    if let Some(h) = env_f("HIDDEN") {
        cfg.hidden = h as usize;
    }
    if let Some(c) = env_f("CODE") {
        cfg.loss.code = c;
    }
    if let Some(b) = env_f("BLEND") {
        cfg.blend_motion = b;
    }
    if let Some(s) = env_f("START") {
        icfg.start_logit = s;
        cfg.validation.start_logit = s;
    }
    if let Some(p) = env_f("PAIRS") {
        icfg.start_pairs = p > 0.0;
        cfg.validation.start_pairs = p > 0.0;
    }
    if let Some(v) = env_f("VARS") {
        cfg.variance_sampling = v;
        cfg.validation.variance_sampling = v;
        icfg.variance_sampling = v;
    }
    if let Some(u) = env_f("UNBIASED") {
        cfg.variance_unbiased = u > 0.0;
        cfg.validation.variance_unbiased = u > 0.0;
        icfg.variance_unbiased = u > 0.0;
    }
    if let Some(p) = env_f("PIXELS") {
        cfg.pixels_per_scene = p as usize;
    }
    if let Some(p) = env_f("IPIXELS") {
        icfg.pixels_per_scene = p as usize;
        cfg.validation.pixels_per_scene = p as usize;
    }
    if let Some(k) = env_f("ISTEPS") {
        let k = k as usize;
        icfg.steps = k;
        icfg.c2f_scale = 1000.0 / k as f64;
        cfg.validation.steps = k;
        cfg.validation.c2f_scale = 1000.0 / k as f64;
    }
    if let Some(c) = env_f("C2F") {
        icfg.c2f_scale = c;
        cfg.validation.c2f_scale = c;
    }
    if let Some(r) = env_f("RESTARTS") {
        icfg.restarts = r as usize;
    }
    if let Some(lr) = env_f("FREE") {
        // Free codes at inference (thesis Fig. 4.3), Adam at this learning rate.
        icfg.free_code = lr > 0.0;
        icfg.free_code_lr = lr;
    }
    if let Some(x) = env_f("XFADE") {
        // The blurred cross-fade fit at inference (InferConfig::crossfade_blur), σ in pixels
        // of the 64-pixel images.
        let x = x / 64.0;
        icfg.crossfade_blur = x;
        icfg.crossfade_refine = env_f("XREFINE").is_some_and(|r| r > 0.0);
        if env_f("XVAL").is_some_and(|v| v > 0.0) {
            cfg.validation.crossfade_blur = x;
            cfg.validation.crossfade_refine = icfg.crossfade_refine;
        }
    }
    if let Some(a) = env_f("ANCHOR") {
        // The template's anchor on the first demonstration (TrainConfig::deform_anchor).
        cfg.deform_anchor = a;
    }
    let seed = env_f("SEED").unwrap_or(0.0) as u64;
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t0 = std::time::Instant::now();
    let summary = format!(
        "trained {} epochs (hidden {}, code {:e}, blend {}, anchor {}, {} px/scene, variance share {} {}; inference {} steps × {} px, share {}, c2f scale {}, restarts {}, free codes {} at lr {}, cross-fade blur {} of the width, refine {})",
        cfg.epochs,
        cfg.hidden,
        cfg.loss.code,
        cfg.blend_motion,
        cfg.deform_anchor,
        cfg.pixels_per_scene,
        cfg.variance_sampling,
        if cfg.variance_unbiased {
            "unbiased"
        } else {
            "weighted"
        },
        icfg.steps,
        icfg.pixels_per_scene,
        icfg.variance_sampling,
        icfg.c2f_scale,
        icfg.restarts,
        icfg.free_code,
        icfg.free_code_lr,
        icfg.crossfade_blur,
        icfg.crossfade_refine,
    );
    let model = if let Ok(dir) = std::env::var("LOAD") {
        println!("task {which}: model loaded from {dir}; inference settings: {summary}");
        NfmpModel::load(std::path::Path::new(&dir), &dev)?
    } else {
        let (model, report) = nfmp::train(&train, &cfg, &mut rng, &dev, &mut |_| {})?;
        println!(
            "task {which}: {summary} in {:.1} s, kept epoch {} (validation {:.2}°)",
            t0.elapsed().as_secs_f64(),
            report.best_epoch,
            report.best_validation_deg
        );
        if let Ok(dir) = std::env::var("SAVE") {
            model.save(std::path::Path::new(&dir))?;
        }
        model
    };
    let e = model.embeddings().as_tensor().detach();
    let direct: Vec<f64> = (0..train.len())
        .map(|i| -> Result<f64, Box<dyn std::error::Error>> {
            Ok(mean_joint_error_deg(
                &gen_traj(&model, &e.narrow(0, i, 1)?)?,
                &train[i].trajectory,
            )?)
        })
        .collect::<Result<_, _>>()?;
    let rows = model.embedding_rows()?;
    let norm = mean(
        &rows
            .iter()
            .map(|r| r.iter().map(|v| (v * v) as f64).sum::<f64>().sqrt())
            .collect::<Vec<_>>(),
    );
    println!(
        "direct (training codes, own trajectories): mean {:.2}°, worst {:.2}°; mean code norm {norm:.4}",
        mean(&direct),
        direct.iter().copied().fold(0.0, f64::max)
    );
    let mut pairs_cfg = icfg.clone();
    pairs_cfg.start_pairs = !icfg.start_pairs;
    for (label, split, icfg) in [
        ("train", &train, &icfg),
        ("test", &test, &icfg),
        ("test (start pairs toggled)", &test, &pairs_cfg),
    ] {
        let scenes: Vec<nfmp::SceneImage> = split.iter().map(|d| d.scene.clone()).collect();
        let t = std::time::Instant::now();
        let inf = nfmp::infer_many(&model, &scenes, icfg, false, &mut rng)?;
        let secs = t.elapsed().as_secs_f64();
        let ret = nfmp::retrieve_nearest(&model, &train, &scenes)?;
        let mut nf = Vec::new();
        let mut rt = Vec::new();
        let mut maxw = Vec::new();
        let mut or = Vec::new();
        let mut db_fit = Vec::new();
        let mut db_or = Vec::new();
        let mut nf_loss = Vec::new();
        for (k, d) in split.iter().enumerate() {
            let zk = Tensor::from_vec(inf[k].code.clone(), (1, inf[k].code.len()), &dev)?;
            nf_loss.push(full_loss(&model, &zk, &d.scene)?);
            nf.push(mean_joint_error_deg(&inf[k].trajectory, &d.trajectory)?);
            rt.push(mean_joint_error_deg(&ret[k].trajectory, &d.trajectory)?);
            maxw.push(inf[k].weights.iter().copied().fold(0.0f32, f32::max) as f64);
            if !inf[k].weights.is_empty() {
                db_fit.push(mean_joint_error_deg(
                    &demo_blend(&train, &inf[k].weights),
                    &d.trajectory,
                )?);
            }
            if label == "test" {
                let w = oracle(&model, &d.trajectory)?;
                let z = Tensor::from_vec(w.clone(), (1, w.len()), &dev)?.matmul(&e)?;
                or.push(mean_joint_error_deg(&gen_traj(&model, &z)?, &d.trajectory)?);
                db_or.push(mean_joint_error_deg(
                    &demo_blend(&train, &w),
                    &d.trajectory,
                )?);
            }
        }
        let db = if db_fit.is_empty() {
            "n/a (free codes)".to_string()
        } else {
            format!("{:.2}°", mean(&db_fit))
        };
        println!(
            "{label}: NFMP {:.2}° (inference {secs:.1} s, mean max weight {:.2}), retrieval {:.2}°, demos blended with NFMP's weights {db}",
            mean(&nf),
            mean(&maxw),
            mean(&rt),
        );
        let lower = nf_loss
            .iter()
            .zip(&ret)
            .filter(|(a, r)| **a < r.scene_loss)
            .count();
        println!(
            "{label}: full-image scene loss (3e4·MSE, 8-bit renderings): NFMP's blend {:.1}, retrieval's code {:.1}; NFMP's lower in {lower}/{}",
            mean(&nf_loss),
            mean(&ret.iter().map(|r| r.scene_loss).collect::<Vec<_>>()),
            split.len()
        );
        if label == "train" {
            let own = ret
                .iter()
                .enumerate()
                .filter(|(k, r)| r.index == *k)
                .count();
            println!(
                "train: retrieval picks the scene's own code for {own}/{} training scenes",
                split.len()
            );
        }
        if label == "test" {
            println!(
                "test oracle: code blend fitted on the true trajectory {:.2}°, demos blended with the oracle weights {:.2}°",
                mean(&or),
                mean(&db_or)
            );
            println!(
                "test per scene (nfmp/retrieval/oracle): {}",
                (0..split.len())
                    .map(|k| format!("{:.1}/{:.1}/{:.1}", nf[k], rt[k], or[k]))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
        }
    }
    // (a) Adjacent training pairs.
    let params: Vec<Vec<f64>> = train
        .iter()
        .map(|d| d.task_params.clone().unwrap_or_default())
        .collect();
    let dims = params[0].len();
    let step: Vec<f64> = (0..dims)
        .map(|k| {
            let mut v: Vec<f64> = params.iter().map(|p| p[k]).collect();
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
            v.windows(2)
                .map(|w| w[1] - w[0])
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let mut code_vs_demo = Vec::new();
    let mut code_vs_truth = Vec::new();
    let mut demo_vs_truth = Vec::new();
    let mut near_vs_truth = Vec::new();
    let (mut scene_vs_true, mut scene_vs_fade, mut fade_vs_true) =
        (Vec::new(), Vec::new(), Vec::new());
    let (mut disc_px, mut true_disc_px) = (Vec::new(), Vec::new());
    for i in 0..train.len() {
        for j in i + 1..train.len() {
            let dist: f64 = (0..dims)
                .map(|k| ((params[i][k] - params[j][k]) / step[k]).abs())
                .sum();
            if (dist - 1.0).abs() > 1e-6 {
                continue;
            }
            for w in [0.25f32, 0.5, 0.75] {
                let mut wv = vec![0f32; train.len()];
                wv[i] = w;
                wv[j] = 1.0 - w;
                let z = Tensor::from_vec(wv.clone(), (1, wv.len()), &dev)?.matmul(&e)?;
                let blended = gen_traj(&model, &z)?;
                let db = demo_blend(&train, &wv);
                let p: Vec<f64> = (0..dims)
                    .map(|k| w as f64 * params[i][k] + (1.0 - w as f64) * params[j][k])
                    .collect();
                let tr = truth(&p)?;
                code_vs_demo.push(mean_joint_error_deg(&blended, &db)?);
                code_vs_truth.push(mean_joint_error_deg(&blended, &tr)?);
                demo_vs_truth.push(mean_joint_error_deg(&db, &tr)?);
                let near = if w >= 0.5 { i } else { j };
                near_vs_truth.push(mean_joint_error_deg(&train[near].trajectory, &tr)?);
                if task.is_none() {
                    // The scene side of the blend (user folder: its scene of any position):
                    // the rendering against the true in-between scene and against the
                    // cross-fade of the two training scenes, and its disc-coloured pixels.
                    let r = nfmp::render_scene(&model, &z)?;
                    let t = user_folder::scene([p[0], p[1]]);
                    if let Ok(dir) = std::env::var("DUMP") {
                        let dir = std::path::Path::new(&dir);
                        std::fs::create_dir_all(dir)?;
                        r.write_png(&dir.join(format!("blend_{i}_{j}_{w}.png")))?;
                        t.write_png(&dir.join(format!("true_{i}_{j}_{w}.png")))?;
                    }
                    let (a, b) = (train[i].scene.rgb(), train[j].scene.rgb());
                    let fade: Vec<u8> = a
                        .iter()
                        .zip(b)
                        .map(|(&x, &y)| (w * x as f32 + (1.0 - w) * y as f32).round() as u8)
                        .collect();
                    scene_vs_true.push(image_loss(r.rgb(), t.rgb()));
                    scene_vs_fade.push(image_loss(r.rgb(), &fade));
                    fade_vs_true.push(image_loss(&fade, t.rgb()));
                    disc_px.push(disc_pixels(r.rgb()) as f64);
                    true_disc_px.push(disc_pixels(t.rgb()) as f64);
                }
            }
        }
    }
    println!(
        "(a) {} adjacent-pair blends: code blend vs demos' blend {:.2}°, code blend vs truth {:.2}°, demos' blend vs truth {:.2}°, nearest demo vs truth {:.2}°",
        code_vs_demo.len(),
        mean(&code_vs_demo),
        mean(&code_vs_truth),
        mean(&demo_vs_truth),
        mean(&near_vs_truth)
    );
    if !scene_vs_true.is_empty() {
        println!(
            "(a) scenes of the code blends (3e4·MSE): against the true in-between scene {:.1}, against the cross-fade of the two training scenes {:.1} (cross-fade against the true scene {:.1}); disc-coloured pixels {:.1} (true scene {:.1})",
            mean(&scene_vs_true),
            mean(&scene_vs_fade),
            mean(&fade_vs_true),
            mean(&disc_px),
            mean(&true_disc_px)
        );
    }
    println!("total {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}
