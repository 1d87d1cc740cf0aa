//! The NFMP benchmarks: the two simulated tasks (reach-into-hole, between-walls) with their Panda
//! demonstrations, the CPU presets of training and inference, and the reproduction that trains
//! NFMP and its three baselines and writes the report, and the ablations of thesis Fig. 4.2 and
//! 4.3 ([`reproduce_ablations`]).

pub mod ablations;
pub mod distractors;
pub mod generate;
pub mod plot;
pub mod render;
pub mod report;
pub mod sdf_scenes;
pub mod tasks;
pub mod two_sided;
pub mod user_folder;

pub use ablations::reproduce_ablations;
pub use generate::{Generator, Split, write_task};
pub use report::{ModeConfig, mode_config, reproduce};
pub use tasks::Task;

/// The TOML text of `presets/nfmp-train-quick.toml`: the reduced CPU training and inference of
/// `train nfmp --preset quick` and `nfmp-infer` (a `train` and an `infer` table).
pub const TRAIN_QUICK: &str = include_str!("../presets/nfmp-train-quick.toml");

/// The reduced CPU training configuration (`presets/nfmp-train-quick.toml`, 600 epochs), for
/// `epochs` epochs: the coarse-to-fine schedule is stretched to them (`c2f_scale = 1500/epochs`)
/// and validation runs every `epochs/4` epochs from `epochs/2` on.
pub fn quick_train_config(epochs: usize) -> ::nfmp::TrainConfig {
    let mut c = quick_preset().train;
    if c.epochs != epochs {
        c.epochs = epochs;
        c.c2f_scale = 1500.0 / epochs as f64;
        c.validate_every = (epochs / 4).max(1);
        c.validate_after = epochs / 2;
    }
    c
}

fn quick_preset() -> ::nfmp::presets::Preset {
    // The shipped file is checked by the tests of `report`; a failure is a build error.
    toml::from_str(TRAIN_QUICK).unwrap_or_else(|e| {
        panic!("the shipped preset presets/nfmp-train-quick.toml does not parse: {e}")
    })
}

/// The start logit of inference on the training code nearest to the scene
/// ([`::nfmp::InferConfig::start_logit`]; the official code starts at uniform weights). Chosen
/// from {2, 3, 4, 6} as the value with the smallest error of inference on the training scenes
/// (the model-selection criterion) for one quick reach-into-hole model (see `docs/experiments.md`).
/// The preset files write it out; a test checks they agree.
pub const START_LOGIT: f64 = 4.0;

/// The reduced CPU inference configuration (`presets/nfmp-train-quick.toml`).
pub fn quick_infer_config() -> ::nfmp::InferConfig {
    quick_preset().infer
}
