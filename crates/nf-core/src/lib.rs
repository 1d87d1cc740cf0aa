//! Neural fields: positional encodings with coarse-to-fine masks, generated-weight MLPs,
//! hypernetworks, auto-decoder embeddings, test-time optimisation and checkpoints.
//!
//! Skeleton: filled by the nf-core issue (#3).

pub mod checkpoint;

pub use checkpoint::CheckpointError;
