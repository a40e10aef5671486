//! The budget curve: realised cost and return against the requested
//! budget ([`BudgetPoint`], [`BudgetCurve`], [`evaluate_budget_curve`]),
//! and the trained selector as an agent at one budget for callers that
//! evaluate it themselves ([`budget_agent`], [`evaluate_at_budget`]).

use std::sync::Arc;

use caaps_core::{
    Agent, EnvMaker, MetaPolicy, PolicySet, RolloutSpec, SelectMode, Selector, SelectorTask,
    Summary, evaluate,
};
use serde::{Deserialize, Serialize};

use super::file::TrainedBudget;
use super::selector::BudgetSelector;
use super::task::BudgetTask;
use crate::error::Result;

/// One point of the budget curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetPoint {
    /// The requested budget (fraction of the largest candidate's FLOPs).
    pub budget: f64,
    /// The realised cost, same unit (selector included with
    /// `count_selector`).
    pub realised: f64,
    /// `(realised - budget) / budget`.
    pub relative_gap: f64,
    /// Task return over the evaluation episodes.
    pub task_return: Summary,
    /// Policy FLOPs per step.
    pub policy_flops_per_step: f64,
    /// Selector FLOPs per step.
    pub selector_flops_per_step: f64,
    /// Fraction of steps each candidate acted.
    pub usage: Vec<f64>,
    /// Switches per step.
    pub switches_per_step: f64,
}

/// Realised cost and return against the requested budget.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BudgetCurve {
    /// The points, in the order of the requested budgets.
    pub points: Vec<BudgetPoint>,
}

impl BudgetCurve {
    /// Largest `|realised - budget| / budget` over the points.
    pub fn max_relative_gap(&self) -> f64 {
        self.points
            .iter()
            .map(|p| p.relative_gap.abs())
            .fold(0.0, f64::max)
    }

    /// Largest drop of the mean return from one point to a later one
    /// (0 when the return never decreases as the budget grows; points
    /// sorted by budget).
    pub fn max_return_drop(&self) -> f64 {
        let mut pts: Vec<&BudgetPoint> = self.points.iter().collect();
        pts.sort_by(|a, b| a.budget.total_cmp(&b.budget));
        let mut best = f64::NEG_INFINITY;
        let mut drop = 0.0f64;
        for p in pts {
            best = best.max(p.task_return.mean);
            drop = drop.max(best - p.task_return.mean);
        }
        drop
    }

    /// A markdown table of the curve.
    pub fn to_markdown(&self, names: &[String]) -> String {
        let mut s = String::from(
            "| budget | realised | gap | return (mean ± 95% CI) | policy FLOPs/step | selector FLOPs/step | usage |\n|---|---|---|---|---|---|---|\n",
        );
        for p in &self.points {
            let usage = p
                .usage
                .iter()
                .enumerate()
                .map(|(i, u)| {
                    format!(
                        "{} {:.0}%",
                        names.get(i).map_or("?", |n| n.as_str()),
                        100.0 * u
                    )
                })
                .collect::<Vec<_>>()
                .join(", ");
            s.push_str(&format!(
                "| {:.3} | {:.3} | {:+.1}% | {:.1} ± {:.1} | {:.0} | {:.0} | {} |\n",
                p.budget,
                p.realised,
                100.0 * p.relative_gap,
                p.task_return.mean,
                p.task_return.ci95,
                p.policy_flops_per_step,
                p.selector_flops_per_step,
                usage
            ));
        }
        s
    }
}

/// Evaluates `trained` on `task` at every budget of `budgets` (argmax
/// choice, one episode per seed, the same seeds at every budget) with
/// core's [`evaluate`]. Budgets outside the trained range are an error.
pub fn evaluate_budget_curve(
    trained: &TrainedBudget,
    task: &SelectorTask,
    budgets: &[f64],
    seeds: &[u64],
) -> Result<BudgetCurve> {
    let bt = BudgetTask::new(&trained.cfg, task)?;
    if trained.selector.net().obs_dim() != bt.template.net().obs_dim()
        || trained.selector.num_candidates() != bt.template.num_candidates()
    {
        return Err(caaps_core::CoreError::Dimension {
            what: "budget selector input (observation + budget)".into(),
            expected: bt.template.net().obs_dim(),
            got: trained.selector.net().obs_dim(),
        }
        .into());
    }
    let spec = bt.spec();
    let mut points = Vec::with_capacity(budgets.len());
    for &b in budgets {
        let sel = trained.at(b)?;
        let rep = evaluate(
            &task.maker,
            || Ok(Box::new(bt.meta_policy(sel.clone(), SelectMode::Argmax)) as Box<dyn Agent>),
            seeds,
            &spec,
        )?;
        let realised = bt.realised(rep.policy_flops_per_step, rep.selector_flops_per_step);
        points.push(BudgetPoint {
            budget: b,
            realised,
            relative_gap: (realised - b) / b,
            task_return: rep.task_return,
            policy_flops_per_step: rep.policy_flops_per_step,
            selector_flops_per_step: rep.selector_flops_per_step,
            usage: rep.usage.clone(),
            switches_per_step: rep.switches_per_step,
        });
    }
    Ok(BudgetCurve { points })
}

/// The meta-policy of a trained budget selector at budget `b` over `set`
/// (for callers that evaluate it themselves).
pub fn budget_agent(
    trained: &TrainedBudget,
    set: Arc<PolicySet>,
    costs: Arc<[f64]>,
    b: f64,
) -> Result<MetaPolicy<BudgetSelector>> {
    Ok(
        MetaPolicy::new(trained.at(b)?, set, costs, SelectMode::Argmax)
            .with_min_dwell(trained.cfg.min_dwell),
    )
}

/// Evaluates at one budget with a caller's maker and spec (a thin wrapper
/// of core's [`evaluate`]).
pub fn evaluate_at_budget(
    trained: &TrainedBudget,
    maker: &EnvMaker,
    set: Arc<PolicySet>,
    costs: Arc<[f64]>,
    b: f64,
    seeds: &[u64],
    spec: &RolloutSpec,
) -> Result<caaps_core::EvalReport> {
    let agent = budget_agent(trained, set, costs, b)?;
    Ok(evaluate(
        maker,
        || Ok(Box::new(agent.clone()) as Box<dyn Agent>),
        seeds,
        spec,
    )?)
}
