//! Physics-checked grasp success: a parallel-jaw hand read from URDF grasps an object made of
//! convex parts on a table in the rapier3d physics engine (64-bit build, on the workspace's
//! parry3d-f64 0.25 and nalgebra 0.34).
//!
//! The principal function in this crate is [`run_trial`]: a [`Hand`] (from
//! [`Hand::from_chain`] or [`Hand::panda`]), an [`ObjectShape`] (from [`decompose`] or a
//! [`DecompositionCache`]), the object's and the grasp's poses, a [`TrialConfig`] and a seed
//! give a [`Trial`]: its [`Outcome`], per-phase contacts, slip and before/after snapshots.
//!
//! Frames: the grasp frame of the workspace (approach along +x, fingers closing along z,
//! origin at the tool centre point); the table top is the world plane z = 0, gravity along −z.
//!
//! ```
//! use grasp_sim::{DecompositionConfig, Hand, TrialConfig, decompose, run_trial};
//! use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};
//!
//! let hand = Hand::panda()?;
//! let cube = sdf_data::TriangleMesh::cuboid(Vector3::new(0.02, 0.02, 0.04));
//! let shape = decompose(&cube, &DecompositionConfig::default(), "box")?;
//! // Top-down grasp 3 cm below the top of an 8 cm tall, 4 cm wide box standing on the table.
//! let r = Rotation3::from_matrix_unchecked(Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0));
//! let world_from_grasp = Isometry3::from_parts(Vector3::new(0.0, 0.0, 0.05).into(), UnitQuaternion::from_rotation_matrix(&r));
//! let world_from_object = Isometry3::translation(0.0, 0.0, 0.04);
//! let trial = run_trial(&hand, &shape, &world_from_object, &world_from_grasp, &TrialConfig::default(), 7)?;
//! assert!(trial.outcome.is_success(), "{:?}", trial.outcome);
//! # Ok::<(), grasp_sim::Error>(())
//! ```

mod error;
mod hand;
mod object;
mod trial;

pub use crate::error::{Error, Result};
pub use crate::hand::{Finger, Hand, HandShape, Primitive};
pub use crate::object::{
    ConvexPart, DecompositionCache, DecompositionConfig, MAX_CONVEX_HULLS, MAX_RESOLUTION,
    MAX_TRIANGLES, MIN_EXTENT_M, ObjectShape, decompose,
};
pub use crate::trial::{
    Obstacle, Outcome, Phase, PhaseRecord, Shake, Snapshot, StartPose, Trial, TrialConfig,
    hand_points, object_points, run_trial,
};
