//! The cascade on Pendulum-v1 over the four PPO candidates, its gates
//! trained by CEM and by REINFORCE, next to the plain CAAPS selector (CEM)
//! and the single policies, all on the same 100 fresh episodes.
//!
//! ```text
//! cargo run --release --example cascade_pendulum -- [W] [CEM_EPOCHS] [REINFORCE_ITERS] [STAGES]
//! ```
//!
//! `STAGES` is a comma-separated list of candidate indices (default: all,
//! cheapest first), for example `0,2` for a linear -> `[64, 64]` cascade.
//! The candidates come from `runs/pendulum-v1-set` (trained on first use
//! with PPO, 30 updates of 8000 frames per shape). Costs: thesis model;
//! the cascade pays the sum of the stages it ran plus its gates.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use caaps::cascade::{CascadeConfig, CascadeTrainer, train_cascade};
use caaps::cem::{Cem, CemConfig};
use caaps::core::model::load_policy_set;
use caaps::core::{
    Agent, BlackBox, CostModel, EvalReport, Executor, RayonEvaluator, RolloutSpec, SelectMode,
    SelectorTask, SinglePolicyAgent, evaluate, rng::derive_seed,
};
use caaps::pg::{PpoConfig, ReinforceConfig, thesis_shapes, train_policy_set};

fn show(label: &str, r: &EvalReport) {
    println!(
        "{label:<22} return {:8.1} +- {:5.1}  augmented {:8.1}  FLOPs/step {:7.0} policy + {:4.0} selector/gates = {:7.0}  switches/step {:.3}  usage {:?}",
        r.task_return.mean,
        r.task_return.ci95,
        r.augmented_return.mean,
        r.policy_flops_per_step,
        r.selector_flops_per_step,
        r.flops_per_step(),
        r.switches_per_step,
        r.usage
            .iter()
            .map(|u| (u * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let w: f64 = args.first().map(|s| s.parse()).transpose()?.unwrap_or(1.0);
    let epochs: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(15);
    let iters: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(150);
    let stages: Option<Vec<usize>> = args
        .get(3)
        .map(|s| s.split(',').map(|x| x.trim().parse()).collect())
        .transpose()?;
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
    let spec = RolloutSpec {
        w,
        ..Default::default()
    };
    let task = SelectorTask::new(&reg, env_id, set.clone(), &CostModel::Thesis, spec, 4, None)?;
    println!(
        "costs p = {:?}, FLOPs = {:?}",
        task.factory.costs,
        set.flops()
    );
    let seeds: Vec<u64> = (0..100).map(|i| derive_seed(99, 1, i)).collect();
    let cem = CemConfig::default()
        .samples(60)
        .elites(10)
        .epochs(epochs)
        .init_var(1.0);

    for i in 0..set.len() {
        let p = set.get_arc(i);
        let c = task.factory.costs[i];
        let r = evaluate(
            &task.maker,
            || Ok(Box::new(SinglePolicyAgent::new(p.clone(), i, c)) as Box<dyn Agent>),
            &seeds,
            &spec,
        )?;
        show(&format!("single {}", set.name(i)), &r);
    }

    // The plain selector, same CEM budget.
    let t0 = std::time::Instant::now();
    let objective = task.objective(SelectMode::Argmax);
    let evaluator = RayonEvaluator::global();
    let out =
        Executor::new(Cem::new(cem.clone())?, 0).run(&BlackBox::new(&objective, &evaluator))?;
    let params = out.trainer.solution(&out.state).to_vec();
    let r = evaluate(
        &task.maker,
        || Ok(Box::new(task.factory.meta_policy(&params)?) as Box<dyn Agent>),
        &seeds,
        &spec,
    )?;
    show("selector (CEM)", &r);
    println!("  trained in {:.1} s", t0.elapsed().as_secs_f64());

    let cfg = CascadeConfig {
        stages,
        ..Default::default()
    };
    for trainer in [
        CascadeTrainer::Cem(cem.clone()),
        CascadeTrainer::Reinforce(ReinforceConfig {
            iterations: iters,
            ..Default::default()
        }),
    ] {
        let t0 = std::time::Instant::now();
        let trained = train_cascade(&cfg, &task, &trainer, 0, None, None)?;
        let r = trained.evaluate(&task.maker, &seeds, &spec)?;
        show(&format!("cascade ({})", trainer.kind()), &r);
        println!(
            "  stages {:?}, trained in {:.1} s",
            trained.factory.stages,
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
