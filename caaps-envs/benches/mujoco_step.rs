//! `Env::step` throughput of the MuJoCo environments, the same loop as
//! `scripts/peers/gym_step_peer.py`: 1000 random actions drawn uniformly in
//! the action bounds, cycled, one step per iteration, reset on termination or
//! truncation.
//!
//!     MUJOCO_DYNAMIC_LINK_DIR=... cargo bench -p caaps-envs --features mujoco --bench mujoco_step
//!
//! Criterion prints the time per step; steps/s is its inverse. Two groups:
//! `mujoco_step` measures wall-clock time, `mujoco_step_cpu` the CPU time of
//! the benchmark thread (from `/proc/thread-self/schedstat`), which other
//! work on a shared machine disturbs much less. A filter selects one:
//! `... --bench mujoco_step -- 'mujoco_step_cpu/Hopper-v5$'`.

use std::hint::black_box;
use std::time::Duration;

use caaps_core::{Env, Space};
use caaps_envs::mujoco::{MujocoEnv, MujocoTask};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::RngExt;

/// CPU time of the calling thread in nanoseconds (first field of
/// `/proc/thread-self/schedstat`; the kernel updates it at least every tick).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .expect("/proc/thread-self/schedstat is readable (Linux)")
}

/// Criterion measurement: CPU time of the benchmark thread.
struct ThreadCpuTime;

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = f64;

    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> f64 {
        thread_cpu_ns().saturating_sub(start) as f64
    }
    fn add(&self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    fn zero(&self) -> f64 {
        0.0
    }
    fn to_f64(&self, v: &f64) -> f64 {
        *v
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuFormatter
    }
}

/// Formats CPU nanoseconds as CPU microseconds.
struct CpuFormatter;

impl ValueFormatter for CpuFormatter {
    fn scale_values(&self, _typical: f64, values: &mut [f64]) -> &'static str {
        values.iter_mut().for_each(|v| *v *= 1e-3);
        "µs(cpu)"
    }
    fn scale_throughputs(&self, _typical: f64, t: &Throughput, values: &mut [f64]) -> &'static str {
        let n = match *t {
            Throughput::Elements(n) | Throughput::Bytes(n) | Throughput::BytesDecimal(n) => n,
            Throughput::Bits(n) => n,
            Throughput::ElementsAndBytes { elements, .. } => elements,
        };
        values.iter_mut().for_each(|v| *v = n as f64 * 1e9 / *v);
        "elem/s(cpu)"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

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

fn bench_group<M: Measurement>(c: &mut Criterion<M>, name: &str) {
    let mut group = c.benchmark_group(name);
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

fn wall(c: &mut Criterion<WallTime>) {
    bench_group(c, "mujoco_step");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    bench_group(c, "mujoco_step_cpu");
}

criterion_group!(wall_benches, wall);
criterion_group! {
    name = cpu_benches;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_benches, cpu_benches);
