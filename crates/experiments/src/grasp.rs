//! Grasp transfer's evaluation: the one test-view protocol ([`ViewProtocol`]), used both by the
//! dataset generator ([`dataset::generate_dataset`], `cargo xtask gen-data grasp-transfer`) and by the
//! evaluation of trained part models ([`evaluate::run_and_report`], `cargo xtask eval
//! grasp-transfer` and the `grasp-transfer` reproduction); the presets of each run size.

pub mod dataset;
pub mod evaluate;
pub mod plot;

use grasp_transfer::parts::{Part, PoolConfig};
use grasp_transfer::{TrainConfig, TransferConfig};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{DepthCamera, DepthNoise, Intrinsics, PartKind, ProceduralObject, Scene};

use crate::{Error, Result, Size};

pub use evaluate::{ObjectResult, run_and_report};

/// How a held-out test object is placed and observed: the one protocol of the workspace's
/// grasp-transfer test views.
///
/// The object stands at the world origin, turned by a uniformly random yaw in [−π, π) and
/// shifted by up to `max_shift_m` in x and y (drawn in that order). No table is rendered:
/// the scene holds the object alone, and the points at or below `remove_below_m` (the base
/// touching the table plane z = 0) are removed, as a table segmentation would.
/// `views` cameras look at the point `look_at_height_m` above the object's origin from
/// `eye_radius_m` away horizontally and `eye_height_m` above it, at azimuths `k · 2π / views`
/// plus a uniform jitter in ±`azimuth_jitter_rad` (drawn before each view's noise); each view
/// is `resolution` × `resolution` pixels with a vertical field of view `fov_y_deg` and Gaussian
/// depth noise of standard deviation `noise_sigma_m`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewProtocol {
    /// Width and height of each view, pixels.
    pub resolution: u32,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f64,
    /// Standard deviation of the depth noise, metres.
    pub noise_sigma_m: f64,
    /// Number of views.
    pub views: usize,
    /// Half-width of the uniform jitter added to each view's azimuth, radians.
    pub azimuth_jitter_rad: f64,
    /// Horizontal distance of each camera from the look-at point, metres.
    pub eye_radius_m: f64,
    /// Height of each camera above the look-at point, metres.
    pub eye_height_m: f64,
    /// Height of the look-at point above the object's origin, metres.
    pub look_at_height_m: f64,
    /// Largest shift of the object in x and in y, metres.
    pub max_shift_m: f64,
    /// Observed points at or below this height (world z, metres) are removed.
    pub remove_below_m: f64,
}

impl ViewProtocol {
    /// The protocol with `resolution` × `resolution` views: three views 120° apart (±0.3 rad),
    /// 0.45 m out and 0.35 m up from a point 5 cm above the object's origin, 50° field of view,
    /// 1 mm noise (issue 6), object shifted by up to 5 cm, points at z ≤ 2 mm removed.
    pub fn new(resolution: u32) -> Self {
        ViewProtocol {
            resolution,
            fov_y_deg: 50.0,
            noise_sigma_m: 0.001,
            views: 3,
            azimuth_jitter_rad: 0.3,
            eye_radius_m: 0.45,
            eye_height_m: 0.35,
            look_at_height_m: 0.05,
            max_shift_m: 0.05,
            remove_below_m: 0.002,
        }
    }

    /// The protocol of a run size: 64, 96 or 160 pixels a side.
    pub fn for_size(size: Size) -> Self {
        ViewProtocol::new(match size {
            Size::Smoke => 64,
            Size::Quick => 96,
            Size::Full => 160,
        })
    }

    /// The depth noise of every view.
    pub fn noise(&self) -> DepthNoise {
        DepthNoise {
            sigma: self.noise_sigma_m,
            dropout: 0.0,
        }
    }
}

/// One rendered view of a test object.
#[derive(Clone, Debug)]
pub struct View {
    /// The camera (`world_from_camera` and intrinsics).
    pub camera: DepthCamera,
    /// Observed points, world frame, metres, after the removal below the protocol's height.
    pub points: Vec<Point3<f64>>,
    /// Points removed by the height threshold.
    pub removed: usize,
}

/// A placed object and its views, before any part is chosen.
#[derive(Clone, Debug)]
pub struct Views {
    /// Where the object stands (`world_from_object`: a turn about z and a shift).
    pub world_from_object: Isometry3<f64>,
    /// The views, in order.
    pub views: Vec<View>,
}

/// Places `obj` and renders the protocol's views of it; the random draws (yaw, shift, then per
/// view the azimuth jitter and the depth noise) come from `rng`.
pub fn render_views(
    obj: &ProceduralObject,
    protocol: &ViewProtocol,
    rng: &mut ChaCha8Rng,
) -> Result<Views> {
    if !(protocol.views > 0 && protocol.max_shift_m >= 0.0 && protocol.azimuth_jitter_rad >= 0.0) {
        return Err(Error::ViewProtocol {
            views: protocol.views,
            max_shift_m: protocol.max_shift_m,
            azimuth_jitter_rad: protocol.azimuth_jitter_rad,
        });
    }
    let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let shift = protocol.max_shift_m;
    let (dx, dy) = if shift > 0.0 {
        (
            rng.random_range(-shift..shift),
            rng.random_range(-shift..shift),
        )
    } else {
        (0.0, 0.0)
    };
    let world_from_object = Isometry3::new(Vector3::new(dx, dy, 0.0), Vector3::new(0.0, 0.0, yaw));
    let mesh = obj.mesh.transformed(&world_from_object);
    let scene = Scene::new(&[mesh])?;
    let intr = Intrinsics::from_fov_y(
        protocol.fov_y_deg.to_radians(),
        protocol.resolution,
        protocol.resolution,
    )?;
    let noise = protocol.noise();
    let centre = world_from_object * Point3::new(0.0, 0.0, protocol.look_at_height_m);
    let jitter = protocol.azimuth_jitter_rad;
    let mut views = Vec::with_capacity(protocol.views);
    for k in 0..protocol.views {
        let az = k as f64 * 2.0 * std::f64::consts::PI / protocol.views as f64
            + if jitter > 0.0 {
                rng.random_range(-jitter..jitter)
            } else {
                0.0
            };
        let eye = centre
            + Vector3::new(
                protocol.eye_radius_m * az.cos(),
                protocol.eye_radius_m * az.sin(),
                protocol.eye_height_m,
            );
        let camera = DepthCamera::look_at(eye, centre, Vector3::z(), intr)?;
        let mut view = scene.partial_view(&camera, &noise, rng)?;
        let before = view.points.len();
        view.remove_below(protocol.remove_below_m);
        views.push(View {
            camera,
            removed: before - view.points.len(),
            points: view.points,
        });
    }
    Ok(Views {
        world_from_object,
        views,
    })
}

/// A test observation: an object placed by the protocol, its merged partial cloud and the
/// ground-truth part frame.
#[derive(Clone, Debug)]
pub struct Observation {
    /// The object.
    pub object: ProceduralObject,
    /// Where it stands (`world_from_object`: a turn about z and a shift).
    pub world_from_object: Isometry3<f64>,
    /// Merged partial views (world frame, metres), in view order.
    pub cloud: Vec<Point3<f64>>,
    /// Ground-truth part frame (`world_from_part`).
    pub world_from_part: Isometry3<f64>,
}

/// Observes `obj` by `protocol` and returns the merged cloud with the ground-truth frame of its
/// `kind` part (an error, before any random draw, if the object has no such part).
pub fn observe(
    obj: &ProceduralObject,
    kind: PartKind,
    protocol: &ViewProtocol,
    rng: &mut ChaCha8Rng,
) -> Result<Observation> {
    let object_from_part = obj.part(kind).ok_or(Error::NoSuchPart {
        category: obj.category.name(),
        part: kind.name(),
    })?;
    let v = render_views(obj, protocol, rng)?;
    let cloud = v.views.into_iter().flat_map(|view| view.points).collect();
    Ok(Observation {
        object: obj.clone(),
        world_from_object: v.world_from_object,
        cloud,
        world_from_part: v.world_from_object * object_from_part,
    })
}

/// Training configuration of `part` at `size` (pose learning as the part needs; the official
/// cuboid run's batch 4 at the full size).
pub fn train_config(size: Size, part: Part, seed: u64) -> TrainConfig {
    let mut c = match size {
        Size::Smoke => TrainConfig::smoke(),
        Size::Quick => TrainConfig::quick(),
        Size::Full => TrainConfig::full(),
    };
    c.learn_pose = part.learns_pose();
    if part == Part::Cuboid && size == Size::Full {
        // Official cuboid run: batch 4 (16 steps per epoch).
        c.batch_size = 4;
    }
    c.seed = seed;
    c
}

/// Transfer (fit) configuration at `size`.
pub fn transfer_config(size: Size, seed: u64) -> TransferConfig {
    let mut c = match size {
        Size::Smoke => TransferConfig::smoke(),
        Size::Quick => TransferConfig::quick(),
        Size::Full => TransferConfig::full(),
    };
    c.seed = seed;
    c
}

/// Sample pools of the training sets at `size`.
pub fn pools(size: Size) -> PoolConfig {
    match size {
        Size::Smoke => PoolConfig::smoke(),
        Size::Quick => PoolConfig::quick(),
        Size::Full => PoolConfig::full(),
    }
}

/// A 4×4 row-major matrix of a rigid transform.
pub fn rows(m: &nalgebra::Matrix4<f64>) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}
