//! `robot-io` subcommands: `fk`, `ik`. Owned by the robot-io issue.

use clap::Args;

use crate::util::not_built;

/// Arguments of `cargo xtask fk`.
#[derive(Args)]
pub struct FkArgs {}

/// Arguments of `cargo xtask ik`.
#[derive(Args)]
pub struct IkArgs {}

pub fn fk(_args: FkArgs) -> anyhow::Result<()> {
    Err(not_built("fk"))
}

pub fn ik(_args: IkArgs) -> anyhow::Result<()> {
    Err(not_built("ik"))
}

/// `cargo xtask bench fk`.
pub fn bench() -> anyhow::Result<()> {
    Err(not_built("bench fk"))
}
