//! SDF scenes with joint-space motions (issue 15 item 2; the analogue of the official real
//! experiment 2, spec `method-nfmp.md` §1.5, §1.6, §6.2–6.3): the scene is a box on the table
//! given by its signed distance, and the Panda's joint trajectory goes from its ready pose to
//! a top-down pre-grasp pose over the box that turns with the box's yaw, so the motion fixes
//! the tool's position and orientation ("6-D").
//!
//! Scene parameters (x, ψ, s): the box's centre x ∈ [−0.05, 0.05] m in the scene frame
//! (world x = 0.5 + x, y = 0), its yaw ψ ∈ [−0.5, 0.5] rad about the vertical and its size
//! factor s ∈ [0.85, 1.15] (half-extents s·(0.06, 0.03, 0.05) m, resting on the table z = 0).
//! x and ψ span a 3 × 3 training grid and a 4 × 4 unseen one; s is drawn per scene from the
//! seeded RNG (uniform), so size varies in both splits without a third grid axis. The
//! variation is moderate on purpose: the low-frequency (L = 2) deformation must relate the
//! shapes (a translation of 0.1 m is below the box's length).
//!
//! The SDF is the closed-form box distance; surface points are uniform on its faces (by area)
//! and volume points uniform in [−0.2, 0.2]² × [−0.02, 0.3] m (the scene frame), with their
//! exact signed distances. The official box [−0.3, 0.3]² × [−0.01, 0.59] would put most
//! targets where the scaled SDF is clipped at 1 (the toy task of `nfmp/tests/shape.rs` sat on a
//! plateau there). The trajectory: one minimum-jerk segment ([`super::tasks::min_jerk_path`])
//! from the ready pose's tool point to the pre-grasp point (world x, 0, 2·half_z + 0.10), the
//! tool's orientation turning from the ready pose's by ψ about the vertical in proportion to
//! the distance travelled; 100 steps, the Panda's damped-least-squares IK in continuity mode
//! ([`Generator::pose_path`]).

use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use nfmp::shape::{
    ShapeDemo, ShapeInferConfig, ShapeModel, ShapeTrainConfig, fit_shape_code, nearest_code,
    train_shape,
};
use nfmp::{CnmpCondition, CnmpConfig, Demonstration, ProMpConfig, SceneImage, Trajectory};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::generate::Generator;
use super::report::{Linearity, linearity_of};
use super::tasks::{STEPS, min_jerk_path};
use crate::error::Context;

/// Range of the box's centre x in the scene frame (m).
pub const X_RANGE: (f64, f64) = (-0.05, 0.05);
/// Range of the box's yaw (rad).
pub const YAW_RANGE: (f64, f64) = (-0.5, 0.5);
/// Range of the box's size factor.
pub const SIZE_RANGE: (f64, f64) = (0.85, 1.15);
/// Half-extents of the box at size factor 1 (m).
pub const HALF: [f64; 3] = [0.06, 0.03, 0.05];
/// The scene frame's origin in the world (robot base) frame (m).
pub const SCENE_ORIGIN: [f64; 3] = [0.5, 0.0, 0.0];
/// The volume samples' box in the scene frame (m): min and max corners.
pub const VOLUME: ([f64; 3], [f64; 3]) = ([-0.2, -0.2, -0.02], [0.2, 0.2, 0.3]);
/// Height of the pre-grasp point above the box's top (m).
pub const APPROACH: f64 = 0.10;

/// One scene's box.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BoxScene {
    /// Centre x in the scene frame (m).
    pub x: f64,
    /// Yaw about the vertical (rad).
    pub yaw: f64,
    /// Size factor of [`HALF`].
    pub size: f64,
}

impl BoxScene {
    /// Half-extents (m).
    pub fn half(&self) -> [f64; 3] {
        HALF.map(|h| h * self.size)
    }

    /// The box's centre in the scene frame (m).
    pub fn centre(&self) -> [f64; 3] {
        [self.x, 0.0, self.half()[2]]
    }

    /// `p` (scene frame) in the box's frame.
    fn box_from_scene(&self, p: [f64; 3]) -> [f64; 3] {
        let c = self.centre();
        let (s, co) = self.yaw.sin_cos();
        let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
        [co * dx + s * dy, -s * dx + co * dy, p[2] - c[2]]
    }

    /// `p` (box frame) in the scene frame.
    fn scene_from_box(&self, p: [f64; 3]) -> [f64; 3] {
        let c = self.centre();
        let (s, co) = self.yaw.sin_cos();
        [
            c[0] + co * p[0] - s * p[1],
            c[1] + s * p[0] + co * p[1],
            c[2] + p[2],
        ]
    }

    /// The exact signed distance of `p` (scene frame, m) to the box, negative inside.
    pub fn sdf(&self, p: [f64; 3]) -> f64 {
        let b = self.box_from_scene(p);
        let h = self.half();
        let q: [f64; 3] = [0, 1, 2].map(|i| b[i].abs() - h[i]);
        let outside = q.iter().map(|v| v.max(0.0).powi(2)).sum::<f64>().sqrt();
        outside + q[0].max(q[1]).max(q[2]).min(0.0)
    }

    /// The parameters (x, ψ, s) as the baselines' task parameters.
    pub fn params(&self) -> Vec<f64> {
        vec![self.x, self.yaw, self.size]
    }
}

/// The boxes of an `n` × `n` grid over x (slowest) and ψ, sizes drawn from `rng`.
pub fn grid(n: usize, rng: &mut ChaCha8Rng) -> Vec<BoxScene> {
    let f = |i: usize, (lo, hi): (f64, f64)| {
        if n <= 1 {
            (lo + hi) / 2.0
        } else {
            lo + (hi - lo) * i as f64 / (n - 1) as f64
        }
    };
    let mut out = Vec::with_capacity(n * n);
    for i in 0..n {
        for k in 0..n {
            out.push(BoxScene {
                x: f(i, X_RANGE),
                yaw: f(k, YAW_RANGE),
                size: rng.random_range(SIZE_RANGE.0..SIZE_RANGE.1),
            });
        }
    }
    out
}

/// `n` points uniform on the box's surface (each face in proportion to its area).
pub fn surface_points(b: &BoxScene, n: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    let h = b.half();
    // Face pairs normal to x, y, z: areas 4·h_y·h_z, 4·h_x·h_z, 4·h_x·h_y (each twice).
    let areas = [h[1] * h[2], h[0] * h[2], h[0] * h[1]];
    let total: f64 = areas.iter().sum();
    (0..n)
        .map(|_| {
            let u = rng.random_range(0.0..total);
            let axis = if u < areas[0] {
                0
            } else if u < areas[0] + areas[1] {
                1
            } else {
                2
            };
            let mut p = [0.0; 3];
            for (i, v) in p.iter_mut().enumerate() {
                *v = if i == axis {
                    if rng.random_bool(0.5) { h[i] } else { -h[i] }
                } else {
                    rng.random_range(-h[i]..h[i])
                };
            }
            b.scene_from_box(p)
        })
        .collect()
}

/// `n` points uniform in [`VOLUME`] with their exact signed distances.
pub fn volume_points(b: &BoxScene, n: usize, rng: &mut ChaCha8Rng) -> Vec<([f64; 3], f64)> {
    let (lo, hi) = VOLUME;
    (0..n)
        .map(|_| {
            let p = [0, 1, 2].map(|i| rng.random_range(lo[i]..hi[i]));
            (p, b.sdf(p))
        })
        .collect()
}

/// The pre-grasp tool pose over box `b` in the world frame: above the top by [`APPROACH`],
/// the ready pose's orientation turned by ψ about the vertical.
pub fn world_from_pregrasp(g: &Generator, b: &BoxScene) -> Isometry3<f64> {
    let top = 2.0 * b.half()[2] + APPROACH;
    let p = Vector3::new(
        SCENE_ORIGIN[0] + b.x,
        SCENE_ORIGIN[1],
        SCENE_ORIGIN[2] + top,
    );
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b.yaw);
    Isometry3::from_parts(Translation3::from(p), turn * g.world_from_start().rotation)
}

/// The 100-step joint trajectory from the ready pose to [`world_from_pregrasp`].
pub fn trajectory(g: &Generator, b: &BoxScene) -> crate::Result<Trajectory> {
    let start = g.world_from_start();
    let goal = world_from_pregrasp(g, b);
    let (p0, p1) = (start.translation.vector, goal.translation.vector);
    let len = (p1 - p0).norm().max(1e-9);
    let targets: Vec<Isometry3<f64>> = min_jerk_path(&[p0, p1], STEPS)
        .into_iter()
        .map(|p| {
            let f = ((p - p0).norm() / len).clamp(0.0, 1.0);
            Isometry3::from_parts(
                Translation3::from(p),
                start.rotation.slerp(&goal.rotation, f),
            )
        })
        .collect();
    g.pose_path(&targets)
        .with_context(|| format!("ik for the sdf scene {b:?}"))
}

/// A scene: its box and its demonstration (SDF samples and joint trajectory).
pub struct Scene {
    /// The box.
    pub params: BoxScene,
    /// Samples and trajectory.
    pub demo: ShapeDemo,
}

/// The scenes of an `n` × `n` grid, `samples` surface and `samples` volume points each.
pub fn scenes(
    g: &Generator,
    n: usize,
    samples: usize,
    rng: &mut ChaCha8Rng,
) -> crate::Result<Vec<Scene>> {
    grid(n, rng)
        .into_iter()
        .map(|b| {
            Ok(Scene {
                params: b,
                demo: ShapeDemo {
                    surface: surface_points(&b, samples, rng),
                    volume: volume_points(&b, samples, rng),
                    trajectory: trajectory(g, &b)?,
                },
            })
        })
        .collect()
}

/// The scenes as demonstrations for the baselines on the task parameters (CNMP, TP-ProMP) and
/// the affine-fit R²: the trajectory and (x, ψ, s); the image is a 1 × 1 placeholder, which
/// these never read.
fn as_demonstrations(scenes: &[Scene]) -> crate::Result<Vec<Demonstration>> {
    scenes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            Ok(Demonstration {
                name: format!("scene_{i:02}"),
                scene: SceneImage::new(1, 1, vec![128; 3])?,
                trajectory: s.demo.trajectory.clone(),
                task_params: Some(s.params.params()),
            })
        })
        .collect()
}

/// Settings of one size of the benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct SdfSizeConfig {
    /// NFMP's training.
    pub train: ShapeTrainConfig,
    /// The scene fit of an unseen scene.
    pub fit: ShapeInferConfig,
    /// Surface and volume samples stored per scene (each).
    pub samples: usize,
    /// CNMP iterations.
    pub cnmp_iterations: usize,
    /// TP-ProMP.
    pub promp: ProMpConfig,
    /// Nodes per axis of the marching-cubes grid over [`VOLUME`].
    pub mesh_resolution: usize,
    /// Unseen scenes reconstructed as meshes.
    pub meshes: usize,
}

/// The settings of one size. Quick: width 64, 32-d codes, 600 epochs of batch 1 (5400 steps),
/// 1024 + 1024 points per step, code weight 1e4 (official 1e6, see the nfmp README), the fit
/// 100 steps of 1024 + 1024 points from the nearest code (start logit 4); full: the official
/// sizes (width 256, 128-d codes, 1500 epochs, 5000 + 5000 points) with the same deviations.
pub fn size_configs(size: crate::Size) -> SdfSizeConfig {
    let mut t = ShapeTrainConfig::official();
    t.w_code = 1e4;
    let mut f = ShapeInferConfig {
        start_logit: 4.0,
        ..ShapeInferConfig::default()
    };
    let mut c = SdfSizeConfig {
        train: t.clone(),
        fit: f.clone(),
        samples: 5000,
        cnmp_iterations: 3000,
        promp: ProMpConfig::default(),
        mesh_resolution: 64,
        meshes: 4,
    };
    match size {
        crate::Size::Smoke => {
            t.hidden = 16;
            t.latent_dim = 8;
            t.hyper_hidden = 8;
            t.epochs = 20;
            t.surface_points = 64;
            t.volume_points = 64;
            t.steps_per_demo = 20;
            f.steps = 5;
            f.surface_points = 64;
            f.volume_points = 64;
            c.samples = 256;
            c.cnmp_iterations = 60;
            c.mesh_resolution = 12;
            c.meshes = 2;
        }
        crate::Size::Quick => {
            t.hidden = 64;
            t.latent_dim = 32;
            t.hyper_hidden = 32;
            t.epochs = 600;
            t.surface_points = 1024;
            t.volume_points = 1024;
            f.steps = 100;
            f.surface_points = 1024;
            f.volume_points = 1024;
            f.c2f_scale = 10.0;
            c.samples = 4000;
            c.cnmp_iterations = 1500;
            c.mesh_resolution = 48;
        }
        crate::Size::Full => {}
    }
    t.c2f_scale = 1500.0 / t.epochs as f64;
    c.train = t;
    c.fit = f;
    c
}

/// One method's result on one split: the mean and worst joint error (degrees).
#[derive(Clone, Debug, Serialize)]
pub struct MethodScore {
    /// The method.
    pub method: String,
    /// Per scene of the split (degrees).
    pub errors_deg: Vec<f64>,
    /// Mean (degrees).
    pub mean_deg: f64,
    /// Worst (degrees).
    pub worst_deg: f64,
}

impl MethodScore {
    fn new(method: &str, errors_deg: Vec<f64>) -> Self {
        let (mean, worst, _) = nfmp::summarise(&errors_deg).unwrap_or((f64::NAN, f64::NAN, 0));
        Self {
            method: method.into(),
            errors_deg,
            mean_deg: mean,
            worst_deg: worst,
        }
    }
}

/// One reconstructed unseen scene.
#[derive(Clone, Debug, Serialize)]
pub struct MeshResult {
    /// Index into the unseen split.
    pub scene: usize,
    /// Its box.
    pub params: BoxScene,
    /// The mesh file, relative to the report's folder.
    pub file: String,
    /// Vertices and triangles.
    pub vertices: usize,
    /// Triangles.
    pub faces: usize,
    /// Mean |analytic SDF| of the box at the mesh's vertices (m).
    pub mean_abs_sdf_at_vertices: f64,
    /// Mean analytic SDF at the vertices (m): positive when the reconstruction is inflated.
    pub mean_sdf_at_vertices: f64,
}

/// The benchmark's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct SdfResult {
    /// The training boxes.
    pub train: Vec<BoxScene>,
    /// The unseen boxes.
    pub test: Vec<BoxScene>,
    /// Per method, the unseen split's joint errors.
    pub test_scores: Vec<MethodScore>,
    /// NFMP on the training scenes (scene-only fit, as on the unseen ones).
    pub train_score: MethodScore,
    /// Unseen scenes whose largest blending weight is above 0.9 (a fall-back to one code).
    pub test_one_hot: usize,
    /// Mean over the unseen scenes of |sdf of the fitted code − analytic SDF| at the volume
    /// points within 0.1 m of the surface (m); the same for the retrieved code.
    pub test_sdf_error: [f64; 2],
    /// The same of each training code on its own scene (m).
    pub train_sdf_error: f64,
    /// R² of the affine fit of the trajectories on (x, ψ, s), per split.
    pub linearity: Vec<Linearity>,
    /// The marching-cubes reconstructions.
    pub meshes: Vec<MeshResult>,
    /// Mean |analytic SDF| at the vertices over every mesh (m); NaN (`null`) without one.
    pub mesh_mean_abs_sdf: f64,
    /// Unseen scenes (of the first [`SdfSizeConfig::meshes`]) whose fitted code's field has
    /// no zero level in the grid, so no mesh.
    pub meshes_missing: Vec<usize>,
    /// Per-epoch losses of NFMP's training (total, sdf, motion; scaled).
    pub train_losses_every_50: Vec<[f64; 3]>,
    /// Seconds: generation, NFMP training, NFMP fits of the unseen scenes, baselines.
    pub seconds: [f64; 4],
}

/// Mean |sdf_at(code) − analytic SDF| over the volume points of `s` within 0.1 m of the
/// surface (m).
fn near_surface_error(model: &ShapeModel, code: &[f32], s: &Scene) -> crate::Result<f64> {
    let pts: Vec<([f64; 3], f64)> = s
        .demo
        .volume
        .iter()
        .filter(|(_, d)| d.abs() < 0.1)
        .copied()
        .collect();
    let xs: Vec<[f64; 3]> = pts.iter().map(|(p, _)| *p).collect();
    let pred = model.sdf_at(code, &xs)?;
    Ok(pts
        .iter()
        .zip(&pred)
        .map(|((_, d), &v)| (v as f64 - d).abs())
        .sum::<f64>()
        / pts.len().max(1) as f64)
}

/// The marching-cubes mesh of `code`'s zero level over [`VOLUME`] (`n` nodes per axis), and
/// the mean |analytic SDF| and mean analytic SDF of `b` at its vertices (m); `None` when the
/// field has no zero level in the grid.
fn reconstruct(
    model: &ShapeModel,
    code: &[f32],
    b: &BoxScene,
    n: usize,
) -> crate::Result<Option<(sdf_data::TriangleMesh, [f64; 2])>> {
    let (lo, hi) = VOLUME;
    let at = |i: usize, k: usize| lo[k] + (hi[k] - lo[k]) * i as f64 / (n - 1).max(1) as f64;
    let mut pts = Vec::with_capacity(n * n * n);
    for iz in 0..n {
        for iy in 0..n {
            for ix in 0..n {
                pts.push([at(ix, 0), at(iy, 1), at(iz, 2)]);
            }
        }
    }
    // One z-slice per call: the full size's 64³ nodes at width 256 in one batch would hold
    // about a gigabyte of activations.
    let mut values = Vec::with_capacity(pts.len());
    for slice in pts.chunks(n * n) {
        values.extend(model.sdf_at(code, slice)?);
    }
    let grid = nf_core::ScalarGrid::new(values, [n; 3], lo, hi)?;
    let mesh = nf_core::extract_isosurface(&grid, 0.0)?;
    if mesh.faces.is_empty() {
        return Ok(None);
    }
    let n_v = mesh.vertices.len() as f64;
    let d: Vec<f64> = mesh.vertices.iter().map(|v| b.sdf(*v)).collect();
    let err = [
        d.iter().map(|v| v.abs()).sum::<f64>() / n_v,
        d.iter().sum::<f64>() / n_v,
    ];
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| Point3::new(v[0], v[1], v[2]))
        .collect();
    Ok(Some((
        sdf_data::TriangleMesh::new(vertices, mesh.faces)?,
        err,
    )))
}

/// Generates the 3 × 3 training and 4 × 4 unseen scenes, trains NFMP's SDF model and the
/// baselines, scores every unseen scene, and writes the meshes of the first
/// [`SdfSizeConfig::meshes`] unseen scenes' fitted codes under `out` (`mesh_unseen_<k>.obj`).
pub fn run(
    g: &Generator,
    cfg: &SdfSizeConfig,
    out: &Path,
    rng: &mut ChaCha8Rng,
    progress: crate::Progress,
) -> crate::Result<SdfResult> {
    let dev = candle_core::Device::Cpu;
    let t0 = std::time::Instant::now();
    let train = scenes(g, 3, cfg.samples, rng)?;
    let test = scenes(g, 4, cfg.samples, rng)?;
    let gen_s = t0.elapsed().as_secs_f64();
    progress(&format!(
        "  sdf scenes: {} training, {} unseen in {gen_s:.1} s; training nfmp ({} epochs)",
        train.len(),
        test.len(),
        cfg.train.epochs
    ));
    let demos: Vec<ShapeDemo> = train.iter().map(|s| s.demo.clone()).collect();
    let (model, report) = train_shape(&demos, &cfg.train, rng, &dev)?;
    let codes = model.embeddings().as_tensor().to_vec2::<f32>()?;
    let mut train_sdf = 0.0;
    for (s, c) in train.iter().zip(&codes) {
        train_sdf += near_surface_error(&model, c, s)? / train.len() as f64;
    }
    progress(&format!(
        "  sdf scenes: trained in {:.1} s; fitting the scenes",
        report.seconds
    ));
    let t1 = std::time::Instant::now();
    let score = |split: &[Scene], rng: &mut ChaCha8Rng| -> crate::Result<_> {
        let mut nfmp_err = Vec::new();
        let mut ret_err = Vec::new();
        let mut fitted = Vec::new();
        let mut one_hot = 0;
        let mut sdf_err = [0.0; 2];
        for s in split {
            let (w, code) = fit_shape_code(&model, &s.demo, &cfg.fit, rng)?;
            if w.iter().any(|&v| v > nfmp::ONE_HOT_WEIGHT) {
                one_hot += 1;
            }
            let truth = &s.demo.trajectory;
            let traj = model.trajectory(&code, truth.t())?;
            nfmp_err.push(nfmp::mean_joint_error_deg(&traj, truth)?);
            let (k, _) = nearest_code(&model, &s.demo)?;
            ret_err.push(nfmp::mean_joint_error_deg(
                &train[k].demo.trajectory,
                truth,
            )?);
            let n = split.len() as f64;
            sdf_err[0] += near_surface_error(&model, &code, s)? / n;
            sdf_err[1] += near_surface_error(&model, &codes[k], s)? / n;
            fitted.push(code);
        }
        Ok((nfmp_err, ret_err, fitted, one_hot, sdf_err))
    };
    let (train_err, _, _, _, _) = score(&train, rng)?;
    let (nfmp_err, ret_err, fitted, one_hot, sdf_err) = score(&test, rng)?;
    let fit_s = t1.elapsed().as_secs_f64();
    progress(&format!(
        "  sdf scenes: fitted in {fit_s:.1} s; baselines and meshes"
    ));
    let t2 = std::time::Instant::now();
    let train_d = as_demonstrations(&train)?;
    let test_d = as_demonstrations(&test)?;
    let mut cc = CnmpConfig::new(CnmpCondition::TaskParams);
    cc.iterations = cfg.cnmp_iterations;
    let cnmp = nfmp::train_cnmp(&train_d, &cc, rng, &dev)?;
    let promp = nfmp::fit_tp_promp(&train_d, &cfg.promp)?;
    let (mut cnmp_err, mut promp_err) = (Vec::new(), Vec::new());
    for d in &test_d {
        cnmp_err.push(nfmp::mean_joint_error_deg(
            &cnmp.predict(d)?,
            &d.trajectory,
        )?);
        let p = promp.predict(
            d.task_params.as_deref().unwrap_or_default(),
            d.trajectory.t(),
        )?;
        promp_err.push(nfmp::mean_joint_error_deg(&p, &d.trajectory)?);
    }
    let linearity = vec![
        linearity_of("train_3x3", &train_d)?,
        linearity_of("test_4x4", &test_d)?,
    ];
    let base_s = t2.elapsed().as_secs_f64();
    let mut meshes = Vec::new();
    let mut missing = Vec::new();
    for (k, (s, code)) in test.iter().zip(&fitted).take(cfg.meshes).enumerate() {
        let Some((mesh, err)) = reconstruct(&model, code, &s.params, cfg.mesh_resolution)? else {
            missing.push(k);
            progress(&format!(
                "  sdf scenes: unseen scene {k}: no zero level in the grid, no mesh"
            ));
            continue;
        };
        let file = format!("mesh_unseen_{k}.obj");
        std::fs::create_dir_all(out).map_err(|e| crate::Error::io("creating", out, e))?;
        sdf_data::write_mesh(&out.join(&file), &mesh)?;
        meshes.push(MeshResult {
            scene: k,
            params: s.params,
            file,
            vertices: mesh.vertices.len(),
            faces: mesh.faces.len(),
            mean_abs_sdf_at_vertices: err[0],
            mean_sdf_at_vertices: err[1],
        });
    }
    let mesh_mean = if meshes.is_empty() {
        f64::NAN
    } else {
        meshes
            .iter()
            .map(|m| m.mean_abs_sdf_at_vertices)
            .sum::<f64>()
            / meshes.len() as f64
    };
    Ok(SdfResult {
        train: train.iter().map(|s| s.params).collect(),
        test: test.iter().map(|s| s.params).collect(),
        test_scores: vec![
            MethodScore::new("NFMP (SDF scene fit)", nfmp_err),
            MethodScore::new(
                "retrieval (training code with the smallest SDF loss)",
                ret_err,
            ),
            MethodScore::new("CNMP (task parameters)", cnmp_err),
            MethodScore::new("TP-ProMP (task parameters)", promp_err),
        ],
        train_score: MethodScore::new("NFMP (SDF scene fit), training scenes", train_err),
        test_one_hot: one_hot,
        test_sdf_error: sdf_err,
        train_sdf_error: train_sdf,
        linearity,
        meshes,
        mesh_mean_abs_sdf: mesh_mean,
        meshes_missing: missing,
        train_losses_every_50: report.epochs.iter().step_by(50).copied().collect(),
        seconds: [gen_s, report.seconds, fit_s, base_s],
    })
}

impl SdfResult {
    /// The report section (markdown).
    pub fn section(&self, cfg: &SdfSizeConfig) -> String {
        use std::fmt::Write as _;
        let t = &cfg.train;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "## SDF scenes with joint-space motions (issue 15 item 2)\n\n\
             The benchmark (`crates/experiments/src/nfmp/sdf_scenes.rs`): a box on the table, its centre x ∈ [{:.2}, {:.2}] m and yaw ψ ∈ [{:.1}, {:.1}] rad on a 3 × 3 training grid and a 4 × 4 unseen one, its size factor s ∈ [{:.2}, {:.2}] drawn per scene; the scene is the box's exact signed distance ({} surface and {} volume samples per scene), the motion the Panda's 7-joint trajectory (100 steps) from its ready pose to a top-down pre-grasp {:.2} m over the box, turned by ψ. \
             `nfmp::shape` trains one code per scene, an SDF template warped by a generated low-frequency deformation and the joint-space motion field (width {}, {}-d codes, {} epochs of batch {}, {} + {} SDF points and {} trajectory samples per step, code weight {:.0e}; {:.1} s). \
             Each scene's code is then fitted on its SDF samples alone ({} steps of {} + {} points, start logit {} on the nearest code; {:.1} s for the training and unseen scenes).\n",
            X_RANGE.0,
            X_RANGE.1,
            YAW_RANGE.0,
            YAW_RANGE.1,
            SIZE_RANGE.0,
            SIZE_RANGE.1,
            cfg.samples,
            cfg.samples,
            APPROACH,
            t.hidden,
            t.latent_dim,
            t.epochs,
            t.batch_size,
            t.surface_points,
            t.volume_points,
            t.steps_per_demo,
            t.w_code,
            self.seconds[1],
            cfg.fit.steps,
            cfg.fit.surface_points,
            cfg.fit.volume_points,
            cfg.fit.start_logit,
            self.seconds[2],
        );
        let _ = writeln!(
            s,
            "| method (16 unseen scenes) | mean joint error | worst |\n|---|---|---|"
        );
        for m in &self.test_scores {
            let _ = writeln!(
                s,
                "| {} | {:.2}° | {:.2}° |",
                m.method, m.mean_deg, m.worst_deg
            );
        }
        let _ = writeln!(
            s,
            "\nNFMP on the 9 training scenes (scene-only fit): {:.2}° mean, {:.2}° worst. Unseen scenes fitted to a single code (largest weight > {}): {} of {}. \
             SDF error near the surface (volume points within 0.1 m, mean |predicted − exact|): training codes on their own scenes {:.1} mm; unseen scenes, fitted code {:.1} mm, retrieved code {:.1} mm.\n",
            self.train_score.mean_deg,
            self.train_score.worst_deg,
            nfmp::ONE_HOT_WEIGHT,
            self.test_one_hot,
            self.test.len(),
            self.train_sdf_error * 1e3,
            self.test_sdf_error[0] * 1e3,
            self.test_sdf_error[1] * 1e3,
        );
        let lin: Vec<String> = self
            .linearity
            .iter()
            .map(|l| {
                format!(
                    "{} R² = {:.4} (fit error {:.2}°)",
                    l.split, l.r2, l.fit_error_deg
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "Linearity of the trajectories in (x, ψ, s) (least-squares affine map, fitted and scored on each split): {}. TP-ProMP is an affine map of this kind, so the closer R² is to 1, the more the benchmark favours it.\n",
            lin.join("; ")
        );
        let _ = writeln!(
            s,
            "Marching-cubes reconstructions (`nf_core::extract_isosurface`, level 0, {}³ nodes over the sample box) of the fitted codes of the first {} unseen scenes; the mean |exact SDF| of the box at the mesh vertices over all of them is {:.1} mm.\n",
            cfg.mesh_resolution,
            cfg.meshes,
            self.mesh_mean_abs_sdf * 1e3,
        );
        if !self.meshes_missing.is_empty() {
            let _ = writeln!(
                s,
                "No mesh for unseen scenes {:?}: the fitted code's field has no zero level in the grid.\n",
                self.meshes_missing
            );
        }
        let _ = writeln!(
            s,
            "| mesh | box (x m, ψ rad, s) | vertices | triangles | mean \\|exact SDF\\| at the vertices | mean exact SDF (signed; > 0: larger than the box) |\n|---|---|---|---|---|---|"
        );
        for m in &self.meshes {
            let _ = writeln!(
                s,
                "| `{}` | ({:.3}, {:.3}, {:.3}) | {} | {} | {:.1} mm | {:+.1} mm |",
                m.file,
                m.params.x,
                m.params.yaw,
                m.params.size,
                m.vertices,
                m.faces,
                m.mean_abs_sdf_at_vertices * 1e3,
                m.mean_sdf_at_vertices * 1e3
            );
        }
        s
    }
}

/// `cargo xtask reproduce-paper nfmp-sdf`: the benchmark at `ctx.size`, report
/// `<out>/nfmp-sdf/REPORT.md`, every number in `results.json` beside it, the meshes. No preset
/// file: the sizes are [`size_configs`].
pub fn reproduce_sdf(
    ctx: &crate::Reproduction,
    progress: crate::Progress,
) -> crate::Result<crate::Outcome> {
    use rand::SeedableRng;
    let start = std::time::Instant::now();
    let cfg = size_configs(ctx.size);
    let out = ctx.out_root.join("nfmp-sdf");
    progress(&format!(
        "sdf scenes: {} epochs on 9 scenes, then 16 unseen scenes",
        cfg.train.epochs
    ));
    let g = Generator::new()?;
    let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed);
    let r = run(&g, &cfg, &out, &mut rng, progress)?;
    let section = r.section(&cfg);
    let seconds = start.elapsed().as_secs_f64();
    let json = serde_json::json!({
        "mode": format!("{:?}", ctx.size),
        "seed": ctx.seed,
        "commit": ctx.commit,
        "seconds": seconds,
        "config": cfg,
        "result": r,
    });
    let report = super::two_sided::write_outputs(
        &out,
        "SDF scenes with joint-space motions",
        ctx,
        seconds,
        &json,
        &section,
    )?;
    let m = |k: usize| r.test_scores[k].mean_deg;
    let summary = format!(
        "sdf scenes: NFMP {:.2}°, retrieval {:.2}°, CNMP {:.2}°, TP-ProMP {:.2}° on 16 unseen; meshes {:.1} mm",
        m(0),
        m(1),
        m(2),
        m(3),
        r.mesh_mean_abs_sdf * 1e3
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
    use rand::SeedableRng;

    #[test]
    fn the_box_sdf_matches_hand_computed_distances() {
        let b = BoxScene {
            x: 0.0,
            yaw: 0.0,
            size: 1.0,
        };
        // Centre (0, 0, 0.05); half-extents (0.06, 0.03, 0.05).
        assert!((b.sdf([0.0, 0.0, 0.05]) + 0.03).abs() < 1e-12);
        assert!((b.sdf([0.16, 0.0, 0.05]) - 0.10).abs() < 1e-12);
        assert!((b.sdf([0.0, 0.0, 0.2]) - 0.10).abs() < 1e-12);
        // Beyond a corner: the Euclidean distance to it.
        let d = b.sdf([0.09, 0.07, 0.14]);
        assert!((d - (0.03f64.powi(2) + 0.04f64.powi(2) + 0.04f64.powi(2)).sqrt()).abs() < 1e-12);
        // A quarter turn swaps the extents along x and y.
        let r = BoxScene {
            yaw: std::f64::consts::FRAC_PI_2,
            ..b
        };
        assert!((r.sdf([0.0, 0.16, 0.05]) - 0.10).abs() < 1e-12);
        assert!((r.sdf([0.13, 0.0, 0.05]) - 0.10).abs() < 1e-12);
    }

    #[test]
    fn surface_samples_are_on_the_surface_and_volume_samples_carry_their_distance() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b = BoxScene {
            x: 0.03,
            yaw: 0.4,
            size: 1.1,
        };
        for p in surface_points(&b, 500, &mut rng) {
            assert!(b.sdf(p).abs() < 1e-12, "{p:?}: {}", b.sdf(p));
        }
        let (lo, hi) = VOLUME;
        let vol = volume_points(&b, 500, &mut rng);
        assert!(vol.iter().any(|(_, d)| *d < 0.0));
        for (p, d) in vol {
            assert!((0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i]));
            assert_eq!(d, b.sdf(p));
        }
    }

    #[test]
    fn the_trajectory_ends_at_the_pregrasp_pose_of_its_box() {
        let g = Generator::new().unwrap();
        let b = BoxScene {
            x: 0.05,
            yaw: -0.5,
            size: 0.9,
        };
        let tr = trajectory(&g, &b).unwrap();
        assert_eq!((tr.steps(), tr.dof()), (STEPS, 7));
        let chain = robot_io::panda_arm(0.04).unwrap();
        let link = chain.link_index(robot_io::PANDA_TCP_LINK).unwrap();
        let last = tr.row(tr.steps() - 1).to_vec();
        let pose = chain.link_pose(&last, link).unwrap();
        // Position: above the box top by the approach height; orientation: the ready pose's
        // turned by −0.5 rad about the vertical.
        let want = [0.55, 0.0, 2.0 * 0.05 * 0.9 + APPROACH];
        for (k, w) in want.iter().enumerate() {
            assert!((pose.translation.vector[k] - w).abs() < 1e-4, "{pose:?}");
        }
        let rel = pose.rotation * g.world_from_start().rotation.inverse();
        let (axis, angle) = rel.axis_angle().unwrap();
        assert!(
            (angle - 0.5).abs() < 1e-3 && (axis.z + 1.0).abs() < 1e-3,
            "{rel:?}"
        );
    }

    #[test]
    fn a_smoke_run_scores_every_unseen_scene_and_writes_its_meshes() {
        let cfg = size_configs(crate::Size::Smoke);
        let g = Generator::new().unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let r = run(&g, &cfg, dir.path(), &mut rng, &mut |_| {}).unwrap();
        assert_eq!((r.train.len(), r.test.len()), (9, 16));
        for m in &r.test_scores {
            assert_eq!(m.errors_deg.len(), 16);
            assert!(m.mean_deg.is_finite() && m.worst_deg >= m.mean_deg);
        }
        for m in &r.meshes {
            assert!(dir.path().join(&m.file).is_file());
        }
        let md = r.section(&cfg);
        assert!(md.contains("| TP-ProMP (task parameters) |"), "{md}");
        assert_eq!(r.linearity.len(), 2);
    }
}
