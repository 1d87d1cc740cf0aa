//! Auto-decoder embeddings (DeepSDF, Park et al. 2019; thesis §2.2–2.3) and convex-hull
//! embeddings z = softmax(a)ᵀE (thesis Eq. 4.2; spec `method-nfmp.md` §4).

use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::init::var_of;

/// How a table of embeddings starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EmbeddingInit {
    /// N(0, std²) entries (method A: std = 0.01).
    Normal {
        /// Standard deviation σ.
        std: f64,
    },
    /// All zeros (method B).
    Zeros,
    /// Every entry the same constant (e.g. 1 for scales).
    Const {
        /// The value.
        value: f64,
    },
}

/// A learnable `(n, dim)` table of per-instance codes. Build with [`embedding_table`].
#[derive(Debug, Clone)]
pub struct EmbeddingTable {
    table: Tensor,
}

/// A table of `n` embeddings of width `dim`, variable `weight` `(n, dim)` under `vb`.
pub fn embedding_table(
    n: usize,
    dim: usize,
    init: EmbeddingInit,
    vb: VarBuilder,
) -> Result<EmbeddingTable> {
    let hint = match init {
        EmbeddingInit::Normal { std } => Init::Randn {
            mean: 0.0,
            stdev: std,
        },
        EmbeddingInit::Zeros => Init::Const(0.0),
        EmbeddingInit::Const { value } => Init::Const(value),
    };
    Ok(EmbeddingTable {
        table: vb.get_with_hints((n, dim), "weight", hint)?,
    })
}

impl EmbeddingTable {
    /// The whole table `(n, dim)`.
    pub fn table(&self) -> &Tensor {
        &self.table
    }

    /// The variable behind the table (for an optimiser group).
    pub fn var(&self) -> Result<Var> {
        var_of(&self.table)
    }

    /// Number of embeddings n.
    pub fn len(&self) -> usize {
        self.table.dims()[0]
    }

    /// Whether the table is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Width of each embedding.
    pub fn dim(&self) -> usize {
        self.table.dims()[1]
    }

    /// The codes of instances `indices` (length B), `(B, dim)`; errors on an index ≥ n.
    pub fn lookup(&self, indices: &[u32]) -> Result<Tensor> {
        let n = self.len();
        if let Some(bad) = indices.iter().find(|&&i| i as usize >= n) {
            candle_core::bail!("embedding index {bad} out of range for a table of {n}");
        }
        let idx = Tensor::new(indices, self.table.device())?;
        self.table.index_select(&idx, 0)
    }
}

/// The auto-decoder code regulariser mean(z²) over all elements of `z` (any shape): a scalar.
/// Both methods multiply it by a large weight (1e4 … 1e6) and apply it to the batch's codes.
pub fn l2_regulariser(z: &Tensor) -> Result<Tensor> {
    z.sqr()?.mean_all()
}

/// Codes restricted to the convex hull of frozen training codes:
/// z_j = Σ_i softmax(a_j)_i E_i, with only the logits a learnable.
#[derive(Debug, Clone)]
pub struct ConvexHull {
    logits: Var,
    basis: Tensor,
}

impl ConvexHull {
    /// `m` codes over the rows of `basis` `(n_train, dim)` (detached: frozen), logits
    /// `(m, n_train)` initialised to 0, so every code starts at the mean training code.
    pub fn new(basis: &Tensor, m: usize) -> Result<Self> {
        let (n, _) = basis.dims2()?;
        let logits = Var::zeros((m, n), basis.dtype(), basis.device())?;
        Self::from_logits(logits, basis)
    }

    /// With given logits `(m, n_train)`.
    pub fn from_logits(logits: Var, basis: &Tensor) -> Result<Self> {
        let (n, _) = basis.dims2()?;
        let (_, nl) = logits.as_tensor().dims2()?;
        if nl != n {
            candle_core::bail!(
                "convex hull logits {:?} for {n} training codes",
                logits.shape()
            );
        }
        Ok(Self {
            logits,
            basis: basis.detach(),
        })
    }

    /// The logits variable `(m, n_train)`.
    pub fn logits(&self) -> &Var {
        &self.logits
    }

    /// The frozen training codes `(n_train, dim)`.
    pub fn basis(&self) -> &Tensor {
        &self.basis
    }

    /// Mixing weights softmax(a) `(m, n_train)`, rows on the probability simplex.
    /// (Uses the differentiable `candle_nn::ops::softmax`; `softmax_last_dim` has no backward.)
    pub fn weights(&self) -> Result<Tensor> {
        candle_nn::ops::softmax(self.logits.as_tensor(), 1)
    }

    /// The codes `(m, dim)`.
    pub fn codes(&self) -> Result<Tensor> {
        self.weights()?.matmul(&self.basis)
    }
}

/// Zeros `(n, dim)` as a standalone variable: fresh codes for test-time optimisation.
pub fn zero_codes(n: usize, dim: usize, dtype: DType, device: &Device) -> Result<Var> {
    Var::zeros((n, dim), dtype, device)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::seeded_var_builder;
    use crate::testing::{check_gradients, randn};
    use candle_nn::VarMap;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn table_init_lookup_and_regulariser() -> Result<()> {
        let vm = VarMap::new();
        let vb = seeded_var_builder(
            &vm,
            &mut ChaCha8Rng::seed_from_u64(2),
            DType::F64,
            &Device::Cpu,
        );
        let t = embedding_table(500, 20, EmbeddingInit::Normal { std: 0.01 }, vb.pp("codes"))?;
        let v = t.table().flatten_all()?.to_vec1::<f64>()?;
        let std = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!((std / 0.01 - 1.0).abs() < 0.03, "{std}");
        let rows = t.lookup(&[3, 0, 3])?;
        assert_eq!(rows.dims(), &[3, 20]);
        assert_eq!(
            rows.get(0)?.to_vec1::<f64>()?,
            t.table().get(3)?.to_vec1::<f64>()?
        );
        assert_eq!(
            rows.get(1)?.to_vec1::<f64>()?,
            t.table().get(0)?.to_vec1::<f64>()?
        );
        assert!(t.lookup(&[500]).is_err());
        let z = embedding_table(2, 2, EmbeddingInit::Zeros, vb.pp("z"))?;
        assert_eq!(z.table().sum_all()?.to_scalar::<f64>()?, 0.0);
        // mean(z²) by hand.
        let zz = Tensor::new(&[[1.0f64, -2.0], [0.5, 0.0]], &Device::Cpu)?;
        assert!((l2_regulariser(&zz)?.to_scalar::<f64>()? - 5.25 / 4.0).abs() < 1e-15);
        assert_eq!(t.var()?.as_tensor().id(), t.table().id());
        Ok(())
    }

    #[test]
    fn convex_hull_weights_codes_and_gradient() -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let basis = randn(&mut rng, (4, 3), 1.0)?;
        let hull = ConvexHull::new(&basis, 2)?;
        // Zero logits: the mean training code.
        let mean = basis.mean_keepdim(0)?;
        let c = hull.codes()?;
        assert!(
            (c.get(1)?.unsqueeze(0)? - &mean)?
                .abs()?
                .max_all()?
                .to_scalar::<f64>()?
                < 1e-12
        );
        hull.logits().set(&randn(&mut rng, (2, 4), 1.0)?)?;
        let w = hull.weights()?.to_vec2::<f64>()?;
        let l = hull.logits().as_tensor().to_vec2::<f64>()?;
        for r in 0..2 {
            let s: f64 = l[r].iter().map(|v| v.exp()).sum();
            for i in 0..4 {
                assert!((w[r][i] - l[r][i].exp() / s).abs() < 1e-12);
            }
        }
        let probe = randn(&mut rng, (2, 3), 1.0)?;
        let f = || (hull.codes()?.sqr()? * &probe)?.sum_all();
        check_gradients(std::slice::from_ref(hull.logits()), f, 1e-6, 1e-7)?;
        // The basis is frozen: no gradient reaches it.
        let bvar = Var::from_tensor(&basis)?;
        let hull2 = ConvexHull::new(bvar.as_tensor(), 1)?;
        let g = hull2.codes()?.sum_all()?.backward()?;
        assert!(g.get(bvar.as_tensor()).is_none());
        Ok(())
    }
}
