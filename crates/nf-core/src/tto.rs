//! Test-time optimisation (thesis Eq. 2.1): ẑ = argmin_z L_rec(g_z(X), Y) with the network
//! frozen and only chosen variables (codes, logits, poses, scales) optimised by Adam.

use candle_core::{Result, Tensor};

use crate::adam::{Adam, ParamGroup};

/// Runs `steps` Adam steps on `groups` (a fresh optimiser), minimising the scalar returned by
/// `loss(step)`; every other variable stays frozen (it may receive gradients but is never
/// stepped; detach frozen tensors in `loss` to save the work). `step` counts from 0, so the
/// closure can drive a coarse-to-fine schedule.
///
/// Returns the loss trajectory: `steps + 1` values, the loss before each step and after the last.
/// Errors if a loss is not finite, naming the step.
pub fn test_time_optimise<F>(groups: Vec<ParamGroup>, steps: usize, mut loss: F) -> Result<Vec<f64>>
where
    F: FnMut(usize) -> Result<Tensor>,
{
    let mut opt = Adam::new(groups)?;
    let mut traj = Vec::with_capacity(steps + 1);
    for step in 0..=steps {
        let l = loss(step)?;
        let v = l
            .to_dtype(candle_core::DType::F64)?
            .sum_all()?
            .to_scalar::<f64>()?;
        if !v.is_finite() {
            candle_core::bail!("test-time optimisation: loss is {v} at step {step}");
        }
        traj.push(v);
        if step < steps {
            opt.backward_step(&l)?;
        }
    }
    Ok(traj)
}
