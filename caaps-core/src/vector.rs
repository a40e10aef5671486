//! Batched rollouts: many episodes stepped in lockstep.
//!
//! The one-at-a-time path ([`run_episode`]) steps one
//! environment and runs one forward pass at a time, so the small networks
//! (the selector, the small candidates) are dominated by fixed costs. Here a
//! [`VecEnv`] holds `lanes` environment instances; every step, a
//! [`BatchAgent`] acts for all the lanes still running at once. The
//! meta-policy's batched twin, [`MetaBatch`], scores the selectors of all
//! lanes that need a decision (one matrix product per selector value, the
//! lanes of one CEM member share it) and runs each candidate once, as a
//! matrix product over the lanes that chose it
//! ([`Policy::act_batch`]). When a lane's episode
//! ends, the lane resets with the next episode's seed (automatic reset with
//! per-episode seeds).
//!
//! **The numbers are those of the one-at-a-time path, to the bit**: each
//! episode has its own environment reset with its seed, its own generator
//! ([`crate::streams::ROLLOUT_AGENT`], as [`run_episode`]
//! derives it), its own [`Hold`] state, and the batched forward passes are
//! bit-identical per row ([`Mlp::forward_batch`](crate::Mlp::forward_batch)).
//! Which episodes share a batch changes only the speed; the tests compare
//! both paths episode by episode. [`Execution`] is the switch
//! (`[execution] batched = false` in a study keeps the old path).

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, Decision, Hold, MetaPolicy, SinglePolicyAgent, pick};
use crate::env::{Env, EnvMaker};
use crate::error::Result;
use crate::mlp::{BatchBuf, ForwardBuf, Mlp};
use crate::objective::Evaluator;
use crate::policy::Policy;
use crate::policy_set::PolicySet;
use crate::rng::{Rng, derive_seed, rng};
use crate::rollout::{
    EpisodeRecorder, EpisodeStats, EvalReport, RecordedStep, RolloutSpec, run_episode,
};
use crate::selector::{SelectMode, Selector};
use crate::streams::ROLLOUT_AGENT;

/// How rollouts are executed: batched over lanes, or one episode at a time.
/// Changes the speed, never the numbers.
///
/// # Examples
///
/// ```
/// use caaps_core::vector::Execution;
/// let e: Execution = serde_json::from_str(r#"{"batched": false}"#).unwrap();
/// assert_eq!(e, Execution { batched: false, ..Execution::default() });
/// assert_eq!(Execution::default().lanes, 256);
/// assert!(Execution { lanes: 0, ..Execution::default() }.validate().is_err());
/// assert!(serde_json::from_str::<Execution>(r#"{"batch": true}"#).is_err()); // unknown key
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Execution {
    /// Batched rollouts (`true`, the default) or the one-at-a-time path.
    pub batched: bool,
    /// Environment instances stepped in lockstep per worker thread.
    pub lanes: usize,
}

impl Default for Execution {
    fn default() -> Self {
        Execution {
            batched: true,
            lanes: 256,
        }
    }
}

impl Execution {
    /// The one-at-a-time path.
    pub fn one_at_a_time() -> Self {
        Execution {
            batched: false,
            ..Execution::default()
        }
    }

    /// Checks the values.
    ///
    /// # Errors
    ///
    /// [`crate::CoreError::Config`] for `lanes` of 0.
    pub fn validate(&self) -> Result<()> {
        Ok(crate::config::at_least_one("lanes", self.lanes)?)
    }
}

/// Environment instances made by one constructor, created on first use
/// and kept for the next batch (a MuJoCo model is loaded once per lane, not
/// once per episode).
///
/// # Examples
///
/// ```
/// use caaps_core::vector::VecEnv;
/// use caaps_core::testing::sign_registry;
/// let mut envs = VecEnv::new(sign_registry().maker("Sign-v0")?);
/// envs.ensure(4)?;
/// assert_eq!((envs.len(), envs.obs_dim(), envs.action_dim()), (4, 1, 1));
/// assert_eq!(envs.env_mut(3).id(), "Sign-v0");
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub struct VecEnv {
    maker: EnvMaker,
    envs: Vec<Box<dyn Env>>,
    obs_dim: usize,
    action_dim: usize,
}

impl VecEnv {
    /// No instances yet; [`VecEnv::ensure`] makes them.
    pub fn new(maker: EnvMaker) -> Self {
        VecEnv {
            maker,
            envs: Vec::new(),
            obs_dim: 0,
            action_dim: 0,
        }
    }

    /// Makes instances until there are at least `n`.
    ///
    /// # Errors
    ///
    /// The constructor's.
    pub fn ensure(&mut self, n: usize) -> Result<()> {
        while self.envs.len() < n {
            let env = (self.maker)()?;
            self.obs_dim = env.observation_space().flat_dim();
            self.action_dim = env.action_space().flat_dim();
            self.envs.push(env);
        }
        Ok(())
    }

    /// Number of instances.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Observation length (0 before the first instance is made).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length (0 before the first instance is made).
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Instance `i`.
    ///
    /// # Panics
    ///
    /// If there are not more than `i` instances.
    pub fn env_mut(&mut self, i: usize) -> &mut dyn Env {
        self.envs[i].as_mut()
    }
}

/// One episode of a batch: which of the agent's groups acts (for
/// [`MetaBatch`]: which selector), the seed the environment is reset with,
/// and the seed of the agent's generator.
///
/// # Examples
///
/// ```
/// use caaps_core::vector::BatchEpisode;
/// use caaps_core::{derive_seed, streams::ROLLOUT_AGENT};
/// // As `run_episode` derives them from one seed:
/// let e = BatchEpisode::new(3, 42);
/// assert_eq!((e.group, e.env_seed, e.agent_seed), (3, 42, derive_seed(42, ROLLOUT_AGENT, 0)));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchEpisode {
    /// The group (selector) index.
    pub group: usize,
    /// The seed of the environment's reset.
    pub env_seed: u64,
    /// The seed of the agent's generator for the episode.
    pub agent_seed: u64,
}

impl BatchEpisode {
    /// The episode [`run_episode`] runs with `seed`:
    /// the environment reset with `seed`, the agent's generator from
    /// [`crate::streams::ROLLOUT_AGENT`].
    pub fn new(group: usize, seed: u64) -> Self {
        BatchEpisode {
            group,
            env_seed: seed,
            agent_seed: derive_seed(seed, ROLLOUT_AGENT, 0),
        }
    }
}

/// One step of one lane, as [`run_batch_with`] reports it to its
/// observer.
#[derive(Clone, Copy, Debug)]
pub struct LaneStep<'a> {
    /// The episode's index in the batch.
    pub episode: usize,
    /// The step's index within the episode (0 for the first).
    pub t: usize,
    /// The observation the agent acted on.
    pub obs: &'a [f64],
    /// What acted and what it cost.
    pub decision: &'a Decision,
    /// The environment's reward.
    pub reward: f64,
    /// The augmented reward and whether the candidate switched.
    pub recorded: RecordedStep,
}

/// An agent that acts for many episodes (lanes) at once.
///
/// Every lane is one episode at a time; its rows of the observation and
/// action matrices are row `lane` (`obs` is `lanes x obs_dim`, `actions`
/// `lanes x action_dim`, row-major), and its generator is `rngs[lane]`.
///
/// # Examples
///
/// The batched twin of any agent is at hand, and both give the same
/// episodes:
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::vector::{BatchEpisode, VecEnv, run_batch};
/// use caaps_core::{Agent, RolloutSpec, SinglePolicyAgent, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// let agent = SinglePolicyAgent::new(Arc::new(constant_policy(&[4], 1.0)), 0, 0.5);
/// let mut batch = agent.batched().expect("a single policy batches");
/// let eps: Vec<BatchEpisode> = (0..5).map(|s| BatchEpisode::new(0, s)).collect();
/// let mut envs = VecEnv::new(sign_registry().maker(SignEnv::ID)?);
/// let spec = RolloutSpec::default();
/// let batched = run_batch(&mut envs, batch.as_mut(), &eps, &spec, 2)?;
/// for (e, b) in eps.iter().zip(&batched) {
///     let mut one = agent.clone();
///     assert_eq!(b, &run_episode(&mut SignEnv::new(), &mut one, e.env_seed, &spec, None)?);
/// }
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait BatchAgent: Send {
    /// Number of candidates it chooses among.
    fn num_candidates(&self) -> usize;
    /// Starts an episode of group `group` on lane `lane` (what
    /// [`Agent::begin_episode`] is for one agent).
    ///
    /// # Errors
    ///
    /// The implementation's (an agent that cannot be built for the lane,
    /// a group it does not have).
    fn begin_lane(&mut self, lane: usize, group: usize, rng: &mut Rng) -> Result<()>;
    /// Writes the actions of the lanes in `lanes` (each once, ascending)
    /// into their rows of `actions` and their decisions into
    /// `decisions[lane]`; `obs_dim` is the row length of `obs`.
    fn act_batch(
        &mut self,
        lanes: &[usize],
        obs: &[f64],
        obs_dim: usize,
        actions: &mut [f64],
        rngs: &mut [Rng],
        decisions: &mut [Decision],
    );
}

/// The episodes of a batch and the lanes running them.
struct Lanes<'a> {
    episodes: &'a [BatchEpisode],
    spec: &'a RolloutSpec,
    candidates: usize,
    next: usize,
    /// The episode each lane runs, with its bookkeeping.
    running: Vec<Option<(usize, EpisodeRecorder)>>,
    out: Vec<Option<EpisodeStats>>,
    obs: Vec<f64>,
    rngs: Vec<Rng>,
    od: usize,
}

impl Lanes<'_> {
    /// Starts the next episode on `lane` (an episode that `max_steps` ends
    /// before its first step is finished at once), or leaves the lane idle
    /// when none is left.
    fn fill(&mut self, lane: usize, envs: &mut VecEnv, agent: &mut dyn BatchAgent) -> Result<()> {
        self.running[lane] = None;
        while self.next < self.episodes.len() {
            let i = self.next;
            self.next += 1;
            let e = self.episodes[i];
            self.rngs[lane] = rng(e.agent_seed);
            let first = envs.env_mut(lane).reset(Some(e.env_seed));
            let od = self.od;
            self.obs[lane * od..(lane + 1) * od].copy_from_slice(first);
            agent.begin_lane(lane, e.group, &mut self.rngs[lane])?;
            let rec = EpisodeRecorder::new(self.spec, self.candidates);
            if rec.within_limit() {
                self.running[lane] = Some((i, rec));
                return Ok(());
            }
            self.out[i] = Some(rec.finish(false));
        }
        Ok(())
    }
}

/// Runs `episodes` on up to `lanes` instances of `envs` in lockstep, with
/// `agent` acting for all of them at once. Returns the episodes' statistics
/// in the order of `episodes`: the same, to the bit, as
/// [`run_episode`] of the corresponding agent with the
/// same seed. `spec` is not validated here.
///
/// # Errors
///
/// The environment constructor's, [`BatchAgent::begin_lane`]'s, the first
/// error of an [`Env::step`] (an action of the wrong length or with NaN, a
/// non-finite observation or reward). A stop request ([`crate::stop`]) is
/// not checked here, as [`run_episode`] does not check
/// it: a trainer's iteration runs to its end and the `Executor` stops
/// between iterations, with a checkpoint ([`evaluate_with`] checks it
/// between chunks).
///
/// # Examples
///
/// See [`BatchAgent`] and [`MetaBatch`].
pub fn run_batch(
    envs: &mut VecEnv,
    agent: &mut dyn BatchAgent,
    episodes: &[BatchEpisode],
    spec: &RolloutSpec,
    lanes: usize,
) -> Result<Vec<EpisodeStats>> {
    run_batch_with(envs, agent, episodes, spec, lanes, &mut |_| {})
}

/// [`run_batch`], calling `on_step` after every step of every lane (in
/// lane order within a step of the batch; the steps of one episode in
/// order), for trainers that keep more of an episode than its
/// [`EpisodeStats`] (REINFORCE's decisions).
///
/// # Errors
///
/// As [`run_batch`].
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::vector::{BatchEpisode, VecEnv, run_batch_with};
/// use caaps_core::{Agent, RolloutSpec, SinglePolicyAgent};
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// let agent = SinglePolicyAgent::new(Arc::new(constant_policy(&[], 1.0)), 0, 0.5);
/// let eps: Vec<BatchEpisode> = (0..3).map(|s| BatchEpisode::new(0, s)).collect();
/// let mut envs = VecEnv::new(sign_registry().maker(SignEnv::ID)?);
/// let mut rewards = vec![Vec::new(); 3];
/// let stats = run_batch_with(&mut envs, agent.batched().unwrap().as_mut(), &eps,
///     &RolloutSpec::default(), 2, &mut |s| {
///         assert_eq!(s.t, rewards[s.episode].len()); // in order within an episode
///         rewards[s.episode].push(s.reward);
///     })?;
/// for (r, st) in rewards.iter().zip(&stats) {
///     assert_eq!(r.iter().sum::<f64>(), st.task_return);
/// }
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn run_batch_with(
    envs: &mut VecEnv,
    agent: &mut dyn BatchAgent,
    episodes: &[BatchEpisode],
    spec: &RolloutSpec,
    lanes: usize,
    on_step: &mut dyn FnMut(LaneStep<'_>),
) -> Result<Vec<EpisodeStats>> {
    let width = lanes.max(1).min(episodes.len());
    if width == 0 {
        return Ok(Vec::new());
    }
    envs.ensure(width)?;
    let (od, ad) = (envs.obs_dim(), envs.action_dim());
    let mut st = Lanes {
        episodes,
        spec,
        candidates: agent.num_candidates(),
        next: 0,
        running: (0..width).map(|_| None).collect(),
        out: vec![None; episodes.len()],
        obs: vec![0.0; width * od],
        rngs: (0..width).map(|_| rng(0)).collect(),
        od,
    };
    let mut actions = vec![0.0; width * ad];
    let mut decisions = vec![Decision::default(); width];
    for lane in 0..width {
        st.fill(lane, envs, agent)?;
    }
    let mut active: Vec<usize> = Vec::with_capacity(width);
    loop {
        active.clear();
        active.extend((0..width).filter(|&l| st.running[l].is_some()));
        if active.is_empty() {
            break;
        }
        agent.act_batch(
            &active,
            &st.obs,
            od,
            &mut actions,
            &mut st.rngs,
            &mut decisions,
        );
        for &lane in &active {
            let step = envs
                .env_mut(lane)
                .step(&actions[lane * ad..(lane + 1) * ad])?;
            let (i, rec) = st.running[lane].as_mut().expect("an active lane runs");
            let t = rec.length();
            let recorded = rec.step(&decisions[lane], step.reward);
            on_step(LaneStep {
                episode: *i,
                t,
                obs: &st.obs[lane * od..(lane + 1) * od],
                decision: &decisions[lane],
                reward: step.reward,
                recorded,
            });
            let ended = step.terminated || step.truncated || !rec.within_limit();
            let terminated = step.terminated;
            let i = *i;
            st.obs[lane * od..(lane + 1) * od].copy_from_slice(step.obs);
            if ended {
                let (_, rec) = st.running[lane].take().expect("an active lane runs");
                st.out[i] = Some(rec.finish(terminated));
                st.fill(lane, envs, agent)?;
            }
        }
    }
    Ok(st
        .out
        .into_iter()
        .map(|e| e.expect("every episode ran"))
        .collect())
}

/// Scratch of the gathers and scatters of [`MetaBatch`] and
/// [`SinglePolicyAgent`]'s batched twin.
#[derive(Default)]
struct Gather {
    x: Vec<f64>,
    a: Vec<f64>,
}

impl Gather {
    /// Copies the rows `lanes` of `obs` (rows of `od`) into `self.x`.
    fn rows(&mut self, lanes: &[usize], obs: &[f64], od: usize) {
        self.x.clear();
        for &l in lanes {
            self.x.extend_from_slice(&obs[l * od..(l + 1) * od]);
        }
    }

    /// Runs `p` on the gathered rows and writes the actions to the lanes'
    /// rows of `actions` (rows of `ad`).
    fn act<P: Policy + ?Sized>(&mut self, p: &P, lanes: &[usize], actions: &mut [f64], ad: usize) {
        self.a.resize(lanes.len() * ad, 0.0);
        p.act_batch(&self.x, &mut self.a);
        for (i, &l) in lanes.iter().enumerate() {
            actions[l * ad..(l + 1) * ad].copy_from_slice(&self.a[i * ad..(i + 1) * ad]);
        }
    }
}

/// The batched twin of a [`SinglePolicyAgent`]: one batched forward pass
/// over all lanes.
struct SingleBatch<P> {
    policy: Arc<P>,
    decision: Decision,
    g: Gather,
}

impl<P: Policy> BatchAgent for SingleBatch<P> {
    fn num_candidates(&self) -> usize {
        self.decision.candidate + 1
    }
    fn begin_lane(&mut self, _lane: usize, _group: usize, _rng: &mut Rng) -> Result<()> {
        Ok(())
    }
    fn act_batch(
        &mut self,
        lanes: &[usize],
        obs: &[f64],
        obs_dim: usize,
        actions: &mut [f64],
        _rngs: &mut [Rng],
        decisions: &mut [Decision],
    ) {
        let p = &*self.policy;
        self.g.rows(lanes, obs, obs_dim);
        self.g.act(p, lanes, actions, p.action_dim());
        let d = self.decision;
        for &l in lanes {
            decisions[l] = d;
        }
    }
}

impl<P: Policy + 'static> SinglePolicyAgent<P> {
    /// The batched twin ([`BatchAgent`]); every group is this policy.
    pub fn batch(&self) -> Box<dyn BatchAgent> {
        Box::new(SingleBatch {
            policy: self.policy_arc().clone(),
            decision: self.decision(),
            g: Gather::default(),
        })
    }
}

/// One lane of a [`MetaBatch`].
struct MetaLane<S> {
    group: usize,
    hold: Hold,
    /// The lane's own copy of a stateful selector.
    own: Option<S>,
}

/// Many meta-policies over one policy set, batched: the batched twin of
/// [`MetaPolicy`], for one selector ([`MetaPolicy::batched`]) or one per
/// group (a CEM population, [`MetaBatch::new`]).
///
/// Each step, the lanes whose [`Hold`] asks for a decision are scored one
/// matrix product per selector ([`Selector::scores_batch`]) when the
/// selector is [`Selector::stateless`], else row by row with the lane's own
/// copy; each candidate then acts once over the lanes that chose it.
///
/// # Examples
///
/// Eight selectors (a population), three episodes each, against the
/// one-at-a-time meta-policies:
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::vector::{BatchEpisode, MetaBatch, VecEnv, run_batch};
/// use caaps_core::{MetaPolicy, MlpSelector, PolicySet, RolloutSpec, SelectMode, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// use caaps_core::rng::rng;
/// let (plus, minus) = (constant_policy(&[8], 1.0), constant_policy(&[8], -1.0));
/// let set = Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?);
/// let costs: Arc<[f64]> = vec![0.5, 1.0].into();
/// let selectors: Vec<MlpSelector> = (0..8)
///     .map(|i| {
///         let mut net = MlpSelector::thesis(1, 2).net().clone();
///         net.init_normal(&mut rng(i));
///         MlpSelector::from_mlp(net).unwrap()
///     })
///     .collect();
/// let mode = SelectMode::Softmax { temperature: 0.5 };
/// let mut batch = MetaBatch::new(selectors.clone(), set.clone(), costs.clone(), mode, 1, 1)?;
/// let eps: Vec<BatchEpisode> =
///     (0..24).map(|i| BatchEpisode::new(i / 3, 100 + i as u64)).collect();
/// let mut envs = VecEnv::new(sign_registry().maker(SignEnv::ID)?);
/// let spec = RolloutSpec { w: 0.3, ..RolloutSpec::default() };
/// let got = run_batch(&mut envs, &mut batch, &eps, &spec, 10)?;
/// for (e, g) in eps.iter().zip(&got) {
///     let mut meta = MetaPolicy::new(selectors[e.group].clone(), set.clone(), costs.clone(), mode);
///     assert_eq!(g, &run_episode(&mut SignEnv::new(), &mut meta, e.env_seed, &spec, None)?);
/// }
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub struct MetaBatch<S, P = Mlp> {
    selectors: Vec<S>,
    set: Arc<PolicySet<P>>,
    costs: Arc<[f64]>,
    mode: SelectMode,
    hold: Hold,
    stateless: bool,
    lanes: Vec<MetaLane<S>>,
    // Per-step scratch.
    cand: Vec<usize>,
    ran: Vec<bool>,
    need: Vec<usize>,
    by_cand: Vec<Vec<usize>>,
    scores: Vec<f32>,
    probs: Vec<f32>,
    bbuf: BatchBuf,
    fbuf: ForwardBuf,
    g: Gather,
}

impl<S: Selector + Clone, P: Policy> MetaBatch<S, P> {
    /// One group per selector of `selectors`, over `set` with normalised
    /// costs `costs`, choices made by `mode`, with a minimum dwell and a
    /// decision period ([`Hold::new`]).
    ///
    /// # Errors
    ///
    /// [`crate::CoreError::Config`] (field `selectors`) when there are no
    /// selectors or they disagree on the number of candidates, and
    /// [`crate::CoreError::Dimension`] when that number is not the set's, or
    /// `costs` is not one per candidate.
    pub fn new(
        selectors: Vec<S>,
        set: Arc<PolicySet<P>>,
        costs: Arc<[f64]>,
        mode: SelectMode,
        min_dwell: usize,
        decision_period: usize,
    ) -> Result<Self> {
        let Some(first) = selectors.first() else {
            return Err(crate::CoreError::config(
                "selectors",
                "a batch needs at least one selector",
            ));
        };
        let k = first.num_candidates();
        if selectors.iter().any(|s| s.num_candidates() != k) {
            return Err(crate::CoreError::config(
                "selectors",
                "the selectors of a batch score the same number of candidates",
            ));
        }
        crate::CoreError::check_dim("selector candidates for the policy set", set.len(), k)?;
        crate::CoreError::check_dim("candidate costs", set.len(), costs.len())?;
        let stateless = selectors.iter().all(|s| s.stateless());
        Ok(MetaBatch {
            selectors,
            set,
            costs,
            mode,
            hold: Hold::new(min_dwell, decision_period),
            stateless,
            lanes: Vec::new(),
            cand: Vec::new(),
            ran: Vec::new(),
            need: Vec::new(),
            by_cand: vec![Vec::new(); k],
            scores: vec![0.0; k],
            probs: vec![0.0; k],
            bbuf: BatchBuf::default(),
            fbuf: ForwardBuf::default(),
            g: Gather::default(),
        })
    }

    /// Number of groups (selectors).
    pub fn groups(&self) -> usize {
        self.selectors.len()
    }
}

impl<S: Selector + Clone, P: Policy> BatchAgent for MetaBatch<S, P> {
    fn num_candidates(&self) -> usize {
        self.set.len()
    }

    fn begin_lane(&mut self, lane: usize, group: usize, _rng: &mut Rng) -> Result<()> {
        if group >= self.selectors.len() {
            return Err(crate::CoreError::Dimension {
                what: "selector groups of the batch".into(),
                expected: self.selectors.len(),
                got: group + 1,
            });
        }
        while self.lanes.len() <= lane {
            self.lanes.push(MetaLane {
                group: 0,
                hold: self.hold,
                own: None,
            });
        }
        if self.cand.len() <= lane {
            self.cand.resize(lane + 1, 0);
            self.ran.resize(lane + 1, false);
        }
        let l = &mut self.lanes[lane];
        l.group = group;
        l.hold.begin_episode();
        if !self.stateless {
            let mut own = self.selectors[group].clone();
            own.begin_episode();
            l.own = Some(own);
        }
        Ok(())
    }

    fn act_batch(
        &mut self,
        lanes: &[usize],
        obs: &[f64],
        obs_dim: usize,
        actions: &mut [f64],
        rngs: &mut [Rng],
        decisions: &mut [Decision],
    ) {
        let k = self.set.len();
        // 1. Held choices; the rest ask their selector.
        self.need.clear();
        for &l in lanes {
            let lane = &mut self.lanes[l];
            match lane.hold.held() {
                Some(c) => {
                    self.cand[l] = c;
                    self.ran[l] = false;
                    if let Some(s) = lane.own.as_mut() {
                        s.observe(c, false);
                    }
                }
                None => self.need.push(l),
            }
        }
        // 2. Decisions.
        if self.stateless {
            // Lanes of one selector are scored together, in lane order.
            let lanes_of = &self.lanes;
            self.need.sort_by_key(|&l| lanes_of[l].group);
            let mut i = 0;
            while i < self.need.len() {
                let grp = self.lanes[self.need[i]].group;
                let mut j = i + 1;
                while j < self.need.len() && self.lanes[self.need[j]].group == grp {
                    j += 1;
                }
                let rows = &self.need[i..j];
                self.g.rows(rows, obs, obs_dim);
                self.scores.resize(rows.len() * k, 0.0);
                self.selectors[grp].scores_batch(&self.g.x, &mut self.bbuf, &mut self.scores);
                for (r, &l) in rows.iter().enumerate() {
                    let c = pick(
                        self.mode,
                        &mut self.scores[r * k..(r + 1) * k],
                        &mut self.probs,
                        &mut rngs[l],
                    );
                    self.lanes[l].hold.chose(c);
                    self.cand[l] = c;
                    self.ran[l] = true;
                }
                i = j;
            }
        } else {
            self.scores.resize(k, 0.0);
            for &l in &self.need {
                let lane = &mut self.lanes[l];
                let s = lane.own.as_mut().expect("a stateful lane has its copy");
                s.scores(
                    &obs[l * obs_dim..(l + 1) * obs_dim],
                    &mut self.fbuf,
                    &mut self.scores[..k],
                );
                let c = pick(
                    self.mode,
                    &mut self.scores[..k],
                    &mut self.probs,
                    &mut rngs[l],
                );
                lane.hold.chose(c);
                s.observe(c, true);
                self.cand[l] = c;
                self.ran[l] = true;
            }
        }
        // 3. Each candidate once, over the lanes that chose it.
        for b in self.by_cand.iter_mut() {
            b.clear();
        }
        for &l in lanes {
            self.by_cand[self.cand[l]].push(l);
        }
        let ad = self.set.action_dim();
        for c in 0..k {
            if self.by_cand[c].is_empty() {
                continue;
            }
            let p = self.set.get(c);
            self.g.rows(&self.by_cand[c], obs, obs_dim);
            self.g.act(p, &self.by_cand[c], actions, ad);
        }
        for &l in lanes {
            let c = self.cand[l];
            let sel_flops = if self.ran[l] {
                match &self.lanes[l].own {
                    Some(s) => s.flops(),
                    None => self.selectors[self.lanes[l].group].flops(),
                }
            } else {
                0
            };
            decisions[l] = Decision {
                candidate: c,
                policy_flops: self.set.get(c).flops(),
                selector_flops: sel_flops,
                cost: self.costs[c],
            };
        }
    }
}

impl<S: Selector + Clone + 'static, P: Policy + 'static> MetaPolicy<S, P> {
    /// The batched twin ([`MetaBatch`] with this selector as its one
    /// group, the same set, costs, mode, dwell and decision period).
    pub fn batch(&self) -> Box<dyn BatchAgent> {
        let h = self.hold();
        Box::new(
            MetaBatch::new(
                vec![self.selector().clone()],
                self.policy_set_arc().clone(),
                self.costs().clone(),
                self.mode(),
                h.min_dwell(),
                h.period(),
            )
            .expect("a meta-policy's own parts fit together"),
        )
    }
}

/// Any agent batched by keeping one copy per lane (made by the factory)
/// and calling [`Agent::act`] lane by lane: the vector environment without
/// batched forward passes, for agents that have no batched twin
/// ([`Agent::batched`] is `None`: the cascade, custom agents).
pub struct PerLane<'a> {
    make: &'a (dyn Fn() -> Result<Box<dyn Agent>> + Sync),
    agents: Vec<Box<dyn Agent>>,
    k: usize,
}

impl<'a> PerLane<'a> {
    /// Agents from `make`, one per lane as lanes are used.
    ///
    /// # Errors
    ///
    /// The factory's (it is called once here for the number of
    /// candidates).
    pub fn new(make: &'a (dyn Fn() -> Result<Box<dyn Agent>> + Sync)) -> Result<Self> {
        let first = make()?;
        Ok(PerLane {
            make,
            k: first.num_candidates(),
            agents: vec![first],
        })
    }
}

impl BatchAgent for PerLane<'_> {
    fn num_candidates(&self) -> usize {
        self.k
    }
    fn begin_lane(&mut self, lane: usize, _group: usize, rng: &mut Rng) -> Result<()> {
        while self.agents.len() <= lane {
            self.agents.push((self.make)()?);
        }
        self.agents[lane].begin_episode(rng);
        Ok(())
    }
    fn act_batch(
        &mut self,
        lanes: &[usize],
        obs: &[f64],
        obs_dim: usize,
        actions: &mut [f64],
        rngs: &mut [Rng],
        decisions: &mut [Decision],
    ) {
        let ad = actions.len() / decisions.len().max(1);
        for &l in lanes {
            decisions[l] = self.agents[l].act(
                &obs[l * obs_dim..(l + 1) * obs_dim],
                &mut actions[l * ad..(l + 1) * ad],
                &mut rngs[l],
            );
        }
    }
}

/// [`evaluate`](crate::evaluate) under an [`Execution`]: batched, each worker thread runs a
/// chunk of the seeds on its own [`VecEnv`] with the agent's batched twin
/// ([`Agent::batched`], else [`PerLane`]); or one episode at a time. The
/// report is the same either way, to the bit, and in seed order whatever the
/// number of threads.
///
/// # Errors
///
/// As [`evaluate`](crate::evaluate), and [`crate::CoreError::Config`] for an invalid
/// `execution`.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::vector::{Execution, evaluate_with};
/// use caaps_core::{Agent, RolloutSpec, SinglePolicyAgent};
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// let maker = sign_registry().maker(SignEnv::ID)?;
/// let policy = Arc::new(constant_policy(&[4], 1.0));
/// let agent = || Ok(Box::new(SinglePolicyAgent::new(policy.clone(), 0, 1.0)) as Box<dyn Agent>);
/// let seeds: Vec<u64> = (0..40).collect();
/// let spec = RolloutSpec::default();
/// let batched = evaluate_with(&maker, agent, &seeds, &spec, &Execution { batched: true, lanes: 16 })?;
/// let serial = evaluate_with(&maker, agent, &seeds, &spec, &Execution::one_at_a_time())?;
/// assert_eq!(batched, serial);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn evaluate_with<F>(
    maker: &EnvMaker,
    make_agent: F,
    seeds: &[u64],
    spec: &RolloutSpec,
    execution: &Execution,
) -> Result<EvalReport>
where
    F: Fn() -> Result<Box<dyn Agent>> + Sync,
{
    Ok(EvalReport::from_episodes(episodes_with(
        maker,
        &make_agent,
        seeds,
        spec,
        execution,
    )?))
}

/// [`evaluate_with`] with its episodes run by `evaluator`
/// ([`Evaluator::episodes`]): on this process for the built-in
/// evaluators, spread over the processes of a distributed one. The report
/// is the same, to the bit, whatever the evaluator, since every episode is
/// seeded by its own seed.
///
/// # Errors
///
/// As [`evaluate_with`], and the evaluator's.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::vector::{Execution, evaluate_on, evaluate_with};
/// use caaps_core::{Agent, RayonEvaluator, RolloutSpec, SerialEvaluator, SinglePolicyAgent};
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// let maker = sign_registry().maker(SignEnv::ID)?;
/// let policy = Arc::new(constant_policy(&[4], 1.0));
/// let agent = || Ok(Box::new(SinglePolicyAgent::new(policy.clone(), 0, 1.0)) as Box<dyn Agent>);
/// let seeds: Vec<u64> = (0..40).collect();
/// let (spec, ex) = (RolloutSpec::default(), Execution::default());
/// let local = evaluate_with(&maker, agent, &seeds, &spec, &ex)?;
/// assert_eq!(evaluate_on(&SerialEvaluator, &maker, agent, &seeds, &spec, &ex)?, local);
/// let two = RayonEvaluator::with_threads(2)?;
/// assert_eq!(evaluate_on(&two, &maker, agent, &seeds, &spec, &ex)?, local);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn evaluate_on<F>(
    evaluator: &dyn Evaluator,
    maker: &EnvMaker,
    make_agent: F,
    seeds: &[u64],
    spec: &RolloutSpec,
    execution: &Execution,
) -> Result<EvalReport>
where
    F: Fn() -> Result<Box<dyn Agent>> + Sync,
{
    let run =
        |r: std::ops::Range<usize>| episodes_with(maker, &make_agent, &seeds[r], spec, execution);
    Ok(EvalReport::from_episodes(
        evaluator.episodes(seeds.len(), &run)?,
    ))
}

/// The episodes of [`evaluate_with`], in seed order.
fn episodes_with(
    maker: &EnvMaker,
    make_agent: &(dyn Fn() -> Result<Box<dyn Agent>> + Sync),
    seeds: &[u64],
    spec: &RolloutSpec,
    execution: &Execution,
) -> Result<Vec<EpisodeStats>> {
    spec.validate()?;
    if !execution.batched {
        return seeds
            .par_iter()
            .map(|s| {
                crate::stop::check("evaluation")?;
                let mut env = maker()?;
                let mut agent = make_agent()?;
                run_episode(env.as_mut(), agent.as_mut(), *s, spec, None)
            })
            .collect();
    }
    execution.validate()?;
    let chunk = chunk_len(seeds.len(), execution.lanes, rayon::current_num_threads());
    let make = make_agent;
    let parts = seeds
        .par_chunks(chunk)
        .with_max_len(1)
        .map(|part| {
            crate::stop::check("evaluation")?;
            let mut envs = VecEnv::new(maker.clone());
            let eps: Vec<BatchEpisode> = part
                .iter()
                .map(|&seed| BatchEpisode::new(0, seed))
                .collect();
            let proto = make()?;
            match proto.batched() {
                Some(mut b) => run_batch(&mut envs, b.as_mut(), &eps, spec, execution.lanes),
                None => {
                    let mut b = PerLane::new(make)?;
                    run_batch(&mut envs, &mut b, &eps, spec, execution.lanes)
                }
            }
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(parts.into_iter().flatten().collect())
}

/// How many of `n` independent units (episodes, population members) one
/// chunk of a batched run takes: at most `most` (the lanes, or an
/// objective's [`crate::Objective::batch_hint`]), and few enough that each
/// of `workers` threads gets about four chunks to balance the load. The one
/// chunking rule of the evaluators, [`evaluate_with`] and REINFORCE's
/// batched episodes; it changes the speed, never the numbers.
///
/// # Examples
///
/// ```
/// use caaps_core::vector::chunk_len;
/// assert_eq!(chunk_len(1000, 26, 2), 26); // capped by the lanes
/// assert_eq!(chunk_len(40, 256, 2), 5); // four chunks per thread
/// assert_eq!(chunk_len(3, 256, 2), 1);
/// assert_eq!(chunk_len(0, 0, 0), 1);
/// ```
pub fn chunk_len(n: usize, most: usize, workers: usize) -> usize {
    n.div_ceil(4 * workers.max(1)).clamp(1, most.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::run_episode;
    use crate::testing::{SignEnv, constant_policy, sign_registry};

    fn set() -> Arc<PolicySet> {
        let members = [(&[][..], 1.0f32), (&[8][..], -1.0), (&[8, 8][..], 0.5)]
            .iter()
            .map(|(h, a)| (format!("{h:?}"), constant_policy(h, *a)))
            .collect();
        Arc::new(PolicySet::new(members).unwrap())
    }

    fn selectors(n: u64) -> Vec<crate::MlpSelector> {
        (0..n)
            .map(|i| {
                let mut net = crate::MlpSelector::thesis(1, 3).net().clone();
                net.init_normal(&mut rng(i + 10));
                crate::MlpSelector::from_mlp(net).unwrap()
            })
            .collect()
    }

    /// Both paths, episode by episode, over modes, dwell, period and
    /// episode limits, with more episodes than lanes (automatic resets).
    #[test]
    fn batched_meta_equals_one_at_a_time() {
        let set = set();
        let costs: Arc<[f64]> = vec![0.1, 0.5, 1.0].into();
        let sels = selectors(5);
        let maker = sign_registry().maker(SignEnv::ID).unwrap();
        for mode in [SelectMode::Argmax, SelectMode::Softmax { temperature: 0.7 }] {
            for (dwell, period) in [(1, 1), (3, 1), (1, 4), (2, 3)] {
                for max_steps in [None, Some(7)] {
                    let spec = RolloutSpec {
                        w: 0.4,
                        switch_penalty: 0.2,
                        max_steps,
                        ..RolloutSpec::default()
                    };
                    let mut b = MetaBatch::new(
                        sels.clone(),
                        set.clone(),
                        costs.clone(),
                        mode,
                        dwell,
                        period,
                    )
                    .unwrap();
                    let eps: Vec<BatchEpisode> = (0..23)
                        .map(|i| BatchEpisode::new((i * 7) % 5, 1000 + i as u64))
                        .collect();
                    let mut envs = VecEnv::new(maker.clone());
                    let got = run_batch(&mut envs, &mut b, &eps, &spec, 6).unwrap();
                    for (e, g) in eps.iter().zip(&got) {
                        let mut m = MetaPolicy::new(
                            sels[e.group].clone(),
                            set.clone(),
                            costs.clone(),
                            mode,
                        )
                        .with_min_dwell(dwell)
                        .with_decision_period(period);
                        let want =
                            run_episode(&mut SignEnv::new(), &mut m, e.env_seed, &spec, None)
                                .unwrap();
                        assert_eq!(g, &want, "{mode:?} dwell {dwell} period {period}");
                    }
                }
            }
        }
    }

    /// A selector that is not stateless gets a copy per lane, and the
    /// numbers still agree.
    #[derive(Clone)]
    struct Counting {
        inner: crate::MlpSelector,
        steps: f64,
    }

    impl Selector for Counting {
        fn obs_dim(&self) -> usize {
            1
        }
        fn num_candidates(&self) -> usize {
            3
        }
        fn flops(&self) -> u64 {
            self.inner.flops()
        }
        fn scores(&self, obs: &[f64], buf: &mut ForwardBuf, scores: &mut [f32]) {
            self.inner.scores(obs, buf, scores);
            scores[(self.steps as usize) % 3] += 0.5; // depends on the episode so far
        }
        fn begin_episode(&mut self) {
            self.steps = 0.0;
        }
        fn observe(&mut self, _chosen: usize, _ran: bool) {
            self.steps += 1.0;
        }
    }

    #[test]
    fn stateful_selectors_get_a_copy_per_lane() {
        let set = set();
        let costs: Arc<[f64]> = vec![0.1, 0.5, 1.0].into();
        let sel = Counting {
            inner: selectors(1).remove(0),
            steps: 0.0,
        };
        let meta = MetaPolicy::new(sel, set, costs, SelectMode::Argmax).with_min_dwell(2);
        let maker = sign_registry().maker(SignEnv::ID).unwrap();
        let mut b = meta.batch();
        let eps: Vec<BatchEpisode> = (0..9).map(|s| BatchEpisode::new(0, s)).collect();
        let spec = RolloutSpec::default();
        let got = run_batch(&mut VecEnv::new(maker), b.as_mut(), &eps, &spec, 4).unwrap();
        for (e, g) in eps.iter().zip(&got) {
            let mut m = meta.clone();
            let want = run_episode(&mut SignEnv::new(), &mut m, e.env_seed, &spec, None).unwrap();
            assert_eq!(g, &want);
        }
    }

    #[test]
    fn a_group_out_of_range_is_an_error() {
        let mut b = MetaBatch::new(
            selectors(2),
            set(),
            vec![0.1, 0.5, 1.0].into(),
            SelectMode::Argmax,
            1,
            1,
        )
        .unwrap();
        let eps = [BatchEpisode::new(2, 0)];
        let maker = sign_registry().maker(SignEnv::ID).unwrap();
        let e = run_batch(
            &mut VecEnv::new(maker),
            &mut b,
            &eps,
            &RolloutSpec::default(),
            4,
        )
        .unwrap_err();
        assert!(matches!(e, crate::CoreError::Dimension { .. }), "{e}");
        assert!(
            MetaBatch::new(
                selectors(1),
                set(),
                vec![0.1].into(),
                SelectMode::Argmax,
                1,
                1
            )
            .is_err()
        );
    }

    #[test]
    fn per_lane_fallback_equals_one_at_a_time() {
        let set = set();
        let sels = selectors(1);
        let make = || -> Result<Box<dyn Agent>> {
            let m = MetaPolicy::new(
                sels[0].clone(),
                set.clone(),
                vec![0.1, 0.5, 1.0].into(),
                SelectMode::Softmax { temperature: 1.0 },
            );
            Ok(Box::new(m))
        };
        let maker = sign_registry().maker(SignEnv::ID).unwrap();
        let eps: Vec<BatchEpisode> = (0..7).map(|s| BatchEpisode::new(0, s)).collect();
        let spec = RolloutSpec::default();
        let mut pl = PerLane::new(&make).unwrap();
        let got = run_batch(&mut VecEnv::new(maker), &mut pl, &eps, &spec, 3).unwrap();
        for (e, g) in eps.iter().zip(&got) {
            let mut a = make().unwrap();
            let want =
                run_episode(&mut SignEnv::new(), a.as_mut(), e.env_seed, &spec, None).unwrap();
            assert_eq!(g, &want);
        }
    }

    /// A population's fitness: batched or not, serial or on 1, 2 or 3
    /// threads, in chunks of any size: the same numbers.
    #[test]
    fn batched_fitness_is_the_same_whatever_the_threads() {
        use crate::objective::{Evaluator, RayonEvaluator, SerialEvaluator};
        use crate::{CostModel, Objective, SelectorTask};
        let reg = sign_registry();
        let spec = RolloutSpec {
            w: 0.7,
            ..RolloutSpec::default()
        };
        let task =
            SelectorTask::new(&reg, SignEnv::ID, set(), &CostModel::Thesis, spec, 3, None).unwrap();
        let mut r = rng(3);
        let pop: Vec<Vec<f64>> = (0..37)
            .map(|_| {
                (0..task.num_params())
                    .map(|_| rand::RngExt::random_range(&mut r, -1.0..1.0))
                    .collect()
            })
            .collect();
        let seeds: Vec<u64> = (0..37).map(|i| 17 * i).collect();
        let serial = task
            .objective(SelectMode::Argmax)
            .with_execution(Execution::one_at_a_time())
            .unwrap();
        let want = SerialEvaluator.evaluate(&serial, &pop, &seeds).unwrap();
        for lanes in [1, 5, 64] {
            let obj = task
                .objective(SelectMode::Argmax)
                .with_execution(Execution {
                    batched: true,
                    lanes,
                })
                .unwrap();
            assert!(obj.batch_hint() >= 1);
            assert_eq!(SerialEvaluator.evaluate(&obj, &pop, &seeds).unwrap(), want);
            for threads in [1, 2, 3] {
                let ev = RayonEvaluator::with_threads(threads).unwrap();
                assert_eq!(
                    ev.evaluate(&obj, &pop, &seeds).unwrap(),
                    want,
                    "{lanes} lanes, {threads} threads"
                );
            }
        }
        // Members differ, so the comparison is not trivially equal.
        assert!(want.iter().any(|f| *f != want[0]));
    }
}
