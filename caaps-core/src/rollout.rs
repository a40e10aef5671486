//! Rollouts and evaluation of agents.
//!
//! Per episode: the task return (undiscounted, what the thesis tables
//! show), the discounted augmented return of the objective
//! `sum_t gamma^t (r_t - w p(chosen_t) - s [switched_t])`
//! (`docs/THESIS.md#augmented-reward`), the length, the
//! FLOPs spent in policies and in the selector, how often each candidate
//! acted and how often the choice switched.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Decision};
use crate::env::{Env, EnvMaker};
#[cfg(doc)]
use crate::error::CoreError;
use crate::error::Result;
use crate::math::Summary;
use crate::rng::{derive_seed, rng};

/// Seed stream for the agent's own randomness within an episode.
use crate::streams::ROLLOUT_AGENT as STREAM_AGENT;

/// How an episode is scored.
///
/// # Examples
///
/// ```
/// use caaps_core::RolloutSpec;
/// let spec = RolloutSpec { w: 2.0, switch_penalty: 0.1, ..RolloutSpec::default() };
/// assert_eq!(spec.gamma, 0.99);
/// // r - w p - s: a reward of 1 at cost 0.25, after a switch.
/// assert!((spec.augmented_reward(1.0, 0.25, true) - 0.4).abs() < 1e-12);
/// // From a config: missing fields take their defaults, unknown ones are refused.
/// let s: RolloutSpec = serde_json::from_str(r#"{"w": 0.5}"#).unwrap();
/// assert_eq!(s, RolloutSpec { w: 0.5, ..RolloutSpec::default() });
/// assert!(serde_json::from_str::<RolloutSpec>(r#"{"weight": 0.5}"#).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RolloutSpec {
    /// Weight of the compute cost in the augmented reward.
    pub w: f64,
    /// Discount of the augmented return.
    pub gamma: f64,
    /// Penalty per switch of the chosen candidate (0: none).
    pub switch_penalty: f64,
    /// Cut episodes after this many steps (besides the env's own limit).
    pub max_steps: Option<usize>,
}

impl Default for RolloutSpec {
    fn default() -> Self {
        RolloutSpec {
            w: 0.0,
            gamma: 0.99,
            switch_penalty: 0.0,
            max_steps: None,
        }
    }
}

impl RolloutSpec {
    /// The augmented reward of one step: `r - w p - s [switched]`.
    #[inline]
    pub fn augmented_reward(&self, reward: f64, cost: f64, switched: bool) -> f64 {
        reward - self.w * cost - if switched { self.switch_penalty } else { 0.0 }
    }

    /// Checks the values.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] naming the field: `w` or `switch_penalty`
    /// negative or not finite, `gamma` outside `(0, 1]`, `max_steps` of 0.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{CoreError, RolloutSpec};
    /// assert!(RolloutSpec::default().validate().is_ok());
    /// let far_sighted = RolloutSpec { gamma: 1.5, ..RolloutSpec::default() };
    /// let e = far_sighted.validate().unwrap_err();
    /// assert!(matches!(&e, CoreError::Config(c) if c.field == "gamma"), "{e}");
    /// assert!(RolloutSpec { w: -1.0, ..RolloutSpec::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        use crate::config::{Interval, in_range, non_negative};
        non_negative("w", self.w)?;
        in_range("gamma", self.gamma, Interval::left_open(0.0, 1.0))?;
        non_negative("switch_penalty", self.switch_penalty)?;
        if let Some(n) = self.max_steps {
            crate::config::at_least_one("max_steps", n)?;
        }
        Ok(())
    }
}

/// What one episode gave.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{RolloutSpec, SinglePolicyAgent, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy};
/// let mut agent = SinglePolicyAgent::new(Arc::new(constant_policy(&[4], -1.0)), 0, 1.0);
/// let ep = run_episode(&mut SignEnv::new(), &mut agent, 5, &RolloutSpec::default(), None)?;
/// assert_eq!((ep.length, ep.terminated), (20, false)); // cut by the time limit
/// assert_eq!(ep.policy_flops, 20.0 * 16.0);
/// assert_eq!((ep.usage.as_slice(), ep.switches), (&[20][..], 0));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    /// Sum of rewards.
    pub task_return: f64,
    /// Discounted augmented return (the objective).
    pub augmented_return: f64,
    /// Number of steps.
    pub length: usize,
    /// Whether it ended in a terminal state (not by the time limit).
    pub terminated: bool,
    /// Total FLOPs spent in policies.
    pub policy_flops: f64,
    /// Total FLOPs spent in the selector.
    pub selector_flops: f64,
    /// Steps at which each candidate acted.
    pub usage: Vec<u64>,
    /// Number of steps at which the candidate differed from the previous
    /// step's.
    pub switches: u64,
}

/// What [`EpisodeRecorder::step`] made of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedStep {
    /// The augmented reward `r - w p - s [switched]`
    /// ([`RolloutSpec::augmented_reward`]).
    pub augmented: f64,
    /// Whether the candidate differs from the previous step's.
    pub switched: bool,
}

/// The bookkeeping every episode loop shares: how often each candidate
/// acted, the switches against the previous step's candidate, the
/// augmented reward of each step, the discounted augmented return (summed
/// forwards, `gamma^t` times the step's augmented reward), the task return,
/// the length and the FLOPs. [`run_episode`] is built on it, and so are the
/// loops that keep more of each step than [`EpisodeStats`] does
/// (REINFORCE's decisions, the cascade's gate decisions, DAgger's
/// collection); each keeps its own extra data.
///
/// # Examples
///
/// ```
/// use caaps_core::{Decision, EpisodeRecorder, RolloutSpec};
/// let spec = RolloutSpec { w: 1.0, gamma: 0.5, switch_penalty: 0.25, max_steps: Some(3) };
/// let mut rec = EpisodeRecorder::new(&spec, 2);
/// let step = |c: usize, cost: f64| Decision { candidate: c, cost, policy_flops: 10, ..Decision::default() };
/// assert_eq!(rec.step(&step(0, 0.5), 1.0).augmented, 0.5); // 1 - 0.5
/// let s = rec.step(&step(1, 0.0), 1.0); // a switch
/// assert_eq!((s.augmented, s.switched), (0.75, true));
/// rec.step(&step(1, 0.0), 1.0);
/// assert!(!rec.within_limit()); // max_steps reached
/// let ep = rec.finish(false);
/// assert_eq!((ep.length, ep.task_return, ep.switches), (3, 3.0, 1));
/// assert_eq!(ep.usage, [1, 2]);
/// assert_eq!(ep.augmented_return, 0.5 + 0.5 * 0.75 + 0.25 * 1.0);
/// assert_eq!(ep.policy_flops, 30.0);
/// ```
#[derive(Clone, Debug)]
pub struct EpisodeRecorder {
    spec: RolloutSpec,
    stats: EpisodeStats,
    prev: Option<usize>,
    discount: f64,
}

impl EpisodeRecorder {
    /// An empty episode scored by `spec` (not validated here), with usage
    /// counts for `candidates` candidates (more are added if a larger
    /// index acts).
    pub fn new(spec: &RolloutSpec, candidates: usize) -> Self {
        EpisodeRecorder {
            spec: *spec,
            stats: EpisodeStats {
                usage: vec![0; candidates],
                ..EpisodeStats::default()
            },
            prev: None,
            discount: 1.0,
        }
    }

    /// Whether another step may be taken under the spec's `max_steps`
    /// (the environment's own limit is its `truncated` flag).
    pub fn within_limit(&self) -> bool {
        self.stats.length < self.spec.max_steps.unwrap_or(usize::MAX)
    }

    /// Steps recorded so far.
    pub fn length(&self) -> usize {
        self.stats.length
    }

    /// Records one step: candidate `d.candidate` acted at cost `d.cost`
    /// with the FLOPs of `d`, and the environment gave `reward`. Returns
    /// the step's augmented reward and whether it switched.
    pub fn step(&mut self, d: &Decision, reward: f64) -> RecordedStep {
        let st = &mut self.stats;
        if d.candidate >= st.usage.len() {
            st.usage.resize(d.candidate + 1, 0);
        }
        st.usage[d.candidate] += 1;
        let switched = self.prev.is_some_and(|p| p != d.candidate);
        if switched {
            st.switches += 1;
        }
        self.prev = Some(d.candidate);
        st.policy_flops += d.policy_flops as f64;
        st.selector_flops += d.selector_flops as f64;
        let augmented = self.spec.augmented_reward(reward, d.cost, switched);
        st.task_return += reward;
        st.augmented_return += self.discount * augmented;
        self.discount *= self.spec.gamma;
        st.length += 1;
        RecordedStep {
            augmented,
            switched,
        }
    }

    /// The episode so far.
    pub fn stats(&self) -> &EpisodeStats {
        &self.stats
    }

    /// The episode's statistics; `terminated`: whether it ended in a
    /// terminal state (not by a time limit).
    pub fn finish(self, terminated: bool) -> EpisodeStats {
        EpisodeStats {
            terminated,
            ..self.stats
        }
    }
}

/// One step of a recorded episode (for plots of which candidate acted).
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{RolloutSpec, SinglePolicyAgent, StepRecord, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy};
/// let mut agent = SinglePolicyAgent::new(Arc::new(constant_policy(&[], 1.0)), 0, 1.0);
/// let mut steps: Vec<StepRecord> = Vec::new();
/// let ep = run_episode(&mut SignEnv::new(), &mut agent, 0, &RolloutSpec::default(), Some(&mut steps))?;
/// assert_eq!(steps.len(), ep.length);
/// assert_eq!(steps.iter().map(|s| s.reward).sum::<f64>(), ep.task_return);
/// // The sign task rewards +1 exactly where the observation is positive.
/// assert!(steps.iter().all(|s| s.action == [1.0] && (s.reward == 1.0) == (s.obs[0] > 0.0)));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// The observation the agent acted on.
    pub obs: Vec<f64>,
    /// The action applied.
    pub action: Vec<f64>,
    /// The candidate that acted.
    pub candidate: usize,
    /// The reward received.
    pub reward: f64,
}

/// Runs one episode of `agent` in `env`, reset with `seed`.
///
/// If `record` is given, every step is appended to it.
///
/// The result depends only on `seed` (the environment's reset and the
/// agent's own draws, [`crate::streams::ROLLOUT_AGENT`]). `spec` is not
/// validated here ([`evaluate`] does it).
///
/// # Errors
///
/// Whatever [`Env::step`] returns: an action of the wrong length or
/// with NaN, a non-finite observation or reward.
///
/// # Panics
///
/// If the environment changes the length of its observation within the
/// episode.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{CoreError, RolloutSpec, SinglePolicyAgent, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy};
/// let agent = |a: f32| SinglePolicyAgent::new(Arc::new(constant_policy(&[], a)), 0, 1.0);
/// let spec = RolloutSpec { w: 0.5, gamma: 1.0, ..RolloutSpec::default() };
/// let mut env = SignEnv::new();
/// let ep = run_episode(&mut env, &mut agent(1.0), 7, &spec, None)?;
/// assert_eq!(ep, run_episode(&mut env, &mut agent(1.0), 7, &spec, None)?); // same seed
/// assert!((ep.augmented_return - (ep.task_return - 0.5 * 20.0)).abs() < 1e-12);
/// // A NaN action is refused by the environment, and the episode with it.
/// let e = run_episode(&mut env, &mut agent(f32::NAN), 7, &spec, None).unwrap_err();
/// assert!(matches!(e, CoreError::NonFinite { .. }), "{e}");
/// # Ok::<(), CoreError>(())
/// ```
pub fn run_episode(
    env: &mut dyn Env,
    agent: &mut dyn Agent,
    seed: u64,
    spec: &RolloutSpec,
    mut record: Option<&mut Vec<StepRecord>>,
) -> Result<EpisodeStats> {
    let mut agent_rng = rng(derive_seed(seed, STREAM_AGENT, 0));
    let mut rec = EpisodeRecorder::new(spec, agent.num_candidates());
    let mut action = vec![0.0; env.action_space().flat_dim()];
    let mut obs = env.reset(Some(seed)).to_vec();
    agent.begin_episode(&mut agent_rng);
    let mut terminated = false;
    while rec.within_limit() {
        let d = agent.act(&obs, &mut action, &mut agent_rng);
        let step = env.step(&action)?;
        if let Some(steps) = record.as_deref_mut() {
            steps.push(StepRecord {
                obs: obs.clone(),
                action: action.clone(),
                candidate: d.candidate,
                reward: step.reward,
            });
        }
        rec.step(&d, step.reward);
        obs.copy_from_slice(step.obs);
        if step.terminated {
            terminated = true;
            break;
        }
        if step.truncated {
            break;
        }
    }
    Ok(rec.finish(terminated))
}

/// Aggregate statistics of many episodes.
///
/// # Examples
///
/// ```
/// use caaps_core::{EpisodeStats, EvalReport};
/// let ep = |ret: f64, usage: Vec<u64>| EpisodeStats {
///     task_return: ret,
///     length: 10,
///     policy_flops: 10.0 * 100.0,
///     selector_flops: 10.0 * 8.0,
///     usage,
///     ..EpisodeStats::default()
/// };
/// let report = EvalReport::from_episodes(vec![ep(1.0, vec![10, 0]), ep(3.0, vec![5, 5])]);
/// assert_eq!(report.task_return.mean, 2.0);
/// assert_eq!(report.usage, [0.75, 0.25]); // fractions of all 20 steps
/// assert_eq!(report.flops_per_step(), 108.0);
/// assert_eq!(report.episodes.len(), 2);
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Task return over episodes.
    pub task_return: Summary,
    /// Augmented return over episodes.
    pub augmented_return: Summary,
    /// Episode length over episodes.
    pub length: Summary,
    /// Policy FLOPs per step, averaged over all evaluation steps.
    pub policy_flops_per_step: f64,
    /// Selector FLOPs per step, averaged over all evaluation steps.
    pub selector_flops_per_step: f64,
    /// Fraction of steps each candidate acted.
    pub usage: Vec<f64>,
    /// Switches per step.
    pub switches_per_step: f64,
    /// The episodes, in seed order.
    pub episodes: Vec<EpisodeStats>,
}

impl EvalReport {
    /// Aggregates episodes.
    pub fn from_episodes(episodes: Vec<EpisodeStats>) -> Self {
        let steps: usize = episodes.iter().map(|e| e.length).sum();
        let steps_f = steps.max(1) as f64;
        let k = episodes.iter().map(|e| e.usage.len()).max().unwrap_or(0);
        let mut usage = vec![0.0; k];
        for e in &episodes {
            for (u, c) in usage.iter_mut().zip(&e.usage) {
                *u += *c as f64;
            }
        }
        usage.iter_mut().for_each(|u| *u /= steps_f);
        let col = |f: fn(&EpisodeStats) -> f64| episodes.iter().map(f).collect::<Vec<_>>();
        EvalReport {
            task_return: Summary::of(&col(|e| e.task_return)),
            augmented_return: Summary::of(&col(|e| e.augmented_return)),
            length: Summary::of(&col(|e| e.length as f64)),
            policy_flops_per_step: episodes.iter().map(|e| e.policy_flops).sum::<f64>() / steps_f,
            selector_flops_per_step: episodes.iter().map(|e| e.selector_flops).sum::<f64>()
                / steps_f,
            usage,
            switches_per_step: episodes.iter().map(|e| e.switches as f64).sum::<f64>() / steps_f,
            episodes,
        }
    }

    /// Total FLOPs per step (policies and selector).
    pub fn flops_per_step(&self) -> f64 {
        self.policy_flops_per_step + self.selector_flops_per_step
    }
}

/// Evaluates the agents made by `make_agent` on one episode per seed, in
/// parallel over episodes (rayon's current pool). Results are in seed order
/// and do not depend on the number of threads.
///
/// # Errors
///
/// [`CoreError::Config`] for an invalid `spec` (before any episode runs);
/// the errors of `maker`, of `make_agent` and of the episodes
/// ([`run_episode`]); and [`CoreError::Interrupted`] when a stop is
/// requested ([`crate::stop`]) before an episode starts.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{Agent, RolloutSpec, SinglePolicyAgent, evaluate};
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// let maker = sign_registry().maker(SignEnv::ID)?;
/// let policy = Arc::new(constant_policy(&[], 1.0));
/// let agent = || Ok(Box::new(SinglePolicyAgent::new(policy.clone(), 0, 1.0)) as Box<dyn Agent>);
/// let seeds: Vec<u64> = (0..8).collect();
/// let report = evaluate(&maker, agent, &seeds, &RolloutSpec::default())?;
/// assert_eq!((report.episodes.len(), report.length.mean), (8, 20.0));
/// assert_eq!((report.usage.as_slice(), report.policy_flops_per_step), (&[1.0][..], 2.0));
/// let bad = RolloutSpec { gamma: 0.0, ..RolloutSpec::default() };
/// assert!(evaluate(&maker, agent, &seeds, &bad).is_err());
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn evaluate<F>(
    maker: &EnvMaker,
    make_agent: F,
    seeds: &[u64],
    spec: &RolloutSpec,
) -> Result<EvalReport>
where
    F: Fn() -> Result<Box<dyn Agent>> + Sync,
{
    spec.validate()?;
    let episodes = seeds
        .par_iter()
        .map(|s| {
            crate::stop::check("evaluation")?;
            let mut env = maker()?;
            let mut agent = make_agent()?;
            run_episode(env.as_mut(), agent.as_mut(), *s, spec, None)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(EvalReport::from_episodes(episodes))
}
