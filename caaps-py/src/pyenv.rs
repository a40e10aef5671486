//! A Python `gymnasium.Env` as a caaps [`Env`], so that the Rust trainers
//! drive Python environments.
//!
//! Every call takes the GIL ([`Python::attach`]) for the duration of one
//! `reset` or `step`. A Python exception inside `step` becomes a
//! [`CoreError`] that stops the run; the exception itself is kept in the
//! shared [`Failure`] slot so that the caller re-raises it unchanged.
//! `reset` cannot fail in the [`Env`] trait: an exception there is kept in
//! the slot, and the next `step` returns it.
//!
//! Several workers step Python environments at once through an [`EnvPool`]:
//! one environment object per worker, each lent to one evaluation at a time
//! ([`EnvPool::lend`]). Between two calls the GIL is free, so one worker's
//! Rust forward passes overlap another's Python `step`.

use std::sync::{Arc, Condvar, Mutex};

use caaps_core::env::check_finite;
use caaps_core::{CoreError, Env, Space, Step};
use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// The first Python exception a run's environments raised.
pub type Failure = Arc<Mutex<Option<PyErr>>>;

/// A Python environment object, stepped through its `reset` and `step`.
pub struct PyEnv {
    obj: Py<PyAny>,
    id: String,
    observation_space: Space,
    action_space: Space,
    action_dtype: Option<Py<PyAny>>,
    max_episode_steps: Option<usize>,
    obs: Vec<f64>,
    steps: usize,
    failure: Failure,
}

fn flat_f64(x: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let np = x.py().import("numpy")?;
    let a = np
        .call_method1("asarray", (x, "float64"))?
        .call_method0("ravel")?;
    let a = a.cast_into::<numpy::PyArray1<f64>>()?;
    let ro = a.readonly();
    Ok(ro.as_array().iter().copied().collect())
}

fn space_of(space: &Bound<'_, PyAny>, what: &str) -> PyResult<(Space, Option<Py<PyAny>>)> {
    if space.hasattr("n")? && !space.hasattr("low")? {
        let start: i64 = match space.getattr("start") {
            Ok(s) => s.extract().unwrap_or(0),
            Err(_) => 0,
        };
        if start != 0 {
            return Err(crate::error::value_error(format!(
                "{what}: a Discrete space starting at {start} is not supported (caaps' discrete actions are 0..n)"
            )));
        }
        let n: usize = space.getattr("n")?.extract()?;
        return Ok((Space::Discrete { n }, None));
    }
    if space.hasattr("low")? && space.hasattr("high")? {
        let low = flat_f64(&space.getattr("low")?)?;
        let high = flat_f64(&space.getattr("high")?)?;
        let dtype = space.getattr("dtype")?.unbind();
        return Ok((Space::Box { low, high }, Some(dtype)));
    }
    Err(crate::error::value_error(format!(
        "{what}: only Box and Discrete spaces are supported, got {}",
        space.repr()?
    )))
}

impl PyEnv {
    /// Wraps `obj` (a `gymnasium.Env`): reads its spaces and time limit.
    ///
    /// # Errors
    ///
    /// `ValueError` for an observation space that is not a Box, or an
    /// action space that is neither a Box nor a Discrete space from 0.
    pub fn new(obj: &Bound<'_, PyAny>, failure: Failure) -> PyResult<Self> {
        let (observation_space, _) =
            space_of(&obj.getattr("observation_space")?, "observation_space")?;
        if observation_space.is_discrete() {
            return Err(crate::error::value_error(
                "observation_space: a Discrete observation space is not supported (the selector reads a vector)",
            ));
        }
        let (action_space, action_dtype) = space_of(&obj.getattr("action_space")?, "action_space")?;
        let spec = obj.getattr("spec").ok().filter(|s| !s.is_none());
        let (id, max_episode_steps) = match spec {
            Some(s) => (
                s.getattr("id")?.extract::<String>()?,
                s.getattr("max_episode_steps")?.extract::<Option<usize>>()?,
            ),
            None => (obj.get_type().name()?.to_string(), None),
        };
        let d = observation_space.flat_dim();
        Ok(PyEnv {
            obj: obj.clone().unbind(),
            id,
            observation_space,
            action_space,
            action_dtype,
            max_episode_steps,
            obs: vec![0.0; d],
            steps: 0,
            failure,
        })
    }

    /// Keeps the first exception and returns the core error that stops the
    /// run.
    fn fail(&self, during: &str, e: PyErr) -> CoreError {
        let msg = format!("{}.{during} raised {e}", self.id);
        let mut slot = self.failure.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(e);
        }
        CoreError::External(msg.into())
    }

    /// The Python object it steps.
    pub fn object(&self) -> &Py<PyAny> {
        &self.obj
    }

    fn pending(&self) -> bool {
        self.failure.lock().map(|s| s.is_some()).unwrap_or(true)
    }

    fn reset_py(&mut self, seed: Option<u64>) -> PyResult<()> {
        Python::attach(|py| {
            let kw = PyDict::new(py);
            kw.set_item("seed", seed)?;
            let out = self.obj.bind(py).call_method("reset", (), Some(&kw))?;
            let out = out.cast_into::<PyTuple>()?;
            let o = flat_f64(&out.get_item(0)?)?;
            if o.len() != self.obs.len() {
                return Err(crate::error::value_error(format!(
                    "reset returned an observation of {} values, the observation space has {}",
                    o.len(),
                    self.obs.len()
                )));
            }
            self.obs = o;
            Ok(())
        })
    }

    fn step_py(&mut self, action: &[f64]) -> PyResult<(f64, bool, bool)> {
        Python::attach(|py| {
            let a: Bound<'_, PyAny> = match (&self.action_space, &self.action_dtype) {
                (Space::Discrete { .. }, _) => (action[0] as i64).into_pyobject(py)?.into_any(),
                (_, Some(dt)) => action
                    .to_vec()
                    .into_pyarray(py)
                    .call_method1("astype", (dt.bind(py),))?,
                (_, None) => action.to_vec().into_pyarray(py).into_any(),
            };
            let out = self.obj.bind(py).call_method1("step", (a,))?;
            let out = out.cast_into::<PyTuple>()?;
            if out.len() != 5 {
                return Err(crate::error::value_error(format!(
                    "step returned {} values; Gymnasium's API returns 5 (obs, reward, terminated, truncated, info)",
                    out.len()
                )));
            }
            let o = flat_f64(&out.get_item(0)?)?;
            if o.len() != self.obs.len() {
                return Err(crate::error::value_error(format!(
                    "step returned an observation of {} values, the observation space has {}",
                    o.len(),
                    self.obs.len()
                )));
            }
            self.obs = o;
            Ok((
                out.get_item(1)?.extract::<f64>()?,
                out.get_item(2)?.is_truthy()?,
                out.get_item(3)?.is_truthy()?,
            ))
        })
    }
}

impl Env for PyEnv {
    fn id(&self) -> &str {
        &self.id
    }
    fn observation_space(&self) -> &Space {
        &self.observation_space
    }
    fn action_space(&self) -> &Space {
        &self.action_space
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.max_episode_steps
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        self.steps = 0;
        if let Err(e) = self.reset_py(seed) {
            let _ = self.fail("reset", e);
            self.obs.iter_mut().for_each(|x| *x = f64::NAN);
        }
        &self.obs
    }
    fn step(&mut self, action: &[f64]) -> caaps_core::Result<Step<'_>> {
        if self.pending() {
            return Err(CoreError::External(
                format!("{}: an earlier call raised (see the exception)", self.id).into(),
            ));
        }
        self.action_space.check_action(action)?;
        let (reward, terminated, truncated) =
            self.step_py(action).map_err(|e| self.fail("step", e))?;
        self.steps += 1;
        check_finite(&self.id, &self.obs, reward, self.steps)?;
        Ok(Step {
            obs: &self.obs,
            reward,
            terminated,
            truncated,
        })
    }
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }
    fn set_state(&mut self, _state: &[f64]) -> caaps_core::Result<()> {
        Err(CoreError::External(
            format!("{}: a Python environment's state cannot be set", self.id).into(),
        ))
    }
    fn obs(&self) -> &[f64] {
        &self.obs
    }
}

/// The Python environments of a run, one per worker: an evaluation borrows
/// one for its episodes ([`EnvPool::lend`]) and gives it back when done.
/// As every episode starts with `reset(seed=...)` with its own seed, which
/// environment runs it does not change its numbers.
pub struct EnvPool {
    free: Mutex<Vec<PyEnv>>,
    returned: Condvar,
}

impl EnvPool {
    /// A pool of `envs`.
    pub fn new(envs: Vec<PyEnv>) -> Arc<Self> {
        Arc::new(EnvPool {
            free: Mutex::new(envs),
            returned: Condvar::new(),
        })
    }

    /// Lends a free environment, waiting for one if every environment is
    /// lent (with no more evaluations at once than environments, as the
    /// run's evaluator guarantees, it never waits). Call it without the
    /// GIL: the environments are given back by threads that need it.
    pub fn lend(self: &Arc<Self>) -> Lent {
        let mut free = self.free.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some(env) = free.pop() {
                return Lent {
                    env: Some(env),
                    pool: self.clone(),
                };
            }
            free = self.returned.wait(free).unwrap_or_else(|p| p.into_inner());
        }
    }
}

/// A [`PyEnv`] lent by an [`EnvPool`], given back when dropped.
pub struct Lent {
    env: Option<PyEnv>,
    pool: Arc<EnvPool>,
}

impl Lent {
    fn env(&self) -> &PyEnv {
        self.env
            .as_ref()
            .expect("a lent environment is held until dropped")
    }
    fn env_mut(&mut self) -> &mut PyEnv {
        self.env
            .as_mut()
            .expect("a lent environment is held until dropped")
    }
}

impl Drop for Lent {
    fn drop(&mut self) {
        if let Some(env) = self.env.take() {
            self.pool
                .free
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(env);
            self.pool.returned.notify_one();
        }
    }
}

impl Env for Lent {
    fn id(&self) -> &str {
        self.env().id()
    }
    fn observation_space(&self) -> &Space {
        self.env().observation_space()
    }
    fn action_space(&self) -> &Space {
        self.env().action_space()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.env().max_episode_steps()
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        self.env_mut().reset(seed)
    }
    fn step(&mut self, action: &[f64]) -> caaps_core::Result<Step<'_>> {
        self.env_mut().step(action)
    }
    fn state(&self) -> Vec<f64> {
        self.env().state()
    }
    fn set_state(&mut self, state: &[f64]) -> caaps_core::Result<()> {
        self.env_mut().set_state(state)
    }
    fn obs(&self) -> &[f64] {
        self.env().obs()
    }
}
