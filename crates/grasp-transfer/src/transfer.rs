//! Transfer of the demonstrated grasp onto a novel point cloud (method spec §5).
//!
//! Chain of transforms, points right to left:
//! `canonical ← P_h (learnable a·exp(ξ)) ← I_h (fixed random similarity) ← B_h⁻¹ (base frame)
//! ← S (unit-sphere normalisation) ← world`, so
//! `world_from_canonical = S⁻¹ · B_h · I_h⁻¹ · P_h⁻¹` and the grasp is
//! `world_from_gripper = rigid(world_from_canonical · canonical_from_grasp · F_h)`, with `F_h` the
//! flip of the base frame (so a flipped hypothesis returns the candidate's orientation) and the
//! scale stripped by polar decomposition.
//!
//! Beyond the official code: with no candidate frame the whole object is searched (candidate
//! centres by farthest-point sampling of the cloud × random orientations × both flips), and
//! hypotheses are pruned by successive halving during the first half of the steps down to
//! `search_keep`; the final list is deduplicated and checked for collisions of the open gripper.

use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use nf_core::FusedAdam;
use nf_core::ParamGroup;

use crate::config::{SearchApproach, TransferConfig};
use crate::error::{Error, Result, TensorContext};
use crate::frames::{
    UnitSphere, bbox, flip_x, grasp_rotation_error, se3_exp, strip_scale, translation_error,
};
use crate::gripper::colliding_points;
use crate::model::FieldNet;
use crate::model::{f64_from_tensor, to_canonical};
use crate::part_model::PartModel;

/// One transferred grasp.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Grasp {
    /// The grasp in the world frame (metres), gripper approaching along its +x.
    pub world_from_gripper: Isometry3<f64>,
    /// Selection score: w_sdf · mean clamped L1 + w_latent · mean z² (lower is better).
    pub fit_loss: f64,
    /// The fitted latent code.
    pub latent: Vec<f32>,
    /// The similarity mapping the canonical frame into the world (for drawing the local surface).
    pub world_from_canonical: Matrix4<f64>,
    /// Whether the hypothesis started from the flipped base frame.
    pub flipped: bool,
    /// Index of the candidate frame (`None` for the automatic search).
    pub candidate: Option<usize>,
    /// Cloud points inside the open gripper (`None` when not checked).
    pub colliding_points: Option<usize>,
    /// Observed points (of the possibly subsampled cloud) inside the fitted local ball: how
    /// much of the cloud supports the fit.
    #[serde(default)]
    pub support: usize,
    /// Reconstructed local surface in the world frame: vertices (empty when not requested).
    pub surface_vertices: Vec<[f64; 3]>,
    /// Reconstructed local surface: triangles.
    pub surface_triangles: Vec<[usize; 3]>,
}

/// What [`transfer`] returns.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct TransferResult {
    /// Grasps, best first (deduplicated; colliding ones removed if configured).
    pub grasps: Vec<Grasp>,
    /// Hypotheses fitted at the start.
    pub hypotheses: usize,
    /// Grasps removed because the open gripper collided with the cloud.
    pub removed_for_collision: usize,
    /// Mean loss over the hypotheses alive at each step.
    pub loss_curve: Vec<f64>,
    /// Hypotheses alive (fitted) at each step: successive halving shrinks it.
    #[serde(default)]
    pub alive_per_step: Vec<usize>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// A hypothesis' fixed part: base frame and random start.
#[derive(Clone)]
struct Hypothesis {
    /// `normalised_from_base` (rigid).
    base: Isometry3<f64>,
    flipped: bool,
    candidate: Option<usize>,
    /// Random start similarity `x ↦ s R x + t`.
    start: Matrix4<f64>,
    start_scale: f64,
    /// Observed points in the hypothesis' input frame `I B⁻¹ S p`.
    observed: Vec<[f32; 3]>,
    /// Free-space points in the same frame.
    free: Vec<[f32; 3]>,
}

/// Checks a cloud for the failure modes users hit: too few points, non-finite values, points on a
/// line ([`sdf_data::check_not_degenerate`]), an extent that is not
/// that of an object in metres.
pub fn validate_cloud(cloud: &[Point3<f64>], config: &TransferConfig) -> Result<()> {
    if cloud.len() < config.min_points {
        return Err(Error::TooFewPoints {
            got: cloud.len(),
            need: config.min_points,
        });
    }
    if let Some((index, p)) = cloud
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
    {
        return Err(Error::NonFinitePoint {
            index,
            x: p.x,
            y: p.y,
            z: p.z,
        });
    }
    // A cloud on a line fixes no pose (issue 18: 60 collinear points got 3 grasps).
    sdf_data::check_not_degenerate(cloud, "the point cloud").map_err(|source| Error::Geometry {
        context: "checking the point cloud",
        source: Box::new(source),
    })?;
    let (lo, hi) = bbox(cloud).unwrap_or((Point3::origin(), Point3::origin()));
    let extent = (hi - lo).max();
    let (min_m, max_m) = config.extent_range_m;
    if !(min_m..=max_m).contains(&extent) {
        let hint = if extent > max_m && (min_m * 1000.0..=max_m * 1000.0).contains(&extent) {
            ", is it in millimetres? divide by 1000".to_string()
        } else if extent < min_m {
            ", are all points (nearly) the same?".to_string()
        } else {
            String::new()
        };
        return Err(Error::ImplausibleExtent {
            extent_m: extent,
            min_m,
            max_m,
            hint,
        });
    }
    Ok(())
}

/// How far (metres) a candidate frame's origin may lie from the nearest point of `cloud`: the
/// reach of the largest local ball a hypothesis starts with. The cloud is normalised to the unit
/// sphere about its mean (radius `R` metres, its farthest point); a hypothesis' ball has radius
/// `radius / s` there at start scale `s`, its centre shifted by the start twist's translation
/// (3 σ covers it), so no start ball reaches a cloud point beyond
/// `(radius + 3 σ) / s_min · R`. A candidate farther away than that fits nothing of the
/// object: the fit falls back to the whole cloud and maps the model's grasp to wherever the
/// far-away frame puts it (a "grasp" 10⁶ m away for a frame 1 km off).
pub fn candidate_reach_m(cloud: &[Point3<f64>], config: &TransferConfig) -> Option<f64> {
    let norm = UnitSphere::of_cloud(cloud)?;
    Some((config.radius + 3.0 * config.init_twist_std) / config.init_scale_range.0 / norm.scale)
}

/// Refuses candidate frames that are not rigid and finite, or whose origin is farther from the
/// cloud than [`candidate_reach_m`], naming the distance.
pub fn validate_candidates(
    cloud: &[Point3<f64>],
    candidates: &[Isometry3<f64>],
    config: &TransferConfig,
) -> Result<()> {
    let Some(reach) = candidate_reach_m(cloud, config) else {
        return Ok(()); // validate_cloud refuses such a cloud first
    };
    for (i, c) in candidates.iter().enumerate() {
        let t = c.translation.vector;
        let q = c.rotation.coords;
        if !t.iter().chain(q.iter()).all(|v| v.is_finite()) {
            return Err(Error::NonFiniteCandidate { index: i });
        }
        let origin = Point3::from(t);
        let nearest = cloud
            .iter()
            .map(|p| (p - origin).norm())
            .fold(f64::INFINITY, f64::min);
        if nearest > reach {
            return Err(Error::CandidateFarFromCloud {
                index: i,
                distance_m: nearest,
                reach_m: reach,
            });
        }
    }
    Ok(())
}

fn farthest_point_sampling(
    points: &[Point3<f64>],
    k: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Point3<f64>> {
    let mut out = vec![points[rng.random_range(0..points.len())]];
    let mut dist: Vec<f64> = points.iter().map(|p| (p - out[0]).norm_squared()).collect();
    while out.len() < k.min(points.len()) {
        let (i, _) = dist.iter().enumerate().fold(
            (0, -1.0),
            |acc, (i, &d)| if d > acc.1 { (i, d) } else { acc },
        );
        out.push(points[i]);
        for (d, p) in dist.iter_mut().zip(points) {
            *d = d.min((p - points[i]).norm_squared());
        }
    }
    out
}

/// The principal directions of the `k` nearest points of `points` to `c` (PCA), least
/// variance first: the first is the outward unit normal, signed to point away from the cloud's
/// centroid `centroid`. `None` when the neighbourhood is degenerate.
fn local_axes(
    points: &[Point3<f64>],
    c: &Point3<f64>,
    centroid: &Point3<f64>,
    k: usize,
) -> Option<[nalgebra::Vector3<f64>; 3]> {
    let mut d: Vec<(f64, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| ((p - c).norm_squared(), i))
        .collect();
    let k = k.clamp(3, points.len());
    d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    let near: Vec<&Point3<f64>> = d[..k].iter().map(|&(_, i)| &points[i]).collect();
    let mean = near
        .iter()
        .fold(nalgebra::Vector3::zeros(), |m, p| m + p.coords)
        / k as f64;
    let cov = near.iter().fold(nalgebra::Matrix3::zeros(), |m, p| {
        let v = p.coords - mean;
        m + v * v.transpose()
    });
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let axis = |i: usize| {
        eig.eigenvectors
            .column(order[i])
            .into_owned()
            .try_normalize(1e-12)
    };
    let n = axis(0)?;
    let n = if n.dot(&(c - centroid)) < 0.0 { -n } else { n };
    Some([n, axis(1)?, axis(2)?])
}

/// The frame at `c` whose approach axis `x` is `−normal` (into the surface, the convention of
/// every part frame: the gripper approaches along +x), turned by `roll` about `x`.
fn approach_frame(c: &Point3<f64>, normal: &nalgebra::Vector3<f64>, roll: f64) -> Isometry3<f64> {
    let x = -normal;
    let helper = if x.z.abs() < 0.9 {
        nalgebra::Vector3::z()
    } else {
        nalgebra::Vector3::x()
    };
    let y0 = helper.cross(&x).normalize();
    let z0 = x.cross(&y0);
    let y = y0 * roll.cos() + z0 * roll.sin();
    let z = x.cross(&y);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(c.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    let q = nalgebra::Quaternion::new(n.sample(rng), n.sample(rng), n.sample(rng), n.sample(rng));
    UnitQuaternion::from_quaternion(q)
}

/// Unsigned distance from each of `queries` to the nearest of `points` (brute force, parallel).
fn unsigned_distances(queries: &[Point3<f64>], points: &[Point3<f64>]) -> Vec<f64> {
    queries
        .par_iter()
        .map(|q| {
            points
                .iter()
                .map(|p| (p - q).norm_squared())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .collect()
}

/// Hypothesis slots best first: those with `support` (observed points in their ball) inside
/// `range` before the others, each group by increasing `score`.
fn ranking(score: &[f64], support: &[usize], range: (usize, usize)) -> Vec<usize> {
    let out = |k: usize| support[k] < range.0 || support[k] > range.1;
    let mut order: Vec<usize> = (0..score.len()).collect();
    order.sort_by(|&a, &b| out(a).cmp(&out(b)).then(score[a].total_cmp(&score[b])));
    order
}

fn to_f32(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// Per-hypothesis learned pose in f64: (rigid exp(ξ), isotropic a).
fn learned(twists: &[f64], scales: &[f64], h: usize) -> (Isometry3<f64>, f64) {
    let xi = [
        twists[6 * h],
        twists[6 * h + 1],
        twists[6 * h + 2],
        twists[6 * h + 3],
        twists[6 * h + 4],
        twists[6 * h + 5],
    ];
    (se3_exp(&xi), scales[h])
}

/// Draws the step's samples of every alive hypothesis, `ns` observed and `nf` free-space points
/// each: `(coords (H·n·3), targets (H·n), observed points inside each ball (H))`. `twists` and
/// `scales` hold the current values of all hypotheses (alive or not).
#[allow(clippy::too_many_arguments)]
fn draw(
    hyps: &[Hypothesis],
    alive: &[usize],
    twists: &[f64],
    scales: &[f64],
    free_udf: &[f64],
    (ns, nf): (usize, usize),
    config: &TransferConfig,
    rng: &mut ChaCha8Rng,
) -> (Vec<f32>, Vec<f32>, Vec<usize>) {
    let mut support = Vec::with_capacity(alive.len());
    let mut coords = Vec::with_capacity(alive.len() * (ns + nf) * 3);
    let mut targets = Vec::with_capacity(alive.len() * (ns + nf));
    for &h in alive {
        let hyp = &hyps[h];
        let (rigid, a) = learned(twists, scales, h);
        let inside = |p: &[f32; 3]| {
            let q = rigid * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            q.coords.norm() * a.abs() < config.radius
        };
        let obs: Vec<usize> = (0..hyp.observed.len())
            .filter(|&k| inside(&hyp.observed[k]))
            .collect();
        let free: Vec<usize> = (0..hyp.free.len())
            .filter(|&k| inside(&hyp.free[k]))
            .collect();
        support.push(obs.len());
        // An empty ball falls back to the whole set: the hypothesis then scores badly instead of
        // fitting a single repeated point (the official fallback).
        let obs_all: Vec<usize>;
        let obs = if obs.is_empty() {
            obs_all = (0..hyp.observed.len()).collect();
            &obs_all
        } else {
            &obs
        };
        let free_all: Vec<usize>;
        let free = if free.is_empty() {
            free_all = (0..hyp.free.len()).collect();
            &free_all
        } else {
            &free
        };
        for _ in 0..ns {
            coords.extend_from_slice(&hyp.observed[obs[rng.random_range(0..obs.len())]]);
        }
        targets.extend(std::iter::repeat_n(0.0, ns));
        // Quirk 1 fixed: distances grow by the start scale and the learned scale.
        let k = (hyp.start_scale * a.abs()) as f32;
        for _ in 0..nf {
            let j = free[rng.random_range(0..free.len())];
            coords.extend_from_slice(&hyp.free[j]);
            targets.push(free_udf[j] as f32 * k);
        }
    }
    (coords, targets, support)
}

/// The fitted variables of all hypotheses (pruned ones stay in the tensors but get no
/// gradient), so the optimiser keeps every alive hypothesis' moments through successive halving.
struct FitState {
    latents: Var,
    twists: Var,
    scales: Var,
    adam: FusedAdam,
}

impl FitState {
    fn new(h: usize, latent_dim: usize, lr: f64, dev: &Device) -> Result<Self> {
        let z = Var::zeros((h, latent_dim), candle_core::DType::F32, dev).ctx("fit latents")?;
        let xi = Var::zeros((h, 6), candle_core::DType::F32, dev).ctx("fit twists")?;
        let a = Var::ones((h, 1), candle_core::DType::F32, dev).ctx("fit scales")?;
        let adam = FusedAdam::new(vec![ParamGroup::new(
            vec![z.clone(), xi.clone(), a.clone()],
            lr,
        )])
        .ctx("fit adam")?;
        Ok(Self {
            latents: z,
            twists: xi,
            scales: a,
            adam,
        })
    }

    /// Latents `(H, l)`, twists `(H, 6)` and scales `(H, 1)` of the hypotheses `alive`
    /// (all rows, without a copy, when every hypothesis is alive).
    fn rows(&self, alive: &[usize]) -> Result<(Tensor, Tensor, Tensor)> {
        let all = (
            self.latents.as_tensor().clone(),
            self.twists.as_tensor().clone(),
            self.scales.as_tensor().clone(),
        );
        if alive.len() == self.latents.dims()[0] {
            return Ok(all);
        }
        let idx = Tensor::from_vec(
            alive.iter().map(|&k| k as u32).collect::<Vec<_>>(),
            alive.len(),
            self.latents.device(),
        )
        .ctx("alive")?;
        let pick = |t: &Tensor| t.index_select(&idx, 0).ctx("select alive");
        Ok((pick(&all.0)?, pick(&all.1)?, pick(&all.2)?))
    }
}

/// Per-hypothesis losses: `(total for the optimiser, per-hypothesis selection score (H))`.
fn losses(
    net: &FieldNet,
    st: &FitState,
    alive: &[usize],
    coords: &Tensor,
    targets: &Tensor,
    config: &TransferConfig,
) -> Result<(Tensor, Tensor)> {
    let (z, xi, a) = st.rows(alive)?;
    let x = to_canonical(coords, &xi, &a)?;
    let f = net.sdf(&z, &x, net.config.all_bands())?;
    // Per hypothesis mean |clamp₀.₅(|f|) − clamp₀.₅(|u|)| (spec §3), one fused op for f32 CPU.
    let l1 = nf_core::fused::Loss::UnsignedClampedL1 { delta: 0.5 }
        .per_instance(&f, targets)
        .ctx("unsigned clamped l1")?;
    let z2 = z.sqr().ctx("z2")?.mean(1).ctx("z2 mean")?;
    let score =
        ((&l1 * config.w_sdf).ctx("w")? + (&z2 * config.w_latent).ctx("w")?).ctx("score")?;
    let prior = ((a - 1.0)
        .ctx("a-1")?
        .sqr()
        .ctx("sq")?
        .mean_all()
        .ctx("mean")?
        * config.w_scale)
        .ctx("w")?;
    let total = (score.mean_all().ctx("mean")? + prior).ctx("total")?;
    Ok((total, score))
}

/// Fits `model` to `cloud` (world frame, metres) and returns grasps in the world frame, best
/// first. `candidates` are candidate part frames in the world frame (`world_from_candidate`);
/// none → automatic search over the whole object.
///
/// The steps, in the order they draw from the seeded random stream: `check_inputs`,
/// `Prepared::new` (subsampling, normalisation, free-space samples), `base_frames`,
/// `start_hypotheses`, `Fit::run` (the optimisation with successive halving), `Fit::select`
/// (fresh samples, ranking, deduplication, collisions), then the local surfaces.
pub fn transfer(
    model: &PartModel,
    cloud: &[Point3<f64>],
    candidates: &[Isometry3<f64>],
    config: &TransferConfig,
) -> Result<TransferResult> {
    let start_time = Instant::now();
    check_inputs(cloud, candidates, config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let dev = model.latents.device().clone();
    let mut prepared = Prepared::new(cloud, config, &mut rng)?;
    let auto = candidates.is_empty();
    let bases = base_frames(&prepared, candidates, config, &mut rng);
    let restarts = if auto { 1 } else { config.restarts };
    let hyps = start_hypotheses(&bases, restarts, &prepared, config, &mut rng);
    let n_hyp = hyps.len();
    // The hypernetwork is frozen at test time (spec §5): no gradient reaches it.
    let mut fit = Fit {
        net: model.net.frozen()?,
        st: FitState::new(n_hyp, model.net.config.latent_dim, config.lr, &dev)?,
        alive: (0..n_hyp).collect(),
        keep: keep_target(n_hyp, candidates.len(), config),
        hyps,
        free_udf: std::mem::take(&mut prepared.free_udf),
        support_range: support_range(auto, prepared.pn.len(), config),
        selection_draws: if auto {
            config.search_selection_draws
        } else {
            1
        },
        dev,
    };
    let prune_at = pruning_steps(n_hyp, fit.keep, config);
    let (loss_curve, alive_per_step) = fit.run(prune_at, config, &mut rng)?;
    let (mut grasps, removed) = fit.select(model, &prepared.norm, cloud, config, &mut rng)?;
    if config.mesh_resolution >= 2 {
        for g in &mut grasps {
            let (v, t) = local_surface(
                model,
                &g.latent,
                &g.world_from_canonical,
                config.mesh_resolution,
                config.mesh_level,
            )?;
            g.surface_vertices = v;
            g.surface_triangles = t;
        }
    }
    Ok(TransferResult {
        grasps,
        hypotheses: n_hyp,
        removed_for_collision: removed,
        loss_curve,
        alive_per_step,
        seconds: start_time.elapsed().as_secs_f64(),
    })
}

/// Checks the configuration, the cloud and the candidate frames before any work.
fn check_inputs(
    cloud: &[Point3<f64>],
    candidates: &[Isometry3<f64>],
    config: &TransferConfig,
) -> Result<()> {
    config.validate()?;
    validate_cloud(cloud, config)?;
    if !candidates.is_empty() {
        config.check_hypotheses(
            candidates
                .len()
                .saturating_mul(2)
                .saturating_mul(config.restarts),
            &format!("{} candidate frames", candidates.len()),
        )?;
    }
    validate_candidates(cloud, candidates, config)
}

/// The cloud as the fit sees it: subsampled, normalised to the unit sphere, with free-space
/// samples and their unsigned distances to it.
struct Prepared {
    /// The normalisation `S` (world → normalised).
    norm: UnitSphere,
    /// The (subsampled) cloud in the normalised frame.
    pn: Vec<Point3<f64>>,
    /// Free-space samples in the normalised frame.
    free: Vec<Point3<f64>>,
    /// Unsigned distance of each free-space sample to `pn`.
    free_udf: Vec<f64>,
}

impl Prepared {
    fn new(cloud: &[Point3<f64>], config: &TransferConfig, rng: &mut ChaCha8Rng) -> Result<Self> {
        // Subsample for speed.
        let mut pts: Vec<Point3<f64>> = cloud.to_vec();
        if pts.len() > config.max_points {
            for i in 0..config.max_points {
                let j = rng.random_range(i..pts.len());
                pts.swap(i, j);
            }
            pts.truncate(config.max_points);
        }
        let norm = UnitSphere::of_cloud(&pts).ok_or(Error::ImplausibleExtent {
            extent_m: 0.0,
            min_m: config.extent_range_m.0,
            max_m: config.extent_range_m.1,
            hint: ", all points coincide".into(),
        })?;
        let pn: Vec<Point3<f64>> = pts.iter().map(|p| norm.apply(p)).collect();
        // Free-space samples: the bbox enlarged by the margin, but not below the object.
        let (lo, hi) = bbox(&pn).unwrap_or((Point3::origin(), Point3::origin()));
        let m = config.free_space_margin;
        let free: Vec<Point3<f64>> = (0..config.free_space_samples)
            .map(|_| {
                Point3::new(
                    rng.random_range(lo.x - m..=hi.x + m),
                    rng.random_range(lo.y - m..=hi.y + m),
                    rng.random_range(lo.z + 1e-5..=hi.z + m),
                )
            })
            .collect();
        let free_udf = unsigned_distances(&free, &pn);
        Ok(Self {
            norm,
            pn,
            free,
            free_udf,
        })
    }
}

/// A base frame `normalised_from_base`, whether it is flipped, and its candidate (`None` in the
/// automatic search).
type BaseFrame = (Isometry3<f64>, bool, Option<usize>);

/// The base frames, each also flipped: the candidates mapped into the normalised frame, or
/// (automatic search) orientations at farthest-point-sampled centres of the cloud.
fn base_frames(
    prepared: &Prepared,
    candidates: &[Isometry3<f64>],
    config: &TransferConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<BaseFrame> {
    let mut bases: Vec<BaseFrame> = Vec::new();
    if !candidates.is_empty() {
        for (i, c) in candidates.iter().enumerate() {
            let b = prepared.norm.frame_to_normalised(c);
            bases.push((b, false, Some(i)));
            bases.push((b * flip_x(), true, Some(i)));
        }
        return bases;
    }
    let pn = &prepared.pn;
    let centres = farthest_point_sampling(pn, config.search_centres, rng);
    let centroid = Point3::origin(); // the normalisation centres the cloud on its mean
    let k = config.search_orientations.max(1);
    for c in &centres {
        let axes = if config.search_normal_aligned {
            approach_axes(pn, c, &centroid, &config.search_approach)
        } else {
            Vec::new()
        };
        if axes.is_empty() {
            for _ in 0..k {
                let b = Isometry3::from_parts(Translation3::from(c.coords), random_rotation(rng));
                bases.push((b, false, None));
                bases.push((b * flip_x(), true, None));
            }
        }
        for n in &axes {
            // Approach along −n, rolls evenly spaced over [0, π) from a random offset (the
            // flips cover [π, 2π)).
            let offset = rng.random_range(0.0..std::f64::consts::PI / k as f64);
            for j in 0..k {
                let roll = offset + std::f64::consts::PI * j as f64 / k as f64;
                let b = approach_frame(c, n, roll);
                bases.push((b, false, None));
                bases.push((b * flip_x(), true, None));
            }
        }
    }
    bases
}

/// The outward directions `n` (the approach is `−n`) of the automatic search at centre `c`,
/// one per [`SearchApproach`] in `which` (two for each sign of the tangents), those within 15°
/// of an earlier one dropped; empty when the neighbourhood is degenerate.
fn approach_axes(
    pn: &[Point3<f64>],
    c: &Point3<f64>,
    centroid: &Point3<f64>,
    which: &[SearchApproach],
) -> Vec<nalgebra::Vector3<f64>> {
    let Some(local) = local_axes(pn, c, centroid, 24) else {
        return Vec::new();
    };
    let which = if which.is_empty() {
        &[SearchApproach::Normal][..]
    } else {
        which
    };
    let mut out: Vec<nalgebra::Vector3<f64>> = Vec::new();
    for w in which {
        let dirs = match w {
            SearchApproach::Normal => vec![local[0]],
            SearchApproach::Centroid => (c - centroid).try_normalize(1e-9).into_iter().collect(),
            SearchApproach::Tangents => vec![local[1], -local[1], local[2], -local[2]],
        };
        for d in dirs {
            if out.iter().all(|o| o.angle(&d) > 15f64.to_radians()) {
                out.push(d);
            }
        }
    }
    out
}

/// The base frames the automatic search starts from (the unflipped ones; each is also tried
/// flipped), in the world frame: what [`transfer`] with no candidate fits, drawn from the same
/// seeded stream, so a caller can check whether they cover a known part frame.
pub fn search_frames(
    cloud: &[Point3<f64>],
    config: &TransferConfig,
) -> Result<Vec<Isometry3<f64>>> {
    check_inputs(cloud, &[], config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let prepared = Prepared::new(cloud, config, &mut rng)?;
    let world_from_normalised = prepared.norm.inverse_matrix();
    Ok(base_frames(&prepared, &[], config, &mut rng)
        .into_iter()
        .filter(|(_, flipped, _)| !flipped)
        .map(|(b, _, _)| {
            let o = world_from_normalised * b.translation.vector.push(1.0);
            Isometry3::from_parts(Translation3::new(o.x, o.y, o.z), b.rotation)
        })
        .collect())
}

/// `restarts` hypotheses per base frame, each with a random start similarity, holding the
/// observed and free-space points in its input frame.
fn start_hypotheses(
    bases: &[BaseFrame],
    restarts: usize,
    prepared: &Prepared,
    config: &TransferConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<Hypothesis> {
    let tw = Normal::new(0.0, config.init_twist_std.max(1e-12)).expect("positive std");
    let mut hyps = Vec::new();
    for (base, flipped, candidate) in bases {
        for _ in 0..restarts {
            let xi: [f64; 6] = std::array::from_fn(|_| tw.sample(rng));
            let s = rng.random_range(config.init_scale_range.0..=config.init_scale_range.1);
            let g = se3_exp(&xi);
            let mut start = g.to_homogeneous();
            for r in 0..3 {
                for c in 0..3 {
                    start[(r, c)] *= s;
                }
            }
            let base_inv = base.inverse();
            let map = |p: &Point3<f64>| -> [f32; 3] {
                let q = base_inv * p;
                to_f32(&Point3::from((start * q.to_homogeneous()).xyz()))
            };
            hyps.push(Hypothesis {
                base: *base,
                flipped: *flipped,
                candidate: *candidate,
                start,
                start_scale: s,
                observed: prepared.pn.iter().map(map).collect(),
                free: prepared.free.iter().map(map).collect(),
            });
        }
    }
    hyps
}

/// Hypotheses kept by successive halving: `search_keep` in the automatic search,
/// `candidate_keep` per candidate frame on candidates (issue 16), or all of them
/// (`candidate_keep` = 0, the official procedure).
fn keep_target(n_hyp: usize, candidates: usize, config: &TransferConfig) -> usize {
    if candidates == 0 {
        config.search_keep.max(1)
    } else if config.candidate_keep > 0 {
        config.candidate_keep.saturating_mul(candidates)
    } else {
        n_hyp
    }
}

/// Successive halving from `n_hyp` down to `keep`: prune at evenly spaced steps of the first
/// `prune_share` of the fit (1-based step numbers, ascending; several may coincide).
fn pruning_steps(n_hyp: usize, keep: usize, config: &TransferConfig) -> Vec<usize> {
    let mut prune_at = Vec::new();
    if n_hyp > keep.max(1) {
        let rounds = ((n_hyp as f64 / keep.max(1) as f64).log2().ceil() as usize).max(1);
        for r in 0..rounds {
            let at = ((r + 1) as f64 * config.steps as f64 * config.prune_share / rounds as f64)
                as usize;
            prune_at.push(at.max(1));
        }
    }
    prune_at
}

/// The automatic search ranks hypotheses whose ball holds an implausible share of the cloud
/// last (a ball that grazes the cloud fits two points perfectly; one blown up over the whole
/// object is no local surface); candidate frames keep the official ranking by loss alone.
fn support_range(auto: bool, points: usize, config: &TransferConfig) -> (usize, usize) {
    if auto {
        let (lo, hi) = config.search_support;
        let m = points as f64;
        ((lo * m).ceil() as usize, (hi * m).floor() as usize)
    } else {
        (0, usize::MAX)
    }
}

/// The optimisation of all hypotheses against the frozen field.
struct Fit {
    net: FieldNet,
    st: FitState,
    hyps: Vec<Hypothesis>,
    /// Indices of the hypotheses not pruned yet.
    alive: Vec<usize>,
    /// Hypotheses kept by successive halving ([`keep_target`]).
    keep: usize,
    free_udf: Vec<f64>,
    support_range: (usize, usize),
    /// Fresh draws averaged in the selection (`search_selection_draws` in the automatic
    /// search, 1 on candidates).
    selection_draws: usize,
    dev: Device,
}

impl Fit {
    /// Draws one step's samples of the alive hypotheses and evaluates their losses:
    /// `(total, per-hypothesis score, support)`.
    fn evaluate(
        &self,
        per_step: (usize, usize),
        config: &TransferConfig,
        rng: &mut ChaCha8Rng,
        what: &str,
    ) -> Result<(Tensor, Tensor, Vec<usize>)> {
        let twists = f64_from_tensor(self.st.twists.as_tensor())?;
        let scales = f64_from_tensor(self.st.scales.as_tensor())?;
        let (c, t, support) = draw(
            &self.hyps,
            &self.alive,
            &twists,
            &scales,
            &self.free_udf,
            per_step,
            config,
            rng,
        );
        let (h, n) = (self.alive.len(), per_step.0 + per_step.1);
        let coords = Tensor::from_vec(c, (h, n, 3), &self.dev).ctx(&format!("{what} coords"))?;
        let targets = Tensor::from_vec(t, (h, n), &self.dev).ctx(&format!("{what} targets"))?;
        let (total, score) = losses(&self.net, &self.st, &self.alive, &coords, &targets, config)?;
        Ok((total, score, support))
    }

    /// `config.steps` Adam steps, halving the alive hypotheses at the steps `prune_at`
    /// (`pruning_per_step` points per hypothesis while pruning, if set); returns the loss curve
    /// and the hypotheses alive at each step.
    fn run(
        &mut self,
        mut prune_at: Vec<usize>,
        config: &TransferConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<f64>, Vec<usize>)> {
        let mut loss_curve = Vec::with_capacity(config.steps);
        let mut alive_per_step = Vec::with_capacity(config.steps);
        for step in 0..config.steps {
            let per_step = if config.pruning_per_step > 0 && !prune_at.is_empty() {
                (config.pruning_per_step, config.pruning_per_step)
            } else {
                (config.surface_per_step, config.free_per_step)
            };
            alive_per_step.push(self.alive.len());
            let (total, score, support) = self.evaluate(per_step, config, rng, "fit")?;
            let grads = total.backward().ctx("fit backward")?;
            self.st.adam.step(&grads).ctx("fit adam step")?;
            let tv = total.to_scalar::<f32>().ctx("fit loss")? as f64;
            if !tv.is_finite() {
                return Err(Error::Diverged {
                    stage: "transfer",
                    unit: "step",
                    step,
                    loss: tv,
                });
            }
            loss_curve.push(tv);
            // Halve once per pruning point at this step (several may coincide).
            let mut halvings = 0;
            while prune_at.first() == Some(&(step + 1)) {
                prune_at.remove(0);
                halvings += 1;
            }
            if halvings > 0 {
                let s = f64_from_tensor(&score)?;
                let order = ranking(&s, &support, self.support_range);
                let keep_n = (self.alive.len() >> halvings.min(usize::BITS as usize - 1))
                    .max(self.keep)
                    .min(self.alive.len());
                let mut keep: Vec<usize> = order[..keep_n].to_vec();
                keep.sort_unstable();
                self.alive = keep.iter().map(|&k| self.alive[k]).collect();
            }
        }
        Ok((loss_curve, alive_per_step))
    }

    /// Selection: fresh samples (no optimiser step), the alive hypotheses ranked, mapped to
    /// world grasps, deduplicated and (if configured) filtered for collisions, up to `top_k`.
    /// Returns the grasps and how many were removed for collision.
    fn select(
        &self,
        model: &PartModel,
        norm: &UnitSphere,
        cloud: &[Point3<f64>],
        config: &TransferConfig,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<Grasp>, usize)> {
        let twists = f64_from_tensor(self.st.twists.as_tensor())?;
        let scales = f64_from_tensor(self.st.scales.as_tensor())?;
        let full = (config.surface_per_step, config.free_per_step);
        let (_, score, support) = self.evaluate(full, config, rng, "sel")?;
        let mut score = f64_from_tensor(&score)?;
        // More fresh draws average the Monte-Carlo noise of the score (one: the official pass).
        let draws = self.selection_draws.max(1);
        for _ in 1..draws {
            let (_, more, _) = self.evaluate(full, config, rng, "sel")?;
            for (s, m) in score.iter_mut().zip(f64_from_tensor(&more)?) {
                *s += m;
            }
        }
        score.iter_mut().for_each(|s| *s /= draws as f64);
        let latents = f64_from_tensor(self.st.latents.as_tensor())?;
        let canonical_from_grasp = model.canonical_from_grasp()?;
        let world_from_normalised = norm.inverse_matrix();
        let order = ranking(&score, &support, self.support_range);
        let mut grasps: Vec<Grasp> = Vec::new();
        let mut removed = 0;
        let ld = model.net.config.latent_dim;
        for slot in order {
            if grasps.len() >= config.top_k.max(1) {
                break;
            }
            let h = self.alive[slot];
            let hyp = &self.hyps[h];
            let (rigid, a) = learned(&twists, &scales, h);
            let mut p = rigid.to_homogeneous();
            for r in 0..3 {
                for c in 0..4 {
                    p[(r, c)] *= a;
                }
            }
            let p_inv = p.try_inverse().unwrap_or_else(Matrix4::identity);
            let start_inv = hyp.start.try_inverse().unwrap_or_else(Matrix4::identity);
            let world_from_canonical =
                world_from_normalised * hyp.base.to_homogeneous() * start_inv * p_inv;
            let f = if hyp.flipped {
                flip_x().inverse().to_homogeneous()
            } else {
                Matrix4::identity()
            };
            let world_from_gripper =
                strip_scale(&(world_from_canonical * canonical_from_grasp.to_homogeneous() * f));
            if !world_from_gripper
                .translation
                .vector
                .iter()
                .all(|v| v.is_finite())
            {
                continue;
            }
            let duplicate = grasps.iter().any(|g| {
                translation_error(&g.world_from_gripper, &world_from_gripper) < 0.01
                    && grasp_rotation_error(&g.world_from_gripper, &world_from_gripper)
                        < 15f64.to_radians()
            });
            if duplicate {
                continue;
            }
            let collisions = colliding_points(&world_from_gripper, cloud);
            if config.filter_collisions && collisions > 0 {
                removed += 1;
                continue;
            }
            grasps.push(Grasp {
                world_from_gripper,
                fit_loss: score[slot],
                latent: latents[h * ld..(h + 1) * ld]
                    .iter()
                    .map(|&v| v as f32)
                    .collect(),
                world_from_canonical,
                flipped: hyp.flipped,
                candidate: hyp.candidate,
                colliding_points: Some(collisions),
                support: support[slot],
                surface_vertices: Vec::new(),
                surface_triangles: Vec::new(),
            });
        }
        Ok((grasps, removed))
    }
}

/// The local surface of `latent` (level set `level` of the field on a `res`³ grid over the
/// canonical cube [−0.5, 0.5]³, spec §5 step 7), mapped into the world by `world_from_canonical`.
pub fn local_surface(
    model: &PartModel,
    latent: &[f32],
    world_from_canonical: &Matrix4<f64>,
    res: usize,
    level: f32,
) -> Result<(Vec<[f64; 3]>, Vec<[usize; 3]>)> {
    let dev = model.latents.device().clone();
    let ld = model.net.config.latent_dim;
    if latent.len() != ld {
        return Err(Error::ShapeMismatch {
            what: "local surface latent",
            expected: format!("{ld} values"),
            found: format!("{} values", latent.len()),
        });
    }
    let z = Tensor::from_vec(latent.to_vec(), (1, ld), &dev).ctx("mesh latent")?;
    let grid = nf_core::ScalarGrid::from_batch_fn([res; 3], [-0.5; 3], [0.5; 3], |points| {
        let flat: Vec<f32> = points.iter().flat_map(|p| p.map(|v| v as f32)).collect();
        let n = points.len();
        let eval = || -> Result<Vec<f32>> {
            let x = Tensor::from_vec(flat, (1, n, 3), &dev).ctx("mesh points")?;
            model
                .net
                .sdf(&z, &x, model.net.config.all_bands())?
                .flatten_all()
                .ctx("mesh flat")?
                .to_vec1()
                .ctx("mesh values")
        };
        // A failed evaluation yields an empty (all outside) field rather than a panic.
        eval().unwrap_or_else(|_| vec![1.0; n])
    })
    .map_err(|source| Error::Grid {
        context: "local surface grid",
        source: Box::new(source),
    })?;
    let mesh = nf_core::extract_isosurface(&grid, level).map_err(|source| Error::Grid {
        context: "local surface",
        source: Box::new(source),
    })?;
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| {
            let p = world_from_canonical * nalgebra::Vector4::new(v[0], v[1], v[2], 1.0);
            [p.x, p.y, p.z]
        })
        .collect();
    let triangles = mesh
        .faces
        .iter()
        .map(|f| [f[0] as usize, f[1] as usize, f[2] as usize])
        .collect();
    Ok((vertices, triangles))
}

/// The local surface of a transferred grasp's latent in the world frame (see [`local_surface`]).
pub fn transfer_local_surface(
    model: &PartModel,
    grasp: &Grasp,
    res: usize,
    level: f32,
) -> Result<(Vec<[f64; 3]>, Vec<[usize; 3]>)> {
    local_surface(
        model,
        &grasp.latent,
        &grasp.world_from_canonical,
        res,
        level,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// 2000 points on a sphere of radius 5 cm about (0.4, 0, 0.2) m.
    fn ball_cloud() -> Vec<Point3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        (0..2000)
            .map(|_| {
                Point3::new(0.4, 0.0, 0.2)
                    + random_rotation(&mut rng) * Vector3::new(0.0, 0.0, 0.05)
            })
            .collect()
    }

    fn frame_at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    #[test]
    fn a_candidate_a_kilometre_away_is_refused_with_its_distance() {
        // The reproduction: a candidate frame 1 km away gave a "grasp" at 10⁶ m.
        let cloud = ball_cloud();
        let model =
            PartModel::new("ball", &crate::TrainConfig::smoke(), &Device::Cpu).expect("model");
        let cfg = TransferConfig::smoke();
        let far = frame_at(1000.4, 0.0, 0.2);
        let err = transfer(&model, &cloud, &[far], &cfg).unwrap_err();
        match &err {
            Error::CandidateFarFromCloud {
                index, distance_m, ..
            } => {
                assert_eq!(*index, 0);
                // Independent truth: 1000 m to the centre, less the 5 cm radius.
                assert!((distance_m - 999.95).abs() < 1e-3, "{distance_m}");
            }
            other => panic!("{other}"),
        }
        assert!(err.to_string().contains("999.95"), "{err}");
    }

    #[test]
    fn candidate_reach_is_the_largest_start_ball() {
        let cloud = ball_cloud();
        let cfg = TransferConfig::full();
        // Cloud radius about its mean: 5 cm (the points lie on the sphere, the mean near the
        // centre); (0.5 + 3·0.2) / 0.5 = 2.2 radii.
        let reach = candidate_reach_m(&cloud, &cfg).unwrap();
        assert!((reach - 2.2 * 0.05).abs() < 2e-3, "{reach}");
        // On the surface, inside and just within reach: accepted.
        for f in [
            frame_at(0.45, 0.0, 0.2),
            frame_at(0.4, 0.0, 0.2),
            frame_at(0.4, 0.0, 0.2 + 0.05 + 0.9 * reach),
        ] {
            validate_candidates(&cloud, &[f], &cfg).unwrap();
        }
        // Beyond reach (by 10 %), as the second of two candidates: refused, naming it.
        let beyond = frame_at(0.4, 0.0, 0.2 + 0.05 + 1.1 * reach);
        let err = validate_candidates(&cloud, &[frame_at(0.45, 0.0, 0.2), beyond], &cfg)
            .unwrap_err()
            .to_string();
        assert!(err.contains("candidate frame 1"), "{err}");
        // A non-finite rotation is refused too.
        let mut bad = frame_at(0.45, 0.0, 0.2);
        bad.rotation =
            UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
        assert!(validate_candidates(&cloud, &[bad], &cfg).is_err());
    }

    #[test]
    fn too_many_candidates_are_refused_before_any_work() {
        let cloud = ball_cloud();
        let model =
            PartModel::new("ball", &crate::TrainConfig::smoke(), &Device::Cpu).expect("model");
        let cfg = TransferConfig::smoke();
        // 4 restarts × 2 flips × 600 candidates = 4800 hypotheses > 4096.
        let many = vec![frame_at(0.45, 0.0, 0.2); 600];
        let err = transfer(&model, &cloud, &many, &cfg)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("600 candidate frames makes 4800 hypotheses"),
            "{err}"
        );
    }

    #[test]
    fn an_invalid_config_is_refused_at_the_entry() {
        let cloud = ball_cloud();
        let model =
            PartModel::new("ball", &crate::TrainConfig::smoke(), &Device::Cpu).expect("model");
        let mut cfg = TransferConfig::smoke();
        cfg.lr = f64::NAN;
        let err = transfer(&model, &cloud, &[], &cfg).unwrap_err().to_string();
        assert!(err.contains("learning rate is NaN"), "{err}");
    }

    #[test]
    fn candidate_hypotheses_are_halved_on_the_documented_schedule() {
        // Issue 16: successive halving on the candidate path. 4 restarts × 2 flips = 8
        // hypotheses, kept 2: log2(8 / 2) = 2 rounds at steps 0.5 · 20 · {1, 2} / 2 = 5, 10, so 8
        // are fitted in steps 0–4, 4 in steps 5–9 and 2 from step 10 on.
        let cloud = ball_cloud();
        let model =
            PartModel::new("ball", &crate::TrainConfig::smoke(), &Device::Cpu).expect("model");
        let mut cfg = TransferConfig::smoke();
        cfg.restarts = 4;
        cfg.steps = 20;
        cfg.mesh_resolution = 0;
        cfg.filter_collisions = false;
        let cand = [frame_at(0.45, 0.0, 0.2)];
        let official = transfer(&model, &cloud, &cand, &cfg).unwrap();
        assert_eq!(official.alive_per_step, vec![8; 20]);
        cfg.candidate_keep = 2;
        cfg.prune_share = 0.5;
        cfg.pruning_per_step = 16;
        let fast = transfer(&model, &cloud, &cand, &cfg).unwrap();
        let mut want = vec![8; 5];
        want.extend([4; 5]);
        want.extend([2; 10]);
        assert_eq!(fast.alive_per_step, want);
        assert_eq!(fast.hypotheses, 8);
        assert!(!fast.grasps.is_empty());
        // Two candidates keep 2 each: 16 hypotheses down to 4, again 2 rounds.
        let two = [frame_at(0.45, 0.0, 0.2), frame_at(0.35, 0.0, 0.2)];
        let r = transfer(&model, &cloud, &two, &cfg).unwrap();
        assert_eq!(r.alive_per_step[0], 16);
        assert_eq!(r.alive_per_step[19], 4);
    }

    #[test]
    fn outward_normal_of_a_sphere_is_radial() {
        // Independent truth: on a sphere about the centroid the outward normal is the radius.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let pts: Vec<Point3<f64>> = (0..3000)
            .map(|_| Point3::from(random_rotation(&mut rng) * Vector3::new(0.0, 0.0, 0.8)))
            .collect();
        for c in &pts[..20] {
            let [n, t1, t2] = local_axes(&pts, c, &Point3::origin(), 24).unwrap();
            let radial = c.coords.normalize();
            assert!(n.dot(&radial) > 0.99, "{n:?} vs {radial:?}");
            // The other two axes are tangent and orthogonal.
            for t in [t1, t2] {
                assert!(t.dot(&radial).abs() < 0.15, "{t:?} not tangent");
            }
            assert!(t1.dot(&t2).abs() < 1e-9);
        }
    }

    #[test]
    fn approach_frame_points_into_the_surface_and_rolls_about_it() {
        let c = Point3::new(0.1, -0.2, 0.3);
        let n = Vector3::new(1.0, 2.0, -0.5).normalize();
        let a = approach_frame(&c, &n, 0.0);
        let b = approach_frame(&c, &n, 0.7);
        for f in [&a, &b] {
            let r = f.rotation.to_rotation_matrix();
            let x = r.matrix().column(0).into_owned();
            assert!((x + n).norm() < 1e-12, "approach {x:?} is not −n");
            assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
            assert!((f.translation.vector - c.coords).norm() < 1e-15);
        }
        // b = a turned by 0.7 rad about the approach axis.
        let rel = a.rotation.inverse() * b.rotation;
        let axis_angle = rel.scaled_axis();
        assert!(
            (axis_angle - Vector3::new(0.7, 0.0, 0.0)).norm() < 1e-12,
            "{axis_angle:?}"
        );
        // A normal along ±z (the helper switches) still gives a proper frame.
        let up = approach_frame(&c, &Vector3::z(), 0.3);
        let x = up.rotation * Vector3::x();
        assert!((x + Vector3::z()).norm() < 1e-12);
    }
}
