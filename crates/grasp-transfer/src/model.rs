//! The self-aligning part model (method spec §2): a hypernetwork maps a per-instance latent to
//! the weights of a ReLU SDF MLP with a BARF coarse-to-fine positional encoding; every instance
//! owns an se(3) twist and a per-axis scale through which its points enter the field.
//!
//! Paper A (Tekden et al., RA-L 2023), thesis §3.2 Eq. 3.1–3.3; DIF-Net/SIREN hypernetwork;
//! BARF (Lin et al., ICCV 2021) for the mask.

mod encoding;
mod hyper;
mod se3;

use candle_core::{DType, Device, Tensor, Var};
use rand_chacha::ChaCha8Rng;

use crate::config::ModelConfig;
use crate::error::{Result, TensorContext};

pub use encoding::{band_weights, positional_encoding};
pub use hyper::HyperNetwork;
pub use se3::{apply_pose, se3_exp_tensor};

/// A frozen or trainable hypernetwork plus its configuration; the per-instance parameters
/// (latents, twists, scales) live outside, in training or transfer state.
pub struct FieldNet {
    /// Model shape.
    pub config: ModelConfig,
    /// The hypernetwork.
    pub hyper: HyperNetwork,
}

impl FieldNet {
    /// A freshly initialised network (method spec §2.4 initialisation).
    pub fn new(config: &ModelConfig, rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        Ok(Self {
            config: config.clone(),
            hyper: HyperNetwork::new(config, rng, device)?,
        })
    }

    /// SDF of points already in the canonical frame.
    ///
    /// `latents`: `(b, latent_dim)`; `points`: `(b, n, 3)` canonical frame; `progress` ∈ [0, 1]
    /// drives the coarse-to-fine mask (1: all bands on). Returns `(b, n)`.
    pub fn sdf(&self, latents: &Tensor, points: &Tensor, progress: f64) -> Result<Tensor> {
        self.sdf_impl(latents, points, progress, false)
    }

    /// [`FieldNet::sdf`] with the hypernetwork frozen: gradients reach the latents and the
    /// points, not the hypernetwork's weights (test-time fitting).
    pub fn sdf_frozen(&self, latents: &Tensor, points: &Tensor, progress: f64) -> Result<Tensor> {
        self.sdf_impl(latents, points, progress, true)
    }

    fn sdf_impl(
        &self,
        latents: &Tensor,
        points: &Tensor,
        progress: f64,
        frozen: bool,
    ) -> Result<Tensor> {
        let (b, n, three) = points.dims3().ctx("sdf points")?;
        let (bl, l) = latents.dims2().ctx("sdf latents")?;
        if three != 3 || bl != b || l != self.config.latent_dim {
            return Err(crate::Error::Invalid(format!(
                "sdf: points {:?} and latents {:?} do not match (latent dim {})",
                points.dims(),
                latents.dims(),
                self.config.latent_dim
            )));
        }
        let params = self.hyper.generate(latents, frozen)?;
        let x = positional_encoding(points, self.config.pe_bands, progress)?;
        let mut h = x;
        let layers = params.len();
        for (i, (w, bias)) in params.iter().enumerate() {
            // h: (b, n, in), w: (b, out, in), bias: (b, 1, out).
            h = h
                .matmul(&w.transpose(1, 2).ctx("sdf w^T")?)
                .ctx("sdf matmul")?
                .broadcast_add(bias)
                .ctx("sdf bias")?;
            if i + 1 < layers {
                h = h.relu().ctx("sdf relu")?;
            }
        }
        h.reshape((b, n)).ctx("sdf output")
    }

    /// All trainable variables of the hypernetwork, with stable names.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        self.hyper.named_vars()
    }
}

/// Per-instance pose parameters as tensors: twists `(b, 6)` and scales `(b, 3)`.
/// Maps `points` `(b, n, 3)` (part frame) to the canonical frame: `x' = a ⊙ (R x + t)`.
pub fn to_canonical(points: &Tensor, twists: &Tensor, scales: &Tensor) -> Result<Tensor> {
    let (rot, trans) = se3_exp_tensor(twists)?;
    apply_pose(points, &rot, &trans, scales)
}

/// `f32` tensor from `f64` values (the one named crossing from geometry to tensors).
pub fn tensor_from_f64(values: &[f64], shape: &[usize], device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = values.iter().map(|&x| x as f32).collect();
    Tensor::from_vec(v, shape, device).ctx("tensor_from_f64")
}

/// `f64` values of a tensor (the crossing back).
pub fn f64_from_tensor(t: &Tensor) -> Result<Vec<f64>> {
    let v: Vec<f32> = t
        .to_dtype(DType::F32)
        .ctx("f64_from_tensor dtype")?
        .flatten_all()
        .ctx("f64_from_tensor flatten")?
        .to_vec1()
        .ctx("f64_from_tensor to_vec")?;
    Ok(v.into_iter().map(f64::from).collect())
}
