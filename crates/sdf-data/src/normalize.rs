//! Normalisation to the unit sphere, exactly as the official grasp-transfer code does it
//! (`compute_unit_sphere_transform` in mesh_to_sdf / `dataio.py`):
//! translation `t = −c` with `c` the centre of the axis-aligned bounding box (for point clouds,
//! `compute_unit_sphere_transform_pcd`: the mean of the points), scale `s = 1 / max ‖v + t‖`,
//! normalised coordinates `x' = s (x + t)`.
//!
//! The map is returned as an explicit similarity `normalized_from_object` (scale `s`, no
//! rotation, translation `s t`), so nothing about the frame is implicit: object points are
//! recovered with `normalized_from_object.inverse() * x'` and a distance `d'` measured in the
//! normalised frame is `d' / s` in object units.

use nalgebra::{Point3, Similarity3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::mesh::{TriangleMesh, bounding_box};

/// The similarity `x ↦ s (x − c)` with `s = 1 / max ‖v − c‖`.
fn sphere_from_centre(points: &[Point3<f64>], centre: Point3<f64>) -> Result<Similarity3<f64>> {
    let radius = points
        .iter()
        .map(|p| (p - centre).norm())
        .fold(0.0, f64::max);
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "cannot normalise {} points to the unit sphere: their radius around {centre} is {radius}",
            points.len()
        )));
    }
    let s = 1.0 / radius;
    Ok(Similarity3::from_parts(
        Translation3::from(-centre.coords * s),
        UnitQuaternion::identity(),
        s,
    ))
}

/// `normalized_from_object` of a mesh: bounding-box centre to the origin, farthest vertex at radius 1.
pub fn unit_sphere_transform(mesh: &TriangleMesh) -> Result<Similarity3<f64>> {
    let (lo, hi) = bounding_box(&mesh.vertices)
        .ok_or_else(|| Error::InvalidArgument("cannot normalise a mesh without vertices".into()))?;
    sphere_from_centre(&mesh.vertices, nalgebra::center(&lo, &hi))
}

/// `normalized_from_object` of a point cloud: the mean to the origin, farthest point at radius 1.
pub fn unit_sphere_transform_of_points(points: &[Point3<f64>]) -> Result<Similarity3<f64>> {
    if points.is_empty() {
        return Err(Error::InvalidArgument(
            "cannot normalise an empty point cloud".into(),
        ));
    }
    let mean = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords)
        / points.len() as f64;
    sphere_from_centre(points, Point3::from(mean))
}

/// The mesh mapped into the unit sphere, with the map used (`normalized_from_object`).
pub fn normalize_mesh(mesh: &TriangleMesh) -> Result<(TriangleMesh, Similarity3<f64>)> {
    let normalized_from_object = unit_sphere_transform(mesh)?;
    Ok((
        mesh.transformed_similarity(&normalized_from_object),
        normalized_from_object,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_official_formula_by_hand() {
        // Box from (1, 2, 3) to (3, 6, 4) plus one vertex inside: centre (2, 4, 3.5); the
        // farthest corner is at distance √(1 + 4 + 0.25) = √5.25.
        let mesh = TriangleMesh {
            vertices: vec![
                Point3::new(1.0, 2.0, 3.0),
                Point3::new(3.0, 6.0, 4.0),
                Point3::new(2.5, 2.0, 3.0),
            ],
            faces: vec![[0, 1, 2]],
        };
        let t = unit_sphere_transform(&mesh).unwrap();
        let s = 1.0 / 5.25f64.sqrt();
        assert!((t.scaling() - s).abs() < 1e-15);
        for v in &mesh.vertices {
            let by_hand = (v.coords + Vector3::new(-2.0, -4.0, -3.5)) * s;
            assert!(((t * v).coords - by_hand).norm() < 1e-14);
        }
        let back = t.inverse() * (t * mesh.vertices[2]);
        assert!((back - mesh.vertices[2]).norm() < 1e-14);
    }

    #[test]
    fn point_clouds_use_the_mean() {
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(3.0, 0.0, 0.0),
        ];
        let t = unit_sphere_transform_of_points(&pts).unwrap();
        // Mean x = 1, farthest point at distance 2.
        assert!((t * pts[2] - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-15);
        assert!((t * pts[0] - Point3::new(-0.5, 0.0, 0.0)).norm() < 1e-15);
        assert!(unit_sphere_transform_of_points(&[]).is_err());
        assert!(unit_sphere_transform_of_points(&pts[..1]).is_err());
    }
}
