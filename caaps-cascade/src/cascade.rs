//! The cascade: candidates run cheapest first, and a learned gate after
//! each stage decides to act with that stage or to escalate to the next.
//!
//! # One step
//!
//! With stages `s_0, ..., s_{S-1}` (candidate indices, non-decreasing
//! FLOPs) and gates `g_0, ..., g_{S-2}`:
//!
//! ```text
//! for k in 0..S:
//!     a = policy[s_k](obs)                  # the stage runs
//!     if k == S - 1: act with a             # the last stage always acts
//!     z = g_k([norm(obs), a])               # the gate sees the stage's output
//!     if not escalate(z): act with a        # stop here
//! ```
//!
//! `escalate(z)` is `z > 0` for the deterministic cascade (CEM, evaluation)
//! and a Bernoulli draw with `P(escalate) = sigmoid(z / T)` for the
//! stochastic one (REINFORCE training).
//!
//! # Accounting: escalation is not free
//!
//! A step that stops at stage `k` ran stages `0..=k` and gates `0..=min(k,
//! S-2)`. Its [`Decision`] says so:
//!
//! - `candidate` = `s_k`, the stage whose action was applied;
//! - `policy_flops` = `sum_{j <= k} FLOPs(s_j)` (every stage run);
//! - `selector_flops` = the FLOPs of every gate run;
//! - `cost` = `sum_{j <= k} p(s_j)` + (with `charge_gates`, the default)
//!   `n_gates_run * FLOPs(gate) / FLOPs(largest candidate)`.
//!
//! The stages' `p` come from the task's cost model, so a cascade that
//! escalates from the linear policy to `[64, 64]` under the thesis model
//! on Pendulum pays `0.2 + 0.7 + 1.0` if it passes through `[64]`; that is
//! why `stages` can skip candidates. Gates are charged by the linear FLOPs
//! ratio and not by the cost model because the thesis' `ceil(ln F)` would
//! price an 80-FLOP gate at half of a 17 000-FLOP policy.
//!
//! # Dwell
//!
//! With `min_dwell = d > 1` the exit stage is kept for `d` steps, and in
//! between only that stage runs (no cheaper stages, no gates), the analogue
//! of core's [`caaps_core::MetaPolicy::with_min_dwell`]. Switches are
//! counted by core's rollout from `candidate`, so
//! `RolloutSpec::switch_penalty` applies to cascades unchanged.

use std::path::Path;
use std::sync::Arc;

use caaps_cem::Cem;
use caaps_core::model::{ModelKind, ModelMeta, load_mlp, save_mlp};
use caaps_core::rng::{Rng, derive_seed, rng};
use caaps_core::{
    Activation, Agent, AgentFactory, BlackBox, Decision, EnvMaker, Executor, ForwardBuf, Head,
    JsonlObserver, Metrics, Mlp, Policy, PolicySet, RayonEvaluator, RolloutObjective, RolloutSpec,
    RunningNorm, SelectorTask, Trainer,
};
use caaps_pg::reinforce::{BaselineState, SelectorEpisode, advantages};
use caaps_pg::{Adam, AdamConfig, ReinforceConfig, grad};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{CascadeConfig, CascadeTrainer};
use crate::error::{CascadeError, Result};

const STREAM_ENV: u64 = 0xCA5E;
const STREAM_AGENT: u64 = 0xCA5A;

/// How a gate's output becomes stop or escalate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GateMode {
    /// Escalate when the gate's logit is positive (CEM, evaluation).
    #[default]
    Deterministic,
    /// Escalate with probability `sigmoid(logit / temperature)` (REINFORCE).
    Stochastic {
        /// Temperature, positive.
        temperature: f64,
    },
}

/// One gate decision of a step, as REINFORCE needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct GateRecord {
    /// Which gate decided.
    pub gate: usize,
    /// Its normalised input (observation and stage action).
    pub input: Vec<f32>,
    /// Whether it escalated.
    pub escalated: bool,
}

/// The cascade as an [`Agent`] (see the module docs for one step and its
/// accounting).
#[derive(Clone, Debug)]
pub struct Cascade<P = Mlp> {
    set: Arc<PolicySet<P>>,
    stages: Arc<[usize]>,
    gates: Arc<[Mlp]>,
    costs: Arc<[f64]>,
    gate_cost: f64,
    mode: GateMode,
    min_dwell: usize,
    current: Option<usize>,
    held: usize,
    buf: ForwardBuf,
    raw: Vec<f64>,
    input: Vec<f32>,
    out: [f32; 1],
}

impl<P: Policy> Cascade<P> {
    /// A cascade over `stages` of `set` with `gates` (one fewer than the
    /// stages; each of input `obs_dim + action_dim` and output 1). `costs`
    /// are the candidates' normalised costs `p`, `gate_cost` the `p`
    /// charged per gate run.
    pub fn new(
        set: Arc<PolicySet<P>>,
        stages: Arc<[usize]>,
        gates: Arc<[Mlp]>,
        costs: Arc<[f64]>,
        gate_cost: f64,
        mode: GateMode,
    ) -> Result<Self> {
        if stages.is_empty() {
            return Err(CascadeError::NoStages);
        }
        if let Some(&i) = stages.iter().find(|i| **i >= set.len()) {
            return Err(CascadeError::StageOutOfRange {
                index: i,
                candidates: set.len(),
            });
        }
        let need = stages.len() - 1;
        if gates.len() != need {
            return Err(caaps_core::CoreError::Dimension {
                what: "cascade gates (one per stage but the last)".into(),
                expected: need,
                got: gates.len(),
            }
            .into());
        }
        let d = set.obs_dim() + set.action_dim();
        if let Some(g) = gates.iter().find(|g| g.obs_dim() != d || g.out_dim() != 1) {
            return Err(caaps_core::CoreError::Dimension {
                what: "gate input (observation + action)".into(),
                expected: d,
                got: g.obs_dim(),
            }
            .into());
        }
        if costs.len() != set.len() {
            return Err(caaps_core::CoreError::Dimension {
                what: "candidate costs".into(),
                expected: set.len(),
                got: costs.len(),
            }
            .into());
        }
        Ok(Cascade {
            set,
            stages,
            gates,
            costs,
            gate_cost,
            mode,
            min_dwell: 1,
            current: None,
            held: 0,
            buf: ForwardBuf::default(),
            raw: vec![0.0; d],
            input: vec![0.0; d],
            out: [0.0],
        })
    }

    /// Keeps every exit stage for at least `d` steps (`d <= 1`: off).
    pub fn with_min_dwell(mut self, d: usize) -> Self {
        self.min_dwell = d.max(1);
        self
    }

    /// The stages (candidate indices, cheapest first).
    pub fn stages(&self) -> &[usize] {
        &self.stages
    }

    /// The gates.
    pub fn gates(&self) -> &[Mlp] {
        &self.gates
    }

    /// One step; gate decisions are appended to `trace` when given.
    /// Returns the decision and whether the cascade ran (false on a step
    /// held by the dwell).
    pub fn step(
        &mut self,
        obs: &[f64],
        action: &mut [f64],
        rng: &mut Rng,
        mut trace: Option<&mut Vec<GateRecord>>,
    ) -> (Decision, bool) {
        if let Some(k) = self.current
            && self.held < self.min_dwell
        {
            self.held += 1;
            let c = self.stages[k];
            let p = self.set.get(c);
            p.act(obs, action);
            return (
                Decision {
                    candidate: c,
                    policy_flops: p.flops(),
                    selector_flops: 0,
                    cost: self.costs[c],
                },
                false,
            );
        }
        let n = self.stages.len();
        let od = obs.len();
        let mut d = Decision::default();
        let mut exit = n - 1;
        for k in 0..n {
            let c = self.stages[k];
            let p = self.set.get(c);
            p.act(obs, action);
            d.policy_flops += p.flops();
            d.cost += self.costs[c];
            if k + 1 == n {
                break;
            }
            let g = &self.gates[k];
            self.raw[..od].copy_from_slice(obs);
            self.raw[od..].copy_from_slice(action);
            g.prepare_input(&self.raw, &mut self.input);
            g.forward_f32(&self.input, &mut self.buf, &mut self.out);
            d.selector_flops += g.flops();
            d.cost += self.gate_cost;
            let z = self.out[0] as f64;
            let escalate = match self.mode {
                GateMode::Deterministic => z > 0.0,
                GateMode::Stochastic { temperature } => {
                    let u: f64 = rng.random();
                    u < sigmoid(z / temperature)
                }
            };
            if let Some(t) = trace.as_deref_mut() {
                t.push(GateRecord {
                    gate: k,
                    input: self.input.clone(),
                    escalated: escalate,
                });
            }
            if !escalate {
                exit = k;
                break;
            }
        }
        d.candidate = self.stages[exit];
        if self.current != Some(exit) {
            self.held = 1;
        } else {
            self.held += 1;
        }
        self.current = Some(exit);
        (d, true)
    }
}

impl<P: Policy> Agent for Cascade<P> {
    fn num_candidates(&self) -> usize {
        self.set.len()
    }
    fn begin_episode(&mut self, _rng: &mut Rng) {
        self.current = None;
        self.held = 0;
    }
    #[inline]
    fn act(&mut self, obs: &[f64], action: &mut [f64], rng: &mut Rng) -> Decision {
        self.step(obs, action, rng, None).0
    }
}

pub(crate) fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Builds cascades of a fixed shape over a fixed candidate set from a
/// flat gate-parameter vector (gate 0's parameters, then gate 1's, ...,
/// each in [`Mlp::params_flat`] order): the cascade's parameterisation for
/// black-box trainers, used with [`RolloutObjective::new`].
#[derive(Clone, Debug)]
pub struct CascadeFactory {
    /// The candidates.
    pub set: Arc<PolicySet<Mlp>>,
    /// The stages, cheapest first.
    pub stages: Arc<[usize]>,
    /// Gate shapes (weights replaced by the parameters); they carry the
    /// input normaliser.
    pub gate_templates: Arc<[Mlp]>,
    /// Normalised cost `p` of each candidate.
    pub costs: Arc<[f64]>,
    /// `p` charged per gate run.
    pub gate_cost: f64,
    /// How gate logits become decisions.
    pub mode: GateMode,
    /// Minimum number of steps an exit stage is kept.
    pub min_dwell: usize,
}

impl CascadeFactory {
    /// The cascade of `cfg` over `task`'s candidates and costs. Gates get
    /// the task selector's observation normaliser (the largest candidate's
    /// statistics) extended by the identity on the action. The dwell is the
    /// larger of `cfg.min_dwell` and the task's `factory.min_dwell`.
    pub fn new(cfg: &CascadeConfig, task: &SelectorTask) -> Result<Self> {
        let set = task.factory.set.clone();
        let stages: Arc<[usize]> = cfg.stages_for(&set)?.into();
        let (od, ad) = (set.obs_dim(), set.action_dim());
        let norm = task.factory.template.net().norm.as_ref().map(|n| {
            let mut mean = n.mean.clone();
            let mut var = n.var.clone();
            mean.extend(std::iter::repeat_n(0.0, ad));
            var.extend(std::iter::repeat_n(1.0, ad));
            let mut r = RunningNorm::from_stats(mean, var, n.count);
            r.clip = n.clip;
            r.eps = n.eps;
            r
        });
        let mut gate = Mlp::new(od + ad, &cfg.gate_hidden, 1, Activation::Tanh, Head::Linear);
        gate.norm = norm;
        let gates: Vec<Mlp> = (1..stages.len()).map(|_| gate.clone()).collect();
        let max_flops = set.flops().into_iter().max().unwrap_or(1).max(1) as f64;
        let gate_cost = if cfg.charge_gates {
            gate.flops() as f64 / max_flops
        } else {
            0.0
        };
        Ok(CascadeFactory {
            set,
            stages,
            gate_templates: gates.into(),
            costs: task.factory.costs.clone(),
            gate_cost,
            mode: GateMode::Deterministic,
            min_dwell: cfg.min_dwell.max(task.factory.min_dwell),
        })
    }

    /// The same factory with another gate mode.
    pub fn with_mode(mut self, mode: GateMode) -> Self {
        self.mode = mode;
        self
    }

    /// Number of gates (stages - 1).
    pub fn num_gates(&self) -> usize {
        self.gate_templates.len()
    }

    /// FLOPs of one gate evaluation.
    pub fn gate_flops(&self) -> u64 {
        self.gate_templates.first().map_or(0, |g| g.flops())
    }

    /// The gates with parameters `params`.
    pub fn gates(&self, params: &[f64]) -> Result<Vec<Mlp>> {
        let n = AgentFactory::num_params(self);
        if params.len() != n {
            return Err(caaps_core::CoreError::Dimension {
                what: "cascade gate parameters".into(),
                expected: n,
                got: params.len(),
            }
            .into());
        }
        let mut k = 0;
        let mut out = Vec::with_capacity(self.num_gates());
        for t in self.gate_templates.iter() {
            let mut g = t.clone();
            let m = g.num_params();
            g.set_params_flat(&params[k..k + m])?;
            k += m;
            out.push(g);
        }
        Ok(out)
    }

    /// The cascade with the given gates (already shaped).
    pub fn cascade_from_gates(&self, gates: Vec<Mlp>) -> Result<Cascade> {
        Ok(Cascade::new(
            self.set.clone(),
            self.stages.clone(),
            gates.into(),
            self.costs.clone(),
            self.gate_cost,
            self.mode,
        )?
        .with_min_dwell(self.min_dwell))
    }

    /// The cascade with parameters `params`, as a concrete type.
    pub fn cascade(&self, params: &[f64]) -> Result<Cascade> {
        self.cascade_from_gates(self.gates(params)?)
    }
}

impl AgentFactory for CascadeFactory {
    fn num_params(&self) -> usize {
        self.gate_templates.iter().map(Mlp::num_params).sum()
    }
    fn build(&self, params: &[f64]) -> caaps_core::Result<Box<dyn Agent>> {
        Ok(Box::new(self.cascade(params)?))
    }
}

/// What the cascade trainers work on: the task (environment, candidates,
/// costs, reward weighting, rollouts) and the cascade's shape.
#[derive(Clone)]
pub struct CascadeTask {
    /// The selector task it derives from.
    pub task: SelectorTask,
    /// The cascade's parameterisation.
    pub factory: CascadeFactory,
}

impl CascadeTask {
    /// The cascade of `cfg` over `task`.
    pub fn new(cfg: &CascadeConfig, task: &SelectorTask) -> Result<Self> {
        Ok(CascadeTask {
            task: task.clone(),
            factory: CascadeFactory::new(cfg, task)?,
        })
    }

    /// The black-box objective (deterministic gates): the mean discounted
    /// augmented return of core's [`RolloutObjective`].
    pub fn objective(&self) -> Result<RolloutObjective> {
        let f = self.factory.clone().with_mode(GateMode::Deterministic);
        Ok(RolloutObjective::new(
            self.task.maker.clone(),
            Arc::new(f),
            self.task.spec,
            self.task.rollouts,
        )?)
    }
}

/// One recorded episode of the stochastic cascade.
#[derive(Clone, Debug, Default)]
pub struct CascadeEpisode {
    /// The decisions as caaps-pg's baselines read them: one row per step at
    /// which the cascade ran (selector-normalised observation), its step
    /// index and return-to-go.
    pub decisions: SelectorEpisode,
    /// Every gate decision, with the index of the decision (row of
    /// `decisions`) it belongs to.
    pub gates: Vec<(usize, GateRecord)>,
}

/// Runs one episode of `cascade` (any mode) on `task`, recording gate
/// decisions; every draw derives from `seed`. The augmented reward is the
/// task's: `r - w cost - s [switched]`.
pub fn run_cascade_episode(
    task: &SelectorTask,
    cascade: &mut Cascade,
    seed: u64,
) -> Result<CascadeEpisode> {
    let mut env = (task.maker)();
    let mut r = rng(derive_seed(seed, STREAM_AGENT, 0));
    let sel = task.factory.template.net();
    let od = sel.obs_dim();
    let k = task.factory.set.len();
    let mut ep = CascadeEpisode::default();
    let e = &mut ep.decisions;
    e.usage = vec![0; k];
    let mut action = vec![0.0; env.action_space().flat_dim()];
    let mut obs = env.reset(Some(derive_seed(seed, STREAM_ENV, 0))).to_vec();
    cascade.begin_episode(&mut r);
    let mut x = vec![0.0f32; od];
    let mut rewards = Vec::new();
    let mut prev = None;
    let mut trace = Vec::new();
    let limit = task.spec.max_steps.unwrap_or(usize::MAX);
    while e.length < limit {
        trace.clear();
        let (d, ran) = cascade.step(&obs, &mut action, &mut r, Some(&mut trace));
        if ran {
            let row = e.steps.len();
            sel.prepare_input(&obs, &mut x);
            e.inputs.extend_from_slice(&x);
            e.choices.push(d.candidate);
            e.steps.push(e.length);
            ep.gates.extend(trace.drain(..).map(|g| (row, g)));
        }
        e.usage[d.candidate] += 1;
        let switched = prev.is_some_and(|p| p != d.candidate);
        prev = Some(d.candidate);
        let step = env.step(&action)?;
        let aug = task.spec.augmented_reward(step.reward, d.cost, switched);
        e.task_return += step.reward;
        rewards.push(aug);
        e.length += 1;
        obs.copy_from_slice(step.obs);
        if step.terminated || step.truncated {
            break;
        }
    }
    e.finish_returns(&rewards, task.spec.gamma);
    Ok(ep)
}

/// Everything cascade REINFORCE needs to continue a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CascadeReinforceState {
    /// The gates being trained.
    pub gates: Vec<Mlp>,
    /// Adam over all gate parameters (gate 0 first).
    pub adam: Adam,
    /// The baseline (caaps-pg's, on the observation and elapsed time).
    pub baseline: BaselineState,
    /// Iterations done.
    pub iters: usize,
    /// Episodes collected.
    pub episodes: u64,
    /// Environment steps taken.
    pub steps: u64,
}

impl CascadeReinforceState {
    /// The flat gate parameters (for [`CascadeFactory::cascade`]).
    pub fn params(&self) -> Vec<f64> {
        self.gates.iter().flat_map(|g| g.params_flat()).collect()
    }
}

/// REINFORCE for the cascade's gates (Guan et al. 2018): every gate
/// decision is a Bernoulli stop/continue draw with
/// `P(continue) = sigmoid(z / T)`, credited with the return-to-go `G_t` of
/// the augmented reward `r - w cost - s [switched]` from its step, where
/// `cost` is the accumulated cost of every stage and gate run (the
/// accounting of [`Cascade`]). One iteration collects
/// `episodes_per_iter` episodes and takes one Adam step on
///
/// ```text
/// L = -1/N sum_(gate decisions i) (G_t(i) - b_t(i)) log pi(a_i | x_i)
///     - beta 1/N sum_i H(pi(. | x_i))
/// ```
///
/// with `d log pi / dz = (a - sigmoid(z/T)) / T` and
/// `dH / dz = -(z/T) p (1 - p) / T`. The baseline, advantage
/// normalisation, GAE option, clipping and Adam are caaps-pg's
/// ([`ReinforceConfig`], the same configuration as the selector's
/// REINFORCE).
pub struct CascadeReinforce {
    cfg: ReinforceConfig,
}

impl CascadeReinforce {
    /// A trainer; validates `cfg`.
    pub fn new(cfg: ReinforceConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(CascadeReinforce { cfg })
    }

    /// The training gate mode.
    pub fn mode(&self) -> GateMode {
        GateMode::Stochastic {
            temperature: self.cfg.temperature,
        }
    }
}

impl Trainer for CascadeReinforce {
    /// A baseline without a value function has no value loss (NaN).
    fn metric_may_be_undefined(&self, name: &str) -> bool {
        name == "value_loss"
    }
    type Problem = CascadeTask;
    type State = CascadeReinforceState;

    fn name(&self) -> &'static str {
        "cascade-reinforce"
    }

    fn fingerprint(&self) -> String {
        let mut c = self.cfg.clone();
        c.iterations = 0;
        serde_json::to_string(&c).unwrap_or_default()
    }

    fn max_iters(&self) -> usize {
        self.cfg.iterations
    }

    fn init(&mut self, p: &CascadeTask, rng: &mut Rng) -> caaps_core::Result<Self::State> {
        let mut gates: Vec<Mlp> = p.factory.gate_templates.to_vec();
        for g in &mut gates {
            g.init_orthogonal(self.cfg.init_gain as f32, rng);
        }
        let n = gates.iter().map(Mlp::num_params).sum();
        Ok(CascadeReinforceState {
            gates,
            adam: Adam::new(n),
            baseline: BaselineState::new(self.cfg.baseline, &self.cfg, &p.task, rng),
            iters: 0,
            episodes: 0,
            steps: 0,
        })
    }

    fn next_iter(
        &mut self,
        p: &CascadeTask,
        state: &mut Self::State,
        rng: &mut Rng,
    ) -> caaps_core::Result<Metrics> {
        let cfg = &self.cfg;
        let factory = p.factory.clone().with_mode(self.mode());
        let seeds: Vec<u64> = (0..cfg.episodes_per_iter).map(|_| rng.random()).collect();
        let eps = seeds
            .par_iter()
            .with_max_len(1)
            .map(|s| {
                let mut c = factory.cascade_from_gates(state.gates.clone())?;
                run_cascade_episode(&p.task, &mut c, *s)
            })
            .collect::<Result<Vec<_>>>()?;
        let decisions: Vec<SelectorEpisode> = eps.iter().map(|e| e.decisions.clone()).collect();
        let base = state.baseline.predict(&decisions);
        let adv = advantages(&decisions, &base, cfg.gae_lambda, cfg.normalize_advantage);
        let (mut g, entropy, escalation) =
            gate_gradient(&state.gates, &eps, &adv, cfg.temperature, cfg.entropy_coef);
        let norm = grad::clip_grad_norm(&mut g, cfg.max_grad_norm);
        let mut flat: Vec<f32> = Vec::with_capacity(g.len());
        for gate in &state.gates {
            let mut q = vec![0.0f32; gate.num_params()];
            grad::read_params(gate, &mut q);
            flat.extend(q);
        }
        let adam_cfg = AdamConfig {
            lr: cfg.learning_rate,
            eps: 1e-8,
            ..AdamConfig::default()
        };
        state.adam.step(&adam_cfg, cfg.learning_rate, &mut flat, &g);
        let mut k = 0;
        for gate in &mut state.gates {
            let m = gate.num_params();
            grad::write_params(gate, &flat[k..k + m]);
            k += m;
        }
        let vloss = state.baseline.learn(&decisions, cfg);
        if !norm.is_finite() || state.gates.iter().any(|g| g.find_non_finite().is_some()) {
            return Err(caaps_core::CoreError::Trainer(format!(
                "cascade REINFORCE diverged at iteration {}: non-finite gate gradient or weights",
                state.iters
            )));
        }
        state.iters += 1;
        state.episodes += eps.len() as u64;
        let steps: usize = decisions.iter().map(|e| e.length).sum();
        state.steps += steps as u64;
        let n = decisions.len().max(1) as f64;
        let mut m = Metrics::new()
            .with(
                "augmented_return",
                decisions.iter().map(|e| e.augmented_return).sum::<f64>() / n,
            )
            .with(
                "task_return",
                decisions.iter().map(|e| e.task_return).sum::<f64>() / n,
            );
        let k = decisions.first().map_or(0, |e| e.usage.len());
        for c in 0..k {
            let u: u64 = decisions.iter().map(|e| e.usage[c]).sum();
            m.push(&format!("usage_{c}"), u as f64 / steps.max(1) as f64);
        }
        Ok(m.with("escalation_rate", escalation)
            .with("entropy", entropy)
            .with("grad_norm", norm)
            .with("value_loss", vloss)
            .with("steps", state.steps as f64))
    }
}

/// The REINFORCE loss gradient with respect to the flat gate parameters
/// (gate 0 first), for the gate decisions of `episodes` whose decision rows
/// have advantages `adv`. Returns the gradient, the mean Bernoulli entropy
/// and the fraction of gate decisions that escalated.
pub fn gate_gradient(
    gates: &[Mlp],
    episodes: &[CascadeEpisode],
    adv: &[f64],
    temperature: f64,
    entropy_coef: f64,
) -> (Vec<f32>, f64, f64) {
    let total: usize = gates.iter().map(Mlp::num_params).sum();
    let mut flat = vec![0.0f32; total];
    let n_dec: usize = episodes.iter().map(|e| e.gates.len()).sum();
    if n_dec == 0 {
        return (flat, f64::NAN, f64::NAN);
    }
    let nf = n_dec as f64;
    let (mut ent, mut esc) = (0.0, 0.0);
    let mut offset = 0;
    for (gi, gate) in gates.iter().enumerate() {
        let mut x = Vec::new();
        let mut acts = Vec::new();
        let mut a_rows = Vec::new();
        let mut base = 0;
        for e in episodes {
            for (row, rec) in &e.gates {
                if rec.gate == gi {
                    x.extend_from_slice(&rec.input);
                    acts.push(rec.escalated);
                    a_rows.push(adv[base + row]);
                }
            }
            base += e.decisions.returns.len();
        }
        let rows = acts.len();
        let m = gate.num_params();
        if rows > 0 {
            let mut tape = grad::Tape::new();
            let z = grad::forward(gate, &x, rows, &mut tape).to_vec();
            let mut dout = vec![0.0f32; rows];
            for r in 0..rows {
                let u = z[r] as f64 / temperature;
                let p = sigmoid(u);
                let a = if acts[r] { 1.0 } else { 0.0 };
                let h = -(p * p.max(1e-300).ln() + (1.0 - p) * (1.0 - p).max(1e-300).ln());
                ent += h;
                esc += a;
                let dlogp = (a - p) / temperature;
                let dh = -u * p * (1.0 - p) / temperature;
                dout[r] = ((-a_rows[r] * dlogp - entropy_coef * dh) / nf) as f32;
            }
            let mut g = grad::MlpGrad::zeros_like(gate);
            grad::backward(gate, &mut tape, &dout, &mut g);
            g.write_flat(&mut flat[offset..offset + m]);
        }
        offset += m;
    }
    (flat, ent / nf, esc / nf)
}

/// A trained cascade: its shape and gate parameters.
#[derive(Clone, Debug)]
pub struct TrainedCascade {
    /// The cascade's parameterisation (deterministic gates).
    pub factory: CascadeFactory,
    /// The flat gate parameters.
    pub params: Vec<f64>,
    /// The trainer kind (`"cem"`, `"reinforce"`, or `"file"` when loaded).
    pub trainer: String,
    /// Metrics of the last training iteration.
    pub last_metrics: Metrics,
    /// Training iterations done.
    pub iters: usize,
}

impl TrainedCascade {
    /// The deterministic cascade, as a concrete agent.
    pub fn cascade(&self) -> Result<Cascade> {
        self.factory.cascade(&self.params)
    }

    /// The deterministic cascade as a boxed agent (for
    /// [`caaps_core::evaluate`]).
    pub fn agent(&self) -> Result<Box<dyn Agent>> {
        Ok(Box::new(self.cascade()?))
    }

    /// Evaluates the deterministic cascade on one episode per seed with
    /// core's [`caaps_core::evaluate`].
    pub fn evaluate(
        &self,
        maker: &EnvMaker,
        seeds: &[u64],
        spec: &RolloutSpec,
    ) -> Result<caaps_core::EvalReport> {
        Ok(caaps_core::evaluate(
            maker,
            || Ok(self.agent()?),
            seeds,
            spec,
        )?)
    }

    /// Writes the gates to `dir` as core model files `gate_{k}.safetensors`
    /// ([`ModelKind::Selector`], output 1), with `meta` plus, in `extra`:
    /// `variant = "cascade_gate"`, `gate`, `num_gates`, `stages` (JSON list
    /// of candidate indices), `gate_cost`, `min_dwell`, `trainer`.
    pub fn save(&self, dir: &Path, meta: &ModelMeta) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| caaps_core::CoreError::io(dir, e))?;
        let gates = self.factory.gates(&self.params)?;
        let stages: Vec<usize> = self.factory.stages.to_vec();
        for (k, g) in gates.iter().enumerate() {
            let mut m = meta.clone();
            m.candidates = Some(self.factory.set.names().to_vec());
            m.extra.insert("variant".into(), "cascade_gate".into());
            m.extra.insert("gate".into(), k.to_string());
            m.extra.insert("num_gates".into(), gates.len().to_string());
            m.extra.insert(
                "stages".into(),
                serde_json::to_string(&stages).unwrap_or_default(),
            );
            m.extra
                .insert("gate_cost".into(), self.factory.gate_cost.to_string());
            m.extra
                .insert("min_dwell".into(), self.factory.min_dwell.to_string());
            m.extra.insert("trainer".into(), self.trainer.clone());
            save_mlp(&gate_path(dir, k), g, ModelKind::Selector, &m)?;
        }
        Ok(())
    }
}

/// The file of gate `k` in a cascade folder.
pub fn gate_path(dir: &Path, k: usize) -> std::path::PathBuf {
    dir.join(format!("gate_{k}.safetensors"))
}

/// Reads a cascade written by [`TrainedCascade::save`] for `task`'s
/// candidates: stages, gate cost and dwell come from the files, and every
/// gate's shape is checked against the task.
pub fn load_cascade(dir: &Path, task: &SelectorTask) -> Result<TrainedCascade> {
    let bad = |reason: String| CascadeError::Model {
        path: dir.display().to_string(),
        reason,
    };
    let (g0, kind, meta) = load_mlp(&gate_path(dir, 0))?;
    let get = |key: &str| {
        meta.extra
            .get(key)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{key}` missing (not a cascade folder?)")))
    };
    if kind != ModelKind::Selector || get("variant")? != "cascade_gate" {
        return Err(bad("gate_0 is not a cascade gate file".into()));
    }
    let n: usize = get("num_gates")?
        .parse()
        .map_err(|e| bad(format!("num_gates: {e}")))?;
    let stages: Vec<usize> =
        serde_json::from_str(&get("stages")?).map_err(|e| bad(format!("stages: {e}")))?;
    let gate_cost: f64 = get("gate_cost")?
        .parse()
        .map_err(|e| bad(format!("gate_cost: {e}")))?;
    let min_dwell: usize = get("min_dwell")?
        .parse()
        .map_err(|e| bad(format!("min_dwell: {e}")))?;
    if stages.len() != n + 1 {
        return Err(bad(format!("{} stages for {n} gates", stages.len())));
    }
    let cfg = CascadeConfig {
        stages: Some(stages),
        gate_hidden: g0.hidden().to_vec(),
        charge_gates: gate_cost > 0.0,
        min_dwell,
    };
    let mut factory = CascadeFactory::new(&cfg, task)?;
    factory.gate_cost = gate_cost;
    let mut gates = vec![g0];
    for k in 1..n {
        gates.push(load_mlp(&gate_path(dir, k))?.0);
    }
    let mut templates = Vec::with_capacity(n);
    let mut params = Vec::new();
    for (k, g) in gates.into_iter().enumerate() {
        let t = &factory.gate_templates[k];
        if g.obs_dim() != t.obs_dim() || g.out_dim() != 1 || g.hidden() != t.hidden() {
            return Err(bad(format!(
                "gate {k} has input {} and hidden {:?}; the task needs input {} and hidden {:?}",
                g.obs_dim(),
                g.hidden(),
                t.obs_dim(),
                t.hidden()
            )));
        }
        params.extend(g.params_flat());
        templates.push(g);
    }
    // The files' own normalisers are what the gates were trained with.
    factory.gate_templates = templates.into();
    Ok(TrainedCascade {
        factory,
        params,
        trainer: meta
            .extra
            .get("trainer")
            .cloned()
            .unwrap_or_else(|| "file".into()),
        last_metrics: Metrics::new(),
        iters: 0,
    })
}

/// Trains the gates of the cascade `cfg` on `task` with `trainer` (CEM on
/// the black-box objective, or REINFORCE with stochastic gates), run by
/// core's [`Executor`] with run seed `seed`. With `checkpoint` the run
/// checkpoints every iteration and resumes from the file if it exists;
/// with `metrics` every iteration's metrics go to that JSON-lines file.
///
/// CEM evaluates its population with rayon's global pool; results depend
/// on the seed only.
pub fn train_cascade(
    cfg: &CascadeConfig,
    task: &SelectorTask,
    trainer: &CascadeTrainer,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedCascade> {
    cfg.validate()?;
    trainer.validate()?;
    let problem = CascadeTask::new(cfg, task)?;
    match trainer {
        CascadeTrainer::Cem(c) => {
            let objective = problem.objective()?;
            let evaluator = RayonEvaluator::global();
            let bb = BlackBox::new(&objective, &evaluator);
            let cem = Cem::new(c.clone())?;
            let out = executor(Cem::new(c.clone())?, seed, checkpoint, metrics).run(&bb)?;
            Ok(TrainedCascade {
                factory: problem.factory.clone(),
                // Through the gates' f32 weights, so that the parameters are
                // those of the deployed (and saved) cascade.
                params: problem
                    .factory
                    .gates(cem.solution(&out.state))?
                    .iter()
                    .flat_map(Mlp::params_flat)
                    .collect(),
                trainer: "cem".into(),
                last_metrics: out.last_metrics,
                iters: out.iters,
            })
        }
        CascadeTrainer::Reinforce(r) => {
            let out = executor(CascadeReinforce::new(r.clone())?, seed, checkpoint, metrics)
                .run(&problem)?;
            Ok(TrainedCascade {
                factory: problem.factory.clone(),
                params: out.state.params(),
                trainer: "reinforce".into(),
                last_metrics: out.last_metrics,
                iters: out.iters,
            })
        }
    }
}

pub(crate) fn executor<T: Trainer>(
    t: T,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Executor<T> {
    let mut e = Executor::new(t, seed);
    if let Some(c) = checkpoint {
        e = e.checkpoint(c, 1);
    }
    if let Some(m) = metrics {
        e = e.observe(JsonlObserver::new(m));
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Finite differences of the gate REINFORCE loss against
    /// [`gate_gradient`].
    #[test]
    fn gate_gradient_matches_finite_differences() {
        let mut r = rng(3);
        let mut gates = vec![
            Mlp::new(3, &[5], 1, Activation::Tanh, Head::Linear),
            Mlp::new(3, &[], 1, Activation::Tanh, Head::Linear),
        ];
        for g in &mut gates {
            g.init_normal(&mut r);
        }
        let mut ep = CascadeEpisode::default();
        let rows = 6;
        ep.decisions.returns = vec![0.0; rows];
        for row in 0..rows {
            for gate in 0..2 {
                if gate == 1 && row % 2 == 0 {
                    continue;
                }
                ep.gates.push((
                    row,
                    GateRecord {
                        gate,
                        input: (0..3).map(|_| r.random::<f32>() * 2.0 - 1.0).collect(),
                        escalated: r.random::<bool>(),
                    },
                ));
            }
        }
        let adv: Vec<f64> = (0..rows).map(|_| r.random::<f64>() - 0.5).collect();
        let (t, beta) = (0.8, 0.05);
        let eps = [ep];
        let (g, _, _) = gate_gradient(&gates, &eps, &adv, t, beta);
        let n = eps[0].gates.len() as f64;
        let loss = |gs: &[Mlp]| -> f64 {
            let mut l = 0.0;
            for (row, rec) in &eps[0].gates {
                let z = grad::forward(&gs[rec.gate], &rec.input, 1, &mut grad::Tape::new())[0]
                    as f64
                    / t;
                let p = sigmoid(z);
                let lp = if rec.escalated {
                    p.ln()
                } else {
                    (1.0 - p).ln()
                };
                let h = -(p * p.ln() + (1.0 - p) * (1.0 - p).ln());
                l += -adv[*row] * lp - beta * h;
            }
            l / n
        };
        let mut k = 0;
        let mut worst = 0.0f64;
        for gi in 0..2 {
            let m = gates[gi].num_params();
            let mut p = vec![0.0f32; m];
            grad::read_params(&gates[gi], &mut p);
            for j in 0..m {
                let e = 2e-3f32;
                let mut gs = gates.clone();
                let mut q = p.clone();
                q[j] += e;
                grad::write_params(&mut gs[gi], &q);
                let lp = loss(&gs);
                q[j] -= 2.0 * e;
                grad::write_params(&mut gs[gi], &q);
                let lm = loss(&gs);
                let fd = (lp - lm) / (2.0 * e as f64);
                worst = worst.max((fd - g[k + j] as f64).abs() / (1.0 + fd.abs()));
            }
            k += m;
        }
        assert!(worst < 2e-3, "worst relative error {worst}");
    }

    #[test]
    fn sigmoid_is_stable() {
        assert_eq!(sigmoid(0.0), 0.5);
        assert!(sigmoid(-800.0) >= 0.0 && sigmoid(-800.0) < 1e-300);
        assert_eq!(sigmoid(800.0), 1.0);
    }
}
