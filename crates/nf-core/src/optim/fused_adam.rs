//! [`FusedAdam`]: the family's update (module docs of [`crate::optim`]) with the moments in
//! flat `Vec<f32>` and one in-place pass per variable that reads θ, g, m, v and writes θ, m,
//! v (a candle `InplaceOp2`; rayon over blocks of [`ADAM_BLOCK`] elements for large
//! variables), for `f32` CPU variables; it errors on others.

use std::sync::Mutex;

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, Layout, Result, Tensor, Var};
use rayon::prelude::*;

use super::state::{FUSED_ADAM_KIND, OptimizerState};
use super::update::adam_block;
use super::{AdamConfig, Groups, ParamGroup, scalar_backward};
use crate::fused::cpu::cpu_slice;

/// Moments and step count of one variable.
#[derive(Debug)]
struct AdamState {
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

/// [`super::Adam`] with flat `f32` moments and an in-place, multi-threaded update (see the
/// module docs). Build with [`FusedAdam::new`], then [`FusedAdam::backward_step`].
#[derive(Debug)]
pub struct FusedAdam {
    groups: Groups<AdamState>,
}

/// Elements per rayon block of the Adam update.
pub(crate) const ADAM_BLOCK: usize = 1 << 15;

/// The in-place update θ ← Adam(θ, g) of one variable (θ is the op's destination).
struct AdamOp<'a> {
    config: AdamConfig,
    t: i32,
    m: Mutex<&'a mut [f32]>,
    v: Mutex<&'a mut [f32]>,
}

impl candle_core::InplaceOp2 for AdamOp<'_> {
    fn name(&self) -> &'static str {
        "nf-core-fused-adam"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let (CpuStorage::F32(theta), CpuStorage::F32(g)) = (s1, s2) else {
            candle_core::bail!("fused adam: variables and gradients must be f32");
        };
        let Some((a, b)) = l1.contiguous_offsets() else {
            candle_core::bail!("fused adam: variable must be contiguous");
        };
        let theta = &mut theta[a..b];
        let g = cpu_slice(g, l2, "gradient")?;
        let (Ok(mut m), Ok(mut v)) = (self.m.lock(), self.v.lock()) else {
            candle_core::bail!("fused adam: poisoned state lock");
        };
        if g.len() != theta.len() || m.len() != theta.len() {
            candle_core::bail!(
                "fused adam: {} parameters, {} gradients, {} moments",
                theta.len(),
                g.len(),
                m.len()
            );
        }
        let (cfg, t) = (&self.config, self.t);
        if theta.len() <= ADAM_BLOCK {
            adam_block(cfg, t, theta, g, &mut m, &mut v);
        } else {
            theta
                .par_chunks_mut(ADAM_BLOCK)
                .zip(g.par_chunks(ADAM_BLOCK))
                .zip(m.par_chunks_mut(ADAM_BLOCK))
                .zip(v.par_chunks_mut(ADAM_BLOCK))
                .for_each(|(((th, gi), mi), vi)| adam_block(cfg, t, th, gi, mi, vi));
        }
        Ok(())
    }
}

impl FusedAdam {
    /// An optimiser over `groups`; errors if a variable appears twice or is not an `f32`
    /// CPU tensor.
    pub fn new(groups: Vec<ParamGroup>) -> Result<Self> {
        let groups = Groups::new(groups, |var| {
            if var.dtype() != DType::F32 || !var.device().is_cpu() {
                candle_core::bail!(
                    "fused adam needs f32 cpu variables, got {:?} of shape {:?}",
                    var.dtype(),
                    var.shape()
                );
            }
            let n = var.elem_count();
            Ok(AdamState {
                var,
                m: vec![0.0; n],
                v: vec![0.0; n],
                t: 0,
            })
        })?;
        Ok(Self { groups })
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
                let g = g.contiguous()?;
                if g.dtype() != DType::F32 {
                    candle_core::bail!("fused adam: gradient dtype {:?}", g.dtype());
                }
                s.t += 1;
                let op = AdamOp {
                    config: *cfg,
                    t: s.t,
                    m: Mutex::new(&mut s.m),
                    v: Mutex::new(&mut s.v),
                };
                s.var.as_tensor().inplace_op2(&g, &op)?;
            }
        }
        Ok(())
    }

    /// `loss.backward()` then [`FusedAdam::step`]. `loss`: a scalar.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = scalar_backward(loss)?;
        self.step(&grads)
    }

    /// The complete state (moments, per-variable step counts, every group's hyper-parameters)
    /// as a copy: see [`OptimizerState`]. Variable `i` is the `i`-th variable over all groups
    /// in the order given to [`FusedAdam::new`].
    pub fn state(&self) -> Result<OptimizerState> {
        let vars = self
            .groups
            .groups
            .iter()
            .enumerate()
            .flat_map(|(gi, (_, states))| {
                states.iter().map(move |s| {
                    (
                        gi,
                        s.var.dims().to_vec(),
                        s.m.as_slice(),
                        s.v.as_slice(),
                        s.t,
                    )
                })
            })
            .collect();
        OptimizerState::build(
            FUSED_ADAM_KIND,
            self.groups.groups.iter().map(|(c, _)| *c).collect(),
            vars,
        )
    }

    /// Replaces the moments, step counts and hyper-parameters with `state` (from
    /// [`FusedAdam::state`] of an optimiser with the same groups of variables of the same
    /// shapes; the variables' values are not part of it). Errors, naming the variable and both
    /// shapes and element counts, if the kind, the number of groups or variables, a
    /// variable's group or shape or a tensor's dtype or length does not match; on error
    /// nothing is changed.
    pub fn load_state(&mut self, state: &OptimizerState) -> Result<()> {
        let layout: Vec<(usize, Vec<usize>)> = self
            .groups
            .groups
            .iter()
            .enumerate()
            .flat_map(|(gi, (_, states))| states.iter().map(move |s| (gi, s.var.dims().to_vec())))
            .collect();
        let mut loaded = state
            .checked(FUSED_ADAM_KIND, self.groups.len(), &layout)?
            .into_iter();
        for ((cfg, states), saved) in self.groups.groups.iter_mut().zip(&state.meta.groups) {
            *cfg = *saved;
            for s in states.iter_mut() {
                let Some((m, v, t)) = loaded.next() else {
                    unreachable!("checked() returns one entry per variable");
                };
                (s.m, s.v, s.t) = (m, v, t);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::tests::{rand_t, rel_err};
    use crate::optim::Adam;
    use crate::optim::HEAD_ADAM_KIND;
    use crate::optim::tests::{bits, via_json};
    use candle_core::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn fused_adam_matches_adam() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // One large variable (blocked, parallel path) and one small, two groups, weight decay.
        let init = [
            rand_t(&mut rng, &[ADAM_BLOCK * 2 + 5], 1.0)?,
            rand_t(&mut rng, &[3, 4], 1.0)?,
        ];
        let targets = [
            rand_t(&mut rng, &[ADAM_BLOCK * 2 + 5], 1.0)?,
            rand_t(&mut rng, &[3, 4], 1.0)?,
        ];
        let make =
            |init: &[Tensor]| -> Result<Vec<Var>> { init.iter().map(Var::from_tensor).collect() };
        let (va, vb) = (make(&init)?, make(&init)?);
        let groups = |v: &[Var]| {
            vec![
                ParamGroup::new(vec![v[0].clone()], 1e-2),
                ParamGroup {
                    vars: vec![v[1].clone()],
                    config: AdamConfig {
                        lr: 3e-2,
                        weight_decay: 0.1,
                        ..AdamConfig::default()
                    },
                },
            ]
        };
        let mut plain = Adam::new(groups(&va))?;
        let mut fused = FusedAdam::new(groups(&vb))?;
        let loss = |v: &[Var]| -> Result<Tensor> {
            let a = (v[0].as_tensor() - &targets[0])?.sqr()?.sum_all()?;
            let b = (v[1].as_tensor() - &targets[1])?.powf(4.0)?.sum_all()?;
            a + b
        };
        for _ in 0..5 {
            plain.backward_step(&loss(&va)?)?;
            fused.backward_step(&loss(&vb)?)?;
        }
        for (a, b) in va.iter().zip(&vb) {
            let e = rel_err(b.as_tensor(), a.as_tensor())?;
            assert!(e < 1e-5, "adam rel err {e}");
        }
        // And it moved: 5 steps of ~lr each.
        let moved = rel_err(va[0].as_tensor(), &init[0])?;
        assert!(moved > 1e-3, "{moved}");
        Ok(())
    }

    /// Fresh variables holding copies of `vars`' current values.
    fn copies(vars: &[Var]) -> Result<Vec<Var>> {
        vars.iter()
            .map(|v| Var::from_tensor(&v.as_tensor().copy()?))
            .collect()
    }

    /// Three variables in two groups (one large: the blocked path; weight decay in group 1);
    /// variable 2 (shape `last`) gets a gradient only on even steps, so the step counts differ
    /// per variable.
    struct Problem {
        init: Vec<Tensor>,
        targets: Vec<Tensor>,
    }

    impl Problem {
        fn new(last: &[usize]) -> Result<Self> {
            let mut rng = ChaCha8Rng::seed_from_u64(17);
            let shapes: [&[usize]; 3] = [&[ADAM_BLOCK * 2 + 5], &[3, 4], last];
            let init = shapes
                .iter()
                .map(|s| rand_t(&mut rng, s, 1.0))
                .collect::<Result<_>>()?;
            let targets = shapes
                .iter()
                .map(|s| rand_t(&mut rng, s, 1.0))
                .collect::<Result<_>>()?;
            Ok(Self { init, targets })
        }

        fn vars(&self) -> Result<Vec<Var>> {
            self.init.iter().map(Var::from_tensor).collect()
        }

        /// Group 0: variables 0 and 2 (optimiser order 0, 1); group 1: variable 1 (order 2).
        fn adam(&self, v: &[Var]) -> Result<FusedAdam> {
            FusedAdam::new(vec![
                ParamGroup::new(vec![v[0].clone(), v[2].clone()], 1e-2),
                ParamGroup {
                    vars: vec![v[1].clone()],
                    config: AdamConfig {
                        lr: 3e-2,
                        weight_decay: 0.1,
                        ..AdamConfig::default()
                    },
                },
            ])
        }

        fn step(&self, adam: &mut FusedAdam, v: &[Var], step: usize) -> Result<()> {
            let t = &self.targets;
            let mut l = ((v[0].as_tensor() - &t[0])?.sqr()?.sum_all()?
                + (v[1].as_tensor() - &t[1])?.powf(4.0)?.sum_all()?)?;
            if step.is_multiple_of(2) {
                l = (l + (v[2].as_tensor() - &t[2])?.sqr()?.sum_all()?)?;
            }
            adam.backward_step(&l)
        }
    }

    /// k = 3 steps, export (metadata through JSON), import into a fresh optimiser over copies
    /// of the variables, m = 3 more steps on both: bit-identical variables. Controls (so the
    /// check can fail): a fresh optimiser without the state, and one with the moments but the
    /// step counts zeroed, both end elsewhere for every variable.
    #[test]
    fn fused_adam_state_round_trip_continues_bit_identically() -> Result<()> {
        let p = Problem::new(&[7])?;
        let va = p.vars()?;
        let mut a = p.adam(&va)?;
        for s in 0..3 {
            p.step(&mut a, &va, s)?;
        }
        // A learning rate changed after construction is part of the state.
        a.set_lr(1, 5e-2)?;
        let state = via_json(a.state()?);
        // Counted by hand: variable 2 of the problem (optimiser order 1) got gradients at
        // steps 0 and 2 only.
        let steps: Vec<i32> = state.meta.vars.iter().map(|v| v.steps).collect();
        assert_eq!(steps, [3, 2, 3]);
        assert_eq!(state.meta.groups[1].lr, 5e-2);
        assert_eq!(state.tensors.len(), 6);

        let vb = copies(&va)?;
        let mut b = p.adam(&vb)?;
        b.load_state(&state)?;
        let vc = copies(&va)?;
        let mut c = p.adam(&vc)?;
        c.set_lr(1, 5e-2)?;
        let vd = copies(&va)?;
        let mut d = p.adam(&vd)?;
        let mut zeroed = state.clone();
        for v in &mut zeroed.meta.vars {
            v.steps = 0;
        }
        d.load_state(&zeroed)?;
        for s in 3..6 {
            p.step(&mut a, &va, s)?;
            p.step(&mut b, &vb, s)?;
            p.step(&mut c, &vc, s)?;
            p.step(&mut d, &vd, s)?;
        }
        let (ba, bb, bc, bd) = (bits(&va)?, bits(&vb)?, bits(&vc)?, bits(&vd)?);
        assert_eq!(ba, bb, "resumed optimiser differs");
        for i in 0..3 {
            assert_ne!(
                ba[i], bc[i],
                "variable {i}: fresh moments gave the same values"
            );
            assert_ne!(
                ba[i], bd[i],
                "variable {i}: zeroed step counts gave the same values"
            );
        }
        assert_eq!(a.state()?.meta, b.state()?.meta);
        Ok(())
    }

    #[test]
    fn fused_adam_refuses_a_mismatched_state_and_keeps_its_own() -> Result<()> {
        let p = Problem::new(&[7])?;
        let va = p.vars()?;
        let mut a = p.adam(&va)?;
        p.step(&mut a, &va, 0)?;
        let state = a.state()?;

        // Problem variable 2 with 8 elements instead of 7: optimiser order 1.
        let q = Problem::new(&[8])?;
        let vq = q.vars()?;
        let mut other = q.adam(&vq)?;
        let before = other.state()?.meta;
        let err = other.load_state(&state).unwrap_err().to_string();
        for part in ["variable 1", "[7]", "[8]", "7 elements", "8 elements"] {
            assert!(err.contains(part), "`{err}` lacks `{part}`");
        }
        assert_eq!(
            other.state()?.meta,
            before,
            "a refused state changed the optimiser"
        );

        // Fewer variables.
        let mut fewer = FusedAdam::new(vec![
            ParamGroup::new(vec![copies(&va[..1])?[0].clone()], 1e-2),
            ParamGroup::new(copies(&va[1..2])?, 1e-2),
        ])?;
        let err = fewer.load_state(&state).unwrap_err().to_string();
        assert!(err.contains("3 variables") && err.contains("2"), "{err}");

        // A moment tensor of the wrong length, a missing one, an extra one.
        let vb = copies(&va)?;
        let mut b = p.adam(&vb)?;
        let mut short = state.clone();
        short.tensors[0].1 = Tensor::zeros(5, DType::F32, &Device::Cpu)?;
        let err = b.load_state(&short).unwrap_err().to_string();
        assert!(err.contains("`0.m`") && err.contains("5 elements"), "{err}");
        let mut missing = state.clone();
        missing.tensors.remove(3);
        let err = b.load_state(&missing).unwrap_err().to_string();
        assert!(err.contains("lacks") && err.contains("`1.v`"), "{err}");
        let mut extra = state.clone();
        extra
            .tensors
            .push(("9.m".into(), Tensor::zeros(1, DType::F32, &Device::Cpu)?));
        let err = b.load_state(&extra).unwrap_err().to_string();
        assert!(err.contains("9.m"), "{err}");
        let mut wrong_kind = state.clone();
        wrong_kind.meta.kind = HEAD_ADAM_KIND.into();
        assert!(b.load_state(&wrong_kind).is_err());
        assert!(b.state()?.meta.vars.iter().all(|v| v.steps == 0));
        Ok(())
    }

    #[test]
    fn fused_adam_refuses_f64_variables() -> Result<()> {
        let v64 = Var::zeros(3, DType::F64, &Device::Cpu)?;
        assert!(FusedAdam::new(vec![ParamGroup::new(vec![v64], 1e-3)]).is_err());
        Ok(())
    }
}
