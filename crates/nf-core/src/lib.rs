//! Neural fields: positional encodings with coarse-to-fine masks, generated-weight MLPs,
//! hypernetworks, auto-decoder embeddings and test-time optimisation, on candle tensors.
//!
//! The principal type in this crate is [`Field`]: a coordinate network
//! f(x) = MLP(Γ(x; α)) (thesis §2.1, §2.4). Everything else composes around it:
//! a [`HyperNetwork`] turns a latent code into per-instance weights ([`MlpParams`] of shape
//! `(B, in, out)`), an [`EmbeddingTable`] holds the auto-decoder codes, [`ConvexHull`] keeps
//! a new code inside the hull of the training codes, [`Adam`] trains parameter groups and
//! [`test_time_optimise`] fits codes with everything else frozen.
//!
//! # How to build a neural field
//!
//! 1. **Choose the encoding.** [`PositionalEncoding`] Γ(x) = [x, Γ₀(x), …, Γ_{L−1}(x)] with
//!    bands 2^m·π. Features: raw x first, then per coordinate L sines and L cosines
//!    (the official order). Each band is weighted by the BARF mask w_m(α) ([`band_weight`]).
//! 2. **Choose the schedule** that sets α from the epoch: [`WindowSchedule`] (method A,
//!    grasp transfer) or [`RateSchedule`] (method B, NFMP); [`Schedule`] for config files.
//! 3. **Build the network** with a [`FieldConfig`] and a `VarBuilder`. Use
//!    [`seeded_var_builder`] so that every initialisation comes from your seeded RNG.
//!    Per-instance fields: build a [`hypernetwork`] over [`FieldConfig::layer_dims`] and call
//!    [`Field::forward_generated`] with its output. For `f32` CPU tensors the MLP runs as
//!    one fused kernel ([`fused::fused_mlp`]; the choice is a value, [`Kernels`], carried by
//!    the field: [`Field::with_kernels`]); otherwise, and in [`Field::forward_plain`], as
//!    candle ops ([`batched_mlp`]).
//! 4. **Train** with [`Adam`] over [`ParamGroup`]s (per-group learning rates; weight decay is 0
//!    unless you ask), forming groups with [`vars_with_prefix`] or the `vars()` of each part;
//!    [`FusedAdam`] is the same update in place for `f32` CPU variables and [`HeadAdam`] the
//!    same inside the backward for a hypernetwork's last layers ([`optim`]: one Adam family,
//!    one saved state [`OptimizerState`]).
//! 5. **Fit a new instance** with [`test_time_optimise`] on fresh codes ([`zero_codes`]) or
//!    convex-hull logits ([`ConvexHull`]).
//! 6. **Normals** of an SDF come from [`Field::forward_with_input_grad`]: forward-mode
//!    ∂f/∂x, no double backprop. (candle's `backward()` gives wrong second-order gradients
//!    unless `CANDLE_GRAD_DO_NOT_DETACH=1`; nothing here needs them.)
//! 7. **Keep and look at it**: [`checkpoint::save_dir`] / [`checkpoint::Checkpoint::open`]
//!    write and read every variable with a JSON config as one model folder (the older pair of
//!    [`checkpoint::save`] / [`checkpoint::load`] still reads); [`extract_isosurface`] turns field values
//!    sampled on a [`ScalarGrid`] into a mesh.
//!
//! ```
//! use candle_core::{DType, Device, Tensor};
//! use candle_nn::VarMap;
//! use nf_core::{field, seeded_var_builder, Adam, FieldConfig, ParamGroup, RateSchedule};
//! use rand::SeedableRng;
//!
//! # fn main() -> candle_core::Result<()> {
//! let dev = Device::Cpu;
//! let varmap = VarMap::new();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let vb = seeded_var_builder(&varmap, &mut rng, DType::F32, &dev);
//! // A 1-D field with 4 bands and two hidden layers of 32.
//! let cfg = FieldConfig { in_dim: 1, out_dim: 1, hidden: vec![32, 32], n_bands: 4, lipschitz: false };
//! let f = field(&cfg, vb.pp("field"))?;
//! // Target y = sin(2πx) on 64 points in [−1, 1].
//! let x = Tensor::arange(0u32, 64, &dev)?.to_dtype(DType::F32)?.affine(2.0 / 63.0, -1.0)?.unsqueeze(1)?;
//! let y = (&x * (2.0 * std::f64::consts::PI))?.sin()?;
//! let mut opt = Adam::new(vec![ParamGroup::new(f.vars()?, 1e-2)])?;
//! let schedule = RateSchedule { period: 100.0, epoch_scale: 1.0 }; // all bands on at step 50
//! let mse = |step: usize| (f.forward(&x, schedule.alpha(step as f64, 4))? - &y)?.sqr()?.mean_all();
//! let first = mse(0)?.to_scalar::<f32>()?;
//! for step in 0..100 {
//!     opt.backward_step(&mse(step)?)?;
//! }
//! let last = mse(100)?.to_scalar::<f32>()?;
//! assert!(last < 0.1 * first, "{first} -> {last}");
//! // Forward-mode gradient: (64, 1) points → (64, 1, 1) = ∂f/∂x.
//! let (_, grad) = f.forward_with_input_grad(&x, 4.0)?;
//! assert_eq!(grad.dims(), &[64, 1, 1]);
//! # Ok(())
//! # }
//! ```
//!
//! Shapes: every function states its tensor shapes and checks them. Weights are stored
//! `(in, out)` (y = x·W + b); generated weights `(B, in, out)`, biases `(B, out)`, points
//! `(B, N, in)`. Tensors are f32 unless the caller builds them otherwise (tests use f64).

pub mod checkpoint;
mod deform;
mod embedding;
mod encoding;
mod field;
pub mod fused;
mod hypernet;
mod init;
mod lipschitz;
mod marching_cubes;
mod mlp;
pub mod optim;
mod schedule;
pub mod testing;
mod tto;

/// The README's example runs as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
struct ReadmeDoctest;

pub use checkpoint::CheckpointError;
pub use deform::{template_deform, template_deform_with_input_grad};
pub use embedding::{
    ConvexHull, EmbeddingInit, EmbeddingTable, embedding_table, l2_regulariser, zero_codes,
};
pub use encoding::{PositionalEncoding, band_weight, band_weights};
pub use field::{DEFAULT_DTYPE, Field, FieldConfig, field, identity_jacobian};
pub use fused::Kernels;
pub use hypernet::{HyperNetwork, HyperNetworkConfig, hypernetwork};
pub use init::{seeded_var_builder, var_of, vars_with_prefix};
pub use lipschitz::{LipschitzBounds, lipschitz_normalise, max_abs_column_sum, softplus};
pub use marching_cubes::{GridError, IsoMesh, ScalarGrid, extract_isosurface};
pub use mlp::{Layer, MlpParams, batched_mlp, mlp_forward, mlp_forward_with_jacobian, mlp_params};
pub use optim::{
    Adam, AdamConfig, FusedAdam, HeadAdam, OptimizerMeta, OptimizerState, ParamGroup, VarMeta,
};
pub use schedule::{RateSchedule, Schedule, WindowSchedule};
pub use tto::test_time_optimise;
