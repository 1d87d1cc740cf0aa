//! The multi-valued benchmark of issue 15 item 1 (the analogue of the official real
//! experiment 1, spec `method-nfmp.md` §1.4, §1.6): the Panda's tool goes from its ready pose
//! to a goal pad past a tall box that stands in the way, on either side of it; both sides are
//! demonstrated in every training scene, so a function t ↦ x cannot hold the demonstrations
//! and `nfmp::cost` models them as a cost field.
//!
//! Scene parameters (x_o, w): the box's centre x_o ∈ [0.45, 0.55] m (on the line y = 0 from
//! the start to the goal) and its half-width along y, w ∈ [0.04, 0.10] m; 3 × 3 training
//! scenes, 4 × 4 unseen ones over the same ranges. Box: x ∈ x_o ± 0.03, y ∈ ±w, z ∈ [0, 0.25],
//! purple; goal pad at (0.70, 0, 0), green. Paths: minimum-jerk segments (lengths-proportional
//! timing, [`super::tasks::min_jerk_path`]) from the ready pose's tool point through the side
//! point (x_o, ±(w + 0.06), 0.18) to the goal (0.70, 0, 0.10), 100 points; each is checked
//! to be followable by the Panda (damped-least-squares IK in continuity mode, as the other
//! benchmarks). Scenes are ray cast with the other benchmarks' camera and lighting.
//! Deterministic: no random draws.

use nalgebra::Vector3;
use nfmp::SceneImage;
use nfmp::cost::{
    CostInferConfig, CostModel, CostTrainConfig, MultiPathDemo, PathConfig, cost_at,
    fit_scene_code, generate_path, mean_path_distance, train_cost,
};
use rand_chacha::ChaCha8Rng;

use super::generate::Generator;
use super::render::{AaBox, render};
use super::tasks::{STEPS, camera, min_jerk_path, shading, table_and_base};
use crate::error::Context;
use crate::figure::HeatMap;

/// Range of the box's centre x_o (m).
pub const X_RANGE: (f64, f64) = (0.45, 0.55);
/// Range of the box's half-width w along y (m).
pub const W_RANGE: (f64, f64) = (0.04, 0.10);
/// The goal above the pad (m).
pub const GOAL: [f64; 3] = [0.70, 0.0, 0.10];
/// Clearance of the side point beyond the box's face (m).
pub const CLEARANCE: f64 = 0.06;
/// Height of the side point (m).
pub const SIDE_HEIGHT: f64 = 0.18;

/// The scene parameters (x_o, w) of an `n` × `n` grid over both ranges, x_o slowest.
pub fn grid(n: usize) -> Vec<[f64; 2]> {
    let f = |i: usize, (lo, hi): (f64, f64)| {
        if n == 1 {
            (lo + hi) / 2.0
        } else {
            lo + (hi - lo) * i as f64 / (n - 1) as f64
        }
    };
    (0..n)
        .flat_map(|i| (0..n).map(move |k| [f(i, X_RANGE), f(k, W_RANGE)]))
        .collect()
}

/// The boxes of scene `p` = (x_o, w): table, robot base, the box in the way, the goal pad.
pub fn boxes(p: [f64; 2]) -> Vec<AaBox> {
    let (x, w) = (p[0], p[1]);
    let mut boxes = table_and_base().to_vec();
    boxes.extend([
        AaBox {
            min: [x - 0.03, -w, 0.0],
            max: [x + 0.03, w, 0.25],
            rgb: [0.55, 0.30, 0.70],
        },
        AaBox {
            min: [GOAL[0] - 0.05, -0.05, 0.0],
            max: [GOAL[0] + 0.05, 0.05, 0.01],
            rgb: [0.30, 0.70, 0.35],
        },
    ]);
    boxes
}

/// The two paths of scene `p` from `start`: side +1 (y > 0) first, then side −1.
pub fn paths(p: [f64; 2], start: Vector3<f64>) -> [Vec<[f64; 3]>; 2] {
    let side = |s: f64| {
        let pts = [
            start,
            Vector3::new(p[0], s * (p[1] + CLEARANCE), SIDE_HEIGHT),
            Vector3::from(GOAL),
        ];
        min_jerk_path(&pts, STEPS)
            .iter()
            .map(|v| [v.x, v.y, v.z])
            .collect()
    };
    [side(1.0), side(-1.0)]
}

/// The demonstrations of an `n` × `n` grid, scenes `size` × `size`, each path checked
/// followable by the Panda.
pub fn demos(g: &Generator, n: usize, size: usize) -> crate::Result<Vec<MultiPathDemo>> {
    grid(n)
        .into_iter()
        .map(|p| {
            let paths = paths(p, g.start());
            for (k, path) in paths.iter().enumerate() {
                let v: Vec<Vector3<f64>> = path.iter().map(|&q| Vector3::from(q)).collect();
                g.joint_path(&v)
                    .with_context(|| format!("ik for the two-sided scene {p:?}, side {k}"))?;
            }
            let rgb = render(&boxes(p), &camera(), &shading(), size, size);
            Ok(MultiPathDemo {
                scene: SceneImage::new(size, size, rgb)?,
                paths: paths.to_vec(),
            })
        })
        .collect()
}

/// One unseen scene's result for one side.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SideResult {
    /// Mean distance of the generated path to the true path of this side (m).
    pub to_own: f64,
    /// …and to the true path of the other side (m).
    pub to_other: f64,
    /// Whether the generated path passes on this side: its side point's y has this side's sign
    /// and it is nearer this side's path than the other's.
    pub reached: bool,
    /// Mean distance of each generated point to the nearest point of this side's true path
    /// (m): the error of the path's shape, whatever its timing.
    pub shape_to_own: f64,
    /// Mean distance of the initial path (constant velocity to the guide, then at rest) to
    /// the true path of this side (m).
    pub init_to_own: f64,
    /// Mean distance of retrieval's path (this side's path of the training scene with the
    /// largest blending weight) to the true path of this side (m).
    pub retrieval_to_own: f64,
}

/// The benchmark's outcome.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TwoSidedResult {
    /// Per unseen scene: its parameters and both sides.
    pub scenes: Vec<([f64; 2], [SideResult; 2])>,
    /// Training time (s).
    pub train_seconds: f64,
    /// Scene fit and path generation time over every unseen scene (s).
    pub infer_seconds: f64,
    /// Mean |c| of the training codes on their own scenes' paths (all bands on).
    pub train_cost_on_paths: f64,
    /// The figure: the cost of the first unseen scene's code, minimum over t and z.
    #[serde(skip)]
    pub contour: HeatMap,
}

/// Trains the cost model on the 3 × 3 training scenes and, for each unseen 4 × 4 scene, fits
/// its code on the image and generates one path per side from the ready pose, the guide of
/// side m being the training paths' point 49 of side m blended with the fitted weights.
pub fn run(
    g: &Generator,
    size: usize,
    train_cfg: &CostTrainConfig,
    infer_cfg: &CostInferConfig,
    path_cfg: &PathConfig,
    rng: &mut ChaCha8Rng,
) -> crate::Result<TwoSidedResult> {
    let dev = candle_core::Device::Cpu;
    let train = demos(g, 3, size)?;
    let test = demos(g, 4, size)?;
    let (model, report) = train_cost(&train, train_cfg, rng, &dev)?;
    let codes = model.embeddings().as_tensor().to_vec2::<f32>()?;
    let mut on = Vec::new();
    for (d, code) in train.iter().zip(&codes) {
        let pts: Vec<(usize, [f64; 3])> = d
            .paths
            .iter()
            .flat_map(|p| p.iter().copied().enumerate())
            .collect();
        on.extend(cost_at(&model, code, &pts)?.iter().map(|c| c.abs() as f64));
    }
    let t0 = std::time::Instant::now();
    let mut scenes = Vec::with_capacity(test.len());
    let mut first_code = None;
    for (p, d) in grid(4).into_iter().zip(&test) {
        let (w, code) = fit_scene_code(&model, &d.scene, infer_cfg, rng)?;
        let best = (0..w.len())
            .max_by(|&a, &b| w[a].total_cmp(&w[b]))
            .unwrap_or(0);
        let side = |m: usize| -> crate::Result<SideResult> {
            let mut guide = [0.0; 3];
            for (wi, t) in w.iter().zip(&train) {
                for k in 0..3 {
                    guide[k] += *wi as f64 * t.paths[m][49][k];
                }
            }
            let start = d.paths[m][0];
            let out = generate_path(&model, &code, start, guide, path_cfg)?;
            let own = &d.paths[m];
            let other = &d.paths[1 - m];
            let init: Vec<[f64; 3]> = (0..STEPS)
                .map(|k| {
                    let f = k.min(50) as f64 / 50.0;
                    [0, 1, 2].map(|i| start[i] + f * (guide[i] - start[i]))
                })
                .collect();
            let (to_own, to_other) = (
                mean_path_distance(&out, own),
                mean_path_distance(&out, other),
            );
            Ok(SideResult {
                to_own,
                to_other,
                shape_to_own: shape_distance(&out, own),
                reached: to_own < to_other
                    && out[side_index(own)][1].signum() == own[side_index(own)][1].signum(),
                init_to_own: mean_path_distance(&init, own),
                retrieval_to_own: mean_path_distance(&train[best].paths[m], own),
            })
        };
        scenes.push((p, [side(0)?, side(1)?]));
        first_code.get_or_insert(code);
    }
    let contour = contour(&model, first_code.as_deref().unwrap_or(&codes[0]))?;
    Ok(TwoSidedResult {
        scenes,
        train_seconds: report.seconds,
        infer_seconds: t0.elapsed().as_secs_f64(),
        train_cost_on_paths: on.iter().sum::<f64>() / on.len().max(1) as f64,
        contour,
    })
}

/// Mean over the points of `a` of the distance to the nearest point of `b` (m).
fn shape_distance(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .map(|p| {
            b.iter()
                .map(|q| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt())
                .fold(f64::INFINITY, f64::min)
        })
        .sum::<f64>()
        / a.len().max(1) as f64
}

impl TwoSidedResult {
    /// Sides reached, scenes with both sides reached, and the means over every side of the
    /// generated path's distance to its true path, its shape distance, the initial path's and
    /// retrieval's (m).
    pub fn summary(&self) -> (usize, usize, [f64; 4]) {
        let sides = self.scenes.iter().flat_map(|(_, s)| s.iter());
        let reached = sides.clone().filter(|s| s.reached).count();
        let both = self
            .scenes
            .iter()
            .filter(|(_, s)| s.iter().all(|s| s.reached))
            .count();
        let n = (2 * self.scenes.len()).max(1) as f64;
        let mean = |f: fn(&SideResult) -> f64| sides.clone().map(f).sum::<f64>() / n;
        (
            reached,
            both,
            [
                mean(|s| s.to_own),
                mean(|s| s.shape_to_own),
                mean(|s| s.init_to_own),
                mean(|s| s.retrieval_to_own),
            ],
        )
    }

    /// The report section (markdown) and its figure files (`two_sided_cost.{svg,csv}`).
    pub fn section(
        &self,
        train: &CostTrainConfig,
        infer: &CostInferConfig,
    ) -> crate::Result<(String, Vec<crate::figure::FigureFile>)> {
        use std::fmt::Write as _;
        let (reached, both, [own, shape, init, ret]) = self.summary();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "## Multi-valued motions through a cost field (issue 15 item 1)\n\n\
             The two-sided benchmark (`crates/experiments/src/nfmp/two_sided.rs`): a box in the Panda's way between its ready pose and a goal pad, its position x_o ∈ [{:.2}, {:.2}] m and half-width w ∈ [{:.2}, {:.2}] m varying; every training scene (3 × 3) is demonstrated on both sides, so no function of time holds its demonstrations. \
             `nfmp::cost` trains one code per scene, the image model's scene field and a cost field over (t, x, y, z) (width {}, {}-d codes, {} epochs in steps of {} scenes, {} pixels, {} + {} cost points per scene and step, {:.1} s); its mean |c| on the training paths is {:.4}. \
             For each of the 16 unseen scenes (4 × 4) the code is fitted on the image ({} steps of {} pixels), and one path per side is generated from the ready pose through the cost field (the official 50 Adam iterations at 3e-4 on per-step increments with a growing horizon), initialised towards that side's guide: the training paths' point 49 of that side blended with the fitted weights ({:.1} s for all).\n",
            X_RANGE.0,
            X_RANGE.1,
            W_RANGE.0,
            W_RANGE.1,
            train.hidden,
            train.latent_dim,
            train.epochs,
            train.batch_size,
            train.pixels_per_scene,
            train.on_path,
            train.off_path,
            self.train_seconds,
            self.train_cost_on_paths,
            infer.steps,
            infer.pixels_per_scene,
            self.infer_seconds,
        );
        let _ = writeln!(
            s,
            "| | value |\n|---|---|\n\
             | sides reached (the path passes on the side its guide chose, nearer that side's true path than the other's) | {reached} of {} |\n\
             | unseen scenes with both sides reached | {both} of {} |\n\
             | generated path to its side's true path, point by point | {:.1} mm |\n\
             | the same, nearest point (shape, whatever the timing) | {:.1} mm |\n\
             | initial path (constant velocity to the guide, then at rest) | {:.1} mm |\n\
             | retrieval: that side's path of the training scene with the largest weight | {:.1} mm |\n",
            2 * self.scenes.len(),
            self.scenes.len(),
            own * 1e3,
            shape * 1e3,
            init * 1e3,
            ret * 1e3,
        );
        let _ = writeln!(
            s,
            "Figure `two_sided_cost.svg` (cells in `two_sided_cost.csv`): the cost field of the first unseen scene's code, the minimum over 16 times and 8 heights on a 32 × 32 grid of (x, y), the spec's contour figure (§5.1) over this workspace: both valleys around the box should be near 0.\n"
        );
        Ok((s, self.contour.files("two_sided_cost")?))
    }
}

/// Writes `<out>/results.json` (`json`) and `<out>/REPORT.md` (a title line naming `what`,
/// the run's size, commit, seed and `seconds`, then `section`); returns the report's path.
pub(crate) fn write_outputs(
    out: &std::path::Path,
    what: &str,
    ctx: &crate::Reproduction,
    seconds: f64,
    json: &serde_json::Value,
    section: &str,
) -> crate::Result<std::path::PathBuf> {
    nf_io::write_atomic(
        &out.join("results.json"),
        serde_json::to_string_pretty(json)?.as_bytes(),
    )?;
    let md = format!(
        "# NFMP: {what} ({:?})\n\nCommit {}, seed {}, {:.0} s on this machine.\n\n{section}",
        ctx.size, ctx.commit, ctx.seed, seconds
    );
    let report = out.join("REPORT.md");
    nf_io::write_atomic(&report, md.as_bytes())?;
    Ok(report)
}

/// The index of a path's point farthest from y = 0 (its side point).
fn side_index(path: &[[f64; 3]]) -> usize {
    (0..path.len())
        .max_by(|&a, &b| path[a][1].abs().total_cmp(&path[b][1].abs()))
        .unwrap_or(0)
}

/// The cost of `code`, minimum over 16 times and 8 heights z ∈ [0.05, 0.40], on a 32 × 32
/// grid of x ∈ [0.25, 0.75], y ∈ [−0.25, 0.25] (the spec's contour figure, §5.1, over this
/// benchmark's workspace).
fn contour(model: &CostModel, code: &[f32]) -> crate::Result<HeatMap> {
    let (nx, ny, nt, nz) = (32, 32, 16, 8);
    let steps = model.config().steps;
    let mut values = vec![vec![f64::INFINITY; nx]; ny];
    for (r, row) in values.iter_mut().enumerate() {
        let y = -0.25 + 0.5 * r as f64 / (ny - 1) as f64;
        let mut pts = Vec::with_capacity(nx * nt * nz);
        for c in 0..nx {
            let x = 0.25 + 0.5 * c as f64 / (nx - 1) as f64;
            for it in 0..nt {
                let k = it * (steps - 1) / (nt - 1);
                for iz in 0..nz {
                    pts.push((k, [x, y, 0.05 + 0.35 * iz as f64 / (nz - 1) as f64]));
                }
            }
        }
        let costs = cost_at(model, code, &pts)?;
        for (c, chunk) in costs.chunks(nt * nz).enumerate() {
            row[c] = chunk
                .iter()
                .map(|&v| v as f64)
                .fold(f64::INFINITY, f64::min);
        }
    }
    Ok(HeatMap {
        title: "cost field of the first unseen scene's code, minimum over t and z".into(),
        x_label: "x (0.25 to 0.75 m, 32 cells)".into(),
        y_label: "y (−0.25 to 0.25 m, 32 cells)".into(),
        value_label: "cost (0 on a demonstrated path, 1 far from it)".into(),
        values,
        range: (0.0, 1.0),
    })
}

/// The quick settings of the benchmark: width 64, 64-d codes, the official 1200 epochs but of
/// the 9 scenes in steps of 3 (400 steps), 512 pixels, the official cost samples; the scene fit
/// 100 steps of 1024 pixels. (At 400 epochs the generated paths erred 21.5 mm against 10.8 mm
/// at 1200, `docs/experiments.md`.)
pub fn quick_configs() -> (CostTrainConfig, CostInferConfig) {
    let mut t = CostTrainConfig::official();
    t.hidden = 64;
    t.latent_dim = 64;
    t.batch_size = 3;
    t.pixels_per_scene = 512;
    let i = CostInferConfig {
        steps: 100,
        pixels_per_scene: 1024,
        c2f_scale: 10.0,
        ..CostInferConfig::default()
    };
    (t, i)
}

/// The settings of one size: training, scene fit, path generation, image side.
pub fn size_configs(size: crate::Size) -> (CostTrainConfig, CostInferConfig, PathConfig, usize) {
    let (mut t, mut i) = quick_configs();
    let mut path = PathConfig::default();
    let mut side = 64;
    match size {
        crate::Size::Smoke => {
            t.hidden = 16;
            t.latent_dim = 8;
            t.hyper_hidden = 8;
            t.epochs = 20;
            t.c2f_scale = 1200.0 / 20.0;
            t.pixels_per_scene = 64;
            i.steps = 5;
            i.pixels_per_scene = 64;
            path.iterations = 5;
            side = 16;
        }
        crate::Size::Quick => {}
        crate::Size::Full => {
            t = CostTrainConfig::official();
            i = CostInferConfig::default();
            side = 128;
        }
    }
    (t, i, path, side)
}

/// `cargo xtask reproduce-paper nfmp-multi-valued`: the two-sided benchmark at `ctx.size`,
/// report `<out>/nfmp-multi-valued/REPORT.md`, every number in `results.json` beside it, the
/// contour figure. No preset file: the sizes are [`size_configs`].
pub fn reproduce_multi_valued(
    ctx: &crate::Reproduction,
    progress: crate::Progress,
) -> crate::Result<crate::Outcome> {
    use rand::SeedableRng;
    let start = std::time::Instant::now();
    let (t, i, path, side) = size_configs(ctx.size);
    let out = ctx.out_root.join("nfmp-multi-valued");
    progress(&format!(
        "multi-valued motions: {} epochs on {side}x{side} scenes, then 16 unseen scenes",
        t.epochs
    ));
    let g = Generator::new()?;
    let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
    let r = run(&g, side, &t, &i, &path, &mut rng)?;
    let (section, files) = r.section(&t, &i)?;
    crate::figure::write_files(&out, &files)?;
    let seconds = start.elapsed().as_secs_f64();
    let (reached, both, means) = r.summary();
    let json = serde_json::json!({
        "mode": format!("{:?}", ctx.size),
        "seed": ctx.seed,
        "commit": ctx.commit,
        "seconds": seconds,
        "train": t,
        "scene_fit": i,
        "path_generation": path,
        "image_side": side,
        "result": r,
    });
    let report = write_outputs(&out, "multi-valued motions", ctx, seconds, &json, &section)?;
    let summary = format!(
        "two-sided: {reached}/32 sides reached, {both}/16 scenes both; generated {:.1} mm, retrieval {:.1} mm",
        means[0] * 1e3,
        means[3] * 1e3
    );
    Ok(crate::Outcome {
        report,
        summary,
        results: json,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_paths_pass_the_box_on_either_side_and_meet_at_both_ends() {
        let start = Vector3::new(0.3, 0.0, 0.5);
        for p in grid(3) {
            let [a, b] = paths(p, start);
            assert_eq!(a.len(), STEPS);
            let (ia, ib) = (side_index(&a), side_index(&b));
            // The side points clear the box's faces by the clearance, on opposite sides (the
            // 100 samples pass within a millimetre of the via point).
            assert!((a[ia][1] - (p[1] + CLEARANCE)).abs() < 1e-3, "{:?}", a[ia]);
            assert!((b[ib][1] + (p[1] + CLEARANCE)).abs() < 1e-3, "{:?}", b[ib]);
            assert!((a[ia][0] - p[0]).abs() < 1e-3);
            // Same start and goal.
            for k in 0..3 {
                assert!((a[0][k] - b[0][k]).abs() < 1e-12);
                assert!((a[STEPS - 1][k] - GOAL[k]).abs() < 1e-12);
            }
            // Where a path is level with the box (|x − x_o| ≤ 0.03) it is outside it.
            for q in a.iter().chain(&b) {
                if (q[0] - p[0]).abs() <= 0.03 {
                    assert!(
                        q[1].abs() > p[1] || q[2] > 0.25,
                        "{q:?} in the box of {p:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_smoke_run_scores_every_unseen_scene_and_reports_it() {
        // The smoke size (16 × 16 scenes, width 16, 20 epochs): the pipeline, not its accuracy.
        let (t, i, path, side) = size_configs(crate::Size::Smoke);
        let g = Generator::new().unwrap();
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let r = run(&g, side, &t, &i, &path, &mut rng).unwrap();
        assert_eq!(r.scenes.len(), 16);
        for (_, sides) in &r.scenes {
            for s in sides {
                assert!(
                    s.to_own.is_finite() && s.to_other > 0.0 && s.shape_to_own <= s.to_own + 1e-12
                );
            }
        }
        let (reached, both, means) = r.summary();
        assert!(both <= 16 && reached <= 32 && means.iter().all(|m| m.is_finite()));
        let (md, files) = r.section(&t, &i).unwrap();
        assert!(md.contains(&format!("| {reached} of 32 |")), "{md}");
        assert_eq!(r.contour.values.len(), 32);
        let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["two_sided_cost.svg", "two_sided_cost.csv"]);
    }

    #[test]
    fn the_grids_cover_the_ranges_and_share_their_corners() {
        let g3 = grid(3);
        let g4 = grid(4);
        assert_eq!((g3.len(), g4.len()), (9, 16));
        assert_eq!(g3[0], [X_RANGE.0, W_RANGE.0]);
        assert_eq!(g4[15], [X_RANGE.1, W_RANGE.1]);
        assert_eq!(g3[8], g4[15]);
    }
}
