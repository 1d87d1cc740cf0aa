//! A box model of the open Franka Panda hand for collision checks against a point cloud.
//! Local to this crate until `robot-io`'s gripper lands.
//!
//! Gripper frame (the official code's convention): approach along +x, fingers closing along z,
//! the grasp point (frame origin) between the fingertips. Dimensions from the Panda hand
//! (fingers 20 mm × 20 mm × 50 mm, opening 80 mm, palm 200 mm × 60 mm × 70 mm behind the fingers).

use nalgebra::{Isometry3, Point3, Vector3};

/// An axis-aligned box in the gripper frame.
#[derive(Clone, Copy, Debug)]
struct Aabb {
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

impl Aabb {
    fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.lo[k] && p[k] <= self.hi[k])
    }
}

fn boxes() -> [Aabb; 3] {
    let finger = |z0: f64, z1: f64| Aabb {
        lo: Vector3::new(-0.045, -0.01, z0),
        hi: Vector3::new(0.005, 0.01, z1),
    };
    [
        finger(0.04, 0.06),
        finger(-0.06, -0.04),
        Aabb {
            lo: Vector3::new(-0.115, -0.03, -0.10),
            hi: Vector3::new(-0.045, 0.03, 0.10),
        },
    ]
}

/// Number of `cloud` points (world frame) inside the open hand placed at `world_from_gripper`.
pub fn colliding_points(world_from_gripper: &Isometry3<f64>, cloud: &[Point3<f64>]) -> usize {
    let gripper_from_world = world_from_gripper.inverse();
    let b = boxes();
    cloud
        .iter()
        .filter(|p| {
            let q = (gripper_from_world * *p).coords;
            b.iter().any(|bx| bx.contains(&q))
        })
        .count()
}

/// Corners of the hand's boxes (two fingers, palm) in the world, for drawing: per box 8 corners,
/// corner `k` has bit 0 → x high, bit 1 → y high, bit 2 → z high.
pub fn box_corners(world_from_gripper: &Isometry3<f64>) -> Vec<[Point3<f64>; 8]> {
    boxes()
        .iter()
        .map(|b| {
            std::array::from_fn(|k| {
                let pick = |bit: usize, i: usize| if k >> bit & 1 == 1 { b.hi[i] } else { b.lo[i] };
                world_from_gripper * Point3::new(pick(0, 0), pick(1, 1), pick(2, 2))
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_between_the_fingers_are_free_and_on_a_finger_collide() {
        let pose = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.0, 0.0, 1.0));
        let between = pose * Point3::new(-0.01, 0.0, 0.0);
        let on_finger = pose * Point3::new(-0.01, 0.0, 0.05);
        let palm = pose * Point3::new(-0.08, 0.0, 0.0);
        assert_eq!(colliding_points(&pose, &[between]), 0);
        assert_eq!(colliding_points(&pose, &[on_finger]), 1);
        assert_eq!(colliding_points(&pose, &[palm, on_finger, between]), 2);
    }
}
