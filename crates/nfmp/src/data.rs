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

/// A distribution over the pixels of an image for the scene loss (issue 20): pixel i is drawn
/// with probability p_i = (1 − λ)/N + λ·v_i/Σ_k v_k, where v_i is the colour variance at pixel i
/// across a set of images (summed over the three channels) and λ the variance share. With
/// λ = 0, or images that are all equal, it is the official uniform sampling.
///
/// Each draw also carries a loss weight: 1/(N·p_i) when `unbiased` (the mean of the weighted
/// squared errors is then an unbiased estimate of the full-image MSE, whatever λ), else 1 (the
/// plain mean over the draws, whose expectation is Σ_i p_i·e_i: the MSE reweighted by N·p_i,
/// i.e. more weight on the pixels that differ between the images).
#[derive(Clone, Debug)]
pub(crate) struct PixelSampler {
    /// Cumulative probabilities, last = 1.
    cdf: Vec<f64>,
    /// Loss weight of each pixel.
    weight: Vec<f32>,
}

impl PixelSampler {
    /// The sampler of variance share `share` ∈ [0, 1] over `images` (each row-major, one centred
    /// colour per pixel, all of the same size, at least one).
    pub(crate) fn from_variance(images: &[&[[f32; 3]]], share: f64, unbiased: bool) -> Self {
        let n = images.first().map_or(0, |i| i.len());
        let k = images.len().max(1) as f64;
        let var: Vec<f64> = (0..n)
            .map(|i| {
                (0..3)
                    .map(|c| {
                        let m = images.iter().map(|im| im[i][c] as f64).sum::<f64>() / k;
                        images
                            .iter()
                            .map(|im| (im[i][c] as f64 - m).powi(2))
                            .sum::<f64>()
                            / k
                    })
                    .sum()
            })
            .collect();
        let total: f64 = var.iter().sum();
        let share = if total > 0.0 {
            share.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let prob: Vec<f64> = var
            .iter()
            .map(|&v| (1.0 - share) / n as f64 + if share > 0.0 { share * v / total } else { 0.0 })
            .collect();
        let mut acc = 0.0;
        let mut cdf: Vec<f64> = prob
            .iter()
            .map(|p| {
                acc += p;
                acc
            })
            .collect();
        if let Some(last) = cdf.last_mut() {
            *last = 1.0;
        }
        let weight = prob
            .iter()
            .map(|&p| {
                if unbiased && p > 0.0 {
                    (1.0 / (n as f64 * p)) as f32
                } else {
                    1.0
                }
            })
            .collect();
        Self { cdf, weight }
    }

    /// One pixel index, drawn by inverting the cumulative distribution at a uniform number.
    fn draw(&self, rng: &mut ChaCha8Rng) -> usize {
        let u: f64 = rng.random_range(0.0..1.0);
        self.cdf
            .partition_point(|&c| c <= u)
            .min(self.cdf.len().saturating_sub(1))
    }

    /// The probability of pixel `i`.
    #[cfg(test)]
    fn prob(&self, i: usize) -> f64 {
        self.cdf[i] - if i == 0 { 0.0 } else { self.cdf[i - 1] }
    }
}

/// [`sample_pixels`] with pixels drawn from `sampler`: coordinates `(B, P, 2)`, colours
/// `(B, P, 3)` and the loss weight of each draw `(B, P, 1)`.
pub(crate) fn sample_pixels_from(
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    per_scene: usize,
    sampler: &PixelSampler,
    rng: &mut ChaCha8Rng,
    dev: &Device,
) -> Result<(Tensor, Tensor, Tensor)> {
    let b = scenes.len();
    let mut x = Vec::with_capacity(b * per_scene * 2);
    let mut y = Vec::with_capacity(b * per_scene * 3);
    let mut w = Vec::with_capacity(b * per_scene);
    for s in scenes {
        for _ in 0..per_scene {
            let i = sampler.draw(rng);
            x.extend_from_slice(&coords[i]);
            y.extend_from_slice(&s.rgb[i]);
            w.push(sampler.weight[i]);
        }
    }
    Ok((
        Tensor::from_vec(x, (b, per_scene, 2), dev)?,
        Tensor::from_vec(y, (b, per_scene, 3), dev)?,
        Tensor::from_vec(w, (b, per_scene, 1), dev)?,
    ))
}

/// The scene MSE of a batch: the official (fused) mean of the squared colour errors, or with
/// per-draw weights `(B, P, 1)` the mean of the weighted squared errors.
pub(crate) fn scene_mse(rgb: &Tensor, y: &Tensor, weights: Option<&Tensor>) -> Result<Tensor> {
    Ok(match weights {
        None => nf_core::fused::mse(rgb, y)?,
        Some(w) => (rgb - y)?.sqr()?.broadcast_mul(w)?.mean_all()?,
    })
}

/// The pixels drawn for the scene loss in one step: uniformly ([`sample_pixels`], the
/// official code) without a sampler, from `sampler` with one. Returns coordinates, colours and
/// the per-draw loss weights (none when uniform).
pub(crate) fn draw_pixels(
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    per_scene: usize,
    sampler: Option<&PixelSampler>,
    rng: &mut ChaCha8Rng,
    dev: &Device,
) -> Result<(Tensor, Tensor, Option<Tensor>)> {
    Ok(match sampler {
        None => {
            let (x, y) = sample_pixels(scenes, coords, per_scene, rng, dev)?;
            (x, y, None)
        }
        Some(s) => {
            let (x, y, w) = sample_pixels_from(scenes, coords, per_scene, s, rng, dev)?;
            (x, y, Some(w))
        }
    })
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
    use rand::SeedableRng;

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

    /// Two 4-pixel images that differ only at pixel 2 (by 0.4 in red): variance 0.04 there, 0
    /// elsewhere, so with share λ pixel 2 has p = (1 − λ)/4 + λ and the others (1 − λ)/4.
    fn two_images() -> [Vec<[f32; 3]>; 2] {
        let a = vec![[0.1f32, 0.0, 0.0]; 4];
        let mut b = a.clone();
        b[2][0] = 0.5;
        [a, b]
    }

    #[test]
    fn variance_sampling_follows_the_hand_computed_distribution() {
        let [a, b] = two_images();
        let s = PixelSampler::from_variance(&[&a, &b], 0.5, true);
        for (i, want) in [0.125, 0.125, 0.625, 0.125].into_iter().enumerate() {
            assert!((s.prob(i) - want).abs() < 1e-12, "pixel {i}: {}", s.prob(i));
            // Unbiased weights 1/(N p): 2 and 0.4.
            assert!((s.weight[i] as f64 - 1.0 / (4.0 * want)).abs() < 1e-6);
        }
        // Drawn frequencies match p within 4 standard errors.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut hits = [0usize; 4];
        let draws = 40_000;
        for _ in 0..draws {
            hits[s.draw(&mut rng)] += 1;
        }
        for (i, h) in hits.iter().enumerate() {
            let p = s.prob(i);
            let se = (p * (1.0 - p) / draws as f64).sqrt();
            assert!((*h as f64 / draws as f64 - p).abs() < 4.0 * se, "{i}: {h}");
        }
        // Biased: every weight 1; share 0 and equal images: uniform.
        let s = PixelSampler::from_variance(&[&a, &b], 0.5, false);
        assert!(s.weight.iter().all(|&w| w == 1.0));
        let s = PixelSampler::from_variance(&[&a, &a], 0.9, true);
        assert!((0..4).all(|i| (s.prob(i) - 0.25).abs() < 1e-12 && s.weight[i] == 1.0));
    }

    #[test]
    fn the_unbiased_weighted_loss_averages_to_the_full_image_mse() {
        // Scene b against a constant rendering r: squared errors per pixel known by hand; the
        // mean over many importance-weighted draws must approach the full-image MSE.
        let [a, b] = two_images();
        let s = PixelSampler::from_variance(&[&a, &b], 0.8, true);
        let r = [0.2f32, 0.1, -0.1];
        let err = |p: &[f32; 3]| (0..3).map(|c| ((p[c] - r[c]) as f64).powi(2)).sum::<f64>() / 3.0;
        let full = b.iter().map(err).sum::<f64>() / 4.0;
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let draws = 100_000;
        let est = (0..draws)
            .map(|_| {
                let i = s.draw(&mut rng);
                s.weight[i] as f64 * err(&b[i])
            })
            .sum::<f64>()
            / draws as f64;
        assert!((est - full).abs() < 0.01 * full, "{est} vs {full}");
        // And scene_mse with those weights is the weighted mean of the tensors' errors.
        let dev = Device::Cpu;
        let rgb = Tensor::from_vec(vec![0f32, 0.0, 0.0, 1.0, 1.0, 1.0], (1, 2, 3), &dev).unwrap();
        let y = Tensor::zeros((1, 2, 3), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::from_vec(vec![3f32, 0.5], (1, 2, 1), &dev).unwrap();
        let v = scene_mse(&rgb, &y, Some(&w))
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((v - 0.25).abs() < 1e-6, "{v}");
    }
}
