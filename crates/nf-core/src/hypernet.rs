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

use crate::fused::Kernels;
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

/// A hypernetwork for a target MLP with given layer dims. Build with [`hypernetwork`].
#[derive(Debug, Clone)]
pub struct HyperNetwork {
    config: HyperNetworkConfig,
    target: Vec<(usize, usize)>,
    weight_heads: Vec<MlpParams>,
    bias_heads: Vec<MlpParams>,
    kernels: Kernels,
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
        kernels: Kernels::default(),
    })
}

impl HyperNetwork {
    /// This hypernetwork running `kernels` for its heads' last layers in
    /// [`HyperNetwork::forward`] (it is built with [`Kernels::FUSED`]).
    pub fn with_kernels(mut self, kernels: Kernels) -> Self {
        self.kernels = kernels;
        self
    }

    /// The kernels [`HyperNetwork::forward`] runs.
    pub fn kernels(&self) -> Kernels {
        self.kernels
    }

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

    /// The batch size B of codes `z` `(B, latent_dim)`; an error for any other shape.
    fn batch_of(&self, z: &Tensor) -> Result<usize> {
        let (b, l) = z.dims2()?;
        if l != self.config.latent_dim {
            candle_core::bail!(
                "hypernetwork expects latent dim {}, got {:?}",
                self.config.latent_dim,
                z.shape()
            );
        }
        Ok(b)
    }

    /// Generates the target parameters. `z`: `(B, latent_dim)` → weights `(B, in, out)` and
    /// biases `(B, out)` per layer.
    ///
    /// Each head's last layer runs as [`crate::fused::linear`] (for `f32` CPU tensors, unless
    /// it carries [`Kernels::PLAIN`]): the same values and gradients as
    /// [`HyperNetwork::forward_plain`], but no gradient is computed for a last-layer weight
    /// that does not track gradients (a frozen, detached hypernetwork).
    pub fn forward(&self, z: &Tensor) -> Result<MlpParams> {
        let b = self.batch_of(z)?;
        self.generate(b, |head| {
            head_forward(head, z, |x, w| self.kernels.linear(x, w))
        })
    }

    /// [`HyperNetwork::forward`] from candle's plain ops only (every head through
    /// [`mlp_forward`]), whatever its kernels.
    pub fn forward_plain(&self, z: &Tensor) -> Result<MlpParams> {
        let b = self.batch_of(z)?;
        self.generate(b, |head| mlp_forward(head, z))
    }

    /// The target parameters from `run(head)` per head (weight heads reshaped to
    /// `(B, in, out)`).
    fn generate(&self, b: usize, run: impl Fn(&MlpParams) -> Result<Tensor>) -> Result<MlpParams> {
        let layers = self
            .target
            .iter()
            .zip(self.weight_heads.iter().zip(&self.bias_heads))
            .map(|(&(i, o), (wh, bh))| {
                Ok(Layer {
                    weight: run(wh)?.reshape((b, i, o))?,
                    bias: run(bh)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(MlpParams { layers })
    }
}

/// One head on codes `z` `(B, latent)`: its hidden layers (candle ops, ReLU), then the last
/// layer as `last(h, W) + b`. With `last` = [`crate::fused::linear`] this is exactly
/// [`mlp_forward`] of the head, but the backward computes no gradient for a frozen W.
fn head_forward(
    head: &MlpParams,
    z: &Tensor,
    last: impl Fn(&Tensor, &Tensor) -> Result<Tensor>,
) -> Result<Tensor> {
    let n = head.layers.len();
    let Some(l) = head.layers.last() else {
        candle_core::bail!("hypernetwork head without layers");
    };
    let hidden = if n > 1 {
        let body = MlpParams {
            layers: head.layers[..n - 1].to_vec(),
        };
        mlp_forward(&body, z)?.relu()?
    } else {
        z.clone()
    };
    last(&hidden, &l.weight)?.broadcast_add(&l.bias)
}

impl HyperNetwork {
    /// The last-layer weight `(hidden, numel)` of every head (weight heads, then bias heads,
    /// layer by layer): the 98 % of the parameters that [`crate::HeadAdam`] updates.
    pub fn last_layer_weights(&self) -> Result<Vec<Var>> {
        self.weight_heads
            .iter()
            .chain(&self.bias_heads)
            .map(|h| match h.layers.last() {
                Some(l) => var_of(&l.weight),
                None => candle_core::bail!("hypernetwork head without layers"),
            })
            .collect()
    }

    /// [`HyperNetwork::forward`] with every head's last layer as the fused op of `adam`:
    /// the same values, gradients for the codes, hidden layers and last-layer biases as
    /// usual, and **each `backward()` through the result steps the last-layer weights with
    /// Adam** (no gradient is stored for them; see [`crate::HeadAdam`]).
    /// `z`: `(B, latent_dim)`; `f32` CPU only.
    pub fn forward_fused_adam(&self, z: &Tensor, adam: &crate::HeadAdam) -> Result<MlpParams> {
        let b = self.batch_of(z)?;
        self.generate(b, |head| head_forward(head, z, |h, w| adam.layer(h, w)))
    }
}

impl HyperNetworkConfig {
    /// Number of hypernetwork parameters for target layer dims `target` (Σ over the
    /// 2·layers heads of their weights and biases), without building it.
    pub fn param_count(&self, target: &[(usize, usize)]) -> usize {
        let mut hidden = vec![self.latent_dim];
        hidden.extend(&self.hidden);
        let body: usize = hidden.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        let last = *hidden.last().unwrap_or(&self.latent_dim);
        target
            .iter()
            .map(|&(i, o)| 2 * body + (last * i * o + i * o) + (last * o + o))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::FieldConfig;
    use crate::init::seeded_var_builder;
    use crate::mlp::batched_mlp;
    use crate::testing::{check_gradients, randn};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sizes_match_the_specs() {
        // The methods' sizes, written out here (their presets live in the method crates).
        let field = |in_dim, out_dim, n_bands, lipschitz| FieldConfig {
            in_dim,
            out_dim,
            hidden: vec![256; 4],
            n_bands,
            lipschitz,
        };
        let hyper_a = HyperNetworkConfig {
            latent_dim: 128,
            hidden: vec![256, 256],
        };
        let hyper_b = HyperNetworkConfig {
            latent_dim: 128,
            hidden: vec![64, 64, 64],
        };
        // Spec A §2.4: 206 337 generated numbers, ≈ 54.0 M hypernet parameters.
        let a = field(3, 1, 5, false).layer_dims();
        assert_eq!(a.iter().map(|(i, o)| i * o + o).sum::<usize>(), 206_337);
        let pa = hyper_a.param_count(&a) as f64;
        assert!((pa / 1e6 - 54.0).abs() < 0.05, "{pa}");
        // Spec B §2.2: motion MLP 17→…→6: 203 526 numbers, ≈ 13.4 M; 2-D deformation 200 706, ≈ 13.0 M.
        let m = field(1, 6, 8, true).layer_dims();
        assert_eq!(m.iter().map(|(i, o)| i * o + o).sum::<usize>(), 203_526);
        let pm = hyper_b.param_count(&m) as f64;
        assert!((pm / 1e6 - 13.4).abs() < 0.05, "{pm}");
        let d = field(2, 2, 2, true).layer_dims();
        assert_eq!(d.iter().map(|(i, o)| i * o + o).sum::<usize>(), 200_706);
        // The spec rounds this one to "≈ 13.0 M"; by hand: 10 heads × 16 576 body parameters
        // + 65 × 200 706 last-layer parameters = 13 211 650.
        assert_eq!(hyper_b.param_count(&d), 13_211_650);
    }

    fn std_of(t: &Tensor) -> Result<f64> {
        let v = t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()?;
        let m = v.iter().sum::<f64>() / v.len() as f64;
        Ok((v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt())
    }

    #[test]
    fn initialisation_follows_the_official_recipe() -> Result<()> {
        let vm = VarMap::new();
        let vb = seeded_var_builder(
            &vm,
            &mut ChaCha8Rng::seed_from_u64(1),
            DType::F32,
            &Device::Cpu,
        );
        let cfg = HyperNetworkConfig {
            latent_dim: 16,
            hidden: vec![64, 64],
        };
        let target = [(40usize, 64usize), (64, 1)];
        let h = hypernetwork(&cfg, &target, vb)?;
        assert_eq!(h.generated_numel(), 40 * 64 + 64 + 64 + 1);
        let vars = h.vars()?;
        assert_eq!(vars.len(), 2 * 2 * 3 * 2);
        let total: usize = vars.iter().map(|v| v.elem_count()).sum();
        assert_eq!(total, cfg.param_count(&target));
        assert_eq!(vm.all_vars().len(), vars.len());
        let w0 = &h.weight_heads[0];
        // Hidden: std 2/fan_in (16 → 0.125, 64 → 0.03125); last: √(2/64)/100.
        assert!((std_of(&w0.layers[0].weight)? / 0.125 - 1.0).abs() < 0.1);
        assert!((std_of(&w0.layers[1].weight)? / 0.03125 - 1.0).abs() < 0.05);
        let last = (2.0f64 / 64.0).sqrt() / 100.0;
        assert!((std_of(&w0.layers[2].weight)? / last - 1.0).abs() < 0.02);
        // Last biases: weight head U(±1/in_target) = ±1/40, bias head U(±1/64).
        let amax = |t: &Tensor| -> Result<f64> {
            t.abs()?.max_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()
        };
        let bw = amax(&w0.layers[2].bias)?;
        assert!(bw <= 1.0 / 40.0 && bw > 0.9 / 40.0, "{bw}");
        let bb = amax(&h.bias_heads[0].layers[2].bias)?;
        assert!(bb <= 1.0 / 64.0 && bb > 0.8 / 64.0, "{bb}");
        // Hidden biases U(±1/√fan_in).
        assert!(amax(&w0.layers[0].bias)? <= 0.25);
        Ok(())
    }

    #[test]
    fn gradients_through_generated_weights_match_central_differences() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, &mut rng, DType::F64, &Device::Cpu);
        let cfg = HyperNetworkConfig {
            latent_dim: 3,
            hidden: vec![4],
        };
        let h = hypernetwork(&cfg, &[(2, 3), (3, 1)], vb)?;
        // Larger last-layer weights than the /100 init, so the code matters in the test.
        for v in h.vars()? {
            let s = v.shape().clone();
            v.set(&randn(&mut rng, s, 0.5)?)?;
        }
        let z = Var::from_tensor(&randn(&mut rng, (2, 3), 1.0)?)?;
        let x = randn(&mut rng, (2, 5, 2), 1.0)?;
        let probe = randn(&mut rng, (2, 5, 1), 1.0)?;
        let mut vars = h.vars()?;
        vars.push(z.clone());
        let f = || (batched_mlp(&h.forward(z.as_tensor())?, &x)? * &probe)?.sum_all();
        check_gradients(&vars, f, 1e-6, 1e-6)?;
        Ok(())
    }
}
