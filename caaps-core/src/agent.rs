//! Agents: what acts in an episode, with its compute accounted.
//!
//! An [`Agent`] turns observations into actions and says, for every step,
//! which candidate acted and what the step cost. The plain
//! [`MetaPolicy`] (selector + policy set), a single policy
//! ([`SinglePolicyAgent`]) and the cascade of caaps-cascade are all agents,
//! so rollouts, evaluation, objectives and reports work for every one of
//! them unchanged.

use std::sync::Arc;

use rand::RngExt;

use crate::math::{argmax, softmax};
use crate::mlp::{ForwardBuf, Mlp};
use crate::policy::Policy;
use crate::policy_set::PolicySet;
use crate::rng::Rng;
use crate::selector::{SelectMode, Selector};

/// What one step of an agent did and cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Decision {
    /// The candidate whose action was applied.
    pub candidate: usize,
    /// FLOPs spent in policies this step (for a cascade: every stage run).
    pub policy_flops: u64,
    /// FLOPs spent in the selector (or gates) this step.
    pub selector_flops: u64,
    /// The normalised cost `p` this step is charged (`w * cost` is
    /// subtracted from the reward in the augmented return).
    pub cost: f64,
}

/// Something that acts in an environment and accounts for its compute.
pub trait Agent: Send {
    /// Number of candidates it chooses among (1 for a single policy).
    fn num_candidates(&self) -> usize;
    /// Called at the start of every episode (resets dwell counters and the
    /// like).
    fn begin_episode(&mut self, _rng: &mut Rng) {}
    /// Writes the action for `obs` and says what it cost.
    fn act(&mut self, obs: &[f64], action: &mut [f64], rng: &mut Rng) -> Decision;
}

/// A single policy as an agent (the baselines of the report).
#[derive(Clone, Debug)]
pub struct SinglePolicyAgent<P = Mlp> {
    policy: Arc<P>,
    index: usize,
    cost: f64,
}

impl<P: Policy> SinglePolicyAgent<P> {
    /// Wraps `policy`, reported as candidate `index` with normalised cost
    /// `cost`.
    pub fn new(policy: Arc<P>, index: usize, cost: f64) -> Self {
        SinglePolicyAgent {
            policy,
            index,
            cost,
        }
    }
}

impl<P: Policy> Agent for SinglePolicyAgent<P> {
    fn num_candidates(&self) -> usize {
        self.index + 1
    }
    #[inline]
    fn act(&mut self, obs: &[f64], action: &mut [f64], _rng: &mut Rng) -> Decision {
        self.policy.act(obs, action);
        Decision {
            candidate: self.index,
            policy_flops: self.policy.flops(),
            selector_flops: 0,
            cost: self.cost,
        }
    }
}

/// The CAAPS meta-policy: a selector picks, at every step, which candidate
/// of a policy set acts.
///
/// With `min_dwell = d > 1` a choice is kept for at least `d` steps and the
/// selector is not run in between (hysteresis against oscillation; the
/// skipped selector evaluations are not charged).
#[derive(Clone, Debug)]
pub struct MetaPolicy<S, P = Mlp> {
    selector: S,
    set: Arc<PolicySet<P>>,
    costs: Arc<[f64]>,
    mode: SelectMode,
    min_dwell: usize,
    current: Option<usize>,
    held: usize,
    buf: ForwardBuf,
    scores: Vec<f32>,
    probs: Vec<f32>,
}

impl<S: Selector, P: Policy> MetaPolicy<S, P> {
    /// A meta-policy. `costs` are the normalised costs `p_i` of the
    /// candidates (see [`crate::CostModel`]).
    pub fn new(selector: S, set: Arc<PolicySet<P>>, costs: Arc<[f64]>, mode: SelectMode) -> Self {
        let k = selector.num_candidates();
        MetaPolicy {
            selector,
            set,
            costs,
            mode,
            min_dwell: 1,
            current: None,
            held: 0,
            buf: ForwardBuf::default(),
            scores: vec![0.0; k],
            probs: vec![0.0; k],
        }
    }

    /// Keeps every choice for at least `d` steps (`d <= 1`: no hysteresis).
    pub fn with_min_dwell(mut self, d: usize) -> Self {
        self.min_dwell = d.max(1);
        self
    }

    /// The selector.
    pub fn selector(&self) -> &S {
        &self.selector
    }
    /// The policy set.
    pub fn policy_set(&self) -> &PolicySet<P> {
        &self.set
    }

    /// The choice for `obs`, and whether the selector ran.
    #[inline]
    pub fn choose(&mut self, obs: &[f64], rng: &mut Rng) -> (usize, bool) {
        if let Some(c) = self.current
            && self.held < self.min_dwell
        {
            self.held += 1;
            self.selector.observe(c, false);
            return (c, false);
        }
        self.selector.scores(obs, &mut self.buf, &mut self.scores);
        let k = match self.mode {
            SelectMode::Argmax => argmax(&self.scores),
            SelectMode::Softmax { temperature } => {
                let t = temperature as f32;
                for s in self.scores.iter_mut() {
                    *s /= t;
                }
                softmax(&self.scores, &mut self.probs);
                let u: f32 = rng.random();
                let mut acc = 0.0;
                let mut pick = self.probs.len() - 1;
                for (i, p) in self.probs.iter().enumerate() {
                    acc += p;
                    if u < acc {
                        pick = i;
                        break;
                    }
                }
                pick
            }
        };
        if self.current != Some(k) {
            self.held = 1;
        } else {
            self.held += 1;
        }
        self.current = Some(k);
        self.selector.observe(k, true);
        (k, true)
    }
}

impl<S: Selector, P: Policy> Agent for MetaPolicy<S, P> {
    fn num_candidates(&self) -> usize {
        self.set.len()
    }
    fn begin_episode(&mut self, _rng: &mut Rng) {
        self.current = None;
        self.held = 0;
        self.selector.begin_episode();
    }
    #[inline]
    fn act(&mut self, obs: &[f64], action: &mut [f64], rng: &mut Rng) -> Decision {
        let (k, ran) = self.choose(obs, rng);
        let p = self.set.get(k);
        p.act(obs, action);
        Decision {
            candidate: k,
            policy_flops: p.flops(),
            selector_flops: if ran { self.selector.flops() } else { 0 },
            cost: self.costs[k],
        }
    }
}
