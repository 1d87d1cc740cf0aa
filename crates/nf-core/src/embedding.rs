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
