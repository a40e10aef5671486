//! Training the budget selector: [`train_budget`], CEM on the
//! [`BudgetObjective`](super::BudgetObjective) of a [`BudgetTask`], run by
//! core's executor (through the crate's one executor helper, in the
//! cascade's `file.rs`).

use std::path::Path;

use caaps_cem::{Cem, CemConfig};
use caaps_core::{BlackBox, Evaluator, RayonEvaluator, SelectorTask};

use super::file::TrainedBudget;
use super::task::BudgetTask;
use crate::cascade::executor;
use crate::config::BudgetConfig;
use crate::error::Result;

/// Trains the budget selector of `cfg` on `task` with CEM (`cem`), run by
/// core's [`caaps_core::Executor`] with run seed `seed`; `checkpoint` and
/// `metrics` as in [`crate::train_cascade`].
///
/// # Errors
///
/// Those of [`BudgetTask::new`] (the configuration's rejections, each
/// naming its field, and a `budget_max` the candidates cannot realise),
/// [`crate::CascadeError::Cem`] for a CEM configuration caaps-cem refuses,
/// and the run's (an episode that fails, a checkpoint of another
/// configuration or seed, a stop request, a file that cannot be written).
///
/// # Examples
///
/// On the sign task of [`crate::train_cascade`]'s example (a cheap
/// candidate of 2 FLOPs, a dear one of 32), any budget between the two
/// can be realised by mixing them; one selector serves the whole range:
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
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 8, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{BudgetConfig, evaluate_budget_curve, train_budget};
/// use caaps_cem::CemConfig;
///
/// let cfg = BudgetConfig {
///     budget_min: 0.2, // fractions of the dear candidate's FLOPs per step
///     budget_max: 0.8,
///     hidden: Some(vec![4]),
///     count_selector: false,
///     curve_points: 4,
///     ..Default::default()
/// };
/// let cem = CemConfig::default().samples(60).elites(10).epochs(40).init_var(1.0);
/// let trained = train_budget(&cfg, &task, &cem, 1, None, None)?;
/// assert_eq!(trained.iters, 40);
///
/// let seeds: Vec<u64> = (0..40).collect();
/// let curve = evaluate_budget_curve(&trained, &task, &cfg.curve_budgets(), &seeds)?;
/// // the realised cost is within 5% of every requested budget, and grows with it
/// assert!(curve.max_relative_gap() < 0.05, "{}", curve.max_relative_gap());
/// assert!(curve.points.windows(2).all(|w| w[1].realised > w[0].realised));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn train_budget(
    cfg: &BudgetConfig,
    task: &SelectorTask,
    cem: &CemConfig,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedBudget> {
    train_budget_on(
        &RayonEvaluator::global(),
        cfg,
        task,
        cem,
        seed,
        checkpoint,
        metrics,
    )
}

/// [`train_budget`] with CEM's populations scored by `evaluator` (a
/// distributed one, caaps-mpi's, gives the same selector to the bit).
///
/// # Errors
///
/// As [`train_budget`].
pub fn train_budget_on(
    evaluator: &dyn Evaluator,
    cfg: &BudgetConfig,
    task: &SelectorTask,
    cem: &CemConfig,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedBudget> {
    let bt = BudgetTask::new(cfg, task)?;
    let objective = bt.objective();
    let bb = BlackBox::new(&objective, evaluator);
    let out = executor(Cem::new(cem.clone())?, seed, checkpoint, metrics).run(&bb)?;
    let mut selector = bt.template.clone();
    selector.set_params_flat(out.trainer.solution(&out.state))?;
    Ok(TrainedBudget {
        selector,
        cfg: cfg.clone(),
        last_metrics: out.last_metrics,
        iters: out.iters,
    })
}
