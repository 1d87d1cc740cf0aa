//! `cargo xtask bench`: benchmarks that print and write JSON lines to `target/bench/`.
//! Benchmarks are never timed tests: nothing fails on a wall-clock number.

use clap::{Args, ValueEnum};

use crate::{robot_cmds, sdf_cmds};

mod steps;
mod tasks;

/// Which benchmark to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// Every benchmark.
    All,
    /// Signed-distance queries per second (`sdf-data`).
    Sdf,
    /// Forward and inverse kinematics of the Panda (`robot-io`).
    Fk,
    /// The four reference training/inference steps of `docs/performance.md`.
    Steps,
    /// Whole-task figures: seconds per grasp-transfer query and per NFMP query.
    Tasks,
}

/// Arguments of `cargo xtask bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// Which benchmark to run.
    #[arg(default_value = "all")]
    which: Which,
    /// Options of the `steps` benchmark.
    #[command(flatten)]
    steps: steps::StepsArgs,
    /// Options of the `tasks` benchmark.
    #[command(flatten)]
    tasks: tasks::TasksArgs,
}

/// Refuses flags that the chosen benchmark would ignore (`bench fk --steps 3`).
fn check_flags(args: &BenchArgs) -> anyhow::Result<()> {
    let (steps, tasks) = (args.steps.given(), args.tasks.given());
    let unused: Vec<&str> = match args.which {
        Which::All => Vec::new(),
        Which::Sdf | Which::Fk => steps.iter().chain(&tasks).copied().collect(),
        Which::Steps => tasks,
        Which::Tasks => steps,
    };
    anyhow::ensure!(
        unused.is_empty(),
        "`bench {}` does not use {}: --steps, --cases, --path and --vs-peers are options of \
         `bench steps`, --runs and --tasks of `bench tasks`",
        args.which
            .to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default(),
        unused.join(", ")
    );
    Ok(())
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    check_flags(&args)?;
    match args.which {
        Which::Sdf => sdf_cmds::bench(),
        Which::Fk => robot_cmds::bench(),
        Which::Steps => steps::run(&args.steps),
        Which::Tasks => tasks::run(&args.tasks),
        Which::All => {
            let mut errors = Vec::new();
            for (name, r) in [
                ("sdf", sdf_cmds::bench()),
                ("fk", robot_cmds::bench()),
                ("steps", steps::run(&args.steps)),
                ("tasks", tasks::run(&args.tasks)),
            ] {
                if let Err(e) = r {
                    eprintln!("bench {name}: {e:#}");
                    errors.push(name);
                }
            }
            if errors.is_empty() {
                Ok(())
            } else {
                anyhow::bail!("benchmarks not run: {}", errors.join(", "))
            }
        }
    }
}
