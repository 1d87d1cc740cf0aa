//! `cargo xtask bench tasks`: whole-task figures of the two methods at the official settings.
//!
//! - `grasp-transfer-query`: one partial point cloud (a procedural mug seen by the virtual depth
//!   camera from 3 viewpoints, 1 mm noise, table removed) to ranked grasps with
//!   [`grasp_transfer::transfer`], official settings ([`TransferConfig::full`]: one candidate
//!   frame × {as is, flipped} × 16 starts = 32 hypotheses, 100 Adam steps), the full-size model
//!   ([`TrainConfig::full`]), collision filtering and the local-surface mesh included.
//! - `nfmp-query`: one 128×128 scene to a trajectory with [`nfmp::infer`], official settings
//!   ([`InferConfig::official`]: 200 Adam steps on the convex-hull logits, 8192 pixels), the
//!   official architecture for 9 demonstrations of a 7-joint arm, reconstruction included.
//!
//! The models are freshly initialised, not trained: the work per query does not depend on the
//! weights (fixed step counts, fixed sample counts), and the figure is a time, not an accuracy.
//! The clouds and scenes are seeded. One JSON object per line in `target/bench/tasks.json`,
//! with the field names of the step benchmark (`case`, `median_ms`, `min_ms`, `threads`,
//! `commit`) plus `runs`.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use candle_core::Device;
use clap::Args;
use experiments::grasp::{ViewProtocol, observe};
use grasp_transfer::parts::Part;
use grasp_transfer::{PartModel, TrainConfig, TransferConfig};
use nfmp::{InferConfig, NfmpConfig, NfmpModel, SceneImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::util::{git_commit, workspace_root, write_atomic};

/// The case names.
pub const CASES: [&str; 2] = ["grasp-transfer-query", "nfmp-query"];

/// Options of `cargo xtask bench tasks`.
#[derive(Args, Clone, Debug)]
pub struct TasksArgs {
    /// Timed queries per task after one warm-up query (1 to 1000; default 3).
    #[arg(long, value_parser = crate::util::bounded(1, 1000))]
    pub runs: Option<usize>,
    /// Only these tasks (comma-separated); default both.
    #[arg(long = "tasks", value_delimiter = ',')]
    pub tasks: Vec<String>,
}

impl TasksArgs {
    /// The flags given on the command line, for the benchmarks that do not use them.
    pub fn given(&self) -> Vec<&'static str> {
        let mut g = Vec::new();
        if self.runs.is_some() {
            g.push("--runs");
        }
        if !self.tasks.is_empty() {
            g.push("--tasks");
        }
        g
    }
}

/// One timed task.
#[derive(Clone, Debug, serde::Serialize)]
struct Record {
    case: String,
    median_ms: f64,
    min_ms: f64,
    runs: usize,
    threads: usize,
    commit: String,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Times `query` once for warm-up and `runs` times after, in milliseconds.
fn time_runs(
    runs: usize,
    mut query: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<Vec<f64>> {
    query().context("warm-up query")?;
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let start = Instant::now();
        query()?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    Ok(times)
}

fn grasp_query(runs: usize) -> anyhow::Result<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let obj = sdf_data::generate(sdf_data::Category::Mug, &mut rng);
    let obs = observe(&obj, Part::Handle.kind(), &ViewProtocol::new(96), &mut rng)
        .context("rendering a mug")?;
    let model = PartModel::new("handle", &TrainConfig::full(), &Device::Cpu)?;
    let cfg = TransferConfig::full();
    eprintln!(
        "grasp-transfer-query: {} observed points, {} hypotheses × {} steps",
        obs.cloud.len(),
        2 * cfg.restarts,
        cfg.steps
    );
    let candidates = [obs.world_from_part];
    time_runs(runs, || {
        let r = grasp_transfer::transfer(&model, &obs.cloud, &candidates, &cfg)?;
        anyhow::ensure!(
            !r.grasps.is_empty() || cfg.filter_collisions,
            "no grasp returned"
        );
        Ok(())
    })
}

fn nfmp_query(runs: usize) -> anyhow::Result<Vec<f64>> {
    let (side, dof, n_train, steps) = (128, 7, 9, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let model = NfmpModel::new(
        &NfmpConfig::official(dof, side, side, n_train, steps),
        &mut rng,
        &Device::Cpu,
    )?;
    let rgb: Vec<u8> = (0..side * side * 3).map(|_| rng.random()).collect();
    let scene = SceneImage::new(side, side, rgb)?;
    let cfg = InferConfig::official();
    eprintln!(
        "nfmp-query: {side}x{side} scene, {} steps × {} pixels",
        cfg.steps, cfg.pixels_per_scene
    );
    time_runs(runs, || {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let inf = nfmp::infer(&model, &scene, &cfg, &mut rng)?;
        anyhow::ensure!(
            inf.trajectory.steps() == steps,
            "trajectory of {} steps",
            inf.trajectory.steps()
        );
        Ok(())
    })
}

/// Runs the whole-task benchmark and writes `target/bench/tasks.json`.
pub fn run(args: &TasksArgs) -> anyhow::Result<()> {
    // `--runs` is bounded to 1..=1000 by its parser.
    let runs = args.runs.unwrap_or(3);
    let tasks: Vec<String> = if args.tasks.is_empty() {
        CASES.iter().map(|s| s.to_string()).collect()
    } else {
        args.tasks.clone()
    };
    for t in &tasks {
        if !CASES.contains(&t.as_str()) {
            anyhow::bail!("unknown task `{t}` (known: {})", CASES.join(", "));
        }
    }
    let commit = git_commit();
    let threads = candle_core::utils::get_num_threads();
    let mut records = Vec::new();
    for t in &tasks {
        let mut times = match t.as_str() {
            "grasp-transfer-query" => grasp_query(runs)?,
            _ => nfmp_query(runs)?,
        };
        let min_ms = times.iter().copied().fold(f64::INFINITY, f64::min);
        let r = Record {
            case: t.clone(),
            median_ms: median(&mut times),
            min_ms,
            runs,
            threads,
            commit: commit.clone(),
        };
        eprintln!(
            "{}: median {:.2} s, min {:.2} s",
            r.case,
            r.median_ms / 1e3,
            r.min_ms / 1e3
        );
        records.push(r);
    }
    println!(
        "{:<22} {:>12} {:>12} {:>5} {:>8}",
        "task", "median_s", "min_s", "runs", "threads"
    );
    let mut lines = String::new();
    for r in &records {
        println!(
            "{:<22} {:>12.2} {:>12.2} {:>5} {:>8}",
            r.case,
            r.median_ms / 1e3,
            r.min_ms / 1e3,
            r.runs,
            r.threads
        );
        lines.push_str(&serde_json::to_string(r)?);
        lines.push('\n');
    }
    let out = workspace_root().join("target/bench/tasks.json");
    std::fs::create_dir_all(out.parent().unwrap_or(Path::new(".")))?;
    write_atomic(&out, lines.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}
