//! `robot-io` subcommands: `fk`, `ik`, and `bench fk`. Owned by the robot-io issue.

use std::hint::black_box;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use nalgebra::Isometry3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot_io::{Chain, IkConfig, PoseRows, pose_from_rows, pose_to_rows};
use serde::{Deserialize, Serialize};

use crate::util::{Output, check_outputs, git_commit, print_stdout, workspace_root, write_atomic};

/// Arguments of `cargo xtask fk`.
#[derive(Args)]
pub struct FkArgs {
    /// The robot's URDF file (default: the built-in Panda, `crates/robot-io/assets/panda/panda.urdf`).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Root directory that mesh references are resolved under (refusing paths that leave it).
    #[arg(long)]
    root: Option<PathBuf>,
    /// CSV of joint vectors, one per row in the URDF's joint order (see `--list-joints`);
    /// an optional header of joint names is checked against that order.
    #[arg(long, required_unless_present = "list_joints")]
    joints: Option<PathBuf>,
    /// Output JSON: every link's `base_from_link` (4×4, row-major, m) for every row.
    #[arg(long, required_unless_present = "list_joints")]
    out: Option<PathBuf>,
    /// Print the joint order (with limits) and the links, then exit.
    #[arg(long, conflicts_with_all = ["joints", "out"])]
    list_joints: bool,
    /// Refuse joint values outside the URDF's limits (without it, they are warnings).
    #[arg(long)]
    strict: bool,
    /// Hold a joint at a fixed value in every row, `NAME=VALUE` (rad or m; repeatable): the CSV
    /// then holds the other joints, in the URDF's order. For instance NFMP's Panda
    /// trajectories (the 7 arm joints) with the built-in Panda (8 joints):
    /// `--hold panda_finger_joint1=0.04`.
    #[arg(long, value_name = "NAME=VALUE")]
    hold: Vec<String>,
}

/// The joints of `--hold`: `(index in the URDF's joint order, value)`, sorted by index.
fn held_joints(hold: &[String], names: &[&str]) -> anyhow::Result<Vec<(usize, f64)>> {
    let mut held: Vec<(usize, f64)> = Vec::new();
    for h in hold {
        let Some((name, value)) = h.split_once('=') else {
            bail!("--hold `{h}`: expected NAME=VALUE, e.g. panda_finger_joint1=0.04");
        };
        let (name, value) = (name.trim(), value.trim());
        let Some(i) = names.iter().position(|n| *n == name) else {
            bail!(
                "--hold `{h}`: the URDF has no independent joint `{name}` (its joints: {})",
                names.join(", ")
            );
        };
        let v: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .with_context(|| format!("--hold `{h}`: `{value}` is not a finite number"))?;
        if held.iter().any(|(j, _)| *j == i) {
            bail!("--hold names `{name}` twice");
        }
        held.push((i, v));
    }
    held.sort_by_key(|(i, _)| *i);
    Ok(held)
}

/// The full joint vector of `row` (the joints not held, in order) with the held values put in.
fn with_held(row: &[f64], held: &[(usize, f64)], dof: usize) -> Vec<f64> {
    let mut free = row.iter();
    (0..dof)
        .map(|i| match held.iter().find(|(j, _)| *j == i) {
            Some((_, v)) => *v,
            None => *free.next().unwrap_or(&f64::NAN),
        })
        .collect()
}

/// Arguments of `cargo xtask ik`.
#[derive(Args)]
pub struct IkArgs {
    /// The robot's URDF file (pose targets only; a grasp file always targets the built-in Panda).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Root directory that mesh references are resolved under.
    #[arg(long)]
    root: Option<PathBuf>,
    /// The link whose pose is prescribed (pose targets only; a grasp file targets `panda_grasp`).
    #[arg(long)]
    link: Option<String>,
    /// Target JSON: a grasp file (`{"frame", "grasps": [{"position", "orientation_xyzw",
    /// "width", ...}]}`, robot-io README) or pose targets `{"frame": <root link>,
    /// "base_from_target": [4×4, ...], "seed_q": [...]?, "path": false, "config": {...}?}`.
    #[arg(long)]
    target: PathBuf,
    /// Output: JSON with one solution per target or grasp; with `--approach`, the joint
    /// trajectory CSV (`time_s` and the joint names in the header).
    #[arg(long)]
    out: PathBuf,
    /// Grasp file only: write the pre-grasp → grasp joint trajectory, the pre-grasp backed off
    /// this far (m) along the approach axis.
    #[arg(long)]
    approach: Option<f64>,
    /// Grasp file only: the grasp to use (index in the file; default: all for the JSON output,
    /// 0, the best, for `--approach`).
    #[arg(long)]
    grasp: Option<usize>,
    /// With `--approach`: samples of the trajectory, both ends included.
    #[arg(long, default_value_t = 21)]
    steps: usize,
    /// With `--approach`: duration of the approach (s).
    #[arg(long, default_value_t = 2.0)]
    duration: f64,
    /// Grasp file only: the robot base's pose in the file's frame, `x,y,z,qx,qy,qz,qw`
    /// (m; without it the file's frame must be `panda_link0`).
    #[arg(long)]
    base_in_frame: Option<String>,
    /// Seed of the random restarts.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Serialize)]
struct FkRow {
    q: Vec<f64>,
    base_from_link: Vec<PoseRows>,
}

#[derive(Serialize)]
struct FkOutput {
    robot: String,
    urdf: String,
    base_frame: String,
    units: &'static str,
    joint_names: Vec<String>,
    link_names: Vec<String>,
    rows: Vec<FkRow>,
}

fn load(urdf: &Path, root: Option<&Path>) -> anyhow::Result<Chain> {
    robot_io::load_urdf(urdf, root).with_context(|| format!("loading `{}`", urdf.display()))
}

/// The URDF given, or the built-in Panda's.
fn urdf_or_panda(urdf: &Option<PathBuf>) -> PathBuf {
    urdf.clone().unwrap_or_else(robot_io::panda_urdf_path)
}

/// The inputs of `fk` and `ik`: the URDF, the mesh root folder (meshes are read from it) and
/// the command's own input file.
fn robot_inputs<'a>(
    urdf: &'a Path,
    root: Option<&'a Path>,
    other: Option<&'a Path>,
) -> Vec<&'a Path> {
    let mut inputs = vec![urdf];
    inputs.extend(root);
    inputs.extend(other);
    inputs
}

pub fn fk(args: FkArgs) -> anyhow::Result<()> {
    let urdf = urdf_or_panda(&args.urdf);
    if let Some(out) = &args.out {
        let inputs = robot_inputs(&urdf, args.root.as_deref(), args.joints.as_deref());
        check_outputs(&inputs, &[Output::File(out)])?;
    }
    let chain = load(&urdf, args.root.as_deref())?;
    if args.list_joints {
        return print_stdout(|out| {
            writeln!(
                out,
                "robot `{}`: {} joints, {} links, base frame `{}`",
                chain.name(),
                chain.dof(),
                chain.num_links(),
                chain.root_name()
            )?;
            for (i, j) in chain.independent_joints().enumerate() {
                writeln!(
                    out,
                    "  {i:>2} {:<28} {:?} [{}, {}]",
                    j.name, j.kind, j.limits.lower, j.limits.upper
                )?;
            }
            writeln!(out, "links: {}", chain.link_names().join(", "))
        });
    }
    let (Some(joints), Some(out)) = (args.joints, args.out) else {
        bail!("--joints and --out are required unless --list-joints is given");
    };
    let names = chain.joint_names();
    let held = held_joints(&args.hold, &names)?;
    let free: Vec<&str> = names
        .iter()
        .enumerate()
        .filter(|(i, _)| !held.iter().any(|(j, _)| j == i))
        .map(|(_, n)| *n)
        .collect();
    let mut csv = robot_io::read_joint_csv(&joints, Some(&free))?;
    // The reader checked every row's length against `free`, so no held-out slot stays NaN.
    for row in &mut csv.rows {
        *row = with_held(row, &held, names.len());
    }
    check_limits(&chain, &csv.rows, &joints, args.strict)?;
    let mut frames = vec![Isometry3::identity(); chain.num_links()];
    let mut rows = Vec::with_capacity(csv.rows.len());
    for (i, q) in csv.rows.iter().enumerate() {
        chain
            .forward_kinematics(q, &mut frames)
            .with_context(|| format!("row {} of `{}`", i + 1, joints.display()))?;
        rows.push(FkRow {
            q: q.clone(),
            base_from_link: frames.iter().map(pose_to_rows).collect(),
        });
    }
    let output = FkOutput {
        robot: chain.name().to_string(),
        urdf: urdf.display().to_string(),
        base_frame: chain.root_name().to_string(),
        units: "m, rad",
        joint_names: names.iter().map(|s| s.to_string()).collect(),
        link_names: chain.link_names().iter().map(|s| s.to_string()).collect(),
        rows,
    };
    let mut bytes = serde_json::to_vec_pretty(&output)?;
    bytes.push(b'\n');
    write_atomic(&out, &bytes)?;
    print_stdout(|stdout| {
        writeln!(
            stdout,
            "fk: {} joint vectors × {} links -> {}",
            output.rows.len(),
            chain.num_links(),
            out.display()
        )
    })
}

/// The first few failures, and how many more there are.
fn shown_failures(failed: &[String]) -> String {
    const SHOWN: usize = 5;
    let mut text = failed[..failed.len().min(SHOWN)].join(", ");
    if failed.len() > SHOWN {
        text.push_str(&format!(" and {} more", failed.len() - SHOWN));
    }
    text
}

/// Warns about (or with `strict`, refuses) joint values outside the URDF's limits, naming the
/// row, the joint, the value and the limits.
fn check_limits(chain: &Chain, rows: &[Vec<f64>], file: &Path, strict: bool) -> anyhow::Result<()> {
    /// Warnings printed one by one; the rest are counted.
    const SHOWN: usize = 10;
    let mut count = 0;
    for (i, q) in rows.iter().enumerate() {
        let violations = chain
            .limit_violations(q)
            .with_context(|| format!("row {} of `{}`", i + 1, file.display()))?;
        for v in violations {
            if strict {
                bail!(
                    "row {} of `{}`: {v}; refused (--strict)",
                    i + 1,
                    file.display()
                );
            }
            if count < SHOWN {
                tracing::warn!("row {} of `{}`: {v}", i + 1, file.display());
            }
            count += 1;
        }
    }
    if count > SHOWN {
        tracing::warn!(
            "{count} joint values outside their limits in `{}` ({} not shown); --strict refuses them",
            file.display(),
            count - SHOWN
        );
    }
    Ok(())
}

/// The target file of `cargo xtask ik`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IkTargetFile {
    /// Frame of the targets; must be the URDF's root link.
    frame: String,
    /// Targets of the link, 4×4 row-major, m.
    base_from_target: Vec<PoseRows>,
    /// Start joint vector (default: the middle of the limits).
    #[serde(default)]
    seed_q: Option<Vec<f64>>,
    /// Continuity mode: the targets are a path; each is solved from the previous solution.
    #[serde(default)]
    path: bool,
    /// Solver options (defaults of `robot_io::IkConfig`).
    #[serde(default)]
    config: IkConfig,
}

#[derive(Serialize)]
struct IkRow {
    success: bool,
    q: Vec<f64>,
    position_error_m: f64,
    rotation_error_rad: f64,
    iterations: usize,
    attempts: usize,
}

#[derive(Serialize)]
struct IkOutput {
    robot: String,
    link: String,
    frame: String,
    units: &'static str,
    joint_names: Vec<String>,
    path: bool,
    config: IkConfig,
    solutions: Vec<IkRow>,
}

fn middle_of_limits(chain: &Chain) -> Vec<f64> {
    chain
        .limits()
        .iter()
        .map(|l| {
            if l.lower.is_finite() && l.upper.is_finite() {
                0.5 * (l.lower + l.upper)
            } else {
                0.0_f64.clamp(l.lower, l.upper)
            }
        })
        .collect()
}

pub fn ik(args: IkArgs) -> anyhow::Result<()> {
    let urdf = urdf_or_panda(&args.urdf);
    let inputs = robot_inputs(&urdf, args.root.as_deref(), Some(&args.target));
    check_outputs(&inputs, &[Output::File(&args.out)])?;
    let json: serde_json::Value = robot_io::read_json(&args.target)?;
    if json.get("grasps").is_some() {
        return ik_grasps(&args);
    }
    for (given, flag) in [
        (args.approach.is_some(), "--approach"),
        (args.grasp.is_some(), "--grasp"),
        (args.base_in_frame.is_some(), "--base-in-frame"),
    ] {
        if given {
            bail!(
                "{flag} needs a grasp file as --target; `{}` has no \"grasps\"",
                args.target.display()
            );
        }
    }
    let Some(link_name) = args.link.clone() else {
        bail!(
            "--link is required with pose targets (`{}` is not a grasp file)",
            args.target.display()
        );
    };
    let chain = load(&urdf, args.root.as_deref())?;
    let link = chain.link_index(&link_name)?;
    let file: IkTargetFile = serde_json::from_value(json)
        .map_err(|e| anyhow::anyhow!("`{}`: {e}", args.target.display()))?;
    if file.frame != chain.root_name() {
        bail!(
            "`{}`: targets are in frame `{}`, but the robot's base frame is `{}`",
            args.target.display(),
            file.frame,
            chain.root_name()
        );
    }
    let targets = file
        .base_from_target
        .iter()
        .enumerate()
        .map(|(i, rows)| pose_from_rows(rows, &args.target, &format!("target {i}")))
        .collect::<robot_io::Result<Vec<_>>>()?;
    let seed_q = file
        .seed_q
        .clone()
        .unwrap_or_else(|| middle_of_limits(&chain));
    let mut solutions = Vec::with_capacity(targets.len());
    if file.path {
        let qs = robot_io::ik_path(&chain, link, &targets, &seed_q, &file.config)?;
        for (q, target) in qs.iter().zip(&targets) {
            let reached = chain.link_pose(q.as_slice(), link)?;
            solutions.push(IkRow {
                success: true,
                q: q.iter().copied().collect(),
                position_error_m: (reached.translation.vector - target.translation.vector).norm(),
                rotation_error_rad: (reached.rotation.inverse() * target.rotation).angle(),
                iterations: 0,
                attempts: 1,
            });
        }
    } else {
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
        for target in &targets {
            let s = robot_io::ik(&chain, link, target, &seed_q, &file.config, &mut rng)?;
            solutions.push(IkRow {
                success: s.success,
                q: s.q.iter().copied().collect(),
                position_error_m: s.position_error_m,
                rotation_error_rad: s.rotation_error_rad,
                iterations: s.iterations,
                attempts: s.attempts,
            });
        }
    }
    for (i, s) in solutions.iter().enumerate() {
        // serde_json writes a NaN or an infinity as `null`; the file documents numbers.
        let finite = s.position_error_m.is_finite()
            && s.rotation_error_rad.is_finite()
            && s.q.iter().all(|v| v.is_finite());
        if !finite {
            bail!(
                "target {i}: the solution has a non-finite value (position error {} m, rotation error {} rad); nothing written",
                s.position_error_m,
                s.rotation_error_rad
            );
        }
    }
    let solved = solutions.iter().filter(|s| s.success).count();
    let failed: Vec<String> = solutions
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.success)
        .map(|(i, s)| {
            format!(
                "target {i} (position error {:.3e} m, rotation error {:.3e} rad)",
                s.position_error_m, s.rotation_error_rad
            )
        })
        .collect();
    let output = IkOutput {
        robot: chain.name().to_string(),
        link: link_name.clone(),
        frame: chain.root_name().to_string(),
        units: "m, rad",
        joint_names: chain.joint_names().iter().map(|s| s.to_string()).collect(),
        path: file.path,
        config: file.config,
        solutions,
    };
    let mut bytes = serde_json::to_vec_pretty(&output)?;
    bytes.push(b'\n');
    write_atomic(&args.out, &bytes)?;
    print_stdout(|out| {
        writeln!(
            out,
            "ik: {solved}/{} targets solved for link `{}` -> {}",
            targets.len(),
            link_name,
            args.out.display()
        )
    })?;
    if !failed.is_empty() {
        bail!(
            "ik: {} of {} targets not reached within the tolerances: {} (best attempts written to `{}` with \"success\": false)",
            failed.len(),
            targets.len(),
            shown_failures(&failed),
            args.out.display()
        );
    }
    Ok(())
}

/// The pose `x,y,z,qx,qy,qz,qw` of `--base-in-frame`.
fn parse_pose(text: &str) -> anyhow::Result<Isometry3<f64>> {
    let v: Vec<f64> = text
        .split(',')
        .map(|f| f.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("--base-in-frame `{text}`: {e}"))?;
    if v.len() != 7 || v.iter().any(|x| !x.is_finite()) {
        bail!("--base-in-frame `{text}`: expected 7 finite numbers x,y,z,qx,qy,qz,qw");
    }
    let q = nalgebra::Quaternion::new(v[6], v[3], v[4], v[5]);
    if (q.norm() - 1.0).abs() > robot_io::QUATERNION_NORM_TOLERANCE {
        bail!(
            "--base-in-frame `{text}`: the quaternion has norm {}, not 1",
            q.norm()
        );
    }
    Ok(Isometry3::from_parts(
        nalgebra::Translation3::new(v[0], v[1], v[2]),
        nalgebra::UnitQuaternion::from_quaternion(q),
    ))
}

/// One grasp's row of `ik --target grasps.json`.
#[derive(Serialize)]
struct GraspIkRow {
    grasp: usize,
    success: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    q: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    position_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rotation_error_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

/// `ik --target grasps.json`: the Panda's joint vector of each grasp, or with `--approach`
/// the pre-grasp → grasp trajectory of one grasp as a joint CSV.
fn ik_grasps(args: &IkArgs) -> anyhow::Result<()> {
    if args.urdf.is_some() || args.link.is_some() {
        bail!(
            "`{}` is a grasp file: it targets the built-in Panda's `{}` frame; --urdf and --link apply to pose targets",
            args.target.display(),
            robot_io::PANDA_GRASP_LINK
        );
    }
    let file = robot_io::read_grasp_file(&args.target)?;
    let base_from_frame = match &args.base_in_frame {
        Some(text) => parse_pose(text)?.inverse(),
        None if file.frame == robot_io::PANDA_BASE_LINK => Isometry3::identity(),
        None => bail!(
            "`{}`: the grasps are in frame `{}`, not the Panda's base `{}`; give --base-in-frame x,y,z,qx,qy,qz,qw (the base's pose in `{}`)",
            args.target.display(),
            file.frame,
            robot_io::PANDA_BASE_LINK,
            file.frame
        ),
    };
    let config = IkConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let in_file = || format!("`{}`", args.target.display());
    if let Some(distance_m) = args.approach {
        let index = args.grasp.unwrap_or(0);
        let approach = robot_io::Approach {
            distance_m,
            steps: args.steps,
            duration_s: args.duration,
        };
        let traj = robot_io::panda_grasp_trajectory(
            &file,
            index,
            &base_from_frame,
            &approach,
            &config,
            &mut rng,
        )
        .with_context(in_file)?;
        let names: Vec<&str> = traj.joint_names.iter().map(String::as_str).collect();
        robot_io::write_joint_csv(&args.out, &names, Some(&traj.times_s), &traj.positions)?;
        return print_stdout(|out| {
            writeln!(
                out,
                "ik: grasp {index} of `{}`: {} joint vectors of {} joints over {} s, from the pre-grasp {} m back along the approach to the grasp -> {}",
                args.target.display(),
                traj.positions.len(),
                names.len(),
                approach.duration_s,
                distance_m,
                args.out.display()
            )
        });
    }
    let indices = match args.grasp {
        Some(g) => g..g + 1,
        None => 0..file.grasps.len(),
    };
    let mut rows = Vec::with_capacity(indices.len());
    let mut failed = Vec::new();
    for i in indices {
        match robot_io::panda_grasp_ik(&file, i, &base_from_frame, &config, &mut rng) {
            Ok(s) => rows.push(GraspIkRow {
                grasp: i,
                success: true,
                q: Some(s.q.iter().copied().collect()),
                position_error_m: Some(s.position_error_m),
                rotation_error_rad: Some(s.rotation_error_rad),
                error: None,
            }),
            Err(e @ robot_io::Error::Grasp { .. }) => {
                failed.push(e.to_string());
                rows.push(GraspIkRow {
                    grasp: i,
                    success: false,
                    q: None,
                    position_error_m: None,
                    rotation_error_rad: None,
                    error: Some(e.to_string()),
                });
            }
            Err(e) => return Err(e).with_context(in_file),
        }
    }
    let solved = rows.len() - failed.len();
    let chain = robot_io::panda()?;
    let output = serde_json::json!({
        "robot": chain.name(),
        "link": robot_io::PANDA_GRASP_LINK,
        "frame": file.frame,
        "units": "m, rad",
        "joint_names": chain.joint_names(),
        "solutions": rows,
    });
    let mut bytes = serde_json::to_vec_pretty(&output)?;
    bytes.push(b'\n');
    write_atomic(&args.out, &bytes)?;
    print_stdout(|out| {
        writeln!(
            out,
            "ik: {solved}/{} grasps of `{}` reached by the Panda -> {}",
            rows.len(),
            args.target.display(),
            args.out.display()
        )
    })?;
    if solved == 0 {
        bail!(
            "ik: no grasp of `{}` is reachable: {}",
            args.target.display(),
            shown_failures(&failed)
        );
    }
    for f in &failed {
        tracing::warn!("`{}`: {f}", args.target.display());
    }
    Ok(())
}

// ------------------------------------------------------------------------------- bench

/// Pinocchio's figures for the Panda, measured earlier on this machine (docs/performance.md);
/// not re-measured by this benchmark.
const PINOCCHIO_ALL_FRAMES_NS: f64 = 1900.0;
const PINOCCHIO_ONE_FRAME_NS: f64 = 700.0;

fn random_q(chain: &Chain, rng: &mut ChaCha8Rng) -> Vec<f64> {
    chain
        .limits()
        .iter()
        .map(|l| rng.random_range(l.lower..=l.upper))
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Times `f` (which performs `per_call` evaluations) over `trials` trials after a warm-up;
/// returns (median, min) nanoseconds per evaluation.
fn time_per_eval(trials: usize, per_call: usize, mut f: impl FnMut()) -> (f64, f64) {
    f();
    let mut samples: Vec<f64> = (0..trials)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_nanos() as f64 / per_call as f64
        })
        .collect();
    let min = samples.iter().copied().fold(f64::INFINITY, f64::min);
    (median(&mut samples), min)
}

/// `cargo xtask bench fk`.
pub fn bench() -> anyhow::Result<()> {
    let chain = robot_io::panda()?;
    let commit = git_commit();
    let threads = rayon::current_num_threads();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let pool: Vec<Vec<f64>> = (0..1024).map(|_| random_q(&chain, &mut rng)).collect();
    let n_links = chain.num_links();
    let tcp = chain.link_index(robot_io::PANDA_TCP_LINK)?;
    let mut lines: Vec<serde_json::Value> = Vec::new();
    let trials = 15;
    let evals = 20_000;

    let mut frames = vec![Isometry3::identity(); n_links];
    let (med, min) = time_per_eval(trials, evals, || {
        for i in 0..evals {
            chain
                .forward_kinematics(black_box(&pool[i % pool.len()]), &mut frames)
                .expect("valid joint vector");
            black_box(&frames);
        }
    });
    print_stdout(|o| {
        writeln!(
            o,
            "fk all {n_links} links, one evaluation: median {med:.0} ns (min {min:.0} ns); \
         pinocchio 1.9 µs (all frames, measured earlier on this machine, docs/performance.md): ratio {:.2}×",
            med / PINOCCHIO_ALL_FRAMES_NS
        )
    })?;
    lines.push(serde_json::json!({"case": "fk_all_links", "links": n_links, "median_ns": med, "min_ns": min,
        "threads": 1, "commit": commit, "ratio_vs_pinocchio_1900ns": med / PINOCCHIO_ALL_FRAMES_NS}));

    let (med, min) = time_per_eval(trials, evals, || {
        for i in 0..evals {
            black_box(
                chain
                    .link_pose(black_box(&pool[i % pool.len()]), tcp)
                    .expect("valid joint vector"),
            );
        }
    });
    print_stdout(|o| {
        writeln!(
            o,
            "fk one link (tcp): median {med:.0} ns (min {min:.0} ns); pinocchio 0.7 µs (one frame, earlier figure): ratio {:.2}×",
            med / PINOCCHIO_ONE_FRAME_NS
        )
    })?;
    lines.push(
        serde_json::json!({"case": "fk_one_link", "median_ns": med, "min_ns": min,
        "threads": 1, "commit": commit, "ratio_vs_pinocchio_700ns": med / PINOCCHIO_ONE_FRAME_NS}),
    );

    let batch = 8192;
    let qs: Vec<f64> = (0..batch)
        .flat_map(|i| pool[i % pool.len()].clone())
        .collect();
    let mut out = vec![Isometry3::identity(); batch * n_links];
    let (med, min) = time_per_eval(9, batch, || {
        chain
            .forward_kinematics_batch(black_box(&qs), &mut out)
            .expect("valid batch");
        black_box(&out);
    });
    print_stdout(|o| {
        writeln!(
            o,
            "fk batched ({batch} joint vectors, all links, {threads} threads): median {med:.0} ns per evaluation (min {min:.0} ns)"
        )
    })?;
    lines.push(
        serde_json::json!({"case": "fk_batched_all_links", "batch": batch, "median_ns": med,
        "min_ns": min, "threads": threads, "commit": commit}),
    );

    let mut jac = nalgebra::Matrix6xX::zeros(chain.dof());
    let (med, min) = time_per_eval(trials, evals, || {
        for i in 0..evals {
            black_box(
                chain
                    .jacobian_into(black_box(&pool[i % pool.len()]), tcp, &mut frames, &mut jac)
                    .expect("valid joint vector"),
            );
        }
    });
    print_stdout(|o| {
        writeln!(
            o,
            "jacobian (tcp, with fk of all links): median {med:.0} ns (min {min:.0} ns)"
        )
    })?;
    lines.push(
        serde_json::json!({"case": "jacobian_tcp", "median_ns": med, "min_ns": min,
        "threads": 1, "commit": commit}),
    );

    // IK on 1000 random reachable poses of the 7-joint arm (FK of random joint vectors),
    // from a fixed home seed, with the default configuration.
    let arm = robot_io::panda_arm(0.04)?;
    let arm_tcp = arm.link_index(robot_io::PANDA_TCP_LINK)?;
    let config = IkConfig::default();
    let home = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let targets: Vec<Isometry3<f64>> = (0..1000)
        .map(|_| {
            let q = random_q(&arm, &mut rng);
            arm.link_pose(&q, arm_tcp).expect("valid joint vector")
        })
        .collect();
    let mut ik_rng = ChaCha8Rng::seed_from_u64(1);
    let mut times_ms = Vec::with_capacity(targets.len());
    let mut successes = 0;
    let mut iterations = 0;
    let start = Instant::now();
    for target in &targets {
        let t = Instant::now();
        let s = robot_io::ik(&arm, arm_tcp, target, &home, &config, &mut ik_rng)?;
        times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        successes += s.success as usize;
        iterations += s.iterations;
    }
    let total_s = start.elapsed().as_secs_f64();
    let min_ms = times_ms.iter().copied().fold(f64::INFINITY, f64::min);
    let med_ms = median(&mut times_ms);
    let rate = successes as f64 / targets.len() as f64;
    print_stdout(|o| {
        writeln!(
            o,
            "ik (7-joint arm, tcp pose, 1000 random reachable poses, one thread): {:.0} solves/s, success {:.1}%, \
         median {med_ms:.3} ms (min {min_ms:.3} ms), {:.1} iterations per solve",
            targets.len() as f64 / total_s,
            rate * 100.0,
            iterations as f64 / targets.len() as f64
        )
    })?;
    lines.push(serde_json::json!({"case": "ik_random_reachable", "poses": targets.len(), "median_ms": med_ms,
        "min_ms": min_ms, "solves_per_s": targets.len() as f64 / total_s, "success_rate": rate,
        "mean_iterations": iterations as f64 / targets.len() as f64, "threads": 1, "commit": commit,
        "config": config}));

    let path = workspace_root().join("target/bench/fk.json");
    let mut text = String::new();
    for l in &lines {
        text.push_str(&serde_json::to_string(l)?);
        text.push('\n');
    }
    write_atomic(&path, text.as_bytes())?;
    print_stdout(|o| writeln!(o, "wrote {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_link_urdf() -> PathBuf {
        workspace_root().join("crates/robot-io/test_data/two_link.urdf")
    }

    fn fk_args(joints: &Path, out: &Path, strict: bool) -> FkArgs {
        FkArgs {
            urdf: Some(two_link_urdf()),
            root: None,
            joints: Some(joints.to_path_buf()),
            out: Some(out.to_path_buf()),
            list_joints: false,
            strict,
            hold: Vec::new(),
        }
    }

    #[test]
    fn fk_strict_refuses_values_outside_the_limits_naming_joint_value_and_limits() {
        let dir = tempfile::tempdir().unwrap();
        let joints = dir.path().join("q.csv");
        let out = dir.path().join("fk.json");
        // two_link.urdf: shoulder [-3.1, 3.1], elbow continuous.
        std::fs::write(&joints, "shoulder,elbow\n0.5,0\n3.2,40\n").unwrap();
        let err = fk(fk_args(&joints, &out, true)).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("row 2")
                && msg.contains("`shoulder`")
                && msg.contains("3.2")
                && msg.contains("[-3.1, 3.1]"),
            "{msg}"
        );
        assert!(!out.exists(), "nothing is written when refused");
        // Without --strict it is a warning and the poses are written.
        fk(fk_args(&joints, &out, false)).unwrap();
        let written: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        assert_eq!(written["rows"].as_array().unwrap().len(), 2);
    }

    fn ik_args(urdf: &Path, link: &str, target: &Path, out: &Path) -> IkArgs {
        IkArgs {
            urdf: Some(urdf.to_path_buf()),
            root: None,
            link: Some(link.to_string()),
            target: target.to_path_buf(),
            out: out.to_path_buf(),
            seed: 0,
            approach: None,
            grasp: None,
            steps: 21,
            duration: 2.0,
            base_in_frame: None,
        }
    }

    #[test]
    fn an_unreachable_ik_target_exits_with_an_error_and_no_null_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target.json");
        let out = dir.path().join("ik.json");
        // The arm reaches 0.8 m; the target is 5 m away.
        std::fs::write(
            &target,
            r#"{"frame": "base", "base_from_target": [[[1,0,0,5],[0,1,0,0],[0,0,1,0.1],[0,0,0,1]]],
                "config": {"position_only": true, "restarts": 2}}"#,
        )
        .unwrap();
        let err = ik(ik_args(&two_link_urdf(), "tip", &target, &out)).unwrap_err();
        let msg = format!("{err:#}");
        assert!(
            msg.contains("1 of 1 targets not reached") && msg.contains("target 0"),
            "{msg}"
        );
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(!text.contains("null"), "{text}");
        let written: serde_json::Value = serde_json::from_str(&text).unwrap();
        let e = written["solutions"][0]["position_error_m"]
            .as_f64()
            .unwrap();
        assert!((e - (5.0 - 0.8)).abs() < 1e-6, "{e}");
        // A zero damping is refused before any iteration.
        std::fs::write(
            &target,
            r#"{"frame": "base", "base_from_target": [[[1,0,0,5],[0,1,0,0],[0,0,1,0.1],[0,0,0,1]]],
                "config": {"initial_damping": 0}}"#,
        )
        .unwrap();
        let msg = format!(
            "{:#}",
            ik(ik_args(&two_link_urdf(), "tip", &target, &out)).unwrap_err()
        );
        assert!(msg.contains("initial_damping"), "{msg}");
    }

    #[test]
    fn an_infinite_ik_residual_is_an_error_never_a_null_position_error() {
        let dir = tempfile::tempdir().unwrap();
        let urdf = dir.path().join("huge.urdf");
        let lim =
            r#"<axis xyz="1 0 0"/><limit lower="-1e308" upper="1e308" effort="1" velocity="1"/>"#;
        std::fs::write(
            &urdf,
            format!(
                r#"<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
                <joint name="p1" type="prismatic"><parent link="a"/><child link="b"/>{lim}</joint>
                <joint name="p2" type="prismatic"><parent link="b"/><child link="c"/>{lim}</joint></robot>"#
            ),
        )
        .unwrap();
        let target = dir.path().join("target.json");
        std::fs::write(
            &target,
            r#"{"frame": "a", "base_from_target": [[[1,0,0,0.5],[0,1,0,0],[0,0,1,0],[0,0,0,1]]],
                "seed_q": [1e308, 1e308], "config": {"restarts": 0}}"#,
        )
        .unwrap();
        let out = dir.path().join("ik.json");
        let msg = format!("{:#}", ik(ik_args(&urdf, "c", &target, &out)).unwrap_err());
        assert!(msg.contains("not finite"), "{msg}");
        assert!(!out.exists());
    }
}
