//! Point clouds: the [`PointCloud`] type, voxel down-sampling, radius outlier removal, the
//! unsigned distance to a cloud through a k-d tree (`kiddo`), and the check that a cloud is not
//! degenerate ([`check_not_degenerate`]: not on a point or a line) for computations that need extent.

use std::collections::HashMap;

use kiddo::SquaredEuclidean;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use crate::error::{Error, Result, memory_path};
use crate::mesh::check_finite;

/// Bucket size of the k-d trees.
const BUCKET: usize = 32;

type Tree = ImmutableKdTree<f64, u32, 3, BUCKET>;

/// A point cloud with optional per-point normals.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Points.
    pub points: Vec<Point3<f64>>,
    /// Normals, one per point, when known.
    pub normals: Option<Vec<Vector3<f64>>>,
}

impl PointCloud {
    /// A cloud of points without normals.
    pub fn from_points(points: Vec<Point3<f64>>) -> Self {
        PointCloud {
            points,
            normals: None,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// `true` without points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks finiteness of points and normals and that there is one normal per point.
    pub fn validate(&self) -> Result<()> {
        let path = memory_path();
        check_finite(&path, "point", &self.points)?;
        if let Some(n) = &self.normals {
            if n.len() != self.points.len() {
                return Err(Error::InvalidArgument(format!(
                    "{} points but {} normals",
                    self.points.len(),
                    n.len()
                )));
            }
            let as_points: Vec<Point3<f64>> = n.iter().map(|v| Point3::from(*v)).collect();
            check_finite(&path, "normal", &as_points)?;
        }
        Ok(())
    }

    /// Refuses a degenerate cloud (on a point or a line); see [`check_not_degenerate`].
    pub fn check_not_degenerate(&self, what: &str) -> Result<()> {
        check_not_degenerate(&self.points, what)
    }

    /// The cloud mapped by `b_from_a` (the cloud must be in frame `a`); normals are rotated.
    pub fn transformed(&self, b_from_a: &Isometry3<f64>) -> PointCloud {
        PointCloud {
            points: self.points.iter().map(|p| b_from_a * p).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| n.iter().map(|v| b_from_a.rotation * v).collect()),
        }
    }

    /// The points (and normals) at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            normals: self
                .normals
                .as_ref()
                .map(|n| indices.iter().map(|&i| n[i]).collect()),
        }
    }
}

/// Relative spread below which a principal axis of a cloud counts as absent: a cloud whose second
/// (third) principal standard deviation is under `DEGENERATE_RATIO` times its first lies on a line
/// (a plane) up to rounding.
pub const DEGENERATE_RATIO: f64 = 1e-6;

/// Standard deviations of `points` along their principal axes, largest first (0 for fewer than two
/// points); the square roots of the eigenvalues of the covariance matrix.
pub fn principal_spread(points: &[Point3<f64>]) -> [f64; 3] {
    if points.len() < 2 {
        return [0.0; 3];
    }
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut cov = nalgebra::Matrix3::zeros();
    for p in points {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    cov /= n;
    let mut ev: Vec<f64> = nalgebra::SymmetricEigen::new(cov)
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    [ev[0], ev[1], ev[2]]
}

/// Refuses a degenerate cloud: fewer than 3 points, non-finite coordinates, or points that all
/// lie on one point or one line (the second principal spread under [`DEGENERATE_RATIO`] times
/// the largest). For the method crates, where a cloud enters a computation that needs extent in
/// more than one direction (fitting a pose and a shape to it); `what` names the cloud.
///
/// A planar cloud is accepted: a partial view of one flat face of an object is planar.
pub fn check_not_degenerate(points: &[Point3<f64>], what: &str) -> Result<()> {
    if points.len() < 3 {
        return Err(Error::InvalidArgument(format!(
            "{what} has {} points; at least 3 are needed",
            points.len()
        )));
    }
    if let Some(i) = points
        .iter()
        .position(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        let p = points[i];
        return Err(Error::NonFinite {
            path: std::path::PathBuf::from(what),
            what: "point",
            index: i,
            x: p.x,
            y: p.y,
            z: p.z,
        });
    }
    let s = principal_spread(points);
    let shape = if s[0] == 0.0 {
        Some("all on one point")
    } else if s[1] <= DEGENERATE_RATIO * s[0] {
        Some("on one line")
    } else {
        None
    };
    match shape {
        Some(shape) => Err(Error::InvalidArgument(format!(
            "{what} is degenerate: its {} points lie {shape} (principal standard deviations {:.3e}, {:.3e}, {:.3e})",
            points.len(),
            s[0],
            s[1],
            s[2]
        ))),
        None => Ok(()),
    }
}

fn tree_of(points: &[Point3<f64>]) -> Tree {
    let coords: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
    ImmutableKdTree::new_from_slice(&coords)
}

/// Voxel down-sampling: one point per occupied cubic voxel of edge `voxel` (grid anchored at the
/// origin), the mean of the points in it; normals are averaged and renormalised.
///
/// The output is ordered by voxel index (x, then y, then z), so it does not depend on input order.
pub fn voxel_downsample(cloud: &PointCloud, voxel: f64) -> Result<PointCloud> {
    if !(voxel.is_finite() && voxel > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "voxel size must be finite and > 0, got {voxel}"
        )));
    }
    cloud.validate()?;
    let mut cells: HashMap<[i64; 3], (Vector3<f64>, Vector3<f64>, usize)> = HashMap::new();
    for (i, p) in cloud.points.iter().enumerate() {
        let key = [0, 1, 2].map(|k| (p[k] / voxel).floor() as i64);
        let e = cells
            .entry(key)
            .or_insert((Vector3::zeros(), Vector3::zeros(), 0));
        e.0 += p.coords;
        if let Some(n) = &cloud.normals {
            e.1 += n[i];
        }
        e.2 += 1;
    }
    let mut keys: Vec<_> = cells.keys().copied().collect();
    keys.sort_unstable();
    let mut out = PointCloud {
        points: Vec::with_capacity(keys.len()),
        normals: cloud
            .normals
            .as_ref()
            .map(|_| Vec::with_capacity(keys.len())),
    };
    for k in keys {
        let (sum, nsum, count) = cells[&k];
        out.points.push(Point3::from(sum / count as f64));
        if let Some(n) = out.normals.as_mut() {
            n.push(nsum.try_normalize(0.0).unwrap_or_else(Vector3::zeros));
        }
    }
    Ok(out)
}

/// Settings of [`radius_outlier_removal`]; the default is the official real-data pipeline's
/// (at least 32 neighbours within 2 cm).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RadiusOutlierConfig {
    /// Minimum number of *other* points within `radius` for a point to be kept.
    pub min_neighbours: usize,
    /// Search radius, metres (or the cloud's unit).
    pub radius: f64,
}

impl Default for RadiusOutlierConfig {
    fn default() -> Self {
        RadiusOutlierConfig {
            min_neighbours: 32,
            radius: 0.02,
        }
    }
}

/// Indices of the points with at least `min_neighbours` other points within `radius` (inclusive).
pub fn radius_inliers(cloud: &PointCloud, config: &RadiusOutlierConfig) -> Result<Vec<usize>> {
    if !(config.radius.is_finite() && config.radius > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "outlier radius must be finite and > 0, got {}",
            config.radius
        )));
    }
    cloud.validate()?;
    if cloud.is_empty() {
        return Ok(Vec::new());
    }
    let tree = tree_of(&cloud.points);
    let r2 = config.radius * config.radius;
    let keep: Vec<bool> = cloud
        .points
        .par_iter()
        .map(|p| {
            let n = tree
                .within_unsorted::<SquaredEuclidean>(&[p.x, p.y, p.z], r2)
                .len();
            // The point finds itself.
            n > config.min_neighbours
        })
        .collect();
    Ok((0..cloud.len()).filter(|&i| keep[i]).collect())
}

/// The cloud without radius outliers (see [`radius_inliers`]).
pub fn radius_outlier_removal(
    cloud: &PointCloud,
    config: &RadiusOutlierConfig,
) -> Result<PointCloud> {
    Ok(cloud.select(&radius_inliers(cloud, config)?))
}

/// Unsigned distance to a point cloud (nearest neighbour in a k-d tree).
#[derive(Clone, Debug)]
pub struct CloudDistance {
    tree: Tree,
    points: Vec<Point3<f64>>,
}

impl CloudDistance {
    /// Builds the tree; errors on an empty cloud or non-finite points.
    pub fn new(points: &[Point3<f64>]) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::Empty {
                path: memory_path(),
                what: "points",
            });
        }
        check_finite(&memory_path(), "point", points)?;
        Ok(CloudDistance {
            tree: tree_of(points),
            points: points.to_vec(),
        })
    }

    /// Distance from `p` to the nearest cloud point, and that point's index.
    pub fn nearest(&self, p: &Point3<f64>) -> (f64, usize) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z]);
        (nn.distance.sqrt(), nn.item as usize)
    }

    /// Distance from `p` to the nearest cloud point.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.nearest(p).0
    }

    /// Distances of many points, in parallel; same order as `queries`.
    pub fn distances(&self, queries: &[Point3<f64>]) -> Vec<f64> {
        queries
            .par_iter()
            .with_min_len(256)
            .map(|p| self.distance(p))
            .collect()
    }

    /// The cloud's points.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(seed: u64, n: usize) -> Vec<Point3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0))))
            .collect()
    }

    #[test]
    fn nearest_equals_brute_force() {
        let cloud = random(1, 3000);
        let d = CloudDistance::new(&cloud).unwrap();
        let queries = random(2, 500);
        let fast = d.distances(&queries);
        for (q, f) in queries.iter().zip(fast) {
            let brute = cloud
                .iter()
                .map(|p| (p - q).norm())
                .fold(f64::INFINITY, f64::min);
            assert!((f - brute).abs() < 1e-12);
        }
        assert!(CloudDistance::new(&[]).is_err());
    }

    #[test]
    fn outliers_counted_by_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // A dense blob plus scattered points.
        let mut pts: Vec<Point3<f64>> = (0..2000)
            .map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-0.03..0.03))))
            .collect();
        pts.extend(
            (0..50).map(|_| Point3::from(Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)))),
        );
        let cloud = PointCloud::from_points(pts.clone());
        let cfg = RadiusOutlierConfig::default();
        let kept = radius_inliers(&cloud, &cfg).unwrap();
        let brute: Vec<usize> = (0..pts.len())
            .filter(|&i| {
                (0..pts.len())
                    .filter(|&j| {
                        j != i && (pts[i] - pts[j]).norm_squared() <= cfg.radius * cfg.radius
                    })
                    .count()
                    >= cfg.min_neighbours
            })
            .collect();
        assert_eq!(kept, brute);
        assert!(kept.len() > 1500 && kept.len() < 2050);
    }

    #[test]
    fn voxel_means_by_hand() {
        let cloud = PointCloud {
            points: vec![
                Point3::new(0.1, 0.1, 0.1),
                Point3::new(0.3, 0.3, 0.3),
                Point3::new(1.5, 0.0, 0.0),
                Point3::new(-0.1, 0.0, 0.0),
            ],
            normals: Some(vec![Vector3::x(), Vector3::y(), Vector3::z(), Vector3::z()]),
        };
        let d = voxel_downsample(&cloud, 1.0).unwrap();
        // Voxels sorted: (-1,0,0), (0,0,0), (1,0,0).
        assert_eq!(d.points.len(), 3);
        assert!((d.points[0] - Point3::new(-0.1, 0.0, 0.0)).norm() < 1e-15);
        assert!((d.points[1] - Point3::new(0.2, 0.2, 0.2)).norm() < 1e-15);
        let n = d.normals.unwrap();
        assert!((n[1] - Vector3::new(1.0, 1.0, 0.0).normalize()).norm() < 1e-15);
        assert!(voxel_downsample(&cloud, 0.0).is_err());
    }
}
