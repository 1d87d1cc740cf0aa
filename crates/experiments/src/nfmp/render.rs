//! A small deterministic ray caster for the NFMP benchmark scenes: axis-aligned boxes under a fixed pinhole camera.
//!
//! Each pixel averages `supersample²` rays on a regular sub-grid (so images change smoothly with the
//! scene parameters); the colour of the nearest box hit is shaded with one directional light plus ambient,
//! `colour · (ambient + (1 − ambient) · max(0, n·l))`; rays that hit nothing get the background colour.
//! Everything is `f64` and has no randomness, so the same scene gives the same bytes on every machine
//! that rounds IEEE doubles the same way.

use nalgebra::{Point3, Vector3};

/// An axis-aligned box in the world frame (m) with an RGB colour in [0, 1].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AaBox {
    /// Minimum corner.
    pub min: [f64; 3],
    /// Maximum corner.
    pub max: [f64; 3],
    /// Colour.
    pub rgb: [f64; 3],
}

/// A pinhole camera looking from `eye` at `target`, world z up.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Camera {
    /// Camera centre (m, world frame).
    pub eye: [f64; 3],
    /// The point on the optical axis (m, world frame).
    pub target: [f64; 3],
    /// Vertical field of view (degrees).
    pub fov_y_deg: f64,
}

/// Lighting and sampling.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Shading {
    /// Direction towards the light (world frame, normalised inside).
    pub light_dir: [f64; 3],
    /// Ambient fraction.
    pub ambient: f64,
    /// Background colour.
    pub background: [f64; 3],
    /// Rays per pixel along each axis.
    pub supersample: usize,
}

/// Ray–box intersection (slab test): the entry distance and the outward normal of the entered face.
fn hit(b: &AaBox, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut axis = 0;
    let mut sign = 1.0;
    for k in 0..3 {
        if d[k].abs() < 1e-15 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
            continue;
        }
        let t1 = (b.min[k] - o[k]) / d[k];
        let t2 = (b.max[k] - o[k]) / d[k];
        let (lo, hi, s) = if t1 < t2 {
            (t1, t2, -1.0)
        } else {
            (t2, t1, 1.0)
        };
        if lo > t_near {
            t_near = lo;
            axis = k;
            sign = s;
        }
        t_far = t_far.min(hi);
    }
    if t_near > t_far || t_far <= 0.0 || t_near <= 0.0 {
        return None;
    }
    let mut n = Vector3::zeros();
    n[axis] = sign;
    Some((t_near, n))
}

/// The primary rays of a camera: its centre and orthonormal frame, and the image-plane scale.
struct Rays {
    eye: Point3<f64>,
    fwd: Vector3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    tan_half: f64,
    aspect: f64,
    width: usize,
    height: usize,
    s: usize,
}

impl Rays {
    fn new(cam: &Camera, width: usize, height: usize, supersample: usize) -> Self {
        let eye = Point3::from(cam.eye);
        let fwd = (Point3::from(cam.target) - eye).normalize();
        let right = fwd.cross(&Vector3::z()).normalize();
        let up = right.cross(&fwd);
        Self {
            eye,
            fwd,
            right,
            up,
            tan_half: (cam.fov_y_deg.to_radians() / 2.0).tan(),
            aspect: width as f64 / height as f64,
            width,
            height,
            s: supersample.max(1),
        }
    }

    /// The unit direction of sub-ray (`sr`, `sc`) of pixel (`row`, `col`).
    fn dir(&self, row: usize, col: usize, sr: usize, sc: usize) -> Vector3<f64> {
        let s = self.s as f64;
        let v = (row as f64 + (sr as f64 + 0.5) / s) / self.height as f64;
        let u = (col as f64 + (sc as f64 + 0.5) / s) / self.width as f64;
        let x = (2.0 * u - 1.0) * self.tan_half * self.aspect;
        let y = (1.0 - 2.0 * v) * self.tan_half;
        (self.fwd + self.right * x + self.up * y).normalize()
    }

    /// The image position (column, row; pixels, fractional) where world point `p` projects, the
    /// inverse of [`Rays::dir`]; `None` behind the camera.
    fn project(&self, p: [f64; 3]) -> Option<(f64, f64)> {
        let d = Point3::from(p) - self.eye;
        let z = d.dot(&self.fwd);
        if z <= 1e-12 {
            return None;
        }
        let x = d.dot(&self.right) / z / (self.tan_half * self.aspect);
        let y = d.dot(&self.up) / z / self.tan_half;
        Some((
            (x + 1.0) / 2.0 * self.width as f64,
            (1.0 - y) / 2.0 * self.height as f64,
        ))
    }
}

/// The index of the nearest box that the ray (`o`, `d`) hits, its distance and the entered face's normal.
fn nearest(
    boxes: &[AaBox],
    o: &Point3<f64>,
    d: &Vector3<f64>,
) -> Option<(usize, f64, Vector3<f64>)> {
    let mut best: Option<(usize, f64, Vector3<f64>)> = None;
    for (i, b) in boxes.iter().enumerate() {
        if let Some((t, n)) = hit(b, o, d)
            && best.as_ref().is_none_or(|(_, bt, _)| t < *bt)
        {
            best = Some((i, t, n));
        }
    }
    best
}

/// Renders `boxes` into a row-major RGB8 buffer of `width × height` pixels.
pub fn render(
    boxes: &[AaBox],
    cam: &Camera,
    shading: &Shading,
    width: usize,
    height: usize,
) -> Vec<u8> {
    let rays = Rays::new(cam, width, height, shading.supersample);
    let light = Vector3::from(shading.light_dir).normalize();
    let s = rays.s;
    let mut out = Vec::with_capacity(width * height * 3);
    for row in 0..height {
        for col in 0..width {
            let mut acc = [0.0f64; 3];
            for sr in 0..s {
                for sc in 0..s {
                    let d = rays.dir(row, col, sr, sc);
                    let c = match nearest(boxes, &rays.eye, &d) {
                        Some((i, _, n)) => {
                            let rgb = boxes[i].rgb;
                            let lam = n.dot(&light).max(0.0);
                            let f = shading.ambient + (1.0 - shading.ambient) * lam;
                            [rgb[0] * f, rgb[1] * f, rgb[2] * f]
                        }
                        None => shading.background,
                    };
                    for k in 0..3 {
                        acc[k] += c[k];
                    }
                }
            }
            for a in acc {
                let v = (a / (s * s) as f64).clamp(0.0, 1.0);
                out.push((v * 255.0).round() as u8);
            }
        }
    }
    out
}

/// The index into `boxes` of the box each sub-ray of [`render`] sees first (`None`: background),
/// `height × width × supersample²` entries: pixels row-major, each pixel's sub-rays row-major.
pub fn hit_ids(
    boxes: &[AaBox],
    cam: &Camera,
    supersample: usize,
    width: usize,
    height: usize,
) -> Vec<Option<usize>> {
    hit_ids_in(boxes, cam, supersample, width, height, 0..height, 0..width)
}

/// [`hit_ids`] for the pixels of `rows × cols` only (clipped to the image), in the same order.
pub fn hit_ids_in(
    boxes: &[AaBox],
    cam: &Camera,
    supersample: usize,
    width: usize,
    height: usize,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
) -> Vec<Option<usize>> {
    let rays = Rays::new(cam, width, height, supersample);
    let s = rays.s;
    let rows = rows.start.min(height)..rows.end.min(height);
    let cols = cols.start.min(width)..cols.end.min(width);
    let mut out = Vec::with_capacity(rows.len() * cols.len() * s * s);
    for row in rows {
        for col in cols.clone() {
            for sr in 0..s {
                for sc in 0..s {
                    let d = rays.dir(row, col, sr, sc);
                    out.push(nearest(boxes, &rays.eye, &d).map(|(i, _, _)| i));
                }
            }
        }
    }
    out
}

/// Where world point `p` (m) lands in a `width × height` image of `cam`: (column, row) in
/// pixels, fractional, (0, 0) the top-left corner of the image; `None` behind the camera.
pub fn project(cam: &Camera, width: usize, height: usize, p: [f64; 3]) -> Option<(f64, f64)> {
    Rays::new(cam, width, height, 1).project(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slab_test_matches_analytic_distance() {
        let b = AaBox {
            min: [1.0, -1.0, -1.0],
            max: [2.0, 1.0, 1.0],
            rgb: [0.5; 3],
        };
        let (t, n) = hit(&b, &Point3::origin(), &Vector3::x()).unwrap();
        assert!((t - 1.0).abs() < 1e-12);
        assert_eq!(n, -Vector3::x());
        // A ray at 45° in the x-y plane enters through the x = 1 face at distance sqrt(2).
        let d = Vector3::new(1.0, 1.0, 0.0).normalize();
        let b2 = AaBox {
            min: [1.0, -5.0, -1.0],
            max: [2.0, 5.0, 1.0],
            rgb: [0.5; 3],
        };
        let (t, _) = hit(&b2, &Point3::origin(), &d).unwrap();
        assert!((t - 2f64.sqrt()).abs() < 1e-12);
        assert!(hit(&b, &Point3::origin(), &-Vector3::x()).is_none());
    }

    #[test]
    fn centre_pixel_sees_the_target_box_lit_from_the_camera() {
        let b = AaBox {
            min: [-0.1, -0.1, -0.1],
            max: [0.1, 0.1, 0.1],
            rgb: [0.4, 0.6, 0.8],
        };
        let cam = Camera {
            eye: [0.0, -2.0, 0.0],
            target: [0.0, 0.0, 0.0],
            fov_y_deg: 40.0,
        };
        // Light along the face normal facing the camera: full brightness there.
        let sh = Shading {
            light_dir: [0.0, -1.0, 0.0],
            ambient: 0.3,
            background: [0.2, 0.4, 0.6],
            supersample: 1,
        };
        let img = render(&[b], &cam, &sh, 9, 9);
        let px = |r: usize, c: usize| &img[(r * 9 + c) * 3..(r * 9 + c) * 3 + 3];
        assert_eq!(px(4, 4), &[102, 153, 204]);
        assert_eq!(px(0, 0), &[51, 102, 153]);
    }

    #[test]
    fn projection_inverts_the_rays() {
        // Independent truth: a point on the ray through a pixel centre projects back onto it,
        // and the centre of the image is the projection of the camera target.
        let cam = Camera {
            eye: [1.3, -0.9, 1.0],
            target: [0.45, -0.02, 0.05],
            fov_y_deg: 30.0,
        };
        let (c, r) = project(&cam, 64, 48, cam.target).unwrap();
        assert!(
            (c - 32.0).abs() < 1e-9 && (r - 24.0).abs() < 1e-9,
            "{c} {r}"
        );
        let rays = Rays::new(&cam, 64, 48, 1);
        let d = rays.dir(10, 50, 0, 0);
        let p = rays.eye + d * 1.7;
        let (c, r) = project(&cam, 64, 48, [p.x, p.y, p.z]).unwrap();
        assert!(
            (c - 50.5).abs() < 1e-9 && (r - 10.5).abs() < 1e-9,
            "{c} {r}"
        );
        let behind = rays.eye - rays.fwd;
        assert!(project(&cam, 64, 48, [behind.x, behind.y, behind.z]).is_none());
    }

    #[test]
    fn hit_ids_name_the_box_each_sub_ray_sees() {
        // A small box in front of a large one, seen head on: the centre sub-rays see the near
        // box (index 1), the rim the far one (index 0), the corners nothing.
        let far = AaBox {
            min: [-0.5, 1.0, -0.5],
            max: [0.5, 1.1, 0.5],
            rgb: [0.5; 3],
        };
        let near = AaBox {
            min: [-0.05, 0.0, -0.05],
            max: [0.05, 0.1, 0.05],
            rgb: [0.9; 3],
        };
        let cam = Camera {
            eye: [0.0, -2.0, 0.0],
            target: [0.0, 0.0, 0.0],
            fov_y_deg: 40.0,
        };
        let ids = hit_ids(&[far, near], &cam, 1, 9, 9);
        assert_eq!(ids.len(), 81);
        assert_eq!(ids[4 * 9 + 4], Some(1));
        assert_eq!(ids[4 * 9 + 2], Some(0));
        assert_eq!(ids[0], None);
        // A window gives the same ids as the whole image there.
        let win = hit_ids_in(&[far, near], &cam, 1, 9, 9, 3..5, 2..7);
        let whole: Vec<_> = (3..5)
            .flat_map(|r| (2..7).map(move |c| r * 9 + c))
            .map(|i| ids[i])
            .collect();
        assert_eq!(win, whole);
    }
}
