//! The configuration of [`crate::Cem`]: a serde struct whose [`Default`] is
//! the thesis' Table A.2, validated once into a [`ValidCemConfig`].
//!
//! In TOML, as part of a `kind`-tagged trainer table:
//!
//! ```toml
//! [trainer]
//! kind = "cem"
//! samples = 1000
//! elites = 20
//! epochs = 100
//! init_mean = 0.0
//! init_var = 10.0
//! weights = "log"          # sepCEM's log-weighted elites (default "uniform")
//! antithetic = true        # mirrored samples (sepCEM)
//! elitism = true           # carry the best sample into the next epoch
//! keep_best = true         # return the best sample seen, not the mean
//! var_floor = 1e-4
//! common_random_numbers = true
//! noise = { kind = "linear", start = 5.0, decrease = 0.1 }  # Szita & Lorincz
//! ```
//!
//! Every option is off in [`CemConfig::default`]; every field may be left
//! out, unknown fields are rejected.

use std::ops::Deref;

use serde::{Deserialize, Serialize};

use caaps_core::config::{self, ConfigError, Interval};

use crate::error::{CemError, Result};

/// Extra variance added to every coordinate after the elite fit, as a
/// function of the epoch `t` (0 for the first update), against the premature
/// collapse of the distribution.
///
/// Szita & Lorincz (2006, "Learning Tetris using the noisy cross-entropy
/// method", Neural Computation 18(12)) add `Z_t` to the fitted variance and
/// compare a constant `Z_t = 4` with the decreasing `Z_t = max(5 - t/10, 0)`,
/// which works best for them: [`NoiseSchedule::szita_lorincz`]. CEM-RL's
/// sepCEM (Pourchot & Sigaud 2019) adds a "damping" that decays
/// exponentially from `1e-3` towards `1e-5` with rate `0.95`:
/// [`NoiseSchedule::cem_rl`].
///
/// # Examples
///
/// ```
/// use caaps_cem::{Cem, CemConfig, NoiseSchedule};
///
/// let z = NoiseSchedule::szita_lorincz();
/// assert_eq!((z.at(0), z.at(60)), (5.0, 0.0)); // max(5 - t/10, 0)
///
/// // The noise keeps the variance up where the elites agree.
/// let config = CemConfig::default()
///     .samples(2)
///     .elites(2)
///     .noise(Some(NoiseSchedule::Constant { value: 0.25 }));
/// let cem = Cem::new(config)?;
/// let mut state = cem.initial_state(1)?;
/// cem.update(&mut state, &[vec![1.0], vec![1.0]], &[0.0, 1.0])?;
/// assert_eq!(state.var, [0.25]); // fitted variance 0, plus the noise
///
/// // Bad amounts are refused with the field's name.
/// let bad = CemConfig::default().noise(Some(NoiseSchedule::Constant { value: -1.0 }));
/// assert_eq!(bad.check().unwrap_err().field(), Some("noise.value"));
/// # Ok::<(), caaps_cem::CemError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum NoiseSchedule {
    /// `Z_t = value`.
    Constant {
        /// The noise, `>= 0`.
        value: f64,
    },
    /// `Z_t = max(start - decrease * t, 0)` (Szita & Lorincz).
    Linear {
        /// `Z_0`, `>= 0`.
        start: f64,
        /// Decrease per epoch, `>= 0`.
        decrease: f64,
    },
    /// `Z_t = limit + (start - limit) * tau^(t + 1)`: sepCEM's
    /// `damp <- tau * damp + (1 - tau) * limit`, applied before each update.
    Exponential {
        /// Initial damping, `>= 0` (sepCEM: `1e-3`).
        start: f64,
        /// Limit it decays to, `>= 0` (sepCEM: `1e-5`).
        limit: f64,
        /// Decay rate in `[0, 1)` (sepCEM: `0.95`).
        tau: f64,
    },
}

impl NoiseSchedule {
    /// Szita & Lorincz's decreasing noise `max(5 - t/10, 0)`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::NoiseSchedule;
    /// let z = NoiseSchedule::szita_lorincz();
    /// assert_eq!(z, NoiseSchedule::Linear { start: 5.0, decrease: 0.1 });
    /// assert!((z.at(20) - 3.0).abs() < 1e-12);
    /// ```
    pub fn szita_lorincz() -> Self {
        NoiseSchedule::Linear {
            start: 5.0,
            decrease: 0.1,
        }
    }

    /// CEM-RL sepCEM's damping: from `1e-3` towards `1e-5`, rate `0.95`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::NoiseSchedule;
    /// let z = NoiseSchedule::cem_rl();
    /// // one decay step before the first update: 0.95 * 1e-3 + 0.05 * 1e-5
    /// assert!((z.at(0) - 9.505e-4).abs() < 1e-15);
    /// assert!((z.at(1000) - 1e-5).abs() < 1e-15); // the limit
    /// ```
    pub fn cem_rl() -> Self {
        NoiseSchedule::Exponential {
            start: 1e-3,
            limit: 1e-5,
            tau: 0.95,
        }
    }

    /// The noise `Z_t` added at the update of epoch `t` (0-based).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::NoiseSchedule;
    /// assert_eq!(NoiseSchedule::Constant { value: 4.0 }.at(99), 4.0);
    /// let linear = NoiseSchedule::Linear { start: 1.0, decrease: 0.25 };
    /// assert_eq!([linear.at(0), linear.at(2), linear.at(9)], [1.0, 0.5, 0.0]);
    /// ```
    pub fn at(&self, t: usize) -> f64 {
        match *self {
            NoiseSchedule::Constant { value } => value,
            NoiseSchedule::Linear { start, decrease } => (start - decrease * t as f64).max(0.0),
            NoiseSchedule::Exponential { start, limit, tau } => {
                limit + (start - limit) * tau.powf(t as f64 + 1.0)
            }
        }
    }

    fn check(&self) -> std::result::Result<(), ConfigError> {
        let amount = config::non_negative;
        match *self {
            NoiseSchedule::Constant { value } => amount("noise.value", value),
            NoiseSchedule::Linear { start, decrease } => {
                amount("noise.start", start)?;
                amount("noise.decrease", decrease)
            }
            NoiseSchedule::Exponential { start, limit, tau } => {
                amount("noise.start", start)?;
                amount("noise.limit", limit)?;
                config::in_range("noise.tau", tau, Interval::right_open(0.0, 1.0))
            }
        }
    }
}

/// How the elites are weighted in the fit of mean and variance.
///
/// # Examples
///
/// ```
/// use caaps_cem::{Cem, CemConfig, EliteWeights};
///
/// let w = EliteWeights::Log.weights(3);
/// assert!(w[0] > w[1] && w[1] > w[2]); // the best elite pulls hardest
/// assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
///
/// // Log weights move the mean towards the best elite.
/// let fit = |weights: EliteWeights| -> Result<f64, caaps_cem::CemError> {
///     let cem = Cem::new(CemConfig::default().samples(2).elites(2).weights(weights))?;
///     let mut state = cem.initial_state(1)?;
///     cem.update(&mut state, &[vec![0.0], vec![1.0]], &[0.0, 1.0])?;
///     Ok(state.mean[0])
/// };
/// assert_eq!(fit(EliteWeights::Uniform)?, 0.5);
/// assert!(fit(EliteWeights::Log)? > 0.5);
/// # Ok::<(), caaps_cem::CemError>(())
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EliteWeights {
    /// Every elite weighs `1 / E` (thesis Algorithm 2: the elites' mean and
    /// variance).
    #[default]
    Uniform,
    /// The elite of rank `i` (1 = best) weighs `ln((E + 1) / i)`, normalised
    /// to sum 1 (CEM-RL's sepCEM, after CMA-ES's recombination weights):
    /// the best elites pull harder.
    Log,
}

impl EliteWeights {
    /// The `e` weights, best elite first, summing to 1.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::EliteWeights;
    /// assert_eq!(EliteWeights::Uniform.weights(4), [0.25; 4]);
    /// // ln(3/1) : ln(3/2), normalised
    /// let w = EliteWeights::Log.weights(2);
    /// assert!((w[0] / w[1] - 3f64.ln() / 1.5f64.ln()).abs() < 1e-12);
    /// ```
    pub fn weights(self, e: usize) -> Vec<f64> {
        let raw: Vec<f64> = match self {
            EliteWeights::Uniform => vec![1.0; e],
            EliteWeights::Log => (1..=e)
                .map(|i| ((e as f64 + 1.0) / i as f64).ln())
                .collect(),
        };
        let s: f64 = raw.iter().sum();
        raw.into_iter().map(|w| w / s).collect()
    }
}

/// Configuration of the Cross-Entropy Method.
///
/// [`Default`] is the thesis' Table A.2: 1000 samples, 20 elites, 100
/// epochs, initial mean 0, initial variance 10 (Algorithm 2 of the thesis
/// says 1; the table wins, both are config), with every option off. Table
/// A.2's fourth number, 10 rollouts per sample, is not here: it belongs to
/// the objective (`SelectorTask::rollouts`, `RolloutObjective::new`), since
/// CEM only sees one fitness per sample.
///
/// Each field has a chainable setter of the same name
/// (`CemConfig::default().samples(200).elites(10)`); [`CemConfig::check`]
/// validates once.
///
/// # Examples
///
/// ```
/// use caaps_cem::{CemConfig, EliteWeights, NoiseSchedule};
///
/// let c = CemConfig::default().samples(200).elites(10).weights(EliteWeights::Log);
/// assert_eq!((c.samples, c.elites, c.epochs, c.init_var), (200, 10, 100, 10.0));
///
/// // As a config file gives it: only what it changes.
/// let t: CemConfig = toml::from_str(
///     "samples = 200\nelites = 10\nweights = \"log\"\n\
///  noise = { kind = \"linear\", start = 5.0, decrease = 0.1 }",
/// )?;
/// assert_eq!(t, c.clone().noise(Some(NoiseSchedule::szita_lorincz())));
/// // unknown fields are rejected
/// assert!(toml::from_str::<CemConfig>("sample = 200").is_err());
///
/// // Validation names the field of the first bad value.
/// let err = c.elites(300).check().unwrap_err();
/// assert_eq!(err.field(), Some("elites"));
/// assert!(err.to_string().contains("300 elites cannot be chosen from 200 samples"));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CemConfig {
    /// Samples drawn per epoch, `N` (Table A.2: 1000).
    pub samples: usize,
    /// Elites the distribution is refitted to, `E <= N` (Table A.2: 20).
    pub elites: usize,
    /// Epochs, the trainer's iteration budget (Table A.2: 100).
    pub epochs: usize,
    /// Initial mean of every coordinate (Table A.2: 0). A per-coordinate
    /// start is [`crate::Cem::with_initial_mean`].
    pub init_mean: f64,
    /// Initial variance of every coordinate, `> 0` (Table A.2: 10).
    pub init_var: f64,
    /// Extra variance added after each update, with its decay (Szita &
    /// Lorincz 2006; CEM-RL). `None`: off.
    pub noise: Option<NoiseSchedule>,
    /// Elite weighting (uniform: the thesis; log: CEM-RL's sepCEM).
    pub weights: EliteWeights,
    /// Antithetic sampling (CEM-RL's sepCEM): the first half of the samples
    /// are `mean + std * eps`, the second half their mirror images
    /// `mean - std * eps`, which cancels the sampling noise of the first
    /// moment. Needs an even `samples`. Off by default.
    pub antithetic: bool,
    /// Elitism (CEM-RL's sepCEM `elitism`): the best sample of an epoch
    /// replaces the last sample of the next epoch and is evaluated again on
    /// that epoch's seeds, so a good point is not lost to sampling noise.
    /// Off by default.
    pub elitism: bool,
    /// Best-so-far tracking: the state keeps the best sample ever evaluated
    /// (with its fitness and epoch) and [`crate::Cem::solution`] returns it
    /// instead of the mean. Its fitness is a maximum over noisy evaluations,
    /// so it is optimistic: re-evaluate it on fresh seeds before reporting.
    /// Off by default (Algorithm 2 returns the mean).
    pub keep_best: bool,
    /// Lower bound on every coordinate's variance after the update, `>= 0`
    /// (0: off). A floor keeps the search alive where the elites agree by
    /// chance.
    pub var_floor: f64,
    /// Common random numbers: every sample of an epoch is evaluated on the
    /// same seed (so the same episode initial states), which removes the
    /// luck of the draw from the ranking inside an epoch; seeds still change
    /// from epoch to epoch. Off by default: each sample gets its own seed.
    /// A variance-reduction technique from simulation optimisation (also
    /// PEGASUS, Ng & Jordan 2000, for policy search).
    pub common_random_numbers: bool,
}

impl Default for CemConfig {
    fn default() -> Self {
        CemConfig {
            samples: 1000,
            elites: 20,
            epochs: 100,
            init_mean: 0.0,
            init_var: 10.0,
            noise: None,
            weights: EliteWeights::Uniform,
            antithetic: false,
            elitism: false,
            keep_best: false,
            var_floor: 0.0,
            common_random_numbers: false,
        }
    }
}

macro_rules! setters {
    ($($(#[$doc:meta])* $name:ident: $ty:ty),* $(,)?) => {
        $(
            $(#[$doc])*
            pub fn $name(mut self, value: $ty) -> Self {
                self.$name = value;
                self
            }
        )*
    };
}

impl CemConfig {
    /// The `kind` of this trainer in a `kind`-tagged configuration
    /// (`{ kind = "cem", ... }`), also its [`caaps_core::Trainer::name`].
    pub const KIND: &'static str = "cem";

    setters! {
        /// Sets [`CemConfig::samples`].
        samples: usize,
        /// Sets [`CemConfig::elites`].
        elites: usize,
        /// Sets [`CemConfig::epochs`].
        epochs: usize,
        /// Sets [`CemConfig::init_mean`].
        init_mean: f64,
        /// Sets [`CemConfig::init_var`].
        init_var: f64,
        /// Sets [`CemConfig::noise`].
        noise: Option<NoiseSchedule>,
        /// Sets [`CemConfig::weights`].
        weights: EliteWeights,
        /// Sets [`CemConfig::antithetic`].
        antithetic: bool,
        /// Sets [`CemConfig::elitism`].
        elitism: bool,
        /// Sets [`CemConfig::keep_best`].
        keep_best: bool,
        /// Sets [`CemConfig::var_floor`].
        var_floor: f64,
        /// Sets [`CemConfig::common_random_numbers`].
        common_random_numbers: bool,
    }

    /// Checks every value without consuming the configuration; the first
    /// bad value is reported.
    ///
    /// # Errors
    ///
    /// [`CemError::Config`] naming the field ([`CemError::field`]): 0
    /// `samples`, `elites` or `epochs`, more `elites` than `samples`, a
    /// non-finite `init_mean`, an `init_var` that is not finite positive, a
    /// `var_floor` that is not finite non-negative, `antithetic` with odd
    /// `samples`, `elitism` with one sample, and for the noise schedule an
    /// amount that is not finite non-negative (`noise.value`,
    /// `noise.start`, `noise.decrease`, `noise.limit`) or a `noise.tau`
    /// outside `[0, 1)`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{CemConfig, CemError};
    ///
    /// let c = CemConfig::default().samples(9).elites(3).antithetic(true);
    /// let err = c.check_ref().unwrap_err();
    /// assert!(matches!(err, CemError::Config(_)));
    /// assert_eq!(err.field(), Some("antithetic"));
    /// assert!(c.samples(10).check_ref().is_ok()); // mirrored pairs need an even count
    /// ```
    pub fn check_ref(&self) -> Result<()> {
        config::at_least_one("samples", self.samples)?;
        config::at_least_one("elites", self.elites)?;
        if self.elites > self.samples {
            return Err(ConfigError::other(
                "elites",
                format!(
                    "{} elites cannot be chosen from {} samples",
                    self.elites, self.samples
                ),
            )
            .into());
        }
        config::at_least_one("epochs", self.epochs)?;
        config::finite("init_mean", self.init_mean)?;
        config::positive("init_var", self.init_var)?;
        config::non_negative("var_floor", self.var_floor)?;
        if self.antithetic && !self.samples.is_multiple_of(2) {
            return Err(ConfigError::other(
                "antithetic",
                format!(
                    "mirrored pairs need an even `samples`, got {}",
                    self.samples
                ),
            )
            .into());
        }
        if self.elitism && self.samples < 2 {
            return Err(ConfigError::other(
                "elitism",
                format!(
                    "the carried elite needs `samples` of at least 2, got {}",
                    self.samples
                ),
            )
            .into());
        }
        if let Some(n) = &self.noise {
            n.check()?;
        }
        Ok(())
    }

    /// Validates into the checked form the trainer is built from.
    ///
    /// # Errors
    ///
    /// As [`CemConfig::check_ref`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig};
    ///
    /// let valid = CemConfig::default().samples(50).elites(5).check()?;
    /// assert_eq!(valid.samples, 50); // read through `Deref`
    /// let cem = Cem::from_valid(valid);
    /// assert_eq!(cem.elite_weights(), [0.2; 5]);
    ///
    /// let err = CemConfig::default().init_var(0.0).check().unwrap_err();
    /// assert_eq!(err.field(), Some("init_var"));
    /// # Ok::<(), caaps_cem::CemError>(())
    /// ```
    pub fn check(self) -> Result<ValidCemConfig> {
        self.check_ref()?;
        Ok(ValidCemConfig(self))
    }
}

/// A [`CemConfig`] that passed [`CemConfig::check`]; read it through
/// `Deref`.
///
/// # Examples
///
/// ```
/// use caaps_cem::{CemConfig, ValidCemConfig};
///
/// let valid = ValidCemConfig::try_from(CemConfig::default().epochs(3))?;
/// assert_eq!(valid.epochs, 3);
/// assert_eq!(valid.into_inner(), CemConfig::default().epochs(3));
/// assert!(ValidCemConfig::try_from(CemConfig::default().epochs(0)).is_err());
/// # Ok::<(), caaps_cem::CemError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct ValidCemConfig(CemConfig);

impl ValidCemConfig {
    /// The configuration back, unchecked (see the type's example).
    pub fn into_inner(self) -> CemConfig {
        self.0
    }
}

impl Deref for ValidCemConfig {
    type Target = CemConfig;
    fn deref(&self) -> &CemConfig {
        &self.0
    }
}

impl TryFrom<CemConfig> for ValidCemConfig {
    type Error = CemError;
    fn try_from(c: CemConfig) -> Result<Self> {
        c.check()
    }
}
