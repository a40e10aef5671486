//! The project's environments (caaps-envs), stepped from Python.
//!
//! `RustEnv` is the native object; the Python class `caaps.CaapsEnv`
//! (a `gymnasium.Env`) wraps it with Gymnasium's spaces and signatures.

use std::sync::Mutex;

use caaps_core::{Env, Space};
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;

use crate::array;
use crate::error::{self, value_error};

/// A caaps environment (an exact port of Gymnasium's), by id.
///
/// ``RustEnv(env_id)``; `reset(seed)` and `step(action)` return float32
/// observations (Gymnasium's dtype for these tasks). The spaces are JSON
/// strings (`{"kind": "box", "low": [...], "high": [...]}` or `{"kind":
/// "discrete", "n": 2}`). Reset noise is drawn from caaps' own generator,
/// not NumPy's, so a seed gives another initial state than in Gymnasium;
/// `set_state` puts the environment in any state (Gymnasium's
/// `env.unwrapped.state`), from where the steps are Gymnasium's.
#[pyclass(module = "caaps._caaps")]
pub struct RustEnv {
    env: Mutex<Box<dyn Env>>,
    id: String,
    observation_space: String,
    action_space: String,
    discrete: bool,
    max_episode_steps: Option<usize>,
}

fn space_json(s: &Space) -> PyResult<String> {
    serde_json::to_string(s).map_err(|e| value_error(format!("space: {e}")))
}

fn obs_array<'py>(py: Python<'py>, obs: &[f64]) -> Py<PyArray1<f32>> {
    let v: Vec<f32> = obs.iter().map(|x| *x as f32).collect();
    v.into_pyarray(py).unbind()
}

impl RustEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, Box<dyn Env>> {
        self.env.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl RustEnv {
    #[new]
    fn new(env_id: &str) -> PyResult<Self> {
        let env = caaps_envs::registry().make(env_id).map_err(error::core)?;
        Ok(RustEnv {
            id: env.id().to_string(),
            observation_space: space_json(env.observation_space())?,
            action_space: space_json(env.action_space())?,
            discrete: env.action_space().is_discrete(),
            max_episode_steps: env.max_episode_steps(),
            env: Mutex::new(env),
        })
    }

    /// Starts an episode (with `seed`, re-seeds the generator first) and
    /// returns the first observation.
    #[pyo3(signature = (seed = None))]
    fn reset(&self, py: Python<'_>, seed: Option<u64>) -> Py<PyArray1<f32>> {
        let mut env = self.lock();
        obs_array(py, env.reset(seed))
    }

    /// One step: `(obs, reward, terminated, truncated)`. The action is an
    /// `int` for a discrete space, else an array (clipped to the bounds).
    ///
    /// Raises `ValueError` for an action of the wrong length, a NaN
    /// action, or a non-finite result of the dynamics.
    fn step(
        &self,
        py: Python<'_>,
        action: &Bound<'_, PyAny>,
    ) -> PyResult<(Py<PyArray1<f32>>, f64, bool, bool)> {
        let a: Vec<f64> = match (self.discrete, action.extract::<i64>()) {
            (true, Ok(i)) => vec![i as f64],
            _ => array::values(action, "action")?,
        };
        let mut env = self.lock();
        let s = env.step(&a).map_err(error::core)?;
        Ok((obs_array(py, s.obs), s.reward, s.terminated, s.truncated))
    }

    /// The current observation (float32).
    fn obs(&self, py: Python<'_>) -> Py<PyArray1<f32>> {
        obs_array(py, self.lock().obs())
    }

    /// The internal state (float64; Gymnasium's `env.unwrapped.state`).
    fn state(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.lock().state().into_pyarray(py).unbind()
    }

    /// Overwrites the internal state (recomputing the observation).
    ///
    /// Raises `ValueError` for a state of the wrong length.
    fn set_state(&self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let s = array::values(state, "state")?;
        self.lock().set_state(&s).map_err(error::core)
    }

    /// The registry id.
    #[getter]
    fn id(&self) -> String {
        self.id.clone()
    }
    /// The observation space, as JSON.
    #[getter]
    fn observation_space(&self) -> String {
        self.observation_space.clone()
    }
    /// The action space, as JSON.
    #[getter]
    fn action_space(&self) -> String {
        self.action_space.clone()
    }
    /// The time limit in steps, if any.
    #[getter]
    fn max_episode_steps(&self) -> Option<usize> {
        self.max_episode_steps
    }
    fn __repr__(&self) -> String {
        format!("RustEnv({:?})", self.id)
    }
}

/// The ids of the environments this build can make, with their
/// descriptions: `[(id, description), ...]`.
#[pyfunction]
pub fn env_ids() -> Vec<(String, String)> {
    caaps_envs::registry()
        .specs()
        .iter()
        .filter(|s| (s.make)().is_ok())
        .map(|s| (s.id.clone(), s.description.clone()))
        .collect()
}
