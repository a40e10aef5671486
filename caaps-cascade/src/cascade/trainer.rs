//! Training the gates: [`CascadeTask`] (the problem both trainers work on,
//! and the black-box objective CEM maximises), one recorded episode of the
//! stochastic cascade ([`CascadeEpisode`], [`run_cascade_episode`]), and
//! REINFORCE on the gates ([`CascadeReinforce`], its state
//! [`CascadeReinforceState`], and its loss gradient [`gate_gradient`]).

use std::sync::Arc;

use caaps_core::rng::{Rng, derive_seed, rng};
use caaps_core::{Agent, EpisodeRecorder, Metrics, Mlp, RolloutObjective, SelectorTask, Trainer};
use caaps_nn::{Adam, AdamConfig, grad};
use caaps_pg::ReinforceConfig;
use caaps_pg::reinforce::{BaselineState, SelectorEpisode, advantages};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::agent::{Cascade, CascadeFactory, GateMode, GateRecord, sigmoid};
use super::params;
use crate::config::CascadeConfig;
use crate::error::{CascadeError, Result};

use caaps_core::streams::{CASCADE_AGENT as STREAM_AGENT, CASCADE_ENV as STREAM_ENV};

/// What the cascade trainers work on: the task (environment, candidates,
/// costs, reward weighting, rollouts) and the cascade's shape.
///
/// # Examples
///
/// The objective CEM maximises prefers the gate that escalates exactly
/// when the cheap stage is wrong (`x < 0`) to one that never escalates:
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
/// use caaps_cascade::{CascadeConfig, CascadeTask};
/// use caaps_core::Objective;
///
/// let cfg = CascadeConfig { gate_hidden: vec![], ..Default::default() }; // a linear gate
/// let problem = CascadeTask::new(&cfg, &task)?;
/// let objective = problem.objective()?;
/// assert_eq!(objective.dim(), 3); // weights on (x, action) and a bias
/// let oracle = objective.fitness(&[-10.0, 0.0, 0.0], 1)?; // escalate when x < 0
/// let never = objective.fitness(&[0.0, 0.0, -1.0], 1)?;
/// assert!(oracle > never + 5.0, "{oracle} vs {never}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone)]
pub struct CascadeTask {
    /// The selector task it derives from.
    pub task: SelectorTask,
    /// The cascade's parameterisation.
    pub factory: CascadeFactory,
}

impl CascadeTask {
    /// The cascade of `cfg` over `task` (see the type's example).
    ///
    /// # Errors
    ///
    /// Those of [`CascadeFactory::new`].
    pub fn new(cfg: &CascadeConfig, task: &SelectorTask) -> Result<Self> {
        Ok(CascadeTask {
            task: task.clone(),
            factory: CascadeFactory::new(cfg, task)?,
        })
    }

    /// The black-box objective (deterministic gates): the mean discounted
    /// augmented return of core's [`RolloutObjective`] (see the type's
    /// example).
    ///
    /// # Errors
    ///
    /// [`CascadeError::Core`] for a task spec or rollout count that core
    /// refuses.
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
/// use caaps_cascade::{CascadeConfig, CascadeFactory, run_cascade_episode};
///
/// let f =
///     CascadeFactory::new(&CascadeConfig { gate_hidden: vec![], ..Default::default() }, &task)?;
/// let ep = run_cascade_episode(&task, &mut f.cascade(&[-10.0, 0.0, 0.0])?, 3)?;
/// let d = &ep.decisions;
/// // one decision row per step, one gate decision per row (two stages, one gate)
/// assert_eq!((d.steps.len(), ep.gates.len()), (20, 20));
/// // the dear stage acted exactly where the gate escalated
/// let escalated = ep.gates.iter().filter(|(_, g)| g.escalated).count() as u64;
/// assert_eq!(d.usage[1], escalated);
/// for (row, g) in &ep.gates {
///     assert_eq!(d.choices[*row], usize::from(g.escalated)); // the exit stage
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
///
/// # Errors
///
/// [`CascadeError::Core`] for an environment that cannot be made or
/// refuses a step.
///
/// # Examples
///
/// A gate that escalates exactly when `x < 0` is right at every step:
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
/// use caaps_cascade::{CascadeConfig, CascadeFactory, run_cascade_episode};
///
/// let f =
///     CascadeFactory::new(&CascadeConfig { gate_hidden: vec![], ..Default::default() }, &task)?;
/// let mut oracle = f.cascade(&[-10.0, 0.0, 0.0])?; // logit -10 x
/// let ep = run_cascade_episode(&task, &mut oracle, 5)?;
/// assert_eq!((ep.decisions.length, ep.decisions.task_return), (20, 20.0));
/// for (row, g) in &ep.gates {
///     assert_eq!(g.escalated, ep.decisions.inputs[*row] < 0.0); // the row's x
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run_cascade_episode(
    task: &SelectorTask,
    cascade: &mut Cascade,
    seed: u64,
) -> Result<CascadeEpisode> {
    let mut env = (task.maker)()?;
    let mut r = rng(derive_seed(seed, STREAM_AGENT, 0));
    let sel = task.factory.template.net();
    let od = sel.obs_dim();
    let mut rec = EpisodeRecorder::new(&task.spec, task.factory.set.len());
    let mut ep = CascadeEpisode::default();
    let e = &mut ep.decisions;
    let mut action = vec![0.0; env.action_space().flat_dim()];
    let mut obs = env.reset(Some(derive_seed(seed, STREAM_ENV, 0))).to_vec();
    cascade.begin_episode(&mut r);
    let mut x = vec![0.0f32; od];
    let mut rewards = Vec::new();
    let mut trace = Vec::new();
    while rec.within_limit() {
        trace.clear();
        let (d, ran) = cascade.step(&obs, &mut action, &mut r, Some(&mut trace));
        if ran {
            let row = e.steps.len();
            sel.prepare_input(&obs, &mut x);
            e.inputs.extend_from_slice(&x);
            e.choices.push(d.candidate);
            e.steps.push(rec.length());
            ep.gates.extend(trace.drain(..).map(|g| (row, g)));
        }
        let step = env.step(&action)?;
        rewards.push(rec.step(&d, step.reward).augmented);
        obs.copy_from_slice(step.obs);
        if step.terminated || step.truncated {
            break;
        }
    }
    e.finish(&rec.finish(false), &rewards, task.spec.gamma);
    Ok(ep)
}

/// Everything cascade REINFORCE needs to continue a run.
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
/// use caaps_cascade::{CascadeConfig, CascadeReinforce, CascadeTask};
/// use caaps_core::Executor;
/// use caaps_pg::ReinforceConfig;
///
/// let problem = CascadeTask::new(&CascadeConfig::default(), &task)?;
/// let cfg = ReinforceConfig { iterations: 2, ..Default::default() };
/// let state = Executor::new(CascadeReinforce::new(cfg)?, 0).run(&problem)?.state;
/// assert_eq!((state.iters, state.episodes, state.steps), (2, 16, 16 * 20));
/// assert_eq!(state.gates.len(), 1);
/// assert_eq!(state.params().len(), (2 * 8 + 8) + (8 + 1)); // the [8] gate's
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
    /// The flat gate parameters (for [`CascadeFactory::cascade`]; see the
    /// type's example).
    pub fn params(&self) -> Vec<f64> {
        params::join(&self.gates)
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
///
/// # Examples
///
/// On the sign task of [`crate::train_cascade`]'s example the gates learn
/// to escalate exactly when the cheap stage is wrong:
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
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 1, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{CascadeConfig, CascadeReinforce, CascadeTask, run_cascade_episode};
/// use caaps_core::Executor;
/// use caaps_pg::ReinforceConfig;
///
/// let cfg = CascadeConfig { gate_hidden: vec![], ..Default::default() };
/// let problem = CascadeTask::new(&cfg, &task)?;
/// let reinforce = ReinforceConfig { iterations: 80, learning_rate: 0.05, ..Default::default() };
/// let out = Executor::new(CascadeReinforce::new(reinforce)?, 3).run(&problem)?;
/// assert!(out.last_metrics.get("escalation_rate").is_some());
///
/// // The deterministic cascade of the trained gates, on fresh episodes.
/// let mut cascade = problem.factory.cascade(&out.state.params())?;
/// let mut total = 0.0;
/// for seed in 100..110 {
///     total += run_cascade_episode(&task, &mut cascade, seed)?.decisions.task_return;
/// }
/// assert!(total / 10.0 >= 18.0, "mean return {}", total / 10.0); // of 20
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct CascadeReinforce {
    cfg: ReinforceConfig,
}

impl CascadeReinforce {
    /// A trainer; validates `cfg`.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Pg`] with the rejections of
    /// [`ReinforceConfig::validate`] (the field is named by
    /// [`CascadeError::field`]).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::{CascadeReinforce, GateMode};
    /// use caaps_pg::ReinforceConfig;
    ///
    /// let r = CascadeReinforce::new(ReinforceConfig { temperature: 2.0, ..Default::default() })?;
    /// assert_eq!(r.mode(), GateMode::Stochastic { temperature: 2.0 });
    /// let bad = ReinforceConfig { learning_rate: 0.0, ..Default::default() };
    /// assert_eq!(CascadeReinforce::new(bad).err().unwrap().field(), Some("learning_rate"));
    /// # Ok::<(), caaps_cascade::CascadeError>(())
    /// ```
    pub fn new(cfg: ReinforceConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(CascadeReinforce { cfg })
    }

    /// The training gate mode: Bernoulli gates at `temperature` (see
    /// [`CascadeReinforce::new`]'s example).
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
    type Error = CascadeError;

    fn name(&self) -> &'static str {
        "cascade-reinforce"
    }

    /// The config, less `iterations` (the iteration count).
    fn settings(&self) -> serde_json::Value {
        let mut c = self.cfg.clone();
        c.iterations = 0;
        serde_json::to_value(&c).unwrap_or_default()
    }

    fn max_iters(&self) -> usize {
        self.cfg.iterations
    }

    fn init(&mut self, p: &CascadeTask, rng: &mut Rng) -> Result<Self::State> {
        let mut gates: Vec<Mlp> = p.factory.gate_templates.to_vec();
        for g in &mut gates {
            g.init_orthogonal(self.cfg.init_gain as f32, rng);
        }
        let n = params::num_params(&gates);
        Ok(CascadeReinforceState {
            gates,
            adam: Adam::new(n),
            baseline: BaselineState::new(self.cfg.baseline, &self.cfg, &p.task, rng)?,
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
    ) -> Result<Metrics> {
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
        let mut flat = params::read_f32(&state.gates);
        let adam_cfg = AdamConfig {
            lr: cfg.learning_rate,
            eps: 1e-8,
            ..AdamConfig::default()
        };
        state.adam.step(&adam_cfg, cfg.learning_rate, &mut flat, &g);
        params::write_f32(&mut state.gates, &flat);
        let vloss = state.baseline.learn(&decisions, cfg);
        let bad = if norm.is_finite() {
            state.gates.iter().enumerate().find_map(|(k, g)| {
                g.first_non_finite()
                    .map(|(at, v)| (format!("gate {k} {at}"), v))
            })
        } else {
            Some(("gate_grad_norm".to_string(), norm))
        };
        if let Some((metric, value)) = bad {
            return Err(caaps_core::CoreError::Diverged {
                trainer: "cascade-reinforce".into(),
                iter: state.iters,
                metric,
                value,
                checkpoint: None,
            }
            .into());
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
///
/// # Examples
///
/// One escalation with advantage 1: descending the gradient raises the
/// gate's logit for that input.
///
/// ```
/// use caaps_cascade::{CascadeEpisode, GateRecord, gate_gradient};
/// use caaps_core::{Activation, Head, Mlp};
///
/// let gate = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear); // logit 0: p = 0.5
/// let mut ep = CascadeEpisode::default();
/// ep.decisions.returns = vec![0.0]; // one decision row
/// ep.gates.push((0, GateRecord { gate: 0, input: vec![0.2, 1.0], escalated: true }));
/// let (g, entropy, escalation) = gate_gradient(&[gate], &[ep], &[1.0], 1.0, 0.0);
/// // d loss / d logit = -(1 - p) = -0.5, times the input for the weights
/// assert!(
///     (g[0] + 0.1).abs() < 1e-6 && (g[1] + 0.5).abs() < 1e-6 && (g[2] + 0.5).abs() < 1e-6,
///     "{g:?}"
/// );
/// assert!((entropy - 2f64.ln()).abs() < 1e-9);
/// assert_eq!(escalation, 1.0);
/// ```
pub fn gate_gradient(
    gates: &[Mlp],
    episodes: &[CascadeEpisode],
    adv: &[f64],
    temperature: f64,
    entropy_coef: f64,
) -> (Vec<f32>, f64, f64) {
    let total = params::num_params(gates);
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

#[cfg(test)]
mod tests {
    use super::*;
    use caaps_core::{Activation, Head};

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
}
