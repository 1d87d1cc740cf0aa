//! The baselines NFMP is compared with, trained and evaluated on the same demonstrations:
//!
//! - [`fit_tp_promp`]: a task-parameterised ProMP (not in the official code): per-demonstration
//!   ridge fits of RBF weights, and a linear regression from the task parameters to those weights;
//! - [`train_cnmp`] with [`CnmpCondition::TaskParams`]: CNMP (Seker et al. 2019) conditioned on the
//!   true task parameters (spec §5.3);
//! - [`train_cnmp`] with [`CnmpCondition::Image`]: CNN-CNMP, the same model conditioned on a CNN
//!   feature of the scene image (spec §5.3).
//!
//! The CNMP baselines are conditioned at test time on the first step (t₀, q₀) of the test
//! demonstration, as the official code does.

mod cnmp;
mod promp;

pub use cnmp::{Cnmp, CnmpCondition, CnmpConfig, train_cnmp};
pub use promp::{ProMpConfig, TpProMp, fit_tp_promp};

use crate::demo::Demonstration;
use crate::error::{Error, Result};

/// Per-parameter (min, max) over `demos`' task parameters; errors if any demonstration lacks them.
pub(crate) fn param_ranges(demos: &[Demonstration]) -> Result<Vec<(f64, f64)>> {
    let mut ranges: Option<Vec<(f64, f64)>> = None;
    for d in demos {
        let p = d.task_params.as_ref().ok_or_else(|| Error::Demo {
            path: d.name.clone().into(),
            message: "no task parameters (params.csv); the task-parameter baselines need them"
                .into(),
        })?;
        let r = ranges.get_or_insert_with(|| p.iter().map(|&v| (v, v)).collect());
        if r.len() != p.len() {
            return Err(Error::Demo {
                path: d.name.clone().into(),
                message: format!("{} task parameters; others have {}", p.len(), r.len()),
            });
        }
        for (r, &v) in r.iter_mut().zip(p) {
            r.0 = r.0.min(v);
            r.1 = r.1.max(v);
        }
    }
    ranges.ok_or(Error::EmptyTrainingSet)
}

/// Min-max scaling of parameters to [−1, 1] (a constant parameter maps to 0).
pub(crate) fn scale_params(p: &[f64], ranges: &[(f64, f64)]) -> Result<Vec<f64>> {
    if p.len() != ranges.len() {
        return Err(Error::TaskParamCount {
            given: p.len(),
            fitted: ranges.len(),
        });
    }
    Ok(p.iter()
        .zip(ranges)
        .map(|(&v, &(lo, hi))| {
            if hi > lo {
                2.0 * (v - lo) / (hi - lo) - 1.0
            } else {
                0.0
            }
        })
        .collect())
}
