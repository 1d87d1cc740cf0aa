//! [`Adam`]: the family's update (module docs of [`crate::optim`]) as candle ops over
//! [`Var`]s, for any dtype and device; the reference the in-place variants are tested against.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};

use super::{Groups, ParamGroup, scalar_backward};

#[derive(Debug)]
struct State {
    var: Var,
    m: Option<Tensor>,
    v: Option<Tensor>,
    t: i32,
}

/// Adam over parameter groups. Build with [`Adam::new`], then [`Adam::backward_step`] per
/// iteration.
#[derive(Debug)]
pub struct Adam {
    groups: Groups<State>,
}

impl Adam {
    /// An optimiser over `groups`; errors if a variable appears twice.
    pub fn new(groups: Vec<ParamGroup>) -> Result<Self> {
        let groups = Groups::new(groups, |var| {
            Ok(State {
                var,
                m: None,
                v: None,
                t: 0,
            })
        })?;
        Ok(Self { groups })
    }

    /// Number of groups.
    pub fn n_groups(&self) -> usize {
        self.groups.len()
    }

    /// Sets the learning rate of group `group`.
    pub fn set_lr(&mut self, group: usize, lr: f64) -> Result<()> {
        self.groups.set_lr(group, lr)
    }

    /// One step with gradients `grads`; variables absent from `grads` are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        for (cfg, states) in &mut self.groups.groups {
            for s in states.iter_mut() {
                let Some(g) = grads.get(s.var.as_tensor()) else {
                    continue;
                };
                let theta = s.var.as_tensor().detach();
                let mut g = g.detach();
                if cfg.weight_decay != 0.0 {
                    g = (g + (&theta * cfg.weight_decay)?)?;
                }
                let m = match &s.m {
                    Some(m) => ((m * cfg.beta1)? + (&g * (1.0 - cfg.beta1))?)?,
                    None => (&g * (1.0 - cfg.beta1))?,
                };
                let v = match &s.v {
                    Some(v) => ((v * cfg.beta2)? + (g.sqr()? * (1.0 - cfg.beta2))?)?,
                    None => (g.sqr()? * (1.0 - cfg.beta2))?,
                };
                s.t += 1;
                let bc1 = 1.0 - cfg.beta1.powi(s.t);
                let bc2 = 1.0 - cfg.beta2.powi(s.t);
                let denom = ((v.sqrt()? / bc2.sqrt())? + cfg.eps)?;
                let update = ((&m / denom)? * (cfg.lr / bc1))?;
                s.var.set(&(theta - update)?)?;
                s.m = Some(m);
                s.v = Some(v);
            }
        }
        Ok(())
    }

    /// `loss.backward()` then [`Adam::step`]. `loss`: a scalar.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = scalar_backward(loss)?;
        self.step(&grads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::AdamConfig;
    use candle_core::Device;

    #[test]
    fn first_steps_match_hand_computation() -> Result<()> {
        // Loss = Σ c·θ² with θ = (1, −2), c = 0.5 → g = θ.
        let dev = Device::Cpu;
        let a = Var::new(&[1.0f64, -2.0], &dev)?;
        let b = Var::new(&[3.0f64], &dev)?;
        let mut opt = Adam::new(vec![
            ParamGroup::new(vec![a.clone()], 0.1),
            ParamGroup {
                vars: vec![b.clone()],
                config: AdamConfig {
                    lr: 0.01,
                    weight_decay: 0.5,
                    ..AdamConfig::default()
                },
            },
        ])?;
        let loss = || -> Result<Tensor> {
            (a.as_tensor().sqr()?.sum_all()? * 0.5)? + (b.as_tensor().sqr()?.sum_all()? * 0.5)?
        };
        opt.backward_step(&loss()?)?;
        // Step 1: m̂ = g, v̂ = g², update = lr·g/(|g| + ε) ≈ lr·sign(g).
        let av = a.as_tensor().to_vec1::<f64>()?;
        let expect = |th: f64, g: f64, lr: f64| th - lr * g / (g.abs() + 1e-8);
        assert!((av[0] - expect(1.0, 1.0, 0.1)).abs() < 1e-12);
        assert!((av[1] - expect(-2.0, -2.0, 0.1)).abs() < 1e-12);
        // b: g = θ + λθ = 3 + 1.5 = 4.5.
        let bv = b.as_tensor().to_vec1::<f64>()?[0];
        assert!((bv - expect(3.0, 4.5, 0.01)).abs() < 1e-12);
        // Step 2 by hand for a[0]: θ₁ = 0.9 (≈), g₂ = θ₁.
        let th1 = av[0];
        let g1 = 1.0;
        opt.backward_step(&loss()?)?;
        let g2 = th1;
        let m = 0.9 * (0.1 * g1) + 0.1 * g2;
        let v = 0.999 * (0.001 * g1 * g1) + 0.001 * g2 * g2;
        let mhat = m / (1.0 - 0.9f64.powi(2));
        let vhat = v / (1.0 - 0.999f64.powi(2));
        let th2 = th1 - 0.1 * mhat / (vhat.sqrt() + 1e-8);
        let got = a.as_tensor().to_vec1::<f64>()?[0];
        assert!((got - th2).abs() < 1e-12, "{got} vs {th2}");
        Ok(())
    }

    #[test]
    fn variables_without_gradient_are_untouched_and_duplicates_rejected() -> Result<()> {
        let dev = Device::Cpu;
        let a = Var::new(&[1.0f64], &dev)?;
        let unused = Var::new(&[5.0f64], &dev)?;
        let mut opt = Adam::new(vec![ParamGroup::new(vec![a.clone(), unused.clone()], 0.1)])?;
        opt.backward_step(&a.as_tensor().sqr()?.sum_all()?)?;
        assert_eq!(unused.as_tensor().to_vec1::<f64>()?, vec![5.0]);
        assert!(Adam::new(vec![ParamGroup::new(vec![a.clone(), a.clone()], 0.1)]).is_err());
        Ok(())
    }
}
