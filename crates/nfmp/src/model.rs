//! The NFMP model (`NFSMP_Image` of the official code; spec `method-nfmp.md` §2.3):
//! scene rgb(x) = T(x + D_z(x)) with a shared template T (L = 8) and a generated deformation D_z (L = 2),
//! motion q(t) = M_z(t) with a generated motion field (L = 8); z is one learned 128-d code per
//! training demonstration, initialised to exactly 0.
//!
//! Coordinates: pixel (row, col) ↦ (row/H − 0.5, col/W − 0.5); colours value/255 − 0.5;
//! time t ↦ (t − t_start)/(t_end − t_start) − 0.5 ∈ [−0.5, 0.5].
//!
//! [`SceneField`] selects the scene field: the default is the template and deformation above;
//! the two ablations of thesis Fig. 4.2 (rows b and c) have no deformation and no template, a
//! scene field F_z(x) → rgb whose weights the hypernetwork generates from the code directly,
//! with the deformation field's low-frequency encoding (L₂ = 2) or the template's
//! high-frequency one (L = 8).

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

/// The scene field of a model (thesis §4.1 and Fig. 4.2; issue 15 item 4).
///
/// Saved in the model's config as `scene_field`; a config without it (every model written
/// before the ablations) is [`SceneField::TemplateDeformation`], and that variant is not
/// written, so default models are saved byte for byte as before.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneField {
    /// rgb(x) = T(x + D_z(x)): a shared template T with [`NfmpConfig::scene_bands`] bands and
    /// a generated deformation D_z with [`NfmpConfig::deform_bands`] (the official model; Fig.
    /// 4.2 row d).
    #[default]
    TemplateDeformation,
    /// rgb(x) = F_z(x), F's weights generated from z by a hypernetwork, with the deformation
    /// field's [`NfmpConfig::deform_bands`] (low frequency; Fig. 4.2 row b). No template, no
    /// deformation (Δx = 0).
    DirectLow,
    /// rgb(x) = F_z(x) as [`SceneField::DirectLow`], with the template's
    /// [`NfmpConfig::scene_bands`] (high frequency; Fig. 4.2 row c).
    DirectHigh,
}

impl SceneField {
    /// Every variant, the default first.
    pub const ALL: [SceneField; 3] = [
        SceneField::TemplateDeformation,
        SceneField::DirectLow,
        SceneField::DirectHigh,
    ];

    /// Whether this is the default (the official model).
    pub fn is_default(&self) -> bool {
        *self == SceneField::TemplateDeformation
    }

    /// The name used in configs (`template-deformation`, `direct-low`, `direct-high`).
    pub fn name(self) -> &'static str {
        match self {
            SceneField::TemplateDeformation => "template-deformation",
            SceneField::DirectLow => "direct-low",
            SceneField::DirectHigh => "direct-high",
        }
    }

    /// Frequency bands of the generated scene field of a direct variant (`None` for the
    /// template and deformation).
    fn direct_bands(self, config: &NfmpConfig) -> Option<usize> {
        match self {
            SceneField::TemplateDeformation => None,
            SceneField::DirectLow => Some(config.deform_bands),
            SceneField::DirectHigh => Some(config.scene_bands),
        }
    }
}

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
    scene_nets: SceneNets,
    motion: Field,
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

/// Every variable of `varmap` except the codes (`embeddings`), sorted by name: the
/// "networks" parameter group of a model's optimiser.
pub(crate) fn network_vars(varmap: &VarMap) -> Vec<Var> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut named: Vec<(&String, &Var)> = data
        .iter()
        .filter(|(k, _)| k.as_str() != "embeddings")
        .collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    named.into_iter().map(|(_, v)| v.clone()).collect()
}

pub(crate) fn field_cfg(in_dim: usize, out_dim: usize, bands: usize, hidden: usize) -> FieldConfig {
    FieldConfig {
        in_dim,
        out_dim,
        hidden: vec![hidden; 4],
        n_bands: bands,
        lipschitz: true,
    }
}

/// The scene networks of each [`SceneField`].
enum SceneNets {
    /// The shared template and the generated deformation.
    TemplateDeformation {
        template: Field,
        deform: Field,
        hyper_deform: HyperNetwork,
    },
    /// One generated scene field (variables `scene.*` and `hyper_scene.*`).
    Direct {
        scene: Field,
        hyper_scene: HyperNetwork,
    },
}

/// The networks of a model, built from a variable builder (fresh, or detached copies).
struct Nets {
    scene: SceneNets,
    motion: Field,
    hyper_motion: HyperNetwork,
}

fn hyper_cfg(config: &NfmpConfig) -> HyperNetworkConfig {
    HyperNetworkConfig {
        latent_dim: config.latent_dim,
        hidden: vec![config.hyper_hidden; 3],
    }
}

impl Nets {
    fn build(config: &NfmpConfig, vb: &candle_nn::VarBuilder) -> Result<Self> {
        let h = config.hidden;
        let hcfg = hyper_cfg(config);
        // The default variant creates its variables in the order it always has (template,
        // deformation, motion, then the heads), so a seed gives the same initial weights.
        let (scene, motion, hyper_motion) = match config.scene_field.direct_bands(config) {
            None => {
                let template = field(&field_cfg(2, 3, config.scene_bands, h), vb.pp("template"))?;
                let deform = field(&field_cfg(2, 2, config.deform_bands, h), vb.pp("deform"))?;
                let motion = field(
                    &field_cfg(1, config.dof, config.motion_bands, h),
                    vb.pp("motion"),
                )?;
                let hyper_deform =
                    hypernetwork(&hcfg, &deform.config().layer_dims(), vb.pp("hyper_deform"))?;
                let hyper_motion =
                    hypernetwork(&hcfg, &motion.config().layer_dims(), vb.pp("hyper_motion"))?;
                let scene = SceneNets::TemplateDeformation {
                    template,
                    deform,
                    hyper_deform,
                };
                (scene, motion, hyper_motion)
            }
            Some(bands) => {
                let scene = field(&field_cfg(2, 3, bands, h), vb.pp("scene"))?;
                let motion = field(
                    &field_cfg(1, config.dof, config.motion_bands, h),
                    vb.pp("motion"),
                )?;
                let hyper_scene =
                    hypernetwork(&hcfg, &scene.config().layer_dims(), vb.pp("hyper_scene"))?;
                let hyper_motion =
                    hypernetwork(&hcfg, &motion.config().layer_dims(), vb.pp("hyper_motion"))?;
                (
                    SceneNets::Direct { scene, hyper_scene },
                    motion,
                    hyper_motion,
                )
            }
        };
        Ok(Self {
            scene,
            motion,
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
            scene_nets: nets.scene,
            motion: nets.motion,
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
        network_vars(&self.varmap)
    }

    /// Scene colours and deformations for codes `z` `(B, latent)` at pixel coordinates `x` `(B, N, 2)`:
    /// returns (rgb `(B, N, 3)`, Δx `(B, N, 2)`). `alpha_scene`/`alpha_deform` are the coarse-to-fine α of each field.
    ///
    /// A direct [`SceneField`] renders rgb = F_z(x) with Δx = 0; its field takes the α of the
    /// field whose bands it has (`alpha_deform` for [`SceneField::DirectLow`], `alpha_scene`
    /// for [`SceneField::DirectHigh`]), so every caller's schedule applies unchanged.
    pub fn scene(
        &self,
        z: &Tensor,
        x: &Tensor,
        alpha_scene: f64,
        alpha_deform: f64,
    ) -> Result<(Tensor, Tensor)> {
        match &self.scene_nets {
            SceneNets::TemplateDeformation { template, .. } => {
                let dx = self.deformation(z, x, alpha_deform)?;
                let rgb = template.forward(&x.add(&dx)?, alpha_scene)?;
                Ok((rgb, dx))
            }
            SceneNets::Direct { scene, hyper_scene } => {
                let (b, n) = self.check_points(z, x)?;
                let alpha = match self.config.scene_field {
                    SceneField::DirectLow => alpha_deform,
                    _ => alpha_scene,
                };
                let params = hyper_scene.forward(z)?;
                let rgb = scene.forward_generated(&params, x, alpha)?;
                let dx = Tensor::zeros((b, n, 2), candle_core::DType::F32, &self.device)?;
                Ok((rgb, dx))
            }
        }
    }

    /// `(B, n)` of codes `z` `(B, latent)` and scene points `x` `(B, n, 2)`, checked.
    fn check_points(&self, z: &Tensor, x: &Tensor) -> Result<(usize, usize)> {
        let (b, _) = z.dims2()?;
        let (bx, n, d) = x.dims3()?;
        if bx != b || d != 2 {
            return Err(Error::ShapeMismatch {
                what: "scene points",
                expected: format!("({b}, n, 2) for {b} codes"),
                found: format!("{:?}", x.dims()),
            });
        }
        Ok((b, n))
    }

    /// The displacement Δx = D_z(x) `(B, n, 2)` of codes `z` `(B, latent)` at scene points `x`
    /// `(B, n, 2)` (the deformation field, its weights generated from each code); zero for a
    /// direct [`SceneField`], which has no deformation.
    pub fn deformation(&self, z: &Tensor, x: &Tensor, alpha_deform: f64) -> Result<Tensor> {
        let (b, n) = self.check_points(z, x)?;
        match &self.scene_nets {
            SceneNets::TemplateDeformation {
                deform,
                hyper_deform,
                ..
            } => {
                let params = hyper_deform.forward(z)?;
                Ok(deform.forward_generated(&params, x, alpha_deform)?)
            }
            SceneNets::Direct { .. } => Ok(Tensor::zeros(
                (b, n, 2),
                candle_core::DType::F32,
                &self.device,
            )?),
        }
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

/// Values in the networks (every variable but the codes) of a model of `config`.
fn network_param_count(config: &NfmpConfig) -> usize {
    let h = config.hidden;
    let motion = field_cfg(1, config.dof, config.motion_bands, h);
    let hcfg = hyper_cfg(config);
    let motion_count = field_param_count(&motion) + hcfg.param_count(&motion.layer_dims());
    match config.scene_field.direct_bands(config) {
        None => {
            let template = field_cfg(2, 3, config.scene_bands, h);
            let deform = field_cfg(2, 2, config.deform_bands, h);
            field_param_count(&template)
                + field_param_count(&deform)
                + hcfg.param_count(&deform.layer_dims())
                + motion_count
        }
        Some(bands) => {
            let scene = field_cfg(2, 3, bands, h);
            field_param_count(&scene) + hcfg.param_count(&scene.layer_dims()) + motion_count
        }
    }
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
    let expected = network_param_count(config);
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A tiny model of `field` (2 joints, 8×8 images, 3 training codes of size 4, width 8)
    /// from `seed`, its codes set to fixed, distinct values.
    fn tiny(seed: u64, field: SceneField) -> NfmpModel {
        let mut cfg = NfmpConfig::official(2, 8, 8, 3, 10);
        cfg.hidden = 8;
        cfg.latent_dim = 4;
        cfg.hyper_hidden = 8;
        cfg.scene_field = field;
        let dev = Device::Cpu;
        let model = NfmpModel::new(&cfg, &mut ChaCha8Rng::seed_from_u64(seed), &dev).unwrap();
        let codes: Vec<f32> = (0..12).map(|i| 0.5 * ((i as f32) * 0.7).sin()).collect();
        model
            .embeddings()
            .set(&Tensor::from_vec(codes, (3, 4), &dev).unwrap())
            .unwrap();
        model
    }

    /// FNV-1a over the bit patterns of `values`.
    fn fnv(values: &[f32]) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for v in values {
            for b in v.to_bits().to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
            }
        }
        h
    }

    /// Every variable's name (sorted) and all their values in that order.
    fn variables(model: &NfmpModel) -> (Vec<String>, Vec<f32>) {
        let mut named = model.named_vars();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let values = named
            .iter()
            .flat_map(|(_, v)| {
                v.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
            })
            .collect();
        (named.into_iter().map(|(k, _)| k).collect(), values)
    }

    /// The colours, displacements and joints of the tiny model's 3 codes on a fixed 5 × 5
    /// grid of scene points and 7 times, at the coarse-to-fine α given (scene, deformation).
    fn outputs_at(model: &NfmpModel, a_s: f64, a_d: f64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let dev = Device::Cpu;
        let z = model.embeddings().as_tensor().detach();
        let pts: Vec<f32> = (0..25)
            .flat_map(|i| [(i / 5) as f32 * 0.2 - 0.45, (i % 5) as f32 * 0.2 - 0.4])
            .collect();
        let x = Tensor::from_vec(pts.repeat(3), (3, 25, 2), &dev).unwrap();
        let t: Vec<f32> = (0..7).map(|i| i as f32 / 6.0 - 0.5).collect();
        let t = Tensor::from_vec(t.repeat(3), (3, 7, 1), &dev).unwrap();
        let (_, _, a_m) = model.full_alphas();
        let (rgb, dx) = model.scene(&z, &x, a_s, a_d).unwrap();
        let q = model.motion(&z, &t, a_m).unwrap();
        let flat = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        (flat(rgb), flat(dx), flat(q))
    }

    fn outputs(model: &NfmpModel) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (a_s, a_d, _) = model.full_alphas();
        outputs_at(model, a_s, a_d)
    }

    fn close(found: &[f32], expected: &[f32]) -> bool {
        found
            .iter()
            .zip(expected)
            .all(|(a, b)| (a - b).abs() <= 1e-6 * (1.0 + b.abs()))
    }

    #[test]
    fn the_default_model_is_the_model_before_the_ablations() {
        // Recorded with the code of commit 747c156 (before `SceneField` existed) on this
        // project's machine: the same variables drawn from the same seed (exact: the draws
        // are ChaCha8's), the same config text, and the same outputs (to 1e-6: the fused
        // kernels' summation order may differ between CPUs).
        let model = tiny(11, SceneField::TemplateDeformation);
        let (names, values) = variables(&model);
        assert_eq!(names.len(), 206);
        assert!(
            names
                .iter()
                .all(|n| !n.starts_with("scene") && !n.starts_with("hyper_scene"))
        );
        assert_eq!((values.len(), fnv(&values)), (11230, 0xae8f_d039_bceb_6ac7));
        assert_eq!(
            serde_json::to_string(model.config()).unwrap(),
            r#"{"latent_dim":4,"hidden":8,"hyper_hidden":8,"scene_bands":8,"deform_bands":2,"motion_bands":8,"dof":2,"width":8,"height":8,"n_train":3,"steps":10,"t_start":0.0,"t_end":1.0,"joint_offset":[]}"#
        );
        let (rgb, dx, q) = outputs(&model);
        assert!(
            close(
                &rgb[..6],
                &[
                    0.28064233,
                    -0.18554163,
                    -0.13662857,
                    0.26964018,
                    -0.18651488,
                    -0.14098749
                ]
            ),
            "{:?}",
            &rgb[..6]
        );
        assert!(close(
            &dx[..4],
            &[-0.113557994, 0.0452459, -0.11363449, 0.04525003]
        ));
        assert!(close(
            &q[..4],
            &[0.009511713, -0.02415197, 0.009503031, -0.024158688]
        ));
    }

    #[test]
    fn a_config_without_the_field_is_the_default_and_each_variant_round_trips() {
        let old = r#"{"latent_dim":4,"hidden":8,"hyper_hidden":8,"scene_bands":8,"deform_bands":2,"motion_bands":8,"dof":2,"width":8,"height":8,"n_train":3,"steps":10,"t_start":0.0,"t_end":1.0}"#;
        let c: NfmpConfig = serde_json::from_str(old).unwrap();
        assert_eq!(c.scene_field, SceneField::TemplateDeformation);
        for field in SceneField::ALL {
            let mut c = c.clone();
            c.scene_field = field;
            let text = serde_json::to_string(&c).unwrap();
            assert_eq!(
                text.contains(&format!(r#""scene_field":"{}""#, field.name())),
                !field.is_default(),
                "{text}"
            );
            assert_eq!(serde_json::from_str::<NfmpConfig>(&text).unwrap(), c);
        }
    }

    #[test]
    fn a_direct_scene_field_depends_on_the_code_and_has_no_deformation() {
        for (field, bands) in [(SceneField::DirectLow, 2), (SceneField::DirectHigh, 8)] {
            let model = tiny(11, field);
            let (names, _) = variables(&model);
            // One generated scene field and its head; no template, no deformation.
            assert!(
                names.iter().all(|n| n == "embeddings"
                    || ["scene.", "hyper_scene.", "motion.", "hyper_motion."]
                        .iter()
                        .any(|p| n.starts_with(p))),
                "{names:?}"
            );
            let SceneNets::Direct { scene, .. } = &model.scene_nets else {
                panic!("{field:?} built the template and deformation");
            };
            assert_eq!(scene.config().n_bands, bands, "{field:?}");
            let (rgb, dx, _) = outputs(&model);
            assert!(dx.iter().all(|&v| v == 0.0), "{field:?}: Δx ≠ 0");
            // The three codes render three different scenes (75 values each).
            for (a, b) in [(0, 1), (0, 2), (1, 2)] {
                let d: f32 = rgb[a * 75..(a + 1) * 75]
                    .iter()
                    .zip(&rgb[b * 75..(b + 1) * 75])
                    .map(|(x, y)| (x - y).abs())
                    .sum();
                assert!(
                    d > 1e-4,
                    "{field:?}: codes {a} and {b} render the same scene"
                );
            }
        }
    }

    #[test]
    fn each_variant_takes_the_coarse_to_fine_alpha_of_its_bands() {
        // The low-frequency direct field follows the deformation's α only, the
        // high-frequency one the template's only; the default model both.
        let changes = |field: SceneField, a_s: f64, a_d: f64| {
            let model = tiny(4, field);
            let (base, _, _) = outputs_at(&model, 8.0, 2.0);
            let (other, _, _) = outputs_at(&model, a_s, a_d);
            base != other
        };
        assert!(!changes(SceneField::DirectLow, 0.0, 2.0));
        assert!(changes(SceneField::DirectLow, 8.0, 0.0));
        assert!(changes(SceneField::DirectHigh, 0.0, 2.0));
        assert!(!changes(SceneField::DirectHigh, 8.0, 0.0));
        assert!(changes(SceneField::TemplateDeformation, 0.0, 2.0));
        assert!(changes(SceneField::TemplateDeformation, 8.0, 0.0));
    }

    #[test]
    fn each_variant_saves_and_loads_back_and_its_sizes_are_checked() {
        let dev = Device::Cpu;
        for field in SceneField::ALL {
            let model = tiny(5, field);
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("m");
            model.save(&path).unwrap();
            let back = NfmpModel::load(&path, &dev).unwrap();
            assert_eq!(back.config(), model.config());
            assert_eq!(variables(&back), variables(&model), "{field:?}");
            assert_eq!(outputs(&back), outputs(&model), "{field:?}");
            // The stored tensors of one variant are refused for the config of another.
            let shapes: BTreeMap<String, Vec<usize>> = model
                .named_vars()
                .into_iter()
                .map(|(k, v)| (k, v.as_tensor().dims().to_vec()))
                .collect();
            for other in SceneField::ALL {
                let mut c = model.config().clone();
                c.scene_field = other;
                assert_eq!(
                    check_sizes(&c, &shapes).is_ok(),
                    other == field,
                    "{field:?} stored, {other:?} asked"
                );
            }
        }
    }
}
