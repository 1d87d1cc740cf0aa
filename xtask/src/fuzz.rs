//! `cargo xtask fuzz <reader|all> --execs N [--seed S]`: the fuzzing harness of every reader of
//! outside data. This only dispatches: the harness (targets, seeds, mutators, the bounded
//! allocator, the hang watchdog, the supervisor) is `crates/nf-fuzz`, run here in release.

use std::path::PathBuf;

use anyhow::{Context, bail};

/// Arguments of `cargo xtask fuzz`.
#[derive(clap::Args)]
pub struct FuzzArgs {
    /// The reader to fuzz (obj, stl, ply, pcd, xyz, npy, urdf, joint-csv, scene-png, grasp,
    /// dataset, demo-csv, checkpoint, grasp-model, nfmp-model) or `all`.
    reader: String,
    /// Executions per reader.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    execs: u64,
    /// Seed of the mutations (inputs are a function of reader, seed and execution index).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for the inputs of findings and `summary.json`.
    #[arg(long, default_value = "target/fuzz")]
    out: PathBuf,
    /// An execution running longer than this is a hang (ms).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=600_000))]
    timeout_ms: u64,
    /// A single allocation larger than this during an execution is a finding (MiB).
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u64).range(1..=65_536))]
    max_alloc_mib: u64,
}

/// Builds and runs `nf-fuzz` (release); fails when it reports a finding.
pub fn run(args: FuzzArgs) -> anyhow::Result<()> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = std::process::Command::new(cargo)
        .args([
            "run",
            "--release",
            "--quiet",
            "-p",
            "nf-fuzz",
            "--bin",
            "nf-fuzz",
            "--",
        ])
        .arg(&args.reader)
        .args(["--execs", &args.execs.to_string()])
        .args(["--seed", &args.seed.to_string()])
        .args(["--timeout-ms", &args.timeout_ms.to_string()])
        .args(["--max-alloc-mib", &args.max_alloc_mib.to_string()])
        .arg("--out")
        .arg(&args.out)
        .status()
        .context("running `cargo run -p nf-fuzz`")?;
    if !status.success() {
        bail!(
            "nf-fuzz reported findings or failed ({status}); inputs under `{}`",
            args.out.display()
        );
    }
    Ok(())
}
