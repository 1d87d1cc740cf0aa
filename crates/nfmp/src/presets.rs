//! The official settings as data: `presets/official.toml` in this crate holds every number of
//! [`TrainConfig::official`] and [`InferConfig::official`] (and [`crate::LossWeights::default`]).

use serde::{Deserialize, Serialize};

use crate::config::{InferConfig, TrainConfig};

/// The TOML text of `presets/official.toml`.
pub const OFFICIAL: &str = include_str!("../presets/official.toml");

/// The TOML text of `presets/fast-infer.toml` ([`InferConfig::fast`]).
pub const FAST_INFER: &str = include_str!("../presets/fast-infer.toml");

/// [`InferConfig::fast`], parsed from the embedded `presets/fast-infer.toml`.
pub(crate) fn fast_infer() -> InferConfig {
    // The shipped file is checked by the tests below; a failure is a build error.
    toml::from_str(FAST_INFER).unwrap_or_else(|e| {
        panic!("the shipped preset presets/fast-infer.toml does not parse: {e}")
    })
}

/// Training and inference settings of one preset file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    /// Training.
    pub train: TrainConfig,
    /// Inference on new scenes.
    pub infer: InferConfig,
}

impl Preset {
    /// The official settings, parsed from the embedded `presets/official.toml`.
    pub fn official() -> Self {
        // The shipped file is checked by the tests below; a failure is a build error.
        toml::from_str(OFFICIAL).unwrap_or_else(|e| {
            panic!("the shipped preset presets/official.toml does not parse: {e}")
        })
    }
}

#[cfg(test)]
mod tests {
    //! The previous constructors' values (spec `method-nfmp.md` §3.1 Sim column, §3.2, §4),
    //! written out once as an independent record.
    use super::*;
    use crate::config::LossWeights;

    fn previous_infer() -> InferConfig {
        InferConfig {
            steps: 200,
            lr: 0.1,
            pixels_per_scene: 8192,
            c2f_scale: 5.0,
            batch: 40,
            out_steps: 0,
            start_logit: 0.0,
            start_pairs: false,
            start_pixels: 0,
            finish_steps: 0,
            finish_pixels: 0,
            variance_sampling: 0.0,
            variance_unbiased: false,
            restarts: 0,
            free_code: false,
            free_code_lr: 1e-3,
            crossfade_blur: 0.0,
            crossfade_refine: false,
        }
    }

    fn previous_train() -> TrainConfig {
        TrainConfig {
            hidden: 256,
            latent_dim: 128,
            hyper_hidden: 64,
            scene_field: Default::default(),
            epochs: 1500,
            batch_size: 0,
            pixels_per_scene: 8192,
            steps_per_demo: 100,
            lr_networks: 1e-3,
            lr_embeddings: 1e-4,
            loss: LossWeights {
                scene: 3e4,
                motion: 1e5,
                deformation: 0.1,
                code: 1e6,
            },
            c2f_scale: 1.0,
            validate_every: 20,
            validate_after: 1000,
            validation: previous_infer(),
            joint_offset: true,
            blend_motion: 0.0,
            variance_sampling: 0.0,
            variance_unbiased: false,
            deform_anchor: 0.0,
        }
    }

    #[test]
    fn the_file_parses_to_the_previous_values() {
        let p: Preset = toml::from_str(OFFICIAL).unwrap();
        assert_eq!(p.train, previous_train());
        assert_eq!(p.infer, previous_infer());
        assert_eq!(TrainConfig::official(), previous_train());
        assert_eq!(InferConfig::official(), previous_infer());
        assert_eq!(LossWeights::default(), previous_train().loss);
    }

    #[test]
    fn unknown_fields_are_refused() {
        let text = OFFICIAL.replacen("[infer]\n", "[infer]\nstep = 3\n", 1);
        let e = toml::from_str::<Preset>(&text).unwrap_err().to_string();
        assert!(e.contains("step"), "{e}");
        let text = OFFICIAL.replacen("[train.loss]\n", "[train.loss]\nscenes = 3\n", 1);
        let e = toml::from_str::<Preset>(&text).unwrap_err().to_string();
        assert!(e.contains("scenes"), "{e}");
    }
}
