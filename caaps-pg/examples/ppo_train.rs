//! Trains one PPO policy and evaluates it: the command behind the measured
//! numbers of the crate docs.
//!
//! ```text
//! cargo run --release -p caaps-pg --example ppo_train -- ENV HIDDEN UPDATES FRAMES_PER_UPDATE [SEED] [key=value ...]
//! cargo run --release -p caaps-pg --example ppo_train -- CartPole-v1 64 20 32000
//! ```
//! `HIDDEN` is `64,64` (or `-` for a linear policy); extra `key=value` pairs
//! override PPO config fields (JSON values).

use std::time::Instant;

use caaps_core::{Executor, LogObserver};
use caaps_pg::{Ppo, PpoConfig, PpoProblem, evaluate_policy};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let env_id = args.first().map(String::as_str).unwrap_or("CartPole-v1");
    let hidden: Vec<usize> = match args.get(1).map(String::as_str) {
        None => vec![64],
        Some("-") => vec![],
        Some(h) => h.split(',').map(|w| w.parse()).collect::<Result<_, _>>()?,
    };
    let updates: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(10);
    let fpu: usize = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(32000);
    let seed: u64 = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let mut cfg = serde_json::to_value(PpoConfig {
        updates,
        frames_per_update: fpu,
        ..Default::default()
    })?;
    for kv in args.iter().skip(5) {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("{kv}: key=value"))?;
        cfg[k] = serde_json::from_str(v)?;
    }
    let cfg: PpoConfig = serde_json::from_value(cfg)?;
    let reg = caaps_envs::registry();
    let problem = PpoProblem::new(&reg, env_id)?;
    let t0 = Instant::now();
    let out = Executor::new(Ppo::new(cfg.clone(), &hidden)?, seed)
        .observe(LogObserver::new(env_id, (updates / 20).max(1)))
        .run(&problem)?;
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{env_id} {hidden:?}: {} frames in {dt:.1} s = {:.0} frames/s (threads {})",
        out.state.frames,
        out.state.frames as f64 / dt,
        rayon::current_num_threads()
    );
    let rep = evaluate_policy(&problem.maker, &out.state.policy, 100, 12345)?;
    println!(
        "eval 100 episodes: mean {:.1} +- {:.1} (min {:.1}, max {:.1})",
        rep.task_return.mean, rep.task_return.ci95, rep.task_return.min, rep.task_return.max
    );
    Ok(())
}
