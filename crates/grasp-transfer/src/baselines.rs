//! Baselines of grasp transfer (issue 14), evaluated beside the local-surface model on the same
//! scenes by `experiments::grasp::baselines`:
//!
//! - **Whole-object model** ([`whole_object_config`]): the crate's self-aligning SDF model
//!   ([`crate::alignment`]'s settings: poses learned, no scales, latent ×2) trained on the same
//!   instances as the part model, each the whole normalised object expressed in its part frame,
//!   with a ball of radius [`WHOLE_OBJECT_RADIUS`] that holds the whole object from any point of
//!   it. [`crate::transfer`] fits it to a cloud like a part model, so the demonstrated grasp is
//!   carried through the fitted whole-object pose.
//! - **Point-to-plane ICP of the demonstration object** ([`icp_transfer`]): the demonstration
//!   mesh's surface (the training object 0, in its part frame, where the demonstrated grasp is
//!   the identity) registered rigidly onto the observed cloud from several seeded initial
//!   rotations about a start pose, best by residual; the grasp is the registered part frame.
//!
//! Why ICP is written here and not taken from a crate: the registration needed is 60 lines on
//! nalgebra and `sdf-data`'s k-d tree (kiddo); the Rust point-cloud crates that offer ICP are
//! small single-author projects on other linear-algebra types, and a dependency for this would
//! cost more review than the code.
//!
//! The ICP aligns the *observed* points onto the *complete* demonstration surface (not the
//! reverse): every observed point has a counterpart on the complete surface, while most of the
//! demonstration surface is unseen in a partial view. Point-to-plane (Chen & Medioni 1992) with
//! the mesh's exact face normals, correspondences farther than `max_pair_m` ignored, the
//! linearised 6 × 6 system solved per iteration.

use std::time::Instant;

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sdf_data::{CloudDistance, ProceduralObject};

use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::parts::PoolConfig;

/// Radius of the whole-object model's ball in the part frame, unit-sphere units: a part frame
/// lies on the normalised object (inside the unit ball), so a ball of radius 2 about it holds the
/// whole object.
pub const WHOLE_OBJECT_RADIUS: f64 = 2.0;

/// The whole-object model's training settings on top of a part model's `train` settings (same
/// instances, epochs, batch and samples): [`crate::alignment::AlignmentConfig::from_preset`]'s
/// whole-object changes (poses learned, no scales, latent ×2), with the ball of
/// [`WHOLE_OBJECT_RADIUS`] about the part frame.
pub fn whole_object_config(part_train: &TrainConfig, pools: &PoolConfig) -> TrainConfig {
    let mut c =
        crate::alignment::AlignmentConfig::from_preset(part_train.clone(), pools.clone(), 0).train;
    c.radius = WHOLE_OBJECT_RADIUS;
    c
}

/// Settings of [`icp_transfer`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IcpConfig {
    /// Initial poses: the start pose itself, then `restarts − 1` random turns of it about the
    /// cloud's centroid.
    pub restarts: usize,
    /// Largest angle of a random initial turn, degrees.
    pub max_turn_deg: f64,
    /// Iterations per restart (fewer when the update falls below 1e-7).
    pub iterations: usize,
    /// Observed points used (a seeded random subset of a larger cloud).
    pub max_points: usize,
    /// Points sampled on the demonstration surface.
    pub model_points: usize,
    /// Pairs farther apart than this are ignored in the update, and count as this far in the
    /// residual, metres.
    pub max_pair_m: f64,
    /// Seed of the subsampling, the surface samples and the initial turns.
    pub seed: u64,
}

impl IcpConfig {
    /// The evaluation's setting: 8 starts within 45°, 30 iterations, 1000 observed and 5000
    /// demonstration points, pairs up to 2 cm.
    pub fn standard(seed: u64) -> Self {
        Self {
            restarts: 8,
            max_turn_deg: 45.0,
            iterations: 30,
            max_points: 1000,
            model_points: 5000,
            max_pair_m: 0.02,
            seed,
        }
    }
}

/// The demonstration surface: points and outward unit normals in the demonstration's part frame
/// (metres), where the demonstrated grasp is the identity.
#[derive(Clone, Debug)]
pub struct DemoSurface {
    /// Points on the surface.
    pub points: Vec<Point3<f64>>,
    /// Outward unit normals, one per point.
    pub normals: Vec<Vector3<f64>>,
}

impl DemoSurface {
    /// `n` points of `obj`'s surface (faces buried inside another solid of the object left out),
    /// in the frame of its `kind` part.
    pub fn of_object(
        obj: &ProceduralObject,
        kind: sdf_data::PartKind,
        n: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        let sd = |source: sdf_data::Error| Error::Geometry {
            context: "sampling the demonstration surface",
            source: Box::new(source),
        };
        let object_from_part = obj.part(kind).ok_or(Error::NoSuchPart {
            category: obj.category.name(),
            part: kind.name(),
        })?;
        let union = obj.sdf().map_err(sd)?;
        let s = sdf_data::sample_surface(
            &obj.mesh,
            n * 5 / 4 + 1,
            sdf_data::SurfaceNormals::Face,
            rng,
        )
        .map_err(sd)?;
        let d = union.signed_distances(&s.points);
        let part_from_object = object_from_part.inverse();
        let (points, normals) = s
            .points
            .iter()
            .zip(&s.normals)
            .zip(&d)
            .filter(|(_, d)| **d > -1e-6)
            .take(n)
            .map(|((p, v), _)| (part_from_object * p, part_from_object * v))
            .unzip();
        Ok(Self { points, normals })
    }
}

/// Outcome of [`icp_transfer`].
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct IcpResult {
    /// The registered demonstration part frame in the world: the transferred grasp.
    pub world_from_gripper: Isometry3<f64>,
    /// Residual of the winner: mean over the observed points of the squared distance to the
    /// nearest demonstration point, each capped at `max_pair_m`; metres².
    pub residual: f64,
    /// Share of the observed points within `max_pair_m` of the demonstration surface.
    pub inlier_fraction: f64,
    /// Which start won (0: the start pose itself).
    pub restart: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Registers `demo` onto `cloud` (world frame, metres) from `world_from_demo_start` and
/// `config.restarts − 1` seeded turns of it about the cloud's centroid; returns the best
/// registration by residual.
pub fn icp_transfer(
    demo: &DemoSurface,
    cloud: &[Point3<f64>],
    world_from_demo_start: &Isometry3<f64>,
    config: &IcpConfig,
) -> Result<IcpResult> {
    let start_time = Instant::now();
    if demo.points.len() < 3 || demo.points.len() != demo.normals.len() {
        return Err(Error::ShapeMismatch {
            what: "icp demonstration surface (points, normals)",
            expected: "at least 3 points and one normal per point".into(),
            found: format!(
                "{} points, {} normals",
                demo.points.len(),
                demo.normals.len()
            ),
        });
    }
    if cloud.len() < 6 {
        return Err(Error::TooFewPoints {
            got: cloud.len(),
            need: 6,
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
    let bad = |field, value: f64, rule| Err(Error::IcpSetting { field, value, rule });
    if config.restarts < 1 {
        return bad("restarts", config.restarts as f64, "at least 1");
    }
    if config.iterations < 1 {
        return bad("iterations", config.iterations as f64, "at least 1");
    }
    if config.max_points < 6 {
        return bad("max_points", config.max_points as f64, "at least 6");
    }
    if !(config.max_pair_m > 0.0 && config.max_pair_m.is_finite()) {
        return bad("max_pair_m", config.max_pair_m, "a finite number > 0");
    }
    if !config.max_turn_deg.is_finite() {
        return bad("max_turn_deg", config.max_turn_deg, "a finite number");
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut pts = cloud.to_vec();
    if pts.len() > config.max_points {
        for i in 0..config.max_points {
            let j = rng.random_range(i..pts.len());
            pts.swap(i, j);
        }
        pts.truncate(config.max_points);
    }
    let tree = CloudDistance::new(&demo.points).map_err(|source| Error::Geometry {
        context: "icp: the demonstration surface's k-d tree",
        source: Box::new(source),
    })?;
    let centroid =
        Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
    let mut best: Option<IcpResult> = None;
    for k in 0..config.restarts {
        let turn = if k == 0 {
            UnitQuaternion::identity()
        } else {
            random_turn(&mut rng, config.max_turn_deg.to_radians())
        };
        // Turn the start about the centroid: world_from_demo = C · R · C⁻¹ · start.
        let about = Isometry3::from_parts(Translation3::from(centroid.coords), turn)
            * Isometry3::translation(-centroid.x, -centroid.y, -centroid.z);
        let world_from_demo = about * world_from_demo_start;
        let demo_from_world = register(&tree, demo, &pts, world_from_demo.inverse(), config);
        let (residual, inliers) = residual(&tree, &pts, &demo_from_world, config.max_pair_m);
        if best.as_ref().is_none_or(|b| residual < b.residual) {
            best = Some(IcpResult {
                world_from_gripper: demo_from_world.inverse(),
                residual,
                inlier_fraction: inliers,
                restart: k,
                seconds: 0.0,
            });
        }
    }
    let mut best = best.expect("at least one restart");
    best.seconds = start_time.elapsed().as_secs_f64();
    Ok(best)
}

/// A rotation about a uniformly random axis by an angle uniform in [0, `max`].
fn random_turn(rng: &mut ChaCha8Rng, max: f64) -> UnitQuaternion<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            let angle = rng.random_range(0.0..=max);
            return UnitQuaternion::from_scaled_axis(v / n * angle);
        }
    }
}

/// Point-to-plane ICP from `demo_from_world`: each iteration pairs every observed point with its
/// nearest demonstration point and solves the linearised least squares
/// `min Σ ((ω × q + t + q − m) · n)²` over pairs within `max_pair_m`.
fn register(
    tree: &CloudDistance,
    demo: &DemoSurface,
    pts: &[Point3<f64>],
    mut demo_from_world: Isometry3<f64>,
    config: &IcpConfig,
) -> Isometry3<f64> {
    for _ in 0..config.iterations {
        let mut ata = Matrix6::<f64>::zeros();
        let mut atb = Vector6::<f64>::zeros();
        let mut pairs = 0;
        for p in pts {
            let q = demo_from_world * p;
            let (d, j) = tree.nearest(&q);
            if d > config.max_pair_m {
                continue;
            }
            let n = demo.normals[j];
            let m = demo.points[j];
            let c = q.coords.cross(&n);
            let a = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
            let b = (m - q).dot(&n);
            ata += a * a.transpose();
            atb += a * b;
            pairs += 1;
        }
        if pairs < 6 {
            break;
        }
        // A little damping keeps a degenerate direction (a flat patch slides) from blowing up.
        let damped = ata + Matrix6::identity() * (1e-9 * ata.trace().max(1e-12));
        let Some(x) = damped.cholesky().map(|ch| ch.solve(&atb)) else {
            break;
        };
        let step = Isometry3::from_parts(
            Translation3::new(x[3], x[4], x[5]),
            UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2])),
        );
        demo_from_world = step * demo_from_world;
        if x.norm() < 1e-7 {
            break;
        }
    }
    demo_from_world
}

/// Mean capped squared nearest-neighbour distance of the observed points, and the share within
/// the cap.
fn residual(
    tree: &CloudDistance,
    pts: &[Point3<f64>],
    demo_from_world: &Isometry3<f64>,
    cap: f64,
) -> (f64, f64) {
    let mut sum = 0.0;
    let mut inliers = 0;
    for p in pts {
        let d = tree.distance(&(demo_from_world * p));
        if d <= cap {
            inliers += 1;
        }
        sum += d.min(cap).powi(2);
    }
    (sum / pts.len() as f64, inliers as f64 / pts.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{grasp_rotation_error, translation_error};

    fn mug() -> ProceduralObject {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        sdf_data::generate(sdf_data::Category::Mug, &mut rng)
    }

    #[test]
    fn icp_recovers_a_known_motion_of_the_demonstration_itself() {
        // Independent truth: the cloud is the demonstration surface (other samples) moved by a
        // known rigid motion, so the registered grasp is that motion; the start is the truth
        // turned by 12° and shifted by 1 cm.
        let obj = mug();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let kind = sdf_data::PartKind::Handle;
        let demo = DemoSurface::of_object(&obj, kind, 4000, &mut rng).unwrap();
        let other = DemoSurface::of_object(&obj, kind, 1500, &mut rng).unwrap();
        let truth = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.1),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.5, 1.2)),
        );
        let cloud: Vec<Point3<f64>> = other.points.iter().map(|p| truth * p).collect();
        let start = Isometry3::from_parts(
            Translation3::new(0.01, 0.0, 0.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 12f64.to_radians(), 0.0)),
        ) * truth;
        let r = icp_transfer(&demo, &cloud, &start, &IcpConfig::standard(0)).unwrap();
        let (te, re) = (
            translation_error(&r.world_from_gripper, &truth),
            grasp_rotation_error(&r.world_from_gripper, &truth),
        );
        assert!(
            te < 0.002 && re < 2f64.to_radians(),
            "{:.2} mm, {:.2}°, residual {}",
            te * 1e3,
            re.to_degrees(),
            r.residual
        );
        assert!(r.inlier_fraction > 0.95, "{}", r.inlier_fraction);
        // The start alone is far off the truth: the registration did the work.
        assert!(translation_error(&start, &truth) > 0.01);
    }

    #[test]
    fn icp_refuses_bad_inputs_with_clear_errors() {
        let obj = mug();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let demo = DemoSurface::of_object(&obj, sdf_data::PartKind::Handle, 200, &mut rng).unwrap();
        let cfg = IcpConfig::standard(0);
        let id = Isometry3::identity();
        let e = icp_transfer(&demo, &demo.points[..3], &id, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 points"), "{e}");
        let mut nan = demo.points.clone();
        nan[7].x = f64::NAN;
        let e = icp_transfer(&demo, &nan, &id, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("point 7"), "{e}");
        let bad = IcpConfig {
            restarts: 0,
            ..cfg.clone()
        };
        let e = icp_transfer(&demo, &demo.points, &id, &bad).unwrap_err();
        assert!(
            matches!(e, Error::IcpSetting { field: "restarts", value, .. } if value == 0.0),
            "{e}"
        );
        let bad = IcpConfig {
            max_pair_m: f64::NAN,
            ..cfg.clone()
        };
        let e = icp_transfer(&demo, &demo.points, &id, &bad).unwrap_err();
        assert!(
            matches!(
                e,
                Error::IcpSetting {
                    field: "max_pair_m",
                    ..
                }
            ),
            "{e}"
        );
        let e = DemoSurface::of_object(&obj, sdf_data::PartKind::Side, 10, &mut rng)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no side part"), "{e}");
    }
}
