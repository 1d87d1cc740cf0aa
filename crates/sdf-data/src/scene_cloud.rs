//! Raw scene clouds to object clouds: an axis-aligned crop box and the removal of the table
//! plane by RANSAC.
//!
//! Convention: the cloud is in the **world frame** with `up` pointing away from the table
//! (default `+z`), metres. A cloud from a depth camera is in the camera's frame (OpenCV axes:
//! `x` right, `y` down, `z` forward); map it with the camera's pose `world_from_camera`
//! ([`crate::DepthCamera::world_from_camera`]) first, `p_world = world_from_camera · p_camera`,
//! so that the crop box is in world coordinates and the table's normal is `up`.

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, Result};

/// The points of `points` inside the closed box `[lo, hi]`.
pub fn crop_box(
    points: &[Point3<f64>],
    lo: &Point3<f64>,
    hi: &Point3<f64>,
) -> Result<Vec<Point3<f64>>> {
    if !(0..3).all(|k| lo[k].is_finite() && hi[k].is_finite() && lo[k] <= hi[k]) {
        return Err(Error::InvalidArgument(format!(
            "crop box needs finite corners with min ≤ max on every axis, got min {lo:?}, max {hi:?}"
        )));
    }
    Ok(points
        .iter()
        .filter(|p| (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]))
        .copied()
        .collect())
}

/// Settings of [`remove_table_plane`].
#[derive(Clone, Debug, PartialEq)]
pub struct TablePlaneConfig {
    /// RANSAC hypotheses (planes through 3 random points).
    pub iterations: usize,
    /// Points closer than this to the plane are its inliers, metres.
    pub inlier_distance_m: f64,
    /// The table's normal, pointing away from it (world `+z` by default).
    pub up: Vector3<f64>,
    /// Largest angle between a candidate plane's normal and `up`, degrees.
    pub max_tilt_deg: f64,
    /// Also remove the points below the plane (the far side from `up`) by more than
    /// `inlier_distance_m`: the table's underside, the floor.
    pub remove_below: bool,
}

impl Default for TablePlaneConfig {
    /// 500 hypotheses, 5 mm inliers, `up = +z`, 20° tilt, points below removed.
    fn default() -> Self {
        TablePlaneConfig {
            iterations: 500,
            inlier_distance_m: 0.005,
            up: Vector3::z(),
            max_tilt_deg: 20.0,
            remove_below: true,
        }
    }
}

/// What [`remove_table_plane`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct TablePlane {
    /// Unit normal of the plane (the side of `up`).
    pub normal: Vector3<f64>,
    /// Offset: the plane is `normal · p = offset`.
    pub offset: f64,
    /// Points of the input on the plane (within the inlier distance).
    pub inliers: usize,
    /// The points kept (off the plane, and above it when `remove_below`).
    pub kept: Vec<Point3<f64>>,
}

/// Finds the dominant plane whose normal is within `max_tilt_deg` of `up` by RANSAC (seeded
/// by `rng`), refits it by least squares on its inliers, and removes its points (see
/// [`TablePlaneConfig`]). Errors when the cloud has fewer than 3 points, the settings are out
/// of range, or no such plane has an inlier beyond its 3 sample points.
pub fn remove_table_plane(
    points: &[Point3<f64>],
    config: &TablePlaneConfig,
    rng: &mut ChaCha8Rng,
) -> Result<TablePlane> {
    let up = config.up.try_normalize(1e-12).ok_or_else(|| {
        Error::InvalidArgument(format!(
            "table plane: `up` {:?} has no direction",
            config.up
        ))
    })?;
    let distance_ok = config.inlier_distance_m.is_finite() && config.inlier_distance_m > 0.0;
    if !distance_ok || !(0.0..=90.0).contains(&config.max_tilt_deg) || config.iterations == 0 {
        return Err(Error::InvalidArgument(format!(
            "table plane: needs iterations ≥ 1, inlier distance > 0 and tilt in 0..=90°, got {}, {} m, {}°",
            config.iterations, config.inlier_distance_m, config.max_tilt_deg
        )));
    }
    if points.len() < 3 {
        return Err(Error::InvalidArgument(format!(
            "table plane: the cloud has {} points, at least 3 are needed",
            points.len()
        )));
    }
    let cos_tilt = config.max_tilt_deg.to_radians().cos();
    let d = config.inlier_distance_m;
    let count = |n: &Vector3<f64>, c: f64| {
        points
            .iter()
            .filter(|p| (n.dot(&p.coords) - c).abs() < d)
            .count()
    };
    let mut best: Option<(usize, Vector3<f64>, f64)> = None;
    for _ in 0..config.iterations {
        let i = rng.random_range(0..points.len());
        let j = rng.random_range(0..points.len());
        let k = rng.random_range(0..points.len());
        let n = (points[j] - points[i]).cross(&(points[k] - points[i]));
        let Some(mut n) = n.try_normalize(1e-12) else {
            continue;
        };
        if n.dot(&up) < 0.0 {
            n = -n;
        }
        if n.dot(&up) < cos_tilt {
            continue;
        }
        let c = n.dot(&points[i].coords);
        let inliers = count(&n, c);
        if best.is_none_or(|(b, _, _)| inliers > b) {
            best = Some((inliers, n, c));
        }
    }
    let Some((_, n, c)) = best.filter(|(b, _, _)| *b > 3) else {
        return Err(Error::InvalidArgument(format!(
            "table plane: no plane within {}° of up {:?} holds more than 3 of the {} points (is the cloud in the world frame, `up` pointing away from the table?)",
            config.max_tilt_deg,
            up,
            points.len()
        )));
    };
    // Least-squares refit: the inliers' centroid and their direction of least spread.
    let inl: Vec<&Point3<f64>> = points
        .iter()
        .filter(|p| (n.dot(&p.coords) - c).abs() < d)
        .collect();
    let centroid = inl.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / inl.len() as f64;
    let cov = inl.iter().fold(nalgebra::Matrix3::zeros(), |a, p| {
        let q = p.coords - centroid;
        a + q * q.transpose()
    });
    let eig = cov.symmetric_eigen();
    let (kmin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .fold((0, f64::MAX), |a, (k, &v)| if v < a.1 { (k, v) } else { a });
    let mut normal: Vector3<f64> = eig.eigenvectors.column(kmin).into_owned();
    if normal.dot(&up) < 0.0 {
        normal = -normal;
    }
    let (normal, offset) = if normal.dot(&up) >= cos_tilt {
        (normal, normal.dot(&centroid))
    } else {
        (n, c)
    };
    let kept: Vec<Point3<f64>> = points
        .iter()
        .filter(|p| {
            let h = normal.dot(&p.coords) - offset;
            h >= d || (!config.remove_below && h <= -d)
        })
        .copied()
        .collect();
    Ok(TablePlane {
        normal,
        offset,
        inliers: points.len() - kept.len(),
        kept,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A tilted table (normal 5° off `z`, through (0, 0, 0.7)) with ±1 mm noise, 2000 points;
    /// a sphere of radius 4 cm standing on it, 500 points: the labels are the truth.
    fn scene(rng: &mut ChaCha8Rng) -> (Vec<Point3<f64>>, Vec<bool>, Vector3<f64>) {
        let n = Vector3::new(5f64.to_radians().sin(), 0.0, 5f64.to_radians().cos());
        let (u, v) = (Vector3::y().cross(&n).normalize(), Vector3::y());
        let o = Vector3::new(0.0, 0.0, 0.7);
        let mut pts = Vec::new();
        let mut table = Vec::new();
        for _ in 0..2000 {
            let (a, b) = (rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4));
            let e = rng.random_range(-0.001..0.001);
            pts.push(Point3::from(o + u * a + v * b + n * e));
            table.push(true);
        }
        let c = o + n * 0.045;
        for _ in 0..500 {
            let d = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize();
            pts.push(Point3::from(c + d * 0.04));
            table.push(false);
        }
        (pts, table, n)
    }

    #[test]
    fn ransac_finds_the_table_and_keeps_the_object() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (pts, table, n) = scene(&mut rng);
        let r = remove_table_plane(
            &pts,
            &TablePlaneConfig::default(),
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        assert!(r.normal.angle(&n).to_degrees() < 0.5, "{:?}", r.normal);
        let truth = n.dot(&Vector3::new(0.0, 0.0, 0.7));
        assert!(
            (r.offset - truth).abs() < 5e-4,
            "offset {} vs {truth}, {} inliers",
            r.offset,
            r.inliers
        );
        // Every table point removed; the sphere's points more than 5 mm above the table kept.
        let off = |p: &Point3<f64>| n.dot(&p.coords) - 0.7 * n.z;
        let above: Vec<&Point3<f64>> = pts
            .iter()
            .zip(&table)
            .filter(|(p, t)| !**t && off(p) > 0.006)
            .map(|(p, _)| p)
            .collect();
        assert!(r.kept.iter().all(|p| off(p) > 0.004));
        assert!(above.iter().all(|p| r.kept.contains(p)));
        // Same seed, same result.
        let again = remove_table_plane(
            &pts,
            &TablePlaneConfig::default(),
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
        assert_eq!(again, r);
    }

    #[test]
    fn crop_and_bad_settings() {
        let pts = [
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 1.0, 1.0),
            Point3::new(0.5, 0.2, 0.9),
        ];
        let c = crop_box(
            &pts,
            &Point3::new(0.0, 0.0, 0.0),
            &Point3::new(0.5, 0.5, 1.0),
        )
        .unwrap();
        assert_eq!(c, vec![pts[0], pts[2]]);
        assert!(
            crop_box(
                &pts,
                &Point3::new(1.0, 0.0, 0.0),
                &Point3::new(0.0, 1.0, 1.0)
            )
            .is_err()
        );
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert!(remove_table_plane(&pts[..2], &TablePlaneConfig::default(), &mut rng).is_err());
        // A vertical wall is no table.
        let wall: Vec<Point3<f64>> = (0..100)
            .map(|k| Point3::new(0.0, (k % 10) as f64 * 0.01, (k / 10) as f64 * 0.01))
            .collect();
        let e = remove_table_plane(&wall, &TablePlaneConfig::default(), &mut rng).unwrap_err();
        assert!(e.to_string().contains("world frame"), "{e}");
    }
}
