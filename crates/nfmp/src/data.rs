//! Demonstrations as the numbers the model sees, and the random per-step samples (spec §1.1).
//!
//! Pixel (row, col) of an H × W image ↦ (row/H − 0.5, col/W − 0.5); colour byte v ↦ v/255 − 0.5;
//! time t ↦ (t − t_start)/(t_end − t_start) − 0.5.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::demo::{SceneImage, Trajectory};
use crate::error::Result;

/// Centred pixel coordinates of every pixel, row-major: `height·width` pairs (row, col).
pub fn pixel_coords(width: usize, height: usize) -> Vec<[f32; 2]> {
    let mut v = Vec::with_capacity(width * height);
    for r in 0..height {
        for c in 0..width {
            v.push([
                r as f32 / height as f32 - 0.5,
                c as f32 / width as f32 - 0.5,
            ]);
        }
    }
    v
}

/// Centred colours of every pixel, row-major.
pub fn centred_rgb(img: &SceneImage) -> Vec<[f32; 3]> {
    img.rgb()
        .chunks_exact(3)
        .map(|p| {
            [
                p[0] as f32 / 255.0 - 0.5,
                p[1] as f32 / 255.0 - 0.5,
                p[2] as f32 / 255.0 - 0.5,
            ]
        })
        .collect()
}

/// The inverse of [`centred_rgb`] for one value, rounded and clamped to a byte.
pub fn to_byte(v: f32) -> u8 {
    ((v + 0.5) * 255.0).round().clamp(0.0, 255.0) as u8
}

/// Centred times of `n` uniform steps over [−0.5, 0.5].
pub fn uniform_times(n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| {
            if n == 1 {
                0.0
            } else {
                i as f32 / (n - 1) as f32 - 0.5
            }
        })
        .collect()
}

/// A trajectory's times centred on [−0.5, 0.5] with its own first and last stamp.
pub fn centred_times(tr: &Trajectory) -> Vec<f32> {
    let t = tr.t();
    let (a, b) = (t[0], t[t.len() - 1]);
    t.iter()
        .map(|&v| ((v - a) / (b - a) - 0.5) as f32)
        .collect()
}

/// One scene, prepared.
#[derive(Clone, Debug)]
pub(crate) struct SceneData {
    pub rgb: Vec<[f32; 3]>,
}

/// One demonstration, prepared.
#[derive(Clone, Debug)]
pub(crate) struct DemoData {
    pub scene: SceneData,
    pub t: Vec<f32>,
    /// Row-major `steps × dof`.
    pub q: Vec<f32>,
}

impl DemoData {
    pub(crate) fn new(img: &SceneImage, tr: &Trajectory) -> Self {
        Self {
            scene: SceneData {
                rgb: centred_rgb(img),
            },
            t: centred_times(tr),
            q: tr.q().iter().map(|&v| v as f32).collect(),
        }
    }
}

/// Random pixel samples of several scenes: coordinates `(B, P, 2)` and colours `(B, P, 3)`.
pub(crate) fn sample_pixels(
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    per_scene: usize,
    rng: &mut ChaCha8Rng,
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let b = scenes.len();
    let mut x = Vec::with_capacity(b * per_scene * 2);
    let mut y = Vec::with_capacity(b * per_scene * 3);
    for s in scenes {
        for _ in 0..per_scene {
            let i = rng.random_range(0..coords.len());
            x.extend_from_slice(&coords[i]);
            y.extend_from_slice(&s.rgb[i]);
        }
    }
    Ok((
        Tensor::from_vec(x, (b, per_scene, 2), dev)?,
        Tensor::from_vec(y, (b, per_scene, 3), dev)?,
    ))
}

/// Random trajectory samples: times `(B, T, 1)` and joint values `(B, T, dof)`.
pub(crate) fn sample_steps(
    demos: &[&DemoData],
    dof: usize,
    per_demo: usize,
    rng: &mut ChaCha8Rng,
    dev: &Device,
) -> Result<(Tensor, Tensor)> {
    let b = demos.len();
    let mut t = Vec::with_capacity(b * per_demo);
    let mut q = Vec::with_capacity(b * per_demo * dof);
    for d in demos {
        for _ in 0..per_demo {
            let i = rng.random_range(0..d.t.len());
            t.push(d.t[i]);
            q.extend_from_slice(&d.q[i * dof..(i + 1) * dof]);
        }
    }
    Ok((
        Tensor::from_vec(t, (b, per_demo, 1), dev)?,
        Tensor::from_vec(q, (b, per_demo, dof), dev)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coordinates_and_colours_follow_the_official_convention() {
        let c = pixel_coords(4, 2);
        assert_eq!(c[0], [-0.5, -0.5]);
        assert_eq!(c[7], [0.0, 0.25]);
        let img = SceneImage::new(1, 1, vec![0, 255, 51]).unwrap();
        let v = centred_rgb(&img)[0];
        assert_eq!(v[0], -0.5);
        assert_eq!(v[1], 0.5);
        assert_eq!(to_byte(v[2]), 51);
        assert_eq!(uniform_times(3), vec![-0.5, 0.0, 0.5]);
    }
}
