//! Library errors as Python exceptions: the message is the crate's own (its `Display`, then
//! each `source` that adds something), never rewritten.
//!
//! A failure to open or read a file becomes the matching `OSError` subclass
//! (`FileNotFoundError`, `PermissionError`, …, through pyo3's conversion of the underlying
//! `std::io::Error`'s kind) with the crate's message; every other library error is an
//! [`NfRoboticsError`], a subclass of `ValueError` (it is about the data the caller gave).
//! Bad arguments caught in this crate (an array of the wrong shape or dtype) are plain
//! `ValueError`s or `TypeError`s.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyPermissionError, PyValueError};

create_exception!(
    nf_robotics,
    NfRoboticsError,
    PyValueError,
    "An error of the nf_robotics library crates, carrying their message (the file, field or value it is about)."
);

/// The message of `e` and of each source in its chain whose text is not already part of it.
pub(crate) fn message(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let part = s.to_string();
        if !text.contains(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        source = s.source();
    }
    text
}

/// The kind of the first `std::io::Error` in the chain of `e` (or of `sdf-data`'s own
/// not-found error, which keeps the path and drops the `io::Error`), if any.
fn io_kind(e: &(dyn std::error::Error + 'static)) -> Option<std::io::ErrorKind> {
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(c) = cur {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            return Some(io.kind());
        }
        if let Some(sdf_data::Error::NotFound { .. }) = c.downcast_ref::<sdf_data::Error>() {
            return Some(std::io::ErrorKind::NotFound);
        }
        cur = c.source();
    }
    None
}

/// Converts a library error into the Python exception described in the module docs.
pub(crate) fn to_py<E: std::error::Error + 'static>(e: E) -> PyErr {
    let text = message(&e);
    match io_kind(&e) {
        Some(std::io::ErrorKind::NotFound) => PyFileNotFoundError::new_err(text),
        Some(std::io::ErrorKind::PermissionDenied) => PyPermissionError::new_err(text),
        Some(_) => PyOSError::new_err(text),
        None => NfRoboticsError::new_err(text),
    }
}

/// `.map_err(to_py)` as a method.
pub(crate) trait PyResultExt<T> {
    /// The library result as a Python result.
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T, E: std::error::Error + 'static> PyResultExt<T> for Result<T, E> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(to_py)
    }
}
