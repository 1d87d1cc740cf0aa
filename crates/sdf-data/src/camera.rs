//! A virtual depth camera: a pinhole camera ray-cast against one or several meshes (an
//! object on a table), giving a depth image and a partial point cloud in the world frame,
//! with a seeded noise model (Gaussian depth noise, dropout) and table removal by height.
//!
//! # Conventions
//!
//! - Camera frame as OpenCV's: `x` right, `y` down, `z` forward along the optical axis;
//!   the pose is `world_from_camera`.
//! - Pixel `(u, v)` (column, row) covers `[u, u + 1) × [v, v + 1)` in image coordinates; its ray
//!   goes through the pixel centre, direction `((u + ½ − cx)/fx, (v + ½ − cy)/fy, 1)` in the
//!   camera frame.
//! - Depth is the `z` coordinate in the camera frame (not the length along the ray), in
//!   metres, as real depth sensors report it; `0` means no return (nothing hit, or dropped).
//! - Noise is added to the depth: the noisy point stays on its pixel's ray, at depth `z + ε`,
//!   `ε ~ N(0, σ²)`; a dropped pixel returns nothing.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::TriMesh;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;

/// Pinhole intrinsics in pixels: focal lengths `fx`, `fy`, principal point `(cx, cy)`, image size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along the image's `u` (columns), pixels.
    pub fx: f64,
    /// Focal length along the image's `v` (rows), pixels.
    pub fy: f64,
    /// Principal point, `u` coordinate, pixels.
    pub cx: f64,
    /// Principal point, `v` coordinate, pixels.
    pub cy: f64,
    /// Image width (columns).
    pub width: u32,
    /// Image height (rows).
    pub height: u32,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre, vertical field of view `fov_y` (rad).
    pub fn from_fov_y(fov_y: f64, width: u32, height: u32) -> Result<Self> {
        if !(fov_y > 0.0 && fov_y < std::f64::consts::PI) || width == 0 || height == 0 {
            return Err(Error::InvalidArgument(format!(
                "camera needs 0 < fov < 180° and a non-empty image, got fov {:.3}° and {width}×{height}",
                fov_y.to_degrees()
            )));
        }
        let f = height as f64 / 2.0 / (fov_y / 2.0).tan();
        Ok(Intrinsics {
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            width,
            height,
        })
    }

    /// Direction (camera frame, `z = 1`) of the ray through image point `(u, v)`.
    pub fn ray_direction(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Image point `(u, v)` of a camera-frame point in front of the camera (`z > 0`).
    pub fn project(&self, p_camera: &Point3<f64>) -> Option<(f64, f64)> {
        (p_camera.z > 0.0).then(|| {
            (
                self.fx * p_camera.x / p_camera.z + self.cx,
                self.fy * p_camera.y / p_camera.z + self.cy,
            )
        })
    }

    fn check(&self) -> Result<()> {
        let ok = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|v| v.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0
            && self.width > 0
            && self.height > 0;
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "camera intrinsics need positive finite focal lengths and a non-empty image, got {self:?}"
            )))
        }
    }
}

/// A pinhole depth camera: intrinsics and the pose `world_from_camera` (OpenCV axes).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthCamera {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera pose in the world frame.
    pub world_from_camera: Isometry3<f64>,
}

impl DepthCamera {
    /// A camera at `eye` looking at `target`, with the image's "up" (`−y`) as close to `up` as
    /// possible. Fails when `eye == target` or `up` is parallel to the viewing direction.
    pub fn look_at(
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        intrinsics: Intrinsics,
    ) -> Result<Self> {
        let forward = target - eye;
        let right = forward.cross(&up);
        if forward.norm() < 1e-12 || right.norm() < 1e-9 * forward.norm() * up.norm() {
            return Err(Error::InvalidArgument(format!(
                "look-at needs eye ≠ target and up not parallel to the view: eye {eye:?}, target {target:?}, up {up:?}"
            )));
        }
        let z = forward.normalize();
        let x = right.normalize();
        let y = z.cross(&x);
        let rot =
            nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
        Ok(DepthCamera {
            intrinsics,
            world_from_camera: Isometry3::from_parts(
                Translation3::from(eye.coords),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
        })
    }

    /// The world-frame ray (origin, unnormalised direction with camera-frame `z = 1`) of pixel `(u, v)`.
    pub fn pixel_ray(&self, u: u32, v: u32) -> (Point3<f64>, Vector3<f64>) {
        let d = self
            .intrinsics
            .ray_direction(u as f64 + 0.5, v as f64 + 0.5);
        (
            Point3::from(self.world_from_camera.translation.vector),
            self.world_from_camera.rotation * d,
        )
    }
}

/// Depth noise: `sigma` (m) of Gaussian noise added to each depth, and the probability
/// `dropout` that a pixel returns nothing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthNoise {
    /// Standard deviation of the depth noise, m.
    pub sigma: f64,
    /// Probability that a pixel with a return is dropped, in `[0, 1]`.
    pub dropout: f64,
}

impl DepthNoise {
    /// No noise and no dropout.
    pub const NONE: DepthNoise = DepthNoise {
        sigma: 0.0,
        dropout: 0.0,
    };

    fn check(&self) -> Result<()> {
        if self.sigma.is_finite() && self.sigma >= 0.0 && (0.0..=1.0).contains(&self.dropout) {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "depth noise needs sigma ≥ 0 and dropout in [0, 1], got sigma {} m, dropout {}",
                self.sigma, self.dropout
            )))
        }
    }
}

/// A depth image: `depth[v * width + u]` in metres (`0` = no return) and the index of the
/// scene mesh each pixel saw (`u32::MAX` = none).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Width (columns).
    pub width: u32,
    /// Height (rows).
    pub height: u32,
    /// Row-major depths, m; `0` where there is no return.
    pub depth: Vec<f64>,
    /// Row-major index into the scene's meshes of what each pixel saw; `u32::MAX` for none.
    pub mesh_index: Vec<u32>,
}

impl DepthImage {
    /// Back-projects every pixel with a return into the world frame.
    pub fn to_partial_view(&self, camera: &DepthCamera) -> PartialView {
        let mut view = PartialView::default();
        for v in 0..self.height {
            for u in 0..self.width {
                let i = (v * self.width + u) as usize;
                let z = self.depth[i];
                if z > 0.0 {
                    let (o, d) = camera.pixel_ray(u, v);
                    view.points.push(o + d * z);
                    view.mesh_index.push(self.mesh_index[i]);
                }
            }
        }
        view
    }
}

/// A partial point cloud in the world frame, with the index of the scene mesh each point lies on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PartialView {
    /// Points, world frame, m.
    pub points: Vec<Point3<f64>>,
    /// For each point, the index of the scene mesh it was seen on.
    pub mesh_index: Vec<u32>,
}

impl PartialView {
    /// Keeps only the points strictly above height `z_min` (world `z`): removes a table whose
    /// top is a little below `z_min`.
    pub fn remove_below(&mut self, z_min: f64) {
        let keep: Vec<bool> = self.points.iter().map(|p| p.z > z_min).collect();
        let mut k = keep.iter();
        self.points.retain(|_| *k.next().unwrap_or(&false));
        let mut k = keep.iter();
        self.mesh_index.retain(|_| *k.next().unwrap_or(&false));
    }
}

/// A table: a box `2 half_x × 2 half_y × thickness` centred on the world `z` axis with its
/// top face at height `top_z`.
pub fn table_box(half_x: f64, half_y: f64, thickness: f64, top_z: f64) -> TriangleMesh {
    let mesh = TriangleMesh::cuboid(Vector3::new(half_x, half_y, thickness / 2.0));
    mesh.transformed(&Isometry3::translation(0.0, 0.0, top_z - thickness / 2.0))
}

/// Meshes in the world frame, ready for ray casting (one BVH each).
pub struct Scene {
    meshes: Vec<TriMesh>,
}

impl Scene {
    /// Builds the ray-casting structures for `meshes` (world frame). Fails on an empty list,
    /// a mesh without faces, or non-finite vertices.
    pub fn new(meshes: &[TriangleMesh]) -> Result<Self> {
        if meshes.is_empty() {
            return Err(Error::InvalidArgument(
                "a scene needs at least one mesh".into(),
            ));
        }
        let meshes = meshes
            .iter()
            .enumerate()
            .map(|(i, m)| {
                m.validate()?;
                TriMesh::new(m.vertices.clone(), m.faces.clone()).map_err(|e| {
                    Error::InvalidArgument(format!("scene mesh {i} cannot be ray-cast: {e:?}"))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Scene { meshes })
    }

    /// Number of meshes.
    pub fn len(&self) -> usize {
        self.meshes.len()
    }

    /// Whether the scene has no mesh (never true for a scene built by [`Scene::new`]).
    pub fn is_empty(&self) -> bool {
        self.meshes.is_empty()
    }

    /// The nearest hit of a ray: (parameter along `dir`, mesh index, unit normal).
    fn cast(&self, origin: Point3<f64>, dir: Vector3<f64>) -> Option<(f64, u32, Vector3<f64>)> {
        let ray = Ray::new(origin, dir);
        let mut best: Option<(f64, u32, Vector3<f64>)> = None;
        for (i, m) in self.meshes.iter().enumerate() {
            let max = best.map_or(f64::MAX, |b| b.0);
            if let Some(hit) = m.cast_local_ray_and_get_normal(&ray, max, false)
                && best.is_none_or(|b| hit.time_of_impact < b.0)
            {
                best = Some((hit.time_of_impact, i as u32, hit.normal));
            }
        }
        best
    }

    /// Renders a depth image: one ray per pixel (in parallel), then noise drawn from `rng` in
    /// pixel order (so the result depends only on the seed, not on the thread count).
    pub fn depth_image<R: Rng + ?Sized>(
        &self,
        camera: &DepthCamera,
        noise: &DepthNoise,
        rng: &mut R,
    ) -> Result<DepthImage> {
        camera.intrinsics.check()?;
        noise.check()?;
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let hits: Vec<Option<(f64, u32)>> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let (o, d) = camera.pixel_ray(i % w, i / w);
                // `d` has camera-frame z = 1, so the ray parameter is the depth.
                self.cast(o, d).map(|(t, m, _)| (t, m))
            })
            .collect();
        let normal = Normal::new(0.0, noise.sigma.max(f64::MIN_POSITIVE))
            .map_err(|e| Error::InvalidArgument(format!("depth noise: {e}")))?;
        let mut depth = Vec::with_capacity(hits.len());
        let mut mesh_index = Vec::with_capacity(hits.len());
        for hit in hits {
            match hit {
                Some((t, m)) => {
                    let dropped = noise.dropout > 0.0 && rng.random::<f64>() < noise.dropout;
                    let eps = if noise.sigma > 0.0 {
                        normal.sample(rng)
                    } else {
                        0.0
                    };
                    let z = t + eps;
                    if dropped || z <= 0.0 {
                        depth.push(0.0);
                        mesh_index.push(u32::MAX);
                    } else {
                        depth.push(z);
                        mesh_index.push(m);
                    }
                }
                None => {
                    depth.push(0.0);
                    mesh_index.push(u32::MAX);
                }
            }
        }
        Ok(DepthImage {
            width: w,
            height: h,
            depth,
            mesh_index,
        })
    }

    /// The partial point cloud the camera sees (world frame): [`Scene::depth_image`] then
    /// [`DepthImage::to_partial_view`].
    pub fn partial_view<R: Rng + ?Sized>(
        &self,
        camera: &DepthCamera,
        noise: &DepthNoise,
        rng: &mut R,
    ) -> Result<PartialView> {
        Ok(self
            .depth_image(camera, noise, rng)?
            .to_partial_view(camera))
    }

    /// A shaded picture for documentation: row-major RGB8 (`3 × width × height` bytes),
    /// Lambertian shading under a directional light travelling along `light_dir` (world),
    /// mesh `i` coloured `colors[i % colors.len()]`, white background.
    pub fn shade(
        &self,
        camera: &DepthCamera,
        light_dir: &Vector3<f64>,
        colors: &[[u8; 3]],
    ) -> Result<Vec<u8>> {
        camera.intrinsics.check()?;
        if colors.is_empty() {
            return Err(Error::InvalidArgument(
                "shading needs at least one colour".into(),
            ));
        }
        let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
        let l = -light_dir.normalize();
        let px: Vec<[u8; 3]> = (0..w * h)
            .into_par_iter()
            .map(|i| {
                let (o, d) = camera.pixel_ray(i % w, i / w);
                match self.cast(o, d) {
                    None => [255, 255, 255],
                    Some((_, m, n)) => {
                        // Two-sided: the normal facing the camera.
                        let n = if n.dot(&d) > 0.0 { -n } else { n };
                        let s = 0.3 + 0.7 * n.dot(&l).max(0.0);
                        colors[m as usize % colors.len()].map(|c| (c as f64 * s).round() as u8)
                    }
                }
            })
            .collect();
        Ok(px.into_iter().flatten().collect())
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Vector3};
    use parry3d_f64::query::PointQuery;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::procedural::{Category, generate};

    fn intr(w: u32, h: u32) -> Intrinsics {
        Intrinsics::from_fov_y(50f64.to_radians(), w, h).unwrap()
    }

    fn rng() -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(42)
    }

    /// Camera at the origin looking along world +x, world z up.
    fn cam_x(w: u32, h: u32) -> DepthCamera {
        DepthCamera::look_at(
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Vector3::z(),
            intr(w, h),
        )
        .unwrap()
    }

    /// A wall x ∈ [d, d + 0.1], 20 m wide: fills the whole view.
    fn wall(d: f64) -> TriangleMesh {
        TriangleMesh::cuboid(Vector3::new(0.05, 10.0, 10.0)).transformed(&Isometry3::translation(
            d + 0.05,
            0.0,
            0.0,
        ))
    }

    #[test]
    fn look_at_axes_and_projection() {
        let eye = Point3::new(0.3, -0.4, 0.5);
        let target = Point3::new(0.0, 0.1, 0.05);
        let cam = DepthCamera::look_at(eye, target, Vector3::z(), intr(64, 48)).unwrap();
        let camera_from_world = cam.world_from_camera.inverse();
        // The target is on the optical axis: it projects to the principal point.
        let (u, v) = cam
            .intrinsics
            .project(&(camera_from_world * target))
            .unwrap();
        assert!((u - 32.0).abs() < 1e-9 && (v - 24.0).abs() < 1e-9);
        // A point above the target appears higher in the image (smaller v).
        let (_, v_up) = cam
            .intrinsics
            .project(&(camera_from_world * (target + Vector3::z() * 0.01)))
            .unwrap();
        assert!(v_up < v);
        // The top edge of the image is fov/2 above the axis.
        let d = cam.intrinsics.ray_direction(32.0, 0.0);
        assert!((d.y.atan2(d.z).abs() - 25f64.to_radians()).abs() < 1e-12);
        assert!(DepthCamera::look_at(eye, eye, Vector3::z(), intr(4, 4)).is_err());
        assert!(DepthCamera::look_at(eye, eye + Vector3::z(), Vector3::z(), intr(4, 4)).is_err());
        assert!(Intrinsics::from_fov_y(0.0, 4, 4).is_err());
    }

    #[test]
    fn plane_at_known_distance_gives_exact_depths() {
        let d = 0.731;
        let scene = Scene::new(&[wall(d)]).unwrap();
        let cam = cam_x(40, 30);
        let img = scene
            .depth_image(&cam, &DepthNoise::NONE, &mut rng())
            .unwrap();
        assert!(
            img.depth.iter().all(|&z| (z - d).abs() < 1e-12),
            "z-depth is the plane distance"
        );
        let view = img.to_partial_view(&cam);
        assert_eq!(view.points.len(), 40 * 30);
        assert!(view.points.iter().all(|p| (p.x - d).abs() < 1e-12));
        assert!(view.mesh_index.iter().all(|&m| m == 0));
    }

    #[test]
    fn sphere_points_at_the_analytic_radius() {
        // Icosphere of radius r at distance 0.5: every point lies between the inscribed
        // sphere of the facets (r cos of the largest facet's half-angle, bounded below by
        // 0.995 r at 4 subdivisions) and r; the silhouette matches the analytic tangent cone.
        let r = 0.1;
        let c = Point3::new(0.5, 0.0, 0.0);
        let sphere =
            TriangleMesh::icosphere(r, 4).transformed(&Isometry3::translation(0.5, 0.0, 0.0));
        let scene = Scene::new(&[sphere]).unwrap();
        let cam = cam_x(80, 80);
        let view = scene
            .partial_view(&cam, &DepthNoise::NONE, &mut rng())
            .unwrap();
        assert!(!view.points.is_empty());
        for p in &view.points {
            let dist = (p - c).norm();
            assert!(
                dist <= r + 1e-12 && dist > 0.995 * r,
                "point at {dist} from the centre"
            );
            // Only the near hemisphere is visible.
            assert!(p.x < c.x + 1e-9);
        }
        // The pixel count matches the analytic disc: the sphere subtends asin(r / 0.5).
        let half = (r / 0.5f64).asin();
        let f = cam.intrinsics.fy;
        let disc_px = std::f64::consts::PI * (f * half.tan()).powi(2);
        let n = view.points.len() as f64;
        assert!(
            (n - disc_px).abs() < 0.03 * disc_px,
            "{n} pixels vs {disc_px}"
        );
    }

    #[test]
    fn points_lie_on_the_mesh_surface() {
        let mug = generate(Category::Mug, &mut rng());
        let scene = Scene::new(std::slice::from_ref(&mug.mesh)).unwrap();
        let cam = DepthCamera::look_at(
            Point3::new(0.25, -0.2, 0.25),
            Point3::new(0.0, 0.0, 0.05),
            Vector3::z(),
            intr(64, 64),
        )
        .unwrap();
        let view = scene
            .partial_view(&cam, &DepthNoise::NONE, &mut rng())
            .unwrap();
        assert!(view.points.len() > 300, "{} points", view.points.len());
        let tri = TriMesh::new(mug.mesh.vertices.clone(), mug.mesh.faces.clone()).unwrap();
        for p in &view.points {
            let d = tri.distance_to_local_point(p, false);
            assert!(d < 1e-9, "point {d} m off the surface");
        }
    }

    #[test]
    fn occluded_box_is_not_seen() {
        // A small box in front of a big one, both on the optical axis.
        let front = TriangleMesh::cuboid(Vector3::new(0.02, 0.05, 0.05))
            .transformed(&Isometry3::translation(0.5, 0.0, 0.0));
        let back = TriangleMesh::cuboid(Vector3::new(0.02, 0.2, 0.2))
            .transformed(&Isometry3::translation(0.8, 0.0, 0.0));
        let scene = Scene::new(&[back, front]).unwrap();
        let cam = cam_x(60, 60);
        let view = scene
            .partial_view(&cam, &DepthNoise::NONE, &mut rng())
            .unwrap();
        let n_front = view.mesh_index.iter().filter(|&&m| m == 1).count();
        let n_back = view.mesh_index.iter().filter(|&&m| m == 0).count();
        assert!(n_front > 0 && n_back > 0);
        for (p, &m) in view.points.iter().zip(&view.mesh_index) {
            // Anything behind the front face's silhouette cone is the front box.
            let in_front_cone = (p.y / p.x).abs() < 0.05 / 0.48 && (p.z / p.x).abs() < 0.05 / 0.48;
            if m == 0 {
                assert!(
                    !in_front_cone,
                    "back box seen through the front one at {p:?}"
                );
                assert!((p.x - 0.78).abs() < 1e-12);
            } else {
                assert!((p.x - 0.48).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn noise_statistics_match_sigma_and_dropout() {
        let d = 0.6;
        let scene = Scene::new(&[wall(d)]).unwrap();
        let cam = cam_x(100, 100);
        let noise = DepthNoise {
            sigma: 0.001,
            dropout: 0.2,
        };
        let img = scene.depth_image(&cam, &noise, &mut rng()).unwrap();
        let valid: Vec<f64> = img.depth.iter().copied().filter(|&z| z > 0.0).collect();
        let n = valid.len() as f64;
        let frac = n / 10_000.0;
        assert!(
            (frac - 0.8).abs() < 4.0 * (0.16f64 / 10_000.0).sqrt(),
            "kept {frac}"
        );
        let mean = valid.iter().map(|z| z - d).sum::<f64>() / n;
        let std = (valid.iter().map(|z| (z - d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!(mean.abs() < 4.0 * 0.001 / n.sqrt(), "mean error {mean}");
        assert!((std / 0.001 - 1.0).abs() < 0.03, "std {std}");
        // Noisy points stay on their pixel's ray.
        let view = img.to_partial_view(&cam);
        for p in view.points.iter().take(50) {
            let pc = cam.world_from_camera.inverse() * p;
            let (u, v) = cam.intrinsics.project(&pc).unwrap();
            assert!((u.fract() - 0.5).abs() < 1e-9 && (v.fract() - 0.5).abs() < 1e-9);
        }
        // Same seed, same image; another seed, another one.
        let again = scene.depth_image(&cam, &noise, &mut rng()).unwrap();
        assert_eq!(img, again);
        let other = scene
            .depth_image(&cam, &noise, &mut ChaCha8Rng::seed_from_u64(1))
            .unwrap();
        assert_ne!(img, other);
        assert!(
            scene
                .depth_image(
                    &cam,
                    &DepthNoise {
                        sigma: -1.0,
                        dropout: 0.0
                    },
                    &mut rng()
                )
                .is_err()
        );
    }

    #[test]
    fn table_is_removed_by_height() {
        let can = generate(Category::Can, &mut rng());
        let table = table_box(0.5, 0.5, 0.02, 0.0);
        let scene = Scene::new(&[can.mesh.clone(), table]).unwrap();
        let cam = DepthCamera::look_at(
            Point3::new(0.3, 0.0, 0.3),
            Point3::new(0.0, 0.0, 0.05),
            Vector3::z(),
            intr(64, 64),
        )
        .unwrap();
        let noise = DepthNoise {
            sigma: 0.001,
            dropout: 0.0,
        };
        let mut view = scene.partial_view(&cam, &noise, &mut rng()).unwrap();
        let n_table = view.mesh_index.iter().filter(|&&m| m == 1).count();
        let n_can = view.mesh_index.iter().filter(|&&m| m == 0).count();
        assert!(n_table > 100 && n_can > 100);
        view.remove_below(0.005);
        assert_eq!(view.points.len(), view.mesh_index.len());
        assert!(view.mesh_index.iter().all(|&m| m == 0), "table points left");
        assert!(view.points.iter().all(|p| p.z > 0.005));
        // Most of the can stays (only its lowest 5 mm and a few noisy points go).
        assert!(view.points.len() as f64 > 0.85 * n_can as f64);
    }
}
