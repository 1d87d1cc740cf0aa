//! Inference on a novel scene (spec §4, thesis Eq. 4.2): the code is a convex combination of the
//! training codes, z = softmax(a)ᵀ E_train, with logits a initialised to 0 (uniform weights); only a is
//! fitted, by Adam (lr 0.1, 200 steps) on the scene loss 3e4·MSE(rgb) over random pixels, with the
//! coarse-to-fine schedule replayed at epoch = 5·step. The motion field then gives q(t) at any resolution.

use candle_core::{Tensor, Var};
use nf_core::FusedAdam;
use nf_core::{ParamGroup, RateSchedule};
use rand_chacha::ChaCha8Rng;

use crate::config::InferConfig;
use crate::data::{
    PixelSampler, SceneData, centred_rgb, draw_pixels, pixel_coords, scene_mse, to_byte,
    uniform_times,
};
use crate::demo::{SceneImage, Trajectory};
use crate::error::{Result, finite};
use crate::model::NfmpModel;

/// A blend whose largest weight exceeds this is, for the user-facing warnings, a fall-back to one
/// demonstration (retrieval) rather than an interpolation between several.
pub const ONE_HOT_WEIGHT: f32 = 0.9;
mod crossfade;
mod free;
mod ranked;
mod staged;

/// What inference returns for one scene.
#[derive(Clone, Debug)]
pub struct Inference {
    /// The generated trajectory (time axis of the training data).
    pub trajectory: Trajectory,
    /// The convex weights softmax(a) over the training demonstrations (sum 1); empty for a
    /// free code ([`InferConfig::free_code`]).
    pub weights: Vec<f32>,
    /// The fitted code z (latent size): softmax(a)ᵀE, or the free code.
    pub code: Vec<f32>,
    /// The scene rendered from the fitted code (when asked for).
    pub scene: Option<SceneImage>,
    /// The scaled scene loss 3e4·MSE of the last fitting step (random pixels).
    pub final_loss: f64,
}

impl Inference {
    /// The largest blending weight and its demonstration's index.
    pub fn max_weight(&self) -> (usize, f32) {
        self.weights
            .iter()
            .copied()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a })
    }

    /// Whether the blend is nearly one-hot (largest weight above [`ONE_HOT_WEIGHT`]): the
    /// trajectory is then close to one training demonstration's, not an interpolation.
    pub fn is_one_hot(&self) -> bool {
        self.max_weight().1 > ONE_HOT_WEIGHT
    }
}

/// Coarse-to-fine α of the scene, deformation and motion fields at (possibly scaled) `epoch`:
/// main fields α = 2L·epoch/1000, the deformation field called with epoch × L/L₂.
pub fn alphas_at(model: &NfmpModel, epoch: f64) -> (f64, f64, f64) {
    let c = model.config();
    let main = RateSchedule::default();
    let def = RateSchedule::deformation(c.scene_bands, c.deform_bands);
    (
        main.alpha(epoch, c.scene_bands),
        def.alpha(epoch, c.deform_bands),
        main.alpha(epoch, c.motion_bands),
    )
}

/// Infers the trajectory, weights and reconstructed scene for one scene image.
pub fn infer(
    model: &NfmpModel,
    scene: &SceneImage,
    cfg: &InferConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Inference> {
    let mut v = infer_many(model, std::slice::from_ref(scene), cfg, true, rng)?;
    Ok(v.remove(0))
}

/// Infers several scenes, `cfg.batch` at a time; `reconstruct` renders each fitted scene too.
pub fn infer_many(
    model: &NfmpModel,
    scenes: &[SceneImage],
    cfg: &InferConfig,
    reconstruct: bool,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Inference>> {
    cfg.validate()?;
    let c = model.config();
    for (i, s) in scenes.iter().enumerate() {
        s.check_size(
            c.width,
            c.height,
            std::path::Path::new(&format!(
                "scene {i} (the model's images are {}x{})",
                c.width, c.height
            )),
        )?;
    }
    let coords = pixel_coords(c.width, c.height);
    let mut out = Vec::with_capacity(scenes.len());
    for chunk in scenes.chunks(cfg.batch) {
        let data: Vec<SceneData> = chunk
            .iter()
            .map(|s| SceneData {
                rgb: centred_rgb(s),
            })
            .collect();
        let refs: Vec<&SceneData> = data.iter().collect();
        let (z, wv, loss) = if cfg.free_code {
            let (z, loss) = free::fit_free_codes(&model.frozen()?, &refs, &coords, cfg, rng)?;
            (z, vec![Vec::new(); refs.len()], loss)
        } else {
            let (w, loss) = fit_weights(model, &refs, &coords, cfg, rng)?;
            let z = w.matmul(&model.embeddings().as_tensor().detach())?;
            (z, w.to_vec2::<f32>()?, loss)
        };
        let trajs = generate(model, &z, cfg.out_steps)?;
        let codes = z.to_vec2::<f32>()?;
        for (k, (traj, code)) in trajs.into_iter().zip(codes).enumerate() {
            let scene = if reconstruct {
                Some(render_scene(model, &z.narrow(0, k, 1)?)?)
            } else {
                None
            };
            out.push(Inference {
                trajectory: traj,
                weights: wv[k].clone(),
                code,
                scene,
                final_loss: loss,
            });
        }
    }
    Ok(out)
}

/// Fits the convex weights of `scenes`; returns (weights `(B, n_train)`, last scaled loss).
pub(crate) fn fit_weights(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    cfg: &InferConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    // Only the logits are fitted: a detached copy of the networks spares their gradients.
    let frozen = model.frozen()?;
    let model = &frozen;
    let sampler = if cfg.variance_sampling > 0.0 {
        Some(render_sampler(model, cfg)?)
    } else {
        None
    };
    if cfg.start_pixels > 0 || cfg.finish_steps > 0 {
        // The fast preset's staged fit (issue 16); the official settings never take it.
        return staged::fit_weights_staged(model, scenes, coords, cfg, sampler.as_ref(), rng);
    }
    if cfg.crossfade_blur > 0.0 {
        // The blurred cross-fade fit (issue 20); off in the official settings.
        return crossfade::fit_weights_crossfade(model, scenes, coords, cfg, sampler.as_ref(), rng);
    }
    if cfg.restarts > 0 && cfg.start_logit > 0.0 {
        return ranked::fit_weights_ranked(model, scenes, coords, cfg, sampler.as_ref(), rng);
    }
    let n = model.config().n_train;
    let b = scenes.len();
    let start = if cfg.start_logit > 0.0 {
        if cfg.start_pairs {
            best_starts(model, scenes, cfg.start_logit as f32)?.concat()
        } else {
            let start = nearest_training_codes(model, scenes)?;
            let mut v = vec![0f32; b * n];
            for (k, &j) in start.iter().enumerate() {
                v[k * n + j] = cfg.start_logit as f32;
            }
            v
        }
    } else {
        vec![0f32; b * n]
    };
    fit_from(model, scenes, coords, cfg, sampler.as_ref(), start, rng)
}

/// The official fit of the logits of `scenes` from `start` (`B·n_train` logits, row-major) on
/// the `frozen` model: `cfg.steps` Adam steps on `cfg.pixels_per_scene` random pixels per scene,
/// the coarse-to-fine schedule replayed at epoch = `cfg.c2f_scale` · step; returns (weights
/// `(B, n_train)`, last scaled loss).
fn fit_from(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    cfg: &InferConfig,
    sampler: Option<&PixelSampler>,
    start: Vec<f32>,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    let step = official_step(model, cfg);
    let plan = Plan {
        lr: cfg.lr,
        steps: cfg.steps,
        step: &step,
        sampler,
    };
    fit_planned(model, scenes, coords, start, &plan, rng)
}

/// The official fit's step `it`: `cfg.pixels_per_scene` random pixels per scene, the
/// coarse-to-fine α of the scene and deformation fields at epoch = `cfg.c2f_scale` · `it`.
pub(crate) fn official_step<'a>(
    model: &'a NfmpModel,
    cfg: &'a InferConfig,
) -> impl Fn(usize) -> (usize, f64, f64) + 'a {
    move |it| {
        let (a_s, a_d, _) = alphas_at(model, cfg.c2f_scale * it as f64);
        (cfg.pixels_per_scene, a_s, a_d)
    }
}

/// The steps of one fit on the scene loss: Adam's learning rate, the number of steps, for each
/// step its random pixels per scene and the (scene, deformation) coarse-to-fine α, and the
/// pixel sampler (uniform when `None`).
pub(crate) struct Plan<'a> {
    pub(crate) lr: f64,
    pub(crate) steps: usize,
    pub(crate) step: &'a dyn Fn(usize) -> (usize, f64, f64),
    pub(crate) sampler: Option<&'a PixelSampler>,
}

/// The Adam fit of the logits of `scenes` from `start` (`B·n_train` logits, row-major) on the
/// `frozen` model, step by step as `plan` says ([`run_plan`] on z = softmax(a)ᵀE). Returns
/// (weights `(B, n_train)`, last scaled loss).
pub(crate) fn fit_planned(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    start: Vec<f32>,
    plan: &Plan<'_>,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    let n = model.config().n_train;
    let logits = Var::from_tensor(&Tensor::from_vec(start, (scenes.len(), n), model.device())?)?;
    let e = model.embeddings().as_tensor().detach();
    let blend = |a: &Tensor| -> Result<Tensor> {
        Ok(candle_nn::ops::softmax(a, candle_core::D::Minus1)?.matmul(&e)?)
    };
    let last = run_plan(model, scenes, coords, &logits, &blend, plan, rng)?;
    let w = candle_nn::ops::softmax(logits.as_tensor(), candle_core::D::Minus1)?.detach();
    Ok((w, last))
}

/// Adam on `param` (learning rate `plan.lr`) for `plan.steps` steps on the scene loss of the
/// codes `code(param)` `(B, latent)`: 3e4·MSE of the random pixels (the official scene loss).
/// Returns the last scaled loss; a non-finite one is an error.
pub(crate) fn run_plan(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    param: &Var,
    code: &dyn Fn(&Tensor) -> Result<Tensor>,
    plan: &Plan<'_>,
    rng: &mut ChaCha8Rng,
) -> Result<f64> {
    let dev = model.device();
    let mut opt = FusedAdam::new(vec![ParamGroup::new(vec![param.clone()], plan.lr)])?;
    let mut last = f64::NAN;
    for it in 0..plan.steps {
        let (pixels, a_s, a_d) = (plan.step)(it);
        let z = code(param.as_tensor())?;
        let (x, y, pw) = draw_pixels(scenes, coords, pixels, plan.sampler, rng, dev)?;
        let (rgb, _) = model.scene(&z, &x, a_s, a_d)?;
        let loss = (scene_mse(&rgb, &y, pw.as_ref())? * 3e4)?;
        last = loss.to_scalar::<f32>()? as f64;
        finite(last, "scene", "inference step", it)?;
        opt.backward_step(&loss)?;
    }
    Ok(last)
}

/// The pixel sampler of [`InferConfig::variance_sampling`]: the colour variance across the
/// renderings of every training code (all bands on).
fn render_sampler(model: &NfmpModel, cfg: &InferConfig) -> Result<PixelSampler> {
    let e = model.embeddings().as_tensor().detach();
    let renders: Vec<Vec<[f32; 3]>> = (0..model.config().n_train)
        .map(|j| -> Result<Vec<[f32; 3]>> {
            let v = render_rgb(model, &e.narrow(0, j, 1)?)?;
            Ok(v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect())
        })
        .collect::<Result<_>>()?;
    let refs: Vec<&[[f32; 3]]> = renders.iter().map(|r| r.as_slice()).collect();
    Ok(PixelSampler::from_variance(
        &refs,
        cfg.variance_sampling,
        cfg.variance_unbiased,
    ))
}

/// For each scene, the training code whose rendering (all bands on, every pixel) has the
/// smallest mean squared colour error against it.
fn nearest_training_codes(model: &NfmpModel, scenes: &[&SceneData]) -> Result<Vec<usize>> {
    Ok(scene_losses(model, scenes)?
        .iter()
        .map(|row| {
            row.iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .map_or(0, |(j, _)| j)
        })
        .collect())
}

/// For each scene, the start logits among every single training code and every pair of them
/// (logit `s` on the chosen codes, 0 elsewhere) whose blend renders closest to the scene
/// (full-image MSE, all bands on).
fn best_starts(model: &NfmpModel, scenes: &[&SceneData], s: f32) -> Result<Vec<Vec<f32>>> {
    let n = model.config().n_train;
    let mut starts: Vec<Vec<f32>> = Vec::with_capacity(n * (n + 1) / 2);
    for i in 0..n {
        for j in i..n {
            let mut v = vec![0f32; n];
            v[i] = s;
            v[j] = s;
            starts.push(v);
        }
    }
    let e = model.embeddings().as_tensor().detach();
    let flat: Vec<f32> = starts.concat();
    let w = candle_nn::ops::softmax(
        &Tensor::from_vec(flat, (starts.len(), n), model.device())?,
        candle_core::D::Minus1,
    )?;
    let z = w.matmul(&e)?;
    let renders = (0..starts.len())
        .map(|k| render_rgb(model, &z.narrow(0, k, 1)?))
        .collect::<Result<Vec<_>>>()?;
    Ok(scenes
        .iter()
        .map(|sc| {
            let best = renders
                .iter()
                .map(|r| squared_error(r, &sc.rgb))
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(0, |(k, _)| k);
            starts[best].clone()
        })
        .collect())
}

/// Σ of squared colour differences between a rendering (3 values per pixel) and a scene.
fn squared_error(render: &[f32], scene: &[[f32; 3]]) -> f64 {
    render
        .chunks_exact(3)
        .zip(scene)
        .map(|(p, q)| (0..3).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>())
        .sum()
}

/// For each scene, the scene loss 3e4·MSE (every pixel, all bands on) of the rendering of
/// every training code against it: `scenes.len()` rows of `n_train` values.
pub(crate) fn scene_losses(model: &NfmpModel, scenes: &[&SceneData]) -> Result<Vec<Vec<f64>>> {
    let e = model.embeddings().as_tensor().detach();
    let n = model.config().n_train;
    let renders = (0..n)
        .map(|j| render_rgb(model, &e.narrow(0, j, 1)?))
        .collect::<Result<Vec<_>>>()?;
    Ok(scenes
        .iter()
        .map(|s| {
            let count = (s.rgb.len() * 3).max(1) as f64;
            renders
                .iter()
                .map(|r| 3e4 * squared_error(r, &s.rgb) / count)
                .collect()
        })
        .collect())
}

/// Centred colours (row-major, 3 per pixel) of the scene of one code `z` `(1, latent)`, all bands on.
fn render_rgb(model: &NfmpModel, z: &Tensor) -> Result<Vec<f32>> {
    let c = model.config();
    let coords = pixel_coords(c.width, c.height);
    let (a_s, a_d, _) = model.full_alphas();
    let mut out = Vec::with_capacity(coords.len() * 3);
    for chunk in coords.chunks(4096) {
        let flat: Vec<f32> = chunk.iter().flat_map(|p| p.iter().copied()).collect();
        let x = Tensor::from_vec(flat, (1, chunk.len(), 2), model.device())?;
        let (rgb, _) = model.scene(z, &x, a_s, a_d)?;
        out.extend(rgb.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(out)
}

/// Trajectories of codes `z` `(B, latent)` at `steps` uniform times (0: the training resolution), all bands on.
pub fn generate(model: &NfmpModel, z: &Tensor, steps: usize) -> Result<Vec<Trajectory>> {
    let c = model.config();
    let steps = if steps == 0 { c.steps } else { steps };
    let (b, _) = z.dims2()?;
    let t = uniform_times(steps);
    let tt = Tensor::from_vec(t.repeat(b), (b, steps, 1), model.device())?;
    let (_, _, a_m) = model.full_alphas();
    let q = model
        .motion(z, &tt, a_m)?
        .to_dtype(candle_core::DType::F64)?;
    let q = q.to_vec3::<f64>()?;
    let times: Vec<f64> = t
        .iter()
        .map(|&v| c.t_start + (v as f64 + 0.5) * (c.t_end - c.t_start))
        .collect();
    let names = c.joint_names();
    q.into_iter()
        .map(|rows| {
            Trajectory::new(times.clone(), rows.concat(), c.dof)?.with_joint_names(names.clone())
        })
        .collect()
}

/// The scene image of one code `z` `(1, latent)`, all bands on, evaluated in chunks of pixels.
pub fn render_scene(model: &NfmpModel, z: &Tensor) -> Result<SceneImage> {
    let c = model.config();
    let bytes = render_rgb(model, z)?.into_iter().map(to_byte).collect();
    SceneImage::new(c.width, c.height, bytes)
}

/// The tiny random models and rendered scenes of the inference unit tests.
#[cfg(test)]
pub(crate) mod test_support {
    use super::*;
    use rand::Rng;

    /// A tiny random model (2 joints, 8×8 images, 4 training codes of size 4, width 8) whose
    /// codes are drawn uniformly from (−`range`, `range`), both from `rng`.
    pub(crate) fn tiny_model(rng: &mut ChaCha8Rng, range: f32) -> NfmpModel {
        let mut cfg = crate::config::NfmpConfig::official(2, 8, 8, 4, 10);
        cfg.hidden = 8;
        cfg.latent_dim = 4;
        cfg.hyper_hidden = 8;
        let dev = candle_core::Device::Cpu;
        let model = NfmpModel::new(&cfg, rng, &dev).unwrap();
        let codes: Vec<f32> = (0..16).map(|_| rng.random_range(-range..range)).collect();
        model
            .embeddings()
            .set(&Tensor::from_vec(codes, (4, 4), &dev).unwrap())
            .unwrap();
        model
    }

    /// The scene rendered (all bands, every pixel) from code `z` `(1, latent)`.
    pub(crate) fn rendered(model: &NfmpModel, z: &Tensor) -> SceneData {
        let v = render_rgb(model, z).unwrap();
        SceneData {
            rgb: v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        }
    }

    /// The scenes rendered from the training codes `order`.
    pub(crate) fn rendered_codes(model: &NfmpModel, order: &[usize]) -> Vec<SceneData> {
        let e = model.embeddings().as_tensor().detach();
        order
            .iter()
            .map(|&j| rendered(model, &e.narrow(0, j, 1).unwrap()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::{rendered, rendered_codes, tiny_model};
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn nearest_training_code_of_a_rendered_code_is_that_code() {
        let model = tiny_model(&mut ChaCha8Rng::seed_from_u64(3), 1.0);
        // Scenes rendered from codes 2, 0, 3, 1: each has a zero-error match, its own code.
        let order = [2usize, 0, 3, 1];
        let scenes = rendered_codes(&model, &order);
        let refs: Vec<&SceneData> = scenes.iter().collect();
        assert_eq!(nearest_training_codes(&model, &refs).unwrap(), order);
    }

    #[test]
    fn a_scene_rendered_from_a_pair_blend_starts_at_that_pair() {
        let model = tiny_model(&mut ChaCha8Rng::seed_from_u64(5), 10.0);
        let dev = candle_core::Device::Cpu;
        let e = model.embeddings().as_tensor().detach();
        let blend = |logits: Vec<f32>| {
            let w = Tensor::from_vec(logits, (1, 4), &dev).unwrap();
            let w = candle_nn::ops::softmax(&w, candle_core::D::Minus1).unwrap();
            rendered(&model, &w.matmul(&e).unwrap())
        };
        // The scene of softmax((0, 3, 3, 0))ᵀE: the start with logit 3 on codes 1 and 2.
        let s = 3f32;
        let scene = blend(vec![0.0, s, s, 0.0]);
        let starts = best_starts(&model, &[&scene], s).unwrap();
        assert_eq!(starts, vec![vec![0.0, s, s, 0.0]]);
        // The scene of softmax((0, 0, 0, 3))ᵀE starts at the "pair" (3, 3).
        let scene = blend(vec![0.0, 0.0, 0.0, s]);
        assert_eq!(
            best_starts(&model, &[&scene], s).unwrap(),
            vec![vec![0.0, 0.0, 0.0, s]]
        );
    }
}
