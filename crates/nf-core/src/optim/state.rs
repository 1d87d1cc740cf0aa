//! [`OptimizerState`]: the one saved-state type of the Adam family, exported and imported by
//! [`super::FusedAdam`] and [`super::HeadAdam`] (moments as named `f32` tensors, the rest as
//! JSON-serialisable metadata), checked in full before anything is assigned.

use candle_core::{DType, Result, Tensor, Var};

use super::AdamConfig;

/// The complete state of a [`super::FusedAdam`] or a [`super::HeadAdam`], to be saved with a training
/// checkpoint and restored on resume: with it, `k` steps, [`super::FusedAdam::state`],
/// [`super::FusedAdam::load_state`] into a fresh optimiser over copies of the same variables and `m`
/// more steps give bit-identical variables to `k + m` steps of one optimiser.
///
/// Variables are identified by their position in the optimiser (group by group, in the order
/// they were given to [`super::FusedAdam::new`]; for [`super::HeadAdam`], the order of
/// [`crate::HyperNetwork::last_layer_weights`]), not by name or tensor id, so a state can be
/// loaded into an optimiser over other (fresh) variables of the same shapes.
#[derive(Debug, Clone)]
pub struct OptimizerState {
    /// The moments: for variable `i`, `"{i}.m"` (first moment) and `"{i}.v"` (second moment),
    /// each `f32` of shape `(n_i,)` with `n_i` the variable's element count (row-major). The
    /// tensors that [`super::FusedAdam::state`] and [`super::HeadAdam::state`] return are candle variables,
    /// so [`candle_core::Var::from_tensor`] wraps them without a copy (e.g. for
    /// [`crate::checkpoint::save_vars`]).
    pub tensors: Vec<(String, Tensor)>,
    /// Everything else: small and JSON-serialisable.
    pub meta: OptimizerMeta,
}

/// The non-tensor part of an [`OptimizerState`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimizerMeta {
    /// Which optimiser wrote it: [`FUSED_ADAM_KIND`] or [`HEAD_ADAM_KIND`].
    pub kind: String,
    /// Hyper-parameters of every group (learning rates as last set by `set_lr`); a
    /// [`super::HeadAdam`] has one group.
    pub groups: Vec<AdamConfig>,
    /// Every variable, in the optimiser's order.
    pub vars: Vec<VarMeta>,
}

/// Per-variable entry of [`OptimizerMeta`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VarMeta {
    /// Index of its group in [`OptimizerMeta::groups`].
    pub group: usize,
    /// The variable's shape.
    pub shape: Vec<usize>,
    /// Adam steps it has taken (its own count, as torch: 0 before its first gradient).
    pub steps: i32,
}

/// [`OptimizerMeta::kind`] of a [`super::FusedAdam`].
pub const FUSED_ADAM_KIND: &str = "nf-core-fused-adam";
/// [`OptimizerMeta::kind`] of a [`super::HeadAdam`].
pub const HEAD_ADAM_KIND: &str = "nf-core-head-adam";

impl OptimizerState {
    /// Builds the state of one optimiser from its groups and `(group, shape, m, v, steps)` per
    /// variable.
    pub(crate) fn build(
        kind: &str,
        groups: Vec<AdamConfig>,
        vars: Vec<(usize, Vec<usize>, &[f32], &[f32], i32)>,
    ) -> Result<Self> {
        let dev = candle_core::Device::Cpu;
        let mut tensors = Vec::with_capacity(2 * vars.len());
        let mut metas = Vec::with_capacity(vars.len());
        for (i, (group, shape, m, v, steps)) in vars.into_iter().enumerate() {
            tensors.push((
                format!("{i}.m"),
                Var::from_slice(m, m.len(), &dev)?.into_inner(),
            ));
            tensors.push((
                format!("{i}.v"),
                Var::from_slice(v, v.len(), &dev)?.into_inner(),
            ));
            metas.push(VarMeta {
                group,
                shape,
                steps,
            });
        }
        Ok(Self {
            tensors,
            meta: OptimizerMeta {
                kind: kind.to_string(),
                groups,
                vars: metas,
            },
        })
    }

    /// Checks this state against an optimiser of `kind` with `n_groups` groups and variables
    /// `(group, shape)` and returns every variable's `(m, v, steps)`; nothing is assigned here,
    /// so a refused state leaves the optimiser untouched.
    pub(crate) fn checked(
        &self,
        kind: &str,
        n_groups: usize,
        vars: &[(usize, Vec<usize>)],
    ) -> Result<Vec<(Vec<f32>, Vec<f32>, i32)>> {
        let meta = &self.meta;
        if meta.kind != kind {
            candle_core::bail!(
                "optimiser state of kind `{}` cannot be loaded into a `{kind}`",
                meta.kind
            );
        }
        if meta.groups.len() != n_groups {
            candle_core::bail!(
                "optimiser state has {} groups, the optimiser {n_groups}",
                meta.groups.len()
            );
        }
        if meta.vars.len() != vars.len() {
            candle_core::bail!(
                "optimiser state has {} variables, the optimiser {}",
                meta.vars.len(),
                vars.len()
            );
        }
        let mut by_name: std::collections::HashMap<&str, &Tensor> =
            std::collections::HashMap::new();
        for (name, t) in &self.tensors {
            if by_name.insert(name.as_str(), t).is_some() {
                candle_core::bail!("optimiser state holds two tensors named `{name}`");
            }
        }
        let mut out = Vec::with_capacity(vars.len());
        for (i, ((group, shape), saved)) in vars.iter().zip(&meta.vars).enumerate() {
            let n: usize = shape.iter().product();
            let n_saved: usize = saved.shape.iter().product();
            if saved.group != *group {
                candle_core::bail!(
                    "optimiser state: variable {i} is in group {} of the state but in group {group} of the optimiser",
                    saved.group
                );
            }
            if saved.shape != *shape {
                candle_core::bail!(
                    "optimiser state: variable {i} has shape {:?} ({n_saved} elements) in the state but {shape:?} ({n} elements) in the optimiser",
                    saved.shape
                );
            }
            if saved.steps < 0 {
                candle_core::bail!(
                    "optimiser state: variable {i} has a negative step count {}",
                    saved.steps
                );
            }
            let mut moment = |which: &str| -> Result<Vec<f32>> {
                let name = format!("{i}.{which}");
                let Some(t) = by_name.remove(name.as_str()) else {
                    candle_core::bail!("optimiser state lacks the tensor `{name}`");
                };
                if t.dtype() != DType::F32 {
                    candle_core::bail!(
                        "optimiser state: tensor `{name}` is {:?}, expected f32",
                        t.dtype()
                    );
                }
                if t.elem_count() != n {
                    candle_core::bail!(
                        "optimiser state: tensor `{name}` has {} elements but variable {i} of shape {shape:?} has {n}",
                        t.elem_count()
                    );
                }
                t.flatten_all()?.to_vec1::<f32>()
            };
            let m = moment("m")?;
            let v = moment("v")?;
            out.push((m, v, saved.steps));
        }
        if !by_name.is_empty() {
            let mut extra: Vec<&str> = by_name.keys().copied().collect();
            extra.sort_unstable();
            candle_core::bail!(
                "optimiser state holds tensors the optimiser has no variable for: {}",
                extra.join(", ")
            );
        }
        Ok(out)
    }
}
