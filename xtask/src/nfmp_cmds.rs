//! Method B subcommands: `gen-data nfmp`, `train nfmp`, `nfmp-infer`, `eval nfmp`,
//! and the `nfmp` reproduction (`reproduce-paper nfmp`); the benchmark generators and the
//! report live in `experiments::nfmp`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::reproduce::{Ctx, Outcome};
use crate::util::{self, Output, check_outputs, write_atomic};

use experiments::nfmp::{Task, generate};
pub use experiments::nfmp::{quick_infer_config, quick_train_config};

/// Arguments of `cargo xtask gen-data nfmp`.
#[derive(Args)]
pub struct GenDataArgs {
    /// Output folder; each task goes to `<out>/<task>/{train_3x3,test_4x4,test_5x5}` (3 axes for between-walls).
    #[arg(long)]
    out: PathBuf,
    /// Scene size: full (the default) 128×128, quick and smoke 64×64.
    #[command(flatten)]
    size: util::SizeArgs,
    /// Recorded in `dataset.json` (the generators draw no random numbers).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Arguments of `cargo xtask train nfmp`.
#[derive(Args)]
pub struct TrainArgs {
    /// Folder of training demonstrations (one sub-folder each with scene.png and trajectory.csv).
    #[arg(long)]
    data: PathBuf,
    /// Model folder to write (weights, config and manifest; `train.json` beside them). An
    /// existing model of the same configuration and seed is kept; anything else there is
    /// refused unless `--restart`.
    #[arg(long)]
    out: PathBuf,
    /// Configuration: full (the default) the official one (`crates/nfmp/presets/official.toml`),
    /// quick the reduced CPU one (width 64, 1024 pixels, 600 epochs;
    /// `crates/experiments/presets/nfmp-train-quick.toml`), smoke the CI reproduction's
    /// (`[nfmp]` of `crates/experiments/presets/nfmp-smoke.toml`, 40 epochs).
    #[command(flatten)]
    size: util::SizeArgs,
    /// A TOML file over the configuration: its keys (any of `[train]`, `[train.loss]`,
    /// `[train.validation]`, as in `crates/nfmp/presets/official.toml`) replace the preset's;
    /// `--epochs` wins over it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Epochs (overrides the configuration; 1 to 100000).
    #[arg(long, value_parser = util::bounded(1, util::MAX_EPOCHS))]
    epochs: Option<usize>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Start afresh: move the folder's old content aside to `<out>.old-<UTC time>` (never
    /// deleted) and break a stale lock.
    #[arg(long)]
    restart: bool,
    /// Break a stale lock (`<out>.lock` of a run that is no longer running).
    #[arg(long)]
    break_lock: bool,
}

/// Arguments of `cargo xtask nfmp-infer`.
#[derive(Args)]
pub struct InferArgs {
    /// Trained model: the folder written by `train nfmp` (or an older single-file
    /// `.safetensors` checkpoint).
    #[arg(long)]
    model: PathBuf,
    /// Scene image (8-bit RGB PNG of the model's size).
    #[arg(long)]
    scene: PathBuf,
    /// Trajectory CSV to write (`t,q1,...,qn`).
    #[arg(long)]
    out: PathBuf,
    /// Also write the reconstructed scene here.
    #[arg(long)]
    reconstruction: Option<PathBuf>,
    /// Output time steps (0, the default: the training resolution; at most 100000).
    #[arg(long, default_value_t = 0, value_parser = util::bounded(0, nfmp::MAX_OUT_STEPS as u64))]
    steps: usize,
    /// A TOML file over the inference settings: its `[infer]` keys (as in
    /// `crates/experiments/presets/nfmp-train-quick.toml`) replace the preset's and `--steps`'.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the random pixel subsets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Arguments of `cargo xtask eval nfmp`.
#[derive(Args)]
pub struct EvalArgs {
    /// Trained model: the folder written by `train nfmp` (or an older single-file
    /// `.safetensors` checkpoint).
    #[arg(long)]
    model: PathBuf,
    /// Folder of test demonstrations (their trajectories are the ground truth).
    #[arg(long)]
    data: PathBuf,
    /// Write per-scene errors and blending weights here (JSON).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The model's training folder: also score nearest-demonstration retrieval (the training
    /// trajectory whose code renders closest to each scene), the baseline NFMP must beat.
    #[arg(long)]
    train: Option<PathBuf>,
    /// Seed of the random pixel subsets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A TOML file over the inference preset: its `[infer]` keys (as in
    /// `crates/experiments/presets/nfmp-train-quick.toml`) replace the preset's; `--out`'s JSON
    /// embeds the file, the preset and the inference settings that ran.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn gen_data(args: GenDataArgs) -> anyhow::Result<()> {
    check_outputs(&[], &[Output::Folder(&args.out)])?;
    let size = match args.size.or(util::Preset::Full) {
        util::Preset::Full => 128,
        util::Preset::Quick | util::Preset::Smoke => 64,
    };
    let g = generate::Generator::new()?;
    for task in Task::ALL {
        let t0 = std::time::Instant::now();
        let splits = g.task(task, size)?;
        generate::write_task(&args.out, task, size, &splits, args.seed)?;
        eprintln!(
            "{}: {} demonstrations ({}) in {:.1} s",
            task.name(),
            splits.iter().map(|s| s.demos.len()).sum::<usize>(),
            splits
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            t0.elapsed().as_secs_f64()
        );
    }
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

/// What an NFMP model given as `--model` consists of, for the output guard: the model folder,
/// or, for an older single-file checkpoint, the weights file and the config beside it (`.json`).
fn checkpoint_files(model: &std::path::Path) -> [PathBuf; 2] {
    if model.is_dir() {
        [model.to_path_buf(), model.to_path_buf()]
    } else {
        [model.to_path_buf(), model.with_extension("json")]
    }
}

pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    check_outputs(&[&args.data], &[Output::Folder(&args.out)])?;
    let demos = nfmp::read_demos(&args.data)?;
    let mut cfg = match args.size.or(util::Preset::Full) {
        util::Preset::Quick => quick_train_config(args.epochs.unwrap_or(600)),
        util::Preset::Smoke => experiments::nfmp::mode_config(experiments::Size::Smoke).nfmp,
        util::Preset::Full => nfmp::TrainConfig::official(),
    };
    if let Some(path) = &args.config {
        let base = nfmp::presets::Preset {
            train: cfg,
            infer: quick_infer_config(),
        };
        cfg = experiments::config::over(&base, path)?.train;
    }
    if let Some(e) = args.epochs {
        cfg.epochs = e;
    }
    let dev = candle_core::Device::Cpu;
    let _lock = crate::util::lock_output(&args.out, "train nfmp", args.restart || args.break_lock)?;
    match nfmp::open_for_training(&args.out, &cfg, args.seed, args.restart, &dev) {
        Ok(nfmp::NfmpStart::Finished(_)) => {
            eprintln!(
                "`{}` holds the model of this configuration and seed; nothing to train",
                args.out.display()
            );
            return Ok(());
        }
        Ok(nfmp::NfmpStart::Fresh { moved_aside }) => {
            if let Some(aside) = moved_aside {
                eprintln!(
                    "moved the old `{}` aside to `{}`",
                    args.out.display(),
                    aside.display()
                );
            }
        }
        Err(e @ nfmp::Error::ModelInTheWay { .. }) => {
            anyhow::bail!("{e} (pass --restart to move the old folder aside and start afresh)")
        }
        Err(e) => return Err(e.into()),
    }
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let total = cfg.epochs;
    let t0 = std::time::Instant::now();
    let (mut model, report) = nfmp::train(&demos, &cfg, &mut rng, &dev, &mut |p| match p {
        nfmp::Progress::Epoch(l) if l.epoch % 50 == 0 || l.epoch + 1 == total => eprintln!(
            "[{:>6.1} s] epoch {:>5}/{total}: loss {:.2} (scene {:.2}, motion {:.2}, deformation {:.4}, code {:.2})",
            t0.elapsed().as_secs_f64(),
            l.epoch,
            l.total,
            l.scene,
            l.motion,
            l.deformation,
            l.code
        ),
        nfmp::Progress::Validation(e, err) => eprintln!(
            "[{:>6.1} s] epoch {e}: validation {err:.3} deg",
            t0.elapsed().as_secs_f64()
        ),
        _ => {}
    })?;
    model.set_training(nfmp::TrainingRecord {
        config: cfg.clone(),
        seed: args.seed,
    });
    model.save(&args.out)?;
    // Issue 20: the error of scene-only inference on the training scenes themselves, with the
    // inference settings `nfmp-infer` uses; a large one means even the demonstrations are not
    // recovered from their scenes.
    let scenes: Vec<nfmp::SceneImage> = demos.iter().map(|d| d.scene.clone()).collect();
    let inf = nfmp::infer_many(&model, &scenes, &cfg.validation, false, &mut rng)?;
    let mut train_errs = Vec::new();
    for (r, d) in inf.iter().zip(&demos) {
        train_errs.push(nfmp::mean_joint_error_deg(&r.trajectory, &d.trajectory)?);
    }
    let (mean, worst, at) = nfmp::summarise(&train_errs).context("no demonstrations")?;
    eprintln!(
        "training-scene error (scene-only inference on the {} training scenes): mean {mean:.2} deg, worst {worst:.2} deg ({})",
        demos.len(),
        demos[at].name
    );
    let log = args.out.join("train.json");
    write_atomic(
        &log,
        serde_json::to_string_pretty(&serde_json::json!({"config": cfg, "seed": args.seed, "commit": crate::util::git_commit(), "report": report,
            "training_scene_error_deg": {"mean": mean, "worst": worst, "worst_demo": demos[at].name, "per_demo": train_errs}}))?
            .as_bytes(),
    )?;
    eprintln!(
        "kept epoch {} (validation {:.3} deg); {:.1} s; wrote {} and {}",
        report.best_epoch,
        report.best_validation_deg,
        report.seconds,
        args.out.display(),
        log.display()
    );
    Ok(())
}

pub fn infer(args: InferArgs) -> anyhow::Result<()> {
    let [weights, config] = checkpoint_files(&args.model);
    let mut outputs = vec![Output::File(&args.out)];
    outputs.extend(args.reconstruction.as_deref().map(Output::File));
    check_outputs(&[&weights, &config, &args.scene], &outputs)?;
    let dev = candle_core::Device::Cpu;
    let model = nfmp::NfmpModel::load(&args.model, &dev)?;
    let scene = nfmp::SceneImage::read_png(&args.scene)?;
    let mut cfg = quick_infer_config();
    cfg.out_steps = args.steps;
    if let Some(path) = &args.config {
        let base = nfmp::presets::Preset {
            train: quick_train_config(600),
            infer: cfg,
        };
        cfg = experiments::config::over(&base, path)?.infer;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let t0 = std::time::Instant::now();
    let r = nfmp::infer(&model, &scene, &cfg, &mut rng)
        .with_context(|| format!("inferring `{}`", args.scene.display()))?;
    r.trajectory.write_csv(&args.out)?;
    if let (Some(p), Some(img)) = (&args.reconstruction, &r.scene) {
        img.write_png(p)?;
    }
    let mut w: Vec<(usize, f32)> = r.weights.iter().copied().enumerate().collect();
    w.sort_by(|a, b| b.1.total_cmp(&a.1));
    eprintln!(
        "fitted in {:.1} s (scene loss {:.2}); largest weights: {}; wrote {}",
        t0.elapsed().as_secs_f64(),
        r.final_loss,
        w.iter()
            .take(4)
            .map(|(i, v)| format!("demo {i}: {v:.3}"))
            .collect::<Vec<_>>()
            .join(", "),
        args.out.display()
    );
    if r.is_one_hot() {
        let (i, v) = r.max_weight();
        eprintln!(
            "warning: the blend is nearly one-hot (largest weight {v:.3} on training demonstration {i}, above {}): the trajectory is close to that demonstration's, not an interpolation between demonstrations",
            nfmp::ONE_HOT_WEIGHT
        );
    }
    Ok(())
}

pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    let [weights, config] = checkpoint_files(&args.model);
    let mut inputs: Vec<&std::path::Path> = vec![&weights, &config, &args.data];
    inputs.extend(args.train.as_deref());
    check_outputs(
        &inputs,
        &args
            .out
            .as_deref()
            .map(Output::File)
            .into_iter()
            .collect::<Vec<_>>(),
    )?;
    let dev = candle_core::Device::Cpu;
    let model = nfmp::NfmpModel::load(&args.model, &dev)?;
    let demos = nfmp::read_demos(&args.data)?;
    let scenes: Vec<nfmp::SceneImage> = demos.iter().map(|d| d.scene.clone()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let t0 = std::time::Instant::now();
    let run: experiments::config::RunConfig<nfmp::presets::Preset> =
        experiments::config::run_config(
            "crates/experiments/presets/nfmp-train-quick.toml",
            experiments::nfmp::TRAIN_QUICK,
            args.config.as_deref(),
        )?;
    let infer_cfg = run.value.infer;
    let inf = nfmp::infer_many(&model, &scenes, &infer_cfg, false, &mut rng)?;
    let mut errs = Vec::new();
    for (r, d) in inf.iter().zip(&demos) {
        let e = nfmp::mean_joint_error_deg(&r.trajectory, &d.trajectory)
            .with_context(|| format!("comparing with `{}`", d.name))?;
        eprintln!("{}: {e:.3} deg", d.name);
        errs.push(e);
    }
    let (mean, worst, at) = nfmp::summarise(&errs).context("no demonstrations")?;
    let one_hot = inf.iter().filter(|r| r.is_one_hot()).count();
    eprintln!(
        "{} scenes in {:.1} s: mean {mean:.3} deg, worst {worst:.3} deg ({}); {one_hot} of them nearly one-hot (largest weight above {})",
        demos.len(),
        t0.elapsed().as_secs_f64(),
        demos[at].name,
        nfmp::ONE_HOT_WEIGHT
    );
    let retrieval = match &args.train {
        Some(dir) => {
            let train = nfmp::read_demos(dir)?;
            let r = nfmp::retrieve_nearest(&model, &train, &scenes)
                .with_context(|| format!("retrieval from `{}`", dir.display()))?;
            let mut rerrs = Vec::new();
            for (r, d) in r.iter().zip(&demos) {
                rerrs.push(nfmp::mean_joint_error_deg(&r.trajectory, &d.trajectory)?);
            }
            let (rmean, rworst, _) = nfmp::summarise(&rerrs).context("no demonstrations")?;
            eprintln!(
                "retrieval (nearest training demonstration by scene loss): mean {rmean:.3} deg, worst {rworst:.3} deg; NFMP {} it",
                if mean < rmean {
                    "beats"
                } else {
                    "does not beat"
                }
            );
            Some(
                serde_json::json!({"mean_deg": rmean, "worst_deg": rworst, "per_scene_deg": rerrs,
                "chosen": r.iter().map(|x| x.index).collect::<Vec<_>>()}),
            )
        }
        None => None,
    };
    if let Some(out) = &args.out {
        let rows: Vec<_> = demos
            .iter()
            .zip(&errs)
            .zip(&inf)
            .map(|((d, e), r)| serde_json::json!({"demo": d.name, "error_deg": e, "weights": r.weights}))
            .collect();
        write_atomic(
            out,
            serde_json::to_string_pretty(&serde_json::json!({"mean_deg": mean, "worst_deg": worst, "scenes": rows, "retrieval": retrieval, "seed": args.seed, "commit": crate::util::git_commit(),
                "infer": infer_cfg, "preset_file": run.record}))?
                .as_bytes(),
        )?;
    }
    Ok(())
}

pub fn reproduce(ctx: &Ctx) -> anyhow::Result<Outcome> {
    let o = experiments::nfmp::reproduce(&ctx.reproduction(), &mut crate::util::progress_line)?;
    Ok(Outcome::Ran {
        report: o.report,
        summary: o.summary,
    })
}

/// `reproduce-paper nfmp-ablations`: thesis Fig. 4.2 and 4.3 on the image benchmarks.
pub fn reproduce_ablations(ctx: &Ctx) -> anyhow::Result<Outcome> {
    let o = experiments::nfmp::reproduce_ablations(
        &ctx.reproduction(),
        &mut crate::util::progress_line,
    )?;
    Ok(Outcome::Ran {
        report: o.report,
        summary: o.summary,
    })
}

/// `reproduce-paper nfmp-multi-valued`: the cost field on the two-sided benchmark.
pub fn reproduce_multi_valued(ctx: &Ctx) -> anyhow::Result<Outcome> {
    ran(experiments::nfmp::two_sided::reproduce_multi_valued(
        &ctx.reproduction(),
        &mut crate::util::progress_line,
    )?)
}

/// The summary row of a reproduction that ran.
fn ran(o: experiments::Outcome) -> anyhow::Result<Outcome> {
    Ok(Outcome::Ran {
        report: o.report,
        summary: o.summary,
    })
}

/// `reproduce-paper nfmp-sdf`: SDF scenes with joint-space motions.
pub fn reproduce_sdf(ctx: &Ctx) -> anyhow::Result<Outcome> {
    ran(experiments::nfmp::sdf_scenes::reproduce_sdf(
        &ctx.reproduction(),
        &mut crate::util::progress_line,
    )?)
}
