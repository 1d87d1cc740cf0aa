//! Seeded point sampling: area-uniform surface points with normals, Gaussian near-surface
//! points, uniform points in the unit ball or a box, and the official SDF sample mixture.
//!
//! The mixture follows the grasp-transfer preprocessing (`pre_process_meshes.py` calling the
//! mesh_to_sdf fork's `sample_sdf_near_surface(mesh, 25000)`): in the unit-sphere frame,
//! 2 × 11 750 points = random surface points + N(0, σ²) per axis at two σ's, plus 1 500 points
//! uniform in the unit ball; the part dataset adds a pool of 250 000 area-uniform surface points
//! with interpolated vertex normals. Here the signed distance is exact (closest triangle) instead
//! of the fork's nearest-scan-point estimate.

use nalgebra::{Point3, Similarity3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;
use crate::normalize::normalize_mesh;
use crate::sdf::MeshSdf;
use crate::watertight::WatertightMesh;

/// Which normal a surface sample carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceNormals {
    /// The normal of the sampled face (exact for a faceted surface).
    Face,
    /// Angle-weighted vertex normals interpolated barycentrically and renormalised
    /// (what trimesh's `sample` + vertex normals give the official code).
    Interpolated,
}

/// Surface samples: points and their unit normals, in the mesh's frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfaceSamples {
    /// Points on the surface.
    pub points: Vec<Point3<f64>>,
    /// Unit normals, one per point (outward).
    pub normals: Vec<Vector3<f64>>,
}

/// Angle-weighted, unit vertex normals (zero for vertices used by no non-degenerate face).
pub fn vertex_normals(mesh: &TriangleMesh) -> Vec<Vector3<f64>> {
    let mut acc = vec![Vector3::zeros(); mesh.vertices.len()];
    for (f, face) in mesh.faces.iter().enumerate() {
        let t = mesh.triangle(f);
        let n = mesh.face_area_normal(f);
        let l = n.norm();
        if l == 0.0 {
            continue;
        }
        let n = n / l;
        for k in 0..3 {
            let e1 = t[(k + 1) % 3] - t[k];
            let e2 = t[(k + 2) % 3] - t[k];
            let d = e1.norm() * e2.norm();
            if d > 0.0 {
                acc[face[k] as usize] += n * (e1.dot(&e2) / d).clamp(-1.0, 1.0).acos();
            }
        }
    }
    acc.into_iter()
        .map(|n| n.try_normalize(0.0).unwrap_or_else(Vector3::zeros))
        .collect()
}

/// `n` points uniform over the surface area, with normals.
///
/// Errors if the mesh has no area.
pub fn sample_surface(
    mesh: &TriangleMesh,
    n: usize,
    normals: SurfaceNormals,
    rng: &mut ChaCha8Rng,
) -> Result<SurfaceSamples> {
    let mut cdf = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0;
    for f in 0..mesh.faces.len() {
        total += mesh.face_area_normal(f).norm();
        cdf.push(total);
    }
    if !(total.is_finite() && total > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "cannot sample a surface of area {total}"
        )));
    }
    let vn = match normals {
        SurfaceNormals::Interpolated => vertex_normals(mesh),
        SurfaceNormals::Face => Vec::new(),
    };
    let mut out = SurfaceSamples {
        points: Vec::with_capacity(n),
        normals: Vec::with_capacity(n),
    };
    for _ in 0..n {
        let u = rng.random::<f64>() * total;
        let f = cdf.partition_point(|&c| c <= u).min(cdf.len() - 1);
        let [a, b, c] = mesh.triangle(f);
        // Uniform barycentric coordinates (Osada et al. 2002).
        let s = rng.random::<f64>().sqrt();
        let r2 = rng.random::<f64>();
        let (wa, wb, wc) = (1.0 - s, s * (1.0 - r2), s * r2);
        out.points
            .push(Point3::from(a.coords * wa + b.coords * wb + c.coords * wc));
        let face_n = mesh.face_area_normal(f).normalize();
        let normal = match normals {
            SurfaceNormals::Face => face_n,
            SurfaceNormals::Interpolated => {
                let [ia, ib, ic] = mesh.faces[f];
                (vn[ia as usize] * wa + vn[ib as usize] * wb + vn[ic as usize] * wc)
                    .try_normalize(1e-12)
                    .unwrap_or(face_n)
            }
        };
        out.normals.push(normal);
    }
    Ok(out)
}

/// `n` points: each a random point of `surface` plus N(0, σ²) noise on every axis.
pub fn sample_near_surface(
    surface: &[Point3<f64>],
    n: usize,
    sigma: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Point3<f64>>> {
    if surface.is_empty() {
        return Err(Error::InvalidArgument(
            "no surface points to perturb".into(),
        ));
    }
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(Error::InvalidArgument(format!(
            "noise sigma must be finite and ≥ 0, got {sigma}"
        )));
    }
    Ok((0..n)
        .map(|_| {
            let p = surface[rng.random_range(0..surface.len())];
            let g = Vector3::from_fn(|_, _| StandardNormal.sample(rng));
            p + g * sigma
        })
        .collect())
}

/// `n` points uniform in the ball of `radius` around the origin (rejection from the cube).
pub fn sample_ball(n: usize, radius: f64, rng: &mut ChaCha8Rng) -> Vec<Point3<f64>> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        if v.norm_squared() <= 1.0 {
            out.push(Point3::from(v * radius));
        }
    }
    out
}

/// `n` points uniform in the box `[lo, hi]`.
pub fn sample_box(
    n: usize,
    lo: &Point3<f64>,
    hi: &Point3<f64>,
    rng: &mut ChaCha8Rng,
) -> Vec<Point3<f64>> {
    (0..n)
        .map(|_| {
            Point3::from(Vector3::from_fn(|k, _| {
                lo[k] + (hi[k] - lo[k]) * rng.random::<f64>()
            }))
        })
        .collect()
}

/// Sizes and noise levels of an SDF sample set; the presets are [`SdfSamplingConfig::official`]
/// and [`SdfSamplingConfig::upstream_mesh_to_sdf`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SdfSamplingConfig {
    /// Preset name written into dataset metadata.
    pub name: String,
    /// Near-surface points per σ.
    pub n_near_per_sigma: usize,
    /// Noise standard deviations, unit-sphere units.
    pub sigmas: Vec<f64>,
    /// Points uniform in the unit ball.
    pub n_uniform: usize,
    /// Area-uniform surface points (the pool the training batches draw zero-SDF points from).
    pub n_surface: usize,
    /// Number of surface points the near-surface points are drawn around.
    pub n_surface_for_noise: usize,
    /// Normals of the surface pool.
    pub surface_normals: SurfaceNormals,
}

impl SdfSamplingConfig {
    /// The official grasp-transfer mixture: 2 × 11 750 near-surface points at σ = 0.5625 and
    /// 0.05625 (the mesh_to_sdf fork's `0.0025·225` and `0.00025·225`), 1 500 uniform in the
    /// unit ball, 250 000 surface points with interpolated normals.
    ///
    /// The ×225 factor is the fork's only change to upstream mesh_to_sdf and postdates the paper;
    /// see [`SdfSamplingConfig::upstream_mesh_to_sdf`] for upstream's values.
    pub fn official() -> Self {
        SdfSamplingConfig {
            name: "official".into(),
            n_near_per_sigma: 11_750,
            sigmas: vec![0.0025 * 225.0, 0.00025 * 225.0],
            n_uniform: 1_500,
            n_surface: 250_000,
            n_surface_for_noise: 100_000,
            surface_normals: SurfaceNormals::Interpolated,
        }
    }

    /// The same mixture with upstream mesh_to_sdf's noise: σ = 0.0025 and 0.00025.
    pub fn upstream_mesh_to_sdf() -> Self {
        SdfSamplingConfig {
            name: "upstream_mesh_to_sdf".into(),
            sigmas: vec![0.0025, 0.00025],
            ..Self::official()
        }
    }

    /// The preset with every count divided by `factor` (at least 1 each), for quick runs and tests.
    pub fn scaled_down(mut self, factor: usize) -> Self {
        let f = factor.max(1);
        let div = |n: usize| (n / f).max(1);
        self.n_near_per_sigma = div(self.n_near_per_sigma);
        self.n_uniform = div(self.n_uniform);
        self.n_surface = div(self.n_surface);
        self.n_surface_for_noise = div(self.n_surface_for_noise);
        self.name = format!("{}/{f}", self.name);
        self
    }
}

/// An SDF sample set of one object, everything in the unit-sphere (normalised) frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfSampleSet {
    /// The map from the mesh's frame to the frame of every array here.
    pub normalized_from_object: Similarity3<f64>,
    /// Surface pool (SDF 0) and its normals.
    pub surface: SurfaceSamples,
    /// Off-surface query points: near-surface per σ in order, then uniform.
    pub points: Vec<Point3<f64>>,
    /// Exact signed distance of each point, unit-sphere units (divide by the scale of
    /// `normalized_from_object` for object units), negative inside.
    pub sdf: Vec<f64>,
}

/// Normalises the mesh to the unit sphere and draws the mixture of `config` with exact SDF values.
pub fn sample_sdf(
    mesh: &WatertightMesh,
    config: &SdfSamplingConfig,
    rng: &mut ChaCha8Rng,
) -> Result<SdfSampleSet> {
    let (normalized, normalized_from_object) = normalize_mesh(mesh.mesh())?;
    // A similarity with positive scale keeps a watertight mesh watertight.
    let normalized = WatertightMesh::new(normalized)?;
    let sdf_of = MeshSdf::new(&normalized);
    let surface = sample_surface(
        normalized.mesh(),
        config.n_surface,
        config.surface_normals,
        rng,
    )?;
    let noise_base = sample_surface(
        normalized.mesh(),
        config.n_surface_for_noise,
        SurfaceNormals::Face,
        rng,
    )?;
    let mut points =
        Vec::with_capacity(config.n_near_per_sigma * config.sigmas.len() + config.n_uniform);
    for &sigma in &config.sigmas {
        points.extend(sample_near_surface(
            &noise_base.points,
            config.n_near_per_sigma,
            sigma,
            rng,
        )?);
    }
    points.extend(sample_ball(config.n_uniform, 1.0, rng));
    let sdf = sdf_of.signed_distances(&points);
    Ok(SdfSampleSet {
        normalized_from_object,
        surface,
        points,
        sdf,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn surface_samples_are_area_uniform_on_a_box() {
        // Box 1 × 2 × 3: the faces normal to x hold 2·6/22 of the area.
        let mesh = TriangleMesh::cuboid(Vector3::new(0.5, 1.0, 1.5));
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let s = sample_surface(&mesh, 40_000, SurfaceNormals::Face, &mut rng).unwrap();
        let on_x = s.normals.iter().filter(|n| n.x.abs() > 0.5).count() as f64 / 40_000.0;
        let expect = 12.0 / 22.0;
        // Binomial standard deviation ≈ 0.0025.
        assert!((on_x - expect).abs() < 0.0125, "{on_x} vs {expect}");
        for (p, n) in s.points.iter().zip(&s.normals) {
            // On the face the normal points out of.
            let k = n.iamax();
            let h = [0.5, 1.0, 1.5][k];
            assert!((p[k] * n[k].signum() - h).abs() < 1e-12);
        }
    }

    #[test]
    fn interpolated_normals_on_a_sphere_are_radial() {
        let mesh = TriangleMesh::icosphere(1.0, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let s = sample_surface(&mesh, 2000, SurfaceNormals::Interpolated, &mut rng).unwrap();
        for (p, n) in s.points.iter().zip(&s.normals) {
            assert!((n.norm() - 1.0).abs() < 1e-12);
            assert!(n.dot(&p.coords.normalize()) > 0.999);
        }
    }

    #[test]
    fn gaussian_offsets_have_the_requested_sigma() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let base = [Point3::new(1.0, 2.0, 3.0)];
        let pts = sample_near_surface(&base, 20_000, 0.1, &mut rng).unwrap();
        for k in 0..3 {
            let mean = pts.iter().map(|p| p[k]).sum::<f64>() / 20_000.0;
            let var = pts.iter().map(|p| (p[k] - mean).powi(2)).sum::<f64>() / 20_000.0;
            assert!((mean - base[0][k]).abs() < 0.005);
            assert!((var.sqrt() - 0.1).abs() < 0.003, "{}", var.sqrt());
        }
    }

    #[test]
    fn ball_and_box_samples_fill_their_volume() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let ball = sample_ball(20_000, 2.0, &mut rng);
        assert!(ball.iter().all(|p| p.coords.norm() <= 2.0));
        // Uniform in volume: the fraction inside radius 1 is 1/8.
        let inner = ball.iter().filter(|p| p.coords.norm() < 1.0).count() as f64 / 20_000.0;
        assert!((inner - 0.125).abs() < 0.01, "{inner}");
        let (lo, hi) = (Point3::new(-1.0, 0.0, 2.0), Point3::new(1.0, 0.5, 3.0));
        let b = sample_box(5000, &lo, &hi, &mut rng);
        assert!(
            b.iter()
                .all(|p| (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]))
        );
    }

    #[test]
    fn same_seed_same_samples() {
        let mesh = WatertightMesh::new(TriangleMesh::icosphere(2.0, 2)).unwrap();
        let cfg = SdfSamplingConfig::official().scaled_down(100);
        let a = sample_sdf(&mesh, &cfg, &mut ChaCha8Rng::seed_from_u64(8)).unwrap();
        let b = sample_sdf(&mesh, &cfg, &mut ChaCha8Rng::seed_from_u64(8)).unwrap();
        assert_eq!(a, b);
        let c = sample_sdf(&mesh, &cfg, &mut ChaCha8Rng::seed_from_u64(9)).unwrap();
        assert_ne!(a.points, c.points);
    }
}
