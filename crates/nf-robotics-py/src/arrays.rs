//! numpy in and out: each argument is converted once, its shape and values checked here so that
//! a bad array is a `ValueError` naming the argument (never a panic or a silent NaN), and each
//! result is handed back as a new numpy array (`float64` for geometry).

use nalgebra::{Isometry3, Matrix4, Point3};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// `numpy.ascontiguousarray(obj, dtype=dtype)` as a dynamic-dimension array of `T`.
fn contiguous<'py, T: numpy::Element>(
    obj: &Bound<'py, PyAny>,
    dtype: &str,
    what: &str,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let a = np
        .call_method1("ascontiguousarray", (obj, dtype))
        .map_err(|e| {
            PyTypeError::new_err(format!(
                "`{what}` cannot be read as a {dtype} array: {}",
                e.value(py)
            ))
        })?;
    a.cast_into::<PyArrayDyn<T>>()
        .map_err(|e| PyTypeError::new_err(format!("`{what}`: {e}")))
}

/// An `f64` array with its shape, checked finite; `what` names the argument in errors.
pub(crate) fn f64_array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let a = contiguous::<f64>(obj, "float64", what)?;
    let ro = a.readonly();
    let shape = ro.shape().to_vec();
    let values = ro.as_slice()?.to_vec();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "`{what}` has a non-finite value ({}) at flat index {i}",
            values[i]
        )));
    }
    Ok((shape, values))
}

fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    if parts.len() == 1 {
        format!("({},)", parts[0])
    } else {
        format!("({})", parts.join(", "))
    }
}

/// Points of shape `(n, 3)`, finite.
pub(crate) fn points3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Point3<f64>>> {
    let (shape, v) = f64_array(obj, what)?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "`{what}` must have shape (n, 3), got {}",
            shape_text(&shape)
        )));
    }
    Ok(v.chunks_exact(3)
        .map(|p| Point3::new(p[0], p[1], p[2]))
        .collect())
}

/// A 3-vector (a sequence or array of three finite numbers).
pub(crate) fn vec3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; 3]> {
    let (shape, v) = f64_array(obj, what)?;
    if shape != [3] {
        return Err(PyValueError::new_err(format!(
            "`{what}` must be three numbers (shape (3,)), got shape {}",
            shape_text(&shape)
        )));
    }
    Ok([v[0], v[1], v[2]])
}

/// A `uint8` array (any other dtype is a `TypeError`: no silent rescaling) with its shape.
pub(crate) fn u8_array(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<usize>, Vec<u8>)> {
    let np = obj.py().import("numpy")?;
    let raw = np.call_method1("asarray", (obj,))?;
    let dtype: String = raw.getattr("dtype")?.str()?.extract()?;
    if dtype != "uint8" {
        return Err(PyTypeError::new_err(format!(
            "`{what}` must be a uint8 array, got dtype {dtype}"
        )));
    }
    let a = contiguous::<u8>(&raw, "uint8", what)?;
    let ro = a.readonly();
    Ok((ro.shape().to_vec(), ro.as_slice()?.to_vec()))
}

/// Triangles of shape `(m, 3)`: integer indices in `0..u32::MAX`.
pub(crate) fn faces(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<[u32; 3]>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let raw = np.call_method1("asarray", (obj,))?;
    let kind: String = raw.getattr("dtype")?.getattr("kind")?.extract()?;
    if kind != "i" && kind != "u" {
        return Err(PyTypeError::new_err(format!(
            "`{what}` must hold integer vertex indices, got dtype kind `{kind}`"
        )));
    }
    let a = contiguous::<i64>(&raw, "int64", what)?;
    let ro = a.readonly();
    let shape = ro.shape().to_vec();
    if shape.len() != 2 || shape[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "`{what}` must have shape (m, 3), got {}",
            shape_text(&shape)
        )));
    }
    let v = ro.as_slice()?;
    if let Some(i) = v.iter().position(|&x| x < 0 || x >= i64::from(u32::MAX)) {
        return Err(PyValueError::new_err(format!(
            "`{what}` has the index {} at flat position {i}, outside 0..{}",
            v[i],
            u32::MAX
        )));
    }
    Ok(v.chunks_exact(3)
        .map(|f| [f[0] as u32, f[1] as u32, f[2] as u32])
        .collect())
}

/// A rigid pose from a `(4, 4)` homogeneous matrix (validated by `lie::se3::from_matrix`).
pub(crate) fn pose4(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Isometry3<f64>> {
    let (shape, v) = f64_array(obj, what)?;
    if shape != [4, 4] {
        return Err(PyValueError::new_err(format!(
            "`{what}` must be a (4, 4) homogeneous matrix, got shape {}",
            shape_text(&shape)
        )));
    }
    pose_from_flat(&v, what)
}

/// Rigid poses from a `(k, 4, 4)` array.
pub(crate) fn poses4(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<Isometry3<f64>>> {
    let (shape, v) = f64_array(obj, what)?;
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(PyValueError::new_err(format!(
            "`{what}` must have shape (k, 4, 4), got {}",
            shape_text(&shape)
        )));
    }
    v.chunks_exact(16)
        .enumerate()
        .map(|(i, m)| pose_from_flat(m, &format!("{what}[{i}]")))
        .collect()
}

fn pose_from_flat(v: &[f64], what: &str) -> PyResult<Isometry3<f64>> {
    let m = Matrix4::from_row_slice(v);
    lie::se3::from_matrix(&m)
        .map_err(|e| PyValueError::new_err(format!("`{what}` is not a rigid pose: {e}")))
}

/// `(n, 3)` `float64` array of points.
pub(crate) fn points_out<'py>(
    py: Python<'py>,
    points: &[Point3<f64>],
) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = points.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    Array2::from_shape_vec((points.len(), 3), flat)
        .unwrap_or_else(|_| unreachable!("three values per point"))
        .into_pyarray(py)
}

/// `(n,)` array.
pub(crate) fn vec_out<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
) -> Bound<'py, PyArray1<T>> {
    Array1::from_vec(v).into_pyarray(py)
}

/// `(rows, cols)` array from row-major values.
pub(crate) fn matrix_out<'py, T: numpy::Element>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    v: Vec<T>,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    Ok(Array2::from_shape_vec((rows, cols), v)
        .map_err(|e| PyValueError::new_err(format!("result of {rows}x{cols}: {e}")))?
        .into_pyarray(py))
}

/// The homogeneous `(4, 4)` matrix of a pose.
pub(crate) fn pose_out<'py>(
    py: Python<'py>,
    a_from_b: &Isometry3<f64>,
) -> Bound<'py, PyArray2<f64>> {
    let m = a_from_b.to_homogeneous();
    let v: Vec<f64> = (0..16).map(|k| m[(k / 4, k % 4)]).collect();
    Array2::from_shape_vec((4, 4), v)
        .unwrap_or_else(|_| unreachable!("sixteen values"))
        .into_pyarray(py)
}

/// `(k, 4, 4)` homogeneous matrices of poses.
pub(crate) fn poses_out<'py>(
    py: Python<'py>,
    poses: &[Isometry3<f64>],
) -> Bound<'py, PyArray3<f64>> {
    let v: Vec<f64> = poses
        .iter()
        .flat_map(|p| {
            let m = p.to_homogeneous();
            (0..16).map(move |k| m[(k / 4, k % 4)])
        })
        .collect();
    Array3::from_shape_vec((poses.len(), 4, 4), v)
        .unwrap_or_else(|_| unreachable!("sixteen values per pose"))
        .into_pyarray(py)
}
