//! CEM selector training from Python, on a caaps environment id (all in
//! Rust, the GIL released, every worker thread of rayon's pool) or on a
//! Python `gymnasium.Env` (the Rust CEM drives the Python environment).
//!
//! Both paths run the same [`SelectorTask`], objective and [`Cem`] under
//! core's [`Executor`], so the same seed gives the same selector when the
//! Python environment's observations are the caaps environment's. The
//! Python path runs on one worker, the calling thread ([`SerialEvaluator`],
//! one episode at a time): every environment call takes the GIL, so more
//! threads would only wait for it; it steps the one environment object it
//! was given, resetting it with a seed before every episode.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use caaps_cem::{Cem, CemConfig};
use caaps_core::trainer::Observer;
use caaps_core::vector::Execution;
use caaps_core::{
    BlackBox, CoreError, Env, EnvRegistry, Evaluator, Executor, Metrics, ModelMeta, Progress,
    RayonEvaluator, RolloutSpec, RunRecord, SelectMode, SelectorTask, SerialEvaluator, TrainedWith,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};

use crate::error::{self, value_error};
use crate::meta::{candidate_set, parse_cost};
use crate::models::Selector;
use crate::pyenv::{Failure, PyEnv};

/// The registry id under which a Python environment is trained on.
const PY_ENV_ID: &str = "python-env";

/// Keeps every iteration's metrics.
struct Collect(Rc<RefCell<Vec<(usize, Metrics)>>>);

impl Observer for Collect {
    fn iteration(&mut self, iter: usize, metrics: &Metrics) -> caaps_core::Result<()> {
        self.0.borrow_mut().push((iter, metrics.clone()));
        Ok(())
    }
}

/// Checks for a pending Python signal (Ctrl-C) after every iteration and
/// stops the run with it.
struct Signals(Failure);

impl Observer for Signals {
    fn iteration(&mut self, _iter: usize, _metrics: &Metrics) -> caaps_core::Result<()> {
        Python::attach(|py| py.check_signals()).map_err(|e| {
            let mut slot = self.0.lock().unwrap_or_else(|p| p.into_inner());
            if slot.is_none() {
                *slot = Some(e);
            }
            CoreError::Interrupted {
                signal: 2,
                during: "train_selector".into(),
                checkpoint: None,
            }
        })
    }
}

fn take(failure: &Failure) -> Option<PyErr> {
    failure.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// The registry holding the Python environment `obj` (one object, shared:
/// the Python path runs one episode at a time).
fn python_registry(obj: &Bound<'_, PyAny>, failure: &Failure) -> PyResult<EnvRegistry> {
    // Checks the spaces once here, so a bad environment fails at once.
    PyEnv::new(obj, failure.clone())?;
    let shared = obj.clone().unbind();
    let fail = failure.clone();
    let mut reg = EnvRegistry::new();
    reg.register_fallible(PY_ENV_ID, "a Python gymnasium.Env", move || {
        Python::attach(|py| PyEnv::new(shared.bind(py), fail.clone()))
            .map(|e| Box::new(e) as Box<dyn Env>)
            .map_err(|e| CoreError::External(e.to_string().into()))
    });
    Ok(reg)
}

/// The seed the study (`caaps run`) trains the selector of its `index`-th
/// `w` with, from the study's `seed`: with it, `train_selector` on the same
/// candidates and settings reproduces the study's selector.
#[pyfunction]
pub fn study_selector_seed(seed: u64, index: u64) -> u64 {
    caaps_core::derive_seed(seed, caaps_core::streams::STUDY_SELECTOR, index)
}

/// Trains the argmax selector over `candidates` on `env` by CEM; returns
/// `(selector, metrics, info)`: the metrics one dict per iteration
/// (`iter` and CEM's metrics), `info` the termination, the iteration
/// count, the seconds, the path taken (`"rust"` or `"python"`).
///
/// `settings` is a JSON object of `CemConfig` fields (unknown fields are
/// refused, naming the field). The Python package's `train_selector`
/// calls this.
#[pyfunction]
#[pyo3(signature = (env, candidates, w, settings = "{}", cost = None, rollouts = 10, gamma = 0.99, switch_penalty = 0.0, hidden = None, seed = 0, min_dwell = 1, threads = None, progress = true, batched = true))]
#[allow(clippy::too_many_arguments)]
pub fn train_selector_cem<'py>(
    py: Python<'py>,
    env: &Bound<'py, PyAny>,
    candidates: Vec<Bound<'py, PyAny>>,
    w: f64,
    settings: &str,
    cost: Option<&Bound<'py, PyAny>>,
    rollouts: usize,
    gamma: f64,
    switch_penalty: f64,
    hidden: Option<Vec<usize>>,
    seed: u64,
    min_dwell: usize,
    threads: Option<usize>,
    progress: bool,
    batched: bool,
) -> PyResult<(Selector, Py<PyList>, Py<PyDict>)> {
    let cem_cfg: CemConfig =
        serde_json::from_str(settings).map_err(|e| value_error(format!("settings: {e}")))?;
    let cem = Cem::new(cem_cfg.clone()).map_err(error::cem)?;
    if min_dwell == 0 {
        return Err(value_error("min_dwell must be at least 1"));
    }
    let set = candidate_set(&candidates)?;
    let cost = parse_cost(cost)?;
    let spec = RolloutSpec {
        w,
        gamma,
        switch_penalty,
        max_steps: None,
    };
    let failure: Failure = Arc::new(Mutex::new(None));
    let (registry, env_id, python) = match env.cast::<PyString>() {
        Ok(id) => (caaps_envs::registry(), id.extract::<String>()?, false),
        Err(_) => (python_registry(env, &failure)?, PY_ENV_ID.to_string(), true),
    };
    let mut task = SelectorTask::new(
        &registry,
        &env_id,
        set.clone(),
        &cost,
        spec,
        rollouts,
        hidden.as_deref(),
    )
    .map_err(|e| take(&failure).unwrap_or_else(|| error::core(e)))?;
    task.factory.min_dwell = min_dwell;
    task.execution = if python || !batched {
        Execution::one_at_a_time()
    } else {
        Execution::default()
    };
    let evaluator: Box<dyn Evaluator> = match (python, threads) {
        (true, _) => Box::new(SerialEvaluator),
        (false, Some(t)) => Box::new(RayonEvaluator::with_threads(t).map_err(error::core)?),
        (false, None) => Box::new(RayonEvaluator::global()),
    };
    let label = format!("cem w={w}");
    let signal_slot = failure.clone();
    let t0 = Instant::now();
    let objective = task.objective(SelectMode::Argmax);
    let run = py.detach(|| {
        let curve = Rc::new(RefCell::new(Vec::new()));
        let record = RunRecord::new(&label).progress(if progress {
            Progress::Bar
        } else {
            Progress::Quiet
        });
        let out = Executor::new(cem, seed)
            .record(record)
            .observe(Collect(curve.clone()))
            .observe(Signals(signal_slot))
            .run(&BlackBox::new(&objective, evaluator.as_ref()));
        let curve = curve.borrow().clone();
        out.map(|o| {
            (
                o.trainer.solution(&o.state).to_vec(),
                o.iters,
                o.termination.to_string(),
                curve,
            )
        })
    });
    let seconds = t0.elapsed().as_secs_f64();
    let (params, iters, termination, curve) =
        run.map_err(|e| take(&failure).unwrap_or_else(|| error::cem(e)))?;
    let sel = task.factory.selector(&params).map_err(error::core)?;
    let env_name = if python {
        Python::attach(|_| PyEnv::new(env, failure.clone()).map(|e| e.id().to_string()))?
    } else {
        env_id.clone()
    };
    let meta = ModelMeta {
        env_id: Some(env_name.clone()),
        name: Some(format!("selector w={w}")),
        candidates: Some(set.names().to_vec()),
        trained_with: Some(
            TrainedWith::new("cem")
                .env(&env_name)
                .seed(seed)
                .settings(&cem_cfg),
        ),
        ..ModelMeta::default()
    };
    let metrics = PyList::empty(py);
    for (i, m) in curve {
        let d = PyDict::new(py);
        d.set_item("iter", i)?;
        for (k, v) in &m.0 {
            d.set_item(k, *v)?;
        }
        metrics.append(d)?;
    }
    let info = PyDict::new(py);
    info.set_item("termination", termination)?;
    info.set_item("iters", iters)?;
    info.set_item("seconds", seconds)?;
    info.set_item("path", if python { "python" } else { "rust" })?;
    info.set_item("env_id", env_name)?;
    info.set_item("w", w)?;
    info.set_item("seed", seed)?;
    Ok((Selector { sel, meta }, metrics.unbind(), info.unbind()))
}
