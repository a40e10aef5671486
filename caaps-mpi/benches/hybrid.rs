//! Generations of the CEM-RL hybrid (caaps-pg's `Hybrid`) over MPI ranks,
//! with what they communicated: docs/RESULTS.md ("Population evaluation
//! over MPI", the hybrid).
//!
//! ```text
//! mpirun -np RANKS target/<profile>/deps/hybrid-* THREADS_PER_RANK [GENERATIONS [SAMPLES [ROLLOUTS]]]
//! ```
//!
//! On Pendulum-v1 with the thesis' four candidate shapes (seeded random
//! weights, `CostModel::Ln`, w = 1): `SAMPLES` members (default 200), half
//! of them taking 2 REINFORCE steps of 2 episodes each, every member
//! evaluated over `ROLLOUTS` episodes (default 10), 200 steps an episode.
//! Rank 0 prints one JSON line: the median generation, the bytes and
//! seconds of the collective steps per generation, and a digest of the
//! final state (the same for every number of ranks and threads).

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use caaps_cem::CemConfig;
use caaps_core::digest::Digest;
use caaps_core::{Executor, SelectorTask};
use caaps_pg::{Hybrid, HybridConfig};

mod common;
use common::{Clock, intervals, median};

/// The thesis' four candidate shapes on Pendulum-v1, seeded random weights.
fn task(rollouts: usize) -> SelectorTask {
    common::task("Pendulum-v1", rollouts)
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let arg = |i: usize, default: usize, what: &str| -> usize {
        args.get(i).map_or(default, |a| {
            a.parse().unwrap_or_else(|_| panic!("{what}: {a}"))
        })
    };
    let threads = arg(0, 1, "THREADS_PER_RANK");
    let generations = arg(1, 3, "GENERATIONS");
    let samples = arg(2, 200, "SAMPLES");
    let rollouts = arg(3, 10, "ROLLOUTS");
    let mpi = caaps_mpi::init().expect("MPI");
    let ev = mpi.evaluator(Some(threads)).expect("evaluator");
    let task = task(rollouts);
    let cfg = HybridConfig {
        cem: CemConfig::default()
            .samples(samples)
            .elites((samples / 4).max(2))
            .epochs(generations),
        ..HybridConfig::default()
    };
    mpi.barrier();
    let before = ev.comm_stats();
    let start = Instant::now();
    let clock = Rc::new(RefCell::new(Vec::new()));
    let out = Executor::new(Hybrid::new(cfg).expect("hybrid").with_evaluator(&ev), 0)
        .observe(Clock(clock.clone()))
        .run(&task)
        .expect("run");
    let after = ev.comm_stats();
    let per_gen = intervals(start, &clock.borrow());
    let json = serde_json::to_string(&out.state).expect("state");
    let digest = Digest::new().bytes(json.as_bytes()).finish();
    let n = generations as f64;
    if mpi.is_root() {
        println!(
            "{{\"ranks\": {}, \"threads_per_rank\": {threads}, \"samples\": {samples}, \"rollouts\": {rollouts}, \"selector_params\": {}, \"generations\": {generations}, \"generation_seconds_median\": {:.3}, \"generation_seconds\": {:?}, \"collective_steps_per_generation\": {}, \"gather_bytes_per_generation\": {:.0}, \"gather_seconds_per_generation\": {:.4}, \"local_seconds_per_generation\": {:.3}, \"steps\": {}, \"state_digest\": \"{digest:016x}\"}}",
            mpi.size(),
            task.num_params(),
            median(per_gen.clone()),
            per_gen
                .iter()
                .map(|s| (s * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>(),
            (after.calls - before.calls) as f64 / n,
            (after.gather_bytes - before.gather_bytes) as f64 / n,
            (after.gather_seconds - before.gather_seconds) / n,
            (after.local_seconds - before.local_seconds) / n,
            out.state.steps,
        );
    }
}
