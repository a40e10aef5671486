//! REINFORCE (Williams 1992) for the stochastic CAAPS selector, as a core
//! [`Trainer`] on a [`SelectorTask`].
//!
//! The selector scores the candidates; during training the choice is
//! sampled from `softmax(scores / T)` ([`SelectMode::Softmax`], through the
//! same [`MetaPolicy`] that evaluation uses, so `min_dwell` and costs are
//! honoured). Every decision `t` of an episode is credited with the
//! discounted return-to-go of the thesis' augmented reward
//! (`docs/THESIS.md#augmented-reward`),
//! `G_t = sum_{t' >= t} gamma^(t' - t) (r_t' - w p(chosen_t') - s [switched_t'])`.
//! One iteration collects `episodes_per_iter` episodes and takes one Adam
//! step on
//!
//! ```text
//! L = -1/N sum_t (G_t - b_t) log pi(k_t | s_t) - beta 1/N sum_t H(pi(. | s_t))
//! ```
//!
//! with `d log pi(k|s) / d score_j = ([j = k] - p_j) / T` and
//! `dH / d score_j = -p_j (log p_j + H) / T`, back-propagated through the
//! selector MLP, clipped in norm. The baseline `b_t` is one of
//! [`Baseline`]: none, a running mean per time step, or (default) a learned
//! value network on the selector's normalised input and the elapsed
//! fraction of the episode, fitted to standardised returns. Advantages are
//! normalised per batch by default.
//!
//! Episodes of one iteration run in parallel (rayon), each from its own
//! seed drawn from the iteration's generator and collected in order, so
//! the result does not depend on the number of threads.

use caaps_core::rng::{Rng, derive_seed, rng};
use caaps_core::wire::{Wire, WireReader};
use caaps_core::{
    Activation, Agent, Decision, Env, EpisodeRecorder, EpisodeStats, Head, MetaPolicy, Metrics,
    Mlp, MlpSelector, SelectMode, SelectorTask, Trainer,
};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Baseline, ReinforceConfig};
use crate::error::{PgError, Result};
use crate::ppo::ScalarStats;
use caaps_nn::adam::{Adam, AdamConfig};
use caaps_nn::grad::{self, MlpGrad, Tape};

use caaps_core::streams::{REINFORCE_AGENT as STREAM_AGENT, REINFORCE_ENV as STREAM_ENV};

/// One recorded episode of the softmax meta-policy: the decisions the
/// selector took and the return-to-go of each.
///
/// # Examples
///
/// An episode as [`run_selector_episode`] records it, and as the gradient
/// reads it: one input row per decision.
///
/// ```
/// use caaps_pg::reinforce::SelectorEpisode;
///
/// let mut ep = SelectorEpisode {
///     inputs: vec![0.4, -0.2], // two decisions of a one-input selector
///     choices: vec![0, 1],
///     steps: vec![0, 1],
///     usage: vec![1, 1],
///     length: 2,
///     ..Default::default()
/// };
/// ep.finish_returns(&[1.0, 0.5], 0.9); // augmented rewards of the two steps
/// assert!((ep.augmented_return - (1.0 + 0.9 * 0.5)).abs() < 1e-12);
/// assert_eq!(ep.returns.len(), ep.choices.len());
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SelectorEpisode {
    /// Normalised selector inputs, one row of `obs_dim` per decision.
    pub inputs: Vec<f32>,
    /// The candidate chosen at each decision.
    pub choices: Vec<usize>,
    /// The step index of each decision.
    pub steps: Vec<usize>,
    /// Discounted augmented return-to-go from each decision.
    pub returns: Vec<f64>,
    /// Discounted augmented reward from each decision to the next one.
    pub segment_rewards: Vec<f64>,
    /// `gamma^(steps to the next decision)` (0 after the last decision).
    pub segment_discounts: Vec<f64>,
    /// Discounted augmented return of the episode (the objective).
    pub augmented_return: f64,
    /// Undiscounted task return.
    pub task_return: f64,
    /// Steps.
    pub length: usize,
    /// Steps at which each candidate acted.
    pub usage: Vec<u64>,
    /// Steps at which the candidate differed from the previous step's.
    pub switches: u64,
}

impl SelectorEpisode {
    /// Takes the counts of a recorded episode (task return, length, usage,
    /// switches; [`EpisodeRecorder`]) and fills the return fields from its
    /// per-step augmented `rewards` ([`SelectorEpisode::finish_returns`]:
    /// the augmented return is summed backwards, as the returns-to-go are,
    /// not taken from `stats`).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Decision, EpisodeRecorder, RolloutSpec};
    /// use caaps_pg::reinforce::SelectorEpisode;
    ///
    /// let mut rec = EpisodeRecorder::new(&RolloutSpec::default(), 2);
    /// let mut rewards = Vec::new();
    /// for c in [0, 1, 1] {
    ///     let d = Decision { candidate: c, ..Decision::default() };
    ///     rewards.push(rec.step(&d, 1.0).augmented);
    /// }
    /// let mut ep = SelectorEpisode { steps: vec![0, 1], ..Default::default() };
    /// ep.finish(&rec.finish(false), &rewards, 0.5);
    /// assert_eq!((ep.length, ep.task_return, ep.switches), (3, 3.0, 1));
    /// assert_eq!((ep.usage.as_slice(), ep.augmented_return), (&[1, 2][..], 1.75));
    /// ```
    pub fn finish(&mut self, stats: &EpisodeStats, rewards: &[f64], gamma: f64) {
        self.task_return = stats.task_return;
        self.length = stats.length;
        self.usage.clone_from(&stats.usage);
        self.switches = stats.switches;
        self.finish_returns(rewards, gamma);
    }

    /// Fills the return fields (`augmented_return`, `returns`,
    /// `segment_rewards`, `segment_discounts`) from the per-step augmented
    /// rewards of the episode and the decision steps already in `steps`.
    ///
    /// # Examples
    ///
    /// Three steps of reward 1, decisions at steps 0 and 2, `gamma = 0.5`:
    ///
    /// ```
    /// use caaps_pg::reinforce::SelectorEpisode;
    ///
    /// let mut ep = SelectorEpisode { steps: vec![0, 2], ..Default::default() };
    /// ep.finish_returns(&[1.0, 1.0, 1.0], 0.5);
    /// assert_eq!(ep.augmented_return, 1.75); // 1 + 0.5 + 0.25
    /// assert_eq!(ep.returns, [1.75, 1.0]); // return-to-go at each decision
    /// // reward until the next decision, and the discount to it
    /// assert_eq!(
    ///     (ep.segment_rewards.as_slice(), ep.segment_discounts.as_slice()),
    ///     (&[1.5, 1.0][..], &[0.25, 0.0][..])
    /// );
    /// ```
    pub fn finish_returns(&mut self, rewards: &[f64], gamma: f64) {
        let mut to_go = vec![0.0; rewards.len() + 1];
        for t in (0..rewards.len()).rev() {
            to_go[t] = rewards[t] + gamma * to_go[t + 1];
        }
        self.augmented_return = to_go[0];
        self.returns = self.steps.iter().map(|t| to_go[*t]).collect();
        self.segment_rewards.clear();
        self.segment_discounts.clear();
        for i in 0..self.steps.len() {
            let t = self.steps[i];
            let (next, d) = match self.steps.get(i + 1) {
                Some(&t2) => (to_go[t2], gamma.powi((t2 - t) as i32)),
                None => (0.0, 0.0),
            };
            self.segment_rewards.push(to_go[t] - d * next);
            self.segment_discounts.push(d);
        }
    }
}

/// By its bits, field by field ([`caaps_core::wire`]): the hybrid's
/// episodes computed on another MPI rank come back as they were recorded.
///
/// # Examples
///
/// ```
/// use caaps_core::wire::{from_bytes, to_bytes};
/// use caaps_pg::reinforce::SelectorEpisode;
///
/// let ep = SelectorEpisode {
///     inputs: vec![0.1, -0.0],
///     choices: vec![1],
///     steps: vec![0],
///     returns: vec![0.1 + 0.2],
///     augmented_return: 0.1 + 0.2,
///     length: 3,
///     usage: vec![0, 3],
///     ..Default::default()
/// };
/// assert_eq!(from_bytes::<SelectorEpisode>(&to_bytes(&ep))?, ep);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
impl Wire for SelectorEpisode {
    fn encode(&self, out: &mut Vec<u8>) {
        self.inputs.encode(out);
        self.choices.encode(out);
        self.steps.encode(out);
        self.returns.encode(out);
        self.segment_rewards.encode(out);
        self.segment_discounts.encode(out);
        self.augmented_return.encode(out);
        self.task_return.encode(out);
        self.length.encode(out);
        self.usage.encode(out);
        self.switches.encode(out);
    }
    fn decode(r: &mut WireReader<'_>) -> caaps_core::Result<Self> {
        Ok(SelectorEpisode {
            inputs: Vec::decode(r)?,
            choices: Vec::decode(r)?,
            steps: Vec::decode(r)?,
            returns: Vec::decode(r)?,
            segment_rewards: Vec::decode(r)?,
            segment_discounts: Vec::decode(r)?,
            augmented_return: f64::decode(r)?,
            task_return: f64::decode(r)?,
            length: usize::decode(r)?,
            usage: Vec::decode(r)?,
            switches: u64::decode(r)?,
        })
    }
}

/// Runs one episode of `selector` over `task`'s candidates with choice
/// mode `mode`; every draw derives from `seed`.
///
/// # Errors
///
/// [`PgError::Core`] for an environment that cannot be made or refuses a
/// step.
///
/// # Examples
///
/// A selector with zero weights scores the candidates equally, and the
/// argmax takes the first: candidate 0 acts at every step.
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = PolicySet::new(vec![
/// #     ("+1".into(), constant_policy(&[], 1.0)),
/// #     ("-1".into(), constant_policy(&[], -1.0)),
/// # ])?;
/// # let task = SelectorTask::new(
/// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 1, None,
/// # )?;
/// // `task`: the sign task of `Reinforce`'s example (candidate 0 answers
/// // +1, candidate 1 answers -1; reward 1 for the sign of the observation)
/// use caaps_core::SelectMode;
/// use caaps_pg::run_selector_episode;
///
/// let zero = task.factory.template.clone();
/// let ep = run_selector_episode(&task, &zero, SelectMode::Argmax, 7)?;
/// assert_eq!((ep.length, ep.usage.as_slice()), (20, &[20, 0][..]));
/// assert_eq!(ep.choices, [0; 20]); // the selector ran at every step (no dwell)
/// assert!(ep.task_return < 20.0); // +1 is wrong whenever x < 0
/// // the same seed gives the same episode
/// let again = run_selector_episode(&task, &zero, SelectMode::Argmax, 7)?;
/// assert_eq!((again.inputs, again.task_return), (ep.inputs, ep.task_return));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run_selector_episode(
    task: &SelectorTask,
    selector: &MlpSelector,
    mode: SelectMode,
    seed: u64,
) -> Result<SelectorEpisode> {
    let f = &task.factory;
    let mut meta = MetaPolicy::new(selector.clone(), f.set.clone(), f.costs.clone(), mode)
        .with_min_dwell(f.min_dwell)
        .with_decision_period(f.decision_period);
    let mut env: Box<dyn Env> = (task.maker)()?;
    let mut r = rng(derive_seed(seed, STREAM_AGENT, 0));
    let od = selector.net().obs_dim();
    let mut rec = EpisodeRecorder::new(&task.spec, f.set.len());
    let mut ep = SelectorEpisode::default();
    let mut action = vec![0.0; env.action_space().flat_dim()];
    let mut obs = env.reset(Some(derive_seed(seed, STREAM_ENV, 0))).to_vec();
    meta.begin_episode(&mut r);
    let mut x = vec![0.0f32; od];
    let mut rewards = Vec::new();
    while rec.within_limit() {
        let (c, ran) = meta.choose(&obs, &mut r);
        if ran {
            selector.net().prepare_input(&obs, &mut x);
            ep.inputs.extend_from_slice(&x);
            ep.choices.push(c);
            ep.steps.push(rec.length());
        }
        use caaps_core::Policy;
        f.set.get(c).act(&obs, &mut action);
        let step = env.step(&action)?;
        let d = Decision {
            candidate: c,
            cost: f.costs[c],
            ..Decision::default()
        };
        rewards.push(rec.step(&d, step.reward).augmented);
        obs.copy_from_slice(step.obs);
        if step.terminated || step.truncated {
            break;
        }
    }
    ep.finish(&rec.finish(false), &rewards, task.spec.gamma);
    Ok(ep)
}

/// Runs one episode per seed in parallel, results in seed order.
///
/// # Errors
///
/// As [`run_selector_episode`].
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = PolicySet::new(vec![
/// #     ("+1".into(), constant_policy(&[], 1.0)),
/// #     ("-1".into(), constant_policy(&[], -1.0)),
/// # ])?;
/// # let task = SelectorTask::new(
/// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 1, None,
/// # )?;
/// // `task`: the sign task of `Reinforce`'s example (candidate 0 answers
/// // +1, candidate 1 answers -1; reward 1 for the sign of the observation)
/// use caaps_core::SelectMode;
/// use caaps_pg::reinforce::{run_selector_episode, run_selector_episodes};
///
/// let sel = task.factory.template.clone();
/// let mode = SelectMode::Softmax { temperature: 1.0 };
/// let eps = run_selector_episodes(&task, &sel, mode, &[1, 2, 3])?;
/// assert_eq!(eps.len(), 3);
/// let second = run_selector_episode(&task, &sel, mode, 2)?;
/// assert_eq!((&eps[1].choices, eps[1].task_return), (&second.choices, second.task_return));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run_selector_episodes(
    task: &SelectorTask,
    selector: &MlpSelector,
    mode: SelectMode,
    seeds: &[u64],
) -> Result<Vec<SelectorEpisode>> {
    let jobs: Vec<(usize, u64)> = seeds.iter().map(|s| (0, *s)).collect();
    run_member_episodes(task, std::slice::from_ref(selector), mode, &jobs)
}

/// Runs one episode per job `(member, seed)`: member `members[member]`,
/// the episode [`run_selector_episode`] runs with that seed; results in job
/// order, the same whatever the number of threads. Under the task's
/// [`caaps_core::Execution`] (`task.execution`), batched: each worker
/// thread steps a chunk of the jobs in lockstep
/// ([`caaps_core::vector::run_batch_with`], every member's lanes scored
/// at once, each candidate once per step), with the same episodes, to the
/// bit, as one at a time.
///
/// # Errors
///
/// As [`run_selector_episode`]; [`caaps_core::CoreError::Dimension`] for a
/// member index out of range.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = PolicySet::new(vec![
/// #     ("+1".into(), constant_policy(&[], 1.0)),
/// #     ("-1".into(), constant_policy(&[], -1.0)),
/// # ])?;
/// # let task = SelectorTask::new(
/// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 1, None,
/// # )?;
/// use caaps_core::{Execution, SelectMode};
/// use caaps_pg::reinforce::{run_member_episodes, run_selector_episode};
///
/// let mut other = task.factory.template.clone();
/// let mut p = other.params_flat();
/// p.iter_mut().enumerate().for_each(|(i, v)| *v = (i as f64 * 0.37).sin());
/// other.set_params_flat(&p)?;
/// let members = [task.factory.template.clone(), other];
/// let mode = SelectMode::Softmax { temperature: 1.0 };
/// let jobs: Vec<(usize, u64)> = (0..40).map(|i| (i % 2, 100 + i as u64)).collect();
/// let mut task = task;
/// task.factory.min_dwell = 2;
/// task.execution.lanes = 7; // fewer lanes than episodes: lanes are reused
/// let batched = run_member_episodes(&task, &members, mode, &jobs)?;
/// let mut serial_task = task.clone();
/// serial_task.execution = Execution::one_at_a_time();
/// let serial = run_member_episodes(&serial_task, &members, mode, &jobs)?;
/// assert_eq!(batched, serial); // to the bit
/// assert_eq!(batched[3], run_selector_episode(&task, &members[1], mode, 103)?);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run_member_episodes(
    task: &SelectorTask,
    members: &[MlpSelector],
    mode: SelectMode,
    jobs: &[(usize, u64)],
) -> Result<Vec<SelectorEpisode>> {
    if let Some((m, _)) = jobs.iter().find(|(m, _)| *m >= members.len()) {
        return Err(caaps_core::CoreError::Dimension {
            what: "members for the episodes".into(),
            expected: members.len(),
            got: m + 1,
        }
        .into());
    }
    // The batched path tells a decision by the selector's FLOPs charged at
    // it, so it needs selectors that cost something (every real one does).
    let batched = task.execution.batched && members.iter().all(|m| m.net().flops() > 0);
    if !batched {
        return jobs
            .par_iter()
            .with_max_len(1)
            .map(|(m, s)| run_selector_episode(task, &members[*m], mode, *s))
            .collect();
    }
    let chunk = caaps_core::vector::chunk_len(
        jobs.len(),
        task.execution.lanes,
        rayon::current_num_threads(),
    );
    let parts = jobs
        .par_chunks(chunk)
        .with_max_len(1)
        .map(|part| batched_episodes(task, members, mode, part))
        .collect::<Result<Vec<_>>>()?;
    Ok(parts.into_iter().flatten().collect())
}

/// One chunk of [`run_member_episodes`]' jobs, batched.
fn batched_episodes(
    task: &SelectorTask,
    members: &[MlpSelector],
    mode: SelectMode,
    jobs: &[(usize, u64)],
) -> Result<Vec<SelectorEpisode>> {
    use caaps_core::vector::{BatchEpisode, MetaBatch, VecEnv, run_batch_with};
    let f = &task.factory;
    // The members this chunk uses, as the batch's groups.
    let mut used: Vec<usize> = jobs.iter().map(|(m, _)| *m).collect();
    used.sort_unstable();
    used.dedup();
    let group_of = |m: usize| used.binary_search(&m).expect("a used member");
    let selectors: Vec<MlpSelector> = used.iter().map(|m| members[*m].clone()).collect();
    let mut agent = MetaBatch::new(
        selectors,
        f.set.clone(),
        f.costs.clone(),
        mode,
        f.min_dwell,
        f.decision_period,
    )?;
    let episodes: Vec<BatchEpisode> = jobs
        .iter()
        .map(|(m, s)| BatchEpisode {
            group: group_of(*m),
            env_seed: derive_seed(*s, STREAM_ENV, 0),
            agent_seed: derive_seed(*s, STREAM_AGENT, 0),
        })
        .collect();
    let mut eps: Vec<(SelectorEpisode, Vec<f64>)> = vec![Default::default(); jobs.len()];
    let mut x = vec![0.0f32; f.set.obs_dim()];
    let stats = run_batch_with(
        &mut VecEnv::new(task.maker.clone()),
        &mut agent,
        &episodes,
        &task.spec,
        task.execution.lanes,
        &mut |st| {
            let (ep, rewards) = &mut eps[st.episode];
            if st.decision.selector_flops > 0 {
                members[jobs[st.episode].0]
                    .net()
                    .prepare_input(st.obs, &mut x);
                ep.inputs.extend_from_slice(&x);
                ep.choices.push(st.decision.candidate);
                ep.steps.push(st.t);
            }
            rewards.push(st.recorded.augmented);
        },
    )?;
    Ok(eps
        .into_iter()
        .zip(&stats)
        .map(|((mut ep, rewards), st)| {
            ep.finish(st, &rewards, task.spec.gamma);
            ep
        })
        .collect())
}

/// A learned state-value baseline `V(s, t / horizon)` fitted by least
/// squares to standardised returns.
///
/// # Examples
///
/// Returns that grow with the observation are learnt:
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_pg::reinforce::{SelectorEpisode, ValueBaseline};
///
/// let ep = SelectorEpisode {
///     inputs: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
///     steps: vec![0, 1, 2, 3, 4],
///     returns: vec![-2.0, -1.0, 0.0, 1.0, 2.0],
///     ..Default::default()
/// };
/// let eps = [ep];
/// let mut v = ValueBaseline::new(1, &[8], 5.0, &mut rng(0));
/// let first = v.fit(&eps, 1e-2, 1);
/// let last = v.fit(&eps, 1e-2, 300);
/// assert!(last < 0.1 * first, "{first} -> {last}");
/// let pred = v.predict(&eps);
/// assert_eq!(pred.len(), 5); // one per decision
/// assert!(pred[0] < pred[2] && pred[2] < pred[4], "{pred:?}");
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValueBaseline {
    /// The network: input = normalised observation and elapsed fraction.
    pub net: Mlp,
    /// Its Adam moments.
    pub adam: Adam,
    /// Running statistics of the returns (targets are standardised).
    pub stats: ScalarStats,
    /// Episode horizon used to scale the time input.
    pub horizon: f64,
}

impl ValueBaseline {
    /// A fresh baseline for `obs_dim` inputs (see the type's example).
    pub fn new(obs_dim: usize, hidden: &[usize], horizon: f64, rng: &mut Rng) -> Self {
        let mut net = Mlp::new(obs_dim + 1, hidden, 1, Activation::Tanh, Head::Linear);
        net.init_orthogonal(1.0, rng);
        let n = net.num_params();
        ValueBaseline {
            net,
            adam: Adam::new(n),
            stats: ScalarStats::default(),
            horizon: horizon.max(1.0),
        }
    }

    fn inputs(&self, episodes: &[SelectorEpisode]) -> (Vec<f32>, usize) {
        let od = self.net.obs_dim() - 1;
        let mut x = Vec::new();
        let mut rows = 0;
        for e in episodes {
            for (row, t) in e.inputs.chunks_exact(od).zip(&e.steps) {
                x.extend_from_slice(row);
                x.push((*t as f64 / self.horizon) as f32);
                rows += 1;
            }
        }
        (x, rows)
    }

    /// Predicted returns of every decision of `episodes`, in order (see
    /// the type's example).
    pub fn predict(&self, episodes: &[SelectorEpisode]) -> Vec<f64> {
        let (x, rows) = self.inputs(episodes);
        let mut tape = Tape::new();
        let sd = self.stats.var.sqrt().max(1e-8);
        grad::forward(&self.net, &x, rows, &mut tape)
            .iter()
            .map(|v| self.stats.mean + sd * *v as f64)
            .collect()
    }

    /// Updates the return statistics with `episodes` and takes `epochs`
    /// full-batch Adam steps on the squared error; returns the final loss
    /// (in standardised units; NaN when `episodes` has no decision). See
    /// the type's example.
    pub fn fit(&mut self, episodes: &[SelectorEpisode], lr: f64, epochs: usize) -> f64 {
        let targets: Vec<f64> = episodes
            .iter()
            .flat_map(|e| e.returns.iter().copied())
            .collect();
        if targets.is_empty() {
            return f64::NAN;
        }
        self.stats.update(&targets);
        let sd = self.stats.var.sqrt().max(1e-8);
        let z: Vec<f32> = targets
            .iter()
            .map(|t| ((t - self.stats.mean) / sd) as f32)
            .collect();
        let (x, rows) = self.inputs(episodes);
        let mut tape = Tape::new();
        let mut g = MlpGrad::zeros_like(&self.net);
        let n = self.net.num_params();
        let (mut flat_g, mut flat_p) = (vec![0.0f32; n], vec![0.0f32; n]);
        let cfg = AdamConfig {
            lr,
            ..AdamConfig::default()
        };
        let mut loss = 0.0;
        let mut dout = vec![0.0f32; rows];
        for _ in 0..epochs {
            let y = grad::forward(&self.net, &x, rows, &mut tape);
            loss = 0.0;
            for ((d, yv), zv) in dout.iter_mut().zip(y).zip(&z) {
                let e = yv - zv;
                loss += (e as f64) * (e as f64);
                *d = 2.0 * e / rows as f32;
            }
            loss /= rows as f64;
            g.zero();
            grad::backward(&self.net, &mut tape, &dout, &mut g);
            g.write_flat(&mut flat_g);
            grad::clip_grad_norm(&mut flat_g, 1.0);
            grad::read_params(&self.net, &mut flat_p);
            self.adam.step(&cfg, lr, &mut flat_p, &flat_g);
            grad::write_params(&mut self.net, &flat_p);
        }
        loss
    }
}

/// The baseline's state.
///
/// # Examples
///
/// ```
/// use caaps_pg::ReinforceConfig;
/// use caaps_pg::reinforce::{BaselineState, SelectorEpisode};
///
/// let ep = |returns: Vec<f64>| SelectorEpisode {
///     steps: (0..returns.len()).collect(),
///     returns,
///     ..Default::default()
/// };
/// let batch = [ep(vec![3.0, 1.0]), ep(vec![5.0, 3.0])];
/// assert_eq!(BaselineState::None.predict(&batch), [0.0; 4]);
///
/// let cfg = ReinforceConfig::default(); // baseline_decay 0.9
/// let mut mean = BaselineState::Mean(Vec::new());
/// // before it has seen a step, the batch's own mean at that step stands in
/// assert_eq!(mean.predict(&batch), [4.0, 2.0, 4.0, 2.0]);
/// mean.learn(&batch, &cfg);
/// let next = [ep(vec![14.0, 2.0])];
/// mean.learn(&next, &cfg); // 0.9 * 4 + 0.1 * 14, 0.9 * 2 + 0.1 * 2
/// let p = mean.predict(&next);
/// assert!((p[0] - 5.0).abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum BaselineState {
    /// No baseline.
    None,
    /// Running mean of the return per time step (`None`: not seen yet).
    Mean(Vec<Option<f64>>),
    /// A learned value network.
    Value(Box<ValueBaseline>),
}

impl BaselineState {
    /// A fresh baseline of kind `kind`.
    ///
    /// # Errors
    /// A value baseline builds the task's environment (for its time
    /// limit): that environment's construction error.
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = PolicySet::new(vec![
    /// #     ("+1".into(), constant_policy(&[], 1.0)),
    /// #     ("-1".into(), constant_policy(&[], -1.0)),
    /// # ])?;
    /// # let task = SelectorTask::new(
    /// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 1, None,
    /// # )?;
    /// // `task`: the sign task of `Reinforce`'s example (candidate 0 answers
    /// // +1, candidate 1 answers -1; reward 1 for the sign of the observation)
    /// use caaps_core::rng::rng;
    /// use caaps_pg::reinforce::BaselineState;
    /// use caaps_pg::{Baseline, ReinforceConfig};
    ///
    /// let cfg = ReinforceConfig::default();
    /// let b = BaselineState::new(Baseline::Value, &cfg, &task, &mut rng(0))?;
    /// // the time input is scaled by the episode limit, Sign-v0's 20 steps
    /// assert!(matches!(b, BaselineState::Value(v) if v.horizon == 20.0));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(
        kind: Baseline,
        cfg: &ReinforceConfig,
        task: &SelectorTask,
        rng: &mut Rng,
    ) -> caaps_core::Result<Self> {
        Ok(match kind {
            Baseline::None => BaselineState::None,
            Baseline::Mean => BaselineState::Mean(Vec::new()),
            Baseline::Value => {
                let env = (task.maker)()?;
                let horizon = task
                    .spec
                    .max_steps
                    .or(env.max_episode_steps())
                    .unwrap_or(1000) as f64;
                BaselineState::Value(Box::new(ValueBaseline::new(
                    task.factory.template.net().obs_dim(),
                    &cfg.value_hidden,
                    horizon,
                    rng,
                )))
            }
        })
    }

    /// Baseline values of every decision of `episodes`, in order (see the
    /// type's example).
    pub fn predict(&self, episodes: &[SelectorEpisode]) -> Vec<f64> {
        match self {
            BaselineState::None => vec![0.0; episodes.iter().map(|e| e.returns.len()).sum()],
            BaselineState::Mean(m) => {
                // Before a step has been seen, the batch's own mean at that
                // step stands in.
                let batch = step_means(episodes);
                episodes
                    .iter()
                    .flat_map(|e| e.steps.iter())
                    .map(|t| {
                        m.get(*t)
                            .copied()
                            .flatten()
                            .unwrap_or_else(|| batch[*t].unwrap_or(0.0))
                    })
                    .collect()
            }
            BaselineState::Value(v) => v.predict(episodes),
        }
    }

    /// Learns from `episodes` (after their advantages were computed);
    /// returns the value loss for a value baseline, NaN for the others (see
    /// the type's example).
    pub fn learn(&mut self, episodes: &[SelectorEpisode], cfg: &ReinforceConfig) -> f64 {
        match self {
            BaselineState::None => f64::NAN,
            BaselineState::Mean(m) => {
                let batch = step_means(episodes);
                if m.len() < batch.len() {
                    m.resize(batch.len(), None);
                }
                for (mt, bt) in m.iter_mut().zip(&batch) {
                    if let Some(b) = bt {
                        *mt = Some(match mt {
                            Some(old) => cfg.baseline_decay * *old + (1.0 - cfg.baseline_decay) * b,
                            None => *b,
                        });
                    }
                }
                f64::NAN
            }
            BaselineState::Value(v) => v.fit(episodes, cfg.value_learning_rate, cfg.value_epochs),
        }
    }
}

fn step_means(episodes: &[SelectorEpisode]) -> Vec<Option<f64>> {
    let len = episodes
        .iter()
        .flat_map(|e| e.steps.last())
        .map(|t| t + 1)
        .max()
        .unwrap_or(0);
    let mut sum = vec![0.0; len];
    let mut cnt = vec![0usize; len];
    for e in episodes {
        for (t, g) in e.steps.iter().zip(&e.returns) {
            sum[*t] += g;
            cnt[*t] += 1;
        }
    }
    sum.iter()
        .zip(&cnt)
        .map(|(s, c)| (*c > 0).then(|| s / *c as f64))
        .collect()
}

/// The REINFORCE loss gradient with respect to the selector's flat
/// parameters (order of [`Mlp::params_flat`]), for decisions with
/// advantages `adv` (in the order of the episodes' decisions). Returns the
/// gradient and the mean entropy of the choice distribution.
///
/// # Examples
///
/// One decision with advantage 1: descending the gradient raises the
/// chosen candidate's score.
///
/// ```
/// use caaps_core::MlpSelector;
/// use caaps_pg::reinforce::{SelectorEpisode, selector_gradient};
///
/// let sel = MlpSelector::thesis(1, 2); // zero weights: a uniform choice
/// let ep = SelectorEpisode {
///     inputs: vec![0.5],
///     choices: vec![1],
///     steps: vec![0],
///     returns: vec![1.0],
///     ..Default::default()
/// };
/// let (g, entropy) = selector_gradient(&sel, &[ep], &[1.0], 1.0, 0.0);
/// assert_eq!(g.len(), sel.num_params());
/// assert!((entropy - 2f64.ln()).abs() < 1e-6);
/// // the output biases come last: d loss / d bias_k = -(1[k chosen] - p_k) = +-0.5
/// let n = g.len();
/// assert_eq!((g[n - 2], g[n - 1]), (0.5, -0.5));
/// ```
pub fn selector_gradient(
    selector: &MlpSelector,
    episodes: &[SelectorEpisode],
    adv: &[f64],
    temperature: f64,
    entropy_coef: f64,
) -> (Vec<f32>, f64) {
    let net = selector.net();
    let k = net.out_dim();
    let mut x = Vec::new();
    let mut choices = Vec::new();
    for e in episodes {
        x.extend_from_slice(&e.inputs);
        choices.extend_from_slice(&e.choices);
    }
    let rows = choices.len();
    let mut g = MlpGrad::zeros_like(net);
    let mut flat = vec![0.0f32; net.num_params()];
    if rows == 0 {
        return (flat, f64::NAN);
    }
    let mut tape = Tape::new();
    let scores = grad::forward(net, &x, rows, &mut tape).to_vec();
    let mut dout = vec![0.0f32; rows * k];
    let nf = rows as f64;
    let mut p = vec![0.0f64; k];
    let mut ent_sum = 0.0;
    for r in 0..rows {
        let s = &scores[r * k..(r + 1) * k];
        let mx = s.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
        let mut z = 0.0;
        for (pi, si) in p.iter_mut().zip(s) {
            *pi = ((*si as f64 - mx) / temperature).exp();
            z += *pi;
        }
        p.iter_mut().for_each(|v| *v /= z);
        let h: f64 = -p
            .iter()
            .map(|v| if *v > 0.0 { v * v.ln() } else { 0.0 })
            .sum::<f64>();
        ent_sum += h;
        let d = &mut dout[r * k..(r + 1) * k];
        for j in 0..k {
            let ind = if j == choices[r] { 1.0 } else { 0.0 };
            let dlogp = (ind - p[j]) / temperature;
            let dh = -p[j] * (p[j].max(1e-300).ln() + h) / temperature;
            d[j] = ((-adv[r] * dlogp - entropy_coef * dh) / nf) as f32;
        }
    }
    grad::backward(net, &mut tape, &dout, &mut g);
    g.write_flat(&mut flat);
    (flat, ent_sum / nf)
}

/// Advantages of every decision, normalised over the batch when asked:
/// `G_t - b_t` for `lambda = 1` (REINFORCE with a baseline), otherwise
/// GAE(`lambda`) over decisions with the baseline as the value function,
/// `A_i = sum_k (gamma lambda)^k delta_(i+k)`,
/// `delta_i = R_i + gamma^(dt) b_(i+1) - b_i` (an actor-critic estimate:
/// less variance, some bias).
///
/// # Examples
///
/// ```
/// use caaps_pg::reinforce::{SelectorEpisode, advantages};
///
/// let ep = SelectorEpisode {
///     steps: vec![0, 1, 2],
///     returns: vec![3.0, 2.0, 1.0],
///     segment_rewards: vec![1.0, 1.0, 1.0],
///     segment_discounts: vec![1.0, 1.0, 0.0],
///     ..Default::default()
/// };
/// let eps = [ep];
/// let b = [0.5, -0.2, 0.3];
/// let mc = advantages(&eps, &b, 1.0, false); // G - b
/// let want = [2.5, 2.2, 0.7];
/// assert!(mc.iter().zip(want).all(|(a, w)| (a - w).abs() < 1e-12), "{mc:?}");
/// let td = advantages(&eps, &b, 0.0, false); // one-step errors R + b' - b
/// assert!((td[0] - (1.0 - 0.2 - 0.5)).abs() < 1e-12);
/// let z = advantages(&eps, &b, 1.0, true); // normalised over the batch
/// assert!(z.iter().sum::<f64>().abs() < 1e-9);
/// ```
pub fn advantages(
    episodes: &[SelectorEpisode],
    baseline: &[f64],
    lambda: f64,
    normalize: bool,
) -> Vec<f64> {
    let mut a: Vec<f64> = if lambda >= 1.0 {
        episodes
            .iter()
            .flat_map(|e| e.returns.iter())
            .zip(baseline)
            .map(|(g, b)| g - b)
            .collect()
    } else {
        let mut out = Vec::with_capacity(baseline.len());
        let mut k = 0;
        for e in episodes {
            let n = e.returns.len();
            let v = &baseline[k..k + n];
            let mut adv = vec![0.0; n];
            let (mut next_v, mut gae) = (0.0, 0.0);
            for i in (0..n).rev() {
                let d = e.segment_discounts[i];
                let delta = e.segment_rewards[i] + d * next_v - v[i];
                gae = delta + d * lambda * gae;
                adv[i] = gae;
                next_v = v[i];
            }
            out.extend(adv);
            k += n;
        }
        out
    };
    if normalize && a.len() > 1 {
        let n = a.len() as f64;
        let m = a.iter().sum::<f64>() / n;
        let sd = (a.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        a.iter_mut().for_each(|v| *v = (*v - m) / (sd + 1e-8));
    }
    a
}

/// One Adam step of the selector on a REINFORCE gradient (clipped);
/// returns the norm before clipping.
pub(crate) fn apply_gradient(
    selector: &mut MlpSelector,
    adam: &mut Adam,
    grad_flat: &mut [f32],
    lr: f64,
    max_grad_norm: f64,
) -> f64 {
    let norm = grad::clip_grad_norm(grad_flat, max_grad_norm);
    let net = selector.net_mut();
    let mut p = vec![0.0f32; net.num_params()];
    grad::read_params(net, &mut p);
    let cfg = AdamConfig {
        lr,
        eps: 1e-8,
        ..AdamConfig::default()
    };
    adam.step(&cfg, lr, &mut p, grad_flat);
    grad::write_params(net, &p);
    norm
}

/// Everything REINFORCE needs to continue a run.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = PolicySet::new(vec![
/// #     ("+1".into(), constant_policy(&[], 1.0)),
/// #     ("-1".into(), constant_policy(&[], -1.0)),
/// # ])?;
/// # let task = SelectorTask::new(
/// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 1, None,
/// # )?;
/// // `task`: the sign task of `Reinforce`'s example (candidate 0 answers
/// // +1, candidate 1 answers -1; reward 1 for the sign of the observation)
/// use caaps_core::Executor;
/// use caaps_pg::{Reinforce, ReinforceConfig};
///
/// let cfg = ReinforceConfig { iterations: 2, ..Default::default() };
/// let state = Executor::new(Reinforce::new(cfg)?, 0).run(&task)?.state;
/// assert_eq!((state.iters, state.episodes, state.steps), (2, 16, 16 * 20));
/// assert_eq!(state.params(), state.selector.params_flat());
/// assert_eq!(state.params().len(), task.num_params());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReinforceState {
    /// The selector being trained.
    pub selector: MlpSelector,
    /// Adam over its parameters.
    pub adam: Adam,
    /// The baseline.
    pub baseline: BaselineState,
    /// Iterations done.
    pub iters: usize,
    /// Episodes collected.
    pub episodes: u64,
    /// Environment steps taken.
    pub steps: u64,
}

impl ReinforceState {
    /// The selector's flat parameters (for [`caaps_core::SelectorFactory`];
    /// see the type's example).
    pub fn params(&self) -> Vec<f64> {
        self.selector.params_flat()
    }
}

/// The REINFORCE trainer.
///
/// Run it with core's [`caaps_core::Executor`] on a [`SelectorTask`]; see
/// the [module docs](self) for the loss.
///
/// # Examples
///
/// On the sign task, whose right selection is known: `x ~ U(-1, 1)` is
/// observed and the reward is 1 when the action has the sign of `x`; one
/// candidate always answers +1, the other -1.
///
/// ```
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// use caaps_core::{CostModel, Executor, PolicySet, RolloutSpec, SelectMode, SelectorTask};
/// use caaps_pg::{Reinforce, ReinforceConfig, run_selector_episode};
/// use std::sync::Arc;
///
/// let set = PolicySet::new(vec![
///     ("+1".into(), constant_policy(&[], 1.0)),
///     ("-1".into(), constant_policy(&[], -1.0)),
/// ])?;
/// let task = SelectorTask::new(
///     &sign_registry(),
///     SignEnv::ID,
///     Arc::new(set),
///     &CostModel::Thesis,
///     RolloutSpec::default(),
///     1,
///     None,
/// )?;
///
/// let cfg = ReinforceConfig { iterations: 30, ..Default::default() }; // 8 episodes each
/// let out = Executor::new(Reinforce::new(cfg)?, 0).run(&task)?;
///
/// // The deployed (argmax) selector picks the right candidate: the reward
/// // at nearly every one of the 20 steps.
/// let mut total = 0.0;
/// for seed in 0..10 {
///     total +=
///         run_selector_episode(&task, &out.state.selector, SelectMode::Argmax, seed)?.task_return;
/// }
/// assert!(total / 10.0 >= 18.5, "mean return {}", total / 10.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Reinforce {
    cfg: ReinforceConfig,
}

impl Reinforce {
    /// A trainer; validates `cfg`.
    ///
    /// # Errors
    ///
    /// Those of [`ReinforceConfig::validate`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::SelectMode;
    /// use caaps_pg::{Reinforce, ReinforceConfig};
    ///
    /// let r = Reinforce::new(ReinforceConfig { temperature: 0.5, ..Default::default() })?;
    /// assert_eq!(r.mode(), SelectMode::Softmax { temperature: 0.5 });
    /// assert_eq!(r.config().iterations, 100);
    /// let bad = ReinforceConfig { episodes_per_iter: 0, ..Default::default() };
    /// assert_eq!(Reinforce::new(bad).err().unwrap().field(), Some("episodes_per_iter"));
    /// # Ok::<(), caaps_pg::PgError>(())
    /// ```
    pub fn new(cfg: ReinforceConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Reinforce { cfg })
    }

    /// The configuration (see [`Reinforce::new`]'s example).
    pub fn config(&self) -> &ReinforceConfig {
        &self.cfg
    }

    /// The choice mode used in training: the softmax of the scores at
    /// `temperature` (see [`Reinforce::new`]'s example).
    pub fn mode(&self) -> SelectMode {
        SelectMode::Softmax {
            temperature: self.cfg.temperature,
        }
    }
}

/// A selector of `task`'s shape, orthogonally initialised with output gain
/// `gain` (near-uniform choice for a small gain).
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = PolicySet::new(vec![
/// #     ("+1".into(), constant_policy(&[], 1.0)),
/// #     ("-1".into(), constant_policy(&[], -1.0)),
/// # ])?;
/// # let task = SelectorTask::new(
/// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 1, None,
/// # )?;
/// // `task`: the sign task of `Reinforce`'s example (candidate 0 answers
/// // +1, candidate 1 answers -1; reward 1 for the sign of the observation)
/// use caaps_core::rng::rng;
/// use caaps_core::{ForwardBuf, Selector};
/// use caaps_pg::reinforce::init_selector;
///
/// let sel = init_selector(&task, 0.01, &mut rng(0));
/// assert_eq!(sel.num_params(), task.num_params());
/// let mut scores = [0.0f32; 2];
/// sel.scores(&[0.7], &mut ForwardBuf::default(), &mut scores);
/// assert!((scores[0] - scores[1]).abs() < 0.1); // near-uniform choice
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn init_selector(task: &SelectorTask, gain: f64, rng: &mut Rng) -> MlpSelector {
    let mut s = task.factory.template.clone();
    s.net_mut().init_orthogonal(gain as f32, rng);
    s
}

pub(crate) fn refresh_norm(s: &mut MlpSelector) {
    if let Some(n) = &mut s.net_mut().norm {
        n.refresh();
    }
}

impl Trainer for Reinforce {
    /// A baseline without a value function has no value loss (NaN).
    fn metric_may_be_undefined(&self, name: &str) -> bool {
        name == "value_loss"
    }
    type Problem = SelectorTask;
    type State = ReinforceState;
    type Error = PgError;

    fn name(&self) -> &'static str {
        "reinforce"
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

    fn init(&mut self, task: &SelectorTask, rng: &mut Rng) -> Result<ReinforceState, PgError> {
        let selector = init_selector(task, self.cfg.init_gain, rng);
        let n = selector.num_params();
        Ok(ReinforceState {
            selector,
            adam: Adam::new(n),
            baseline: BaselineState::new(self.cfg.baseline, &self.cfg, task, rng)?,
            iters: 0,
            episodes: 0,
            steps: 0,
        })
    }

    fn next_iter(
        &mut self,
        task: &SelectorTask,
        state: &mut ReinforceState,
        rng: &mut Rng,
    ) -> Result<Metrics, PgError> {
        let cfg = &self.cfg;
        refresh_norm(&mut state.selector);
        let seeds: Vec<u64> = (0..cfg.episodes_per_iter).map(|_| rng.random()).collect();
        let eps = run_selector_episodes(task, &state.selector, self.mode(), &seeds)?;
        let base = state.baseline.predict(&eps);
        let adv = advantages(&eps, &base, cfg.gae_lambda, cfg.normalize_advantage);
        let (mut g, entropy) = selector_gradient(
            &state.selector,
            &eps,
            &adv,
            cfg.temperature,
            cfg.entropy_coef,
        );
        let norm = apply_gradient(
            &mut state.selector,
            &mut state.adam,
            &mut g,
            cfg.learning_rate,
            cfg.max_grad_norm,
        );
        let vloss = state.baseline.learn(&eps, cfg);
        if let Some((metric, value)) = (!norm.is_finite())
            .then(|| ("grad_norm".to_string(), norm))
            .or_else(|| state.selector.net().first_non_finite())
        {
            return Err(caaps_core::CoreError::Diverged {
                trainer: "reinforce".into(),
                iter: state.iters,
                metric,
                value,
                checkpoint: None,
            }
            .into());
        }
        state.iters += 1;
        state.episodes += eps.len() as u64;
        let steps: usize = eps.iter().map(|e| e.length).sum();
        state.steps += steps as u64;
        Ok(episode_metrics(&eps)
            .with("entropy", entropy)
            .with("grad_norm", norm)
            .with("value_loss", vloss)
            .with("steps", state.steps as f64))
    }
}

/// Mean objective, task return and candidate usage of a batch of
/// episodes.
pub(crate) fn episode_metrics(eps: &[SelectorEpisode]) -> Metrics {
    let n = eps.len().max(1) as f64;
    let mut m = Metrics::new()
        .with(
            "augmented_return",
            eps.iter().map(|e| e.augmented_return).sum::<f64>() / n,
        )
        .with(
            "task_return",
            eps.iter().map(|e| e.task_return).sum::<f64>() / n,
        );
    let steps: u64 = eps.iter().map(|e| e.length as u64).sum();
    let k = eps.first().map(|e| e.usage.len()).unwrap_or(0);
    for c in 0..k {
        let u: u64 = eps.iter().map(|e| e.usage[c]).sum();
        m.push(&format!("usage_{c}"), u as f64 / steps.max(1) as f64);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// GAE with lambda -> 1 tends to the Monte-Carlo advantage `G - b`.
    #[test]
    fn gae_tends_to_monte_carlo() {
        let ep = SelectorEpisode {
            returns: vec![3.0, 2.0, 1.0],
            segment_rewards: vec![1.0, 1.0, 1.0],
            segment_discounts: vec![1.0, 1.0, 0.0],
            steps: vec![0, 1, 2],
            ..Default::default()
        };
        let b = [0.5, -0.2, 0.3];
        let mc = advantages(std::slice::from_ref(&ep), &b, 1.0, false);
        let gae = advantages(std::slice::from_ref(&ep), &b, 1.0 - 1e-9, false);
        for (x, y) in mc.iter().zip(&gae) {
            assert!((x - y).abs() < 1e-6, "{mc:?} vs {gae:?}");
        }
        let td = advantages(std::slice::from_ref(&ep), &b, 0.0, false);
        assert!((td[0] - (1.0 - 0.2 - 0.5)).abs() < 1e-12);
    }

    /// Recorded episodes (softmax, the sign task) through the wire
    /// encoding: every field back to the bit, and a record cut short or
    /// read as another type refused.
    #[test]
    fn selector_episodes_round_trip_to_the_bit() {
        use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
        use caaps_core::wire::{from_bytes, to_bytes};
        use caaps_core::{CostModel, PolicySet, RolloutSpec};
        let set = PolicySet::new(vec![
            ("+1".into(), constant_policy(&[], 1.0)),
            ("-1".into(), constant_policy(&[], -1.0)),
        ])
        .unwrap();
        let spec = RolloutSpec {
            w: 0.3,
            ..Default::default()
        };
        let task = SelectorTask::new(
            &sign_registry(),
            SignEnv::ID,
            std::sync::Arc::new(set),
            &CostModel::Thesis,
            spec,
            1,
            None,
        )
        .unwrap();
        let mut sel = task.factory.template.clone();
        sel.net_mut().init_orthogonal(1.0, &mut rng(3));
        let mode = SelectMode::Softmax { temperature: 0.7 };
        let mut eps = run_selector_episodes(&task, &sel, mode, &[1, 2, 3]).unwrap();
        eps[0].returns[0] = -0.0;
        eps[1].inputs[0] = f32::from_bits(1);
        assert!(eps.iter().all(|e| !e.choices.is_empty() && e.length > 0));
        let bytes = to_bytes(&eps);
        let back: Vec<SelectorEpisode> = from_bytes(&bytes).unwrap();
        assert_eq!(back, eps);
        let bits = |v: &[SelectorEpisode]| -> Vec<u64> {
            v.iter()
                .flat_map(|e| {
                    e.returns
                        .iter()
                        .chain(&e.segment_rewards)
                        .chain(&e.segment_discounts)
                        .chain([&e.augmented_return, &e.task_return])
                        .map(|x| x.to_bits())
                        .chain(e.inputs.iter().map(|x| u64::from(x.to_bits())))
                })
                .collect()
        };
        assert_eq!(bits(&back), bits(&eps));
        assert!(from_bytes::<Vec<SelectorEpisode>>(&bytes[..bytes.len() - 1]).is_err());
        assert!(from_bytes::<Vec<EpisodeStats>>(&bytes).is_err());
    }

    /// Finite differences of the REINFORCE loss (score-function term and
    /// entropy bonus, with temperature) against `selector_gradient`.
    #[test]
    fn selector_gradient_matches_finite_differences() {
        let mut sel = MlpSelector::thesis(3, 3);
        sel.net_mut().init_orthogonal(1.0, &mut rng(4));
        let mut r = rng(5);
        let rows = 10;
        let ep = SelectorEpisode {
            inputs: (0..rows * 3)
                .map(|_| r.random::<f32>() * 2.0 - 1.0)
                .collect(),
            choices: (0..rows).map(|_| r.random_range(0..3)).collect(),
            steps: (0..rows).collect(),
            returns: vec![0.0; rows],
            ..Default::default()
        };
        let adv: Vec<f64> = (0..rows).map(|_| r.random::<f64>() - 0.5).collect();
        let (t, beta) = (0.7, 0.1);
        let eps = [ep];
        let (g, _) = selector_gradient(&sel, &eps, &adv, t, beta);
        let loss = |s: &MlpSelector| -> f64 {
            let net = s.net();
            let y = grad::forward(net, &eps[0].inputs, rows, &mut Tape::new()).to_vec();
            let mut l = 0.0;
            for rr in 0..rows {
                let sc: Vec<f64> = y[rr * 3..rr * 3 + 3]
                    .iter()
                    .map(|v| *v as f64 / t)
                    .collect();
                let m = sc.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let z: f64 = sc.iter().map(|v| (v - m).exp()).sum();
                let lp: Vec<f64> = sc.iter().map(|v| v - m - z.ln()).collect();
                let h: f64 = -lp.iter().map(|v| v.exp() * v).sum::<f64>();
                l += -adv[rr] * lp[eps[0].choices[rr]] - beta * h;
            }
            l / rows as f64
        };
        let mut p = vec![0.0f32; sel.num_params()];
        grad::read_params(sel.net(), &mut p);
        let e = 2e-3f32;
        let mut worst = 0.0f64;
        for k in 0..p.len() {
            let mut s2 = sel.clone();
            let mut q = p.clone();
            q[k] += e;
            grad::write_params(s2.net_mut(), &q);
            let lp = loss(&s2);
            q[k] -= 2.0 * e;
            grad::write_params(s2.net_mut(), &q);
            let lm = loss(&s2);
            let fd = (lp - lm) / (2.0 * e as f64);
            worst = worst.max((fd - g[k] as f64).abs() / (1.0 + fd.abs()));
        }
        assert!(worst < 2e-3, "worst relative error {worst}");
    }
}
