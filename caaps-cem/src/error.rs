//! The error type of caaps-cem.

use caaps_core::{ConfigError, CoreError};
use thiserror::Error;

/// Everything that can go wrong in caaps-cem.
///
/// Configuration rejections are one variant, [`CemError::Config`], naming
/// the field ([`CemError::field`]); they are returned by
/// [`crate::CemConfig::check`] and [`crate::Cem::new`]. The others happen
/// while training.
///
/// # Examples
///
/// ```
/// use caaps_cem::{Cem, CemConfig, CemError};
/// use caaps_core::CoreError;
///
/// let err = Cem::new(CemConfig::default().var_floor(-1.0)).unwrap_err();
/// assert!(matches!(&err, CemError::Config(c) if c.field == "var_floor"));
/// assert_eq!(err.field(), Some("var_floor"));
/// assert!(err.to_string().starts_with("invalid config value for `var_floor`"));
///
/// // Where core's error type is wanted, a rejection becomes its `Config`.
/// match CoreError::from(err) {
///     CoreError::Config(c) => assert_eq!(c.field, "var_floor"),
///     other => panic!("{other}"),
/// }
///
/// // A training error names no field.
/// let cem = Cem::new(CemConfig::default().samples(2).elites(2))?;
/// let mut state = cem.initial_state(1)?;
/// let err = cem.update(&mut state, &[vec![0.0]], &[1.0]).unwrap_err();
/// assert!(matches!(err, CemError::TooFewMembers { members: 1, elites: 2 }));
/// assert_eq!(err.field(), None);
/// # Ok::<(), CemError>(())
/// ```
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CemError {
    /// A config value that cannot be used (`samples`, `elites`, `epochs`,
    /// `init_mean`, `init_var`, `var_floor`, `antithetic`, `elitism`,
    /// `noise.value`, `noise.start`, `noise.decrease`, `noise.limit`,
    /// `noise.tau`, or an explicit initial mean, field `init_mean`).
    #[error(transparent)]
    Config(#[from] ConfigError),

    /// The objective has no parameters.
    #[error("the objective has 0 parameters; CEM needs at least 1")]
    ZeroDimension,
    /// An explicit initial mean whose length is not the objective's.
    #[error("the initial mean has {got} entries, the objective has {expected} parameters")]
    InitialMeanLength {
        /// The objective's dimension.
        expected: usize,
        /// The initial mean's length.
        got: usize,
    },
    /// A state (for example a resumed checkpoint) of another dimension than
    /// the objective.
    #[error("the CEM state has dimension {got}, the objective has {expected} parameters")]
    StateDimension {
        /// The objective's dimension.
        expected: usize,
        /// The state's dimension.
        got: usize,
    },
    /// [`crate::Cem::update`] got a different number of fitness values than
    /// members.
    #[error("{members} population members but {fitness} fitness values")]
    FitnessLength {
        /// Number of members.
        members: usize,
        /// Number of fitness values.
        fitness: usize,
    },
    /// [`crate::Cem::update`] got fewer members than elites.
    #[error("{members} population members are too few to choose {elites} elites")]
    TooFewMembers {
        /// Number of members.
        members: usize,
        /// Configured number of elites.
        elites: usize,
    },
    /// A member whose length is not the distribution's dimension.
    #[error("population member {index} has {got} parameters, the distribution has {expected}")]
    MemberLength {
        /// Position of the member.
        index: usize,
        /// The distribution's dimension.
        expected: usize,
        /// The member's length.
        got: usize,
    },
    /// An objective returned NaN or an infinity (it could not be ranked,
    /// and would not survive a JSON checkpoint).
    #[error("the fitness of population member {index} is {value}, not finite")]
    NonFiniteFitness {
        /// Position of the member.
        index: usize,
        /// The value returned.
        value: f64,
    },
    /// A failure of the objective or evaluator (caaps-core).
    #[error(transparent)]
    Core(#[from] CoreError),
}

impl CemError {
    /// The configuration field a rejection is about (as spelt in the
    /// config), or `None` for errors that happen while training (see the
    /// type's example).
    pub fn field(&self) -> Option<&str> {
        match self {
            CemError::Config(c) => Some(&c.field),
            _ => None,
        }
    }
}

impl From<CemError> for CoreError {
    /// Core's [`CoreError::Config`] for rejections (the same
    /// [`ConfigError`]), the wrapped error for core failures,
    /// [`CoreError::External`] (the error itself, for `downcast_ref`)
    /// otherwise.
    fn from(e: CemError) -> Self {
        match e {
            CemError::Core(c) => c,
            CemError::Config(c) => CoreError::Config(c),
            e => CoreError::external(e),
        }
    }
}

impl caaps_core::TrainerError for CemError {
    fn as_core_mut(&mut self) -> Option<&mut CoreError> {
        match self {
            CemError::Core(c) => Some(c),
            _ => None,
        }
    }
}

/// Result with [`CemError`].
pub type Result<T, E = CemError> = std::result::Result<T, E>;
