//! `cargo xtask`: the project's one command-line front end.
//!
//! It alone parses command lines, reads the environment, picks devices and prints progress;
//! the library crates never do (see `docs/ARCHITECTURE.md`).
//! Each area owns one module with its argument structs and its `run` functions,
//! so that this file only dispatches.

mod bench;
mod fuzz;
mod grasp;
mod nfmp_cmds;
mod reproduce;
mod robot_cmds;
mod sdf_cmds;
mod thesis;
mod util;

use clap::{Parser, Subcommand};

/// Data-efficient neural fields for grasp transfer and movement primitives.
#[derive(Parser)]
#[command(name = "cargo xtask", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a dataset (procedural objects, partial views, demonstrations).
    GenData {
        #[command(subcommand)]
        target: GenDataTarget,
    },
    /// Train a model.
    Train {
        #[command(subcommand)]
        target: TrainTarget,
    },
    /// Evaluate a trained model on held-out data.
    Eval {
        #[command(subcommand)]
        target: EvalTarget,
    },
    /// Transfer a demonstrated grasp onto a point cloud (method A).
    Transfer(grasp::TransferArgs),
    /// Infer a trajectory for a new scene image (method B).
    NfmpInfer(nfmp_cmds::InferArgs),
    /// Signed distances of query points to a mesh.
    Sdf(sdf_cmds::SdfArgs),
    /// Render a partial point cloud of meshes with a virtual depth camera.
    Render(sdf_cmds::RenderArgs),
    /// Forward kinematics of a URDF robot.
    Fk(robot_cmds::FkArgs),
    /// Inverse kinematics of a URDF robot.
    Ik(robot_cmds::IkArgs),
    /// Benchmarks (JSON lines to `target/bench/`); no subcommand runs all of them.
    Bench {
        #[command(subcommand)]
        which: Option<bench::BenchCmd>,
    },
    /// Reproduce the thesis' and papers' experiments and write reports.
    ReproducePaper(reproduce::ReproduceArgs),
    /// Fuzz the readers of outside data (the `nf-fuzz` harness).
    Fuzz(fuzz::FuzzArgs),
}

#[derive(Subcommand)]
enum GenDataTarget {
    /// Local-surface training sets (handle, rim, cuboid) and held-out test objects with partial views.
    GraspTransfer(sdf_cmds::GenDataArgs),
    /// The two simulated NFMP benchmarks (reach-into-hole, between-walls).
    Nfmp(nfmp_cmds::GenDataArgs),
}

#[derive(Subcommand)]
enum TrainTarget {
    /// Train a grasp-transfer part model.
    GraspTransfer(grasp::TrainArgs),
    /// Train an NFMP model.
    Nfmp(nfmp_cmds::TrainArgs),
}

#[derive(Subcommand)]
enum EvalTarget {
    /// Evaluate grasp transfer on held-out and cross-category objects.
    GraspTransfer(grasp::EvalArgs),
    /// One run of grasp transfer's whole-object self-alignment experiment.
    GraspAlignment(grasp::AlignArgs),
    /// Evaluate NFMP and its baselines on unseen scenes.
    Nfmp(nfmp_cmds::EvalArgs),
}

fn main() -> std::process::ExitCode {
    util::init_tracing();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::GenData { target } => match target {
            GenDataTarget::GraspTransfer(args) => sdf_cmds::gen_data(args),
            GenDataTarget::Nfmp(args) => nfmp_cmds::gen_data(args),
        },
        Command::Train { target } => match target {
            TrainTarget::GraspTransfer(args) => grasp::train(args),
            TrainTarget::Nfmp(args) => nfmp_cmds::train(args),
        },
        Command::Eval { target } => match target {
            EvalTarget::GraspTransfer(args) => grasp::eval(args),
            EvalTarget::GraspAlignment(args) => grasp::align(args),
            EvalTarget::Nfmp(args) => nfmp_cmds::eval(args),
        },
        Command::Transfer(args) => grasp::transfer(args),
        Command::NfmpInfer(args) => nfmp_cmds::infer(args),
        Command::Sdf(args) => sdf_cmds::sdf(args),
        Command::Render(args) => sdf_cmds::render(args),
        Command::Fk(args) => robot_cmds::fk(args),
        Command::Ik(args) => robot_cmds::ik(args),
        Command::Bench { which } => bench::run(which),
        Command::ReproducePaper(args) => reproduce::run(args),
        Command::Fuzz(args) => fuzz::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
