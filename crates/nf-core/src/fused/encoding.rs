//! The positional encoding Γ(x; α) with its coarse-to-fine band weights as one candle op
//! (forward and backward with respect to x), for `f32` CPU tensors.
//!
//! Output per row, exactly as [`crate::PositionalEncoding::forward_plain`]: the raw
//! coordinates x₀ … x_{n−1}, then per coordinate c the L sines w_m·sin(f_m·x_c) and the L
//! cosines w_m·cos(f_m·x_c), f_m = 2^m·π and w_m = w_m(α) rounded to `f32` as the plain path
//! does; the argument f_m·x_c is the same `f32` product and sine and cosine are the same
//! `f32::sin` / `f32::cos` candle calls, so the values should agree with the plain ops to the
//! last bit (the tests check 1e-5 relative).
//!
//! Backward: ∂L/∂x_c = g_raw,c + Σ_m w_m·f_m·(cos(f_m x_c)·g_sin,cm − sin(f_m x_c)·g_cos,cm),
//! with sine and cosine recomputed (nothing is stored between forward and backward).
//! Rows are split into blocks of [`ENC_BLOCK_ROWS`] over rayon's threads; the only allocation
//! is the output (forward) and the input gradient (backward).

use candle_core::{CpuStorage, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu::{cpu_f32, cpu_slice};

/// Rows per rayon task of the encoding kernels.
pub const ENC_BLOCK_ROWS: usize = 512;

/// The op over points `(M, n)` → `(M, n·(1 + 2L))`.
struct EncodingOp {
    n: usize,
    /// f_m = 2^m π as `f32`.
    freqs: Vec<f32>,
    /// w_m(α) as `f32`.
    weights: Vec<f32>,
}

impl EncodingOp {
    fn out_dim(&self) -> usize {
        self.n * (1 + 2 * self.freqs.len())
    }

    /// One row: `x` (n) → `out` (n(1 + 2L)).
    #[inline]
    fn row(&self, x: &[f32], out: &mut [f32]) {
        let (n, l) = (self.n, self.freqs.len());
        out[..n].copy_from_slice(x);
        for (c, &xc) in x.iter().enumerate() {
            let base = n + c * 2 * l;
            for m in 0..l {
                let (s, co) = (xc * self.freqs[m]).sin_cos();
                out[base + m] = s * self.weights[m];
                out[base + l + m] = co * self.weights[m];
            }
        }
    }

    /// One row of the backward: `x` (n), `g` (n(1 + 2L)) → `gx` (n).
    #[inline]
    fn row_bwd(&self, x: &[f32], g: &[f32], gx: &mut [f32]) {
        let (n, l) = (self.n, self.freqs.len());
        for (c, &xc) in x.iter().enumerate() {
            let base = n + c * 2 * l;
            let mut acc = g[c];
            for m in 0..l {
                let (s, co) = (xc * self.freqs[m]).sin_cos();
                let wf = self.weights[m] * self.freqs[m];
                acc += wf * (co * g[base + m] - s * g[base + l + m]);
            }
            gx[c] = acc;
        }
    }
}

impl candle_core::CustomOp1 for EncodingOp {
    fn name(&self) -> &'static str {
        "nf-core-fused-encoding"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(xv) = s else {
            candle_core::bail!("fused encoding: points must be f32");
        };
        let x = cpu_slice(xv, l, "points")?;
        let (n, d) = (self.n, self.out_dim());
        let m = x.len() / n;
        let mut out = vec![0.0f32; m * d];
        out.par_chunks_mut(ENC_BLOCK_ROWS * d)
            .zip(x.par_chunks(ENC_BLOCK_ROWS * n))
            .for_each(|(ob, xb)| {
                for (o, xr) in ob.chunks_exact_mut(d).zip(xb.chunks_exact(n)) {
                    self.row(xr, o);
                }
            });
        Ok((CpuStorage::F32(out), Shape::from((m, d))))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let grad = grad_res.contiguous()?;
        let (n, d) = (self.n, self.out_dim());
        let m = x.elem_count() / n;
        let mut gx = vec![0.0f32; m * n];
        {
            let (xs, xl) = x.storage_and_layout();
            let (gs, gl) = grad.storage_and_layout();
            let xv = cpu_f32(&xs, xl, "points")?;
            let gv = cpu_f32(&gs, gl, "encoding gradient")?;
            gx.par_chunks_mut(ENC_BLOCK_ROWS * n)
                .zip(xv.par_chunks(ENC_BLOCK_ROWS * n))
                .zip(gv.par_chunks(ENC_BLOCK_ROWS * d))
                .for_each(|((gb, xb), ggb)| {
                    for ((gr, xr), g) in gb
                        .chunks_exact_mut(n)
                        .zip(xb.chunks_exact(n))
                        .zip(ggb.chunks_exact(d))
                    {
                        self.row_bwd(xr, g, gr);
                    }
                });
        }
        Ok(Some(Tensor::from_vec(gx, x.shape(), x.device())?))
    }
}

/// Γ(x; α) of [`crate::PositionalEncoding`] `enc` as one fused op (see the module docs).
///
/// `x`: `(..., in_dim)` → `(..., out_dim)`, differentiable with respect to `x`. Non-`f32` or
/// non-CPU inputs run [`crate::PositionalEncoding::forward_plain`]; `n_bands = 0` returns `x`.
pub fn positional_encoding(
    enc: &crate::PositionalEncoding,
    x: &Tensor,
    alpha: f64,
) -> Result<Tensor> {
    if x.dtype() != DType::F32 || !x.device().is_cpu() || enc.n_bands == 0 {
        return enc.forward_plain(x, alpha);
    }
    let n = enc.in_dim;
    if x.rank() == 0 || x.dim(candle_core::D::Minus1)? != n {
        candle_core::bail!(
            "positional encoding expects last dim {n}, got shape {:?}",
            x.shape()
        );
    }
    let lead = &x.dims()[..x.rank() - 1];
    let m: usize = lead.iter().product();
    let mut out_shape = lead.to_vec();
    out_shape.push(enc.out_dim());
    if m == 0 {
        return enc.forward_plain(x, alpha);
    }
    let op = EncodingOp {
        n,
        freqs: (0..enc.n_bands)
            .map(|k| (2f64.powi(k as i32) * std::f64::consts::PI) as f32)
            .collect(),
        weights: crate::band_weights(alpha, enc.n_bands)
            .into_iter()
            .map(|w| w as f32)
            .collect(),
    };
    x.reshape((m, n))?
        .contiguous()?
        .apply_op1(op)?
        .reshape(out_shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PositionalEncoding;
    use crate::fused::tests::{rand_t, rel_err};
    use candle_core::{Device, Var};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Fused against the plain composition: values to 1e-5 and the gradient of Σ probe·Γ(x)
    /// w.r.t. x to 1e-4 (relative to the largest magnitude), for partial masks (α between
    /// bands), all bands on, α = 0, several leading-dim shapes and row counts that are not a
    /// multiple of the block.
    #[test]
    fn fused_encoding_matches_plain_values_and_gradients() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let cases: [(usize, usize, &[usize], f64); 5] = [
            (3, 5, &[2, ENC_BLOCK_ROWS + 37, 3], 5.0),
            (3, 5, &[3, 100, 3], 2.6),
            (2, 8, &[ENC_BLOCK_ROWS * 2 + 1, 2], 4.3),
            (1, 8, &[3, 50, 1], 0.0),
            (2, 2, &[7, 2], 1.5),
        ];
        for (n, l, shape, alpha) in cases {
            let enc = PositionalEncoding::new(n, l);
            let x = Var::from_tensor(&rand_t(&mut rng, shape, 0.6)?)?;
            let plain = enc.forward_plain(x.as_tensor(), alpha)?;
            let fused = positional_encoding(&enc, x.as_tensor(), alpha)?;
            assert_eq!(fused.dims(), plain.dims());
            let e = rel_err(&fused, &plain)?;
            assert!(
                e < 1e-5,
                "n={n} L={l} {shape:?} α={alpha}: values rel err {e}"
            );
            let probe = rand_t(&mut rng, plain.dims(), 1.0)?;
            let gp = (plain * &probe)?.sum_all()?.backward()?;
            let gf = (fused * &probe)?.sum_all()?.backward()?;
            let (a, b) = (
                gf.get(x.as_tensor()).expect("fused grad"),
                gp.get(x.as_tensor()).expect("plain grad"),
            );
            let e = rel_err(a, b)?;
            assert!(
                e < 1e-4,
                "n={n} L={l} {shape:?} α={alpha}: grad rel err {e}"
            );
        }
        Ok(())
    }

    /// The gradient against central differences in f64 of the analytic encoding (independent
    /// of candle's sin/cos backward): Γ evaluated by hand at x ± h.
    #[test]
    fn fused_encoding_gradient_matches_central_differences() -> Result<()> {
        let (n, l, alpha) = (2usize, 3usize, 2.4f64);
        let enc = PositionalEncoding::new(n, l);
        let xv = [0.31f32, -0.17];
        let x = Var::from_tensor(&Tensor::new(&[xv], &Device::Cpu)?)?;
        let probe: Vec<f32> = (0..enc.out_dim()).map(|k| 0.3 + 0.1 * k as f32).collect();
        let pt = Tensor::from_vec(probe.clone(), (1, enc.out_dim()), &Device::Cpu)?;
        let g = (positional_encoding(&enc, x.as_tensor(), alpha)? * &pt)?
            .sum_all()?
            .backward()?;
        let g = g
            .get(x.as_tensor())
            .expect("grad")
            .flatten_all()?
            .to_vec1::<f32>()?;
        let gamma = |x: [f64; 2]| -> f64 {
            let mut f = vec![x[0], x[1]];
            for xc in x {
                let w = crate::band_weights(alpha, l);
                for (m, wm) in w.iter().enumerate() {
                    f.push(wm * (2f64.powi(m as i32) * std::f64::consts::PI * xc).sin());
                }
                for (m, wm) in w.iter().enumerate() {
                    f.push(wm * (2f64.powi(m as i32) * std::f64::consts::PI * xc).cos());
                }
            }
            f.iter().zip(&probe).map(|(a, b)| a * *b as f64).sum()
        };
        let h = 1e-6;
        for i in 0..n {
            let mut p = [xv[0] as f64, xv[1] as f64];
            let mut q = p;
            p[i] += h;
            q[i] -= h;
            let fd = (gamma(p) - gamma(q)) / (2.0 * h);
            assert!(
                (fd - g[i] as f64).abs() < 1e-4 * (1.0 + fd.abs()),
                "x{i}: fd {fd} vs {}",
                g[i]
            );
        }
        Ok(())
    }

    #[test]
    fn fused_encoding_refuses_wrong_width_and_passes_other_dtypes_through() -> Result<()> {
        let enc = PositionalEncoding::new(3, 2);
        let x = Tensor::zeros((4, 2), DType::F32, &Device::Cpu)?;
        assert!(positional_encoding(&enc, &x, 1.0).is_err());
        let x64 = Tensor::ones((4, 3), DType::F64, &Device::Cpu)?;
        let a = positional_encoding(&enc, &x64, 1.3)?;
        let b = enc.forward_plain(&x64, 1.3)?;
        assert_eq!((a - b)?.abs()?.max_all()?.to_scalar::<f64>()?, 0.0);
        Ok(())
    }
}
