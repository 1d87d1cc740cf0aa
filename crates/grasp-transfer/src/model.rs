//! The self-aligning part model (method spec §2): a hypernetwork maps a per-instance latent to
//! the weights of a ReLU SDF MLP with a BARF coarse-to-fine positional encoding; every instance
//! owns an se(3) twist and a per-axis scale through which its points enter the field.
//!
//! Paper A (Tekden et al., RA-L 2023), thesis §3.2 Eq. 3.1–3.3; DIF-Net/SIREN hypernetwork;
//! BARF (Lin et al., ICCV 2021) for the mask.
//!
//! Everything here is assembled from the shared crates:
//! - the hypernetwork is [`nf_core::hypernetwork`] with [`ModelConfig::hyper_config`]
//!   ([`ModelConfig::full`] for the paper's size: 128 → 256 → 256 → numel) and the official
//!   initialisation (spec §2.4) over the layer dims of [`ModelConfig::field_config`];
//! - the encoding is [`nf_core::PositionalEncoding`] (fused kernel for `f32` CPU tensors), its
//!   α from [`nf_core::WindowSchedule`] ([`ModelConfig::schedule`]);
//! - the generated MLP runs through [`nf_core::fused::fused_mlp`] (the fused CPU kernel for
//!   `f32` CPU tensors);
//! - the pose is [`lie::tensor::se3_exp_parts`] and [`nf_core::fused::pose_transform`]
//!   (x' = a ⊙ (R x + t)); the clamped-L1 losses are [`nf_core::fused::Loss`] (train.rs,
//!   transfer.rs).
//!
//! Numerical differences from the crate's former local copies (same maths, measured effect in
//! `docs/experiments.md`): the fused MLP's ReLU derivative at exactly 0 is 0 (candle's is 1);
//! the exp map uses `lie`'s closed form above θ² = 1 and a 7-term series below it (the official
//! code, and the former copy, a 11-term series everywhere: equal to f32 rounding for θ < 3); the
//! initial weights are drawn per variable from streams of the seed (same distributions, other
//! values); summation orders differ.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use nf_core::{
    FieldConfig, HyperNetwork, HyperNetworkConfig, PositionalEncoding, WindowSchedule,
    hypernetwork, seeded_var_builder,
};
use rand_chacha::ChaCha8Rng;

use crate::config::ModelConfig;
use crate::error::{Result, TensorContext};

/// Variable-name prefix of the hypernetwork inside checkpoints.
const HYPER_PREFIX: &str = "hyper";

/// A hypernetwork plus its configuration; the per-instance parameters (latents, twists,
/// scales) live outside, in training or transfer state.
pub struct FieldNet {
    /// Model shape.
    pub config: ModelConfig,
    hyper: HyperNetwork,
    /// The variables (sorted by name); empty for a [`FieldNet::frozen`] copy.
    vars: Vec<(String, Var)>,
    device: Device,
}

impl FieldNet {
    /// A freshly initialised network (method spec §2.4 initialisation, drawn from `rng`).
    pub fn new(config: &ModelConfig, rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, rng, DType::F32, device);
        let hyper = hypernetwork(
            &config.hyper_config(),
            &config.field_config().layer_dims(),
            vb.pp(HYPER_PREFIX),
        )
        .ctx("building the hypernetwork")?;
        let mut vars: Vec<(String, Var)> = varmap
            .data()
            .lock()
            .map_err(|_| crate::Error::Poisoned)?
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(Self {
            config: config.clone(),
            hyper,
            vars,
            device: device.clone(),
        })
    }

    /// A copy whose hypernetwork weights are detached tensors (sharing storage with `self`, so
    /// it sees in-place updates): gradients reach the latents and the points, never the
    /// hypernetwork (test-time fitting with the hypernetwork frozen, spec §5). It has no
    /// variables ([`FieldNet::named_vars`] is empty).
    pub fn frozen(&self) -> Result<Self> {
        let tensors: HashMap<String, Tensor> = self
            .vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
            .collect();
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &self.device);
        let hyper = hypernetwork(
            &self.config.hyper_config(),
            &self.config.field_config().layer_dims(),
            vb.pp(HYPER_PREFIX),
        )
        .ctx("freezing the hypernetwork")?;
        Ok(Self {
            config: self.config.clone(),
            hyper,
            vars: Vec::new(),
            device: self.device.clone(),
        })
    }

    /// SDF of points already in the canonical frame.
    ///
    /// `latents`: `(b, latent_dim)`; `points`: `(b, n, 3)` canonical frame; `alpha`: the
    /// coarse-to-fine mask parameter ([`ModelConfig::schedule`]; [`ModelConfig::all_bands`]
    /// for all bands on). Returns `(b, n)`.
    pub fn sdf(&self, latents: &Tensor, points: &Tensor, alpha: f64) -> Result<Tensor> {
        let (b, n, _) = self.check(latents, points)?;
        let params = self.hyper.forward(latents).ctx("hypernetwork")?;
        self.mlp(&params, points, alpha, b, n)
    }

    /// [`FieldNet::sdf`] for a training step: with `heads`, the hypernetwork heads' last
    /// layers run as nf-core's fused [`nf_core::HeadAdam`] op, so **the backward of a
    /// loss built on the result steps those weights with Adam** (no gradient is stored for
    /// them); without, the same as [`FieldNet::sdf`]. Shapes as [`FieldNet::sdf`].
    pub fn sdf_training(
        &self,
        latents: &Tensor,
        points: &Tensor,
        alpha: f64,
        heads: Option<&nf_core::HeadAdam>,
    ) -> Result<Tensor> {
        let Some(heads) = heads else {
            return self.sdf(latents, points, alpha);
        };
        let (b, n, _) = self.check(latents, points)?;
        let params = self
            .hyper
            .forward_fused_adam(latents, heads)
            .ctx("hypernetwork (head adam)")?;
        self.mlp(&params, points, alpha, b, n)
    }

    /// The hypernetwork.
    pub fn hypernetwork(&self) -> &HyperNetwork {
        &self.hyper
    }

    fn check(&self, latents: &Tensor, points: &Tensor) -> Result<(usize, usize, usize)> {
        let (b, n, three) = points.dims3().ctx("sdf points")?;
        let (bl, l) = latents.dims2().ctx("sdf latents")?;
        if three != 3 || bl != b || l != self.config.latent_dim {
            return Err(crate::Error::ShapeMismatch {
                what: "sdf points (b, n, 3) and latents (b, l)",
                expected: format!(
                    "points (b, n, 3) and latents (b, {})",
                    self.config.latent_dim
                ),
                found: format!(
                    "points {:?} and latents {:?}",
                    points.dims(),
                    latents.dims()
                ),
            });
        }
        Ok((b, n, three))
    }

    fn mlp(
        &self,
        params: &nf_core::MlpParams,
        points: &Tensor,
        alpha: f64,
        b: usize,
        n: usize,
    ) -> Result<Tensor> {
        let x = self
            .config
            .encoding()
            .forward(points, alpha)
            .ctx("encoding")?;
        nf_core::fused::fused_mlp(params, &x)
            .ctx("generated sdf mlp")?
            .reshape((b, n))
            .ctx("sdf output")
    }

    /// All trainable variables of the hypernetwork with their checkpoint names
    /// (`hyper.layers.{k}.{weight,bias}_head.layers.{j}.{weight,bias}`), sorted by name.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        self.vars.clone()
    }

    /// Number of trainable scalars.
    pub fn num_parameters(&self) -> usize {
        self.vars.iter().map(|(_, v)| v.elem_count()).sum()
    }
}

impl ModelConfig {
    /// The generated SDF network as an [`nf_core::FieldConfig`]: 3 → Γ (L = `pe_bands`) →
    /// `hidden` × (`hidden_layers` + 1) → 1, no Lipschitz normalisation
    /// ([`ModelConfig::full`]: 3 → Γ (L = 5, width 33) → 256 ×4 → 1, spec §2.3).
    pub fn field_config(&self) -> FieldConfig {
        FieldConfig {
            in_dim: 3,
            out_dim: 1,
            hidden: vec![self.hidden; self.hidden_layers + 1],
            n_bands: self.pe_bands,
            lipschitz: false,
        }
    }

    /// The hypernetwork heads: `latent_dim → hyper_hidden → hyper_hidden → numel`
    /// ([`ModelConfig::full`]: 128 → 256 → 256 → numel, spec §2.4).
    pub fn hyper_config(&self) -> HyperNetworkConfig {
        HyperNetworkConfig {
            latent_dim: self.latent_dim,
            hidden: vec![self.hyper_hidden; 2],
        }
    }

    /// The positional encoding of the SDF input.
    pub fn encoding(&self) -> PositionalEncoding {
        PositionalEncoding::new(3, self.pe_bands)
    }

    /// The coarse-to-fine schedule stretched over `epochs` (quirk 5: the official code divides
    /// by 2000, its epoch count; window [0.1, 0.5] of the run).
    pub fn schedule(epochs: usize) -> WindowSchedule {
        WindowSchedule {
            total_epochs: epochs.max(1) as f64,
            ..WindowSchedule::default()
        }
    }

    /// α with every band fully on (test time, spec §5: the official code passes epoch 2000).
    pub fn all_bands(&self) -> f64 {
        self.pe_bands as f64
    }
}

/// Per-instance pose parameters as tensors: twists `(b, 6)` ⟨ω, u⟩ and scales `(b, 3)` (or
/// `(b, 1)`, isotropic). Maps `points` `(b, n, 3)` (part frame) to the canonical frame:
/// `x' = a ⊙ (R x + t)` with `(R, t) = exp(ξ)` ([`lie::tensor::se3_exp_parts`]), applied by
/// [`nf_core::fused::pose_transform`] (one fused op for `f32` CPU tensors). Returns `(b, n, 3)`.
pub fn to_canonical(points: &Tensor, twists: &Tensor, scales: &Tensor) -> Result<Tensor> {
    let (b, _, _) = points.dims3().ctx("to_canonical points")?;
    let (bs, k) = scales.dims2().ctx("to_canonical scales")?;
    if bs != b || !(k == 1 || k == 3) {
        return Err(crate::Error::ShapeMismatch {
            what: "to_canonical scales",
            expected: format!("({b}, 1) or ({b}, 3) for points {:?}", points.dims()),
            found: format!("{:?}", scales.dims()),
        });
    }
    let (rot, trans) = lie::tensor::se3_exp_parts(twists).ctx("se3 exp")?;
    nf_core::fused::pose_transform(points, &rot, &trans, scales).ctx("pose transform")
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn paper_shapes_are_the_specs() {
        // Spec §2.3–2.4, written out: 3 → Γ (L = 5) → 256 ×4 → 1 without Lipschitz
        // normalisation; heads 128 → 256 → 256 → numel.
        let full = ModelConfig::full();
        let field = FieldConfig {
            in_dim: 3,
            out_dim: 1,
            hidden: vec![256; 4],
            n_bands: 5,
            lipschitz: false,
        };
        assert_eq!(full.field_config(), field);
        let hyper = HyperNetworkConfig {
            latent_dim: 128,
            hidden: vec![256, 256],
        };
        assert_eq!(full.hyper_config(), hyper);
        // Independent count: 33→256→256→256→256→1 generates 206 337 numbers per instance.
        let dims = full.field_config().layer_dims();
        assert_eq!(
            dims,
            vec![(33, 256), (256, 256), (256, 256), (256, 256), (256, 1)]
        );
        assert_eq!(dims.iter().map(|(i, o)| i * o + o).sum::<usize>(), 206_337);
        // The quick model: same depth and encoding, width 64.
        let q = ModelConfig::quick().field_config().layer_dims();
        assert_eq!(q, vec![(33, 64), (64, 64), (64, 64), (64, 64), (64, 1)]);
    }

    #[test]
    fn parameter_count_follows_the_head_formula() {
        // Per head: (latent·h + h) + (h·h + h) + (h·numel + numel), one head per weight and
        // per bias of the generated MLP (spec §2.4), counted by hand here.
        let c = ModelConfig::smoke();
        let net = FieldNet::new(&c, &mut ChaCha8Rng::seed_from_u64(0), &Device::Cpu).unwrap();
        let (l, h) = (c.latent_dim, c.hyper_hidden);
        let expect: usize = c
            .field_config()
            .layer_dims()
            .iter()
            .flat_map(|&(i, o)| [i * o, o])
            .map(|numel| (l * h + h) + (h * h + h) + (h * numel + numel))
            .sum();
        assert_eq!(net.num_parameters(), expect);
        assert!(net.frozen().unwrap().named_vars().is_empty());
    }

    #[test]
    fn frozen_copy_gives_the_same_values_and_no_hypernetwork_gradient() {
        let c = ModelConfig::smoke();
        let dev = Device::Cpu;
        let net = FieldNet::new(&c, &mut ChaCha8Rng::seed_from_u64(3), &dev).unwrap();
        let frozen = net.frozen().unwrap();
        let z = Var::from_tensor(
            &Tensor::from_vec(
                (0..2 * c.latent_dim)
                    .map(|k| ((k as f32) * 0.37).sin() * 0.3)
                    .collect::<Vec<_>>(),
                (2, c.latent_dim),
                &dev,
            )
            .unwrap(),
        )
        .unwrap();
        let x = Tensor::from_vec(
            (0..2 * 5 * 3)
                .map(|k| ((k as f32) * 0.71).cos() * 0.4)
                .collect::<Vec<_>>(),
            (2, 5, 3),
            &dev,
        )
        .unwrap();
        let a = net.sdf(z.as_tensor(), &x, c.all_bands()).unwrap();
        let b = frozen.sdf(z.as_tensor(), &x, c.all_bands()).unwrap();
        let (a, b): (Vec<f32>, Vec<f32>) = (
            a.flatten_all().unwrap().to_vec1().unwrap(),
            b.flatten_all().unwrap().to_vec1().unwrap(),
        );
        assert_eq!(a, b);
        let grads = frozen
            .sdf(z.as_tensor(), &x, c.all_bands())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(grads.get(z.as_tensor()).is_some());
        for (name, v) in net.named_vars() {
            assert!(grads.get(v.as_tensor()).is_none(), "{name} got a gradient");
        }
        // The trainable copy does give them gradients.
        let grads = net
            .sdf(z.as_tensor(), &x, c.all_bands())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(
            net.named_vars()
                .iter()
                .all(|(_, v)| grads.get(v.as_tensor()).is_some())
        );
    }

    #[test]
    fn to_canonical_matches_f64_geometry() {
        // Independent truth: lie's f64 exp map and nalgebra, x' = a ⊙ (R x + t).
        let xis = [
            [0.3, -0.2, 0.5, 0.1, 0.4, -0.3],
            [0.0, 0.0, 0.0, 0.2, 0.0, 0.1],
            [1.2, 0.4, -0.9, -0.3, 0.2, 0.7],
        ];
        let scales = [[1.1, 0.9, 1.3], [1.0, 1.0, 1.0], [0.7, 1.4, 0.8]];
        let pts = [[0.3, -0.1, 0.2], [-0.4, 0.5, 0.1]];
        let dev = Device::Cpu;
        let xi_t = tensor_from_f64(&xis.concat(), &[3, 6], &dev).unwrap();
        let s_t = tensor_from_f64(&scales.concat(), &[3, 3], &dev).unwrap();
        let mut flat = Vec::new();
        for _ in 0..3 {
            flat.extend(pts.concat());
        }
        let p_t = tensor_from_f64(&flat, &[3, 2, 3], &dev).unwrap();
        let got = f64_from_tensor(&to_canonical(&p_t, &xi_t, &s_t).unwrap()).unwrap();
        for (i, xi) in xis.iter().enumerate() {
            let g = lie::se3::exp(&nalgebra::Vector6::from_column_slice(xi));
            for (k, p) in pts.iter().enumerate() {
                let q = g * nalgebra::Point3::new(p[0], p[1], p[2]);
                for a in 0..3 {
                    let want = q[a] * scales[i][a];
                    let v = got[(i * 2 + k) * 3 + a];
                    assert!((v - want).abs() < 1e-5, "{i} {k} {a}: {v} vs {want}");
                }
            }
        }
    }

    #[test]
    fn pose_gradient_matches_central_differences() {
        // d/dξ and d/da of Σ c · (a ⊙ (R p + t)), autograd vs central differences (f64).
        let dev = Device::Cpu;
        let xi0 = [0.4f64, -0.3, 0.2, 0.1, -0.2, 0.3];
        let p = Tensor::from_vec(vec![0.3f64, -0.1, 0.2, -0.4, 0.5, 0.1], (1, 2, 3), &dev).unwrap();
        let c = Tensor::from_vec(vec![1.0f64, 2.0, -1.0, 0.5, -0.3, 0.7], (1, 2, 3), &dev).unwrap();
        let s0 = [1.1f64, 0.9, 1.3];
        let f = |xi: &[f64], s: &[f64]| -> Tensor {
            let xi = Tensor::from_vec(xi.to_vec(), (1, 6), &dev).unwrap();
            let s = Tensor::from_vec(s.to_vec(), (1, 3), &dev).unwrap();
            (to_canonical(&p, &xi, &s).unwrap() * &c)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let xv = Var::from_tensor(&Tensor::from_vec(xi0.to_vec(), (1, 6), &dev).unwrap()).unwrap();
        let sv = Var::from_tensor(&Tensor::from_vec(s0.to_vec(), (1, 3), &dev).unwrap()).unwrap();
        let y = (to_canonical(&p, xv.as_tensor(), sv.as_tensor()).unwrap() * &c)
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = y.backward().unwrap();
        let gx: Vec<f64> = grads
            .get(xv.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let gs: Vec<f64> = grads
            .get(sv.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let h = 1e-6;
        let val = |t: Tensor| t.to_scalar::<f64>().unwrap();
        for k in 0..6 {
            let (mut a, mut b) = (xi0, xi0);
            a[k] += h;
            b[k] -= h;
            let fd = (val(f(&a, &s0)) - val(f(&b, &s0))) / (2.0 * h);
            assert!((fd - gx[k]).abs() < 1e-6, "twist {k}: {} vs {fd}", gx[k]);
        }
        for k in 0..3 {
            let (mut a, mut b) = (s0, s0);
            a[k] += h;
            b[k] -= h;
            let fd = (val(f(&xi0, &a)) - val(f(&xi0, &b))) / (2.0 * h);
            assert!((fd - gs[k]).abs() < 1e-6, "scale {k}: {} vs {fd}", gs[k]);
        }
    }

    #[test]
    fn schedule_matches_the_spec_epochs() {
        // Spec §2.3 with 2000 epochs: < 200 only xyz; band k ramps over 200+160k … 360+160k.
        let s = ModelConfig::schedule(2000);
        let w = |e: f64| nf_core::band_weights(s.alpha(e, 5), 5);
        assert!(w(199.0).iter().all(|&x| x == 0.0));
        let mid = w(280.0);
        assert!((mid[0] - 0.5).abs() < 1e-12 && mid[1] == 0.0);
        assert!(w(1000.0).iter().all(|&x| (x - 1.0).abs() < 1e-12));
        let b = w(520.0);
        assert!((b[1] - 1.0).abs() < 1e-12 && b[2].abs() < 1e-12);
        // Stretched: 250 epochs → the same fractions.
        let q = ModelConfig::schedule(250);
        assert!((q.alpha(35.0, 5) - s.alpha(280.0, 5)).abs() < 1e-12);
        assert!(
            nf_core::band_weights(ModelConfig::full().all_bands(), 5)
                .iter()
                .all(|&x| x == 1.0)
        );
    }
}
