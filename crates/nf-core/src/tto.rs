//! Test-time optimisation (thesis Eq. 2.1): ẑ = argmin_z L_rec(g_z(X), Y) with the network
//! frozen and only chosen variables (codes, logits, poses, scales) optimised by Adam.

use candle_core::{Result, Tensor};

use crate::optim::{Adam, ParamGroup};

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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn optimises_only_the_chosen_variables() -> Result<()> {
        let dev = Device::Cpu;
        let x = Var::new(&[0.0f64], &dev)?;
        let frozen = Var::new(&[1.0f64], &dev)?;
        // L = (x − 3)² + (frozen − 2)²: both receive gradients, only x is stepped.
        let loss = |_: usize| -> Result<Tensor> {
            ((x.as_tensor() - 3.0)?.sqr()? + (frozen.as_tensor() - 2.0)?.sqr()?)?.sum_all()
        };
        let traj = test_time_optimise(vec![ParamGroup::new(vec![x.clone()], 0.1)], 400, loss)?;
        assert_eq!(traj.len(), 401);
        assert!((traj[0] - 10.0).abs() < 1e-12);
        let xv = x.as_tensor().to_vec1::<f64>()?[0];
        assert!((xv - 3.0).abs() < 1e-2, "x = {xv}");
        assert_eq!(frozen.as_tensor().to_vec1::<f64>()?[0], 1.0);
        assert!((traj[400] - 1.0).abs() < 1e-3);
        // A non-finite loss is an error naming the step.
        let bad = test_time_optimise(vec![ParamGroup::new(vec![x.clone()], 0.1)], 3, |s| {
            if s == 2 {
                x.as_tensor().log()?.sum_all()? * f64::NAN
            } else {
                x.as_tensor().sum_all()
            }
        });
        let msg = format!("{}", bad.expect_err("nan loss must fail"));
        assert!(msg.contains("step 2"), "{msg}");
        Ok(())
    }
}
