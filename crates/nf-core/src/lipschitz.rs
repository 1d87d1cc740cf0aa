//! Lipschitz weight normalisation (Liu et al. 2022, *Learning Smooth Neural Functions via
//! Lipschitz Regularization*, L∞ form), as used by every NFMP field (spec `method-nfmp.md` §2.1).
//!
//! Each layer owns a learnable scalar c. With weights stored `(in, out)` (this crate's
//! layout, y = x·W + b), the effective weight is
//!
//! ```text
//! Ŵ[:, j] = W[:, j] · min(1, softplus(c) / Σ_i |W[i, j]|)
//! ```
//!
//! so the absolute sum over the input axis of every output unit is at most softplus(c), which
//! bounds the layer's ∞-norm Lipschitz constant. The same c scales per-instance generated
//! weights `(B, in, out)` (sum over axis 1). c is initialised to the largest such sum of the
//! layer's initial weight; softplus has β = 1 (computed stably as relu(x) + log(1 + e^{−|x|}),
//! which differs from torch's threshold-20 form by < 3·10⁻⁹).

use candle_core::{D, Result, Tensor};

use crate::mlp::{Layer, MlpParams};

/// softplus(x) = log(1 + eˣ), elementwise, numerically stable and differentiable everywhere.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    let tail = (x.abs()?.neg()?.exp()? + 1.0)?.log()?;
    x.relu()? + tail
}

/// The largest absolute sum over the input axis, max_j Σ_i |W[i, j]|, of `weight` `(in, out)`.
pub fn max_abs_column_sum(weight: &Tensor) -> Result<f64> {
    let (_, _) = weight.dims2()?;
    weight
        .abs()?
        .sum(0)?
        .max(0)?
        .to_dtype(candle_core::DType::F64)?
        .to_scalar::<f64>()
}

/// Ŵ = W·min(1, softplus(c)/Σ_in|W|) for `weight` `(in, out)` or `(B, in, out)` and `c` of
/// shape `(1,)` (or `()`); returns a tensor of the shape of `weight`.
pub fn lipschitz_normalise(weight: &Tensor, c: &Tensor) -> Result<Tensor> {
    if c.elem_count() != 1 {
        candle_core::bail!(
            "lipschitz bound must have one element, got shape {:?}",
            c.shape()
        );
    }
    if !matches!(weight.rank(), 2 | 3) {
        candle_core::bail!(
            "lipschitz_normalise expects weight (in, out) or (B, in, out), got {:?}",
            weight.shape()
        );
    }
    let c = c.flatten_all()?;
    // Sum over the input axis (second to last), keep it for broadcasting.
    let colsum = weight.abs()?.sum_keepdim(D::Minus2)?.maximum(1e-12)?;
    let ratio = softplus(&c)?.broadcast_div(&colsum)?;
    let scale = ratio.minimum(1.0)?;
    weight.broadcast_mul(&scale)
}

/// The per-layer bounds c of one field, shapes `(1,)` each.
#[derive(Debug, Clone)]
pub struct LipschitzBounds {
    /// One learnable c per linear layer, in layer order.
    pub c: Vec<Tensor>,
}

impl LipschitzBounds {
    /// Applies each bound to the weight of its layer (biases untouched). Works for own
    /// `(in, out)` and generated `(B, in, out)` weights alike.
    pub fn apply(&self, params: &MlpParams) -> Result<MlpParams> {
        if params.layers.len() != self.c.len() {
            candle_core::bail!(
                "{} lipschitz bounds for an mlp with {} layers",
                self.c.len(),
                params.layers.len()
            );
        }
        let layers = params
            .layers
            .iter()
            .zip(&self.c)
            .map(|(l, c)| {
                Ok(Layer {
                    weight: lipschitz_normalise(&l.weight, c)?,
                    bias: l.bias.clone(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(MlpParams { layers })
    }

    /// Π_k softplus(c_k): an upper bound on the ∞-norm Lipschitz constant of the field's MLP
    /// (ReLU is 1-Lipschitz). Shape `(1,)`; the regulariser of Liu et al., which the NFMP code
    /// does not use.
    pub fn lipschitz_bound(&self) -> Result<Tensor> {
        let mut acc: Option<Tensor> = None;
        for c in &self.c {
            let s = softplus(&c.flatten_all()?)?;
            acc = Some(match acc {
                None => s,
                Some(a) => (a * s)?,
            });
        }
        match acc {
            Some(a) => Ok(a),
            None => candle_core::bail!("no lipschitz bounds"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn softplus_values() -> Result<()> {
        let x = Tensor::new(&[-30.0f64, -1.0, 0.0, 2.0, 30.0], &Device::Cpu)?;
        let got = softplus(&x)?.to_vec1::<f64>()?;
        for (g, v) in got.iter().zip([-30.0f64, -1.0, 0.0, 2.0, 30.0]) {
            let e = if v > 20.0 { v } else { (1.0 + v.exp()).ln() };
            assert!((g - e).abs() < 1e-12, "softplus({v}) = {g}, expected {e}");
        }
        Ok(())
    }

    #[test]
    fn normalised_columns_are_bounded_and_hand_values() -> Result<()> {
        let dev = Device::Cpu;
        // W (in=2, out=3): column abs sums 3, 0.5, 7.
        let w = Tensor::new(&[[1.0f64, 0.25, -3.0], [-2.0, -0.25, 4.0]], &dev)?;
        let c_val = (2.0f64.exp() - 1.0).ln(); // softplus(c) = 2
        let c = Tensor::new(&[c_val], &dev)?;
        let got = lipschitz_normalise(&w, &c)?.to_vec2::<f64>()?;
        let expect = [
            [2.0 / 3.0, 0.25, -6.0 / 7.0],
            [-4.0 / 3.0, -0.25, 8.0 / 7.0],
        ];
        for i in 0..2 {
            for j in 0..3 {
                assert!((got[i][j] - expect[i][j]).abs() < 1e-12);
            }
        }
        // Batched: each instance normalised on its own.
        let wb = Tensor::stack(&[&w, &(&w * 0.1)?], 0)?;
        let gb = lipschitz_normalise(&wb, &c)?;
        let sums = gb.abs()?.sum(1)?.to_vec2::<f64>()?;
        assert!(sums[0].iter().all(|s| *s <= 2.0 + 1e-12));
        assert!((sums[1][2] - 0.7).abs() < 1e-12);
        Ok(())
    }

    #[test]
    fn gradient_matches_central_differences() -> Result<()> {
        let dev = Device::Cpu;
        let w = Var::new(&[[[0.7f64, -1.1], [0.4, 0.9], [-0.2, 0.3]]], &dev)?; // (1, 3, 2)
        let c = Var::new(&[0.3f64], &dev)?; // softplus ≈ 0.854 < both column sums → active
        let probe = Tensor::new(&[[[0.3f64, -0.8], [1.2, 0.5], [0.1, -0.4]]], &dev)?;
        let loss = |w: &Tensor, c: &Tensor| -> Result<f64> {
            (lipschitz_normalise(w, c)? * &probe)?
                .sum_all()?
                .to_scalar::<f64>()
        };
        let l = (lipschitz_normalise(w.as_tensor(), c.as_tensor())? * &probe)?.sum_all()?;
        let grads = l.backward()?;
        let gw = grads
            .get(w.as_tensor())
            .expect("grad w")
            .flatten_all()?
            .to_vec1::<f64>()?;
        let gc = grads.get(c.as_tensor()).expect("grad c").to_vec1::<f64>()?[0];
        let h = 1e-6;
        let wv = w.as_tensor().flatten_all()?.to_vec1::<f64>()?;
        for k in 0..wv.len() {
            let mut p = wv.clone();
            let mut m = wv.clone();
            p[k] += h;
            m[k] -= h;
            let tp = Tensor::from_vec(p, (1, 3, 2), &dev)?;
            let tm = Tensor::from_vec(m, (1, 3, 2), &dev)?;
            let fd = (loss(&tp, c.as_tensor())? - loss(&tm, c.as_tensor())?) / (2.0 * h);
            assert!((fd - gw[k]).abs() < 1e-6, "dW[{k}]: fd {fd} vs {}", gw[k]);
        }
        let cp = Tensor::new(&[0.3 + h], &dev)?;
        let cm = Tensor::new(&[0.3 - h], &dev)?;
        let fd = (loss(w.as_tensor(), &cp)? - loss(w.as_tensor(), &cm)?) / (2.0 * h);
        assert!((fd - gc).abs() < 1e-6, "dc: fd {fd} vs {gc}");
        assert!(gc.abs() > 1e-3, "bound must be active in this test");
        Ok(())
    }
}
