//! Meshes and clouds (`sdf-data`): exact signed distance, the virtual depth camera's partial
//! view, point-cloud files.

use std::ffi::CString;
use std::path::PathBuf;

use nalgebra::{Point3, Vector3};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyTypeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{DepthCamera, DepthNoise, Intrinsics, MeshSdf, Scene, TriangleMesh, WatertightMesh};

use crate::arrays;
use crate::errors::PyResultExt;

/// A mesh argument: a path (`str` or `os.PathLike`, any format `sdf_data::read_mesh` reads) or a
/// `(vertices (n, 3), faces (m, 3))` pair.
pub(crate) fn mesh_arg(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<TriangleMesh> {
    if let Ok(t) = obj.cast::<PyTuple>() {
        if t.len() != 2 {
            return Err(PyValueError::new_err(format!(
                "`{what}` as a tuple must be (vertices, faces), got {} items",
                t.len()
            )));
        }
        let vertices = arrays::points3(&t.get_item(0)?, &format!("{what} vertices"))?;
        let faces = arrays::faces(&t.get_item(1)?, &format!("{what} faces"))?;
        return TriangleMesh::new(vertices, faces).py();
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "`{what}` must be a mesh file path or a (vertices, faces) tuple"
        ))
    })?;
    let py = obj.py();
    py.detach(|| sdf_data::read_mesh(&path)).py()
}

fn warn(py: Python<'_>, text: String) -> PyResult<()> {
    let c = CString::new(text.replace('\0', " "))
        .unwrap_or_else(|_| unreachable!("NUL bytes were replaced"));
    PyErr::warn(py, py.get_type::<PyUserWarning>().as_any(), &c, 1)
}

/// Signed distance (m, negative inside) from each point to a mesh.
///
/// `mesh` is a file path (OBJ, PLY, STL, OFF …) or a `(vertices, faces)` pair of arrays.
/// A watertight mesh gets exact pseudo-normal signs (faces oriented inward are flipped, with a
/// warning); any other mesh, or `winding_number=True`, gets signs from the generalised winding
/// number (a warning says why). `points`: `(n, 3)`; returns `(n,)` `float64`.
#[pyfunction]
#[pyo3(signature = (mesh, points, *, winding_number = false))]
pub(crate) fn signed_distance<'py>(
    py: Python<'py>,
    mesh: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    winding_number: bool,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let mesh = mesh_arg(mesh, "mesh")?;
    let points = arrays::points3(points, "points")?;
    let (sdf, note) = match WatertightMesh::new_outward(mesh.clone()) {
        Ok((w, flipped)) => {
            let note = flipped.then(|| {
                "mesh faces are oriented inward (negative enclosed volume): flipped them, so inside is negative".to_string()
            });
            if winding_number {
                (MeshSdf::with_winding_number(&mesh).py()?, note)
            } else {
                (MeshSdf::new(&w), note)
            }
        }
        Err(e) => (
            MeshSdf::with_winding_number(&mesh).py()?,
            Some(format!(
                "mesh is not watertight ({}): signs from the generalised winding number",
                crate::errors::message(&e)
            )),
        ),
    };
    if let Some(text) = note {
        warn(py, text)?;
    }
    let d = py.detach(|| sdf.signed_distances(&points));
    Ok(arrays::vec_out(py, d))
}

/// The partial point cloud (world frame, m) a pinhole depth camera sees of `meshes`.
///
/// `meshes`: one mesh (path or `(vertices, faces)`) or a list of them, in the world frame.
/// The camera sits at `eye` looking at `target`, the image's up as close to `up` as possible,
/// vertical field of view `fov_deg`, `width`×`height` pixels. `noise_sigma` (m) is Gaussian
/// depth noise and `dropout` the probability that a pixel returns nothing, both drawn from a
/// generator seeded with `seed`. Returns `(n, 3)` `float64`, or with `return_mesh_index=True`
/// also the `(n,)` `uint32` index of the mesh each point lies on.
#[pyfunction]
#[pyo3(signature = (meshes, eye, target, *, up = None, fov_deg = 45.0, width = 640, height = 480, noise_sigma = 0.0, dropout = 0.0, seed = 0, return_mesh_index = false))]
pub(crate) fn render_partial_view<'py>(
    py: Python<'py>,
    meshes: &Bound<'py, PyAny>,
    eye: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
    up: Option<&Bound<'py, PyAny>>,
    fov_deg: f64,
    width: u32,
    height: u32,
    noise_sigma: f64,
    dropout: f64,
    seed: u64,
    return_mesh_index: bool,
) -> PyResult<Py<PyAny>> {
    let list: Vec<TriangleMesh> = if let Ok(l) = meshes.cast::<PyList>() {
        l.iter()
            .enumerate()
            .map(|(i, m)| mesh_arg(&m, &format!("meshes[{i}]")))
            .collect::<PyResult<_>>()?
    } else {
        vec![mesh_arg(meshes, "meshes")?]
    };
    let eye = Point3::from(arrays::vec3(eye, "eye")?);
    let target = Point3::from(arrays::vec3(target, "target")?);
    let up = match up {
        Some(u) => Vector3::from(arrays::vec3(u, "up")?),
        None => Vector3::z(),
    };
    if !(fov_deg > 0.0 && fov_deg < 180.0) {
        return Err(PyValueError::new_err(format!(
            "`fov_deg` must be in (0, 180) degrees, got {fov_deg}"
        )));
    }
    let intrinsics = Intrinsics::from_fov_y(fov_deg.to_radians(), width, height).py()?;
    let camera = DepthCamera::look_at(eye, target, up, intrinsics).py()?;
    let noise = DepthNoise {
        sigma: noise_sigma,
        dropout,
    };
    let view = py
        .detach(|| {
            let scene = Scene::new(&list)?;
            scene.partial_view(&camera, &noise, &mut ChaCha8Rng::seed_from_u64(seed))
        })
        .py()?;
    let points = arrays::points_out(py, &view.points);
    if return_mesh_index {
        let index = arrays::vec_out(py, view.mesh_index);
        Ok((points, index).into_pyobject(py)?.into_any().unbind())
    } else {
        Ok(points.into_any().unbind())
    }
}

/// Reads a point cloud file (PLY, PCD, XYZ, NPY …, by extension) as `(n, 3)` `float64`.
///
/// A non-finite coordinate is an error naming the file, unless `drop_non_finite=True`, which
/// drops those points (with a warning saying how many).
#[pyfunction]
#[pyo3(signature = (path, *, drop_non_finite = false))]
pub(crate) fn load_point_cloud<'py>(
    py: Python<'py>,
    path: PathBuf,
    drop_non_finite: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let cloud = if drop_non_finite {
        let (cloud, dropped) = py
            .detach(|| sdf_data::read_cloud_dropping_non_finite(&path))
            .py()?;
        if dropped > 0 {
            warn(
                py,
                format!(
                    "dropped {dropped} non-finite points of `{}`",
                    path.display()
                ),
            )?;
        }
        cloud
    } else {
        py.detach(|| sdf_data::read_cloud(&path)).py()?
    };
    Ok(arrays::points_out(py, &cloud.points))
}

/// Reads a mesh file (OBJ, PLY, STL, OFF …, by extension) as `(vertices (v, 3) float64,
/// faces (f, 3) uint32)`, in the file's units.
#[pyfunction]
pub(crate) fn load_mesh<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<u32>>)> {
    let mesh = py.detach(|| sdf_data::read_mesh(&path)).py()?;
    let faces: Vec<u32> = mesh.faces.iter().flatten().copied().collect();
    Ok((
        arrays::points_out(py, &mesh.vertices),
        arrays::matrix_out(py, mesh.faces.len(), 3, faces)?,
    ))
}
