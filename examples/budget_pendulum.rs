//! The budget-conditioned selector on Pendulum-v1 over the four PPO
//! candidates: one selector, trained by CEM over a range of budgets, then
//! its curve of realised cost and return against the requested budget on
//! 100 fresh episodes, next to the single policies.
//!
//! ```text
//! cargo run --release --example budget_pendulum -- [EPOCHS] [SAMPLES] [GAP_PENALTY]
//! ```
//!
//! The candidates come from `runs/pendulum-v1-set` (trained on first use
//! with PPO, 30 updates of 8000 frames per shape). Budgets are fractions
//! of the largest candidate's FLOPs per step, selector FLOPs included.
//!
//! Measured (2026-12-20 with the rational tanh, `-- 150 200 100`, default
//! pacing gain 1 over 10 steps): the realised cost is within 1.5% of the
//! request at every budget from 0.1 to 0.9, and the return drops by at most
//! 1.2 as the budget grows (-757 at 0.1, -157 at 0.6, -156 at 0.9 against
//! -154 for the largest policy alone). Before the rational tanh (other
//! candidates): within 1.7%, never decreasing, -823 at 0.1 and -161 at 0.9
//! against -151.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use caaps::cascade::{BudgetConfig, evaluate_budget_curve, train_budget};
use caaps::cem::CemConfig;
use caaps::core::model::load_policy_set;
use caaps::core::{
    Agent, CostModel, RolloutSpec, SelectorTask, SinglePolicyAgent, evaluate, rng::derive_seed,
};
use caaps::pg::{PpoConfig, thesis_shapes, train_policy_set};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let epochs: usize = args.first().map(|s| s.parse()).transpose()?.unwrap_or(150);
    let samples: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(200);
    let lambda: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(100.0);
    let reg = caaps::envs::registry();
    let env_id = "Pendulum-v1";
    let ppo = PpoConfig {
        updates: 30,
        frames_per_update: 8000,
        ..Default::default()
    };
    let dir = Path::new("runs/pendulum-v1-set");
    let paths = train_policy_set(&ppo, &reg, env_id, &thesis_shapes(), dir, 0, false)?;
    let set = Arc::new(load_policy_set(&paths)?);
    let spec = RolloutSpec::default();
    let task = SelectorTask::new(&reg, env_id, set.clone(), &CostModel::Thesis, spec, 8, None)?;
    let cfg = BudgetConfig {
        gap_penalty: lambda,
        ..Default::default()
    };
    let cem = CemConfig::default()
        .samples(samples)
        .elites((samples / 6).max(2))
        .epochs(epochs)
        .init_var(1.0);
    let t0 = std::time::Instant::now();
    let trained = train_budget(&cfg, &task, &cem, 0, None, None)?;
    println!(
        "trained in {:.1} s ({} epochs x {} samples x {} episodes); last epoch {:?}",
        t0.elapsed().as_secs_f64(),
        epochs,
        samples,
        task.rollouts,
        trained.last_metrics.0
    );
    let seeds: Vec<u64> = (0..100).map(|i| derive_seed(99, 1, i)).collect();
    let curve = evaluate_budget_curve(&trained, &task, &cfg.curve_budgets(), &seeds)?;
    println!("{}", curve.to_markdown(set.names()));
    println!(
        "max |relative gap| {:.1}%, max return drop as the budget grows {:.1}",
        100.0 * curve.max_relative_gap(),
        curve.max_return_drop()
    );
    let fmax = *set.flops().iter().max().unwrap_or(&1) as f64;
    for i in 0..set.len() {
        let p = set.get_arc(i);
        let c = task.factory.costs[i];
        let r = evaluate(
            &task.maker,
            || Ok(Box::new(SinglePolicyAgent::new(p.clone(), i, c)) as Box<dyn Agent>),
            &seeds,
            &spec,
        )?;
        println!(
            "single {:>12}: return {:.1} +- {:.1}, FLOPs/step {:.0} ({:.3} of the largest)",
            set.name(i),
            r.task_return.mean,
            r.task_return.ci95,
            r.policy_flops_per_step,
            r.policy_flops_per_step / fmax
        );
    }
    Ok(())
}
