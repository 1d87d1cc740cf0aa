//! Adam (Kingma & Ba 2015) with parameter groups: one family, one configuration type
//! ([`AdamConfig`]), one saved-state type ([`OptimizerState`]), three ways to apply the same
//! update.
//!
//! Every member matches `torch.optim.Adam` exactly: bias-corrected moments, L2-style (not
//! decoupled) weight decay that defaults to **zero** (candle-nn's `AdamW` defaults to 0.01;
//! this crate does not use it). For each parameter θ with gradient g, at its own step count t
//! (parameters that get no gradient keep no state and are not stepped, as in torch):
//!
//! ```text
//! g ← g + λθ;  m ← β₁m + (1−β₁)g;  v ← β₂v + (1−β₂)g²
//! θ ← θ − lr · (m/(1−β₁ᵗ)) / (√(v/(1−β₂ᵗ)) + ε)
//! ```
//!
//! - [`Adam`] (`optim/adam.rs`): the update as candle ops, for any dtype and device (the
//!   tests run it in `f64`).
//! - [`FusedAdam`] (`optim/fused_adam.rs`): the same update over flat `f32` moments, one
//!   in-place pass per variable that reads θ, g, m, v and writes θ, m, v (rayon over blocks
//!   for large variables); `f32` CPU variables only.
//! - [`HeadAdam`] (`optim/head_adam.rs`): the same in-place pass for the last-layer weights
//!   of a hypernetwork's heads, run inside the backward of [`crate::fused::linear`]'s op so
//!   that their gradient is never materialised.
//!
//! The three share the parameter-group bookkeeping (`Groups` here: no variable in two groups,
//! per-group learning rates) and the two in-place ones share one update kernel
//! (`optim/update.rs`: torch's arithmetic in `f32`, subnormals flushed on the updating
//! thread). [`FusedAdam`] and [`HeadAdam`] export and import their complete state
//! ([`FusedAdam::state`], [`FusedAdam::load_state`], [`HeadAdam::state`],
//! [`HeadAdam::load_state`]) as an [`OptimizerState`] (`optim/state.rs`): named `f32` moment
//! tensors plus JSON-serialisable metadata (step counts, shapes, hyper-parameters), so a
//! training run resumed from a checkpoint continues with the same Adam update it would have
//! made without the interruption.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use serde::{Deserialize, Serialize};

mod adam;
mod fused_adam;
pub(crate) mod head_adam;
mod state;
mod update;

pub use adam::Adam;
pub use fused_adam::FusedAdam;
pub use head_adam::HeadAdam;
pub use state::{FUSED_ADAM_KIND, HEAD_ADAM_KIND, OptimizerMeta, OptimizerState, VarMeta};

/// Hyper-parameters of one group; defaults are torch's (lr 1e-3, β = (0.9, 0.999), ε = 1e-8, λ = 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay β₁.
    pub beta1: f64,
    /// Second-moment decay β₂.
    pub beta2: f64,
    /// ε added to the root of the second moment.
    pub eps: f64,
    /// L2 weight decay λ (added to the gradient).
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

impl AdamConfig {
    /// Defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            ..Self::default()
        }
    }
}

/// A set of variables sharing one [`AdamConfig`].
#[derive(Debug, Clone)]
pub struct ParamGroup {
    /// The variables.
    pub vars: Vec<Var>,
    /// Their hyper-parameters.
    pub config: AdamConfig,
}

impl ParamGroup {
    /// `vars` with default hyper-parameters and learning rate `lr`.
    pub fn new(vars: Vec<Var>, lr: f64) -> Self {
        Self {
            vars,
            config: AdamConfig::with_lr(lr),
        }
    }
}

/// Parameter groups with one state `S` per variable: the bookkeeping every Adam shares.
#[derive(Debug)]
struct Groups<S> {
    groups: Vec<(AdamConfig, Vec<S>)>,
}

impl<S> Groups<S> {
    /// One state per variable from `state(var)`; errors if a variable appears twice (or if
    /// `state` refuses one).
    fn new(groups: Vec<ParamGroup>, mut state: impl FnMut(Var) -> Result<S>) -> Result<Self> {
        let mut seen = std::collections::HashSet::new();
        let mut out = vec![];
        for g in groups {
            let mut states = vec![];
            for var in g.vars {
                if !seen.insert(var.as_tensor().id()) {
                    candle_core::bail!("variable of shape {:?} is in two adam groups", var.shape());
                }
                states.push(state(var)?);
            }
            out.push((g.config, states));
        }
        Ok(Self { groups: out })
    }

    fn len(&self) -> usize {
        self.groups.len()
    }

    /// Sets the learning rate of group `group`.
    fn set_lr(&mut self, group: usize, lr: f64) -> Result<()> {
        match self.groups.get_mut(group) {
            Some(g) => {
                g.0.lr = lr;
                Ok(())
            }
            None => candle_core::bail!("adam has no group {group}"),
        }
    }
}

/// The gradients of a scalar `loss` (an error naming its shape otherwise).
fn scalar_backward(loss: &Tensor) -> Result<GradStore> {
    if loss.elem_count() != 1 {
        candle_core::bail!("adam: loss must be a scalar, got shape {:?}", loss.shape());
    }
    loss.backward()
}

/// Helpers shared by the optimisers' tests.
#[cfg(test)]
pub(crate) mod tests {
    use super::OptimizerState;
    use candle_core::{Result, Var};

    /// Raw bits of every variable (bit-exact comparison).
    pub(crate) fn bits(vars: &[Var]) -> Result<Vec<Vec<u32>>> {
        vars.iter()
            .map(|v| {
                Ok(v.as_tensor()
                    .flatten_all()?
                    .to_vec1::<f32>()?
                    .iter()
                    .map(|x| x.to_bits())
                    .collect())
            })
            .collect()
    }

    /// The metadata through JSON and back, as a checkpoint stores it.
    pub(crate) fn via_json(state: OptimizerState) -> OptimizerState {
        let text = serde_json::to_string(&state.meta).expect("meta to json");
        OptimizerState {
            tensors: state.tensors,
            meta: serde_json::from_str(&text).expect("meta from json"),
        }
    }
}
