//! Inference on a novel scene (spec §4, thesis Eq. 4.2): the code is a convex combination of the
//! training codes, z = softmax(a)ᵀ E_train, with logits a initialised to 0 (uniform weights); only a is
//! fitted, by Adam (lr 0.1, 200 steps) on the scene loss 3e4·MSE(rgb) over random pixels, with the
//! coarse-to-fine schedule replayed at epoch = 5·step. The motion field then gives q(t) at any resolution.

use candle_core::{Tensor, Var};
use nf_core::{FusedAdam, fused::mse};
use nf_core::{ParamGroup, RateSchedule};
use rand_chacha::ChaCha8Rng;

use crate::config::InferConfig;
use crate::data::{SceneData, centred_rgb, pixel_coords, sample_pixels, to_byte, uniform_times};
use crate::demo::{SceneImage, Trajectory};
use crate::error::{Error, Result};
use crate::model::NfmpModel;

/// What inference returns for one scene.
#[derive(Clone, Debug)]
pub struct Inference {
    /// The generated trajectory (time axis of the training data).
    pub trajectory: Trajectory,
    /// The convex weights softmax(a) over the training demonstrations (sum 1).
    pub weights: Vec<f32>,
    /// The scene rendered from the fitted code (when asked for).
    pub scene: Option<SceneImage>,
    /// The scaled scene loss 3e4·MSE of the last fitting step (random pixels).
    pub final_loss: f64,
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
        let (w, loss) = fit_weights(model, &refs, &coords, cfg, rng)?;
        let wv = w.to_vec2::<f32>()?;
        let z = w.matmul(&model.embeddings().as_tensor().detach())?;
        let trajs = generate(model, &z, cfg.out_steps)?;
        for (k, traj) in trajs.into_iter().enumerate() {
            let scene = if reconstruct {
                Some(render_scene(model, &z.narrow(0, k, 1)?)?)
            } else {
                None
            };
            out.push(Inference {
                trajectory: traj,
                weights: wv[k].clone(),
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
    let dev = model.device();
    let n = model.config().n_train;
    let b = scenes.len();
    let logits = if cfg.start_logit > 0.0 {
        let start = nearest_training_codes(model, scenes)?;
        let mut v = vec![0f32; b * n];
        for (k, &j) in start.iter().enumerate() {
            v[k * n + j] = cfg.start_logit as f32;
        }
        Var::from_tensor(&Tensor::from_vec(v, (b, n), dev)?)?
    } else {
        Var::zeros((b, n), candle_core::DType::F32, dev)?
    };
    let mut opt = FusedAdam::new(vec![ParamGroup::new(vec![logits.clone()], cfg.lr)])?;
    let e = model.embeddings().as_tensor().detach();
    let mut last = f64::NAN;
    for it in 0..cfg.steps {
        let (a_s, a_d, _) = alphas_at(model, cfg.c2f_scale * it as f64);
        let w = candle_nn::ops::softmax(logits.as_tensor(), candle_core::D::Minus1)?;
        let z = w.matmul(&e)?;
        let (x, y) = sample_pixels(scenes, coords, cfg.pixels_per_scene, rng, dev)?;
        let (rgb, _) = model.scene(&z, &x, a_s, a_d)?;
        let loss = (mse(&rgb, &y)? * 3e4)?;
        last = loss.to_scalar::<f32>()? as f64;
        if !last.is_finite() {
            return Err(Error::Diverged {
                stage: "scene",
                unit: "inference step",
                step: it,
                loss: last,
            });
        }
        opt.backward_step(&loss)?;
    }
    let w = candle_nn::ops::softmax(logits.as_tensor(), candle_core::D::Minus1)?.detach();
    Ok((w, last))
}

/// For each scene, the training code whose rendering (all bands on, every pixel) has the
/// smallest mean squared colour error against it.
fn nearest_training_codes(model: &NfmpModel, scenes: &[&SceneData]) -> Result<Vec<usize>> {
    let e = model.embeddings().as_tensor().detach();
    let n = model.config().n_train;
    let renders = (0..n)
        .map(|j| render_rgb(model, &e.narrow(0, j, 1)?))
        .collect::<Result<Vec<_>>>()?;
    Ok(scenes
        .iter()
        .map(|s| {
            let se = |r: &Vec<f32>| -> f64 {
                r.chunks_exact(3)
                    .zip(&s.rgb)
                    .map(|(p, q)| (0..3).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>())
                    .sum()
            };
            renders
                .iter()
                .map(se)
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(0, |(j, _)| j)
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
    q.into_iter()
        .map(|rows| Trajectory::new(times.clone(), rows.concat(), c.dof))
        .collect()
}

/// The scene image of one code `z` `(1, latent)`, all bands on, evaluated in chunks of pixels.
pub fn render_scene(model: &NfmpModel, z: &Tensor) -> Result<SceneImage> {
    let c = model.config();
    let bytes = render_rgb(model, z)?.into_iter().map(to_byte).collect();
    SceneImage::new(c.width, c.height, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn nearest_training_code_of_a_rendered_code_is_that_code() {
        let mut cfg = crate::config::NfmpConfig::official(2, 8, 8, 4, 10);
        cfg.hidden = 8;
        cfg.latent_dim = 4;
        cfg.hyper_hidden = 8;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let dev = candle_core::Device::Cpu;
        let model = NfmpModel::new(&cfg, &mut rng, &dev).unwrap();
        let codes: Vec<f32> = (0..16).map(|_| rng.random_range(-1.0..1.0)).collect();
        model
            .embeddings()
            .set(&Tensor::from_vec(codes, (4, 4), &dev).unwrap())
            .unwrap();
        let e = model.embeddings().as_tensor().detach();
        // Scenes rendered from codes 2, 0, 3, 1: each has a zero-error match, its own code.
        let order = [2usize, 0, 3, 1];
        let scenes: Vec<SceneData> = order
            .iter()
            .map(|&j| {
                let v = render_rgb(&model, &e.narrow(0, j, 1).unwrap()).unwrap();
                SceneData {
                    rgb: v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
                }
            })
            .collect();
        let refs: Vec<&SceneData> = scenes.iter().collect();
        assert_eq!(nearest_training_codes(&model, &refs).unwrap(), order);
    }
}
