//! Fused CPU kernels for the hot paths: the whole ReLU MLP (all layers, shared or generated
//! per-instance weights) as one candle op with its own backward, and Adam over flat `f32`
//! buffers updated in place; and, each one candle op with forward and backward, the
//! positional encoding with its mask ([`positional_encoding`]), the losses ([`mse`],
//! [`clamped_l1`], [`Loss`]) and the per-instance pose-and-scale map of points
//! ([`pose_transform`]). Every kernel is tested against the plain candle composition it
//! replaces (values and gradients).
//!
//! [`fused_mlp`] computes exactly what [`crate::mlp_forward`] computes (y = x·W + b per layer,
//! ReLU on all but the last), but in one [`candle_core::CustomOp2`] over the points and one
//! packed parameter tensor `(B, P)` (per instance: W₀ row-major, b₀, W₁, b₁, …). The forward
//! splits the rows of every instance into chunks of [`chunk_rows`] rows (default
//! [`CHUNK_ROWS`]) and runs all layers of a
//! chunk on one thread (rayon over (instance, chunk)), so a chunk's activations stay in that
//! thread's L2 between layers; matmuls go straight to the `gemm` crate (single-threaded per
//! call; AVX-512 micro-kernels chosen at run time with its `x86-v4` feature). The hidden
//! activations h = ReLU(z) are kept for the backward, which walks the chunks again:
//! dW_l += h_{l−1}ᵀ·dz_l, db_l += Σ_rows dz_l, dh_{l−1} = dz_l·W_lᵀ, dz_{l−1} = dh_{l−1} ⊙ [h_{l−1} > 0].
//! Instances are split into contiguous row parts so that both cores have work even for B = 1
//! (shared weights) or B = 3; each part accumulates its own weight gradient and the parts are
//! summed at the end.
//!
//! Numerics: the same products in a different summation order, so results agree with the
//! plain-ops path to f32 rounding (the tests use 1e-4 relative to the largest magnitude).
//! One deliberate difference: the ReLU derivative at exactly z = 0 is 0 here (only h = ReLU(z)
//! is stored) and 1 in candle's `relu` backward; z = 0 exactly has measure zero for real data.
//!
//! [`FusedAdam`] is [`crate::Adam`] (torch's update, per-variable step counts, L2 weight decay)
//! with the moments in flat `Vec<f32>` and one pass per variable that reads θ, g, m, v and
//! writes θ, m, v in place (rayon over blocks for large variables).
//!
//! Both optimisers export and import their complete state ([`FusedAdam::state`],
//! [`FusedAdam::load_state`], [`HeadAdam::state`], [`HeadAdam::load_state`]) as an
//! [`OptimizerState`]: named `f32` moment tensors plus JSON-serialisable metadata (step
//! counts, shapes, hyper-parameters), so a training run resumed from a checkpoint continues
//! with the same Adam update it would have made without the interruption.
//!
//! Both fall back or refuse cleanly: [`fused_mlp`] runs the plain path for non-`f32` or
//! non-CPU tensors; [`FusedAdam`] errors on them.
//!
//! # Default inside [`crate::Field`]
//!
//! [`crate::Field::forward`] and [`crate::Field::forward_generated`] run [`fused_mlp`] (and so
//! the fused kernel for `f32` CPU tensors) unless the switch [`set_enabled`]`(false)` is
//! thrown, or the process starts with the environment variable `NF_CORE_FUSED=0`; then they
//! run the plain candle ops. [`crate::Field::forward_plain`] /
//! [`crate::Field::forward_generated_plain`] always run the plain ops (for tests and
//! benchmarks that compare both). The forward-mode Jacobian paths
//! ([`crate::Field::forward_with_input_grad`]) are always plain. Because of the ReLU
//! convention above, a fused and a plain field can differ in a gradient only where a hidden
//! pre-activation is exactly 0.

use std::cell::RefCell;
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, Layout, Result, Shape, Storage, Tensor, Var};
use rayon::prelude::*;

use crate::adam::{AdamConfig, ParamGroup};
use crate::mlp::{MlpParams, mlp_forward};

mod encoding;
mod head;
mod loss;
mod pose;

pub use encoding::{ENC_BLOCK_ROWS, positional_encoding};
pub use head::{HEAD_COLS, HeadAdam, linear};
pub use loss::{LOSS_BLOCK, Loss, clamped_l1, mse};
pub use pose::{POSE_BLOCK_ROWS, pose_transform, pose_transform_plain};

/// State of the process-wide switch: 0 not read yet, 1 on, 2 off.
static ENABLED: AtomicU8 = AtomicU8::new(0);

/// Turns the fused kernels inside [`crate::Field`] (and [`mlp`]) on or off for the whole
/// process (default on; `NF_CORE_FUSED=0` in the environment starts it off). Off, they run
/// the plain candle ops. Calls that run concurrently in other threads see the change from
/// their next forward on.
pub fn set_enabled(on: bool) {
    ENABLED.store(if on { 1 } else { 2 }, Ordering::Relaxed);
}

/// Whether the fused kernels are on (see [`set_enabled`]).
pub fn enabled() -> bool {
    match ENABLED.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => {
            let on = std::env::var("NF_CORE_FUSED").map_or(true, |v| v.trim() != "0");
            // Keep a value stored meanwhile by `set_enabled`.
            let _ = ENABLED.compare_exchange(
                0,
                if on { 1 } else { 2 },
                Ordering::Relaxed,
                Ordering::Relaxed,
            );
            ENABLED.load(Ordering::Relaxed) == 1
        }
    }
}

/// The MLP by the switch: [`fused_mlp`] if [`enabled`], else [`crate::mlp_forward`]. Same
/// arguments and shapes as [`crate::mlp_forward`].
pub fn mlp(params: &MlpParams, x: &Tensor) -> Result<Tensor> {
    if enabled() {
        fused_mlp(params, x)
    } else {
        mlp_forward(params, x)
    }
}

/// Default rows of one instance processed together by one thread (activations of a
/// 256-wide layer: 256 KiB per layer and chunk); see [`set_chunk_rows`].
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

/// A raw pointer that may cross threads: every task writes a disjoint region.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: the kernels only write disjoint regions through it (one chunk or part per task).
unsafe impl Send for SendPtr {}
// SAFETY: as above.
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// The pointer (a method, so closures capture the whole `SendPtr`, not its field).
    #[inline(always)]
    fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// dst (m×n, row stride `dst_rs`) = [dst +] lhs·rhs with explicit strides (row, column).
///
/// # Safety
/// The pointers must cover the addressed ranges; dst must not alias lhs or rhs.
#[allow(clippy::too_many_arguments)]
unsafe fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    lhs: *const f32,
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: *const f32,
    rhs_rs: usize,
    rhs_cs: usize,
) {
    // SAFETY: forwarded from the caller's contract; gemm reads lhs/rhs and writes dst only.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs,
            lhs_cs as isize,
            lhs_rs as isize,
            rhs,
            rhs_cs as isize,
            rhs_rs as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

thread_local! {
    /// Per-thread scratch for the backward (two chunk × width buffers), reused across calls.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Element-wise loops, compiled twice: generic, and for AVX-512 chosen at run time (the crate
/// is built for baseline x86-64, where these loops would only get SSE2).
mod simd {
    #[inline(always)]
    fn relu_g(v: &mut [f32]) {
        for x in v {
            *x = if *x > 0.0 { *x } else { 0.0 };
        }
    }

    #[inline(always)]
    fn mask_g(d: &mut [f32], h: &[f32]) {
        for (d, h) in d.iter_mut().zip(h) {
            *d = if *h > 0.0 { *d } else { 0.0 };
        }
    }

    #[inline(always)]
    fn colsum_g(db: &mut [f32], dz: &[f32]) {
        let o = db.len();
        for r in dz.chunks_exact(o) {
            for (d, v) in db.iter_mut().zip(r) {
                *d += v;
            }
        }
    }

    #[inline(always)]
    fn add_g(dst: &mut [f32], src: &[f32]) {
        for (d, s) in dst.iter_mut().zip(src) {
            *d += s;
        }
    }

    /// Whether the CPU has AVX-512F (detected once).
    #[cfg(target_arch = "x86_64")]
    pub(super) fn avx512() -> bool {
        static HAS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *HAS.get_or_init(|| std::arch::is_x86_feature_detected!("avx512f"))
    }

    macro_rules! dispatch {
        ($(#[$doc:meta])* $name:ident, $v4:ident, $generic:ident, ($($arg:ident: $ty:ty),*)) => {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            fn $v4($($arg: $ty),*) {
                $generic($($arg),*)
            }

            $(#[$doc])*
            pub fn $name($($arg: $ty),*) {
                #[cfg(target_arch = "x86_64")]
                if avx512() {
                    // SAFETY: the CPU supports AVX-512F (checked at run time just above).
                    return unsafe { $v4($($arg),*) };
                }
                $generic($($arg),*)
            }
        };
    }

    dispatch!(
        /// v ← max(v, 0).
        relu, relu_v4, relu_g, (v: &mut [f32]));
    dispatch!(
        /// d ← d ⊙ [h > 0].
        mask, mask_v4, mask_g, (d: &mut [f32], h: &[f32]));
    dispatch!(
        /// db += Σ over the rows of dz `(rows, db.len())`.
        colsum, colsum_v4, colsum_g, (db: &mut [f32], dz: &[f32]));
    dispatch!(
        /// dst += src.
        add, add_v4, add_g, (dst: &mut [f32], src: &[f32]));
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

/// Backward: gradients w.r.t. the points `gx` `(B, N, in)` and the packed parameters `gp`
/// `(B, P)` from the output gradient `gout` `(B, N, out)`.
fn backward_kernel(
    g: &Geometry,
    x: &[f32],
    packed: &[f32],
    acts: &[f32],
    gout: &[f32],
    gx: &mut [f32],
    gp: &mut [f32],
) {
    let (act_off, _) = g.act_offsets();
    let parts = g.parts_per_instance();
    let (chunk, n_chunks) = (g.chunk, g.n.div_ceil(g.chunk));
    let chunks_per_part = n_chunks.div_ceil(parts);
    // One gradient accumulator per (instance, part) when parts > 1; else gp directly.
    let mut accs = if parts > 1 {
        vec![0.0f32; g.b * parts * g.p]
    } else {
        vec![]
    };
    gp.fill(0.0);
    let acc_p = SendPtr(if parts > 1 {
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
        // SAFETY: each (instance, part) owns its accumulator slot of P floats.
        let acc = unsafe { std::slice::from_raw_parts_mut(acc_p.0.add(slot * g.p), g.p) };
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
    if parts > 1 {
        let accs = &accs;
        gp.par_chunks_mut(g.p).enumerate().for_each(|(bi, dst)| {
            for q in 0..parts {
                let src = &accs[(bi * parts + q) * g.p..(bi * parts + q + 1) * g.p];
                simd::add(dst, src);
            }
        });
    }
}

/// The contiguous `f32` CPU data of a tensor, or an error naming `what`.
fn cpu_f32<'a>(storage: &'a Storage, layout: &Layout, what: &str) -> Result<&'a [f32]> {
    let Storage::Cpu(CpuStorage::F32(v)) = storage else {
        candle_core::bail!("fused kernel: {what} must be an f32 cpu tensor");
    };
    cpu_slice(v, layout, what)
}

fn cpu_slice<'a>(v: &'a [f32], layout: &Layout, what: &str) -> Result<&'a [f32]> {
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("fused kernel: {what} must be contiguous"),
    }
}

/// The fused MLP op over (points `(B, N, in)`, packed parameters `(B, P)`).
struct FusedMlpOp {
    geometry: Geometry,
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
        let mut gp = vec![0.0f32; g.b * g.p];
        {
            let (xs, xl) = x.storage_and_layout();
            let (ps, pl) = packed.storage_and_layout();
            let (gs, gl) = grad.storage_and_layout();
            let xv = cpu_f32(&xs, xl, "points")?;
            let pv = cpu_f32(&ps, pl, "packed parameters")?;
            let gv = cpu_f32(&gs, gl, "output gradient")?;
            backward_kernel(g, xv, pv, &acts, gv, &mut gx, &mut gp);
        }
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(gx, (g.b, g.n, g.in_dim()), dev)?),
            Some(Tensor::from_vec(gp, (g.b, g.p), dev)?),
        ))
    }
}

/// The MLP of [`crate::mlp_forward`] as one fused op (see the module docs).
///
/// Shared params (weights `(in, out)`): `x` `(..., in)` → `(..., out)`; generated params
/// (weights `(B, in, out)`, biases `(B, out)`): `x` `(B, N, in)` → `(B, N, out)`.
/// Differentiable w.r.t. `x` and every weight and bias. Non-`f32` or non-CPU inputs run the
/// plain [`crate::mlp_forward`].
pub fn fused_mlp(params: &MlpParams, x: &Tensor) -> Result<Tensor> {
    fused_mlp_chunked(params, x, chunk_rows())
}

/// Rows per chunk of [`fused_mlp`]: [`CHUNK_ROWS`] unless changed with [`set_chunk_rows`]
/// or `NF_CORE_CHUNK_ROWS` in the environment at the first call.
pub fn chunk_rows() -> usize {
    match CHUNK.load(Ordering::Relaxed) {
        0 => {
            let n = std::env::var("NF_CORE_CHUNK_ROWS")
                .ok()
                .and_then(|v| v.trim().parse::<usize>().ok())
                .filter(|&n| n > 0)
                .unwrap_or(CHUNK_ROWS);
            let _ = CHUNK.compare_exchange(0, n, Ordering::Relaxed, Ordering::Relaxed);
            CHUNK.load(Ordering::Relaxed)
        }
        n => n,
    }
}

/// Sets the rows per chunk of [`fused_mlp`] for the process (a tuning knob for benchmarks;
/// results differ only by f32 summation order). `0` restores [`CHUNK_ROWS`].
pub fn set_chunk_rows(rows: usize) {
    CHUNK.store(if rows == 0 { CHUNK_ROWS } else { rows }, Ordering::Relaxed);
}

/// Rows per chunk in use (0: not read yet).
static CHUNK: AtomicUsize = AtomicUsize::new(0);

/// [`fused_mlp`] with `chunk` rows per chunk.
fn fused_mlp_chunked(params: &MlpParams, x: &Tensor, chunk: usize) -> Result<Tensor> {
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
        saved: Mutex::new(None),
    };
    x3.contiguous()?.apply_op2(&packed, op)?.reshape(out_shape)
}

/// Moments and step count of one variable.
#[derive(Debug)]
struct AdamState {
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

/// [`crate::Adam`] with flat `f32` moments and an in-place, multi-threaded update (see the
/// module docs). Build with [`FusedAdam::new`], then [`FusedAdam::backward_step`].
#[derive(Debug)]
pub struct FusedAdam {
    groups: Vec<(AdamConfig, Vec<AdamState>)>,
}

/// Elements per rayon block of the Adam update.
const ADAM_BLOCK: usize = 1 << 15;

/// The in-place update θ ← Adam(θ, g) of one variable (θ is the op's destination).
struct AdamOp<'a> {
    config: AdamConfig,
    t: i32,
    m: Mutex<&'a mut [f32]>,
    v: Mutex<&'a mut [f32]>,
}

/// Subnormal `f32`s flushed to zero on this thread while it lives (x86-64: the MXCSR's
/// flush-to-zero and denormals-are-zero bits), the previous mode restored on drop; nothing
/// elsewhere.
///
/// Adam's second moment is a running mean of g²: once gradients fall below ≈ 1e-19 (late in
/// training, on the hypernetwork heads' 52 M weights), g² and the decaying moments are
/// subnormal, and every operation on a subnormal takes a microcode assist of ~100 cycles. The
/// full-size grasp-transfer training slowed from 1.8 to 3.4 s per epoch by epoch 600, with
/// the Adam update at 53 % of the time (`docs/performance.md`). Flushing changes only values
/// below 1.2e-38: their share of an update, m / (√v + ε) with ε = 1e-8, is below 1e-30 and
/// vanishes in the rounding of θ, so the weights follow the same path (tested against an f64
/// reference).
struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

#[cfg(target_arch = "x86_64")]
impl FlushSubnormals {
    /// MXCSR bits: flush-to-zero (15) and denormals-are-zero (6).
    const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

    fn mxcsr() -> u32 {
        let mut x: u32 = 0;
        // SAFETY: `stmxcsr` stores the 32-bit MXCSR at the address of `x`, which is valid and
        // writable for 4 bytes; it changes no other state.
        unsafe {
            std::arch::asm!("stmxcsr [{p}]", p = in(reg) &mut x as *mut u32, options(nostack, preserves_flags));
        }
        x
    }

    fn set_mxcsr(x: u32) {
        // SAFETY: `ldmxcsr` loads the MXCSR from the address of `x` (valid for 4 bytes); the
        // values written are the saved mode or it with FTZ/DAZ set, both valid MXCSR values
        // (no reserved bit set), so no exception is raised.
        unsafe {
            std::arch::asm!("ldmxcsr [{p}]", p = in(reg) &x as *const u32, options(nostack, readonly, preserves_flags));
        }
    }

    fn new() -> Self {
        let saved = Self::mxcsr();
        Self::set_mxcsr(saved | Self::FTZ_DAZ);
        Self { saved }
    }
}

#[cfg(target_arch = "x86_64")]
impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        Self::set_mxcsr(self.saved);
    }
}

#[cfg(not(target_arch = "x86_64"))]
impl FlushSubnormals {
    fn new() -> Self {
        Self {}
    }
}

fn adam_block(
    cfg: &AdamConfig,
    t: i32,
    theta: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    let _flush = FlushSubnormals::new();
    let (b1, b2) = (cfg.beta1 as f32, cfg.beta2 as f32);
    let bc1 = 1.0 - cfg.beta1.powi(t);
    let bc2 = 1.0 - cfg.beta2.powi(t);
    let (sqrt_bc2, step) = (bc2.sqrt() as f32, (cfg.lr / bc1) as f32);
    let (eps, wd) = (cfg.eps as f32, cfg.weight_decay as f32);
    for (((th, &gi), mi), vi) in theta.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let gi = if wd != 0.0 { gi + wd * *th } else { gi };
        *mi = b1 * *mi + (1.0 - b1) * gi;
        *vi = b2 * *vi + (1.0 - b2) * gi * gi;
        let denom = vi.sqrt() / sqrt_bc2 + eps;
        *th -= *mi / denom * step;
    }
}

impl candle_core::InplaceOp2 for AdamOp<'_> {
    fn name(&self) -> &'static str {
        "nf-core-fused-adam"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let (CpuStorage::F32(theta), CpuStorage::F32(g)) = (s1, s2) else {
            candle_core::bail!("fused adam: variables and gradients must be f32");
        };
        let Some((a, b)) = l1.contiguous_offsets() else {
            candle_core::bail!("fused adam: variable must be contiguous");
        };
        let theta = &mut theta[a..b];
        let g = cpu_slice(g, l2, "gradient")?;
        let (Ok(mut m), Ok(mut v)) = (self.m.lock(), self.v.lock()) else {
            candle_core::bail!("fused adam: poisoned state lock");
        };
        if g.len() != theta.len() || m.len() != theta.len() {
            candle_core::bail!(
                "fused adam: {} parameters, {} gradients, {} moments",
                theta.len(),
                g.len(),
                m.len()
            );
        }
        let (cfg, t) = (&self.config, self.t);
        if theta.len() <= ADAM_BLOCK {
            adam_block(cfg, t, theta, g, &mut m, &mut v);
        } else {
            theta
                .par_chunks_mut(ADAM_BLOCK)
                .zip(g.par_chunks(ADAM_BLOCK))
                .zip(m.par_chunks_mut(ADAM_BLOCK))
                .zip(v.par_chunks_mut(ADAM_BLOCK))
                .for_each(|(((th, gi), mi), vi)| adam_block(cfg, t, th, gi, mi, vi));
        }
        Ok(())
    }
}

impl FusedAdam {
    /// An optimiser over `groups`; errors if a variable appears twice or is not an `f32`
    /// CPU tensor.
    pub fn new(groups: Vec<ParamGroup>) -> Result<Self> {
        let mut seen = std::collections::HashSet::new();
        let mut out = vec![];
        for g in groups {
            let mut states = vec![];
            for var in g.vars {
                if !seen.insert(var.as_tensor().id()) {
                    candle_core::bail!("variable of shape {:?} is in two adam groups", var.shape());
                }
                if var.dtype() != DType::F32 || !var.device().is_cpu() {
                    candle_core::bail!(
                        "fused adam needs f32 cpu variables, got {:?} of shape {:?}",
                        var.dtype(),
                        var.shape()
                    );
                }
                let n = var.elem_count();
                states.push(AdamState {
                    var,
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                    t: 0,
                });
            }
            out.push((g.config, states));
        }
        Ok(Self { groups: out })
    }

    /// Sets the learning rate of group `group`.
    pub fn set_lr(&mut self, group: usize, lr: f64) -> Result<()> {
        match self.groups.get_mut(group) {
            Some(g) => {
                g.0.lr = lr;
                Ok(())
            }
            None => candle_core::bail!("adam has no group {group}"),
        }
    }

    /// One step with gradients `grads`; variables absent from `grads` are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        for (cfg, states) in &mut self.groups {
            for s in states.iter_mut() {
                let Some(g) = grads.get(s.var.as_tensor()) else {
                    continue;
                };
                let g = g.contiguous()?;
                if g.dtype() != DType::F32 {
                    candle_core::bail!("fused adam: gradient dtype {:?}", g.dtype());
                }
                s.t += 1;
                let op = AdamOp {
                    config: *cfg,
                    t: s.t,
                    m: Mutex::new(&mut s.m),
                    v: Mutex::new(&mut s.v),
                };
                s.var.as_tensor().inplace_op2(&g, &op)?;
            }
        }
        Ok(())
    }

    /// `loss.backward()` then [`FusedAdam::step`]. `loss`: a scalar.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        if loss.elem_count() != 1 {
            candle_core::bail!("adam: loss must be a scalar, got shape {:?}", loss.shape());
        }
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// The complete state (moments, per-variable step counts, every group's hyper-parameters)
    /// as a copy: see [`OptimizerState`]. Variable `i` is the `i`-th variable over all groups
    /// in the order given to [`FusedAdam::new`].
    pub fn state(&self) -> Result<OptimizerState> {
        let vars = self
            .groups
            .iter()
            .enumerate()
            .flat_map(|(gi, (_, states))| {
                states.iter().map(move |s| {
                    (
                        gi,
                        s.var.dims().to_vec(),
                        s.m.as_slice(),
                        s.v.as_slice(),
                        s.t,
                    )
                })
            })
            .collect();
        OptimizerState::build(
            FUSED_ADAM_KIND,
            self.groups.iter().map(|(c, _)| *c).collect(),
            vars,
        )
    }

    /// Replaces the moments, step counts and hyper-parameters with `state` (from
    /// [`FusedAdam::state`] of an optimiser with the same groups of variables of the same
    /// shapes; the variables' values are not part of it). Errors, naming the variable and both
    /// shapes and element counts, if the kind, the number of groups or variables, a
    /// variable's group or shape or a tensor's dtype or length does not match; on error
    /// nothing is changed.
    pub fn load_state(&mut self, state: &OptimizerState) -> Result<()> {
        let layout: Vec<(usize, Vec<usize>)> = self
            .groups
            .iter()
            .enumerate()
            .flat_map(|(gi, (_, states))| states.iter().map(move |s| (gi, s.var.dims().to_vec())))
            .collect();
        let mut loaded = state
            .checked(FUSED_ADAM_KIND, self.groups.len(), &layout)?
            .into_iter();
        for ((cfg, states), saved) in self.groups.iter_mut().zip(&state.meta.groups) {
            *cfg = *saved;
            for s in states.iter_mut() {
                let Some((m, v, t)) = loaded.next() else {
                    unreachable!("checked() returns one entry per variable");
                };
                (s.m, s.v, s.t) = (m, v, t);
            }
        }
        Ok(())
    }
}

/// The complete state of a [`FusedAdam`] or a [`HeadAdam`], to be saved with a training
/// checkpoint and restored on resume: with it, `k` steps, [`FusedAdam::state`],
/// [`FusedAdam::load_state`] into a fresh optimiser over copies of the same variables and `m`
/// more steps give bit-identical variables to `k + m` steps of one optimiser.
///
/// Variables are identified by their position in the optimiser (group by group, in the order
/// they were given to [`FusedAdam::new`]; for [`HeadAdam`], the order of
/// [`crate::HyperNetwork::last_layer_weights`]), not by name or tensor id, so a state can be
/// loaded into an optimiser over other (fresh) variables of the same shapes.
#[derive(Debug, Clone)]
pub struct OptimizerState {
    /// The moments: for variable `i`, `"{i}.m"` (first moment) and `"{i}.v"` (second moment),
    /// each `f32` of shape `(n_i,)` with `n_i` the variable's element count (row-major). The
    /// tensors that [`FusedAdam::state`] and [`HeadAdam::state`] return are candle variables,
    /// so [`candle_core::Var::from_tensor`] wraps them without a copy (e.g. for
    /// [`crate::checkpoint::save_vars`]).
    pub tensors: Vec<(String, Tensor)>,
    /// Everything else: small and JSON-serialisable.
    pub meta: OptimizerMeta,
}

/// The non-tensor part of an [`OptimizerState`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerMeta {
    /// Which optimiser wrote it: [`FUSED_ADAM_KIND`] or [`HEAD_ADAM_KIND`].
    pub kind: String,
    /// Hyper-parameters of every group (learning rates as last set by `set_lr`); a
    /// [`HeadAdam`] has one group.
    pub groups: Vec<AdamConfig>,
    /// Every variable, in the optimiser's order.
    pub vars: Vec<VarMeta>,
}

/// Per-variable entry of [`OptimizerMeta`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VarMeta {
    /// Index of its group in [`OptimizerMeta::groups`].
    pub group: usize,
    /// The variable's shape.
    pub shape: Vec<usize>,
    /// Adam steps it has taken (its own count, as torch: 0 before its first gradient).
    pub steps: i32,
}

/// [`OptimizerMeta::kind`] of a [`FusedAdam`].
pub const FUSED_ADAM_KIND: &str = "nf-core-fused-adam";
/// [`OptimizerMeta::kind`] of a [`HeadAdam`].
pub const HEAD_ADAM_KIND: &str = "nf-core-head-adam";

impl OptimizerState {
    /// Builds the state of one optimiser from its groups and `(group, shape, m, v, steps)` per
    /// variable.
    fn build(
        kind: &str,
        groups: Vec<AdamConfig>,
        vars: Vec<(usize, Vec<usize>, &[f32], &[f32], i32)>,
    ) -> Result<Self> {
        let dev = candle_core::Device::Cpu;
        let mut tensors = Vec::with_capacity(2 * vars.len());
        let mut metas = Vec::with_capacity(vars.len());
        for (i, (group, shape, m, v, steps)) in vars.into_iter().enumerate() {
            tensors.push((
                format!("{i}.m"),
                Var::from_slice(m, m.len(), &dev)?.into_inner(),
            ));
            tensors.push((
                format!("{i}.v"),
                Var::from_slice(v, v.len(), &dev)?.into_inner(),
            ));
            metas.push(VarMeta {
                group,
                shape,
                steps,
            });
        }
        Ok(Self {
            tensors,
            meta: OptimizerMeta {
                kind: kind.to_string(),
                groups,
                vars: metas,
            },
        })
    }

    /// Checks this state against an optimiser of `kind` with `n_groups` groups and variables
    /// `(group, shape)` and returns every variable's `(m, v, steps)`; nothing is assigned here,
    /// so a refused state leaves the optimiser untouched.
    fn checked(
        &self,
        kind: &str,
        n_groups: usize,
        vars: &[(usize, Vec<usize>)],
    ) -> Result<Vec<(Vec<f32>, Vec<f32>, i32)>> {
        let meta = &self.meta;
        if meta.kind != kind {
            candle_core::bail!(
                "optimiser state of kind `{}` cannot be loaded into a `{kind}`",
                meta.kind
            );
        }
        if meta.groups.len() != n_groups {
            candle_core::bail!(
                "optimiser state has {} groups, the optimiser {n_groups}",
                meta.groups.len()
            );
        }
        if meta.vars.len() != vars.len() {
            candle_core::bail!(
                "optimiser state has {} variables, the optimiser {}",
                meta.vars.len(),
                vars.len()
            );
        }
        let mut by_name: std::collections::HashMap<&str, &Tensor> =
            std::collections::HashMap::new();
        for (name, t) in &self.tensors {
            if by_name.insert(name.as_str(), t).is_some() {
                candle_core::bail!("optimiser state holds two tensors named `{name}`");
            }
        }
        let mut out = Vec::with_capacity(vars.len());
        for (i, ((group, shape), saved)) in vars.iter().zip(&meta.vars).enumerate() {
            let n: usize = shape.iter().product();
            let n_saved: usize = saved.shape.iter().product();
            if saved.group != *group {
                candle_core::bail!(
                    "optimiser state: variable {i} is in group {} of the state but in group {group} of the optimiser",
                    saved.group
                );
            }
            if saved.shape != *shape {
                candle_core::bail!(
                    "optimiser state: variable {i} has shape {:?} ({n_saved} elements) in the state but {shape:?} ({n} elements) in the optimiser",
                    saved.shape
                );
            }
            if saved.steps < 0 {
                candle_core::bail!(
                    "optimiser state: variable {i} has a negative step count {}",
                    saved.steps
                );
            }
            let mut moment = |which: &str| -> Result<Vec<f32>> {
                let name = format!("{i}.{which}");
                let Some(t) = by_name.remove(name.as_str()) else {
                    candle_core::bail!("optimiser state lacks the tensor `{name}`");
                };
                if t.dtype() != DType::F32 {
                    candle_core::bail!(
                        "optimiser state: tensor `{name}` is {:?}, expected f32",
                        t.dtype()
                    );
                }
                if t.elem_count() != n {
                    candle_core::bail!(
                        "optimiser state: tensor `{name}` has {} elements but variable {i} of shape {shape:?} has {n}",
                        t.elem_count()
                    );
                }
                t.flatten_all()?.to_vec1::<f32>()
            };
            let m = moment("m")?;
            let v = moment("v")?;
            out.push((m, v, saved.steps));
        }
        if !by_name.is_empty() {
            let mut extra: Vec<&str> = by_name.keys().copied().collect();
            extra.sort_unstable();
            candle_core::bail!(
                "optimiser state holds tensors the optimiser has no variable for: {}",
                extra.join(", ")
            );
        }
        Ok(out)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::adam::Adam;
    use crate::mlp::Layer;
    use candle_core::Device;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn adam_flushes_subnormals_only_inside_the_update() {
        // Gradients of 1e-20 make g² ≈ 1e-41, a subnormal; gradients of 1e-3 stay normal.
        // Independent truth: the same five Adam steps in f64 from the same inputs.
        let cfg = AdamConfig {
            lr: 1e-3,
            ..AdamConfig::default()
        };
        let n = 64;
        let g: Vec<f32> = (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    1e-20 * (1 + i) as f32
                } else {
                    1e-3 * (i as f32 - 30.5)
                }
            })
            .collect();
        let mut theta: Vec<f32> = (0..n).map(|i| 0.1 * (i as f32 - 20.5)).collect();
        let mut th64: Vec<f64> = theta.iter().map(|&x| x as f64).collect();
        let (mut m, mut v) = (vec![0f32; n], vec![0f32; n]);
        let (mut m64, mut v64) = (vec![0f64; n], vec![0f64; n]);
        #[cfg(target_arch = "x86_64")]
        let mode = FlushSubnormals::mxcsr();
        for t in 1..=5 {
            adam_block(&cfg, t, &mut theta, &g, &mut m, &mut v);
            for i in 0..n {
                let gi = g[i] as f64;
                m64[i] = cfg.beta1 * m64[i] + (1.0 - cfg.beta1) * gi;
                v64[i] = cfg.beta2 * v64[i] + (1.0 - cfg.beta2) * gi * gi;
                let mh = m64[i] / (1.0 - cfg.beta1.powi(t));
                let vh = v64[i] / (1.0 - cfg.beta2.powi(t));
                th64[i] -= cfg.lr * mh / (vh.sqrt() + cfg.eps);
            }
        }
        for i in 0..n {
            let tol = 1e-6 * th64[i].abs().max(1.0);
            assert!(
                (theta[i] as f64 - th64[i]).abs() <= tol,
                "θ[{i}] {} vs f64 {}",
                theta[i],
                th64[i]
            );
        }
        #[cfg(target_arch = "x86_64")]
        {
            // The tiny gradients' second moments were flushed (IEEE arithmetic would keep
            // ≈ 1e-43 there), and the thread's mode is back: a product that underflows to a
            // subnormal outside the update stays subnormal.
            for i in (0..n).step_by(2) {
                assert!(v64[i] > 0.0 && v64[i] < 1.2e-38, "{}", v64[i]);
                assert_eq!(v[i], 0.0, "v[{i}]");
            }
            assert_eq!(FlushSubnormals::mxcsr(), mode);
            let tiny = std::hint::black_box(1e-20f32) * std::hint::black_box(1e-20f32);
            assert!(tiny > 0.0 && tiny < f32::MIN_POSITIVE, "{tiny}");
        }
    }

    /// Uniform entries in ±`scale`, `f32`.
    pub(crate) fn rand_t(rng: &mut ChaCha8Rng, shape: &[usize], scale: f32) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-scale..scale)).collect();
        Tensor::from_vec(v, shape, &Device::Cpu)
    }

    /// Largest |a − b| relative to the largest |b| (≥ a floor so all-zero tensors pass only if equal).
    pub(crate) fn rel_err(a: &Tensor, b: &Tensor) -> Result<f32> {
        let a = a.flatten_all()?.to_vec1::<f32>()?;
        let b = b.flatten_all()?.to_vec1::<f32>()?;
        assert_eq!(a.len(), b.len());
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        let diff = a
            .iter()
            .zip(&b)
            .fold(0f32, |m, (x, y)| m.max((x - y).abs()));
        Ok(diff / scale)
    }

    /// Generated params (B, in, out) as Vars; `dims` = [in, hidden…, out].
    fn generated(rng: &mut ChaCha8Rng, b: usize, dims: &[usize]) -> Result<(MlpParams, Vec<Var>)> {
        let mut vars = vec![];
        let mut layers = vec![];
        for w in dims.windows(2) {
            let s = 1.5 / (w[0] as f32).sqrt();
            let wv = Var::from_tensor(&rand_t(rng, &[b, w[0], w[1]], s)?)?;
            let bv = Var::from_tensor(&rand_t(rng, &[b, w[1]], 0.3)?)?;
            layers.push(Layer {
                weight: wv.as_tensor().clone(),
                bias: bv.as_tensor().clone(),
            });
            vars.push(wv);
            vars.push(bv);
        }
        Ok((MlpParams { layers }, vars))
    }

    /// Fused vs plain: outputs and gradients of Σ probe·f w.r.t. every weight, bias and x.
    fn check(b: usize, n: usize, dims: &[usize], shared: bool, seed: u64) -> Result<()> {
        check_chunked(b, n, dims, shared, seed, CHUNK_ROWS)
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
            let mut vars = vec![];
            let mut layers = vec![];
            for w in dims.windows(2) {
                let s = 1.5 / (w[0] as f32).sqrt();
                let wv = Var::from_tensor(&rand_t(&mut rng, &[w[0], w[1]], s)?)?;
                let bv = Var::from_tensor(&rand_t(&mut rng, &[w[1]], 0.3)?)?;
                layers.push(Layer {
                    weight: wv.as_tensor().clone(),
                    bias: bv.as_tensor().clone(),
                });
                vars.push(wv);
                vars.push(bv);
            }
            (MlpParams { layers }, vars)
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
    fn fused_adam_matches_adam() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // One large variable (blocked, parallel path) and one small, two groups, weight decay.
        let init = [
            rand_t(&mut rng, &[ADAM_BLOCK * 2 + 5], 1.0)?,
            rand_t(&mut rng, &[3, 4], 1.0)?,
        ];
        let targets = [
            rand_t(&mut rng, &[ADAM_BLOCK * 2 + 5], 1.0)?,
            rand_t(&mut rng, &[3, 4], 1.0)?,
        ];
        let make =
            |init: &[Tensor]| -> Result<Vec<Var>> { init.iter().map(Var::from_tensor).collect() };
        let (va, vb) = (make(&init)?, make(&init)?);
        let groups = |v: &[Var]| {
            vec![
                ParamGroup::new(vec![v[0].clone()], 1e-2),
                ParamGroup {
                    vars: vec![v[1].clone()],
                    config: AdamConfig {
                        lr: 3e-2,
                        weight_decay: 0.1,
                        ..AdamConfig::default()
                    },
                },
            ]
        };
        let mut plain = Adam::new(groups(&va))?;
        let mut fused = FusedAdam::new(groups(&vb))?;
        let loss = |v: &[Var]| -> Result<Tensor> {
            let a = (v[0].as_tensor() - &targets[0])?.sqr()?.sum_all()?;
            let b = (v[1].as_tensor() - &targets[1])?.powf(4.0)?.sum_all()?;
            a + b
        };
        for _ in 0..5 {
            plain.backward_step(&loss(&va)?)?;
            fused.backward_step(&loss(&vb)?)?;
        }
        for (a, b) in va.iter().zip(&vb) {
            let e = rel_err(b.as_tensor(), a.as_tensor())?;
            assert!(e < 1e-5, "adam rel err {e}");
        }
        // And it moved: 5 steps of ~lr each.
        let moved = rel_err(va[0].as_tensor(), &init[0])?;
        assert!(moved > 1e-3, "{moved}");
        Ok(())
    }

    /// Raw bits of every variable (bit-exact comparison).
    pub(crate) fn bits(vars: &[Var]) -> Result<Vec<Vec<u32>>> {
        vars.iter()
            .map(|v| {
                Ok(v.as_tensor()
                    .flatten_all()?
                    .to_vec1::<f32>()?
                    .iter()
                    .map(|x| x.to_bits())
                    .collect())
            })
            .collect()
    }

    /// Fresh variables holding copies of `vars`' current values.
    fn copies(vars: &[Var]) -> Result<Vec<Var>> {
        vars.iter()
            .map(|v| Var::from_tensor(&v.as_tensor().copy()?))
            .collect()
    }

    /// The metadata through JSON and back, as a checkpoint stores it.
    pub(crate) fn via_json(state: OptimizerState) -> OptimizerState {
        let text = serde_json::to_string(&state.meta).expect("meta to json");
        OptimizerState {
            tensors: state.tensors,
            meta: serde_json::from_str(&text).expect("meta from json"),
        }
    }

    /// Three variables in two groups (one large: the blocked path; weight decay in group 1);
    /// variable 2 (shape `last`) gets a gradient only on even steps, so the step counts differ
    /// per variable.
    struct Problem {
        init: Vec<Tensor>,
        targets: Vec<Tensor>,
    }

    impl Problem {
        fn new(last: &[usize]) -> Result<Self> {
            let mut rng = ChaCha8Rng::seed_from_u64(17);
            let shapes: [&[usize]; 3] = [&[ADAM_BLOCK * 2 + 5], &[3, 4], last];
            let init = shapes
                .iter()
                .map(|s| rand_t(&mut rng, s, 1.0))
                .collect::<Result<_>>()?;
            let targets = shapes
                .iter()
                .map(|s| rand_t(&mut rng, s, 1.0))
                .collect::<Result<_>>()?;
            Ok(Self { init, targets })
        }

        fn vars(&self) -> Result<Vec<Var>> {
            self.init.iter().map(Var::from_tensor).collect()
        }

        /// Group 0: variables 0 and 2 (optimiser order 0, 1); group 1: variable 1 (order 2).
        fn adam(&self, v: &[Var]) -> Result<FusedAdam> {
            FusedAdam::new(vec![
                ParamGroup::new(vec![v[0].clone(), v[2].clone()], 1e-2),
                ParamGroup {
                    vars: vec![v[1].clone()],
                    config: AdamConfig {
                        lr: 3e-2,
                        weight_decay: 0.1,
                        ..AdamConfig::default()
                    },
                },
            ])
        }

        fn step(&self, adam: &mut FusedAdam, v: &[Var], step: usize) -> Result<()> {
            let t = &self.targets;
            let mut l = ((v[0].as_tensor() - &t[0])?.sqr()?.sum_all()?
                + (v[1].as_tensor() - &t[1])?.powf(4.0)?.sum_all()?)?;
            if step.is_multiple_of(2) {
                l = (l + (v[2].as_tensor() - &t[2])?.sqr()?.sum_all()?)?;
            }
            adam.backward_step(&l)
        }
    }

    /// k = 3 steps, export (metadata through JSON), import into a fresh optimiser over copies
    /// of the variables, m = 3 more steps on both: bit-identical variables. Controls (so the
    /// check can fail): a fresh optimiser without the state, and one with the moments but the
    /// step counts zeroed, both end elsewhere for every variable.
    #[test]
    fn fused_adam_state_round_trip_continues_bit_identically() -> Result<()> {
        let p = Problem::new(&[7])?;
        let va = p.vars()?;
        let mut a = p.adam(&va)?;
        for s in 0..3 {
            p.step(&mut a, &va, s)?;
        }
        // A learning rate changed after construction is part of the state.
        a.set_lr(1, 5e-2)?;
        let state = via_json(a.state()?);
        // Counted by hand: variable 2 of the problem (optimiser order 1) got gradients at
        // steps 0 and 2 only.
        let steps: Vec<i32> = state.meta.vars.iter().map(|v| v.steps).collect();
        assert_eq!(steps, [3, 2, 3]);
        assert_eq!(state.meta.groups[1].lr, 5e-2);
        assert_eq!(state.tensors.len(), 6);

        let vb = copies(&va)?;
        let mut b = p.adam(&vb)?;
        b.load_state(&state)?;
        let vc = copies(&va)?;
        let mut c = p.adam(&vc)?;
        c.set_lr(1, 5e-2)?;
        let vd = copies(&va)?;
        let mut d = p.adam(&vd)?;
        let mut zeroed = state.clone();
        for v in &mut zeroed.meta.vars {
            v.steps = 0;
        }
        d.load_state(&zeroed)?;
        for s in 3..6 {
            p.step(&mut a, &va, s)?;
            p.step(&mut b, &vb, s)?;
            p.step(&mut c, &vc, s)?;
            p.step(&mut d, &vd, s)?;
        }
        let (ba, bb, bc, bd) = (bits(&va)?, bits(&vb)?, bits(&vc)?, bits(&vd)?);
        assert_eq!(ba, bb, "resumed optimiser differs");
        for i in 0..3 {
            assert_ne!(
                ba[i], bc[i],
                "variable {i}: fresh moments gave the same values"
            );
            assert_ne!(
                ba[i], bd[i],
                "variable {i}: zeroed step counts gave the same values"
            );
        }
        assert_eq!(a.state()?.meta, b.state()?.meta);
        Ok(())
    }

    #[test]
    fn fused_adam_refuses_a_mismatched_state_and_keeps_its_own() -> Result<()> {
        let p = Problem::new(&[7])?;
        let va = p.vars()?;
        let mut a = p.adam(&va)?;
        p.step(&mut a, &va, 0)?;
        let state = a.state()?;

        // Problem variable 2 with 8 elements instead of 7: optimiser order 1.
        let q = Problem::new(&[8])?;
        let vq = q.vars()?;
        let mut other = q.adam(&vq)?;
        let before = other.state()?.meta;
        let err = other.load_state(&state).unwrap_err().to_string();
        for part in ["variable 1", "[7]", "[8]", "7 elements", "8 elements"] {
            assert!(err.contains(part), "`{err}` lacks `{part}`");
        }
        assert_eq!(
            other.state()?.meta,
            before,
            "a refused state changed the optimiser"
        );

        // Fewer variables.
        let mut fewer = FusedAdam::new(vec![
            ParamGroup::new(vec![copies(&va[..1])?[0].clone()], 1e-2),
            ParamGroup::new(copies(&va[1..2])?, 1e-2),
        ])?;
        let err = fewer.load_state(&state).unwrap_err().to_string();
        assert!(err.contains("3 variables") && err.contains("2"), "{err}");

        // A moment tensor of the wrong length, a missing one, an extra one.
        let vb = copies(&va)?;
        let mut b = p.adam(&vb)?;
        let mut short = state.clone();
        short.tensors[0].1 = Tensor::zeros(5, DType::F32, &Device::Cpu)?;
        let err = b.load_state(&short).unwrap_err().to_string();
        assert!(err.contains("`0.m`") && err.contains("5 elements"), "{err}");
        let mut missing = state.clone();
        missing.tensors.remove(3);
        let err = b.load_state(&missing).unwrap_err().to_string();
        assert!(err.contains("lacks") && err.contains("`1.v`"), "{err}");
        let mut extra = state.clone();
        extra
            .tensors
            .push(("9.m".into(), Tensor::zeros(1, DType::F32, &Device::Cpu)?));
        let err = b.load_state(&extra).unwrap_err().to_string();
        assert!(err.contains("9.m"), "{err}");
        let mut wrong_kind = state.clone();
        wrong_kind.meta.kind = HEAD_ADAM_KIND.into();
        assert!(b.load_state(&wrong_kind).is_err());
        assert!(b.state()?.meta.vars.iter().all(|v| v.steps == 0));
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
        let v64 = Var::zeros(3, DType::F64, &Device::Cpu)?;
        assert!(FusedAdam::new(vec![ParamGroup::new(vec![v64], 1e-3)]).is_err());
        Ok(())
    }
}
