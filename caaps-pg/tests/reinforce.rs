//! REINFORCE on a selector task whose right answer is known.

mod common;

use caaps_core::{Executor, JsonlObserver};
use caaps_pg::config::Baseline;
use caaps_pg::{Reinforce, ReinforceConfig};
use common::{sign_accuracy, sign_task};

fn run(cfg: ReinforceConfig, seed: u64) -> f64 {
    let task = sign_task(1);
    let out = Executor::new(Reinforce::new(cfg).unwrap(), seed)
        .run(&task)
        .unwrap();
    sign_accuracy(&out.state.selector)
}

#[test]
fn converges_on_the_sign_task_over_seeds() {
    let cfg = ReinforceConfig {
        iterations: 60,
        episodes_per_iter: 8,
        ..Default::default()
    };
    let acc: Vec<f64> = (0..8).map(|s| run(cfg.clone(), s)).collect();
    let ok = acc.iter().filter(|a| **a >= 0.95).count();
    eprintln!("value baseline: accuracy per seed {acc:?}, {ok}/8 converged");
    assert!(ok >= 7, "{acc:?}");
}

#[test]
fn every_baseline_learns_and_runs_are_deterministic() {
    for b in [Baseline::None, Baseline::Mean, Baseline::Value] {
        let cfg = ReinforceConfig {
            iterations: 60,
            baseline: b,
            ..Default::default()
        };
        let a = run(cfg.clone(), 3);
        assert!(a >= 0.9, "{b:?}: accuracy {a}");
        assert_eq!(a, run(cfg, 3));
    }
}

#[test]
fn resume_gives_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    let task = sign_task(1);
    let cfg = ReinforceConfig {
        iterations: 6,
        ..Default::default()
    };
    let full = Executor::new(Reinforce::new(cfg.clone()).unwrap(), 9)
        .run(&task)
        .unwrap()
        .state;
    let ck = dir.path().join("ck.json");
    Executor::new(Reinforce::new(cfg.clone()).unwrap(), 9)
        .max_iters(3)
        .checkpoint(&ck, 1)
        .observe(JsonlObserver::new(dir.path().join("m.jsonl")))
        .run(&task)
        .unwrap();
    let rest = Executor::new(Reinforce::new(cfg).unwrap(), 9)
        .checkpoint(&ck, 1)
        .run(&task)
        .unwrap()
        .state;
    assert_eq!(
        serde_json::to_string(&rest).unwrap(),
        serde_json::to_string(&full).unwrap()
    );
}

/// How often REINFORCE converges on the sign task, per baseline, over 20
/// seeds: the table of docs/RESULTS.md ("REINFORCE and the hybrid"), which
/// this test checks exactly (the runs are deterministic). Ignored because
/// it takes minutes in a debug build: `cargo test -p caaps-pg --release
/// --test reinforce -- --ignored --nocapture`
#[test]
#[ignore = "minutes in a debug build; run with --release -- --ignored"]
fn convergence_rate_over_20_seeds() {
    // (baseline, iterations, seeds out of 20 reaching 95% accuracy)
    let documented = [
        (Baseline::None, 30, 13),
        (Baseline::None, 60, 19),
        (Baseline::Mean, 30, 19),
        (Baseline::Mean, 60, 20),
        (Baseline::Value, 30, 20),
        (Baseline::Value, 60, 20),
    ];
    let mut measured = Vec::new();
    for b in [Baseline::None, Baseline::Mean, Baseline::Value] {
        for iterations in [30, 60] {
            let cfg = ReinforceConfig {
                iterations,
                baseline: b,
                ..Default::default()
            };
            let ok = (0..20).filter(|s| run(cfg.clone(), *s) >= 0.95).count();
            eprintln!(
                "{b:?} baseline, {iterations} iterations of 8 episodes: {ok}/20 seeds reach 95% accuracy"
            );
            measured.push((b, iterations, ok));
        }
    }
    assert_eq!(
        measured, documented,
        "docs/RESULTS.md's table is out of date"
    );
}
