//! Same seed, same bits: with 1 and 2 threads, and across a run killed
//! half-way and resumed from its checkpoint.

use std::sync::Arc;

use caaps_cem::{Cem, CemConfig, CemState, EliteWeights, NoiseSchedule};
use caaps_core::{
    Activation, BlackBox, CoreError, CostModel, Evaluator, Executor, FnObjective, Head,
    JsonlObserver, Metrics, Mlp, Objective, Observer, PolicySet, RayonEvaluator, RolloutSpec,
    SelectMode, SelectorTask, rng::rng,
};
use rand::RngExt;

/// A sphere observed through noise that depends on the seed: the result
/// depends on which seed each member gets.
fn noisy_sphere(dim: usize) -> FnObjective<impl Fn(&[f64], u64) -> f64 + Sync> {
    FnObjective::new(dim, |x: &[f64], seed| {
        let mut r = rng(seed);
        -x.iter().map(|v| (v - 1.0).powi(2)).sum::<f64>() + 0.1 * r.random::<f64>()
    })
}

fn all_options() -> CemConfig {
    CemConfig::default()
        .samples(40)
        .elites(8)
        .epochs(8)
        .weights(EliteWeights::Log)
        .antithetic(true)
        .elitism(true)
        .keep_best(true)
        .var_floor(1e-6)
        .noise(Some(NoiseSchedule::szita_lorincz()))
}

fn run(cfg: CemConfig, obj: &dyn Objective, ev: &dyn Evaluator, seed: u64) -> (CemState, Metrics) {
    let out = Executor::new(Cem::new(cfg).unwrap(), seed)
        .run(&BlackBox::new(obj, ev))
        .unwrap();
    (out.state, out.last_metrics)
}

/// The four thesis candidate shapes on Pendulum-v1, random weights.
fn pendulum_task(rollouts: usize) -> SelectorTask {
    let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
    let members = shapes
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let mut m = Mlp::new(3, h, 1, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut rng(i as u64));
            (format!("{h:?}"), m)
        })
        .collect();
    let set = Arc::new(PolicySet::new(members).unwrap());
    SelectorTask::new(
        &caaps_envs::registry(),
        "Pendulum-v1",
        set,
        &CostModel::Thesis,
        RolloutSpec {
            w: 1.0,
            ..Default::default()
        },
        rollouts,
        None,
    )
    .unwrap()
}

#[test]
fn one_and_two_threads_agree() {
    let one = RayonEvaluator::with_threads(1).unwrap();
    let two = RayonEvaluator::with_threads(2).unwrap();
    assert_eq!(two.workers(), 2);
    let obj = noisy_sphere(6);
    for cfg in [
        CemConfig::default().samples(40).elites(8).epochs(8),
        all_options(),
        all_options().common_random_numbers(true),
    ] {
        let a = run(cfg.clone(), &obj, &one, 3);
        let b = run(cfg.clone(), &obj, &two, 3);
        assert_eq!(a, b);
        // and the seed matters
        assert_ne!(a.0, run(cfg, &obj, &two, 4).0);
    }

    // the CAAPS selector objective on Pendulum-v1
    let task = pendulum_task(2);
    let obj = task.objective(SelectMode::Argmax);
    let cfg = CemConfig::default().samples(16).elites(4).epochs(2);
    let a = run(cfg.clone(), &obj, &one, 11);
    let b = run(cfg, &obj, &two, 11);
    assert_eq!(a, b);
    assert_eq!(a.0.dim(), task.num_params());
}

/// Stops the run with an error at iteration `at`, like a kill after the
/// checkpoint of the iterations before it.
struct KillAt(usize);
impl Observer for KillAt {
    fn iteration(&mut self, iter: usize, _: &Metrics) -> caaps_core::Result<()> {
        if iter == self.0 {
            Err(CoreError::config("killed", "by the test"))
        } else {
            Ok(())
        }
    }
}

#[test]
fn killed_and_resumed_equals_uninterrupted() {
    let dir = tempfile::tempdir().unwrap();
    let obj = noisy_sphere(5);
    let ev = RayonEvaluator::with_threads(2).unwrap();
    for (k, cfg) in [
        CemConfig::default().samples(30).elites(5).epochs(9),
        all_options().epochs(9).common_random_numbers(true),
    ]
    .into_iter()
    .enumerate()
    {
        let full = run(cfg.clone(), &obj, &ev, 5);
        let ck = dir.path().join(format!("cem{k}.json"));
        let jl = dir.path().join(format!("cem{k}.jsonl"));
        // killed during epoch 5 (0-based); the checkpoint holds epochs 0-3
        let killed = Executor::new(Cem::new(cfg.clone()).unwrap(), 5)
            .checkpoint(&ck, 2)
            .observe(JsonlObserver::new(&jl))
            .observe(KillAt(5))
            .run(&BlackBox::new(&obj, &ev));
        assert!(killed.is_err());
        let (next, saved): (usize, CemState) = caaps_core::trainer::read_checkpoint(&ck).unwrap();
        assert_eq!((next, saved.epoch), (4, 4));
        let resumed = Executor::new(Cem::new(cfg.clone()).unwrap(), 5)
            .checkpoint(&ck, 2)
            .observe(JsonlObserver::new(&jl))
            .run(&BlackBox::new(&obj, &ev))
            .unwrap();
        assert_eq!(resumed.iters, 9);
        assert_eq!((resumed.state, resumed.last_metrics), full);
        let lines = std::fs::read_to_string(&jl).unwrap();
        assert_eq!(lines.lines().count(), 9);
        // another configuration refuses the checkpoint
        assert!(
            Executor::new(Cem::new(cfg.samples(32)).unwrap(), 5)
                .checkpoint(&ck, 2)
                .run(&BlackBox::new(&obj, &ev))
                .is_err()
        );
    }
}

#[test]
fn metrics_per_epoch() {
    let obj = noisy_sphere(3);
    let (state, m) = run(all_options(), &obj, &caaps_core::SerialEvaluator, 1);
    let names: Vec<&str> = m.0.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "best",
            "mean",
            "elite_mean",
            "mean_var",
            "noise",
            "best_so_far"
        ]
    );
    assert!(m.get("best").unwrap() >= m.get("elite_mean").unwrap());
    assert!(m.get("elite_mean").unwrap() >= m.get("mean").unwrap());
    assert_eq!(m.get("mean_var"), Some(state.mean_var()));
    // Szita & Lorincz at t = 7: 5 - 0.7
    assert!((m.get("noise").unwrap() - 4.3).abs() < 1e-12);
    assert_eq!(m.get("best_so_far"), state.best.as_ref().map(|b| b.fitness));
    assert_eq!(state.evaluations, 8 * 40);
    let (_, plain) = run(
        CemConfig::default().samples(10).elites(2).epochs(1),
        &obj,
        &caaps_core::SerialEvaluator,
        1,
    );
    assert_eq!(plain.0.len(), 4);
}
