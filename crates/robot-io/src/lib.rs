//! Robot kinematics from URDF: forward kinematics, Jacobians, inverse kinematics,
//! a Franka Panda model and parallel-jaw gripper geometry.
//!
//! The principal type in this crate is [`Chain`], a robot's kinematic tree loaded from URDF
//! ([`load_urdf`], [`Chain::from_urdf_str`], or [`panda`]).
//! Poses are `nalgebra::Isometry3<f64>` named `a_from_b`; every pose a `Chain` returns is
//! `base_from_link`, the base being the URDF's root link. Units are SI (m, rad).
//!
//! ```
//! let chain = robot_io::panda()?;
//! let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04];
//! let base_from_tcp = chain.link_pose_by_name(&q, robot_io::PANDA_TCP_LINK)?;
//! assert!(base_from_tcp.translation.vector.norm() > 0.3);
//! # Ok::<(), robot_io::Error>(())
//! ```

mod approach;
mod chain;
mod error;
mod files;
mod fk;
mod gripper;
mod ik;
mod jacobian;
mod mesh_path;
mod panda;

pub use crate::approach::{
    Approach, MAX_APPROACH_STEPS, PANDA_READY_Q, approach_trajectory, panda_grasp_ik,
    panda_grasp_trajectory,
};
pub use crate::chain::{
    Chain, CollisionShape, Geometry, Joint, JointKind, JointLimits, JointValue, Link, LinkMesh,
    MAX_URDF_BYTES, load_urdf,
};
pub use crate::error::{Error, Result};
pub use crate::files::{
    GRASP_CONVENTION, GRASP_MATRIX_TOLERANCE, Grasp, GraspFile, JointCsv, JointTrajectory,
    MAX_GRASP_FILE_BYTES, MAX_JOINT_CSV_BYTES, MAX_JSON_BYTES, PoseRows, QUATERNION_NORM_TOLERANCE,
    pose_from_rows, pose_to_rows, read_grasp_file, read_joint_csv, read_json, read_trajectory_json,
    write_atomic, write_grasp_file, write_joint_csv, write_json,
};
pub use crate::fk::LimitViolation;
pub use crate::gripper::{
    GripperBox, MeshCollider, ParallelJawGripper, closing_region_points, collides_with_mesh,
    collides_with_points, colliding_points,
};
pub use crate::ik::{
    IkConfig, IkSolution, MAX_IK_DAMPING, MAX_IK_ITERATIONS, MAX_IK_RESTARTS,
    MAX_IK_TOTAL_ITERATIONS, ik, ik_path,
};
pub use crate::mesh_path::resolve_mesh_reference;
pub use crate::panda::{
    PANDA_BASE_LINK, PANDA_FINGER_JOINT, PANDA_FLANGE_LINK, PANDA_GRASP_LINK, PANDA_HAND_LINK,
    PANDA_TCP_LINK, PANDA_URDF, panda, panda_arm, panda_urdf_path,
};

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
