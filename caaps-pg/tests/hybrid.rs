//! The CEM-RL style hybrid on the selector task whose answer is known.

mod common;

use caaps_core::Executor;
use caaps_pg::{Hybrid, HybridConfig, PgError};

/// A field name and a change that makes the config invalid in it.
type Case<C> = (&'static str, Box<dyn Fn(&mut C)>);
use common::{sign_accuracy, sign_task};

#[test]
fn solves_the_sign_task_deterministically_and_resumes() {
    let task = sign_task(2);
    let cfg = HybridConfig::default();
    let run = |iters: Option<usize>, ck: Option<&std::path::Path>| {
        let mut e = Executor::new(Hybrid::new(cfg.clone()).unwrap(), 4);
        if let Some(n) = iters {
            e = e.max_iters(n);
        }
        if let Some(p) = ck {
            e = e.checkpoint(p, 1);
        }
        e.run(&task).unwrap()
    };
    let full = run(Some(10), None);
    let sel = task
        .factory
        .selector(Hybrid::solution(&full.state))
        .unwrap();
    let acc = sign_accuracy(&sel);
    assert!(acc >= 0.95, "accuracy {acc}");
    // resume: 5 generations, then the rest from the checkpoint
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck.json");
    run(Some(5), Some(&ck));
    let rest = run(Some(10), Some(&ck));
    assert_eq!(
        serde_json::to_string(&rest.state).unwrap(),
        serde_json::to_string(&full.state).unwrap()
    );
    // the same on two threads
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let two = pool.install(|| run(Some(10), None));
    assert_eq!(two.state, full.state);
}

#[test]
fn hybrid_rejections_name_their_field() {
    let cases: Vec<Case<HybridConfig>> = vec![
        ("rl_fraction", Box::new(|c| c.rl_fraction = 1.5)),
        ("pg_steps", Box::new(|c| c.pg_steps = 0)),
        ("learning_rate", Box::new(|c| c.pg.learning_rate = 0.0)),
        ("temperature", Box::new(|c| c.pg.temperature = -1.0)),
        (
            "episodes_per_iter",
            Box::new(|c| c.pg.episodes_per_iter = 0),
        ),
        ("elites", Box::new(|c| c.cem.elites = 1000)),
        ("samples", Box::new(|c| c.cem.samples = 0)),
    ];
    for (field, f) in cases {
        let mut c = HybridConfig::default();
        f(&mut c);
        let e: PgError = c.validate().unwrap_err();
        assert_eq!(e.field(), Some(field), "{e}");
        assert!(Hybrid::new(c).is_err());
    }
}

/// Sample efficiency on the sign task: environment steps until the
/// deployed (argmax) selector is right on 95% of the inputs, for CEM alone,
/// REINFORCE alone and the hybrid, over 10 seeds: the medians docs/RESULTS.md
/// gives ("REINFORCE and the hybrid"), which this test checks exactly (the
/// runs are deterministic). Ignored because it takes minutes in a debug
/// build: `cargo test -p caaps-pg --release --test hybrid -- --ignored --nocapture`
#[test]
#[ignore = "minutes in a debug build; run with --release -- --ignored"]
fn steps_to_solve_the_sign_task() {
    use caaps_cem::{Cem, CemConfig};
    use caaps_core::{BlackBox, SelectMode, SerialEvaluator};
    use caaps_pg::{Reinforce, ReinforceConfig};
    let task = sign_task(2);
    let cem_cfg = CemConfig {
        samples: 20,
        elites: 5,
        init_var: 1.0,
        ..CemConfig::default()
    };
    let objective = task.objective(SelectMode::Argmax);
    let first = |per_iter: usize, acc_after: &dyn Fn(usize) -> f64| -> Option<usize> {
        (1..=40)
            .find(|k| acc_after(*k) >= 0.95)
            .map(|k| k * per_iter)
    };
    let mut rows = Vec::new();
    for seed in 0..10u64 {
        let cem = first(20 * 2 * 20, &|k| {
            let c = Cem::new(CemConfig {
                epochs: k,
                ..cem_cfg.clone()
            })
            .unwrap();
            let out = Executor::new(c, seed)
                .run(&BlackBox::new(&objective, &SerialEvaluator))
                .unwrap();
            sign_accuracy(&task.factory.selector(&out.state.mean).unwrap())
        });
        let rf = first(8 * 20, &|k| {
            let cfg = ReinforceConfig {
                iterations: k,
                ..Default::default()
            };
            let out = Executor::new(Reinforce::new(cfg).unwrap(), seed)
                .run(&task)
                .unwrap();
            sign_accuracy(&out.state.selector)
        });
        let hy = first(20 * 2 * 20 + 10 * 2 * 2 * 20, &|k| {
            // CAAPS_HYBRID may hold a JSON HybridConfig to try variants
            let mut cfg: HybridConfig = std::env::var("CAAPS_HYBRID")
                .ok()
                .map(|j| serde_json::from_str(&j).unwrap())
                .unwrap_or_default();
            cfg.cem = CemConfig {
                epochs: k,
                ..cem_cfg.clone()
            };
            let out = Executor::new(Hybrid::new(cfg).unwrap(), seed)
                .run(&task)
                .unwrap();
            sign_accuracy(&task.factory.selector(Hybrid::solution(&out.state)).unwrap())
        });
        eprintln!(
            "seed {seed}: steps to 95% accuracy: CEM {cem:?}, REINFORCE {rf:?}, hybrid {hy:?}"
        );
        rows.push((cem, rf, hy));
    }
    let med = |mut v: Vec<usize>| {
        v.sort();
        v.get(v.len() / 2).copied()
    };
    eprintln!(
        "solved: CEM {}/10 (median {:?}), REINFORCE {}/10 (median {:?}), hybrid {}/10 (median {:?})",
        rows.iter().filter(|r| r.0.is_some()).count(),
        med(rows.iter().filter_map(|r| r.0).collect()),
        rows.iter().filter(|r| r.1.is_some()).count(),
        med(rows.iter().filter_map(|r| r.1).collect()),
        rows.iter().filter(|r| r.2.is_some()).count(),
        med(rows.iter().filter_map(|r| r.2).collect()),
    );
    if std::env::var_os("CAAPS_HYBRID").is_none() {
        let medians = (
            med(rows.iter().filter_map(|r| r.0).collect()),
            med(rows.iter().filter_map(|r| r.1).collect()),
            med(rows.iter().filter_map(|r| r.2).collect()),
        );
        // CEM, REINFORCE, hybrid: docs/RESULTS.md's medians.
        assert_eq!(
            medians,
            (Some(3200), Some(480), Some(3200)),
            "docs/RESULTS.md's medians are out of date"
        );
    }
}

/// An evaluator that serves [`caaps_core::Evaluator::gather`] as a
/// distributed one would: in blocks of 1, 2, 3, ... items, computed last
/// block first, each item through its bytes, counting the calls.
struct Blocks {
    calls: std::sync::atomic::AtomicUsize,
}

impl caaps_core::Evaluator for Blocks {
    fn evaluate(
        &self,
        objective: &dyn caaps_core::Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> caaps_core::Result<Vec<f64>> {
        caaps_core::SerialEvaluator.evaluate(objective, population, seeds)
    }
    fn workers(&self) -> usize {
        1
    }
    fn gather(
        &self,
        n: usize,
        run: &caaps_core::ItemBlock<'_>,
    ) -> caaps_core::Result<Vec<Vec<u8>>> {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut ranges = Vec::new();
        let (mut at, mut len) = (0, 1);
        while at < n {
            ranges.push(at..(at + len).min(n));
            at += len;
            len += 1;
        }
        let mut parts = Vec::new();
        for r in ranges.into_iter().rev() {
            parts.push(run(r)?);
        }
        Ok(parts.into_iter().rev().flatten().collect())
    }
}

#[test]
fn population_work_goes_through_the_evaluator_to_the_same_bits() {
    let task = sign_task(2);
    let mut cfg = HybridConfig::default();
    cfg.cem.samples = 9;
    cfg.cem.elites = 3;
    let local = Executor::new(Hybrid::new(cfg.clone()).unwrap(), 6)
        .max_iters(3)
        .run(&task)
        .unwrap();
    let blocks = Blocks {
        calls: Default::default(),
    };
    let split = Executor::new(Hybrid::new(cfg.clone()).unwrap().with_evaluator(&blocks), 6)
        .max_iters(3)
        .run(&task)
        .unwrap();
    // two collective steps a generation: the gradient members, then every
    // member's evaluation
    assert_eq!(
        blocks.calls.load(std::sync::atomic::Ordering::Relaxed),
        2 * 3
    );
    assert_eq!(split.state, local.state);
    assert_eq!(
        serde_json::to_string(&split.state).unwrap(),
        serde_json::to_string(&local.state).unwrap()
    );
    assert_eq!(split.last_metrics, local.last_metrics);

    // an evaluator's error ends the generation with that error
    struct Broken;
    impl caaps_core::Evaluator for Broken {
        fn evaluate(
            &self,
            _: &dyn caaps_core::Objective,
            _: &[Vec<f64>],
            _: &[u64],
        ) -> caaps_core::Result<Vec<f64>> {
            unreachable!("the hybrid evaluates through gather")
        }
        fn workers(&self) -> usize {
            1
        }
        fn gather(
            &self,
            _: usize,
            _: &caaps_core::ItemBlock<'_>,
        ) -> caaps_core::Result<Vec<Vec<u8>>> {
            Err(caaps_core::CoreError::External(
                "MPI rank 2 of 3: environment reset failed".into(),
            ))
        }
    }
    let e = Executor::new(Hybrid::new(cfg).unwrap().with_evaluator(&Broken), 6)
        .max_iters(1)
        .run(&task)
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .contains("MPI rank 2 of 3: environment reset failed"),
        "{e}"
    );
}
