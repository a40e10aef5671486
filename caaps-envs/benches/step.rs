//! Steps per second of every environment in [`caaps_envs::registry`],
//! through `Box<dyn Env>` as a user of the registry sees them.
//!
//! Like `scripts/peers/gym_step_peer.py`: 1000 random actions drawn from the
//! action space up front and cycled, `reset` whenever an episode ends, so the
//! figure is `step` (plus the occasional reset), not action sampling. Each
//! iteration is [`STEPS`] steps; criterion reports the throughput in steps/s
//! (`elem/s`). `scripts/bench-envs.sh` runs this next to the Gymnasium peer.
//!
//! Run: `cargo bench -p caaps-envs --bench step`

use std::hint::black_box;
use std::time::Duration;

use caaps_core::{Env, Space};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::RngExt;

/// Steps per measured iteration.
const STEPS: usize = 10_000;
/// Pre-drawn actions, cycled.
const ACTIONS: usize = 1000;

fn random_actions(space: &Space, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = caaps_core::rng::rng(seed);
    (0..ACTIONS)
        .map(|_| match space {
            Space::Discrete { n } => vec![rng.random_range(0..*n) as f64],
            Space::Box { low, high } => low
                .iter()
                .zip(high)
                .map(|(l, h)| rng.random_range(*l..=*h))
                .collect(),
        })
        .collect()
}

fn step_throughput(c: &mut Criterion) {
    let reg = caaps_envs::registry();
    let mut group = c.benchmark_group("step");
    group.throughput(Throughput::Elements(STEPS as u64));
    for spec in reg.specs() {
        let mut env: Box<dyn Env> = (spec.make)().expect("a registered environment");
        let actions = random_actions(env.action_space(), 0);
        env.reset(Some(0));
        let mut i = 0usize;
        group.bench_function(spec.id.as_str(), |b| {
            b.iter(|| {
                for _ in 0..STEPS {
                    let s = env.step(black_box(&actions[i % ACTIONS])).unwrap();
                    let done = s.terminated || s.truncated;
                    black_box(s.obs);
                    i += 1;
                    if done {
                        env.reset(None);
                    }
                }
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    // Short runs: the machine is shared. Override on the command line
    // (`-- --measurement-time 10`) for steadier figures.
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(20);
    targets = step_throughput
}
criterion_main!(benches);
