//! Hypernetworks: one small MLP head per parameter tensor of a target field, mapping a latent
//! code z to that tensor (Ha et al. 2017; the SIREN/DIF-Net `HyperNetwork` used by both
//! methods: specs `method-grasp-transfer.md` §2.4, `method-nfmp.md` §2.2).
//!
//! Head k of a weight tensor `(in, out)`: z → Linear → ReLU → … → Linear(·, in·out), reshaped
//! to `(B, in, out)`; of a bias: … → Linear(·, out) → `(B, out)`.
//!
//! Initialisation (official): hidden layers N(0, std = 2/fan_in) weights and U(±1/√fan_in)
//! biases; the last layer's weight is Kaiming-normal (fan_in, ReLU gain) / 100, i.e.
//! N(0, std = √(2/fan_in)/100); its bias is U(±1/in_target) for weight heads (in_target =
//! fan-in of the generated layer) and U(±1/fan_in) for bias heads.

use candle_core::{Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::init::var_of;
use crate::mlp::{Layer, MlpParams, mlp_forward, mlp_params};

/// Widths of the hypernetwork heads.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct HyperNetworkConfig {
    /// Latent code dimension.
    pub latent_dim: usize,
    /// Hidden widths of every head (may be empty: a linear head).
    pub hidden: Vec<usize>,
}

impl HyperNetworkConfig {
    /// Method A: 128 → 256 → 256 → numel.
    pub fn grasp_transfer() -> Self {
        Self {
            latent_dim: 128,
            hidden: vec![256, 256],
        }
    }

    /// Method B: 128 → 64 → 64 → 64 → numel.
    pub fn nfmp() -> Self {
        Self {
            latent_dim: 128,
            hidden: vec![64, 64, 64],
        }
    }
}

/// A hypernetwork for a target MLP with given layer dims. Build with [`hypernetwork`].
#[derive(Debug, Clone)]
pub struct HyperNetwork {
    config: HyperNetworkConfig,
    target: Vec<(usize, usize)>,
    weight_heads: Vec<MlpParams>,
    bias_heads: Vec<MlpParams>,
}

fn head(
    cfg: &HyperNetworkConfig,
    numel: usize,
    last_bias_bound: Option<f64>,
    vb: VarBuilder,
) -> Result<MlpParams> {
    let mut dims = vec![cfg.latent_dim];
    dims.extend(&cfg.hidden);
    // Hidden layers with the field initialisation, then the special last layer.
    let mut params = if dims.len() >= 2 {
        mlp_params(&dims, vb.clone())?
    } else {
        MlpParams { layers: vec![] }
    };
    let fan_in = *dims.last().unwrap_or(&cfg.latent_dim);
    let k = params.layers.len();
    let vbk = vb.pp(format!("layers.{k}"));
    let weight = vbk.get_with_hints(
        (fan_in, numel),
        "weight",
        Init::Randn {
            mean: 0.0,
            stdev: (2.0 / fan_in as f64).sqrt() / 100.0,
        },
    )?;
    let b = last_bias_bound.unwrap_or(1.0 / fan_in as f64);
    let bias = vbk.get_with_hints(numel, "bias", Init::Uniform { lo: -b, up: b })?;
    params.layers.push(Layer { weight, bias });
    Ok(params)
}

/// Builds one head per weight and bias of a target MLP with `(in, out)` layer dims `target`
/// (e.g. [`crate::FieldConfig::layer_dims`]). Variables: `layers.{k}.weight_head.*` and
/// `layers.{k}.bias_head.*` under `vb`.
pub fn hypernetwork(
    config: &HyperNetworkConfig,
    target: &[(usize, usize)],
    vb: VarBuilder,
) -> Result<HyperNetwork> {
    if target.is_empty() {
        candle_core::bail!("hypernetwork target has no layers");
    }
    let mut weight_heads = vec![];
    let mut bias_heads = vec![];
    for (k, &(i, o)) in target.iter().enumerate() {
        let vbk = vb.pp(format!("layers.{k}"));
        weight_heads.push(head(
            config,
            i * o,
            Some(1.0 / i as f64),
            vbk.pp("weight_head"),
        )?);
        bias_heads.push(head(config, o, None, vbk.pp("bias_head"))?);
    }
    Ok(HyperNetwork {
        config: config.clone(),
        target: target.to_vec(),
        weight_heads,
        bias_heads,
    })
}

impl HyperNetwork {
    /// Its configuration.
    pub fn config(&self) -> &HyperNetworkConfig {
        &self.config
    }

    /// The `(in, out)` layer dims it generates.
    pub fn target(&self) -> &[(usize, usize)] {
        &self.target
    }

    /// Number of generated numbers per instance (Σ in·out + out).
    pub fn generated_numel(&self) -> usize {
        self.target.iter().map(|(i, o)| i * o + o).sum()
    }

    /// All its variables.
    pub fn vars(&self) -> Result<Vec<Var>> {
        self.weight_heads
            .iter()
            .chain(&self.bias_heads)
            .flat_map(|h| h.tensors())
            .map(|t| var_of(&t))
            .collect()
    }

    /// Generates the target parameters. `z`: `(B, latent_dim)` → weights `(B, in, out)` and
    /// biases `(B, out)` per layer.
    pub fn forward(&self, z: &Tensor) -> Result<MlpParams> {
        let (b, l) = z.dims2()?;
        if l != self.config.latent_dim {
            candle_core::bail!(
                "hypernetwork expects latent dim {}, got {:?}",
                self.config.latent_dim,
                z.shape()
            );
        }
        let layers = self
            .target
            .iter()
            .zip(self.weight_heads.iter().zip(&self.bias_heads))
            .map(|(&(i, o), (wh, bh))| {
                Ok(Layer {
                    weight: mlp_forward(wh, z)?.reshape((b, i, o))?,
                    bias: mlp_forward(bh, z)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(MlpParams { layers })
    }
}
