//! The meta-policy: a selector over candidate policies, acting on numpy
//! observations one at a time or in batches, with its compute counted.

use std::sync::{Arc, Mutex, MutexGuard};

use caaps_core::rng::{derive_seed, rng};
use caaps_core::vector::BatchAgent;
use caaps_core::{
    Agent, CostModel, Decision, Head, MetaPolicy as CoreMeta, Mlp, MlpSelector, PolicySet, Rng,
    SelectMode,
};
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::array;
use crate::error::{self, value_error};
use crate::models::{self, Policy, Selector};

/// The seed stream of the per-row generators of `act_batch` (softmax
/// choices), so that no row shares the single-call generator's numbers.
const STREAM_BATCH_LANE: u64 = 0x5059_4c41_4e45;

/// What a meta-policy has run so far.
#[derive(Clone, Debug, Default)]
struct Counters {
    calls: u64,
    steps: u64,
    usage: Vec<u64>,
    policy_flops: u64,
    selector_flops: u64,
    last_flops: u64,
}

impl Counters {
    fn add(&mut self, d: &Decision) -> u64 {
        self.steps += 1;
        self.usage[d.candidate] += 1;
        self.policy_flops += d.policy_flops;
        self.selector_flops += d.selector_flops;
        d.policy_flops + d.selector_flops
    }
}

struct State {
    meta: CoreMeta<MlpSelector>,
    rng: Rng,
    seed: u64,
    batch: Box<dyn BatchAgent>,
    /// Lanes begun in `batch` (rows of the last `act_batch`).
    lanes: usize,
    lane_ids: Vec<usize>,
    rngs: Vec<Rng>,
    decisions: Vec<Decision>,
    obs: Vec<f64>,
    counters: Counters,
}

/// The cost model named by `cost`: `"thesis"`, `"ln"` (the default),
/// `"linear"`, or a list of one non-negative cost per candidate.
pub fn parse_cost(cost: Option<&Bound<'_, PyAny>>) -> PyResult<CostModel> {
    let Some(c) = cost else {
        return Ok(CostModel::Ln);
    };
    if c.is_none() {
        return Ok(CostModel::Ln);
    }
    if let Ok(s) = c.cast::<PyString>() {
        let s: String = s.extract()?;
        return match s.as_str() {
            "thesis" => Ok(CostModel::Thesis),
            "ln" => Ok(CostModel::Ln),
            "linear" => Ok(CostModel::Linear),
            other => Err(value_error(format!(
                "cost: unknown cost model {other:?}; expected \"thesis\", \"ln\", \"linear\" or a list of one cost per candidate"
            ))),
        };
    }
    let values: Vec<f64> = c.extract().map_err(|_| {
        value_error(
            "cost: expected \"thesis\", \"ln\", \"linear\" or a list of one cost per candidate",
        )
    })?;
    Ok(CostModel::Table { values })
}

/// The choice rule named by `mode` (`"argmax"` or `"softmax"`).
pub fn parse_mode(mode: &str, temperature: f64) -> PyResult<SelectMode> {
    match mode {
        "argmax" => Ok(SelectMode::Argmax),
        "softmax" => {
            if !(temperature.is_finite() && temperature > 0.0) {
                return Err(value_error(format!(
                    "temperature must be positive and finite, got {temperature}"
                )));
            }
            Ok(SelectMode::Softmax { temperature })
        }
        other => Err(value_error(format!(
            "mode: unknown mode {other:?}; expected \"argmax\" or \"softmax\""
        ))),
    }
}

/// The candidates as a policy set: each item a `Policy` or a model file's
/// path.
pub fn candidate_set(candidates: &[Bound<'_, PyAny>]) -> PyResult<Arc<PolicySet<Mlp>>> {
    if candidates.is_empty() {
        return Err(value_error("candidates: at least one policy is needed"));
    }
    let mut members = Vec::with_capacity(candidates.len());
    for (i, c) in candidates.iter().enumerate() {
        let p: PyRef<'_, Policy> =
            match c.cast::<Policy>() {
                Ok(p) => p.borrow(),
                Err(_) => {
                    let path: std::path::PathBuf = c.extract().map_err(|_| {
                    value_error(format!(
                        "candidates[{i}]: expected a caaps.Policy or a model file's path, got {}",
                        c.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                    ))
                })?;
                    let loaded = Bound::new(c.py(), models::load_policy(path)?)?;
                    loaded.borrow()
                }
            };
        members.push((p.display_name(), p.net.clone()));
    }
    Ok(Arc::new(
        PolicySet::from_arcs(members).map_err(error::core)?,
    ))
}

/// A meta-policy: at every call the selector scores the candidates for the
/// observation and the chosen candidate acts.
///
/// ``MetaPolicy(selector, candidates, mode="argmax", min_dwell=1,
/// temperature=1.0, cost=None, seed=0)``: ``candidates`` are
/// ``caaps.Policy`` objects or model file paths in the selector's order;
/// ``mode`` is ``"argmax"`` (the thesis) or ``"softmax"`` (drawn at
/// ``temperature`` from a generator seeded by ``seed``); ``min_dwell`` keeps
/// each choice for at least that many calls; ``cost`` is the cost model of
/// the reported per-step costs (``"ln"`` by default, ``"thesis"``,
/// ``"linear"``, or one value per candidate).
///
/// ``act(obs)`` acts for one observation; ``act_batch(obs)`` for a batch of
/// rows, each row a lane of its own (with its own dwell), as a vector
/// environment's sub-environments are. Both count the calls, the steps, the
/// candidates' usage and the FLOPs spent.
#[pyclass(module = "caaps._caaps")]
pub struct MetaPolicy {
    state: Mutex<State>,
    head: Head,
    obs_dim: usize,
    action_dim: usize,
    names: Vec<String>,
    flops: Vec<u64>,
    selector_flops: u64,
    costs: Vec<f64>,
    mode: SelectMode,
    min_dwell: usize,
}

impl MetaPolicy {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while the lock was held leaves consistent counters at
        // worst; keep going.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Builds the meta-policy of `selector` over `set`.
    pub fn build(
        selector: MlpSelector,
        set: Arc<PolicySet<Mlp>>,
        mode: SelectMode,
        min_dwell: usize,
        cost: &CostModel,
        seed: u64,
    ) -> PyResult<Self> {
        use caaps_core::Selector as _;
        if min_dwell == 0 {
            return Err(value_error("min_dwell must be at least 1"));
        }
        caaps_core::CoreError::check_dim(
            "selector candidates for the policy set",
            set.len(),
            selector.num_candidates(),
        )
        .map_err(error::core)?;
        caaps_core::CoreError::check_dim(
            "selector observation size for the candidates",
            set.obs_dim(),
            selector.obs_dim(),
        )
        .map_err(error::core)?;
        let costs = set.costs(cost).map_err(error::core)?.p;
        let selector_flops = selector.flops();
        let mut meta = CoreMeta::new(selector, set.clone(), costs.clone().into(), mode)
            .with_min_dwell(min_dwell);
        let mut r = rng(seed);
        meta.begin_episode(&mut r);
        let batch = meta
            .batched()
            .ok_or_else(|| value_error("this meta-policy has no batched twin"))?;
        let k = set.len();
        Ok(MetaPolicy {
            state: Mutex::new(State {
                meta,
                rng: r,
                seed,
                batch,
                lanes: 0,
                lane_ids: Vec::new(),
                rngs: Vec::new(),
                decisions: Vec::new(),
                obs: Vec::new(),
                counters: Counters {
                    usage: vec![0; k],
                    ..Counters::default()
                },
            }),
            head: set.get(0).head(),
            obs_dim: set.obs_dim(),
            action_dim: set.action_dim(),
            names: set.names().to_vec(),
            flops: set.flops(),
            selector_flops,
            costs,
            mode,
            min_dwell,
        })
    }
}

#[pymethods]
impl MetaPolicy {
    #[new]
    #[pyo3(signature = (selector, candidates, mode = "argmax", min_dwell = 1, temperature = 1.0, cost = None, seed = 0))]
    fn new(
        selector: PyRef<'_, Selector>,
        candidates: Vec<Bound<'_, PyAny>>,
        mode: &str,
        min_dwell: usize,
        temperature: f64,
        cost: Option<&Bound<'_, PyAny>>,
        seed: u64,
    ) -> PyResult<Self> {
        let set = candidate_set(&candidates)?;
        let mode = parse_mode(mode, temperature)?;
        let cost = parse_cost(cost)?;
        Self::build(selector.sel.clone(), set, mode, min_dwell, &cost, seed)
    }

    /// Acts for one observation (length `obs_dim`): returns `(action,
    /// candidate)`, the action a float64 array of length `action_dim` (an
    /// `int` for a discrete action space) and the index of the candidate
    /// that acted.
    ///
    /// Raises `ValueError` for another shape or a non-finite entry.
    fn act(&self, py: Python<'_>, obs: &Bound<'_, PyAny>) -> PyResult<(Py<PyAny>, usize)> {
        let mut guard = self.lock();
        let st = &mut *guard;
        array::row(obs, self.obs_dim, "obs", &mut st.obs)?;
        let mut action = vec![0.0; self.action_dim];
        let d = st.meta.act(&st.obs, &mut action, &mut st.rng);
        st.counters.calls += 1;
        st.counters.last_flops = st.counters.add(&d);
        drop(guard);
        Ok((models::action_object(py, self.head, action)?, d.candidate))
    }

    /// Acts for a batch `obs` of shape `(n, obs_dim)`: returns `(actions,
    /// candidates)`, float64 actions `(n, action_dim)` (int64 `(n,)` for a
    /// discrete action space) and the int64 candidates `(n,)`.
    ///
    /// Row `r` is lane `r`, with its own dwell state; with `min_dwell=1`
    /// and argmax, row `r` equals `act(obs[r])` exactly. A batch of another
    /// size than the last one starts every lane anew. The GIL is released
    /// while the networks run.
    fn act_batch(
        &self,
        py: Python<'_>,
        obs: &Bound<'_, PyAny>,
    ) -> PyResult<(Py<PyAny>, Py<PyAny>)> {
        use numpy::IntoPyArray;
        let mut guard = self.lock();
        let st = &mut *guard;
        let n = array::rows(obs, self.obs_dim, "obs", &mut st.obs)?;
        let a = self.action_dim;
        let mut actions = vec![0.0; n * a];
        let d = self.obs_dim;
        let mut flops = 0;
        let cands: Vec<i64> = py.detach(|| -> PyResult<Vec<i64>> {
            if st.lanes != n {
                st.lane_ids = (0..n).collect();
                st.rngs = (0..n)
                    .map(|l| rng(derive_seed(st.seed, STREAM_BATCH_LANE, l as u64)))
                    .collect();
                st.decisions = vec![Decision::default(); n];
                for l in 0..n {
                    st.batch
                        .begin_lane(l, 0, &mut st.rngs[l])
                        .map_err(error::core)?;
                }
                st.lanes = n;
            }
            st.batch.act_batch(
                &st.lane_ids,
                &st.obs,
                d,
                &mut actions,
                &mut st.rngs,
                &mut st.decisions,
            );
            let mut out = Vec::with_capacity(n);
            for dec in &st.decisions {
                flops += st.counters.add(dec);
                out.push(dec.candidate as i64);
            }
            Ok(out)
        })?;
        st.counters.calls += 1;
        st.counters.last_flops = flops;
        drop(guard);
        Ok((
            models::actions_object(py, self.head, actions, n, a)?,
            cands.into_pyarray(py).into_any().unbind(),
        ))
    }

    /// Starts a new episode: the dwell of `act` and of every lane of
    /// `act_batch` is forgotten; with `seed`, the softmax generators are
    /// seeded anew. The counters are kept (`reset_counters` clears them).
    #[pyo3(signature = (seed = None))]
    fn reset(&self, seed: Option<u64>) {
        let mut st = self.lock();
        if let Some(s) = seed {
            st.seed = s;
            st.rng = rng(s);
        }
        let st = &mut *st;
        st.meta.begin_episode(&mut st.rng);
        st.lanes = 0;
    }

    /// Sets every counter (calls, steps, usage, FLOPs) to zero.
    fn reset_counters(&self) {
        let mut st = self.lock();
        let k = st.counters.usage.len();
        st.counters = Counters {
            usage: vec![0; k],
            ..Counters::default()
        };
    }

    /// FLOPs of the last call (`act`: one step; `act_batch`: its rows),
    /// policies and selector together.
    #[getter]
    fn last_flops(&self) -> u64 {
        self.lock().counters.last_flops
    }
    /// FLOPs spent by the candidates since the counters were reset.
    #[getter]
    fn policy_flops(&self) -> u64 {
        self.lock().counters.policy_flops
    }
    /// FLOPs spent by the selector since the counters were reset (none on
    /// steps where a dwell held the choice).
    #[getter]
    fn selector_flops_total(&self) -> u64 {
        self.lock().counters.selector_flops
    }
    /// FLOPs spent in total since the counters were reset.
    #[getter]
    fn flops_total(&self) -> u64 {
        let st = self.lock();
        st.counters.policy_flops + st.counters.selector_flops
    }
    /// Mean FLOPs per step (policies and selector) since the counters were
    /// reset (0 before any step).
    #[getter]
    fn flops_per_step(&self) -> f64 {
        let st = self.lock();
        let c = &st.counters;
        if c.steps == 0 {
            0.0
        } else {
            (c.policy_flops + c.selector_flops) as f64 / c.steps as f64
        }
    }
    /// Calls of `act` and `act_batch` since the counters were reset.
    #[getter]
    fn calls(&self) -> u64 {
        self.lock().counters.calls
    }
    /// Steps (observations acted on) since the counters were reset.
    #[getter]
    fn steps(&self) -> u64 {
        self.lock().counters.steps
    }
    /// Steps per candidate since the counters were reset.
    #[getter]
    fn usage(&self) -> Vec<u64> {
        self.lock().counters.usage.clone()
    }
    /// Number of candidates.
    #[getter]
    fn num_candidates(&self) -> usize {
        self.names.len()
    }
    /// The candidates' names, in order.
    #[getter]
    fn candidate_names(&self) -> Vec<String> {
        self.names.clone()
    }
    /// FLOPs of one forward pass of each candidate.
    #[getter]
    fn candidate_flops(&self) -> Vec<u64> {
        self.flops.clone()
    }
    /// FLOPs of one selector evaluation.
    #[getter]
    fn selector_flops(&self) -> u64 {
        self.selector_flops
    }
    /// The candidates' normalised costs `p_i` (the largest 1) under the
    /// cost model.
    #[getter]
    fn costs(&self) -> Vec<f64> {
        self.costs.clone()
    }
    /// `"argmax"` or `"softmax"`.
    #[getter]
    fn mode(&self) -> &'static str {
        match self.mode {
            SelectMode::Argmax => "argmax",
            SelectMode::Softmax { .. } => "softmax",
        }
    }
    /// The minimum dwell, in steps.
    #[getter]
    fn min_dwell(&self) -> usize {
        self.min_dwell
    }
    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Length of an action (1 for a discrete action space).
    #[getter]
    fn action_dim(&self) -> usize {
        self.action_dim
    }
    fn __repr__(&self) -> String {
        format!(
            "MetaPolicy(candidates={:?}, mode={:?}, min_dwell={}, selector_flops={})",
            self.names,
            self.mode(),
            self.min_dwell,
            self.selector_flops
        )
    }
}
