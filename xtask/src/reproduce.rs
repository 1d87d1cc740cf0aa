//! `cargo xtask reproduce-paper`: runs every reproduction that exists and writes its report.
//!
//! A reproduction that is not built yet is listed as such, never as passed;
//! the command exits non-zero if any reproduction that exists fails.

use std::io::Write;
use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::{grasp, nfmp_cmds, thesis, util};

/// How much compute a reproduction may use (the one `--preset` of every command).
pub use crate::util::Preset as Mode;

/// Which reproduction to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Target {
    /// Every reproduction below.
    All,
    /// The thesis' figures for the shared parts (spectral bias, coarse-to-fine alignment).
    Thesis,
    /// Method A: grasp transfer.
    GraspTransfer,
    /// Method B: neural field movement primitives.
    Nfmp,
    /// Method B's ablations: thesis Fig. 4.2 (the deformation field) and Fig. 4.3 (convex-hull
    /// codes against free codes).
    NfmpAblations,
    /// Method B's multi-valued motions: a cost field on a benchmark with two paths per scene.
    NfmpMultiValued,
    /// Method B on SDF scenes with joint-space motions (real experiment 2).
    NfmpSdf,
}

/// Arguments of `cargo xtask reproduce-paper`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Which reproduction to run.
    target: Target,
    /// Size of every reproduction (default quick; full is the papers' configuration, hours to
    /// days, and prints its time estimate before starting).
    #[command(flatten)]
    size: util::SizeArgs,
    /// Where reports and models go (default, relative to the current directory:
    /// `target/reproduce` for quick, `target/reproduce-smoke` for smoke,
    /// `target/reproduce-full` for full, so that one size never replaces another's models).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A TOML file read over the size's preset: any subset of the keys of the reproduction's
    /// preset file (`crates/experiments/presets/thesis-<size>.toml` for `thesis`,
    /// `crates/experiments/presets/nfmp-<size>.toml` for `nfmp`,
    /// `crates/experiments/presets/nfmp-ablations-<size>.toml` for `nfmp-ablations`,
    /// `crates/grasp-transfer/presets/<size>.toml` for `grasp-transfer`: `[train]`,
    /// `[train.model]`, `[pools]` for the trainings, `[transfer]` for the evaluation); the
    /// report embeds it. One reproduction at a time: their preset files differ.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Size of grasp transfer's whole-object self-alignment experiment (default: the run's).
    /// At the paper's size it is 20 trainings of 2000 epochs; `docs/experiments.md` has its
    /// measured cost on 2 cores.
    #[arg(long, value_enum)]
    alignment: Option<Mode>,
    /// Retrain every model from scratch: each existing model folder is moved aside to
    /// `<folder>.old-<UTC time>`, never deleted, and stale locks are broken. Without it a
    /// finished model of the same configuration is kept, an unfinished one resumed, and any
    /// other (another configuration, one that does not load) stops the run with the problem
    /// named.
    #[arg(long)]
    restart: bool,
    /// Break stale locks of model folders (of runs that are no longer running).
    #[arg(long)]
    break_lock: bool,
}

/// What a reproduction reports when it finishes.
pub enum Outcome {
    /// It ran; the report is at `report`. `summary` is one line for the table.
    Ran { report: PathBuf, summary: String },
    /// It is not built yet. Every reproduction listed today is built; the variant stays so that a
    /// new reproduction can be registered before it works, and is then reported as not built.
    #[allow(dead_code)]
    NotBuilt { reason: String },
}

/// Settings handed to each reproduction.
pub struct Ctx {
    pub mode: Mode,
    pub out_root: PathBuf,
    pub seed: u64,
    /// Size of the whole-object self-alignment experiment of grasp transfer.
    pub alignment: Mode,
    /// Move model folders in the way aside and retrain (`--restart`).
    pub restart: bool,
    /// Break stale locks of model folders (`--break-lock`).
    pub break_lock: bool,
    /// A user's TOML over the reproduction's preset (`--config`).
    pub config: Option<PathBuf>,
}

impl Ctx {
    /// The library's description of this run (with the commit of this tree).
    pub fn reproduction(&self) -> experiments::Reproduction {
        experiments::Reproduction {
            size: self.mode.into(),
            out_root: self.out_root.clone(),
            seed: self.seed,
            alignment: self.alignment.into(),
            commit: util::git_commit(),
            config: self.config.clone(),
        }
    }
}

/// Default output folder of each size (relative to the current directory). A model folder that
/// holds another configuration stops the run (or, with `--restart`, is moved aside), so sizes
/// must not share one: a smoke run (CI's) in a work tree would otherwise stop at the quick
/// run's models.
fn default_out(mode: Mode) -> &'static str {
    match mode {
        Mode::Smoke => "target/reproduce-smoke",
        Mode::Quick => "target/reproduce",
        Mode::Full => "target/reproduce-full",
    }
}

/// The time estimate printed before a full run, from the rates measured on 2 cores in
/// `docs/experiments.md` (part training 3.15–3.42 s per epoch × 2000 epochs; self-alignment
/// ≈ 3.1 h per run × 20 runs; NFMP's estimate from its per-epoch and per-step rates).
fn full_estimate(target: Target, mode: Mode, alignment: Mode) -> String {
    let mut parts = Vec::new();
    let all = target == Target::All;
    if mode == Mode::Full && (all || target == Target::GraspTransfer) {
        parts.push("grasp transfer's three part models about 1.8 h each (5.5 h)");
    }
    if alignment == Mode::Full && (all || target == Target::GraspTransfer) {
        parts.push("its whole-object self-alignment (20 runs of 2000 epochs) about 62 h");
    }
    if mode == Mode::Full && (all || target == Target::Nfmp) {
        parts.push(
            "NFMP's trainings, validations and test inferences about 26 h, and about 20 h more for the data-efficiency subsets (the middle subsets and the blended-loss models; scaled from the same rates by their scene counts)",
        );
    }
    if mode == Mode::Full && (all || target == Target::NfmpAblations) {
        parts.push(
            "NFMP's ablations (three scene fields on two benchmarks, and two free-code inferences) about 27 h",
        );
    }
    if mode == Mode::Full && (all || target == Target::NfmpMultiValued) {
        parts.push(
            "NFMP's multi-valued benchmark at the official size (not measured; the quick size takes minutes)",
        );
    }
    if mode == Mode::Full && (all || target == Target::NfmpSdf) {
        parts.push(
            "NFMP's SDF-scene benchmark at the official size (not measured; the quick size takes minutes)",
        );
    }
    if parts.is_empty() {
        "estimate: the full thesis figures take minutes".to_string()
    } else {
        format!(
            "estimate for the full configuration on 2 cores (docs/experiments.md): {}; \
             interrupt with Ctrl-C, a rerun resumes the trained models",
            parts.join(", ")
        )
    }
}

pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    if let Some(path) = &args.config {
        match args.target {
            Target::Thesis | Target::Nfmp | Target::NfmpAblations | Target::GraspTransfer => {}
            Target::NfmpMultiValued => anyhow::bail!(
                "--config `{}`: `nfmp-multi-valued` has no preset file (its sizes are fixed in `experiments::nfmp::two_sided::size_configs`)",
                path.display()
            ),
            Target::NfmpSdf => anyhow::bail!(
                "--config `{}`: `nfmp-sdf` has no preset file (its sizes are fixed in `experiments::nfmp::sdf_scenes::size_configs`)",
                path.display()
            ),
            Target::All => anyhow::bail!(
                "--config `{}` needs one reproduction (`thesis`, `grasp-transfer`, `nfmp` or `nfmp-ablations`): their preset files differ",
                path.display()
            ),
        }
    }
    let mode = match args.size.given() {
        Some(mode) => mode,
        None => {
            eprintln!(
                "note: no size given; running `--preset quick` (minutes on 2 cores). \
                 `--preset full` runs the papers' configurations (hours to days)."
            );
            Mode::Quick
        }
    };
    let alignment = args.alignment.unwrap_or(mode);
    if mode == Mode::Full || alignment == Mode::Full {
        eprintln!("{}", full_estimate(args.target, mode, alignment));
    }
    let ctx = Ctx {
        mode,
        out_root: args.out.unwrap_or_else(|| PathBuf::from(default_out(mode))),
        seed: args.seed,
        alignment,
        restart: args.restart,
        break_lock: args.break_lock,
        config: args.config.clone(),
    };
    util::check_outputs(&[], &[util::Output::Folder(&ctx.out_root)])?;
    type Repro = fn(&Ctx) -> anyhow::Result<Outcome>;
    let all: [(&str, Target, Repro); 6] = [
        ("thesis", Target::Thesis, thesis::reproduce),
        ("grasp-transfer", Target::GraspTransfer, grasp::reproduce),
        ("nfmp", Target::Nfmp, nfmp_cmds::reproduce),
        (
            "nfmp-ablations",
            Target::NfmpAblations,
            nfmp_cmds::reproduce_ablations,
        ),
        (
            "nfmp-multi-valued",
            Target::NfmpMultiValued,
            nfmp_cmds::reproduce_multi_valued,
        ),
        ("nfmp-sdf", Target::NfmpSdf, nfmp_cmds::reproduce_sdf),
    ];
    let mut failed = Vec::new();
    let mut rows = Vec::new();
    for (name, target, repro) in all {
        if args.target != Target::All && args.target != target {
            continue;
        }
        eprintln!("== reproduce-paper {name} ({mode:?})");
        let start = std::time::Instant::now();
        let row = match repro(&ctx) {
            Ok(Outcome::Ran { report, summary }) => format!(
                "{name:<16} ran      {:>7.1} s  {summary} (report: {})",
                start.elapsed().as_secs_f64(),
                report.display()
            ),
            Ok(Outcome::NotBuilt { reason }) => format!("{name:<16} NOT BUILT  {reason}"),
            Err(err) => {
                failed.push(name);
                format!("{name:<16} FAILED   {err:#}")
            }
        };
        rows.push(row);
    }
    util::print_stdout(|out| {
        writeln!(out, "reproduce-paper summary ({mode:?}):")?;
        for row in &rows {
            writeln!(out, "  {row}")?;
        }
        Ok(())
    })?;
    if failed.is_empty() {
        Ok(())
    } else {
        anyhow::bail!("reproductions failed: {}", failed.join(", "))
    }
}
