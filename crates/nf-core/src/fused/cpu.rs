//! What the fused kernels share: a pointer that crosses rayon's threads, a strided
//! single-threaded `gemm` call, element-wise loops compiled for AVX-512 and chosen at run
//! time, and access to the contiguous `f32` data of a CPU tensor.

use candle_core::{CpuStorage, Layout, Result, Storage};

/// A raw pointer that may cross threads: every task writes a disjoint region.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr(pub(crate) *mut f32);
// SAFETY: the kernels only write disjoint regions through it (one chunk or part per task).
unsafe impl Send for SendPtr {}
// SAFETY: as above.
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// The pointer (a method, so closures capture the whole `SendPtr`, not its field).
    #[inline(always)]
    pub(crate) fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// dst (m×n, row stride `dst_rs`) = [dst +] lhs·rhs with explicit strides (row, column).
///
/// # Safety
/// The pointers must cover the addressed ranges; dst must not alias lhs or rhs.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn matmul(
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

/// Element-wise loops, compiled twice: generic, and for AVX-512 chosen at run time (the crate
/// is built for baseline x86-64, where these loops would only get SSE2).
pub(crate) mod simd {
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

/// The contiguous `f32` CPU data of a tensor, or an error naming `what`.
pub(crate) fn cpu_f32<'a>(storage: &'a Storage, layout: &Layout, what: &str) -> Result<&'a [f32]> {
    let Storage::Cpu(CpuStorage::F32(v)) = storage else {
        candle_core::bail!("fused kernel: {what} must be an f32 cpu tensor");
    };
    cpu_slice(v, layout, what)
}

pub(crate) fn cpu_slice<'a>(v: &'a [f32], layout: &Layout, what: &str) -> Result<&'a [f32]> {
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("fused kernel: {what} must be contiguous"),
    }
}
