//! Free codes at inference, the ablation of thesis Fig. 4.3 (issue 15 item 4): the code z of
//! each scene is optimised directly on the scene loss, unconstrained, instead of as a convex
//! combination of the training codes. The start is the convex fit's start (the nearest training
//! code with [`InferConfig::start_logit`] > 0, the mean code otherwise), so the two differ only
//! in what is optimised. The thesis's point: outside the convex hull the fields may map a code
//! to a scene that fits and a motion that does not.

use candle_core::{Tensor, Var};
use rand_chacha::ChaCha8Rng;

use super::{Plan, nearest_training_codes, official_step, run_plan};
use crate::config::InferConfig;
use crate::data::SceneData;
use crate::error::Result;
use crate::model::NfmpModel;

/// Fits one free code per scene on the `frozen` model: `cfg.steps` Adam steps at
/// `cfg.free_code_lr` on `cfg.pixels_per_scene` random pixels per scene, the coarse-to-fine
/// schedule replayed as in the convex fit. Returns (codes `(B, latent)`, last scaled loss).
pub(crate) fn fit_free_codes(
    model: &NfmpModel,
    scenes: &[&SceneData],
    coords: &[[f32; 2]],
    cfg: &InferConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Tensor, f64)> {
    let dev = model.device();
    let n = model.config().n_train;
    let b = scenes.len();
    let mut start = vec![0f32; b * n];
    if cfg.start_logit > 0.0 {
        for (k, j) in nearest_training_codes(model, scenes)?
            .into_iter()
            .enumerate()
        {
            start[k * n + j] = cfg.start_logit as f32;
        }
    }
    let w = candle_nn::ops::softmax(
        &Tensor::from_vec(start, (b, n), dev)?,
        candle_core::D::Minus1,
    )?;
    let z = Var::from_tensor(&w.matmul(&model.embeddings().as_tensor().detach())?)?;
    let step = official_step(model, cfg);
    let plan = Plan {
        lr: cfg.free_code_lr,
        steps: cfg.steps,
        step: &step,
        sampler: None,
    };
    let last = run_plan(model, scenes, coords, &z, &|z| Ok(z.clone()), &plan, rng)?;
    Ok((z.as_tensor().detach(), last))
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{rendered, tiny_model};
    use super::super::{render_rgb, squared_error};
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_free_code_reaches_a_scene_outside_the_convex_hull() {
        // The scene of z* = 1.8·e0 − 0.8·e1, outside the hull of the training codes: its own
        // code has zero loss, every convex blend a positive one. From the nearest training
        // code the free fit must get much closer to it than that start.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let model = tiny_model(&mut rng, 3.0);
        let e = model.embeddings().as_tensor().detach();
        let target = ((e.narrow(0, 0, 1).unwrap() * 1.8).unwrap()
            - (e.narrow(0, 1, 1).unwrap() * 0.8).unwrap())
        .unwrap();
        let scene = rendered(&model, &target);
        let coords = crate::data::pixel_coords(8, 8);
        let mut cfg = InferConfig::official();
        cfg.steps = 300;
        cfg.pixels_per_scene = 64;
        cfg.c2f_scale = 1000.0;
        cfg.start_logit = 30.0;
        cfg.free_code_lr = 0.05;
        let start = nearest_training_codes(&model, &[&scene]).unwrap()[0];
        let start_err = squared_error(
            &render_rgb(&model, &e.narrow(0, start, 1).unwrap()).unwrap(),
            &scene.rgb,
        );
        let frozen = model.frozen().unwrap();
        let (z, loss) = fit_free_codes(&frozen, &[&scene], &coords, &cfg, &mut rng).unwrap();
        assert!(loss.is_finite());
        let err = squared_error(&render_rgb(&model, &z).unwrap(), &scene.rgb);
        assert!(err < 0.2 * start_err, "free fit {err}, start {start_err}");
    }
}
