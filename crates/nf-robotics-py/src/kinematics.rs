//! Robots from URDF (`robot-io`): forward kinematics of every link, joint names, inverse
//! kinematics. Joint vectors are in the order of [`joint_names`] (the URDF's independent joints,
//! rad and m); poses are homogeneous `(4, 4)` `float64` matrices named `a_from_b`.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use robot_io::{Chain, IkConfig};

use crate::arrays;
use crate::errors::PyResultExt;

fn load(py: Python<'_>, urdf_path: &Path) -> PyResult<Chain> {
    py.detach(|| robot_io::load_urdf(urdf_path, None)).py()
}

/// Joint vectors of shape `(m, dof)` (or one vector `(dof,)`, taken as `m = 1`).
fn joint_rows(obj: &Bound<'_, PyAny>, dof: usize, what: &str) -> PyResult<(usize, Vec<f64>)> {
    let (shape, v) = arrays::f64_array(obj, what)?;
    let rows = match shape.as_slice() {
        [n] if *n == dof => 1,
        [m, n] if *n == dof => *m,
        _ => {
            return Err(PyValueError::new_err(format!(
                "`{what}` must have shape (m, {dof}) or ({dof},) for this robot's {dof} joints, got {shape:?}"
            )));
        }
    };
    Ok((rows, v))
}

/// Forward kinematics of every link for each joint vector.
///
/// `joints`: `(m, dof)` (or `(dof,)`), in the order of `joint_names(urdf_path)`. Returns a dict
/// link name → `(m, 4, 4)` `float64`: `root_from_link`, where `root` is a link name and
/// defaults to the URDF's root link (so by default `base_from_link`).
#[pyfunction]
#[pyo3(signature = (urdf_path, joints, root = None))]
pub(crate) fn forward_kinematics<'py>(
    py: Python<'py>,
    urdf_path: PathBuf,
    joints: &Bound<'py, PyAny>,
    root: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let chain = load(py, &urdf_path)?;
    let (m, qs) = joint_rows(joints, chain.dof(), "joints")?;
    let n_links = chain.num_links();
    let root_index = root
        .as_deref()
        .map(|r| chain.link_index(r))
        .transpose()
        .py()?;
    let poses = py
        .detach(|| {
            let mut out = vec![Isometry3::identity(); m * n_links];
            chain.forward_kinematics_batch(&qs, &mut out)?;
            if let Some(r) = root_index {
                for row in out.chunks_exact_mut(n_links) {
                    let root_from_base = row[r].inverse();
                    for p in row.iter_mut() {
                        *p = root_from_base * *p;
                    }
                }
            }
            Ok::<_, robot_io::Error>(out)
        })
        .py()?;
    let dict = PyDict::new(py);
    for (l, name) in chain.link_names().iter().enumerate() {
        let of_link: Vec<Isometry3<f64>> = (0..m).map(|i| poses[i * n_links + l]).collect();
        dict.set_item(*name, arrays::poses_out(py, &of_link))?;
    }
    Ok(dict)
}

/// Names of the independent joints, the order of every joint vector.
#[pyfunction]
pub(crate) fn joint_names(py: Python<'_>, urdf_path: PathBuf) -> PyResult<Vec<String>> {
    let chain = load(py, &urdf_path)?;
    Ok(chain.joint_names().into_iter().map(String::from).collect())
}

/// Names of the links, root first (topological order).
#[pyfunction]
pub(crate) fn link_names(py: Python<'_>, urdf_path: PathBuf) -> PyResult<Vec<String>> {
    let chain = load(py, &urdf_path)?;
    Ok(chain.link_names().into_iter().map(String::from).collect())
}

/// The defaults of `robot_io::IkConfig` with the options the caller gave.
#[allow(clippy::too_many_arguments)]
fn ik_config(
    max_iterations: Option<usize>,
    restarts: Option<usize>,
    position_tolerance_m: Option<f64>,
    rotation_tolerance_rad: Option<f64>,
    orientation_weight: Option<f64>,
    position_only: bool,
    max_step: Option<f64>,
    max_joint_jump: Option<f64>,
) -> IkConfig {
    let d = IkConfig::default();
    IkConfig {
        max_iterations: max_iterations.unwrap_or(d.max_iterations),
        restarts: restarts.unwrap_or(d.restarts),
        position_tolerance_m: position_tolerance_m.unwrap_or(d.position_tolerance_m),
        rotation_tolerance_rad: rotation_tolerance_rad.unwrap_or(d.rotation_tolerance_rad),
        orientation_weight: orientation_weight.unwrap_or(d.orientation_weight),
        position_only,
        max_step: max_step.unwrap_or(d.max_step),
        max_joint_jump: max_joint_jump.unwrap_or(d.max_joint_jump),
        ..d
    }
}

/// The middle of each joint's limits (0 clamped into them where a limit is infinite): the
/// default seed of `cargo xtask ik`.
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

/// Inverse kinematics of link `link` onto `target` (`root_link_from_target`, the URDF's root frame).
///
/// `target`: `(4, 4)`, or `(k, 4, 4)` for several targets. Each target is solved from `seed`
/// (default: the middle of the joint limits) and then from up to `restarts` random joint
/// vectors drawn from a generator seeded with `rng_seed`; with `path=True` the targets are a
/// path instead, each solved from the previous solution without restarts
/// (`robot_io::ik_path`; a step that fails or jumps is an error). Unset options take
/// `robot_io::IkConfig`'s defaults. Returns a dict: `q` (`(dof,)`, or `(k, dof)`), `success`,
/// `position_error_m`, `rotation_error_rad`, `iterations`, `attempts` (arrays of length `k`
/// for several targets).
#[pyfunction]
#[pyo3(signature = (urdf_path, link, target, *, seed = None, path = false, rng_seed = 0, max_iterations = None, restarts = None, position_tolerance_m = None, rotation_tolerance_rad = None, orientation_weight = None, position_only = false, max_step = None, max_joint_jump = None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn inverse_kinematics<'py>(
    py: Python<'py>,
    urdf_path: PathBuf,
    link: &str,
    target: &Bound<'py, PyAny>,
    seed: Option<&Bound<'py, PyAny>>,
    path: bool,
    rng_seed: u64,
    max_iterations: Option<usize>,
    restarts: Option<usize>,
    position_tolerance_m: Option<f64>,
    rotation_tolerance_rad: Option<f64>,
    orientation_weight: Option<f64>,
    position_only: bool,
    max_step: Option<f64>,
    max_joint_jump: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let chain = load(py, &urdf_path)?;
    let link_index = chain.link_index(link).py()?;
    let single = arrays::f64_array(target, "target")?.0.len() == 2;
    let targets = if single {
        vec![arrays::pose4(target, "target")?]
    } else {
        arrays::poses4(target, "target")?
    };
    let seed_q = match seed {
        Some(s) => {
            let (rows, v) = joint_rows(s, chain.dof(), "seed")?;
            if rows != 1 {
                return Err(PyValueError::new_err(format!(
                    "`seed` must be one joint vector of length {}, got {rows} rows",
                    chain.dof()
                )));
            }
            v
        }
        None => middle_of_limits(&chain),
    };
    let config = ik_config(
        max_iterations,
        restarts,
        position_tolerance_m,
        rotation_tolerance_rad,
        orientation_weight,
        position_only,
        max_step,
        max_joint_jump,
    );
    let solutions: Vec<robot_io::IkSolution> = py
        .detach(|| {
            if path {
                let qs = robot_io::ik_path(&chain, link_index, &targets, &seed_q, &config)?;
                qs.into_iter()
                    .zip(&targets)
                    .map(|(q, target)| {
                        let reached = chain.link_pose(q.as_slice(), link_index)?;
                        Ok(robot_io::IkSolution {
                            position_error_m: (reached.translation.vector
                                - target.translation.vector)
                                .norm(),
                            rotation_error_rad: (reached.rotation.inverse() * target.rotation)
                                .angle(),
                            q,
                            success: true,
                            iterations: 0,
                            attempts: 1,
                        })
                    })
                    .collect::<robot_io::Result<Vec<_>>>()
            } else {
                let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
                targets
                    .iter()
                    .map(|t| robot_io::ik(&chain, link_index, t, &seed_q, &config, &mut rng))
                    .collect()
            }
        })
        .py()?;
    let dict = PyDict::new(py);
    let dof = chain.dof();
    if single {
        let s = &solutions[0];
        let q: Bound<'py, PyArray1<f64>> = arrays::vec_out(py, s.q.iter().copied().collect());
        dict.set_item("q", q)?;
        dict.set_item("success", s.success)?;
        dict.set_item("position_error_m", s.position_error_m)?;
        dict.set_item("rotation_error_rad", s.rotation_error_rad)?;
        dict.set_item("iterations", s.iterations)?;
        dict.set_item("attempts", s.attempts)?;
    } else {
        let k = solutions.len();
        let q: Vec<f64> = solutions.iter().flat_map(|s| s.q.iter().copied()).collect();
        dict.set_item("q", arrays::matrix_out(py, k, dof, q)?)?;
        dict.set_item(
            "success",
            arrays::vec_out(py, solutions.iter().map(|s| s.success).collect()),
        )?;
        dict.set_item(
            "position_error_m",
            arrays::vec_out(py, solutions.iter().map(|s| s.position_error_m).collect()),
        )?;
        dict.set_item(
            "rotation_error_rad",
            arrays::vec_out(py, solutions.iter().map(|s| s.rotation_error_rad).collect()),
        )?;
        dict.set_item(
            "iterations",
            arrays::vec_out(py, solutions.iter().map(|s| s.iterations as u64).collect()),
        )?;
        dict.set_item(
            "attempts",
            arrays::vec_out(py, solutions.iter().map(|s| s.attempts as u64).collect()),
        )?;
    }
    Ok(dict)
}
