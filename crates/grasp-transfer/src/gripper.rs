//! Collision of the open Franka hand with a point cloud, through `robot-io`'s parallel-jaw
//! gripper (boxes matching the Panda URDF's collision geometry).
//!
//! Gripper frame (the official code's convention, shared with `robot-io`): approach along +x,
//! fingers closing along z, origin at the tool centre point between the fingertips.

use nalgebra::{Isometry3, Point3};
use robot_io::ParallelJawGripper;

/// Opening of the hand during the approach (its maximum, 8 cm).
pub const OPENING_M: f64 = 0.08;

/// Number of `cloud` points (world frame) inside the open hand placed at `world_from_gripper`.
pub fn colliding_points(world_from_gripper: &Isometry3<f64>, cloud: &[Point3<f64>]) -> usize {
    robot_io::colliding_points(
        &ParallelJawGripper::panda(),
        world_from_gripper,
        OPENING_M,
        cloud,
        0.0,
    )
    .map(|v| v.len())
    .unwrap_or_else(|_| unreachable!("the opening is within the Panda hand's range"))
}

/// Corners of the hand's boxes (palm, two fingers) in the world, for drawing: per box 8 corners,
/// corner `k` has bit 0 → +x, bit 1 → +y, bit 2 → +z half extent.
pub fn box_corners(world_from_gripper: &Isometry3<f64>) -> Vec<[Point3<f64>; 8]> {
    ParallelJawGripper::panda()
        .collision_boxes(OPENING_M)
        .iter()
        .map(|b| b.corners().map(|c| world_from_gripper * c))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn points_between_the_fingers_are_free_and_on_a_finger_collide() {
        let pose = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 1.0));
        // Between the fingertips, on a finger (inner face at z = 0.04, 18 mm thick), in the palm.
        let between = pose * Point3::new(-0.01, 0.0, 0.0);
        let on_finger = pose * Point3::new(-0.01, 0.0, 0.045);
        let palm = pose * Point3::new(-0.07, 0.0, 0.0);
        assert_eq!(colliding_points(&pose, &[between]), 0);
        assert_eq!(colliding_points(&pose, &[on_finger]), 1);
        assert_eq!(colliding_points(&pose, &[palm, on_finger, between]), 2);
        assert_eq!(box_corners(&pose).len(), 3);
    }
}
