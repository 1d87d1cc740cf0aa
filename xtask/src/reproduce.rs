//! `cargo xtask reproduce-paper`: runs every reproduction that exists and writes its report.
//!
//! A reproduction that is not built yet is listed as such, never as passed;
//! the command exits non-zero if any reproduction that exists fails.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::{grasp, nfmp_cmds, thesis, util};

/// How much compute a reproduction may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Seconds to a few minutes: proves the pipeline runs end to end (CI).
    Smoke,
    /// Minutes on 2 cores, with a documented accuracy cost.
    Quick,
    /// The papers' configurations (hours).
    Full,
}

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
}

/// Arguments of `cargo xtask reproduce-paper`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Which reproduction to run.
    target: Target,
    /// Minutes-scale configuration.
    #[arg(long, conflicts_with_all = ["smoke", "full"])]
    quick: bool,
    /// Smallest configuration (CI).
    #[arg(long, conflicts_with_all = ["quick", "full"])]
    smoke: bool,
    /// The papers' configuration (the default when neither --quick nor --smoke is given).
    #[arg(long)]
    full: bool,
    /// Where reports and models go (default `target/reproduce` for --quick,
    /// `target/reproduce-smoke` for --smoke, `target/reproduce-full` for the papers'
    /// configuration, so that one size never replaces another's models).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Size of grasp transfer's whole-object self-alignment experiment (default: the run's).
    /// At the paper's size it is 20 trainings of 2000 epochs; `docs/experiments.md` has its
    /// measured cost on 2 cores.
    #[arg(long, value_enum)]
    alignment: Option<Mode>,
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
}

/// Default output folder of each size (relative to the workspace root). A model folder that
/// holds another configuration is retrained from scratch, so sizes must not share one: a smoke
/// run (CI's) in a work tree would otherwise replace the quick run's models.
fn default_out(mode: Mode) -> &'static str {
    match mode {
        Mode::Smoke => "target/reproduce-smoke",
        Mode::Quick => "target/reproduce",
        Mode::Full => "target/reproduce-full",
    }
}

pub fn run(args: ReproduceArgs) -> anyhow::Result<()> {
    let mode = if args.smoke {
        Mode::Smoke
    } else if args.quick {
        Mode::Quick
    } else {
        Mode::Full
    };
    let ctx = Ctx {
        mode,
        out_root: args
            .out
            .unwrap_or_else(|| util::workspace_root().join(default_out(mode))),
        seed: args.seed,
        alignment: args.alignment.unwrap_or(mode),
    };
    util::check_outputs(&[], &[util::Output::Folder(&ctx.out_root)])?;
    type Repro = fn(&Ctx) -> anyhow::Result<Outcome>;
    let all: [(&str, Target, Repro); 3] = [
        ("thesis", Target::Thesis, thesis::reproduce),
        ("grasp-transfer", Target::GraspTransfer, grasp::reproduce),
        ("nfmp", Target::Nfmp, nfmp_cmds::reproduce),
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
    println!("reproduce-paper summary ({mode:?}):");
    for row in &rows {
        println!("  {row}");
    }
    if failed.is_empty() {
        Ok(())
    } else {
        anyhow::bail!("reproductions failed: {}", failed.join(", "))
    }
}
