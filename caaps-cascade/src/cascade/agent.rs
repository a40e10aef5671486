//! The cascade as an agent: [`Cascade`] (one step and its accounting,
//! described in the [module docs](crate::cascade)), its [`Agent`] impl,
//! how a gate's output becomes a decision ([`GateMode`]), the record of a
//! gate decision that REINFORCE reads ([`GateRecord`]), and
//! [`CascadeFactory`], which builds cascades of one shape from flat gate
//! parameters (the layout of `params.rs`).

use std::sync::Arc;

use caaps_core::agent::Hold;
use caaps_core::rng::Rng;
use caaps_core::{
    Activation, Agent, AgentFactory, Decision, ForwardBuf, Head, Mlp, Policy, PolicySet,
    RunningNorm, SelectorTask,
};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::params;
use crate::config::CascadeConfig;
use crate::error::{CascadeError, Result};

/// How a gate's output becomes stop or escalate.
///
/// # Examples
///
/// A gate of logit -1 never escalates when it is deterministic; when it is
/// stochastic, it escalates with probability `sigmoid(-1) = 0.27`:
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{Cascade, GateMode};
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Agent, Head, Mlp};
///
/// let mut gate = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
/// gate.layers_mut()[0].b[0] = -1.0; // logit -1: stop
/// let cascade = |mode| {
///     Cascade::new(
///         set.clone(),
///         vec![0, 1].into(),
///         vec![gate.clone()].into(),
///         vec![0.0, 1.0].into(),
///         0.0,
///         mode,
///     )
/// };
///
/// let (mut r, mut a) = (rng(0), [0.0]);
/// let mut det = cascade(GateMode::Deterministic)?;
/// assert!((0..100).all(|_| det.act(&[0.5], &mut a, &mut r).candidate == 0));
///
/// let mut sto = cascade(GateMode::Stochastic { temperature: 1.0 })?;
/// let escalated = (0..2000).filter(|_| sto.act(&[0.5], &mut a, &mut r).candidate == 1).count();
/// let p = escalated as f64 / 2000.0;
/// assert!((p - 0.269).abs() < 0.04, "{p}"); // sigmoid(-1)
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{Cascade, GateMode};
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp};
///
/// let mut gate = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
/// gate.layers_mut()[0].b[0] = 1.0; // always escalate
/// let mut c = Cascade::new(
///     set,
///     vec![0, 1].into(),
///     vec![gate].into(),
///     vec![0.0, 1.0].into(),
///     0.0,
///     GateMode::Deterministic,
/// )?;
/// let (mut trace, mut a) = (Vec::new(), [0.0]);
/// c.step(&[0.3], &mut a, &mut rng(0), Some(&mut trace));
/// assert_eq!(trace.len(), 1); // one gate ran
/// let g = &trace[0];
/// // the gate saw the observation and the cheap stage's action
/// assert_eq!((g.gate, g.input.as_slice(), g.escalated), (0, &[0.3, 1.0][..], true));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct GateRecord {
    /// Which gate decided.
    pub gate: usize,
    /// Its normalised input (observation and stage action).
    pub input: Vec<f32>,
    /// Whether it escalated.
    pub escalated: bool,
}

/// The cascade as an [`Agent`] (see the [module docs](crate::cascade) for one
/// step and its accounting).
///
/// # Examples
///
/// Escalation is not free: a step that reaches the dear stage pays for
/// both stages and the gate.
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{Cascade, GateMode};
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Agent, Head, Mlp};
///
/// // A linear gate on (observation, action) that only has a bias.
/// let gate = |bias: f32| {
///     let mut g = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
///     g.layers_mut()[0].b[0] = bias;
///     g
/// };
/// let costs: Arc<[f64]> = vec![1.0 / 16.0, 1.0].into();
/// let cascade = |bias| {
///     Cascade::new(
///         set.clone(),
///         vec![0, 1].into(),
///         vec![gate(bias)].into(),
///         costs.clone(),
///         0.05,
///         GateMode::Deterministic,
///     )
/// };
/// let (mut r, mut a) = (rng(0), [0.0]);
///
/// let d = cascade(1.0)?.act(&[0.3], &mut a, &mut r); // the gate escalates
/// assert_eq!((d.candidate, a[0]), (1, -1.0)); // the dear stage acted
/// assert_eq!((d.policy_flops, d.selector_flops), (2 + 32, 4));
/// assert!((d.cost - (1.0 / 16.0 + 1.0 + 0.05)).abs() < 1e-12);
///
/// let d = cascade(-1.0)?.act(&[0.3], &mut a, &mut r); // it stops at the cheap stage
/// assert_eq!((d.candidate, a[0], d.policy_flops), (0, 1.0, 2));
/// assert!((d.cost - (1.0 / 16.0 + 0.05)).abs() < 1e-12);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct Cascade<P = Mlp> {
    set: Arc<PolicySet<P>>,
    stages: Arc<[usize]>,
    gates: Arc<[Mlp]>,
    costs: Arc<[f64]>,
    gate_cost: f64,
    mode: GateMode,
    /// The minimum dwell over the exit stage (core's rule, as the
    /// meta-policy's).
    hold: Hold,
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
    ///
    /// # Errors
    ///
    /// [`CascadeError::Config`] (field `stages`) for no stages and a stage
    /// that is not a candidate of `set`, and [`CascadeError::Core`] with
    /// [`caaps_core::CoreError::Dimension`] for a number of gates other
    /// than `stages - 1`, a gate whose input is not observation + action or
    /// whose output is not 1, and `costs` of another length than `set`.
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = Arc::new(PolicySet::new(vec![
    /// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
    /// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
    /// # ])?);
    /// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
    /// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
    /// // `task`: the sign task of `train_cascade`'s example: the cheap stage
    /// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
    /// use caaps_cascade::{Cascade, CascadeError, GateMode};
    /// use caaps_core::{Activation, Head, Mlp};
    ///
    /// let gate = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
    /// let costs: Arc<[f64]> = vec![0.1, 1.0].into();
    /// let c = Cascade::new(
    ///     set.clone(),
    ///     vec![0, 1].into(),
    ///     vec![gate.clone()].into(),
    ///     costs.clone(),
    ///     0.0,
    ///     GateMode::Deterministic,
    /// )?;
    /// assert_eq!((c.stages(), c.gates().len()), (&[0, 1][..], 1));
    ///
    /// // two stages need one gate, not two
    /// let two = vec![gate.clone(), gate].into();
    /// let err = Cascade::new(set, vec![0, 1].into(), two, costs, 0.0, GateMode::Deterministic)
    ///     .unwrap_err();
    /// assert!(matches!(
    ///     err,
    ///     CascadeError::Core(caaps_core::CoreError::Dimension { expected: 1, got: 2, .. })
    /// ));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(
        set: Arc<PolicySet<P>>,
        stages: Arc<[usize]>,
        gates: Arc<[Mlp]>,
        costs: Arc<[f64]>,
        gate_cost: f64,
        mode: GateMode,
    ) -> Result<Self> {
        if stages.is_empty() {
            return Err(CascadeError::Config(caaps_core::ConfigError::other(
                "stages",
                "a cascade needs at least one stage",
            )));
        }
        if let Some(&i) = stages.iter().find(|i| **i >= set.len()) {
            return Err(CascadeError::Config(caaps_core::ConfigError::other(
                "stages",
                format!("stage {i} is not a candidate (the set has {})", set.len()),
            )));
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
            hold: Hold::new(1, 1),
            buf: ForwardBuf::default(),
            raw: vec![0.0; d],
            input: vec![0.0; d],
            out: [0.0],
        })
    }

    /// Keeps every exit stage for at least `d` steps (`d <= 1`: off).
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = Arc::new(PolicySet::new(vec![
    /// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
    /// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
    /// # ])?);
    /// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
    /// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
    /// // `task`: the sign task of `train_cascade`'s example: the cheap stage
    /// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
    /// use caaps_cascade::{Cascade, GateMode};
    /// use caaps_core::rng::rng;
    /// use caaps_core::{Activation, Head, Mlp};
    ///
    /// let mut gate = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
    /// gate.layers_mut()[0].b[0] = 1.0; // always escalate
    /// let mut c = Cascade::new(
    ///     set,
    ///     vec![0, 1].into(),
    ///     vec![gate].into(),
    ///     vec![0.0, 1.0].into(),
    ///     0.0,
    ///     GateMode::Deterministic,
    /// )?
    /// .with_min_dwell(3);
    /// let (mut r, mut a) = (rng(0), [0.0]);
    /// let ran: Vec<bool> = (0..6).map(|_| c.step(&[0.5], &mut a, &mut r, None).1).collect();
    /// // after a switch (here from no stage to the dear one) only the exit
    /// // stage runs for the rest of the dwell; then the cascade runs again
    /// assert_eq!(ran, [true, false, false, true, true, true]);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn with_min_dwell(mut self, d: usize) -> Self {
        self.hold = Hold::new(d, 1);
        self
    }

    /// The stages (candidate indices, cheapest first; see
    /// [`Cascade::new`]'s example).
    pub fn stages(&self) -> &[usize] {
        &self.stages
    }

    /// The gates (see [`Cascade::new`]'s example).
    pub fn gates(&self) -> &[Mlp] {
        &self.gates
    }

    /// One step; gate decisions are appended to `trace` when given.
    /// Returns the decision and whether the cascade ran (false on a step
    /// held by the dwell). See [`GateRecord`]'s example for the trace and
    /// [`Cascade::with_min_dwell`]'s for held steps.
    pub fn step(
        &mut self,
        obs: &[f64],
        action: &mut [f64],
        rng: &mut Rng,
        mut trace: Option<&mut Vec<GateRecord>>,
    ) -> (Decision, bool) {
        if let Some(k) = self.hold.held() {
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
        self.hold.chose(exit);
        (d, true)
    }
}

impl<P: Policy> Agent for Cascade<P> {
    fn num_candidates(&self) -> usize {
        self.set.len()
    }
    fn begin_episode(&mut self, _rng: &mut Rng) {
        self.hold.begin_episode();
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
/// black-box trainers, used with
/// [`RolloutObjective::new`](caaps_core::RolloutObjective::new).
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{CascadeConfig, CascadeFactory};
/// use caaps_core::AgentFactory;
///
/// let factory = CascadeFactory::new(&CascadeConfig::default(), &task)?; // [8] gates
/// assert_eq!((factory.num_gates(), &factory.stages[..]), (1, &[0, 1][..]));
/// // the gate sees (x, action): 2 x 8 + 8 x 1 multiply-adds
/// assert_eq!(factory.gate_flops(), 2 * (2 * 8 + 8));
/// assert_eq!(factory.num_params(), (2 * 8 + 8) + (8 + 1));
/// // charged as its FLOPs over the largest candidate's (32)
/// assert_eq!(factory.gate_cost, 48.0 / 32.0);
///
/// // Zero gate parameters: logit 0, never escalate.
/// let c = factory.cascade(&vec![0.0; factory.num_params()])?;
/// assert_eq!(c.stages(), [0, 1]);
/// assert!(factory.cascade(&[0.0; 3]).is_err()); // the wrong length
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
    ///
    /// # Errors
    ///
    /// Those of [`CascadeConfig::stages_for`] for `task`'s candidates.
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = Arc::new(PolicySet::new(vec![
    /// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
    /// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
    /// # ])?);
    /// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
    /// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
    /// // `task`: the sign task of `train_cascade`'s example: the cheap stage
    /// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
    /// use caaps_cascade::{CascadeConfig, CascadeFactory};
    ///
    /// let cfg = CascadeConfig {
    ///     gate_hidden: vec![],
    ///     charge_gates: false,
    ///     min_dwell: 2,
    ///     ..Default::default()
    /// };
    /// let f = CascadeFactory::new(&cfg, &task)?;
    /// assert_eq!((f.gate_flops(), f.gate_cost, f.min_dwell), (4, 0.0, 2));
    /// let bad = CascadeConfig { stages: Some(vec![1, 0]), ..cfg };
    /// assert_eq!(CascadeFactory::new(&bad, &task).unwrap_err().field(), Some("stages"));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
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

    /// The same factory with another gate mode (REINFORCE trains
    /// stochastic gates; [`GateMode`]'s example shows both).
    pub fn with_mode(mut self, mode: GateMode) -> Self {
        self.mode = mode;
        self
    }

    /// Number of gates (stages - 1; see the type's example).
    pub fn num_gates(&self) -> usize {
        self.gate_templates.len()
    }

    /// FLOPs of one gate evaluation (see the type's example).
    pub fn gate_flops(&self) -> u64 {
        self.gate_templates.first().map_or(0, |g| g.flops())
    }

    /// The gates with parameters `params`.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Core`] with [`caaps_core::CoreError::Dimension`]
    /// when `params` is not [`AgentFactory::num_params`] long.
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = Arc::new(PolicySet::new(vec![
    /// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
    /// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
    /// # ])?);
    /// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
    /// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
    /// // `task`: the sign task of `train_cascade`'s example: the cheap stage
    /// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
    /// use caaps_cascade::{CascadeConfig, CascadeFactory};
    /// use caaps_core::AgentFactory;
    ///
    /// let cfg = CascadeConfig { gate_hidden: vec![], ..Default::default() };
    /// let f = CascadeFactory::new(&cfg, &task)?;
    /// let gates = f.gates(&[-10.0, 0.0, 0.0])?; // weights on (x, action), then the bias
    /// assert_eq!(gates[0].params_flat(), [-10.0, 0.0, 0.0]);
    /// assert!(f.gates(&vec![0.0; f.num_params() + 1]).is_err());
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn gates(&self, params: &[f64]) -> Result<Vec<Mlp>> {
        params::split(&self.gate_templates, params)
    }

    /// The cascade with the given gates (already shaped).
    ///
    /// # Errors
    ///
    /// Those of [`Cascade::new`] (gates of the wrong number or shape).
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = Arc::new(PolicySet::new(vec![
    /// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
    /// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
    /// # ])?);
    /// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
    /// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
    /// // `task`: the sign task of `train_cascade`'s example: the cheap stage
    /// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
    /// use caaps_cascade::{CascadeConfig, CascadeFactory};
    ///
    /// let f = CascadeFactory::new(
    ///     &CascadeConfig { gate_hidden: vec![], ..Default::default() },
    ///     &task,
    /// )?;
    /// let c = f.cascade_from_gates(f.gates(&[-10.0, 0.0, 0.0])?)?;
    /// assert_eq!(c.gates()[0].params_flat(), [-10.0, 0.0, 0.0]);
    /// assert!(f.cascade_from_gates(vec![]).is_err()); // two stages need one gate
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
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

    /// The cascade with parameters `params`, as a concrete type (see the
    /// type's example).
    ///
    /// # Errors
    ///
    /// Those of [`CascadeFactory::gates`] and [`Cascade::new`].
    pub fn cascade(&self, params: &[f64]) -> Result<Cascade> {
        self.cascade_from_gates(self.gates(params)?)
    }
}

impl AgentFactory for CascadeFactory {
    fn num_params(&self) -> usize {
        params::num_params(&self.gate_templates)
    }
    fn build(&self, params: &[f64]) -> caaps_core::Result<Box<dyn Agent>> {
        Ok(Box::new(self.cascade(params)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigmoid_is_stable() {
        assert_eq!(sigmoid(0.0), 0.5);
        assert!(sigmoid(-800.0) >= 0.0 && sigmoid(-800.0) < 1e-300);
        assert_eq!(sigmoid(800.0), 1.0);
    }
}
