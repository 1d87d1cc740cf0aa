//! The `thesis` reproduction (`reproduce-paper thesis`): the thesis' figures for the shared parts
//! of `nf-core`; the experiments themselves live in `experiments::thesis`.

use crate::reproduce::{Ctx, Outcome};

/// Runs both figures and writes the report under `<out>/thesis/`.
pub fn reproduce(ctx: &Ctx) -> anyhow::Result<Outcome> {
    let o = experiments::thesis::reproduce(&ctx.reproduction(), &mut crate::util::progress_line)?;
    Ok(Outcome::Ran {
        report: o.report,
        summary: o.summary,
    })
}
