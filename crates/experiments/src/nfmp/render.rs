//! A small deterministic ray caster for the NFMP benchmark scenes: axis-aligned boxes under a fixed pinhole camera.
//!
//! Each pixel averages `supersample²` rays on a regular sub-grid (so images change smoothly with the
//! scene parameters); the colour of the nearest box hit is shaded with one directional light plus ambient,
//! `colour · (ambient + (1 − ambient) · max(0, n·l))`; rays that hit nothing get the background colour.
//! Everything is `f64` and has no randomness, so the same scene gives the same bytes on every machine
//! that rounds IEEE doubles the same way.

use nalgebra::{Point3, Vector3};

/// An axis-aligned box in the world frame (m) with an RGB colour in [0, 1].
#[derive(Clone, Copy, Debug, serde::Serialize)]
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

/// Renders `boxes` into a row-major RGB8 buffer of `width × height` pixels.
pub fn render(
    boxes: &[AaBox],
    cam: &Camera,
    shading: &Shading,
    width: usize,
    height: usize,
) -> Vec<u8> {
    let eye = Point3::from(cam.eye);
    let fwd = (Point3::from(cam.target) - eye).normalize();
    let right = fwd.cross(&Vector3::z()).normalize();
    let up = right.cross(&fwd);
    let tan_half = (cam.fov_y_deg.to_radians() / 2.0).tan();
    let aspect = width as f64 / height as f64;
    let light = Vector3::from(shading.light_dir).normalize();
    let s = shading.supersample.max(1);
    let mut out = Vec::with_capacity(width * height * 3);
    for row in 0..height {
        for col in 0..width {
            let mut acc = [0.0f64; 3];
            for sr in 0..s {
                for sc in 0..s {
                    let v = (row as f64 + (sr as f64 + 0.5) / s as f64) / height as f64;
                    let u = (col as f64 + (sc as f64 + 0.5) / s as f64) / width as f64;
                    let x = (2.0 * u - 1.0) * tan_half * aspect;
                    let y = (1.0 - 2.0 * v) * tan_half;
                    let d = (fwd + right * x + up * y).normalize();
                    let mut best: Option<(f64, Vector3<f64>, [f64; 3])> = None;
                    for b in boxes {
                        if let Some((t, n)) = hit(b, &eye, &d)
                            && best.as_ref().is_none_or(|(bt, _, _)| t < *bt)
                        {
                            best = Some((t, n, b.rgb));
                        }
                    }
                    let c = match best {
                        Some((_, n, rgb)) => {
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
}
