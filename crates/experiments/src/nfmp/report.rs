//! `cargo xtask reproduce-paper nfmp`: both benchmarks, NFMP and its three baselines, data-efficiency
//! subsets (the corner scenes of the training grid), and the report with figures.
//! Every number in the report comes from the run that writes it.

use std::fmt::Write as _;
use std::time::Instant;

use crate::error::Context;
use candle_core::{Device, Tensor};
use nfmp::{CnmpCondition, CnmpConfig, Demonstration, InferConfig, ProMpConfig, TrainConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::distractors;
use super::generate::{Generator, Split, task_params};
use super::plot;
use super::tasks::Task;
use crate::{Outcome, Progress, Reproduction, Size};
use nf_io::write_atomic;

/// Everything a mode changes (one file `presets/nfmp-<size>.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeConfig {
    /// Scene image size (square).
    pub image_size: usize,
    /// NFMP training.
    pub nfmp: TrainConfig,
    /// NFMP inference on the test scenes.
    pub infer: InferConfig,
    /// CNMP training steps.
    pub cnmp_iterations: usize,
    /// CNN-CNMP training steps.
    pub cnn_cnmp_iterations: usize,
    /// CNN-CNMP image size after box downsampling.
    pub cnn_image_size: usize,
    /// Also train every method on the corner scenes only.
    pub corner_subsets: bool,
    /// Also train every method on the middle data-efficiency subset (issue 15 item 5;
    /// [`Task::middle_indices`]: the corners and the scenes nearest the grid's centre,
    /// ⌊√(corners · all)⌋ of them); needs `corner_subsets`. Off when absent.
    #[serde(default)]
    pub middle_subsets: bool,
    /// Weight of the blended-code motion loss ([`TrainConfig::blend_motion`]) of one more NFMP
    /// model on each few-demonstration subset (the corners, and the middle subset where it is
    /// trained), reported beside the official-loss models in the data-efficiency section;
    /// 0 (also when absent): no such models.
    #[serde(default)]
    pub few_blend_motion: f64,
    /// ProMP settings.
    pub promp: ProMpConfig,
    /// NFMP training on the user-style folder, when it differs from `nfmp` (issue 20: its 7 px
    /// disc covers 3.7 % of the image, and 600 epochs of 256 pixels do not tell the training
    /// discs apart for every seed); `None` trains it as the benchmarks.
    #[serde(default)]
    pub user_folder_nfmp: Option<TrainConfig>,
}

/// The TOML text of the preset of each mode, `presets/nfmp-{smoke,quick,full}.toml`.
pub fn mode_text(size: Size) -> &'static str {
    match size {
        Size::Smoke => include_str!("../../presets/nfmp-smoke.toml"),
        Size::Quick => include_str!("../../presets/nfmp-quick.toml"),
        Size::Full => include_str!("../../presets/nfmp-full.toml"),
    }
}

/// The repository path of the preset file of each mode.
pub fn mode_file(size: Size) -> String {
    let name = match size {
        Size::Smoke => "smoke",
        Size::Quick => "quick",
        Size::Full => "full",
    };
    format!("crates/experiments/presets/nfmp-{name}.toml")
}

/// The configuration of each mode, parsed from its embedded preset file.
pub fn mode_config(size: Size) -> ModeConfig {
    // The shipped files are checked by the tests below; a failure is a build error.
    toml::from_str(mode_text(size))
        .unwrap_or_else(|e| panic!("the shipped preset for {size:?} does not parse: {e}"))
}

/// The method name of the nearest-demonstration baseline in the tables.
const RETRIEVAL: &str = "Retrieval (nearest demo by scene loss)";
/// NFMP's row with the official photometric fit, beside the cross-fade fit's (issue 20).
const NFMP_PHOTOMETRIC: &str = "NFMP, official photometric fit";

/// Whether a result row is one of NFMP's own (not a baseline).
fn is_nfmp(method: &str) -> bool {
    method.starts_with("NFMP")
}

/// The label of the parameter-nearest oracle in the data-efficiency tables.
const NEAREST_BY_PARAMETERS: &str =
    "Oracle: nearest demo by the hidden task parameters (not a method)";

/// The name suffix of a subset's second NFMP model, trained with the blended-code motion loss.
const BLEND_SUFFIX: &str = "_blend";

/// XOR-ed into the run's seed for the generator that breaks the middle subset's ties.
const MIDDLE_SUBSET_STREAM: u64 = 0x6d1d_d1e5_0005;

/// One training set of a task's reproduction: a subset of its training grid and the NFMP
/// loss it is trained with.
struct SubsetPlan {
    /// Report and model-folder name.
    name: String,
    /// Indices into the training grid.
    idx: Vec<usize>,
    /// The blended-code motion loss weight of this subset's NFMP model.
    blend_motion: f64,
    /// Whether the baselines are trained on it too (not for a second NFMP model of a subset
    /// whose baselines are already in the report).
    baselines: bool,
    /// Whether its rows enter the claim and retrieval tables (the subsets those tables had
    /// before the data-efficiency subsets were added, so their counts keep their meaning).
    in_claims: bool,
}

/// The subsets of one task, in training order. The existing ones come first and each subset
/// draws from a generator seeded by its position only, so adding subsets after them leaves
/// their numbers as they were.
fn subset_plans(bench: &Bench, cfg: &ModeConfig) -> Vec<SubsetPlan> {
    let plan = |name: &str, idx: &[usize], blend_motion: f64, baselines: bool| SubsetPlan {
        name: name.into(),
        idx: idx.to_vec(),
        blend_motion,
        baselines,
        in_claims: name == "all" || name == "corners",
    };
    let all: Vec<usize> = (0..bench.splits[0].demos.len()).collect();
    let mut plans = vec![plan("all", &all, cfg.nfmp.blend_motion, true)];
    let few: Vec<(&str, &Vec<usize>)> = [("corners", &bench.corners), ("middle", &bench.middle)]
        .into_iter()
        .filter_map(|(name, idx)| idx.as_ref().map(|i| (name, i)))
        .collect();
    for &(name, idx) in &few {
        plans.push(plan(name, idx, cfg.nfmp.blend_motion, true));
    }
    if cfg.few_blend_motion > 0.0 {
        for &(name, idx) in &few {
            plans.push(plan(
                &format!("{name}{BLEND_SUFFIX}"),
                idx,
                cfg.few_blend_motion,
                false,
            ));
        }
    }
    plans
}

/// Errors of one method on one test split.
#[derive(Clone, Debug, Serialize)]
struct SplitResult {
    split: String,
    mean_deg: f64,
    worst_deg: f64,
    worst_scene: String,
    per_scene_deg: Vec<f64>,
}

#[derive(Clone, Debug, Serialize)]
struct MethodResult {
    method: String,
    train_seconds: f64,
    eval_seconds: f64,
    splits: Vec<SplitResult>,
}

#[derive(Clone, Debug, Serialize)]
struct SubsetResult {
    subset: String,
    n_train: usize,
    train_demos: Vec<String>,
    methods: Vec<MethodResult>,
    nfmp_validations: Vec<(usize, f64)>,
    nfmp_best_epoch: usize,
    nfmp_final_losses: Option<nfmp::EpochLog>,
    /// Per split, the mean over its scenes of NFMP's largest blending weight (1: one-hot).
    nfmp_mean_max_weight: Vec<f64>,
    /// The saved NFMP model folder, relative to the output folder.
    model_dir: String,
    /// The blended-code motion loss weight NFMP was trained with.
    blend_motion: f64,
    /// Whether its rows are in the claim and retrieval tables.
    in_claims: bool,
    /// The training trajectory of the demonstration nearest in the hidden task parameters, per
    /// split: what retrieval would reach if the scene fit always found the nearest scene (an
    /// oracle, not a method: it reads the hidden parameters). Not in `methods`, so no claim
    /// counts it; `None` where the demonstrations have no parameters.
    nearest_by_parameters: Option<Vec<SplitResult>>,
}

#[derive(Clone, Debug, Serialize)]
struct TaskResult {
    task: String,
    parameters: Vec<String>,
    ranges_m: Vec<(f64, f64)>,
    generation_seconds: f64,
    subsets: Vec<SubsetResult>,
    /// Blending weights of the NFMP model trained on every demonstration, per scene of the first unseen test split.
    nfmp_weights_first_unseen_split: Vec<Vec<f32>>,
    /// How linear the trajectories are in the task parameters, per split.
    linearity: Vec<Linearity>,
    /// The scenes of the first unseen split with distractors (issue 15 item 3); ray-cast
    /// benchmarks only.
    distractors: Option<distractors::DistractorResult>,
}

/// The least-squares affine map from the task parameters to the whole joint trajectory
/// (steps × joints numbers), fitted on one split and scored on that same split: the share of
/// the variance it explains and its error in the metric's units. TP-ProMP is such a map (on
/// basis weights), so a high R² favours it.
#[derive(Clone, Debug, Serialize)]
pub struct Linearity {
    /// The split's name.
    pub split: String,
    /// 1 − Σ residual² / Σ (q − mean q)², over every step, joint and scene of the split.
    pub r2: f64,
    /// The affine fit's mean joint error (degrees, the metric of spec §5.1), in-sample.
    pub fit_error_deg: f64,
}

/// Fits q = A·[1, p] by least squares over the demonstrations of `split` and scores it there.
fn linearity(split: &Split) -> crate::Result<Linearity> {
    linearity_of(&split.name, &split.demos)
}

/// [`linearity`] of the demonstrations `demos`, named `name`.
pub(crate) fn linearity_of(name: &str, demos: &[Demonstration]) -> crate::Result<Linearity> {
    let p: Vec<&[f64]> = demos
        .iter()
        .map(task_params)
        .collect::<crate::Result<_>>()?;
    let k = p[0].len() + 1;
    let x: Vec<Vec<f64>> = p
        .iter()
        .map(|v| std::iter::once(1.0).chain(v.iter().copied()).collect())
        .collect();
    // Normal equations XᵀX a = Xᵀy, one right-hand side per output number.
    let mut xtx = vec![vec![0.0; k]; k];
    for r in &x {
        for i in 0..k {
            for j in 0..k {
                xtx[i][j] += r[i] * r[j];
            }
        }
    }
    let n_out = demos[0].trajectory.q().len();
    let mut xty = vec![vec![0.0; n_out]; k];
    for (r, d) in x.iter().zip(demos) {
        for (i, ri) in r.iter().enumerate() {
            for (acc, q) in xty[i].iter_mut().zip(d.trajectory.q()) {
                *acc += ri * q;
            }
        }
    }
    // Gauss-Jordan with partial pivoting on the k × k system (k ≤ 4).
    for c in 0..k {
        let piv = (c..k)
            .max_by(|&a, &b| xtx[a][c].abs().total_cmp(&xtx[b][c].abs()))
            .unwrap_or(c);
        if xtx[piv][c].abs() <= 1e-12 {
            return Err(crate::Error::SingularDesign {
                pivot: c,
                k,
                value: xtx[piv][c].abs(),
            });
        }
        xtx.swap(c, piv);
        xty.swap(c, piv);
        for r in 0..k {
            if r != c {
                let f = xtx[r][c] / xtx[c][c];
                for j in 0..k {
                    xtx[r][j] -= f * xtx[c][j];
                }
                let (src, dst) = if r < c {
                    let (a, b) = xty.split_at_mut(c);
                    (&b[0], &mut a[r])
                } else {
                    let (a, b) = xty.split_at_mut(r);
                    (&a[c], &mut b[0])
                };
                for (d, s) in dst.iter_mut().zip(src.iter()) {
                    *d -= f * s;
                }
            }
        }
    }
    let coef: Vec<Vec<f64>> = (0..k)
        .map(|i| xty[i].iter().map(|v| v / xtx[i][i]).collect())
        .collect();
    let mean: Vec<f64> = (0..n_out)
        .map(|o| demos.iter().map(|d| d.trajectory.q()[o]).sum::<f64>() / demos.len() as f64)
        .collect();
    let (mut ss_res, mut ss_tot, mut err) = (0.0, 0.0, 0.0);
    for (r, d) in x.iter().zip(demos) {
        let pred: Vec<f64> = (0..n_out)
            .map(|o| (0..k).map(|i| r[i] * coef[i][o]).sum())
            .collect();
        let q = d.trajectory.q();
        for o in 0..n_out {
            ss_res += (q[o] - pred[o]).powi(2);
            ss_tot += (q[o] - mean[o]).powi(2);
        }
        let fit = nfmp::Trajectory::new(d.trajectory.t().to_vec(), pred, d.trajectory.dof())?;
        err += nfmp::mean_joint_error_deg(&fit, &d.trajectory)?;
    }
    Ok(Linearity {
        split: name.to_string(),
        r2: 1.0 - ss_res / ss_tot,
        fit_error_deg: err / demos.len() as f64,
    })
}

fn split_result(split: &Split, errs: Vec<f64>) -> SplitResult {
    let (mean, worst, at) = nfmp::summarise(&errs).unwrap_or((f64::NAN, f64::NAN, 0));
    SplitResult {
        split: split.name.clone(),
        mean_deg: mean,
        worst_deg: worst,
        worst_scene: split
            .demos
            .get(at)
            .map(|d| d.name.clone())
            .unwrap_or_default(),
        per_scene_deg: errs,
    }
}

fn errors(preds: &[nfmp::Trajectory], truth: &[Demonstration]) -> crate::Result<Vec<f64>> {
    preds
        .iter()
        .zip(truth)
        .map(|(p, d)| Ok(nfmp::mean_joint_error_deg(p, &d.trajectory)?))
        .collect()
}

/// Figures of one task: written next to the report.
struct Figures {
    files: Vec<crate::figure::FigureFile>,
}

/// One benchmark of the report: its splits (training grid first) and how it was made.
pub(crate) struct Bench {
    /// Folder and section name.
    pub name: String,
    /// Hidden parameter names.
    pub parameters: Vec<String>,
    /// (min, max) of each parameter.
    pub ranges: Vec<(f64, f64)>,
    /// Training grid, then the unseen grids.
    pub splits: Vec<Split>,
    /// Indices of the training grid's corner scenes, where the corner subset is trained.
    pub corners: Option<Vec<usize>>,
    /// Indices of the middle data-efficiency subset, where it is trained.
    pub middle: Option<Vec<usize>>,
    /// Time to build the splits (s).
    pub generation_seconds: f64,
    /// The ray-cast benchmark it is (distractor scenes are drawn for these only).
    pub task: Option<Task>,
}

impl Bench {
    fn task(task: Task, cfg: &ModeConfig, generator: &Generator, seed: u64) -> crate::Result<Self> {
        let t0 = Instant::now();
        let splits = generator.task(task, cfg.image_size)?;
        // The non-affine task is new (issue 15 item 6); its corner subset is not part of the
        // data-efficiency study, which keeps the quick run within its time.
        let corners = (cfg.corner_subsets && task != Task::AroundObstacle)
            .then(|| task.corner_indices(splits[0].n));
        // The middle subset's ties are broken by a stream of its own, so no other draw moves.
        let middle = (corners.is_some() && cfg.middle_subsets).then(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ MIDDLE_SUBSET_STREAM);
            task.middle_indices(splits[0].n, &mut rng)
        });
        Ok(Self {
            name: task.name().into(),
            parameters: task.param_names().iter().map(|s| s.to_string()).collect(),
            ranges: task.ranges().to_vec(),
            splits,
            corners,
            middle,
            generation_seconds: t0.elapsed().as_secs_f64(),
            task: Some(task),
        })
    }

    /// The user-style folder (issue 20; [`super::user_folder`]), written under `dir` and read
    /// back through `nfmp::read_demos`, as a user's folder would be.
    fn user_folder(dir: &std::path::Path) -> crate::Result<Self> {
        let t0 = Instant::now();
        super::user_folder::write(dir).with_context(|| format!("writing {}", dir.display()))?;
        let mut splits = Vec::new();
        for (name, n) in [("train_3x3", 3), ("test_4x4", 4)] {
            let demos = nfmp::read_demos(&dir.join(name))?;
            splits.push(Split {
                name: name.into(),
                n,
                demos,
            });
        }
        Ok(Self {
            name: "user_folder".into(),
            parameters: vec!["disc_column".into(), "disc_row".into()],
            ranges: vec![(0.0, 1.0), (0.0, 1.0)],
            splits,
            corners: None,
            middle: None,
            generation_seconds: t0.elapsed().as_secs_f64(),
            task: None,
        })
    }
}

fn run_task(
    bench: &Bench,
    cfg: &ModeConfig,
    seed: u64,
    dev: &Device,
    models_dir: &std::path::Path,
    figs: &mut Figures,
    progress: Progress,
) -> crate::Result<TaskResult> {
    let splits = &bench.splits;
    let generation_seconds = bench.generation_seconds;
    let name_of = bench.name.as_str();
    progress(&format!(
        "  {name_of}: built {} splits in {generation_seconds:.1} s",
        splits.len()
    ));
    let train_all = &splits[0].demos;
    let mut results = Vec::new();
    let mut weights_fig = Vec::new();
    let mut distractor_result = None;
    for (si, plan) in subset_plans(bench, cfg).iter().enumerate() {
        let name = &plan.name;
        let train: Vec<Demonstration> = plan.idx.iter().map(|&i| train_all[i].clone()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (si as u64 * 7919));
        let mut methods = Vec::new();
        // NFMP.
        let model_dir = models_dir.join(format!("{name_of}_{name}"));
        let run_seed = seed ^ (si as u64 * 7919);
        let mut subset_cfg = cfg.clone();
        subset_cfg.nfmp.blend_motion = plan.blend_motion;
        let (model, report, train_seconds) = train_and_keep(
            &train,
            &subset_cfg,
            run_seed,
            &mut rng,
            dev,
            &model_dir,
            &format!("{name_of} / {name}"),
            progress,
        )?;
        let scored = score_nfmp(&model, &train, splits, cfg, &mut rng)?;
        if si == 0 {
            weights_fig =
                scene_figures(&model, &splits[1], &scored.first_unseen, name_of, figs, dev)?;
        }
        let nfmp_preds = scored.preds;
        methods.push(MethodResult {
            method: "NFMP".into(),
            train_seconds,
            eval_seconds: scored.seconds,
            splits: scored.nfmp,
        });
        if let Some((splits, seconds)) = scored.photometric {
            methods.push(MethodResult {
                method: NFMP_PHOTOMETRIC.into(),
                train_seconds: 0.0,
                eval_seconds: seconds,
                splits,
            });
        }
        methods.push(MethodResult {
            method: RETRIEVAL.into(),
            train_seconds: 0.0,
            eval_seconds: scored.retrieval_seconds,
            splits: scored.retrieval,
        });
        let max_weights = scored.max_weights;
        // Issue 15 item 3: the first unseen split with distractors, for the model on all
        // demonstrations; its own random streams, so the other numbers stay as they were.
        let distracted = match bench.task {
            Some(task) if si == 0 => Some(distractor_scenes(
                task, &model, &train, splits, &methods, cfg, seed, figs, progress,
            )?),
            _ => None,
        };
        // Baselines.
        let extra: &[Demonstration] = distracted.as_ref().map_or(&[], |d| &d.0.demos);
        let (baselines, baseline_preds, cnn_extra) = if plan.baselines {
            run_baselines(
                name_of, name, cfg, &train, splits, extra, &mut rng, dev, progress,
            )?
        } else {
            Default::default()
        };
        methods.extend(baselines);
        if let Some((split, mut result)) = distracted {
            result
                .methods
                .push(cnn_errors(&split, &methods, cnn_extra)?);
            distractor_result = Some(result);
        }
        if si == 0 {
            task_plots(
                name_of,
                splits,
                &methods,
                &nfmp_preds,
                &baseline_preds,
                figs,
            )?;
        }
        results.push(SubsetResult {
            subset: name.clone(),
            n_train: train.len(),
            train_demos: train.iter().map(|d| d.name.clone()).collect(),
            methods,
            nfmp_validations: report.validations.clone(),
            nfmp_best_epoch: report.best_epoch,
            nfmp_final_losses: report.epochs.last().cloned(),
            nfmp_mean_max_weight: max_weights,
            model_dir: relative_to_parent(&model_dir, models_dir),
            blend_motion: plan.blend_motion,
            in_claims: plan.in_claims,
            nearest_by_parameters: nearest_by_parameters(&train, splits, &bench.ranges).ok(),
        });
    }
    Ok(TaskResult {
        task: bench.name.clone(),
        parameters: bench.parameters.clone(),
        ranges_m: bench.ranges.clone(),
        generation_seconds,
        subsets: results,
        nfmp_weights_first_unseen_split: weights_fig,
        linearity: splits
            .iter()
            .map(linearity)
            .collect::<crate::Result<Vec<_>>>()?,
        distractors: distractor_result,
    })
}

/// Per split, the errors of the training trajectory whose task parameters (each scaled by its
/// range in `ranges`) are nearest to the scene's; of equidistant demonstrations the first in
/// `train`'s order. Fails where a demonstration has no task parameters.
fn nearest_by_parameters(
    train: &[Demonstration],
    splits: &[Split],
    ranges: &[(f64, f64)],
) -> crate::Result<Vec<SplitResult>> {
    let params = |d: &Demonstration| -> crate::Result<Vec<f64>> {
        Ok(task_params(d)?
            .iter()
            .zip(ranges)
            .map(|(v, (lo, hi))| v / (hi - lo))
            .collect())
    };
    let train_p: Vec<Vec<f64>> = train.iter().map(params).collect::<crate::Result<_>>()?;
    splits
        .iter()
        .map(|split| {
            let preds: Vec<nfmp::Trajectory> = split
                .demos
                .iter()
                .map(|d| {
                    let p = params(d)?;
                    let d2 =
                        |q: &[f64]| -> f64 { q.iter().zip(&p).map(|(a, b)| (a - b).powi(2)).sum() };
                    let best = (0..train.len())
                        .min_by(|&a, &b| d2(&train_p[a]).total_cmp(&d2(&train_p[b])))
                        .unwrap_or(0);
                    Ok(train[best].trajectory.clone())
                })
                .collect::<crate::Result<_>>()?;
            Ok(split_result(split, errors(&preds, &split.demos)?))
        })
        .collect()
}

/// NFMP's and retrieval's results on every split ([`score_nfmp`]).
struct Scored {
    /// NFMP with the run's inference settings, per split.
    nfmp: Vec<SplitResult>,
    /// Its predictions, per split and scene.
    preds: Vec<Vec<nfmp::Trajectory>>,
    /// Its inference on the first unseen split (for the scene figures).
    first_unseen: Vec<nfmp::Inference>,
    /// Its mean largest blending weight, per split.
    max_weights: Vec<f64>,
    /// Its inference time (s).
    seconds: f64,
    /// The official photometric fit, per split, and its time, when the run's fit is another.
    photometric: Option<(Vec<SplitResult>, f64)>,
    /// Retrieval, per split.
    retrieval: Vec<SplitResult>,
    /// Retrieval's time (s).
    retrieval_seconds: f64,
}

/// Scores `model` (trained on `train`) on every split: NFMP with `cfg.infer`, retrieval and,
/// with the cross-fade fit on (issue 20), the official photometric fit beside it. The
/// photometric fit runs first on `rng`, so it draws what the inference drew before the option
/// existed (the cross-fade fit draws nothing), and everything after it (the baselines) keeps
/// its numbers.
fn score_nfmp(
    model: &nfmp::NfmpModel,
    train: &[Demonstration],
    splits: &[Split],
    cfg: &ModeConfig,
    rng: &mut ChaCha8Rng,
) -> crate::Result<Scored> {
    let crossfade = cfg.infer.crossfade_blur > 0.0;
    let photometric_cfg = nfmp::InferConfig {
        crossfade_blur: 0.0,
        ..cfg.infer.clone()
    };
    let mut out = Scored {
        nfmp: Vec::new(),
        preds: Vec::new(),
        first_unseen: Vec::new(),
        max_weights: Vec::new(),
        seconds: 0.0,
        photometric: crossfade.then(|| (Vec::new(), 0.0)),
        retrieval: Vec::new(),
        retrieval_seconds: 0.0,
    };
    for (k, split) in splits.iter().enumerate() {
        let scenes: Vec<nfmp::SceneImage> = split.demos.iter().map(|d| d.scene.clone()).collect();
        let t = Instant::now();
        let photometric = nfmp::infer_many(model, &scenes, &photometric_cfg, false, rng)?;
        let inf = if let Some((rows, seconds)) = &mut out.photometric {
            *seconds += t.elapsed().as_secs_f64();
            let preds: Vec<nfmp::Trajectory> =
                photometric.iter().map(|r| r.trajectory.clone()).collect();
            rows.push(split_result(split, errors(&preds, &split.demos)?));
            let t = Instant::now();
            let inf = nfmp::infer_many(model, &scenes, &cfg.infer, false, rng)?;
            out.seconds += t.elapsed().as_secs_f64();
            inf
        } else {
            out.seconds += t.elapsed().as_secs_f64();
            photometric
        };
        let preds: Vec<nfmp::Trajectory> = inf.iter().map(|r| r.trajectory.clone()).collect();
        out.nfmp
            .push(split_result(split, errors(&preds, &split.demos)?));
        out.max_weights.push(mean_max_weight(&inf));
        let t = Instant::now();
        let retrieved: Vec<nfmp::Trajectory> = nfmp::retrieve_nearest(model, train, &scenes)?
            .into_iter()
            .map(|r| r.trajectory)
            .collect();
        out.retrieval_seconds += t.elapsed().as_secs_f64();
        out.retrieval
            .push(split_result(split, errors(&retrieved, &split.demos)?));
        if k == 1 {
            out.first_unseen = inf;
        }
        out.preds.push(preds);
    }
    Ok(out)
}

/// The mean over the scenes of the largest blending weight (1: one-hot).
fn mean_max_weight(inf: &[nfmp::Inference]) -> f64 {
    inf.iter()
        .map(|r| r.weights.iter().copied().fold(0.0f32, f32::max) as f64)
        .sum::<f64>()
        / inf.len().max(1) as f64
}

/// `dir` relative to the parent of `models_dir` (the output folder), for the report.
fn relative_to_parent(dir: &std::path::Path, models_dir: &std::path::Path) -> String {
    dir.strip_prefix(models_dir.parent().unwrap_or(models_dir))
        .unwrap_or(dir)
        .display()
        .to_string()
}

/// The label of the image baseline in the tables.
const CNN_CNMP: &str = "CNN-CNMP (image)";

/// Draws the distractor scenes of the first unseen split of `task` and evaluates NFMP and
/// retrieval on them (CNN-CNMP is added by the caller after its training); writes the figure.
/// `methods` holds NFMP's and retrieval's clean results.
#[allow(clippy::too_many_arguments)]
fn distractor_scenes(
    task: Task,
    model: &nfmp::NfmpModel,
    train: &[Demonstration],
    splits: &[Split],
    methods: &[MethodResult],
    cfg: &ModeConfig,
    seed: u64,
    figs: &mut Figures,
    progress: Progress,
) -> crate::Result<(distractors::DistractorSplit, distractors::DistractorResult)> {
    let dcfg = distractors::DistractorConfig::default();
    let split = &splits[1];
    let t = Instant::now();
    let mut draw_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd157_ac70);
    let idx = distractors::pick_scenes(split.demos.len(), dcfg.max_scenes, &mut draw_rng);
    let dsplit = distractors::distract_split(task, split, &idx, &dcfg, &mut draw_rng)?;
    let generation_seconds = t.elapsed().as_secs_f64();
    let clean = |m: &str| -> Vec<f64> {
        methods
            .iter()
            .find(|r| r.method == m)
            .map(|r| idx.iter().map(|&i| r.splits[1].per_scene_deg[i]).collect())
            .unwrap_or_default()
    };
    let mut infer_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd157_ac71);
    let (nf, reconstruction, files) = distractors::evaluate_nfmp(
        model,
        split,
        &dsplit,
        &clean("NFMP"),
        &cfg.infer,
        &mut infer_rng,
        &format!("{}_distractors", task.name()),
    )?;
    figs.files.extend(files);
    // Issue 20: with the cross-fade fit on, the official photometric fit of the same model on
    // the same scenes (its own random stream; its figure is not kept).
    let photometric = if cfg.infer.crossfade_blur > 0.0 {
        let photometric_cfg = nfmp::InferConfig {
            crossfade_blur: 0.0,
            ..cfg.infer.clone()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd157_ac72);
        let (mut m, _, _) = distractors::evaluate_nfmp(
            model,
            split,
            &dsplit,
            &clean(NFMP_PHOTOMETRIC),
            &photometric_cfg,
            &mut rng,
            &format!("{}_distractors_photometric", task.name()),
        )?;
        m.method = NFMP_PHOTOMETRIC.into();
        Some(m)
    } else {
        None
    };
    let tr = Instant::now();
    let scenes: Vec<nfmp::SceneImage> = dsplit.demos.iter().map(|d| d.scene.clone()).collect();
    let retrieved: Vec<nfmp::Trajectory> = nfmp::retrieve_nearest(model, train, &scenes)?
        .into_iter()
        .map(|r| r.trajectory)
        .collect();
    let rt = distractors::MethodErrors {
        method: RETRIEVAL.into(),
        clean_deg: clean(RETRIEVAL),
        paired_clean_deg: clean(RETRIEVAL),
        distractor_deg: errors(&retrieved, &dsplit.demos)?,
        seconds: tr.elapsed().as_secs_f64(),
        paired_seconds: 0.0,
    };
    progress(&format!(
        "  {}: {} distractor scenes of {} drawn in {generation_seconds:.1} s, nfmp on them in {:.1} s (and {:.1} s on their clean scenes)",
        task.name(),
        idx.len(),
        split.name,
        nf.seconds,
        nf.paired_seconds
    ));
    let result = distractors::DistractorResult {
        split: split.name.clone(),
        scenes: dsplit
            .demos
            .iter()
            .zip(&idx)
            .map(|(d, &i)| (d.name.clone(), i))
            .collect(),
        shapes: dsplit
            .objects
            .iter()
            .map(|o| o.iter().map(|d| d.shape).collect())
            .collect(),
        config: dcfg,
        generation_seconds,
        methods: std::iter::once(nf)
            .chain(photometric)
            .chain(std::iter::once(rt))
            .collect(),
        reconstruction,
    };
    Ok((dsplit, result))
}

/// CNN-CNMP's errors on the distractor scenes (`preds`, in their order) beside its clean ones.
fn cnn_errors(
    split: &distractors::DistractorSplit,
    methods: &[MethodResult],
    (preds, seconds): (Vec<nfmp::Trajectory>, f64),
) -> crate::Result<distractors::MethodErrors> {
    let clean: Vec<f64> = methods
        .iter()
        .find(|m| m.method == CNN_CNMP)
        .map(|m| {
            split
                .indices
                .iter()
                .map(|&i| m.splits[1].per_scene_deg[i])
                .collect()
        })
        .unwrap_or_default();
    Ok(distractors::MethodErrors {
        method: CNN_CNMP.into(),
        paired_clean_deg: clean.clone(),
        clean_deg: clean,
        distractor_deg: errors(&preds, &split.demos)?,
        seconds,
        paired_seconds: 0.0,
    })
}

/// The task's plots for the full training set: the joints on one unseen scene (index 5 of the
/// first unseen split, or its last) against every method's, and every method's error per scene
/// of the largest split (retrieval not drawn). `nfmp_preds[split][scene]`,
/// `baseline_preds[baseline][split][scene]`, the baselines in the order of `methods`.
fn task_plots(
    name_of: &str,
    splits: &[Split],
    methods: &[MethodResult],
    nfmp_preds: &[Vec<nfmp::Trajectory>],
    baseline_preds: &[Vec<Vec<nfmp::Trajectory>>],
    figs: &mut Figures,
) -> crate::Result<()> {
    let split = &splits[1];
    let i = 5.min(split.demos.len() - 1);
    let others = methods
        .iter()
        .filter(|m| !is_nfmp(&m.method) && m.method != RETRIEVAL);
    let mut series = vec![
        ("truth", &split.demos[i].trajectory),
        ("NFMP", &nfmp_preds[1][i]),
    ];
    series.extend(
        others
            .map(|m| m.method.as_str())
            .zip(baseline_preds.iter().map(|b| &b[1][i])),
    );
    let title = format!("{name_of}: joints on unseen scene {}", split.demos[i].name);
    let panels = plot::joint_panels(&title, &series);
    figs.files
        .extend(panels.files(&format!("{name_of}_trajectories"))?);
    let last = splits.len() - 1;
    let errors: Vec<(String, Vec<f64>)> = methods
        .iter()
        .filter(|m| m.method != RETRIEVAL && m.method != NFMP_PHOTOMETRIC)
        .map(|m| (m.method.clone(), m.splits[last].per_scene_deg.clone()))
        .collect();
    let scenes: Vec<String> = splits[last].demos.iter().map(|d| d.name.clone()).collect();
    let title = format!("{name_of}: error per scene, split {}", splits[last].name);
    let bars = plot::error_bars(&title, &scenes, &errors);
    figs.files.extend(bars.files(&format!("{name_of}_errors"))?);
    Ok(())
}

/// Trains NFMP on `train` and saves it as a model folder `model_dir` (issue 15 item 7: every
/// trained model is kept, as `train nfmp` writes it; an earlier run's model there is moved
/// aside to `<folder>.old-<UTC time>`, never deleted). Returns the model, its training report
/// and the training time (s).
#[allow(clippy::too_many_arguments)]
fn train_and_keep(
    train: &[Demonstration],
    cfg: &ModeConfig,
    seed: u64,
    rng: &mut ChaCha8Rng,
    dev: &Device,
    model_dir: &std::path::Path,
    label: &str,
    progress: Progress,
) -> crate::Result<(nfmp::NfmpModel, nfmp::TrainReport, f64)> {
    if let nfmp::NfmpStart::Fresh {
        moved_aside: Some(aside),
    } = nfmp::open_for_training(model_dir, &cfg.nfmp, seed, true, dev)?
    {
        progress(&format!(
            "  moved the earlier model aside to {}",
            aside.display()
        ));
    }
    let t = Instant::now();
    let (mut model, report) = nfmp::train(train, &cfg.nfmp, rng, dev, &mut |_| {})
        .with_context(|| format!("training nfmp on {label}"))?;
    let train_seconds = t.elapsed().as_secs_f64();
    progress(&format!(
        "  {label}: nfmp trained in {train_seconds:.1} s (kept epoch {})",
        report.best_epoch
    ));
    model.set_training(nfmp::TrainingRecord {
        config: cfg.nfmp.clone(),
        seed,
    });
    model
        .save(model_dir)
        .with_context(|| format!("saving {}", model_dir.display()))?;
    Ok((model, report, train_seconds))
}

/// The scene figures of the first unseen split: reconstructions of four scenes (the diagonal
/// of the grid) beside their ground truth, and the blending weights; returns the weights.
fn scene_figures(
    model: &nfmp::NfmpModel,
    split: &Split,
    inf: &[nfmp::Inference],
    name: &str,
    figs: &mut Figures,
    dev: &Device,
) -> crate::Result<Vec<Vec<f32>>> {
    let weights: Vec<Vec<f32>> = inf.iter().map(|r| r.weights.clone()).collect();
    let e = model.embeddings().as_tensor().detach();
    let pick: Vec<usize> = (0..split.demos.len())
        .step_by((split.demos.len() / 4).max(1))
        .take(4)
        .collect();
    let mut rec = Vec::new();
    for &i in &pick {
        let w = Tensor::from_vec(inf[i].weights.clone(), (1, inf[i].weights.len()), dev)?;
        rec.push(nfmp::render_scene(model, &w.matmul(&e)?)?);
    }
    let gt: Vec<&nfmp::SceneImage> = pick.iter().map(|&i| &split.demos[i].scene).collect();
    let names: Vec<&str> = pick.iter().map(|&i| split.demos[i].name.as_str()).collect();
    let title = format!("{name}: scenes of split {}", split.name);
    let grid = plot::scene_grid(&title, &names, &gt, &rec)?;
    figs.files.extend(grid.files(&format!("{name}_scenes"))?);
    let title = format!("{name}: NFMP blending weights, split {}", split.name);
    let map = plot::weights_map(&title, &weights);
    figs.files.extend(map.files(&format!("{name}_weights"))?);
    Ok(weights)
}

/// CNN-CNMP's predictions of the distractor scenes and the seconds they took.
type ExtraPredictions = (Vec<nfmp::Trajectory>, f64);

/// Trains and evaluates the three baselines on `train`: their results, and their predictions
/// for every scene of every split; and CNN-CNMP's predictions of the scenes `extra` (the
/// distractor scenes; the baselines on task parameters do not see images, so their predictions
/// there would be those of the clean scenes).
#[allow(clippy::too_many_arguments)]
fn run_baselines(
    task: &str,
    name: &str,
    cfg: &ModeConfig,
    train: &[Demonstration],
    splits: &[Split],
    extra: &[Demonstration],
    rng: &mut ChaCha8Rng,
    dev: &Device,
    progress: Progress,
) -> crate::Result<(
    Vec<MethodResult>,
    Vec<Vec<Vec<nfmp::Trajectory>>>,
    ExtraPredictions,
)> {
    let mut extra_preds = (Vec::new(), 0.0);
    let mut methods = Vec::new();
    let mut baseline_preds: Vec<Vec<Vec<nfmp::Trajectory>>> = Vec::new();
    for (label, cond, iters) in [
        (
            "CNMP (task parameters)",
            Some(CnmpCondition::TaskParams),
            cfg.cnmp_iterations,
        ),
        (
            CNN_CNMP,
            Some(CnmpCondition::Image),
            cfg.cnn_cnmp_iterations,
        ),
        ("TP-ProMP (task parameters)", None, 0),
    ] {
        let t = Instant::now();
        let predict: Box<dyn Fn(&Demonstration) -> crate::Result<nfmp::Trajectory>> = match cond {
            Some(c) => {
                let mut cc = CnmpConfig::new(c);
                cc.iterations = iters;
                cc.image_size = cfg.cnn_image_size.min(cfg.image_size);
                let m = nfmp::train_cnmp(train, &cc, rng, dev)?;
                Box::new(move |d| Ok(m.predict(d)?))
            }
            None => {
                let m = nfmp::fit_tp_promp(train, &cfg.promp)?;
                Box::new(move |d| {
                    Ok(m.predict(
                        d.task_params.as_deref().unwrap_or_default(),
                        d.trajectory.t(),
                    )?)
                })
            }
        };
        let train_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut res = Vec::new();
        let mut all_preds = Vec::new();
        for split in splits {
            let preds = split
                .demos
                .iter()
                .map(&predict)
                .collect::<crate::Result<Vec<_>>>()?;
            res.push(split_result(split, errors(&preds, &split.demos)?));
            all_preds.push(preds);
        }
        let eval_seconds = t.elapsed().as_secs_f64();
        if cond == Some(CnmpCondition::Image) && !extra.is_empty() {
            let te = Instant::now();
            let preds = extra
                .iter()
                .map(&predict)
                .collect::<crate::Result<Vec<_>>>()?;
            extra_preds = (preds, te.elapsed().as_secs_f64());
        }
        progress(&format!(
            "  {task} / {name}: {label} in {train_seconds:.1} s"
        ));
        methods.push(MethodResult {
            method: label.into(),
            train_seconds,
            eval_seconds,
            splits: res,
        });
        baseline_preds.push(all_preds);
    }
    Ok((methods, baseline_preds, extra_preds))
}

/// Runs the reproduction and writes `<out_root>/nfmp/REPORT.md`, `results.json` and the figures.
pub fn reproduce(ctx: &Reproduction, progress: Progress) -> crate::Result<Outcome> {
    let start = Instant::now();
    let run: crate::config::RunConfig<ModeConfig> = crate::config::run_config(
        &mode_file(ctx.size),
        mode_text(ctx.size),
        ctx.config.as_deref(),
    )?;
    let cfg = run.value.clone();
    let out = ctx.out_root.join("nfmp");
    let dev = Device::Cpu;
    let generator = Generator::new()?;
    let mut figs = Figures { files: Vec::new() };
    let mut tasks = Vec::new();
    let models_dir = out.join("models");
    for task in Task::ALL {
        let bench = Bench::task(task, &cfg, &generator, ctx.seed)?;
        tasks.push(run_task(
            &bench,
            &cfg,
            ctx.seed,
            &dev,
            &models_dir,
            &mut figs,
            progress,
        )?);
    }
    let bench = Bench::user_folder(&out.join("user_folder"))?;
    let user_cfg = ModeConfig {
        nfmp: cfg
            .user_folder_nfmp
            .clone()
            .unwrap_or_else(|| cfg.nfmp.clone()),
        ..cfg.clone()
    };
    tasks.push(run_task(
        &bench,
        &user_cfg,
        ctx.seed,
        &dev,
        &models_dir,
        &mut figs,
        progress,
    )?);
    let seconds = start.elapsed().as_secs_f64();
    let commit = ctx.commit.clone();
    crate::figure::write_files(&out, &figs.files)?;
    let json = serde_json::json!({
        "mode": format!("{:?}", ctx.size),
        "seed": ctx.seed,
        "commit": commit,
        "seconds": seconds,
        "preset_file": run.record,
        "config": cfg,
        "tasks": tasks,
    });
    write_atomic(
        &out.join("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let (md, summary) = markdown(ctx, &cfg, &run.label, &tasks, &commit, seconds);
    let report = out.join("REPORT.md");
    write_atomic(&report, md.as_bytes())?;
    Ok(Outcome {
        report,
        summary,
        results: json,
    })
}

/// The report's title, its metric and its configuration section.
fn header_and_configuration(
    s: &mut String,
    ctx: &Reproduction,
    cfg: &ModeConfig,
    config_label: &str,
    commit: &str,
    seconds: f64,
) {
    let _ = writeln!(s, "# NFMP reproduction ({:?} mode)\n", ctx.size);
    let _ = writeln!(
        s,
        "Configuration {config_label}; its text is in `results.json`.\n"
    );
    let _ = writeln!(
        s,
        "Commit `{commit}`, seed {}, {seconds:.0} s in total on this machine (CPU). Written by `cargo xtask reproduce-paper nfmp{}`; every number below comes from this run (`results.json` has all of them, per scene).\n",
        ctx.seed,
        match ctx.size {
            Size::Smoke => " --preset smoke",
            Size::Quick => " --preset quick",
            Size::Full => " --preset full",
        }
    );
    let _ = writeln!(
        s,
        "Metric (spec §5.1): per test scene, the mean over the 100 steps of the norm of the 7-joint error, in degrees; the table gives the mean over the split and, in parentheses, the worst scene."
    );
    let _ = writeln!(
        s,
        "The first split is the training grid itself (NFMP retrieves it by inference from the scene alone); the others are unseen grids over the same parameter ranges.\n"
    );
    let _ = writeln!(s, "## Configuration\n");
    let _ = writeln!(
        s,
        "- scenes {0}×{0} RGB; NFMP field width {1}, code size {2}, head width {3}, {4} epochs, {5} pixels per scene per step, coarse-to-fine scale {6:.2}; inference {7} Adam steps at lr {8}, {9} pixels per scene per step, coarse-to-fine scale {10:.2}.",
        cfg.image_size,
        cfg.nfmp.hidden,
        cfg.nfmp.latent_dim,
        cfg.nfmp.hyper_hidden,
        cfg.nfmp.epochs,
        cfg.nfmp.pixels_per_scene,
        cfg.nfmp.c2f_scale,
        cfg.infer.steps,
        cfg.infer.lr,
        cfg.infer.pixels_per_scene,
        cfg.infer.c2f_scale
    );
    let _ = writeln!(
        s,
        "- Deviations from the official code (crate README): the motion field adds the training set's mean joint values ({}); motion loss on blended codes (w·z_i + (1 − w)·z_j fitted to w·q_i + (1 − w)·q_j) with weight {} × the motion weight (0 = official); inference starts each scene's logits at {} on the training code{} whose rendering is closest to the scene (0 would be the official uniform start); validation (inference on the training scenes, the best kept) every {} epochs after epoch {}.",
        if cfg.nfmp.joint_offset { "on" } else { "off" },
        cfg.nfmp.blend_motion,
        cfg.infer.start_logit,
        if cfg.infer.start_pairs {
            " or pair of training codes"
        } else {
            ""
        },
        cfg.nfmp.validate_every,
        cfg.nfmp.validate_after
    );
    let _ = writeln!(
        s,
        "- CNMP {} Adam steps; CNN-CNMP {} steps on images box-downsampled to {}; TP-ProMP {} basis functions, linear regression from the scaled task parameters.",
        cfg.cnmp_iterations,
        cfg.cnn_cnmp_iterations,
        cfg.cnn_image_size.min(cfg.image_size),
        cfg.promp.basis
    );
    if let Some(u) = &cfg.user_folder_nfmp {
        let _ = writeln!(
            s,
            "- The user-style folder's NFMP trains {} epochs on {} pixels per scene per step (coarse-to-fine scale {:.2}, validation every {} epochs after epoch {}); everything else as above.",
            u.epochs, u.pixels_per_scene, u.c2f_scale, u.validate_every, u.validate_after
        );
    }
    let _ = writeln!(
        s,
        "- NFMP's inference: {}.",
        if cfg.infer.crossfade_blur > 0.0 {
            format!(
                "the cross-fade fit (deviation 8), blur σ = {} × the image width; the row \"{NFMP_PHOTOMETRIC}\" is the same model with the official photometric fit (the settings above)",
                cfg.infer.crossfade_blur
            )
        } else {
            "the official photometric fit".to_string()
        }
    );
    if ctx.size != Size::Full {
        let _ = writeln!(
            s,
            "- This is a reduced CPU configuration (the official one trains 1500 epochs with 256-wide fields on 8192 pixels per scene, `--preset full`); numbers are indicative of the pipeline, not of the method's best accuracy."
        );
    }
    let _ = writeln!(s);
}

/// NFMP's blending weights and model folder of one subset, and its rows of the retrieval table.
fn subset_notes(s: &mut String, task: &str, sub: &SubsetResult, retrieval_rows: &mut Vec<String>) {
    let _ = writeln!(
        s,
        "\nNFMP's largest blending weight, mean over the scenes of each split: {} (1 = one demonstration only; above {} a scene counts as a fall-back to one demonstration). Model kept in `{}`.",
        sub.nfmp_mean_max_weight
            .iter()
            .zip(&sub.methods[0].splits)
            .map(|(w, x)| format!("{} {w:.2}", x.split))
            .collect::<Vec<_>>()
            .join(", "),
        nfmp::ONE_HOT_WEIGHT,
        sub.model_dir
    );
    let _ = writeln!(s);
    // Issue 20: NFMP against nearest-demonstration retrieval on the unseen splits.
    let photometric = sub.methods.iter().find(|m| m.method == NFMP_PHOTOMETRIC);
    if let Some(r) = sub.methods.iter().find(|m| m.method == RETRIEVAL) {
        for k in 1..sub.methods[0].splits.len() {
            let nf = sub.methods[0].splits[k].mean_deg;
            let rt = r.splits[k].mean_deg;
            let ph = photometric.map_or("–".to_string(), |p| {
                format!("{:.2}", p.splits[k].mean_deg)
            });
            retrieval_rows.push(format!(
                "| {} | {} | {} | {nf:.2} | {ph} | {rt:.2} | {} |",
                task,
                sub.subset,
                sub.methods[0].splits[k].split,
                if nf < rt { "yes" } else { "no" }
            ));
        }
    }
}

/// The report's section comparing NFMP with retrieval; returns how many rows NFMP wins.
fn retrieval_section(s: &mut String, retrieval_rows: &[String]) -> usize {
    let _ = writeln!(
        s,
        "## Generalisation: NFMP against nearest-demonstration retrieval (issue 20)\n"
    );
    let _ = writeln!(
        s,
        "Retrieval returns the training trajectory of the training code with the smallest scene loss (3e4·MSE over every pixel, all bands on), i.e. what NFMP's inference would give with a one-hot blend. NFMP generalises only where it is below it. NFMP is scored with this run's inference settings (the cross-fade fit when `crossfade_blur` > 0, deviation 8 of the nfmp crate README); the column beside it is the same model with the official photometric fit (– when the run uses it for NFMP itself).\n"
    );
    let _ = writeln!(
        s,
        "| task | trained on | split | NFMP mean ° | NFMP, official photometric fit mean ° | retrieval mean ° | NFMP better |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|");
    for r in retrieval_rows {
        let _ = writeln!(s, "{r}");
    }
    let beats = retrieval_rows
        .iter()
        .filter(|r| r.ends_with("yes |"))
        .count();
    let _ = writeln!(
        s,
        "\nIn this run NFMP is below retrieval in {beats} of {} unseen-split comparisons.\n",
        retrieval_rows.len()
    );
    beats
}

/// The report's section on the distractor scenes (issue 15 item 3).
fn distractor_section(s: &mut String, tasks: &[TaskResult]) {
    let with: Vec<(&TaskResult, &distractors::DistractorResult)> = tasks
        .iter()
        .filter_map(|t| t.distractors.as_ref().map(|d| (t, d)))
        .collect();
    let Some((_, first)) = with.first() else {
        return;
    };
    let c = &first.config;
    let _ = writeln!(s, "## Distractors (issue 15 item 3)\n");
    let _ = writeln!(
        s,
        "Scenes of each ray-cast benchmark's first unseen split (at most {} of them, a seeded sample) with {}–{} objects added that no training scene has: blocks, towers, L shapes and arches built from boxes, footprint sides {:.2}–{:.2} m (x and y drawn apart), heights {:.2}–{:.2} m, colours at least {} (RGB distance in [0, 1]) from every colour of the benchmarks' objects and the background. Each object stands on the table {} m or more from every other object's footprint, lies wholly in the image, is seen by at least {:.1} % of the sub-rays and hides no pixel of any other object (`crates/experiments/src/nfmp/distractors.rs`); the renderer casts no shadows, so the task objects look exactly as in the clean scene and the ground truth is the clean scene's trajectory. The models are the ones trained on all demonstrations above, not retrained; errors on the clean scenes are those of the same scenes in the split tables.\n",
        c.max_scenes,
        c.min_objects,
        c.max_objects,
        c.footprint_m.0,
        c.footprint_m.1,
        c.height_m.0,
        c.height_m.1,
        c.min_colour_distance,
        c.clearance_m,
        100.0 * c.min_visible_fraction
    );
    let _ = writeln!(
        s,
        "| task | scenes (objects) | method | clean mean ° | clean, paired draws ° | distractors mean ° | increase ° | worst increase ° |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for (t, d) in &with {
        let objects: usize = d.shapes.iter().map(Vec::len).sum();
        for m in &d.methods {
            let (cl, pc, di, inc) = m.means();
            let worst = m.worst_increase();
            let _ = writeln!(
                s,
                "| {} | {} of {} ({objects}) | {} | {cl:.2} | {pc:.2} | {di:.2} | {inc:+.2} | {worst:+.2} |",
                t.task,
                d.scenes.len(),
                d.split,
                m.method
            );
        }
    }
    let _ = writeln!(
        s,
        "\n\"Clean mean\" is the method's error on these clean scenes in the split table above; \"clean, paired draws\" is NFMP's inference of the same clean scenes again, batched and seeded as the distractor scenes' inference (the same random pixels), so the increase is the distractors' effect, not inference noise (retrieval and CNN-CNMP are deterministic: their two clean columns agree). The scenes column gives the number of scenes and, in parentheses, of objects added; the increase is against the paired clean error.\n\nCNMP and TP-ProMP on the task parameters are unaffected by construction (they never see the image, and the parameters are those of the clean scene), so they are not run again.\n"
    );
    let _ = writeln!(
        s,
        "NFMP's reconstructions: the scene decoded from the code fitted to the distractor scene, compared by the full-image scene loss (3e4 · mean squared colour difference in [0, 1], every pixel) with the clean scene and with the distractor scene it was fitted to; for reference, the loss of the reconstruction from the clean scene's fit (the paired inference) against the clean scene. Distractor pixels are those where the two scenes differ by more than {} of 255 in a channel; a pixel counts as reproduced where the reconstruction is nearer the distractor's colour than the clean scene's.\n",
        distractors::PIXEL_THRESHOLD
    );
    let _ = writeln!(
        s,
        "| task | loss vs clean scene | loss vs distractor scene | clean fit vs clean scene | distractor pixels | reproduced |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    for (t, d) in &with {
        let r = &d.reconstruction;
        let mask: usize = r.distractor_pixels.iter().sum();
        let near: usize = r.reproduced_pixels.iter().sum();
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.1} | {:.1} | {mask} | {near} ({:.1} %) |",
            t.task,
            mean(&r.loss_vs_clean),
            mean(&r.loss_vs_distracted),
            mean(&r.clean_fit_loss_vs_clean),
            100.0 * near as f64 / mask.max(1) as f64
        );
    }
    let _ = writeln!(
        s,
        "\nTime (this run; everything this section adds to the reproduction): {}.\n",
        with.iter()
            .map(|(t, d)| {
                let secs = |m: &str| {
                    d.methods
                        .iter()
                        .find(|x| x.method == m)
                        .map_or((0.0, 0.0), |x| (x.seconds, x.paired_seconds))
                };
                format!(
                    "{} drawing {:.1} s, NFMP {:.1} s on the distractor scenes + {:.1} s on their clean scenes (paired), retrieval {:.1} s, CNN-CNMP {:.2} s",
                    t.task,
                    d.generation_seconds,
                    secs("NFMP").0,
                    secs("NFMP").1,
                    secs(RETRIEVAL).0,
                    secs(CNN_CNMP).0
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    );
    let _ = writeln!(
        s,
        "Figures: each shows four distractor scenes (top), NFMP's reconstruction from the code fitted to them (middle) and the clean scene (bottom).\n"
    );
    for (t, _) in &with {
        let _ = writeln!(
            s,
            "- {0}: ![{0} distractors]({0}_distractors.svg) ([PNG]({0}_distractors.png))",
            t.task
        );
    }
    let _ = writeln!(s);
}

/// One subset's heading, its table of every method on every split, and NFMP's training notes.
fn subset_table(s: &mut String, cfg: &ModeConfig, sub: &SubsetResult) {
    let _ = writeln!(
        s,
        "### trained on {} ({} demonstrations{})\n",
        sub.subset,
        sub.n_train,
        if sub.blend_motion == cfg.nfmp.blend_motion {
            String::new()
        } else {
            format!(
                "; NFMP with the blended-code motion loss at weight {}, the baselines are those of the subset without it",
                sub.blend_motion
            )
        }
    );
    let header: Vec<String> = sub.methods[0]
        .splits
        .iter()
        .map(|x| x.split.clone())
        .collect();
    let _ = writeln!(s, "| method | {} | train s | eval s |", header.join(" | "));
    let _ = writeln!(s, "|---|{}---|---|", "---|".repeat(header.len()));
    for m in &sub.methods {
        let cells: Vec<String> = m
            .splits
            .iter()
            .map(|x| format!("{:.2} ({:.2})", x.mean_deg, x.worst_deg))
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {:.1} |",
            m.method,
            cells.join(" | "),
            m.train_seconds,
            m.eval_seconds
        );
    }
    if let Some(l) = &sub.nfmp_final_losses {
        let _ = writeln!(
            s,
            "\nNFMP last epoch losses: total {:.2}, scene {:.2}, motion {:.2}, deformation {:.4}, code {:.2}; kept epoch {} (validations: {}).",
            l.total,
            l.scene,
            l.motion,
            l.deformation,
            l.code,
            sub.nfmp_best_epoch,
            sub.nfmp_validations
                .iter()
                .map(|(e, v)| format!("epoch {e}: {v:.2}°"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
}

/// The data-efficiency table of one task (issue 15 item 5): one row per method, one column
/// per training subset (ascending size), the mean error (worst scene) on the task's last split.
/// `None` where the task has no few-demonstration subsets.
fn data_efficiency_table(t: &TaskResult) -> Option<String> {
    let mut cols: Vec<&SubsetResult> = t
        .subsets
        .iter()
        .filter(|sub| !sub.subset.ends_with(BLEND_SUFFIX))
        .collect();
    if cols.len() < 2 {
        return None;
    }
    cols.sort_by_key(|sub| sub.n_train);
    let blend_of = |sub: &SubsetResult| {
        t.subsets
            .iter()
            .find(|b| b.subset == format!("{}{BLEND_SUFFIX}", sub.subset))
    };
    let last = cols[0].methods[0].splits.len() - 1;
    let cell = |sub: Option<&SubsetResult>, method: &str| {
        sub.and_then(|sub| sub.methods.iter().find(|m| m.method == method))
            .map_or("—".to_string(), |m| {
                let x = &m.splits[last];
                format!("{:.2} ({:.2})", x.mean_deg, x.worst_deg)
            })
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| {} ({}) | {} |",
        t.task,
        cols[0].methods[0].splits[last].split,
        cols.iter()
            .map(|c| format!("{} demos ({})", c.n_train, c.subset))
            .collect::<Vec<_>>()
            .join(" | ")
    );
    let _ = writeln!(s, "|---|{}", "---|".repeat(cols.len()));
    let mut rows: Vec<(String, Vec<String>)> = vec![(
        "NFMP".into(),
        cols.iter().map(|c| cell(Some(c), "NFMP")).collect(),
    )];
    let blend_weight = cols
        .iter()
        .find_map(|c| blend_of(c))
        .map(|b| b.blend_motion);
    if let Some(w) = blend_weight {
        rows.push((
            format!("NFMP, blended-code motion loss (weight {w})"),
            cols.iter().map(|c| cell(blend_of(c), "NFMP")).collect(),
        ));
    }
    for m in cols[0].methods.iter().skip(1) {
        rows.push((
            m.method.clone(),
            cols.iter().map(|c| cell(Some(c), &m.method)).collect(),
        ));
        if m.method == RETRIEVAL && blend_weight.is_some() {
            rows.push((
                format!("{RETRIEVAL}, on the blended-loss model"),
                cols.iter().map(|c| cell(blend_of(c), RETRIEVAL)).collect(),
            ));
        }
    }
    if cols.iter().all(|c| c.nearest_by_parameters.is_some()) {
        rows.push((
            NEAREST_BY_PARAMETERS.into(),
            cols.iter()
                .map(|c| {
                    c.nearest_by_parameters.as_ref().map_or("—".into(), |v| {
                        format!("{:.2} ({:.2})", v[last].mean_deg, v[last].worst_deg)
                    })
                })
                .collect(),
        ));
    }
    for (label, cells) in rows {
        let _ = writeln!(s, "| {label} | {} |", cells.join(" | "));
    }
    // Which NFMP model is below every other method of its column.
    let verdicts: Vec<String> = cols
        .iter()
        .map(|c| {
            let nfmp = [Some(*c), blend_of(c)]
                .into_iter()
                .flatten()
                .map(|sub| (sub.methods[0].splits[last].mean_deg, sub.subset.as_str()))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let best_other = c.methods[1..]
                .iter()
                .filter(|m| !is_nfmp(&m.method))
                .map(|m| (m.splits[last].mean_deg, m.method.as_str()))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            match (nfmp, best_other) {
                (Some((nf, which)), Some((b, name))) => format!(
                    "{} demos: best NFMP {nf:.2}° (`{which}`) against {b:.2}° ({name}), {}",
                    c.n_train,
                    if nf < b {
                        "NFMP better"
                    } else {
                        "NFMP not better"
                    }
                ),
                _ => format!("{} demos: no comparison", c.n_train),
            }
        })
        .collect();
    let _ = writeln!(s, "\n{}.", verdicts.join("; "));
    let _ = writeln!(
        s,
        "\nTraining demonstrations: {}.",
        cols.iter()
            .map(|c| format!("{} `{}`", c.subset, c.train_demos.join(" ")))
            .collect::<Vec<_>>()
            .join("; ")
    );
    Some(s)
}

/// The report's section on the error against the number of training demonstrations (issue 15
/// item 5); nothing where no task has few-demonstration subsets.
fn data_efficiency_section(s: &mut String, tasks: &[TaskResult], seed: u64) {
    let tables: Vec<String> = tasks.iter().filter_map(data_efficiency_table).collect();
    if tables.is_empty() {
        return;
    }
    let _ = writeln!(s, "## Data efficiency (issue 15 item 5)\n");
    let _ = writeln!(
        s,
        "Mean joint error (worst scene) in degrees on each task's largest unseen split against the number of training demonstrations, seed {seed}: every method trained on the corner scenes of the training grid, on a middle subset and on the whole grid. The middle subset holds ⌊√(corners · all)⌋ scenes (6 of 9, 14 of 27): the corners, then the scenes nearest the grid's centre (squared distance in grid steps), ties broken by a generator seeded from the run's seed (`Task::curve_order`); the subsets are nested. Each subset's models draw from a generator of their own, so the rows of the subsets above are the same with or without the others. The second NFMP row is one more NFMP model per few-demonstration subset trained with the blended-code motion loss (crate README, deviation 3; off in every other model of this report); retrieval depends on the model's renderings, so it is given for both models. The oracle row is the training trajectory whose hidden task parameters (scaled by their ranges) are nearest the scene's, the first of equidistant ones: retrieval with a perfect scene fit; it is in no verdict. These rows are not in the claim and retrieval tables above, which keep their subsets. Per-subset tables with every split are in the task sections.\n"
    );
    for t in tables {
        let _ = writeln!(s, "{t}");
    }
}

/// The report in Markdown, and its one-line summary.
fn markdown(
    ctx: &Reproduction,
    cfg: &ModeConfig,
    config_label: &str,
    tasks: &[TaskResult],
    commit: &str,
    seconds: f64,
) -> (String, String) {
    let mut s = String::new();
    header_and_configuration(&mut s, ctx, cfg, config_label, commit, seconds);
    let mut claim_rows = Vec::new();
    let mut retrieval_rows = Vec::new();
    for t in tasks {
        let _ = writeln!(
            s,
            "## {} (hidden parameters: {})\n",
            t.task,
            t.parameters.join(", ")
        );
        for sub in &t.subsets {
            subset_table(&mut s, cfg, sub);
            let mut new_rows = Vec::new();
            let rows = if sub.in_claims {
                &mut retrieval_rows
            } else {
                &mut new_rows
            };
            subset_notes(&mut s, &t.task, sub, rows);
            if !sub.in_claims {
                continue;
            }
            // Claim: NFMP better than every baseline on the unseen splits.
            for k in 1..sub.methods[0].splits.len() {
                let nf = sub.methods[0].splits[k].mean_deg;
                let best_base = sub.methods[1..]
                    .iter()
                    .filter(|m| !is_nfmp(&m.method))
                    .map(|m| (m.splits[k].mean_deg, m.method.as_str()))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((b, name)) = best_base {
                    claim_rows.push(format!(
                        "| {} | {} | {} | {:.2} | {:.2} ({}) | {} |",
                        t.task,
                        sub.subset,
                        sub.methods[0].splits[k].split,
                        nf,
                        b,
                        name,
                        if nf < b { "yes" } else { "no" }
                    ));
                }
            }
        }
        let _ = writeln!(
            s,
            "Linearity of the generated trajectories in the task parameters (least-squares affine map from the parameters to all steps × joints values of a trajectory, fitted and scored on each split itself): {}. TP-ProMP is an affine map of this kind, so the closer R² is to 1, the more the benchmark favours it.\n",
            t.linearity
                .iter()
                .map(|l| format!(
                    "{} R² = {:.4} (fit error {:.2}°)",
                    l.split, l.r2, l.fit_error_deg
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            s,
            "Figures (each plot's data is the CSV of the same name):\n\n- scenes of the first unseen split, ground truth over NFMP's reconstruction from the fitted convex code: ![{0} scenes]({0}_scenes.svg)\n- one panel per joint for scene 5 of that split, truth and every method: ![{0} trajectories]({0}_trajectories.svg) ([data]({0}_trajectories.csv))\n- per-scene error on the largest split, every method but retrieval: ![{0} errors]({0}_errors.svg) ([data]({0}_errors.csv))\n- NFMP's blending weights, one row per scene of the first unseen split, one column per training demonstration: ![{0} weights]({0}_weights.svg) ([data]({0}_weights.csv))\n",
            t.task
        );
    }
    let _ = writeln!(
        s,
        "## The claim: NFMP better than every baseline on unseen scenes\n"
    );
    let _ = writeln!(
        s,
        "| task | trained on | split | NFMP mean ° | best baseline mean ° | NFMP better |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|");
    for r in &claim_rows {
        let _ = writeln!(s, "{r}");
    }
    let holds = claim_rows.iter().filter(|r| r.ends_with("yes |")).count();
    let _ = writeln!(
        s,
        "\nIn this run NFMP is better than every baseline in {holds} of {} unseen-split comparisons.\n",
        claim_rows.len()
    );
    let beats = retrieval_section(&mut s, &retrieval_rows);
    distractor_section(&mut s, tasks);
    data_efficiency_section(&mut s, tasks, ctx.seed);
    let _ = writeln!(s, "## Reference points\n");
    let _ = writeln!(
        s,
        "The official pretrained NFMP reported 0.88° / 2.42° / 2.37° (Sim 1: 3×3 / 4×4 / 5×5) and 0.99° / 2.26° / 2.39° (Sim 2: 3×3×3 / 4×4×4 / 5×5×5) on its own simulator's data (UR10, 6 joints, 256×256 images, full training). Our data (Franka Panda, 7 joints, our renderer) differ, so these are indicative only."
    );
    let summary = format!(
        "{holds}/{} unseen-split comparisons NFMP < best baseline; {beats}/{} NFMP < retrieval",
        claim_rows.len(),
        retrieval_rows.len()
    );
    (s, summary)
}

#[cfg(test)]
mod tests {

    /// The previous code of `mode_config`, written out once as an independent record of the
    /// values the preset files must hold (`middle_subsets` and `few_blend_motion`: the
    /// data-efficiency subsets of issue 15 item 5, new keys of 24 Dec).
    // long-function: every value of the three presets written out once, one field a line.
    fn previous_mode_config(size: Size) -> ModeConfig {
        let official_infer = InferConfig {
            steps: 200,
            lr: 0.1,
            pixels_per_scene: 8192,
            c2f_scale: 5.0,
            batch: 40,
            out_steps: 0,
            start_logit: 0.0,
            start_pairs: false,
            start_pixels: 0,
            finish_steps: 0,
            finish_pixels: 0,
            variance_sampling: 0.0,
            variance_unbiased: false,
            restarts: 0,
            free_code: false,
            free_code_lr: 1e-3,
            crossfade_blur: 0.0,
            crossfade_refine: false,
        };
        let official = TrainConfig {
            hidden: 256,
            latent_dim: 128,
            hyper_hidden: 64,
            scene_field: Default::default(),
            epochs: 1500,
            batch_size: 0,
            pixels_per_scene: 8192,
            steps_per_demo: 100,
            lr_networks: 1e-3,
            lr_embeddings: 1e-4,
            loss: nfmp::LossWeights {
                scene: 3e4,
                motion: 1e5,
                deformation: 0.1,
                code: 1e6,
            },
            c2f_scale: 1.0,
            validate_every: 20,
            validate_after: 1000,
            validation: official_infer.clone(),
            joint_offset: true,
            blend_motion: 0.0,
            variance_sampling: 0.0,
            variance_unbiased: false,
            deform_anchor: 0.0,
        };
        let quick_infer = InferConfig {
            pixels_per_scene: 1024,
            batch: 32,
            start_logit: 4.0,
            ..official_infer.clone()
        };
        let quick_train = |epochs: usize| TrainConfig {
            hidden: 64,
            epochs,
            pixels_per_scene: 1024,
            c2f_scale: 1500.0 / epochs as f64,
            validate_every: (epochs / 4).max(1),
            validate_after: epochs / 2,
            validation: quick_infer.clone(),
            ..official.clone()
        };
        let promp = ProMpConfig {
            basis: 20,
            weight_ridge: 1e-6,
            regression_ridge: 1e-6,
        };
        match size {
            Size::Smoke => {
                let infer = InferConfig {
                    steps: 20,
                    c2f_scale: 1000.0 / 20.0,
                    pixels_per_scene: 128,
                    ..quick_infer.clone()
                };
                let nfmp = TrainConfig {
                    hidden: 32,
                    latent_dim: 32,
                    hyper_hidden: 32,
                    pixels_per_scene: 128,
                    validate_every: 0,
                    validate_after: 40,
                    validation: infer.clone(),
                    ..quick_train(40)
                };
                ModeConfig {
                    image_size: 16,
                    nfmp,
                    infer: with_crossfade(infer),
                    cnmp_iterations: 60,
                    cnn_cnmp_iterations: 40,
                    cnn_image_size: 16,
                    corner_subsets: false,
                    middle_subsets: false,
                    few_blend_motion: 0.0,
                    promp,
                    user_folder_nfmp: None,
                }
            }
            Size::Quick => {
                let infer = InferConfig {
                    steps: 100,
                    c2f_scale: 1000.0 / 100.0,
                    pixels_per_scene: 256,
                    batch: 64,
                    ..quick_infer.clone()
                };
                let nfmp = TrainConfig {
                    pixels_per_scene: 256,
                    validate_every: 100,
                    validate_after: 300,
                    validation: infer.clone(),
                    ..quick_train(600)
                };
                let user_folder_nfmp = previous_user_folder_nfmp(&nfmp, &infer);
                ModeConfig {
                    image_size: 64,
                    nfmp,
                    infer: with_crossfade(infer),
                    cnmp_iterations: 1500,
                    cnn_cnmp_iterations: 400,
                    cnn_image_size: 16,
                    corner_subsets: true,
                    middle_subsets: true,
                    few_blend_motion: 1.0,
                    promp,
                    user_folder_nfmp: Some(user_folder_nfmp),
                }
            }
            Size::Full => {
                let infer = InferConfig {
                    start_logit: 4.0,
                    ..official_infer.clone()
                };
                ModeConfig {
                    image_size: 128,
                    nfmp: TrainConfig {
                        validation: fast_validation(&official_infer),
                        ..official.clone()
                    },
                    infer: with_crossfade(infer),
                    cnmp_iterations: 20000,
                    cnn_cnmp_iterations: 20000,
                    cnn_image_size: 128,
                    corner_subsets: true,
                    middle_subsets: true,
                    few_blend_motion: 1.0,
                    promp,
                    user_folder_nfmp: None,
                }
            }
        }
    }

    /// Issue 20: the quick preset's user-style folder trains 1500 epochs on 1024 pixels, its
    /// validation with every band on from the second step.
    fn previous_user_folder_nfmp(nfmp: &TrainConfig, infer: &InferConfig) -> TrainConfig {
        TrainConfig {
            epochs: 1500,
            pixels_per_scene: 1024,
            c2f_scale: 1.0,
            validate_every: 250,
            validate_after: 750,
            validation: InferConfig {
                c2f_scale: 1000.0,
                ..infer.clone()
            },
            ..nfmp.clone()
        }
    }

    /// Issue 20: every mode's inference takes the cross-fade fit at 1/16 of the image width
    /// (the validation during training keeps the photometric fit).
    fn with_crossfade(infer: InferConfig) -> InferConfig {
        InferConfig {
            crossfade_blur: 1.0 / 16.0,
            ..infer
        }
    }

    /// The full preset's validation: the fast inference's values (issue 16), written out.
    fn fast_validation(official: &InferConfig) -> InferConfig {
        InferConfig {
            steps: 60,
            pixels_per_scene: 512,
            c2f_scale: 16.667,
            finish_steps: 3,
            finish_pixels: 4096,
            ..official.clone()
        }
    }

    #[test]
    fn mode_presets_are_the_previous_values() {
        for size in [Size::Smoke, Size::Quick, Size::Full] {
            let parsed: ModeConfig = toml::from_str(mode_text(size))
                .unwrap_or_else(|e| panic!("nfmp preset {size:?}: {e}"));
            assert_eq!(parsed, previous_mode_config(size), "{size:?}");
        }
        assert_eq!(
            ProMpConfig::default(),
            previous_mode_config(Size::Smoke).promp
        );
    }

    #[test]
    fn train_quick_preset_is_the_previous_values() {
        let q = previous_mode_config(Size::Smoke).infer;
        let infer = InferConfig {
            steps: 200,
            c2f_scale: 5.0,
            pixels_per_scene: 1024,
            ..q
        };
        assert_eq!(crate::nfmp::quick_infer_config(), infer);
        for epochs in [40, 600, 1000] {
            let t = crate::nfmp::quick_train_config(epochs);
            assert_eq!(t.epochs, epochs);
            assert_eq!(t.c2f_scale, 1500.0 / epochs as f64);
            assert_eq!(t.validate_every, epochs / 4);
            assert_eq!(t.validate_after, epochs / 2);
            assert_eq!(
                (t.hidden, t.latent_dim, t.pixels_per_scene),
                (64, 128, 1024)
            );
            // The validation keeps the photometric fit; the query takes the cross-fade fit.
            assert_eq!(
                t.validation,
                InferConfig {
                    crossfade_blur: 0.0,
                    ..infer.clone()
                }
            );
        }
    }

    /// A subset result with one method row per `(method, mean)`, one split `s` of one scene.
    fn subset(name: &str, n_train: usize, blend_motion: f64, rows: &[(&str, f64)]) -> SubsetResult {
        SubsetResult {
            subset: name.into(),
            n_train,
            train_demos: (0..n_train).map(|i| format!("d{i}")).collect(),
            methods: rows
                .iter()
                .map(|&(method, mean)| MethodResult {
                    method: method.into(),
                    train_seconds: 0.0,
                    eval_seconds: 0.0,
                    splits: vec![SplitResult {
                        split: "s".into(),
                        mean_deg: mean,
                        worst_deg: 2.0 * mean,
                        worst_scene: "x".into(),
                        per_scene_deg: vec![mean],
                    }],
                })
                .collect(),
            nfmp_validations: Vec::new(),
            nfmp_best_epoch: 0,
            nfmp_final_losses: None,
            nfmp_mean_max_weight: vec![1.0],
            model_dir: String::new(),
            blend_motion,
            in_claims: false,
            nearest_by_parameters: Some(vec![SplitResult {
                split: "s".into(),
                mean_deg: 0.5 * n_train as f64,
                worst_deg: n_train as f64,
                worst_scene: "x".into(),
                per_scene_deg: Vec::new(),
            }]),
        }
    }

    #[test]
    fn the_data_efficiency_table_orders_the_subsets_and_pairs_each_with_its_blend_model() {
        let base = |nf: f64, rt: f64, tp: f64| {
            vec![
                ("NFMP", nf),
                (RETRIEVAL, rt),
                ("TP-ProMP (task parameters)", tp),
            ]
        };
        let t = TaskResult {
            task: "t".into(),
            parameters: Vec::new(),
            ranges_m: Vec::new(),
            generation_seconds: 0.0,
            subsets: vec![
                subset("all", 9, 0.0, &base(1.0, 2.0, 3.0)),
                subset("corners", 4, 0.0, &base(9.0, 8.0, 5.0)),
                subset("middle", 6, 0.0, &base(7.0, 6.0, 4.0)),
                subset("corners_blend", 4, 1.0, &[("NFMP", 4.5), (RETRIEVAL, 7.5)]),
                subset("middle_blend", 6, 1.0, &[("NFMP", 4.25), (RETRIEVAL, 6.5)]),
            ],
            nfmp_weights_first_unseen_split: Vec::new(),
            linearity: Vec::new(),
            distractors: None,
        };
        let table = data_efficiency_table(&t).unwrap();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(
            lines[0],
            "| t (s) | 4 demos (corners) | 6 demos (middle) | 9 demos (all) |"
        );
        assert_eq!(
            lines[2],
            "| NFMP | 9.00 (18.00) | 7.00 (14.00) | 1.00 (2.00) |"
        );
        assert_eq!(
            lines[3],
            "| NFMP, blended-code motion loss (weight 1) | 4.50 (9.00) | 4.25 (8.50) | — |"
        );
        assert_eq!(
            lines[4],
            format!("| {RETRIEVAL} | 8.00 (16.00) | 6.00 (12.00) | 2.00 (4.00) |")
        );
        assert_eq!(
            lines[5],
            format!("| {RETRIEVAL}, on the blended-loss model | 7.50 (15.00) | 6.50 (13.00) | — |")
        );
        assert_eq!(
            lines[6],
            "| TP-ProMP (task parameters) | 5.00 (10.00) | 4.00 (8.00) | 3.00 (6.00) |"
        );
        assert_eq!(
            lines[7],
            format!("| {NEAREST_BY_PARAMETERS} | 2.00 (4.00) | 3.00 (6.00) | 4.50 (9.00) |")
        );
        // The best NFMP model of each column against the best other method of that column.
        assert!(table.contains("4 demos: best NFMP 4.50° (`corners_blend`) against 5.00° (TP-ProMP (task parameters)), NFMP better"), "{table}");
        assert!(table.contains("6 demos: best NFMP 4.25° (`middle_blend`) against 4.00° (TP-ProMP (task parameters)), NFMP not better"), "{table}");
        assert!(
            table.contains("9 demos: best NFMP 1.00° (`all`) against 2.00°"),
            "{table}"
        );
        // Without few-demonstration subsets there is no table.
        let only_all = TaskResult {
            subsets: vec![subset("all", 9, 0.0, &base(1.0, 2.0, 3.0))],
            ..t
        };
        assert!(data_efficiency_table(&only_all).is_none());
    }

    #[test]
    fn the_quick_preset_adds_the_curve_subsets_after_the_existing_ones() {
        let generator = Generator::new().unwrap();
        let quick = mode_config(Size::Quick);
        // The plans read only the training split's size, the corners and the middle subset.
        let mut cfg = quick.clone();
        cfg.image_size = 8;
        let bench = Bench::task(Task::BetweenWalls, &cfg, &generator, 0).unwrap();
        let plans = subset_plans(&bench, &quick);
        let names: Vec<&str> = plans.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            ["all", "corners", "middle", "corners_blend", "middle_blend"]
        );
        let sizes: Vec<usize> = plans.iter().map(|p| p.idx.len()).collect();
        assert_eq!(sizes, [27, 8, 14, 8, 14]);
        let flags: Vec<(f64, bool, bool)> = plans
            .iter()
            .map(|p| (p.blend_motion, p.baselines, p.in_claims))
            .collect();
        assert_eq!(
            flags,
            [
                (0.0, true, true),
                (0.0, true, true),
                (0.0, true, false),
                (1.0, false, false),
                (1.0, false, false)
            ]
        );
        assert_eq!(plans[1].idx, Task::BetweenWalls.corner_indices(3));
        assert_eq!(plans[2].idx, plans[4].idx);
        // The smoke preset trains the whole grid only; the around-obstacle task no subsets.
        let smoke = mode_config(Size::Smoke);
        let bench = Bench::task(Task::ReachIntoHole, &smoke, &generator, 0).unwrap();
        assert_eq!(subset_plans(&bench, &smoke).len(), 1);
        let bench = Bench::task(Task::AroundObstacle, &cfg, &generator, 0).unwrap();
        assert_eq!(subset_plans(&bench, &quick).len(), 1);
    }

    #[test]
    fn mode_presets_refuse_unknown_keys() {
        let text = mode_text(Size::Smoke).replacen("[infer]\n", "[infer]\nstep = 2\n", 1);
        let e = toml::from_str::<ModeConfig>(&text).unwrap_err().to_string();
        assert!(e.contains("step"), "{e}");
    }
    use super::*;

    /// A split of 2-parameter demonstrations with q_j(t) = f(p, t, j) on a 3 × 3 grid.
    fn split(f: impl Fn(&[f64], f64, usize) -> f64) -> Split {
        let mut demos = Vec::new();
        for a in 0..3 {
            for b in 0..3 {
                let p = vec![a as f64 * 0.1, b as f64 * 0.2 - 0.2];
                let t: Vec<f64> = (0..5).map(|i| i as f64 / 4.0).collect();
                let q: Vec<f64> = t
                    .iter()
                    .flat_map(|&t| (0..2).map(|j| f(&p, t, j)).collect::<Vec<_>>())
                    .collect();
                demos.push(Demonstration {
                    name: format!("d{a}{b}"),
                    scene: nfmp::SceneImage::new(1, 1, vec![0, 0, 0]).unwrap(),
                    trajectory: nfmp::Trajectory::new(t, q, 2).unwrap(),
                    task_params: Some(p),
                });
            }
        }
        Split {
            name: "s".into(),
            n: 3,
            demos,
        }
    }

    #[test]
    fn affine_family_is_explained_exactly() {
        let l = linearity(&split(|p, t, j| {
            0.3 + (1.0 + j as f64) * p[0] * t - 2.0 * p[1] + t * t
        }))
        .unwrap();
        assert!((l.r2 - 1.0).abs() < 1e-12, "{l:?}");
        assert!(l.fit_error_deg < 1e-9, "{l:?}");
    }

    #[test]
    fn the_new_benchmarks_are_less_affine_than_reach_into_hole() {
        // Issue 15 item 6: R² of the affine fit on the training grids (scenes at 8×8: only
        // the trajectories matter here). Printed, so the report's values can be compared.
        let g = Generator::new().unwrap();
        let r2 = |t: Task| linearity(&g.task(t, 8).unwrap()[0]).unwrap().r2;
        let (rih, obs) = (r2(Task::ReachIntoHole), r2(Task::AroundObstacle));
        let user = linearity(&Split {
            name: "train_3x3".into(),
            n: 3,
            demos: crate::nfmp::user_folder::demos(3),
        })
        .unwrap()
        .r2;
        eprintln!("R²: reach-into-hole {rih:.4}, around-obstacle {obs:.4}, user folder {user:.4}");
        assert!(rih > 0.95, "{rih}");
        assert!(obs < 0.9, "{obs}");
        assert!(user < 0.9, "{user}");
    }

    #[test]
    fn the_oracle_takes_the_nearest_corner_by_parameters_and_the_first_of_ties() {
        let grid = split(|p, t, j| p[0] + 3.0 * p[1] * t + 0.1 * j as f64);
        // Training set: the four corners, in grid order (d00, d02, d20, d22).
        let train: Vec<Demonstration> = [0, 2, 6, 8]
            .iter()
            .map(|&i| grid.demos[i].clone())
            .collect();
        // Both parameters take three equally spaced values, so by hand, per axis the nearest
        // corner value is the lower one for grid index 0 and for the tie at index 1, the upper
        // one for index 2; and corner (r, c) is train[(r / 2) * 2 + c / 2].
        let ranges = [(0.0, 0.2), (-0.2, 0.2)];
        let got = nearest_by_parameters(&train, std::slice::from_ref(&grid), &ranges).unwrap();
        for a in 0..3 {
            for b in 0..3 {
                let corner = |i: usize| if i == 2 { 1 } else { 0 };
                let expected = &train[corner(a) * 2 + corner(b)];
                let truth = &grid.demos[a * 3 + b];
                let want =
                    nfmp::mean_joint_error_deg(&expected.trajectory, &truth.trajectory).unwrap();
                assert_eq!(got[0].per_scene_deg[a * 3 + b], want, "scene {a}{b}");
            }
        }
        assert_eq!(got[0].per_scene_deg[0], 0.0);
        assert!(got[0].per_scene_deg[4] > 0.0, "the centre is not a corner");
        // Without task parameters there is no oracle.
        let mut bare = train.clone();
        bare[1].task_params = None;
        assert!(nearest_by_parameters(&bare, std::slice::from_ref(&grid), &ranges).is_err());
    }

    #[test]
    fn quadratic_family_is_not() {
        // q = p0² with p0 ∈ {0, 0.1, 0.2} (each three times): by hand, the centred values are
        // (−5, −2, 7)/3·0.01 (sum of squares 78/9·1e-4) and the best line leaves (1, −2, 1)/3·0.01
        // (6/9·1e-4), so R² = 1 − 6/78 = 12/13.
        let l = linearity(&split(|p, _, _| p[0] * p[0])).unwrap();
        assert!((l.r2 - 12.0 / 13.0).abs() < 1e-9, "{l:?}");
    }
}
