//! [`HeadAdam`]: the family's update (module docs of [`crate::optim`]) for the last layer of
//! every hypernetwork head, y = h·W (bias added outside), with the weight gradient fused into
//! the Adam update: candle never allocates ∂L/∂W.
//!
//! For grasp transfer's hypernetwork the last layers hold 52.8 M of the 54 M parameters; a
//! plain step writes their gradient (≈ 211 MB), candle's backprop adds it into a fresh
//! `zeros_like` (another 211 MB of new pages and a pass), and Adam reads it again. Here the
//! backward of the fused linear op (`fused/linear.rs`) computes ∂L/∂h = g·Wᵀ (returned to
//! candle, so the gradient reaches the hidden layers and the codes), then, column block by
//! column block of W ([`HEAD_COLS`] columns, rayon over blocks), ∂L/∂W_block = hᵀ·g_block
//! into a per-thread scratch that stays in cache and updates W_block, m and v in place with
//! torch's Adam (the same kernel as [`super::FusedAdam`], `optim/update.rs`). W gets no entry
//! in the gradient store.
//!
//! **The update happens inside `loss.backward()`.** Each backward through
//! [`crate::HyperNetwork::forward_fused_adam`] steps every last-layer weight once (its own
//! step count, as torch); do not also give these weights to another optimiser (they would
//! get no gradient there and be skipped anyway), and do not call `backward` on a graph that
//! contains this op unless a step is wanted. The hidden layers and last-layer biases stay
//! ordinary variables with ordinary gradients for [`super::FusedAdam`] / [`super::Adam`].

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, DType, Layout, Result, Tensor, TensorId, Var};
use rayon::prelude::*;

use super::AdamConfig;
use super::state::{HEAD_ADAM_KIND, OptimizerState};
use super::update::adam_block;
use crate::fused::HEAD_COLS;
use crate::fused::cpu::{SendPtr, cpu_slice, matmul};
use crate::fused::linear::{HeadOp, blocks};

/// Moments and step count of one last-layer weight `(K, M)`.
#[derive(Debug)]
struct Moments {
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

/// Adam for the last-layer weights of a hypernetwork's heads, applied inside the backward
/// pass (see the module docs). Build with [`HeadAdam::new`], then generate weights with
/// [`crate::HyperNetwork::forward_fused_adam`].
#[derive(Debug)]
pub struct HeadAdam {
    config: Arc<Mutex<AdamConfig>>,
    states: HashMap<TensorId, (Var, Arc<Mutex<Moments>>)>,
    /// The weights in the order of [`crate::HyperNetwork::last_layer_weights`] (the order of
    /// [`HeadAdam::vars`] and of [`HeadAdam::state`]).
    order: Vec<TensorId>,
}

impl HeadAdam {
    /// Adam with `config` over the last-layer weights of `hyper`'s heads
    /// ([`crate::HyperNetwork::last_layer_weights`]); errors unless they are `f32` CPU
    /// variables.
    pub fn new(hyper: &crate::HyperNetwork, config: AdamConfig) -> Result<Self> {
        let mut states = HashMap::new();
        let mut order = vec![];
        for var in hyper.last_layer_weights()? {
            if var.dtype() != DType::F32 || !var.device().is_cpu() || var.rank() != 2 {
                candle_core::bail!(
                    "head adam needs f32 cpu (K, M) weights, got {:?} of shape {:?}",
                    var.dtype(),
                    var.shape()
                );
            }
            let n = var.elem_count();
            let moments = Moments {
                m: vec![0.0; n],
                v: vec![0.0; n],
                t: 0,
            };
            let id = var.as_tensor().id();
            if states
                .insert(id, (var, Arc::new(Mutex::new(moments))))
                .is_some()
            {
                candle_core::bail!("head adam: a last-layer weight appears twice");
            }
            order.push(id);
        }
        Ok(Self {
            config: Arc::new(Mutex::new(config)),
            states,
            order,
        })
    }

    /// The weights it updates (exclude them from other optimisers' groups), in the order of
    /// [`crate::HyperNetwork::last_layer_weights`].
    pub fn vars(&self) -> Vec<Var> {
        self.order
            .iter()
            .filter_map(|id| self.states.get(id))
            .map(|(v, _)| v.clone())
            .collect()
    }

    /// The ordered (weight, moments) pairs.
    fn ordered(&self) -> Result<Vec<&(Var, Arc<Mutex<Moments>>)>> {
        self.order
            .iter()
            .map(|id| match self.states.get(id) {
                Some(s) => Ok(s),
                None => candle_core::bail!("head adam: weight order out of sync with its states"),
            })
            .collect()
    }

    /// The complete state (moments, per-weight step counts, hyper-parameters) as a copy: see
    /// [`OptimizerState`]; one group, variable `i` is the `i`-th weight of
    /// [`HeadAdam::vars`].
    pub fn state(&self) -> Result<OptimizerState> {
        let config = match self.config.lock() {
            Ok(c) => *c,
            Err(_) => candle_core::bail!("head adam: poisoned config lock"),
        };
        let mut guards = vec![];
        for (var, moments) in self.ordered()? {
            match moments.lock() {
                Ok(g) => guards.push((var.dims().to_vec(), g)),
                Err(_) => candle_core::bail!("head adam: poisoned state lock"),
            }
        }
        let vars = guards
            .iter()
            .map(|(shape, g)| (0, shape.clone(), g.m.as_slice(), g.v.as_slice(), g.t))
            .collect();
        OptimizerState::build(HEAD_ADAM_KIND, vec![config], vars)
    }

    /// Replaces the moments, step counts and hyper-parameters with `state` (from
    /// [`HeadAdam::state`] of a head Adam over a hypernetwork of the same architecture).
    /// Errors, naming the weight and both shapes and element counts, if anything does not
    /// match (see [`super::FusedAdam::load_state`]); on error nothing is changed.
    pub fn load_state(&self, state: &OptimizerState) -> Result<()> {
        let ordered = self.ordered()?;
        let layout: Vec<(usize, Vec<usize>)> = ordered
            .iter()
            .map(|(v, _)| (0, v.dims().to_vec()))
            .collect();
        let loaded = state.checked(HEAD_ADAM_KIND, 1, &layout)?;
        // Take every lock before assigning anything, so a poisoned lock changes nothing.
        let mut guards = Vec::with_capacity(ordered.len());
        for (_, moments) in &ordered {
            match moments.lock() {
                Ok(g) => guards.push(g),
                Err(_) => candle_core::bail!("head adam: poisoned state lock"),
            }
        }
        let Ok(mut config) = self.config.lock() else {
            candle_core::bail!("head adam: poisoned config lock");
        };
        *config = state.meta.groups[0];
        for (g, (m, v, t)) in guards.iter_mut().zip(loaded) {
            **g = Moments { m, v, t };
        }
        Ok(())
    }

    /// Sets the learning rate (takes effect from the next backward).
    pub fn set_lr(&self, lr: f64) -> Result<()> {
        match self.config.lock() {
            Ok(mut c) => {
                c.lr = lr;
                Ok(())
            }
            Err(_) => candle_core::bail!("head adam: poisoned config lock"),
        }
    }

    /// Step count of `weight` (0 before its first backward); `None` if it is not one of its
    /// weights.
    pub fn steps(&self, weight: &Tensor) -> Option<i32> {
        let (_, m) = self.states.get(&weight.id())?;
        m.lock().ok().map(|m| m.t)
    }

    /// y = h·W for `h` `(B, K)` and one of its weights `W` `(K, M)` → `(B, M)`; the backward
    /// returns ∂L/∂h and steps W (module docs).
    pub(crate) fn layer(&self, h: &Tensor, weight: &Tensor) -> Result<Tensor> {
        let Some((_, moments)) = self.states.get(&weight.id()) else {
            candle_core::bail!(
                "head adam: weight of shape {:?} is not a last-layer weight it was built with",
                weight.shape()
            );
        };
        let (b, k) = h.dims2()?;
        let (kw, m) = weight.dims2()?;
        if kw != k {
            candle_core::bail!("head layer: input (B={b}, K={k}) for weight (K={kw}, M={m})");
        }
        if h.dtype() != DType::F32 || !h.device().is_cpu() {
            candle_core::bail!("head layer: input must be f32 cpu, got {:?}", h.dtype());
        }
        let op = HeadOp {
            b,
            k,
            m,
            adam: Some(HeadStep {
                config: self.config.clone(),
                moments: moments.clone(),
            }),
        };
        h.contiguous()?.apply_op2(weight, op)
    }
}

/// A [`HeadAdam`]'s handle on one of its weights, carried by the fused linear op: its
/// backward calls [`HeadStep::apply`] instead of returning ∂L/∂W.
pub(crate) struct HeadStep {
    config: Arc<Mutex<AdamConfig>>,
    moments: Arc<Mutex<Moments>>,
}

impl HeadStep {
    /// One Adam step of `weight` `(k, m)` with ∂L/∂W = hᵀ·g for `h` `(b, k)` and `g`
    /// `(b, m)`, in place (its step count first incremented).
    pub(crate) fn apply(
        &self,
        weight: &Tensor,
        h: &Tensor,
        g: &Tensor,
        (b, k, m): (usize, usize, usize),
    ) -> Result<()> {
        let config = match self.config.lock() {
            Ok(c) => *c,
            Err(_) => candle_core::bail!("head adam: poisoned config lock"),
        };
        let t = match self.moments.lock() {
            Ok(mut mo) => {
                mo.t += 1;
                mo.t
            }
            Err(_) => candle_core::bail!("head adam: poisoned state lock"),
        };
        let op = HeadAdamOp {
            b,
            k,
            m,
            config,
            t,
            moments: self.moments.clone(),
        };
        weight.inplace_op3(h, g, &op)
    }
}

thread_local! {
    /// Per-thread ∂L/∂W block (k × [`HEAD_COLS`]).
    static DW: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// W ← Adam(W, hᵀ·g) in place (W is the destination).
struct HeadAdamOp {
    b: usize,
    k: usize,
    m: usize,
    config: AdamConfig,
    t: i32,
    moments: Arc<Mutex<Moments>>,
}

impl candle_core::InplaceOp3 for HeadAdamOp {
    fn name(&self) -> &'static str {
        "nf-core-fused-head-adam"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<()> {
        let (CpuStorage::F32(wv), CpuStorage::F32(hv), CpuStorage::F32(gv)) = (s1, s2, s3) else {
            candle_core::bail!("head adam: weight, input and gradient must be f32");
        };
        let Some((a, e)) = l1.contiguous_offsets() else {
            candle_core::bail!("head adam: weight must be contiguous");
        };
        let w = &mut wv[a..e];
        let h = cpu_slice(hv, l2, "head input")?;
        let g = cpu_slice(gv, l3, "head output gradient")?;
        let (b, k, m) = (self.b, self.k, self.m);
        let Ok(mut mo) = self.moments.lock() else {
            candle_core::bail!("head adam: poisoned state lock");
        };
        if w.len() != k * m || mo.m.len() != k * m || h.len() != b * k || g.len() != b * m {
            candle_core::bail!(
                "head adam: weight {} (k={k}, m={m}), moments {}, input {}, gradient {}",
                w.len(),
                mo.m.len(),
                h.len(),
                g.len()
            );
        }
        let mo = &mut *mo;
        let (wp, mp, vp) = (
            SendPtr(w.as_mut_ptr()),
            SendPtr(mo.m.as_mut_ptr()),
            SendPtr(mo.v.as_mut_ptr()),
        );
        let (cfg, t) = (&self.config, self.t);
        blocks(m).into_par_iter().for_each(|(c0, c1)| {
            let cols = c1 - c0;
            DW.with(|s| {
                let mut s = s.borrow_mut();
                if s.len() < k * HEAD_COLS {
                    s.resize(k * HEAD_COLS, 0.0);
                }
                // dW_block (k × cols) = hᵀ (k × b, strides (1, k)) · g_block (b × cols).
                // SAFETY: scratch holds k·HEAD_COLS ≥ k·cols; h and g in bounds.
                unsafe {
                    matmul(
                        k,
                        cols,
                        b,
                        s.as_mut_ptr(),
                        cols,
                        false,
                        h.as_ptr(),
                        1,
                        k,
                        g.as_ptr().add(c0),
                        m,
                        1,
                    )
                };
                for r in 0..k {
                    let o = r * m + c0;
                    // SAFETY: row r, columns c0..c1 of W, m and v: this block's alone.
                    let (th, mi, vi) = unsafe {
                        (
                            std::slice::from_raw_parts_mut(wp.ptr().add(o), cols),
                            std::slice::from_raw_parts_mut(mp.ptr().add(o), cols),
                            std::slice::from_raw_parts_mut(vp.ptr().add(o), cols),
                        )
                    };
                    adam_block(cfg, t, th, &s[r * cols..(r + 1) * cols], mi, vi);
                }
            });
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::tests::rel_err;
    use crate::hypernet::{HyperNetworkConfig, hypernetwork};
    use crate::init::seeded_var_builder;
    use crate::mlp::mlp_forward;
    use crate::optim::tests::{bits, via_json};
    use crate::optim::{Adam, FUSED_ADAM_KIND, FusedAdam, ParamGroup};
    use candle_core::Device;
    use candle_nn::VarMap;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Three training steps of a hypernetwork + generated MLP, plain (candle backward, then
    /// `Adam` on every variable) against fused (`forward_fused_adam` + `HeadAdam` for the
    /// last-layer weights, `FusedAdam` for the rest), from the same initial values: every
    /// variable agrees to 1e-4 relative after each step, and the codes' gradients agree. The
    /// target has a weight head with 3 column blocks (the last partial) and B = 3 codes.
    #[test]
    fn fused_head_adam_matches_plain_training_steps() -> Result<()> {
        let dev = Device::Cpu;
        let cfg = HyperNetworkConfig {
            latent_dim: 5,
            hidden: vec![12],
        };
        // Weight head 0 generates 3·400 = 1200 numbers: column blocks 512, 512, 176.
        let target = [(3usize, 400usize), (400, 1)];
        let build = || -> Result<(VarMap, crate::HyperNetwork)> {
            let vm = VarMap::new();
            let vb = seeded_var_builder(&vm, &mut ChaCha8Rng::seed_from_u64(51), DType::F32, &dev);
            let h = hypernetwork(&cfg, &target, vb)?;
            // Larger last layers than the /100 initialisation, so every part matters.
            let mut rng = ChaCha8Rng::seed_from_u64(52);
            for v in h.vars()? {
                let s = v.shape().clone();
                v.set(&crate::testing::randn(&mut rng, s, 0.3)?.to_dtype(DType::F32)?)?;
            }
            Ok((vm, h))
        };
        let (_vp, hp) = build()?;
        let (_vf, hf) = build()?;
        let mut rng = ChaCha8Rng::seed_from_u64(53);
        let z0 = crate::testing::randn(&mut rng, (3, 5), 1.0)?.to_dtype(DType::F32)?;
        let (zp, zf) = (Var::from_tensor(&z0)?, Var::from_tensor(&z0)?);
        let x = crate::testing::randn(&mut rng, (3, 40, 3), 1.0)?.to_dtype(DType::F32)?;
        let y = crate::testing::randn(&mut rng, (3, 40, 1), 1.0)?.to_dtype(DType::F32)?;
        let lr = 1e-2;
        let mut all_p = hp.vars()?;
        all_p.push(zp.clone());
        let mut plain = Adam::new(vec![ParamGroup::new(all_p.clone(), lr)])?;
        let head = HeadAdam::new(&hf, AdamConfig::with_lr(lr))?;
        let last: Vec<TensorId> = head.vars().iter().map(|v| v.as_tensor().id()).collect();
        assert_eq!(last.len(), 2 * target.len());
        let mut rest: Vec<Var> = hf
            .vars()?
            .into_iter()
            .filter(|v| !last.contains(&v.as_tensor().id()))
            .collect();
        rest.push(zf.clone());
        let mut fused = FusedAdam::new(vec![ParamGroup::new(rest, lr)])?;
        let loss = |params: &crate::MlpParams| -> Result<Tensor> {
            (mlp_forward(params, &x)? - &y)?.sqr()?.mean_all()
        };
        for step in 0..3 {
            let lp = loss(&hp.forward_plain(zp.as_tensor())?)?;
            let lf = loss(&hf.forward_fused_adam(zf.as_tensor(), &head)?)?;
            // Step 0 from identical values; later steps from values that differ by f32
            // rounding amplified by Adam's sign-like first steps, hence 1e-4.
            let e = rel_err(&lf, &lp)?;
            let tol = if step == 0 { 1e-5 } else { 1e-4 };
            eprintln!("step {step}: loss rel err {e}");
            assert!(e < tol, "step {step}: loss rel err {e}");
            let gp = lp.backward()?;
            let gf = lf.backward()?;
            let e = rel_err(
                gf.get(zf.as_tensor()).expect("fused code grad"),
                gp.get(zp.as_tensor()).expect("plain code grad"),
            )?;
            assert!(e < 1e-4, "step {step}: code grad rel err {e}");
            for w in head.vars() {
                assert!(gf.get(w.as_tensor()).is_none(), "no gradient stored for W");
                assert_eq!(head.steps(w.as_tensor()), Some(step + 1));
            }
            plain.step(&gp)?;
            fused.step(&gf)?;
            let mut vf = hf.vars()?;
            vf.push(zf.clone());
            let mut worst = 0f32;
            for (k, (a, b)) in vf.iter().zip(&all_p).enumerate() {
                let e = rel_err(a.as_tensor(), b.as_tensor())?;
                worst = worst.max(e);
                assert!(
                    e < 1e-4,
                    "step {step}: variable {k} {:?} rel err {e}",
                    a.shape()
                );
            }
            eprintln!("step {step}: worst variable rel err {worst}");
        }
        // And every last-layer weight moved: 3 steps of lr = 1e-2 on entries of size ≈ 0.3.
        let (_vi, hi) = build()?;
        for (a, b) in hf
            .last_layer_weights()?
            .iter()
            .zip(hi.last_layer_weights()?)
        {
            assert!(rel_err(a.as_tensor(), b.as_tensor())? > 1e-3);
        }
        Ok(())
    }

    /// A hypernetwork with a hidden layer and last layers larger than the /100
    /// initialisation (so the moments matter), for the state tests.
    fn state_net(target: &[(usize, usize)]) -> Result<(VarMap, crate::HyperNetwork)> {
        let dev = Device::Cpu;
        let cfg = HyperNetworkConfig {
            latent_dim: 4,
            hidden: vec![8],
        };
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, &mut ChaCha8Rng::seed_from_u64(71), DType::F32, &dev);
        let h = hypernetwork(&cfg, target, vb)?;
        let mut rng = ChaCha8Rng::seed_from_u64(72);
        for v in h.vars()? {
            let s = v.shape().clone();
            v.set(&crate::testing::randn(&mut rng, s, 0.3)?.to_dtype(DType::F32)?)?;
        }
        Ok((vm, h))
    }

    /// k = 2 backward steps, export (metadata through JSON), import into a fresh `HeadAdam`
    /// over a second hypernetwork holding copies of the first's values, m = 3 more steps on
    /// both: every variable bit-identical. Control: a fresh `HeadAdam` with the same learning
    /// rate but without the state ends elsewhere for every last-layer weight.
    #[test]
    fn head_adam_state_round_trip_continues_bit_identically() -> Result<()> {
        // Weight head 0: 3·600 numbers, 4 column blocks.
        let target = [(3usize, 600usize), (600, 1)];
        let mut rng = ChaCha8Rng::seed_from_u64(73);
        let z = crate::testing::randn(&mut rng, (3, 4), 1.0)?.to_dtype(DType::F32)?;
        let x = crate::testing::randn(&mut rng, (3, 20, 3), 1.0)?.to_dtype(DType::F32)?;
        let y = crate::testing::randn(&mut rng, (3, 20, 1), 1.0)?.to_dtype(DType::F32)?;
        let step = |h: &crate::HyperNetwork, head: &HeadAdam| -> Result<()> {
            let p = h.forward_fused_adam(&z, head)?;
            (mlp_forward(&p, &x)? - &y)?.sqr()?.mean_all()?.backward()?;
            Ok(())
        };
        let (_va, ha) = state_net(&target)?;
        let head_a = HeadAdam::new(&ha, AdamConfig::with_lr(1e-2))?;
        for _ in 0..2 {
            step(&ha, &head_a)?;
        }
        head_a.set_lr(2e-2)?;
        let state = via_json(head_a.state()?);
        assert_eq!(state.meta.vars.len(), 4);
        assert!(state.meta.vars.iter().all(|v| v.steps == 2));
        assert_eq!(state.meta.groups, [AdamConfig::with_lr(2e-2)]);
        let copy_of_a = || -> Result<(VarMap, crate::HyperNetwork)> {
            let (vm, h) = state_net(&target)?;
            // Different values first, so a missed copy would show.
            for (a, b) in ha.vars()?.iter().zip(h.vars()?) {
                b.set(&(a.as_tensor() * 0.5)?)?;
                b.set(a.as_tensor())?;
            }
            Ok((vm, h))
        };
        let (_vb, hb) = copy_of_a()?;
        let head_b = HeadAdam::new(&hb, AdamConfig::with_lr(1e-2))?;
        head_b.load_state(&state)?;
        let (_vc, hc) = copy_of_a()?;
        let head_c = HeadAdam::new(&hc, AdamConfig::with_lr(2e-2))?;
        for _ in 0..3 {
            step(&ha, &head_a)?;
            step(&hb, &head_b)?;
            step(&hc, &head_c)?;
        }
        assert_eq!(bits(&ha.vars()?)?, bits(&hb.vars()?)?);
        let (la, lc) = (
            bits(&ha.last_layer_weights()?)?,
            bits(&hc.last_layer_weights()?)?,
        );
        for (i, (a, c)) in la.iter().zip(&lc).enumerate() {
            assert_ne!(a, c, "weight {i}: fresh moments gave the same values");
        }
        for w in head_b.vars() {
            assert_eq!(head_b.steps(w.as_tensor()), Some(5));
        }
        Ok(())
    }

    #[test]
    fn head_adam_refuses_a_mismatched_state() -> Result<()> {
        let (_va, ha) = state_net(&[(3, 600), (600, 1)])?;
        let state = HeadAdam::new(&ha, AdamConfig::default())?.state()?;
        // Another architecture: weight head 0 is (8, 1800) there, (8, 1803) here.
        let (_vb, hb) = state_net(&[(3, 601), (601, 1)])?;
        let head_b = HeadAdam::new(&hb, AdamConfig::default())?;
        let err = head_b.load_state(&state).unwrap_err().to_string();
        for part in ["variable 0", "[8, 1800]", "[8, 1803]", "14400", "14424"] {
            assert!(err.contains(part), "`{err}` lacks `{part}`");
        }
        // A FusedAdam's state is not a HeadAdam's.
        let fused = FusedAdam::new(vec![ParamGroup::new(head_b.vars(), 1e-3)])?;
        let err = head_b.load_state(&fused.state()?).unwrap_err().to_string();
        assert!(err.contains(FUSED_ADAM_KIND), "{err}");
        Ok(())
    }

    #[test]
    fn head_adam_refuses_foreign_weights_and_f64() -> Result<()> {
        let dev = Device::Cpu;
        let cfg = HyperNetworkConfig {
            latent_dim: 2,
            hidden: vec![],
        };
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, &mut ChaCha8Rng::seed_from_u64(1), DType::F32, &dev);
        let h = hypernetwork(&cfg, &[(2, 3)], vb)?;
        let head = HeadAdam::new(&h, AdamConfig::default())?;
        let foreign = Tensor::zeros((2, 6), DType::F32, &dev)?;
        let z = Tensor::zeros((1, 2), DType::F32, &dev)?;
        assert!(head.layer(&z, &foreign).is_err());
        let vm64 = VarMap::new();
        let vb64 = seeded_var_builder(&vm64, &mut ChaCha8Rng::seed_from_u64(1), DType::F64, &dev);
        let h64 = hypernetwork(&cfg, &[(2, 3)], vb64)?;
        assert!(HeadAdam::new(&h64, AdamConfig::default()).is_err());
        // A linear head (no hidden layer) works too.
        let p = h.forward_fused_adam(&z, &head)?;
        assert_eq!(p.layers[0].weight.dims(), &[1, 2, 3]);
        Ok(())
    }
}
