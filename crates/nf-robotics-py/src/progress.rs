//! Progress callbacks and Ctrl-C during long calls that run with the GIL released.
//!
//! A training loop in a library crate calls back once per epoch; [`Reporter::report`] takes the
//! GIL for that moment, calls the user's `progress(dict)` (if any) and then
//! `Python::check_signals`, so a Ctrl-C (or an exception raised by the callback) stops the run at
//! the end of the epoch it arrives in. The Python exception is kept and raised once the library
//! call has returned.

use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The user's callback and the first Python error raised during the run.
pub(crate) struct Reporter {
    callback: Option<Py<PyAny>>,
    error: Option<PyErr>,
}

impl Reporter {
    pub(crate) fn new(callback: Option<Py<PyAny>>) -> Self {
        Reporter {
            callback,
            error: None,
        }
    }

    /// Calls the callback with a dict filled by `fill`, then checks for signals; returns whether
    /// the run should go on. Called without the GIL.
    pub(crate) fn report(&mut self, fill: impl FnOnce(&Bound<'_, PyDict>) -> PyResult<()>) -> bool {
        if self.error.is_some() {
            return false;
        }
        let result = Python::attach(|py| -> PyResult<()> {
            if let Some(cb) = &self.callback {
                let d = PyDict::new(py);
                fill(&d)?;
                cb.call1(py, (d,))?;
            }
            py.check_signals()
        });
        match result {
            Ok(()) => true,
            Err(e) => {
                self.error = Some(e);
                false
            }
        }
    }

    /// The Python error that stopped the run, if one did.
    pub(crate) fn into_error(self) -> Option<PyErr> {
        self.error
    }
}
