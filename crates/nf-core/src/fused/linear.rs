//! y = x·W for a batch of rows and one weight matrix as one candle op whose backward computes
//! only the gradients that are needed, for `f32` CPU tensors: the last layer of every
//! hypernetwork head (bias added outside).
//!
//! candle's `matmul` backward computes the gradient of both operands, tracked or not (e.g.
//! 211 MB for grasp transfer's frozen hypernetwork at every fitting step); [`linear`]
//! computes ∂L/∂x = g·Wᵀ only when x tracks gradients and ∂L/∂W = xᵀ·g only when W does, both
//! by column blocks of W ([`HEAD_COLS`] columns, rayon over blocks). The same op, given a
//! [`crate::HeadAdam`]'s handle for W, replaces ∂L/∂W by an Adam step of W inside the
//! backward (`optim/head_adam.rs`).

use candle_core::{CpuStorage, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu::{SendPtr, cpu_f32, cpu_slice, matmul, simd};
use crate::optim::head_adam::HeadStep;

/// Columns of W per block of the kernels (and of the fused gradient + Adam pass; hidden
/// width 256 → 512 KiB of scratch per thread).
pub const HEAD_COLS: usize = 512;

/// y = h·W; the backward returns ∂L/∂h when h tracks gradients and, for W, either steps it
/// with Adam (`adam`) or returns ∂L/∂W when W tracks gradients (none for a frozen W).
pub(crate) struct HeadOp {
    pub(crate) b: usize,
    pub(crate) k: usize,
    pub(crate) m: usize,
    pub(crate) adam: Option<HeadStep>,
}

/// Column blocks `[c0, c1)` of a width-`m` weight.
pub(crate) fn blocks(m: usize) -> Vec<(usize, usize)> {
    (0..m)
        .step_by(HEAD_COLS)
        .map(|c| (c, (c + HEAD_COLS).min(m)))
        .collect()
}

impl HeadOp {
    /// ∂L/∂h = g·Wᵀ `(b, k)` from `g` `(b, m)`: parts of the column blocks, summed.
    fn input_grad(&self, weight: &Tensor, g: &Tensor) -> Result<Vec<f32>> {
        let (b, k, m) = (self.b, self.k, self.m);
        let bl = blocks(m);
        let parts = (2 * rayon::current_num_threads().max(1))
            .min(bl.len())
            .max(1);
        let per = bl.len().div_ceil(parts);
        let mut partial = vec![0.0f32; parts * b * k];
        {
            let (ws, wl) = weight.storage_and_layout();
            let (gs, gl) = g.storage_and_layout();
            let w = cpu_f32(&ws, wl, "head weight")?;
            let gv = cpu_f32(&gs, gl, "head output gradient")?;
            partial
                .par_chunks_mut(b * k)
                .enumerate()
                .for_each(|(q, dst)| {
                    for &(c0, c1) in bl.iter().skip(q * per).take(per) {
                        // SAFETY: g columns c0..c1 (row stride m), W columns c0..c1 read
                        // as (cols × k) with strides (1, m), dst b×k; in bounds.
                        unsafe {
                            matmul(
                                b,
                                k,
                                c1 - c0,
                                dst.as_mut_ptr(),
                                k,
                                true,
                                gv.as_ptr().add(c0),
                                m,
                                1,
                                w.as_ptr().add(c0),
                                1,
                                m,
                            )
                        };
                    }
                });
        }
        let mut gh = vec![0.0f32; b * k];
        for p in partial.chunks_exact(b * k) {
            simd::add(&mut gh, p);
        }
        Ok(gh)
    }

    /// ∂L/∂W = hᵀ·g `(k, m)` from `h` `(b, k)` and `g` `(b, m)`, by column blocks.
    fn weight_grad(&self, h: &Tensor, g: &Tensor) -> Result<Vec<f32>> {
        let (b, k, m) = (self.b, self.k, self.m);
        let bl = blocks(m);
        let mut gw = vec![0.0f32; k * m];
        {
            let (hs, hl) = h.storage_and_layout();
            let (gs, gl) = g.storage_and_layout();
            let hv = cpu_f32(&hs, hl, "head input")?;
            let gv = cpu_f32(&gs, gl, "head output gradient")?;
            let gw_p = SendPtr(gw.as_mut_ptr());
            bl.par_iter().for_each(|&(c0, c1)| {
                // SAFETY: gw columns c0..c1 (row stride m) are this task's alone; hᵀ is
                // (k × b) with strides (1, k); g columns c0..c1 (row stride m).
                unsafe {
                    matmul(
                        k,
                        c1 - c0,
                        b,
                        gw_p.ptr().add(c0),
                        m,
                        false,
                        hv.as_ptr(),
                        1,
                        k,
                        gv.as_ptr().add(c0),
                        m,
                        1,
                    )
                };
            });
        }
        Ok(gw)
    }
}

impl candle_core::CustomOp2 for HeadOp {
    fn name(&self) -> &'static str {
        "nf-core-fused-head"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(hv), CpuStorage::F32(wv)) = (s1, s2) else {
            candle_core::bail!("head layer: input and weight must be f32");
        };
        let h = cpu_slice(hv, l1, "head input")?;
        let w = cpu_slice(wv, l2, "head weight")?;
        let (b, k, m) = (self.b, self.k, self.m);
        let mut out = vec![0.0f32; b * m];
        let out_p = SendPtr(out.as_mut_ptr());
        blocks(m).into_par_iter().for_each(|(c0, c1)| {
            // SAFETY: h (b×k), W columns c0..c1 (row stride m) and out columns c0..c1 are in
            // bounds; each task writes its own columns.
            unsafe {
                matmul(
                    b,
                    c1 - c0,
                    k,
                    out_p.ptr().add(c0),
                    m,
                    false,
                    h.as_ptr(),
                    k,
                    1,
                    w.as_ptr().add(c0),
                    m,
                    1,
                )
            };
        });
        Ok((CpuStorage::F32(out), Shape::from((b, m))))
    }

    fn bwd(
        &self,
        h: &Tensor,
        weight: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (b, k, m) = (self.b, self.k, self.m);
        let g = grad_res.contiguous()?;
        // ∂L/∂h before W changes.
        let gh = if h.track_op() {
            let gh = self.input_grad(weight, &g)?;
            Some(Tensor::from_vec(gh, (b, k), h.device())?)
        } else {
            None
        };
        if let Some(step) = &self.adam {
            // ∂L/∂W fused with Adam, in place: no gradient for W.
            step.apply(weight, h, &g, (b, k, m))?;
            return Ok((gh, None));
        }
        // Plain linear: ∂L/∂W = hᵀ·g only for a W that tracks gradients.
        if !weight.track_op() {
            return Ok((gh, None));
        }
        let gw = self.weight_grad(h, &g)?;
        Ok((gh, Some(Tensor::from_vec(gw, (k, m), weight.device())?)))
    }
}

/// y = x·W for `x` `(B, K)` and `w` `(K, M)` → `(B, M)` as one op whose backward computes
/// only the gradients that are needed (see the module docs). Non-`f32` or non-CPU operands
/// run `x.matmul(w)` ([`super::Kernels::linear`] chooses per call).
pub fn linear(x: &Tensor, w: &Tensor) -> Result<Tensor> {
    let (b, k) = x.dims2()?;
    let (kw, m) = w.dims2()?;
    if kw != k {
        candle_core::bail!("linear: input {:?} for weight {:?}", x.shape(), w.shape());
    }
    let fusable = x.dtype() == DType::F32
        && w.dtype() == DType::F32
        && x.device().is_cpu()
        && w.device().is_cpu();
    if !fusable || b == 0 || m == 0 || k == 0 {
        return x.matmul(w);
    }
    x.contiguous()?.apply_op2(
        &w.contiguous()?,
        HeadOp {
            b,
            k,
            m,
            adam: None,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::tests::rel_err;
    use crate::hypernet::{HyperNetworkConfig, hypernetwork};
    use crate::init::seeded_var_builder;
    use candle_core::{Device, Var};
    use candle_nn::VarMap;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `linear` against `matmul`: values to 1e-5, gradients to 1e-4 (relative), with M over
    /// several column blocks; a detached weight gets no gradient, a detached input none.
    #[test]
    fn linear_matches_matmul_and_skips_frozen_operands() -> Result<()> {
        use crate::fused::tests::rand_t;
        let mut rng = ChaCha8Rng::seed_from_u64(61);
        for (b, k, m) in [
            (16usize, 256usize, 2 * HEAD_COLS + 77),
            (3, 5, 7),
            (32, 64, 1),
        ] {
            let x = Var::from_tensor(&rand_t(&mut rng, &[b, k], 1.0)?)?;
            let w = Var::from_tensor(&rand_t(&mut rng, &[k, m], 1.0)?)?;
            let probe = rand_t(&mut rng, &[b, m], 1.0)?;
            let yf = linear(x.as_tensor(), w.as_tensor())?;
            let yp = x.as_tensor().matmul(w.as_tensor())?;
            assert!(rel_err(&yf, &yp)? < 1e-5, "values b={b} k={k} m={m}");
            let gf = (&yf * &probe)?.sum_all()?.backward()?;
            let gp = (&yp * &probe)?.sum_all()?.backward()?;
            for v in [&x, &w] {
                let e = rel_err(
                    gf.get(v.as_tensor()).expect("fused"),
                    gp.get(v.as_tensor()).expect("plain"),
                )?;
                assert!(e < 1e-4, "grad {:?} b={b} k={k} m={m}: {e}", v.shape());
            }
            // Frozen weight: only the input gradient, equal to the plain one.
            let wd = w.as_tensor().detach();
            let g = (linear(x.as_tensor(), &wd)? * &probe)?
                .sum_all()?
                .backward()?;
            assert!(g.get(&wd).is_none());
            let e = rel_err(
                g.get(x.as_tensor()).expect("input grad"),
                gp.get(x.as_tensor()).expect("plain"),
            )?;
            assert!(e < 1e-4);
            // Frozen input: only the weight gradient.
            let xd = x.as_tensor().detach();
            let g = (linear(&xd, w.as_tensor())? * &probe)?
                .sum_all()?
                .backward()?;
            assert!(g.get(&xd).is_none());
            let e = rel_err(
                g.get(w.as_tensor()).expect("weight grad"),
                gp.get(w.as_tensor()).expect("plain"),
            )?;
            assert!(e < 1e-4);
        }
        assert!(
            linear(
                &rand_t(&mut rng, &[2, 3], 1.0)?,
                &rand_t(&mut rng, &[4, 3], 1.0)?
            )
            .is_err()
        );
        Ok(())
    }

    /// `HyperNetwork::forward` (fused last layers) against `forward_plain`, f32: generated
    /// values to 1e-5 and gradients w.r.t. every hypernetwork variable and the codes to 1e-4.
    #[test]
    fn hypernetwork_forward_matches_forward_plain() -> Result<()> {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, &mut ChaCha8Rng::seed_from_u64(62), DType::F32, &dev);
        let cfg = HyperNetworkConfig {
            latent_dim: 6,
            hidden: vec![16, 16],
        };
        let h = hypernetwork(&cfg, &[(3, 400), (400, 2)], vb)?;
        let mut rng = ChaCha8Rng::seed_from_u64(63);
        let z =
            Var::from_tensor(&crate::testing::randn(&mut rng, (4, 6), 1.0)?.to_dtype(DType::F32)?)?;
        let pf = h.forward(z.as_tensor())?;
        let pp = h.forward_plain(z.as_tensor())?;
        let (tf, tp) = (pf.tensors(), pp.tensors());
        let mut lf = Tensor::zeros((), DType::F32, &dev)?;
        let mut lp = Tensor::zeros((), DType::F32, &dev)?;
        for (a, b) in tf.iter().zip(&tp) {
            assert_eq!(a.dims(), b.dims());
            assert!(rel_err(a, b)? < 1e-5);
            let probe = crate::fused::tests::rand_t(&mut rng, a.dims(), 1.0)?;
            lf = (lf + (a * &probe)?.sum_all()?)?;
            lp = (lp + (b * &probe)?.sum_all()?)?;
        }
        let (gf, gp) = (lf.backward()?, lp.backward()?);
        let mut vars = h.vars()?;
        vars.push(z.clone());
        for v in &vars {
            let e = rel_err(
                gf.get(v.as_tensor()).expect("fused"),
                gp.get(v.as_tensor()).expect("plain"),
            )?;
            assert!(e < 1e-4, "{:?}: {e}", v.shape());
        }
        Ok(())
    }
}
