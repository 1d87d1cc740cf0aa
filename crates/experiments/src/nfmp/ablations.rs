//! `cargo xtask reproduce-paper nfmp-ablations`: the two ablations of thesis chapter 4 on the
//! image benchmarks (issue 15 item 4). Every number in the report comes from the run that
//! writes it.
//!
//! - **Fig. 4.2, what the deformation field buys** (thesis §4.1): the thesis reconstructs
//!   training and unseen scenes with (b) a neural field with low-frequency positional
//!   encoding and no deformation field, (c) the same with high-frequency encoding, and (d) the
//!   NFMP scene field, a high-frequency template warped by a low-frequency deformation. Here
//!   (b) and (c) are `nfmp::SceneField::DirectLow` and `DirectHigh`: a scene field whose
//!   weights the hypernetwork generates from the code, with the deformation's L₂ = 2 or the
//!   template's L = 8 bands, and no template (a template alone, not conditioned on the code,
//!   would render one scene for every code). Each variant is trained on the training grid
//!   with the same settings and seed, inferred on every unseen grid by the same convex fit,
//!   and scored by the joint error and by the PSNR of the scene rendered from the fitted code.
//! - **Fig. 4.3, convex-hull codes against free codes** (thesis §4.2, Eq. 4.2): the default
//!   model's inference with the official convex weights against a free, unconstrained code
//!   fitted on the same scene loss from the same start (`nfmp::InferConfig::free_code`), at
//!   each Adam rate of the preset; with the free code's distance from the convex hull of the
//!   training codes.

use std::fmt::Write as _;
use std::time::Instant;

use candle_core::{Device, Tensor};
use nfmp::{Demonstration, InferConfig, NfmpModel, SceneField, SceneImage, TrainConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::generate::{Generator, Split};
use super::plot;
use super::tasks::Task;
use crate::error::Context;
use crate::figure::{BarChart, FigureFile, Picture, PictureGrid, PictureRow, RgbImage};
use crate::{Outcome, Progress, Reproduction, Size};
use nf_io::write_atomic;

/// Everything a size changes (one file `presets/nfmp-ablations-<size>.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationConfig {
    /// Scene image size (square).
    pub image_size: usize,
    /// The benchmarks, in report order, each with the unseen grids it is scored on.
    pub tasks: Vec<TaskChoice>,
    /// Adam learning rates of the free codes at inference, one row each.
    pub free_code_lrs: Vec<f64>,
    /// NFMP training (every variant; the scene field is set per variant).
    pub nfmp: TrainConfig,
    /// NFMP inference on the unseen scenes (the convex fit; the free codes change only
    /// `free_code` and `free_code_lr`).
    pub infer: InferConfig,
}

/// One benchmark of the ablations and the unseen grids it is scored on.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskChoice {
    /// [`Task::name`].
    pub name: String,
    /// Points per axis of each unseen grid scored (4, 5; the training grid is 3). Fig. 4.2's
    /// scenes always come from the largest grid, fitted alone when it is not scored.
    pub unseen_grids: Vec<usize>,
}

/// The TOML text of the preset of each size, `presets/nfmp-ablations-{smoke,quick,full}.toml`.
pub fn ablation_text(size: Size) -> &'static str {
    match size {
        Size::Smoke => include_str!("../../presets/nfmp-ablations-smoke.toml"),
        Size::Quick => include_str!("../../presets/nfmp-ablations-quick.toml"),
        Size::Full => include_str!("../../presets/nfmp-ablations-full.toml"),
    }
}

/// The repository path of the preset file of each size.
pub fn ablation_file(size: Size) -> String {
    let name = match size {
        Size::Smoke => "smoke",
        Size::Quick => "quick",
        Size::Full => "full",
    };
    format!("crates/experiments/presets/nfmp-ablations-{name}.toml")
}

/// The configuration of each size, parsed from its embedded preset file.
pub fn ablation_config(size: Size) -> AblationConfig {
    // The shipped files are checked by the tests below; a failure is a build error.
    toml::from_str(ablation_text(size))
        .unwrap_or_else(|e| panic!("the shipped ablation preset for {size:?} does not parse: {e}"))
}

/// What each variant is called in the report (the thesis's row of Fig. 4.2 in parentheses).
fn variant_label(field: SceneField) -> &'static str {
    match field {
        SceneField::TemplateDeformation => "NFMP: template + deformation (d)",
        SceneField::DirectLow => "no deformation, low frequency L=2 (b)",
        SceneField::DirectHigh => "no deformation, high frequency L=8 (c)",
    }
}

/// Errors and scene reconstructions of one way of inferring on one split.
#[derive(Clone, Debug, Serialize)]
struct SplitScore {
    split: String,
    mean_deg: f64,
    worst_deg: f64,
    per_scene_deg: Vec<f64>,
    /// Mean over the split's scenes of the PSNR (dB, images in [0, 1]) of the scene rendered
    /// from the fitted code against the scene.
    mean_psnr_db: f64,
    /// Free codes only: per scene, the distance of the fitted code from the convex hull of the
    /// training codes, in units of the training codes' mean nearest-neighbour distance.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    hull_distance: Vec<f64>,
    seconds: f64,
}

/// One trained variant of the scene field.
#[derive(Clone, Debug, Serialize)]
struct VariantResult {
    scene_field: SceneField,
    label: String,
    /// Training time (s); `None` when the model was kept from an earlier run.
    train_seconds: Option<f64>,
    best_epoch: Option<usize>,
    /// Mean PSNR (dB) of each training code's rendering against its own training scene.
    training_psnr_db: f64,
    /// The unseen splits, convex inference.
    splits: Vec<SplitScore>,
    model_dir: String,
}

/// One row of the Fig. 4.3 comparison (the default model).
#[derive(Clone, Debug, Serialize)]
struct CodeResult {
    /// "convex" or "free, lr …".
    inference: String,
    free_code_lr: Option<f64>,
    splits: Vec<SplitScore>,
}

/// One code on the line through two training codes, z = (1 − w)·z_a + w·z_b.
#[derive(Clone, Debug, Serialize)]
struct LinePoint {
    w: f64,
    /// Distance of z from the convex hull of the training codes (units of their mean
    /// nearest-neighbour distance; 0 for 0 ≤ w ≤ 1).
    hull_distance: f64,
    /// Joint error (°) of M_z against the same blend of the two demonstrations' trajectories,
    /// (1 − w)·q_a + w·q_b (extrapolated outside [0, 1]).
    motion_vs_blend_deg: f64,
}

/// The blends of the line figure.
const LINE_WEIGHTS: [f64; 7] = [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0];

#[derive(Clone, Debug, Serialize)]
struct TaskAblation {
    task: String,
    n_train: usize,
    /// The grid of Fig. 4.2's scenes, and whether it is also scored.
    figure_split: String,
    figure_split_scored: bool,
    /// The default model's codes on the line through the first two training codes.
    latent_line: Vec<LinePoint>,
    variants: Vec<VariantResult>,
    codes: Vec<CodeResult>,
}

/// The fitted codes of one inference over one split, as rows.
struct Fitted {
    codes: Vec<Vec<f32>>,
    trajectories: Vec<nfmp::Trajectory>,
}

/// PSNR (dB) of `a` against `b`, both 8-bit RGB of one size, in [0, 1] units.
fn psnr_db(a: &SceneImage, b: &SceneImage) -> f64 {
    let (a, b) = (a.rgb(), b.rgb());
    let mse = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| ((x as f64 - y as f64) / 255.0).powi(2))
        .sum::<f64>()
        / a.len().max(1) as f64;
    10.0 * (1.0 / mse.max(1e-12)).log10()
}

/// Distance of `z` from the convex hull of `points` (Frank–Wolfe on the simplex weights, with
/// the exact line search of a quadratic; `iterations` steps, the duality gap bounding the
/// error of the squared distance).
pub fn hull_distance(z: &[f64], points: &[Vec<f64>], iterations: usize) -> f64 {
    let n = points.len();
    if n == 0 {
        return f64::NAN;
    }
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    // Start at the nearest point.
    let d2 = |p: &[f64]| p.iter().zip(z).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
    let first = (0..n)
        .min_by(|&a, &b| d2(&points[a]).total_cmp(&d2(&points[b])))
        .unwrap_or(0);
    let mut x = points[first].clone();
    for _ in 0..iterations {
        // Gradient of ½‖x − z‖² is g = x − z; the vertex minimising ⟨g, p⟩.
        let g: Vec<f64> = x.iter().zip(z).map(|(a, b)| a - b).collect();
        let s = (0..n)
            .min_by(|&a, &b| dot(&g, &points[a]).total_cmp(&dot(&g, &points[b])))
            .unwrap_or(0);
        let d: Vec<f64> = points[s].iter().zip(&x).map(|(a, b)| a - b).collect();
        let dd = dot(&d, &d);
        let gap = -dot(&g, &d);
        if dd == 0.0 || gap <= 1e-15 {
            break;
        }
        let step = (gap / dd).clamp(0.0, 1.0);
        for (xi, di) in x.iter_mut().zip(&d) {
            *xi += step * di;
        }
    }
    d2(&x).sqrt()
}

/// Mean over the training codes of the distance to the nearest other one.
fn mean_nearest_spacing(points: &[Vec<f64>]) -> f64 {
    let dist = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let n = points.len();
    if n < 2 {
        return 1.0;
    }
    (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| j != i)
                .map(|j| dist(&points[i], &points[j]))
                .fold(f64::INFINITY, f64::min)
        })
        .sum::<f64>()
        / n as f64
}

fn rows_f64(rows: &[Vec<f32>]) -> Vec<Vec<f64>> {
    rows.iter()
        .map(|r| r.iter().map(|&v| v as f64).collect())
        .collect()
}

fn render(model: &NfmpModel, code: &[f32], dev: &Device) -> crate::Result<SceneImage> {
    let z = Tensor::from_vec(code.to_vec(), (1, code.len()), dev)?;
    Ok(nfmp::render_scene(model, &z)?)
}

/// Trains `cfg` on `train` into `dir`, or keeps the model there if it was trained with the same
/// configuration and seed (a rerun resumes); a model of another configuration there is moved
/// aside (never deleted). Returns the model and, when trained, its report and time.
fn train_or_keep(
    train: &[Demonstration],
    cfg: &TrainConfig,
    seed: u64,
    dev: &Device,
    dir: &std::path::Path,
    label: &str,
    progress: Progress,
) -> crate::Result<(NfmpModel, Option<(nfmp::TrainReport, f64)>)> {
    match nfmp::open_for_training(dir, cfg, seed, false, dev) {
        Ok(nfmp::NfmpStart::Finished(model)) => {
            progress(&format!(
                "  {label}: kept the model trained earlier in {}",
                dir.display()
            ));
            return Ok((*model, None));
        }
        Ok(nfmp::NfmpStart::Fresh { .. }) => {}
        Err(_) => {
            if let nfmp::NfmpStart::Fresh {
                moved_aside: Some(aside),
            } = nfmp::open_for_training(dir, cfg, seed, true, dev)?
            {
                progress(&format!(
                    "  {label}: moved the earlier model aside to {}",
                    aside.display()
                ));
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = Instant::now();
    let (mut model, report) = nfmp::train(train, cfg, &mut rng, dev, &mut |_| {})
        .with_context(|| format!("training nfmp on {label}"))?;
    let secs = t.elapsed().as_secs_f64();
    progress(&format!(
        "  {label}: trained in {secs:.1} s (kept epoch {})",
        report.best_epoch
    ));
    model.set_training(nfmp::TrainingRecord {
        config: cfg.clone(),
        seed,
    });
    model
        .save(dir)
        .with_context(|| format!("saving {}", dir.display()))?;
    Ok((model, Some((report, secs))))
}

/// Infers every scene of `split` with `cfg`, scores it, and returns the fitted codes.
fn infer_split(
    model: &NfmpModel,
    split: &Split,
    cfg: &InferConfig,
    seed: u64,
    hull: Option<(&[Vec<f64>], f64)>,
    dev: &Device,
) -> crate::Result<(SplitScore, Fitted)> {
    let t = Instant::now();
    let scenes: Vec<SceneImage> = split.demos.iter().map(|d| d.scene.clone()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let inf = nfmp::infer_many(model, &scenes, cfg, false, &mut rng)?;
    let mut errs = Vec::with_capacity(inf.len());
    let mut psnr = 0.0;
    let mut hull_distances = Vec::new();
    for (r, d) in inf.iter().zip(&split.demos) {
        errs.push(nfmp::mean_joint_error_deg(&r.trajectory, &d.trajectory)?);
        psnr += psnr_db(&render(model, &r.code, dev)?, &d.scene);
        if let Some((points, spacing)) = hull {
            let z: Vec<f64> = r.code.iter().map(|&v| v as f64).collect();
            hull_distances.push(hull_distance(&z, points, 2000) / spacing);
        }
    }
    let (mean, worst, _) = nfmp::summarise(&errs).unwrap_or((f64::NAN, f64::NAN, 0));
    let score = SplitScore {
        split: split.name.clone(),
        mean_deg: mean,
        worst_deg: worst,
        per_scene_deg: errs,
        mean_psnr_db: psnr / inf.len().max(1) as f64,
        hull_distance: hull_distances,
        seconds: t.elapsed().as_secs_f64(),
    };
    let fitted = Fitted {
        codes: inf.iter().map(|r| r.code.clone()).collect(),
        trajectories: inf.into_iter().map(|r| r.trajectory).collect(),
    };
    Ok((score, fitted))
}

/// Whether `d` is one of the training demonstrations (same task parameters).
fn is_training(d: &Demonstration, train: &[Demonstration]) -> bool {
    let p = d.task_params.as_deref().unwrap_or_default();
    train.iter().any(|t| {
        let q = t.task_params.as_deref().unwrap_or_default();
        p.len() == q.len() && p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-9)
    })
}

/// The scenes of the thesis-style rows: the middle line of the largest grid along its last
/// parameter (on it, every second scene is a training scene).
fn figure_line(split: &Split) -> Vec<usize> {
    let n = split.n.max(1);
    let lines = split.demos.len() / n;
    let start = (lines / 2) * n;
    (start..(start + n).min(split.demos.len())).collect()
}

/// Pictures of a thesis-style figure as one PNG: rows of equal-size images, each with a
/// border of its colour (green for training scenes, red for unseen, grey otherwise), upscaled
/// `scale` times.
fn composite_png(rows: &[Vec<(&SceneImage, [u8; 3])>], scale: usize) -> crate::Result<Vec<u8>> {
    let Some(first) = rows.iter().flatten().next() else {
        return Err(crate::Error::NothingToDraw {
            what: "scene composite",
        });
    };
    let (w, h) = (first.0.width * scale, first.0.height * scale);
    let b = 3; // border
    let gap = 4;
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let cw = w + 2 * b;
    let ch = h + 2 * b;
    let width = cols * cw + (cols + 1) * gap;
    let height = rows.len() * ch + (rows.len() + 1) * gap;
    let mut px = vec![255u8; width * height * 3];
    for (ri, row) in rows.iter().enumerate() {
        for (ci, (img, colour)) in row.iter().enumerate() {
            let x0 = gap + ci * (cw + gap);
            let y0 = gap + ri * (ch + gap);
            for y in 0..ch {
                for x in 0..cw {
                    let inner = x >= b && x < b + w && y >= b && y < b + h;
                    let c = if inner {
                        img.pixel((y - b) / scale, (x - b) / scale)
                    } else {
                        *colour
                    };
                    let o = ((y0 + y) * width + x0 + x) * 3;
                    px[o..o + 3].copy_from_slice(&c);
                }
            }
        }
    }
    RgbImage::new(width, height, px)?.to_png()
}

fn picture_row(caption: &str, images: &[(&SceneImage, String)]) -> crate::Result<PictureRow> {
    Ok(PictureRow {
        caption: caption.to_string(),
        pictures: images
            .iter()
            .map(|(s, name)| {
                let bytes = (0..s.height)
                    .flat_map(|r| (0..s.width).map(move |c| s.pixel(r, c)))
                    .flatten()
                    .collect();
                Ok(Picture {
                    caption: name.clone(),
                    image: RgbImage::new(s.width, s.height, bytes)?,
                })
            })
            .collect::<crate::Result<_>>()?,
    })
}

const GREEN: [u8; 3] = [40, 170, 60];
const RED: [u8; 3] = [210, 40, 40];
const GREY: [u8; 3] = [150, 150, 150];

/// A figure of scene rows: `<stem>.svg` (the grid, scaled to about 128 px per scene of
/// `split`) and `<stem>.png` (the same rows composited, each scene framed in its colour).
fn scene_grid(
    stem: &str,
    title: String,
    split: &Split,
    rows: Vec<PictureRow>,
    png_rows: &[Vec<(&SceneImage, [u8; 3])>],
    files: &mut Vec<FigureFile>,
) -> crate::Result<()> {
    let scale = (128 / split.demos[0].scene.width.max(1)).max(1);
    let grid = PictureGrid { title, scale, rows };
    files.extend(grid.files(stem)?);
    files.push(FigureFile {
        name: format!("{stem}.png"),
        bytes: composite_png(png_rows, scale)?,
    });
    Ok(())
}

/// Fig. 4.2 for one task: ground truth (training scenes green, unseen red) over each variant's
/// rendering of the code fitted to that scene (rows b, c, d).
fn fig_4_2(
    task: &str,
    split: &Split,
    train: &[Demonstration],
    models: &[(SceneField, &NfmpModel, &Fitted)],
    files: &mut Vec<FigureFile>,
    dev: &Device,
) -> crate::Result<()> {
    let pick = figure_line(split);
    let truth: Vec<(&SceneImage, String)> = pick
        .iter()
        .map(|&i| {
            let d = &split.demos[i];
            let kind = if is_training(d, train) {
                "train"
            } else {
                "unseen"
            };
            (&d.scene, format!("{} ({kind})", d.name))
        })
        .collect();
    let colours: Vec<[u8; 3]> = pick
        .iter()
        .map(|&i| {
            if is_training(&split.demos[i], train) {
                GREEN
            } else {
                RED
            }
        })
        .collect();
    // Rows b, c, d in the thesis's order.
    let order = [
        SceneField::DirectLow,
        SceneField::DirectHigh,
        SceneField::TemplateDeformation,
    ];
    let mut rendered: Vec<(SceneField, Vec<SceneImage>)> = Vec::new();
    for field in order {
        if let Some((_, model, fitted)) = models.iter().find(|(f, _, _)| *f == field) {
            let imgs = pick
                .iter()
                .map(|&i| render(model, &fitted.codes[i], dev))
                .collect::<crate::Result<Vec<_>>>()?;
            rendered.push((field, imgs));
        }
    }
    let mut rows = vec![picture_row(
        "a) ground truth (training scenes and unseen scenes of the grid)",
        &truth,
    )?];
    let mut png_rows = vec![truth.iter().map(|(s, _)| *s).zip(colours).collect()];
    for (field, imgs) in &rendered {
        let named: Vec<(&SceneImage, String)> = imgs
            .iter()
            .zip(&truth)
            .map(|(s, (_, n))| (s, n.clone()))
            .collect();
        rows.push(picture_row(
            &format!(
                "{}: rendered from the fitted convex code",
                variant_label(*field)
            ),
            &named,
        )?);
        png_rows.push(imgs.iter().map(|s| (s, GREY)).collect());
    }
    let title = format!(
        "{task}: Fig. 4.2, the deformation field (split {})",
        split.name
    );
    scene_grid(
        &format!("{task}_fig4_2_scenes"),
        title,
        split,
        rows,
        &png_rows,
        files,
    )?;
    Ok(())
}

/// Fig. 4.3 for one task: four unseen scenes, their ground truth over the renderings of the
/// convex code and of each free code; and the joints of the first of them.
fn fig_4_3(
    task: &str,
    split: &Split,
    train: &[Demonstration],
    model: &NfmpModel,
    fits: &[(String, &Fitted)],
    files: &mut Vec<FigureFile>,
    dev: &Device,
) -> crate::Result<()> {
    let unseen: Vec<usize> = (0..split.demos.len())
        .filter(|&i| !is_training(&split.demos[i], train))
        .collect();
    let step = (unseen.len() / 4).max(1);
    let pick: Vec<usize> = unseen.iter().copied().step_by(step).take(4).collect();
    if pick.is_empty() {
        return Ok(());
    }
    let truth: Vec<(&SceneImage, String)> = pick
        .iter()
        .map(|&i| (&split.demos[i].scene, split.demos[i].name.clone()))
        .collect();
    let mut rows = vec![picture_row("ground truth (unseen scenes)", &truth)?];
    let mut rendered = Vec::new();
    for (label, fitted) in fits {
        let imgs = pick
            .iter()
            .map(|&i| render(model, &fitted.codes[i], dev))
            .collect::<crate::Result<Vec<_>>>()?;
        rendered.push((label.clone(), imgs));
    }
    let mut png_rows = vec![truth.iter().map(|(s, _)| (*s, RED)).collect::<Vec<_>>()];
    for (label, imgs) in &rendered {
        let named: Vec<(&SceneImage, String)> = imgs
            .iter()
            .zip(&truth)
            .map(|(s, (_, n))| (s, n.clone()))
            .collect();
        rows.push(picture_row(
            &format!("{label}: rendered from the fitted code"),
            &named,
        )?);
        png_rows.push(imgs.iter().map(|s| (s, GREY)).collect());
    }
    let title = format!(
        "{task}: Fig. 4.3, convex-hull codes against free codes (split {})",
        split.name
    );
    scene_grid(
        &format!("{task}_fig4_3_scenes"),
        title,
        split,
        rows,
        &png_rows,
        files,
    )?;
    let i = pick[0];
    let mut series = vec![("truth", &split.demos[i].trajectory)];
    for (label, fitted) in fits {
        series.push((label.as_str(), &fitted.trajectories[i]));
    }
    let title = format!(
        "{task}: joints on unseen scene {}, convex and free codes",
        split.demos[i].name
    );
    files
        .extend(plot::joint_panels(&title, &series).files(&format!("{task}_fig4_3_trajectories"))?);
    Ok(())
}

/// Fig. 4.3's inferences: the default `model`'s convex scores `convex` on the `unseen`
/// splits, then a free code at each rate of the preset on the same splits (scores and fits).
fn free_codes(
    name: &str,
    model: &NfmpModel,
    unseen: &[&Split],
    convex: &[SplitScore],
    cfg: &AblationConfig,
    seed: u64,
    progress: Progress,
) -> crate::Result<(Vec<CodeResult>, Vec<Vec<Fitted>>)> {
    let points = rows_f64(&model.embedding_rows()?);
    let spacing = mean_nearest_spacing(&points);
    let mut codes = vec![CodeResult {
        inference: "convex weights (official)".into(),
        free_code_lr: None,
        splits: convex.to_vec(),
    }];
    let mut free_fits: Vec<Vec<Fitted>> = Vec::new();
    for (li, &lr) in cfg.free_code_lrs.iter().enumerate() {
        let icfg = InferConfig {
            free_code: true,
            free_code_lr: lr,
            ..cfg.infer.clone()
        };
        let mut scores = Vec::new();
        let mut fits = Vec::new();
        for (k, split) in unseen.iter().enumerate() {
            let (score, fit) = infer_split(
                model,
                split,
                &icfg,
                seed ^ (0xf7ee_0000 + (li * 16 + k) as u64),
                Some((&points, spacing)),
                &Device::Cpu,
            )?;
            progress(&format!(
                "  {name} / free code lr {lr:e}: {} mean {:.2}° in {:.1} s",
                split.name, score.mean_deg, score.seconds
            ));
            scores.push(score);
            fits.push(fit);
        }
        codes.push(CodeResult {
            inference: format!("free code, Adam lr {lr:e}"),
            free_code_lr: Some(lr),
            splits: scores,
        });
        free_fits.push(fits);
    }
    Ok((codes, free_fits))
}

/// The thesis's Fig. 4.3 sketch on the default model: codes on the line through the first two
/// training codes (adjacent in the training grid), inside the hull for 0 ≤ w ≤ 1 and outside
/// it beyond; their scenes as a picture row and their motions against the demonstrations'
/// blend.
fn latent_line(
    task: &str,
    model: &NfmpModel,
    train: &[Demonstration],
    files: &mut Vec<FigureFile>,
    dev: &Device,
) -> crate::Result<Vec<LinePoint>> {
    if train.len() < 2 {
        return Ok(Vec::new());
    }
    let e = model.embedding_rows()?;
    let points = rows_f64(&e);
    let spacing = mean_nearest_spacing(&points);
    let (a, b) = (&train[0], &train[1]);
    let mut out = Vec::new();
    let mut images = Vec::new();
    for &w in &LINE_WEIGHTS {
        let code: Vec<f32> = e[0]
            .iter()
            .zip(&e[1])
            .map(|(&x, &y)| ((1.0 - w) * x as f64 + w * y as f64) as f32)
            .collect();
        let z = Tensor::from_vec(code.clone(), (1, code.len()), dev)?;
        let q = nfmp::generate(model, &z, 0)?.remove(0);
        let blend: Vec<f64> = a
            .trajectory
            .q()
            .iter()
            .zip(b.trajectory.q())
            .map(|(x, y)| (1.0 - w) * x + w * y)
            .collect();
        let truth = nfmp::Trajectory::new(a.trajectory.t().to_vec(), blend, a.trajectory.dof())?;
        let z64: Vec<f64> = code.iter().map(|&v| v as f64).collect();
        out.push(LinePoint {
            w,
            hull_distance: hull_distance(&z64, &points, 2000) / spacing,
            motion_vs_blend_deg: nfmp::mean_joint_error_deg(&q, &truth)?,
        });
        images.push((render(model, &code, dev)?, format!("w = {w}")));
    }
    let named: Vec<(&SceneImage, String)> = images.iter().map(|(s, n)| (s, n.clone())).collect();
    let ends: Vec<(&SceneImage, String)> = vec![
        (&a.scene, format!("{} (w = 0)", a.name)),
        (&b.scene, format!("{} (w = 1)", b.name)),
    ];
    let width = a.scene.width.max(1);
    let grid = PictureGrid {
        title: format!("{task}: Fig. 4.3, codes on the line z = (1 − w)·z_a + w·z_b"),
        scale: (128 / width).max(1),
        rows: vec![
            picture_row("the two training scenes", &ends)?,
            picture_row(
                "rendered from the code (inside the hull for 0 ≤ w ≤ 1)",
                &named,
            )?,
        ],
    };
    files.extend(grid.files(&format!("{task}_fig4_3_line"))?);
    let colours: Vec<(&SceneImage, [u8; 3])> = images
        .iter()
        .zip(&LINE_WEIGHTS)
        .map(|((s, _), &w)| (s, if (0.0..=1.0).contains(&w) { GREEN } else { RED }))
        .collect();
    files.push(FigureFile {
        name: format!("{task}_fig4_3_line.png"),
        bytes: composite_png(&[colours], (128 / width).max(1))?,
    });
    let plot = crate::figure::LinePlot {
        title: format!("{task}: motion of the codes on the line against the demonstrations' blend"),
        x: crate::figure::Axis::linear("blend weight w (0 and 1: training codes)"),
        y: crate::figure::Axis::linear("joint error against (1 − w)·q_a + w·q_b (°)"),
        series: vec![crate::figure::Series::new(
            "NFMP motion field",
            out.iter().map(|p| (p.w, p.motion_vs_blend_deg)).collect(),
        )],
    };
    files.extend(plot.files(&format!("{task}_fig4_3_line_motion"))?);
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn run_task(
    task: Task,
    grids: &[usize],
    cfg: &AblationConfig,
    generator: &Generator,
    seed: u64,
    out: &std::path::Path,
    files: &mut Vec<FigureFile>,
    progress: Progress,
) -> crate::Result<TaskAblation> {
    let dev = Device::Cpu;
    let t0 = Instant::now();
    let splits = generator.task(task, cfg.image_size)?;
    let name = task.name();
    progress(&format!(
        "  {name}: built {} splits in {:.1} s",
        splits.len(),
        t0.elapsed().as_secs_f64()
    ));
    let train = &splits[0].demos;
    let largest = splits.len() - 1;
    let unseen: Vec<&Split> = splits[1..]
        .iter()
        .filter(|s| grids.contains(&s.n))
        .collect();
    if unseen.is_empty() {
        return Err(crate::Error::Config {
            origin: "nfmp-ablations preset".into(),
            message: format!(
                "task `{name}` scores no unseen grid (asked {grids:?}; the grids are {:?})",
                splits[1..].iter().map(|s| s.n).collect::<Vec<_>>()
            ),
        });
    }
    // Fig. 4.2's scenes: the middle line of the largest grid (scored, or fitted alone).
    let line_split = Split {
        name: splits[largest].name.clone(),
        n: splits[largest].n,
        demos: figure_line(&splits[largest])
            .into_iter()
            .map(|i| splits[largest].demos[i].clone())
            .collect(),
    };
    let line_scored = unseen
        .iter()
        .position(|s| s.n == splits[largest].n)
        .map(|k| (k, figure_line(&splits[largest])));
    let mut variants = Vec::new();
    let mut models = Vec::new();
    for (vi, field) in SceneField::ALL.into_iter().enumerate() {
        let tcfg = TrainConfig {
            scene_field: field,
            ..cfg.nfmp.clone()
        };
        let dir = out.join("models").join(format!("{name}_{}", field.name()));
        let label = format!("{name} / {}", field.name());
        let (model, trained) = train_or_keep(train, &tcfg, seed, &dev, &dir, &label, progress)?;
        let e = model.embedding_rows()?;
        let training_psnr_db = train
            .iter()
            .zip(&e)
            .map(|(d, z)| Ok(psnr_db(&render(&model, z, &dev)?, &d.scene)))
            .collect::<crate::Result<Vec<f64>>>()?
            .iter()
            .sum::<f64>()
            / train.len().max(1) as f64;
        let mut scores = Vec::new();
        let mut fitted = Vec::new();
        for (k, split) in unseen.iter().enumerate() {
            let (score, fit) = infer_split(
                &model,
                split,
                &cfg.infer,
                seed ^ (0x5eed_0000 + (vi * 16 + k) as u64),
                None,
                &dev,
            )?;
            progress(&format!(
                "  {label}: {} mean {:.2}° in {:.1} s",
                split.name, score.mean_deg, score.seconds
            ));
            scores.push(score);
            fitted.push(fit);
        }
        // The figure line's fitted codes.
        let line_codes = match &line_scored {
            Some((k, idx)) => Fitted {
                codes: idx.iter().map(|&i| fitted[*k].codes[i].clone()).collect(),
                trajectories: idx
                    .iter()
                    .map(|&i| fitted[*k].trajectories[i].clone())
                    .collect(),
            },
            None => {
                infer_split(
                    &model,
                    &line_split,
                    &cfg.infer,
                    seed ^ (0x11e0_0000 + vi as u64),
                    None,
                    &dev,
                )?
                .1
            }
        };
        variants.push(VariantResult {
            scene_field: field,
            label: variant_label(field).to_string(),
            train_seconds: trained.as_ref().map(|t| t.1),
            best_epoch: trained.as_ref().map(|t| t.0.best_epoch),
            training_psnr_db,
            splits: scores,
            model_dir: dir.strip_prefix(out).unwrap_or(&dir).display().to_string(),
        });
        models.push((field, model, fitted, line_codes));
    }
    // Fig. 4.2 on the middle line of the largest grid.
    let refs: Vec<(SceneField, &NfmpModel, &Fitted)> =
        models.iter().map(|(f, m, _, line)| (*f, m, line)).collect();
    fig_4_2(name, &line_split, train, &refs, files, &dev)?;
    // Fig. 4.3 on the default model.
    let (_, model, convex_fits, _) = &models[0];
    let (codes, free_fits) = free_codes(
        name,
        model,
        &unseen,
        &variants[0].splits,
        cfg,
        seed,
        progress,
    )?;
    let mut fits: Vec<(String, &Fitted)> = vec![("convex code".into(), &convex_fits[0])];
    for (lr, f) in cfg.free_code_lrs.iter().zip(&free_fits) {
        fits.push((format!("free code, lr {lr:e}"), &f[0]));
    }
    fig_4_3(name, unseen[0], train, model, &fits, files, &dev)?;
    let latent_line = latent_line(name, model, train, files, &dev)?;
    Ok(TaskAblation {
        task: name.to_string(),
        n_train: train.len(),
        figure_split: line_split.name.clone(),
        figure_split_scored: line_scored.is_some(),
        latent_line,
        variants,
        codes,
    })
}

/// The bar charts of both figures' errors: one group per (task, split).
fn error_charts(tasks: &[TaskAblation], files: &mut Vec<FigureFile>) -> crate::Result<()> {
    let mut categories = Vec::new();
    for t in tasks {
        for s in &t.variants[0].splits {
            categories.push(format!("{} {}", t.task, s.split));
        }
    }
    let collect = |pick: &dyn Fn(&TaskAblation) -> Vec<(String, Vec<f64>)>| {
        let mut series: Vec<(String, Vec<f64>)> = Vec::new();
        for t in tasks {
            for (name, values) in pick(t) {
                match series.iter_mut().find(|(n, _)| *n == name) {
                    Some((_, v)) => v.extend(values),
                    None => series.push((name, values)),
                }
            }
        }
        series
    };
    let variants = collect(&|t| {
        t.variants
            .iter()
            .map(|v| {
                (
                    v.label.clone(),
                    v.splits.iter().map(|s| s.mean_deg).collect(),
                )
            })
            .collect()
    });
    files.extend(
        BarChart {
            title: "Fig. 4.2 ablation: mean joint error on the unseen splits".into(),
            x_label: "task and unseen split".into(),
            categories: categories.clone(),
            y_label: "mean joint error (°)".into(),
            series: variants,
        }
        .files("fig4_2_errors")?,
    );
    let psnr = collect(&|t| {
        t.variants
            .iter()
            .map(|v| {
                (
                    v.label.clone(),
                    v.splits.iter().map(|s| s.mean_psnr_db).collect(),
                )
            })
            .collect()
    });
    files.extend(
        BarChart {
            title: "Fig. 4.2 ablation: scene rendered from the fitted code, unseen splits".into(),
            x_label: "task and unseen split".into(),
            categories: categories.clone(),
            y_label: "mean PSNR against the scene (dB)".into(),
            series: psnr,
        }
        .files("fig4_2_psnr")?,
    );
    let codes = collect(&|t| {
        t.codes
            .iter()
            .map(|c| {
                (
                    c.inference.clone(),
                    c.splits.iter().map(|s| s.mean_deg).collect(),
                )
            })
            .collect()
    });
    files.extend(
        BarChart {
            title: "Fig. 4.3 ablation: convex-hull codes against free codes, unseen splits".into(),
            x_label: "task and unseen split".into(),
            categories,
            y_label: "mean joint error (°)".into(),
            series: codes,
        }
        .files("fig4_3_errors")?,
    );
    Ok(())
}

/// Runs the ablations and writes `<out_root>/nfmp-ablations/REPORT.md`, `results.json`, the
/// figures and the trained models (`models/<task>_<scene field>`, kept for a rerun).
pub fn reproduce_ablations(ctx: &Reproduction, progress: Progress) -> crate::Result<Outcome> {
    let start = Instant::now();
    let run: crate::config::RunConfig<AblationConfig> = crate::config::run_config(
        &ablation_file(ctx.size),
        ablation_text(ctx.size),
        ctx.config.as_deref(),
    )?;
    let cfg = run.value.clone();
    let tasks: Vec<(Task, &[usize])> = cfg
        .tasks
        .iter()
        .map(|c| {
            let n = &c.name;
            Task::ALL
                .into_iter()
                .find(|t| t.name() == n)
                .map(|t| (t, c.unseen_grids.as_slice()))
                .ok_or_else(|| crate::Error::Config {
                    origin: ablation_file(ctx.size),
                    message: format!(
                        "unknown task `{n}` (known: {})",
                        Task::ALL.map(|t| t.name()).join(", ")
                    ),
                })
        })
        .collect::<crate::Result<_>>()?;
    let out = ctx.out_root.join("nfmp-ablations");
    let generator = Generator::new()?;
    let mut files = Vec::new();
    let mut results = Vec::new();
    for (task, grids) in tasks {
        results.push(run_task(
            task, grids, &cfg, &generator, ctx.seed, &out, &mut files, progress,
        )?);
    }
    error_charts(&results, &mut files)?;
    let seconds = start.elapsed().as_secs_f64();
    crate::figure::write_files(&out, &files)?;
    let json = serde_json::json!({
        "mode": format!("{:?}", ctx.size),
        "seed": ctx.seed,
        "commit": ctx.commit,
        "seconds": seconds,
        "preset_file": run.record,
        "config": cfg,
        "tasks": results,
    });
    write_atomic(
        &out.join("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    let (md, summary) = markdown(ctx, &cfg, &run.label, &results, seconds);
    let report = out.join("REPORT.md");
    write_atomic(&report, md.as_bytes())?;
    Ok(Outcome {
        report,
        summary,
        results: json,
    })
}

fn cell(s: &SplitScore) -> String {
    format!("{:.2} ({:.2})", s.mean_deg, s.worst_deg)
}

/// The Fig. 4.2 section; returns (comparisons NFMP wins, comparisons).
fn fig_4_2_section(s: &mut String, tasks: &[TaskAblation]) -> (usize, usize) {
    let _ = writeln!(s, "## Fig. 4.2: with and without the deformation field\n");
    let _ = writeln!(
        s,
        "The thesis's rows: (b) a neural field with low-frequency encoding and no deformation field, (c) the same with high-frequency encoding, (d) NFMP's low-frequency deformation of a high-frequency template. Here (b) and (c) are a scene field generated from the code by a hypernetwork (`nfmp::SceneField::DirectLow`, `DirectHigh`: the deformation field's L₂ = 2 or the template's L = 8 bands), with no template; the convex inference, the motion field and every setting are NFMP's.\n"
    );
    let mut b_rows = 0;
    let mut d_better = 0;
    for t in tasks {
        let _ = writeln!(
            s,
            "### {} ({} training demonstrations)\n",
            t.task, t.n_train
        );
        let header: Vec<String> = t.variants[0]
            .splits
            .iter()
            .map(|x| format!("{} °", x.split))
            .collect();
        let psnr_header: Vec<String> = t.variants[0]
            .splits
            .iter()
            .map(|x| format!("{} PSNR dB", x.split))
            .collect();
        let _ = writeln!(
            s,
            "| scene field | {} | training scenes PSNR dB (own codes) | {} | train s |",
            header.join(" | "),
            psnr_header.join(" | ")
        );
        let _ = writeln!(
            s,
            "|---|{}---|{}---|",
            "---|".repeat(header.len()),
            "---|".repeat(header.len())
        );
        for v in &t.variants {
            let _ = writeln!(
                s,
                "| {} | {} | {:.2} | {} | {} |",
                v.label,
                v.splits.iter().map(cell).collect::<Vec<_>>().join(" | "),
                v.training_psnr_db,
                v.splits
                    .iter()
                    .map(|x| format!("{:.2}", x.mean_psnr_db))
                    .collect::<Vec<_>>()
                    .join(" | "),
                v.train_seconds
                    .map_or("kept".to_string(), |t| format!("{t:.1}"))
            );
        }
        for k in 0..t.variants[0].splits.len() {
            let d = t.variants[0].splits[k].mean_deg;
            for v in &t.variants[1..] {
                b_rows += 1;
                if d < v.splits[k].mean_deg {
                    d_better += 1;
                }
            }
        }
        let _ = writeln!(
            s,
            "\nModels kept in {}.\n\nFigure: ![{1} Fig. 4.2]({1}_fig4_2_scenes.svg) (also `{1}_fig4_2_scenes.png`, training scenes framed green, unseen red): the middle line of the largest unseen grid, ground truth over each variant's rendering of the code it fitted to the scene.\n",
            t.variants
                .iter()
                .map(|v| format!("`{}`", v.model_dir))
                .collect::<Vec<_>>()
                .join(", "),
            t.task
        );
    }
    let _ = writeln!(
        s,
        "In this run NFMP's template + deformation has the smaller mean error in {d_better} of {b_rows} (split, ablation) comparisons. Errors: ![Fig. 4.2 errors](fig4_2_errors.svg) ([data](fig4_2_errors.csv)); PSNR: ![Fig. 4.2 PSNR](fig4_2_psnr.svg) ([data](fig4_2_psnr.csv)).\n"
    );
    (d_better, b_rows)
}

/// The Fig. 4.3 section; returns (comparisons the free code loses, comparisons).
fn fig_4_3_section(s: &mut String, tasks: &[TaskAblation]) -> (usize, usize) {
    let _ = writeln!(
        s,
        "## Fig. 4.3: convex-hull codes against free codes at inference\n"
    );
    let _ = writeln!(
        s,
        "The default model of the section above, inferred with the official convex weights (z = softmax(a)ᵀE) and with a free code fitted directly (`nfmp::InferConfig::free_code`) on the same scene loss, steps, pixels and schedule, from the same start (the nearest training code's convex start). Hull distance: the free code's distance from the convex hull of the training codes, in units of the training codes' mean nearest-neighbour distance, mean over the split (a convex code has 0); an upper bound from 2000 Frank–Wolfe steps, which leave codes inside the hull a few hundredths out (the line table below: w = 0.5).\n"
    );
    let mut free_worse = 0;
    let mut free_rows = 0;
    for t in tasks {
        let _ = writeln!(s, "### {}\n", t.task);
        let splits: Vec<&str> = t.codes[0].splits.iter().map(|x| x.split.as_str()).collect();
        let _ = writeln!(
            s,
            "| inference | {} | {} | {} |",
            splits
                .iter()
                .map(|x| format!("{x} °"))
                .collect::<Vec<_>>()
                .join(" | "),
            splits
                .iter()
                .map(|x| format!("{x} PSNR dB"))
                .collect::<Vec<_>>()
                .join(" | "),
            splits
                .iter()
                .map(|x| format!("{x} hull distance"))
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(s, "|---|{}", "---|".repeat(3 * splits.len()));
        for c in &t.codes {
            let hull: Vec<String> = c
                .splits
                .iter()
                .map(|x| {
                    if x.hull_distance.is_empty() {
                        "0".to_string()
                    } else {
                        format!(
                            "{:.3}",
                            x.hull_distance.iter().sum::<f64>() / x.hull_distance.len() as f64
                        )
                    }
                })
                .collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                c.inference,
                c.splits.iter().map(cell).collect::<Vec<_>>().join(" | "),
                c.splits
                    .iter()
                    .map(|x| format!("{:.2}", x.mean_psnr_db))
                    .collect::<Vec<_>>()
                    .join(" | "),
                hull.join(" | ")
            );
        }
        for c in &t.codes[1..] {
            for (k, x) in c.splits.iter().enumerate() {
                free_rows += 1;
                if x.mean_deg > t.codes[0].splits[k].mean_deg {
                    free_worse += 1;
                }
            }
        }
        let _ = writeln!(
            s,
            "\nFigures: ![{0} Fig. 4.3]({0}_fig4_3_scenes.svg) (also `{0}_fig4_3_scenes.png`): four unseen scenes of the first unseen grid, ground truth over the renderings of each fitted code; ![{0} joints]({0}_fig4_3_trajectories.svg) ([data]({0}_fig4_3_trajectories.csv)): the joints of the first of them.\n",
            t.task
        );
        if !t.latent_line.is_empty() {
            let _ = writeln!(
                s,
                "Codes on the line through the first two training codes, z = (1 − w)·z_a + w·z_b (inside the hull for 0 ≤ w ≤ 1): ![{0} line]({0}_fig4_3_line.svg) (also `{0}_fig4_3_line.png`, inside framed green, outside red), motion: ![{0} line motion]({0}_fig4_3_line_motion.svg) ([data]({0}_fig4_3_line_motion.csv)).\n\n| w | hull distance | motion against (1 − w)·q_a + w·q_b ° |\n|---|---|---|",
                t.task
            );
            for p in &t.latent_line {
                let _ = writeln!(
                    s,
                    "| {} | {:.2} | {:.2} |",
                    p.w, p.hull_distance, p.motion_vs_blend_deg
                );
            }
            let _ = writeln!(s);
        }
    }
    let _ = writeln!(
        s,
        "In this run the free code has the larger mean error in {free_worse} of {free_rows} (split, rate) comparisons. Errors: ![Fig. 4.3 errors](fig4_3_errors.svg) ([data](fig4_3_errors.csv)).\n"
    );
    (free_worse, free_rows)
}

/// The report in Markdown, and its one-line summary.
fn markdown(
    ctx: &Reproduction,
    cfg: &AblationConfig,
    config_label: &str,
    tasks: &[TaskAblation],
    seconds: f64,
) -> (String, String) {
    let mut s = String::new();
    let size = match ctx.size {
        Size::Smoke => "smoke",
        Size::Quick => "quick",
        Size::Full => "full",
    };
    let _ = writeln!(s, "# NFMP ablations, thesis Fig. 4.2 and 4.3 ({size})\n");
    let _ = writeln!(
        s,
        "Configuration {config_label}; its text is in `results.json`.\n\nCommit `{}`, seed {}, {seconds:.0} s in total on this machine (CPU). Written by `cargo xtask reproduce-paper nfmp-ablations --preset {size}`; every number below comes from this run (`results.json` has them per scene).\n",
        ctx.commit, ctx.seed
    );
    let _ = writeln!(
        s,
        "Metric (spec §5.1): per scene, the mean over the 100 steps of the norm of the 7-joint error, in degrees; each cell is the mean over the split and, in parentheses, the worst scene. PSNR: the scene rendered from the fitted code against the scene (8-bit RGB in [0, 1], all bands on). Every model is trained on the training grid (3×3, 3×3×3) and scored on unseen grids only (listed per task).\n"
    );
    let _ = writeln!(
        s,
        "Settings: scenes {0}×{0}; field width {1}, code size {2}, {3} epochs, {4} pixels per scene per step, seed {5} for every variant; inference {6} Adam steps at lr {7} on {8} pixels per scene, start logit {9} on the nearest training code.{10}\n",
        cfg.image_size,
        cfg.nfmp.hidden,
        cfg.nfmp.latent_dim,
        cfg.nfmp.epochs,
        cfg.nfmp.pixels_per_scene,
        ctx.seed,
        cfg.infer.steps,
        cfg.infer.lr,
        cfg.infer.pixels_per_scene,
        cfg.infer.start_logit,
        if ctx.size == Size::Full {
            ""
        } else {
            " A reduced CPU configuration (the official one trains 1500 epochs with 256-wide fields on 8192 pixels, `--preset full`)."
        }
    );
    let (d_better, b_rows) = fig_4_2_section(&mut s, tasks);
    let (free_worse, free_rows) = fig_4_3_section(&mut s, tasks);
    let summary = format!(
        "deformation field better in {d_better}/{b_rows}; free codes worse in {free_worse}/{free_rows}"
    );
    (s, summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_distance_of_known_points() {
        // The segment from (0, 0) to (1, 0): (0.5, 2) is 2 above it, (3, 0) 2 beyond its end,
        // (0.25, 0) on it.
        let seg = vec![vec![0.0, 0.0], vec![1.0, 0.0]];
        assert!((hull_distance(&[0.5, 2.0], &seg, 100) - 2.0).abs() < 1e-9);
        assert!((hull_distance(&[3.0, 0.0], &seg, 100) - 2.0).abs() < 1e-9);
        assert!(hull_distance(&[0.25, 0.0], &seg, 100) < 1e-9);
        // The unit triangle: (1, 1) is √2/2 from the edge x + y = 1; its centroid is inside.
        let tri = vec![vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]];
        let d = hull_distance(&[1.0, 1.0], &tri, 2000);
        assert!((d - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-6, "{d}");
        assert!(hull_distance(&[1.0 / 3.0, 1.0 / 3.0], &tri, 2000) < 1e-3);
        // The nearest-neighbour spacing of three points on a line at 0, 1, 3: (1 + 1 + 2)/3.
        let line = vec![vec![0.0], vec![1.0], vec![3.0]];
        assert!((mean_nearest_spacing(&line) - 4.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_presets_train_and_infer_as_the_nfmp_reproduction() {
        // The default variant of the ablations is the NFMP reproduction's model and inference
        // (with the photometric fit).
        for size in [Size::Smoke, Size::Quick, Size::Full] {
            let a = ablation_config(size);
            let m = super::super::report::mode_config(size);
            assert_eq!(a.nfmp, m.nfmp, "{size:?}");
            // The ablations keep the official photometric fit (issue 20's cross-fade fit came
            // after them; their figures compare scene fields and code constraints under it).
            let photometric = nfmp::InferConfig {
                crossfade_blur: 0.0,
                ..m.infer.clone()
            };
            assert_eq!(a.infer, photometric, "{size:?}");
            assert_eq!(a.image_size, m.image_size, "{size:?}");
            assert_eq!(a.nfmp.scene_field, SceneField::TemplateDeformation);
            assert!(!a.free_code_lrs.is_empty());
            for t in &a.tasks {
                assert!(Task::ALL.iter().any(|k| k.name() == t.name), "{t:?}");
                assert!(!t.unseen_grids.is_empty(), "{t:?}");
            }
        }
    }

    #[test]
    fn psnr_of_known_images() {
        let a = SceneImage::new(2, 1, vec![0, 0, 0, 0, 0, 0]).unwrap();
        // One of six values off by 255: MSE 1/6, PSNR 10·log10(6).
        let b = SceneImage::new(2, 1, vec![255, 0, 0, 0, 0, 0]).unwrap();
        assert!((psnr_db(&a, &b) - 10.0 * 6f64.log10()).abs() < 1e-12);
    }

    #[test]
    fn the_figure_line_is_the_middle_line_of_the_grid() {
        let demo = |p: Vec<f64>| Demonstration {
            name: format!("{p:?}"),
            scene: SceneImage::new(1, 1, vec![0, 0, 0]).unwrap(),
            trajectory: nfmp::Trajectory::new(vec![0.0, 1.0], vec![0.0, 0.0], 1).unwrap(),
            task_params: Some(p),
        };
        let task = Task::ReachIntoHole;
        let split = Split {
            name: "test_5x5".into(),
            n: 5,
            demos: task.grid(5).into_iter().map(demo).collect(),
        };
        let train: Vec<Demonstration> = task.grid(3).into_iter().map(demo).collect();
        let line = figure_line(&split);
        assert_eq!(line, vec![10, 11, 12, 13, 14]);
        let kinds: Vec<bool> = line
            .iter()
            .map(|&i| is_training(&split.demos[i], &train))
            .collect();
        assert_eq!(kinds, vec![true, false, true, false, true]);
    }
}
