//! Fused losses: mean squared error and the clamped L1 of the grasp-transfer SDF (spec
//! `method-grasp-transfer.md` §3), as one candle op each (forward and backward), for `f32`
//! CPU tensors.
//!
//! Per element, with clamp_δ(v) = clamp(v, −δ, δ):
//!
//! ```text
//! Mse:                l = (p − t)²
//! ClampedL1:          l = | clamp_δ(p) − clamp_δ(t) |          (training, train.rs)
//! UnsignedClampedL1:  l = | clamp_δ(|p|) − clamp_δ(|t|) |      (point-cloud fitting, transfer.rs)
//! ```
//!
//! [`Loss::mean`] is the mean over all elements (a scalar), [`Loss::per_instance`] the mean
//! over all dims but the first (`(B,)`, the per-hypothesis selection score). Both are
//! differentiable with respect to the prediction and, when it tracks gradients, the target.
//!
//! Derivative conventions, chosen to be candle's so the fused and plain paths agree
//! everywhere: |·|′(0) = +1 (candle's `abs` backward; PyTorch uses 0); clamp′ is 1 strictly
//! inside (−δ, δ), 0 outside and ½ exactly at ±δ (candle's `clamp` is `maximum` then `minimum`,
//! whose backward splits a tie evenly; PyTorch passes the gradient at the bounds).
//!
//! Sums are accumulated in `f64` per block of [`LOSS_BLOCK`] elements (rayon over blocks), so
//! the fused mean is at least as accurate as candle's `f32` sum.

use candle_core::{CpuStorage, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu::{cpu_f32, cpu_slice};

/// Elements per rayon task of the loss kernels.
pub const LOSS_BLOCK: usize = 1 << 14;

/// An element-wise loss, reduced by a mean (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    /// (p − t)².
    Mse,
    /// |clamp(p, −δ, δ) − clamp(t, −δ, δ)|.
    ClampedL1 {
        /// The clamp δ (0.5 in grasp transfer).
        delta: f32,
    },
    /// |clamp(|p|, −δ, δ) − clamp(|t|, −δ, δ)|: the absolute prediction against an unsigned
    /// distance target.
    UnsignedClampedL1 {
        /// The clamp δ (0.5 in grasp transfer).
        delta: f32,
    },
}

/// d clamp_δ(v)/dv with candle's tie convention.
#[inline(always)]
fn dclamp(v: f32, delta: f32) -> f32 {
    let a = v.abs();
    if a < delta {
        1.0
    } else if a == delta {
        0.5
    } else {
        0.0
    }
}

/// +1 for v ≥ 0, −1 otherwise (candle's `abs` backward).
#[inline(always)]
fn sgn(v: f32) -> f32 {
    if v >= 0.0 { 1.0 } else { -1.0 }
}

impl Loss {
    /// The loss of one element.
    #[inline(always)]
    fn value(self, p: f32, t: f32) -> f32 {
        match self {
            Loss::Mse => (p - t) * (p - t),
            Loss::ClampedL1 { delta } => (p.clamp(-delta, delta) - t.clamp(-delta, delta)).abs(),
            Loss::UnsignedClampedL1 { delta } => {
                (p.abs().clamp(-delta, delta) - t.abs().clamp(-delta, delta)).abs()
            }
        }
    }

    /// (∂l/∂p, ∂l/∂t) of one element.
    #[inline(always)]
    fn grads(self, p: f32, t: f32) -> (f32, f32) {
        match self {
            Loss::Mse => {
                let d = 2.0 * (p - t);
                (d, -d)
            }
            Loss::ClampedL1 { delta } => {
                let s = sgn(p.clamp(-delta, delta) - t.clamp(-delta, delta));
                (s * dclamp(p, delta), -s * dclamp(t, delta))
            }
            Loss::UnsignedClampedL1 { delta } => {
                let (ap, at) = (p.abs(), t.abs());
                let s = sgn(ap.clamp(-delta, delta) - at.clamp(-delta, delta));
                (
                    s * dclamp(ap, delta) * sgn(p),
                    -s * dclamp(at, delta) * sgn(t),
                )
            }
        }
    }

    fn check(self, pred: &Tensor, target: &Tensor) -> Result<()> {
        if pred.dims() != target.dims() {
            candle_core::bail!(
                "loss: prediction {:?} and target {:?} differ in shape",
                pred.shape(),
                target.shape()
            );
        }
        if pred.elem_count() == 0 {
            candle_core::bail!("loss over an empty tensor of shape {:?}", pred.shape());
        }
        if let Loss::ClampedL1 { delta } | Loss::UnsignedClampedL1 { delta } = self
            && !(delta.is_finite() && delta > 0.0)
        {
            candle_core::bail!("clamped l1: clamp {delta} must be positive and finite");
        }
        Ok(())
    }

    /// Element-wise loss from candle's plain ops (the reference composition).
    fn elementwise_plain(self, pred: &Tensor, target: &Tensor) -> Result<Tensor> {
        match self {
            Loss::Mse => (pred - target)?.sqr(),
            Loss::ClampedL1 { delta } => {
                (pred.clamp(-delta, delta)? - target.clamp(-delta, delta)?)?.abs()
            }
            Loss::UnsignedClampedL1 { delta } => {
                (pred.abs()?.clamp(-delta, delta)? - target.abs()?.clamp(-delta, delta)?)?.abs()
            }
        }
    }

    /// Mean of the loss over all elements: a scalar. `pred`, `target`: the same shape.
    /// `f32` CPU tensors run the fused op; others run [`Loss::mean_plain`] (call it directly
    /// for the plain ops on any tensor).
    pub fn mean(self, pred: &Tensor, target: &Tensor) -> Result<Tensor> {
        self.check(pred, target)?;
        if !fusable(pred, target) {
            return self.mean_plain(pred, target);
        }
        self.apply(pred, target, 1)?.reshape(())
    }

    /// Per-instance mean over all dims but the first: `pred`, `target` `(B, ...)` → `(B,)`.
    /// Fused as [`Loss::mean`].
    pub fn per_instance(self, pred: &Tensor, target: &Tensor) -> Result<Tensor> {
        self.check(pred, target)?;
        if pred.rank() == 0 {
            candle_core::bail!("per-instance loss needs a leading instance dim, got a scalar");
        }
        if !fusable(pred, target) {
            return self.per_instance_plain(pred, target);
        }
        self.apply(pred, target, pred.dims()[0])
    }

    /// [`Loss::mean`] from candle's plain ops only.
    pub fn mean_plain(self, pred: &Tensor, target: &Tensor) -> Result<Tensor> {
        self.check(pred, target)?;
        self.elementwise_plain(pred, target)?.mean_all()
    }

    /// [`Loss::per_instance`] from candle's plain ops only.
    pub fn per_instance_plain(self, pred: &Tensor, target: &Tensor) -> Result<Tensor> {
        self.check(pred, target)?;
        if pred.rank() == 0 {
            candle_core::bail!("per-instance loss needs a leading instance dim, got a scalar");
        }
        let b = pred.dims()[0];
        self.elementwise_plain(pred, target)?
            .reshape((b, pred.elem_count() / b))?
            .mean(1)
    }

    /// The fused op over `rows` equal rows of the flattened tensors → `(rows,)`.
    fn apply(self, pred: &Tensor, target: &Tensor, rows: usize) -> Result<Tensor> {
        let k = pred.elem_count() / rows;
        let op = LossOp {
            loss: self,
            rows,
            k,
        };
        pred.flatten_all()?
            .contiguous()?
            .apply_op2(&target.flatten_all()?.contiguous()?, op)
    }
}

fn fusable(pred: &Tensor, target: &Tensor) -> bool {
    pred.dtype() == DType::F32
        && target.dtype() == DType::F32
        && pred.device().is_cpu()
        && target.device().is_cpu()
}

/// Mean over all elements of (p − t)²: a scalar ([`Loss::Mse`]).
pub fn mse(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    Loss::Mse.mean(pred, target)
}

/// Mean over all elements of |clamp(p, −δ, δ) − clamp(t, −δ, δ)|: a scalar
/// ([`Loss::ClampedL1`]; grasp transfer's L_sdf before its factor 3000, δ = 0.5).
pub fn clamped_l1(pred: &Tensor, target: &Tensor, delta: f32) -> Result<Tensor> {
    Loss::ClampedL1 { delta }.mean(pred, target)
}

/// The op over flattened (prediction, target), `rows` rows of `k` elements → `(rows,)`.
struct LossOp {
    loss: Loss,
    rows: usize,
    k: usize,
}

/// Calls `f(start, end, row)` for every piece of `[a, b)` that lies inside one row of `k`.
#[inline]
fn row_segments(a: usize, b: usize, k: usize, mut f: impl FnMut(usize, usize, usize)) {
    let mut s = a;
    while s < b {
        let row = s / k;
        let e = ((row + 1) * k).min(b);
        f(s, e, row);
        s = e;
    }
}

impl candle_core::CustomOp2 for LossOp {
    fn name(&self) -> &'static str {
        "nf-core-fused-loss"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(pv), CpuStorage::F32(tv)) = (s1, s2) else {
            candle_core::bail!("fused loss: prediction and target must be f32");
        };
        let p = cpu_slice(pv, l1, "prediction")?;
        let t = cpu_slice(tv, l2, "target")?;
        let (loss, k) = (self.loss, self.k);
        let n_blocks = p.len().div_ceil(LOSS_BLOCK);
        // Per block: (row, partial sum) pieces; a block spans at most a few rows.
        let partials: Vec<Vec<(usize, f64)>> = (0..n_blocks)
            .into_par_iter()
            .map(|bi| {
                let (a, b) = (bi * LOSS_BLOCK, ((bi + 1) * LOSS_BLOCK).min(p.len()));
                let mut out = vec![];
                row_segments(a, b, k, |s, e, row| {
                    let sum: f64 = p[s..e]
                        .iter()
                        .zip(&t[s..e])
                        .map(|(&pi, &ti)| loss.value(pi, ti) as f64)
                        .sum();
                    out.push((row, sum));
                });
                out
            })
            .collect();
        let mut sums = vec![0.0f64; self.rows];
        for (row, s) in partials.into_iter().flatten() {
            sums[row] += s;
        }
        let means: Vec<f32> = sums.iter().map(|s| (s / k as f64) as f32).collect();
        Ok((CpuStorage::F32(means), Shape::from(self.rows)))
    }

    fn bwd(
        &self,
        pred: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = grad_res.to_dtype(DType::F32)?.to_vec1::<f32>()?;
        let (loss, k) = (self.loss, self.k);
        let want_t = target.track_op();
        let n = pred.elem_count();
        let mut gp = vec![0.0f32; n];
        let mut gt = if want_t { vec![0.0f32; n] } else { vec![] };
        {
            let (ps, pl) = pred.storage_and_layout();
            let (ts, tl) = target.storage_and_layout();
            let p = cpu_f32(&ps, pl, "prediction")?;
            let t = cpu_f32(&ts, tl, "target")?;
            let scale: Vec<f32> = g.iter().map(|gi| gi / k as f32).collect();
            let gt_ptr = super::cpu::SendPtr(gt.as_mut_ptr());
            gp.par_chunks_mut(LOSS_BLOCK)
                .enumerate()
                .for_each(|(bi, gpb)| {
                    let a = bi * LOSS_BLOCK;
                    let b = a + gpb.len();
                    row_segments(a, b, k, |s, e, row| {
                        let sc = scale[row];
                        for i in s..e {
                            let (dp, dt) = loss.grads(p[i], t[i]);
                            gpb[i - a] = sc * dp;
                            if want_t {
                                // SAFETY: gt has n elements; block bi writes only [a, b).
                                unsafe { *gt_ptr.ptr().add(i) = sc * dt };
                            }
                        }
                    });
                });
        }
        let dev = pred.device();
        let gp = Tensor::from_vec(gp, pred.shape(), dev)?;
        let gt = if want_t {
            Some(Tensor::from_vec(gt, target.shape(), dev)?)
        } else {
            None
        };
        Ok((Some(gp), gt))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::tests::{rand_t, rel_err};
    use candle_core::{Device, Var};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Fused against the plain composition: the loss (1e-5 relative) and its gradients with
    /// respect to prediction and target (1e-4 relative to the largest magnitude), for the
    /// three losses, both reductions, one block and several blocks, rows crossing blocks.
    #[test]
    fn fused_losses_match_plain_values_and_gradients() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let losses = [
            Loss::Mse,
            Loss::ClampedL1 { delta: 0.5 },
            Loss::UnsignedClampedL1 { delta: 0.5 },
        ];
        let shapes: [&[usize]; 4] = [&[16, 2000, 1], &[32, 1000], &[3, 7], &[LOSS_BLOCK + 5]];
        for loss in losses {
            for shape in shapes {
                for per_instance in [false, true] {
                    // Predictions and targets in ±1: both sides of the clamp and of zero.
                    let p = Var::from_tensor(&rand_t(&mut rng, shape, 1.0)?)?;
                    let t = Var::from_tensor(&rand_t(&mut rng, shape, 1.0)?)?;
                    let b = shape[0];
                    let w = rand_t(&mut rng, &[b], 1.0)?;
                    let (lf, lp) = if per_instance {
                        (
                            loss.per_instance(p.as_tensor(), t.as_tensor())?,
                            loss.per_instance_plain(p.as_tensor(), t.as_tensor())?,
                        )
                    } else {
                        (
                            loss.mean(p.as_tensor(), t.as_tensor())?,
                            loss.mean_plain(p.as_tensor(), t.as_tensor())?,
                        )
                    };
                    assert_eq!(lf.dims(), lp.dims());
                    let e = rel_err(&lf, &lp)?;
                    let what = format!("{loss:?} {shape:?} per_instance={per_instance}");
                    assert!(e < 1e-5, "{what}: value rel err {e}");
                    let (sf, sp) = if per_instance {
                        ((lf * &w)?.sum_all()?, (lp * &w)?.sum_all()?)
                    } else {
                        (lf, lp)
                    };
                    let (gf, gp) = (sf.backward()?, sp.backward()?);
                    for (name, v) in [("pred", &p), ("target", &t)] {
                        let a = gf.get(v.as_tensor()).expect("fused grad");
                        let b = gp.get(v.as_tensor()).expect("plain grad");
                        let e = rel_err(a, b)?;
                        assert!(e < 1e-4, "{what}: {name} grad rel err {e}");
                    }
                }
            }
        }
        Ok(())
    }

    /// Hand values: δ = 0.5, p = [0.2, 0.9, −0.7, 0.1], t = [0.0, 0.3, 0.6, −0.8].
    #[test]
    fn hand_computed_clamped_l1_and_mse() -> Result<()> {
        let dev = Device::Cpu;
        let p = Var::new(&[0.2f32, 0.9, -0.7, 0.1], &dev)?;
        let t = Tensor::new(&[0.0f32, 0.3, 0.6, -0.8], &dev)?;
        // clamp(p) = [0.2, 0.5, −0.5, 0.1], clamp(t) = [0, 0.3, 0.5, −0.5]:
        // |d| = [0.2, 0.2, 1.0, 0.6] → mean 0.5; ∂/∂p = [1, 0, 0, 1]·sign(d)/4.
        let l = clamped_l1(p.as_tensor(), &t, 0.5)?;
        assert!((l.to_scalar::<f32>()? - 0.5).abs() < 1e-6);
        let g = l
            .backward()?
            .get(p.as_tensor())
            .expect("grad")
            .to_vec1::<f32>()?;
        let expect = [0.25f32, 0.0, 0.0, 0.25];
        for (a, b) in g.iter().zip(expect) {
            assert!((a - b).abs() < 1e-7, "{g:?}");
        }
        // Unsigned: |p| clamped = [0.2, 0.5, 0.5, 0.1], |t| clamped = [0, 0.3, 0.5, 0.5]:
        // |d| = [0.2, 0.2, 0, 0.4] → 0.2.
        let u = Loss::UnsignedClampedL1 { delta: 0.5 }.mean(p.as_tensor(), &t)?;
        assert!((u.to_scalar::<f32>()? - 0.2).abs() < 1e-6);
        // MSE: [0.04, 0.36, 1.69, 0.81] → 0.725; ∂/∂p = 2(p − t)/4.
        let m = mse(p.as_tensor(), &t)?;
        assert!((m.to_scalar::<f32>()? - 0.725).abs() < 1e-6);
        let g = m
            .backward()?
            .get(p.as_tensor())
            .expect("grad")
            .to_vec1::<f32>()?;
        let expect = [0.1f32, 0.3, -0.65, 0.45];
        for (a, b) in g.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{g:?}");
        }
        Ok(())
    }

    #[test]
    fn bad_loss_inputs_are_errors() -> Result<()> {
        let dev = Device::Cpu;
        let a = Tensor::zeros((2, 3), DType::F32, &dev)?;
        let b = Tensor::zeros((3, 2), DType::F32, &dev)?;
        assert!(mse(&a, &b).is_err());
        assert!(clamped_l1(&a, &a, 0.0).is_err());
        let e = Tensor::zeros((0, 3), DType::F32, &dev)?;
        assert!(mse(&e, &e).is_err());
        // f64 runs the plain ops.
        let p = Tensor::new(&[1.0f64, 2.0], &dev)?;
        let t = Tensor::new(&[0.0f64, 0.0], &dev)?;
        assert_eq!(mse(&p, &t)?.to_scalar::<f64>()?, 2.5);
        Ok(())
    }
}
