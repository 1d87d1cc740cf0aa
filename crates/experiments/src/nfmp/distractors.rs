//! Distractors (issue 15 item 3): test scenes of the ray-cast benchmarks with 1–3 objects added
//! that no training scene has, and the evaluation of the image-conditioned methods on them.
//!
//! The thesis (ch. 4, real experiment 1; Paper B) claims NFMP "is robust to the distractor
//! objects introduced at inference time": the scene is explained by a convex blend of training
//! codes, whose low-frequency deformation of the template cannot draw an object no training
//! scene had, so the fit should omit the distractors and keep the trajectory of the clean scene.
//!
//! **The objects.** Each distractor is one of four shapes built from axis-aligned boxes (the
//! renderer draws only those): a block, a tower (a narrower box on a wider one), an L (two boxes
//! sharing a corner of the footprint) and an arch (two legs under a lintel). Its footprint is
//! `footprint_m` wide along x and, drawn independently (random aspect), along y; its height is
//! in `height_m`; its colour is uniform in [0.05, 0.95]³ and at least `min_colour_distance`
//! (Euclidean, RGB in [0, 1]) from every colour of every benchmark's objects and the background.
//!
//! **The placement rule.** A candidate stands on the table with its footprint centre uniform in
//! `region_x_m × region_y_m`; it is kept if (1) its footprint, grown by `clearance_m`, meets the
//! footprint of no object of the scene but the table (task objects, the robot base, earlier
//! distractors), (2) all eight corners of its bounding box project inside the image, (3) at least
//! `min_visible_fraction` of the image's sub-rays see it, and (4) it hides nothing: every sub-ray
//! that saw an object other than the table before sees the same object after. So the task
//! objects look exactly as in the clean scene, and the ground-truth trajectory is the clean
//! scene's. The renderer casts no shadows, so pixels change only where a distractor is seen.
//!
//! Everything is drawn from the caller's [`ChaCha8Rng`]: the same seed gives the same scenes.

use std::time::Instant;

use candle_core::Tensor;
use nfmp::{Demonstration, SceneImage};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::generate::Split;
use super::render::{AaBox, hit_ids_in, project, render};
use super::tasks::{Task, camera, shading};
use crate::figure::{FigureFile, Picture, PictureGrid, PictureRow, RgbImage};

/// What distractors are drawn and how many scenes are evaluated.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DistractorConfig {
    /// Fewest objects added to a scene.
    pub min_objects: usize,
    /// Most objects added to a scene.
    pub max_objects: usize,
    /// Range of each side of the footprint (m), drawn independently along x and y.
    pub footprint_m: (f64, f64),
    /// Range of the height (m).
    pub height_m: (f64, f64),
    /// Range of the footprint centre's x (m, world frame).
    pub region_x_m: (f64, f64),
    /// Range of the footprint centre's y (m, world frame).
    pub region_y_m: (f64, f64),
    /// Gap kept between a distractor's footprint and every other object's (m).
    pub clearance_m: f64,
    /// Smallest RGB distance from every colour of the benchmarks' objects and the background.
    pub min_colour_distance: f64,
    /// Smallest share of the image's sub-rays that must see the distractor.
    pub min_visible_fraction: f64,
    /// Candidates drawn per object before the scene is given up as too full.
    pub max_tries: usize,
    /// Most scenes of the split evaluated per task (a seeded sample without replacement).
    pub max_scenes: usize,
}

impl Default for DistractorConfig {
    fn default() -> Self {
        Self {
            min_objects: 1,
            max_objects: 3,
            footprint_m: (0.03, 0.10),
            height_m: (0.03, 0.15),
            region_x_m: (0.05, 0.90),
            region_y_m: (-0.55, 0.55),
            clearance_m: 0.02,
            min_colour_distance: 0.3,
            min_visible_fraction: 0.002,
            max_tries: 4000,
            max_scenes: 16,
        }
    }
}

/// The shape of a distractor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Shape {
    /// One box.
    Block,
    /// A narrower box standing on a wider one.
    Tower,
    /// Two boxes of the full height forming an L in the footprint.
    LShape,
    /// Two legs at the ends of the footprint under a lintel.
    Arch,
}

impl Shape {
    const ALL: [Shape; 4] = [Shape::Block, Shape::Tower, Shape::LShape, Shape::Arch];
}

/// One added object: its shape, colour and boxes (world frame, m).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Distractor {
    /// Shape.
    pub shape: Shape,
    /// Colour of every box of it.
    pub rgb: [f64; 3],
    /// Its boxes, all inside the footprint and between z = 0 and the height.
    pub boxes: Vec<AaBox>,
}

impl Distractor {
    /// The bounding box (min, max) of its boxes.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for b in &self.boxes {
            for k in 0..3 {
                lo[k] = lo[k].min(b.min[k]);
                hi[k] = hi[k].max(b.max[k]);
            }
        }
        (lo, hi)
    }
}

/// Every colour of the benchmarks' objects (each task's scene at its range's centre and corners)
/// and the background: the colours a distractor must stay away from.
pub fn benchmark_colours() -> Vec<[f64; 3]> {
    let mut out = vec![shading().background];
    for task in Task::ALL {
        let mid: Vec<f64> = task.ranges().iter().map(|(a, b)| (a + b) / 2.0).collect();
        for b in task.scene(&mid) {
            if !out.contains(&b.rgb) {
                out.push(b.rgb);
            }
        }
    }
    out
}

fn colour_distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// One candidate object: shape, size, position and colour drawn from `rng`.
fn candidate(rng: &mut ChaCha8Rng, cfg: &DistractorConfig, avoid: &[[f64; 3]]) -> Distractor {
    let shape = Shape::ALL[rng.random_range(0..Shape::ALL.len())];
    let (sx, sy) = (uniform(rng, cfg.footprint_m), uniform(rng, cfg.footprint_m));
    let h = uniform(rng, cfg.height_m);
    let (cx, cy) = (uniform(rng, cfg.region_x_m), uniform(rng, cfg.region_y_m));
    let rgb = loop {
        let c = [
            uniform(rng, (0.05, 0.95)),
            uniform(rng, (0.05, 0.95)),
            uniform(rng, (0.05, 0.95)),
        ];
        if avoid
            .iter()
            .all(|a| colour_distance(a, &c) >= cfg.min_colour_distance)
        {
            break c;
        }
    };
    let (x0, x1, y0, y1) = (cx - sx / 2.0, cx + sx / 2.0, cy - sy / 2.0, cy + sy / 2.0);
    let b = |min: [f64; 3], max: [f64; 3]| AaBox { min, max, rgb };
    let boxes = match shape {
        Shape::Block => vec![b([x0, y0, 0.0], [x1, y1, h])],
        Shape::Tower => {
            let split = h * uniform(rng, (0.4, 0.7));
            let shrink = uniform(rng, (0.4, 0.7));
            let (hx, hy) = (sx * shrink / 2.0, sy * shrink / 2.0);
            vec![
                b([x0, y0, 0.0], [x1, y1, split]),
                b([cx - hx, cy - hy, split], [cx + hx, cy + hy, h]),
            ]
        }
        Shape::LShape => {
            let (a, c) = (uniform(rng, (0.35, 0.6)), uniform(rng, (0.35, 0.6)));
            vec![
                b([x0, y0, 0.0], [x1, y0 + sy * a, h]),
                b([x0, y0, 0.0], [x0 + sx * c, y1, h]),
            ]
        }
        Shape::Arch => {
            let leg = sx * 0.25;
            let top = h * 0.7;
            vec![
                b([x0, y0, 0.0], [x0 + leg, y1, top]),
                b([x1 - leg, y0, 0.0], [x1, y1, top]),
                b([x0, y0, top], [x1, y1, h]),
            ]
        }
    };
    Distractor { shape, rgb, boxes }
}

/// The pixel window (rows, columns) covering the projections of the corners of `lo`–`hi`, or
/// `None` if a corner projects outside the `size × size` image.
fn window(
    lo: [f64; 3],
    hi: [f64; 3],
    size: usize,
) -> Option<(std::ops::Range<usize>, std::ops::Range<usize>)> {
    let cam = camera();
    let (mut c0, mut c1, mut r0, mut r1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for k in 0..8 {
        let p = [
            if k & 1 == 0 { lo[0] } else { hi[0] },
            if k & 2 == 0 { lo[1] } else { hi[1] },
            if k & 4 == 0 { lo[2] } else { hi[2] },
        ];
        let (c, r) = project(&cam, size, size, p)?;
        c0 = c0.min(c);
        c1 = c1.max(c);
        r0 = r0.min(r);
        r1 = r1.max(r);
    }
    let n = size as f64;
    if c0 < 0.0 || r0 < 0.0 || c1 > n || r1 > n {
        return None;
    }
    Some((
        r0.floor() as usize..(r1.ceil() as usize).min(size),
        c0.floor() as usize..(c1.ceil() as usize).min(size),
    ))
}

/// Draws 1–3 distractors (`cfg`) for the scene of `task` with parameters `p`, rendered at
/// `size × size`, by the placement rule of the module docs; an error if one cannot be placed in
/// `cfg.max_tries` candidates.
pub fn draw(
    task: Task,
    p: &[f64],
    size: usize,
    cfg: &DistractorConfig,
    rng: &mut ChaCha8Rng,
) -> crate::Result<Vec<Distractor>> {
    let cam = camera();
    let s = shading().supersample;
    let avoid = benchmark_colours();
    let mut boxes = task.scene(p);
    let n = rng.random_range(cfg.min_objects..=cfg.max_objects.max(cfg.min_objects));
    let total = (size * size * s * s) as f64;
    let mut placed = Vec::with_capacity(n);
    for _ in 0..n {
        let mut found = None;
        for _ in 0..cfg.max_tries {
            let cand = candidate(rng, cfg, &avoid);
            let (lo, hi) = cand.bounds();
            let c = cfg.clearance_m;
            // (1) Footprints apart; index 0 is the table top, which it stands on.
            let overlaps = boxes[1..].iter().any(|b| {
                lo[0] - c < b.max[0]
                    && hi[0] + c > b.min[0]
                    && lo[1] - c < b.max[1]
                    && hi[1] + c > b.min[1]
            });
            if overlaps {
                continue;
            }
            // (2) In view.
            let Some((rows, cols)) = window(lo, hi, size) else {
                continue;
            };
            // (3), (4): only sub-rays inside the window can see it.
            let before = hit_ids_in(&boxes, &cam, s, size, size, rows.clone(), cols.clone());
            let mut trial = boxes.clone();
            trial.extend(cand.boxes.iter().copied());
            let after = hit_ids_in(&trial, &cam, s, size, size, rows, cols);
            let first_new = boxes.len();
            let seen = after
                .iter()
                .filter(|i| i.is_some_and(|i| i >= first_new))
                .count();
            let hides = before
                .iter()
                .zip(&after)
                .any(|(b, a)| b.is_some_and(|i| i >= 1) && a != b);
            if (seen as f64) < cfg.min_visible_fraction * total || hides {
                continue;
            }
            found = Some(cand);
            break;
        }
        let Some(d) = found else {
            return Err(crate::Error::DistractorPlacement {
                task: task.name().into(),
                params: p.to_vec(),
                placed: placed.len(),
                tries: cfg.max_tries,
            });
        };
        boxes.extend(d.boxes.iter().copied());
        placed.push(d);
    }
    Ok(placed)
}

/// The boxes of the scene of `task` at `p` with `distractors` added after the task's own.
pub fn scene_with(task: Task, p: &[f64], distractors: &[Distractor]) -> Vec<AaBox> {
    let mut boxes = task.scene(p);
    boxes.extend(distractors.iter().flat_map(|d| d.boxes.iter().copied()));
    boxes
}

/// The scenes of `split` at `indices` with distractors drawn from `rng`, one scene after the
/// other: the same demonstrations (name, trajectory, task parameters) with the new images.
#[derive(Clone, Debug)]
pub struct DistractorSplit {
    /// The clean split's name.
    pub split: String,
    /// Indices of the scenes into the clean split.
    pub indices: Vec<usize>,
    /// The demonstrations with distractor scenes.
    pub demos: Vec<Demonstration>,
    /// The objects added to each scene.
    pub objects: Vec<Vec<Distractor>>,
}

/// Adds distractors to the scenes `indices` of `split` (scenes of `task`, square images).
pub fn distract_split(
    task: Task,
    split: &Split,
    indices: &[usize],
    cfg: &DistractorConfig,
    rng: &mut ChaCha8Rng,
) -> crate::Result<DistractorSplit> {
    let mut demos = Vec::with_capacity(indices.len());
    let mut objects = Vec::with_capacity(indices.len());
    for &i in indices {
        let clean = &split.demos[i];
        let p = super::generate::task_params(clean)?;
        let size = clean.scene.width;
        let ds = draw(task, p, size, cfg, rng)?;
        let rgb = render(&scene_with(task, p, &ds), &camera(), &shading(), size, size);
        demos.push(Demonstration {
            scene: SceneImage::new(size, clean.scene.height, rgb)?,
            ..clean.clone()
        });
        objects.push(ds);
    }
    Ok(DistractorSplit {
        split: split.name.clone(),
        indices: indices.to_vec(),
        demos,
        objects,
    })
}

/// `max` of the `n` scene indices (all if `n ≤ max`), a seeded sample, in increasing order.
pub fn pick_scenes(n: usize, max: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    if n <= max {
        return (0..n).collect();
    }
    let mut v = rand::seq::index::sample(rng, n, max).into_vec();
    v.sort_unstable();
    v
}

/// The scene loss of the NFMP papers on whole images: 3e4 · mean over pixels and channels of
/// the squared difference of the colours in [0, 1].
pub fn scene_loss(a: &SceneImage, b: &SceneImage) -> f64 {
    let n = a.rgb().len().max(1) as f64;
    3e4 * a
        .rgb()
        .iter()
        .zip(b.rgb())
        .map(|(&x, &y)| ((x as f64 - y as f64) / 255.0).powi(2))
        .sum::<f64>()
        / n
}

/// A pixel counts as a distractor pixel when a channel differs by more than this (of 255)
/// between the distractor scene and the clean one.
pub const PIXEL_THRESHOLD: u8 = 8;

/// Of the pixels where `distracted` differs from `clean` (more than [`PIXEL_THRESHOLD`] in a
/// channel): how many there are, and how many of them `reconstruction` is nearer (RGB distance)
/// to the distractor's colour than to the clean scene's.
pub fn reproduced_pixels(
    clean: &SceneImage,
    distracted: &SceneImage,
    reconstruction: &SceneImage,
) -> (usize, usize) {
    let d2 = |a: &[u8], b: &[u8]| -> i64 {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| (x as i64 - y as i64).pow(2))
            .sum()
    };
    let (mut mask, mut near) = (0, 0);
    for ((c, d), r) in clean
        .rgb()
        .chunks_exact(3)
        .zip(distracted.rgb().chunks_exact(3))
        .zip(reconstruction.rgb().chunks_exact(3))
    {
        if c.iter()
            .zip(d)
            .any(|(&x, &y)| x.abs_diff(y) > PIXEL_THRESHOLD)
        {
            mask += 1;
            if d2(r, d) < d2(r, c) {
                near += 1;
            }
        }
    }
    (mask, near)
}

/// One method's mean joint errors (degrees) per evaluated scene, clean and with distractors.
#[derive(Clone, Debug, Serialize)]
pub struct MethodErrors {
    /// Method name as in the report's tables.
    pub method: String,
    /// Per scene, on the clean scene (the same inference as the report's split table).
    pub clean_deg: Vec<f64>,
    /// Per scene, on the clean scene predicted as the distractor scenes are: for NFMP a second
    /// inference of the clean scenes with the same random pixel draws (seed and batches) as
    /// the distractor scenes' inference, so the difference is the distractors' alone; for the
    /// deterministic methods the same as `clean_deg`.
    pub paired_clean_deg: Vec<f64>,
    /// Per scene, on the distractor scene.
    pub distractor_deg: Vec<f64>,
    /// Seconds to predict the distractor scenes.
    pub seconds: f64,
    /// Seconds of NFMP's paired inference of the clean scenes (0 for the other methods).
    pub paired_seconds: f64,
}

impl MethodErrors {
    /// (clean mean, paired clean mean, distractor mean, increase over the paired clean mean)
    /// in degrees.
    pub fn means(&self) -> (f64, f64, f64, f64) {
        let m = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let (c, p, d) = (
            m(&self.clean_deg),
            m(&self.paired_clean_deg),
            m(&self.distractor_deg),
        );
        (c, p, d, d - p)
    }

    /// The largest per-scene increase over the paired clean error (degrees).
    pub fn worst_increase(&self) -> f64 {
        self.paired_clean_deg
            .iter()
            .zip(&self.distractor_deg)
            .map(|(a, b)| b - a)
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// How NFMP's reconstructions of the distractor scenes look, per scene.
#[derive(Clone, Debug, Serialize)]
pub struct Reconstruction {
    /// [`scene_loss`] of the reconstruction from the distractor scene's fit against the clean scene.
    pub loss_vs_clean: Vec<f64>,
    /// The same against the distractor scene it was fitted to.
    pub loss_vs_distracted: Vec<f64>,
    /// [`scene_loss`] of the reconstruction from the clean scene's fit (the paired inference)
    /// against the clean scene.
    pub clean_fit_loss_vs_clean: Vec<f64>,
    /// The pixels where the distractor scene differs from the clean one.
    pub distractor_pixels: Vec<usize>,
    /// Of those, the pixels where the reconstruction is nearer the distractor's colour.
    pub reproduced_pixels: Vec<usize>,
}

/// The distractor evaluation of one task.
#[derive(Clone, Debug, Serialize)]
pub struct DistractorResult {
    /// The clean split the scenes come from.
    pub split: String,
    /// The scenes' names and their indices in the split.
    pub scenes: Vec<(String, usize)>,
    /// Shapes of the objects added to each scene.
    pub shapes: Vec<Vec<Shape>>,
    /// The drawing rules.
    pub config: DistractorConfig,
    /// Seconds to draw and render the distractor scenes.
    pub generation_seconds: f64,
    /// NFMP, retrieval and CNN-CNMP.
    pub methods: Vec<MethodErrors>,
    /// NFMP's reconstructions.
    pub reconstruction: Reconstruction,
}

/// NFMP's inference on the distractor scenes and, with the same random draws (a copy of `rng`),
/// on their clean scenes; the reconstructions of both against the clean scenes; and the figure:
/// for four scenes the input, the reconstruction and the clean scene. `clean_deg`: NFMP's
/// errors on these clean scenes in the report's split table. Returns the NFMP errors, the
/// reconstruction numbers and the figure's files.
pub fn evaluate_nfmp(
    model: &nfmp::NfmpModel,
    clean: &Split,
    distracted: &DistractorSplit,
    clean_deg: &[f64],
    infer: &nfmp::InferConfig,
    rng: &mut ChaCha8Rng,
    stem: &str,
) -> crate::Result<(MethodErrors, Reconstruction, Vec<FigureFile>)> {
    let clean_scenes: Vec<SceneImage> = distracted
        .indices
        .iter()
        .map(|&i| clean.demos[i].scene.clone())
        .collect();
    let t = Instant::now();
    let paired = nfmp::infer_many(model, &clean_scenes, infer, true, &mut rng.clone())?;
    let paired_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let scenes: Vec<SceneImage> = distracted.demos.iter().map(|d| d.scene.clone()).collect();
    let inf = nfmp::infer_many(model, &scenes, infer, true, rng)?;
    let seconds = t.elapsed().as_secs_f64();
    let mut rec = Reconstruction {
        loss_vs_clean: Vec::new(),
        loss_vs_distracted: Vec::new(),
        clean_fit_loss_vs_clean: Vec::new(),
        distractor_pixels: Vec::new(),
        reproduced_pixels: Vec::new(),
    };
    let mut distractor_deg = Vec::new();
    let mut paired_clean_deg = Vec::new();
    let mut renders = Vec::new();
    for (k, ((r, pc), d)) in inf.iter().zip(&paired).zip(&distracted.demos).enumerate() {
        let truth = &clean.demos[distracted.indices[k]];
        distractor_deg.push(nfmp::mean_joint_error_deg(
            &r.trajectory,
            &truth.trajectory,
        )?);
        paired_clean_deg.push(nfmp::mean_joint_error_deg(
            &pc.trajectory,
            &truth.trajectory,
        )?);
        let image = reconstruction(model, r)?;
        let clean_fit = reconstruction(model, pc)?;
        rec.loss_vs_clean.push(scene_loss(&image, &truth.scene));
        rec.loss_vs_distracted.push(scene_loss(&image, &d.scene));
        rec.clean_fit_loss_vs_clean
            .push(scene_loss(&clean_fit, &truth.scene));
        let (mask, near) = reproduced_pixels(&truth.scene, &d.scene, &image);
        rec.distractor_pixels.push(mask);
        rec.reproduced_pixels.push(near);
        renders.push(image);
    }
    let pick: Vec<usize> = (0..renders.len())
        .step_by((renders.len() / 4).max(1))
        .take(4)
        .collect();
    let rows: [(&str, Vec<&SceneImage>); 3] = [
        (
            "input: the scene with distractors",
            pick.iter().map(|&k| &distracted.demos[k].scene).collect(),
        ),
        (
            "NFMP: the scene decoded from the code fitted to the input",
            pick.iter().map(|&k| &renders[k]).collect(),
        ),
        (
            "the clean scene (same task parameters and trajectory)",
            pick.iter()
                .map(|&k| &clean.demos[distracted.indices[k]].scene)
                .collect(),
        ),
    ];
    let names: Vec<&str> = pick
        .iter()
        .map(|&k| distracted.demos[k].name.as_str())
        .collect();
    let files = figure(stem, &names, &rows)?;
    Ok((
        MethodErrors {
            method: "NFMP".into(),
            clean_deg: clean_deg.to_vec(),
            paired_clean_deg,
            distractor_deg,
            seconds,
            paired_seconds,
        },
        rec,
        files,
    ))
}

/// The scene NFMP decodes from the code fitted in `r` (rendered again if `r` has none).
fn reconstruction(model: &nfmp::NfmpModel, r: &nfmp::Inference) -> crate::Result<SceneImage> {
    if let Some(s) = &r.scene {
        return Ok(s.clone());
    }
    let z = Tensor::from_vec(r.code.clone(), (1, r.code.len()), model.device())?;
    Ok(nfmp::render_scene(model, &z)?)
}

fn rgb_image(s: &SceneImage) -> crate::Result<RgbImage> {
    RgbImage::new(s.width, s.height, s.rgb().to_vec())
}

/// `<stem>.svg` (captioned rows, as the report's other scene figures) and `<stem>.png` (the
/// same panels without captions, rows top to bottom, on white).
fn figure(
    stem: &str,
    names: &[&str],
    rows: &[(&str, Vec<&SceneImage>)],
) -> crate::Result<Vec<FigureFile>> {
    let width = rows
        .first()
        .and_then(|r| r.1.first())
        .map_or(1, |s| s.width.max(1));
    let scale = (256 / width).max(1);
    let grid = PictureGrid {
        title: format!("{stem}: distractor scenes and NFMP's reconstructions"),
        scale,
        rows: rows
            .iter()
            .map(|(caption, images)| {
                Ok(PictureRow {
                    caption: caption.to_string(),
                    pictures: images
                        .iter()
                        .zip(names)
                        .map(|(s, n)| {
                            Ok(Picture {
                                caption: n.to_string(),
                                image: rgb_image(s)?,
                            })
                        })
                        .collect::<crate::Result<_>>()?,
                })
            })
            .collect::<crate::Result<_>>()?,
    };
    let mut files = grid.files(stem)?;
    // The PNG montage: panels upscaled by `scale`, 8 white pixels between them.
    let gap = 8;
    let cols = rows.iter().map(|r| r.1.len()).max().unwrap_or(0);
    let panel = rows
        .first()
        .and_then(|r| r.1.first())
        .map_or((1, 1), |s| (s.width * scale, s.height * scale));
    let (w, h) = (
        cols * panel.0 + (cols + 1) * gap,
        rows.len() * panel.1 + (rows.len() + 1) * gap,
    );
    let mut rgb = vec![255u8; w * h * 3];
    for (ri, (_, images)) in rows.iter().enumerate() {
        for (ci, s) in images.iter().enumerate() {
            let up = rgb_image(s)?.upscale(scale);
            let (x0, y0) = (gap + ci * (panel.0 + gap), gap + ri * (panel.1 + gap));
            for y in 0..up.height.min(panel.1) {
                let src = &up.rgb[y * up.width * 3..(y * up.width + up.width.min(panel.0)) * 3];
                let dst = ((y0 + y) * w + x0) * 3;
                rgb[dst..dst + src.len()].copy_from_slice(src);
            }
        }
    }
    files.push(FigureFile {
        name: format!("{stem}.png"),
        bytes: RgbImage::new(w, h, rgb)?.to_png()?,
    });
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nfmp::render::hit_ids;
    use rand::SeedableRng;

    const SIZE: usize = 32;

    fn mid(task: Task) -> Vec<f64> {
        task.ranges().iter().map(|(a, b)| (a + b) / 2.0).collect()
    }

    fn corners(task: Task) -> Vec<Vec<f64>> {
        task.grid(2)
    }

    #[test]
    fn the_same_seed_draws_the_same_objects_and_another_seed_others() {
        let cfg = DistractorConfig::default();
        for task in Task::ALL {
            let p = mid(task);
            let a = draw(task, &p, SIZE, &cfg, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
            let b = draw(task, &p, SIZE, &cfg, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
            let c = draw(task, &p, SIZE, &cfg, &mut ChaCha8Rng::seed_from_u64(4)).unwrap();
            assert_eq!(a, b, "{task:?}");
            assert_ne!(a, c, "{task:?}");
        }
    }

    #[test]
    fn between_one_and_three_objects_of_every_shape_in_colours_the_benchmarks_do_not_use() {
        let cfg = DistractorConfig::default();
        let mut counts = [0usize; 4];
        let mut shapes = Vec::new();
        // Colours of the scenes, listed here by hand from `tasks.rs` (table, robot base, the
        // tasks' objects) and the background.
        let used = [
            [0.72, 0.62, 0.50],
            [0.45, 0.45, 0.48],
            [0.25, 0.40, 0.75],
            [0.12, 0.12, 0.15],
            [0.30, 0.65, 0.35],
            [0.85, 0.55, 0.25],
            [0.75, 0.25, 0.25],
            [0.30, 0.12, 0.12],
            [0.85, 0.80, 0.30],
            [0.55, 0.30, 0.70],
            [0.30, 0.70, 0.35],
            [0.55, 0.65, 0.78],
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for task in Task::ALL {
            for p in corners(task).iter().chain([&mid(task)]) {
                for _ in 0..4 {
                    let ds = draw(task, p, SIZE, &cfg, &mut rng).unwrap();
                    counts[ds.len()] += 1;
                    for d in &ds {
                        shapes.push(d.shape);
                        for u in &used {
                            let dist: f64 = (0..3)
                                .map(|k| (u[k] - d.rgb[k]).powi(2))
                                .sum::<f64>()
                                .sqrt();
                            assert!(dist >= 0.3, "{:?} is {dist} from {u:?}", d.rgb);
                        }
                        let (lo, hi) = d.bounds();
                        for k in 0..2 {
                            let side = hi[k] - lo[k];
                            assert!((0.03..=0.10).contains(&side), "{side}");
                        }
                        assert_eq!(lo[2], 0.0);
                        assert!((0.03..=0.15).contains(&hi[2]), "{}", hi[2]);
                    }
                }
            }
        }
        assert_eq!(counts[0], 0, "{counts:?}");
        assert!(
            counts[1] > 0 && counts[2] > 0 && counts[3] > 0,
            "{counts:?}"
        );
        for s in Shape::ALL {
            assert!(shapes.contains(&s), "{s:?} never drawn");
        }
    }

    /// The scene as a mask image: the boxes `white` in white and every other box black, lit
    /// by ambient light only, on a black background.
    fn mask(boxes: &[AaBox], white: impl Fn(usize) -> bool) -> Vec<u8> {
        let painted: Vec<AaBox> = boxes
            .iter()
            .enumerate()
            .map(|(i, b)| AaBox {
                rgb: if white(i) { [1.0; 3] } else { [0.0; 3] },
                ..*b
            })
            .collect();
        let sh = crate::nfmp::render::Shading {
            ambient: 1.0,
            background: [0.0; 3],
            ..shading()
        };
        render(&painted, &camera(), &sh, SIZE, SIZE)
    }

    #[test]
    fn distractors_change_pixels_only_where_they_are_and_hide_no_task_object() {
        let cfg = DistractorConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let cam = camera();
        for task in Task::ALL {
            for p in corners(task) {
                let ds = draw(task, &p, SIZE, &cfg, &mut rng).unwrap();
                let clean = task.scene(&p);
                let all = scene_with(task, &p, &ds);
                // The task's boxes come first, unchanged.
                assert_eq!(&all[..clean.len()], &clean[..]);
                let a = render(&clean, &cam, &shading(), SIZE, SIZE);
                let b = render(&all, &cam, &shading(), SIZE, SIZE);
                // Truth by projection: the pixels that a distractor's bounding box covers.
                let mut inside = vec![false; SIZE * SIZE];
                for d in &ds {
                    let (lo, hi) = d.bounds();
                    let pts: Vec<(f64, f64)> = (0..8)
                        .map(|k| {
                            let q = [
                                if k & 1 == 0 { lo[0] } else { hi[0] },
                                if k & 2 == 0 { lo[1] } else { hi[1] },
                                if k & 4 == 0 { lo[2] } else { hi[2] },
                            ];
                            project(&cam, SIZE, SIZE, q).unwrap()
                        })
                        .collect();
                    let c0 = pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
                    let c1 = pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
                    let r0 = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                    let r1 = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
                    assert!(c0 >= 0.0 && r0 >= 0.0 && c1 <= SIZE as f64 && r1 <= SIZE as f64);
                    let mut changed_here = 0;
                    for r in r0.floor() as usize..(r1.ceil() as usize).min(SIZE) {
                        for c in c0.floor() as usize..(c1.ceil() as usize).min(SIZE) {
                            inside[r * SIZE + c] = true;
                            let i = (r * SIZE + c) * 3;
                            changed_here += usize::from(a[i..i + 3] != b[i..i + 3]);
                        }
                    }
                    assert!(changed_here > 0, "{task:?} {p:?}: {d:?} is not seen");
                }
                for (k, inside) in inside.iter().enumerate() {
                    if !inside {
                        assert_eq!(
                            a[k * 3..k * 3 + 3],
                            b[k * 3..k * 3 + 3],
                            "{task:?} pixel {k}"
                        );
                    }
                }
                // No task object (all boxes but the table) is hidden: its mask is unchanged.
                let n = clean.len();
                assert_eq!(
                    mask(&clean, |i| i >= 1),
                    mask(&all, |i| (1..n).contains(&i)),
                    "{task:?} {p:?}"
                );
                // And the distractors stand apart from every object but the table.
                for d in &ds {
                    let (lo, hi) = d.bounds();
                    for o in &clean[1..] {
                        let apart = hi[0] <= o.min[0]
                            || lo[0] >= o.max[0]
                            || hi[1] <= o.min[1]
                            || lo[1] >= o.max[1];
                        assert!(apart, "{task:?} {d:?} meets {o:?}");
                    }
                }
                // The sub-ray ids agree: the distractors' sub-rays are new, the others unchanged.
                let ia = hit_ids(&clean, &cam, 3, SIZE, SIZE);
                let ib = hit_ids(&all, &cam, 3, SIZE, SIZE);
                for (x, y) in ia.iter().zip(&ib) {
                    assert!(x == y || y.is_some_and(|i| i >= n), "{x:?} {y:?}");
                }
            }
        }
    }

    #[test]
    fn a_distractor_split_keeps_names_trajectories_and_parameters() {
        let task = Task::ReachIntoHole;
        let clean = clean_split(SIZE);
        let cfg = DistractorConfig::default();
        let idx = [1, 3];
        let d =
            distract_split(task, &clean, &idx, &cfg, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_eq!(d.indices, idx);
        for (k, &i) in idx.iter().enumerate() {
            let (a, b) = (&clean.demos[i], &d.demos[k]);
            assert_eq!(a.name, b.name);
            assert_eq!(a.trajectory, b.trajectory);
            assert_eq!(a.task_params, b.task_params);
            assert_ne!(a.scene.rgb(), b.scene.rgb());
            assert!((1..=3).contains(&d.objects[k].len()));
        }
    }

    #[test]
    fn scene_loss_and_reproduced_pixels_by_hand() {
        // 2 pixels; the distractor changes the second from grey to red.
        let clean = SceneImage::new(2, 1, vec![100, 100, 100, 100, 100, 100]).unwrap();
        let dist = SceneImage::new(2, 1, vec![100, 100, 100, 255, 0, 0]).unwrap();
        // 3e4 · (155² + 100² + 100²) / 255² / 6 values.
        let want = 3e4 * (155f64.powi(2) + 2e4) / 255f64.powi(2) / 6.0;
        assert!((scene_loss(&clean, &dist) - want).abs() < 1e-9);
        assert_eq!(scene_loss(&clean, &clean), 0.0);
        assert_eq!(reproduced_pixels(&clean, &dist, &clean), (1, 0));
        assert_eq!(reproduced_pixels(&clean, &dist, &dist), (1, 1));
        let reddish = SceneImage::new(2, 1, vec![100, 100, 100, 200, 50, 50]).unwrap();
        assert_eq!(reproduced_pixels(&clean, &dist, &reddish), (1, 1));
    }

    #[test]
    fn pick_scenes_is_a_sorted_seeded_sample() {
        let a = pick_scenes(64, 16, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(a.len(), 16);
        assert!(a.windows(2).all(|w| w[0] < w[1]) && a[15] < 64);
        assert_eq!(a, pick_scenes(64, 16, &mut ChaCha8Rng::seed_from_u64(1)));
        assert_eq!(
            pick_scenes(9, 16, &mut ChaCha8Rng::seed_from_u64(1)),
            (0..9).collect::<Vec<_>>()
        );
    }

    fn clean_split(size: usize) -> Split {
        let g = crate::nfmp::Generator::new().unwrap();
        let task = Task::ReachIntoHole;
        Split {
            name: "test_2x2".into(),
            n: 2,
            demos: task
                .grid(2)
                .iter()
                .enumerate()
                .map(|(i, p)| g.demo(task, p, size, format!("demo_{i:03}")).unwrap())
                .collect(),
        }
    }

    /// An untrained model (random weights) of the benchmarks' 7 joints, 100 steps and 4 codes.
    fn random_model(size: usize) -> nfmp::NfmpModel {
        let mut cfg = nfmp::NfmpConfig::official(7, size, size, 4, 100);
        cfg.hidden = 8;
        cfg.latent_dim = 4;
        cfg.hyper_hidden = 8;
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        nfmp::NfmpModel::new(&cfg, &mut rng, &candle_core::Device::Cpu).unwrap()
    }

    fn small_infer() -> nfmp::InferConfig {
        nfmp::InferConfig {
            steps: 4,
            pixels_per_scene: 32,
            batch: 4,
            ..crate::nfmp::quick_infer_config()
        }
    }

    #[test]
    fn without_distractors_the_paired_inference_gives_the_same_numbers() {
        // The paired clean inference draws the same pixels as the distractor inference: fed
        // the clean scenes as "distractor" scenes, both must agree exactly.
        let clean = clean_split(16);
        let model = random_model(16);
        let same = DistractorSplit {
            split: clean.name.clone(),
            indices: vec![0, 2, 3],
            demos: [0, 2, 3].iter().map(|&i| clean.demos[i].clone()).collect(),
            objects: vec![Vec::new(); 3],
        };
        let (m, r, _) = evaluate_nfmp(
            &model,
            &clean,
            &same,
            &[1.0, 2.0, 3.0],
            &small_infer(),
            &mut ChaCha8Rng::seed_from_u64(8),
            "t",
        )
        .unwrap();
        assert_eq!(m.distractor_deg, m.paired_clean_deg);
        assert_eq!(m.distractor_deg.len(), 3);
        assert_eq!(m.clean_deg, [1.0, 2.0, 3.0]);
        assert_eq!(r.loss_vs_clean, r.clean_fit_loss_vs_clean);
        assert_eq!(r.loss_vs_clean, r.loss_vs_distracted);
        assert_eq!(r.distractor_pixels, [0, 0, 0]);
    }

    #[test]
    fn the_figure_is_an_svg_and_a_png_of_three_rows_of_four_panels() {
        let clean = clean_split(16);
        let model = random_model(16);
        let cfg = DistractorConfig::default();
        let idx = [0, 1, 2, 3];
        let d = distract_split(
            Task::ReachIntoHole,
            &clean,
            &idx,
            &cfg,
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let (m, r, files) = evaluate_nfmp(
            &model,
            &clean,
            &d,
            &[0.0; 4],
            &small_infer(),
            &mut ChaCha8Rng::seed_from_u64(8),
            "rih_distractors",
        )
        .unwrap();
        assert_eq!(m.distractor_deg.len(), 4);
        assert!(r.distractor_pixels.iter().all(|&n| n > 0), "{r:?}");
        let names: Vec<&str> = files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["rih_distractors.svg", "rih_distractors.png"]);
        // 16-pixel panels scaled by 256 / 16 = 16, 8-pixel gaps: 4 · 256 + 5 · 8 wide,
        // 3 · 256 + 4 · 8 high.
        let png =
            SceneImage::from_png_bytes(&files[1].bytes, std::path::Path::new("f.png")).unwrap();
        assert_eq!((png.width, png.height), (1064, 800));
        // The top-left panel is the first distractor scene, upscaled.
        assert_eq!(
            png.pixel(8 + 5 * 16, 8 + 7 * 16),
            d.demos[0].scene.pixel(5, 7)
        );
        // The bottom-left panel is its clean scene.
        let y = 8 + 2 * (256 + 8) + 5 * 16;
        assert_eq!(png.pixel(y, 8 + 7 * 16), clean.demos[0].scene.pixel(5, 7));
    }
}
