//! Method A subcommands: `train grasp-transfer`, `transfer`, `eval grasp-transfer`,
//! and the `grasp-transfer` reproduction. Owned by the grasp-transfer issue.

use clap::Args;

use crate::reproduce::{Ctx, Outcome};
use crate::util::not_built;

/// Arguments of `cargo xtask train grasp-transfer`.
#[derive(Args)]
pub struct TrainArgs {}

/// Arguments of `cargo xtask transfer`.
#[derive(Args)]
pub struct TransferArgs {}

/// Arguments of `cargo xtask eval grasp-transfer`.
#[derive(Args)]
pub struct EvalArgs {}

pub fn train(_args: TrainArgs) -> anyhow::Result<()> {
    Err(not_built("train grasp-transfer"))
}

pub fn transfer(_args: TransferArgs) -> anyhow::Result<()> {
    Err(not_built("transfer"))
}

pub fn eval(_args: EvalArgs) -> anyhow::Result<()> {
    Err(not_built("eval grasp-transfer"))
}

pub fn reproduce(_ctx: &Ctx) -> anyhow::Result<Outcome> {
    Ok(Outcome::NotBuilt {
        reason: "grasp-transfer (method A) has not landed".into(),
    })
}
