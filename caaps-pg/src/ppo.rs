//! PPO (Schulman et al. 2017) for candidate policies, as a core
//! [`Trainer`].
//!
//! One iteration is one update:
//!
//! 1. **Rollout.** `num_envs` environments, freshly reset from seeds drawn
//!    from the iteration's generator (so a resumed run collects exactly the
//!    same data), each step `frames_per_update / num_envs` times with the
//!    stochastic policy. Observations are normalised with the running
//!    statistics of all earlier updates (frozen during the update, so the
//!    stored inputs, log-probabilities and values agree with the network
//!    that is trained and saved). An episode cut by the time limit is
//!    bootstrapped with `gamma V(s_final)`, as SB3 does.
//! 2. **Advantages.** Rewards are scaled by the running standard deviation
//!    of the discounted return (PPO2's `VecNormalize`) and clipped to
//!    `[-10, 10]`; GAE(`gamma`, `lambda`) gives advantages and returns.
//! 3. **Optimisation.** `n_epochs` passes over the batch in
//!    `n_minibatches` shuffled minibatches; the loss per minibatch is
//!
//!    ```text
//!    L = -mean min(rho A, clip(rho, 1 - eps, 1 + eps) A)
//!        + vf_coef * 0.5 * mean max((V - R)^2, (V_old + clip(V - V_old, -eps_v, eps_v) - R)^2)
//!        - ent_coef * mean H
//!    ```
//!
//!    with `rho = exp(log pi(a|s) - log pi_old(a|s))` and `A` normalised per
//!    minibatch (PPO2's loss). Its gradient is back-propagated by hand
//!    through the policy (Gaussian head with state-independent log std, or
//!    categorical head) and the separate value network, clipped in global
//!    norm, and applied by one Adam over all parameters.
//!
//! Everything needed for an exact resume (weights, log std, Adam moments,
//! normaliser statistics, the reward-scale statistics, counters) is in
//! [`PpoState`].

use std::sync::Arc;
use std::time::Instant;

use caaps_core::rng::{Rng, derive_seed};
use caaps_core::{
    Activation, Agent, BatchBuf, Env, EnvMaker, EnvRegistry, EvalReport, ForwardBuf, Head, Metrics,
    Mlp, RolloutSpec, RunningNorm, SinglePolicyAgent, Space, Trainer, evaluate,
};
use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::PpoConfig;
use crate::error::{PgError, Result};
use crate::policy_set::shape_name;
use caaps_nn::adam::{Adam, AdamConfig};
use caaps_nn::grad::{self, MlpGrad, Tape};

const LN_2PI: f64 = 1.837_877_066_409_345_5;
use caaps_core::digest::Digest;
use caaps_core::streams::PPO_EVAL as STREAM_EVAL;
use caaps_core::streams::PPO_SELECTION_SEED as SELECT_SEED;

/// What PPO trains on: an environment (any id of a registry).
///
/// # Examples
///
/// ```
/// use caaps_pg::PpoProblem;
///
/// let problem = PpoProblem::new(&caaps_envs::registry(), "CartPole-v1")?;
/// assert_eq!(problem.env_id, "CartPole-v1");
/// let env = (problem.maker)()?; // a fresh environment per call
/// assert_eq!(env.observation_space().flat_dim(), 4);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone)]
pub struct PpoProblem {
    /// The environment id (for model metadata).
    pub env_id: String,
    /// The environment constructor.
    pub maker: EnvMaker,
}

impl PpoProblem {
    /// The problem of environment `env_id` of `registry`.
    ///
    /// # Errors
    ///
    /// [`PgError::Core`] with [`caaps_core::CoreError::UnknownEnv`] (or
    /// `UnavailableEnv`) when `registry` has no environment `env_id`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::PpoProblem;
    ///
    /// let registry = caaps_envs::registry();
    /// assert!(PpoProblem::new(&registry, "Pendulum-v1").is_ok());
    /// let err = PpoProblem::new(&registry, "Pendulum-v9").err().unwrap();
    /// assert!(err.to_string().starts_with(r#"unknown environment id "Pendulum-v9""#));
    /// ```
    pub fn new(registry: &EnvRegistry, env_id: &str) -> Result<Self> {
        Ok(PpoProblem {
            env_id: env_id.to_string(),
            maker: registry.maker(env_id)?,
        })
    }
}

/// Running mean and variance of a scalar (the discounted return, for
/// reward scaling), merged batch-wise as [`RunningNorm`] does.
///
/// # Examples
///
/// ```
/// use caaps_pg::ppo::ScalarStats;
///
/// let mut s = ScalarStats::default(); // mean 0, variance 1, a tiny count
/// s.update(&[1.0, 2.0, 3.0]);
/// s.update(&[4.0, 5.0]);
/// // the mean and population variance of 1..=5, up to the 1e-4 prior
/// assert!((s.mean - 3.0).abs() < 1e-3 && (s.var - 2.0).abs() < 1e-3);
/// assert!((s.count - 5.0).abs() < 1e-3);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScalarStats {
    /// Mean.
    pub mean: f64,
    /// Population variance.
    pub var: f64,
    /// Number of values seen (starts at `1e-4`).
    pub count: f64,
}

impl Default for ScalarStats {
    fn default() -> Self {
        ScalarStats {
            mean: 0.0,
            var: 1.0,
            count: 1e-4,
        }
    }
}

impl ScalarStats {
    /// Merges a batch of values (see the type's example; an empty batch
    /// changes nothing).
    pub fn update(&mut self, xs: &[f64]) {
        if xs.is_empty() {
            return;
        }
        let n = xs.len() as f64;
        let bm = xs.iter().sum::<f64>() / n;
        let bv = xs.iter().map(|x| (x - bm).powi(2)).sum::<f64>() / n;
        let delta = bm - self.mean;
        let tot = self.count + n;
        self.mean += delta * n / tot;
        self.var = (self.var * self.count + bv * n + delta * delta * self.count * n / tot) / tot;
        self.count = tot;
    }
}

/// Everything PPO needs to continue a run.
///
/// # Examples
///
/// ```
/// use caaps_core::Executor;
/// use caaps_pg::{Ppo, PpoConfig, PpoProblem};
///
/// let problem = PpoProblem::new(&caaps_envs::registry(), "CartPole-v1")?;
/// let cfg =
///     PpoConfig { updates: 2, frames_per_update: 256, n_minibatches: 4, ..Default::default() };
/// let state = Executor::new(Ppo::new(cfg, &[8])?, 0).run(&problem)?.state;
/// assert_eq!((state.updates, state.frames), (2, 512));
/// assert_eq!(state.policy.hidden(), [8]);
/// assert_eq!(state.value.hidden(), [64, 64]); // PpoConfig::value_hidden
/// // Adam over the policy, its log std (none for CartPole's categorical head) and the value net
/// assert_eq!(state.adam.m.len(), state.policy.num_params() + state.value.num_params());
/// // without `eval_every` the last policy is the one to deploy
/// assert!(state.best.is_none() && state.selected_policy() == &state.policy);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoState {
    /// The policy; its normaliser holds the statistics it was trained with.
    pub policy: Mlp,
    /// The value network (reads the policy's normalised input).
    pub value: Mlp,
    /// Observation statistics including the latest batch (become the
    /// policy's normaliser at the next update).
    pub obs_stats: Option<RunningNorm>,
    /// Discounted-return statistics for reward scaling.
    pub ret_stats: ScalarStats,
    /// Adam over `[policy params, log std, value params]`.
    pub adam: Adam,
    /// Frames collected so far.
    pub frames: u64,
    /// Updates done so far.
    pub updates: usize,
    /// The best policy of the evaluations of `eval_every` so far (absent
    /// when that is off, and in checkpoints written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best: Option<BestPolicy>,
}

/// The policy with the highest mean evaluation return so far, kept by
/// [`PpoConfig::eval_every`].
///
/// # Examples
///
/// ```
/// use caaps_core::Executor;
/// use caaps_pg::{Ppo, PpoConfig, PpoProblem};
///
/// let problem = PpoProblem::new(&caaps_envs::registry(), "CartPole-v1")?;
/// let cfg = PpoConfig {
///     updates: 2,
///     frames_per_update: 256,
///     n_minibatches: 4,
///     eval_every: 1, // evaluate after every update
///     eval_episodes: 2,
///     ..Default::default()
/// };
/// let out = Executor::new(Ppo::new(cfg, &[8])?, 0).run(&problem)?;
/// let best = out.state.best.as_ref().unwrap();
/// assert!(best.update == 1 || best.update == 2);
/// assert!(best.mean_return >= out.last_metrics.get("eval_return").unwrap());
/// assert_eq!(out.state.selected_policy(), &best.policy);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BestPolicy {
    /// The policy as it was after update `update` (with its normaliser).
    pub policy: Mlp,
    /// Its mean deterministic return over the evaluation episodes.
    pub mean_return: f64,
    /// The number of updates done when it was evaluated.
    pub update: usize,
}

impl PpoState {
    /// The policy to deploy: the best one kept by `eval_every` if any, else
    /// the last one (see [`BestPolicy`]'s example).
    pub fn selected_policy(&self) -> &Mlp {
        self.best.as_ref().map_or(&self.policy, |b| &b.policy)
    }
}

/// The PPO trainer for one policy shape.
///
/// Run it with core's [`caaps_core::Executor`] on a [`PpoProblem`]; the
/// metrics of every update are the losses, returns and step rate, and the
/// run checkpoints and resumes exactly.
///
/// # Examples
///
/// ```
/// use caaps_core::{Executor, Termination};
/// use caaps_pg::{Ppo, PpoConfig, PpoProblem};
///
/// let problem = PpoProblem::new(&caaps_envs::registry(), "Pendulum-v1")?;
/// let cfg =
///     PpoConfig { updates: 2, frames_per_update: 256, n_minibatches: 4, ..Default::default() };
/// let ppo = Ppo::new(cfg, &[16])?;
/// assert_eq!((ppo.hidden(), ppo.config().updates), (&[16][..], 2));
///
/// let out = Executor::new(ppo, 3).run(&problem)?;
/// assert_eq!((out.iters, out.termination), (2, Termination::MaxIters));
/// assert_eq!(out.last_metrics.get("frames"), Some(512.0));
/// assert!(out.last_metrics.get("policy_loss").unwrap().is_finite());
/// // a Gaussian head for Pendulum's box action, with a learned log std
/// assert_eq!(out.state.policy.log_std.len(), 1);
///
/// // The same seed gives the same run.
/// let again = Executor::new(out.trainer, 3).run(&problem)?;
/// assert_eq!(again.state, out.state);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Ppo {
    cfg: PpoConfig,
    hidden: Vec<usize>,
    init: Option<Mlp>,
    scratch: Scratch,
}

#[derive(Default)]
struct Scratch {
    ptape: Tape,
    vtape: Tape,
    pgrad: Option<MlpGrad>,
    vgrad: Option<MlpGrad>,
    flat_g: Vec<f32>,
    flat_p: Vec<f32>,
    xb: Vec<f32>,
    dout: Vec<f32>,
    dv: Vec<f32>,
}

/// Which head a policy for an action space has.
fn head_for(space: &Space) -> Head {
    if space.is_discrete() {
        Head::Categorical
    } else {
        Head::Gaussian
    }
}

/// One update's data.
struct Batch {
    n: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    values: Vec<f32>,
    adv: Vec<f32>,
    returns: Vec<f32>,
}

/// Statistics of the losses of one update.
#[derive(Default)]
struct LossStats {
    policy: f64,
    value: f64,
    entropy: f64,
    kl: f64,
    clip_frac: f64,
    grad_norm: f64,
    minibatches: usize,
}

impl Ppo {
    /// A PPO trainer for a policy with hidden widths `hidden` (empty: a
    /// linear policy). Validates `cfg`.
    ///
    /// # Errors
    ///
    /// Those of [`PpoConfig::validate`], and [`PgError::Config`] (field
    /// `hidden`) for a zero width in `hidden`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::{Ppo, PpoConfig};
    ///
    /// assert!(Ppo::new(PpoConfig::default(), &[]).is_ok()); // a linear policy
    /// let err = Ppo::new(PpoConfig::default(), &[64, 0]).err().unwrap();
    /// assert_eq!(err.field(), Some("hidden"));
    /// let bad = PpoConfig { learning_rate: -1.0, ..Default::default() };
    /// assert_eq!(Ppo::new(bad, &[64]).err().unwrap().field(), Some("learning_rate"));
    /// ```
    pub fn new(cfg: PpoConfig, hidden: &[usize]) -> Result<Self> {
        cfg.validate()?;
        caaps_core::config::hidden_widths("hidden", hidden)?;
        Ok(Ppo {
            cfg,
            hidden: hidden.to_vec(),
            init: None,
            scratch: Scratch::default(),
        })
    }

    /// Starts the run from `policy` (fine-tuning) instead of a fresh
    /// network: its weights, log std and observation normaliser (whose
    /// statistics then keep being updated) are the initial ones; the value
    /// network and Adam start fresh, so [`PpoConfig::value_warmup`] is
    /// usually wanted. `policy` must have this trainer's hidden widths and
    /// tanh activations; the environment's spaces are checked at
    /// [`Trainer::init`].
    ///
    /// # Errors
    ///
    /// [`PgError::BadInit`] when `policy` has other hidden widths than the
    /// trainer, another activation, a non-finite weight, or an observation
    /// normaliser where `normalize_obs` is off (or none where it is on).
    /// At [`Trainer::init`] (so from [`caaps_core::Executor::run`]), also
    /// [`PgError::BadInit`] for inputs, outputs or head that do not fit the
    /// environment.
    ///
    /// # Examples
    ///
    /// A fine-tuning: during the [`PpoConfig::value_warmup`] updates only
    /// the fresh value network trains, so the policy is still the one it
    /// started from.
    ///
    /// ```
    /// use caaps_core::Executor;
    /// use caaps_pg::{PgError, Ppo, PpoConfig, PpoProblem};
    ///
    /// let problem = PpoProblem::new(&caaps_envs::registry(), "CartPole-v1")?;
    /// let cfg = PpoConfig {
    ///     updates: 2,
    ///     frames_per_update: 256,
    ///     n_minibatches: 4,
    ///     ..Default::default()
    /// };
    /// let trained = Executor::new(Ppo::new(cfg.clone(), &[8])?, 0).run(&problem)?.state.policy;
    ///
    /// let tune = PpoConfig { value_warmup: 1, ..cfg };
    /// let fine_tune = || Ppo::new(tune.clone(), &[8])?.starting_from(trained.clone());
    /// let start = Executor::new(fine_tune()?, 1).max_iters(0).run(&problem)?.state;
    /// assert_eq!(start.policy.params_flat(), trained.params_flat());
    /// let warm = Executor::new(fine_tune()?, 1).max_iters(1).run(&problem)?.state;
    /// assert_eq!(warm.policy.params_flat(), trained.params_flat()); // the policy waited
    /// assert_ne!(warm.value, start.value); // while the value network trained
    ///
    /// // A policy of another shape does not fit.
    /// let err = Ppo::new(tune, &[16])?.starting_from(trained).err().unwrap();
    /// assert!(matches!(err, PgError::BadInit { .. }), "{err}");
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn starting_from(mut self, policy: Mlp) -> Result<Self> {
        if policy.hidden() != self.hidden.as_slice() || policy.activation() != Activation::Tanh {
            return Err(PgError::BadInit {
                reason: format!(
                    "a {} {} network, the run trains a tanh {}",
                    policy.activation().as_str(),
                    shape_name(policy.hidden()),
                    shape_name(&self.hidden)
                ),
            });
        }
        if let Some(w) = policy.find_non_finite() {
            return Err(PgError::BadInit {
                reason: format!("non-finite {w}"),
            });
        }
        if policy.norm.is_some() != self.cfg.normalize_obs {
            return Err(PgError::BadInit {
                reason: format!(
                    "the policy {} an observation normaliser but normalize_obs is {}",
                    if policy.norm.is_some() {
                        "has"
                    } else {
                        "has no"
                    },
                    self.cfg.normalize_obs
                ),
            });
        }
        self.init = Some(policy);
        Ok(self)
    }

    /// The configuration (see the type's example).
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// The policy's hidden widths (see the type's example).
    pub fn hidden(&self) -> &[usize] {
        &self.hidden
    }

    fn init_state(&self, env: &dyn Env, rng: &mut Rng) -> Result<PpoState> {
        let obs_dim = env.observation_space().flat_dim();
        let aspace = env.action_space();
        if let Space::Discrete { n } = aspace
            && *n < 2
        {
            return Err(PgError::UnsupportedEnv {
                env: env.id().to_string(),
                reason: "a discrete action space needs at least 2 actions".into(),
            });
        }
        let head = head_for(aspace);
        let out = aspace.policy_output_dim();
        let (policy, norm) = match &self.init {
            Some(p) => {
                let want = (obs_dim, out, head);
                let have = (p.obs_dim(), p.out_dim(), p.head());
                if have != want {
                    return Err(PgError::BadInit {
                        reason: format!(
                            "(inputs, outputs, head) {have:?}, {} needs {want:?}",
                            env.id()
                        ),
                    });
                }
                let mut p = p.clone();
                let norm = p.norm.take();
                p.norm = norm.clone();
                (p, norm)
            }
            None => {
                let mut policy = Mlp::new(obs_dim, &self.hidden, out, Activation::Tanh, head);
                policy.init_orthogonal(0.01, rng);
                if head == Head::Gaussian {
                    policy.log_std = vec![self.cfg.init_log_std as f32; out];
                }
                let norm = self.cfg.normalize_obs.then(|| RunningNorm::new(obs_dim));
                policy.norm = norm.clone();
                (policy, norm)
            }
        };
        let mut value = Mlp::new(
            obs_dim,
            &self.cfg.value_hidden,
            1,
            Activation::Tanh,
            Head::Linear,
        );
        value.init_orthogonal(1.0, rng);
        let n = policy.num_params() + policy.log_std.len() + value.num_params();
        Ok(PpoState {
            policy,
            value,
            obs_stats: norm,
            ret_stats: ScalarStats::default(),
            adam: Adam::new(n),
            frames: 0,
            updates: 0,
            best: None,
        })
    }

    /// Collects one batch; returns it with the returns and lengths of the
    /// episodes that ended in it.
    fn rollout(
        &self,
        problem: &PpoProblem,
        state: &mut PpoState,
        rng: &mut Rng,
    ) -> Result<(Batch, Vec<f64>, Vec<f64>)> {
        let cfg = &self.cfg;
        let ne = cfg.num_envs;
        let t_len = cfg.frames_per_update / ne;
        let n = t_len * ne;
        let mut envs: Vec<Box<dyn Env>> = (0..ne)
            .map(|_| (problem.maker)())
            .collect::<caaps_core::Result<_>>()?;
        let od = envs[0].observation_space().flat_dim();
        let head = state.policy.head();
        let out_dim = state.policy.out_dim();
        let ad = if head == Head::Categorical {
            1
        } else {
            out_dim
        };
        let mut cur: Vec<Vec<f64>> = envs
            .iter_mut()
            .map(|e| {
                let s: u64 = rng.random();
                e.reset(Some(s)).to_vec()
            })
            .collect();
        // index i = e * t_len + t: each environment's steps are contiguous.
        let mut b = Batch {
            n,
            obs: vec![0.0; n * od],
            actions: vec![0.0; n * ad],
            logp: vec![0.0; n],
            values: vec![0.0; n],
            adv: vec![0.0; n],
            returns: vec![0.0; n],
        };
        let mut raw_obs = if cfg.normalize_obs {
            vec![0.0f64; n * od]
        } else {
            Vec::new()
        };
        let mut rewards = vec![0.0f64; n];
        let mut boot = vec![0.0f32; n];
        let mut done = vec![false; n];
        let mut ep_ret = vec![0.0f64; ne];
        let mut ep_len = vec![0usize; ne];
        let (mut returns_done, mut lengths_done) = (Vec::new(), Vec::new());
        let policy = &state.policy;
        let value = &state.value;
        let mut vbuf = ForwardBuf::for_mlp(value);
        let mut out = vec![0.0f32; out_dim];
        let mut probs = vec![0.0f32; out_dim];
        let mut vout = [0.0f32];
        let mut x = vec![0.0f32; od];
        let mut action = vec![0.0f64; envs[0].action_space().flat_dim()];
        let std: Vec<f32> = policy.log_std.iter().map(|l| l.exp()).collect();
        let log_std_sum: f64 = policy.log_std.iter().map(|l| *l as f64).sum();
        // The policy and value networks run once per step over all
        // environments (`forward_batch_f32`, bit-identical row by row to the
        // one-row pass); sampling and stepping then go environment by
        // environment, in the order that fixes the generator's draws.
        let mut xb = vec![0.0f32; ne * od];
        let mut outb = vec![0.0f32; ne * out_dim];
        let mut voutb = vec![0.0f32; ne];
        let (mut pbb, mut vbb) = (BatchBuf::for_mlp(policy, ne), BatchBuf::for_mlp(value, ne));
        for t in 0..t_len {
            for e in 0..ne {
                let i = e * t_len + t;
                let xe = &mut xb[e * od..(e + 1) * od];
                policy.prepare_input(&cur[e], xe);
                b.obs[i * od..(i + 1) * od].copy_from_slice(xe);
                if cfg.normalize_obs {
                    raw_obs[i * od..(i + 1) * od].copy_from_slice(&cur[e]);
                }
            }
            policy.forward_batch_f32(&xb, &mut pbb, &mut outb);
            value.forward_batch_f32(&xb, &mut vbb, &mut voutb);
            for (e, env) in envs.iter_mut().enumerate() {
                let i = e * t_len + t;
                out.copy_from_slice(&outb[e * out_dim..(e + 1) * out_dim]);
                b.values[i] = voutb[e];
                match head {
                    Head::Categorical => {
                        caaps_core::math::softmax(&out, &mut probs);
                        let u: f32 = rng.random();
                        let mut acc = 0.0;
                        let mut k = out_dim - 1;
                        for (j, p) in probs.iter().enumerate() {
                            acc += p;
                            if u < acc {
                                k = j;
                                break;
                            }
                        }
                        b.actions[i] = k as f32;
                        b.logp[i] = log_softmax_at(&out, k) as f32;
                        action[0] = k as f64;
                    }
                    _ => {
                        let mut lp = -log_std_sum - 0.5 * LN_2PI * out_dim as f64;
                        for j in 0..out_dim {
                            let z: f32 = rng.sample(StandardNormal);
                            let a = out[j] + std[j] * z;
                            b.actions[i * ad + j] = a;
                            action[j] = a as f64;
                            let zz = ((a - out[j]) / std[j]) as f64;
                            lp -= 0.5 * zz * zz;
                        }
                        b.logp[i] = lp as f32;
                    }
                }
                let step = env.step(&action)?;
                rewards[i] = step.reward;
                ep_ret[e] += step.reward;
                ep_len[e] += 1;
                if step.terminated || step.truncated {
                    done[i] = true;
                    if step.truncated && !step.terminated {
                        policy.prepare_input(step.obs, &mut x);
                        value.forward_f32(&x, &mut vbuf, &mut vout);
                        boot[i] = vout[0];
                    }
                    returns_done.push(ep_ret[e]);
                    lengths_done.push(ep_len[e] as f64);
                    ep_ret[e] = 0.0;
                    ep_len[e] = 0;
                    cur[e].copy_from_slice(env.reset(None));
                } else {
                    cur[e].copy_from_slice(step.obs);
                }
            }
        }
        // Reward scale from the discounted-return statistics including this
        // batch.
        let scale = if cfg.normalize_reward {
            let mut rets = Vec::with_capacity(n);
            for e in 0..ne {
                let mut r = 0.0;
                for t in 0..t_len {
                    let i = e * t_len + t;
                    r = r * cfg.gamma + rewards[i];
                    rets.push(r);
                    if done[i] {
                        r = 0.0;
                    }
                }
            }
            state.ret_stats.update(&rets);
            1.0 / (state.ret_stats.var + 1e-8).sqrt()
        } else {
            1.0
        };
        // GAE per environment.
        let (g, lam) = (cfg.gamma as f32, cfg.gae_lambda as f32);
        for (e, c) in cur.iter().enumerate() {
            policy.prepare_input(c, &mut x);
            value.forward_f32(&x, &mut vbuf, &mut vout);
            let mut next_v = vout[0];
            let mut gae = 0.0f32;
            for t in (0..t_len).rev() {
                let i = e * t_len + t;
                let mut r = (rewards[i] * scale) as f32;
                if cfg.normalize_reward {
                    r = r.clamp(-10.0, 10.0);
                }
                let nonterminal = if done[i] {
                    r += g * boot[i];
                    0.0
                } else {
                    1.0
                };
                let delta = r + g * next_v * nonterminal - b.values[i];
                gae = delta + g * lam * nonterminal * gae;
                b.adv[i] = gae;
                b.returns[i] = gae + b.values[i];
                next_v = b.values[i];
            }
        }
        if let Some(s) = &mut state.obs_stats {
            s.update(&raw_obs);
        }
        Ok((b, returns_done, lengths_done))
    }

    /// The optimisation phase of one update.
    fn optimise(
        &mut self,
        state: &mut PpoState,
        b: &Batch,
        lr: f64,
        rng: &mut Rng,
    ) -> Result<LossStats> {
        let cfg = self.cfg.clone();
        let adam_cfg = AdamConfig {
            lr,
            eps: cfg.adam_eps,
            ..AdamConfig::default()
        };
        let mut perm: Vec<usize> = (0..b.n).collect();
        let mut stats = LossStats::default();
        let od = state.policy.obs_dim();
        'epochs: for _ in 0..cfg.n_epochs {
            for i in (1..b.n).rev() {
                let j = rng.random_range(0..=i);
                perm.swap(i, j);
            }
            let mut epoch_kl = 0.0;
            for mb in 0..cfg.n_minibatches {
                let lo = mb * b.n / cfg.n_minibatches;
                let hi = (mb + 1) * b.n / cfg.n_minibatches;
                let idx = &perm[lo..hi];
                let s = minibatch_step(&cfg, state, b, idx, od, &mut self.scratch, &adam_cfg)?;
                epoch_kl += s.kl;
                stats.policy += s.policy;
                stats.value += s.value;
                stats.entropy += s.entropy;
                stats.kl += s.kl;
                stats.clip_frac += s.clip_frac;
                stats.grad_norm += s.grad_norm;
                stats.minibatches += 1;
            }
            if let Some(t) = cfg.target_kl
                && epoch_kl / cfg.n_minibatches as f64 > 1.5 * t
            {
                break 'epochs;
            }
        }
        let m = stats.minibatches.max(1) as f64;
        stats.policy /= m;
        stats.value /= m;
        stats.entropy /= m;
        stats.kl /= m;
        stats.clip_frac /= m;
        stats.grad_norm /= m;
        Ok(stats)
    }
}

/// `log softmax(l)[k]`.
fn log_softmax_at(l: &[f32], k: usize) -> f64 {
    let m = l.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let s: f64 = l.iter().map(|v| (*v as f64 - m).exp()).sum();
    l[k] as f64 - m - s.ln()
}

/// Losses of one minibatch and their gradient, without the update: the
/// gradient (order `[policy params, log std, value params]`) lands in
/// `scratch.flat_g`. Public within the crate for the gradient check.
pub(crate) struct MbLoss {
    pub(crate) total: f64,
    pub(crate) policy: f64,
    pub(crate) value: f64,
    pub(crate) entropy: f64,
    pub(crate) kl: f64,
    pub(crate) clip_frac: f64,
    pub(crate) grad_norm: f64,
}

#[allow(clippy::too_many_arguments)]
fn loss_and_grad(
    cfg: &PpoConfig,
    policy: &Mlp,
    value: &Mlp,
    b: &Batch,
    idx: &[usize],
    od: usize,
    sc: &mut Scratch,
    want_grad: bool,
) -> MbLoss {
    let m = idx.len();
    let mf = m as f64;
    let head = policy.head();
    let out_dim = policy.out_dim();
    let ad = if head == Head::Categorical {
        1
    } else {
        out_dim
    };
    sc.xb.resize(m * od, 0.0);
    for (r, &i) in idx.iter().enumerate() {
        sc.xb[r * od..(r + 1) * od].copy_from_slice(&b.obs[i * od..(i + 1) * od]);
    }
    // Advantage normalisation (unbiased std, as torch's `.std()`).
    let (amean, astd) = if cfg.normalize_advantage && m > 1 {
        let mean = idx.iter().map(|&i| b.adv[i] as f64).sum::<f64>() / mf;
        let var = idx
            .iter()
            .map(|&i| (b.adv[i] as f64 - mean).powi(2))
            .sum::<f64>()
            / (mf - 1.0);
        (mean, var.sqrt() + 1e-8)
    } else {
        (0.0, 1.0)
    };
    let out = grad::forward(policy, &sc.xb, m, &mut sc.ptape).to_vec();
    sc.dout.resize(m * out_dim, 0.0);
    let n_log_std = policy.log_std.len();
    let mut dlog_std = vec![0.0f64; n_log_std];
    let (lo, hi) = (1.0 - cfg.clip_range, 1.0 + cfg.clip_range);
    let (mut pl, mut ent, mut kl, mut clipped) = (0.0, 0.0, 0.0, 0usize);
    let gauss_ent: f64 = policy
        .log_std
        .iter()
        .map(|l| *l as f64 + 0.5 * (1.0 + LN_2PI))
        .sum();
    let inv_std: Vec<f64> = policy.log_std.iter().map(|l| (-*l as f64).exp()).collect();
    let log_std_sum: f64 = policy.log_std.iter().map(|l| *l as f64).sum();
    let mut probs = vec![0.0f64; out_dim];
    for (r, &i) in idx.iter().enumerate() {
        let o = &out[r * out_dim..(r + 1) * out_dim];
        let a = &b.actions[i * ad..(i + 1) * ad];
        let adv = (b.adv[i] as f64 - amean) / astd;
        let logp = match head {
            Head::Categorical => {
                let mx = o.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
                let mut s = 0.0;
                for (p, v) in probs.iter_mut().zip(o) {
                    *p = (*v as f64 - mx).exp();
                    s += *p;
                }
                probs.iter_mut().for_each(|p| *p /= s);
                o[a[0] as usize] as f64 - mx - s.ln()
            }
            _ => {
                let mut lp = -log_std_sum - 0.5 * LN_2PI * out_dim as f64;
                for j in 0..out_dim {
                    let z = (a[j] as f64 - o[j] as f64) * inv_std[j];
                    lp -= 0.5 * z * z;
                }
                lp
            }
        };
        let log_ratio = logp - b.logp[i] as f64;
        let ratio = log_ratio.exp();
        let surr1 = ratio * adv;
        let surr2 = ratio.clamp(lo, hi) * adv;
        pl -= surr1.min(surr2);
        kl += (ratio - 1.0) - log_ratio;
        if (ratio - 1.0).abs() > cfg.clip_range {
            clipped += 1;
        }
        // dL/dlogp: through the unclipped term when it is the minimum.
        let g_logp = if surr1 <= surr2 {
            -adv * ratio / mf
        } else {
            0.0
        };
        let d = &mut sc.dout[r * out_dim..(r + 1) * out_dim];
        match head {
            Head::Categorical => {
                let h: f64 = -probs
                    .iter()
                    .map(|p| if *p > 0.0 { p * p.ln() } else { 0.0 })
                    .sum::<f64>();
                ent += h;
                let ge = -cfg.ent_coef / mf; // dL/dH
                for k in 0..out_dim {
                    let ind = if k == a[0] as usize { 1.0 } else { 0.0 };
                    let lp = probs[k].max(1e-300).ln();
                    d[k] = (g_logp * (ind - probs[k]) + ge * (-probs[k] * (lp + h))) as f32;
                }
            }
            _ => {
                ent += gauss_ent;
                for j in 0..out_dim {
                    let z = (a[j] as f64 - o[j] as f64) * inv_std[j];
                    d[j] = (g_logp * z * inv_std[j]) as f32;
                    dlog_std[j] += g_logp * (z * z - 1.0);
                }
            }
        }
    }
    if head == Head::Gaussian {
        // dH/dlog_std_j = 1 for every row.
        dlog_std.iter_mut().for_each(|d| *d -= cfg.ent_coef);
    }
    // Value loss.
    let v = grad::forward(value, &sc.xb, m, &mut sc.vtape).to_vec();
    sc.dv.resize(m, 0.0);
    let mut vl = 0.0;
    for (r, &i) in idx.iter().enumerate() {
        let (vp, ret, vold) = (v[r] as f64, b.returns[i] as f64, b.values[i] as f64);
        let e1 = vp - ret;
        let (loss, g) = match cfg.clip_range_vf {
            Some(c) => {
                let diff = vp - vold;
                let vc = vold + diff.clamp(-c, c);
                let e2 = vc - ret;
                if e1 * e1 >= e2 * e2 {
                    (e1 * e1, e1)
                } else {
                    (e2 * e2, if diff.abs() < c { e2 } else { 0.0 })
                }
            }
            None => (e1 * e1, e1),
        };
        vl += 0.5 * loss;
        // d(vf_coef * 0.5 * mean loss)/dv = vf_coef * g / m
        sc.dv[r] = (cfg.vf_coef * g / mf) as f32;
    }
    let (pl, vl, ent) = (pl / mf, vl / mf, ent / mf);
    let total = pl + cfg.vf_coef * vl - cfg.ent_coef * ent;
    let mut grad_norm = 0.0;
    if want_grad {
        let pg = sc.pgrad.get_or_insert_with(|| MlpGrad::zeros_like(policy));
        pg.zero();
        grad::backward(policy, &mut sc.ptape, &sc.dout, pg);
        let vg = sc.vgrad.get_or_insert_with(|| MlpGrad::zeros_like(value));
        vg.zero();
        grad::backward(value, &mut sc.vtape, &sc.dv, vg);
        let np = policy.num_params();
        let nv = value.num_params();
        sc.flat_g.resize(np + n_log_std + nv, 0.0);
        pg.write_flat(&mut sc.flat_g[..np]);
        for (g, d) in sc.flat_g[np..np + n_log_std].iter_mut().zip(&dlog_std) {
            *g = *d as f32;
        }
        vg.write_flat(&mut sc.flat_g[np + n_log_std..]);
        grad_norm = grad::l2_norm(&sc.flat_g);
    }
    MbLoss {
        total,
        policy: pl,
        value: vl,
        entropy: ent,
        kl: kl / mf,
        clip_frac: clipped as f64 / mf,
        grad_norm,
    }
}

/// The divergence of PPO update `iter`: `metric` became `value`.
fn diverged(iter: usize, metric: &str, value: f64) -> PgError {
    PgError::Core(caaps_core::CoreError::Diverged {
        trainer: "ppo".into(),
        iter,
        metric: metric.into(),
        value,
        checkpoint: None,
    })
}

fn minibatch_step(
    cfg: &PpoConfig,
    state: &mut PpoState,
    b: &Batch,
    idx: &[usize],
    od: usize,
    sc: &mut Scratch,
    adam_cfg: &AdamConfig,
) -> Result<MbLoss> {
    let l = loss_and_grad(cfg, &state.policy, &state.value, b, idx, od, sc, true);
    if let Some((metric, value)) = [("loss", l.total), ("grad_norm", l.grad_norm)]
        .into_iter()
        .find(|(_, v)| !v.is_finite())
    {
        return Err(diverged(state.updates, metric, value));
    }
    let np = state.policy.num_params();
    let nl = state.policy.log_std.len();
    if state.updates < cfg.value_warmup {
        // Value warm-up: Adam's moments of the policy stay at zero, so its
        // step there is exactly zero.
        sc.flat_g[..np + nl].iter_mut().for_each(|g| *g = 0.0);
    }
    grad::clip_grad_norm(&mut sc.flat_g, cfg.max_grad_norm);
    let nv = state.value.num_params();
    sc.flat_p.resize(np + nl + nv, 0.0);
    grad::read_params(&state.policy, &mut sc.flat_p[..np]);
    sc.flat_p[np..np + nl].copy_from_slice(&state.policy.log_std);
    grad::read_params(&state.value, &mut sc.flat_p[np + nl..]);
    state
        .adam
        .step(adam_cfg, adam_cfg.lr, &mut sc.flat_p, &sc.flat_g);
    grad::write_params(&mut state.policy, &sc.flat_p[..np]);
    state
        .policy
        .log_std
        .copy_from_slice(&sc.flat_p[np..np + nl]);
    grad::write_params(&mut state.value, &sc.flat_p[np + nl..]);
    Ok(l)
}

impl Trainer for Ppo {
    /// The means over finished episodes are undefined in a batch where
    /// none finished, the explained variance is for constant returns, and
    /// the mean standard deviation is for a deterministic head.
    fn metric_may_be_undefined(&self, name: &str) -> bool {
        matches!(
            name,
            "ep_return" | "ep_length" | "explained_variance" | "std"
        )
    }
    type Problem = PpoProblem;
    type State = PpoState;
    type Error = PgError;

    fn name(&self) -> &'static str {
        "ppo"
    }

    /// The config (less `updates`, which may be raised to extend a
    /// finished run, unless the learning rate is annealed over it), the
    /// hidden shape and, for a run from a starting policy, its digest.
    fn settings(&self) -> serde_json::Value {
        let mut c = self.cfg.clone();
        if !c.anneal_lr {
            c.updates = 0;
        }
        let mut s = serde_json::json!({ "config": c, "hidden": self.hidden });
        if let Some(p) = &self.init {
            s["init_policy"] = format!("{:016x}", policy_digest(p)).into();
        }
        s
    }

    fn max_iters(&self) -> usize {
        self.cfg.updates
    }

    fn init(&mut self, problem: &PpoProblem, rng: &mut Rng) -> Result<PpoState, PgError> {
        let env = (problem.maker)()?;
        self.init_state(env.as_ref(), rng)
    }

    fn next_iter(
        &mut self,
        problem: &PpoProblem,
        state: &mut PpoState,
        rng: &mut Rng,
    ) -> Result<Metrics, PgError> {
        let t0 = Instant::now();
        // The policy acts and trains with the statistics of all earlier
        // batches; refreshing also rebuilds the f32 cache that a
        // deserialised normaliser lacks, so resumed runs are exact.
        if let Some(s) = &mut state.obs_stats {
            s.refresh();
            state.policy.norm = Some(s.clone());
        }
        let (batch, rets, lens) = self.rollout(problem, state, rng)?;
        let lr = if self.cfg.anneal_lr {
            self.cfg.learning_rate
                * (1.0 - state.updates as f64 / self.cfg.updates.max(1) as f64).max(0.0)
        } else {
            self.cfg.learning_rate
        };
        if self.cfg.value_warmup > 0 && state.updates == self.cfg.value_warmup {
            // The policy's first step after the warm-up: with the step count
            // of the warm-up and zero moments, Adam's bias correction would
            // make its first policy steps several times `lr`; restart it.
            state.adam = Adam::new(state.adam.m.len());
        }
        let s = self.optimise(state, &batch, lr, rng)?;
        state.frames += batch.n as u64;
        state.updates += 1;
        if let Some((at, value)) = state.policy.first_non_finite().or_else(|| {
            state
                .value
                .first_non_finite()
                .map(|(w, x)| (format!("value {w}"), x))
        }) {
            return Err(diverged(state.updates - 1, &format!("policy {at}"), value));
        }
        let mut eval_return = None;
        if self.cfg.eval_every > 0
            && (state.updates.is_multiple_of(self.cfg.eval_every)
                || state.updates >= self.cfg.updates)
        {
            let rep = evaluate_policy(
                &problem.maker,
                &state.policy,
                self.cfg.eval_episodes,
                SELECT_SEED,
            )?;
            // environments refuse non-finite rewards, so `r` is finite
            let r = rep.task_return.mean;
            if state.best.as_ref().is_none_or(|b| r > b.mean_return) {
                state.best = Some(BestPolicy {
                    policy: state.policy.clone(),
                    mean_return: r,
                    update: state.updates,
                });
            }
            eval_return = Some(r);
        }
        let mean = |v: &[f64]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let ev = explained_variance(&batch.values, &batch.returns);
        let std = if state.policy.log_std.is_empty() {
            f64::NAN
        } else {
            state
                .policy
                .log_std
                .iter()
                .map(|l| (*l as f64).exp())
                .sum::<f64>()
                / state.policy.log_std.len() as f64
        };
        let dt = t0.elapsed().as_secs_f64();
        let mut m = Metrics::new();
        if let Some(r) = eval_return {
            m = m.with("eval_return", r);
        }
        Ok(m.with("ep_return", mean(&rets))
            .with("ep_length", mean(&lens))
            .with("episodes", rets.len() as f64)
            .with("frames", state.frames as f64)
            .with("policy_loss", s.policy)
            .with("value_loss", s.value)
            .with("entropy", s.entropy)
            .with("approx_kl", s.kl)
            .with("clip_fraction", s.clip_frac)
            .with("grad_norm", s.grad_norm)
            .with("explained_variance", ev)
            .with("std", std)
            .with("lr", lr)
            .with("fps", batch.n as f64 / dt.max(1e-9)))
    }
}

/// A digest (FNV-1a) of a policy's parameters, log std and normaliser,
/// for the checkpoint settings of a run that starts from it (or, in
/// distillation, copies it).
pub(crate) fn policy_digest(p: &Mlp) -> u64 {
    let mut d = Digest::new().f64s(&p.params_flat()).f32s(&p.log_std);
    if let Some(n) = &p.norm {
        d = d.f64s(&n.mean).f64s(&n.var);
    }
    d.finish()
}

fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len() as f64;
    let mt = target.iter().map(|x| *x as f64).sum::<f64>() / n;
    let vt = target.iter().map(|x| (*x as f64 - mt).powi(2)).sum::<f64>() / n;
    let md = pred
        .iter()
        .zip(target)
        .map(|(p, t)| *t as f64 - *p as f64)
        .sum::<f64>()
        / n;
    let vd = pred
        .iter()
        .zip(target)
        .map(|(p, t)| (*t as f64 - *p as f64 - md).powi(2))
        .sum::<f64>()
        / n;
    if vt == 0.0 { f64::NAN } else { 1.0 - vd / vt }
}

/// Evaluates `policy` deterministically (Gaussian mean / argmax) on
/// `episodes` episodes whose seeds derive from `seed`, with
/// [`caaps_core::evaluate`].
///
/// # Errors
///
/// [`PgError::Core`] for an environment that cannot be made or refuses a
/// step (an action that does not fit its space, for instance a policy
/// trained for another environment).
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::{PpoProblem, evaluate_policy};
///
/// let problem = PpoProblem::new(&caaps_envs::registry(), "CartPole-v1")?;
/// // Zero weights: equal logits, the argmax always pushes left.
/// let left = Mlp::new(4, &[8], 2, Activation::Tanh, Head::Categorical);
/// let report = evaluate_policy(&problem.maker, &left, 5, 1)?;
/// assert_eq!(report.episodes.len(), 5);
/// // CartPole pays 1 per step; pushing one way, the pole falls in a few steps
/// assert_eq!(report.task_return.mean, report.length.mean);
/// assert!(report.task_return.mean < 20.0);
/// // The same seed gives the same episodes.
/// assert_eq!(evaluate_policy(&problem.maker, &left, 5, 1)?.task_return, report.task_return);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn evaluate_policy(
    maker: &EnvMaker,
    policy: &Mlp,
    episodes: usize,
    seed: u64,
) -> Result<EvalReport> {
    let p = Arc::new(policy.clone());
    let seeds: Vec<u64> = (0..episodes as u64)
        .map(|i| derive_seed(seed, STREAM_EVAL, i))
        .collect();
    Ok(evaluate(
        maker,
        || Ok(Box::new(SinglePolicyAgent::new(p.clone(), 0, 1.0)) as Box<dyn Agent>),
        &seeds,
        &RolloutSpec::default(),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use caaps_core::rng::rng;

    /// Finite differences of the full PPO minibatch loss (clipped surrogate,
    /// clipped value loss, entropy) against the hand-written gradient, for
    /// both heads.
    #[test]
    fn ppo_loss_gradient_matches_finite_differences() {
        for head in [Head::Gaussian, Head::Categorical] {
            let (od, out) = (3, if head == Head::Gaussian { 2 } else { 3 });
            let mut policy = Mlp::new(od, &[6], out, Activation::Tanh, head);
            policy.init_orthogonal(1.0, &mut rng(1));
            if head == Head::Gaussian {
                policy.log_std = vec![-0.3, 0.2];
            }
            let mut value = Mlp::new(od, &[5], 1, Activation::Tanh, Head::Linear);
            value.init_orthogonal(1.0, &mut rng(2));
            let n = 12;
            let mut r = rng(3);
            let obs: Vec<f32> = (0..n * od).map(|_| 2.0 * r.random::<f32>() - 1.0).collect();
            let ad = if head == Head::Gaussian { out } else { 1 };
            let actions: Vec<f32> = (0..n * ad)
                .map(|_| {
                    if head == Head::Gaussian {
                        r.random::<f32>() * 2.0 - 1.0
                    } else {
                        r.random_range(0..out) as f32
                    }
                })
                .collect();
            let cfg = PpoConfig {
                ent_coef: 0.05,
                clip_range_vf: Some(0.2),
                ..Default::default()
            };
            let mut sc = Scratch::default();
            // old log-probs: the current ones shifted away from the clip
            // kinks (inside, and far outside, the clip range).
            let idx: Vec<usize> = (0..n).collect();
            let mut b = Batch {
                n,
                obs,
                actions,
                logp: vec![0.0; n],
                values: vec![0.0; n],
                adv: (0..n).map(|_| r.random::<f32>() * 2.0 - 1.0).collect(),
                returns: (0..n).map(|_| r.random::<f32>() * 2.0 - 1.0).collect(),
            };
            let vt = grad::forward(&value, &b.obs, n, &mut Tape::new()).to_vec();
            for (i, (v, p)) in b.values.iter_mut().zip(&vt).enumerate() {
                // old values: near (inside the clip) or far from the prediction
                *v = p + if i % 2 == 0 { 0.05 } else { 0.6 };
            }
            let lp_now: Vec<f64> = {
                let o = grad::forward(&policy, &b.obs, n, &mut Tape::new()).to_vec();
                (0..n)
                    .map(|i| {
                        let oo = &o[i * out..(i + 1) * out];
                        match head {
                            Head::Categorical => log_softmax_at(oo, b.actions[i] as usize),
                            _ => (0..out)
                                .map(|j| {
                                    let z = (b.actions[i * ad + j] - oo[j]) as f64
                                        / (policy.log_std[j] as f64).exp();
                                    -0.5 * z * z - policy.log_std[j] as f64 - 0.5 * LN_2PI
                                })
                                .sum(),
                        }
                    })
                    .collect()
            };
            for i in 0..n {
                let shift = [0.0, 0.05, -0.08, 0.6, -0.7][i % 5];
                b.logp[i] = (lp_now[i] - shift) as f32;
            }
            loss_and_grad(&cfg, &policy, &value, &b, &idx, od, &mut sc, true);
            let g = sc.flat_g.clone();
            let np = policy.num_params();
            let nl = policy.log_std.len();
            let mut p = vec![0.0f32; g.len()];
            grad::read_params(&policy, &mut p[..np]);
            p[np..np + nl].copy_from_slice(&policy.log_std);
            grad::read_params(&value, &mut p[np + nl..]);
            let loss_at = |p: &[f32], sc: &mut Scratch| {
                let mut pp = policy.clone();
                let mut vv = value.clone();
                grad::write_params(&mut pp, &p[..np]);
                pp.log_std.copy_from_slice(&p[np..np + nl]);
                grad::write_params(&mut vv, &p[np + nl..]);
                loss_and_grad(&cfg, &pp, &vv, &b, &idx, od, sc, false).total
            };
            let eps = 2e-3f32;
            let mut worst = 0.0f64;
            for k in 0..p.len() {
                let mut q = p.clone();
                q[k] += eps;
                let lp = loss_at(&q, &mut sc);
                q[k] -= 2.0 * eps;
                let lm = loss_at(&q, &mut sc);
                let fd = (lp - lm) / (2.0 * eps as f64);
                worst = worst.max((fd - g[k] as f64).abs() / (1.0 + fd.abs()));
            }
            assert!(worst < 2e-3, "{head:?}: worst relative error {worst}");
        }
    }
}
