//! CEM on its own: a linear policy for Pendulum-v1 trained directly as a
//! black-box objective (no selector, no PPO).
//!
//! ```text
//! cargo run --release --example cem_linear_pendulum
//! cargo run --release --example cem_linear_pendulum -- CartPole-v1
//! cargo run --release --example cem_linear_pendulum -- Pendulum-v1 60   # epochs
//! ```
//!
//! The policy is `a = W obs + b` (an `Mlp` with no hidden layer: a
//! Gaussian head whose mean acts for Pendulum, argmax of two logits for
//! CartPole), its weights are the flat parameter vector, and the fitness is
//! the mean undiscounted return over 10 episodes (`RolloutObjective` over a
//! `PolicyFactory`). CEM: plain Algorithm 2 with 200 samples and 20
//! elites, Table A.2's initial mean 0 and variance 10; 30 epochs by
//! default (6000 evaluations, 1.2 M environment steps on Pendulum).
//!
//! Expected result (measured, run seed 1; the numbers do not depend on the
//! thread count), on 100 held-out episodes:
//!
//! - Pendulum-v1: the all-zero start returns -1204.9 +- 71.0; after 30
//!   epochs (1.5 s on 2 shared cores) the linear policy returns
//!   -643.7 +- 123.0 (min -1513.3, max -4.7). A linear policy does not
//!   solve every start (the worst held-out episode is no better than
//!   doing nothing), which is why Pendulum is the natural first CAAPS task.
//! - CartPole-v1: the all-zero start returns 9.4; after 30 epochs (2.9 s)
//!   every held-out episode reaches the 500-step limit.
use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use caaps::cem::{Cem, CemConfig, PolicyFactory};
use caaps::core::{
    AgentFactory, BlackBox, Executor, LogObserver, RayonEvaluator, RolloutObjective, RolloutSpec,
    derive_seed, evaluate,
};

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let env_id = args.next().unwrap_or_else(|| "Pendulum-v1".into());
    let epochs: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(30);

    let registry = caaps::envs::registry();
    let maker = registry.maker(&env_id)?;
    let factory = Arc::new(PolicyFactory::for_env(maker()?.as_ref(), &[]));
    // gamma = 1: the fitness is the plain task return.
    let spec = RolloutSpec {
        gamma: 1.0,
        ..Default::default()
    };
    let objective = RolloutObjective::new(maker.clone(), factory.clone(), spec, 10)?;
    let config = CemConfig::default().samples(200).elites(20).epochs(epochs);
    let trainer = Cem::new(config)?;
    println!(
        "{env_id}: linear policy, {} parameters; CEM {} samples x {} epochs x 10 episodes",
        factory.num_params(),
        trainer.config().samples,
        epochs
    );

    let evaluator = RayonEvaluator::global();
    let t = Instant::now();
    let out = Executor::new(trainer, 1)
        .observe(LogObserver::new("cem", 5))
        .run(&BlackBox::new(&objective, &evaluator))?;
    let secs = t.elapsed().as_secs_f64();

    // Score the result on 100 episodes it was not trained on.
    let params = out.trainer.solution(&out.state).to_vec();
    let seeds: Vec<u64> = (0..100).map(|i| derive_seed(99, 0, i)).collect();
    let zero = vec![0.0; factory.num_params()];
    let before = evaluate(&maker, || factory.build(&zero), &seeds, &spec)?;
    let report = evaluate(&maker, || factory.build(&params), &seeds, &spec)?;
    println!(
        "the initial mean (all zeros) returns {:.1} +- {:.1} on the held-out episodes",
        before.task_return.mean, before.task_return.ci95
    );
    println!(
        "trained in {secs:.1} s ({} evaluations); held-out return {:.1} +- {:.1} (min {:.1}, max {:.1}) over {} episodes",
        out.state.evaluations,
        report.task_return.mean,
        report.task_return.ci95,
        report.task_return.min,
        report.task_return.max,
        report.task_return.n
    );
    println!("policy parameters (weights input-major, then bias): {params:.3?}");
    Ok(())
}
