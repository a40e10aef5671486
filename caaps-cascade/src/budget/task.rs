//! The budget selector's training problem: [`BudgetTask`] (the selector's
//! shape over a task's candidates, the rollout spec with `w = 0`, the
//! meta-policy and the realised cost) and the CEM fitness
//! [`BudgetObjective`] (return minus the penalised budget gap, over budgets
//! stratified across the range; the formula is in the
//! [module docs](crate::budget)).

use caaps_core::rng::derive_seed;
use caaps_core::{
    MetaPolicy, Objective, RolloutSpec, SelectMode, Selector, SelectorTask, run_episode,
};
use rand::RngExt;

use super::selector::BudgetSelector;
use crate::config::BudgetConfig;
use crate::error::{CascadeError, Result};

use caaps_core::streams::{BUDGET_DRAW as STREAM_BUDGET, BUDGET_ROLLOUT as STREAM_ROLLOUT};

/// The budget selector's training problem: the task, the configuration
/// and the selector's shape.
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
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{BudgetConfig, BudgetTask, CascadeError};
/// use caaps_core::SelectMode;
///
/// let cfg = BudgetConfig {
///     budget_min: 0.2,
///     budget_max: 0.8,
///     hidden: Some(vec![4]),
///     count_selector: false,
///     ..Default::default()
/// };
/// let bt = BudgetTask::new(&cfg, &task)?;
/// assert_eq!(bt.max_flops, 32); // the budget's unit: the dear candidate
/// assert_eq!(bt.spec().w, 0.0); // the budget replaces the cost weight
/// // realised cost of 2 + 16 policy FLOPs per step (selector not counted here)
/// assert_eq!(bt.realised(18.0, 100.0), 18.0 / 32.0);
/// let sel = bt.selector(&vec![0.0; bt.template.num_params()], 0.5)?;
/// assert_eq!(sel.budget(), 0.5);
/// let _meta_policy = bt.meta_policy(sel, SelectMode::Argmax); // an `Agent`
///
/// // A budget above what the dear candidate costs cannot be realised.
/// let too_much = BudgetConfig { budget_max: 1.5, ..cfg };
/// assert!(matches!(
///     BudgetTask::new(&too_much, &task),
///     Err(CascadeError::Config(c)) if c.field == "budget_max"
/// ));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone)]
pub struct BudgetTask {
    /// The selector task (environment, candidates, costs, rollouts,
    /// gamma, switching penalty, dwell).
    pub task: SelectorTask,
    /// The configuration, validated.
    pub cfg: BudgetConfig,
    /// The selector's shape (weights replaced by the parameters).
    pub template: BudgetSelector,
    /// FLOPs of the largest candidate (the budget's unit).
    pub max_flops: u64,
}

impl BudgetTask {
    /// The budget task of `cfg` over `task`. Checks that `budget_max` can
    /// be realised (at most the largest candidate plus the selector).
    ///
    /// # Errors
    ///
    /// Those of [`BudgetConfig::validate`];
    /// [`CascadeError::Config`] for a `budget_min` or `budget_max`
    /// above `1` plus the selector's FLOPs fraction (with
    /// `count_selector`); those of [`BudgetSelector::with_pacing`] (see the
    /// type's example).
    pub fn new(cfg: &BudgetConfig, task: &SelectorTask) -> Result<Self> {
        cfg.validate()?;
        let set = &task.factory.set;
        let k = set.len();
        let hidden = cfg.hidden.clone().unwrap_or_else(|| vec![4 * k]);
        let max_flops = set.flops().into_iter().max().unwrap_or(1).max(1);
        let frac = set
            .flops()
            .iter()
            .map(|f| *f as f64 / max_flops as f64)
            .collect();
        let template = BudgetSelector::new(
            set.obs_dim(),
            &hidden,
            frac,
            cfg.budget_min,
            cfg.budget_max,
            task.factory.template.net().norm.as_ref(),
        );
        let sel = if cfg.count_selector {
            template.flops() as f64 / max_flops as f64
        } else {
            0.0
        };
        let template = template.with_pacing(cfg.pacing_gain, cfg.pacing_horizon, sel)?;
        let top = 1.0 + sel;
        for (field, v) in [
            ("budget_min", cfg.budget_min),
            ("budget_max", cfg.budget_max),
        ] {
            if v > top {
                return Err(CascadeError::Config(caaps_core::ConfigError::other(
                    field,
                    format!("{v} is above the largest achievable budget {top}"),
                )));
            }
        }
        Ok(BudgetTask {
            task: task.clone(),
            cfg: cfg.clone(),
            template,
            max_flops,
        })
    }

    /// The dwell: the larger of the config's and the task's.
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
    /// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
    /// // `task`: the sign task of `train_cascade`'s example: the cheap stage
    /// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
    /// use caaps_cascade::{BudgetConfig, BudgetTask};
    ///
    /// let cfg = BudgetConfig { min_dwell: 3, count_selector: false, ..Default::default() };
    /// assert_eq!(BudgetTask::new(&cfg, &task)?.min_dwell(), 3);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn min_dwell(&self) -> usize {
        self.cfg.min_dwell.max(self.task.factory.min_dwell)
    }

    /// The rollout spec of training and evaluation: the task's with `w = 0`
    /// (the budget replaces the cost weight; see the type's example).
    pub fn spec(&self) -> RolloutSpec {
        RolloutSpec {
            w: 0.0,
            ..self.task.spec
        }
    }

    /// The selector with parameters `params` at budget `budget` (see the
    /// type's example).
    ///
    /// # Errors
    ///
    /// Those of [`BudgetSelector::set_params_flat`] and
    /// [`BudgetSelector::set_budget`].
    pub fn selector(&self, params: &[f64], budget: f64) -> Result<BudgetSelector> {
        let mut s = self.template.clone();
        s.set_params_flat(params)?;
        s.set_budget(budget)?;
        Ok(s)
    }

    /// The meta-policy of `selector` over the task's candidates, with the
    /// dwell of [`BudgetTask::min_dwell`] (see the type's example).
    pub fn meta_policy(
        &self,
        selector: BudgetSelector,
        mode: SelectMode,
    ) -> MetaPolicy<BudgetSelector> {
        MetaPolicy::new(
            selector,
            self.task.factory.set.clone(),
            self.task.factory.costs.clone(),
            mode,
        )
        .with_min_dwell(self.min_dwell())
    }

    /// Realised cost (fraction of the largest candidate's FLOPs per step)
    /// of `policy_flops` and `selector_flops` per step; the selector's only
    /// with `count_selector` (see the type's example).
    pub fn realised(&self, policy_flops: f64, selector_flops: f64) -> f64 {
        let s = if self.cfg.count_selector {
            selector_flops
        } else {
            0.0
        };
        (policy_flops + s) / self.max_flops as f64
    }

    /// The black-box objective of the [module docs](crate::budget) (argmax
    /// choice; see [`BudgetObjective`]'s example).
    pub fn objective(&self) -> BudgetObjective {
        BudgetObjective { task: self.clone() }
    }
}

/// The training fitness of the budget selector
/// ([module docs](crate::budget)): return minus the penalised relative
/// budget gap, over budgets stratified across the range.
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
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{BudgetConfig, BudgetTask};
/// use caaps_core::Objective;
///
/// let cfg = BudgetConfig {
///     budget_min: 0.2,
///     budget_max: 0.8,
///     hidden: Some(vec![4]),
///     count_selector: false,
///     ..Default::default()
/// };
/// let objective = BudgetTask::new(&cfg, &task)?.objective();
/// // episode j of an evaluation runs in the j-th quarter of the range (4 rollouts)
/// for j in 0..4 {
///     let b = objective.budget_of(3, j);
///     let low = 0.2 + 0.6 * j as f64 / 4.0;
///     assert!(b >= low && b < low + 0.15, "{b}");
/// }
/// // Zero weights, price 1: always the cheap candidate, a realised cost of
/// // 1/16, far below every budget: the gap penalty dominates the return.
/// let f = objective.fitness(&vec![0.0; objective.dim()], 3)?;
/// assert!(f < -50.0, "{f}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone)]
pub struct BudgetObjective {
    task: BudgetTask,
}

impl BudgetObjective {
    /// The budget of episode `j` of an evaluation seeded `seed`:
    /// `b_min + (b_max - b_min) (j + u) / rollouts`, `u ~ U(0, 1)` from the
    /// seed (see the type's example).
    pub fn budget_of(&self, seed: u64, j: usize) -> f64 {
        let c = &self.task.cfg;
        let r = self.task.task.rollouts as f64;
        let u: f64 = caaps_core::rng::rng(derive_seed(seed, STREAM_BUDGET, j as u64)).random();
        c.budget_min + (c.budget_max - c.budget_min) * (j as f64 + u) / r
    }
}

impl Objective for BudgetObjective {
    fn dim(&self) -> usize {
        self.task.template.num_params()
    }
    fn fitness(&self, params: &[f64], seed: u64) -> caaps_core::Result<f64> {
        let t = &self.task;
        let spec = t.spec();
        let mut env = (t.task.maker)()?;
        let mut total = 0.0;
        for j in 0..t.task.rollouts {
            let b = self.budget_of(seed, j);
            let mut agent = t.meta_policy(t.selector(params, b)?, SelectMode::Argmax);
            let s = derive_seed(seed, STREAM_ROLLOUT, j as u64);
            let st = run_episode(env.as_mut(), &mut agent, s, &spec, None)?;
            let len = st.length.max(1) as f64;
            let c = t.realised(st.policy_flops / len, st.selector_flops / len);
            let gap = ((c - b).abs() / b - t.cfg.tolerance).max(0.0);
            let horizon = if spec.gamma < 1.0 {
                (1.0 - spec.gamma.powi(st.length as i32)) / (1.0 - spec.gamma)
            } else {
                len
            };
            total += st.augmented_return - t.cfg.gap_penalty * horizon * gap;
        }
        Ok(total / t.task.rollouts as f64)
    }
}
