//! The thesis' recipe through the library: CEM (Algorithm 2) trains the
//! argmax selector over four PPO candidates on Pendulum-v1, then the
//! meta-policy is evaluated against the single policies.
//!
//! ```text
//! cargo run --release --example cem_selector -- [W] [EPOCHS]
//! ```
//!
//! The candidates come from `runs/pendulum-v1-set` (trained on first use
//! with PPO, 30 updates of 8000 frames per shape, shared with the other
//! selector examples). Costs use the `ln` model (the thesis' Algorithm 1
//! gives `[64,64]` and `[64,64,64]` the same cost on Pendulum).
//!
//! Expected (measured 2026-12-20 with the rational tanh, seed 0, w = 2, 20
//! epochs of 300 samples x 5 episodes: about 4 s of training on two cores,
//! plus about 10 s to train the candidates the first time): the meta-policy
//! returns -160.7 +- 16.9 at 9535 policy + 224 selector FLOPs per step,
//! running `[64,64]` on 89.9% of the steps and `[64,64,64]` on the rest;
//! the single policies return -1093.2 (`[]`), -769.7 (`[64]`), -184.1
//! (`[64,64]`, 8704 FLOPs) and -154.1 (`[64,64,64]`, 16896 FLOPs). So the
//! meta-policy runs the large policy only where it matters: 58% of its
//! FLOPs at a return 4.3% below, and 13% above the `[64,64]` it mostly runs.
//!
//! The `caaps run` command does the same with every stage checkpointed;
//! this example shows the pieces: `SelectorTask`, its black-box objective,
//! a rayon evaluator, `Cem` under core's `Executor`.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use caaps::cem::{Cem, CemConfig};
use caaps::core::model::load_policy_set;
use caaps::core::{
    Agent, BlackBox, CostModel, Executor, LogObserver, RayonEvaluator, RolloutSpec, SelectMode,
    SelectorTask, evaluate, rng::derive_seed,
};
use caaps::pg::{PpoConfig, thesis_shapes, train_policy_set};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let w: f64 = args.first().map(|s| s.parse()).transpose()?.unwrap_or(2.0);
    let epochs: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(20);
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
    let task = SelectorTask::new(&reg, env_id, set.clone(), &CostModel::Ln, spec, 5, None)?;
    let objective = task.objective(SelectMode::Argmax);
    let evaluator = RayonEvaluator::global();
    let cem = CemConfig::default()
        .samples(300)
        .epochs(epochs)
        .init_var(1.0);
    let t0 = std::time::Instant::now();
    let out = Executor::new(Cem::new(cem.clone())?, 0)
        .observe(LogObserver::new("cem", (epochs / 5).max(1)))
        .run(&BlackBox::new(&objective, &evaluator))?;
    println!("trained in {:.1} s", t0.elapsed().as_secs_f64());
    let params = out.trainer.solution(&out.state).to_vec();
    let seeds: Vec<u64> = (0..100).map(|i| derive_seed(99, 1, i)).collect();
    let maker = reg.maker(env_id)?;
    let rep = evaluate(
        &maker,
        || Ok(Box::new(task.factory.meta_policy(&params)?) as Box<dyn Agent>),
        &seeds,
        &spec,
    )?;
    println!(
        "meta-policy: return {:.1} +- {:.1}, FLOPs/step {:.0} policy + {:.0} selector, usage {:?}",
        rep.task_return.mean,
        rep.task_return.ci95,
        rep.policy_flops_per_step,
        rep.selector_flops_per_step,
        rep.usage
            .iter()
            .map(|u| (u * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    for i in 0..set.len() {
        let p = set.get_arc(i);
        let r = evaluate(
            &maker,
            || {
                Ok(
                    Box::new(caaps::core::SinglePolicyAgent::new(p.clone(), i, 1.0))
                        as Box<dyn Agent>,
                )
            },
            &seeds,
            &spec,
        )?;
        println!(
            "single {:>12}: return {:.1} +- {:.1}, FLOPs/step {:.0}",
            set.name(i),
            r.task_return.mean,
            r.task_return.ci95,
            r.policy_flops_per_step
        );
    }
    Ok(())
}
