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

use crate::agent::Agent;
use crate::env::{Env, EnvMaker};
use crate::error::{CoreError, Result};
use crate::math::Summary;
use crate::rng::{derive_seed, rng};

/// Seed stream for the agent's own randomness within an episode.
use crate::streams::ROLLOUT_AGENT as STREAM_AGENT;

/// How an episode is scored.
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
    pub fn validate(&self) -> Result<()> {
        if !self.w.is_finite() || self.w < 0.0 {
            return Err(CoreError::config(
                "w",
                format!("{} is not a finite non-negative weight", self.w),
            ));
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(CoreError::config(
                "gamma",
                format!("{} is not in (0, 1]", self.gamma),
            ));
        }
        if !self.switch_penalty.is_finite() || self.switch_penalty < 0.0 {
            return Err(CoreError::config(
                "switch_penalty",
                format!(
                    "{} is not a finite non-negative penalty",
                    self.switch_penalty
                ),
            ));
        }
        if self.max_steps == Some(0) {
            return Err(CoreError::config("max_steps", "must be at least 1"));
        }
        Ok(())
    }
}

/// What one episode gave.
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

/// One step of a recorded episode (for plots of which candidate acted).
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
pub fn run_episode(
    env: &mut dyn Env,
    agent: &mut dyn Agent,
    seed: u64,
    spec: &RolloutSpec,
    mut record: Option<&mut Vec<StepRecord>>,
) -> Result<EpisodeStats> {
    let mut agent_rng = rng(derive_seed(seed, STREAM_AGENT, 0));
    let k = agent.num_candidates();
    let mut st = EpisodeStats {
        usage: vec![0; k],
        ..Default::default()
    };
    let mut action = vec![0.0; env.action_space().flat_dim()];
    let mut obs = env.reset(Some(seed)).to_vec();
    agent.begin_episode(&mut agent_rng);
    let mut discount = 1.0;
    let mut prev: Option<usize> = None;
    let limit = spec.max_steps.unwrap_or(usize::MAX);
    while st.length < limit {
        let d = agent.act(&obs, &mut action, &mut agent_rng);
        if d.candidate >= st.usage.len() {
            st.usage.resize(d.candidate + 1, 0);
        }
        st.usage[d.candidate] += 1;
        let switched = prev.is_some_and(|p| p != d.candidate);
        if switched {
            st.switches += 1;
        }
        prev = Some(d.candidate);
        st.policy_flops += d.policy_flops as f64;
        st.selector_flops += d.selector_flops as f64;
        let step = env.step(&action)?;
        if let Some(rec) = record.as_deref_mut() {
            rec.push(StepRecord {
                obs: obs.clone(),
                action: action.clone(),
                candidate: d.candidate,
                reward: step.reward,
            });
        }
        let aug = spec.augmented_reward(step.reward, d.cost, switched);
        st.task_return += step.reward;
        st.augmented_return += discount * aug;
        discount *= spec.gamma;
        st.length += 1;
        obs.copy_from_slice(step.obs);
        if step.terminated {
            st.terminated = true;
            break;
        }
        if step.truncated {
            break;
        }
    }
    Ok(st)
}

/// Aggregate statistics of many episodes.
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
