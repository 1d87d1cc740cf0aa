//! The NFMP model (`NFSMP_Image` of the official code; spec `method-nfmp.md` §2.3):
//! scene rgb(x) = T(x + D_z(x)) with a shared template T (L = 8) and a generated deformation D_z (L = 2),
//! motion q(t) = M_z(t) with a generated motion field (L = 8); z is one learned 128-d code per
//! training demonstration, initialised to exactly 0.
//!
//! Coordinates: pixel (row, col) ↦ (row/H − 0.5, col/W − 0.5); colours value/255 − 0.5;
//! time t ↦ (t − t_start)/(t_end − t_start) − 0.5 ∈ [−0.5, 0.5].

use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use nf_core::{
    Field, FieldConfig, HyperNetwork, HyperNetworkConfig, field, hypernetwork, seeded_var_builder,
};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::NfmpConfig;
use crate::error::{Error, Result};

/// The `kind` tag of an NFMP checkpoint's config.
pub const MODEL_KIND: &str = "nfmp-image";

#[derive(Serialize, Deserialize)]
struct Envelope {
    kind: String,
    config: NfmpConfig,
}

/// A trained (or freshly initialised) NFMP model. All variables live in one [`VarMap`].
pub struct NfmpModel {
    config: NfmpConfig,
    varmap: VarMap,
    device: Device,
    template: Field,
    deform: Field,
    motion: Field,
    hyper_deform: HyperNetwork,
    hyper_motion: HyperNetwork,
    embeddings: Var,
}

impl std::fmt::Debug for NfmpModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NfmpModel")
            .field("config", &self.config)
            .finish()
    }
}

fn field_cfg(in_dim: usize, out_dim: usize, bands: usize, hidden: usize) -> FieldConfig {
    FieldConfig {
        in_dim,
        out_dim,
        hidden: vec![hidden; 4],
        n_bands: bands,
        lipschitz: true,
    }
}

/// The networks of a model, built from a variable builder (fresh, or detached copies).
struct Nets {
    template: Field,
    deform: Field,
    motion: Field,
    hyper_deform: HyperNetwork,
    hyper_motion: HyperNetwork,
}

impl Nets {
    fn build(config: &NfmpConfig, vb: &candle_nn::VarBuilder) -> Result<Self> {
        let h = config.hidden;
        let template = field(&field_cfg(2, 3, config.scene_bands, h), vb.pp("template"))?;
        let deform = field(&field_cfg(2, 2, config.deform_bands, h), vb.pp("deform"))?;
        let motion = field(
            &field_cfg(1, config.dof, config.motion_bands, h),
            vb.pp("motion"),
        )?;
        let hcfg = HyperNetworkConfig {
            latent_dim: config.latent_dim,
            hidden: vec![config.hyper_hidden; 3],
        };
        let hyper_deform =
            hypernetwork(&hcfg, &deform.config().layer_dims(), vb.pp("hyper_deform"))?;
        let hyper_motion =
            hypernetwork(&hcfg, &motion.config().layer_dims(), vb.pp("hyper_motion"))?;
        Ok(Self {
            template,
            deform,
            motion,
            hyper_deform,
            hyper_motion,
        })
    }
}

impl NfmpModel {
    /// A model with fresh weights drawn from `rng` and all codes zero.
    pub fn new(config: &NfmpConfig, rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        let varmap = VarMap::new();
        Self::build(config, varmap, rng, device)
    }

    fn build(
        config: &NfmpConfig,
        varmap: VarMap,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Self> {
        if config.latent_dim == 0
            || config.hidden == 0
            || config.hyper_hidden == 0
            || config.dof == 0
            || config.n_train == 0
        {
            return Err(Error::Config(format!("zero-sized model: {config:?}")));
        }
        if !config.joint_offset.is_empty() && config.joint_offset.len() != config.dof {
            return Err(Error::Config(format!(
                "joint offset of {} values for {} joints",
                config.joint_offset.len(),
                config.dof
            )));
        }
        if config.joint_offset.iter().any(|v| !v.is_finite()) {
            return Err(Error::Config(format!(
                "joint offset is not finite: {:?}",
                config.joint_offset
            )));
        }
        let vb = seeded_var_builder(&varmap, rng, DType::F32, device);
        let nets = Nets::build(config, &vb)?;
        let emb = vb.get_with_hints(
            (config.n_train, config.latent_dim),
            "embeddings",
            candle_nn::Init::Const(0.0),
        )?;
        let embeddings = nf_core::var_of(&emb)?;
        Ok(Self::assemble(config, varmap, device, nets, embeddings))
    }

    fn assemble(
        config: &NfmpConfig,
        varmap: VarMap,
        device: &Device,
        nets: Nets,
        embeddings: Var,
    ) -> Self {
        Self {
            config: config.clone(),
            varmap,
            device: device.clone(),
            template: nets.template,
            deform: nets.deform,
            motion: nets.motion,
            hyper_deform: nets.hyper_deform,
            hyper_motion: nets.hyper_motion,
            embeddings,
        }
    }

    /// The same model with every network weight detached (same storage, no gradient
    /// tracking): inference fits only its logits, so backpropagation then stops at the
    /// generated weights and the template's input instead of also computing the gradients of
    /// every hypernetwork and template weight. The codes are the same variable.
    pub(crate) fn frozen(&self) -> Result<Self> {
        let map: std::collections::HashMap<String, Tensor> = {
            let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
            data.iter()
                .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
                .collect()
        };
        let vb = candle_nn::VarBuilder::from_tensors(map, DType::F32, &self.device);
        let nets = Nets::build(&self.config, &vb)?;
        Ok(Self::assemble(
            &self.config,
            VarMap::new(),
            &self.device,
            nets,
            self.embeddings.clone(),
        ))
    }

    /// The configuration.
    pub fn config(&self) -> &NfmpConfig {
        &self.config
    }

    /// The device of every tensor.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// All variables.
    pub fn varmap(&self) -> &VarMap {
        &self.varmap
    }

    /// The training codes `(n_train, latent)`.
    pub fn embeddings(&self) -> &Var {
        &self.embeddings
    }

    /// The training codes as rows of `f32`.
    pub fn embedding_rows(&self) -> Result<Vec<Vec<f32>>> {
        Ok(self.embeddings.as_tensor().to_vec2::<f32>()?)
    }

    /// Every variable except the codes (the "networks" parameter group).
    pub(crate) fn network_vars(&self) -> Vec<Var> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut named: Vec<(&String, &Var)> = data
            .iter()
            .filter(|(k, _)| k.as_str() != "embeddings")
            .collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        named.into_iter().map(|(_, v)| v.clone()).collect()
    }

    /// Scene colours and deformations for codes `z` `(B, latent)` at pixel coordinates `x` `(B, N, 2)`:
    /// returns (rgb `(B, N, 3)`, Δx `(B, N, 2)`). `alpha_scene`/`alpha_deform` are the coarse-to-fine α of each field.
    pub fn scene(
        &self,
        z: &Tensor,
        x: &Tensor,
        alpha_scene: f64,
        alpha_deform: f64,
    ) -> Result<(Tensor, Tensor)> {
        let (b, _) = z.dims2()?;
        let (bx, _, d) = x.dims3()?;
        if bx != b || d != 2 {
            return Err(Error::Config(format!(
                "scene: {b} codes for points of shape {:?}",
                x.shape()
            )));
        }
        let params = self.hyper_deform.forward(z)?;
        let dx = self.deform.forward_generated(&params, x, alpha_deform)?;
        let rgb = self.template.forward(&x.add(&dx)?, alpha_scene)?;
        Ok((rgb, dx))
    }

    /// Joint values for codes `z` `(B, latent)` at centred times `t` `(B, T, 1)` → `(B, T, dof)`:
    /// the generated motion field plus [`NfmpConfig::joint_offset`].
    pub fn motion(&self, z: &Tensor, t: &Tensor, alpha: f64) -> Result<Tensor> {
        let params = self.hyper_motion.forward(z)?;
        let q = self.motion.forward_generated(&params, t, alpha)?;
        if self.config.joint_offset.is_empty() {
            return Ok(q);
        }
        let off: Vec<f32> = self.config.joint_offset.iter().map(|&v| v as f32).collect();
        let off = Tensor::from_vec(off, (1, 1, self.config.dof), &self.device)?;
        Ok(q.broadcast_add(&off)?)
    }

    /// All bands on (evaluation): α for the scene, deformation and motion fields.
    pub fn full_alphas(&self) -> (f64, f64, f64) {
        (
            self.config.scene_bands as f64,
            self.config.deform_bands as f64,
            self.config.motion_bands as f64,
        )
    }

    /// Saves the model as an nf-core checkpoint (`path` = weights, `path.json` beside it = config).
    pub fn save(&self, path: &Path) -> Result<()> {
        let env = Envelope {
            kind: MODEL_KIND.to_string(),
            config: self.config.clone(),
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(crate::error::io("creating", dir))?;
        }
        nf_core::checkpoint::save(path, &self.varmap, &env).map_err(|e| Error::Model {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Loads a model saved by [`NfmpModel::save`]; a checkpoint of another kind or shape is an error naming the file.
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let model_err = |message: String| Error::Model {
            path: path.to_path_buf(),
            message,
        };
        let env: Envelope =
            nf_core::checkpoint::read_config(path).map_err(|e| model_err(e.to_string()))?;
        if env.kind != MODEL_KIND {
            return Err(model_err(format!(
                "checkpoint of kind `{}`, expected `{MODEL_KIND}`",
                env.kind
            )));
        }
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let model = Self::new(&env.config, &mut rng, device)?;
        nf_core::checkpoint::load(path, &model.varmap, &env)
            .map_err(|e| model_err(e.to_string()))?;
        Ok(model)
    }

    /// Copies of every variable's value, to restore the best validated state.
    pub(crate) fn snapshot(&self) -> Result<Vec<(String, Tensor)>> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        Ok(data
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
            .collect::<candle_core::Result<Vec<_>>>()?)
    }

    /// Restores a [`NfmpModel::snapshot`].
    pub(crate) fn restore(&self, snap: &[(String, Tensor)]) -> Result<()> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        for (k, t) in snap {
            if let Some(v) = data.get(k) {
                v.set(t)?;
            }
        }
        Ok(())
    }
}
