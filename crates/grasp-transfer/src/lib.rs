//! Grasp transfer through self-aligning implicit models of local surfaces (method A, thesis ch. 3).
//!
//! Skeleton: filled by the grasp-transfer issue (#6).
//! Intended entry points: `train(&dataset, &TrainConfig)` → `PartModel`,
//! `transfer(&model, &cloud, &TransferConfig)` → grasps in world frame, best first.
