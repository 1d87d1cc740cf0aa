//! The hypernetwork (method spec §2.4, DIF-Net/SIREN `HyperNetwork`): one MLP head per parameter
//! tensor of the SDF MLP, `latent → hyper_hidden → hyper_hidden → numel` (ReLU, linear output).
//!
//! Initialisation as the official code: every linear layer's weight N(0, std = 2/fan_in) (the
//! official code's std, not variance), bias U(±1/√fan_in); then each head's last weight is
//! Kaiming-normal/100 and its bias U(±1/in_main) for weight heads (in_main = fan-in of the
//! generated layer) or U(±1/hidden) for bias heads.
//! Local to this crate until `nf-core`'s hypernetwork heads land.

use candle_core::{Device, Tensor, Var};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::ModelConfig;
use crate::error::{Result, TensorContext};

/// One linear layer `y = x Wᵀ + b`.
struct Linear {
    w: Var,
    b: Var,
}

impl Linear {
    fn forward(&self, x: &Tensor, frozen: bool) -> Result<Tensor> {
        // A frozen layer uses detached weights, so backprop does not compute their gradients
        // (at test time only the latents need them).
        let (w, b) = if frozen {
            (self.w.as_tensor().detach(), self.b.as_tensor().detach())
        } else {
            (self.w.as_tensor().clone(), self.b.as_tensor().clone())
        };
        x.matmul(&w.t().ctx("linear t")?)
            .ctx("linear matmul")?
            .broadcast_add(&b)
            .ctx("linear bias")
    }
}

/// The heads and the shapes of the generated SDF MLP.
pub struct HyperNetwork {
    heads: Vec<[Linear; 3]>,
    /// `(out, in)` of each generated linear layer, input to output.
    layer_shapes: Vec<(usize, usize)>,
}

fn var(values: Vec<f32>, shape: &[usize], dev: &Device) -> Result<Var> {
    Var::from_tensor(&Tensor::from_vec(values, shape, dev).ctx("hyper init")?).ctx("hyper var")
}

fn normal(rng: &mut ChaCha8Rng, n: usize, std: f64) -> Vec<f32> {
    let d = Normal::new(0.0, std).expect("std is positive and finite");
    (0..n).map(|_| d.sample(rng) as f32).collect()
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f64) -> Vec<f32> {
    (0..n)
        .map(|_| rng.random_range(-bound..=bound) as f32)
        .collect()
}

impl HyperNetwork {
    /// Initialised heads for `config`.
    pub fn new(config: &ModelConfig, rng: &mut ChaCha8Rng, dev: &Device) -> Result<Self> {
        let mut layer_shapes = vec![(config.hidden, config.input_dim())];
        for _ in 0..config.hidden_layers {
            layer_shapes.push((config.hidden, config.hidden));
        }
        layer_shapes.push((1, config.hidden));
        let hh = config.hyper_hidden;
        let mut heads = Vec::new();
        for &(out, inp) in &layer_shapes {
            for is_bias in [false, true] {
                let numel = if is_bias { out } else { out * inp };
                let mut layers = Vec::new();
                for (fan_in, fan_out, last) in [
                    (config.latent_dim, hh, false),
                    (hh, hh, false),
                    (hh, numel, true),
                ] {
                    let w = if last {
                        normal(rng, fan_out * fan_in, (2.0 / fan_in as f64).sqrt() / 100.0)
                    } else {
                        normal(rng, fan_out * fan_in, 2.0 / fan_in as f64)
                    };
                    let bound = if !last {
                        1.0 / (fan_in as f64).sqrt()
                    } else if is_bias {
                        1.0 / hh as f64
                    } else {
                        1.0 / inp as f64
                    };
                    let b = uniform(rng, fan_out, bound);
                    layers.push(Linear {
                        w: var(w, &[fan_out, fan_in], dev)?,
                        b: var(b, &[fan_out], dev)?,
                    });
                }
                let [l0, l1, l2]: [Linear; 3] = layers
                    .try_into()
                    .unwrap_or_else(|_| unreachable!("three layers were pushed"));
                heads.push([l0, l1, l2]);
            }
        }
        Ok(Self {
            heads,
            layer_shapes,
        })
    }

    /// Generated parameters for `latents` `(b, latent_dim)`: per SDF layer a weight `(b, out, in)`
    /// and a bias `(b, 1, out)`. With `frozen`, no gradient flows to the hypernetwork's own
    /// weights (only to the latents).
    pub fn generate(&self, latents: &Tensor, frozen: bool) -> Result<Vec<(Tensor, Tensor)>> {
        let (b, _) = latents.dims2().ctx("generate latents")?;
        let mut out = Vec::new();
        for (k, &(o, i)) in self.layer_shapes.iter().enumerate() {
            let run = |head: &[Linear; 3]| -> Result<Tensor> {
                let h = head[0].forward(latents, frozen)?.relu().ctx("head relu")?;
                let h = head[1].forward(&h, frozen)?.relu().ctx("head relu")?;
                head[2].forward(&h, frozen)
            };
            let w = run(&self.heads[2 * k])?
                .reshape((b, o, i))
                .ctx("generated w")?;
            let bias = run(&self.heads[2 * k + 1])?
                .reshape((b, 1, o))
                .ctx("generated b")?;
            out.push((w, bias));
        }
        Ok(out)
    }

    /// Number of trainable scalars.
    pub fn num_parameters(&self) -> usize {
        self.named_vars().iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// All variables with stable names `hyper.<head>.<layer>.{w,b}`.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut v = Vec::new();
        for (h, head) in self.heads.iter().enumerate() {
            for (l, lin) in head.iter().enumerate() {
                v.push((format!("hyper.{h}.{l}.w"), lin.w.clone()));
                v.push((format!("hyper.{h}.{l}.b"), lin.b.clone()));
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn paper_sizes() {
        // Spec §2.4: generated sizes 8448, 256, 65536, 256, …, 256, 1 → 206 337 per instance;
        // hypernetwork ≈ 54.0 M parameters with latent 128.
        let cfg = ModelConfig::full();
        let mut shapes = vec![(cfg.hidden, cfg.input_dim())];
        for _ in 0..cfg.hidden_layers {
            shapes.push((cfg.hidden, cfg.hidden));
        }
        shapes.push((1, cfg.hidden));
        let generated: usize = shapes.iter().map(|(o, i)| o * i + o).sum();
        assert_eq!(generated, 206_337);
        let params: usize = shapes
            .iter()
            .flat_map(|&(o, i)| [o * i, o])
            .map(|numel| (128 * 256 + 256) + (256 * 256 + 256) + (256 * numel + numel))
            .sum();
        assert!((params as f64 / 1e6 - 54.0).abs() < 0.1, "{params}");
        // The small preset builds and its count follows the same formula.
        let small = ModelConfig::smoke();
        let net =
            HyperNetwork::new(&small, &mut ChaCha8Rng::seed_from_u64(0), &Device::Cpu).unwrap();
        let mut s2 = vec![(small.hidden, small.input_dim())];
        for _ in 0..small.hidden_layers {
            s2.push((small.hidden, small.hidden));
        }
        s2.push((1, small.hidden));
        let (l, h) = (small.latent_dim, small.hyper_hidden);
        let expect: usize = s2
            .iter()
            .flat_map(|&(o, i)| [o * i, o])
            .map(|numel| (l * h + h) + (h * h + h) + (h * numel + numel))
            .sum();
        assert_eq!(net.num_parameters(), expect);
    }
}
