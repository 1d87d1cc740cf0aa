//! The staged fit of the convex weights behind [`crate::InferConfig::fast`] (issue 16): the
//! nearest training code compared on a fixed subset of pixels as the start, `steps` Adam steps
//! on few random pixels per scene under the (compressed) coarse-to-fine schedule, then
//! `finish_steps` steps on more pixels with every band on.
//!
//! The loss, the optimiser (Adam on the logits, torch's update) and the sampling are those of
//! the official fit; only the number of pixels per step and the start's pixel set change, so
//! with `start_pixels = 0` and `finish_steps = 0` this is the official fit.

use candle_core::Tensor;
use rand::seq::index;
use rand_chacha::ChaCha8Rng;

use super::{Plan, fit_planned, official_step};
use crate::config::InferConfig;
use crate::data::{PixelSampler, SceneData};
use crate::error::Result;
use crate::model::NfmpModel;

/// Fits the convex weights of `scenes` (see the module documentation); `model` is frozen.
/// Returns (weights `(B, n_train)`, last scaled loss).
pub(crate) fn fit_weights_staged(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    cfg: &InferConfig,
    sampler: Option<&PixelSampler>,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    let n = model.config().n_train;
    let b = scenes.len();
    let mut start = vec![0f32; b * n];
    if cfg.start_logit > 0.0 {
        let nearest = nearest_codes_on_subset(model, scenes, coords, cfg.start_pixels, rng)?;
        for (k, &j) in nearest.iter().enumerate() {
            start[k * n + j] = cfg.start_logit as f32;
        }
    }
    let finish_pixels = if cfg.finish_pixels == 0 {
        cfg.pixels_per_scene
    } else {
        cfg.finish_pixels
    };
    let (full_s, full_d, _) = model.full_alphas();
    let official = official_step(model, cfg);
    let step = |it: usize| {
        if it < cfg.steps {
            official(it)
        } else {
            (finish_pixels, full_s, full_d)
        }
    };
    let plan = Plan {
        lr: cfg.lr,
        steps: cfg.steps + cfg.finish_steps,
        step: &step,
        sampler,
    };
    fit_planned(model, scenes, coords, start, &plan, rng)
}

/// For each scene, the training code whose rendering (all bands on) has the smallest squared
/// colour error against it on one fixed random set of `pixels` pixels (every pixel when 0 or at
/// least the image size), all codes rendered in one batched evaluation.
pub(crate) fn nearest_codes_on_subset(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    pixels: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<usize>> {
    let picked: Vec<usize> = if pixels == 0 || pixels >= coords.len() {
        (0..coords.len()).collect()
    } else {
        index::sample(rng, coords.len(), pixels).into_vec()
    };
    let e = model.embeddings().as_tensor().detach();
    let n = model.config().n_train;
    let p = picked.len();
    let flat: Vec<f32> = picked.iter().flat_map(|&i| coords[i]).collect();
    let x = Tensor::from_vec(flat, (1, p, 2), model.device())?.repeat((n, 1, 1))?;
    let (a_s, a_d, _) = model.full_alphas();
    let (rgb, _) = model.scene(&e, &x, a_s, a_d)?;
    let renders = rgb.to_vec3::<f32>()?;
    Ok(scenes
        .iter()
        .map(|s| {
            let se = |r: &Vec<Vec<f32>>| -> f64 {
                r.iter()
                    .zip(&picked)
                    .map(|(c, &i)| {
                        (0..3)
                            .map(|k| ((c[k] - s.rgb[i][k]) as f64).powi(2))
                            .sum::<f64>()
                    })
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

#[cfg(test)]
mod tests {
    use super::super::test_support::{rendered_codes, tiny_model};
    use super::*;
    use rand::SeedableRng;

    /// The tiny model (seed 3), the scenes rendered from codes `order`, every pixel's coordinates.
    fn model_and_scenes(order: &[usize]) -> (NfmpModel, Vec<SceneData>, Vec<[f32; 2]>) {
        let model = tiny_model(&mut ChaCha8Rng::seed_from_u64(3), 1.0);
        let scenes = rendered_codes(&model, order);
        (model, scenes, crate::data::pixel_coords(8, 8))
    }

    #[test]
    fn nearest_code_on_a_pixel_subset_of_a_rendered_code_is_that_code() {
        let order = [2usize, 0, 3, 1];
        let (model, scenes, coords) = model_and_scenes(&order);
        let refs: Vec<&SceneData> = scenes.iter().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for pixels in [0, 16, 64, 1000] {
            let got = nearest_codes_on_subset(&model, &refs, &coords, pixels, &mut rng).unwrap();
            assert_eq!(got, order, "{pixels} pixels");
        }
    }

    #[test]
    fn without_stages_the_staged_fit_is_the_official_fit() {
        // start_logit 0, start_pixels 0, finish_steps 0: the same samples in the same order,
        // so the same weights to the bit as `fit_weights` (the official code path).
        let (model, scenes, coords) = model_and_scenes(&[1, 3]);
        let refs: Vec<&SceneData> = scenes.iter().collect();
        let mut cfg = InferConfig::official();
        cfg.steps = 7;
        cfg.pixels_per_scene = 32;
        let frozen = model.frozen().unwrap();
        let (w_official, l_official) = super::super::fit_weights(
            &model,
            &refs,
            &coords,
            &cfg,
            &mut ChaCha8Rng::seed_from_u64(9),
        )
        .unwrap();
        let (w_staged, l_staged) = fit_weights_staged(
            &frozen,
            &refs,
            &coords,
            &cfg,
            None,
            &mut ChaCha8Rng::seed_from_u64(9),
        )
        .unwrap();
        assert_eq!(
            w_official.to_vec2::<f32>().unwrap(),
            w_staged.to_vec2::<f32>().unwrap()
        );
        assert_eq!(l_official, l_staged);
    }

    #[test]
    fn the_fast_fit_of_a_rendered_code_keeps_that_code() {
        let order = [2usize, 0, 3, 1];
        let (model, scenes, coords) = model_and_scenes(&order);
        let refs: Vec<&SceneData> = scenes.iter().collect();
        let mut cfg = InferConfig::fast();
        // The nearest-code start on a pixel subset (the fast preset itself starts uniform).
        cfg.start_logit = 4.0;
        cfg.start_pixels = 16;
        cfg.pixels_per_scene = 16;
        cfg.finish_pixels = 64;
        let frozen = model.frozen().unwrap();
        let (w, _) = fit_weights_staged(
            &frozen,
            &refs,
            &coords,
            &cfg,
            None,
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        // The start gives e^4 / (e^4 + 3) = 0.948 to the nearest code; the coarse-to-fine
        // steps may move some weight away (the coarse renderings differ from the all-band
        // scene), but the scene's own code must stay the dominant one.
        for (row, &j) in w.to_vec2::<f32>().unwrap().iter().zip(&order) {
            let best = row
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map(|(k, _)| k);
            assert_eq!(best, Some(j), "{row:?}");
            assert!(row[j] > 0.5, "{row:?}");
        }
    }
}
