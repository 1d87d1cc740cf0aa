//! `sdf-data` subcommands: `sdf`, `render`, `gen-data grasp-transfer`. Owned by the sdf-data issue.

use clap::Args;

use crate::util::not_built;

/// Arguments of `cargo xtask sdf`.
#[derive(Args)]
pub struct SdfArgs {}

/// Arguments of `cargo xtask render`.
#[derive(Args)]
pub struct RenderArgs {}

/// Arguments of `cargo xtask gen-data grasp-transfer`.
#[derive(Args)]
pub struct GenDataArgs {}

pub fn sdf(_args: SdfArgs) -> anyhow::Result<()> {
    Err(not_built("sdf"))
}

pub fn render(_args: RenderArgs) -> anyhow::Result<()> {
    Err(not_built("render"))
}

pub fn gen_data(_args: GenDataArgs) -> anyhow::Result<()> {
    Err(not_built("gen-data grasp-transfer"))
}

/// `cargo xtask bench sdf`.
pub fn bench() -> anyhow::Result<()> {
    Err(not_built("bench sdf"))
}
