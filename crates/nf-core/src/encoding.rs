//! Positional encoding Γ(x) with the BARF coarse-to-fine band weights.
//!
//! Thesis §2.4: Γ(x) = [x, Γ₀(x), …, Γ_{L−1}(x)] ∈ ℝ^{n+2nL}, with the m-th band
//! Γ_m(x; α) = w_m(α)·[sin(2^m πx), cos(2^m πx)] and (BARF, Lin et al. 2021)
//!
//! ```text
//! w_m(α) = 0                          if α − m < 0
//!        = (1 − cos((α − m)π)) / 2    if 0 ≤ α − m < 1
//!        = 1                          if α − m ≥ 1
//! ```
//!
//! i.e. w_m(α) = (1 − cos(π·clamp(α − m, 0, 1)))/2.
//!
//! **Feature order** (that of both official implementations, so checkpoints can be mapped):
//! first the raw coordinates x₀ … x_{n−1}; then, per coordinate c in order, the L sines
//! sin(2⁰πx_c) … sin(2^{L−1}πx_c) followed by the L cosines cos(2⁰πx_c) … cos(2^{L−1}πx_c).
//! Feature index of sin band m of coordinate c: `n + c·2L + m`; of its cosine: `n + c·2L + L + m`.
//! (The thesis writes each band as [cos, sin]; the code, and this crate, put sines first.)
//! The raw coordinates are never masked.

use candle_core::{D, DType, Result, Tensor};
use serde::{Deserialize, Serialize};

/// BARF band weight w_m(α) for band `m` (see the module docs).
pub fn band_weight(alpha: f64, m: usize) -> f64 {
    let t = (alpha - m as f64).clamp(0.0, 1.0);
    (1.0 - (t * std::f64::consts::PI).cos()) / 2.0
}

/// The weights of all `n_bands` bands at `alpha`: `[w_0(α), …, w_{L−1}(α)]`.
pub fn band_weights(alpha: f64, n_bands: usize) -> Vec<f64> {
    (0..n_bands).map(|m| band_weight(alpha, m)).collect()
}

/// Γ(x) for `in_dim`-dimensional coordinates with `n_bands` frequency bands 2^m·π, m < L.
///
/// `out_dim() = in_dim·(1 + 2·n_bands)`; `n_bands = 0` is the identity (no encoding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PositionalEncoding {
    /// Number of input coordinates n.
    pub in_dim: usize,
    /// Number of frequency bands L.
    pub n_bands: usize,
}

impl PositionalEncoding {
    /// An encoding of `in_dim` coordinates with `n_bands` bands.
    pub fn new(in_dim: usize, n_bands: usize) -> Self {
        Self { in_dim, n_bands }
    }

    /// Width of Γ(x): n + 2nL.
    pub fn out_dim(&self) -> usize {
        self.in_dim * (1 + 2 * self.n_bands)
    }

    fn freqs(&self, dtype: DType, dev: &candle_core::Device) -> Result<Tensor> {
        let f: Vec<f64> = (0..self.n_bands)
            .map(|m| 2f64.powi(m as i32) * std::f64::consts::PI)
            .collect();
        Tensor::from_vec(f, self.n_bands, dev)?.to_dtype(dtype)
    }

    fn weights(&self, alpha: f64, dtype: DType, dev: &candle_core::Device) -> Result<Tensor> {
        Tensor::from_vec(band_weights(alpha, self.n_bands), self.n_bands, dev)?.to_dtype(dtype)
    }

    fn check(&self, x: &Tensor) -> Result<()> {
        let d = x.dim(D::Minus1)?;
        if d != self.in_dim {
            candle_core::bail!(
                "positional encoding expects last dim {}, got shape {:?}",
                self.in_dim,
                x.shape()
            );
        }
        Ok(())
    }

    /// Γ(x; α). `x`: `(..., in_dim)` → `(..., out_dim)`, any number of leading dims.
    ///
    /// `f32` CPU tensors run the fused kernel [`crate::fused::positional_encoding`] (one op,
    /// forward and backward); everything else runs [`PositionalEncoding::forward_plain`].
    /// [`crate::fused::Kernels::encoding`] chooses per call.
    pub fn forward(&self, x: &Tensor, alpha: f64) -> Result<Tensor> {
        crate::fused::positional_encoding(self, x, alpha)
    }

    /// Γ(x; α) from candle's plain ops only (sin, cos, broadcast products and `cat`).
    /// `x`: `(..., in_dim)` → `(..., out_dim)`.
    pub fn forward_plain(&self, x: &Tensor, alpha: f64) -> Result<Tensor> {
        self.check(x)?;
        if self.n_bands == 0 {
            return Ok(x.clone());
        }
        let (dtype, dev) = (x.dtype(), x.device());
        let lead: Vec<usize> = x.dims()[..x.rank() - 1].to_vec();
        // (..., n, 1) * (L) -> (..., n, L)
        let arg = x
            .unsqueeze(D::Minus1)?
            .broadcast_mul(&self.freqs(dtype, dev)?)?;
        let w = self.weights(alpha, dtype, dev)?;
        let s = arg.sin()?.broadcast_mul(&w)?;
        let c = arg.cos()?.broadcast_mul(&w)?;
        // (..., n, 2L): per coordinate L sines then L cosines.
        let sc = Tensor::cat(&[&s, &c], D::Minus1)?;
        let mut shape = lead;
        shape.push(self.in_dim * 2 * self.n_bands);
        let sc = sc.reshape(shape)?;
        Tensor::cat(&[x, &sc], D::Minus1)
    }

    /// Γ(x; α) and its Jacobian with respect to x, for forward-mode input gradients.
    ///
    /// `x`: `(..., in_dim)` → (`(..., out_dim)`, `(..., in_dim, out_dim)`), where
    /// `jac[..., i, j] = ∂Γ_j/∂x_i`.
    pub fn forward_with_jacobian(&self, x: &Tensor, alpha: f64) -> Result<(Tensor, Tensor)> {
        self.check(x)?;
        let (dtype, dev) = (x.dtype(), x.device());
        let n = self.in_dim;
        let lead: Vec<usize> = x.dims()[..x.rank() - 1].to_vec();
        let eye = Tensor::eye(n, dtype, dev)?;
        let mut eye_shape = vec![1; lead.len()];
        eye_shape.extend([n, n]);
        let mut full_eye = lead.clone();
        full_eye.extend([n, n]);
        let raw_jac = eye.reshape(eye_shape)?.broadcast_as(full_eye)?;
        if self.n_bands == 0 {
            return Ok((x.clone(), raw_jac.contiguous()?));
        }
        let freqs = self.freqs(dtype, dev)?;
        let arg = x.unsqueeze(D::Minus1)?.broadcast_mul(&freqs)?;
        let w = self.weights(alpha, dtype, dev)?;
        let (sin, cos) = (arg.sin()?, arg.cos()?);
        let s = sin.broadcast_mul(&w)?;
        let c = cos.broadcast_mul(&w)?;
        let mut shape = lead.clone();
        shape.push(n * 2 * self.n_bands);
        let enc = Tensor::cat(
            &[x, &Tensor::cat(&[&s, &c], D::Minus1)?.reshape(shape)?],
            D::Minus1,
        )?;
        // d sin(f x)/dx = f cos(f x), d cos(f x)/dx = −f sin(f x); (..., n, 2L).
        let wf = w.mul(&freqs)?;
        let ds = cos.broadcast_mul(&wf)?;
        let dc = sin.broadcast_mul(&wf)?.neg()?;
        let dsc = Tensor::cat(&[&ds, &dc], D::Minus1)?;
        // Block-diagonal placement: (..., n, 1, 2L) * (n, n, 1) -> (..., n, n, 2L).
        let blocks = dsc
            .unsqueeze(D::Minus2)?
            .broadcast_mul(&eye.unsqueeze(D::Minus1)?)?;
        let mut jshape = lead;
        jshape.extend([n, n * 2 * self.n_bands]);
        let enc_jac = blocks.reshape(jshape)?;
        let jac = Tensor::cat(&[&raw_jac.contiguous()?, &enc_jac], D::Minus1)?;
        Ok((enc, jac))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use std::f64::consts::PI;

    #[test]
    fn band_weight_hand_values_endpoints_monotone() {
        // Hand-computed: w_0(0.5) = (1 − cos(π/2))/2 = 0.5; w_1(1.25) = (1 − cos(π/4))/2.
        assert!((band_weight(0.5, 0) - 0.5).abs() < 1e-15);
        assert!((band_weight(1.25, 1) - (1.0 - (0.5f64).sqrt()) / 2.0).abs() < 1e-15);
        assert!((band_weight(2.75, 2) - (1.0 + (0.5f64).sqrt()) / 2.0).abs() < 1e-15);
        // Endpoints: α ≤ m → 0, α ≥ m + 1 → 1, also far outside.
        for m in 0..5 {
            assert_eq!(band_weight(m as f64, m), 0.0);
            assert_eq!(band_weight(m as f64 - 3.0, m), 0.0);
            assert_eq!(band_weight(m as f64 + 1.0, m), 1.0);
            assert_eq!(band_weight(m as f64 + 7.0, m), 1.0);
        }
        // Monotone non-decreasing in α, non-increasing in m.
        let mut prev = vec![0.0; 5];
        for i in 0..=600 {
            let a = -0.5 + i as f64 * 0.01;
            let w = band_weights(a, 5);
            for m in 0..5 {
                assert!(w[m] >= prev[m]);
                if m > 0 {
                    assert!(w[m] <= w[m - 1]);
                }
            }
            prev = w;
        }
    }

    #[test]
    fn encoding_hand_values_and_order() -> Result<()> {
        let dev = Device::Cpu;
        let pe = PositionalEncoding::new(2, 2);
        assert_eq!(pe.out_dim(), 10);
        let (x0, x1) = (0.1f64, -0.3f64);
        let x = Tensor::new(&[[x0, x1]], &dev)?;
        let alpha = 1.5; // w_0 = 1, w_1 = 0.5
        let got = pe.forward(&x, alpha)?.to_vec2::<f64>()?[0].clone();
        let expect = [
            x0,
            x1,
            (PI * x0).sin(),
            0.5 * (2.0 * PI * x0).sin(),
            (PI * x0).cos(),
            0.5 * (2.0 * PI * x0).cos(),
            (PI * x1).sin(),
            0.5 * (2.0 * PI * x1).sin(),
            (PI * x1).cos(),
            0.5 * (2.0 * PI * x1).cos(),
        ];
        for (g, e) in got.iter().zip(expect) {
            assert!((g - e).abs() < 1e-12, "{got:?} vs {expect:?}");
        }
        // α = 0: only raw coordinates survive.
        let z = pe.forward(&x, 0.0)?.to_vec2::<f64>()?[0].clone();
        assert_eq!(&z[..2], &[x0, x1]);
        assert!(z[2..].iter().all(|v| *v == 0.0));
        // Leading dims are kept.
        let x3 = Tensor::zeros((3, 4, 2), DType::F32, &dev)?;
        assert_eq!(pe.forward(&x3, 2.0)?.dims(), &[3, 4, 10]);
        assert!(
            pe.forward(&Tensor::zeros((3, 3), DType::F32, &dev)?, 1.0)
                .is_err()
        );
        Ok(())
    }

    #[test]
    fn jacobian_matches_central_differences() -> Result<()> {
        let dev = Device::Cpu;
        let pe = PositionalEncoding::new(3, 3);
        let xv = [0.13f64, -0.41, 0.27];
        let alpha = 2.4;
        let x = Tensor::new(&[xv], &dev)?;
        let (enc, jac) = pe.forward_with_jacobian(&x, alpha)?;
        let direct = pe.forward(&x, alpha)?;
        assert!((enc - direct)?.abs()?.max_all()?.to_scalar::<f64>()? < 1e-15);
        let jac = jac.squeeze(0)?.to_vec2::<f64>()?;
        let h = 1e-6;
        for i in 0..3 {
            let (mut p, mut m) = (xv, xv);
            p[i] += h;
            m[i] -= h;
            let fp = pe
                .forward(&Tensor::new(&[p], &dev)?, alpha)?
                .to_vec2::<f64>()?[0]
                .clone();
            let fm = pe
                .forward(&Tensor::new(&[m], &dev)?, alpha)?
                .to_vec2::<f64>()?[0]
                .clone();
            for j in 0..pe.out_dim() {
                let fd = (fp[j] - fm[j]) / (2.0 * h);
                assert!(
                    (fd - jac[i][j]).abs() < 1e-7,
                    "d{j}/dx{i}: fd {fd} vs {}",
                    jac[i][j]
                );
            }
        }
        Ok(())
    }
}
