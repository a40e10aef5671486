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
                return Err(CascadeError::BudgetTooLarge {
                    field,
                    value: v,
                    max: top,
                });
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
    pub fn min_dwell(&self) -> usize {
        self.cfg.min_dwell.max(self.task.factory.min_dwell)
    }

    /// The rollout spec of training and evaluation: the task's with `w = 0`
    /// (the budget replaces the cost weight).
    pub fn spec(&self) -> RolloutSpec {
        RolloutSpec {
            w: 0.0,
            ..self.task.spec
        }
    }

    /// The selector with parameters `params` at budget `budget`.
    pub fn selector(&self, params: &[f64], budget: f64) -> Result<BudgetSelector> {
        let mut s = self.template.clone();
        s.set_params_flat(params)?;
        s.set_budget(budget)?;
        Ok(s)
    }

    /// The meta-policy of `selector` over the task's candidates.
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
    /// of `policy_flops` and `selector_flops` per step.
    pub fn realised(&self, policy_flops: f64, selector_flops: f64) -> f64 {
        let s = if self.cfg.count_selector {
            selector_flops
        } else {
            0.0
        };
        (policy_flops + s) / self.max_flops as f64
    }

    /// The black-box objective of the [module docs](crate::budget) (argmax
    /// choice).
    pub fn objective(&self) -> BudgetObjective {
        BudgetObjective { task: self.clone() }
    }
}

/// The training fitness of the budget selector
/// ([module docs](crate::budget)): return minus the penalised relative
/// budget gap, over budgets stratified across the range.
#[derive(Clone)]
pub struct BudgetObjective {
    task: BudgetTask,
}

impl BudgetObjective {
    /// The budget of episode `j` of an evaluation seeded `seed`.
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
