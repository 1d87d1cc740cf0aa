//! The NFMP model (`NFSMP_Image` of the official code; spec `method-nfmp.md` §2.3):
//! scene rgb(x) = T(x + D_z(x)) with a shared template T (L = 8) and a generated deformation D_z (L = 2),
//! motion q(t) = M_z(t) with a generated motion field (L = 8); z is one learned 128-d code per
//! training demonstration, initialised to exactly 0.
//!
//! Coordinates: pixel (row, col) ↦ (row/H − 0.5, col/W − 0.5); colours value/255 − 0.5;
//! time t ↦ (t − t_start)/(t_end − t_start) − 0.5 ∈ [−0.5, 0.5].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use nf_core::{
    Field, FieldConfig, HyperNetwork, HyperNetworkConfig, field, hypernetwork, seeded_var_builder,
};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{NfmpConfig, TrainConfig};
use crate::error::{Error, Result};

/// The `kind` tag of an NFMP checkpoint's config.
pub const MODEL_KIND: &str = "nfmp-image";

/// Largest latent size or network width a checkpoint may describe.
pub const MAX_WIDTH: usize = 1 << 14;
/// Most frequency bands of any field a checkpoint may describe.
pub const MAX_BANDS: usize = 32;
/// Most joints, image rows or columns a checkpoint may describe.
pub const MAX_DIM: usize = 1 << 13;
/// Most training demonstrations or trajectory steps a checkpoint may describe.
pub const MAX_COUNT: usize = 1 << 20;

#[derive(Serialize, Deserialize)]
struct Envelope {
    kind: String,
    config: NfmpConfig,
    /// Absent in models written before they recorded their training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    training: Option<TrainingRecord>,
}

/// How a model was trained: recorded in its checkpoint, so that a second training into the
/// same folder can tell the same run from another.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingRecord {
    /// The training configuration.
    pub config: TrainConfig,
    /// The seed of the training RNG.
    pub seed: u64,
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
    training: Option<TrainingRecord>,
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
            return Err(Error::ZeroSized {
                what: "model",
                settings: format!("{config:?}"),
            });
        }
        if !config.joint_offset.is_empty() && config.joint_offset.len() != config.dof {
            return Err(Error::JointOffsetLength {
                values: config.joint_offset.len(),
                dof: config.dof,
            });
        }
        if !config.joint_names.is_empty() && config.joint_names.len() != config.dof {
            return Err(Error::JointNames {
                names: config.joint_names.clone(),
                dof: config.dof,
            });
        }
        if config.joint_offset.iter().any(|v| !v.is_finite()) {
            return Err(Error::JointOffsetNotFinite {
                offset: config.joint_offset.clone(),
            });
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
            training: None,
        }
    }

    /// How it was trained, if recorded.
    pub fn training(&self) -> Option<&TrainingRecord> {
        self.training.as_ref()
    }

    /// Records how it was trained (saved with it).
    pub fn set_training(&mut self, record: TrainingRecord) {
        self.training = Some(record);
    }

    fn named_vars(&self) -> Vec<(String, Var)> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        data.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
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
        let dx = self.deformation(z, x, alpha_deform)?;
        let rgb = self.template.forward(&x.add(&dx)?, alpha_scene)?;
        Ok((rgb, dx))
    }

    /// The displacement Δx = D_z(x) `(B, n, 2)` of codes `z` `(B, latent)` at scene points `x`
    /// `(B, n, 2)` (the deformation field, its weights generated from each code).
    pub fn deformation(&self, z: &Tensor, x: &Tensor, alpha_deform: f64) -> Result<Tensor> {
        let (b, _) = z.dims2()?;
        let (bx, _, d) = x.dims3()?;
        if bx != b || d != 2 {
            return Err(Error::ShapeMismatch {
                what: "scene points",
                expected: format!("({b}, n, 2) for {b} codes"),
                found: format!("{:?}", x.dims()),
            });
        }
        let params = self.hyper_deform.forward(z)?;
        Ok(self.deform.forward_generated(&params, x, alpha_deform)?)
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

    /// Saves the model as a model folder `dir` (created if missing; see
    /// [`nf_core::checkpoint::save_dir`]: weights and config committed together by a manifest
    /// that hashes both, so a crash leaves the previous model or this one).
    pub fn save(&self, dir: &Path) -> Result<()> {
        let env = Envelope {
            kind: MODEL_KIND.to_string(),
            config: self.config.clone(),
            training: self.training.clone(),
        };
        nf_core::checkpoint::save_dir(dir, &self.named_vars(), &env).map_err(|e| Error::Model {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Loads a model saved by [`NfmpModel::save`] (a folder, or a file inside it), or an older
    /// single-file checkpoint (`<name>.safetensors` with `<name>.json` beside it); a
    /// checkpoint of another kind or shape, or a damaged one, is an error naming the file.
    ///
    /// Every file's length and hash are checked (the config's too, except in the older
    /// layout) and the sizes the config asks for are bounded (limits [`MAX_WIDTH`],
    /// [`MAX_BANDS`], [`MAX_DIM`], [`MAX_COUNT`]) and matched against the stored tensors
    /// before the model is allocated.
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let model_err = |message: String| Error::Model {
            path: path.to_path_buf(),
            message,
        };
        let checkpoint =
            nf_core::checkpoint::Checkpoint::open(path).map_err(|e| model_err(e.to_string()))?;
        let kind = checkpoint
            .config_value()
            .get("kind")
            .and_then(|k| k.as_str());
        if kind != Some(MODEL_KIND) {
            return Err(model_err(format!(
                "checkpoint of kind `{}`, expected `{MODEL_KIND}`",
                kind.unwrap_or("")
            )));
        }
        let env: Envelope = checkpoint.config().map_err(|e| model_err(e.to_string()))?;
        let shapes = checkpoint
            .tensor_shapes()
            .map_err(|e| model_err(e.to_string()))?;
        check_sizes(&env.config, &shapes).map_err(|reason| {
            model_err(format!(
                "`{}`: {reason}",
                checkpoint.config_path().display()
            ))
        })?;
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let mut model = Self::new(&env.config, &mut rng, device)?;
        checkpoint
            .load_vars(&model.named_vars(), &env)
            .map_err(|e| model_err(e.to_string()))?;
        model.training = env.training;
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

/// Weights, biases and (Lipschitz) bounds of a field of this shape.
fn field_param_count(c: &FieldConfig) -> usize {
    let layers = c.layer_dims();
    let bounds = if c.lipschitz { layers.len() } else { 0 };
    layers.iter().map(|&(i, o)| i * o + o).sum::<usize>() + bounds
}

/// Checks the sizes `config` asks for against the documented limits and the stored tensors
/// (`shapes`), so that building the model allocates no more than the file holds.
fn check_sizes(
    config: &NfmpConfig,
    shapes: &BTreeMap<String, Vec<usize>>,
) -> std::result::Result<(), String> {
    for (field, value, limit) in [
        ("latent_dim", config.latent_dim, MAX_WIDTH),
        ("hidden", config.hidden, MAX_WIDTH),
        ("hyper_hidden", config.hyper_hidden, MAX_WIDTH),
        ("scene_bands", config.scene_bands, MAX_BANDS),
        ("deform_bands", config.deform_bands, MAX_BANDS),
        ("motion_bands", config.motion_bands, MAX_BANDS),
        ("dof", config.dof, MAX_DIM),
        ("width", config.width, MAX_DIM),
        ("height", config.height, MAX_DIM),
        ("n_train", config.n_train, MAX_COUNT),
        ("steps", config.steps, MAX_COUNT),
    ] {
        if value > limit {
            return Err(format!(
                "the config asks for {field} = {value}, more than the limit {limit}"
            ));
        }
    }
    if !(config.t_start.is_finite() && config.t_end.is_finite() && config.t_end > config.t_start) {
        return Err(format!(
            "the time axis {} .. {} is not an increasing finite interval",
            config.t_start, config.t_end
        ));
    }
    let expected = vec![config.n_train, config.latent_dim];
    match shapes.get("embeddings") {
        Some(found) if *found == expected => {}
        Some(found) => {
            return Err(format!(
                "tensor `embeddings` has shape {found:?} but the config asks for {expected:?}"
            ));
        }
        None => return Err("tensor `embeddings` is missing".into()),
    }
    let h = config.hidden;
    let template = field_cfg(2, 3, config.scene_bands, h);
    let deform = field_cfg(2, 2, config.deform_bands, h);
    let motion = field_cfg(1, config.dof, config.motion_bands, h);
    let hcfg = HyperNetworkConfig {
        latent_dim: config.latent_dim,
        hidden: vec![config.hyper_hidden; 3],
    };
    let expected = field_param_count(&template)
        + field_param_count(&deform)
        + field_param_count(&motion)
        + hcfg.param_count(&deform.layer_dims())
        + hcfg.param_count(&motion.layer_dims());
    let found: usize = shapes
        .iter()
        .filter(|(name, _)| name.as_str() != "embeddings")
        .map(|(_, s)| s.iter().product::<usize>())
        .sum();
    if found != expected {
        return Err(format!(
            "the networks' tensors hold {found} values but the config asks for {expected}"
        ));
    }
    Ok(())
}

/// What [`open_for_training`] found in an output folder.
#[derive(Debug)]
pub enum NfmpStart {
    /// Nothing there (or only leftovers of a save that never committed): train.
    Fresh {
        /// The old folder's new name, after a restart that moved it aside.
        moved_aside: Option<PathBuf>,
    },
    /// A model of the same training configuration and seed: nothing to train.
    Finished(Box<NfmpModel>),
}

/// Decides whether training `config` with `seed` may write the model folder `dir`.
///
/// Refuses ([`Error::ModelInTheWay`], naming the folder and the problem; nothing written) an
/// existing file (an older single-file checkpoint: models are folders now), a folder of files
/// that are no checkpoint, a checkpoint that does not load, a model without a training record,
/// and one trained with another configuration or seed (naming the first field that differs,
/// both values; NFMP training keeps the best validated state, not its optimiser, so a finished
/// model is never continued to more epochs). With `restart`, a folder in the way is moved
/// aside to `<dir>.old-<UTC time>` instead, never deleted.
pub fn open_for_training(
    dir: &Path,
    config: &TrainConfig,
    seed: u64,
    restart: bool,
    device: &Device,
) -> Result<NfmpStart> {
    let in_the_way = |problem: String| Error::ModelInTheWay {
        dir: dir.to_path_buf(),
        problem,
    };
    if dir.is_file() {
        return Err(in_the_way(
            "it is a file (an NFMP checkpoint of the older single-file layout?); models are folders now: choose another output folder".into(),
        ));
    }
    use nf_core::checkpoint::Contents;
    let contents =
        nf_core::checkpoint::folder_contents(dir).map_err(|e| in_the_way(e.to_string()))?;
    if contents == Contents::Nothing {
        return Ok(NfmpStart::Fresh { moved_aside: None });
    }
    if restart {
        let aside = nf_core::checkpoint::move_aside(dir)
            .map_err(|e| in_the_way(format!("moving the old folder aside failed ({e})")))?;
        return Ok(NfmpStart::Fresh {
            moved_aside: Some(aside),
        });
    }
    if let Contents::Foreign(names) = &contents {
        return Err(in_the_way(format!(
            "it holds files that are no checkpoint ({}); training writes only into a missing or empty folder or a model folder",
            names.join(", ")
        )));
    }
    let model = NfmpModel::load(dir, device)
        .map_err(|e| in_the_way(format!("it holds a checkpoint that does not load ({e})")))?;
    let Some(record) = model.training() else {
        return Err(in_the_way(
            "it holds a model that does not record how it was trained".into(),
        ));
    };
    if record.config != *config {
        let asked = serde_json::to_value(config).unwrap_or_default();
        let stored = serde_json::to_value(&record.config).unwrap_or_default();
        let (field, asked, stored) = nf_core::checkpoint::first_difference(&asked, &stored)
            .unwrap_or_else(|| ("?".into(), "?".into(), "?".into()));
        return Err(in_the_way(format!(
            "it holds a model trained with another configuration: field `config.{field}` is {stored} in the checkpoint, {asked} asked"
        )));
    }
    if record.seed != seed {
        return Err(in_the_way(format!(
            "it holds a model trained with another seed: field `seed` is {} in the checkpoint, {seed} asked",
            record.seed
        )));
    }
    Ok(NfmpStart::Finished(Box::new(model)))
}
