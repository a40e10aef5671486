//! The error type of caaps-pg.

use caaps_core::{CoreError, TrainerError};
use thiserror::Error;

/// Everything that can go wrong in caaps-pg.
///
/// Configuration errors name the offending field as it is spelt in the
/// config file (`learning_rate`, `n_minibatches`, ...); there is one variant
/// per kind of bad value.
///
/// # Examples
///
/// ```
/// use caaps_core::CoreError;
/// use caaps_pg::{PgError, PpoConfig};
///
/// let err = PpoConfig { n_minibatches: 0, ..Default::default() }.validate().unwrap_err();
/// assert!(matches!(err, PgError::Zero { field: "n_minibatches" }));
/// assert_eq!(err.field(), Some("n_minibatches"));
///
/// // Where core's error type is wanted, a rejection becomes its `Config`.
/// match CoreError::from(err) {
///     CoreError::Config { field, .. } => assert_eq!(field, "n_minibatches"),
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
    /// A value that must be strictly positive (and finite) is not.
    #[error("invalid config value for `{field}`: {value} is not a finite positive number")]
    NotPositive {
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// A value that must be finite and non-negative is not.
    #[error("invalid config value for `{field}`: {value} is not a finite non-negative number")]
    Negative {
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// A value that must lie in a range does not.
    #[error("invalid config value for `{field}`: {value} is not in {range}")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, as text (`"(0, 1]"`).
        range: &'static str,
    },
    /// A count that must be at least 1 is 0.
    #[error("invalid config value for `{field}`: must be at least 1")]
    Zero {
        /// The field.
        field: &'static str,
    },
    /// A network shape with a zero-width layer.
    #[error("invalid config value for `{field}`: hidden widths must be at least 1, got {shape:?}")]
    BadShape {
        /// The field.
        field: &'static str,
        /// The shape given.
        shape: Vec<usize>,
    },
    /// Two counts that do not fit together (e.g. fewer frames per update
    /// than minibatches).
    #[error("invalid config value for `{field}`: {reason}")]
    Inconsistent {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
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
    pub fn field(&self) -> Option<&'static str> {
        match self {
            PgError::NotPositive { field, .. }
            | PgError::Negative { field, .. }
            | PgError::OutOfRange { field, .. }
            | PgError::Zero { field }
            | PgError::BadShape { field, .. }
            | PgError::Inconsistent { field, .. } => Some(field),
            PgError::Cem(e) => e.field(),
            _ => None,
        }
    }
}

impl From<PgError> for CoreError {
    fn from(e: PgError) -> Self {
        match e {
            PgError::Core(c) => c,
            other => match other.field() {
                Some(field) => CoreError::Config {
                    field: field.to_string(),
                    reason: other.to_string(),
                },
                None => CoreError::external(other),
            },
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
