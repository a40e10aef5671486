//! Configurations of the three trainers, validated once with caaps-core's
//! shared checkers (see [`PgError::Config`]).
//!
//! Every struct is a serde struct with `Default`, `deny_unknown_fields` and
//! `default`, so a config file gives only what it changes. [`PgConfig`]
//! swaps trainers by `kind`:
//!
//! ```
//! use caaps_pg::PgConfig;
//! let c: PgConfig = serde_json::from_str(r#"{"kind": "ppo", "updates": 20}"#).unwrap();
//! match c {
//!     PgConfig::Ppo(p) => assert_eq!((p.updates, p.gamma), (20, 0.99)),
//!     _ => unreachable!(),
//! }
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{PgError, Result};

/// [`PgError::StaleModel`] for `model` listing `diff`, if it is not empty.
pub(crate) fn refuse_if_any(
    model: &std::path::Path,
    diff: Vec<caaps_core::FieldDiff>,
) -> Result<()> {
    if diff.is_empty() {
        Ok(())
    } else {
        Err(PgError::StaleModel {
            path: model.to_path_buf(),
            diff,
        })
    }
}

use caaps_core::config::{
    ConfigError, Interval, at_least_one, finite, hidden_widths, in_range, non_negative, positive,
};

/// PPO (Schulman et al. 2017) with the thesis' Table A.1 as defaults
/// (`docs/THESIS.md#candidate-training-ppo`).
///
/// | field | default | Table A.1 |
/// |---|---|---|
/// | `gamma` | 0.99 | 0.99 |
/// | `gae_lambda` | 0.95 | 0.95 |
/// | `learning_rate` | 3e-4 | 3e-4 |
/// | `clip_range` | 0.2 | 0.2 |
/// | `clip_range_vf` | 0.2 | 0.2 |
/// | `vf_coef` | 0.5 | 0.5 |
/// | `ent_coef` | 0.0 | 0.0 |
/// | `max_grad_norm` | 0.5 | 0.5 |
/// | `n_epochs` | 10 | 10 |
/// | `n_minibatches` | 32 | 32 |
/// | `frames_per_update` | 32000 | 32000 |
/// | `updates` | 600 | 600 |
///
/// The rest follow PPO2 / Stable-Baselines3: a separate `[64, 64]` tanh
/// value network, running observation normalisation, reward scaling by the
/// running standard deviation of the discounted return (PPO2's
/// `VecNormalize`), advantages normalised per minibatch, Adam with
/// `eps = 1e-5`, orthogonal initialisation, log std starting at 0.
///
/// # Examples
///
/// ```
/// use caaps_pg::PpoConfig;
///
/// let table_a1 = PpoConfig::default();
/// assert_eq!(
///     (table_a1.frames_per_update, table_a1.n_minibatches, table_a1.updates),
///     (32000, 32, 600)
/// );
///
/// // A config file gives only what it changes; unknown fields are refused.
/// let tiny: PpoConfig = serde_json::from_str(
///     r#"{"updates": 2, "frames_per_update": 256, "n_minibatches": 4, "clip_range_vf": null}"#,
/// )?;
/// assert_eq!((tiny.clip_range_vf, tiny.gamma), (None, 0.99));
/// assert!(tiny.validate().is_ok());
/// assert!(serde_json::from_str::<PpoConfig>(r#"{"update": 2}"#).is_err());
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Discount factor.
    pub gamma: f64,
    /// GAE's lambda.
    pub gae_lambda: f64,
    /// Adam step size.
    pub learning_rate: f64,
    /// Anneal the step size linearly to 0 over `updates` (PPO2's MuJoCo
    /// setting); off by default.
    pub anneal_lr: bool,
    /// Policy ratio clip `epsilon`.
    pub clip_range: f64,
    /// Value clip around the old value prediction; `null` turns it off.
    pub clip_range_vf: Option<f64>,
    /// Weight of the value loss.
    pub vf_coef: f64,
    /// Weight of the entropy bonus.
    pub ent_coef: f64,
    /// Gradient-norm clip over all parameters (policy, log std, value).
    pub max_grad_norm: f64,
    /// Passes over each batch.
    pub n_epochs: usize,
    /// Minibatches per pass.
    pub n_minibatches: usize,
    /// Environment frames collected per update.
    pub frames_per_update: usize,
    /// Number of updates (the trainer's iteration budget).
    pub updates: usize,
    /// Environments stepped side by side (each gets
    /// `frames_per_update / num_envs` frames per update).
    pub num_envs: usize,
    /// Hidden widths of the value network.
    pub value_hidden: Vec<usize>,
    /// Running observation normalisation (stored in the policy file).
    pub normalize_obs: bool,
    /// Scale rewards by the running std of the discounted return.
    pub normalize_reward: bool,
    /// Normalise advantages per minibatch.
    pub normalize_advantage: bool,
    /// Adam's epsilon.
    pub adam_eps: f64,
    /// Initial log standard deviation of the Gaussian head.
    pub init_log_std: f64,
    /// Stop an update's epochs early when the approximate KL exceeds this.
    pub target_kl: Option<f64>,
    /// Keep the best policy seen (Stable-Baselines3's `EvalCallback` with
    /// `best_model_save_path`): every `eval_every` updates, and after the
    /// last one, the policy is evaluated deterministically on
    /// `eval_episodes` fixed episodes, and the one with the highest mean
    /// return is the one saved. 0 (the default) saves the last policy.
    /// Training itself is unchanged: the same seed collects the same data
    /// with or without it.
    #[serde(skip_serializing_if = "is_zero")]
    pub eval_every: usize,
    /// Episodes of each evaluation of `eval_every` (their seeds are fixed
    /// and differ from every study's evaluation seeds).
    #[serde(skip_serializing_if = "is_default_eval_episodes")]
    pub eval_episodes: usize,
    /// Updates at the start of the run that train only the value network
    /// (the policy and its log std stay as they are). For a run that starts
    /// from a trained policy ([`crate::Ppo::starting_from`]): a fresh value
    /// network's advantages are noise, and without a warm-up the first
    /// updates would move the policy by them. Must be below `updates`; 0
    /// (the default) trains both from the start.
    #[serde(skip_serializing_if = "is_zero")]
    pub value_warmup: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

const DEFAULT_EVAL_EPISODES: usize = 10;

fn is_default_eval_episodes(n: &usize) -> bool {
    *n == DEFAULT_EVAL_EPISODES
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            gae_lambda: 0.95,
            learning_rate: 3e-4,
            anneal_lr: false,
            clip_range: 0.2,
            clip_range_vf: Some(0.2),
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: 0.5,
            n_epochs: 10,
            n_minibatches: 32,
            frames_per_update: 32000,
            updates: 600,
            num_envs: 1,
            value_hidden: vec![64, 64],
            normalize_obs: true,
            normalize_reward: true,
            normalize_advantage: true,
            adam_eps: 1e-5,
            init_log_std: 0.0,
            target_kl: None,
            eval_every: 0,
            eval_episodes: DEFAULT_EVAL_EPISODES,
            value_warmup: 0,
        }
    }
}

impl PpoConfig {
    /// Checks every value; the first bad one is returned as a typed error
    /// naming its field.
    ///
    /// # Errors
    ///
    /// [`PgError::Config`] naming the field, with the reason
    /// ([`caaps_core::ConfigReason`]): `OutOfRange` for `gamma` outside
    /// `(0, 1]` and `gae_lambda` outside `[0, 1]`; `NotFinite` for
    /// `init_log_std`; `NotPositive` for `learning_rate`, `clip_range`,
    /// `clip_range_vf`, `max_grad_norm`, `adam_eps` and `target_kl`;
    /// `Negative` for `vf_coef` and `ent_coef`; `Zero` for `n_epochs`,
    /// `n_minibatches`, `frames_per_update`, `updates`, `num_envs` and (with
    /// `eval_every`) `eval_episodes`; `BadShape` for `value_hidden`; `Other`
    /// for a `value_warmup` that leaves no policy update, a
    /// `frames_per_update` that is not a multiple of `num_envs` (field
    /// `num_envs`) and fewer frames than `n_minibatches`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::ConfigReason;
    /// use caaps_pg::{PgError, PpoConfig};
    ///
    /// let bad = PpoConfig { gamma: 1.5, ..Default::default() };
    /// let err = bad.validate().unwrap_err();
    /// assert!(matches!(&err, PgError::Config(c)
    ///     if c.field == "gamma" && matches!(c.reason, ConfigReason::OutOfRange { .. })));
    /// assert_eq!(err.to_string(), "invalid config value for `gamma`: 1.5 is not in (0, 1]");
    ///
    /// let odd = PpoConfig { frames_per_update: 1001, num_envs: 2, ..Default::default() };
    /// assert_eq!(odd.validate().unwrap_err().field(), Some("num_envs"));
    /// let warm = PpoConfig { updates: 3, value_warmup: 3, ..Default::default() };
    /// assert_eq!(warm.validate().unwrap_err().field(), Some("value_warmup"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        in_range("gamma", self.gamma, Interval::left_open(0.0, 1.0))?;
        in_range("gae_lambda", self.gae_lambda, Interval::closed(0.0, 1.0))?;
        positive("learning_rate", self.learning_rate)?;
        positive("clip_range", self.clip_range)?;
        if let Some(c) = self.clip_range_vf {
            positive("clip_range_vf", c)?;
        }
        non_negative("vf_coef", self.vf_coef)?;
        non_negative("ent_coef", self.ent_coef)?;
        positive("max_grad_norm", self.max_grad_norm)?;
        at_least_one("n_epochs", self.n_epochs)?;
        at_least_one("n_minibatches", self.n_minibatches)?;
        at_least_one("frames_per_update", self.frames_per_update)?;
        at_least_one("updates", self.updates)?;
        at_least_one("num_envs", self.num_envs)?;
        hidden_widths("value_hidden", &self.value_hidden)?;
        positive("adam_eps", self.adam_eps)?;
        finite("init_log_std", self.init_log_std)?;
        if let Some(k) = self.target_kl {
            positive("target_kl", k)?;
        }
        if self.eval_every > 0 {
            at_least_one("eval_episodes", self.eval_episodes)?;
        }
        if self.value_warmup >= self.updates {
            return Err(ConfigError::other(
                "value_warmup",
                format!(
                    "{} warm-up updates leave none of the {} updates to train the policy",
                    self.value_warmup, self.updates
                ),
            )
            .into());
        }
        if !self.frames_per_update.is_multiple_of(self.num_envs) {
            return Err(ConfigError::other(
                "num_envs",
                format!(
                    "frames_per_update {} is not a multiple of num_envs {}",
                    self.frames_per_update, self.num_envs
                ),
            )
            .into());
        }
        if self.frames_per_update < self.n_minibatches {
            return Err(ConfigError::other(
                "n_minibatches",
                format!(
                    "{} minibatches cannot be cut from {} frames",
                    self.n_minibatches, self.frames_per_update
                ),
            )
            .into());
        }
        Ok(())
    }
}

/// The baseline subtracted from REINFORCE's returns.
///
/// # Examples
///
/// ```
/// use caaps_pg::{Baseline, ReinforceConfig};
///
/// assert_eq!(Baseline::default(), Baseline::Value);
/// let c: ReinforceConfig = serde_json::from_str(r#"{"baseline": "mean"}"#)?;
/// assert_eq!(c.baseline, Baseline::Mean);
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Baseline {
    /// No baseline (plain REINFORCE).
    None,
    /// A running mean of the returns per time step of the episode
    /// (exponential, decay `baseline_decay`).
    Mean,
    /// A learned state-value network (`value_hidden`), fitted to the
    /// returns by least squares.
    #[default]
    Value,
}

/// REINFORCE (Williams 1992) on the softmax selector, with the augmented
/// reward `r - w p(chosen)` of the task, a baseline and an entropy bonus.
///
/// # Examples
///
/// ```
/// use caaps_pg::{Baseline, ReinforceConfig};
///
/// let c = ReinforceConfig { iterations: 30, ..Default::default() };
/// assert_eq!((c.episodes_per_iter, c.baseline, c.gae_lambda), (8, Baseline::Value, 1.0));
/// assert!(c.validate().is_ok());
///
/// let bad = ReinforceConfig { temperature: 0.0, ..c };
/// assert_eq!(bad.validate().unwrap_err().field(), Some("temperature"));
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReinforceConfig {
    /// Gradient steps (the trainer's iteration budget).
    pub iterations: usize,
    /// Episodes collected per gradient step.
    pub episodes_per_iter: usize,
    /// Adam step size of the selector.
    pub learning_rate: f64,
    /// Softmax temperature of the stochastic selector during training.
    pub temperature: f64,
    /// The baseline.
    pub baseline: Baseline,
    /// Decay of the running-mean baseline.
    pub baseline_decay: f64,
    /// Hidden widths of the value baseline.
    pub value_hidden: Vec<usize>,
    /// Adam step size of the value baseline.
    pub value_learning_rate: f64,
    /// Gradient steps on the value baseline per iteration.
    pub value_epochs: usize,
    /// Weight of the entropy bonus.
    pub entropy_coef: f64,
    /// Gradient-norm clip of the selector gradient.
    pub max_grad_norm: f64,
    /// Normalise advantages over each batch.
    pub normalize_advantage: bool,
    /// GAE's lambda over decisions with the baseline as value function;
    /// 1 (the default) is Monte-Carlo REINFORCE with a baseline.
    pub gae_lambda: f64,
    /// Output-layer gain of the selector's orthogonal initialisation (small:
    /// start near uniform choice).
    pub init_gain: f64,
}

impl Default for ReinforceConfig {
    fn default() -> Self {
        ReinforceConfig {
            iterations: 100,
            episodes_per_iter: 8,
            learning_rate: 1e-2,
            temperature: 1.0,
            baseline: Baseline::Value,
            baseline_decay: 0.9,
            value_hidden: vec![64],
            value_learning_rate: 3e-3,
            value_epochs: 5,
            entropy_coef: 1e-3,
            max_grad_norm: 0.5,
            normalize_advantage: true,
            gae_lambda: 1.0,
            init_gain: 0.01,
        }
    }
}

impl ReinforceConfig {
    /// Checks every value.
    ///
    /// # Errors
    ///
    /// [`PgError::Config`] for 0 `iterations`, and those of
    /// [`ReinforceConfig::validate_step`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::{PgError, ReinforceConfig};
    ///
    /// let c = ReinforceConfig { iterations: 0, ..Default::default() };
    /// assert!(matches!(c.validate(), Err(PgError::Config(e)) if e.field == "iterations"));
    /// assert!(c.validate_step().is_ok()); // what the hybrid checks
    /// ```
    pub fn validate(&self) -> Result<()> {
        at_least_one("iterations", self.iterations)?;
        self.validate_step()
    }

    /// Checks the values used by one gradient step (all but
    /// `iterations`; the hybrid uses these).
    ///
    /// # Errors
    ///
    /// [`PgError::Config`] naming the field, with the reason
    /// ([`caaps_core::ConfigReason`]): `Zero` for `episodes_per_iter` and
    /// `value_epochs`; `NotPositive` for `learning_rate`, `temperature`,
    /// `value_learning_rate` and `max_grad_norm`; `Negative` for
    /// `entropy_coef` and `init_gain`; `OutOfRange` for `baseline_decay`
    /// outside `[0, 1)` and `gae_lambda` outside `[0, 1]`; `BadShape` for
    /// `value_hidden`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::ReinforceConfig;
    ///
    /// let c = ReinforceConfig { value_hidden: vec![64, 0], ..Default::default() };
    /// let err = c.validate_step().unwrap_err();
    /// assert_eq!(err.field(), Some("value_hidden"));
    /// assert!(err.to_string().contains("[64, 0]"));
    /// ```
    pub fn validate_step(&self) -> Result<()> {
        at_least_one("episodes_per_iter", self.episodes_per_iter)?;
        positive("learning_rate", self.learning_rate)?;
        positive("temperature", self.temperature)?;
        in_range(
            "baseline_decay",
            self.baseline_decay,
            Interval::right_open(0.0, 1.0),
        )?;
        hidden_widths("value_hidden", &self.value_hidden)?;
        positive("value_learning_rate", self.value_learning_rate)?;
        at_least_one("value_epochs", self.value_epochs)?;
        non_negative("entropy_coef", self.entropy_coef)?;
        positive("max_grad_norm", self.max_grad_norm)?;
        non_negative("init_gain", self.init_gain)?;
        in_range("gae_lambda", self.gae_lambda, Interval::closed(0.0, 1.0))?;
        Ok(())
    }
}

/// A trainer configuration, chosen by `kind`.
///
/// # Examples
///
/// ```
/// use caaps_pg::PgConfig;
///
/// let c: PgConfig = serde_json::from_str(r#"{"kind": "reinforce", "iterations": 0}"#)?;
/// assert!(matches!(&c, PgConfig::Reinforce(r) if r.episodes_per_iter == 8));
/// // `validate` checks the inner configuration
/// assert_eq!(c.validate().unwrap_err().field(), Some("iterations"));
/// // a `kind` that is not a trainer of this crate
/// assert!(serde_json::from_str::<PgConfig>(r#"{"kind": "cem"}"#).is_err());
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PgConfig {
    /// `{ kind = "ppo", ... }`
    Ppo(PpoConfig),
    /// `{ kind = "reinforce", ... }`
    Reinforce(ReinforceConfig),
    /// `{ kind = "hybrid", ... }`
    Hybrid(crate::hybrid::HybridConfig),
}

impl PgConfig {
    /// Validates the inner configuration.
    ///
    /// # Errors
    ///
    /// Those of [`PpoConfig::validate`], [`ReinforceConfig::validate`] or
    /// [`crate::HybridConfig::validate`] (see the type's example).
    pub fn validate(&self) -> Result<()> {
        match self {
            PgConfig::Ppo(c) => c.validate(),
            PgConfig::Reinforce(c) => c.validate(),
            PgConfig::Hybrid(c) => c.validate(),
        }
    }
}
