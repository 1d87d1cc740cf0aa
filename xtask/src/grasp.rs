//! Method A subcommands: `train grasp-transfer`, `transfer`, `eval grasp-transfer`, and the
//! `grasp-transfer` reproduction (train the three part models, evaluate them on held-out and
//! other-category objects, write `REPORT.md`, `results.json` and figures); the evaluation
//! protocol and the report live in `experiments::grasp`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};
use grasp_transfer::PartModel;
use grasp_transfer::parts::Part;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};

use experiments::grasp::evaluate as experiment;

use crate::reproduce::{Ctx, Mode, Outcome};
use crate::util::{self, Output, check_outputs};

/// Size of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, serde::Serialize)]
pub enum Preset {
    /// Seconds (CI).
    Smoke,
    /// Minutes on 2 cores.
    Quick,
    /// The paper's configuration.
    Full,
}

impl From<Mode> for Preset {
    fn from(m: Mode) -> Self {
        match m {
            Mode::Smoke => Preset::Smoke,
            Mode::Quick => Preset::Quick,
            Mode::Full => Preset::Full,
        }
    }
}

impl From<Preset> for experiments::Size {
    fn from(p: Preset) -> Self {
        match p {
            Preset::Smoke => experiments::Size::Smoke,
            Preset::Quick => experiments::Size::Quick,
            Preset::Full => experiments::Size::Full,
        }
    }
}

impl Preset {
    /// Every configuration of this preset (`crates/grasp-transfer/presets/<preset>.toml`) with the
    /// part's pose learning and `seed`, then the keys of `config` over it (the file wins).
    fn resolve(
        self,
        part: Part,
        seed: u64,
        config: Option<&Path>,
    ) -> anyhow::Result<grasp_transfer::presets::Preset> {
        let size = self.into();
        let base = grasp_transfer::presets::Preset {
            train: experiments::grasp::train_config(size, part, seed),
            transfer: experiments::grasp::transfer_config(size, seed),
            pools: experiments::grasp::pools(size),
            alignment: experiment::alignment_plan(size, seed).0,
        };
        match config {
            None => Ok(base),
            Some(path) => Ok(experiments::config::over(&base, path)?),
        }
    }
}

/// candle's element-wise thread pool (`CANDLE_NUM_THREADS`) spin-waits on its workers; on a
/// loaded 2-core machine that made every fit step 2–3× slower than one thread (measured:
/// 82 → 210 ms). Unless the user chose, run candle's element-wise ops on one thread; matmuls
/// and nf-core's fused kernels use the rayon pool (`RAYON_NUM_THREADS`, both cores) either way.
/// Re-measured with the fused kernels (`examples/search_probe` of grasp-transfer, load ≈ 5):
/// one quick-preset transfer query 1.23–1.28 s with 1 thread vs 3.78–4.41 s with 2; one
/// official-size query (full model, 32 hypotheses × 100 steps) 57.9–58.9 s vs 63.9–66.4 s.
fn candle_threads_default() {
    if std::env::var_os("CANDLE_NUM_THREADS").is_none() {
        // SAFETY: called at the start of a command, before this command starts worker threads
        // that read the environment.
        unsafe { std::env::set_var("CANDLE_NUM_THREADS", "1") };
    }
}

fn parse_part(s: &str) -> anyhow::Result<Part> {
    Part::from_name(s)
        .with_context(|| format!("unknown part `{s}`; expected handle, rim or cuboid"))
}

/// Arguments of `cargo xtask train grasp-transfer`.
#[derive(Args)]
pub struct TrainArgs {
    /// Part model: handle, rim or cuboid.
    #[arg(long, default_value = "handle")]
    part: String,
    /// Size of the run.
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    preset: Preset,
    /// A TOML file over the preset: its keys (any of `[train]`, `[train.model]`, `[pools]`, as in
    /// `crates/grasp-transfer/presets/*.toml`) replace the preset's and `--seed`'s; `--epochs` wins over it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Checkpoint folder: resumed if it holds an unfinished run of the same part and
    /// configuration, left alone if finished, extended if asked for more epochs; any other
    /// checkpoint (or one that does not load) is refused unless `--restart`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the number of epochs (1 to 100000).
    #[arg(long, value_parser = util::bounded(1, util::MAX_EPOCHS))]
    epochs: Option<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Start afresh: move the folder's old content aside to `<out>.old-<UTC time>` (never
    /// deleted) and break a stale lock.
    #[arg(long)]
    restart: bool,
    /// Break a stale lock (`<out>.lock` of a run that is no longer running); a live one is
    /// never broken.
    #[arg(long)]
    break_lock: bool,
}

/// Arguments of `cargo xtask transfer`.
#[derive(Args)]
pub struct TransferArgs {
    /// Trained part model (checkpoint folder).
    #[arg(long)]
    model: PathBuf,
    /// Point cloud in the world frame, metres (PCD, PLY or XYZ).
    #[arg(long)]
    cloud: PathBuf,
    /// Output JSON (grasps best first).
    #[arg(long)]
    out: PathBuf,
    /// Candidate part frames: a JSON file with a list of 4×4 row-major matrices (world frame).
    /// Without it the whole object is searched.
    #[arg(long)]
    candidates: Option<PathBuf>,
    /// Also draw the cloud, the local surface and the grasp.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Size of the fit.
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    preset: Preset,
    /// A TOML file over the preset: its keys (any of `[transfer]`, as in
    /// `crates/grasp-transfer/presets/*.toml`) replace the preset's and `--seed`'s.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Arguments of `cargo xtask eval grasp-transfer`.
#[derive(Args)]
pub struct EvalArgs {
    /// Folder with `handle/`, `rim/`, `cuboid/` checkpoints (as written by `reproduce-paper`).
    #[arg(long)]
    models: PathBuf,
    /// Size of the evaluation.
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    preset: Preset,
    /// Output folder for the report.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Size of the whole-object self-alignment experiment (default: `--preset`).
    #[arg(long, value_enum)]
    alignment: Option<Preset>,
    /// Also simulate every evaluated grasp (rapier3d: lift 20 cm with the Panda hand) and
    /// report physics success per category and setting.
    #[arg(long)]
    physics: bool,
}

/// Arguments of `cargo xtask eval grasp-alignment`.
#[derive(Args)]
pub struct AlignArgs {
    /// Size of the run (full: 64 objects, 2000 epochs, batch 4, 8000 samples, latent 256).
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    preset: Preset,
    /// Category of the whole objects (e.g. mug, kettle, bowl, bottle).
    #[arg(long, default_value = "mug")]
    category: String,
    /// Seed of the objects, their perturbations and the training.
    #[arg(long, default_value_t = 10)]
    seed: u64,
    /// Override the number of training epochs (1 to 100000; the Chamfer distances are then
    /// measured after that many).
    #[arg(long, value_parser = util::bounded(1, util::MAX_EPOCHS))]
    epochs: Option<usize>,
    /// Also write the result as JSON.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Trains (or resumes) one part model with a progress bar; returns it. The folder is locked
/// (`<dir>.lock`) for the whole run; what happens to a checkpoint already there is
/// [`grasp_transfer::open_for_training`]'s decision.
pub(crate) fn train_part(
    part: Part,
    preset: Preset,
    dir: &Path,
    epochs: Option<usize>,
    seed: u64,
    config: Option<&Path>,
    restart: bool,
    break_lock: bool,
) -> anyhow::Result<PartModel> {
    // The folder is read (resumed) and written: the one output, and no input.
    check_outputs(&[], &[Output::Folder(dir)])?;
    let resolved = preset.resolve(part, seed, config)?;
    let mut cfg = resolved.train;
    if let Some(e) = epochs {
        cfg.epochs = e;
    }
    let device = candle_core::Device::Cpu;
    let _lock = util::lock_output(
        dir,
        &format!("train grasp-transfer --part {}", part.name()),
        restart || break_lock,
    )?;
    let opened = grasp_transfer::open_for_training(dir, part.name(), &cfg, restart, &device)
        .map_err(|e| match e {
            grasp_transfer::Error::CheckpointInTheWay { .. } => anyhow::anyhow!(
                "{e} (pass --restart to move the old folder aside and start afresh)"
            ),
            e => anyhow::Error::new(e),
        })?;
    if let Some(aside) = &opened.moved_aside {
        eprintln!(
            "moved the old `{}` aside to `{}`",
            dir.display(),
            aside.display()
        );
    }
    let mut model = opened.model;
    match opened.start {
        grasp_transfer::Start::Fresh => {}
        grasp_transfer::Start::Resume { epoch } => eprintln!(
            "resuming `{}` at epoch {epoch}/{}",
            dir.display(),
            cfg.epochs
        ),
        grasp_transfer::Start::Finished => eprintln!(
            "`{}` holds the finished model ({} epochs); nothing to train",
            dir.display(),
            model.epochs_done
        ),
        grasp_transfer::Start::Extend { from } => eprintln!(
            "extending `{}` from {from} to {} epochs",
            dir.display(),
            cfg.epochs
        ),
    }
    if model.epochs_done >= cfg.epochs {
        return Ok(model);
    }
    model.run_label = format!(
        "xtask at {}, {} rayon threads",
        util::git_commit(),
        rayon::current_num_threads()
    );
    let objects = grasp_transfer::parts::training_objects(part, cfg.instances, seed);
    let dataset = grasp_transfer::parts::part_dataset(part, &objects, &resolved.pools, seed)
        .with_context(|| format!("building the {} training set", part.name()))?;
    let bar = ProgressBar::new(cfg.epochs as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} epochs {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("train {}", part.name()));
    bar.set_position(model.epochs_done as u64);
    // indicatif hides the bar without a terminal; then print a line every tenth of the run.
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let every = (cfg.epochs / 10).max(1);
    grasp_transfer::train(&mut model, &dataset, Some(dir), &mut |s| {
        if !tty && ((s.epoch + 1) % every == 0 || s.epoch + 1 == cfg.epochs) {
            eprintln!(
                "train {} epoch {}/{}: loss {:.3} (sdf {:.3}, z {:.4}, t {:.4}), {:.2} s/epoch",
                part.name(),
                s.epoch + 1,
                cfg.epochs,
                s.loss,
                s.sdf,
                s.latent,
                s.translation,
                s.seconds
            );
        }
        bar.set_position(s.epoch as u64 + 1);
        bar.set_message(format!(
            "loss {:.2} (sdf {:.2}, z {:.3}, t {:.3})",
            s.loss, s.sdf, s.latent, s.translation
        ));
        true
    })?;
    bar.finish();
    Ok(model)
}

pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    candle_threads_default();
    let part = parse_part(&args.part)?;
    let dir = args.out.unwrap_or_else(|| {
        util::workspace_root()
            .join("target/grasp-transfer/models")
            .join(part.name())
    });
    let model = train_part(
        part,
        args.preset,
        &dir,
        args.epochs,
        args.seed,
        args.config.as_deref(),
        args.restart,
        args.break_lock,
    )?;
    let last = model.history.last().map(|s| s.loss).unwrap_or(f64::NAN);
    println!(
        "trained `{}` ({} epochs, final loss {last:.3}); checkpoint `{}`",
        part.name(),
        model.epochs_done,
        dir.display()
    );
    Ok(())
}

use experiments::grasp::rows;

fn iso_from_rows(r: &[[f64; 4]; 4], path: &Path, i: usize) -> anyhow::Result<Isometry3<f64>> {
    let m = Matrix4::from_fn(|a, b| r[a][b]);
    let rot = m.fixed_view::<3, 3>(0, 0).into_owned();
    let ortho = (rot.transpose() * rot - nalgebra::Matrix3::identity()).norm();
    anyhow::ensure!(
        ortho < 1e-4 && rot.determinant() > 0.0 && m.iter().all(|v| v.is_finite()),
        "candidate {i} in `{}` is not a rigid transform",
        path.display()
    );
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot)),
    ))
}

pub fn transfer(args: TransferArgs) -> anyhow::Result<()> {
    let mut inputs = vec![args.model.as_path(), args.cloud.as_path()];
    inputs.extend(args.candidates.as_deref());
    let mut outputs = vec![Output::File(&args.out)];
    outputs.extend(args.png.as_deref().map(Output::File));
    check_outputs(&inputs, &outputs)?;
    candle_threads_default();
    let device = candle_core::Device::Cpu;
    let model = grasp_transfer::load_model(&args.model, &device)
        .with_context(|| format!("loading the part model `{}`", args.model.display()))?;
    let (cloud, dropped) = sdf_data::read_cloud_dropping_non_finite(&args.cloud)
        .with_context(|| format!("reading the point cloud `{}`", args.cloud.display()))?;
    if dropped > 0 {
        eprintln!(
            "dropped {dropped} non-finite points of `{}`",
            args.cloud.display()
        );
    }
    let candidates = match &args.candidates {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading `{}`", p.display()))?;
            let mats: Vec<[[f64; 4]; 4]> = serde_json::from_str(&text)
                .with_context(|| format!("`{}` is not a JSON list of 4×4 matrices", p.display()))?;
            mats.iter()
                .enumerate()
                .map(|(i, r)| iso_from_rows(r, p, i))
                .collect::<anyhow::Result<Vec<_>>>()?
        }
        None => Vec::new(),
    };
    let cfg = args
        .preset
        .resolve(Part::Handle, args.seed, args.config.as_deref())?
        .transfer;
    let result =
        grasp_transfer::transfer(&model, &cloud.points, &candidates, &cfg).with_context(|| {
            format!(
                "transferring `{}` onto `{}`",
                model.name,
                args.cloud.display()
            )
        })?;
    let grasps: Vec<serde_json::Value> = result
        .grasps
        .iter()
        .enumerate()
        .map(|(rank, g)| {
            serde_json::json!({
                "rank": rank,
                "world_from_gripper": rows(&g.world_from_gripper.to_homogeneous()),
                "fit_loss": g.fit_loss,
                "flipped": g.flipped,
                "candidate": g.candidate,
                "colliding_points": g.colliding_points,
                "latent": g.latent,
                "world_from_canonical": rows(&g.world_from_canonical),
                "local_surface": {"vertices": g.surface_vertices, "triangles": g.surface_triangles},
            })
        })
        .collect();
    let out = serde_json::json!({
        "model": args.model.display().to_string(),
        "part": model.name,
        "cloud": args.cloud.display().to_string(),
        "points": cloud.points.len(),
        "grasp_frame": "approach along +x, fingers close along z (metres, world frame)",
        "hypotheses": result.hypotheses,
        "removed_for_collision": result.removed_for_collision,
        "seconds": result.seconds,
        "config": cfg,
        "commit": util::git_commit(),
        "grasps": grasps,
    });
    util::write_atomic(&args.out, serde_json::to_string_pretty(&out)?.as_bytes())?;
    if let Some(png) = &args.png {
        let surface: Vec<nalgebra::Point3<f64>> = result
            .grasps
            .first()
            .map(|g| {
                g.surface_vertices
                    .iter()
                    .map(|v| nalgebra::Point3::new(v[0], v[1], v[2]))
                    .collect()
            })
            .unwrap_or_default();
        let bytes = experiment::scene_png(
            &cloud.points,
            &surface,
            &result
                .grasps
                .iter()
                .take(1)
                .map(|g| g.world_from_gripper)
                .collect::<Vec<_>>(),
            &[],
        )?;
        util::write_atomic(png, &bytes)?;
    }
    match result.grasps.first() {
        Some(g) => println!(
            "{} grasps (best fit loss {:.3}, {} removed for collision) in {:.1} s → `{}`",
            result.grasps.len(),
            g.fit_loss,
            result.removed_for_collision,
            result.seconds,
            args.out.display()
        ),
        None => println!(
            "no collision-free grasp found ({} removed for collision) → `{}`",
            result.removed_for_collision,
            args.out.display()
        ),
    }
    Ok(())
}

pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    candle_threads_default();
    let out = args
        .out
        .unwrap_or_else(|| util::workspace_root().join("target/grasp-transfer/eval"));
    check_outputs(&[&args.models], &[Output::Folder(&out)])?;
    let device = candle_core::Device::Cpu;
    let mut models = Vec::new();
    for part in Part::ALL {
        let dir = args.models.join(part.name());
        let m = grasp_transfer::load_model(&dir, &device)
            .with_context(|| format!("loading `{}`", dir.display()))?;
        models.push((part, m, 0.0));
    }
    let settings = experiment::EvalSettings {
        size: args.preset.into(),
        alignment: args.alignment.unwrap_or(args.preset).into(),
        seed: args.seed,
        commit: util::git_commit(),
        physics: args
            .physics
            .then(|| experiments::grasp::physics::PhysicsSettings::for_size(args.preset.into())),
    };
    let o = experiment::run_and_report(&models, &settings, &out, &mut util::progress_line)?;
    println!("report: {}", o.report.display());
    Ok(())
}

/// `cargo xtask eval grasp-alignment`: one run of the whole-object self-alignment experiment
/// (one category, one seed) with per-epoch progress.
pub fn align(args: AlignArgs) -> anyhow::Result<()> {
    check_outputs(
        &[],
        &args
            .out
            .as_deref()
            .map(Output::File)
            .into_iter()
            .collect::<Vec<_>>(),
    )?;
    candle_threads_default();
    let category = sdf_data::Category::from_name(&args.category).with_context(|| {
        format!(
            "unknown category `{}`; expected one of {}",
            args.category,
            sdf_data::Category::ALL.map(|c| c.name()).join(", ")
        )
    })?;
    let (mut cfg, _, _) = experiment::alignment_plan(args.preset.into(), 0);
    if let Some(e) = args.epochs {
        cfg.train.epochs = e;
    }
    let r = experiment::run_alignment(category, &cfg, args.seed, &mut util::progress_line)?;
    println!(
        "{} seed {}: Chamfer before {:.5}, after {:.5} ({} epochs, {:.0} s)",
        r.category,
        r.seed,
        experiment::mean(&r.chamfer_before),
        experiment::mean(&r.chamfer_after),
        r.epochs,
        r.seconds
    );
    if let Some(out) = &args.out {
        let json = serde_json::json!({
            "config": cfg,
            "commit": util::git_commit(),
            "result": r,
        });
        util::write_atomic(out, serde_json::to_string_pretty(&json)?.as_bytes())?;
    }
    Ok(())
}

pub fn reproduce(ctx: &Ctx) -> anyhow::Result<Outcome> {
    candle_threads_default();
    let preset = Preset::from(ctx.mode);
    let out = ctx.out_root.join("grasp-transfer");
    let mut models = Vec::new();
    for part in Part::ALL {
        let dir = out.join("models").join(part.name());
        let start = std::time::Instant::now();
        let m = train_part(
            part,
            preset,
            &dir,
            None,
            ctx.seed,
            None,
            ctx.restart,
            ctx.break_lock,
        )?;
        models.push((part, m, start.elapsed().as_secs_f64()));
    }
    let settings = experiment::EvalSettings {
        size: preset.into(),
        alignment: Preset::from(ctx.alignment).into(),
        seed: ctx.seed,
        commit: util::git_commit(),
        // The reproduction reports physics success (issue 14).
        physics: Some(experiments::grasp::physics::PhysicsSettings::for_size(
            preset.into(),
        )),
    };
    let o = experiment::run_and_report(&models, &settings, &out, &mut util::progress_line)?;
    Ok(Outcome::Ran {
        report: o.report,
        summary: o.summary,
    })
}
