//! The experiment configuration (`caaps run CONFIG.toml`).
//!
//! Every table that has alternatives is `kind`-tagged, so one file swaps
//! the environment, the candidate shapes, the policy trainer, the cost
//! model, the selector variant and the selector trainer. Unknown keys are
//! errors, reported with the key and its line.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use caaps_cem::CemConfig;
use caaps_core::CostModel;
use caaps_core::config::{self as check, ConfigError, Interval};
use caaps_pg::{HybridConfig, PpoConfig, ReinforceConfig};

use super::error::{ExperimentError, Result};

/// Returns an [`ExperimentError::Config`] for the key `$field` (as it is
/// spelt in the file) with the formatted reason.
macro_rules! refuse {
    ($field:expr, $($arg:tt)*) => {
        return Err(ExperimentError::Config(ConfigError::other($field, format!($($arg)*))))
    };
}

/// A crate's rejection of the config section `key`.
fn at_key<E: Into<ExperimentError>>(key: &'static str) -> impl FnOnce(E) -> ExperimentError {
    move |e| e.into().at_key(key)
}

/// The widest hidden layer a config may ask for.
pub const MAX_WIDTH: u64 = 65_536;
/// The most hidden layers a network of a config may have.
pub const MAX_DEPTH: usize = 64;
/// The largest count (samples, epochs, updates, episodes, frames per
/// update, ...) a config may ask for; tighter limits come from the memory
/// estimate ([`MEMORY_LIMIT`]).
pub const MAX_COUNT: u64 = 1_000_000_000;
/// The memory a study may plan to hold at once (bytes), checked against an
/// estimate before anything is allocated: 16 GiB, two thirds of this
/// project's 24 GiB machines.
pub const MEMORY_LIMIT: f64 = 16.0 * 1024.0 * 1024.0 * 1024.0;

/// Keys of integer values that are not sizes (seeds, flags, dwell).
const NOT_SIZES: &[&str] = &[
    "seed",
    "seeds",
    "validation_seed",
    "test_seed",
    "min_dwell",
    "decision_period",
];

/// Keys whose values are lists of hidden widths (or one list).
const WIDTH_KEYS: &[&str] = &[
    "shapes",
    "baselines",
    "students",
    "teacher",
    "hidden",
    "value_hidden",
];

/// The whole study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name of the study (used for the default output folder).
    pub name: String,
    /// Environment id from the registry (`caaps envs`).
    pub env: String,
    /// Run seed: every random draw of every training stage derives from
    /// it (the evaluation episodes have seeds of their own,
    /// `[evaluation]`).
    #[serde(default)]
    pub seed: u64,
    /// Training seeds: the whole study (candidates, distilled students,
    /// selectors) is run once per seed, each in a folder `seed<k>` of its
    /// own, and the report aggregates over them. Empty: one run with
    /// `seed`. At least two (an across-seed interval needs them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seeds: Vec<u64>,
    /// Output folder; default `runs/<name>` (relative paths are relative to
    /// the working directory).
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
    /// The candidate policies.
    pub policies: PoliciesConfig,
    /// How FLOPs become the per-step cost `p`.
    #[serde(default)]
    pub cost: CostModel,
    /// The selector variant.
    #[serde(default)]
    pub selector: SelectorConfig,
    /// How selectors are trained.
    pub trainer: SelectorTrainerConfig,
    /// The objective: the w sweep and the discount.
    pub objective: ObjectiveConfig,
    /// Evaluation of baselines and meta-policies.
    #[serde(default)]
    pub evaluation: EvaluationConfig,
    /// A model zoo folder to start from ([`super::zoo`]): the shipped
    /// models of this study, checked against their manifest's sha256 and
    /// copied into the study's folder when it is opened, so that only what
    /// is not shipped is trained. One set (`MANIFEST.toml` in the folder)
    /// for a study of one training seed; one per seed (`seed<k>/`) with
    /// `seeds`. Relative to the config file's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zoo: Option<PathBuf>,
    /// How rollouts run (batched by default): changes the speed, never the
    /// numbers, so it is not part of what a trained model depends on.
    #[serde(default, skip_serializing_if = "is_default_execution")]
    pub execution: ExecutionConfig,
}

fn is_default_execution(e: &ExecutionConfig) -> bool {
    *e == ExecutionConfig::default()
}

/// The `[execution]` section: how rollouts run (core's
/// [`caaps_core::Execution`]) and where the black-box stages evaluate
/// their populations and the evaluation stage its episodes. None of it
/// changes a number.
///
/// # Examples
///
/// ```
/// use caaps::experiment::config::{EvaluatorChoice, ExecutionConfig};
/// let e: ExecutionConfig = toml::from_str("evaluator = \"mpi\"\nlanes = 8").unwrap();
/// assert_eq!((e.evaluator, e.core().lanes, e.core().batched), (EvaluatorChoice::Mpi, 8, true));
/// assert_eq!(ExecutionConfig::default().evaluator, EvaluatorChoice::Local);
/// let bad = toml::from_str::<ExecutionConfig>("evaluator = \"grid\"").unwrap_err();
/// assert!(bad.to_string().contains("local") && bad.to_string().contains("mpi"), "{bad}");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecutionConfig {
    /// Batched rollouts (`true`, the default) or the one-at-a-time path.
    pub batched: bool,
    /// Environment instances stepped in lockstep per worker thread.
    pub lanes: usize,
    /// Where populations and evaluation episodes are run: `local` (this
    /// machine's rayon pool, the default) or `mpi` (spread over the ranks
    /// of an `mpirun`; the binary must be built with the `mpi` feature).
    #[serde(skip_serializing_if = "EvaluatorChoice::is_local")]
    pub evaluator: EvaluatorChoice,
}

impl Default for ExecutionConfig {
    fn default() -> Self {
        let core = caaps_core::Execution::default();
        ExecutionConfig {
            batched: core.batched,
            lanes: core.lanes,
            evaluator: EvaluatorChoice::Local,
        }
    }
}

impl ExecutionConfig {
    /// Core's rollout switch.
    pub fn core(&self) -> caaps_core::Execution {
        caaps_core::Execution {
            batched: self.batched,
            lanes: self.lanes,
        }
    }
}

/// `[execution] evaluator`: where the study's populations and evaluation
/// episodes run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvaluatorChoice {
    /// This machine's rayon pool.
    #[default]
    Local,
    /// The ranks of an MPI job (caaps-mpi).
    Mpi,
}

impl EvaluatorChoice {
    /// Whether it is [`EvaluatorChoice::Local`].
    pub fn is_local(&self) -> bool {
        *self == EvaluatorChoice::Local
    }
}

/// Where the candidates come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoliciesConfig {
    /// Hidden widths of each candidate, cheapest first (the thesis:
    /// `[[], [64], [64, 64], [64, 64, 64]]`).
    #[serde(default)]
    pub shapes: Vec<Vec<usize>>,
    /// How to train them (when `files` is not given).
    #[serde(default)]
    pub trainer: Option<PolicyTrainerConfig>,
    /// Distil the largest shape (trained by `trainer`) into the smaller
    /// ones by DAgger instead of training them independently (thesis future
    /// work 5: similar candidates make switching cheap).
    #[serde(default)]
    pub distill: Option<caaps_pg::DistillConfig>,
    /// Model files to load instead of training (PyTorch exports welcome;
    /// see `caaps_core::model`). Relative paths are relative to the config
    /// file.
    #[serde(default)]
    pub files: Vec<PathBuf>,
    /// Single policies that are not candidates: shapes distilled from the
    /// distillation teacher by plain DAgger (the `[policies.distill]`
    /// settings with `keep = 1` and no fine-tuning), evaluated beside the
    /// candidates as the strongest static baseline of their cost (a
    /// distilled `[64]` can be better than every PPO policy). Needs
    /// `policies.distill`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub baselines: Vec<Vec<usize>>,
}

/// The policy trainer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PolicyTrainerConfig {
    /// PPO (thesis Table A.1 defaults), `caaps_pg::Ppo`.
    Ppo(PpoConfig),
}

/// The selector variant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SelectorConfig {
    /// The thesis selector: observation -> hidden tanh -> K scores.
    Mlp {
        /// Hidden widths; default `[4 K]` (the thesis).
        #[serde(default)]
        hidden: Option<Vec<usize>>,
        /// Keep every choice at least this many steps (hysteresis; 1: off).
        #[serde(default = "one")]
        min_dwell: usize,
        /// Run the selector only every this many steps and keep its choice
        /// in between (1: every step); only the steps at which it runs are
        /// charged its FLOPs.
        #[serde(default = "one", skip_serializing_if = "is_one")]
        decision_period: usize,
    },
    /// Cascade: candidates in cost order, a gate after each stage decides
    /// to act or escalate (caaps-cascade); one cascade per `w`, trained by
    /// `cem` or `reinforce`.
    Cascade(caaps_cascade::CascadeConfig),
    /// Budget-conditioned selector (caaps-cascade): trained once by `cem`
    /// over a range of budgets, evaluated at `curve_points` budgets of the
    /// range; `objective.w` is not used.
    Budget(caaps_cascade::BudgetConfig),
}

impl SelectorConfig {
    /// The `kind` name.
    pub fn kind(&self) -> &'static str {
        match self {
            SelectorConfig::Mlp { .. } => "mlp",
            SelectorConfig::Cascade(_) => "cascade",
            SelectorConfig::Budget(_) => "budget",
        }
    }

    /// Hidden widths of the plain selector (`None`: the thesis' `[4 K]`).
    pub fn hidden(&self) -> Option<&[usize]> {
        match self {
            SelectorConfig::Mlp { hidden, .. } => hidden.as_deref(),
            _ => None,
        }
    }

    /// Minimum dwell of the plain selector (the variants carry their own).
    pub fn min_dwell(&self) -> usize {
        match self {
            SelectorConfig::Mlp { min_dwell, .. } => *min_dwell,
            _ => 1,
        }
    }

    /// Decision period of the plain selector (1 for the variants).
    pub fn decision_period(&self) -> usize {
        match self {
            SelectorConfig::Mlp {
                decision_period, ..
            } => *decision_period,
            _ => 1,
        }
    }
}

fn one() -> usize {
    1
}

fn is_one(n: &usize) -> bool {
    *n == 1
}

impl Default for SelectorConfig {
    fn default() -> Self {
        SelectorConfig::Mlp {
            hidden: None,
            min_dwell: 1,
            decision_period: 1,
        }
    }
}

/// The selector trainer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SelectorTrainerConfig {
    /// Cross-Entropy Method (thesis Algorithm 2), `caaps_cem::Cem`.
    Cem(CemConfig),
    /// REINFORCE on the softmax selector, `caaps_pg::Reinforce`.
    Reinforce(ReinforceConfig),
    /// CEM population with policy-gradient members, `caaps_pg::Hybrid`.
    Hybrid(HybridConfig),
}

impl SelectorTrainerConfig {
    /// The `kind` name.
    pub fn kind(&self) -> &'static str {
        match self {
            SelectorTrainerConfig::Cem(_) => "cem",
            SelectorTrainerConfig::Reinforce(_) => "reinforce",
            SelectorTrainerConfig::Hybrid(_) => "hybrid",
        }
    }
}

/// The objective of thesis Eq. 3.14-3.16.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveConfig {
    /// The cost weights to sweep; one selector is trained per value.
    pub w: Vec<f64>,
    /// Discount of the augmented return.
    #[serde(default = "gamma")]
    pub gamma: f64,
    /// Episodes per fitness evaluation (Table A.2: 10).
    #[serde(default = "rollouts")]
    pub rollouts_per_sample: usize,
    /// Penalty per switch of candidate (0: none).
    #[serde(default)]
    pub switch_penalty: f64,
}

fn gamma() -> f64 {
    0.99
}
fn rollouts() -> usize {
    10
}

/// Evaluation settings: the protocol of every reported number.
///
/// Two disjoint sets of episodes: **validation** episodes (seeds
/// `validation_seed .. validation_seed + validation_episodes`) on which every
/// choice is made (the headline `w`, the best single policy the paired
/// differences are taken against), and **test** episodes (seeds `test_seed ..
/// test_seed + test_episodes`) on which everything reported is measured.
/// Training draws its episodes from hashed seed streams of the run seed
/// (`caaps_core::derive_seed`), not from these ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationConfig {
    /// Validation episodes per single policy and per meta-policy.
    pub validation_episodes: usize,
    /// First seed of the validation episodes.
    pub validation_seed: u64,
    /// Test episodes per single policy and per meta-policy (the same
    /// episodes for all, so that differences are paired).
    pub test_episodes: usize,
    /// First seed of the test episodes.
    pub test_seed: u64,
    /// Which episodes the headline meta-policy is chosen on: only
    /// `"validation"` is accepted (a choice made on the reported episodes
    /// flatters it).
    pub headline_on: String,
    /// Observations replayed for the wall-clock inference timing.
    pub timing_steps: usize,
    /// Replaced by `validation_episodes` and `test_episodes`; refused with a
    /// message that says so.
    #[serde(skip_serializing)]
    pub episodes: Option<usize>,
    /// Replaced by `validation_seed` and `test_seed`; refused likewise.
    #[serde(skip_serializing)]
    pub seed: Option<u64>,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        EvaluationConfig {
            validation_episodes: 100,
            validation_seed: 1_000_000,
            test_episodes: 1000,
            test_seed: 2_000_000,
            headline_on: "validation".into(),
            timing_steps: 20_000,
            episodes: None,
            seed: None,
        }
    }
}

impl EvaluationConfig {
    /// The validation episodes' seeds.
    pub fn validation_seeds(&self) -> Vec<u64> {
        (0..self.validation_episodes as u64)
            .map(|i| self.validation_seed + i)
            .collect()
    }

    /// The test episodes' seeds.
    pub fn test_seeds(&self) -> Vec<u64> {
        (0..self.test_episodes as u64)
            .map(|i| self.test_seed + i)
            .collect()
    }

    /// Checks the episode counts, that the seed ranges do not overlap and
    /// that the headline is chosen on validation episodes.
    pub fn validate(&self) -> Result<()> {
        if self.episodes.is_some() {
            refuse!(
                "evaluation.episodes",
                "it is replaced by `validation_episodes` (the episodes choices are made on) and `test_episodes` (the episodes reported)"
            );
        }
        if self.seed.is_some() {
            refuse!(
                "evaluation.seed",
                "it is replaced by `validation_seed` and `test_seed`"
            );
        }
        for (key, n) in [
            ("validation_episodes", self.validation_episodes),
            ("test_episodes", self.test_episodes),
        ] {
            if n < 2 {
                refuse!(
                    format!("evaluation.{key}"),
                    "must be at least 2 (for a confidence interval)"
                );
            }
        }
        let range = |key: &str, start: u64, n: usize| -> Result<(u64, u64)> {
            match start.checked_add(n as u64) {
                Some(end) => Ok((start, end)),
                None => refuse!(
                    format!("evaluation.{key}"),
                    "{start} + {n} episodes overflows a u64 seed"
                ),
            }
        };
        let v = range(
            "validation_seed",
            self.validation_seed,
            self.validation_episodes,
        )?;
        let t = range("test_seed", self.test_seed, self.test_episodes)?;
        if v.0 < t.1 && t.0 < v.1 {
            refuse!(
                "evaluation.test_seed",
                "the test seeds {}..{} overlap the validation seeds {}..{}; choices made on validation episodes must be reported on other episodes",
                t.0,
                t.1,
                v.0,
                v.1
            );
        }
        if self.headline_on != "validation" {
            refuse!(
                "evaluation.headline_on",
                "{:?} is refused; the headline is chosen on \"validation\" episodes and reported on the test episodes (choosing it on the reported episodes overstates it)",
                self.headline_on
            );
        }
        Ok(())
    }
}

impl ExperimentConfig {
    /// Parses a TOML config; errors name the key and line.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: ExperimentConfig =
            toml::from_str(text).map_err(|error| ExperimentError::Toml {
                origin: origin.to_string(),
                error,
            })?;
        cfg.validate().map_err(|e| ExperimentError::InvalidConfig {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        Ok(cfg)
    }

    /// Reads and parses a config file; relative model paths are resolved
    /// against its folder.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|e| ExperimentError::io("reading", path, e))?;
        let mut cfg = Self::from_toml(&text, &path.display().to_string())?;
        let base = path.parent().unwrap_or(Path::new("."));
        for f in cfg.policies.files.iter_mut().chain(cfg.zoo.as_mut()) {
            if f.is_relative() {
                *f = base.join(&*f);
            }
        }
        Ok(cfg)
    }

    /// Checks what serde cannot: values and their combinations.
    ///
    /// # Examples
    ///
    /// The execution switch and the decision period:
    ///
    /// ```
    /// use caaps::experiment::ExperimentConfig;
    /// let base = r#"
    /// name = "t"
    /// env = "Pendulum-v1"
    /// [policies]
    /// shapes = [[]]
    /// [policies.trainer]
    /// kind = "ppo"
    /// [trainer]
    /// kind = "cem"
    /// [objective]
    /// w = [1.0]
    /// "#;
    /// let cfg = ExperimentConfig::from_toml(&format!("{base}[execution]\nbatched = false\n"), "t")?;
    /// assert!(!cfg.execution.batched);
    /// // The message's chain names the key.
    /// let refusal = |text: &str| format!("{:#}", anyhow::Error::from(ExperimentConfig::from_toml(text, "t").unwrap_err()));
    /// let e = refusal(&format!("{base}[execution]\nlanes = 0\n"));
    /// assert!(e.contains("`execution`: invalid config value for `lanes`"), "{e}");
    /// let period = |k: u32| format!("{base}[selector]\nkind = \"mlp\"\ndecision_period = {k}\n");
    /// assert_eq!(ExperimentConfig::from_toml(&period(4), "t")?.selector.decision_period(), 4);
    /// let e = refusal(&period(0));
    /// assert!(e.contains("selector.decision_period"), "{e}");
    /// # Ok::<(), caaps::experiment::ExperimentError>(())
    /// ```
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() {
            refuse!("name", "must not be empty");
        }
        self.check_sizes()?;
        self.execution
            .core()
            .validate()
            .map_err(at_key("execution"))?;
        let p = &self.policies;
        match (p.files.is_empty(), &p.trainer) {
            (true, None) => refuse!("policies", "give either `files` or a `trainer`"),
            (false, Some(_)) => refuse!("policies", "give `files` or a `trainer`, not both"),
            (true, Some(_)) if p.shapes.is_empty() => {
                refuse!("policies.shapes", "the list is empty")
            }
            _ => {}
        }
        if let Some(PolicyTrainerConfig::Ppo(c)) = &p.trainer {
            c.validate().map_err(at_key("policies.trainer"))?;
        }
        if let Some(d) = &p.distill {
            if p.trainer.is_none() {
                refuse!(
                    "policies.distill",
                    "needs `policies.trainer` (the teacher, by default the largest shape, is trained, the students distilled)"
                );
            }
            if let Some(f) = &d.finetune {
                f.ppo
                    .validate()
                    .map_err(at_key("policies.distill.finetune.ppo"))?;
            }
            d.validate().map_err(at_key("policies.distill"))?;
            match &d.teacher {
                Some(caaps_pg::Teacher::Shape(t)) if !p.shapes.contains(t) => {
                    refuse!(
                        "policies.distill.teacher",
                        "{t:?} is not one of `policies.shapes` {:?}",
                        p.shapes
                    );
                }
                Some(caaps_pg::Teacher::Rule(_)) if p.shapes.iter().all(|h| d.distils(h)) => {
                    refuse!(
                        "policies.distill.teacher",
                        "\"best\" chooses among the trained shapes, and every shape of `policies.shapes` {:?} is a student",
                        p.shapes
                    );
                }
                _ => {}
            }
        }
        match &self.trainer {
            SelectorTrainerConfig::Cem(c) => {
                c.clone().check().map_err(at_key("trainer"))?;
            }
            SelectorTrainerConfig::Reinforce(c) => c.validate().map_err(at_key("trainer"))?,
            SelectorTrainerConfig::Hybrid(c) => c.validate().map_err(at_key("trainer"))?,
        }
        let o = &self.objective;
        if o.w.is_empty() {
            refuse!(
                "objective.w",
                "the list is empty: give at least one cost weight"
            );
        }
        for w in &o.w {
            check::non_negative("objective.w", *w)?;
        }
        check::in_range("objective.gamma", o.gamma, Interval::left_open(0.0, 1.0))?;
        check::at_least_one("objective.rollouts_per_sample", o.rollouts_per_sample)?;
        check::non_negative("objective.switch_penalty", o.switch_penalty)?;
        self.evaluation.validate()?;
        if self.seeds.len() == 1 {
            refuse!(
                "seeds",
                "one training seed gives no across-seed interval; give at least two, or `seed = {}` for a single run",
                self.seeds[0]
            );
        }
        if !self.seeds.is_empty() && self.seed != 0 {
            refuse!(
                "seed",
                "give `seed` (one run) or `seeds` (one run per seed), not both"
            );
        }
        if let Some(s) = self
            .seeds
            .iter()
            .enumerate()
            .find_map(|(i, s)| self.seeds[..i].contains(s).then_some(s))
        {
            refuse!("seeds", "{s} is given twice");
        }
        if !p.baselines.is_empty() {
            if p.distill.is_none() {
                refuse!(
                    "policies.baselines",
                    "baselines are distilled from the teacher: they need `policies.distill`"
                );
            }
            for h in &p.baselines {
                check::hidden_widths("policies.baselines", h)?;
            }
            if let Some(h) = p
                .baselines
                .iter()
                .enumerate()
                .find_map(|(i, h)| p.baselines[..i].contains(h).then_some(h))
            {
                refuse!("policies.baselines", "{h:?} is given twice");
            }
        }
        match &self.selector {
            SelectorConfig::Mlp {
                hidden,
                min_dwell,
                decision_period,
            } => {
                check::at_least_one("selector.min_dwell", *min_dwell)?;
                check::at_least_one("selector.decision_period", *decision_period)?;
                if let Some(h) = hidden {
                    check::hidden_widths("selector.hidden", h)?;
                }
            }
            SelectorConfig::Cascade(c) => {
                c.validate().map_err(at_key("selector"))?;
                if matches!(self.trainer, SelectorTrainerConfig::Hybrid(_)) {
                    refuse!(
                        "trainer",
                        "a cascade is trained by `cem` or `reinforce`, not `hybrid`"
                    );
                }
            }
            SelectorConfig::Budget(c) => {
                c.validate().map_err(at_key("selector"))?;
                if !matches!(self.trainer, SelectorTrainerConfig::Cem(_)) {
                    refuse!(
                        "trainer",
                        "a budget-conditioned selector is trained by `cem`"
                    );
                }
            }
        }
        Ok(())
    }

    /// Every size in the config against its stated limit, before anything
    /// is allocated: widths at most [`MAX_WIDTH`], at most [`MAX_DEPTH`]
    /// hidden layers, every other count at most [`MAX_COUNT`]. The error
    /// names the key, its value and the limit. (The memory the networks and
    /// the buffers will take is estimated once the environment's sizes are
    /// known: `Study::new`.)
    pub fn check_sizes(&self) -> Result<()> {
        let v = serde_json::to_value(self).map_err(|e| ExperimentError::Serialise {
            source: Box::new(e),
        })?;
        check_sizes_in(&v, "")
    }

    /// The training seeds of the study: `seeds`, or `[seed]`.
    pub fn training_seeds(&self) -> Vec<u64> {
        if self.seeds.is_empty() {
            vec![self.seed]
        } else {
            self.seeds.clone()
        }
    }

    /// The output folder.
    pub fn out_dir(&self) -> PathBuf {
        self.out_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(&self.name))
    }
}

fn check_sizes_in(v: &serde_json::Value, path: &str) -> Result<()> {
    use serde_json::Value;
    let Value::Object(map) = v else {
        return Ok(());
    };
    for (k, x) in map {
        let key = if path.is_empty() {
            k.clone()
        } else {
            format!("{path}.{k}")
        };
        if NOT_SIZES.contains(&k.as_str()) {
            continue;
        }
        if WIDTH_KEYS.contains(&k.as_str()) {
            check_widths(x, &key)?;
            continue;
        }
        match x {
            Value::Number(n) => {
                if let Some(n) = n.as_u64()
                    && n > MAX_COUNT
                {
                    refuse!(key, "{n} is above the limit of {MAX_COUNT}");
                }
            }
            Value::Object(_) => check_sizes_in(x, &key)?,
            _ => {}
        }
    }
    Ok(())
}

/// A list of widths, or a list of such lists.
fn check_widths(v: &serde_json::Value, key: &str) -> Result<()> {
    let Some(list) = v.as_array() else {
        return Ok(());
    };
    if list.iter().all(|x| x.is_number()) {
        if list.len() > MAX_DEPTH {
            refuse!(
                key,
                "{} hidden layers is above the limit of {MAX_DEPTH}",
                list.len()
            );
        }
        if let Some(w) = list
            .iter()
            .filter_map(|x| x.as_u64())
            .find(|w| *w > MAX_WIDTH)
        {
            refuse!(key, "a width of {w} is above the limit of {MAX_WIDTH}");
        }
        return Ok(());
    }
    list.iter().try_for_each(|x| check_widths(x, key))
}
