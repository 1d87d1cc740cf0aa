//! Neural Field Movement Primitives (method B, thesis ch. 4; Tekden et al., IROS 2023).
//!
//! Demonstrations are (scene image, joint trajectory) pairs; see [`read_demos`] for the file layout.
//! The principal entry points are `train` and `infer` (in progress).

mod demo;
mod error;

pub use demo::{
    Demonstration, PARAMS_FILE, SCENE_FILE, SceneImage, TRAJECTORY_FILE, Trajectory,
    check_consistent, parse_numeric_csv, read_demo, read_demos, write_atomic, write_demos,
};
pub use error::{Error, Result};
