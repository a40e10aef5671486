//! The trained budget selector and its file: [`TrainedBudget`] (the
//! selector, the configuration it was trained with, the last metrics),
//! writing it as one core model file ([`TrainedBudget::save`]) and reading
//! it back ([`load_budget`]).

use std::path::Path;

use caaps_core::Metrics;
use caaps_core::model::{ModelKind, ModelMeta, load_mlp, save_mlp};

use super::selector::BudgetSelector;
use crate::config::BudgetConfig;
use crate::error::{CascadeError, Result};

/// A trained budget selector.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 2, None)?;
/// # use caaps_cascade::{BudgetConfig, train_budget};
/// # use caaps_cem::CemConfig;
/// # let cfg = BudgetConfig { budget_min: 0.2, budget_max: 0.8, hidden: Some(vec![4]), count_selector: false, curve_points: 4, ..Default::default() };
/// # let trained = train_budget(&cfg, &task, &CemConfig::default().samples(8).elites(2).epochs(2), 1, None, None)?;
/// // `task`, `cfg`: the sign task and budget range [0.2, 0.8] of `train_budget`'s
/// // example; `trained`: a budget selector trained on them (with a tiny CEM budget)
/// assert_eq!((trained.iters, trained.cfg.budget_max), (2, 0.8));
/// assert!(trained.last_metrics.get("best").is_some()); // CEM's last epoch
/// let s = trained.at(0.3)?; // the selector at one budget of its range
/// assert_eq!(s.budget(), 0.3);
/// assert!(trained.at(0.9).is_err()); // outside [0.2, 0.8]
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct TrainedBudget {
    /// The selector (at the middle of its range; set the budget to use it).
    pub selector: BudgetSelector,
    /// The configuration it was trained with.
    pub cfg: BudgetConfig,
    /// Metrics of the last CEM epoch.
    pub last_metrics: Metrics,
    /// Epochs done.
    pub iters: usize,
}

impl TrainedBudget {
    /// The selector at budget `b` (see the type's example).
    ///
    /// # Errors
    ///
    /// [`CascadeError::BudgetOutsideRange`] for a budget outside the
    /// trained range.
    pub fn at(&self, b: f64) -> Result<BudgetSelector> {
        self.selector.clone().with_budget(b)
    }

    /// Writes the selector as a core model file ([`ModelKind::Selector`],
    /// the network of input `obs_dim + 1`), with `meta` plus, in `extra`:
    /// `variant = "budget"`, `budget_min`, `budget_max`, `count_selector`,
    /// `min_dwell`, `gap_penalty`, `tolerance`, and the two parts that are
    /// not weights of the network: `price` (JSON `[theta_a, theta_c]`) and
    /// `flops_frac` (JSON list of `f_k`).
    ///
    /// # Errors
    ///
    /// [`CascadeError::Core`] when the file cannot be written.
    ///
    /// # Examples
    ///
    /// See [`load_budget`].
    pub fn save(&self, path: &Path, meta: &ModelMeta) -> Result<()> {
        let mut m = meta.clone();
        let c = &self.cfg;
        for (k, v) in [
            ("variant", "budget".to_string()),
            ("budget_min", c.budget_min.to_string()),
            ("budget_max", c.budget_max.to_string()),
            ("count_selector", c.count_selector.to_string()),
            ("min_dwell", c.min_dwell.to_string()),
            ("gap_penalty", c.gap_penalty.to_string()),
            ("tolerance", c.tolerance.to_string()),
            ("pacing_gain", c.pacing_gain.to_string()),
            ("pacing_horizon", c.pacing_horizon.to_string()),
            ("selector_frac", self.selector.selector_frac.to_string()),
            (
                "price",
                serde_json::to_string(&self.selector.price_params()).unwrap_or_default(),
            ),
            (
                "flops_frac",
                serde_json::to_string(self.selector.flops_frac()).unwrap_or_default(),
            ),
        ] {
            m.extra.insert(k.into(), v);
        }
        save_mlp(path, self.selector.net(), ModelKind::Selector, &m)?;
        Ok(())
    }
}

/// Reads a budget selector written by [`TrainedBudget::save`].
///
/// # Errors
///
/// [`CascadeError::Core`] for a file that is missing or cannot be read;
/// [`CascadeError::Model`] for a file that is not a budget selector
/// (another kind of model, missing or unreadable metadata, a network that
/// does not fit its FLOPs fractions); the rejections of
/// [`BudgetConfig::validate`] for the configuration it records.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 2, None)?;
/// # use caaps_cascade::{BudgetConfig, train_budget};
/// # use caaps_cem::CemConfig;
/// # let cfg = BudgetConfig { budget_min: 0.2, budget_max: 0.8, hidden: Some(vec![4]), count_selector: false, curve_points: 4, ..Default::default() };
/// # let trained = train_budget(&cfg, &task, &CemConfig::default().samples(8).elites(2).epochs(2), 1, None, None)?;
/// // `task`, `cfg`: the sign task and budget range [0.2, 0.8] of `train_budget`'s
/// // example; `trained`: a budget selector trained on them (with a tiny CEM budget)
/// use caaps_cascade::{CascadeError, load_budget};
/// use caaps_core::model::ModelMeta;
///
/// let dir = tempfile::tempdir()?;
/// let file = dir.path().join("budget.safetensors");
/// trained.save(&file, &ModelMeta::default())?;
/// let back = load_budget(&file)?;
/// assert_eq!(back.selector, trained.selector); // weights, price and pacing
/// assert_eq!((back.cfg.budget_min, back.cfg.budget_max), (0.2, 0.8));
///
/// // A plain selector file is not a budget selector.
/// let plain = dir.path().join("plain.safetensors");
/// caaps_core::model::save_selector(&plain, &task.factory.template, &ModelMeta::default())?;
/// assert!(matches!(load_budget(&plain), Err(CascadeError::Model { .. })));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn load_budget(path: &Path) -> Result<TrainedBudget> {
    let bad = |reason: String| CascadeError::Model {
        path: path.display().to_string(),
        reason,
    };
    let (net, kind, meta) = load_mlp(path)?;
    let get = |key: &str| {
        meta.extra
            .get(key)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{key}` missing (not a budget selector?)")))
    };
    if kind != ModelKind::Selector || get("variant")? != "budget" {
        return Err(bad("not a budget selector file".into()));
    }
    let num = |key: &str| -> Result<f64> {
        get(key)?
            .parse::<f64>()
            .map_err(|e| bad(format!("{key}: {e}")))
    };
    // Keys that files written before pacing existed lack: there the price
    // was fixed per budget (pacing off) and nothing was charged for pacing.
    let num_or = |key: &str, old: f64| -> Result<f64> {
        if meta.extra.contains_key(key) {
            num(key)
        } else {
            Ok(old)
        }
    };
    let cfg = BudgetConfig {
        budget_min: num("budget_min")?,
        budget_max: num("budget_max")?,
        hidden: Some(net.hidden().to_vec()),
        gap_penalty: num("gap_penalty")?,
        tolerance: num("tolerance")?,
        count_selector: get("count_selector")? == "true",
        min_dwell: num("min_dwell")? as usize,
        pacing_gain: num_or("pacing_gain", 0.0)?,
        pacing_horizon: num_or("pacing_horizon", 1.0)?,
        ..BudgetConfig::default()
    };
    cfg.validate()?;
    let price: [f64; 2] =
        serde_json::from_str(&get("price")?).map_err(|e| bad(format!("price: {e}")))?;
    let frac: Vec<f64> =
        serde_json::from_str(&get("flops_frac")?).map_err(|e| bad(format!("flops_frac: {e}")))?;
    let selector = BudgetSelector::from_parts(net, frac, price, cfg.budget_min, cfg.budget_max)?;
    // the selector's FLOPs over the largest candidate's (0 unless charged)
    let sel_frac = num_or("selector_frac", 0.0)?;
    let selector = selector.with_pacing(cfg.pacing_gain, cfg.pacing_horizon, sel_frac)?;
    Ok(TrainedBudget {
        selector,
        cfg,
        last_metrics: Metrics::new(),
        iters: 0,
    })
}
