//! Method B subcommands: `gen-data nfmp`, `train nfmp`, `nfmp-infer`, `eval nfmp`,
//! and the `nfmp` reproduction. Owned by the nfmp issue.

use clap::Args;

use crate::reproduce::{Ctx, Outcome};
use crate::util::not_built;

/// Arguments of `cargo xtask gen-data nfmp`.
#[derive(Args)]
pub struct GenDataArgs {}

/// Arguments of `cargo xtask train nfmp`.
#[derive(Args)]
pub struct TrainArgs {}

/// Arguments of `cargo xtask nfmp-infer`.
#[derive(Args)]
pub struct InferArgs {}

/// Arguments of `cargo xtask eval nfmp`.
#[derive(Args)]
pub struct EvalArgs {}

pub fn gen_data(_args: GenDataArgs) -> anyhow::Result<()> {
    Err(not_built("gen-data nfmp"))
}

pub fn train(_args: TrainArgs) -> anyhow::Result<()> {
    Err(not_built("train nfmp"))
}

pub fn infer(_args: InferArgs) -> anyhow::Result<()> {
    Err(not_built("nfmp-infer"))
}

pub fn eval(_args: EvalArgs) -> anyhow::Result<()> {
    Err(not_built("eval nfmp"))
}

pub fn reproduce(_ctx: &Ctx) -> anyhow::Result<Outcome> {
    Ok(Outcome::NotBuilt {
        reason: "nfmp (method B) has not landed".into(),
    })
}
