//! The error type of caaps-cem.

use caaps_core::CoreError;
use thiserror::Error;

/// Everything that can go wrong in caaps-cem.
///
/// Configuration rejections come first, one variant per bad value, each
/// naming its field ([`CemError::field`]); they are returned by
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
/// assert!(matches!(err, CemError::InvalidVarFloor { value } if value == -1.0));
/// assert_eq!(err.field(), Some("var_floor"));
/// assert!(err.to_string().starts_with("invalid config value for `var_floor`"));
///
/// // Where core's error type is wanted, a rejection becomes its `Config`.
/// match CoreError::from(err) {
///     CoreError::Config { field, .. } => assert_eq!(field, "var_floor"),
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
    /// `samples` is 0.
    #[error("invalid config value for `samples`: must be at least 1")]
    ZeroSamples,
    /// `elites` is 0.
    #[error("invalid config value for `elites`: must be at least 1")]
    ZeroElites,
    /// More elites than samples.
    #[error(
        "invalid config value for `elites`: {elites} elites cannot be chosen from {samples} samples"
    )]
    ElitesExceedSamples {
        /// The configured number of elites.
        elites: usize,
        /// The configured number of samples.
        samples: usize,
    },
    /// `epochs` is 0.
    #[error("invalid config value for `epochs`: must be at least 1")]
    ZeroEpochs,
    /// `init_mean` is NaN or infinite.
    #[error("invalid config value for `init_mean`: {value} is not finite")]
    NonFiniteInitMean {
        /// The value given.
        value: f64,
    },
    /// `init_var` is zero, negative, NaN or infinite.
    #[error("invalid config value for `init_var`: {value} is not a positive finite variance")]
    NonPositiveInitVar {
        /// The value given.
        value: f64,
    },
    /// `var_floor` is negative, NaN or infinite.
    #[error("invalid config value for `var_floor`: {value} is not a finite non-negative variance")]
    InvalidVarFloor {
        /// The value given.
        value: f64,
    },
    /// `antithetic` with an odd number of samples (the samples come in
    /// mirrored pairs).
    #[error(
        "invalid config value for `antithetic`: mirrored pairs need an even `samples`, got {samples}"
    )]
    AntitheticOddSamples {
        /// The configured number of samples.
        samples: usize,
    },
    /// `elitism` with a single sample (the carried elite would be the whole
    /// population, and nothing new would ever be tried).
    #[error(
        "invalid config value for `elitism`: the carried elite needs `samples` of at least 2, got {samples}"
    )]
    ElitismNeedsTwoSamples {
        /// The configured number of samples.
        samples: usize,
    },
    /// A noise-schedule amount (`noise.value`, `noise.start`,
    /// `noise.decrease`, `noise.limit`) is negative, NaN or infinite.
    #[error("invalid config value for `{field}`: {value} is not a finite non-negative amount")]
    InvalidNoise {
        /// The field, as spelt in the config (`noise.start`, ...).
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// `noise.tau` of the exponential schedule is outside `[0, 1)`.
    #[error("invalid config value for `noise.tau`: {value} is not in [0, 1)")]
    InvalidNoiseTau {
        /// The value given.
        value: f64,
    },
    /// An explicit initial mean ([`crate::Cem::with_initial_mean`]) with a
    /// NaN or infinite entry.
    #[error("invalid initial mean: entry {index} is {value}, not finite")]
    NonFiniteInitialMeanEntry {
        /// Position of the entry.
        index: usize,
        /// Its value.
        value: f64,
    },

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
    pub fn field(&self) -> Option<&'static str> {
        use CemError::*;
        Some(match self {
            ZeroSamples => "samples",
            ZeroElites | ElitesExceedSamples { .. } => "elites",
            ZeroEpochs => "epochs",
            NonFiniteInitMean { .. } | NonFiniteInitialMeanEntry { .. } => "init_mean",
            NonPositiveInitVar { .. } => "init_var",
            InvalidVarFloor { .. } => "var_floor",
            AntitheticOddSamples { .. } => "antithetic",
            ElitismNeedsTwoSamples { .. } => "elitism",
            InvalidNoise { field, .. } => field,
            InvalidNoiseTau { .. } => "noise.tau",
            _ => return None,
        })
    }
}

impl From<CemError> for CoreError {
    /// Core's [`CoreError::Config`] for rejections (with the field), the
    /// wrapped error for core failures, [`CoreError::External`] (the
    /// error itself, for `downcast_ref`) otherwise.
    fn from(e: CemError) -> Self {
        match e {
            CemError::Core(c) => c,
            e => match e.field() {
                Some(field) => CoreError::Config {
                    field: field.to_string(),
                    reason: e.to_string(),
                },
                None => CoreError::external(e),
            },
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
