//! The named presets as data: `presets/{smoke,quick,full}.toml` in this crate hold every number of
//! [`TrainConfig`], [`TransferConfig`], [`PoolConfig`] and [`AlignmentConfig`] at each size; the
//! constructors (`TrainConfig::quick()` …) load the embedded file, so each number has one source.

use serde::{Deserialize, Serialize};

use crate::alignment::AlignmentConfig;
use crate::config::{TrainConfig, TransferConfig};
use crate::parts::PoolConfig;

/// The name of a preset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PresetName {
    /// Seconds (CI).
    Smoke,
    /// Minutes on 2 cores.
    Quick,
    /// The paper's configuration.
    Full,
}

impl PresetName {
    /// All three, smallest first.
    pub const ALL: [PresetName; 3] = [PresetName::Smoke, PresetName::Quick, PresetName::Full];

    /// Lower-case name (`smoke`, `quick`, `full`), the file stem of the preset.
    pub fn name(self) -> &'static str {
        match self {
            PresetName::Smoke => "smoke",
            PresetName::Quick => "quick",
            PresetName::Full => "full",
        }
    }

    /// The TOML text of the preset as shipped in `presets/<name>.toml`.
    pub fn text(self) -> &'static str {
        match self {
            PresetName::Smoke => include_str!("../presets/smoke.toml"),
            PresetName::Quick => include_str!("../presets/quick.toml"),
            PresetName::Full => include_str!("../presets/full.toml"),
        }
    }

    /// The preset, parsed from its embedded file.
    pub fn preset(self) -> Preset {
        // The shipped files are checked by the tests of this module; a failure is a build error.
        toml::from_str(self.text()).unwrap_or_else(|e| {
            panic!(
                "the shipped preset presets/{}.toml does not parse: {e}",
                self.name()
            )
        })
    }
}

/// The TOML text of `presets/fast-transfer.toml` ([`TransferConfig::fast`]).
pub const FAST_TRANSFER: &str = include_str!("../presets/fast-transfer.toml");

/// [`TransferConfig::fast`]: the full preset's transfer with the fields of
/// `presets/fast-transfer.toml` over it.
pub(crate) fn fast_transfer() -> TransferConfig {
    // The shipped files are checked by the tests of this module; a failure is a build error.
    let mut base = toml::Value::try_from(PresetName::Full.preset().transfer)
        .unwrap_or_else(|e| panic!("the full transfer preset does not serialise: {e}"));
    let over: toml::Value = toml::from_str(FAST_TRANSFER).unwrap_or_else(|e| {
        panic!("the shipped preset presets/fast-transfer.toml does not parse: {e}")
    });
    if let (Some(b), Some(o)) = (base.as_table_mut(), over.as_table()) {
        for (k, v) in o {
            b.insert(k.clone(), v.clone());
        }
    }
    base.try_into()
        .unwrap_or_else(|e| panic!("presets/fast-transfer.toml over the full preset: {e}"))
}

/// Every configuration of one size (one preset file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    /// Training of a part model (the experiment sets `learn_pose` and `seed` per part).
    pub train: TrainConfig,
    /// Transfer onto a point cloud.
    pub transfer: TransferConfig,
    /// Sample pools of the part training sets.
    pub pools: PoolConfig,
    /// The whole-object self-alignment experiment.
    pub alignment: AlignmentConfig,
}

#[cfg(test)]
mod tests {
    //! The previous constructors' values, written out once as an independent record (method spec
    //! §9 cheat-sheet for `full`), against the files.
    use super::*;
    use crate::config::{ModelConfig, SearchApproach};

    fn model(latent_dim: usize, hidden: usize, hidden_layers: usize) -> ModelConfig {
        ModelConfig {
            latent_dim,
            hidden,
            hidden_layers,
            hyper_hidden: hidden,
            pe_bands: 5,
        }
    }

    fn full_train() -> TrainConfig {
        TrainConfig {
            model: model(128, 256, 3),
            instances: 64,
            epochs: 2000,
            batch_size: 16,
            samples_per_instance: 2000,
            radius: 0.5,
            lr_hyper: 1e-4,
            lr_latent: 1e-4,
            lr_pose: 1e-3,
            learn_pose: true,
            learn_scale: true,
            w_sdf: 3000.0,
            w_latent: 1e4,
            latent_init_std: 0.01,
            checkpoint_every: 100,
            seed: 0,
        }
    }

    fn quick_train() -> TrainConfig {
        TrainConfig {
            model: model(32, 64, 3),
            instances: 16,
            epochs: 250,
            batch_size: 8,
            samples_per_instance: 1000,
            lr_hyper: 5e-4,
            lr_latent: 5e-4,
            lr_pose: 3e-3,
            checkpoint_every: 50,
            ..full_train()
        }
    }

    fn smoke_train() -> TrainConfig {
        TrainConfig {
            model: model(16, 32, 2),
            instances: 4,
            epochs: 30,
            batch_size: 4,
            samples_per_instance: 400,
            lr_hyper: 1e-3,
            lr_latent: 1e-3,
            lr_pose: 3e-3,
            checkpoint_every: 0,
            ..full_train()
        }
    }

    fn full_transfer() -> TransferConfig {
        TransferConfig {
            restarts: 16,
            steps: 100,
            lr: 1e-2,
            init_twist_std: 0.2,
            init_scale_range: (0.5, 2.0),
            free_space_samples: 2000,
            free_space_margin: 0.3,
            surface_per_step: 500,
            free_per_step: 500,
            radius: 0.5,
            w_sdf: 3000.0,
            w_latent: 1e5,
            w_scale: 250.0,
            max_points: 4000,
            min_points: 50,
            extent_range_m: (0.01, 2.0),
            search_centres: 16,
            search_orientations: 8,
            search_keep: 16,
            search_normal_aligned: true,
            search_approach: vec![SearchApproach::Normal, SearchApproach::Centroid],
            search_support: (0.02, 0.5),
            top_k: 5,
            filter_collisions: true,
            mesh_resolution: 32,
            mesh_level: 0.035,
            seed: 0,
            candidate_keep: 0,
            pruning_per_step: 0,
            prune_share: 0.5,
            search_selection_draws: 8,
        }
    }

    fn quick_transfer() -> TransferConfig {
        TransferConfig {
            restarts: 8,
            steps: 80,
            surface_per_step: 200,
            free_per_step: 200,
            free_space_samples: 1000,
            max_points: 2000,
            search_centres: 16,
            search_orientations: 4,
            search_keep: 8,
            pruning_per_step: 100,
            ..full_transfer()
        }
    }

    fn smoke_transfer() -> TransferConfig {
        TransferConfig {
            restarts: 4,
            steps: 20,
            surface_per_step: 128,
            free_per_step: 128,
            free_space_samples: 500,
            max_points: 1000,
            search_centres: 4,
            search_orientations: 4,
            search_keep: 4,
            mesh_resolution: 16,
            ..full_transfer()
        }
    }

    fn pools(surface: usize, near_per_sigma: usize, uniform: usize) -> PoolConfig {
        PoolConfig {
            surface,
            near_per_sigma,
            sigmas: vec![0.5625, 0.05625],
            uniform,
        }
    }

    /// Whole-object settings on a part preset: radius 1.5, poses without scales, latent ×2,
    /// perturbations up to 30° and 0.1.
    fn alignment(
        mut train: TrainConfig,
        pools: PoolConfig,
        chamfer_points: usize,
    ) -> AlignmentConfig {
        train.radius = 1.5;
        train.learn_pose = true;
        train.learn_scale = false;
        train.model.latent_dim *= 2;
        AlignmentConfig {
            train,
            max_angle_deg: 30.0,
            max_shift: 0.1,
            pools,
            chamfer_points,
        }
    }

    fn previous(name: PresetName) -> Preset {
        match name {
            PresetName::Full => {
                let mut a = full_train();
                a.batch_size = 4;
                a.samples_per_instance = 8000;
                a.lr_latent = 1e-3;
                Preset {
                    train: full_train(),
                    transfer: full_transfer(),
                    pools: pools(250_000, 11_750, 1_500),
                    alignment: alignment(a, pools(250_000, 11_750, 1_500), 30_000),
                }
            }
            PresetName::Quick => {
                let mut a = quick_train();
                a.instances = 6;
                a.batch_size = 6;
                a.epochs = 100;
                Preset {
                    train: quick_train(),
                    transfer: quick_transfer(),
                    pools: pools(25_000, 1_175, 150),
                    alignment: alignment(a, pools(25_000, 1_175, 150), 3000),
                }
            }
            PresetName::Smoke => {
                let mut a = smoke_train();
                a.instances = 3;
                a.batch_size = 3;
                Preset {
                    train: smoke_train(),
                    transfer: smoke_transfer(),
                    pools: pools(5_000, 500, 100),
                    alignment: alignment(a, pools(5_000, 500, 100), 1000),
                }
            }
        }
    }

    #[test]
    fn every_file_parses_to_the_previous_values() {
        for name in PresetName::ALL {
            let parsed: Preset = toml::from_str(name.text())
                .unwrap_or_else(|e| panic!("presets/{}.toml: {e}", name.name()));
            assert_eq!(parsed, previous(name), "presets/{}.toml", name.name());
        }
    }

    #[test]
    fn constructors_are_the_files() {
        for name in PresetName::ALL {
            let p = previous(name);
            let (train, transfer, pools, alignment, model) = match name {
                PresetName::Smoke => (
                    TrainConfig::smoke(),
                    TransferConfig::smoke(),
                    PoolConfig::smoke(),
                    AlignmentConfig::smoke(),
                    ModelConfig::smoke(),
                ),
                PresetName::Quick => (
                    TrainConfig::quick(),
                    TransferConfig::quick(),
                    PoolConfig::quick(),
                    AlignmentConfig::quick(),
                    ModelConfig::quick(),
                ),
                PresetName::Full => (
                    TrainConfig::full(),
                    TransferConfig::full(),
                    PoolConfig::full(),
                    AlignmentConfig::full(),
                    ModelConfig::full(),
                ),
            };
            assert_eq!(model, p.train.model);
            assert_eq!(train, p.train);
            assert_eq!(transfer, p.transfer);
            assert_eq!(pools, p.pools);
            assert_eq!(alignment, p.alignment);
        }
    }

    #[test]
    fn unknown_fields_are_refused() {
        let text = PresetName::Smoke
            .text()
            .replacen("[transfer]\n", "[transfer]\nstepz = 3\n", 1);
        let e = toml::from_str::<Preset>(&text).unwrap_err().to_string();
        assert!(e.contains("stepz"), "{e}");
        let text =
            PresetName::Smoke
                .text()
                .replacen("[train.model]\n", "[train.model]\nwidth = 3\n", 1);
        let e = toml::from_str::<Preset>(&text).unwrap_err().to_string();
        assert!(e.contains("width"), "{e}");
    }
}
