//! Trains the thesis' four candidate shapes (`[]`, `[64]`, `[64,64]`,
//! `[64,64,64]`) with PPO in one call and evaluates each on 100 episodes.
//!
//! ```text
//! cargo run --release --example ppo_policy_set -- [ENV] [UPDATES] [FRAMES_PER_UPDATE] [OUT_DIR]
//! cargo run --release --example ppo_policy_set                       # CartPole-v1, 15 x 32000 frames
//! cargo run --release --example ppo_policy_set -- Pendulum-v1 30 8000
//! ```
//!
//! Table A.1 settings except `clip_range_vf = null` (value clipping at 0.2
//! makes CartPole collapse after it reaches 500, see the caaps-pg docs) and
//! the budget. Writes `OUT_DIR/policy_{linear,64,64x64,64x64x64}.safetensors`
//! with `.jsonl` training curves and checkpoints (a rerun resumes or skips).
//!
//! Expected (measured 2026-12-20 with the rational tanh, seed 0, one thread
//! per shape): CartPole-v1 with 15 updates of 32000 frames: all four
//! shapes score 500.0 +- 0.0 over 100 episodes (50 s for the four);
//! Pendulum-v1 with 30 updates of 8000 frames: `[64,64]` scores about -184
//! (about -174 before the rational tanh).

use std::path::PathBuf;

use anyhow::Result;
use caaps::core::model::load_policy;
use caaps::pg::{PpoConfig, evaluate_policy, thesis_shapes, train_policy_set};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let env_id = args
        .first()
        .cloned()
        .unwrap_or_else(|| "CartPole-v1".into());
    let updates: usize = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(15);
    let fpu: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(32000);
    let out = args
        .get(3)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}-set", env_id.to_lowercase())));
    let cfg = PpoConfig {
        updates,
        frames_per_update: fpu,
        clip_range_vf: None,
        ..Default::default()
    };
    let reg = caaps::envs::registry();
    let t0 = std::time::Instant::now();
    let paths = train_policy_set(&cfg, &reg, &env_id, &thesis_shapes(), &out, 0, true)?;
    println!("trained in {:.1} s", t0.elapsed().as_secs_f64());
    let maker = reg.maker(&env_id)?;
    for p in &paths {
        let (policy, meta) = load_policy(p)?;
        let rep = evaluate_policy(&maker, &policy, 100, 1)?;
        println!(
            "{:>12} {:>6} FLOPs: return {:8.1} +- {:5.1}  ({})",
            meta.name.unwrap_or_default(),
            policy.flops(),
            rep.task_return.mean,
            rep.task_return.ci95,
            p.display()
        );
    }
    Ok(())
}
