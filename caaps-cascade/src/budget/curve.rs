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
/// use caaps_cascade::evaluate_budget_curve;
///
/// let curve = evaluate_budget_curve(&trained, &task, &[0.25, 0.5], &[1, 2, 3])?;
/// let p = &curve.points[1];
/// assert_eq!(p.budget, 0.5);
/// assert!((p.relative_gap - (p.realised - 0.5) / 0.5).abs() < 1e-12);
/// // the realised cost is the policies' FLOPs per step over the dear candidate's
/// assert!((p.realised - p.policy_flops_per_step / 32.0).abs() < 1e-12); // (count_selector off)
/// assert!((p.usage.iter().sum::<f64>() - 1.0).abs() < 1e-12);
/// assert_eq!(p.task_return.n, 3); // one episode per seed
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
///
/// # Examples
///
/// ```
/// use caaps_cascade::{BudgetCurve, BudgetPoint};
/// use caaps_core::Summary;
///
/// let point = |budget: f64, realised: f64, ret: f64| BudgetPoint {
///     budget,
///     realised,
///     relative_gap: (realised - budget) / budget,
///     task_return: Summary::of(&[ret, ret]), // two episodes
///     policy_flops_per_step: 32.0 * realised,
///     selector_flops_per_step: 0.0,
///     usage: vec![1.0 - realised, realised],
///     switches_per_step: 0.0,
/// };
/// let curve = BudgetCurve {
///     points: vec![point(0.2, 0.21, 10.0), point(0.5, 0.45, 16.0), point(0.8, 0.8, 15.0)],
/// };
/// assert!((curve.max_relative_gap() - 0.1).abs() < 1e-12); // 0.45 for 0.5
/// assert_eq!(curve.max_return_drop(), 1.0); // from 16 at 0.5 to 15 at 0.8
/// let table = curve.to_markdown(&["cheap".into(), "dear".into()]);
/// assert!(
///     table.contains("| 0.500 | 0.450 | -10.0% | 16.0 ± 0.0 | 14 | 0 | cheap 55%, dear 45% |"),
///     "{table}"
/// );
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BudgetCurve {
    /// The points, in the order of the requested budgets.
    pub points: Vec<BudgetPoint>,
}

impl BudgetCurve {
    /// Largest `|realised - budget| / budget` over the points (see the
    /// type's example).
    pub fn max_relative_gap(&self) -> f64 {
        self.points
            .iter()
            .map(|p| p.relative_gap.abs())
            .fold(0.0, f64::max)
    }

    /// Largest drop of the mean return from one point to a later one
    /// (0 when the return never decreases as the budget grows; points
    /// sorted by budget; see the type's example).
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

    /// A markdown table of the curve, one row per point, with the usage of
    /// the candidates named `names` (see the type's example).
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
///
/// # Errors
///
/// Those of [`BudgetTask::new`] for `trained.cfg` on `task`;
/// [`crate::CascadeError::Core`] with [`caaps_core::CoreError::Dimension`]
/// for a selector whose shape does not fit `task`;
/// [`crate::CascadeError::BudgetOutsideRange`] for a budget outside the
/// trained range; and core's evaluation errors.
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
/// use caaps_cascade::{CascadeError, evaluate_budget_curve};
///
/// let budgets = cfg.curve_budgets(); // 4 points over [0.2, 0.8]
/// let curve = evaluate_budget_curve(&trained, &task, &budgets, &[1, 2])?;
/// assert_eq!(curve.points.len(), 4);
/// // the same seeds at every budget, in order
/// assert!(curve.points.iter().zip(&budgets).all(|(p, b)| p.budget == *b && p.task_return.n == 2));
///
/// let err = evaluate_budget_curve(&trained, &task, &[0.9], &[1]).unwrap_err();
/// assert!(matches!(err, CascadeError::BudgetOutsideRange { .. }));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
///
/// # Errors
///
/// [`crate::CascadeError::BudgetOutsideRange`] for a budget outside the
/// trained range.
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
/// use caaps_cascade::budget_agent;
/// use caaps_core::{Agent, run_episode};
///
/// let mut agent = budget_agent(&trained, set.clone(), task.factory.costs.clone(), 0.5)?;
/// assert_eq!(agent.num_candidates(), 2);
/// let mut env = (task.maker)()?;
/// let ep = run_episode(env.as_mut(), &mut agent, 7, &task.spec, None)?;
/// assert_eq!((ep.length, ep.usage.iter().sum::<u64>()), (20, 20));
/// assert!(budget_agent(&trained, set, task.factory.costs.clone(), 0.1).is_err());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
///
/// # Errors
///
/// Those of [`budget_agent`], and core's evaluation errors (a spec it
/// refuses, an environment that fails).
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
/// use caaps_cascade::{evaluate_at_budget, evaluate_budget_curve};
///
/// let costs = task.factory.costs.clone();
/// let seeds = [1, 2, 3];
/// let spec = RolloutSpec { w: 0.0, ..task.spec };
/// let report = evaluate_at_budget(&trained, &task.maker, set, costs, 0.5, &seeds, &spec)?;
/// // the point of the curve at that budget, measured the same way
/// let curve = evaluate_budget_curve(&trained, &task, &[0.5], &seeds)?;
/// assert_eq!(report.task_return, curve.points[0].task_return);
/// assert_eq!(report.policy_flops_per_step, curve.points[0].policy_flops_per_step);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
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
