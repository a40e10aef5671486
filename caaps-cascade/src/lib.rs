//! # caaps-cascade
//!
//! Two selector variants from the thesis' future-work list
//! (`docs/THESIS.md#future-work`), each an
//! [`caaps_core::Agent`] built on core's traits, so core's rollouts,
//! evaluation, reports and model files work for them unchanged:
//!
//! | variant | config (`kind`) | agent | trainers |
//! |---|---|---|---|
//! | cascade (item 7) | [`CascadeConfig`] (`"cascade"`) | [`Cascade`] | CEM or REINFORCE ([`CascadeTrainer`]) |
//! | budget-conditioned (item 8) | [`BudgetConfig`] (`"budget"`) | `MetaPolicy<`[`BudgetSelector`]`>` | CEM |
//!
//! - **Cascade** ([`cascade`]): candidates run cheapest first; after each
//!   stage a small gate on the observation and the stage's action decides
//!   to act or to escalate. A step is charged for every stage and gate it
//!   ran (the module docs give the formulas of
//!   [`caaps_core::Decision`]'s fields). The gates are trained by CEM as a
//!   black box ([`CascadeFactory`] is an [`caaps_core::AgentFactory`]
//!   for [`caaps_core::RolloutObjective::new`]) or by REINFORCE with
//!   Bernoulli stop/continue gates ([`CascadeReinforce`], Guan et al.
//!   2018), both core [`caaps_core::Trainer`]s run by core's
//!   [`caaps_core::Executor`]; [`train_cascade`] is the entry point.
//! - **Budget-conditioned selector** ([`budget`]): the requested budget
//!   (a fraction of the largest candidate's FLOPs per step) is an input;
//!   one selector trained over a range serves every budget in it. Trained
//!   by CEM on return minus a penalty on the relative gap between realised
//!   and requested cost ([`BudgetObjective`]), with the price of compute
//!   paced within the episode (an integral feedback on the overspend, so
//!   the realised cost settles on the request); [`train_budget`] and
//!   [`evaluate_budget_curve`] are the entry points.
//! - **Switching control**: core's `RolloutSpec::switch_penalty` and the
//!   dwell (`min_dwell`) apply to both variants (`tests/switching.rs`).
//!
//! Configs are serde tables with [`Default`] and `deny_unknown_fields`,
//! checked once with one [`CascadeError`] variant per bad value
//! ([`CascadeError::field`] names it). Results depend on the seed only,
//! never on the number of threads.
//!
//! ```
//! use std::sync::Arc;
//! use caaps_cascade::{CascadeConfig, CascadeTrainer, train_cascade};
//! use caaps_cem::CemConfig;
//! use caaps_core::{Activation, CostModel, Head, Mlp, PolicySet, RolloutSpec, SelectorTask};
//!
//! // Two random Pendulum candidates: linear and [16].
//! let mut r = caaps_core::rng::rng(0);
//! let mut small = Mlp::new(3, &[], 1, Activation::Tanh, Head::Gaussian);
//! let mut large = Mlp::new(3, &[16], 1, Activation::Tanh, Head::Gaussian);
//! small.init_normal(&mut r);
//! large.init_normal(&mut r);
//! let set = Arc::new(PolicySet::new(vec![("linear".into(), small), ("[16]".into(), large)])?);
//! let spec = RolloutSpec { w: 1.0, max_steps: Some(50), ..Default::default() };
//! let reg = caaps_envs::registry();
//! let task = SelectorTask::new(&reg, "Pendulum-v1", set, &CostModel::Linear, spec, 1, None)?;
//!
//! let cfg = CascadeConfig::default(); // every candidate, cheapest first; gates [8]
//! let trainer = CascadeTrainer::Cem(CemConfig::default().samples(8).elites(2).epochs(2));
//! let trained = train_cascade(&cfg, &task, &trainer, 7, None, None)?;
//! assert_eq!(trained.factory.num_gates(), 1);
//!
//! // Escalation is not free: a step that reaches [16] pays for both stages.
//! let report = trained.evaluate(&task.maker, &[1, 2], &spec)?;
//! let stage0 = 2.0 * 3.0; // FLOPs of the linear candidate
//! assert!(report.policy_flops_per_step >= stage0);
//! assert!(report.selector_flops_per_step > 0.0); // gate 0 runs every step
//!
//! // Every bad value is a typed error naming its field.
//! let bad = CascadeConfig { min_dwell: 0, ..Default::default() };
//! assert_eq!(bad.validate().unwrap_err().field(), Some("min_dwell"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod budget;
pub mod cascade;
pub mod config;
pub mod error;

pub use budget::{
    BudgetCurve, BudgetObjective, BudgetPoint, BudgetSelector, BudgetTask, TrainedBudget,
    budget_agent, evaluate_at_budget, evaluate_budget_curve, load_budget, train_budget,
    train_budget_on,
};
pub use cascade::{
    Cascade, CascadeEpisode, CascadeFactory, CascadeReinforce, CascadeReinforceState, CascadeTask,
    GateMode, GateRecord, TrainedCascade, gate_gradient, gate_path, load_cascade,
    run_cascade_episode, train_cascade, train_cascade_on,
};
pub use config::{BudgetConfig, CascadeConfig, CascadeTrainer, SelectorVariant};
pub use error::{CascadeError, Result};
