//! The `thesis` reproduction: the thesis' figures for the shared parts of `nf-core`
//! (spectral bias, Fig. 2.2; coarse-to-fine pose alignment, Fig. 2.3). Owned by the nf-core issue.

use crate::reproduce::{Ctx, Outcome};

pub fn reproduce(_ctx: &Ctx) -> anyhow::Result<Outcome> {
    Ok(Outcome::NotBuilt {
        reason: "thesis figures (nf-core) have not landed".into(),
    })
}
