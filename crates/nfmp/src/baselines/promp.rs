//! Task-parameterised ProMP (Paraschos et al. 2013, with a linear map from task parameters to the
//! weight mean, in the spirit of task-parameterised/conditioned movement primitives):
//! q(s) = Φ(s)ᵀ W with K normalised Gaussian basis functions over the phase s ∈ [0, 1],
//! φ_k(s) ∝ exp(−(s − c_k)²/(2h²)), c_k uniform on [0, 1], h = 1/(K − 1);
//! per demonstration W_i = (ΦᵀΦ + λI)⁻¹ΦᵀQ_i; then vec(W) = Bᵀ[1, p̃] by ridge regression on the
//! min-max scaled task parameters p̃. Only the mean is used for prediction.

use serde::{Deserialize, Serialize};

use super::{param_ranges, scale_params};
use crate::demo::{Demonstration, Trajectory};
use crate::error::{Error, Result};

/// Settings of the task-parameterised ProMP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProMpConfig {
    /// Basis functions K.
    pub basis: usize,
    /// Ridge λ of the per-demonstration weight fits.
    pub weight_ridge: f64,
    /// Ridge of the parameter → weight regression (not applied to the intercept).
    pub regression_ridge: f64,
}

impl Default for ProMpConfig {
    fn default() -> Self {
        Self {
            basis: 20,
            weight_ridge: 1e-6,
            regression_ridge: 1e-6,
        }
    }
}

/// A fitted task-parameterised ProMP.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TpProMp {
    config: ProMpConfig,
    ranges: Vec<(f64, f64)>,
    dof: usize,
    /// `(1 + m) × (K·dof)` regression coefficients, row-major.
    coef: Vec<f64>,
}

/// Normalised RBF features of phase `s`.
fn features(s: f64, k: usize) -> Vec<f64> {
    let h = 1.0 / (k.max(2) - 1) as f64;
    let raw: Vec<f64> = (0..k)
        .map(|i| {
            let c = if k == 1 {
                0.5
            } else {
                i as f64 / (k - 1) as f64
            };
            (-(s - c).powi(2) / (2.0 * h * h)).exp()
        })
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.into_iter().map(|v| v / sum).collect()
}

fn phases(tr: &Trajectory) -> Vec<f64> {
    let t = tr.t();
    let (a, b) = (t[0], t[t.len() - 1]);
    t.iter().map(|&v| (v - a) / (b - a)).collect()
}

/// Solves the symmetric positive-definite system A X = B (A `n × n`, B `n × m`, row-major) by Cholesky.
pub(crate) fn solve_spd(a: &[f64], b: &[f64], n: usize, m: usize) -> Result<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s <= 0.0 || !s.is_finite() {
                    return Err(Error::NotPositiveDefinite { pivot: i, value: s });
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut x = b.to_vec();
    for c in 0..m {
        for i in 0..n {
            let mut s = x[i * m + c];
            for k in 0..i {
                s -= l[i * n + k] * x[k * m + c];
            }
            x[i * m + c] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = x[i * m + c];
            for k in i + 1..n {
                s -= l[k * n + i] * x[k * m + c];
            }
            x[i * m + c] = s / l[i * n + i];
        }
    }
    Ok(x)
}

/// Ridge least squares: argmin_W ‖XW − Y‖² + Σ_{i ≥ skip} λ‖W_i‖², X `r × n`, Y `r × m`.
fn ridge(
    x: &[f64],
    y: &[f64],
    r: usize,
    n: usize,
    m: usize,
    lambda: f64,
    skip: usize,
) -> Result<Vec<f64>> {
    let mut a = vec![0.0; n * n];
    let mut b = vec![0.0; n * m];
    for row in 0..r {
        for i in 0..n {
            let xi = x[row * n + i];
            for j in 0..n {
                a[i * n + j] += xi * x[row * n + j];
            }
            for j in 0..m {
                b[i * m + j] += xi * y[row * m + j];
            }
        }
    }
    for i in skip..n {
        a[i * n + i] += lambda;
    }
    solve_spd(&a, &b, n, m)
}

fn demo_weights(tr: &Trajectory, cfg: &ProMpConfig) -> Result<Vec<f64>> {
    let k = cfg.basis;
    let phi: Vec<f64> = phases(tr)
        .into_iter()
        .flat_map(|s| features(s, k))
        .collect();
    ridge(&phi, tr.q(), tr.steps(), k, tr.dof(), cfg.weight_ridge, 0)
}

/// Fits the model on demonstrations with task parameters.
pub fn fit_tp_promp(demos: &[Demonstration], cfg: &ProMpConfig) -> Result<TpProMp> {
    if cfg.basis == 0 {
        return Err(Error::NoBasisFunctions);
    }
    let ranges = param_ranges(demos)?;
    let m = ranges.len();
    let dof = demos[0].trajectory.dof();
    let kd = cfg.basis * dof;
    let mut x = Vec::with_capacity(demos.len() * (m + 1));
    let mut y = Vec::with_capacity(demos.len() * kd);
    for d in demos {
        x.push(1.0);
        x.extend(scale_params(
            d.task_params.as_deref().unwrap_or_default(),
            &ranges,
        )?);
        y.extend(demo_weights(&d.trajectory, cfg)?);
    }
    let coef = ridge(&x, &y, demos.len(), m + 1, kd, cfg.regression_ridge, 1)?;
    Ok(TpProMp {
        config: cfg.clone(),
        ranges,
        dof,
        coef,
    })
}

impl TpProMp {
    /// The mean trajectory for task parameters `params` at the time stamps `t`.
    pub fn predict(&self, params: &[f64], t: &[f64]) -> Result<Trajectory> {
        let p = scale_params(params, &self.ranges)?;
        let k = self.config.basis;
        let kd = k * self.dof;
        let mut w = self.coef[..kd].to_vec();
        for (i, pi) in p.iter().enumerate() {
            for j in 0..kd {
                w[j] += pi * self.coef[(i + 1) * kd + j];
            }
        }
        let (a, b) = (t[0], t[t.len() - 1]);
        let mut q = Vec::with_capacity(t.len() * self.dof);
        for &tv in t {
            let f = features((tv - a) / (b - a), k);
            for j in 0..self.dof {
                q.push((0..k).map(|i| f[i] * w[i * self.dof + j]).sum());
            }
        }
        Trajectory::new(t.to_vec(), q, self.dof)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::SceneImage;

    #[test]
    fn cholesky_solves_a_known_system() {
        // A = [[4, 2], [2, 3]], x = [1, -2] → b = [0, -4].
        let x = solve_spd(&[4.0, 2.0, 2.0, 3.0], &[0.0, -4.0], 2, 1).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-12 && (x[1] + 2.0).abs() < 1e-12);
        assert!(solve_spd(&[1.0, 2.0, 2.0, 1.0], &[0.0, 0.0], 2, 1).is_err());
    }

    #[test]
    fn linear_family_is_recovered_exactly_between_training_points() {
        // q(t; p) = p·(smooth RBF-representable curve) + (1 − p)·other: linear in p, so the
        // regression is exact and an unseen p is predicted up to the basis fit error.
        let t: Vec<f64> = (0..50).map(|i| i as f64 / 49.0).collect();
        let curve = |p: f64| -> Trajectory {
            let q = t
                .iter()
                .map(|&s| p * (3.0 * s).sin() + (1.0 - p) * s * s)
                .collect();
            Trajectory::new(t.clone(), q, 1).unwrap()
        };
        let demos: Vec<Demonstration> = [0.0, 0.5, 1.0]
            .iter()
            .map(|&p| Demonstration {
                name: format!("{p}"),
                scene: SceneImage::new(1, 1, vec![0; 3]).unwrap(),
                trajectory: curve(p),
                task_params: Some(vec![p]),
            })
            .collect();
        let model = fit_tp_promp(&demos, &ProMpConfig::default()).unwrap();
        let pred = model.predict(&[0.25], &t).unwrap();
        let err = crate::metric::mean_joint_error_deg(&pred, &curve(0.25)).unwrap();
        assert!(err < 0.05, "{err} deg");
    }
}
