//! The nearest-demonstration baseline (issue 20): for a scene, the training trajectory of the
//! training code whose scene loss against it is smallest, i.e. what NFMP inference would return
//! with a one-hot blend chosen by the scene alone. NFMP generalises only where it beats this.

use crate::data::{SceneData, centred_rgb};
use crate::demo::{Demonstration, SceneImage, Trajectory};
use crate::error::{Error, Result};
use crate::infer::scene_losses;
use crate::model::NfmpModel;

/// What retrieval returns for one scene.
#[derive(Clone, Debug)]
pub struct Retrieved {
    /// Index of the chosen training demonstration.
    pub index: usize,
    /// Its trajectory (a copy of the training demonstration's).
    pub trajectory: Trajectory,
    /// The chosen code's scene loss 3e4·MSE over every pixel, all bands on.
    pub scene_loss: f64,
}

/// For each of `scenes`, the training demonstration (of `train`, the model's training set in
/// its order) whose code renders closest to the scene (smallest 3e4·MSE over every pixel).
/// Errors if `train` does not have one demonstration per code or a scene has another size.
pub fn retrieve_nearest(
    model: &NfmpModel,
    train: &[Demonstration],
    scenes: &[SceneImage],
) -> Result<Vec<Retrieved>> {
    let c = model.config();
    if train.len() != c.n_train {
        return Err(Error::RetrievalTrainingCount {
            demos: train.len(),
            codes: c.n_train,
        });
    }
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
    let data: Vec<SceneData> = scenes
        .iter()
        .map(|s| SceneData {
            rgb: centred_rgb(s),
        })
        .collect();
    let refs: Vec<&SceneData> = data.iter().collect();
    let losses = scene_losses(model, &refs)?;
    Ok(losses
        .iter()
        .map(|row| {
            let (index, &scene_loss) = row
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .unwrap_or((0, &f64::NAN));
            Retrieved {
                index,
                trajectory: train[index].trajectory.clone(),
                scene_loss,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    // That each scene retrieves its own demonstration is checked on a trained tiny model
    // (`tests/nfmp.rs`, the tiny-model round trips): a fresh model renders every code alike.
    #[test]
    fn one_demonstration_per_code_is_required() {
        let mut cfg = crate::config::NfmpConfig::official(1, 8, 8, 3, 2);
        cfg.hidden = 8;
        cfg.latent_dim = 4;
        cfg.hyper_hidden = 8;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let dev = candle_core::Device::Cpu;
        let model = NfmpModel::new(&cfg, &mut rng, &dev).unwrap();
        let e = model.embeddings().as_tensor().detach();
        let scene = crate::render_scene(&model, &e.narrow(0, 0, 1).unwrap()).unwrap();
        let train: Vec<Demonstration> = (0..2)
            .map(|i| Demonstration {
                name: format!("d{i}"),
                scene: scene.clone(),
                trajectory: Trajectory::new(vec![0.0, 1.0], vec![i as f64, 1.0], 1).unwrap(),
                task_params: None,
            })
            .collect();
        let e = retrieve_nearest(&model, &train, std::slice::from_ref(&scene)).unwrap_err();
        assert!(
            matches!(e, Error::RetrievalTrainingCount { demos: 2, codes: 3 }),
            "{e}"
        );
        let small = SceneImage::new(4, 4, vec![0; 48]).unwrap();
        let e = retrieve_nearest(
            &model,
            &[train[0].clone(), train[1].clone(), train[0].clone()],
            &[small],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("8x8"), "{e}");
    }
}
