//! The one vocabulary of config validation: [`ConfigError`] (the field, as
//! it is spelt in the config, and a [`ConfigReason`]) and the checkers that
//! return it ([`positive`], [`non_negative`], [`in_range`], [`at_least_one`],
//! [`hidden_widths`], ...).
//!
//! Every crate's error type wraps a [`ConfigError`] in one variant, so a
//! rejected value reads the same everywhere:
//! ``invalid config value for `{field}`: {reason}``. Nested sections spell
//! the field as a dotted path (`noise.tau`, `terrain.cfa`).
//!
//! # Examples
//!
//! ```
//! use caaps_core::config::{self, ConfigReason, Interval};
//!
//! fn check(gamma: f64, n_epochs: usize, hidden: &[usize]) -> Result<(), config::ConfigError> {
//!     config::in_range("gamma", gamma, Interval::left_open(0.0, 1.0))?;
//!     config::at_least_one("n_epochs", n_epochs)?;
//!     config::hidden_widths("value_hidden", hidden)
//! }
//! assert!(check(0.99, 10, &[64, 64]).is_ok());
//! let e = check(1.5, 10, &[64]).unwrap_err();
//! assert_eq!(e.field, "gamma");
//! assert_eq!(e.to_string(), "invalid config value for `gamma`: 1.5 is not in (0, 1]");
//! let e = check(0.99, 0, &[64]).unwrap_err();
//! assert_eq!((e.field.as_str(), &e.reason), ("n_epochs", &ConfigReason::Zero));
//! ```

use std::fmt;

use thiserror::Error;

/// A config value that cannot be used: which field, and why.
///
/// # Examples
///
/// ```
/// use caaps_core::{ConfigError, ConfigReason};
///
/// let e = ConfigError::new("noise.tau", ConfigReason::Negative(-0.5));
/// assert_eq!(e.field, "noise.tau");
/// assert_eq!(
///     e.to_string(),
///     "invalid config value for `noise.tau`: -0.5 is not a finite non-negative number"
/// );
/// let e = ConfigError::other("elites", "12 elites cannot be chosen from 10 samples");
/// assert!(matches!(e.reason, ConfigReason::Other(_)));
/// ```
#[derive(Clone, Debug, PartialEq, Error)]
#[error("invalid config value for `{field}`: {reason}")]
pub struct ConfigError {
    /// The offending field, as it is spelt in the config (a dotted path
    /// for a nested section: `noise.tau`, `terrain.cfa`).
    pub field: String,
    /// Why it was rejected.
    pub reason: ConfigReason,
}

impl ConfigError {
    /// A rejection of `field` for `reason`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{ConfigError, ConfigReason};
    /// let e = ConfigError::new("samples", ConfigReason::Zero);
    /// assert_eq!(e.to_string(), "invalid config value for `samples`: must be at least 1");
    /// ```
    pub fn new(field: impl Into<String>, reason: ConfigReason) -> Self {
        ConfigError {
            field: field.into(),
            reason,
        }
    }

    /// A rejection of `field` with a reason of its own
    /// ([`ConfigReason::Other`]).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::ConfigError;
    /// let e = ConfigError::other("stages", "a cascade needs at least one stage");
    /// assert_eq!(
    ///     e.to_string(),
    ///     "invalid config value for `stages`: a cascade needs at least one stage"
    /// );
    /// ```
    pub fn other(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ConfigError::new(field, ConfigReason::Other(reason.into()))
    }

    /// The same rejection with its field under the section `section`
    /// (`"noise"` and `tau` give `noise.tau`).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::config;
    /// let e = config::positive("tolerance", 0.0).unwrap_err().within("obks");
    /// assert_eq!(e.field, "obks.tolerance");
    /// ```
    pub fn within(mut self, section: &str) -> Self {
        self.field = format!("{section}.{}", self.field);
        self
    }
}

/// Why a config value was rejected (the part of a [`ConfigError`]'s message
/// after the field).
///
/// # Examples
///
/// ```
/// use caaps_core::config::{ConfigReason, Interval};
/// let r = ConfigReason::OutOfRange { value: 45.0, range: Interval::right_open(0.0, 45.0) };
/// assert_eq!(r.to_string(), "45 is not in [0, 45)");
/// assert_eq!(ConfigReason::BadShape(vec![64, 0]).to_string(),
///            "hidden widths must be at least 1, got [64, 0]");
/// ```
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum ConfigReason {
    /// Not finite and strictly positive.
    NotPositive(f64),
    /// Not finite and non-negative.
    Negative(f64),
    /// NaN or infinite.
    NotFinite(f64),
    /// Outside the range it must lie in.
    OutOfRange {
        /// The value given.
        value: f64,
        /// The allowed range.
        range: Interval,
    },
    /// A count that must be at least 1 is 0.
    Zero,
    /// A network shape with a zero-width hidden layer.
    BadShape(Vec<usize>),
    /// Anything else (two values that do not fit together, a list that
    /// is empty, ...), in words.
    Other(String),
}

impl fmt::Display for ConfigReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigReason::NotPositive(v) => write!(f, "{v} is not a finite positive number"),
            ConfigReason::Negative(v) => write!(f, "{v} is not a finite non-negative number"),
            ConfigReason::NotFinite(v) => write!(f, "{v} is not finite"),
            ConfigReason::OutOfRange { value, range } => write!(f, "{value} is not in {range}"),
            ConfigReason::Zero => f.write_str("must be at least 1"),
            ConfigReason::BadShape(s) => write!(f, "hidden widths must be at least 1, got {s:?}"),
            ConfigReason::Other(s) => f.write_str(s),
        }
    }
}

/// A range of reals, each end open or closed; shown as `(0, 1]`, `[0, 45)`.
///
/// NaN is in no interval; an infinite end (`f64::INFINITY`) admits every
/// finite value on that side (and, when closed, the infinity itself).
///
/// # Examples
///
/// ```
/// use caaps_core::config::Interval;
/// let unit = Interval::left_open(0.0, 1.0);
/// assert!(unit.contains(1.0) && !unit.contains(0.0) && !unit.contains(f64::NAN));
/// assert_eq!(unit.to_string(), "(0, 1]");
/// assert_eq!(Interval::closed(0.0, 0.5).to_string(), "[0, 0.5]");
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// The lower end.
    pub lo: f64,
    /// The upper end.
    pub hi: f64,
    /// Whether `lo` itself is in.
    pub lo_closed: bool,
    /// Whether `hi` itself is in.
    pub hi_closed: bool,
}

impl Interval {
    /// `[lo, hi]`.
    ///
    /// ```
    /// assert!(caaps_core::config::Interval::closed(0.0, 1.0).contains(0.0));
    /// ```
    pub fn closed(lo: f64, hi: f64) -> Self {
        Interval {
            lo,
            hi,
            lo_closed: true,
            hi_closed: true,
        }
    }

    /// `(lo, hi)`.
    ///
    /// ```
    /// assert!(!caaps_core::config::Interval::open(0.0, 90.0).contains(90.0));
    /// ```
    pub fn open(lo: f64, hi: f64) -> Self {
        Interval {
            lo,
            hi,
            lo_closed: false,
            hi_closed: false,
        }
    }

    /// `(lo, hi]`.
    ///
    /// ```
    /// assert!(caaps_core::config::Interval::left_open(0.0, 2.0).contains(2.0));
    /// ```
    pub fn left_open(lo: f64, hi: f64) -> Self {
        Interval {
            lo,
            hi,
            lo_closed: false,
            hi_closed: true,
        }
    }

    /// `[lo, hi)`.
    ///
    /// ```
    /// assert!(!caaps_core::config::Interval::right_open(0.0, 1.0).contains(1.0));
    /// ```
    pub fn right_open(lo: f64, hi: f64) -> Self {
        Interval {
            lo,
            hi,
            lo_closed: true,
            hi_closed: false,
        }
    }

    /// Whether `x` lies in the interval (never for NaN).
    ///
    /// ```
    /// use caaps_core::config::Interval;
    /// assert!(Interval::closed(1.0, f64::INFINITY).contains(1e300));
    /// ```
    pub fn contains(&self, x: f64) -> bool {
        let above = if self.lo_closed {
            x >= self.lo
        } else {
            x > self.lo
        };
        let below = if self.hi_closed {
            x <= self.hi
        } else {
            x < self.hi
        };
        above && below
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (l, r) = (
            if self.lo_closed { '[' } else { '(' },
            if self.hi_closed { ']' } else { ')' },
        );
        write!(f, "{l}{}, {}{r}", self.lo, self.hi)
    }
}

/// Result of a checker.
pub type Checked = std::result::Result<(), ConfigError>;

/// Checks that `x` is finite and `> 0` ([`ConfigReason::NotPositive`]).
///
/// # Errors
///
/// When `x` is zero, negative, NaN or infinite.
///
/// # Examples
///
/// ```
/// use caaps_core::config::positive;
/// assert!(positive("learning_rate", 3e-4).is_ok());
/// assert_eq!(positive("learning_rate", 0.0).unwrap_err().field, "learning_rate");
/// assert!(positive("learning_rate", f64::INFINITY).is_err());
/// ```
pub fn positive(field: &str, x: f64) -> Checked {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, ConfigReason::NotPositive(x)))
    }
}

/// Checks that `x` is finite and `>= 0` ([`ConfigReason::Negative`]).
///
/// # Errors
///
/// When `x` is negative, NaN or infinite.
///
/// # Examples
///
/// ```
/// use caaps_core::config::non_negative;
/// assert!(non_negative("ent_coef", 0.0).is_ok());
/// assert!(non_negative("ent_coef", -1e-9).is_err());
/// ```
pub fn non_negative(field: &str, x: f64) -> Checked {
    if x.is_finite() && x >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, ConfigReason::Negative(x)))
    }
}

/// Checks that `x` is finite ([`ConfigReason::NotFinite`]).
///
/// # Errors
///
/// When `x` is NaN or infinite.
///
/// # Examples
///
/// ```
/// use caaps_core::config::finite;
/// assert!(finite("init_mean", -3.0).is_ok());
/// assert!(finite("init_mean", f64::NAN).is_err());
/// ```
pub fn finite(field: &str, x: f64) -> Checked {
    if x.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::new(field, ConfigReason::NotFinite(x)))
    }
}

/// Checks that `x` lies in `range` ([`ConfigReason::OutOfRange`]).
///
/// # Errors
///
/// When `x` is outside `range` or NaN.
///
/// # Examples
///
/// ```
/// use caaps_core::config::{in_range, Interval};
/// assert!(in_range("gae_lambda", 1.0, Interval::closed(0.0, 1.0)).is_ok());
/// let e = in_range("terrain.cfa", 0.7, Interval::closed(0.0, 0.5)).unwrap_err();
/// assert_eq!(e.to_string(), "invalid config value for `terrain.cfa`: 0.7 is not in [0, 0.5]");
/// ```
pub fn in_range(field: &str, x: f64, range: Interval) -> Checked {
    if range.contains(x) {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            ConfigReason::OutOfRange { value: x, range },
        ))
    }
}

/// Checks that the count `n` is at least 1 ([`ConfigReason::Zero`]).
///
/// # Errors
///
/// When `n` is 0.
///
/// # Examples
///
/// ```
/// use caaps_core::config::at_least_one;
/// assert!(at_least_one("updates", 1).is_ok());
/// assert!(at_least_one("updates", 0).is_err());
/// ```
pub fn at_least_one(field: &str, n: usize) -> Checked {
    if n == 0 {
        Err(ConfigError::new(field, ConfigReason::Zero))
    } else {
        Ok(())
    }
}

/// Checks that every hidden width is at least 1 ([`ConfigReason::BadShape`];
/// no layers at all is a valid shape).
///
/// # Errors
///
/// When a width is 0.
///
/// # Examples
///
/// ```
/// use caaps_core::config::hidden_widths;
/// assert!(hidden_widths("value_hidden", &[]).is_ok());
/// assert!(hidden_widths("value_hidden", &[64, 0]).is_err());
/// ```
pub fn hidden_widths(field: &str, widths: &[usize]) -> Checked {
    if widths.contains(&0) {
        Err(ConfigError::new(
            field,
            ConfigReason::BadShape(widths.to_vec()),
        ))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn boundaries() {
        assert!(positive("f", 0.0).is_err());
        assert!(positive("f", f64::MIN_POSITIVE).is_ok());
        assert!(positive("f", f64::MAX).is_ok());
        assert!(positive("f", f64::NAN).is_err());
        assert!(non_negative("f", 0.0).is_ok());
        assert!(non_negative("f", -0.0).is_ok());
        assert!(non_negative("f", f64::INFINITY).is_err());
        assert!(finite("f", f64::NEG_INFINITY).is_err());
        let unit = Interval::right_open(0.0, 1.0);
        assert!(in_range("f", 0.0, unit).is_ok());
        assert!(in_range("f", 1.0, unit).is_err());
        assert!(
            in_range(
                "f",
                f64::NAN,
                Interval::closed(f64::NEG_INFINITY, f64::INFINITY)
            )
            .is_err()
        );
        assert!(at_least_one("f", 0).is_err());
        assert!(hidden_widths("f", &[0]).is_err());
    }

    #[test]
    fn messages_name_the_field() {
        let cases = [
            (
                positive("a.b", -1.0),
                "invalid config value for `a.b`: -1 is not a finite positive number",
            ),
            (
                non_negative("c", f64::NAN),
                "invalid config value for `c`: NaN is not a finite non-negative number",
            ),
            (
                finite("d", f64::INFINITY),
                "invalid config value for `d`: inf is not finite",
            ),
            (
                in_range("e", 2.0, Interval::open(0.0, 2.0)),
                "invalid config value for `e`: 2 is not in (0, 2)",
            ),
            (
                at_least_one("g", 0),
                "invalid config value for `g`: must be at least 1",
            ),
            (
                hidden_widths("h", &[0, 3]),
                "invalid config value for `h`: hidden widths must be at least 1, got [0, 3]",
            ),
        ];
        for (got, want) in cases {
            assert_eq!(got.unwrap_err().to_string(), want);
        }
    }

    proptest! {
        #[test]
        fn positive_is_finite_and_above_zero(x in proptest::num::f64::ANY) {
            prop_assert_eq!(positive("x", x).is_ok(), x.is_finite() && x > 0.0);
        }

        #[test]
        fn non_negative_is_finite_and_not_below_zero(x in proptest::num::f64::ANY) {
            prop_assert_eq!(non_negative("x", x).is_ok(), x.is_finite() && x >= 0.0);
        }

        #[test]
        fn in_range_agrees_with_the_comparisons(
            x in proptest::num::f64::ANY,
            a in -10.0f64..10.0,
            w in 0.0f64..10.0,
            lo_closed: bool,
            hi_closed: bool,
        ) {
            let r = Interval { lo: a, hi: a + w, lo_closed, hi_closed };
            let above = if lo_closed { x >= a } else { x > a };
            let below = if hi_closed { x <= a + w } else { x < a + w };
            let got = in_range("x", x, r);
            prop_assert_eq!(got.is_ok(), above && below);
            if let Err(e) = got {
                prop_assert_eq!(e.field.as_str(), "x");
                let is_out_of_range = matches!(e.reason, ConfigReason::OutOfRange { range, .. } if range == r);
                prop_assert!(is_out_of_range);
            }
        }

        #[test]
        fn at_least_one_refuses_only_zero(n in 0usize..1000) {
            prop_assert_eq!(at_least_one("n", n).is_ok(), n >= 1);
        }

        #[test]
        fn hidden_widths_refuse_exactly_a_zero(s in proptest::collection::vec(0usize..4, 0..5)) {
            let got = hidden_widths("s", &s);
            prop_assert_eq!(got.is_ok(), s.iter().all(|&w| w >= 1));
            if let Err(e) = got {
                prop_assert_eq!(e.reason, ConfigReason::BadShape(s));
            }
        }
    }
}
