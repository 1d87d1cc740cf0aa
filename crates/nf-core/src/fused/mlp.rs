//! The whole ReLU MLP (all layers, shared or generated per-instance weights) as one candle op
//! with its own backward, for `f32` CPU tensors.
//!
//! [`fused_mlp`] computes exactly what [`crate::mlp_forward`] computes (y = x·W + b per layer,
//! ReLU on all but the last), but in one [`candle_core::CustomOp2`] over the points and one
//! packed parameter tensor `(B, P)` (per instance: W₀ row-major, b₀, W₁, b₁, …). The forward
//! splits the rows of every instance into chunks ([`CHUNK_ROWS`] rows by default,
//! [`fused_mlp_chunked`] or [`crate::fused::Kernels::chunk_rows`] for another size) and runs
//! all layers of a chunk on one thread (rayon over (instance, chunk)), so a chunk's
//! activations stay in that thread's L2 between layers; matmuls go straight to the `gemm`
//! crate (single-threaded per call; AVX-512 micro-kernels chosen at run time with its
//! `x86-v4` feature). The hidden activations h = ReLU(z) are kept for the backward, which
//! walks the chunks again:
//! dW_l += h_{l−1}ᵀ·dz_l, db_l += Σ_rows dz_l, dh_{l−1} = dz_l·W_lᵀ, dz_{l−1} = dh_{l−1} ⊙ [h_{l−1} > 0].
//! Instances are split into contiguous row parts so that both cores have work even for B = 1
//! (shared weights) or B = 3; each part accumulates its own weight gradient and the parts are
//! summed at the end.
//!
//! Numerics: the same products in a different summation order, so results agree with the
//! plain-ops path to f32 rounding (the tests use 1e-4 relative to the largest magnitude).
//! One deliberate difference: the ReLU derivative at exactly z = 0 is 0 here (only h = ReLU(z)
//! is stored) and 1 in candle's `relu` backward; z = 0 exactly has measure zero for real data.

use std::cell::RefCell;
use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu::{SendPtr, cpu_f32, cpu_slice, matmul, simd};
use crate::mlp::{MlpParams, mlp_forward};

/// Default rows of one instance processed together by one thread (activations of a
/// 256-wide layer: 256 KiB per layer and chunk); see [`fused_mlp_chunked`].
pub const CHUNK_ROWS: usize = 256;

/// Layer geometry of a packed MLP.
#[derive(Debug, Clone)]
struct Geometry {
    /// `(in, out)` per layer.
    layers: Vec<(usize, usize)>,
    /// Offset of W_l inside one instance's packed vector.
    w_off: Vec<usize>,
    /// Offset of b_l inside one instance's packed vector.
    b_off: Vec<usize>,
    /// Packed numbers per instance.
    p: usize,
    /// Instances.
    b: usize,
    /// Rows (points) per instance.
    n: usize,
    /// Rows per chunk (forward and backward of one chunk on one thread).
    chunk: usize,
}

impl Geometry {
    fn new(layers: Vec<(usize, usize)>, b: usize, n: usize, chunk: usize) -> Self {
        let (mut w_off, mut b_off, mut p) = (vec![], vec![], 0);
        for &(i, o) in &layers {
            w_off.push(p);
            p += i * o;
            b_off.push(p);
            p += o;
        }
        Self {
            layers,
            w_off,
            b_off,
            p,
            b,
            n,
            chunk: chunk.max(1),
        }
    }

    fn n_layers(&self) -> usize {
        self.layers.len()
    }

    fn in_dim(&self) -> usize {
        self.layers[0].0
    }

    fn out_dim(&self) -> usize {
        self.layers[self.n_layers() - 1].1
    }

    /// Offsets of the stored hidden activations h_l `(B, N, out_l)`, l < L − 1, and the total.
    fn act_offsets(&self) -> (Vec<usize>, usize) {
        let mut off = vec![];
        let mut total = 0;
        for &(_, o) in &self.layers[..self.n_layers() - 1] {
            off.push(total);
            total += self.b * self.n * o;
        }
        (off, total)
    }

    fn max_hidden(&self) -> usize {
        self.layers[..self.n_layers() - 1]
            .iter()
            .map(|l| l.1)
            .max()
            .unwrap_or(0)
    }

    /// (instance, first row, end row) chunks.
    fn chunks(&self) -> Vec<(usize, usize, usize)> {
        (0..self.b)
            .flat_map(|bi| {
                (0..self.n)
                    .step_by(self.chunk)
                    .map(move |r| (bi, r, (r + self.chunk).min(self.n)))
            })
            .collect()
    }

    /// Row parts per instance for the backward: enough tasks for every thread.
    fn parts_per_instance(&self) -> usize {
        let threads = rayon::current_num_threads().max(1);
        let want = (2 * threads).div_ceil(self.b.max(1));
        want.clamp(1, self.n.div_ceil(self.chunk).max(1))
    }
}

thread_local! {
    /// Per-thread scratch for the backward (two chunk × width buffers), reused across calls.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Recycled activation buffers: a step's buffer comes back when its graph is dropped, so the
/// next forward does not page-fault tens of MB in.
static ACT_POOL: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// Buffers kept in [`ACT_POOL`] at most.
const ACT_POOL_MAX: usize = 8;

fn take_buffer(len: usize) -> Vec<f32> {
    let mut v = ACT_POOL
        .lock()
        .ok()
        .and_then(|mut p| {
            let i = p
                .iter()
                .enumerate()
                .filter(|(_, b)| b.capacity() >= len)
                .min_by_key(|(_, b)| b.capacity())
                .map(|(i, _)| i)?;
            Some(p.swap_remove(i))
        })
        .unwrap_or_default();
    // Every element is written by the forward before it is read.
    v.resize(len, 0.0);
    v
}

fn give_buffer(v: Vec<f32>) {
    if let Ok(mut p) = ACT_POOL.lock()
        && p.len() < ACT_POOL_MAX
    {
        p.push(v);
    }
}

/// Forward over all chunks; writes `out` `(B, N, out)` and the hidden activations `acts`.
fn forward_kernel(g: &Geometry, x: &[f32], packed: &[f32], out: &mut [f32], acts: &mut [f32]) {
    let (act_off, _) = g.act_offsets();
    let (out_p, act_p) = (SendPtr(out.as_mut_ptr()), SendPtr(acts.as_mut_ptr()));
    let nl = g.n_layers();
    g.chunks().into_par_iter().for_each(|(bi, r0, r1)| {
        let (out_p, act_p) = (out_p, act_p);
        let rows = r1 - r0;
        let pk = &packed[bi * g.p..(bi + 1) * g.p];
        let row0 = bi * g.n + r0;
        for l in 0..nl {
            let (i, o) = g.layers[l];
            let inp: *const f32 = if l == 0 {
                x[row0 * i..].as_ptr()
            } else {
                // SAFETY: inside `acts` (layer l − 1 block, rows of this chunk).
                unsafe { act_p.0.add(act_off[l - 1] + row0 * i) }
            };
            // SAFETY: this chunk's rows of layer l's output; no other task writes them.
            let dst: *mut f32 = unsafe {
                if l + 1 < nl {
                    act_p.0.add(act_off[l] + row0 * o)
                } else {
                    out_p.0.add(row0 * o)
                }
            };
            // SAFETY: dst covers rows·o floats (see above).
            let dst_s = unsafe { std::slice::from_raw_parts_mut(dst, rows * o) };
            let bias = &pk[g.b_off[l]..g.b_off[l] + o];
            for r in dst_s.chunks_exact_mut(o) {
                r.copy_from_slice(bias);
            }
            let w = pk[g.w_off[l]..].as_ptr();
            // SAFETY: inp (rows×i), w (i×o) and dst (rows×o) are in bounds and disjoint.
            unsafe { matmul(rows, o, i, dst, o, true, inp, i, 1, w, o, 1) };
            if l + 1 < nl {
                simd::relu(dst_s);
            }
        }
    });
}

/// Backward: gradients w.r.t. the points `gx` `(B, N, in)` and, when `gp` is given, the
/// packed parameters `gp` `(B, P)` from the output gradient `gout` `(B, N, out)`. Without
/// `gp` (parameters that track no gradient, e.g. a frozen template) the weight products are
/// skipped, a third of the backward's work.
fn backward_kernel(
    g: &Geometry,
    x: &[f32],
    packed: &[f32],
    acts: &[f32],
    gout: &[f32],
    gx: &mut [f32],
    gp: Option<&mut [f32]>,
) {
    let want_p = gp.is_some();
    let gp = gp.unwrap_or_default();
    let (act_off, _) = g.act_offsets();
    let parts = g.parts_per_instance();
    let (chunk, n_chunks) = (g.chunk, g.n.div_ceil(g.chunk));
    let chunks_per_part = n_chunks.div_ceil(parts);
    // One gradient accumulator per (instance, part) when parts > 1; else gp directly.
    let mut accs = if parts > 1 && want_p {
        vec![0.0f32; g.b * parts * g.p]
    } else {
        vec![]
    };
    gp.fill(0.0);
    let acc_p = SendPtr(if parts > 1 && want_p {
        accs.as_mut_ptr()
    } else {
        gp.as_mut_ptr()
    });
    let gx_p = SendPtr(gx.as_mut_ptr());
    let nl = g.n_layers();
    let width = g.max_hidden().max(1);
    let tasks: Vec<(usize, usize)> = (0..g.b)
        .flat_map(|bi| (0..parts).map(move |q| (bi, q)))
        .collect();
    tasks.into_par_iter().for_each(|(bi, q)| {
        let (acc_p, gx_p) = (acc_p, gx_p);
        let slot = if parts > 1 { bi * parts + q } else { bi };
        // SAFETY: each (instance, part) owns its accumulator slot of P floats (none, and
        // never touched, without parameter gradients).
        let acc: &mut [f32] = if want_p {
            unsafe { std::slice::from_raw_parts_mut(acc_p.0.add(slot * g.p), g.p) }
        } else {
            &mut []
        };
        let pk = &packed[bi * g.p..(bi + 1) * g.p];
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            if s.len() < 2 * chunk * width {
                s.resize(2 * chunk * width, 0.0);
            }
            let (sa, sb) = s.split_at_mut(chunk * width);
            let bufs = [sa, sb];
            let c0 = q * chunks_per_part;
            let c1 = ((q + 1) * chunks_per_part).min(n_chunks);
            for c in c0..c1 {
                let r0 = c * chunk;
                let rows = (r0 + chunk).min(g.n) - r0;
                let row0 = bi * g.n + r0;
                let o_last = g.out_dim();
                // dz of the current layer: first the output gradient, then a scratch buffer.
                let mut dz: *const f32 = gout[row0 * o_last..].as_ptr();
                let mut cur = 0usize;
                for l in (0..nl).rev() {
                    let (i, o) = g.layers[l];
                    let inp: &[f32] = if l == 0 {
                        &x[row0 * i..(row0 + rows) * i]
                    } else {
                        &acts[act_off[l - 1] + row0 * i..act_off[l - 1] + (row0 + rows) * i]
                    };
                    if want_p {
                        // dW_l += inpᵀ · dz  (i×rows · rows×o).
                        // SAFETY: acc has P floats; inp rows×i; dz rows×o; no aliasing.
                        unsafe {
                            matmul(
                                i,
                                o,
                                rows,
                                acc[g.w_off[l]..].as_mut_ptr(),
                                o,
                                true,
                                inp.as_ptr(),
                                1,
                                i,
                                dz,
                                o,
                                1,
                            )
                        };
                        // SAFETY: dz covers rows·o floats.
                        let dz_s = unsafe { std::slice::from_raw_parts(dz, rows * o) };
                        simd::colsum(&mut acc[g.b_off[l]..g.b_off[l] + o], dz_s);
                    }
                    // d(in) = dz · W_lᵀ  (rows×o · o×i).
                    let din: *mut f32 = if l == 0 {
                        // SAFETY: this chunk's rows of gx; disjoint across tasks.
                        unsafe { gx_p.0.add(row0 * i) }
                    } else {
                        bufs[1 - cur].as_mut_ptr()
                    };
                    let w = pk[g.w_off[l]..].as_ptr();
                    // SAFETY: din rows×i (scratch holds chunk·width ≥ rows·i), dz, w in bounds.
                    unsafe { matmul(rows, i, o, din, i, false, dz, o, 1, w, 1, o) };
                    if l > 0 {
                        let din_s = &mut bufs[1 - cur][..rows * i];
                        simd::mask(din_s, inp);
                        cur = 1 - cur;
                        dz = bufs[cur].as_ptr();
                    }
                }
            }
        });
    });
    if parts > 1 && want_p {
        let accs = &accs;
        gp.par_chunks_mut(g.p).enumerate().for_each(|(bi, dst)| {
            for q in 0..parts {
                let src = &accs[(bi * parts + q) * g.p..(bi * parts + q + 1) * g.p];
                simd::add(dst, src);
            }
        });
    }
}

/// The fused MLP op over (points `(B, N, in)`, packed parameters `(B, P)`).
struct FusedMlpOp {
    geometry: Geometry,
    /// Whether the packed parameters track a gradient (else the backward skips theirs).
    param_grad: bool,
    /// Hidden activations of the last forward, for the backward.
    saved: Mutex<Option<Arc<Vec<f32>>>>,
}

impl Drop for FusedMlpOp {
    fn drop(&mut self) {
        let saved = self.saved.get_mut().ok().and_then(|s| s.take());
        if let Some(v) = saved.and_then(|a| Arc::try_unwrap(a).ok()) {
            give_buffer(v);
        }
    }
}

impl candle_core::CustomOp2 for FusedMlpOp {
    fn name(&self) -> &'static str {
        "nf-core-fused-mlp"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = &self.geometry;
        let (CpuStorage::F32(xv), CpuStorage::F32(pv)) = (s1, s2) else {
            candle_core::bail!("fused mlp: points and parameters must be f32");
        };
        let x = cpu_slice(xv, l1, "points")?;
        let packed = cpu_slice(pv, l2, "packed parameters")?;
        let mut out = vec![0.0f32; g.b * g.n * g.out_dim()];
        let (_, n_act) = g.act_offsets();
        let mut acts = take_buffer(n_act);
        forward_kernel(g, x, packed, &mut out, &mut acts);
        if let Ok(mut s) = self.saved.lock() {
            *s = Some(Arc::new(acts));
        }
        Ok((CpuStorage::F32(out), Shape::from((g.b, g.n, g.out_dim()))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        packed: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g = &self.geometry;
        let acts = match self.saved.lock() {
            Ok(s) => s.clone(),
            Err(_) => None,
        };
        let Some(acts) = acts else {
            candle_core::bail!("fused mlp: backward without a forward's saved activations");
        };
        let grad = grad_res.contiguous()?;
        let mut gx = vec![0.0f32; g.b * g.n * g.in_dim()];
        let mut gp = if self.param_grad {
            vec![0.0f32; g.b * g.p]
        } else {
            Vec::new()
        };
        {
            let (xs, xl) = x.storage_and_layout();
            let (ps, pl) = packed.storage_and_layout();
            let (gs, gl) = grad.storage_and_layout();
            let xv = cpu_f32(&xs, xl, "points")?;
            let pv = cpu_f32(&ps, pl, "packed parameters")?;
            let gv = cpu_f32(&gs, gl, "output gradient")?;
            let gp = self.param_grad.then_some(gp.as_mut_slice());
            backward_kernel(g, xv, pv, &acts, gv, &mut gx, gp);
        }
        let dev = x.device();
        let gp = if self.param_grad {
            Some(Tensor::from_vec(gp, (g.b, g.p), dev)?)
        } else {
            None
        };
        Ok((Some(Tensor::from_vec(gx, (g.b, g.n, g.in_dim()), dev)?), gp))
    }
}

/// The MLP of [`crate::mlp_forward`] as one fused op (see the module docs).
///
/// Shared params (weights `(in, out)`): `x` `(..., in)` → `(..., out)`; generated params
/// (weights `(B, in, out)`, biases `(B, out)`): `x` `(B, N, in)` → `(B, N, out)`.
/// Differentiable w.r.t. `x` and every weight and bias. Non-`f32` or non-CPU inputs run the
/// plain [`crate::mlp_forward`].
pub fn fused_mlp(params: &MlpParams, x: &Tensor) -> Result<Tensor> {
    fused_mlp_chunked(params, x, CHUNK_ROWS)
}

/// [`fused_mlp`] with `chunk` rows of an instance per chunk (a tuning knob: results differ
/// only by `f32` summation order; 0 counts as 1). Shapes as [`fused_mlp`].
pub fn fused_mlp_chunked(params: &MlpParams, x: &Tensor, chunk: usize) -> Result<Tensor> {
    let batch = params.batch()?;
    if params.layers.is_empty() {
        candle_core::bail!("fused mlp: no layers");
    }
    let all_f32 = x.dtype() == DType::F32
        && params
            .layers
            .iter()
            .all(|l| l.weight.dtype() == DType::F32 && l.bias.dtype() == DType::F32);
    if !all_f32 || !x.device().is_cpu() {
        return mlp_forward(params, x);
    }
    let dims = params.layer_dims();
    let in_dim = dims[0].0;
    let out_dim = dims[dims.len() - 1].1;
    if x.dim(candle_core::D::Minus1)? != in_dim {
        candle_core::bail!(
            "fused mlp expects input width {in_dim}, got shape {:?}",
            x.shape()
        );
    }
    let (b, n, x3, out_shape) = match batch {
        Some(b) => {
            let (bx, n, _) = x.dims3()?;
            if bx != b {
                candle_core::bail!("fused mlp: {b} weight sets for {bx} point sets");
            }
            (b, n, x.clone(), vec![b, n, out_dim])
        }
        None => {
            let lead = &x.dims()[..x.rank() - 1];
            let n: usize = lead.iter().product();
            let mut shape = lead.to_vec();
            shape.push(out_dim);
            (1, n, x.reshape((1, n, in_dim))?, shape)
        }
    };
    let mut pieces = Vec::with_capacity(2 * dims.len());
    for l in &params.layers {
        let (wi, wo) = {
            let d = l.weight.dims();
            (d[d.len() - 2], d[d.len() - 1])
        };
        pieces.push(l.weight.reshape((b, wi * wo))?);
        pieces.push(l.bias.reshape((b, wo))?);
    }
    let packed = Tensor::cat(&pieces, 1)?.contiguous()?;
    let geometry = Geometry::new(dims, b, n, chunk);
    if n == 0 {
        return Tensor::zeros(out_shape, DType::F32, x.device());
    }
    let op = FusedMlpOp {
        geometry,
        param_grad: packed.track_op(),
        saved: Mutex::new(None),
    };
    x3.contiguous()?.apply_op2(&packed, op)?.reshape(out_shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::tests::{rand_t, rel_err};
    use crate::mlp::Layer;
    use candle_core::Var;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Random params as Vars, weights `(lead…, in, out)` and biases `(lead…, out)`; `dims` =
    /// [in, hidden…, out].
    fn random_params(
        rng: &mut ChaCha8Rng,
        lead: &[usize],
        dims: &[usize],
    ) -> Result<(MlpParams, Vec<Var>)> {
        let mut vars = vec![];
        let mut layers = vec![];
        for w in dims.windows(2) {
            let s = 1.5 / (w[0] as f32).sqrt();
            let wv = Var::from_tensor(&rand_t(rng, &[lead, &[w[0], w[1]]].concat(), s)?)?;
            let bv = Var::from_tensor(&rand_t(rng, &[lead, &[w[1]]].concat(), 0.3)?)?;
            layers.push(Layer {
                weight: wv.as_tensor().clone(),
                bias: bv.as_tensor().clone(),
            });
            vars.push(wv);
            vars.push(bv);
        }
        Ok((MlpParams { layers }, vars))
    }

    /// Generated params (B, in, out) as Vars; `dims` = [in, hidden…, out].
    fn generated(rng: &mut ChaCha8Rng, b: usize, dims: &[usize]) -> Result<(MlpParams, Vec<Var>)> {
        random_params(rng, &[b], dims)
    }

    /// Shared params (in, out) as Vars; `dims` = [in, hidden…, out].
    fn shared_params(rng: &mut ChaCha8Rng, dims: &[usize]) -> Result<(MlpParams, Vec<Var>)> {
        random_params(rng, &[], dims)
    }

    /// Fused vs plain: outputs and gradients of Σ probe·f w.r.t. every weight, bias and x.
    fn check(b: usize, n: usize, dims: &[usize], shared: bool, seed: u64) -> Result<()> {
        check_chunked(b, n, dims, shared, seed, CHUNK_ROWS)
    }

    #[test]
    fn frozen_parameters_leave_the_input_gradient_unchanged() -> Result<()> {
        // Shared (several parts per instance) and generated parameters: detached copies of the
        // parameters (whose weight products the backward skips) give the same x gradient as
        // the Vars, bit for bit.
        for (shared, b, n) in [(true, 1, 1300), (false, 3, 70)] {
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let dims = [3, 16, 16, 2];
            let (params, vars) = if shared {
                shared_params(&mut rng, &dims)?
            } else {
                generated(&mut rng, b, &dims)?
            };
            let frozen = MlpParams {
                layers: params
                    .layers
                    .iter()
                    .map(|l| Layer {
                        weight: l.weight.detach(),
                        bias: l.bias.detach(),
                    })
                    .collect(),
            };
            let shape = if shared { vec![n, 3] } else { vec![b, n, 3] };
            let x = Var::from_tensor(&rand_t(&mut rng, &shape, 1.0)?)?;
            let loss = |p: &MlpParams| -> Result<_> {
                fused_mlp(p, x.as_tensor())?.sqr()?.sum_all()?.backward()
            };
            let (g_var, g_frozen) = (loss(&params)?, loss(&frozen)?);
            let gx_var = g_var
                .get(x.as_tensor())
                .expect("x gradient")
                .flatten_all()?;
            let gx_frozen = g_frozen
                .get(x.as_tensor())
                .expect("x gradient")
                .flatten_all()?;
            assert_eq!(gx_var.to_vec1::<f32>()?, gx_frozen.to_vec1::<f32>()?);
            for v in &vars {
                assert!(g_var.get(v.as_tensor()).is_some());
            }
        }
        Ok(())
    }

    fn check_chunked(
        b: usize,
        n: usize,
        dims: &[usize],
        shared: bool,
        seed: u64,
        chunk: usize,
    ) -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (params, vars) = if shared {
            shared_params(&mut rng, dims)?
        } else {
            generated(&mut rng, b, dims)?
        };
        let out = *dims.last().unwrap_or(&1);
        let (x_shape, y_shape) = if shared {
            (vec![n, dims[0]], vec![n, out])
        } else {
            (vec![b, n, dims[0]], vec![b, n, out])
        };
        let x = Var::from_tensor(&rand_t(&mut rng, &x_shape, 1.0)?)?;
        let probe = rand_t(&mut rng, &y_shape, 1.0)?;
        let f_plain = mlp_forward(&params, x.as_tensor())?;
        let f_fused = fused_mlp_chunked(&params, x.as_tensor(), chunk)?;
        assert_eq!(f_fused.dims(), f_plain.dims());
        let e = rel_err(&f_fused, &f_plain)?;
        assert!(
            e < 1e-5,
            "forward rel err {e} (b={b}, n={n}, dims={dims:?})"
        );
        let g_plain = (f_plain * &probe)?.sum_all()?.backward()?;
        let g_fused = (f_fused * &probe)?.sum_all()?.backward()?;
        let mut all = vars.clone();
        all.push(x.clone());
        for (k, v) in all.iter().enumerate() {
            let a = g_fused.get(v.as_tensor()).expect("fused gradient present");
            let p = g_plain.get(v.as_tensor()).expect("plain gradient present");
            let e = rel_err(a, p)?;
            assert!(
                e < 1e-4,
                "gradient {k} rel err {e} (b={b}, n={n}, dims={dims:?})"
            );
        }
        Ok(())
    }

    #[test]
    fn generated_weights_match_plain_ops_on_odd_sizes() -> Result<()> {
        // N not a multiple of the chunk, in = 3, out = 1, B = 1 and 3 (row parts) and 5.
        check(3, 2 * CHUNK_ROWS + 37, &[3, 16, 24, 1], false, 1)?;
        check(1, 300, &[33, 32, 32, 2], false, 2)?;
        check(5, 7, &[1, 8, 6], false, 3)?;
        Ok(())
    }

    #[test]
    fn other_chunk_sizes_match_plain_ops() -> Result<()> {
        check_chunked(3, 1100, &[3, 16, 24, 1], false, 9, 512)?;
        check_chunked(1, 1100, &[3, 32, 32, 1], true, 10, 512)?;
        check_chunked(2, 301, &[5, 8, 2], false, 11, 100)?;
        Ok(())
    }

    #[test]
    fn shared_weights_match_plain_ops() -> Result<()> {
        check(1, 3 * CHUNK_ROWS + 1, &[3, 32, 32, 1], true, 4)?;
        // A single linear layer (no hidden activations).
        check(1, 10, &[4, 3], true, 5)?;
        Ok(())
    }

    #[test]
    fn bad_inputs_are_errors() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (params, _) = generated(&mut rng, 2, &[3, 4, 1])?;
        let x = rand_t(&mut rng, &[2, 5, 4], 1.0)?;
        assert!(fused_mlp(&params, &x).is_err());
        let x = rand_t(&mut rng, &[3, 5, 3], 1.0)?;
        assert!(fused_mlp(&params, &x).is_err());
        Ok(())
    }
}
