//! `sdf-data` subcommands: `sdf`, `render`, `gen-data grasp-transfer` (whose generator lives in
//! `experiments::grasp::dataset`). Owned by the sdf-data issue.

mod bench_sdf;
mod render;
mod sdf_query;

use std::path::{Path, PathBuf};

use clap::Args;

use crate::util::{Output, check_outputs};

/// Arguments of `cargo xtask sdf`: signed distances of points to a mesh.
#[derive(Args)]
pub struct SdfArgs {
    /// Mesh file (.obj, .stl, .ply).
    #[arg(long)]
    pub mesh: PathBuf,
    /// Query points: CSV (x,y,z per line) or .npy (float32/float64, shape (n, 3)).
    #[arg(long)]
    pub points: PathBuf,
    /// Output: CSV (x,y,z,sdf) or .npy (float64, shape (n, 4)); never one of the inputs.
    #[arg(long)]
    pub out: PathBuf,
    /// Use the generalised winding number for the sign even when the mesh is watertight.
    #[arg(long)]
    pub winding_number: bool,
}

/// Arguments of `cargo xtask render`.
#[derive(Args)]
pub struct RenderArgs {
    /// Mesh file (OBJ, STL, PLY) in the world frame, metres; repeat for several meshes.
    #[arg(long = "mesh", required = true)]
    pub meshes: Vec<PathBuf>,
    /// Look-at camera (OpenCV axes): "eye=X,Y,Z target=X,Y,Z [up=X,Y,Z] [fov=DEG] [size=WxH]";
    /// defaults up=0,0,1, fov=45 (vertical), size=640x480.
    #[arg(long)]
    pub camera: String,
    /// Standard deviation of the Gaussian depth noise, metres.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Probability that a pixel returns nothing.
    #[arg(long, default_value_t = 0.0)]
    pub dropout: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Put a 2 m × 2 m table top at this height (world z, metres) and remove its points
    /// (everything at or below height + max(5 mm, 5 σ)).
    #[arg(long)]
    pub table_height: Option<f64>,
    /// Output point cloud, world frame (`.pcd`, `.ply` or `.xyz`).
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `cargo xtask gen-data grasp-transfer`.
#[derive(Args)]
pub struct GenDataArgs {
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Size: quick and smoke 16 training mugs, 16 primitives, 3 test objects per category,
    /// 96-pixel test views; full (the default) 64, 64, 10, 160 pixels (the views are the
    /// evaluation's `ViewProtocol`).
    #[command(flatten)]
    pub size: crate::util::SizeArgs,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write SDF samples (safetensors) of each training object: the official mixture
    /// (divided by 10 with `--preset quick`).
    #[arg(long)]
    pub sdf_samples: bool,
    /// Also write one shaded picture per category (with its part frames) into this folder.
    #[arg(long)]
    pub previews: Option<PathBuf>,
}

pub fn sdf(args: SdfArgs) -> anyhow::Result<()> {
    sdf_query::run(args)
}

pub fn render(args: RenderArgs) -> anyhow::Result<()> {
    let inputs: Vec<&Path> = args.meshes.iter().map(PathBuf::as_path).collect();
    check_outputs(&inputs, &[Output::File(&args.out)])?;
    sdf_data::CloudFormat::from_path(&args.out)?;
    anyhow::ensure!(
        args.noise.is_finite() && args.noise >= 0.0,
        "--noise {} must be a finite standard deviation >= 0 (metres)",
        args.noise
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.dropout),
        "--dropout {} must be a probability in [0, 1]",
        args.dropout
    );
    render::render(args)
}

pub fn gen_data(args: GenDataArgs) -> anyhow::Result<()> {
    let mut outputs = vec![Output::Folder(&args.out)];
    outputs.extend(args.previews.as_deref().map(Output::Folder));
    check_outputs(&[], &outputs)?;
    let config = experiments::grasp::dataset::DatasetConfig {
        quick: args.size.or(crate::util::Preset::Full) != crate::util::Preset::Full,
        seed: args.seed,
        sdf_samples: args.sdf_samples,
    };
    experiments::grasp::dataset::generate_dataset(
        &args.out,
        &config,
        args.previews.as_deref(),
        &crate::util::git_commit(),
        &mut |line| println!("{line}"),
    )?;
    Ok(())
}

/// `cargo xtask bench sdf`.
pub fn bench() -> anyhow::Result<()> {
    bench_sdf::run()
}
