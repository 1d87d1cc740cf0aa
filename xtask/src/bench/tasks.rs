//! `cargo xtask bench tasks`: whole-task figures of the two methods, per configuration
//! (`official`, `fast`; issue 16): seconds per query and the accuracy on a fixed evaluation set.
//!
//! Time (`median_s`, `min_s` over `--runs` queries after one warm-up query per configuration,
//! the configurations alternating run by run):
//! - `grasp-transfer-query`: one partial point cloud (a procedural mug seen by the virtual depth
//!   camera from 3 viewpoints, 1 mm noise, table removed) and one candidate frame to ranked
//!   grasps with [`grasp_transfer::transfer`], the full-size model ([`TrainConfig::full`]),
//!   collision filtering and the local-surface mesh included; `official` is
//!   [`TransferConfig::full`] (1 candidate × {as is, flipped} × 16 starts = 32 hypotheses,
//!   100 Adam steps), `fast` is [`TransferConfig::fast`].
//! - `nfmp-query`: one 128×128 scene to a trajectory with [`nfmp::infer_many`] (no scene
//!   reconstruction), the official architecture for 9 demonstrations of a 7-joint arm;
//!   `official` is [`InferConfig::official`] (200 Adam steps on the convex-hull logits, 8192
//!   pixels), `fast` is [`InferConfig::fast`].
//!
//! The timed models are freshly initialised, not trained: the work per query does not depend on
//! the weights (fixed step counts, fixed sample counts).
//!
//! Accuracy, on models trained with the quick presets (the full-size models take hours to days
//! on 2 cores; trained once and kept under `target/bench/models/`, resumed if interrupted):
//! - grasp: 8 held-out partial-view scenes per part (`--grasp-scenes-per-part`; handle, rim,
//!   cuboid: 24), each part's
//!   test categories in turn, one candidate frame perturbed by ±10° and ±1 cm; success = both
//!   errors ≤ 10 mm and ≤ 15° (`experiments::grasp::evaluate`'s thresholds); both
//!   configurations see the same clouds and candidates;
//! - NFMP: the unseen splits (test 4×4 and 5×5) of both benchmarks (reach-into-hole,
//!   between-walls) at the quick reproduction's image size, a model trained on each task's
//!   training split (3×3, 3×3×3); the mean over all their scenes (16 + 25 + 64 + 125, or
//!   `--nfmp-scenes-per-split` evenly spaced ones of each split) of the mean joint error
//!   (degrees).
//!
//! One JSON object per line in `target/bench/tasks.json` (lines of the (task, configuration)
//! pairs not run this time are kept from the previous file): `task, config, median_s, min_s, runs,
//! threads, commit` and `success_rate, median_translation_mm, median_rotation_deg, eval_scenes`
//! (grasp) or `mean_joint_error_deg, eval_scenes` (NFMP), plus `eval_models`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use candle_core::Device;
use clap::Args;
use experiments::grasp::{ViewProtocol, observe};
use grasp_transfer::frames::{grasp_rotation_error, perturb, translation_error};
use grasp_transfer::parts::Part;
use grasp_transfer::{PartModel, TrainConfig, TransferConfig};
use nfmp::{InferConfig, NfmpConfig, NfmpModel, SceneImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::util::{git_commit, workspace_root, write_atomic};

/// The task names.
pub const TASKS: [&str; 2] = ["grasp-transfer-query", "nfmp-query"];
/// The configuration names.
pub const CONFIGS: [&str; 2] = ["official", "fast"];
/// Held-out scenes per part in the grasp evaluation set by default (3 parts: 24).
const GRASP_SCENES_PER_PART: usize = 8;

/// Options of `cargo xtask bench tasks`.
#[derive(Args, Clone, Debug, Default)]
pub struct TasksArgs {
    /// Timed queries per task and configuration after one warm-up query (1 to 1000; default 3).
    #[arg(long, value_parser = crate::util::bounded(1, 1000))]
    pub runs: Option<usize>,
    /// Only these tasks (comma-separated: grasp-transfer-query, nfmp-query); default both.
    #[arg(long = "tasks", value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Only these configurations (comma-separated: official, fast); default both.
    #[arg(long, value_delimiter = ',')]
    pub configs: Vec<String>,
    /// Time only: skip the accuracy on the evaluation set (its fields are then null).
    #[arg(long, conflicts_with = "no_timing")]
    pub no_accuracy: bool,
    /// Accuracy only: skip the timed queries (`median_s`, `min_s` are then null, `runs` 0).
    #[arg(long)]
    pub no_timing: bool,
    /// Grasp evaluation set: held-out scenes per part (1 to 1000; default 8, i.e. 24 over
    /// the three parts).
    #[arg(long, value_parser = crate::util::bounded(1, 1000))]
    pub grasp_scenes_per_part: Option<usize>,
    /// NFMP evaluation set: at most this many scenes of each unseen split, evenly spaced over
    /// the grid (1 to 1000; default every scene: 16 + 25 and 64 + 125).
    #[arg(long, value_parser = crate::util::bounded(1, 1000))]
    pub nfmp_scenes_per_split: Option<usize>,
}

/// Accuracy of one configuration on a task's evaluation set.
#[derive(Clone, Debug, Default)]
struct Accuracy {
    success_rate: Option<f64>,
    median_translation_mm: Option<f64>,
    median_rotation_deg: Option<f64>,
    mean_joint_error_deg: Option<f64>,
    eval_scenes: usize,
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Runs one warm-up query of each configuration, then `runs` rounds timing every
/// configuration once (alternating); returns seconds per configuration.
fn time_alternating(
    runs: usize,
    configs: &[&str],
    mut query: impl FnMut(&str) -> anyhow::Result<()>,
) -> anyhow::Result<Vec<Vec<f64>>> {
    for c in configs {
        query(c).with_context(|| format!("warm-up query ({c})"))?;
    }
    let mut times = vec![Vec::with_capacity(runs); configs.len()];
    for r in 0..runs {
        for (k, c) in configs.iter().enumerate() {
            let start = Instant::now();
            query(c)?;
            let s = start.elapsed().as_secs_f64();
            eprintln!("  run {}/{runs} {c}: {s:.2} s", r + 1);
            times[k].push(s);
        }
    }
    Ok(times)
}

fn transfer_config(name: &str) -> TransferConfig {
    if name == "fast" {
        TransferConfig::fast()
    } else {
        TransferConfig::full()
    }
}

fn infer_config(name: &str) -> InferConfig {
    if name == "fast" {
        InferConfig::fast()
    } else {
        InferConfig::official()
    }
}

fn grasp_times(runs: usize, configs: &[&str]) -> anyhow::Result<Vec<Vec<f64>>> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let obj = sdf_data::generate(sdf_data::Category::Mug, &mut rng);
    let obs = observe(&obj, Part::Handle.kind(), &ViewProtocol::new(96), &mut rng)
        .context("rendering a mug")?;
    let model = PartModel::new("handle", &TrainConfig::full(), &Device::Cpu)?;
    let candidates = [perturb(&obs.world_from_part, &mut rng, 10.0, 0.01)];
    eprintln!(
        "grasp-transfer-query: {} observed points, full-size untrained model",
        obs.cloud.len()
    );
    time_alternating(runs, configs, |c| {
        let cfg = transfer_config(c);
        let r = grasp_transfer::transfer(&model, &obs.cloud, &candidates, &cfg)?;
        anyhow::ensure!(
            !r.grasps.is_empty() || cfg.filter_collisions,
            "no grasp returned"
        );
        Ok(())
    })
}

fn nfmp_times(runs: usize, configs: &[&str]) -> anyhow::Result<Vec<Vec<f64>>> {
    let (side, dof, n_train, steps) = (128, 7, 9, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let model = NfmpModel::new(
        &NfmpConfig::official(dof, side, side, n_train, steps),
        &mut rng,
        &Device::Cpu,
    )?;
    let rgb: Vec<u8> = (0..side * side * 3).map(|_| rng.random()).collect();
    let scene = SceneImage::new(side, side, rgb)?;
    eprintln!("nfmp-query: {side}x{side} scene, official architecture, untrained");
    time_alternating(runs, configs, |c| {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let inf = nfmp::infer_many(
            &model,
            std::slice::from_ref(&scene),
            &infer_config(c),
            false,
            &mut rng,
        )?;
        anyhow::ensure!(
            inf.first().map(|i| i.trajectory.steps()) == Some(steps),
            "no trajectory of {steps} steps"
        );
        Ok(())
    })
}

/// The quick-preset part models of the evaluation set, trained (or resumed) under `root`.
fn grasp_models(root: &Path) -> anyhow::Result<Vec<(Part, PartModel)>> {
    Part::ALL
        .into_iter()
        .map(|part| {
            let dir = root.join(part.name());
            let m = crate::grasp::train_part(
                part,
                crate::grasp::Preset::Quick,
                &dir,
                None,
                0,
                None,
                false,
                false,
                false,
            )
            .with_context(|| {
                format!(
                    "training the quick {} model for the evaluation set",
                    part.name()
                )
            })?;
            Ok((part, m))
        })
        .collect()
}

/// Grasp accuracy per configuration on the fixed evaluation set (see the module documentation).
fn grasp_accuracy(root: &Path, configs: &[&str], per_part: usize) -> anyhow::Result<Vec<Accuracy>> {
    let models = grasp_models(root)?;
    let protocol = ViewProtocol::for_size(experiments::Size::Quick);
    // (translation mm, rotation deg) per configuration and scene.
    let mut errs: Vec<Vec<(f64, f64)>> = vec![Vec::new(); configs.len()];
    for (part, model) in &models {
        let cats = part.test_categories();
        let mut rng = ChaCha8Rng::seed_from_u64(16_000 + 10 * *part as u64);
        for k in 0..per_part {
            let cat = cats[k % cats.len()];
            let obj = sdf_data::generate(cat, &mut rng);
            let obs = observe(&obj, part.kind(), &protocol, &mut rng)
                .with_context(|| format!("rendering a {}", cat.name()))?;
            let cand = [perturb(&obs.world_from_part, &mut rng, 10.0, 0.01)];
            for (ci, c) in configs.iter().enumerate() {
                let mut cfg = transfer_config(c);
                cfg.filter_collisions = false;
                cfg.mesh_resolution = 0;
                // A failed transfer or no grasp counts as a miss at infinite error.
                let (te, re) = match grasp_transfer::transfer(model, &obs.cloud, &cand, &cfg) {
                    Ok(r) => r
                        .grasps
                        .first()
                        .map_or((f64::INFINITY, f64::INFINITY), |g| {
                            (
                                translation_error(&g.world_from_gripper, &obs.world_from_part)
                                    * 1e3,
                                grasp_rotation_error(&g.world_from_gripper, &obs.world_from_part)
                                    .to_degrees(),
                            )
                        }),
                    Err(e) => {
                        eprintln!(
                            "  {} {} #{k} {c}: transfer failed: {e}",
                            part.name(),
                            cat.name()
                        );
                        (f64::INFINITY, f64::INFINITY)
                    }
                };
                eprintln!(
                    "  {} {:<8} #{k} {c:<8} {te:7.1} mm {re:6.1}°",
                    part.name(),
                    cat.name()
                );
                errs[ci].push((te, re));
            }
        }
    }
    Ok(errs
        .iter()
        .map(|e| {
            let ok = e
                .iter()
                .filter(|(t, r)| {
                    *t <= experiments::grasp::evaluate::SUCCESS_MM
                        && *r <= experiments::grasp::evaluate::SUCCESS_DEG
                })
                .count();
            Accuracy {
                success_rate: Some(ok as f64 / e.len().max(1) as f64),
                median_translation_mm: Some(median(&e.iter().map(|x| x.0).collect::<Vec<_>>())),
                median_rotation_deg: Some(median(&e.iter().map(|x| x.1).collect::<Vec<_>>())),
                mean_joint_error_deg: None,
                eval_scenes: e.len(),
            }
        })
        .collect())
}

/// NFMP accuracy per configuration on the unseen splits of both benchmarks.
fn nfmp_accuracy(
    root: &Path,
    configs: &[&str],
    per_split: Option<usize>,
) -> anyhow::Result<Vec<Accuracy>> {
    use experiments::nfmp::{Generator, Task};
    let mode = experiments::nfmp::mode_config(experiments::Size::Quick);
    let generator = Generator::new()?;
    let dev = Device::Cpu;
    let mut errs: Vec<Vec<f64>> = vec![Vec::new(); configs.len()];
    for (ti, task) in [Task::ReachIntoHole, Task::BetweenWalls]
        .into_iter()
        .enumerate()
    {
        let splits = generator.task(task, mode.image_size)?;
        let dir = root.join(task.name());
        let model = if dir.is_dir() {
            NfmpModel::load(&dir, &dev)
                .with_context(|| format!("loading the evaluation model {}", dir.display()))?
        } else {
            eprintln!(
                "nfmp-query: training the quick {} model for the evaluation set",
                task.name()
            );
            let mut rng = ChaCha8Rng::seed_from_u64(ti as u64);
            let t = Instant::now();
            let (model, _) = nfmp::train(&splits[0].demos, &mode.nfmp, &mut rng, &dev, &mut |_| {})
                .with_context(|| format!("training nfmp on {}", task.name()))?;
            eprintln!("  trained in {:.0} s", t.elapsed().as_secs_f64());
            model.save(&dir)?;
            model
        };
        for split in &splits[1..] {
            let n = split.demos.len();
            let keep = per_split.unwrap_or(n).min(n).max(1);
            // Evenly spaced over the grid order.
            let picked: Vec<&nfmp::Demonstration> =
                (0..keep).map(|k| &split.demos[k * n / keep]).collect();
            let scenes: Vec<SceneImage> = picked.iter().map(|d| d.scene.clone()).collect();
            for (ci, c) in configs.iter().enumerate() {
                let mut rng = ChaCha8Rng::seed_from_u64(7);
                let inf = nfmp::infer_many(&model, &scenes, &infer_config(c), false, &mut rng)?;
                let e: Vec<f64> = inf
                    .iter()
                    .zip(&picked)
                    .map(|(i, d)| nfmp::mean_joint_error_deg(&i.trajectory, &d.trajectory))
                    .collect::<nfmp::Result<_>>()?;
                eprintln!(
                    "  {} {} {c:<8} mean joint error {:.3}° over {} scenes",
                    task.name(),
                    split.name,
                    e.iter().sum::<f64>() / e.len().max(1) as f64,
                    e.len()
                );
                errs[ci].extend(e);
            }
        }
    }
    Ok(errs
        .iter()
        .map(|e| Accuracy {
            mean_joint_error_deg: Some(e.iter().sum::<f64>() / e.len().max(1) as f64),
            eval_scenes: e.len(),
            ..Accuracy::default()
        })
        .collect())
}

/// Runs the whole-task benchmark and writes `target/bench/tasks.json`.
pub fn run(args: &TasksArgs) -> anyhow::Result<()> {
    // `--runs` is bounded to 1..=1000 by its parser.
    let runs = args.runs.unwrap_or(3);
    let pick = |given: &[String],
                known: &[&'static str],
                what: &str|
     -> anyhow::Result<Vec<&'static str>> {
        if given.is_empty() {
            return Ok(known.to_vec());
        }
        given
            .iter()
            .map(|g| {
                known
                    .iter()
                    .find(|k| **k == g.as_str())
                    .copied()
                    .with_context(|| format!("unknown {what} `{g}` (known: {})", known.join(", ")))
            })
            .collect()
    };
    let tasks = pick(&args.tasks, &TASKS, "task")?;
    let configs = pick(&args.configs, &CONFIGS, "configuration")?;
    let commit = git_commit();
    let threads = candle_core::utils::get_num_threads();
    let models_root: PathBuf = workspace_root().join("target/bench/models");
    let mut lines = String::new();
    let mut table = Vec::new();
    for task in &tasks {
        let grasp = *task == "grasp-transfer-query";
        let times = if args.no_timing {
            vec![Vec::new(); configs.len()]
        } else if grasp {
            grasp_times(runs, &configs)?
        } else {
            nfmp_times(runs, &configs)?
        };
        let acc = if args.no_accuracy {
            vec![Accuracy::default(); configs.len()]
        } else if grasp {
            grasp_accuracy(
                &models_root.join("grasp-quick"),
                &configs,
                args.grasp_scenes_per_part.unwrap_or(GRASP_SCENES_PER_PART),
            )?
        } else {
            nfmp_accuracy(
                &models_root.join("nfmp-quick"),
                &configs,
                args.nfmp_scenes_per_split,
            )?
        };
        for (k, c) in configs.iter().enumerate() {
            let t = &times[k];
            let a = &acc[k];
            let min_s = t.iter().copied().fold(f64::INFINITY, f64::min);
            let (med_json, min_json) = if t.is_empty() {
                (serde_json::Value::Null, serde_json::Value::Null)
            } else {
                (serde_json::json!(median(t)), serde_json::json!(min_s))
            };
            let mut v = serde_json::json!({
                "task": task, "config": c, "median_s": med_json, "min_s": min_json,
                "runs": t.len(), "threads": threads, "commit": commit,
                "eval_scenes": a.eval_scenes,
                "eval_models": if args.no_accuracy { "none" } else { "quick presets, trained by bench tasks" },
            });
            if grasp {
                v["success_rate"] = serde_json::json!(a.success_rate);
                v["median_translation_mm"] = serde_json::json!(a.median_translation_mm);
                v["median_rotation_deg"] = serde_json::json!(a.median_rotation_deg);
            } else {
                v["mean_joint_error_deg"] = serde_json::json!(a.mean_joint_error_deg);
            }
            lines.push_str(&serde_json::to_string(&v)?);
            lines.push('\n');
            let accuracy = if grasp {
                format!(
                    "success {} ({} scenes), median {} mm / {}°",
                    a.success_rate
                        .map_or("-".into(), |s| format!("{:.0} %", 100.0 * s)),
                    a.eval_scenes,
                    a.median_translation_mm
                        .map_or("-".into(), |x| format!("{x:.1}")),
                    a.median_rotation_deg
                        .map_or("-".into(), |x| format!("{x:.1}"))
                )
            } else {
                format!(
                    "mean joint error {} ({} scenes)",
                    a.mean_joint_error_deg
                        .map_or("-".into(), |x| format!("{x:.3}°")),
                    a.eval_scenes
                )
            };
            // No timed runs (`--no-timing`): "-", as in the JSON's nulls.
            let secs = |v: f64| {
                if t.is_empty() {
                    "-".to_string()
                } else {
                    format!("{v:.2}")
                }
            };
            table.push(format!(
                "{:<22} {:<9} {:>9} {:>9} {:>5} {:>7}  {accuracy}",
                task,
                c,
                secs(median(t)),
                secs(min_s),
                t.len(),
                threads
            ));
        }
    }
    println!(
        "{:<22} {:<9} {:>9} {:>9} {:>5} {:>7}  accuracy on the evaluation set",
        "task", "config", "median_s", "min_s", "runs", "threads"
    );
    for row in &table {
        println!("{row}");
    }
    let out = workspace_root().join("target/bench/tasks.json");
    std::fs::create_dir_all(out.parent().unwrap_or(Path::new(".")))?;
    // Lines of other (task, config) pairs from an earlier run stay, so that the tasks can be
    // run one at a time; a line that does not parse is dropped.
    let mut kept = String::new();
    if let Ok(old) = std::fs::read_to_string(&out) {
        for l in old.lines() {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(l) else {
                continue;
            };
            let ran =
                tasks.iter().any(|t| v["task"] == *t) && configs.iter().any(|c| v["config"] == *c);
            if !ran && v.get("task").is_some() {
                kept.push_str(l);
                kept.push('\n');
            }
        }
    }
    kept.push_str(&lines);
    write_atomic(&out, kept.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}
