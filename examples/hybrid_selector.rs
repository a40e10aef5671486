//! CEM alone, REINFORCE alone and the CEM-RL style hybrid of caaps-pg on
//! the same CAAPS selector task (four PPO candidates on Pendulum-v1,
//! `w = 1`, thesis cost model), each given the same number of environment
//! steps, over three seeds. Every trained selector is scored as deployed:
//! argmax choice, 100 fresh episodes.
//!
//! ```text
//! cargo run --release --example hybrid_selector -- [BUDGET_STEPS]
//! ```
//!
//! The candidates come from `runs/pendulum-v1-set` (trained on first use,
//! as in `reinforce_selector`). Budgets per method for B steps (episodes
//! are 200 steps): CEM 20 samples x 2 rollouts (8000 steps per epoch),
//! REINFORCE 8 episodes per step (1600), the hybrid 20 samples, 10 of which
//! take 2 REINFORCE steps of 2 episodes (16000 per generation). Each
//! method is scored at B/2 and at B.
//!
//! Expected (measured 2026-12-20 with the rational tanh, B = 480000, about
//! 10 s on two cores once the candidates exist): mean augmented return over
//! the three seeds at 480000 steps: CEM -247.6, REINFORCE -230.9, hybrid
//! -231.1 (REINFORCE and the hybrid within -228.1..-233.6 on every seed;
//! CEM, with this small budget, stays with the large policy and a worse
//! mix). Before the rational tanh (other candidates): CEM -250.6,
//! REINFORCE -253.7 (one run at -319.5), hybrid -229.5 (docs/RESULTS.md,
//! "REINFORCE and the hybrid"). Optional second argument: a JSON `HybridConfig` to try variants
//! (its `cem` part is replaced by the comparison's); a third argument runs
//! the hybrid only.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use caaps::cem::{Cem, CemConfig};
use caaps::core::model::load_policy_set;
use caaps::core::{
    Agent, BlackBox, CostModel, Executor, RayonEvaluator, RolloutSpec, SelectMode, SelectorTask,
    evaluate, rng::derive_seed,
};
use caaps::pg::{
    Hybrid, HybridConfig, PpoConfig, Reinforce, ReinforceConfig, thesis_shapes, train_policy_set,
};

fn score(task: &SelectorTask, params: &[f64]) -> Result<(f64, f64, f64)> {
    let seeds: Vec<u64> = (0..100).map(|i| derive_seed(2024, 7, i)).collect();
    let mut f = task.factory.clone();
    f.mode = SelectMode::Argmax;
    let rep = evaluate(
        &task.maker,
        || Ok(Box::new(f.meta_policy(params)?) as Box<dyn Agent>),
        &seeds,
        &task.spec,
    )?;
    Ok((
        rep.augmented_return.mean,
        rep.task_return.mean,
        rep.flops_per_step(),
    ))
}

fn main() -> Result<()> {
    let budget: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(480_000);
    // optional: a JSON HybridConfig (its `cem` part is replaced by the
    // comparison's)
    let overrides = std::env::args().nth(2);
    let only_hybrid = std::env::args().nth(3).is_some();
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
        w: 1.0,
        ..Default::default()
    };
    let task = SelectorTask::new(&reg, env_id, set, &CostModel::Thesis, spec, 2, None)?;
    let cem_cfg = CemConfig {
        samples: 20,
        elites: 5,
        init_var: 1.0,
        common_random_numbers: true,
        ..CemConfig::default()
    };
    let objective = task.objective(SelectMode::Argmax);
    let evaluator = RayonEvaluator::global();
    println!(
        "budget {budget} steps; augmented return (objective) / task return / FLOPs per step, argmax, 100 episodes"
    );
    for frac in [2, 1] {
        let b = budget / frac;
        for seed in 0..3u64 {
            let (mut c, mut r) = (
                (f64::NAN, f64::NAN, f64::NAN),
                (f64::NAN, f64::NAN, f64::NAN),
            );
            if !only_hybrid {
                let cem = Cem::new(CemConfig {
                    epochs: b / 8000,
                    ..cem_cfg.clone()
                })?;
                let out = Executor::new(cem, seed).run(&BlackBox::new(&objective, &evaluator))?;
                c = score(&task, &out.state.mean)?;
                let rf = ReinforceConfig {
                    iterations: b / 1600,
                    ..Default::default()
                };
                let out = Executor::new(Reinforce::new(rf)?, seed).run(&task)?;
                r = score(&task, &out.state.params())?;
            }
            let mut hc: HybridConfig = match &overrides {
                Some(j) => serde_json::from_str(j)?,
                None => HybridConfig::default(),
            };
            hc.cem = CemConfig {
                epochs: b / 16000,
                ..cem_cfg.clone()
            };
            let out = Executor::new(Hybrid::new(hc)?, seed).run(&task)?;
            let h = score(&task, Hybrid::solution(&out.state))?;
            println!(
                "steps {b:>7} seed {seed}: CEM {:8.1} / {:7.1} / {:6.0}   REINFORCE {:8.1} / {:7.1} / {:6.0}   hybrid {:8.1} / {:7.1} / {:6.0}",
                c.0, c.1, c.2, r.0, r.1, r.2, h.0, h.1, h.2
            );
        }
    }
    Ok(())
}
