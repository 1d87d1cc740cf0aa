//! Neural Field Movement Primitives (`nfmp`): a trained model turns a scene image into a joint
//! trajectory; `train_nfmp` trains one from a folder of demonstrations as `cargo xtask train
//! nfmp` does.

use std::path::PathBuf;

use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::arrays;
use crate::errors::PyResultExt;
use crate::progress::Reporter;

/// Training settings of a preset: `quick` (`cargo xtask train nfmp --quick`, with `epochs`
/// rescaling its schedule as that command does) or `official`, then the keys of the TOML file
/// `config` over it, then `epochs` (the order of `cargo xtask train nfmp --config --epochs`).
fn train_config(
    preset: &str,
    config: Option<&std::path::Path>,
    epochs: Option<usize>,
) -> PyResult<nfmp::TrainConfig> {
    let mut cfg = match preset {
        "quick" => experiments::nfmp::quick_train_config(epochs.unwrap_or(600)),
        "official" => nfmp::TrainConfig::official(),
        other => {
            return Err(PyValueError::new_err(format!(
                "unknown nfmp preset `{other}`; expected quick or official"
            )));
        }
    };
    if let Some(path) = config {
        let base = nfmp::presets::Preset {
            train: cfg,
            infer: experiments::nfmp::quick_infer_config(),
        };
        cfg = experiments::config::over(&base, path).py()?.train;
    }
    if let Some(e) = epochs {
        cfg.epochs = e;
    }
    Ok(cfg)
}

/// Inference settings of a preset (`quick`, the settings of `cargo xtask nfmp-infer`, or `official`).
fn infer_config(preset: &str) -> PyResult<nfmp::InferConfig> {
    match preset {
        "quick" => Ok(experiments::nfmp::quick_infer_config()),
        "official" => Ok(nfmp::InferConfig::official()),
        other => Err(PyValueError::new_err(format!(
            "unknown nfmp preset `{other}`; expected quick or official"
        ))),
    }
}

/// A trained NFMP model (a model folder written by `cargo xtask train nfmp` or [`train_nfmp`]).
#[pyclass(name = "NfmpModel", module = "nf_robotics", frozen)]
pub(crate) struct NfmpModel {
    model: nfmp::NfmpModel,
    path: PathBuf,
}

#[pymethods]
impl NfmpModel {
    /// Loads a model folder (or the older single-file checkpoint); errors name it.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let model = py
            .detach(|| nfmp::NfmpModel::load(&path, &candle_core::Device::Cpu))
            .py()?;
        Ok(NfmpModel { model, path })
    }

    /// Number of joints of the trajectories.
    #[getter]
    fn n_joints(&self) -> usize {
        self.model.config().dof
    }

    /// `(height, width)` of the scene images the model was trained on.
    #[getter]
    fn image_shape(&self) -> (usize, usize) {
        let c = self.model.config();
        (c.height, c.width)
    }

    /// Time steps of the training trajectories.
    #[getter]
    fn steps(&self) -> usize {
        self.model.config().steps
    }

    /// The trajectory for a new scene: `(steps, n_joints)` `float64` joint values (rad).
    ///
    /// `image`: `(height, width, 3)` `uint8` RGB of the model's size. `steps` output time steps
    /// (0: the training resolution), `preset` the inference settings (`quick` or `official`),
    /// `seed` the random pixel subsets. With `return_weights=True` returns
    /// `(trajectory, weights)`, the convex weights (`float32`, sum 1) over the training
    /// demonstrations. The GIL is released during the fit.
    #[pyo3(signature = (image, *, steps = 0, preset = "quick", seed = 0, return_weights = false))]
    fn infer<'py>(
        &self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        steps: usize,
        preset: &str,
        seed: u64,
        return_weights: bool,
    ) -> PyResult<Py<PyAny>> {
        let scene = scene_image(image)?;
        let mut cfg = infer_config(preset)?;
        cfg.out_steps = steps;
        let r = py
            .detach(|| {
                nfmp::infer(
                    &self.model,
                    &scene,
                    &cfg,
                    &mut ChaCha8Rng::seed_from_u64(seed),
                )
            })
            .py()?;
        let tr = &r.trajectory;
        let q: Bound<'py, PyArray2<f64>> =
            arrays::matrix_out(py, tr.steps(), tr.dof(), tr.q().to_vec())?;
        if return_weights {
            let w = arrays::vec_out(py, r.weights);
            Ok((q, w).into_pyobject(py)?.into_any().unbind())
        } else {
            Ok(q.into_any().unbind())
        }
    }

    fn __repr__(&self) -> String {
        let c = self.model.config();
        format!(
            "NfmpModel(n_joints={}, image_shape=({}, {}), steps={}, path={:?})",
            c.dof,
            c.height,
            c.width,
            c.steps,
            self.path.display().to_string()
        )
    }
}

/// A `(h, w, 3)` `uint8` array as a scene image.
fn scene_image(image: &Bound<'_, PyAny>) -> PyResult<nfmp::SceneImage> {
    let (shape, rgb) = arrays::u8_array(image, "image")?;
    if shape.len() != 3 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "`image` must have shape (height, width, 3) (RGB), got {shape:?}"
        )));
    }
    nfmp::SceneImage::new(shape[1], shape[0], rgb).py()
}

/// Trains an NFMP model on the demonstrations in `data_dir` and writes the model folder `out`,
/// as `cargo xtask train nfmp [--quick]` does.
///
/// `data_dir` holds one sub-folder per demonstration (`scene.png`, `trajectory.csv`; see the
/// nfmp crate's README). `preset`: `quick` or `official`; `config` a TOML file whose keys
/// (`[train]`, `[train.loss]`, `[train.validation]`, as in the nfmp crate's
/// `presets/official.toml`) replace the preset's; `epochs` overrides both. The
/// folder `out` is locked for the run (`<out>.lock`); a model there of the same configuration
/// and seed is kept (nothing is trained), anything else is refused unless `restart=True`,
/// which moves it aside to `<out>.old-<UTC time>` (never deleted). `progress(dict)` is called
/// after every epoch (`epoch`, `epochs`, `loss`, `scene`, `motion`, `deformation`, `code`)
/// and validation (`epoch`, `epochs`, `validation_deg`). Ctrl-C, or an exception raised by
/// `progress`, stops the run at the end of that epoch and is raised here; the unfinished model
/// is not written and `out` is left as it was. Returns a dict: `best_epoch`,
/// `best_validation_deg`, `seconds`, `epochs` (`0` when the model was already there).
#[pyfunction]
#[pyo3(signature = (data_dir, out, preset = "quick", *, config = None, epochs = None, seed = 0, restart = false, progress = None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn train_nfmp<'py>(
    py: Python<'py>,
    data_dir: PathBuf,
    out: PathBuf,
    preset: &str,
    config: Option<PathBuf>,
    epochs: Option<usize>,
    seed: u64,
    restart: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = train_config(preset, config.as_deref(), epochs)?;
    let mut inputs = vec![data_dir.as_path()];
    inputs.extend(config.as_deref());
    nf_io::check_outputs(&inputs, &[nf_io::Output::Folder(&out)]).py()?;
    let demos = py.detach(|| nfmp::read_demos(&data_dir)).py()?;
    let lock = if restart {
        nf_io::lock_folder_breaking_stale(&out, "nf_robotics.train_nfmp")
    } else {
        nf_io::lock_folder(&out, "nf_robotics.train_nfmp")
    }
    .py()?;
    let dev = candle_core::Device::Cpu;
    let start = py
        .detach(|| nfmp::open_for_training(&out, &cfg, seed, restart, &dev))
        .map_err(|e| match e {
            nfmp::Error::ModelInTheWay { .. } => crate::errors::NfRoboticsError::new_err(format!(
                "{} (pass restart=True to move the old folder aside and start afresh)",
                crate::errors::message(&e)
            )),
            e => crate::errors::to_py(e),
        })?;
    let report = PyDict::new(py);
    if let nfmp::NfmpStart::Finished(_) = start {
        report.set_item("best_epoch", py.None())?;
        report.set_item("best_validation_deg", py.None())?;
        report.set_item("seconds", 0.0)?;
        report.set_item("epochs", 0)?;
        drop(lock);
        return Ok(report);
    }
    let total = cfg.epochs;
    let mut reporter = Reporter::new(progress);
    let trained = py
        .detach(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let trained = nfmp::train_until(&demos, &cfg, &mut rng, &dev, &mut |p| match p {
                nfmp::Progress::Epoch(l) => reporter.report(|d| {
                    d.set_item("epoch", l.epoch)?;
                    d.set_item("epochs", total)?;
                    d.set_item("loss", l.total)?;
                    d.set_item("scene", l.scene)?;
                    d.set_item("motion", l.motion)?;
                    d.set_item("deformation", l.deformation)?;
                    d.set_item("code", l.code)
                }),
                nfmp::Progress::Validation(epoch, err) => reporter.report(|d| {
                    d.set_item("epoch", epoch)?;
                    d.set_item("epochs", total)?;
                    d.set_item("validation_deg", err)
                }),
            })?;
            match trained {
                Some((mut model, report)) => {
                    model.set_training(nfmp::TrainingRecord {
                        config: cfg.clone(),
                        seed,
                    });
                    model.save(&out)?;
                    Ok::<_, nfmp::Error>(Some(report))
                }
                None => Ok(None),
            }
        })
        .py()?;
    drop(lock);
    if let Some(e) = reporter.into_error() {
        return Err(e);
    }
    let r = trained
        .ok_or_else(|| PyValueError::new_err("training stopped early without a Python error"))?;
    report.set_item("best_epoch", r.best_epoch)?;
    report.set_item("best_validation_deg", r.best_validation_deg)?;
    report.set_item("seconds", r.seconds)?;
    report.set_item("epochs", r.epochs.len())?;
    Ok(report)
}
