//! The cross-fade fit of [`InferConfig::crossfade_blur`] (issue 20; a deviation from the
//! official inference, off by default): the convex weights w of the training codes whose
//! cross-fade of renderings, Σ w_i R_i, is closest to the scene after both are blurred by a
//! Gaussian of σ pixels (σ = the blur share × the image width), min_w ‖G_σ(Σ w_i R_i − I)‖² over the simplex.
//!
//! Why: when the objects of a scene move farther than their size between training scenes,
//! the photometric loss of the official fit has no gradient towards the right blend, and the
//! scene field's rendering of a blend of codes is itself close to a cross-fade of the training
//! scenes (two half-faded discs), not the object moved in between (docs/experiments.md,
//! "The template anchor"). Blurred, a cross-fade of the training renderings weighs each training
//! scene by how near its objects lie to the scene's, and the problem is a convex quadratic
//! program in w (exact, no random pixels, no learning rate). The motion field then gives the
//! trajectory of the blended code z = wᵀE as in the official inference.

use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;

use super::{fit_from, render_rgb};
use crate::config::InferConfig;
use crate::data::{PixelSampler, SceneData};
use crate::error::Result;
use crate::model::NfmpModel;

/// Iterations of the accelerated projected-gradient solver (FISTA); the problems have one
/// unknown per training demonstration, so this costs microseconds.
const SOLVER_ITERATIONS: usize = 20_000;

/// Smallest weight given a finite logit when the official fit refines the cross-fade weights.
const MIN_WEIGHT: f64 = 1e-4;

/// Fits the convex weights of `scenes` by the blurred cross-fade of the training codes'
/// renderings; with [`InferConfig::crossfade_refine`] the official fit then starts from their
/// logits. Returns (weights `(B, n_train)`, the blurred residual 3e4·mean² or the refinement's
/// last scaled loss).
pub(crate) fn fit_weights_crossfade(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    cfg: &InferConfig,
    sampler: Option<&PixelSampler>,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    let c = model.config();
    let (width, height, n) = (c.width, c.height, c.n_train);
    let e = model.embeddings().as_tensor().detach();
    let sigma = cfg.crossfade_blur * width as f64;
    let renders = (0..n)
        .map(|j| -> Result<Vec<f64>> {
            let r = render_rgb(model, &e.narrow(0, j, 1)?)?;
            Ok(blur(&r, width, height, sigma))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut gram = vec![0.0; n * n];
    for i in 0..n {
        for j in i..n {
            let g = dot(&renders[i], &renders[j]);
            gram[i * n + j] = g;
            gram[j * n + i] = g;
        }
    }
    let mut weights = Vec::with_capacity(scenes.len() * n);
    let mut residual = 0.0;
    for s in scenes {
        let flat: Vec<f32> = s.rgb.iter().flat_map(|p| p.iter().copied()).collect();
        let b = blur(&flat, width, height, sigma);
        let rhs: Vec<f64> = renders.iter().map(|r| dot(r, &b)).collect();
        let w = simplex_least_squares(&gram, &rhs, n);
        // ‖Aw − b‖² = wᵀGw − 2wᵀc + bᵀb, clamped at 0 against rounding.
        let gw: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| gram[i * n + j] * w[j]).sum())
            .collect();
        let r2 = (dot(&w, &gw) - 2.0 * dot(&w, &rhs) + dot(&b, &b)).max(0.0);
        residual += 3e4 * r2 / b.len().max(1) as f64;
        weights.extend(w);
    }
    let residual = residual / scenes.len().max(1) as f64;
    if cfg.crossfade_refine {
        let start: Vec<f32> = weights
            .iter()
            .map(|&w| w.max(MIN_WEIGHT).ln() as f32)
            .collect();
        return fit_from(model, scenes, coords, cfg, sampler, start, rng);
    }
    let w = Tensor::from_vec(
        weights.iter().map(|&v| v as f32).collect::<Vec<_>>(),
        (scenes.len(), n),
        model.device(),
    )?;
    Ok((w, residual))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// A row-major `width × height` image of 3 channels, blurred by a separable Gaussian of
/// `sigma` pixels (truncated at 3σ; near the border each output is the weighted mean of the
/// pixels inside the image, so a constant image stays constant). σ = 0 copies it.
pub(crate) fn blur(rgb: &[f32], width: usize, height: usize, sigma: f64) -> Vec<f64> {
    let img: Vec<f64> = rgb.iter().map(|&v| v as f64).collect();
    if sigma <= 0.0 {
        return img;
    }
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    // One pass along an axis: `len` samples `stride` apart, for every line start.
    let pass = |src: &[f64], along_rows: bool| -> Vec<f64> {
        let mut out = vec![0.0; src.len()];
        for y in 0..height {
            for x in 0..width {
                let (pos, len) = if along_rows { (x, width) } else { (y, height) };
                let mut acc = [0.0; 3];
                let mut norm = 0.0;
                for (k, &g) in kernel.iter().enumerate() {
                    let p = pos as isize + k as isize - radius;
                    if p < 0 || p >= len as isize {
                        continue;
                    }
                    let (sx, sy) = if along_rows {
                        (p as usize, y)
                    } else {
                        (x, p as usize)
                    };
                    let base = (sy * width + sx) * 3;
                    for ch in 0..3 {
                        acc[ch] += g * src[base + ch];
                    }
                    norm += g;
                }
                let base = (y * width + x) * 3;
                for ch in 0..3 {
                    out[base + ch] = acc[ch] / norm;
                }
            }
        }
        out
    };
    pass(&pass(&img, true), false)
}

/// The w on the probability simplex (w ≥ 0, Σw = 1) minimising wᵀGw − 2wᵀc for a symmetric
/// positive semi-definite `gram` G (`n × n`, row-major): accelerated projected gradient
/// (FISTA) with step 1/tr(G).
pub(crate) fn simplex_least_squares(gram: &[f64], c: &[f64], n: usize) -> Vec<f64> {
    let matvec = |v: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|i| (0..n).map(|j| gram[i * n + j] * v[j]).sum())
            .collect()
    };
    // The trace bounds λ_max(G) from above for a PSD G: a safe (if small) step.
    let trace: f64 = (0..n).map(|i| gram[i * n + i]).sum();
    let lipschitz = trace.max(f64::MIN_POSITIVE);
    let mut w = vec![1.0 / n as f64; n];
    let mut y = w.clone();
    let objective = |w: &[f64]| dot(w, &matvec(w)) - 2.0 * dot(w, c);
    let mut t = 1.0f64;
    for _ in 0..SOLVER_ITERATIONS {
        let gy = matvec(&y);
        let step: Vec<f64> = (0..n).map(|i| y[i] - (gy[i] - c[i]) / lipschitz).collect();
        let next = project_to_simplex(&step);
        let t_next = (1.0 + (1.0 + 4.0 * t * t).sqrt()) / 2.0;
        y = (0..n)
            .map(|i| next[i] + (t - 1.0) / t_next * (next[i] - w[i]))
            .collect();
        w = next;
        t = t_next;
    }
    // Polish: the exact minimiser on the support FISTA found (the KKT system of the equality-
    // constrained problem there), kept if it is feasible and no worse. The blurred renderings
    // are strongly correlated, so G is ill-conditioned and the gradient steps converge slowly.
    if let Some(exact) = solve_on_support(gram, c, n, &w)
        && objective(&exact) <= objective(&w)
    {
        return exact;
    }
    w
}

/// The minimiser of wᵀGw − 2wᵀc subject to Σw = 1 with w_i = 0 off a support: first that of
/// `w` (w_i > 1e-6 · max w), then, while the KKT system's solution has a negative entry, that
/// support less its most negative index. `None` when no support is left or a system is singular.
fn solve_on_support(gram: &[f64], c: &[f64], n: usize, w: &[f64]) -> Option<Vec<f64>> {
    let top = w.iter().copied().fold(0.0, f64::max);
    let mut support: Vec<usize> = (0..n).filter(|&i| w[i] > 1e-6 * top).collect();
    while !support.is_empty() {
        let k = support.len();
        // [G_SS 1; 1ᵀ 0] [w_S; μ] = [c_S; 1].
        let mut a = nalgebra::DMatrix::<f64>::zeros(k + 1, k + 1);
        let mut b = nalgebra::DVector::<f64>::zeros(k + 1);
        for (r, &i) in support.iter().enumerate() {
            for (col, &j) in support.iter().enumerate() {
                a[(r, col)] = gram[i * n + j];
            }
            a[(r, k)] = 1.0;
            a[(k, r)] = 1.0;
            b[r] = c[i];
        }
        b[k] = 1.0;
        let x = a.lu().solve(&b)?;
        if x.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let (worst, value) = (0..k)
            .map(|r| (r, x[r]))
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        if value >= 0.0 {
            let mut out = vec![0.0; n];
            for (r, &i) in support.iter().enumerate() {
                out[i] = x[r];
            }
            return Some(out);
        }
        support.remove(worst);
    }
    None
}

/// Euclidean projection onto the probability simplex (Duchi et al. 2008, sort-based).
fn project_to_simplex(v: &[f64]) -> Vec<f64> {
    let mut u = v.to_vec();
    u.sort_by(|a, b| b.total_cmp(a));
    let mut cumulative = 0.0;
    let mut theta = 0.0;
    for (k, &uk) in u.iter().enumerate() {
        cumulative += uk;
        let candidate = (cumulative - 1.0) / (k + 1) as f64;
        if uk - candidate > 0.0 {
            theta = candidate;
        }
    }
    v.iter().map(|&x| (x - theta).max(0.0)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// ‖Aw − b‖² of column-major `a` (`n` columns of `m` rows).
    fn objective(a: &[Vec<f64>], b: &[f64], w: &[f64]) -> f64 {
        (0..b.len())
            .map(|r| {
                let fit: f64 = a.iter().zip(w).map(|(col, wi)| col[r] * wi).sum();
                (fit - b[r]).powi(2)
            })
            .sum()
    }

    fn gram_and_rhs(a: &[Vec<f64>], b: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = a.len();
        let mut g = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                g[i * n + j] = dot(&a[i], &a[j]);
            }
        }
        (g, a.iter().map(|col| dot(col, b)).collect())
    }

    #[test]
    fn a_convex_combination_of_the_columns_is_recovered() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (m, n) = (40, 6);
        let a: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..m).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let truth = [0.5, 0.0, 0.3, 0.0, 0.2, 0.0];
        let b: Vec<f64> = (0..m)
            .map(|r| a.iter().zip(truth).map(|(c, w)| c[r] * w).sum())
            .collect();
        let (g, c) = gram_and_rhs(&a, &b);
        let w = simplex_least_squares(&g, &c, n);
        for (wi, ti) in w.iter().zip(truth) {
            assert!((wi - ti).abs() < 1e-6, "{w:?}");
        }
    }

    #[test]
    fn the_solution_beats_every_vertex_edge_midpoint_and_random_point_of_the_simplex() {
        // A target outside the columns' hull: compare with a brute-force search.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (m, n) = (30, 4);
        let a: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..m).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        let b: Vec<f64> = (0..m).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (g, c) = gram_and_rhs(&a, &b);
        let w = simplex_least_squares(&g, &c, n);
        assert!(w.iter().all(|&x| x >= 0.0) && (w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let best = objective(&a, &b, &w);
        for _ in 0..20_000 {
            let mut p: Vec<f64> = (0..n)
                .map(|_| -rng.random_range(1e-9f64..1.0).ln())
                .collect();
            let s: f64 = p.iter().sum();
            p.iter_mut().for_each(|x| *x /= s);
            assert!(objective(&a, &b, &p) >= best - 1e-9);
        }
        for i in 0..n {
            for j in 0..n {
                let mut p = vec![0.0; n];
                p[i] += 0.5;
                p[j] += 0.5;
                assert!(objective(&a, &b, &p) >= best - 1e-9);
            }
        }
    }

    #[test]
    fn a_cross_fade_of_training_renderings_is_fitted_with_its_own_weights() {
        use crate::infer::test_support::{rendered_codes, tiny_model};
        let model = tiny_model(&mut ChaCha8Rng::seed_from_u64(3), 1.0);
        let renders = rendered_codes(&model, &[0, 1, 2, 3]);
        // The scenes: training rendering 2, and the cross-fade 0.3·R_1 + 0.7·R_3.
        let fade = SceneData {
            rgb: renders[1]
                .rgb
                .iter()
                .zip(&renders[3].rgb)
                .map(|(a, b)| std::array::from_fn(|c| 0.3 * a[c] + 0.7 * b[c]))
                .collect(),
        };
        let scenes = [&renders[2], &fade];
        let cfg = InferConfig {
            crossfade_blur: 1.0 / 8.0,
            ..InferConfig::official()
        };
        let c = model.config();
        let coords = crate::data::pixel_coords(c.width, c.height);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (w, residual) =
            fit_weights_crossfade(&model, &scenes, &coords, &cfg, None, &mut rng).unwrap();
        let w = w.to_vec2::<f32>().unwrap();
        let expect = [[0.0, 0.0, 1.0, 0.0], [0.0, 0.3, 0.0, 0.7]];
        for (row, want) in w.iter().zip(expect) {
            for (a, b) in row.iter().zip(want) {
                assert!((a - b).abs() < 1e-3, "{w:?}");
            }
        }
        assert!(residual < 1e-3, "{residual}");
        // The refinement starts the photometric fit at the logits ln max(w, 1e-4): with a
        // negligible learning rate it ends there, at those weights renormalised.
        let refine = InferConfig {
            crossfade_refine: true,
            steps: 3,
            pixels_per_scene: 16,
            lr: 1e-9,
            ..cfg
        };
        let (w, _) =
            fit_weights_crossfade(&model, &scenes, &coords, &refine, None, &mut rng).unwrap();
        let w = w.to_vec2::<f32>().unwrap();
        for (row, want) in w.iter().zip(expect) {
            let floored: Vec<f64> = want.iter().map(|&v| (v as f64).max(MIN_WEIGHT)).collect();
            let total: f64 = floored.iter().sum();
            for (a, b) in row.iter().zip(&floored) {
                assert!((*a as f64 - b / total).abs() < 1e-3, "{w:?}");
            }
        }
    }

    #[test]
    fn projection_onto_the_simplex_is_the_nearest_simplex_point() {
        assert_eq!(project_to_simplex(&[0.2, 0.3, 0.5]), vec![0.2, 0.3, 0.5]);
        assert_eq!(project_to_simplex(&[2.0, 0.0]), vec![1.0, 0.0]);
        let p = project_to_simplex(&[1.0, 1.0, -5.0]);
        assert!((p[0] - 0.5).abs() < 1e-12 && (p[1] - 0.5).abs() < 1e-12 && p[2] == 0.0);
    }

    #[test]
    fn blur_keeps_constants_and_mass_and_spreads_a_point() {
        let (w, h) = (15, 13);
        let constant = vec![0.25f32; w * h * 3];
        for v in blur(&constant, w, h, 1.5) {
            assert!((v - 0.25).abs() < 1e-12);
        }
        // A point in the middle: the blurred values follow the Gaussian, symmetric, summing to 1
        // (the kernel, radius 3, fits inside the image wherever the point reaches).
        let mut point = vec![0.0f32; w * h * 3];
        point[(6 * w + 7) * 3] = 1.0;
        let b = blur(&point, w, h, 0.8);
        let red: Vec<f64> = b.iter().step_by(3).copied().collect();
        assert!((red.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let at = |x: usize, y: usize| red[y * w + x];
        assert!((at(6, 6) - at(8, 6)).abs() < 1e-12 && (at(7, 5) - at(7, 7)).abs() < 1e-12);
        let g = |d: f64| (-d * d / (2.0 * 0.64f64)).exp();
        let ratio = at(8, 6) / at(7, 6);
        assert!((ratio - g(1.0) / g(0.0)).abs() < 1e-9, "{ratio}");
        assert_eq!(blur(&point, w, h, 0.0)[(6 * w + 7) * 3], 1.0);
    }
}
