//! The MPI evaluator against the local one, on any number of ranks (CEM,
//! the CEM-RL hybrid, the evaluation episodes, errors): run
//! by `cargo test` (a job of one rank) and by scripts/test-mpi.sh under
//! `mpirun -np 2` and `-np 3` (uneven blocks). Every rank checks; rank 0
//! prints one line per check and `N passed, N failed`, and the exit code
//! is non-zero on every rank when a check failed on any.

use std::sync::Arc;

use caaps_cem::{Cem, CemConfig, CemState};
use caaps_core::digest::Digest;
use caaps_core::vector::Execution;
use caaps_core::{
    Activation, Agent, BlackBox, CoreError, CostModel, Evaluator, Executor, Head, Metrics, Mlp,
    Objective, PolicySet, RayonEvaluator, Result, RolloutSpec, SelectMode, SelectorTask,
    SinglePolicyAgent, evaluate_on, evaluate_with, rng::rng,
};
use caaps_mpi::{Mpi, MpiEvaluator, block};
use caaps_pg::{Hybrid, HybridConfig, HybridState};

/// The thesis' four candidate shapes on Pendulum-v1, random weights.
fn pendulum_task(rollouts: usize) -> SelectorTask {
    let shapes: [&[usize]; 4] = [&[], &[16], &[16, 16], &[32, 32, 32]];
    let members = shapes
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let mut m = Mlp::new(3, h, 1, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut rng(i as u64));
            (format!("{h:?}"), m)
        })
        .collect();
    let set = Arc::new(PolicySet::new(members).expect("set"));
    let spec = RolloutSpec {
        w: 1.0,
        max_steps: Some(60),
        ..Default::default()
    };
    SelectorTask::new(
        &caaps_envs::registry(),
        "Pendulum-v1",
        set,
        &CostModel::Thesis,
        spec,
        rollouts,
        None,
    )
    .expect("task")
}

fn cem(obj: &dyn Objective, ev: &dyn Evaluator, cfg: CemConfig) -> Result<(CemState, Metrics)> {
    let out = Executor::new(Cem::new(cfg).map_err(|e| CoreError::External(e.into()))?, 5)
        .run(&BlackBox::new(obj, ev))
        .map_err(|e| CoreError::External(e.into()))?;
    Ok((out.state, out.last_metrics))
}

/// CEM on the Pendulum selector objective, batched and one at a time, with
/// populations that split unevenly over 2 and 3 ranks: the same state and
/// metrics as on one local thread, to the bit.
fn cem_run(ev: &MpiEvaluator) -> std::result::Result<String, String> {
    let task = pendulum_task(2);
    let local = RayonEvaluator::with_threads(1).map_err(|e| e.to_string())?;
    let mut done = Vec::new();
    for (samples, batched) in [(7, true), (10, true), (5, false)] {
        let mut obj = task.objective(SelectMode::Argmax);
        if !batched {
            obj = obj
                .with_execution(Execution::one_at_a_time())
                .map_err(|e| e.to_string())?;
        }
        let cfg = CemConfig::default().samples(samples).elites(2).epochs(3);
        let a = cem(&obj, ev, cfg.clone()).map_err(|e| e.to_string())?;
        let b = cem(&obj, &local, cfg).map_err(|e| e.to_string())?;
        let bits = |s: &CemState| s.mean.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        if bits(&a.0) != bits(&b.0) || a != b {
            return Err(format!(
                "{samples} samples (batched {batched}): the MPI run's state differs from the local one's"
            ));
        }
        done.push(samples);
    }
    Ok(format!("CEM states equal for populations {done:?}"))
}

/// A few generations of the CEM-RL hybrid (REINFORCE steps on the
/// gradient members, the evaluation of every member, the shared critic
/// learnt from all their episodes), its population work through `ev`.
fn hybrid(
    task: &SelectorTask,
    ev: &dyn Evaluator,
    cfg: &HybridConfig,
) -> std::result::Result<(HybridState, Metrics), String> {
    let h = Hybrid::new(cfg.clone())
        .map_err(|e| e.to_string())?
        .with_evaluator(ev);
    let out = Executor::new(h, 11).run(task).map_err(|e| e.to_string())?;
    Ok((out.state, out.last_metrics))
}

/// The bits of a hybrid's state: its JSON (serde_json's `float_roundtrip`:
/// every float printed by its shortest exact form) and the CEM mean's bits.
fn state_digest(s: &HybridState) -> std::result::Result<u64, String> {
    let json = serde_json::to_string(s).map_err(|e| e.to_string())?;
    let bits: Vec<f64> = s.cem.mean.clone();
    Ok(Digest::new().bytes(json.as_bytes()).f64s(&bits).finish())
}

/// The hybrid with its gradient members and evaluations spread over the
/// ranks (populations of 7 and 5: 4 and 3 gradient members, uneven over 2
/// and 3 ranks), batched and one at a time: after 3 generations the same
/// state and metrics as on one local thread, to the bit, and two
/// collective steps per generation (the work did go through the ranks).
fn hybrid_run(ev: &MpiEvaluator) -> std::result::Result<String, String> {
    let local = RayonEvaluator::with_threads(1).map_err(|e| e.to_string())?;
    let mut digests = Vec::new();
    for (samples, batched) in [(7, true), (5, false)] {
        let mut task = pendulum_task(2);
        if !batched {
            task.execution = Execution::one_at_a_time();
        }
        let mut cfg = HybridConfig {
            cem: CemConfig::default().samples(samples).elites(2).epochs(3),
            pg_steps: 2,
            ..HybridConfig::default()
        };
        cfg.pg.episodes_per_iter = 2;
        let before = ev.comm_stats().calls;
        let a = hybrid(&task, ev, &cfg)?;
        let calls = ev.comm_stats().calls - before;
        let b = hybrid(&task, &local, &cfg)?;
        let (da, db) = (state_digest(&a.0)?, state_digest(&b.0)?);
        if a.0 != b.0 || da != db {
            return Err(format!(
                "{samples} samples (batched {batched}): the MPI run's state differs from the local one's (digest {da:016x} against {db:016x})"
            ));
        }
        let metric_bits = |m: &Metrics| {
            m.0.iter()
                .map(|(k, v)| (k.clone(), v.to_bits()))
                .collect::<Vec<_>>()
        };
        if metric_bits(&a.1) != metric_bits(&b.1) {
            return Err(format!(
                "{samples} samples: metrics {:?} against {:?}",
                a.1, b.1
            ));
        }
        if calls != 2 * 3 {
            return Err(format!(
                "{samples} samples: {calls} collective steps in 3 generations, not 2 per generation"
            ));
        }
        digests.push(format!("{da:016x}"));
    }
    Ok(format!("hybrid states equal, digests {digests:?}"))
}

/// The evaluation stage's episodes: spread over the ranks, the same report
/// as `evaluate_with` on this process, batched and one at a time.
fn evaluation(ev: &MpiEvaluator) -> std::result::Result<String, String> {
    let maker = caaps_envs::registry()
        .maker("Pendulum-v1")
        .map_err(|e| e.to_string())?;
    let task = pendulum_task(1);
    let meta = task
        .factory
        .meta_policy(&vec![0.3; task.num_params()])
        .map_err(|e| e.to_string())?;
    let policy = task.factory.set.get_arc(2);
    let spec = RolloutSpec {
        max_steps: Some(50),
        ..Default::default()
    };
    let seeds: Vec<u64> = (100..111).collect();
    let single = || Ok(Box::new(SinglePolicyAgent::new(policy.clone(), 2, 0.5)) as Box<dyn Agent>);
    let metap = || Ok(Box::new(meta.clone()) as Box<dyn Agent>);
    let makers: [&(dyn Fn() -> Result<Box<dyn Agent>> + Sync); 2] = [&single, &metap];
    for make in makers {
        for ex in [
            Execution {
                batched: true,
                lanes: 4,
            },
            Execution::one_at_a_time(),
        ] {
            let a = evaluate_on(ev, &maker, make, &seeds, &spec, &ex).map_err(|e| e.to_string())?;
            let b = evaluate_with(&maker, make, &seeds, &spec, &ex).map_err(|e| e.to_string())?;
            if a != b || a.task_return.mean.to_bits() != b.task_return.mean.to_bits() {
                return Err(format!("the reports differ ({ex:?})"));
            }
        }
    }
    Ok(format!("reports equal over {} episodes", seeds.len()))
}

/// An environment error on the last rank's block: every rank returns an
/// error, and the others name the rank where it happened.
fn worker_error(ev: &MpiEvaluator) -> std::result::Result<String, String> {
    let (size, rank) = (ev.size(), ev.rank());
    let n = 5;
    let failing = (0..size)
        .rev()
        .find(|r| !block(n, *r, size).is_empty())
        .unwrap_or(0);
    let bad = block(n, failing, size).start;
    let obj = caaps_core::FnObjective::new(1, |x: &[f64], _| x[0]);
    struct Failing<'a>(&'a dyn Objective, u64);
    impl Objective for Failing<'_> {
        fn dim(&self) -> usize {
            self.0.dim()
        }
        fn fitness(&self, p: &[f64], seed: u64) -> Result<f64> {
            if seed == self.1 {
                return Err(CoreError::InvalidAction(format!(
                    "environment reset failed for seed {seed}"
                )));
            }
            self.0.fitness(p, seed)
        }
    }
    let pop: Vec<Vec<f64>> = (0..n).map(|i| vec![i as f64]).collect();
    let seeds: Vec<u64> = (0..n as u64).collect();
    let f = Failing(&obj, bad as u64);
    let check = |e: CoreError, what: &str| -> std::result::Result<(), String> {
        let m = e.to_string();
        let named = format!("MPI rank {failing} of {size}");
        let ok = if rank == failing {
            m.contains("environment reset failed")
                || m.contains("episode 3 failed")
                || m.contains(&format!("item {bad} failed"))
        } else {
            m.contains(&named)
        };
        if ok {
            Ok(())
        } else {
            Err(format!("{what}: rank {rank} got {m:?}"))
        }
    };
    match ev.evaluate(&f, &pop, &seeds) {
        Ok(v) => return Err(format!("population: no error, {v:?}")),
        Err(e) => check(e, "population")?,
    }
    // and the evaluator still works afterwards, on every rank
    let good = ev.evaluate(&obj, &pop, &seeds).map_err(|e| e.to_string())?;
    if good != [0.0, 1.0, 2.0, 3.0, 4.0] {
        return Err(format!("after the error: {good:?}"));
    }
    let eps_fail = |r: std::ops::Range<usize>| -> Result<Vec<caaps_core::EpisodeStats>> {
        if r.contains(&3) && 3 >= block(4, failing, size).start && 3 < block(4, failing, size).end {
            return Err(CoreError::InvalidAction("episode 3 failed".into()));
        }
        Ok(r.map(|_| caaps_core::EpisodeStats::default()).collect())
    };
    match ev.episodes(4, &eps_fail) {
        Ok(_) => return Err("episodes: no error".into()),
        Err(e) => check(e, "episodes")?,
    }
    // the hybrid's seam: opaque items, uneven blocks, empty items
    let item = |i: usize| vec![i as u8; i % 3];
    let items_fail = |r: std::ops::Range<usize>| -> Result<Vec<Vec<u8>>> {
        if r.contains(&bad) {
            return Err(CoreError::InvalidAction(format!("item {bad} failed")));
        }
        Ok(r.map(item).collect())
    };
    match ev.gather(n, &items_fail) {
        Ok(v) => return Err(format!("items: no error, {v:?}")),
        Err(e) => {
            let m = e.to_string();
            if rank == failing && !m.contains(&format!("item {bad} failed")) {
                return Err(format!("items: rank {rank} got {m:?}"));
            }
            check(e, "items")?
        }
    }
    let items = ev
        .gather(n, &|r: std::ops::Range<usize>| Ok(r.map(item).collect()))
        .map_err(|e| e.to_string())?;
    if items != (0..n).map(item).collect::<Vec<_>>() {
        return Err(format!("items after the error: {items:?}"));
    }
    Ok(format!("rank {failing}'s error reached every rank"))
}

/// One check: what it showed, or what went wrong, on this rank.
type Check = fn(&MpiEvaluator) -> std::result::Result<String, String>;

fn main() {
    let mpi: Mpi = caaps_mpi::init().expect("MPI");
    let ev = mpi.evaluator(Some(1)).expect("evaluator");
    let checks: [(&str, Check); 4] = [
        ("cem_run_bit_identical", cem_run),
        ("hybrid_run_bit_identical", hybrid_run),
        ("evaluation_bit_identical", evaluation),
        ("worker_error_named_on_every_rank", worker_error),
    ];
    let (mut passed, mut failed) = (0, 0);
    for (name, check) in checks {
        let mine = check(&ev);
        // One verdict for the job: a failure on any rank fails the check.
        let verdict = mpi.agree(mine.as_ref().map(|_| ()).map_err(Clone::clone));
        if mpi.is_root() {
            match (&verdict, &mine) {
                (Ok(()), Ok(what)) => println!("test {name} ... ok ({what}; {} ranks)", mpi.size()),
                (Err(e), _) => println!("test {name} ... FAILED: {e}"),
                (Ok(()), Err(_)) => unreachable!("agree saw rank 0's error"),
            }
        }
        if verdict.is_ok() {
            passed += 1
        } else {
            failed += 1
        }
    }
    if mpi.is_root() {
        let c = ev.comm_stats();
        println!(
            "rank 0 communicated {} B broadcast, {} B gathered in {} calls",
            c.broadcast_bytes, c.gather_bytes, c.calls
        );
        println!("{passed} passed, {failed} failed");
    }
    drop(ev);
    drop(mpi);
    std::process::exit(i32::from(failed > 0));
}
