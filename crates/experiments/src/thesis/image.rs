//! Small raster helpers for the thesis experiments: the procedural test image and glyph, PSNR,
//! and the conversion to 8-bit RGB for the figures (`crate::figure` lays them out and labels them).
//!
//! Images are `f32` in [0, 1], row-major, `channels` values per pixel; pixel (col, row) has
//! normalised coordinates x = −1 + 2·col/(size − 1) (right), y = −1 + 2·row/(size − 1) (down).

use crate::figure::RgbImage;

/// A float image in [0, 1].
#[derive(Clone, Debug)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// 1 (grey) or 3 (RGB).
    pub channels: usize,
    /// Row-major values, `channels` per pixel.
    pub data: Vec<f32>,
}

impl Image {
    /// Normalised coordinates (x, y) in [−1, 1]² of every pixel, row-major: `(size², 2)` values.
    pub fn pixel_coords(size: usize) -> Vec<[f32; 2]> {
        let c = |i: usize| -1.0 + 2.0 * i as f32 / (size - 1) as f32;
        (0..size)
            .flat_map(|row| (0..size).map(move |col| [c(col), c(row)]))
            .collect()
    }

    /// The image as 8-bit RGB (grey replicated, values clamped to [0, 1]), for a figure.
    pub fn to_rgb8(&self) -> RgbImage {
        let byte = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        let rgb = match self.channels {
            3 => self.data.iter().map(|&v| byte(v)).collect(),
            _ => self
                .data
                .iter()
                .step_by(self.channels.max(1))
                .flat_map(|&v| [byte(v); 3])
                .collect(),
        };
        RgbImage {
            width: self.width,
            height: self.height,
            rgb,
        }
    }
}

/// Peak signal-to-noise ratio in dB of `a` against `b` (values in [0, 1]; `a` clamped).
pub fn psnr(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "psnr of images of different sizes");
    let mse = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = f64::from(x.clamp(0.0, 1.0)) - f64::from(y);
            d * d
        })
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (1.0 / mse.max(1e-12)).log10()
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Supersamples `f(x, y)` (normalised coordinates) `ss × ss` times per pixel.
fn render<const C: usize>(size: usize, ss: usize, f: impl Fn(f64, f64) -> [f64; C]) -> Image {
    let step = 2.0 / (size - 1) as f64;
    let mut data = Vec::with_capacity(size * size * C);
    for row in 0..size {
        for col in 0..size {
            let mut acc = [0.0; C];
            for sy in 0..ss {
                for sx in 0..ss {
                    let ox = ((sx as f64 + 0.5) / ss as f64 - 0.5) * step;
                    let oy = ((sy as f64 + 0.5) / ss as f64 - 0.5) * step;
                    let x = -1.0 + col as f64 * step + ox;
                    let y = -1.0 + row as f64 * step + oy;
                    let v = f(x, y);
                    for c in 0..C {
                        acc[c] += v[c];
                    }
                }
            }
            data.extend(acc.iter().map(|a| (a / (ss * ss) as f64) as f32));
        }
    }
    Image {
        width: size,
        height: size,
        channels: C,
        data,
    }
}

/// The spectral-bias test image (RGB): a smooth colour gradient and a soft blob (low frequencies),
/// a sharp disk, a rotated square and a thin ring (edges), a chirped grating and a checkerboard
/// (high frequencies). Deterministic, drawn at any `size`.
pub fn test_image(size: usize) -> Image {
    let mix = |a: [f64; 3], b: [f64; 3], t: f64| -> [f64; 3] {
        [
            a[0] + (b[0] - a[0]) * t,
            a[1] + (b[1] - a[1]) * t,
            a[2] + (b[2] - a[2]) * t,
        ]
    };
    // Edges are anti-aliased by supersampling, so hard masks are fine here.
    render::<3>(size, 4, |x, y| {
        let (u, v) = ((x + 1.0) / 2.0, (y + 1.0) / 2.0);
        let mut c = [0.25 + 0.5 * u, 0.3 + 0.35 * v, 0.65 - 0.35 * u * v];
        let blob = (-((u - 0.72).powi(2) + (v - 0.7).powi(2)) / 0.02).exp();
        c = mix(c, [0.95, 0.9, 0.55], 0.6 * blob);
        // Sharp disk.
        if (u - 0.27).powi(2) + (v - 0.27).powi(2) < 0.16f64.powi(2) {
            c = [0.95, 0.55, 0.15];
        }
        // Thin ring around it.
        let r = ((u - 0.27).powi(2) + (v - 0.27).powi(2)).sqrt();
        if (r - 0.2).abs() < 0.012 {
            c = [0.1, 0.1, 0.1];
        }
        // Rotated square.
        let (a, b) = (u - 0.72, v - 0.28);
        let th = 0.5f64;
        let (ra, rb) = (a * th.cos() + b * th.sin(), -a * th.sin() + b * th.cos());
        if ra.abs() < 0.12 && rb.abs() < 0.12 {
            c = [0.15, 0.2, 0.6];
        }
        // Chirped grating: frequency rising to the right.
        if (0.06..0.46).contains(&u) && (0.56..0.94).contains(&v) {
            let t = (u - 0.06) / 0.4;
            let phase = 2.0 * std::f64::consts::PI * (3.0 * t + 9.0 * t * t);
            let g = 0.5 + 0.45 * phase.sin();
            c = [g, g, g];
        }
        // Checkerboard.
        if (0.56..0.94).contains(&u) && (0.56..0.94).contains(&v) {
            let n = ((u - 0.56) / 0.0475).floor() as i64 + ((v - 0.56) / 0.0475).floor() as i64;
            c = if n % 2 == 0 {
                [0.92, 0.92, 0.92]
            } else {
                [0.2, 0.05, 0.25]
            };
        }
        c
    })
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let t = ((ap[0] * ab[0] + ap[1] * ab[1]) / (ab[0] * ab[0] + ab[1] * ab[1])).clamp(0.0, 1.0);
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
    (d[0] * d[0] + d[1] * d[1]).sqrt()
}

/// The glyph "6" in its canonical frame, as a function of normalised coordinates (y down):
/// a ring for the loop and a quadratic Bézier stroke for the stem, `half_width` wide on each side.
pub fn glyph_six(x: f64, y: f64, half_width: f64) -> f64 {
    let (cx, cy, r) = (0.02, 0.28, 0.36);
    let ring = (((x - cx).powi(2) + (y - cy).powi(2)).sqrt() - r).abs();
    let bezier = |t: f64| -> [f64; 2] {
        let p0 = [cx - r, cy - 0.02];
        let p1 = [-0.42, -0.62];
        let p2 = [0.32, -0.7];
        let s = 1.0 - t;
        [
            s * s * p0[0] + 2.0 * s * t * p1[0] + t * t * p2[0],
            s * s * p0[1] + 2.0 * s * t * p1[1] + t * t * p2[1],
        ]
    };
    let n = 24;
    let stem = (0..n)
        .map(|i| {
            segment_distance(
                [x, y],
                bezier(i as f64 / n as f64),
                bezier((i + 1) as f64 / n as f64),
            )
        })
        .fold(f64::INFINITY, f64::min);
    let d = ring.min(stem);
    1.0 - smoothstep(half_width - 0.03, half_width + 0.03, d)
}

/// One pose-perturbed copy of the glyph (grey): pixel p shows the glyph at canonical point
/// q = R(θ)·p + t, i.e. `(theta, t)` is the canonical-from-copy transform.
pub fn glyph_copy(size: usize, theta: f64, t: [f64; 2], half_width: f64) -> Image {
    let (c, s) = (theta.cos(), theta.sin());
    render::<1>(size, 3, |x, y| {
        let qx = c * x - s * y + t[0];
        let qy = s * x + c * y + t[1];
        [glyph_six(qx, qy, half_width)]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb8_clamps_rounds_and_replicates_grey() {
        let grey = Image {
            width: 3,
            height: 1,
            channels: 1,
            data: vec![-0.5, 0.5, 2.0],
        };
        assert_eq!(grey.to_rgb8().rgb, [0, 0, 0, 128, 128, 128, 255, 255, 255]);
        let rgb = Image {
            width: 1,
            height: 1,
            channels: 3,
            data: vec![0.0, 0.2, 1.0],
        };
        assert_eq!(rgb.to_rgb8().rgb, [0, 51, 255]);
    }

    #[test]
    fn psnr_of_known_error() {
        // A constant error of 0.1 gives MSE 0.01, i.e. 20 dB.
        let a = vec![0.5f32; 100];
        let b = vec![0.6f32; 100];
        assert!((psnr(&a, &b) - 20.0).abs() < 1e-4);
    }

    #[test]
    fn glyph_copy_applies_the_pose() {
        // With θ = π/2 and t = 0, pixel p = (x, y) shows the canonical glyph at (−y, x): on this
        // symmetric grid that is canonical pixel (row = col, col = size − 1 − row), exactly.
        let size = 17;
        let img = glyph_copy(size, std::f64::consts::FRAC_PI_2, [0.0, 0.0], 0.1);
        let canon = glyph_copy(size, 0.0, [0.0, 0.0], 0.1);
        assert!(canon.data.iter().any(|&v| v > 0.9) && canon.data.iter().any(|&v| v < 0.1));
        assert!(
            psnr(&img.data, &canon.data) < 15.0,
            "the glyph is not rotation invariant"
        );
        for row in 0..size {
            for col in 0..size {
                let a = img.data[row * size + col];
                let b = canon.data[col * size + (size - 1 - row)];
                assert!((a - b).abs() < 1e-4, "({row}, {col}): {a} vs {b}");
            }
        }
        // A translation by one pixel pitch shifts the image by one pixel.
        let pitch = 2.0 / (size - 1) as f64;
        let shifted = glyph_copy(size, 0.0, [pitch, 0.0], 0.1);
        for row in 0..size {
            for col in 0..size - 1 {
                let a = shifted.data[row * size + col];
                let b = canon.data[row * size + col + 1];
                assert!((a - b).abs() < 1e-4, "({row}, {col}): {a} vs {b}");
            }
        }
    }
}
