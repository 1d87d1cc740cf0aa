//! Seeded variable creation: a [`VarBuilder`] whose random initialisations come from a
//! caller-seeded [`ChaCha8Rng`] instead of candle's unseeded global generator.
//!
//! Every variable gets its own random stream, derived from the base seed and the variable's
//! full path (`ChaCha8Rng::set_stream(fnv1a(path))`), so the values a variable receives do not
//! depend on the order in which the model is constructed.
//! Variables that already exist in the [`VarMap`] are returned as they are (this is how
//! a model is rebuilt over loaded weights).

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::init::{FanInOut, NormalOrUniform};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

/// The [`SimpleBackend`] behind [`seeded_var_builder`].
struct SeededBackend {
    varmap: VarMap,
    base_seed: u64,
}

fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Draws `init` for a tensor of shape `shape` from the stream of `name`.
fn draw(init: Init, shape: &Shape, name: &str, base_seed: u64) -> Result<Vec<f64>> {
    let n = shape.elem_count();
    let mut rng = ChaCha8Rng::seed_from_u64(base_seed);
    rng.set_stream(fnv1a(name));
    let normal = |rng: &mut ChaCha8Rng, mean: f64, std: f64| -> Result<Vec<f64>> {
        let d = Normal::new(mean, std)
            .map_err(|e| candle_core::Error::Msg(format!("bad normal init for `{name}`: {e}")))?;
        Ok((0..n).map(|_| d.sample(rng)).collect())
    };
    let uniform = |rng: &mut ChaCha8Rng, lo: f64, up: f64| -> Result<Vec<f64>> {
        if lo == up {
            return Ok(vec![lo; n]);
        }
        let d = Uniform::new(lo, up)
            .map_err(|e| candle_core::Error::Msg(format!("bad uniform init for `{name}`: {e}")))?;
        Ok((0..n).map(|_| d.sample(rng)).collect())
    };
    match init {
        Init::Const(c) => Ok(vec![c; n]),
        Init::Randn { mean, stdev } => normal(&mut rng, mean, stdev),
        Init::Uniform { lo, up } => uniform(&mut rng, lo, up),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            // Same convention as candle-nn (torch weight layout `(out, in)`).
            let fan = match fan {
                FanInOut::FanIn | FanInOut::FanOut => fan.for_shape(shape),
            };
            let std = non_linearity.gain() / (fan as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => {
                    let bound = 3f64.sqrt() * std;
                    uniform(&mut rng, -bound, bound)
                }
                NormalOrUniform::Normal => normal(&mut rng, 0.0, std),
            }
        }
    }
}

impl SimpleBackend for SeededBackend {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut data = self.varmap.data().lock().map_err(|_| {
            candle_core::Error::Msg("nf-core seeded var map: mutex poisoned".into())
        })?;
        if let Some(var) = data.get(name) {
            let t = var.as_tensor();
            if t.shape() != &s {
                candle_core::bail!(
                    "variable `{name}` exists with shape {:?}, requested {:?}",
                    t.shape(),
                    s
                );
            }
            return Ok(t.clone());
        }
        let values = draw(h, &s, name, self.base_seed)?;
        let t = Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?;
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> Result<Tensor> {
        let data = self.varmap.data().lock().map_err(|_| {
            candle_core::Error::Msg("nf-core seeded var map: mutex poisoned".into())
        })?;
        match data.get(name) {
            Some(var) => var.as_tensor().to_dtype(dtype)?.to_device(dev),
            None => candle_core::bail!("variable `{name}` not found"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap
            .data()
            .lock()
            .map(|d| d.contains_key(name))
            .unwrap_or(false)
    }
}

/// A [`VarBuilder`] that stores every variable it creates in `varmap`, drawing random
/// initialisations from streams seeded by one number taken from `rng`.
///
/// Use it exactly like `VarBuilder::from_varmap`; the difference is reproducibility:
/// the same `rng` state gives the same weights, whatever the construction order.
/// Variables already present in `varmap` (e.g. loaded from a checkpoint) are reused as they
/// are; asking for an existing name with another shape is an error naming the variable.
pub fn seeded_var_builder(
    varmap: &VarMap,
    rng: &mut ChaCha8Rng,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    let backend = SeededBackend {
        varmap: varmap.clone(),
        base_seed: rng.random::<u64>(),
    };
    VarBuilder::from_backend(Box::new(backend), dtype, device.clone())
}

/// All variables of `varmap` whose path starts with `prefix`, sorted by path.
///
/// This is how parameter groups are formed: `vars_with_prefix(&varmap, "hyper.")`.
/// An empty prefix returns every variable.
pub fn vars_with_prefix(varmap: &VarMap, prefix: &str) -> Vec<Var> {
    let data = match varmap.data().lock() {
        Ok(d) => d,
        Err(p) => p.into_inner(),
    };
    let mut named: Vec<(&String, &Var)> =
        data.iter().filter(|(k, _)| k.starts_with(prefix)).collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    named.into_iter().map(|(_, v)| v.clone()).collect()
}

/// The variable behind a tensor obtained from a [`VarBuilder`] (same storage, same id).
///
/// Errors when `t` is not a variable (e.g. the result of an operation).
pub fn var_of(t: &Tensor) -> Result<Var> {
    if !t.is_variable() {
        candle_core::bail!("tensor of shape {:?} is not a variable", t.shape());
    }
    Var::from_tensor(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_values_any_order() -> Result<()> {
        let dev = Device::Cpu;
        let init = Init::Randn {
            mean: 0.0,
            stdev: 1.0,
        };
        let (m1, m2) = (VarMap::new(), VarMap::new());
        let vb1 = seeded_var_builder(&m1, &mut ChaCha8Rng::seed_from_u64(3), DType::F32, &dev);
        let vb2 = seeded_var_builder(&m2, &mut ChaCha8Rng::seed_from_u64(3), DType::F32, &dev);
        let a1 = vb1.get_with_hints((4, 3), "a", init)?;
        let b1 = vb1.get_with_hints((4, 3), "b", init)?;
        let b2 = vb2.get_with_hints((4, 3), "b", init)?;
        let a2 = vb2.get_with_hints((4, 3), "a", init)?;
        assert_eq!(a1.to_vec2::<f32>()?, a2.to_vec2::<f32>()?);
        assert_eq!(b1.to_vec2::<f32>()?, b2.to_vec2::<f32>()?);
        assert_ne!(a1.to_vec2::<f32>()?, b1.to_vec2::<f32>()?);
        // Existing variables are reused, and the tensor is the variable itself.
        let a1b = vb1.get_with_hints((4, 3), "a", Init::Const(0.0))?;
        assert_eq!(a1b.id(), a1.id());
        assert!(var_of(&a1)?.as_tensor().id() == a1.id());
        assert_eq!(vars_with_prefix(&m1, "").len(), 2);
        assert!(vb1.get_with_hints((2, 3), "a", init).is_err());
        Ok(())
    }

    #[test]
    fn uniform_and_normal_statistics() -> Result<()> {
        let s = Shape::from((200, 50));
        let u = draw(Init::Uniform { lo: -0.5, up: 0.5 }, &s, "u", 1)?;
        assert!(u.iter().all(|v| (-0.5..0.5).contains(v)));
        let mean = u.iter().sum::<f64>() / u.len() as f64;
        assert!(mean.abs() < 0.02, "uniform mean {mean}");
        let n = draw(
            Init::Randn {
                mean: 1.0,
                stdev: 0.1,
            },
            &s,
            "n",
            1,
        )?;
        let m = n.iter().sum::<f64>() / n.len() as f64;
        let var = n.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n.len() as f64;
        assert!((m - 1.0).abs() < 0.01 && (var.sqrt() - 0.1).abs() < 0.005);
        Ok(())
    }
}
