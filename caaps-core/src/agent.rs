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
use crate::vector::BatchAgent;

/// What one step of an agent did and cost.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{Agent, Decision, SinglePolicyAgent, rng::rng};
/// use caaps_core::testing::constant_policy;
/// let policy = Arc::new(constant_policy(&[4], 1.0)); // 1 -> 4 -> 1: 16 FLOPs
/// let mut agent = SinglePolicyAgent::new(policy, 2, 0.5);
/// let mut action = [0.0];
/// let d = agent.act(&[0.3], &mut action, &mut rng(0));
/// assert_eq!(d, Decision { candidate: 2, policy_flops: 16, selector_flops: 0, cost: 0.5 });
/// assert_eq!(action, [1.0]);
/// ```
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
///
/// # Examples
///
/// An agent of one's own runs through [`crate::run_episode`] and
/// [`crate::evaluate`] like the built-in ones:
///
/// ```
/// use caaps_core::{Agent, Decision, RolloutSpec, Rng, run_episode};
/// use caaps_core::testing::SignEnv;
/// struct Echo; // answers the observation itself, for free
/// impl Agent for Echo {
///     fn num_candidates(&self) -> usize { 1 }
///     fn act(&mut self, obs: &[f64], action: &mut [f64], _: &mut Rng) -> Decision {
///         action[0] = obs[0];
///         Decision::default()
///     }
/// }
/// let ep = run_episode(&mut SignEnv::new(), &mut Echo, 0, &RolloutSpec::default(), None)?;
/// assert_eq!((ep.task_return, ep.length, ep.policy_flops), (20.0, 20, 0.0));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait Agent: Send {
    /// Number of candidates it chooses among (1 for a single policy).
    fn num_candidates(&self) -> usize;
    /// Called at the start of every episode (resets dwell counters and the
    /// like).
    fn begin_episode(&mut self, _rng: &mut Rng) {}
    /// Writes the action for `obs` and says what it cost.
    fn act(&mut self, obs: &[f64], action: &mut [f64], rng: &mut Rng) -> Decision;
    /// The agent's batched twin, which acts for many episodes at once and
    /// gives the same numbers ([`crate::vector`]); `None` (the default):
    /// batched rollouts keep one copy of the agent per lane
    /// ([`crate::vector::PerLane`]).
    fn batched(&self) -> Option<Box<dyn BatchAgent>> {
        None
    }
}

/// A single policy as an agent (the baselines of the report).
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{RolloutSpec, SinglePolicyAgent, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy};
/// // Always +1, reported as candidate 1 of a set, at cost 0.5.
/// let mut agent = SinglePolicyAgent::new(Arc::new(constant_policy(&[], 1.0)), 1, 0.5);
/// let spec = RolloutSpec { w: 1.0, gamma: 1.0, ..RolloutSpec::default() };
/// let ep = run_episode(&mut SignEnv::new(), &mut agent, 0, &spec, None)?;
/// assert_eq!(ep.usage, [0, 20]);
/// assert!((ep.augmented_return - (ep.task_return - 20.0 * 0.5)).abs() < 1e-12);
/// assert!(ep.task_return > 0.0 && ep.task_return < 20.0); // right about half the time
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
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

impl<P: Policy> SinglePolicyAgent<P> {
    /// The policy.
    pub fn policy(&self) -> &P {
        &self.policy
    }

    /// The policy, shared.
    pub fn policy_arc(&self) -> &Arc<P> {
        &self.policy
    }

    /// What every step of this agent is and costs.
    pub fn decision(&self) -> Decision {
        Decision {
            candidate: self.index,
            policy_flops: self.policy.flops(),
            selector_flops: 0,
            cost: self.cost,
        }
    }
}

impl<P: Policy + 'static> Agent for SinglePolicyAgent<P> {
    fn num_candidates(&self) -> usize {
        self.index + 1
    }
    #[inline]
    fn act(&mut self, obs: &[f64], action: &mut [f64], _rng: &mut Rng) -> Decision {
        self.policy.act(obs, action);
        self.decision()
    }
    fn batched(&self) -> Option<Box<dyn BatchAgent>> {
        Some(self.batch())
    }
}

/// The CAAPS meta-policy: a selector picks, at every step, which candidate
/// of a policy set acts.
///
/// With `min_dwell = d > 1` a choice is kept for at least `d` steps and the
/// selector is not run in between (hysteresis against oscillation; the
/// skipped selector evaluations are not charged).
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{MetaPolicy, MlpSelector, PolicySet, RolloutSpec, SelectMode, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy};
/// let (plus, minus) = (constant_policy(&[], 1.0), constant_policy(&[], -1.0));
/// let set = Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?);
/// // Linear scores (x, -x): candidate 0 exactly when x > 0, the right choice.
/// let mut sel = MlpSelector::with_hidden(1, &[], 2);
/// sel.set_params_flat(&[1.0, -1.0, 0.0, 0.0])?;
/// let mut meta = MetaPolicy::new(sel, set, vec![0.5, 1.0].into(), SelectMode::Argmax);
/// let ep = run_episode(&mut SignEnv::new(), &mut meta, 0, &RolloutSpec::default(), None)?;
/// assert_eq!(ep.task_return, 20.0);
/// assert_eq!(ep.usage.iter().sum::<u64>(), 20);
/// assert_eq!(ep.selector_flops, 20.0 * 4.0); // the selector ran at every step
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug)]
pub struct MetaPolicy<S, P = Mlp> {
    selector: S,
    set: Arc<PolicySet<P>>,
    costs: Arc<[f64]>,
    mode: SelectMode,
    hold: Hold,
    buf: ForwardBuf,
    scores: Vec<f32>,
    probs: Vec<f32>,
}

/// When the selector runs: the hysteresis of a minimum dwell and the
/// decision period, with the state of one episode. [`MetaPolicy`] keeps one;
/// the batched rollouts of [`crate::vector`] keep one per lane, so both
/// paths make the same choices.
///
/// # Examples
///
/// ```
/// use caaps_core::agent::Hold;
/// // The selector runs every 2nd step; its choice is kept in between.
/// let mut h = Hold::new(1, 2);
/// let mut ran = Vec::new();
/// for t in 0..5 {
///     match h.held() {
///         Some(c) => { assert_eq!(c, 7); ran.push(false) }
///         None => { h.chose(7); ran.push(true) }
///     }
/// }
/// assert_eq!(ran, [true, false, true, false, true]);
/// h.begin_episode(); // a new episode asks the selector first
/// assert_eq!(h.held(), None);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hold {
    min_dwell: usize,
    period: usize,
    current: Option<usize>,
    held: usize,
    t: usize,
}

impl Hold {
    /// Choices kept at least `min_dwell` steps, the selector run only at
    /// steps `t` (from 0 within the episode) that are multiples of
    /// `period`. Values below 1 count as 1 (no hysteresis, every step).
    pub fn new(min_dwell: usize, period: usize) -> Self {
        Hold {
            min_dwell: min_dwell.max(1),
            period: period.max(1),
            current: None,
            held: 0,
            t: 0,
        }
    }

    /// The minimum dwell.
    pub fn min_dwell(&self) -> usize {
        self.min_dwell
    }

    /// The decision period.
    pub fn period(&self) -> usize {
        self.period
    }

    /// Forgets the episode's choice.
    pub fn begin_episode(&mut self) {
        self.current = None;
        self.held = 0;
        self.t = 0;
    }

    /// The step's held choice, if the selector does not run this step
    /// (the step is counted); `None`: run the selector and call
    /// [`Hold::chose`] with its choice.
    #[inline]
    pub fn held(&mut self) -> Option<usize> {
        if let Some(c) = self.current
            && (self.held < self.min_dwell || !self.t.is_multiple_of(self.period))
        {
            self.held += 1;
            self.t += 1;
            return Some(c);
        }
        None
    }

    /// Records the selector's choice `k` for this step.
    #[inline]
    pub fn chose(&mut self, k: usize) {
        if self.current != Some(k) {
            self.held = 1;
        } else {
            self.held += 1;
        }
        self.current = Some(k);
        self.t += 1;
    }
}

/// The choice `mode` makes from `scores`: the argmax, or for softmax a
/// draw from `rng` (one `f32`) after dividing the scores by the temperature
/// in place. `probs` is a scratch as long as `scores`. The one choice rule
/// of [`MetaPolicy`] and the batched rollouts.
///
/// # Examples
///
/// ```
/// use caaps_core::{SelectMode, agent::pick, rng::rng};
/// let mut probs = [0.0f32; 3];
/// assert_eq!(pick(SelectMode::Argmax, &mut [0.1, 2.0, 0.3], &mut probs, &mut rng(0)), 1);
/// // A very low temperature: softmax is the argmax too.
/// let cold = SelectMode::Softmax { temperature: 1e-3 };
/// assert_eq!(pick(cold, &mut [0.1, 2.0, 0.3], &mut probs, &mut rng(0)), 1);
/// ```
#[inline]
pub fn pick(mode: SelectMode, scores: &mut [f32], probs: &mut [f32], rng: &mut Rng) -> usize {
    match mode {
        SelectMode::Argmax => argmax(scores),
        SelectMode::Softmax { temperature } => {
            let t = temperature as f32;
            for s in scores.iter_mut() {
                *s /= t;
            }
            softmax(scores, probs);
            let u: f32 = rng.random();
            let mut acc = 0.0;
            let mut pick = probs.len() - 1;
            for (i, p) in probs.iter().enumerate() {
                acc += p;
                if u < acc {
                    pick = i;
                    break;
                }
            }
            pick
        }
    }
}

impl<S: Selector, P: Policy> MetaPolicy<S, P> {
    /// A meta-policy. `costs` are the normalised costs `p_i` of the
    /// candidates (see [`crate::CostModel`]).
    ///
    /// # Panics
    ///
    /// Not here, but [`Agent::act`] panics when the selector picks a
    /// candidate that `set` or `costs` lacks: give the selector
    /// `set.len()` candidates and `costs` one entry per candidate.
    pub fn new(selector: S, set: Arc<PolicySet<P>>, costs: Arc<[f64]>, mode: SelectMode) -> Self {
        let k = selector.num_candidates();
        MetaPolicy {
            selector,
            set,
            costs,
            mode,
            hold: Hold::new(1, 1),
            buf: ForwardBuf::default(),
            scores: vec![0.0; k],
            probs: vec![0.0; k],
        }
    }

    /// Keeps every choice for at least `d` steps (`d <= 1`: no hysteresis).
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::{MetaPolicy, MlpSelector, PolicySet, SelectMode, rng::rng};
    /// use caaps_core::testing::constant_policy;
    /// let set = Arc::new(PolicySet::new(vec![("only".into(), constant_policy(&[], 1.0))])?);
    /// let sel = MlpSelector::thesis(1, 1);
    /// let mut meta = MetaPolicy::new(sel, set, vec![1.0].into(), SelectMode::Argmax).with_min_dwell(3);
    /// let mut r = rng(0);
    /// let ran: Vec<bool> = (0..4).map(|_| meta.choose(&[0.5], &mut r).1).collect();
    /// assert_eq!(ran, [true, false, false, true]); // held for 3 steps, then asked again
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn with_min_dwell(mut self, d: usize) -> Self {
        self.hold = Hold::new(d, self.hold.period());
        self
    }

    /// Runs the selector only every `k` steps of an episode (at steps 0,
    /// k, 2k, ...; `k <= 1`: every step) and keeps its choice in between.
    /// Only the steps at which it runs are charged its FLOPs.
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::{MetaPolicy, MlpSelector, PolicySet, RolloutSpec, SelectMode, run_episode};
    /// use caaps_core::testing::{SignEnv, constant_policy};
    /// let set = Arc::new(PolicySet::new(vec![("only".into(), constant_policy(&[], 1.0))])?);
    /// let sel = MlpSelector::thesis(1, 1); // 2 * (1 * 4 + 4 * 1) = 16 FLOPs
    /// let mut meta = MetaPolicy::new(sel, set, vec![1.0].into(), SelectMode::Argmax).with_decision_period(4);
    /// let ep = run_episode(&mut SignEnv::new(), &mut meta, 0, &RolloutSpec::default(), None)?;
    /// assert_eq!(ep.length, 20);
    /// assert_eq!(ep.selector_flops, 5.0 * 16.0); // run at steps 0, 4, 8, 12, 16
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn with_decision_period(mut self, k: usize) -> Self {
        self.hold = Hold::new(self.hold.min_dwell(), k);
        self
    }

    /// The minimum dwell and decision period in force.
    pub fn hold(&self) -> Hold {
        let mut h = self.hold;
        h.begin_episode();
        h
    }

    /// How scores become a choice.
    pub fn mode(&self) -> SelectMode {
        self.mode
    }

    /// The candidates' normalised costs.
    pub fn costs(&self) -> &Arc<[f64]> {
        &self.costs
    }

    /// The policy set, shared.
    pub fn policy_set_arc(&self) -> &Arc<PolicySet<P>> {
        &self.set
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
    ///
    /// With [`SelectMode::Softmax`] the choice is drawn from `rng`.
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::{MetaPolicy, MlpSelector, PolicySet, SelectMode, rng::rng};
    /// use caaps_core::testing::constant_policy;
    /// let (plus, minus) = (constant_policy(&[], 1.0), constant_policy(&[], -1.0));
    /// let set = Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?);
    /// // Zero weights: equal scores. Softmax picks either, argmax the first.
    /// let soft = SelectMode::Softmax { temperature: 1.0 };
    /// let mut meta = MetaPolicy::new(MlpSelector::thesis(1, 2), set, vec![0.5, 1.0].into(), soft);
    /// let mut r = rng(0);
    /// let firsts = (0..1000).filter(|_| meta.choose(&[0.0], &mut r).0 == 0).count();
    /// assert!((400..600).contains(&firsts), "{firsts}");
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    #[inline]
    pub fn choose(&mut self, obs: &[f64], rng: &mut Rng) -> (usize, bool) {
        if let Some(c) = self.hold.held() {
            self.selector.observe(c, false);
            return (c, false);
        }
        self.selector.scores(obs, &mut self.buf, &mut self.scores);
        let k = pick(self.mode, &mut self.scores, &mut self.probs, rng);
        self.hold.chose(k);
        self.selector.observe(k, true);
        (k, true)
    }
}

impl<S: Selector + Clone + 'static, P: Policy + 'static> Agent for MetaPolicy<S, P> {
    fn num_candidates(&self) -> usize {
        self.set.len()
    }
    fn begin_episode(&mut self, _rng: &mut Rng) {
        self.hold.begin_episode();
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
    fn batched(&self) -> Option<Box<dyn BatchAgent>> {
        Some(self.batch())
    }
}
