//! Grasp transfer through self-aligning implicit models of local surfaces (method A, thesis ch. 3;
//! Tekden, Deisenroth, Bekiroglu, RA-L 2023).
//!
//! The principal items are [`train`], which fits a [`PartModel`] (a hypernetwork SDF of the local
//! surface around one demonstrated grasp, with a learned pose per training instance) to a
//! [`PartDataset`], and [`transfer`], which fits that model to a novel object's point cloud and
//! returns grasps in the world frame, best first.
//!
//! The building blocks are the shared ones: the hypernetwork, positional encoding, schedule,
//! fused generated MLP, fused Adam and checkpoints of `nf-core`, the SE(3) exp map of
//! `lie::tensor` (see [`model`] for the numerical differences from the crate's former local
//! copies).
//!
//! # Quirks of the official code, and what this port does
//!
//! 1. **Inverse-scale SDF target** (spec §1.4, §5): the official target is `sdf / a` while the
//!    true SDF in the network's input space is `a · sdf`. **Fixed**, in training and transfer
//!    alike: targets are multiplied by the scale that maps the sample into the network's input
//!    (the geometric mean of the per-axis scale in training; `a · s` of the learnable and random
//!    start scales in transfer).
//! 2. **Flip test that only works for one candidate** (spec §5 step 5): **fixed**; the flip of the
//!    winning hypothesis is read from its own base frame, for any number of candidates.
//! 3. **Unfilled Chamfer entry** averaged in as 0 (spec §6): **fixed**; only computed entries are
//!    averaged.
//! 4. **Instance 0 not pinned** (spec §2.1): **reproduced**; the canonical grasp is instance 0's
//!    learned rigid pose `exp(ξ₀)`.
//! 5. **Coarse-to-fine schedule tied to 2000 epochs**: generalised to `epoch / epochs`, identical
//!    for the full configuration.
//! 6. **Surface normals** are sampled but never used by the live loss; not computed here.
//! 7. **Cuboid primitives** are unit-sphere normalised like the mugs (the official notebook feeds
//!    them in raw units); the cuboid model learns no poses, as the official one.
//! 8. **Test-time selection** uses fresh samples after the last step, as the official code; the
//!    automatic search and collision filtering are additions.

pub mod alignment;
pub mod baselines;
mod checkpoint;
mod config;
mod dataset;
mod error;
pub mod frames;
pub mod gripper;
pub mod model;
mod part_model;
pub mod parts;
pub mod presets;
mod train;
mod transfer;
pub mod user_data;

pub use crate::checkpoint::{
    KIND as MODEL_KIND, MAX_BANDS, MAX_INSTANCES, MAX_LAYERS, MAX_WIDTH, Opened, Start,
    load as load_model, open_for_training, save as save_model,
    save_with_faults as save_model_with_faults,
};
pub use crate::config::{ModelConfig, SearchApproach, TrainConfig, TransferConfig};
pub use crate::dataset::{Batch, InstancePose, PartDataset, PartInstance, to_f32_points};
pub use crate::error::{Error, Result};
pub use crate::part_model::{EpochStats, PartModel, TrainingRun};
pub use crate::train::{pose_spread, train, train_with_faults};
pub use crate::transfer::{
    Grasp, TransferResult, local_surface, search_frames, transfer, transfer_local_surface,
    validate_cloud,
};

// The limits of a transfer's configuration, and the checks of its candidate frames.
pub use crate::config::{
    MAX_CLOUD_POINTS, MAX_HYPOTHESES, MAX_HYPOTHESIS_POINTS, MAX_MESH_RESOLUTION,
    MAX_POINTS_PER_STEP, MAX_TRANSFER_STEPS,
};
pub use crate::transfer::{candidate_reach_m, validate_candidates};
pub use crate::user_data::{
    MeshFolder, UserDataError, UserMesh, UserTrainReport, UserTraining, read_mesh_folder,
    train_from_folder, user_dataset,
};
