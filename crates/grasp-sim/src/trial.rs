//! One grasp trial ([`run_trial`]): the object settles on a table, the open hand starts backed
//! off along the grasp's approach axis, approaches, closes its fingers with their motors' force
//! limit, lifts, holds (and optionally shakes); the trial records contacts and slip per phase.
//!
//! The hand body is **kinematic** (position-driven): a real Panda arm follows its commanded
//! trajectory within millimetres whatever a hand-held object of a few hundred grams does to it,
//! and a kinematic body reproduces exactly that without a stiff joint to tune (a joint strong
//! enough to hold the object would only approximate the same trajectory, at the cost of solver
//! iterations). The fingers are dynamic bodies on prismatic joints to the hand, each driven by a
//! force-based velocity motor whose force is limited to the URDF's effort, so the grasp force is
//! what the gripper can exert and no more. The URDF's mimic coupling is simulated as two motors
//! with the same command.
//!
//! Randomness: the shake directions are drawn from a `ChaCha8Rng` seeded with the trial's seed;
//! everything else is deterministic, so the same inputs and seed give the same trial.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use parry3d_f64::query;
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Shape, SharedShape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d_f64::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::hand::{Hand, HandShape, Primitive, x_onto};
use crate::object::ObjectShape;

/// An optional shake while holding: the hand moves back and forth along random directions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shake {
    /// Amplitude of each stroke, m.
    pub amplitude_m: f64,
    /// Strokes per second.
    pub frequency_hz: f64,
    /// Number of strokes, each along a new random horizontal direction.
    pub strokes: usize,
}

/// The parameters of a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialConfig {
    /// Friction coefficient of every contact (object, fingers, table; combined by average).
    pub friction: f64,
    /// Density of the object, kg/m³ (its mass is the density times its convex parts' volume).
    pub density_kg_m3: f64,
    /// Mass of each finger, kg (the URDF has no inertias).
    pub finger_mass_kg: f64,
    /// Force limit of each finger's motor, N; `None`: the finger joint's URDF effort.
    pub finger_force_n: Option<f64>,
    /// Closing speed of the fingers, m/s (capped at the URDF's velocity limit).
    pub close_speed_m_s: f64,
    /// Time for closing and squeezing, s.
    pub close_s: f64,
    /// Distance the open hand starts behind the grasp along its approach axis, m.
    pub backoff_m: f64,
    /// Approach speed, m/s.
    pub approach_speed_m_s: f64,
    /// Lift height, m.
    pub lift_m: f64,
    /// Lift speed, m/s.
    pub lift_speed_m_s: f64,
    /// Hold time after the lift, s.
    pub hold_s: f64,
    /// Optional shake after the hold.
    pub shake: Option<Shake>,
    /// Time the object settles on the table before the hand moves, s.
    pub settle_s: f64,
    /// Simulation time step, s.
    pub dt_s: f64,
    /// Solver iterations (substeps) per step.
    pub solver_iterations: usize,
    /// Natural frequency of the contacts' soft constraints, Hz (rapier's default is 30 Hz,
    /// which lets a light object squeezed at 20 N sink centimetres into the fingers).
    pub contact_frequency_hz: f64,
    /// Rapier's length unit, m: the size of the objects (allowed penetration and prediction
    /// distances scale with it).
    pub length_unit_m: f64,
    /// Fraction of `lift_m` the object must have risen at the end to count as held.
    pub min_lift_fraction: f64,
    /// Margin of the start-collision check, m (positive: stricter).
    pub collision_margin_m: f64,
}

impl Default for TrialConfig {
    /// Friction 0.8, density 500 kg/m³, fingers 0.2 kg with the URDF force, closing at
    /// 0.1 m/s for 0.6 s, approach from 0.1 m at 0.2 m/s, lift 0.2 m at 0.2 m/s, hold 0.5 s,
    /// no shake, settle 0.3 s, 1/240 s steps with 8 solver iterations, 300 Hz contacts, length unit 1 m, held when it rose at
    /// least half the lift.
    fn default() -> Self {
        TrialConfig {
            friction: 0.8,
            density_kg_m3: 500.0,
            finger_mass_kg: 0.2,
            finger_force_n: None,
            close_speed_m_s: 0.1,
            close_s: 0.6,
            backoff_m: 0.1,
            approach_speed_m_s: 0.2,
            lift_m: 0.2,
            lift_speed_m_s: 0.2,
            hold_s: 0.5,
            shake: None,
            settle_s: 0.3,
            dt_s: 1.0 / 240.0,
            solver_iterations: 8,
            contact_frequency_hz: 300.0,
            length_unit_m: 1.0,
            min_lift_fraction: 0.5,
            collision_margin_m: 0.0,
        }
    }
}

impl TrialConfig {
    fn check(&self) -> Result<()> {
        let positive = [
            ("friction", self.friction),
            ("density_kg_m3", self.density_kg_m3),
            ("finger_mass_kg", self.finger_mass_kg),
            ("close_speed_m_s", self.close_speed_m_s),
            ("close_s", self.close_s),
            ("approach_speed_m_s", self.approach_speed_m_s),
            ("lift_m", self.lift_m),
            ("lift_speed_m_s", self.lift_speed_m_s),
            ("dt_s", self.dt_s),
            ("contact_frequency_hz", self.contact_frequency_hz),
            ("length_unit_m", self.length_unit_m),
        ];
        for (what, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::BadConfig {
                    what,
                    value: v.to_string(),
                    allowed: "finite and positive",
                });
            }
        }
        let non_negative = [
            ("backoff_m", self.backoff_m),
            ("hold_s", self.hold_s),
            ("settle_s", self.settle_s),
            ("min_lift_fraction", self.min_lift_fraction),
            ("collision_margin_m", self.collision_margin_m.abs()),
        ];
        for (what, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::BadConfig {
                    what,
                    value: v.to_string(),
                    allowed: "finite and not negative",
                });
            }
        }
        if let Some(f) = self.finger_force_n
            && !(f.is_finite() && f > 0.0)
        {
            return Err(Error::BadConfig {
                what: "finger_force_n",
                value: f.to_string(),
                allowed: "finite and positive",
            });
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(Error::BadConfig {
                what: "solver_iterations",
                value: self.solver_iterations.to_string(),
                allowed: "1 to 64",
            });
        }
        // Bound the work of one trial: at most 100 000 steps.
        let secs = self.total_seconds();
        if secs / self.dt_s > 100_000.0 || self.dt_s > 0.05 {
            return Err(Error::BadConfig {
                what: "dt_s",
                value: format!("{} ({secs:.1} s simulated)", self.dt_s),
                allowed: "at most 0.05 s and at most 100 000 steps per trial",
            });
        }
        if let Some(s) = &self.shake
            && !(s.amplitude_m.is_finite()
                && s.amplitude_m >= 0.0
                && s.amplitude_m <= 0.5
                && s.frequency_hz.is_finite()
                && s.frequency_hz > 0.0
                && s.strokes <= 1000)
        {
            return Err(Error::BadConfig {
                what: "shake",
                value: format!("{s:?}"),
                allowed: "amplitude 0 to 0.5 m, positive frequency, at most 1000 strokes",
            });
        }
        Ok(())
    }

    /// Simulated seconds of a full trial.
    pub fn total_seconds(&self) -> f64 {
        let shake = self
            .shake
            .as_ref()
            .map_or(0.0, |s| s.strokes as f64 / s.frequency_hz);
        self.settle_s
            + self.backoff_m / self.approach_speed_m_s
            + self.close_s
            + self.lift_m / self.lift_speed_m_s
            + self.hold_s
            + shake
    }
}

/// What the open hand collides with at a pose the trial would have to start from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Obstacle {
    /// The object.
    Object,
    /// The table.
    Table,
}

/// Which start pose collides.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum StartPose {
    /// The backed-off pose the approach starts from.
    PreGrasp,
    /// The grasp itself, with the hand open.
    Grasp,
}

/// How a trial ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Outcome {
    /// The object rose with the hand and stayed between both fingers to the end.
    Success,
    /// Flagged, not simulated: the open hand intersects something at a start pose.
    StartsInCollision {
        /// Which pose.
        pose: StartPose,
        /// With what.
        obstacle: Obstacle,
        /// The hand link whose shape intersects.
        link: String,
    },
    /// After closing, the object was not touched by both fingers.
    Missed,
    /// The object was held after closing but not at the end (slipped out or fell).
    Dropped,
}

impl Outcome {
    /// Whether the trial is a success.
    pub fn is_success(&self) -> bool {
        matches!(self, Outcome::Success)
    }

    /// Whether the trial was flagged and not simulated.
    pub fn is_flagged(&self) -> bool {
        matches!(self, Outcome::StartsInCollision { .. })
    }

    /// A short name for tables.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::StartsInCollision { .. } => "starts in collision",
            Outcome::Missed => "missed",
            Outcome::Dropped => "dropped",
        }
    }
}

/// A phase of the protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// The object alone settles on the table.
    Settle,
    /// The open hand moves from the backed-off pose to the grasp.
    Approach,
    /// The fingers close and squeeze.
    Close,
    /// The hand rises.
    Lift,
    /// The hand stays still.
    Hold,
    /// The hand shakes.
    Shake,
}

/// The state at the end of a phase.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseRecord {
    /// The phase.
    pub phase: Phase,
    /// Active contact points between the object and each finger.
    pub finger_contacts: [usize; 2],
    /// Normal force of each finger on the object, N (the last step's impulse over the step).
    pub finger_force_n: [f64; 2],
    /// Whether the object touches the table.
    pub on_table: bool,
    /// The object's pose.
    pub world_from_object: Isometry3<f64>,
    /// Each finger's joint value, m (`None` before the hand is placed).
    pub finger_travel_m: Option<[f64; 2]>,
}

/// The poses of one moment of a trial, for pictures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// The object (mesh frame).
    pub world_from_object: Isometry3<f64>,
    /// The grasp frame of the hand.
    pub world_from_grasp: Isometry3<f64>,
    /// Each finger's joint value, m.
    pub finger_travel_m: [f64; 2],
}

/// The record of one trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// The seed it ran with.
    pub seed: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Mass of the object, kg.
    pub object_mass_kg: f64,
    /// The end of each phase that ran, in order.
    pub phases: Vec<PhaseRecord>,
    /// How far the approach pushed the object, m (`None` when not simulated).
    pub approach_push_m: Option<f64>,
    /// Slip: how far the object moved in the hand's frame from the end of closing to the end,
    /// m (`None` when the fingers did not close on it).
    pub slip_m: Option<f64>,
    /// Slip: how far the object turned in the hand's frame over the same span, rad.
    pub slip_rad: Option<f64>,
    /// How far the object rose from its settled pose by the end, m.
    pub lift_achieved_m: f64,
    /// The hand open at the grasp, the object settled (before closing).
    pub before: Snapshot,
    /// The last moment (`None` when flagged and not simulated).
    pub after: Option<Snapshot>,
    /// The random shake directions (unit, world frame), one per stroke.
    pub shake_directions: Vec<Vector3<f64>>,
    /// Simulation steps run.
    pub steps: usize,
}

/// Half extents of the table (m); its top is the plane z = 0.
const TABLE_HALF: [f64; 3] = [1.0, 1.0, 0.05];

fn check_pose(what: &'static str, p: &Isometry3<f64>) -> Result<()> {
    let ok = p.translation.vector.iter().all(|c| c.is_finite())
        && p.rotation.coords.iter().all(|c| c.is_finite());
    if ok {
        Ok(())
    } else {
        Err(Error::NonFinite {
            what,
            value: format!("{p:?}"),
        })
    }
}

fn hand_shape(s: &HandShape) -> (Isometry3<f64>, SharedShape) {
    // Rapier's cylinders and capsules run along y; URDF's along z: a quarter turn about x.
    let y_to_z = Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2);
    match &s.primitive {
        Primitive::Box { half_extents } => (
            s.link_from_shape,
            SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z),
        ),
        Primitive::Sphere { radius } => (s.link_from_shape, SharedShape::ball(*radius)),
        Primitive::Cylinder {
            radius,
            half_length,
        } => (
            s.link_from_shape * y_to_z,
            SharedShape::cylinder(*half_length, *radius),
        ),
        Primitive::Capsule {
            radius,
            half_length,
        } => (
            s.link_from_shape,
            SharedShape::capsule_z(*half_length, *radius),
        ),
    }
}

fn parry_shape(p: &Primitive) -> (Isometry3<f64>, Box<dyn Shape>) {
    let y_to_z = Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2);
    match p {
        Primitive::Box { half_extents } => {
            (Isometry3::identity(), Box::new(Cuboid::new(*half_extents)))
        }
        Primitive::Sphere { radius } => (Isometry3::identity(), Box::new(Ball::new(*radius))),
        Primitive::Cylinder {
            radius,
            half_length,
        } => (y_to_z, Box::new(Cylinder::new(*half_length, *radius))),
        Primitive::Capsule {
            radius,
            half_length,
        } => (
            Isometry3::identity(),
            Box::new(Capsule::new_z(*half_length, *radius)),
        ),
    }
}

/// The first hand shape intersecting the object (at `world_from_object`) or the table, with the
/// hand's grasp frame at `world_from_grasp` and the fingers open; shapes grow by `margin_m`.
fn first_collision(
    hand: &Hand,
    object: &[parry3d_f64::shape::ConvexPolyhedron],
    world_from_object: &Isometry3<f64>,
    world_from_grasp: &Isometry3<f64>,
    margin_m: f64,
) -> Option<(Obstacle, String)> {
    let open = [hand.fingers[0].open_m, hand.fingers[1].open_m];
    let table = Cuboid::new(Vector3::from(TABLE_HALF));
    let world_from_table = Isometry3::translation(0.0, 0.0, -TABLE_HALF[2]);
    for (world_from_shape, s) in hand.world_shapes(world_from_grasp, open) {
        let (shape_from_parry, shape) = parry_shape(&s.primitive);
        let pose = world_from_shape * shape_from_parry;
        let hits = |pose2: &Isometry3<f64>, other: &dyn Shape| {
            query::distance(&pose, shape.as_ref(), pose2, other)
                .map(|d| d <= margin_m.max(0.0) && (margin_m > 0.0 || d <= 0.0))
                .unwrap_or(false)
        };
        for part in object {
            if hits(world_from_object, part) {
                return Some((Obstacle::Object, s.link.clone()));
            }
        }
        if hits(&world_from_table, &table) {
            return Some((Obstacle::Table, s.link.clone()));
        }
    }
    None
}

struct World {
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    islands: IslandManager,
    broad: DefaultBroadPhase,
    narrow: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    joints: ImpulseJointSet,
    multibody: MultibodyJointSet,
    ccd: CCDSolver,
    steps: usize,
}

impl World {
    fn step(&mut self) {
        self.pipeline.step(
            &Vector3::new(0.0, 0.0, -9.81),
            &self.params,
            &mut self.islands,
            &mut self.broad,
            &mut self.narrow,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.joints,
            &mut self.multibody,
            &mut self.ccd,
            &(),
            &(),
        );
        self.steps += 1;
    }
}

struct HandBodies {
    hand: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    finger_colliders: [Vec<ColliderHandle>; 2],
    joints: [ImpulseJointHandle; 2],
}

/// The world before the hand arrives: the table and the object.
struct Scene {
    w: World,
    body: RigidBodyHandle,
    object_collider: ColliderHandle,
    table_collider: ColliderHandle,
    /// The object's pose as placed (lowered to 1 mm above the table).
    placed: Isometry3<f64>,
    object_mass_kg: f64,
    polys: Vec<parry3d_f64::shape::ConvexPolyhedron>,
}

/// The table (a static box, top at z = 0) and the object (a dynamic body of convex parts,
/// its lowest point 1 mm above the table), not yet stepped.
fn table_scene(
    object: &ObjectShape,
    world_from_object: &Isometry3<f64>,
    cfg: &TrialConfig,
) -> Scene {
    let dt = cfg.dt_s;
    let mut w = World {
        pipeline: PhysicsPipeline::new(),
        params: IntegrationParameters {
            dt,
            num_solver_iterations: cfg.solver_iterations,
            contact_natural_frequency: cfg.contact_frequency_hz,
            length_unit: cfg.length_unit_m,
            ..IntegrationParameters::default()
        },
        islands: IslandManager::new(),
        broad: DefaultBroadPhase::new(),
        narrow: NarrowPhase::new(),
        bodies: RigidBodySet::new(),
        colliders: ColliderSet::new(),
        joints: ImpulseJointSet::new(),
        multibody: MultibodyJointSet::new(),
        ccd: CCDSolver::new(),
        steps: 0,
    };
    // Table: a static box with its top at z = 0.
    let table = w
        .bodies
        .insert(RigidBodyBuilder::fixed().translation(Vector3::new(0.0, 0.0, -TABLE_HALF[2])));
    let table_collider = w.colliders.insert_with_parent(
        ColliderBuilder::cuboid(TABLE_HALF[0], TABLE_HALF[1], TABLE_HALF[2]).friction(cfg.friction),
        table,
        &mut w.bodies,
    );
    // Object: a dynamic body of convex parts, its lowest point 1 mm above the table.
    let polys = object.polyhedra();
    let parts: Vec<(Isometry3<f64>, SharedShape)> = polys
        .iter()
        .map(|p| (Isometry3::identity(), SharedShape::new(p.clone())))
        .collect();
    let world_min_z = object
        .parts
        .iter()
        .flat_map(|p| p.vertices.iter())
        .map(|v| (world_from_object * v).z)
        .fold(f64::INFINITY, f64::min);
    let lower = Translation3::new(0.0, 0.0, 0.001 - world_min_z);
    let placed = lower * world_from_object;
    let body = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .pose(placed)
            .ccd_enabled(true)
            .can_sleep(false),
    );
    let object_collider = w.colliders.insert_with_parent(
        ColliderBuilder::compound(parts)
            .density(cfg.density_kg_m3)
            .friction(cfg.friction),
        body,
        &mut w.bodies,
    );
    let object_mass_kg = w.bodies[body].mass();
    Scene {
        w,
        body,
        object_collider,
        table_collider,
        placed,
        object_mass_kg,
        polys,
    }
}

/// Runs one trial of `hand` grasping `object` (its mesh frame at `world_from_object`, resting
/// on or just above the table top z = 0) at `world_from_grasp`, with the shake directions drawn
/// from `seed`.
///
/// The object is first lowered so its lowest point is 1 mm above the table and settles; the
/// grasp moves with it (it is held fixed in the object's frame). If the open hand at the grasp
/// or at the backed-off start intersects the object or the table, the trial is flagged
/// ([`Outcome::StartsInCollision`]) and not simulated.
pub fn run_trial(
    hand: &Hand,
    object: &ObjectShape,
    world_from_object: &Isometry3<f64>,
    world_from_grasp: &Isometry3<f64>,
    cfg: &TrialConfig,
    seed: u64,
) -> Result<Trial> {
    check_pose("object pose", world_from_object)?;
    check_pose("grasp pose", world_from_grasp)?;
    cfg.check()?;
    let shake_directions = draw_shake_directions(cfg, seed);

    let dt = cfg.dt_s;
    let Scene {
        mut w,
        body,
        object_collider,
        table_collider,
        placed,
        object_mass_kg,
        polys,
    } = table_scene(object, world_from_object, cfg);
    for _ in 0..(cfg.settle_s / dt).ceil() as usize {
        w.step();
    }
    let settled = *w.bodies[body].position();
    let object_from_grasp = placed.inverse() * world_from_grasp;
    let world_from_grasp = settled * object_from_grasp;
    let back = Translation3::from(-cfg.backoff_m * (world_from_grasp.rotation * Vector3::x()));
    let pre_grasp = back * world_from_grasp;
    let open = [hand.fingers[0].open_m, hand.fingers[1].open_m];
    let before = Snapshot {
        world_from_object: settled,
        world_from_grasp,
        finger_travel_m: open,
    };
    let mut phases = vec![PhaseRecord {
        phase: Phase::Settle,
        finger_contacts: [0, 0],
        finger_force_n: [0.0, 0.0],
        on_table: contact_of(&w, object_collider, table_collider).0 > 0,
        world_from_object: settled,
        finger_travel_m: None,
    }];
    for (pose, at) in [
        (StartPose::Grasp, world_from_grasp),
        (StartPose::PreGrasp, pre_grasp),
    ] {
        if let Some((obstacle, link)) =
            first_collision(hand, &polys, &settled, &at, cfg.collision_margin_m)
        {
            return Ok(Trial {
                seed,
                outcome: Outcome::StartsInCollision {
                    pose,
                    obstacle,
                    link,
                },
                object_mass_kg,
                phases,
                approach_push_m: None,
                slip_m: None,
                slip_rad: None,
                lift_achieved_m: 0.0,
                before,
                after: None,
                shake_directions,
                steps: w.steps,
            });
        }
    }

    let mut rig = add_hand(
        w,
        hand,
        &pre_grasp,
        cfg,
        body,
        object_collider,
        table_collider,
    );
    let hand_from_grasp = hand.hand_from_grasp;
    let world_from_hand = |g: &Isometry3<f64>| g * hand_from_grasp.inverse();

    let open0 = hand.fingers[0].open_m;
    rig.approach(&back, &world_from_grasp, open0, cfg);
    let approach_push_m =
        (rig.w.bodies[body].position().translation.vector - settled.translation.vector).norm();
    phases.push(rig.record(Phase::Approach));

    // Close: the driven finger's target moves towards the closed limit at the closing speed.
    let f0 = &hand.fingers[0];
    let v = cfg.close_speed_m_s.min(f0.velocity_m_s);
    let close_steps = (cfg.close_s / dt).ceil() as usize;
    let mut target = open0;
    for _ in 0..close_steps {
        target = (target - v * dt).max(f0.closed_m);
        rig.step(&world_from_hand(&world_from_grasp), target);
    }
    let closed = rig.record(Phase::Close);
    let grasped = closed.finger_contacts.iter().all(|&c| c > 0);
    let hand_from_object_closed = rig.hand_from_object();
    phases.push(closed);

    if grasped {
        rig.lift_hold_shake(
            &world_from_grasp,
            target,
            cfg,
            &shake_directions,
            &mut phases,
        );
    }
    let last = rig.record(Phase::Close);
    let lift_achieved_m = rig.w.bodies[body].position().translation.z - settled.translation.z;
    let slip = hand_from_object_closed.inverse() * rig.hand_from_object();
    let held = last.finger_contacts.iter().all(|&c| c > 0)
        && !last.on_table
        && lift_achieved_m >= cfg.min_lift_fraction * cfg.lift_m;
    let outcome = if !grasped {
        Outcome::Missed
    } else if held {
        Outcome::Success
    } else {
        Outcome::Dropped
    };
    let after = Snapshot {
        world_from_object: *rig.w.bodies[body].position(),
        world_from_grasp: rig.w.bodies[rig.hb.hand].position() * hand_from_grasp,
        finger_travel_m: last.finger_travel_m.unwrap_or(open),
    };
    Ok(Trial {
        seed,
        outcome,
        object_mass_kg,
        phases,
        approach_push_m: Some(approach_push_m),
        slip_m: grasped.then(|| slip.translation.vector.norm()),
        slip_rad: grasped.then(|| slip.rotation.angle()),
        lift_achieved_m,
        before,
        after: Some(after),
        shake_directions,
        steps: rig.w.steps,
    })
}

/// The shake's stroke directions: uniformly random horizontal unit vectors from `seed`.
fn draw_shake_directions(cfg: &TrialConfig, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    cfg.shake.as_ref().map_or(Vec::new(), |s| {
        (0..s.strokes)
            .map(|_| {
                let a: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                Vector3::new(a.cos(), a.sin(), 0.0)
            })
            .collect()
    })
}

/// Adds the hand at `pre_grasp` (grasp frame) to the settled scene: the kinematic hand body
/// with the hand link's shapes, and each finger open on its prismatic joint.
fn add_hand<'a>(
    mut w: World,
    hand: &'a Hand,
    pre_grasp: &Isometry3<f64>,
    cfg: &TrialConfig,
    body: RigidBodyHandle,
    object_collider: ColliderHandle,
    table_collider: ColliderHandle,
) -> Rig<'a> {
    // The hand: kinematic body at the backed-off pose, fingers open on their joints.
    let hand_from_grasp = hand.hand_from_grasp;
    let world_from_hand = |g: &Isometry3<f64>| g * hand_from_grasp.inverse();
    let hand_body = w
        .bodies
        .insert(RigidBodyBuilder::kinematic_position_based().pose(world_from_hand(pre_grasp)));
    for s in &hand.palm {
        let (pose, shape) = hand_shape(s);
        w.colliders.insert_with_parent(
            ColliderBuilder::new(shape)
                .position(pose)
                .friction(cfg.friction),
            hand_body,
            &mut w.bodies,
        );
    }
    let mut finger_bodies = Vec::with_capacity(2);
    let mut finger_colliders: [Vec<ColliderHandle>; 2] = [Vec::new(), Vec::new()];
    let mut joint_handles = Vec::with_capacity(2);
    for (i, f) in hand.fingers.iter().enumerate() {
        let fb = w.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(world_from_hand(pre_grasp) * f.hand_from_link(f.open_m))
                .gravity_scale(0.0)
                .ccd_enabled(true)
                .can_sleep(false),
        );
        let per_shape = cfg.finger_mass_kg / f.shapes.len() as f64;
        for s in &f.shapes {
            let (pose, shape) = hand_shape(s);
            finger_colliders[i].push(
                w.colliders.insert_with_parent(
                    ColliderBuilder::new(shape)
                        .position(pose)
                        .mass(per_shape)
                        .friction(cfg.friction),
                    fb,
                    &mut w.bodies,
                ),
            );
        }
        let along = x_onto(&f.axis);
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
            .local_frame1(
                f.hand_from_joint * Isometry3::from_parts(Translation3::identity(), along),
            )
            .local_frame2(Isometry3::from_parts(Translation3::identity(), along))
            .limits(JointAxis::LinX, [f.closed_m, f.open_m])
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .contacts_enabled(false)
            .build();
        joint_handles.push(w.joints.insert(hand_body, fb, joint, true));
        finger_bodies.push(fb);
    }
    let force = cfg.finger_force_n.unwrap_or(hand.fingers[0].effort_n);
    Rig {
        w,
        hand,
        hb: HandBodies {
            hand: hand_body,
            fingers: [finger_bodies[0], finger_bodies[1]],
            finger_colliders,
            joints: [joint_handles[0], joint_handles[1]],
        },
        body,
        object_collider,
        table_collider,
        force,
        finger_mass: cfg.finger_mass_kg,
    }
}

/// The world with the hand in it.
struct Rig<'a> {
    w: World,
    hand: &'a Hand,
    hb: HandBodies,
    body: RigidBodyHandle,
    object_collider: ColliderHandle,
    table_collider: ColliderHandle,
    force: f64,
    finger_mass: f64,
}

impl Rig<'_> {
    /// Joint value of finger `i`: its offset from the joint origin along the joint axis.
    fn travel(&self, i: usize) -> f64 {
        let f = &self.hand.fingers[i];
        let hand_from_finger = self.w.bodies[self.hb.hand].position().inverse()
            * self.w.bodies[self.hb.fingers[i]].position();
        let d = hand_from_finger.translation.vector - f.hand_from_joint.translation.vector;
        d.dot(&(f.hand_from_joint.rotation * f.axis.into_inner()))
    }

    fn hand_from_object(&self) -> Isometry3<f64> {
        self.w.bodies[self.hb.hand].position().inverse() * self.w.bodies[self.body].position()
    }

    /// One step with the hand moving to `world_from_hand` and the driven finger's target at
    /// `target0`.
    ///
    /// The first finger is position-driven with its force limited to the effort: a stiff
    /// spring (full force at 2 mm lag, critically damped) whose force saturates at the limit,
    /// so once its target passes the object the finger squeezes with exactly the limit. The
    /// second finger follows the first's joint value through a much stiffer servo (the URDF's
    /// mimic: the Franka Hand's rack couples both fingers), so the hand closes symmetrically
    /// about its centre and pushes an off-centre object to the middle, as the real gripper does.
    fn step(&mut self, world_from_hand: &Isometry3<f64>, target0: f64) {
        let t0 = self.travel(0);
        let m = self.finger_mass;
        let k0 = self.force / 0.002;
        let ks = 10.0 * self.force / 0.001;
        let f1 = &self.hand.fingers[1];
        let mimic = t0.clamp(f1.closed_m, f1.open_m);
        let drives = [
            (target0, k0, 2.0 * (k0 * m).sqrt(), self.force),
            (mimic, ks, 2.0 * (ks * m).sqrt(), 10.0 * self.force),
        ];
        for (i, (target, k, d, max)) in drives.into_iter().enumerate() {
            if let Some(j) = self.w.joints.get_mut(self.hb.joints[i], true) {
                j.data
                    .set_motor(JointAxis::LinX, target, 0.0, k, d)
                    .set_motor_max_force(JointAxis::LinX, max);
            }
        }
        self.w.bodies[self.hb.hand].set_next_kinematic_position(*world_from_hand);
        self.w.step();
    }

    /// The approach: the hand moves from `back * world_from_grasp` to the grasp along a
    /// straight line at the approach speed, the fingers held at `open0`.
    fn approach(
        &mut self,
        back: &Translation3<f64>,
        world_from_grasp: &Isometry3<f64>,
        open0: f64,
        cfg: &TrialConfig,
    ) {
        let hand_from_grasp = self.hand.hand_from_grasp;
        let n = (cfg.backoff_m / (cfg.approach_speed_m_s * cfg.dt_s))
            .ceil()
            .max(1.0) as usize;
        for k in 1..=n {
            let s = k as f64 / n as f64;
            let g = Translation3::from((1.0 - s) * back.vector) * world_from_grasp;
            self.step(&(g * hand_from_grasp.inverse()), open0);
        }
    }

    /// Lift by `cfg.lift_m`, hold, and shake if `cfg.shake` says so, the driven finger's target
    /// staying at `target`; appends each phase's record.
    fn lift_hold_shake(
        &mut self,
        world_from_grasp: &Isometry3<f64>,
        target: f64,
        cfg: &TrialConfig,
        shake_directions: &[Vector3<f64>],
        phases: &mut Vec<PhaseRecord>,
    ) {
        let dt = cfg.dt_s;
        let hand_from_grasp = self.hand.hand_from_grasp;
        let world_from_hand = |g: &Isometry3<f64>| g * hand_from_grasp.inverse();
        // Lift.
        let n = (cfg.lift_m / (cfg.lift_speed_m_s * dt)).ceil().max(1.0) as usize;
        let mut top = *world_from_grasp;
        for k in 1..=n {
            top = Translation3::new(0.0, 0.0, cfg.lift_m * k as f64 / n as f64) * world_from_grasp;
            self.step(&world_from_hand(&top), target);
        }
        phases.push(self.record(Phase::Lift));
        for _ in 0..(cfg.hold_s / dt).ceil() as usize {
            self.step(&world_from_hand(&top), target);
        }
        phases.push(self.record(Phase::Hold));
        if let Some(shake) = &cfg.shake {
            let per = (1.0 / (shake.frequency_hz * dt)).ceil().max(2.0) as usize;
            for d in shake_directions {
                for k in 1..=per {
                    let phase = 2.0 * std::f64::consts::PI * k as f64 / per as f64;
                    let g = Translation3::from(d * shake.amplitude_m * phase.sin()) * top;
                    self.step(&world_from_hand(&g), target);
                }
            }
            phases.push(self.record(Phase::Shake));
        }
    }

    fn record(&self, phase: Phase) -> PhaseRecord {
        let mut finger_contacts = [0; 2];
        let mut finger_force_n = [0.0; 2];
        for i in 0..2 {
            for &c in &self.hb.finger_colliders[i] {
                let (n, f) = contact_of(&self.w, self.object_collider, c);
                finger_contacts[i] += n;
                finger_force_n[i] += f;
            }
        }
        PhaseRecord {
            phase,
            finger_contacts,
            finger_force_n,
            on_table: contact_of(&self.w, self.object_collider, self.table_collider).0 > 0,
            world_from_object: *self.w.bodies[self.body].position(),
            finger_travel_m: Some([self.travel(0), self.travel(1)]),
        }
    }
}

fn contact_of(w: &World, a: ColliderHandle, b: ColliderHandle) -> (usize, f64) {
    match w.narrow.contact_pair(a, b) {
        Some(p) if p.has_any_active_contact => {
            let n = p
                .manifolds
                .iter()
                .map(|m| m.data.solver_contacts.len())
                .sum();
            (n, p.total_impulse_magnitude() / w.params.dt)
        }
        _ => (0, 0.0),
    }
}

/// Points of `object`'s convex parts in the world at `world_from_object`, for pictures.
pub fn object_points(
    object: &ObjectShape,
    world_from_object: &Isometry3<f64>,
) -> Vec<Vec<Point3<f64>>> {
    object
        .parts
        .iter()
        .map(|p| p.vertices.iter().map(|v| world_from_object * v).collect())
        .collect()
}

/// The corners (or, for round shapes, a sampled outline) of each hand shape in the world, for
/// pictures: the hand's grasp frame at `world_from_grasp`, fingers at `travel_m`.
pub fn hand_points(
    hand: &Hand,
    world_from_grasp: &Isometry3<f64>,
    travel_m: [f64; 2],
) -> Vec<Vec<Point3<f64>>> {
    hand.world_shapes(world_from_grasp, travel_m)
        .into_iter()
        .map(|(pose, s)| {
            let (shape_from_parry, shape) = parry_shape(&s.primitive);
            let aabb = shape.compute_local_aabb();
            aabb.vertices()
                .iter()
                .map(|v| pose * shape_from_parry * v)
                .collect()
        })
        .collect()
}
