//! `cargo xtask bench`: benchmarks that print and write JSON lines to `target/bench/`.
//! Benchmarks are never timed tests: nothing fails on a wall-clock number.
//!
//! Each benchmark is a subcommand with its own flags (`bench sdf|fk|steps|tasks`), so a flag of
//! one is refused by another (`bench fk --steps 3` is a usage error, issue 17); `bench` alone
//! (or `bench all`) runs the four with their defaults.

use clap::Subcommand;

use crate::{robot_cmds, sdf_cmds};

pub mod peers;
mod steps;
mod tasks;

/// Which benchmark to run.
#[derive(Subcommand)]
pub enum BenchCmd {
    /// Every benchmark, each with its defaults.
    All,
    /// Signed-distance queries per second (`sdf-data`).
    Sdf,
    /// Forward and inverse kinematics of the Panda (`robot-io`).
    Fk,
    /// The four reference training/inference steps of `docs/performance.md`.
    Steps(steps::StepsArgs),
    /// Whole-task figures: seconds per grasp-transfer query and per NFMP query, per
    /// configuration (`official`, `fast`), with the accuracy on a fixed evaluation set.
    Tasks(tasks::TasksArgs),
}

/// Runs `cmd` (`None`: every benchmark).
pub fn run(cmd: Option<BenchCmd>) -> anyhow::Result<()> {
    match cmd.unwrap_or(BenchCmd::All) {
        BenchCmd::Sdf => sdf_cmds::bench(),
        BenchCmd::Fk => robot_cmds::bench(),
        BenchCmd::Steps(args) => steps::run(&args),
        BenchCmd::Tasks(args) => tasks::run(&args),
        BenchCmd::All => {
            let mut errors = Vec::new();
            for (name, r) in [
                ("sdf", sdf_cmds::bench()),
                ("fk", robot_cmds::bench()),
                ("steps", steps::run(&steps::StepsArgs::default())),
                ("tasks", tasks::run(&tasks::TasksArgs::default())),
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
