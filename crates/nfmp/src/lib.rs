//! Neural Field Movement Primitives (method B, thesis ch. 4; Tekden, Deisenroth, Bekiroglu, IROS 2023).
//!
//! The principal entry points are [`train`], which fits one embedding per demonstration together
//! with a scene field (template + deformation) and a motion field, and [`infer`], which finds the
//! convex combination of training embeddings that explains a new scene image and returns its trajectory.
//! Demonstrations are (scene image, joint trajectory) pairs; see [`read_demos`] for the file layout.

mod baselines;
mod config;
pub mod cost;
mod data;
mod demo;
mod error;
mod infer;
mod metric;
mod model;
pub mod presets;
pub mod shape;
mod train;

pub use baselines::{
    Cnmp, CnmpCondition, CnmpConfig, ProMpConfig, Retrieved, TpProMp, fit_tp_promp,
    retrieve_nearest, train_cnmp,
};
pub use config::{
    InferConfig, LossWeights, MAX_HIDDEN, MAX_HYPER_HIDDEN, MAX_ITERATIONS, MAX_LATENT_DIM,
    MAX_OUT_STEPS, MAX_POINTS_PER_STEP, NfmpConfig, TrainConfig,
};
pub use data::{centred_rgb, pixel_coords, to_byte, uniform_times};
pub use demo::{
    Demonstration, MAX_SCENE_PIXELS, PARAMS_FILE, SCENE_FILE, SceneImage, TRAJECTORY_FILE,
    Trajectory, check_consistent, parse_numeric_csv, read_demo, read_demos, write_atomic,
    write_demos,
};
pub use error::{Error, Result};
pub use infer::{Inference, ONE_HOT_WEIGHT, alphas_at, generate, infer, infer_many, render_scene};
pub use metric::{mean_joint_error_deg, summarise};
pub use model::{
    MAX_BANDS, MAX_COUNT, MAX_DIM, MAX_WIDTH, MODEL_KIND, NfmpModel, NfmpStart, SceneField,
    TrainingRecord, open_for_training,
};
pub use train::{EpochLog, Progress, TrainReport, train, train_until};
