//! REINFORCE on the stochastic CAAPS selector over four PPO candidates on
//! Pendulum-v1, then the argmax selector's reward and compute against the
//! single policies.
//!
//! ```text
//! cargo run --release --example reinforce_selector -- [W] [ITERATIONS]
//! ```
//!
//! The candidates come from `runs/pendulum-v1-set` (trained on first use
//! with PPO, 30 updates of 8000 frames per shape, about half a minute).
//! The selector maximises the augmented return `sum gamma^t (r_t - w p)`
//! with the thesis cost model.
//!
//! Expected (measured 2026-12-20 with the rational tanh, seed 0, w = 1, 150
//! iterations of 8 episodes: 0.5 s of training, plus about 10 s to train the
//! candidates the first time): the argmax selector returns -154.1 +- 17.1
//! (augmented -216.6) at 16732 policy + 224 selector FLOPs per step,
//! choosing `[64,64,64]` 98% of the time; the single policies return
//! -1093.2 (`[]`), -769.7 (`[64]`), -184.1 (`[64,64]`, augmented -232.6) and
//! -154.1 (`[64,64,64]`, augmented -216.5). So REINFORCE matches the best
//! single policy here, at about its compute, and does not find a cheap mix;
//! other seeds can do worse (see the caaps-pg docs on its instability).

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use caaps::core::model::load_policy_set;
use caaps::core::{
    Agent, CostModel, Executor, LogObserver, RolloutSpec, SelectMode, SelectorTask,
    SinglePolicyAgent, evaluate, rng::derive_seed,
};
use caaps::pg::{PpoConfig, Reinforce, ReinforceConfig, thesis_shapes, train_policy_set};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let w: f64 = args.first().map(|s| s.parse()).transpose()?.unwrap_or(1.0);
    let iters: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(150);
    let reg = caaps::envs::registry();
    let env_id = "Pendulum-v1";
    let ppo = PpoConfig {
        updates: 30,
        frames_per_update: 8000,
        ..Default::default()
    };
    let paths = train_policy_set(
        &ppo,
        &reg,
        env_id,
        &thesis_shapes(),
        Path::new("runs/pendulum-v1-set"),
        0,
        false,
    )?;
    let set = Arc::new(load_policy_set(&paths)?);
    let spec = RolloutSpec {
        w,
        ..Default::default()
    };
    let task = SelectorTask::new(&reg, env_id, set.clone(), &CostModel::Thesis, spec, 1, None)?;
    let cfg = ReinforceConfig {
        iterations: iters,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let out = Executor::new(Reinforce::new(cfg)?, 0)
        .observe(LogObserver::new("reinforce", (iters / 10).max(1)))
        .run(&task)?;
    println!(
        "trained in {:.1} s, {} env steps",
        t0.elapsed().as_secs_f64(),
        out.state.steps
    );
    let seeds: Vec<u64> = (0..100).map(|i| derive_seed(99, 1, i)).collect();
    let maker = reg.maker(env_id)?;
    let params = out.state.params();
    let mut factory = task.factory.clone();
    factory.mode = SelectMode::Argmax;
    let rep = evaluate(
        &maker,
        || Ok(Box::new(factory.meta_policy(&params)?) as Box<dyn Agent>),
        &seeds,
        &spec,
    )?;
    println!(
        "selector (argmax): return {:.1} +- {:.1}, augmented {:.1}, policy FLOPs/step {:.0} + selector {:.0}, usage {:?}",
        rep.task_return.mean,
        rep.task_return.ci95,
        rep.augmented_return.mean,
        rep.policy_flops_per_step,
        rep.selector_flops_per_step,
        rep.usage
            .iter()
            .map(|u| (u * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
    for i in 0..set.len() {
        let p = set.get_arc(i);
        let c = task.factory.costs[i];
        let r = evaluate(
            &maker,
            || Ok(Box::new(SinglePolicyAgent::new(p.clone(), i, c)) as Box<dyn Agent>),
            &seeds,
            &spec,
        )?;
        println!(
            "single {:>12}: return {:.1} +- {:.1}, augmented {:.1}, FLOPs/step {:.0}",
            set.name(i),
            r.task_return.mean,
            r.task_return.ci95,
            r.augmented_return.mean,
            r.policy_flops_per_step
        );
    }
    Ok(())
}
