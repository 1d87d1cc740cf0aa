//! A parallel-jaw gripper as boxes in its grasp frame, and the two checks grasp transfer uses:
//! collision of the open gripper with a point cloud or a mesh, and the points in the closing
//! region between the fingers.
//!
//! Grasp frame convention (the grasp-transfer method's, from its `get_gripper_simple_mesh`):
//! origin at the tool centre point between the fingertips, approach along +x, fingers closing
//! along z (the left finger on +z), y completing a right-handed frame.
//! At opening `w` the inner finger faces lie at `z = ±w/2`.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{Cuboid, TriMesh, TriMeshFlags};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A box of the gripper, in the grasp frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripperBox {
    /// Box centre and axes in the grasp frame.
    pub grasp_from_box: Isometry3<f64>,
    /// Half extents along the box axes (m).
    pub half_extents: Vector3<f64>,
}

impl GripperBox {
    /// The 8 corners in the grasp frame.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let h = self.half_extents;
        let mut out = [Point3::origin(); 8];
        for (i, c) in out.iter_mut().enumerate() {
            let s = |bit: usize| if i & (1 << bit) != 0 { 1.0 } else { -1.0 };
            *c = self.grasp_from_box * Point3::new(s(0) * h.x, s(1) * h.y, s(2) * h.z);
        }
        out
    }
}

/// A parallel-jaw gripper described in its grasp frame (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParallelJawGripper {
    /// Name, for reports.
    pub name: String,
    /// Boxes of the hand body (everything but the fingers), in the grasp frame.
    pub palm: Vec<GripperBox>,
    /// Half extents of one finger box along the grasp axes (x approach, y, z closing) (m).
    pub finger_half_extents: Vector3<f64>,
    /// Grasp-frame x of the finger boxes' centres (m).
    pub finger_center_x: f64,
    /// Largest opening between the inner finger faces (m).
    pub max_opening_m: f64,
}

impl ParallelJawGripper {
    /// The Franka Hand, matching the collision boxes of this crate's `assets/panda/panda.urdf`:
    /// palm 0.058 (approach) × 0.064 × 0.204 (closing direction) m ending 0.0450 m behind the TCP
    /// along the approach, fingers 0.054 × 0.020 × 0.018 m centred 0.018 m behind it,
    /// opening 0 to 0.08 m.
    pub fn panda() -> ParallelJawGripper {
        // In the hand frame (z approach, y closing, origin at the flange): palm centre z = 0.029,
        // finger centres z = 0.0584 + 0.027; the TCP is at z = 0.1034.
        const TCP_Z: f64 = 0.1034;
        ParallelJawGripper {
            name: "franka_hand".to_string(),
            palm: vec![GripperBox {
                grasp_from_box: Isometry3::translation(0.029 - TCP_Z, 0.0, 0.0),
                half_extents: Vector3::new(0.029, 0.032, 0.102),
            }],
            finger_half_extents: Vector3::new(0.027, 0.010, 0.009),
            finger_center_x: 0.0584 + 0.027 - TCP_Z,
            max_opening_m: 0.08,
        }
    }

    /// The two finger boxes (left on +z, right on −z) at opening `opening_m`, in the grasp frame.
    pub fn fingers(&self, opening_m: f64) -> [GripperBox; 2] {
        let hz = self.finger_half_extents.z;
        let z = 0.5 * opening_m + hz;
        let finger = |z: f64| GripperBox {
            grasp_from_box: Isometry3::translation(self.finger_center_x, 0.0, z),
            half_extents: self.finger_half_extents,
        };
        [finger(z), finger(-z)]
    }

    /// Palm and finger boxes at opening `opening_m`, in the grasp frame.
    pub fn collision_boxes(&self, opening_m: f64) -> Vec<GripperBox> {
        let mut boxes = self.palm.clone();
        boxes.extend(self.fingers(opening_m));
        boxes
    }

    /// The region swept by the fingers when they close from `opening_m`: the box between the
    /// inner finger faces, as deep (x) and wide (y) as the fingers, in the grasp frame.
    pub fn closing_region(&self, opening_m: f64) -> GripperBox {
        GripperBox {
            grasp_from_box: Isometry3::from_parts(
                Translation3::new(self.finger_center_x, 0.0, 0.0),
                Default::default(),
            ),
            half_extents: Vector3::new(
                self.finger_half_extents.x,
                self.finger_half_extents.y,
                0.5 * opening_m,
            ),
        }
    }

    fn check_opening(&self, opening_m: f64) -> Result<()> {
        if !(opening_m.is_finite() && (0.0..=self.max_opening_m).contains(&opening_m)) {
            return Err(Error::BadOpening {
                gripper: self.name.clone(),
                opening_m,
                max_opening_m: self.max_opening_m,
            });
        }
        Ok(())
    }
}

fn inside_box(b: &GripperBox, p_grasp: &Point3<f64>, margin_m: f64) -> bool {
    let local = b.grasp_from_box.inverse_transform_point(p_grasp);
    let h = b.half_extents.add_scalar(margin_m);
    local.x.abs() <= h.x && local.y.abs() <= h.y && local.z.abs() <= h.z
}

/// Indices of the points (world frame) inside any gripper box, each box inflated by
/// `margin_m` on every side, with the gripper at `world_from_grasp` opened to `opening_m`.
pub fn colliding_points(
    gripper: &ParallelJawGripper,
    world_from_grasp: &Isometry3<f64>,
    opening_m: f64,
    points: &[Point3<f64>],
    margin_m: f64,
) -> Result<Vec<usize>> {
    gripper.check_opening(opening_m)?;
    let boxes = gripper.collision_boxes(opening_m);
    Ok(points
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            let p_grasp = world_from_grasp.inverse_transform_point(p);
            boxes.iter().any(|b| inside_box(b, &p_grasp, margin_m))
        })
        .map(|(i, _)| i)
        .collect())
}

/// Whether any point (world frame) lies inside the open gripper (see [`colliding_points`]).
pub fn collides_with_points(
    gripper: &ParallelJawGripper,
    world_from_grasp: &Isometry3<f64>,
    opening_m: f64,
    points: &[Point3<f64>],
    margin_m: f64,
) -> Result<bool> {
    gripper.check_opening(opening_m)?;
    let boxes = gripper.collision_boxes(opening_m);
    Ok(points.iter().any(|p| {
        let p_grasp = world_from_grasp.inverse_transform_point(p);
        boxes.iter().any(|b| inside_box(b, &p_grasp, margin_m))
    }))
}

/// Indices of the points (world frame) in the closing region between the fingers
/// ([`ParallelJawGripper::closing_region`]): what the gripper would hold when it closes.
pub fn closing_region_points(
    gripper: &ParallelJawGripper,
    world_from_grasp: &Isometry3<f64>,
    opening_m: f64,
    points: &[Point3<f64>],
) -> Result<Vec<usize>> {
    gripper.check_opening(opening_m)?;
    let region = gripper.closing_region(opening_m);
    Ok(points
        .iter()
        .enumerate()
        .filter(|(_, p)| inside_box(&region, &world_from_grasp.inverse_transform_point(p), 0.0))
        .map(|(i, _)| i)
        .collect())
}

/// A triangle mesh prepared for gripper collision queries (a parry `TriMesh` with a BVH).
pub struct MeshCollider {
    mesh: TriMesh,
    solid: bool,
}

impl MeshCollider {
    /// Builds the collider from a mesh in the world frame (m).
    ///
    /// When the mesh is consistently oriented (closed, outward faces), boxes wholly inside it
    /// count as collisions too (`solid`); otherwise only boxes that cross its surface do.
    pub fn new(mesh: &sdf_data::TriangleMesh) -> Result<MeshCollider> {
        let vertices: Vec<Point3<f64>> = mesh.vertices.clone();
        let faces = mesh.faces.clone();
        if let Ok(mesh) =
            TriMesh::with_flags(vertices.clone(), faces.clone(), TriMeshFlags::ORIENTED)
        {
            return Ok(MeshCollider { mesh, solid: true });
        }
        let mesh = TriMesh::new(vertices, faces).map_err(|e| Error::BadMesh {
            message: format!("{e:?}"),
        })?;
        Ok(MeshCollider { mesh, solid: false })
    }

    /// Whether boxes wholly inside the mesh are detected (see [`MeshCollider::new`]).
    pub fn is_solid(&self) -> bool {
        self.solid
    }
}

/// Whether the gripper at `world_from_grasp`, opened to `opening_m`, with every box inflated by
/// `margin_m`, intersects the mesh (or, for a solid collider, lies inside it).
pub fn collides_with_mesh(
    gripper: &ParallelJawGripper,
    world_from_grasp: &Isometry3<f64>,
    opening_m: f64,
    mesh: &MeshCollider,
    margin_m: f64,
) -> Result<bool> {
    gripper.check_opening(opening_m)?;
    let identity = Isometry3::identity();
    for b in gripper.collision_boxes(opening_m) {
        let world_from_box = world_from_grasp * b.grasp_from_box;
        let cuboid = Cuboid::new(b.half_extents.add_scalar(margin_m));
        // Cuboid against a triangle mesh is supported by parry's default dispatcher;
        // an unsupported pair would be a broken invariant of this function, not bad input.
        let hit =
            parry3d_f64::query::intersection_test(&world_from_box, &cuboid, &identity, &mesh.mesh)
                .expect("parry supports cuboid-trimesh intersection tests");
        if hit {
            return Ok(true);
        }
        if mesh.solid {
            let centre = Point3::from(world_from_box.translation.vector);
            if mesh.mesh.contains_point(&identity, &centre) {
                return Ok(true);
            }
        }
    }
    Ok(false)
}
