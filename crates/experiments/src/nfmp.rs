//! The NFMP benchmarks: the two simulated tasks (reach-into-hole, between-walls) with their Panda
//! demonstrations, the CPU presets of training and inference, and the reproduction that trains
//! NFMP and its three baselines and writes the report.

pub mod generate;
pub mod plot;
pub mod render;
pub mod report;
pub mod tasks;

pub use generate::{Generator, Split, write_task};
pub use report::{ModeConfig, mode_config, reproduce};
pub use tasks::Task;

/// The reduced CPU training configuration (documented in the report).
pub fn quick_train_config(epochs: usize) -> ::nfmp::TrainConfig {
    let mut c = ::nfmp::TrainConfig::official();
    c.hidden = 64;
    c.epochs = epochs;
    c.pixels_per_scene = 1024;
    c.c2f_scale = 1500.0 / epochs as f64;
    c.validate_every = (epochs / 4).max(1);
    c.validate_after = epochs / 2;
    c.validation = quick_infer_config();
    c
}

/// The start logit of inference on the training code nearest to the scene
/// ([`::nfmp::InferConfig::start_logit`]; the official code starts at uniform weights). Chosen
/// from {2, 3, 4, 6} as the value with the smallest error of inference on the training scenes
/// (the model-selection criterion) for one quick reach-into-hole model (see `docs/experiments.md`).
pub const START_LOGIT: f64 = 4.0;

/// The reduced CPU inference configuration.
pub fn quick_infer_config() -> ::nfmp::InferConfig {
    let mut c = ::nfmp::InferConfig::official();
    c.pixels_per_scene = 1024;
    c.batch = 32;
    c.start_logit = START_LOGIT;
    c
}
