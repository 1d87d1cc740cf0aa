//! SO(3) and SE(3) for the whole workspace (f64, nalgebra), and behind the `tensor` feature
//! a batched differentiable exp map on candle tensors.
//!
//! Skeleton: filled by the foundation issue (#2).
