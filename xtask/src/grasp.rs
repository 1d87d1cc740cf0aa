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

use experiments::grasp::baselines::Method;
use experiments::grasp::evaluate as experiment;

use crate::reproduce::{Ctx, Outcome};
use crate::util::{self, Output, check_outputs};

pub use crate::util::Preset;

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

/// The user's `--config` of an evaluation: its fit configuration over `preset`'s and the
/// file's record for the report.
fn user_config(
    preset: Preset,
    seed: u64,
    config: Option<&Path>,
) -> anyhow::Result<Option<experiment::UserConfig>> {
    let Some(path) = config else {
        return Ok(None);
    };
    let transfer = preset.resolve(Part::Handle, seed, Some(path))?.transfer;
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the configuration `{}`", path.display()))?;
    let file = path.display().to_string();
    let record = experiments::config::record(&file, &text);
    Ok(Some(experiment::UserConfig {
        transfer,
        record,
        file,
    }))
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
    /// Part model: handle, rim or cuboid (default handle; not with `--meshes`).
    #[arg(long)]
    part: Option<String>,
    /// Size of the run.
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    preset: Preset,
    /// A TOML file over the preset: its keys (any of `[train]`, `[train.model]`, `[pools]`, as in
    /// `crates/grasp-transfer/presets/*.toml`) replace the preset's and `--seed`'s; `--epochs` wins over it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Checkpoint folder (default `target/grasp-transfer/models/<part>` of the current
    /// directory): resumed if it holds an unfinished run of the same part and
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
    /// Train on your own meshes instead of a procedural category: a folder of OBJ, STL or PLY
    /// files (at least 2, metres, in one shared canonical pose); needs `--grasp` and `--out`.
    /// Nothing in the folder is ever written.
    #[arg(long, requires_all = ["grasp", "out"], conflicts_with = "part")]
    meshes: Option<PathBuf>,
    /// The one demonstrated grasp (a grasp file, robot-io README): `mesh` names the mesh of
    /// `--meshes` it is on, the pose in that mesh's frame.
    #[arg(long, requires = "meshes")]
    grasp: Option<PathBuf>,
    /// Radius of the local surface around the grasp, metres on the demonstration mesh
    /// (default: 0.5 of the mesh's bounding radius, the paper's).
    #[arg(long, requires = "meshes")]
    part_radius: Option<f64>,
    /// The meshes are not in one shared pose: first bring every mesh into the demonstration
    /// mesh's frame by the whole-object self-alignment (the preset's `[alignment]` model), then
    /// train the part model; prints how far each mesh was moved.
    #[arg(long, requires = "meshes")]
    align: bool,
    /// Train the whole-object baseline model of the part's training objects (issue 14) instead
    /// of the part model (default folder `target/grasp-transfer/models/whole-<part>`).
    #[arg(long)]
    whole: bool,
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
    /// Output grasp file (robot-io README: best first, in the cloud's frame, with width,
    /// score, fit loss, support, collisions and the 4×4 `matrix`); `ik --target` reads it.
    #[arg(long)]
    out: PathBuf,
    /// Candidate part frames: a grasp file in the cloud's frame (or, as before, a JSON list of
    /// 4×4 row-major matrices). Without it the whole object is searched.
    #[arg(long)]
    candidates: Option<PathBuf>,
    /// Name of the cloud's frame, written as the grasp file's `frame` (e.g. `panda_link0` when
    /// the cloud is in the robot's base frame, so that `ik --target` needs no `--base-in-frame`).
    #[arg(long, default_value = "world")]
    frame: String,
    /// Keep only the cloud's points in this box of its frame, `xmin,ymin,zmin,xmax,ymax,zmax`
    /// (m), before anything else (a raw scene cloud: the object and a margin).
    #[arg(long)]
    crop: Option<String>,
    /// Remove the table plane (RANSAC, seeded by `--seed`: a plane within 20° of the frame's
    /// `+z`, its points within 5 mm and everything below it). The cloud must be in a frame whose
    /// `+z` points up from the table: map a camera-frame cloud by `world_from_camera` first.
    #[arg(long)]
    remove_table: bool,
    /// Also draw the cloud, the local surface and the grasp.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Also write the best grasp's reconstructed local surface (the fitted field's zero level
    /// inside its ball, in the cloud's frame) as a mesh, `.obj` or `.ply` by the extension. The
    /// grasp file itself holds no mesh.
    #[arg(long)]
    surface: Option<PathBuf>,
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
    /// Output folder for the report (default `target/grasp-transfer/eval` of the current
    /// directory).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A TOML file over the preset: its `[transfer]` keys (as in
    /// `crates/grasp-transfer/presets/*.toml`) replace the preset's fit configuration and
    /// `--seed`'s; the report embeds the file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Size of the whole-object self-alignment experiment (default: `--preset`).
    #[arg(long, value_enum)]
    alignment: Option<Preset>,
    /// Also simulate every evaluated grasp (rapier3d: lift 20 cm with the Panda hand) and
    /// report physics success per category and setting.
    #[arg(long)]
    physics: bool,
    /// Methods to evaluate, comma-separated: local (the part models), whole (the whole-object
    /// models in `<models>/whole-<part>`, from `train grasp-transfer --whole` or
    /// `reproduce-paper`), icp (ICP of the demonstration object).
    #[arg(long, value_delimiter = ',', default_values_t = [MethodArg::Local, MethodArg::Whole, MethodArg::Icp])]
    method: Vec<MethodArg>,
}

/// A method of `eval grasp-transfer --method`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// The local-surface part models.
    Local,
    /// The whole-object baseline models.
    Whole,
    /// ICP of the demonstration object.
    Icp,
}

impl std::fmt::Display for MethodArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.method().name())
    }
}

impl MethodArg {
    fn method(self) -> Method {
        match self {
            MethodArg::Local => Method::Local,
            MethodArg::Whole => Method::Whole,
            MethodArg::Icp => Method::Icp,
        }
    }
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
    /// A TOML file in the layout of `crates/grasp-transfer/presets/<preset>.toml` read over the
    /// preset (its `[alignment]` tables count here); `--epochs` is applied after it. The JSON
    /// output embeds the file.
    #[arg(long)]
    config: Option<PathBuf>,
}

/// Trains (or resumes) one part model with a progress bar (with `whole`, the part's
/// whole-object baseline model); returns it. The folder is locked
/// (`<dir>.lock`) for the whole run; what happens to a checkpoint already there is
/// [`grasp_transfer::open_for_training`]'s decision.
#[allow(clippy::too_many_arguments)]
pub(crate) fn train_part(
    part: Part,
    preset: Preset,
    dir: &Path,
    epochs: Option<usize>,
    seed: u64,
    config: Option<&Path>,
    restart: bool,
    break_lock: bool,
    whole: bool,
) -> anyhow::Result<PartModel> {
    // The folder is read (resumed) and written: the one output, and no input.
    check_outputs(&[], &[Output::Folder(dir)])?;
    let resolved = preset.resolve(part, seed, config)?;
    let mut cfg = resolved.train;
    if whole {
        cfg = grasp_transfer::baselines::whole_object_config(&cfg, &resolved.pools);
    }
    if let Some(e) = epochs {
        cfg.epochs = e;
    }
    let name = if whole {
        format!("whole-{}", part.name())
    } else {
        part.name().to_string()
    };
    let device = candle_core::Device::Cpu;
    let _lock = util::lock_output(
        dir,
        &format!("train grasp-transfer --part {name}"),
        restart || break_lock,
    )?;
    let opened = grasp_transfer::open_for_training(dir, &name, &cfg, restart, &device).map_err(
        |e| match e {
            grasp_transfer::Error::CheckpointInTheWay { .. } => anyhow::anyhow!(
                "{e} (pass --restart to move the old folder aside and start afresh)"
            ),
            e => anyhow::Error::new(e),
        },
    )?;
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
    bar.set_prefix(format!("train {name}"));
    bar.set_position(model.epochs_done as u64);
    // indicatif hides the bar without a terminal; then print a line every tenth of the run.
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let every = (cfg.epochs / 10).max(1);
    grasp_transfer::train(&mut model, &dataset, Some(dir), &mut |s| {
        report_epoch(&bar, tty, every, &format!("train {name}"), s, cfg.epochs);
        true
    })?;
    bar.finish();
    Ok(model)
}

/// One epoch of a part-model training on the progress bar, and (without a terminal, where
/// indicatif hides the bar) a line every `every` epochs and at the last of `total`.
fn report_epoch(
    bar: &ProgressBar,
    tty: bool,
    every: usize,
    label: &str,
    s: &grasp_transfer::EpochStats,
    total: usize,
) {
    if !tty && ((s.epoch + 1).is_multiple_of(every) || s.epoch + 1 == total) {
        eprintln!(
            "{label} epoch {}/{}: loss {:.3} (sdf {:.3}, z {:.4}, t {:.4}), {:.2} s/epoch",
            s.epoch + 1,
            total,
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
}

pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    candle_threads_default();
    if let (Some(meshes), Some(grasp), Some(out)) = (&args.meshes, &args.grasp, &args.out) {
        return train_own(&args, meshes, grasp, out);
    }
    let part = parse_part(args.part.as_deref().unwrap_or("handle"))?;
    let dir = args.out.unwrap_or_else(|| {
        let models = PathBuf::from("target/grasp-transfer/models");
        if args.whole {
            models.join(format!("whole-{}", part.name()))
        } else {
            models.join(part.name())
        }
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
        args.whole,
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

/// `cargo xtask train grasp-transfer --meshes DIR --grasp FILE --out DIR`: the user's own
/// meshes through [`grasp_transfer::train_from_folder`], with a progress bar.
fn train_own(args: &TrainArgs, meshes: &Path, grasp: &Path, out: &Path) -> anyhow::Result<()> {
    check_outputs(&[meshes, grasp], &[Output::Folder(out)])?;
    let resolved = args
        .preset
        .resolve(Part::Handle, args.seed, args.config.as_deref())?;
    let mut train = resolved.train;
    if let Some(e) = args.epochs {
        train.epochs = e;
    }
    let name = grasp
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "part".into());
    let options = grasp_transfer::UserTraining {
        train,
        pools: resolved.pools.clone(),
        part_radius_m: args.part_radius,
        restart: args.restart,
        name,
        align: args.align.then(|| resolved.alignment.clone()),
    };
    let _lock = util::lock_output(
        out,
        &format!("train grasp-transfer --meshes {}", meshes.display()),
        args.restart || args.break_lock,
    )?;
    // The folder is read before the bar starts: say what was found.
    let folder = grasp_transfer::read_mesh_folder(meshes, grasp)?;
    for w in folder.warnings() {
        eprintln!("warning: {w}");
    }
    let cfg = grasp_transfer::user_data::user_train_config(&folder, &options)?;
    eprintln!(
        "{} meshes of `{}` (demonstration on `{}`, its frame {:.1} mm from the surface); {} epochs of batch {}, local radius {:.3} (unit sphere)",
        folder.meshes.len(),
        meshes.display(),
        folder.meshes[0].file_name(),
        folder.grasp_surface_distance_m * 1e3,
        cfg.epochs,
        cfg.batch_size,
        cfg.radius
    );
    drop(folder);
    let bar = ProgressBar::new(cfg.epochs as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} epochs {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix("train own meshes");
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let every = (cfg.epochs / 10).max(1);
    let total = cfg.epochs;
    let report = grasp_transfer::train_from_folder(
        meshes,
        grasp,
        out,
        &options,
        &candle_core::Device::Cpu,
        &mut |stage, s| {
            if stage == grasp_transfer::user_data::Stage::Align {
                if s.epoch == 0 || (s.epoch + 1) % 25 == 0 {
                    eprintln!(
                        "align epoch {}: loss {:.3} (sdf {:.3})",
                        s.epoch + 1,
                        s.loss,
                        s.sdf
                    );
                }
                return true;
            }
            report_epoch(&bar, tty, every, "train", s, total);
            true
        },
    )?;
    bar.finish();
    match report.start {
        grasp_transfer::Start::Resume { epoch } => eprintln!("resumed at epoch {epoch}"),
        grasp_transfer::Start::Finished => {
            eprintln!(
                "`{}` holds the finished model; nothing to train",
                out.display()
            )
        }
        _ => {}
    }
    if let Some(aside) = &report.moved_aside {
        eprintln!(
            "moved the old `{}` aside to `{}`",
            out.display(),
            aside.display()
        );
    }
    if let Some(moves) = &report.moves {
        for m in moves {
            println!(
                "aligned `{}`: turned by {:.1}°, shifted by {:.1} mm into the frame of `{}`",
                m.file,
                m.angle_deg,
                m.shift_m * 1e3,
                report.folder.meshes[0].file_name()
            );
        }
    }
    let last = report
        .model
        .history
        .last()
        .map(|s| s.loss)
        .unwrap_or(f64::NAN);
    println!(
        "trained `{}` on {} meshes ({} epochs, final loss {last:.3}); checkpoint `{}`",
        report.model.name,
        report.folder.meshes.len(),
        report.model.epochs_done,
        out.display()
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
    let cloud = prepare_scene(cloud, &args)?;
    let candidates = match &args.candidates {
        Some(p) => read_candidates(p, &args.frame)?,
        None => Vec::new(),
    };
    let mut cfg = args
        .preset
        .resolve(Part::Handle, args.seed, args.config.as_deref())?
        .transfer;
    // The local ball the model was trained with (a `--part-radius` model differs from 0.5).
    cfg.radius = model.train_config.radius;
    let result =
        grasp_transfer::transfer(&model, &cloud.points, &candidates, &cfg).with_context(|| {
            format!(
                "transferring `{}` onto `{}`",
                model.name,
                args.cloud.display()
            )
        })?;
    let grasps: Vec<robot_io::Grasp> = result
        .grasps
        .iter()
        .enumerate()
        .map(|(rank, g)| own_grasp(g, rank, &cloud.points))
        .collect::<anyhow::Result<_>>()?;
    let mut file = robot_io::GraspFile::new(&args.frame, grasps);
    file.details = Some(serde_json::json!({
        "producer": "cargo xtask transfer",
        "model": args.model.display().to_string(),
        "part": model.name,
        "cloud": args.cloud.display().to_string(),
        "points": cloud.points.len(),
        "score": "minus the fit loss (higher is better)",
        "hypotheses": result.hypotheses,
        "removed_for_collision": result.removed_for_collision,
        "seconds": result.seconds,
        "config": cfg,
        "commit": util::git_commit(),
    }));
    robot_io::write_grasp_file(&args.out, &file)?;
    if let (Some(path), Some(g)) = (&args.surface, result.grasps.first()) {
        write_surface(path, g)?;
    }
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
        None => anyhow::bail!(
            "no collision-free grasp found among {} hypotheses ({} removed for collision); \
             the empty result is in `{}`",
            result.hypotheses,
            result.removed_for_collision,
            args.out.display()
        ),
    }
    Ok(())
}

/// The local surface of grasp `g` as a mesh file (`--surface`).
fn write_surface(path: &std::path::Path, g: &grasp_transfer::Grasp) -> anyhow::Result<()> {
    anyhow::ensure!(
        !g.surface_vertices.is_empty(),
        "--surface `{}`: the best fit has no local surface (its field has no zero level in \
         the ball at the preset's `mesh_resolution`, or the resolution is below 2)",
        path.display()
    );
    let vertices = g
        .surface_vertices
        .iter()
        .map(|v| nalgebra::Point3::new(v[0], v[1], v[2]))
        .collect();
    let faces = g
        .surface_triangles
        .iter()
        .map(|t| t.map(|i| i as u32))
        .collect();
    let mesh = sdf_data::TriangleMesh::new(vertices, faces)
        .with_context(|| format!("the local surface for `{}`", path.display()))?;
    sdf_data::write_mesh(path, &mesh).with_context(|| format!("writing `{}`", path.display()))
}

/// One transferred grasp as a grasp-file entry: the pose, the opening (the span across the
/// fingers of the cloud points in the closing region of the fully open hand, plus 1 cm, at most
/// the hand's 8 cm; 8 cm when the region is empty), score = −fit loss, the support (points in
/// the closing region) and collisions, and the method's details.
fn own_grasp(
    g: &grasp_transfer::Grasp,
    rank: usize,
    cloud: &[nalgebra::Point3<f64>],
) -> anyhow::Result<robot_io::Grasp> {
    let hand = robot_io::ParallelJawGripper::panda();
    let open = grasp_transfer::gripper::OPENING_M;
    let inside = robot_io::closing_region_points(&hand, &g.world_from_gripper, open, cloud)?;
    let span = inside
        .iter()
        .map(|&i| {
            g.world_from_gripper
                .inverse_transform_point(&cloud[i])
                .z
                .abs()
        })
        .fold(None, |m: Option<f64>, z| Some(m.map_or(z, |m| m.max(z))));
    let width = span.map_or(open, |z| (2.0 * z + 0.01).min(open));
    let mut out = robot_io::Grasp::from_pose(&g.world_from_gripper, width);
    out.score = Some(-g.fit_loss);
    out.fit_loss = Some(g.fit_loss);
    out.support = Some(inside.len() as u64);
    out.collisions = g.colliding_points.map(|c| c as u64);
    out.details = Some(serde_json::json!({
        "rank": rank,
        "flipped": g.flipped,
        "candidate": g.candidate,
        "ball_support": g.support,
        "latent": g.latent,
        "world_from_canonical": rows(&g.world_from_canonical),
    }));
    Ok(out)
}

/// `--crop` then `--remove-table` on the cloud read by `transfer`, saying what each removed.
fn prepare_scene(
    mut cloud: sdf_data::PointCloud,
    args: &TransferArgs,
) -> anyhow::Result<sdf_data::PointCloud> {
    if let Some(text) = &args.crop {
        let v: Vec<f64> = text
            .split(',')
            .map(|t| t.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow::anyhow!("--crop `{text}`: {e}"))?;
        anyhow::ensure!(
            v.len() == 6,
            "--crop `{text}`: expected 6 numbers xmin,ymin,zmin,xmax,ymax,zmax"
        );
        let before = cloud.points.len();
        let kept = sdf_data::crop_box(
            &cloud.points,
            &nalgebra::Point3::new(v[0], v[1], v[2]),
            &nalgebra::Point3::new(v[3], v[4], v[5]),
        )
        .with_context(|| format!("--crop `{text}`"))?;
        eprintln!(
            "--crop kept {} of {before} points of `{}`",
            kept.len(),
            args.cloud.display()
        );
        cloud = sdf_data::PointCloud::from_points(kept);
    }
    if args.remove_table {
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(args.seed);
        let t = sdf_data::remove_table_plane(
            &cloud.points,
            &sdf_data::TablePlaneConfig::default(),
            &mut rng,
        )
        .with_context(|| format!("--remove-table on `{}`", args.cloud.display()))?;
        eprintln!(
            "--remove-table: plane normal ({:.3}, {:.3}, {:.3}) at {:.4} m, {} points removed, {} kept",
            t.normal.x,
            t.normal.y,
            t.normal.z,
            t.offset,
            t.inliers,
            t.kept.len()
        );
        cloud = sdf_data::PointCloud::from_points(t.kept);
    }
    Ok(cloud)
}

/// The candidate frames of `transfer --candidates`: a grasp file in `frame`, or a JSON list of
/// 4×4 row-major matrices (the former format).
fn read_candidates(p: &Path, frame: &str) -> anyhow::Result<Vec<Isometry3<f64>>> {
    match robot_io::read_grasp_file(p) {
        Ok(file) => {
            anyhow::ensure!(
                file.frame == frame,
                "`{}`: the candidates are in frame `{}`, but the cloud is in `{frame}` (--frame)",
                p.display(),
                file.frame
            );
            Ok(file.poses())
        }
        Err(grasp_err) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading `{}`", p.display()))?;
            match serde_json::from_str::<Vec<[[f64; 4]; 4]>>(&text) {
                Ok(mats) => mats
                    .iter()
                    .enumerate()
                    .map(|(i, r)| iso_from_rows(r, p, i))
                    .collect(),
                Err(_) => Err(anyhow::Error::new(grasp_err)
                    .context("--candidates is neither a grasp file nor a list of 4×4 matrices")),
            }
        }
    }
}

pub fn eval(args: EvalArgs) -> anyhow::Result<()> {
    candle_threads_default();
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("target/grasp-transfer/eval"));
    check_outputs(&[&args.models], &[Output::Folder(&out)])?;
    let device = candle_core::Device::Cpu;
    let methods: Vec<Method> = Method::ALL
        .into_iter()
        .filter(|m| args.method.iter().any(|a| a.method() == *m))
        .collect();
    let mut models = Vec::new();
    let mut whole = Vec::new();
    for part in Part::ALL {
        let dir = args.models.join(part.name());
        let m = grasp_transfer::load_model(&dir, &device)
            .with_context(|| format!("loading `{}`", dir.display()))?;
        models.push((part, m, 0.0));
        if methods.contains(&Method::Whole) {
            let dir = args.models.join(format!("whole-{}", part.name()));
            let m = grasp_transfer::load_model(&dir, &device).with_context(|| {
                format!(
                    "loading the whole-object model `{}` (train it with `cargo xtask train grasp-transfer --part {} --whole --out {}`, or leave `whole` out of --method)",
                    dir.display(),
                    part.name(),
                    dir.display()
                )
            })?;
            whole.push((part, m, 0.0));
        }
    }
    let settings = experiment::EvalSettings {
        size: args.preset.into(),
        alignment: args.alignment.unwrap_or(args.preset).into(),
        seed: args.seed,
        commit: util::git_commit(),
        physics: args
            .physics
            .then(|| experiments::grasp::physics::PhysicsSettings::for_size(args.preset.into())),
        methods,
        user_config: user_config(args.preset, args.seed, args.config.as_deref())?,
    };
    let o = experiment::run_and_report(&models, &whole, &settings, &out, &mut util::progress_line)?;
    println!("report: {}", o.report.display());
    Ok(())
}

/// `cargo xtask eval grasp-alignment`: one run of the whole-object self-alignment experiment
/// (one category, one seed) with per-epoch progress.
pub fn align(args: AlignArgs) -> anyhow::Result<()> {
    check_outputs(
        &args.config.as_deref().into_iter().collect::<Vec<_>>(),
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
    let mut cfg = args
        .preset
        .resolve(Part::Handle, 0, args.config.as_deref())?
        .alignment;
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
        let config_file = match &args.config {
            Some(p) => serde_json::json!({
                "path": p.display().to_string(),
                "text": std::fs::read_to_string(p)
                    .with_context(|| format!("reading `{}`", p.display()))?,
            }),
            None => serde_json::Value::Null,
        };
        let json = serde_json::json!({
            "config": cfg,
            "config_file": config_file,
            "commit": util::git_commit(),
            "result": r,
        });
        util::write_atomic(out, serde_json::to_string_pretty(&json)?.as_bytes())?;
    }
    Ok(())
}

pub fn reproduce(ctx: &Ctx) -> anyhow::Result<Outcome> {
    candle_threads_default();
    let preset = ctx.mode;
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
            ctx.config.as_deref(),
            ctx.restart,
            ctx.break_lock,
            false,
        )?;
        models.push((part, m, start.elapsed().as_secs_f64()));
    }
    // The whole-object baseline models (issue 14), same training objects and epochs.
    let mut whole = Vec::new();
    for part in Part::ALL {
        let dir = out.join("models").join(format!("whole-{}", part.name()));
        let start = std::time::Instant::now();
        let m = train_part(
            part,
            preset,
            &dir,
            None,
            ctx.seed,
            ctx.config.as_deref(),
            ctx.restart,
            ctx.break_lock,
            true,
        )?;
        whole.push((part, m, start.elapsed().as_secs_f64()));
    }
    let settings = experiment::EvalSettings {
        size: preset.into(),
        alignment: ctx.alignment.into(),
        seed: ctx.seed,
        commit: util::git_commit(),
        // The reproduction reports physics success (issue 14).
        physics: Some(experiments::grasp::physics::PhysicsSettings::for_size(
            preset.into(),
        )),
        methods: Method::ALL.to_vec(),
        user_config: user_config(preset, ctx.seed, ctx.config.as_deref())?,
    };
    let o = experiment::run_and_report(&models, &whole, &settings, &out, &mut util::progress_line)?;
    Ok(Outcome::Ran {
        report: o.report,
        summary: o.summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_local_surface_is_written_as_the_mesh_it_is_and_an_empty_one_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let tet = [
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.0, 0.1, 0.0],
            [0.0, 0.0, 0.1],
        ];
        let mut g = grasp_transfer::Grasp {
            world_from_gripper: nalgebra::Isometry3::identity(),
            fit_loss: 1.0,
            latent: Vec::new(),
            world_from_canonical: nalgebra::Matrix4::identity(),
            flipped: false,
            candidate: None,
            colliding_points: None,
            support: 0,
            surface_vertices: tet.to_vec(),
            surface_triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        };
        for name in ["s.ply", "s.obj"] {
            let path = tmp.path().join(name);
            write_surface(&path, &g).unwrap();
            let back = sdf_data::read_mesh(&path).unwrap();
            assert_eq!(back.faces, vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]);
            for (a, b) in back.vertices.iter().zip(&tet) {
                assert!(
                    (a.coords - nalgebra::Vector3::from(*b)).norm() < 1e-6,
                    "{name}"
                );
            }
        }
        g.surface_vertices.clear();
        g.surface_triangles.clear();
        let e = write_surface(&tmp.path().join("e.ply"), &g).unwrap_err();
        assert!(e.to_string().contains("no local surface"), "{e}");
        assert!(!tmp.path().join("e.ply").exists());
    }
}
