//! The error type of caaps-core.

use thiserror::Error;

use crate::config::ConfigError;

/// Everything that can go wrong in caaps-core.
///
/// Every variant's message names what was being checked, so an error
/// printed at the top of a program says what to fix.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, CoreError, Head, Mlp};
/// let mut net = Mlp::new(2, &[], 1, Activation::Tanh, Head::Gaussian);
/// let e = net.set_params_flat(&[0.0; 2]).unwrap_err(); // 2 weights + 1 bias
/// assert!(matches!(e, CoreError::Dimension { expected: 3, got: 2, .. }));
/// assert_eq!(e.to_string(), "dimension mismatch for flat parameter vector: expected 3, got 2");
/// let e = CoreError::config("gamma", "1.5 is not in (0, 1]");
/// assert_eq!(e.to_string(), "invalid config value for `gamma`: 1.5 is not in (0, 1]");
/// ```
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CoreError {
    /// A vector had the wrong length.
    #[error("dimension mismatch for {what}: expected {expected}, got {got}")]
    Dimension {
        /// What was being checked.
        what: String,
        /// The length that was expected.
        expected: usize,
        /// The length that was given.
        got: usize,
    },
    /// A NaN or infinity where a finite number is needed.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where the value was found.
        what: String,
    },
    /// An action outside its space.
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// An environment id that the registry knows but this build lacks.
    #[error("environment {id:?} is not in this build: {reason}")]
    UnavailableEnv {
        /// The id asked for.
        id: String,
        /// Why, and what to do to get it.
        reason: String,
    },
    /// An environment id that the registry does not know.
    #[error("unknown environment id {id:?}; known ids: {known}")]
    UnknownEnv {
        /// The id asked for.
        id: String,
        /// The ids the registry knows, comma-separated.
        known: String,
    },
    /// A configuration value that cannot be used (the one config error
    /// shape every crate wraps, see [`crate::config`]).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A model file that cannot be read.
    #[error("model file {path}: {reason}")]
    Model {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A checkpoint that cannot be read or does not fit the run.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The environment produced a NaN or infinite observation or reward.
    #[error("environment {env} returned a non-finite {what} at step {step}")]
    EnvNonFinite {
        /// The environment id.
        env: String,
        /// `observation` or `reward`.
        what: &'static str,
        /// The step of the episode at which it happened.
        step: usize,
    },
    /// A stop was requested (Ctrl-C, SIGTERM; see [`crate::stop`]): the run
    /// wrote the checkpoint it had and returned. Rerunning resumes.
    #[error(
        "interrupted by {} during {during}{}",
        crate::stop::signal_name(*.signal),
        .checkpoint.as_ref().map(|c| format!(" (checkpoint written: {c})")).unwrap_or_default()
    )]
    Interrupted {
        /// The number of the signal that asked for the stop.
        signal: usize,
        /// What was running.
        during: String,
        /// The checkpoint written on the way out, if the run keeps one.
        checkpoint: Option<String>,
    },
    /// A trainer's iteration produced a NaN or infinite metric (a loss, a
    /// return, a parameter norm): the run stopped without writing that
    /// iteration's checkpoint, so the last good one stays.
    #[error(
        "{trainer} diverged at iteration {iter}: {metric} = {value}{}",
        .checkpoint.as_ref().map(|c| format!(" (the last good checkpoint, {c}, is kept)")).unwrap_or_default()
    )]
    Diverged {
        /// The trainer's name.
        trainer: String,
        /// The iteration (0-based) whose metrics were not finite.
        iter: usize,
        /// The first metric that was not finite.
        metric: String,
        /// Its value.
        value: f64,
        /// The checkpoint kept, if the run keeps one.
        checkpoint: Option<String>,
    },
    /// An error of another crate that travelled through one of core's
    /// traits (an [`crate::Objective`], an [`crate::AgentFactory`]): kept
    /// whole, so [`CoreError::downcast_ref`] gives the original type back.
    #[error(transparent)]
    External(Box<dyn std::error::Error + Send + Sync + 'static>),
    /// Input/output failure, with the path involved.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// (De)serialisation failure of JSON data.
    #[error("{what}: {source}")]
    Json {
        /// What was being read or written.
        what: String,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },
}

impl CoreError {
    /// Shorthand for a [`CoreError::Config`] with a reason in words
    /// ([`ConfigError::other`]).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::CoreError;
    /// let e = CoreError::config("threads", "must be at least 1");
    /// assert!(matches!(&e, CoreError::Config(c) if c.field == "threads"));
    /// ```
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        CoreError::Config(ConfigError::other(field, reason))
    }

    /// `Ok` if `got == expected`, else a [`CoreError::Dimension`] for
    /// `what`: the one length check of the state and data checks.
    ///
    /// # Errors
    ///
    /// [`CoreError::Dimension`] when the lengths differ.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::CoreError;
    /// assert!(CoreError::check_dim("weights", 3, 3).is_ok());
    /// let e = CoreError::check_dim("weights", 3, 2).unwrap_err();
    /// assert_eq!(e.to_string(), "dimension mismatch for weights: expected 3, got 2");
    /// ```
    pub fn check_dim(what: &str, expected: usize, got: usize) -> Result<(), CoreError> {
        if expected == got {
            Ok(())
        } else {
            Err(CoreError::Dimension {
                what: what.into(),
                expected,
                got,
            })
        }
    }

    /// Wraps another crate's error as [`CoreError::External`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::CoreError;
    /// let e = CoreError::external(std::fmt::Error);
    /// // Transparent: the message is the wrapped error's own.
    /// assert_eq!(e.to_string(), std::fmt::Error.to_string());
    /// ```
    pub fn external(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        CoreError::External(Box::new(e))
    }

    /// The wrapped error of a [`CoreError::External`], if it is an `E`.
    ///
    /// ```
    /// use caaps_core::CoreError;
    /// let e = CoreError::external(std::fmt::Error);
    /// assert!(e.downcast_ref::<std::fmt::Error>().is_some());
    /// assert!(CoreError::config("x", "y").downcast_ref::<std::fmt::Error>().is_none());
    /// ```
    pub fn downcast_ref<E: std::error::Error + 'static>(&self) -> Option<&E> {
        match self {
            CoreError::External(b) => b.downcast_ref::<E>(),
            _ => None,
        }
    }

    /// Shorthand for a [`CoreError::Io`].
    ///
    /// # Examples
    ///
    /// ```
    /// use std::io::{Error, ErrorKind};
    /// use caaps_core::CoreError;
    /// let e = CoreError::io("runs/report.json", Error::from(ErrorKind::NotFound));
    /// assert!(e.to_string().starts_with("runs/report.json: "), "{e}");
    /// ```
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        CoreError::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}

/// Result with [`CoreError`].
///
/// # Examples
///
/// ```
/// fn half(n: usize) -> caaps_core::Result<usize> {
///     if n % 2 == 1 {
///         return Err(caaps_core::CoreError::config("n", "must be even"));
///     }
///     Ok(n / 2)
/// }
/// assert_eq!(half(4)?, 2);
/// assert!(half(3).is_err());
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub type Result<T, E = CoreError> = std::result::Result<T, E>;

/// The error type of a [`crate::Trainer`]: the trainer crate's own type,
/// which the [`crate::Executor`] hands back unchanged, so a caller matches
/// on `CemError`, `PgError`, ... and never on a flattened string.
///
/// The executor's own failures (checkpoints, observers,
/// [`CoreError::Interrupted`], [`CoreError::Diverged`]) are core errors, so
/// the type must wrap one (`From<CoreError>`), and say where it holds one
/// ([`TrainerError::as_core_mut`]) so the executor can complete a
/// divergence a trainer reports with the checkpoint it keeps.
///
/// ```
/// use caaps_core::{CoreError, TrainerError};
/// let mut e = CoreError::config("samples", "must be at least 1");
/// assert!(e.as_core_mut().is_some());
/// ```
pub trait TrainerError: std::error::Error + From<CoreError> + Send + Sync + 'static {
    /// The core error this is, if it is one.
    fn as_core_mut(&mut self) -> Option<&mut CoreError>;
}

impl TrainerError for CoreError {
    fn as_core_mut(&mut self) -> Option<&mut CoreError> {
        Some(self)
    }
}
