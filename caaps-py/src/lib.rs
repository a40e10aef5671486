//! # caaps-py
//!
//! The native module `caaps._caaps` of the Python package `caaps`: the
//! caaps policies, selectors and meta-policies on numpy arrays, the
//! project's environments, CEM selector training (on a caaps environment
//! id, all in Rust with the GIL released, or on Python `gymnasium.Env`s,
//! one per worker), and the study of the `caaps` command. The Python
//! package around it (`python/caaps/`) adds the Gymnasium classes and
//! registration, `train_selector`'s keyword handling, and the exporters
//! from Stable-Baselines3 and PyTorch.
//!
//! Every error of the Rust crates reaches Python as an exception with the
//! same message ([`error`]).

pub mod array;
pub mod env;
pub mod error;
pub mod meta;
pub mod models;
pub mod pyenv;
pub mod study;
pub mod train;

use pyo3::prelude::*;

/// The native part of the `caaps` package.
#[pymodule]
fn _caaps(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<models::Policy>()?;
    m.add_class::<models::Selector>()?;
    m.add_class::<meta::MetaPolicy>()?;
    m.add_class::<env::RustEnv>()?;
    m.add_function(wrap_pyfunction!(models::load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(models::load_selector, m)?)?;
    m.add_function(wrap_pyfunction!(env::env_ids, m)?)?;
    m.add_function(wrap_pyfunction!(train::train_selector_cem, m)?)?;
    m.add_function(wrap_pyfunction!(train::study_selector_seed, m)?)?;
    m.add_function(wrap_pyfunction!(train::default_workers, m)?)?;
    m.add_function(wrap_pyfunction!(study::run_study, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
