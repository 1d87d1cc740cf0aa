//! Test helpers for numerical code built on this crate: seeded random tensors and a
//! central-finite-difference gradient check (in f64) for any scalar function of [`Var`]s.

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// An f64 tensor of shape `shape` with entries N(0, std²) drawn from `rng`.
pub fn randn(rng: &mut ChaCha8Rng, shape: impl Into<Shape>, std: f64) -> Result<Tensor> {
    let shape = shape.into();
    let d = Normal::new(0.0, std).map_err(|e| candle_core::Error::Msg(format!("{e}")))?;
    let v: Vec<f64> = (0..shape.elem_count()).map(|_| d.sample(rng)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu)
}

/// Compares the reverse-mode gradient of the scalar `f()` with respect to every element of
/// every f64 variable in `vars` against the central difference (f(θ+h) − f(θ−h))/(2h).
///
/// Fails when |fd − grad| > `tol`·(1 + |fd|) for any element, naming the variable index, the
/// element and both values. Returns the largest absolute discrepancy. A variable absent
/// from the gradient store counts as a zero gradient. Variables are restored afterwards.
pub fn check_gradients<F>(vars: &[Var], f: F, h: f64, tol: f64) -> Result<f64>
where
    F: Fn() -> Result<Tensor>,
{
    let scalar =
        |t: Tensor| -> Result<f64> { t.to_dtype(DType::F64)?.sum_all()?.to_scalar::<f64>() };
    let loss = f()?;
    if loss.elem_count() != 1 {
        candle_core::bail!(
            "check_gradients: f() has shape {:?}, expected a scalar",
            loss.shape()
        );
    }
    let grads = loss.backward()?;
    let mut worst: f64 = 0.0;
    for (vi, var) in vars.iter().enumerate() {
        if var.dtype() != DType::F64 {
            candle_core::bail!(
                "check_gradients: variable {vi} is {:?}, use f64",
                var.dtype()
            );
        }
        let shape = var.shape().clone();
        let orig = var.as_tensor().flatten_all()?.to_vec1::<f64>()?;
        let g = match grads.get(var.as_tensor()) {
            Some(g) => g.flatten_all()?.to_vec1::<f64>()?,
            None => vec![0.0; orig.len()],
        };
        for k in 0..orig.len() {
            let mut p = orig.clone();
            p[k] += h;
            var.set(&Tensor::from_vec(p, shape.clone(), var.device())?)?;
            let fp = scalar(f()?)?;
            let mut m = orig.clone();
            m[k] -= h;
            var.set(&Tensor::from_vec(m, shape.clone(), var.device())?)?;
            let fm = scalar(f()?)?;
            var.set(&Tensor::from_vec(
                orig.clone(),
                shape.clone(),
                var.device(),
            )?)?;
            let fd = (fp - fm) / (2.0 * h);
            let err = (fd - g[k]).abs();
            worst = worst.max(err);
            if err > tol * (1.0 + fd.abs()) {
                candle_core::bail!(
                    "gradient mismatch: variable {vi} {shape:?} element {k}: finite difference {fd}, backward {}",
                    g[k]
                );
            }
        }
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn detects_a_wrong_gradient_and_accepts_a_right_one() -> Result<()> {
        let x = Var::new(&[0.3f64, -1.2], &Device::Cpu)?;
        // Right: d/dx Σx³ = 3x².
        let ok = check_gradients(
            std::slice::from_ref(&x),
            || x.as_tensor().powf(3.0)?.sum_all(),
            1e-6,
            1e-7,
        )?;
        assert!(ok < 1e-7);
        // Wrong: a detached factor hides part of the derivative of x·x.
        let bad = check_gradients(
            std::slice::from_ref(&x),
            || (x.as_tensor() * x.as_tensor().detach())?.sum_all(),
            1e-6,
            1e-7,
        );
        assert!(bad.is_err());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(randn(&mut rng, (2, 3), 1.0)?.dims(), &[2, 3]);
        Ok(())
    }
}
