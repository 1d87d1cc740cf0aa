//! Diagnostics of an NFMP training run on a folder of demonstrations (not part of the tests):
//! trains with the quick-mode settings (overridable by environment variables), then reports
//! the motion fit with each training code used directly, scene-only inference on the training
//! scenes (does it pick its own demonstration?) and on a test folder, with timings.
//!
//! `cargo run --release -p nfmp --example diagnose -- <train_dir> <test_dir>`
//! Variables: `EPOCHS` (300), `HIDDEN` (64), `PIXELS` (256), `ISTEPS` (100), `IPIXELS` (256), `SEED` (0),
//! `VARIANTS` (3: how many of the inference variants to run), `TRACE` (a training scene to trace),
//! `MODEL` (a checkpoint to load, or to write after training), `START` (inference start logit, 0),
//! `EXIT_AFTER` (time the first n epochs and stop).

use candle_core::{Device, Tensor};
use nfmp::{
    InferConfig, TrainConfig, generate, infer_many, mean_joint_error_deg, read_demos, train,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let train_dir = std::path::PathBuf::from(&args[1]);
    let test_dir = args.get(2).map(std::path::PathBuf::from);
    let demos = read_demos(&train_dir)?;
    let epochs = env("EPOCHS", 300);
    let mut icfg = InferConfig::official();
    icfg.steps = env("ISTEPS", 100);
    icfg.c2f_scale = 1000.0 / icfg.steps as f64;
    icfg.pixels_per_scene = env("IPIXELS", 256);
    icfg.batch = 64;
    icfg.start_logit = std::env::var("START")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let mut cfg = TrainConfig::official();
    cfg.hidden = env("HIDDEN", 64);
    cfg.epochs = epochs;
    cfg.pixels_per_scene = env("PIXELS", 256);
    cfg.c2f_scale = 1500.0 / epochs as f64;
    cfg.validate_every = env("VALEVERY", 0);
    cfg.validate_after = env("VALAFTER", epochs);
    cfg.validation = icfg.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(env("SEED", 0) as u64);
    let dev = Device::Cpu;
    let t0 = std::time::Instant::now();
    let saved = std::env::var("MODEL").ok().map(std::path::PathBuf::from);
    if let Some(p) = saved.as_ref().filter(|p| p.exists()) {
        let model = nfmp::NfmpModel::load(p, &dev)?;
        eprintln!("loaded {}", p.display());
        return evaluate(&model, &demos, test_dir, &icfg, &mut rng, &dev);
    }
    // EXIT_AFTER=n: print the wall time of each of the first n epochs and stop (a timing probe).
    let exit_after = env("EXIT_AFTER", 0);
    let mut last = std::time::Instant::now();
    let (model, report) = train(&demos, &cfg, &mut rng, &dev, &mut |p| {
        if let nfmp::Progress::Epoch(l) = p
            && exit_after > 0
        {
            eprintln!(
                "epoch {} took {:.2} s",
                l.epoch,
                last.elapsed().as_secs_f64()
            );
            last = std::time::Instant::now();
            if l.epoch + 1 >= exit_after {
                std::process::exit(0);
            }
        }
        if let nfmp::Progress::Epoch(l) = p
            && l.epoch % 50 == 0
        {
            eprintln!(
                "[{:6.1} s] epoch {}: total {:.2} scene {:.2} motion {:.2} def {:.4} code {:.2}",
                t0.elapsed().as_secs_f64(),
                l.epoch,
                l.total,
                l.scene,
                l.motion,
                l.deformation,
                l.code
            );
        }
        if let nfmp::Progress::Validation(e, v) = p {
            eprintln!(
                "[{:6.1} s] validation epoch {e}: {v:.3} deg",
                t0.elapsed().as_secs_f64()
            );
        }
    })?;
    let train_s = t0.elapsed().as_secs_f64();
    eprintln!("train {train_s:.1} s, kept epoch {}", report.best_epoch);
    if let Some(p) = &saved {
        model.save(p)?;
    }
    evaluate(&model, &demos, test_dir, &icfg, &mut rng, &dev)
}

fn evaluate(
    model: &nfmp::NfmpModel,
    demos: &[nfmp::Demonstration],
    test_dir: Option<std::path::PathBuf>,
    icfg: &InferConfig,
    rng: &mut ChaCha8Rng,
    dev: &Device,
) -> Result<(), Box<dyn std::error::Error>> {
    let (model, dev) = (model, dev.clone());
    // Motion fit with the training codes themselves.
    let z = model.embeddings().as_tensor().detach();
    let direct = generate(model, &z, 0)?;
    let errs: Vec<f64> = direct
        .iter()
        .zip(demos)
        .map(|(p, d)| mean_joint_error_deg(p, &d.trajectory))
        .collect::<Result<_, _>>()?;
    eprintln!(
        "direct codes: mean {:.2} deg, per demo {:?}",
        errs.iter().sum::<f64>() / errs.len() as f64,
        errs.iter()
            .map(|e| (e * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
    let zs = z.to_vec2::<f32>()?;
    let norms: Vec<f32> = zs
        .iter()
        .map(|r| r.iter().map(|v| v * v).sum::<f32>().sqrt())
        .collect();
    eprintln!("code norms {norms:?}");
    // Inference on the training scenes, with variants of the inference settings.
    let scenes: Vec<_> = demos.iter().map(|d| d.scene.clone()).collect();
    let variants: Vec<(&str, f64, usize, usize)> = vec![
        (
            "as configured",
            icfg.c2f_scale,
            icfg.pixels_per_scene,
            icfg.steps,
        ),
        ("no c2f replay", 1e6, icfg.pixels_per_scene, icfg.steps),
        ("all pixels", icfg.c2f_scale, 1 << 30, icfg.steps),
        ("no c2f, all pixels", 1e6, 1 << 30, icfg.steps),
    ];
    let keep = env("VARIANTS", 4);
    for (label, scale, px, steps) in variants.into_iter().take(keep) {
        let mut vc = icfg.clone();
        vc.c2f_scale = scale;
        vc.pixels_per_scene = px.min(scenes[0].width * scenes[0].height);
        vc.steps = steps;
        let t1 = std::time::Instant::now();
        let inf = infer_many(model, &scenes, &vc, false, rng)?;
        let mut right = 0;
        let mut tot = 0.0;
        let mut picks = Vec::new();
        for (i, (r, d)) in inf.iter().zip(demos).enumerate() {
            let e = mean_joint_error_deg(&r.trajectory, &d.trajectory)?;
            let best = r
                .weights
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map(|x| x.0)
                .unwrap_or(0);
            right += usize::from(best == i);
            tot += e;
            picks.push(best);
        }
        eprintln!(
            "inference on training scenes [{label}]: mean {:.2} deg, {right}/{} own argmax, {:.1} s, picks {:?}",
            tot / demos.len() as f64,
            demos.len(),
            t1.elapsed().as_secs_f64(),
            if picks.len() <= 30 { picks } else { vec![] }
        );
        if let Some(td) = &test_dir {
            let test = read_demos(td)?;
            let t2 = std::time::Instant::now();
            let ts: Vec<_> = test.iter().map(|d| d.scene.clone()).collect();
            let inf = infer_many(model, &ts, &vc, false, rng)?;
            let e: Vec<f64> = inf
                .iter()
                .zip(&test)
                .map(|(r, d)| mean_joint_error_deg(&r.trajectory, &d.trajectory))
                .collect::<Result<_, _>>()?;
            eprintln!(
                "  test [{label}]: mean {:.2} deg over {} scenes, {:.1} s",
                e.iter().sum::<f64>() / e.len() as f64,
                e.len(),
                t2.elapsed().as_secs_f64()
            );
        }
    }
    // Full-image scene loss 3e4·MSE of training scene i rendered with training code j.
    let n = demos.len();
    let mut renders = Vec::new();
    for j in 0..n {
        renders.push(nfmp::render_scene(model, &z.narrow(0, j, 1)?)?);
    }
    let mut diag_best = 0;
    for (i, d) in demos.iter().enumerate() {
        let row: Vec<f64> = renders
            .iter()
            .map(|r| {
                let a = d.scene.rgb();
                let b = r.rgb();
                let se: f64 = a
                    .iter()
                    .zip(b)
                    .map(|(&x, &y)| ((x as f64 - y as f64) / 255.0).powi(2))
                    .sum();
                3e4 * se / a.len() as f64
            })
            .collect();
        let best = row
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|x| x.0)
            .unwrap_or(0);
        diag_best += usize::from(best == i);
        if n <= 12 {
            eprintln!(
                "scene {i} vs codes: {:?}",
                row.iter().map(|v| v.round()).collect::<Vec<_>>()
            );
        }
    }
    eprintln!("full-image loss is smallest for the own code in {diag_best}/{n} scenes");
    let _ = Tensor::zeros(1, candle_core::DType::F32, &dev)?;
    if let Ok(k) = std::env::var("TRACE") {
        let k: usize = k.parse()?;
        trace(model, &demos[k].scene, &dev)?;
    }
    Ok(())
}

/// Full-image, all-bands fit of one scene's logits, printing the loss and weights.
fn trace(
    model: &nfmp::NfmpModel,
    scene: &nfmp::SceneImage,
    dev: &Device,
) -> Result<(), Box<dyn std::error::Error>> {
    let c = model.config();
    let coords = nfmp::pixel_coords(c.width, c.height);
    let flat: Vec<f32> = coords.iter().flat_map(|p| p.iter().copied()).collect();
    let x = Tensor::from_vec(flat, (1, coords.len(), 2), dev)?;
    let y: Vec<f32> = nfmp::centred_rgb(scene).into_iter().flatten().collect();
    let y = Tensor::from_vec(y, (1, coords.len(), 3), dev)?;
    let n = c.n_train;
    let logits = candle_core::Var::zeros((1, n), candle_core::DType::F32, dev)?;
    let mut opt =
        nf_core::FusedAdam::new(vec![nf_core::ParamGroup::new(vec![logits.clone()], 0.1)])?;
    let e = model.embeddings().as_tensor().detach();
    let (a_s, a_d, _) = model.full_alphas();
    for it in 0..=100 {
        let w = candle_nn::ops::softmax(logits.as_tensor(), candle_core::D::Minus1)?;
        let z = w.matmul(&e)?;
        let (rgb, _) = model.scene(&z, &x, a_s, a_d)?;
        let loss = ((rgb - &y)?.sqr()?.mean_all()? * 3e4)?;
        if it % 10 == 0 {
            let wv = w.to_vec2::<f32>()?[0]
                .iter()
                .map(|v| (v * 100.0).round() / 100.0)
                .collect::<Vec<_>>();
            eprintln!(
                "trace step {it}: loss {:.2} weights {wv:?}",
                loss.to_scalar::<f32>()?
            );
        }
        let g = loss.backward()?;
        opt.step(&g)?;
    }
    Ok(())
}
