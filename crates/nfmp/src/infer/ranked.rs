//! Restarts ranked by the scene loss ([`crate::InferConfig::restarts`], issue 20): the fit is
//! started at each of the `restarts` training codes whose renderings are closest to the scene
//! (logit `start_logit` on that code, 0 elsewhere), and of the fitted blends and their starts
//! the one whose rendering has the smallest full-image scene loss (3e4·MSE over every pixel,
//! all bands on, unweighted) is kept.
//!
//! The fit itself samples pixels (a noisy loss) and replays the coarse-to-fine schedule, so it
//! can end at a blend that renders worse than where it started; ranking every candidate by the
//! exact loss keeps the best one the scene supports, and never does worse than its start.

use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;

use super::{fit_from, render_rgb, scene_losses, squared_error};
use crate::config::InferConfig;
use crate::data::{PixelSampler, SceneData};
use crate::error::Result;
use crate::model::NfmpModel;

/// Fits `scenes` from `cfg.restarts` starts each and keeps, per scene, the candidate with the
/// smallest full-image scene loss; `model` is frozen. Returns (weights `(B, n_train)`, the last
/// sampled loss of the first restart's fit).
pub(crate) fn fit_weights_ranked(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    cfg: &InferConfig,
    sampler: Option<&PixelSampler>,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    let n = model.config().n_train;
    let b = scenes.len();
    let k = cfg.restarts.clamp(1, n);
    let order: Vec<Vec<usize>> = scene_losses(model, scenes)?
        .iter()
        .map(|row| {
            let mut idx: Vec<usize> = (0..n).collect();
            idx.sort_by(|&a, &c| row[a].total_cmp(&row[c]));
            idx
        })
        .collect();
    let s = cfg.start_logit as f32;
    // candidates[scene] = weight rows (each of n) to rank.
    let mut candidates: Vec<Vec<Vec<f32>>> = vec![Vec::with_capacity(2 * k); b];
    let mut first_loss = f64::NAN;
    for r in 0..k {
        let mut start = vec![0f32; b * n];
        for (scene, idx) in order.iter().enumerate() {
            start[scene * n + idx[r]] = s;
        }
        let st = Tensor::from_vec(start.clone(), (b, n), model.device())?;
        let st = candle_nn::ops::softmax(&st, candle_core::D::Minus1)?.to_vec2::<f32>()?;
        let (w, loss) = fit_from(model, scenes, coords, cfg, sampler, start, rng)?;
        if r == 0 {
            first_loss = loss;
        }
        for (scene, (fitted, started)) in w.to_vec2::<f32>()?.into_iter().zip(st).enumerate() {
            candidates[scene].push(fitted);
            candidates[scene].push(started);
        }
    }
    let e = model.embeddings().as_tensor().detach();
    let mut best = Vec::with_capacity(b * n);
    for (scene, cands) in scenes.iter().zip(&candidates) {
        let mut pick = (f64::INFINITY, 0);
        for (c, w) in cands.iter().enumerate() {
            let z = Tensor::from_vec(w.clone(), (1, n), model.device())?.matmul(&e)?;
            let err = squared_error(&render_rgb(model, &z)?, &scene.rgb);
            if err < pick.0 {
                pick = (err, c);
            }
        }
        best.extend_from_slice(&cands[pick.1]);
    }
    Ok((Tensor::from_vec(best, (b, n), model.device())?, first_loss))
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{rendered_codes, tiny_model};
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_rendered_training_code_is_kept_exactly() {
        // A tiny random model with 4 random codes; scene k is the rendering of code order[k],
        // so its own code has zero full-image loss. With a start logit of 30 each start is
        // one-hot to float precision; the kept weights of every scene (in its own row, scenes
        // permuted against the codes) must be on its code.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let model = tiny_model(&mut rng, 1.0);
        let order = [3usize, 1, 0, 2];
        let scenes = rendered_codes(&model, &order);
        let refs: Vec<&SceneData> = scenes.iter().collect();
        let coords = crate::data::pixel_coords(8, 8);
        let mut icfg = InferConfig::official();
        icfg.steps = 5;
        icfg.pixels_per_scene = 16;
        icfg.start_logit = 30.0;
        icfg.restarts = 2;
        let frozen = model.frozen().unwrap();
        let (w, _) = fit_weights_ranked(&frozen, &refs, &coords, &icfg, None, &mut rng).unwrap();
        for (row, &j) in w.to_vec2::<f32>().unwrap().iter().zip(&order) {
            assert!(row[j] > 0.999, "scene of code {j}: {row:?}");
        }
    }
}
