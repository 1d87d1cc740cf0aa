//! Robot kinematics from URDF: forward kinematics, Jacobians, inverse kinematics,
//! a Franka Panda model and parallel-jaw gripper geometry.
//!
//! Skeleton: filled by the robot-io issue (#5).
