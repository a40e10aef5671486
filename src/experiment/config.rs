//! The experiment configuration (`caaps run CONFIG.toml`).
//!
//! Every table that has alternatives is `kind`-tagged, so one file swaps
//! the environment, the candidate shapes, the policy trainer, the cost
//! model, the selector variant and the selector trainer. Unknown keys are
//! errors, reported with the key and its line.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use caaps_cem::CemConfig;
use caaps_core::CostModel;
use caaps_pg::{HybridConfig, PpoConfig, ReinforceConfig};

/// The whole study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name of the study (used for the default output folder).
    pub name: String,
    /// Environment id from the registry (`caaps envs`).
    pub env: String,
    /// Run seed: every random draw of every stage derives from it.
    #[serde(default)]
    pub seed: u64,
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
}

fn one() -> usize {
    1
}

impl Default for SelectorConfig {
    fn default() -> Self {
        SelectorConfig::Mlp {
            hidden: None,
            min_dwell: 1,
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

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationConfig {
    /// Episodes per baseline and per meta-policy, on the same seeds.
    pub episodes: usize,
    /// Seed of the evaluation episodes (fixed across stages).
    pub seed: u64,
    /// Observations replayed for the wall-clock inference timing.
    pub timing_steps: usize,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        EvaluationConfig {
            episodes: 100,
            seed: 1_000_003,
            timing_steps: 20_000,
        }
    }
}

impl ExperimentConfig {
    /// Parses a TOML config; errors name the key and line.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: ExperimentConfig =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        cfg.validate()
            .with_context(|| format!("{origin}: invalid configuration"))?;
        Ok(cfg)
    }

    /// Reads and parses a config file; relative model paths are resolved
    /// against its folder.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut cfg = Self::from_toml(&text, &path.display().to_string())?;
        let base = path.parent().unwrap_or(Path::new("."));
        for f in &mut cfg.policies.files {
            if f.is_relative() {
                *f = base.join(&*f);
            }
        }
        Ok(cfg)
    }

    /// Checks what serde cannot: values and their combinations.
    pub fn validate(&self) -> Result<()> {
        if self.name.trim().is_empty() {
            bail!("`name` is empty");
        }
        let p = &self.policies;
        match (p.files.is_empty(), &p.trainer) {
            (true, None) => bail!("`policies`: give either `files` or a `trainer`"),
            (false, Some(_)) => bail!("`policies`: give `files` or a `trainer`, not both"),
            (true, Some(_)) if p.shapes.is_empty() => bail!("`policies.shapes` is empty"),
            _ => {}
        }
        if let Some(PolicyTrainerConfig::Ppo(c)) = &p.trainer {
            c.validate().context("`policies.trainer`")?;
        }
        if let Some(d) = &p.distill {
            if p.trainer.is_none() {
                bail!(
                    "`policies.distill` needs `policies.trainer` (the teacher, by default the largest shape, is trained, the students distilled)"
                );
            }
            if let Some(f) = &d.finetune {
                f.ppo
                    .validate()
                    .context("`policies.distill.finetune.ppo`")?;
            }
            d.validate().context("`policies.distill`")?;
            if let Some(t) = &d.teacher
                && !p.shapes.contains(t)
            {
                bail!(
                    "`policies.distill.teacher`: {t:?} is not one of `policies.shapes` {:?}",
                    p.shapes
                );
            }
        }
        match &self.trainer {
            SelectorTrainerConfig::Cem(c) => {
                c.clone().check().context("`trainer`")?;
            }
            SelectorTrainerConfig::Reinforce(c) => c.validate().context("`trainer`")?,
            SelectorTrainerConfig::Hybrid(c) => c.validate().context("`trainer`")?,
        }
        let o = &self.objective;
        if o.w.is_empty() {
            bail!("`objective.w` is empty: give at least one cost weight");
        }
        if let Some(w) = o.w.iter().find(|w| !w.is_finite() || **w < 0.0) {
            bail!("`objective.w`: {w} is not a finite non-negative weight");
        }
        if !(o.gamma > 0.0 && o.gamma <= 1.0) {
            bail!("`objective.gamma`: {} is not in (0, 1]", o.gamma);
        }
        if o.rollouts_per_sample == 0 {
            bail!("`objective.rollouts_per_sample` must be at least 1");
        }
        if !o.switch_penalty.is_finite() || o.switch_penalty < 0.0 {
            bail!("`objective.switch_penalty` must be finite and non-negative");
        }
        if self.evaluation.episodes < 2 {
            bail!("`evaluation.episodes` must be at least 2 (for a confidence interval)");
        }
        match &self.selector {
            SelectorConfig::Mlp { hidden, min_dwell } => {
                if *min_dwell == 0 {
                    bail!("`selector.min_dwell` must be at least 1");
                }
                if let Some(h) = hidden
                    && h.contains(&0)
                {
                    bail!("`selector.hidden` has a zero width");
                }
            }
            SelectorConfig::Cascade(c) => {
                c.validate().context("`selector`")?;
                if matches!(self.trainer, SelectorTrainerConfig::Hybrid(_)) {
                    bail!("`trainer`: a cascade is trained by `cem` or `reinforce`, not `hybrid`");
                }
            }
            SelectorConfig::Budget(c) => {
                c.validate().context("`selector`")?;
                if !matches!(self.trainer, SelectorTrainerConfig::Cem(_)) {
                    bail!("`trainer`: a budget-conditioned selector is trained by `cem`");
                }
            }
        }
        Ok(())
    }

    /// The output folder.
    pub fn out_dir(&self) -> PathBuf {
        self.out_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(&self.name))
    }
}
