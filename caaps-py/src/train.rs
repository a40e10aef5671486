//! CEM selector training from Python, on a caaps environment id (all in
//! Rust, the GIL released, every worker thread of rayon's pool) or on
//! Python `gymnasium.Env`s (the Rust CEM drives the Python environments,
//! one per worker).
//!
//! Both paths run the same [`SelectorTask`], objective and [`Cem`] under
//! core's [`Executor`], so the same seed gives the same selector when the
//! Python environments' observations are the caaps environment's. The
//! Python path is given one environment object per worker (the package's
//! `train_selector` makes them: a factory called once per worker, or
//! copies of one env): with one, the population is evaluated on the calling
//! thread ([`SerialEvaluator`]); with `n`, on a pool of `n` threads
//! ([`RayonEvaluator`]), each member's episodes on an environment of the
//! [`EnvPool`], one episode at a time. Every `reset` and `step` takes the
//! GIL for that call only ([`PyEnv`]), and each worker holds a Python
//! thread state for a whole member (`Attached`), so a worker runs its
//! Rust forward passes while another steps its Python environment. Every
//! episode resets with its own seed, so the numbers do not depend on the
//! number of workers.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use caaps::experiment::Channel;
use caaps::experiment::study::observer::selector_trained;
use caaps_cem::{Cem, CemConfig};
use caaps_core::trainer::Observer;
use caaps_core::vector::Execution;
use caaps_core::{
    BlackBox, CoreError, Env, EnvRegistry, Evaluator, Executor, Metrics, ModelMeta, Objective,
    Progress, RayonEvaluator, RolloutSpec, RunRecord, SelectMode, SelectorTask, SerialEvaluator,
    Space, TrainedWith,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};

use crate::error::{self, value_error};
use crate::meta::{candidate_set, parse_cost};
use crate::models::Selector;
use crate::pyenv::{EnvPool, Failure, PyEnv};
use crate::study::print_line;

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

/// An objective whose every fitness runs with a Python thread state of
/// the worker's own, the GIL released: the Python environments' calls
/// then take and give back the GIL without making a thread state each.
struct Attached<'a>(&'a dyn Objective);

impl Objective for Attached<'_> {
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn fitness(&self, params: &[f64], seed: u64) -> caaps_core::Result<f64> {
        Python::attach(|py| py.detach(|| self.0.fitness(params, seed)))
    }
    fn batch_hint(&self) -> usize {
        self.0.batch_hint()
    }
}

/// A space as an error message names it.
fn describe(space: &Space) -> String {
    match space {
        Space::Discrete { n } => format!("Discrete({n})"),
        Space::Box { low, .. } => format!("a Box of {} values", low.len()),
    }
}

/// Refuses `env`, worker `i`'s, when it is not of worker 0's kind
/// (`first`): other spaces or another time limit.
fn same_kind(first: &PyEnv, env: &PyEnv, i: usize) -> PyResult<()> {
    let what = |name: &str, a: &Space, b: &Space| {
        let (da, db) = (describe(a), describe(b));
        let how = if da == db {
            format!("{da} with other bounds")
        } else {
            da
        };
        value_error(format!(
            "the env of worker {i} has {name} of {how}, worker 0's has {db}: every worker needs an env of the same kind (the factory must return the same environment every time)"
        ))
    };
    if env.observation_space() != first.observation_space() {
        return Err(what(
            "an observation space",
            env.observation_space(),
            first.observation_space(),
        ));
    }
    if env.action_space() != first.action_space() {
        return Err(what(
            "an action space",
            env.action_space(),
            first.action_space(),
        ));
    }
    if env.max_episode_steps() != first.max_episode_steps() {
        let limit = |l: Option<usize>| {
            l.map_or("no time limit".to_string(), |n| {
                format!("a time limit of {n} steps")
            })
        };
        return Err(value_error(format!(
            "the env of worker {i} has {}, worker 0's {}: every worker needs an env of the same kind",
            limit(env.max_episode_steps()),
            limit(first.max_episode_steps())
        )));
    }
    Ok(())
}

/// The registry holding the Python environments `objs`, one per worker
/// (an [`EnvPool`]: each evaluation borrows one), and worker 0's id.
///
/// Every environment is checked here, so a bad one fails at once: a
/// gymnasium.Env (`reset` and `step`), spaces caaps can drive, the same
/// spaces and time limit as worker 0's, and an object of its own (two
/// workers stepping one object would mix their episodes).
fn python_registry(
    py: Python<'_>,
    objs: &[Bound<'_, PyAny>],
    failure: &Failure,
) -> PyResult<(EnvRegistry, String)> {
    let n = objs.len();
    if n == 0 {
        return Err(value_error(
            "env: an empty list of environments (one per worker is needed)",
        ));
    }
    let mut envs: Vec<PyEnv> = Vec::with_capacity(n);
    for (i, obj) in objs.iter().enumerate() {
        let who = if n == 1 {
            "env".to_string()
        } else {
            format!("the env of worker {i} (of {n})")
        };
        if !obj.hasattr("reset")? || !obj.hasattr("step")? {
            return Err(value_error(format!(
                "{who}: {} is not a gymnasium.Env (it has no reset and step)",
                obj.repr()?
            )));
        }
        let env = PyEnv::new(obj, failure.clone()).map_err(|e| {
            if n == 1 {
                return e;
            }
            let err = value_error(format!("{who}: {e}"));
            err.set_cause(py, Some(e));
            err
        })?;
        if let Some(j) = envs.iter().position(|other| obj.is(other.object())) {
            return Err(value_error(format!(
                "the envs of workers {j} and {i} are one object: every worker needs an env of its own (a factory must return a new env on each call)"
            )));
        }
        if let Some(first) = envs.first() {
            same_kind(first, &env, i)?;
        }
        envs.push(env);
    }
    let id = envs[0].id().to_string();
    let pool = EnvPool::new(envs);
    let mut reg = EnvRegistry::new();
    reg.register_fallible(PY_ENV_ID, "Python gymnasium.Envs", move || {
        Ok(Box::new(pool.lend()) as Box<dyn Env>)
    });
    Ok((reg, id))
}

/// The number of workers `threads=None` means: as many as rayon's global
/// pool has threads (the cores, or `RAYON_NUM_THREADS`).
#[pyfunction]
pub fn default_workers() -> usize {
    RayonEvaluator::global().workers()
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
/// count, the seconds, the path taken (`"rust"` or `"python"`), the
/// number of workers.
///
/// `env` is a caaps environment id (the Rust path, on `threads` workers,
/// all cores by default), or a list of Python environments, one per worker
/// (the Python path; `threads`, if given, must be their number), or one
/// Python environment (one worker). `settings` is a JSON object of
/// `CemConfig` fields (unknown fields are refused, naming the field).
/// `progress` draws the progress bar of the `caaps train-selector`
/// command and prints its line when the selector is trained. The Python
/// package's `train_selector` calls this.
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
    if threads == Some(0) {
        return Err(value_error("threads must be at least 1"));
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
    // The registry, the id to make, the Python path's env id and workers.
    let (registry, env_id, python) = if let Ok(id) = env.cast::<PyString>() {
        (caaps_envs::registry(), id.extract::<String>()?, None)
    } else {
        let objs: Vec<Bound<'py, PyAny>> = match env.cast::<PyList>() {
            Ok(list) => list.iter().collect(),
            Err(_) => vec![env.clone()],
        };
        if let Some(t) = threads.filter(|t| *t != objs.len()) {
            return Err(value_error(format!(
                "threads={t}, but {} Python envs were given: the Python path runs one worker per env",
                objs.len()
            )));
        }
        let (reg, id) = python_registry(py, &objs, &failure)?;
        (reg, PY_ENV_ID.to_string(), Some((id, objs.len())))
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
    task.execution = if python.is_some() || !batched {
        Execution::one_at_a_time()
    } else {
        Execution::default()
    };
    let evaluator: Box<dyn Evaluator> = match (&python, threads) {
        (Some((_, 1)), _) => Box::new(SerialEvaluator),
        (Some((_, n)), _) => Box::new(RayonEvaluator::with_threads(*n).map_err(error::core)?),
        (None, Some(t)) => Box::new(RayonEvaluator::with_threads(t).map_err(error::core)?),
        (None, None) => Box::new(RayonEvaluator::global()),
    };
    let workers = evaluator.workers();
    let label = format!("cem w={w}");
    let signal_slot = failure.clone();
    let t0 = Instant::now();
    let rollout = task.objective(SelectMode::Argmax);
    let attached = Attached(&rollout);
    let objective: &dyn Objective = if python.is_some() {
        &attached
    } else {
        &rollout
    };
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
            .run(&BlackBox::new(objective, evaluator.as_ref()));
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
    if progress {
        print_line(Channel::Stdout, &selector_trained("mlp", w, "cem", seconds));
    }
    let env_name = match &python {
        Some((id, _)) => id.clone(),
        None => env_id.clone(),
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
    info.set_item("path", if python.is_some() { "python" } else { "rust" })?;
    info.set_item("workers", workers)?;
    info.set_item("env_id", env_name)?;
    info.set_item("w", w)?;
    info.set_item("seed", seed)?;
    Ok((Selector { sel, meta }, metrics.unbind(), info.unbind()))
}
