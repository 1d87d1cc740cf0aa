//! Fused CPU kernels for the hot paths, one module per operation, each one candle op with its
//! own forward and backward for `f32` CPU tensors: the whole ReLU MLP with shared or generated
//! per-instance weights ([`fused_mlp`], `fused/mlp.rs`), the positional encoding with its mask
//! ([`positional_encoding`], `fused/encoding.rs`), the hypernetwork heads' last layer
//! ([`linear`], `fused/linear.rs`), the losses ([`mse`], [`clamped_l1`], [`Loss`],
//! `fused/loss.rs`) and the per-instance pose-and-scale map of points ([`pose_transform`],
//! `fused/pose.rs`); `fused/cpu.rs` holds what they share (strided `gemm` calls, AVX-512
//! element loops chosen at run time). Every kernel is tested against the plain candle
//! composition it replaces (values and gradients). The optimisers that update in place
//! ([`crate::FusedAdam`], [`crate::HeadAdam`]) live in [`crate::optim`].
//!
//! Every kernel falls back to the plain candle ops for non-`f32` or non-CPU tensors.
//!
//! # Choosing the kernels: [`Kernels`]
//!
//! Which implementation runs is a value, never a process-wide switch or an environment
//! variable: [`Kernels`] (fused by default, with [`CHUNK_ROWS`] rows per MLP chunk) is
//! carried by a [`crate::Field`] ([`crate::Field::with_kernels`]) and a
//! [`crate::HyperNetwork`] ([`crate::HyperNetwork::with_kernels`]), and passed to
//! [`Kernels::mlp`], [`Kernels::encoding`] and [`Kernels::linear`]; the free functions of this
//! module always run the fused kernel, their `*_plain` counterparts always the plain ops.
//! A program that wants a user knob (the bench's `NF_CORE_CHUNK_ROWS`) reads it itself and
//! passes the value down.
//!
//! [`crate::Field::forward`] and [`crate::Field::forward_generated`] run the fused encoding
//! and [`fused_mlp`] unless the field carries [`Kernels::PLAIN`]; [`crate::Field::forward_plain`]
//! / [`crate::Field::forward_generated_plain`] always run the plain ops (for tests and
//! benchmarks that compare both). The forward-mode Jacobian paths
//! ([`crate::Field::forward_with_input_grad`]) are always plain. Because of the fused MLP's
//! ReLU convention (`fused/mlp.rs`), a fused and a plain field can differ in a gradient only
//! where a hidden pre-activation is exactly 0.

use candle_core::{Result, Tensor};
use serde::{Deserialize, Serialize};

use crate::encoding::PositionalEncoding;
use crate::mlp::{MlpParams, mlp_forward};

pub(crate) mod cpu;
mod encoding;
pub(crate) mod linear;
mod loss;
mod mlp;
mod pose;

pub use encoding::{ENC_BLOCK_ROWS, positional_encoding};
pub use linear::{HEAD_COLS, linear};
pub use loss::{LOSS_BLOCK, Loss, clamped_l1, mse};
pub use mlp::{CHUNK_ROWS, fused_mlp, fused_mlp_chunked};
pub use pose::{POSE_BLOCK_ROWS, pose_transform, pose_transform_plain};

/// Which kernels the operations that have a fused and a plain implementation run: an
/// explicit value, carried by a [`crate::Field`] or a [`crate::HyperNetwork`] or passed to
/// the methods below (see the module docs). The default is [`Kernels::FUSED`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Kernels {
    /// The fused CPU kernels for `f32` CPU tensors (`true`; other tensors run the plain ops
    /// anyway) or candle's plain ops (`false`).
    pub fused: bool,
    /// Rows of one instance that one thread runs through all layers of the fused MLP
    /// ([`fused_mlp_chunked`]); results differ only by `f32` summation order. 0 counts as 1.
    pub chunk_rows: usize,
}

impl Kernels {
    /// The fused kernels with [`CHUNK_ROWS`] rows per chunk: the default.
    pub const FUSED: Self = Self {
        fused: true,
        chunk_rows: CHUNK_ROWS,
    };

    /// candle's plain ops everywhere.
    pub const PLAIN: Self = Self {
        fused: false,
        chunk_rows: CHUNK_ROWS,
    };

    /// The MLP of [`crate::mlp_forward`]: [`fused_mlp_chunked`] with [`Kernels::chunk_rows`]
    /// if [`Kernels::fused`], else [`crate::mlp_forward`]. Same arguments and shapes.
    pub fn mlp(&self, params: &MlpParams, x: &Tensor) -> Result<Tensor> {
        if self.fused {
            fused_mlp_chunked(params, x, self.chunk_rows)
        } else {
            mlp_forward(params, x)
        }
    }

    /// Γ(x; α) of `enc`: [`positional_encoding`] if [`Kernels::fused`], else
    /// [`PositionalEncoding::forward_plain`]. `x`: `(..., in_dim)` → `(..., out_dim)`.
    pub fn encoding(&self, enc: &PositionalEncoding, x: &Tensor, alpha: f64) -> Result<Tensor> {
        if self.fused {
            positional_encoding(enc, x, alpha)
        } else {
            enc.forward_plain(x, alpha)
        }
    }

    /// y = x·W: [`linear`] if [`Kernels::fused`], else `x.matmul(w)`. `x` `(B, K)`, `w`
    /// `(K, M)` → `(B, M)`.
    pub fn linear(&self, x: &Tensor, w: &Tensor) -> Result<Tensor> {
        if self.fused {
            linear(x, w)
        } else {
            x.matmul(w)
        }
    }
}

impl Default for Kernels {
    fn default() -> Self {
        Self::FUSED
    }
}

/// Helpers shared by the kernels' tests.
#[cfg(test)]
pub(crate) mod tests {
    use candle_core::{Device, Result, Tensor};
    use rand::Rng;
    use rand_chacha::ChaCha8Rng;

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
}
