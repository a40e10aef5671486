//! The error type of caaps-cascade.

use caaps_cem::CemError;
use caaps_core::{ConfigError, CoreError};
use caaps_pg::PgError;
use thiserror::Error;

/// Everything that can go wrong in caaps-cascade.
///
/// Configuration rejections are one variant, [`CascadeError::Config`],
/// naming the field ([`CascadeError::field`]); they are returned by
/// [`crate::CascadeConfig::validate`] and [`crate::BudgetConfig::validate`].
/// The others wrap the errors of the crates this one builds on.
///
/// # Examples
///
/// ```
/// use caaps_cascade::{CascadeConfig, CascadeError};
/// use caaps_core::{ConfigReason, CoreError};
///
/// let err = CascadeConfig { min_dwell: 0, ..Default::default() }.validate().unwrap_err();
/// assert!(matches!(&err, CascadeError::Config(c)
///     if c.field == "min_dwell" && c.reason == ConfigReason::Zero));
/// assert_eq!(err.to_string(), "invalid config value for `min_dwell`: must be at least 1");
///
/// // Inside core's objectives and agent factories it travels as a core
/// // error, and comes back whole.
/// let core = CoreError::from(err);
/// let back = core.downcast_ref::<CascadeError>().unwrap();
/// assert_eq!(back.field(), Some("min_dwell"));
/// ```
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CascadeError {
    /// A config value that cannot be used (`stages`, `gate_hidden`,
    /// `min_dwell`, `budget_min`, `budget_max`, `hidden`, `pacing_gain`,
    /// ...), naming its field (the shared [`ConfigError`]).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A requested budget outside the range the selector was trained on.
    #[error(
        "budget {budget} is outside the trained range [{min}, {max}]; the selector does not extrapolate"
    )]
    BudgetOutsideRange {
        /// The budget asked for.
        budget: f64,
        /// Lower end of the trained range.
        min: f64,
        /// Upper end of the trained range.
        max: f64,
    },
    /// A model file that is not what was expected (wrong variant, missing
    /// metadata, shapes that do not fit the task).
    #[error("model {path}: {reason}")]
    Model {
        /// The file or folder.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// From caaps-core.
    #[error(transparent)]
    Core(#[from] CoreError),
    /// From the CEM trainer.
    #[error(transparent)]
    Cem(#[from] CemError),
    /// From the policy-gradient crate.
    #[error(transparent)]
    Pg(#[from] PgError),
}

impl CascadeError {
    /// The configuration field a rejection is about (`None` for errors
    /// that are not about a config value); the wrapped CEM and
    /// policy-gradient rejections name theirs (see the type's example).
    pub fn field(&self) -> Option<&str> {
        match self {
            CascadeError::Config(c) => Some(&c.field),
            CascadeError::Cem(e) => e.field(),
            CascadeError::Pg(e) => e.field(),
            _ => None,
        }
    }
}

/// A rejection of the `stages` list, for `reason`.
pub(crate) fn bad_stages(reason: String) -> CascadeError {
    ConfigError::other("stages", reason).into()
}

impl From<CascadeError> for CoreError {
    /// Inside core's `Objective` and `AgentFactory` errors are core
    /// errors: ours travel whole as [`CoreError::External`] (its
    /// `downcast_ref` gives them back).
    fn from(e: CascadeError) -> Self {
        match e {
            CascadeError::Core(c) => c,
            other => CoreError::external(other),
        }
    }
}

impl caaps_core::TrainerError for CascadeError {
    fn as_core_mut(&mut self) -> Option<&mut CoreError> {
        match self {
            CascadeError::Core(c) => Some(c),
            CascadeError::Cem(e) => caaps_core::TrainerError::as_core_mut(e),
            CascadeError::Pg(e) => caaps_core::TrainerError::as_core_mut(e),
            _ => None,
        }
    }
}

/// Result with [`CascadeError`].
pub type Result<T, E = CascadeError> = std::result::Result<T, E>;
