//! Adam (Kingma & Ba 2015) with parameter groups, written over candle [`Var`]s to match
//! `torch.optim.Adam` exactly: bias-corrected moments, L2-style (not decoupled) weight decay
//! that defaults to **zero** (candle-nn's `AdamW` defaults to 0.01; this crate does not use it).
//!
//! For each parameter θ with gradient g, at its own step count t (parameters that get no
//! gradient keep no state and are not stepped, as in torch):
//!
//! ```text
//! g ← g + λθ;  m ← β₁m + (1−β₁)g;  v ← β₂v + (1−β₂)g²
//! θ ← θ − lr · (m/(1−β₁ᵗ)) / (√(v/(1−β₂ᵗ)) + ε)
//! ```

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use serde::{Deserialize, Serialize};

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
    groups: Vec<(AdamConfig, Vec<State>)>,
}

impl Adam {
    /// An optimiser over `groups`; errors if a variable appears twice.
    pub fn new(groups: Vec<ParamGroup>) -> Result<Self> {
        let mut seen = std::collections::HashSet::new();
        let mut out = vec![];
        for g in groups {
            let mut states = vec![];
            for var in g.vars {
                if !seen.insert(var.as_tensor().id()) {
                    candle_core::bail!("variable of shape {:?} is in two adam groups", var.shape());
                }
                states.push(State {
                    var,
                    m: None,
                    v: None,
                    t: 0,
                });
            }
            out.push((g.config, states));
        }
        Ok(Self { groups: out })
    }

    /// Number of groups.
    pub fn n_groups(&self) -> usize {
        self.groups.len()
    }

    /// Sets the learning rate of group `group`.
    pub fn set_lr(&mut self, group: usize, lr: f64) -> Result<()> {
        match self.groups.get_mut(group) {
            Some(g) => {
                g.0.lr = lr;
                Ok(())
            }
            None => candle_core::bail!("adam has no group {group}"),
        }
    }

    /// One step with gradients `grads`; variables absent from `grads` are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        for (cfg, states) in &mut self.groups {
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
        if loss.elem_count() != 1 {
            candle_core::bail!("adam: loss must be a scalar, got shape {:?}", loss.shape());
        }
        let grads = loss.backward()?;
        self.step(&grads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
