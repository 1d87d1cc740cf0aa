//! Local surfaces: the points within a radius of a frame (the grasp frame), in that frame.
//!
//! This is the selection of the official part dataset (`sample_within_sphere`, radius 0.5 in the
//! unit-sphere frame): a point `x` of the object frame is kept when `‖frame_from_object · x‖ < r`.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::error::{Error, Result};

/// Points of `points` (object frame) within `radius` of the frame `object_from_frame`, and their
/// indices into `points`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LocalSurface {
    /// Indices into the input of the kept points.
    pub indices: Vec<usize>,
    /// The kept points expressed in the local frame (`frame_from_object · x`).
    pub points: Vec<Point3<f64>>,
}

fn check_radius(radius: f64) -> Result<()> {
    if radius.is_finite() && radius > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "local-surface radius must be finite and > 0, got {radius}"
        )))
    }
}

/// Selects the points within `radius` (strictly) of the origin of `object_from_frame` and
/// expresses them in that frame.
pub fn local_surface(
    points: &[Point3<f64>],
    object_from_frame: &Isometry3<f64>,
    radius: f64,
) -> Result<LocalSurface> {
    check_radius(radius)?;
    let frame_from_object = object_from_frame.inverse();
    let r2 = radius * radius;
    let mut out = LocalSurface::default();
    for (i, p) in points.iter().enumerate() {
        let q = frame_from_object * p;
        if q.coords.norm_squared() < r2 {
            out.indices.push(i);
            out.points.push(q);
        }
    }
    Ok(out)
}

/// Like [`local_surface`], also rotating the normals of the kept points into the local frame.
pub fn local_surface_with_normals(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    object_from_frame: &Isometry3<f64>,
    radius: f64,
) -> Result<(LocalSurface, Vec<Vector3<f64>>)> {
    if normals.len() != points.len() {
        return Err(Error::InvalidArgument(format!(
            "{} points but {} normals",
            points.len(),
            normals.len()
        )));
    }
    let local = local_surface(points, object_from_frame, radius)?;
    let frame_from_object = object_from_frame.inverse();
    let n = local
        .indices
        .iter()
        .map(|&i| frame_from_object.rotation * normals[i])
        .collect();
    Ok((local, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn keeps_the_ball_and_expresses_it_in_the_frame() {
        // Frame at (1, 0, 0), rotated 90° about z: its x axis is the object's y axis.
        let object_from_frame = Isometry3::from_parts(
            Translation3::new(1.0, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let points = [
            Point3::new(1.0, 0.2, 0.0),  // 0.2 along the frame's x
            Point3::new(1.3, 0.0, 0.0),  // 0.3 along the frame's −y
            Point3::new(0.0, 0.0, 0.0),  // 1 away
            Point3::new(1.0, 0.0, 0.49), // 0.49 along z
        ];
        let normals = [Vector3::y(), Vector3::x(), Vector3::z(), Vector3::z()];
        let (l, n) =
            local_surface_with_normals(&points, &normals, &object_from_frame, 0.5).unwrap();
        assert_eq!(l.indices, vec![0, 1, 3]);
        let expect = [
            Point3::new(0.2, 0.0, 0.0),
            Point3::new(0.0, -0.3, 0.0),
            Point3::new(0.0, 0.0, 0.49),
        ];
        for (q, e) in l.points.iter().zip(&expect) {
            assert!((q - e).norm() < 1e-12, "{q} vs {e}");
        }
        assert!((n[0] - Vector3::x()).norm() < 1e-12);
        assert!((n[1] + Vector3::y()).norm() < 1e-12);
        assert!(local_surface(&points, &object_from_frame, 0.0).is_err());
        assert!(
            local_surface_with_normals(&points, &normals[..1], &object_from_frame, 1.0).is_err()
        );
    }
}
