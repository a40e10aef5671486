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

/// The message of `e` with its causes, `: `-separated (what the `caaps`
/// command prints).
pub fn chain(e: &dyn std::error::Error) -> String {
    let mut msg = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let m = c.to_string();
        if !msg.contains(&m) {
            msg.push_str(": ");
            msg.push_str(&m);
        }
        cause = c.source();
    }
    msg
}

/// A `ValueError` with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// The Python exception of a core error.
pub fn core(e: CoreError) -> PyErr {
    match &e {
        CoreError::Io { source, .. } => io(source.kind(), chain(&e)),
        CoreError::Interrupted { .. } => PyKeyboardInterrupt::new_err(chain(&e)),
        _ => value_error(chain(&e)),
    }
}

/// The Python exception of a CEM error.
pub fn cem(e: CemError) -> PyErr {
    match e {
        CemError::Core(c) => core(c),
        other => value_error(chain(&other)),
    }
}

/// The Python exception of a study error.
pub fn experiment(e: ExperimentError) -> PyErr {
    match e {
        ExperimentError::Core(c) => core(c),
        ExperimentError::Cem(c) => cem(c),
        ExperimentError::Io { ref source, .. } => io(source.kind(), chain(&e)),
        other => value_error(chain(&other)),
    }
}

fn io(kind: std::io::ErrorKind, msg: String) -> PyErr {
    if kind == std::io::ErrorKind::NotFound {
        PyFileNotFoundError::new_err(msg)
    } else {
        PyOSError::new_err(msg)
    }
}
