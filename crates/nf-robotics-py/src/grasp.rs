//! Grasp transfer (`grasp-transfer`): a trained part model, fitted to a point cloud, gives
//! grasps in the cloud's frame; grasps go in and out as the workspace's grasp-file fields
//! (`robot_io::Grasp`).

use std::path::PathBuf;

use nalgebra::Isometry3;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays;
use crate::errors::PyResultExt;

/// The size of a preset, by name (`smoke`, `quick`, `full`, as for `cargo xtask`).
pub(crate) fn size(preset: &str) -> PyResult<experiments::Size> {
    match preset {
        "smoke" => Ok(experiments::Size::Smoke),
        "quick" => Ok(experiments::Size::Quick),
        "full" => Ok(experiments::Size::Full),
        other => Err(PyValueError::new_err(format!(
            "unknown preset `{other}`; expected smoke, quick or full"
        ))),
    }
}

/// One grasp as a dict of the grasp-file fields (`position`, `orientation_xyzw`, `width`,
/// `matrix` and those of `score`, `fit_loss`, `support`, `collisions`, `mesh` that are set).
fn grasp_dict<'py>(py: Python<'py>, g: &robot_io::Grasp) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("position", arrays::vec_out(py, g.position.to_vec()))?;
    d.set_item(
        "orientation_xyzw",
        arrays::vec_out(py, g.orientation_xyzw.to_vec()),
    )?;
    d.set_item("width", g.width)?;
    d.set_item("matrix", arrays::pose_out(py, &g.pose()))?;
    if let Some(m) = &g.mesh {
        d.set_item("mesh", m)?;
    }
    if let Some(s) = g.score {
        d.set_item("score", s)?;
    }
    if let Some(s) = g.fit_loss {
        d.set_item("fit_loss", s)?;
    }
    if let Some(s) = g.support {
        d.set_item("support", s)?;
    }
    if let Some(s) = g.collisions {
        d.set_item("collisions", s)?;
    }
    Ok(d)
}

/// Reads a grasp file (`robot_io::read_grasp_file`: validated, quaternions normalised).
///
/// Returns `(frame, grasps)`: the name of the frame the poses are in and one dict per grasp
/// with the file's fields (`matrix` is always filled in, as `frame_from_grasp`).
#[pyfunction]
pub(crate) fn read_grasps(py: Python<'_>, path: PathBuf) -> PyResult<(String, Bound<'_, PyList>)> {
    let file = py.detach(|| robot_io::read_grasp_file(&path)).py()?;
    let list = PyList::empty(py);
    for g in &file.grasps {
        list.append(grasp_dict(py, g)?)?;
    }
    Ok((file.frame, list))
}

/// A trained grasp-transfer part model (a model folder written by
/// `cargo xtask train grasp-transfer`).
#[pyclass(module = "nf_robotics", frozen)]
pub(crate) struct GraspTransferModel {
    model: grasp_transfer::PartModel,
    path: PathBuf,
}

#[pymethods]
impl GraspTransferModel {
    /// Loads a model folder (or the older single-file checkpoint); errors name the folder.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let model = py
            .detach(|| {
                grasp_transfer::load_model(&path, &candle_core::Device::Cpu).map_err(Box::new)
            })
            .py()?;
        Ok(GraspTransferModel { model, path })
    }

    /// The part's name (`handle`, `rim`, `cuboid`, or the user's).
    #[getter]
    fn name(&self) -> &str {
        &self.model.name
    }

    /// Epochs the model was trained for.
    #[getter]
    fn epochs_done(&self) -> usize {
        self.model.epochs_done
    }

    /// Fits the model to `points` (`(n, 3)`, metres, any frame) and returns grasps in that
    /// frame, best first.
    ///
    /// `candidates`: `None` (the automatic search over the cloud), a `(k, 4, 4)` array of
    /// candidate grasp frames, or the path of a grasp file whose grasps are the candidates.
    /// `preset` chooses the transfer settings (`smoke`, `quick`, `full`: those of
    /// `cargo xtask transfer --preset`), `seed` every random choice. Each grasp is a dict of the
    /// grasp-file fields: `position` (3,), `orientation_xyzw` (4,), `width` (the open hand's
    /// 0.08 m that the collision check used; grasp transfer does not predict a width),
    /// `matrix` (4, 4) `cloud_from_grasp`, `fit_loss`, `support`, `collisions` when checked;
    /// and of the fit: `rank`, `flipped`, `candidate` (index or `None`), `latent` (`float32`).
    /// The GIL is released during the fit.
    #[pyo3(signature = (points, candidates = None, preset = "quick", *, seed = 0))]
    fn transfer<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
        candidates: Option<&Bound<'py, PyAny>>,
        preset: &str,
        seed: u64,
    ) -> PyResult<Bound<'py, PyList>> {
        let cloud = arrays::points3(points, "points")?;
        let cfg = experiments::grasp::transfer_config(size(preset)?, seed);
        let frames: Vec<Isometry3<f64>> = match candidates {
            None => Vec::new(),
            Some(c) => match c.extract::<PathBuf>() {
                Ok(path) => py.detach(|| robot_io::read_grasp_file(&path)).py()?.poses(),
                Err(_) => arrays::poses4(c, "candidates")?,
            },
        };
        let result = py
            .detach(|| {
                grasp_transfer::transfer(&self.model, &cloud, &frames, &cfg).map_err(Box::new)
            })
            .py()?;
        let list = PyList::empty(py);
        for (rank, g) in result.grasps.iter().enumerate() {
            let mut file_grasp = robot_io::Grasp::from_pose(
                &g.world_from_gripper,
                grasp_transfer::gripper::OPENING_M,
            );
            file_grasp.fit_loss = Some(g.fit_loss);
            file_grasp.support = Some(g.support as u64);
            file_grasp.collisions = g.colliding_points.map(|c| c as u64);
            let d = grasp_dict(py, &file_grasp)?;
            d.set_item("rank", rank)?;
            d.set_item("flipped", g.flipped)?;
            d.set_item("candidate", g.candidate)?;
            d.set_item("latent", arrays::vec_out(py, g.latent.clone()))?;
            list.append(d)?;
        }
        Ok(list)
    }

    fn __repr__(&self) -> String {
        format!(
            "GraspTransferModel(name={:?}, epochs_done={}, path={:?})",
            self.model.name,
            self.model.epochs_done,
            self.path.display().to_string()
        )
    }
}
