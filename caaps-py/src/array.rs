//! Observations in from numpy, checked: shape and finiteness, with errors
//! that name what is wrong.

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::value_error;

/// `obj` as a float64 numpy array: the array itself when it already is
/// one, else `numpy.asarray(obj, dtype="float64")`.
fn as_f64<'py>(obj: &Bound<'py, PyAny>, what: &str) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(a.clone());
    }
    let np = obj.py().import("numpy")?;
    let a = np
        .call_method1("asarray", (obj, "float64"))
        .map_err(|e| value_error(format!("{what}: not an array of numbers ({e})")))?;
    a.cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| value_error(format!("{what}: not an array of numbers")))
}

/// Python's spelling of a shape: `(3,)`, `(2, 3)`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The elements of `a`, row-major.
fn elements(a: &Bound<'_, PyArrayDyn<f64>>, into: &mut Vec<f64>) -> PyResult<()> {
    let ro = a.readonly();
    into.clear();
    match ro.as_slice() {
        Ok(s) => into.extend_from_slice(s),
        Err(_) => into.extend(ro.as_array().iter().copied()),
    }
    Ok(())
}

/// One observation of length `d` into `into`: a 1-d array (or anything
/// numpy reads as one) of finite numbers.
///
/// # Errors
///
/// `ValueError` naming `what`: not numbers, another shape, a NaN or an
/// infinity (with its index).
pub fn row(obj: &Bound<'_, PyAny>, d: usize, what: &str, into: &mut Vec<f64>) -> PyResult<()> {
    let a = as_f64(obj, what)?;
    let shape = a.shape();
    if shape != [d] {
        return Err(value_error(format!(
            "{what} must have shape ({d},), got {}",
            shape_str(shape)
        )));
    }
    elements(&a, into)?;
    if let Some((i, x)) = into.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(value_error(format!(
            "{what}[{i}] is {x}: observations must be finite"
        )));
    }
    Ok(())
}

/// The numbers of a 1-d array (or anything numpy reads as one), unchecked
/// otherwise: actions, whose length and values the environment checks.
///
/// # Errors
///
/// `ValueError` naming `what`: not numbers, or not 1-d.
pub fn values(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    let a = as_f64(obj, what)?;
    if a.shape().len() > 1 {
        return Err(value_error(format!(
            "{what} must be 1-d, got shape {}",
            shape_str(a.shape())
        )));
    }
    let mut v = Vec::new();
    elements(&a, &mut v)?;
    Ok(v)
}

/// A batch of observations `(n, d)` into `into`; returns `n`.
///
/// # Errors
///
/// `ValueError` naming `what`: not numbers, not 2-d, rows not `d` long, a
/// NaN or an infinity (with its row and column).
pub fn rows(obj: &Bound<'_, PyAny>, d: usize, what: &str, into: &mut Vec<f64>) -> PyResult<usize> {
    let a = as_f64(obj, what)?;
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != d {
        return Err(value_error(format!(
            "{what} must have shape (n, {d}), got {}",
            shape_str(shape)
        )));
    }
    let n = shape[0];
    elements(&a, into)?;
    if let Some((i, x)) = into.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(value_error(format!(
            "{what}[{}, {}] is {x}: observations must be finite",
            i / d.max(1),
            i % d.max(1)
        )));
    }
    Ok(n)
}
