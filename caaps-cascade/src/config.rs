//! Configuration of the two selector variants and of the cascade's
//! trainer.
//!
//! Both structs are serde tables with [`Default`], `deny_unknown_fields`
//! and defaults for every missing key; [`SelectorVariant`] is the
//! `kind`-tagged form (`kind = "cascade"` or `kind = "budget"`) that an
//! experiment file uses. Values are checked once by `validate`, which
//! returns a [`CascadeError`] naming the field; the checks that need the
//! candidate set (stage indices, the largest achievable budget) run when a
//! cascade or a budget task is built from it.

use caaps_cem::CemConfig;
use caaps_core::PolicySet;
use caaps_pg::ReinforceConfig;
use serde::{Deserialize, Serialize};

use caaps_core::ConfigError;
use caaps_core::config::{at_least_one, hidden_widths, non_negative, positive};

#[cfg(doc)]
use crate::error::CascadeError;
use crate::error::{Result, bad_stages};

/// The cascade (thesis future work 7; Bolukbasi et al. 2017, Guan et al.
/// 2018): candidates run cheapest first, a gate after each stage decides to
/// act with it or to escalate.
///
/// # Examples
///
/// ```
/// use caaps_cascade::CascadeConfig;
///
/// let c = CascadeConfig::default(); // every candidate by FLOPs, [8] gates, charged
/// assert_eq!(
///     (c.stages, c.gate_hidden.as_slice(), c.charge_gates, c.min_dwell),
///     (None, &[8][..], true, 1)
/// );
///
/// // In an experiment file, as the `[selector]` table.
/// let t: CascadeConfig = toml::from_str("stages = [0, 2]\ngate_hidden = []\nmin_dwell = 3")?;
/// assert_eq!((t.stages, t.gate_hidden.len(), t.min_dwell), (Some(vec![0, 2]), 0, 3));
/// assert!(toml::from_str::<CascadeConfig>("stage = [0]").is_err()); // unknown field
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CascadeConfig {
    /// The candidates that form the stages, by index in the policy set,
    /// cheapest first. `None` (the default): every candidate, sorted by
    /// FLOPs (ties keep set order).
    pub stages: Option<Vec<usize>>,
    /// Hidden widths of each gate (tanh), `[]` for a linear gate. A gate
    /// sees the normalised observation and its stage's action.
    pub gate_hidden: Vec<usize>,
    /// Whether the gates that ran are charged in the step's cost `p`, each
    /// as `gate FLOPs / FLOPs of the largest candidate` (see
    /// [`crate::Cascade`]). Their FLOPs are always reported.
    pub charge_gates: bool,
    /// Keep the exit stage for at least this many steps, running only that
    /// stage in between (hysteresis; 1: off).
    pub min_dwell: usize,
}

impl Default for CascadeConfig {
    fn default() -> Self {
        CascadeConfig {
            stages: None,
            gate_hidden: vec![8],
            charge_gates: true,
            min_dwell: 1,
        }
    }
}

impl CascadeConfig {
    /// The `kind` of this variant in an experiment file.
    pub const KIND: &'static str = "cascade";

    /// Checks the values that do not depend on the candidates.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Config`] for an empty `stages` list, a zero width in
    /// `gate_hidden`, and `min_dwell = 0`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::{CascadeConfig, CascadeError};
    ///
    /// let empty = CascadeConfig { stages: Some(vec![]), ..Default::default() };
    /// assert!(matches!(empty.validate(), Err(CascadeError::Config(c)) if c.field == "stages"));
    /// let bad = CascadeConfig { gate_hidden: vec![0], ..Default::default() };
    /// assert_eq!(bad.validate().unwrap_err().field(), Some("gate_hidden"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        if let Some(s) = &self.stages
            && s.is_empty()
        {
            return Err(bad_stages("a cascade needs at least one stage".into()));
        }
        hidden_widths("gate_hidden", &self.gate_hidden)?;
        at_least_one("min_dwell", self.min_dwell)?;
        Ok(())
    }

    /// The stages for `set`: the configured ones, checked (in range, no
    /// repeats, non-decreasing FLOPs), or every candidate sorted by FLOPs.
    ///
    /// # Errors
    ///
    /// Those of [`CascadeConfig::validate`]; [`CascadeError::Config`]
    /// (field `stages`) for an index that is not a candidate, a candidate
    /// listed twice and a stage cheaper than the one before it.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::CascadeConfig;
    /// use caaps_core::PolicySet;
    /// use caaps_core::testing::constant_policy;
    ///
    /// // Two candidates: a linear one (2 FLOPs) and a [8] one (32 FLOPs).
    /// let set = PolicySet::new(vec![
    ///     ("cheap".into(), constant_policy(&[], 1.0)),
    ///     ("dear".into(), constant_policy(&[8], -1.0)),
    /// ])?;
    /// assert_eq!(CascadeConfig::default().stages_for(&set)?, [0, 1]);
    /// let stages = |s: Vec<usize>| {
    ///     CascadeConfig { stages: Some(s), ..Default::default() }.stages_for(&set)
    /// };
    /// assert_eq!(stages(vec![1])?, [1]); // a cascade may skip candidates
    /// let refused = |s: Vec<usize>| {
    ///     let e = stages(s).unwrap_err();
    ///     assert_eq!(e.field(), Some("stages"));
    ///     e.to_string()
    /// };
    /// assert!(refused(vec![1, 0]).ends_with("candidate 0 (2 FLOPs) follows one of 32 FLOPs"));
    /// assert!(refused(vec![0, 0]).ends_with("candidate 0 is listed twice"));
    /// assert!(refused(vec![0, 2]).ends_with("stage 2 is not a candidate (the set has 2)"));
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn stages_for<P: caaps_core::Policy>(&self, set: &PolicySet<P>) -> Result<Vec<usize>> {
        self.validate()?;
        let flops = set.flops();
        match &self.stages {
            None => {
                let mut order: Vec<usize> = (0..set.len()).collect();
                order.sort_by_key(|i| flops[*i]);
                Ok(order)
            }
            Some(s) => {
                let mut seen = vec![false; set.len()];
                for (j, &i) in s.iter().enumerate() {
                    if i >= set.len() {
                        return Err(bad_stages(format!(
                            "stage {i} is not a candidate (the set has {})",
                            set.len()
                        )));
                    }
                    if seen[i] {
                        return Err(bad_stages(format!("candidate {i} is listed twice")));
                    }
                    seen[i] = true;
                    if j > 0 && flops[i] < flops[s[j - 1]] {
                        return Err(bad_stages(format!(
                            "a cascade runs cheaper stages first, but candidate {i} ({} FLOPs) follows one of {} FLOPs",
                            flops[i],
                            flops[s[j - 1]]
                        )));
                    }
                }
                Ok(s.clone())
            }
        }
    }
}

/// The budget-conditioned selector (thesis future work 8): the requested
/// amortized budget is an input, one selector serves the whole range.
///
/// Budgets are fractions of the largest candidate's FLOPs per step: a
/// budget `b` asks for `b * F_max` FLOPs per step on average over an
/// episode, counting the selector's own FLOPs when `count_selector` is on.
///
/// # Examples
///
/// ```
/// use caaps_cascade::BudgetConfig;
///
/// let c = BudgetConfig::default();
/// assert_eq!((c.budget_min, c.budget_max, c.curve_points, c.pacing_gain), (0.1, 0.9, 9, 1.0));
/// let t: BudgetConfig =
///     toml::from_str("budget_min = 0.2\nbudget_max = 0.6\ncount_selector = false")?;
/// assert!(t.validate().is_ok() && !t.count_selector);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BudgetConfig {
    /// Lowest budget trained on (fraction of the largest candidate's FLOPs).
    pub budget_min: f64,
    /// Highest budget trained on.
    pub budget_max: f64,
    /// Hidden widths of the selector; `None`: `[4 K]` as the thesis
    /// selector.
    pub hidden: Option<Vec<usize>>,
    /// Weight `lambda` of the budget-gap penalty in the training fitness
    /// (see [`crate::BudgetObjective`]), in reward units per step and per
    /// unit of relative gap.
    pub gap_penalty: f64,
    /// Gaps smaller than this relative tolerance are not penalised
    /// (a dead zone, so the selector may trade a little cost for reward).
    pub tolerance: f64,
    /// Whether the selector's FLOPs count towards the realised cost
    /// (the thesis' amortized cost: selector + chosen policy,
    /// `docs/THESIS.md#selector-and-meta-policy`).
    pub count_selector: bool,
    /// Keep every choice at least this many steps (hysteresis; 1: off).
    pub min_dwell: usize,
    /// Points of the evaluation curve, evenly spaced over the range.
    pub curve_points: usize,
    /// Gain `kappa` of the pacing feedback on the price of compute
    /// (see [`crate::BudgetSelector`]): the log-price rises by `kappa` for
    /// every `pacing_horizon` steps of budget overspent so far in the
    /// episode. 0 turns pacing off (a fixed price per budget).
    pub pacing_gain: f64,
    /// Horizon `H` of the pacing feedback, in steps.
    pub pacing_horizon: f64,
}

impl Default for BudgetConfig {
    fn default() -> Self {
        BudgetConfig {
            budget_min: 0.1,
            budget_max: 0.9,
            hidden: None,
            gap_penalty: 100.0,
            tolerance: 0.02,
            count_selector: true,
            min_dwell: 1,
            curve_points: 9,
            pacing_gain: 1.0,
            pacing_horizon: 10.0,
        }
    }
}

impl BudgetConfig {
    /// The `kind` of this variant in an experiment file.
    pub const KIND: &'static str = "budget";

    /// Checks every value that does not depend on the candidates.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Config`] naming the field, with the reason
    /// ([`caaps_core::ConfigReason`]): `NotPositive` for `budget_min`,
    /// `budget_max`, `gap_penalty` and `pacing_horizon`; `Other` (field
    /// `budget_max`) for `budget_min >= budget_max`; `BadShape` for a zero
    /// width in `hidden`; `Negative` for `tolerance` and `pacing_gain`;
    /// `Zero` for `min_dwell` and `curve_points`. Whether
    /// `budget_max` can be realised depends on the candidates and is
    /// checked by [`crate::BudgetTask::new`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::{BudgetConfig, CascadeError};
    ///
    /// let empty = BudgetConfig { budget_min: 0.5, budget_max: 0.5, ..Default::default() };
    /// let err = empty.validate().unwrap_err();
    /// assert!(matches!(err, CascadeError::Config(_)));
    /// assert!(err.to_string().contains("the budget range [0.5, 0.5] is empty"));
    /// assert_eq!(err.field(), Some("budget_max"));
    /// let bad = BudgetConfig { pacing_gain: -1.0, ..Default::default() };
    /// assert_eq!(bad.validate().unwrap_err().field(), Some("pacing_gain"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        positive("budget_min", self.budget_min)?;
        positive("budget_max", self.budget_max)?;
        if self.budget_min >= self.budget_max {
            return Err(ConfigError::other(
                "budget_max",
                format!(
                    "the budget range [{}, {}] is empty (budget_min must be below budget_max)",
                    self.budget_min, self.budget_max
                ),
            )
            .into());
        }
        if let Some(h) = &self.hidden {
            hidden_widths("hidden", h)?;
        }
        positive("gap_penalty", self.gap_penalty)?;
        non_negative("tolerance", self.tolerance)?;
        at_least_one("min_dwell", self.min_dwell)?;
        at_least_one("curve_points", self.curve_points)?;
        non_negative("pacing_gain", self.pacing_gain)?;
        positive("pacing_horizon", self.pacing_horizon)?;
        Ok(())
    }

    /// The evaluation budgets: `curve_points` evenly spaced over
    /// `[budget_min, budget_max]` (the midpoint for one point).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::BudgetConfig;
    ///
    /// let c = BudgetConfig {
    ///     budget_min: 0.2,
    ///     budget_max: 0.8,
    ///     curve_points: 4,
    ///     ..Default::default()
    /// };
    /// let b = c.curve_budgets();
    /// assert!(b.iter().zip([0.2, 0.4, 0.6, 0.8]).all(|(x, y)| (x - y).abs() < 1e-12), "{b:?}");
    /// let one = BudgetConfig { curve_points: 1, ..c };
    /// assert_eq!(one.curve_budgets(), [0.5]);
    /// ```
    pub fn curve_budgets(&self) -> Vec<f64> {
        let n = self.curve_points;
        if n <= 1 {
            return vec![0.5 * (self.budget_min + self.budget_max)];
        }
        (0..n)
            .map(|i| {
                self.budget_min + (self.budget_max - self.budget_min) * i as f64 / (n - 1) as f64
            })
            .collect()
    }
}

/// A selector variant of this crate, as an experiment file names it
/// (`[selector] kind = "cascade"` or `kind = "budget"`).
///
/// # Examples
///
/// ```
/// use caaps_cascade::SelectorVariant;
///
/// let v: SelectorVariant =
///     toml::from_str("kind = \"budget\"\nbudget_min = 0.3\nbudget_max = 0.2")?;
/// assert!(matches!(&v, SelectorVariant::Budget(b) if b.budget_min == 0.3));
/// assert_eq!(v.validate().unwrap_err().field(), Some("budget_max")); // an empty range
/// let c: SelectorVariant = toml::from_str("kind = \"cascade\"")?;
/// assert!(matches!(c, SelectorVariant::Cascade(_)) && c.validate().is_ok());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SelectorVariant {
    /// [`CascadeConfig`].
    Cascade(CascadeConfig),
    /// [`BudgetConfig`].
    Budget(BudgetConfig),
}

impl SelectorVariant {
    /// Validates the inner configuration.
    ///
    /// # Errors
    ///
    /// Those of [`CascadeConfig::validate`] or [`BudgetConfig::validate`]
    /// (see the type's example).
    pub fn validate(&self) -> Result<()> {
        match self {
            SelectorVariant::Cascade(c) => c.validate(),
            SelectorVariant::Budget(b) => b.validate(),
        }
    }
}

/// How the cascade's gates are trained (`kind = "cem"` or
/// `kind = "reinforce"`, with the trainers' own configurations).
///
/// # Examples
///
/// ```
/// use caaps_cascade::CascadeTrainer;
///
/// assert_eq!(CascadeTrainer::default().kind(), "cem"); // Table A.2's CEM
/// let t: CascadeTrainer =
///     toml::from_str("kind = \"reinforce\"\niterations = 80\nlearning_rate = 0.05")?;
/// assert!(matches!(&t, CascadeTrainer::Reinforce(r) if r.iterations == 80));
/// assert_eq!(t.kind(), "reinforce");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CascadeTrainer {
    /// Black box: CEM over the flat gate parameters, deterministic gates.
    Cem(CemConfig),
    /// Gates as stochastic stop/continue Bernoulli decisions, REINFORCE.
    Reinforce(ReinforceConfig),
}

impl CascadeTrainer {
    /// The `kind` name (see the type's example).
    pub fn kind(&self) -> &'static str {
        match self {
            CascadeTrainer::Cem(_) => "cem",
            CascadeTrainer::Reinforce(_) => "reinforce",
        }
    }

    /// Validates the trainer's configuration.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Cem`] with caaps-cem's rejection, or
    /// [`CascadeError::Pg`] with caaps-pg's; [`CascadeError::field`] names
    /// the field either way.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::{CascadeError, CascadeTrainer};
    /// use caaps_cem::CemConfig;
    ///
    /// let t = CascadeTrainer::Cem(CemConfig::default().samples(10).elites(20));
    /// let err = t.validate().unwrap_err();
    /// assert!(matches!(err, CascadeError::Cem(_)));
    /// assert_eq!(err.field(), Some("elites"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        match self {
            CascadeTrainer::Cem(c) => {
                c.check_ref()?;
            }
            CascadeTrainer::Reinforce(r) => r.validate()?,
        }
        Ok(())
    }
}

impl Default for CascadeTrainer {
    fn default() -> Self {
        CascadeTrainer::Cem(CemConfig::default())
    }
}
