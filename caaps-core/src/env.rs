//! The environment trait (Gymnasium semantics) and the registry that makes
//! environments by id.
//!
//! An [`Env`] keeps its current observation; [`Env::reset`] and
//! [`Env::step`] return a borrow of it, so stepping allocates nothing.
//! Observations are `f64` slices; environments that Gymnasium defines with
//! `float32` observations round them through `f32`, so a policy sees the
//! same numbers it would see in Python.

use std::sync::Arc;

use crate::error::{CoreError, Result};
use crate::space::Space;

/// What one environment step returns (Gymnasium's `step` tuple without
/// `info`).
///
/// # Examples
///
/// ```
/// use caaps_core::Env;
/// use caaps_core::testing::SignEnv;
/// let mut env = SignEnv::new();
/// let x = env.reset(Some(1))[0];
/// let step = env.step(&[x.signum()])?;
/// assert_eq!(step.reward, 1.0); // the sign task rewards the right sign
/// assert_eq!(step.obs.len(), 1);
/// assert!(!step.terminated && !step.truncated);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Step<'a> {
    /// The observation after the step.
    pub obs: &'a [f64],
    /// The reward of the step.
    pub reward: f64,
    /// The episode ended in a terminal state of the task.
    pub terminated: bool,
    /// The episode was cut by the time limit.
    pub truncated: bool,
}

/// A control task with Gymnasium's semantics.
///
/// `Env` is `Send` so that a population evaluator can move one environment to
/// each worker thread; environments are cheap to create, one per thread.
///
/// # Examples
///
/// An episode by hand (what [`crate::run_episode`] does for an agent):
///
/// ```
/// use caaps_core::testing::sign_registry;
/// let mut env = sign_registry().make("Sign-v0")?;
/// assert_eq!(env.observation_space().flat_dim(), 1);
/// env.reset(Some(0));
/// let mut steps = 0;
/// loop {
///     let x = env.obs()[0];
///     let step = env.step(&[x])?; // the observation has the right sign
///     steps += 1;
///     if step.terminated || step.truncated {
///         break;
///     }
/// }
/// assert_eq!(Some(steps), env.max_episode_steps());
/// assert!(env.step(&[0.0, 0.0]).is_err()); // a wrong-length action
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait Env: Send {
    /// The registry id, such as `"Pendulum-v1"`.
    fn id(&self) -> &str;
    /// The observation space.
    fn observation_space(&self) -> &Space;
    /// The action space.
    fn action_space(&self) -> &Space;
    /// The time limit in steps (Gymnasium's `max_episode_steps`), if any.
    fn max_episode_steps(&self) -> Option<usize>;
    /// Starts an episode. With `Some(seed)` the environment's generator is
    /// re-seeded first (so the same seed gives the same initial state);
    /// with `None` it goes on from its current state.
    fn reset(&mut self, seed: Option<u64>) -> &[f64];
    /// Applies `action` (clipped to the action space, as Gymnasium's
    /// environments do) and advances one step.
    ///
    /// # Errors
    ///
    /// On an action of the wrong length ([`CoreError::Dimension`]), on NaN
    /// in the action ([`CoreError::NonFinite`]), and when the dynamics
    /// produce a non-finite observation or reward
    /// ([`CoreError::EnvNonFinite`], see [`check_finite`]).
    fn step(&mut self, action: &[f64]) -> Result<Step<'_>>;
    /// The internal simulator state (for classic control the variables
    /// Gymnasium keeps in `env.unwrapped.state`).
    fn state(&self) -> Vec<f64>;
    /// Overwrites the internal state, recomputing the observation.
    /// Used to replay reference traces one step at a time.
    ///
    /// # Errors
    ///
    /// A state of the wrong length ([`CoreError::Dimension`]), or one the
    /// environment cannot take.
    fn set_state(&mut self, state: &[f64]) -> Result<()>;
    /// The current observation.
    fn obs(&self) -> &[f64];
}

/// A constructor of environments, shareable between threads. Fallible: an
/// environment that cannot be built (a MuJoCo model its library refuses)
/// is an error for the caller, not a panic in a worker thread.
///
/// # Examples
///
/// ```
/// use caaps_core::EnvMaker;
/// use caaps_core::testing::sign_registry;
/// let make: EnvMaker = sign_registry().maker("Sign-v0")?;
/// // One environment per worker thread, from the same constructor.
/// let ids = std::thread::scope(|s| {
///     let h = s.spawn(|| make().map(|env| env.id().to_string()));
///     h.join().unwrap()
/// })?;
/// assert_eq!(ids, "Sign-v0");
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub type EnvMaker = Arc<dyn Fn() -> Result<Box<dyn Env>> + Send + Sync>;

/// One registered environment.
///
/// # Examples
///
/// ```
/// use caaps_core::testing::sign_registry;
/// let registry = sign_registry();
/// let spec = &registry.specs()[0];
/// assert_eq!((spec.id.as_str(), spec.description.as_str()), ("Sign-v0", "sign test task"));
/// let env = (spec.make)()?;
/// assert_eq!(env.id(), spec.id);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone)]
pub struct EnvSpec {
    /// The id.
    pub id: String,
    /// One-line description.
    pub description: String,
    /// The constructor.
    pub make: EnvMaker,
}

impl std::fmt::Debug for EnvSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvSpec")
            .field("id", &self.id)
            .field("description", &self.description)
            .finish()
    }
}

/// Environments by id. `caaps_envs::registry()` returns one with every
/// environment of the workspace; users register their own with
/// [`EnvRegistry::register`].
///
/// # Examples
///
/// ```
/// use caaps_core::{CoreError, EnvRegistry};
/// use caaps_core::testing::SignEnv;
/// let mut reg = EnvRegistry::new();
/// reg.register("MySign-v0", "the sign task again", || Box::new(SignEnv::new()));
/// reg.register_unavailable("Hopper-v5", "build with `--features mujoco`");
/// assert_eq!(reg.make("MySign-v0")?.max_episode_steps(), Some(20));
/// assert!(matches!(reg.make("Hopper-v5"), Err(CoreError::UnavailableEnv { .. })));
/// let Err(CoreError::UnknownEnv { known, .. }) = reg.make("CartPole-v1") else {
///     panic!("CartPole-v1 is not registered");
/// };
/// assert_eq!(known, "MySign-v0"); // the error lists what there is
/// # Ok::<(), CoreError>(())
/// ```
#[derive(Clone, Debug, Default)]
pub struct EnvRegistry {
    specs: Vec<EnvSpec>,
    /// Ids known but not built in, with the reason (for example a cargo
    /// feature that is off).
    unavailable: Vec<(String, String)>,
}

impl EnvRegistry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) an environment whose construction cannot fail.
    pub fn register<F>(&mut self, id: &str, description: &str, make: F)
    where
        F: Fn() -> Box<dyn Env> + Send + Sync + 'static,
    {
        self.register_fallible(id, description, move || Ok(make()));
    }

    /// Adds (or replaces) an environment whose construction may fail (its
    /// error reaches whoever asks for an instance).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{CoreError, EnvRegistry};
    /// let mut reg = EnvRegistry::new();
    /// reg.register_fallible("Broken-v0", "a model its library refuses", || {
    ///     Err(CoreError::config("model", "no such file"))
    /// });
    /// let maker = reg.maker("Broken-v0")?; // known...
    /// assert!(matches!(maker(), Err(CoreError::Config(_)))); // ...but not buildable
    /// # Ok::<(), CoreError>(())
    /// ```
    pub fn register_fallible<F>(&mut self, id: &str, description: &str, make: F)
    where
        F: Fn() -> Result<Box<dyn Env>> + Send + Sync + 'static,
    {
        self.specs.retain(|s| s.id != id);
        self.specs.push(EnvSpec {
            id: id.to_string(),
            description: description.to_string(),
            make: Arc::new(make),
        });
    }

    /// Records `id` as known but not available in this build, so that
    /// asking for it gives `reason` (what to do to get it) instead of
    /// "unknown id". A later [`EnvRegistry::register`] of `id` wins.
    pub fn register_unavailable(&mut self, id: &str, reason: &str) {
        self.unavailable.retain(|(i, _)| i != id);
        self.unavailable.push((id.to_string(), reason.to_string()));
    }

    /// The registered environments, in registration order.
    pub fn specs(&self) -> &[EnvSpec] {
        &self.specs
    }

    /// The constructor for `id`.
    ///
    /// # Errors
    ///
    /// [`CoreError::UnavailableEnv`] for an id registered with
    /// [`EnvRegistry::register_unavailable`] (the error says how to get
    /// it), [`CoreError::UnknownEnv`] for any other unknown id (the error
    /// lists the known ones).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::testing::sign_registry;
    /// let maker = sign_registry().maker("Sign-v0")?;
    /// assert_eq!(maker()?.id(), "Sign-v0");
    /// let e = sign_registry().maker("Sign-v1").err().expect("not registered");
    /// assert_eq!(e.to_string(), r#"unknown environment id "Sign-v1"; known ids: Sign-v0"#);
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn maker(&self, id: &str) -> Result<EnvMaker> {
        if let Some(s) = self.specs.iter().find(|s| s.id == id) {
            return Ok(s.make.clone());
        }
        if let Some((_, reason)) = self.unavailable.iter().find(|(i, _)| i == id) {
            return Err(CoreError::UnavailableEnv {
                id: id.to_string(),
                reason: reason.clone(),
            });
        }
        Err(CoreError::UnknownEnv {
            id: id.to_string(),
            known: self
                .specs
                .iter()
                .map(|s| s.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    /// A new environment `id`.
    ///
    /// # Errors
    ///
    /// Those of [`EnvRegistry::maker`], and whatever the constructor
    /// returns (see [`EnvRegistry::register_fallible`]).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::testing::sign_registry;
    /// let mut env = sign_registry().make("Sign-v0")?;
    /// assert_eq!(env.reset(Some(3)).len(), env.observation_space().flat_dim());
    /// assert!(sign_registry().make("Pendulum-v1").is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn make(&self, id: &str) -> Result<Box<dyn Env>> {
        (self.maker(id)?)()
    }
}

/// Checks a freshly computed observation and reward for NaN or infinity.
/// Environments call this at the end of `step`.
///
/// # Errors
///
/// [`CoreError::EnvNonFinite`] naming `env`, `step` and whether the
/// observation or the reward is at fault (the observation is checked first).
///
/// # Examples
///
/// ```
/// use caaps_core::env::check_finite;
/// assert!(check_finite("Sign-v0", &[0.5], 1.0, 3).is_ok());
/// let e = check_finite("Sign-v0", &[f64::NAN], 1.0, 3).unwrap_err();
/// assert_eq!(e.to_string(), "environment Sign-v0 returned a non-finite observation at step 3");
/// let e = check_finite("Sign-v0", &[0.5], f64::INFINITY, 4).unwrap_err();
/// assert!(e.to_string().contains("non-finite reward at step 4"), "{e}");
/// ```
pub fn check_finite(env: &str, obs: &[f64], reward: f64, step: usize) -> Result<()> {
    if obs.iter().any(|v| !v.is_finite()) {
        return Err(CoreError::EnvNonFinite {
            env: env.to_string(),
            what: "observation",
            step,
        });
    }
    if !reward.is_finite() {
        return Err(CoreError::EnvNonFinite {
            env: env.to_string(),
            what: "reward",
            step,
        });
    }
    Ok(())
}
