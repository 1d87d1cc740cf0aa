//! Neural Field Movement Primitives (method B, thesis ch. 4).
//!
//! Skeleton: filled by the nfmp issue (#7).
//! Intended entry points: `train(&demos, &TrainConfig)` → `NfmpModel`,
//! `infer(&model, &scene, &InferConfig)` → trajectory, blending weights and reconstructed scene.
