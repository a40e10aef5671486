//! The error type of caaps-cascade.

use caaps_cem::CemError;
use caaps_core::CoreError;
use caaps_pg::PgError;
use thiserror::Error;

/// Everything that can go wrong in caaps-cascade.
///
/// Configuration rejections come first, one variant per kind of bad value,
/// each naming its field ([`CascadeError::field`]); they are returned by
/// [`crate::CascadeConfig::validate`] and [`crate::BudgetConfig::validate`].
/// The others wrap the errors of the crates this one builds on.
///
/// # Examples
///
/// ```
/// use caaps_cascade::{CascadeConfig, CascadeError};
/// use caaps_core::CoreError;
///
/// let err = CascadeConfig { min_dwell: 0, ..Default::default() }.validate().unwrap_err();
/// assert!(matches!(err, CascadeError::Zero { field: "min_dwell" }));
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
    /// `stages` is an empty list.
    #[error("invalid config value for `stages`: a cascade needs at least one stage")]
    NoStages,
    /// A stage index that is not a candidate of the policy set.
    #[error(
        "invalid config value for `stages`: stage {index} is not a candidate (the set has {candidates})"
    )]
    StageOutOfRange {
        /// The index given.
        index: usize,
        /// Number of candidates in the set.
        candidates: usize,
    },
    /// A candidate listed twice in `stages`.
    #[error("invalid config value for `stages`: candidate {index} is listed twice")]
    DuplicateStage {
        /// The repeated candidate.
        index: usize,
    },
    /// Stages that are not in increasing order of FLOPs.
    #[error(
        "invalid config value for `stages`: a cascade runs cheaper stages first, but candidate {index} ({flops} FLOPs) follows one of {previous} FLOPs"
    )]
    StagesNotByCost {
        /// The candidate out of order.
        index: usize,
        /// Its FLOPs.
        flops: u64,
        /// FLOPs of the stage before it.
        previous: u64,
    },
    /// A network shape with a zero-width hidden layer.
    #[error("invalid config value for `{field}`: hidden widths must be at least 1, got {shape:?}")]
    BadShape {
        /// The field.
        field: &'static str,
        /// The shape given.
        shape: Vec<usize>,
    },
    /// A count that must be at least 1 is 0.
    #[error("invalid config value for `{field}`: must be at least 1")]
    Zero {
        /// The field.
        field: &'static str,
    },
    /// A value that must be finite and strictly positive is not.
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
    /// `budget_min >= budget_max`.
    #[error(
        "invalid config value for `budget_max`: the budget range [{min}, {max}] is empty (budget_min must be below budget_max)"
    )]
    EmptyBudgetRange {
        /// `budget_min`.
        min: f64,
        /// `budget_max`.
        max: f64,
    },
    /// A budget above what the largest candidate costs (plus the selector):
    /// it cannot be realised.
    #[error(
        "invalid config value for `{field}`: {value} is above the largest achievable budget {max}"
    )]
    BudgetTooLarge {
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The largest achievable budget (fraction of the largest candidate).
        max: f64,
    },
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
    pub fn field(&self) -> Option<&'static str> {
        match self {
            CascadeError::NoStages
            | CascadeError::StageOutOfRange { .. }
            | CascadeError::DuplicateStage { .. }
            | CascadeError::StagesNotByCost { .. } => Some("stages"),
            CascadeError::BadShape { field, .. }
            | CascadeError::Zero { field }
            | CascadeError::NotPositive { field, .. }
            | CascadeError::Negative { field, .. }
            | CascadeError::BudgetTooLarge { field, .. } => Some(field),
            CascadeError::EmptyBudgetRange { .. } => Some("budget_max"),
            CascadeError::Cem(e) => e.field(),
            CascadeError::Pg(e) => e.field(),
            _ => None,
        }
    }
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
