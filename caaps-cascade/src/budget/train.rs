//! Training the budget selector: [`train_budget`], CEM on the
//! [`BudgetObjective`](super::BudgetObjective) of a [`BudgetTask`], run by
//! core's executor (through the crate's one executor helper, in the
//! cascade's `file.rs`).

use std::path::Path;

use caaps_cem::{Cem, CemConfig};
use caaps_core::{BlackBox, RayonEvaluator, SelectorTask};

use super::file::TrainedBudget;
use super::task::BudgetTask;
use crate::cascade::executor;
use crate::config::BudgetConfig;
use crate::error::Result;

/// Trains the budget selector of `cfg` on `task` with CEM (`cem`), run by
/// core's [`caaps_core::Executor`] with run seed `seed`; `checkpoint` and
/// `metrics` as in [`crate::train_cascade`].
pub fn train_budget(
    cfg: &BudgetConfig,
    task: &SelectorTask,
    cem: &CemConfig,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedBudget> {
    let bt = BudgetTask::new(cfg, task)?;
    let objective = bt.objective();
    let evaluator = RayonEvaluator::global();
    let bb = BlackBox::new(&objective, &evaluator);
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
