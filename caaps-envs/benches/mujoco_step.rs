//! `Env::step` throughput of the MuJoCo environments, the same loop as
//! `shared/peers/gym_step_peer.py`: 1000 random actions drawn uniformly in
//! the action bounds, cycled, one step per iteration, reset on termination or
//! truncation.
//!
//!     MUJOCO_DYNAMIC_LINK_DIR=... cargo bench -p caaps-envs --features mujoco --bench mujoco_step
//!
//! Criterion prints the time per step; steps/s is its inverse. A filter
//! selects one id: `... --bench mujoco_step -- Hopper-v5`.

use std::hint::black_box;
use std::time::Duration;

use caaps_core::{Env, Space};
use caaps_envs::mujoco::{MujocoEnv, MujocoTask};
use criterion::{Criterion, criterion_group, criterion_main};
use rand::RngExt;

fn random_actions(space: &Space, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let Space::Box { low, high } = space else {
        unreachable!("MuJoCo tasks have box actions")
    };
    let mut rng = caaps_core::rng::rng(seed);
    (0..n)
        .map(|_| {
            low.iter()
                .zip(high)
                .map(|(&lo, &hi)| (lo + (hi - lo) * rng.random::<f64>()) as f32 as f64)
                .collect()
        })
        .collect()
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("mujoco_step");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for task in MujocoTask::ALL {
        let mut env = MujocoEnv::new(task).expect("model compiles");
        let actions = random_actions(env.action_space(), 1000, 0);
        env.reset(Some(0));
        let mut i = 0usize;
        group.bench_function(task.id(), |b| {
            b.iter(|| {
                let step = env.step(&actions[i % actions.len()]).expect("finite step");
                let done = step.terminated || step.truncated;
                black_box(step.reward);
                if done {
                    env.reset(None);
                }
                i += 1;
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
