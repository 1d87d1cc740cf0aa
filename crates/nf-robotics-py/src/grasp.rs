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
use crate::progress::Reporter;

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

/// Trains a part model from a folder of the user's meshes and one demonstrated grasp, as
/// `cargo xtask train grasp-transfer --meshes DIR --grasp FILE --out DIR` does
/// (`grasp_transfer::train_from_folder`).
///
/// `meshes_dir` holds the category's meshes (OBJ, STL, PLY; metres; one shared canonical pose,
/// or pass `align=True` to self-align them first); `demo_grasp_file` is a grasp file whose
/// `mesh` field names the demonstration mesh of the folder. `preset` (`smoke`, `quick`, `full`)
/// sizes the training, `config` (a TOML file in the layout of
/// `crates/grasp-transfer/presets/*.toml`) is read over it and `epochs` over both;
/// `part_radius` (metres on the demonstration mesh) overrides the local ball's radius.
/// `out` is a model folder: an unfinished run of the same configuration resumes, a finished
/// one is returned as it is, a different one is refused unless `restart=True`, which moves it
/// aside (never deleted). `progress(dict)` is called after every epoch (`stage` `"align"` or
/// `"part"`, `epoch`, `epochs`, `loss`, `sdf`, `latent`, `seconds`); Ctrl-C, or an exception
/// raised by `progress`, stops the run at the end of that epoch with that epoch checkpointed
/// (a later call resumes from it) and is raised here. Returns a dict: `epochs_done`, `epochs`,
/// `loss` (the last epoch's), `start` (`"fresh"`, `"resume"`, `"finished"`, `"extend"`),
/// `meshes` (file names, the demonstration's first), `warnings`, `moved_aside` (a path or
/// `None`) and, with `align`, `moves` (per mesh: `file`, `angle_deg`, `shift_m`).
#[pyfunction]
#[pyo3(signature = (meshes_dir, demo_grasp_file, out, preset = "quick", *, config = None, epochs = None, part_radius = None, align = false, seed = 0, restart = false, progress = None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn train_grasp_model<'py>(
    py: Python<'py>,
    meshes_dir: PathBuf,
    demo_grasp_file: PathBuf,
    out: PathBuf,
    preset: &str,
    config: Option<PathBuf>,
    epochs: Option<usize>,
    part_radius: Option<f64>,
    align: bool,
    seed: u64,
    restart: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    use grasp_transfer::user_data::Stage;
    if let Some(r) = part_radius
        && !(r.is_finite() && r > 0.0)
    {
        return Err(PyValueError::new_err(format!(
            "part_radius must be a positive number of metres, got {r}"
        )));
    }
    let size = size(preset)?;
    let part = grasp_transfer::parts::Part::Handle;
    let base = grasp_transfer::presets::Preset {
        train: experiments::grasp::train_config(size, part, seed),
        transfer: experiments::grasp::transfer_config(size, seed),
        pools: experiments::grasp::pools(size),
        alignment: experiments::grasp::evaluate::alignment_plan(size, seed).0,
    };
    let resolved = match &config {
        None => base,
        Some(path) => experiments::config::over(&base, path).py()?,
    };
    let mut train = resolved.train;
    if let Some(e) = epochs {
        train.epochs = e;
    }
    let name = demo_grasp_file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "part".into());
    let options = grasp_transfer::UserTraining {
        train,
        pools: resolved.pools,
        part_radius_m: part_radius,
        restart,
        name,
        align: align.then_some(resolved.alignment),
    };
    let mut inputs = vec![meshes_dir.as_path(), demo_grasp_file.as_path()];
    inputs.extend(config.as_deref());
    nf_io::check_outputs(&inputs, &[nf_io::Output::Folder(&out)]).py()?;
    // The folder is read (and refused, naming the file) before anything is written; the part
    // stage's epoch count is known only then.
    let (part_epochs, align_epochs) = py
        .detach(|| {
            let folder = grasp_transfer::read_mesh_folder(&meshes_dir, &demo_grasp_file)?;
            let cfg = grasp_transfer::user_data::user_train_config(&folder, &options)?;
            Ok::<_, grasp_transfer::Error>((
                cfg.epochs,
                options.align.as_ref().map_or(0, |a| a.train.epochs),
            ))
        })
        .py()?;
    let lock = if restart {
        nf_io::lock_folder_breaking_stale(&out, "nf_robotics.train_grasp_model")
    } else {
        nf_io::lock_folder(&out, "nf_robotics.train_grasp_model")
    }
    .py()?;
    let mut reporter = Reporter::new(progress);
    let result = py.detach(|| {
        grasp_transfer::train_from_folder(
            &meshes_dir,
            &demo_grasp_file,
            &out,
            &options,
            &candle_core::Device::Cpu,
            &mut |stage, s| {
                let (name, total) = match stage {
                    Stage::Align => ("align", align_epochs),
                    Stage::Part => ("part", part_epochs),
                };
                reporter.report(|d| {
                    d.set_item("stage", name)?;
                    d.set_item("epoch", s.epoch)?;
                    d.set_item("epochs", total)?;
                    d.set_item("loss", s.loss)?;
                    d.set_item("sdf", s.sdf)?;
                    d.set_item("latent", s.latent)?;
                    d.set_item("seconds", s.seconds)
                })
            },
        )
    });
    drop(lock);
    if let Some(e) = reporter.into_error() {
        return Err(e);
    }
    let report = result.py()?;
    let d = PyDict::new(py);
    d.set_item("epochs_done", report.model.epochs_done)?;
    d.set_item("epochs", report.config.epochs)?;
    d.set_item(
        "loss",
        report.model.history.last().map_or(f64::NAN, |s| s.loss),
    )?;
    let start = match report.start {
        grasp_transfer::Start::Fresh => "fresh",
        grasp_transfer::Start::Resume { .. } => "resume",
        grasp_transfer::Start::Finished => "finished",
        grasp_transfer::Start::Extend { .. } => "extend",
    };
    d.set_item("start", start)?;
    let meshes: Vec<String> = report.folder.meshes.iter().map(|m| m.file_name()).collect();
    d.set_item("meshes", meshes)?;
    d.set_item("warnings", report.folder.warnings())?;
    d.set_item(
        "moved_aside",
        report.moved_aside.map(|p| p.display().to_string()),
    )?;
    if let Some(moves) = &report.moves {
        let list = PyList::empty(py);
        for m in moves {
            let e = PyDict::new(py);
            e.set_item("file", &m.file)?;
            e.set_item("angle_deg", m.angle_deg)?;
            e.set_item("shift_m", m.shift_m)?;
            list.append(e)?;
        }
        d.set_item("moves", list)?;
    }
    Ok(d)
}
