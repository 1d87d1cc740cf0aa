//! Adam with parameter groups whose moments can be saved and restored (for resumable
//! checkpoints). Local to this crate until `nf-core`'s optimiser lands.

use candle_core::{Tensor, Var, backprop::GradStore};

use crate::error::{Result, TensorContext};

/// One group of variables sharing a learning rate.
pub struct Group {
    /// Learning rate.
    pub lr: f64,
    /// `(name, variable, first moment, second moment)`.
    pub vars: Vec<(String, Var, Tensor, Tensor)>,
}

/// Adam (β₁ = 0.9, β₂ = 0.999, ε = 1e-8, no weight decay; PyTorch defaults).
pub struct Adam {
    /// Parameter groups.
    pub groups: Vec<Group>,
    /// Steps taken (bias correction).
    pub step: usize,
}

impl Adam {
    /// An optimiser over `groups` = `(lr, named variables)`.
    pub fn new(groups: Vec<(f64, Vec<(String, Var)>)>) -> Result<Self> {
        let mut out = Vec::new();
        for (lr, vars) in groups {
            let mut vs = Vec::new();
            for (name, v) in vars {
                let m = v.as_tensor().zeros_like().ctx("adam m")?;
                let s = v.as_tensor().zeros_like().ctx("adam v")?;
                vs.push((name, v, m, s));
            }
            out.push(Group { lr, vars: vs });
        }
        Ok(Self {
            groups: out,
            step: 0,
        })
    }

    /// One update from `grads`; variables without a gradient are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        let c1 = 1.0 - b1.powi(self.step as i32);
        let c2 = 1.0 - b2.powi(self.step as i32);
        for g in &mut self.groups {
            for (_, var, m, v) in &mut g.vars {
                let Some(grad) = grads.get(var.as_tensor()) else {
                    continue;
                };
                *m = ((&*m * b1).ctx("m")? + (grad * (1.0 - b1)).ctx("g")?).ctx("m+")?;
                *v = ((&*v * b2).ctx("v")? + (grad.sqr().ctx("g2")? * (1.0 - b2)).ctx("g2")?)
                    .ctx("v+")?;
                let mhat = (&*m / c1).ctx("mhat")?;
                let denom = ((&*v / c2).ctx("vhat")?.sqrt().ctx("sqrt")? + eps).ctx("eps")?;
                let upd = ((mhat / denom).ctx("ratio")? * g.lr).ctx("lr")?;
                var.set(&(var.as_tensor() - upd).ctx("update")?)
                    .ctx("set")?;
            }
        }
        Ok(())
    }

    /// Moments as named tensors `adam.m.<name>` / `adam.v.<name>` for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        for g in &self.groups {
            for (name, _, m, v) in &g.vars {
                out.push((format!("adam.m.{name}"), m.clone()));
                out.push((format!("adam.v.{name}"), v.clone()));
            }
        }
        out
    }

    /// Restores moments saved by [`Adam::state`]; missing entries stay zero.
    pub fn load_state(&mut self, tensors: &std::collections::HashMap<String, Tensor>, step: usize) {
        self.step = step;
        for g in &mut self.groups {
            for (name, _, m, v) in &mut g.vars {
                if let Some(t) = tensors.get(&format!("adam.m.{name}")) {
                    *m = t.clone();
                }
                if let Some(t) = tensors.get(&format!("adam.v.{name}")) {
                    *v = t.clone();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn first_step_moves_each_coordinate_by_lr() {
        // Adam's first step is lr·sign(g) (bias-corrected m/√v = g/|g|), an analytic truth.
        let v =
            Var::from_tensor(&Tensor::new(&[1.0f32, -2.0, 3.0], &Device::Cpu).unwrap()).unwrap();
        let loss = (v.as_tensor() * &Tensor::new(&[2.0f32, -5.0, 0.5], &Device::Cpu).unwrap())
            .unwrap()
            .sum_all()
            .unwrap();
        let mut opt = Adam::new(vec![(0.1, vec![("x".into(), v.clone())])]).unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        let x: Vec<f32> = v.as_tensor().to_vec1().unwrap();
        for (a, b) in x.iter().zip([0.9f32, -1.9, 2.9]) {
            assert!((a - b).abs() < 1e-5, "{x:?}");
        }
    }
}
