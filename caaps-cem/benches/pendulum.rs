//! Speed of a Table A.2 CEM epoch on the CAAPS Pendulum-v1 selector
//! objective, and where a meta-policy step spends its time.
//!
//! ```text
//! cargo bench -p caaps-cem --bench pendulum
//! CEM_BENCH_EPOCHS=5 cargo bench -p caaps-cem --bench pendulum
//! ```
//!
//! Candidates: the four thesis shapes `[]`, `[64]`, `[64,64]`,
//! `[64,64,64]` (obs 3, act 1, Gaussian heads, `Mlp::init_normal` random
//! weights), thesis selector (hidden 16, 132 parameters), Table A.2 CEM:
//! 1000 samples x 10 rollouts x 200 steps = 2e6 meta-policy steps per
//! epoch. Prints, for the one-at-a-time and the batched rollouts
//! (`[execution] batched = false` / `true`, asserted to give the same state
//! bit for bit) on 1 and 2 evaluation threads, the trainer's own time
//! per epoch (sampling, seeds, ranking and refit) against the evaluation
//! time, the speed-ups, each path's time per step against its FLOP-bound
//! time at the FMA peak measured in the run (`caaps_core::bench::fma_peak`,
//! with the epoch-0 population's own usage mix), the extrapolated
//! 100-epoch run, a per-step
//! breakdown (selector, each policy, environment) and, if the numpy peer's
//! Python is found (`CAAPS_PEER_PYTHON`, default the venv of
//! `scripts/setup-peers.sh`, `../peers-venv/bin/python` from the workspace
//! root; script `CAAPS_PEER_SCRIPT`, default
//! `scripts/peers/caaps_numpy_peer.py`), its steps per second and the
//! ratio. `CEM_BENCH_ONLY=batched` (or `one`) runs one path alone and
//! stops there (for a profiler). `CEM_BENCH_FULL=1` also runs the whole 100-epoch Table A.2
//! training through `Executor` on 2 threads (about a minute on an idle
//! 2-core machine).

use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

use caaps_cem::{Cem, CemConfig, CemState};
use caaps_core::vector::{BatchEpisode, Execution, VecEnv, run_batch};
use caaps_core::{
    Activation, Agent, AgentFactory, BlackBox, CostModel, EvalReport, Evaluator, Executor,
    ForwardBuf, Head, LogObserver, Mlp, MlpSelector, Objective, Policy, PolicySet, RayonEvaluator,
    RolloutSpec, SelectMode, Selector, SelectorTask, derive_seed, rng::rng,
};

const SEED: u64 = 42;

fn task() -> SelectorTask {
    let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
    let members = shapes
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let mut m = Mlp::new(3, h, 1, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut rng(100 + i as u64));
            (format!("{h:?}"), m)
        })
        .collect();
    let set = Arc::new(PolicySet::new(members).expect("policy set"));
    SelectorTask::new(
        &caaps_envs::registry(),
        "Pendulum-v1",
        set,
        &CostModel::Thesis,
        RolloutSpec {
            w: 1.0,
            ..Default::default()
        },
        10,
        None,
    )
    .expect("task")
}

struct EpochTimes {
    own: Vec<f64>,
    eval: Vec<f64>,
    /// CPU seconds the process used per wall second of evaluation.
    cores_used: f64,
    state: CemState,
}

/// CPU time (user + system, all threads) of this process in seconds, from
/// `/proc/self/stat` (Linux; `None` elsewhere). Clock ticks are taken as
/// 1/100 s, the Linux default.
fn process_cpu_secs() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn epochs(cem: &Cem<'_>, obj: &dyn Objective, ev: &dyn Evaluator, n: usize) -> EpochTimes {
    let mut state = cem.initial_state(obj.dim()).expect("state");
    let (mut own, mut eval) = (Vec::new(), Vec::new());
    let mut cpu = 0.0;
    for i in 0..n {
        let mut r = rng(derive_seed(SEED, 1, i as u64));
        let t0 = Instant::now();
        let pop = cem.sample_population(&state, &mut r);
        let seeds = cem.evaluation_seeds(pop.len(), &mut r);
        let c1 = process_cpu_secs();
        let t1 = Instant::now();
        let fit = ev.evaluate(obj, &pop, &seeds).expect("evaluate");
        let t2 = Instant::now();
        if let (Some(a), Some(b)) = (c1, process_cpu_secs()) {
            cpu += b - a;
        }
        let st = cem.update(&mut state, &pop, &fit).expect("update");
        let t3 = Instant::now();
        own.push((t1 - t0 + (t3 - t2)).as_secs_f64());
        eval.push((t2 - t1).as_secs_f64());
        eprintln!(
            "  epoch {i}: eval {:.3} s, own {:.3} ms, best {:.1}, mean {:.1}",
            (t2 - t1).as_secs_f64(),
            1e3 * (t1 - t0 + (t3 - t2)).as_secs_f64(),
            st.best,
            st.mean
        );
    }
    let cores_used = cpu / eval.iter().sum::<f64>();
    EpochTimes {
        own,
        eval,
        cores_used,
        state,
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Nanoseconds per call of `f`: the fastest of five runs of about
/// `budget / 5` seconds each (the machine is shared; the minimum is the
/// least disturbed).
fn ns_per(budget: f64, mut f: impl FnMut()) -> f64 {
    let mut n = 1000u64;
    loop {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        if t.elapsed().as_secs_f64() > budget / 5.0 {
            break;
        }
        n *= 4;
    }
    (0..5)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..n {
                f();
            }
            1e9 * t.elapsed().as_secs_f64() / n as f64
        })
        .fold(f64::INFINITY, f64::min)
}

fn peer_steps_per_sec() -> Option<f64> {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let py =
        std::env::var("CAAPS_PEER_PYTHON").unwrap_or(format!("{root}/../peers-venv/bin/python"));
    let script = std::env::var("CAAPS_PEER_SCRIPT")
        .unwrap_or(format!("{root}/scripts/peers/caaps_numpy_peer.py"));
    if !std::path::Path::new(&py).exists() || !std::path::Path::new(&script).exists() {
        return None;
    }
    let out = std::process::Command::new(py)
        .arg(script)
        .arg("Pendulum-v1")
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("  peer says: {}", text.trim());
    // "Pendulum-v1: 12345 meta-policy steps/s"
    text.split_whitespace().nth(1)?.parse().ok()
}

fn main() {
    let n_epochs: usize = std::env::var("CEM_BENCH_EPOCHS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let task = task();
    let obj = task.objective(SelectMode::Argmax);
    let cem = Cem::new(CemConfig::default()).expect("Table A.2");
    let cfg = cem.config().clone();
    let steps_per_epoch = (cfg.samples * task.rollouts * 200) as f64;
    println!(
        "CEM Table A.2 on the CAAPS Pendulum-v1 selector objective: {} samples x {} rollouts x 200 steps = {:.1e} meta-policy steps per epoch, {} selector parameters, {n_epochs} epochs measured",
        cfg.samples,
        task.rollouts,
        steps_per_epoch,
        task.num_params()
    );

    // The two execution paths side by side, on 1 and 2 threads.
    let paths = [
        ("one at a time", Execution::one_at_a_time()),
        ("batched", Execution::default()),
    ];
    // `CEM_BENCH_ONLY=batched` (or `one`) measures one path alone (for a
    // profiler); the comparisons below then need both and are skipped.
    let only = std::env::var("CEM_BENCH_ONLY").ok();
    let mut results = Vec::new();
    for (label, exec) in paths {
        if only.as_deref().is_some_and(|o| !label.starts_with(o)) {
            continue;
        }
        let obj = obj.clone().with_execution(exec).expect("execution");
        for threads in [1usize, 2] {
            eprintln!("{label}, {threads} thread(s):");
            let ev = RayonEvaluator::with_threads(threads).expect("pool");
            let t = epochs(&cem, &obj, &ev, n_epochs);
            let (own, eval) = (mean(&t.own), mean(&t.eval));
            println!(
                "{label:>13}, threads {threads}: epoch {:.3} s (evaluation {:.3} s, trainer's own work {:.3} ms = {:.4}% of the epoch), {:.2} M meta-policy steps/s, {:.2} cores busy during evaluation",
                own + eval,
                eval,
                1e3 * own,
                100.0 * own / (own + eval),
                steps_per_epoch / eval / 1e6,
                t.cores_used
            );
            results.push((label, threads, own, eval, t.state));
        }
    }
    if only.is_some() {
        return;
    }
    for r in &results[1..] {
        assert_eq!(
            r.4, results[0].4,
            "every path and thread count must give the same state ({}, {} threads)",
            r.0, r.1
        );
    }
    let epoch = |label: &str, threads: usize| {
        let r = results
            .iter()
            .find(|r| r.0 == label && r.1 == threads)
            .expect("measured");
        (r.2, r.3)
    };
    let (_, e1) = epoch("one at a time", 1);
    let (_, e2) = epoch("one at a time", 2);
    let (_, b1) = epoch("batched", 1);
    let (o2, b2) = epoch("batched", 2);
    println!(
        "batched against one at a time (same run, same state bit for bit): {:.2}x on 1 thread, {:.2}x on 2 threads; speed-up 1 -> 2 threads: {:.2}x one at a time, {:.2}x batched (machine load average now {})",
        e1 / b1,
        e2 / b2,
        e1 / e2,
        b1 / b2,
        std::fs::read_to_string("/proc/loadavg")
            .ok()
            .and_then(|l| l.split_whitespace().next().map(str::to_string))
            .unwrap_or_else(|| "unknown".into())
    );
    let s2 = &results[0].4;
    // The roofline of a step: the FLOPs the epoch-0 population spends per
    // step (its own usage mix) at the core's measured FMA peak.
    let peak = caaps_core::bench::fma_peak(21, 1e-4);
    let flops_per_step = {
        let st = cem.initial_state(obj.dim()).expect("state");
        let mut r = rng(derive_seed(SEED, 1, 0));
        let pop = cem.sample_population(&st, &mut r);
        let seeds = cem.evaluation_seeds(pop.len(), &mut r);
        let mut agent = task
            .factory
            .build_batch(&pop)
            .expect("batch")
            .expect("the selector factory batches");
        let eps: Vec<BatchEpisode> = seeds
            .iter()
            .enumerate()
            .flat_map(|(group, &s)| {
                (0..task.rollouts).map(move |j| {
                    BatchEpisode::new(
                        group,
                        derive_seed(s, caaps_core::streams::OBJECTIVE_ROLLOUT, j as u64),
                    )
                })
            })
            .collect();
        let stats = run_batch(
            &mut VecEnv::new(task.maker.clone()),
            agent.as_mut(),
            &eps,
            &task.spec,
            256,
        )
        .expect("rollouts");
        let rep = EvalReport::from_episodes(stats);
        println!(
            "epoch-0 population: {:.0} FLOPs per step ({:.0} in policies, {:.0} in the selector), usage {:?}",
            rep.flops_per_step(),
            rep.policy_flops_per_step,
            rep.selector_flops_per_step,
            rep.usage
                .iter()
                .map(|u| (u * 1000.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
        rep.flops_per_step()
    };
    let bound_ns = 1e9 * flops_per_step / peak;
    for (label, threads, _, eval, _) in &results {
        let ns = 1e9 * eval * *threads as f64 / steps_per_epoch;
        println!(
            "{label:>13}, threads {threads}: {ns:.1} ns per step per thread = {:.2}x its FLOP-bound time ({bound_ns:.1} ns at the FMA peak of {:.1} GFLOP/s per core)",
            ns / bound_ns,
            peak / 1e9
        );
    }
    let full = cfg.epochs as f64 * (o2 + e2);
    println!(
        "extrapolated Table A.2 run ({} epochs, {:.0e} steps) on 2 threads: {:.0} s = {:.1} min",
        cfg.epochs,
        cfg.epochs as f64 * steps_per_epoch,
        full,
        full / 60.0
    );

    if std::env::var("CEM_BENCH_FULL").is_ok() {
        // The whole Table A.2 run through core's executor, as a user runs it.
        let ev = RayonEvaluator::with_threads(2).expect("pool");
        let t = Instant::now();
        let out = Executor::new(Cem::new(CemConfig::default()).expect("Table A.2"), SEED)
            .observe(LogObserver::new("cem", 10))
            .run(&BlackBox::new(&obj, &ev))
            .expect("run");
        let secs = t.elapsed().as_secs_f64();
        println!(
            "full Table A.2 run through the executor, 2 threads: {} epochs, {} evaluations, {:.0e} steps in {secs:.1} s = {:.1} min ({:.2} M steps/s); last epoch: {:?}",
            out.iters,
            out.state.evaluations,
            out.state.evaluations as f64 * (task.rollouts * 200) as f64,
            secs / 60.0,
            out.state.evaluations as f64 * (task.rollouts * 200) as f64 / secs / 1e6,
            out.last_metrics.0
        );
    }

    // Per-step breakdown on one thread.
    let set = &task.factory.set;
    let mut env = caaps_envs::registry().make("Pendulum-v1").expect("env");
    env.reset(Some(0));
    let obs = env.obs().to_vec();
    let mut action = [0.0];
    let env_ns = ns_per(0.3, || {
        let s = env.step(black_box(&[0.5])).expect("step");
        if s.truncated {
            env.reset(Some(1));
        }
    });
    let mut policy_ns = Vec::new();
    for k in 0..set.len() {
        let p = set.get(k);
        policy_ns.push((
            set.name(k).to_string(),
            p.flops(),
            ns_per(0.3, || {
                p.act(black_box(&obs), &mut action);
                black_box(action[0]);
            }),
        ));
    }
    let mut sel = MlpSelector::thesis(3, 4);
    let sp: Vec<f64> = s2.mean.clone();
    sel.set_params_flat(&sp).expect("params");
    let mut buf = ForwardBuf::default();
    let mut scores = [0.0f32; 4];
    let sel_ns = ns_per(0.3, || {
        sel.scores(black_box(&obs), &mut buf, &mut scores);
        black_box(scores[0]);
    });
    // A whole meta-policy step as in a rollout, with the final mean as
    // selector.
    let mut meta = task.factory.meta_policy(&s2.mean).expect("meta");
    let mut r = rng(0);
    env.reset(Some(2));
    let mut usage = [0u64; 4];
    let mut o = [0.0; 3];
    let meta_ns = ns_per(0.5, || {
        o.copy_from_slice(env.obs());
        let d = meta.act(&o, &mut action, &mut r);
        usage[d.candidate] += 1;
        if env.step(&action).expect("step").truncated {
            env.reset(Some(3));
        }
    });
    println!(
        "per step (1 thread): env {env_ns:.1} ns, selector ({} FLOPs) {sel_ns:.1} ns",
        sel.flops()
    );
    for (name, flops, ns) in &policy_ns {
        println!(
            "  policy {name:>12} ({flops:>5} FLOPs): {ns:.1} ns ({:.2} GFLOP/s)",
            *flops as f64 / ns
        );
    }
    let total: u64 = usage.iter().sum();
    println!(
        "  meta-policy step with the final mean's selector: {meta_ns:.1} ns (usage {:?}%)",
        usage
            .iter()
            .map(|u| (100 * u / total.max(1)) as u32)
            .collect::<Vec<_>>()
    );

    let ours_1 = steps_per_epoch / b1;
    let ours_2 = steps_per_epoch / b2;
    match peer_steps_per_sec() {
        Some(peer) => println!(
            "numpy peer (1 process): {peer:.0} steps/s; ours batched {ours_1:.0} steps/s on 1 thread = {:.0}x, {ours_2:.0} on 2 threads = {:.0}x (one at a time: {:.0}x on 1 thread)",
            ours_1 / peer,
            ours_2 / peer,
            steps_per_epoch / e1 / peer
        ),
        None => println!("numpy peer not found (set CAAPS_PEER_PYTHON / CAAPS_PEER_SCRIPT)"),
    }
}
