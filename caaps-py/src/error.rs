//! Rust errors as Python exceptions, with the same messages.
//!
//! Every error of the Rust crates is raised as a Python exception carrying
//! its `Display` text (what is wrong, and where): I/O errors as `OSError`
//! (`FileNotFoundError` for a missing file), an interrupted run as
//! `KeyboardInterrupt`, everything else (bad shapes, bad model files, bad
//! configs, unknown environment ids) as `ValueError`.

use caaps::experiment::ExperimentError;
use caaps_cem::CemError;
use caaps_core::CoreError;
use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyValueError};

/// A `ValueError` with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// The Python exception of a core error.
pub fn core(e: CoreError) -> PyErr {
    match &e {
        CoreError::Io { source, .. } => io(source.kind(), e.to_string()),
        CoreError::Interrupted { .. } => PyKeyboardInterrupt::new_err(e.to_string()),
        _ => value_error(e.to_string()),
    }
}

/// The Python exception of a CEM error.
pub fn cem(e: CemError) -> PyErr {
    match e {
        CemError::Core(c) => core(c),
        other => value_error(other.to_string()),
    }
}

/// The Python exception of a study error.
pub fn experiment(e: ExperimentError) -> PyErr {
    match e {
        ExperimentError::Core(c) => core(c),
        ExperimentError::Cem(c) => cem(c),
        ExperimentError::Io { ref source, .. } => io(source.kind(), e.to_string()),
        other => value_error(other.to_string()),
    }
}

fn io(kind: std::io::ErrorKind, msg: String) -> PyErr {
    if kind == std::io::ErrorKind::NotFound {
        PyFileNotFoundError::new_err(msg)
    } else {
        PyOSError::new_err(msg)
    }
}
