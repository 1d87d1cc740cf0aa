//! The Python module `nf_robotics`: numpy arrays in; signed distances, partial views, link
//! poses, grasps and trajectories out.
//!
//! Every function is a thin layer over the library crates (`sdf-data`, `robot-io`,
//! `grasp-transfer`, `nfmp`, and the presets of `experiments`, so that a preset means what it
//! means for `cargo xtask`): it checks the arrays' shapes and values, converts them (`f64` for
//! geometry and kinematics, the crates' own types for the models), calls the crate with the
//! GIL released for anything long, and converts the result back. A library error becomes a
//! Python exception carrying the crate's message (module `errors`).
//!
//! The type stubs are `nf_robotics.pyi` beside this crate's `Cargo.toml`; the tests are the
//! pytest files in `tests/`, run by `.ci/run` after `pip install ./crates/nf-robotics-py`.

use pyo3::prelude::*;

mod arrays;
mod errors;
mod geometry;
mod grasp;
mod kinematics;
mod motion;
mod progress;

/// The module `nf_robotics`.
#[pymodule]
fn nf_robotics(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("NfRoboticsError", py.get_type::<errors::NfRoboticsError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PANDA_URDF", robot_io::PANDA_URDF)?;
    m.add_function(wrap_pyfunction!(geometry::signed_distance, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::render_partial_view, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::load_point_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(geometry::load_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(kinematics::forward_kinematics, m)?)?;
    m.add_function(wrap_pyfunction!(kinematics::joint_names, m)?)?;
    m.add_function(wrap_pyfunction!(kinematics::link_names, m)?)?;
    m.add_function(wrap_pyfunction!(kinematics::inverse_kinematics, m)?)?;
    m.add_class::<grasp::GraspTransferModel>()?;
    m.add_function(wrap_pyfunction!(grasp::read_grasps, m)?)?;
    m.add_function(wrap_pyfunction!(grasp::train_grasp_model, m)?)?;
    m.add_class::<motion::NfmpModel>()?;
    m.add_function(wrap_pyfunction!(motion::train_nfmp, m)?)?;
    Ok(())
}
