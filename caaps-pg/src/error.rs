//! The error type of caaps-pg.

use caaps_cem::CemError;
use caaps_core::{ConfigError, CoreError, TrainerError};
use thiserror::Error;

/// Everything that can go wrong in caaps-pg.
///
/// Configuration errors are one variant, [`PgError::Config`], naming the
/// offending field as it is spelt in the config file (`learning_rate`,
/// `n_minibatches`, ...) and why ([`caaps_core::ConfigReason`]).
///
/// # Examples
///
/// ```
/// use caaps_core::{ConfigReason, CoreError};
/// use caaps_pg::{PgError, PpoConfig};
///
/// let err = PpoConfig { n_minibatches: 0, ..Default::default() }.validate().unwrap_err();
/// assert!(matches!(&err, PgError::Config(c)
///     if c.field == "n_minibatches" && c.reason == ConfigReason::Zero));
/// assert_eq!(err.field(), Some("n_minibatches"));
///
/// // Where core's error type is wanted, a rejection becomes its `Config`.
/// match CoreError::from(err) {
///     CoreError::Config(c) => assert_eq!(c.field, "n_minibatches"),
///     other => panic!("{other}"),
/// }
///
/// // Other errors name no field.
/// let unknown = caaps_pg::PpoProblem::new(&caaps_envs::registry(), "Nope-v0").err().unwrap();
/// assert!(matches!(unknown, PgError::Core(CoreError::UnknownEnv { .. })));
/// assert_eq!(unknown.field(), None);
/// ```
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PgError {
    /// A config value that cannot be used, naming its field as it is
    /// spelt in the config (the shared [`ConfigError`]).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The environment's spaces cannot be handled by this trainer.
    #[error("environment {env}: {reason}")]
    UnsupportedEnv {
        /// The environment id.
        env: String,
        /// Why.
        reason: String,
    },
    /// The policy a run is to start from does not fit the run (another
    /// shape, environment or head).
    #[error("the starting policy does not fit: {reason}")]
    BadInit {
        /// What does not fit.
        reason: String,
    },
    /// A model file that would be reused was trained with other settings
    /// than the ones asked for.
    #[error(
        "{path} was trained with other settings than asked for ({}); remove it (or redo the stage) to retrain, or write to another folder",
        caaps_core::trained_with::join(.diff)
    )]
    StaleModel {
        /// The model file.
        path: std::path::PathBuf,
        /// The fields that differ, each `field: on file -> asked`.
        diff: Vec<caaps_core::FieldDiff>,
    },
    /// An error of the CEM half of the hybrid (caaps-cem).
    #[error(transparent)]
    Cem(#[from] caaps_cem::CemError),
    /// An error from caaps-core (environments, model files, the run loop).
    #[error(transparent)]
    Core(#[from] CoreError),
}

impl PgError {
    /// The config field a configuration error names, if it is one (see the
    /// type's example); a CEM rejection inside the hybrid names the CEM
    /// field.
    pub fn field(&self) -> Option<&str> {
        match self {
            PgError::Config(c) => Some(&c.field),
            PgError::Cem(e) => e.field(),
            _ => None,
        }
    }
}

impl From<PgError> for CoreError {
    fn from(e: PgError) -> Self {
        match e {
            PgError::Core(c) => c,
            PgError::Config(c) | PgError::Cem(CemError::Config(c)) => CoreError::Config(c),
            other => CoreError::external(other),
        }
    }
}

impl TrainerError for PgError {
    fn as_core_mut(&mut self) -> Option<&mut CoreError> {
        match self {
            PgError::Core(c) => Some(c),
            PgError::Cem(e) => e.as_core_mut(),
            _ => None,
        }
    }
}

/// Result with [`PgError`].
pub type Result<T, E = PgError> = std::result::Result<T, E>;
