//! One CEM epoch of a CAAPS selector over MPI ranks, with what it
//! communicated: the side-by-side of docs/RESULTS.md ("Population
//! evaluation over MPI").
//!
//! ```text
//! mpirun -np RANKS target/release/deps/epoch-* ENV THREADS_PER_RANK [EPOCHS [SAMPLES]]
//! ```
//!
//! `ENV` is `Pendulum-v1` (the main job's CEM: 1000 samples x 10 rollouts
//! of 200 steps), `Hopper-v5` (examples/configs/hopper.toml's: 100 samples
//! x 3 rollouts; build with `--features mujoco`) or `Humanoid-v5` (the
//! per-step time of a meta-policy there, for the projection, and the size
//! of its selector). The candidates are the thesis' four shapes with
//! seeded random weights: the work per step is that of trained ones (the
//! same networks), the episode lengths of a MuJoCo task are not. Rank 0
//! prints one JSON line.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use caaps_cem::{Cem, CemConfig};
use caaps_core::vector::Execution;
use caaps_core::{
    Agent, BlackBox, Evaluator, Executor, FnObjective, RolloutSpec, SelectMode, evaluate_with,
};

mod common;
use common::{Clock, intervals, median, task};

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let env = args
        .first()
        .map_or("Pendulum-v1", String::as_str)
        .to_string();
    let threads: usize = args
        .get(1)
        .map_or(1, |t| t.parse().expect("THREADS_PER_RANK"));
    let epochs: usize = args.get(2).map_or(3, |e| e.parse().expect("EPOCHS"));
    let mpi = caaps_mpi::init().expect("MPI");
    let ev = mpi.evaluator(Some(threads)).expect("evaluator");
    let (mut samples, rollouts) = match env.as_str() {
        "Hopper-v5" => (100, 3),
        _ => (1000, 10),
    };
    if let Some(n) = args.get(3) {
        samples = n.parse().expect("SAMPLES");
    }
    let task = task(&env, rollouts);
    let dim = task.num_params();
    if env == "Humanoid-v5" {
        // The per-step time of a meta-policy on this machine (one thread),
        // over episodes whose lengths are counted.
        let meta = task
            .factory
            .meta_policy(&vec![0.01; dim])
            .expect("meta-policy");
        let maker = task.maker.clone();
        let seeds: Vec<u64> = (0..16).collect();
        let spec = RolloutSpec::default();
        let make = || Ok(Box::new(meta.clone()) as Box<dyn Agent>);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool");
        let t = Instant::now();
        let rep = pool
            .install(|| evaluate_with(&maker, make, &seeds, &spec, &Execution::default()))
            .expect("episodes");
        let secs = t.elapsed().as_secs_f64();
        let steps: usize = rep.episodes.iter().map(|e| e.length).sum();
        if mpi.is_root() {
            println!(
                "{{\"env\": \"{env}\", \"selector_params\": {dim}, \"steps\": {steps}, \"ns_per_step\": {:.0}}}",
                secs / steps as f64 * 1e9
            );
        }
        return;
    }
    let objective = task.objective(SelectMode::Argmax);
    let cfg = CemConfig::default()
        .samples(samples)
        .elites(20.min(samples))
        .epochs(epochs);
    mpi.barrier();
    let before = ev.comm_stats();
    let start = Instant::now();
    let clock = Rc::new(RefCell::new(Vec::new()));
    let out = Executor::new(Cem::new(cfg).expect("cem"), 0)
        .observe(Clock(clock.clone()))
        .run(&BlackBox::new(&objective, &ev))
        .expect("run");
    let after = ev.comm_stats();
    let per_epoch = intervals(start, &clock.borrow());
    let n = epochs as f64;
    // The communication alone: the same collective steps on a population
    // of the same size whose fitness costs nothing.
    let free = FnObjective::new(dim, |x: &[f64], _| x[0]);
    let pop: Vec<Vec<f64>> = (0..samples).map(|i| vec![i as f64; dim]).collect();
    let seeds: Vec<u64> = (0..samples as u64).collect();
    let reps = 20;
    mpi.barrier();
    let t = Instant::now();
    for _ in 0..reps {
        ev.evaluate(&free, &pop, &seeds).expect("free evaluation");
    }
    let comm = t.elapsed().as_secs_f64() / reps as f64;
    if mpi.is_root() {
        println!(
            "{{\"env\": \"{env}\", \"ranks\": {}, \"threads_per_rank\": {threads}, \"samples\": {samples}, \"rollouts\": {rollouts}, \"selector_params\": {dim}, \"epochs\": {epochs}, \"epoch_seconds_median\": {:.3}, \"epoch_seconds\": {:?}, \"broadcast_bytes_per_epoch\": {}, \"gather_bytes_per_epoch\": {}, \"broadcast_seconds_per_epoch\": {:.6}, \"gather_seconds_per_epoch\": {:.6}, \"local_seconds_per_epoch\": {:.3}, \"communication_alone_seconds\": {:.6}, \"iters\": {}}}",
            mpi.size(),
            median(per_epoch.clone()),
            per_epoch
                .iter()
                .map(|s| (s * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>(),
            (after.broadcast_bytes - before.broadcast_bytes) as f64 / n,
            (after.gather_bytes - before.gather_bytes) as f64 / n,
            (after.broadcast_seconds - before.broadcast_seconds) / n,
            (after.gather_seconds - before.gather_seconds) / n,
            (after.local_seconds - before.local_seconds) / n,
            comm,
            out.iters,
        );
    }
}
