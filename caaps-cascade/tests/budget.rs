//! The budget-conditioned selector: its input, range checks, training on a
//! task where any budget can be realised, the curve, and model files.

mod common;

use caaps_cascade::{
    BudgetConfig, BudgetSelector, BudgetTask, CascadeError, evaluate_budget_curve, load_budget,
    train_budget,
};
use caaps_cem::CemConfig;
use caaps_core::model::ModelMeta;
use caaps_core::{Objective, RolloutSpec, Selector};
use common::{seeds, sign_task};

fn cfg() -> BudgetConfig {
    BudgetConfig {
        budget_min: 0.2,
        budget_max: 0.8,
        hidden: Some(vec![4]),
        count_selector: false,
        gap_penalty: 100.0,
        curve_points: 4,
        ..Default::default()
    }
}

#[test]
fn the_budget_is_an_input_in_the_trained_range() {
    let mut s = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.6, None);
    assert_eq!(s.obs_dim(), 1);
    assert_eq!(s.num_candidates(), 2);
    assert_eq!(s.num_params(), 2 * 2 + 2 + 2);
    s.set_budget(0.2).unwrap();
    assert_eq!(s.feature(), -1.0);
    s.set_budget(0.6).unwrap();
    assert!((s.feature() - 1.0).abs() < 1e-12);
    let e = s.set_budget(0.7).unwrap_err();
    assert!(matches!(e, CascadeError::BudgetOutsideRange { .. }), "{e}");
    // net weights zero: scores are minus the price times the FLOPs fraction
    let mut p = vec![0.0; s.num_params()];
    p[2] = 1.0; // weight of the budget feature on candidate 0's score
    p[6] = 0.0f64.ln().max(-30.0); // theta_a: price ~ 0
    s.set_params_flat(&p).unwrap();
    let mut sc = [0.0f32; 2];
    s.set_budget(0.2).unwrap();
    s.scores(&[0.0], &mut Default::default(), &mut sc);
    assert!((sc[0] + 1.0).abs() < 1e-6 && sc[1].abs() < 1e-6, "{sc:?}");
    assert!(s.set_params_flat(&[0.0; 3]).is_err());
}

#[test]
fn one_selector_tracks_every_budget_of_its_range() {
    let task = sign_task(RolloutSpec::default(), 8);
    let cem = CemConfig::default()
        .samples(60)
        .elites(10)
        .epochs(40)
        .init_var(1.0);
    let t = train_budget(&cfg(), &task, &cem, 1, None, None).unwrap();
    let curve = evaluate_budget_curve(&t, &task, &cfg().curve_budgets(), &seeds(40)).unwrap();
    for p in &curve.points {
        eprintln!(
            "budget {:.2}: realised {:.3} ({:+.1}%), return {:.2}, usage {:?}",
            p.budget,
            p.realised,
            100.0 * p.relative_gap,
            p.task_return.mean,
            p.usage
        );
    }
    assert!(
        curve.max_relative_gap() < 0.05,
        "{}",
        curve.max_relative_gap()
    );
    // realised cost grows with the budget
    for w in curve.points.windows(2) {
        assert!(w[1].realised > w[0].realised);
    }
    assert!(
        curve
            .to_markdown(&["A".into(), "B".into()])
            .contains("| 0.200 |")
    );
    // outside the trained range is an error, not an extrapolation
    assert!(evaluate_budget_curve(&t, &task, &[0.9], &seeds(2)).is_err());
}

#[test]
fn training_does_not_depend_on_the_thread_count() {
    let task = sign_task(RolloutSpec::default(), 2);
    let cem = CemConfig::default().samples(8).elites(2).epochs(2);
    let run = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| train_budget(&cfg(), &task, &cem, 5, None, None).unwrap())
    };
    assert_eq!(run(1).selector, run(2).selector);
}

#[test]
fn the_objective_penalises_the_gap() {
    let task = sign_task(RolloutSpec::default(), 4);
    let bt = BudgetTask::new(&cfg(), &task).unwrap();
    let obj = bt.objective();
    // budgets are stratified over the range
    let b: Vec<f64> = (0..4).map(|j| obj.budget_of(3, j)).collect();
    for (j, x) in b.iter().enumerate() {
        let lo = 0.2 + 0.6 * j as f64 / 4.0;
        assert!(*x >= lo && *x < lo + 0.15, "{b:?}");
    }
    // zero weights, price 1: always the cheap candidate, realised 1/16,
    // far below every budget: the penalty dominates
    let zero = vec![0.0; obj.dim()];
    let f = obj.fitness(&zero, 3).unwrap();
    assert!(f < -50.0, "{f}");
}

#[test]
fn budget_selectors_round_trip_through_model_files() {
    let dir = tempfile::tempdir().unwrap();
    let task = sign_task(RolloutSpec::default(), 2);
    let cem = CemConfig::default().samples(8).elites(2).epochs(2);
    let t = train_budget(&cfg(), &task, &cem, 2, None, None).unwrap();
    let f = dir.path().join("budget.safetensors");
    t.save(&f, &ModelMeta::default()).unwrap();
    let back = load_budget(&f).unwrap();
    assert_eq!(back.selector, t.selector);
    assert_eq!(back.cfg.budget_max, 0.8);
    let b = cfg().curve_budgets();
    let s = seeds(5);
    assert_eq!(
        evaluate_budget_curve(&t, &task, &b, &s).unwrap(),
        evaluate_budget_curve(&back, &task, &b, &s).unwrap()
    );
    // a plain selector file is not a budget selector
    let plain = dir.path().join("plain.safetensors");
    caaps_core::model::save_selector(&plain, &task.factory.template, &ModelMeta::default())
        .unwrap();
    assert!(load_budget(&plain).is_err());
}

/// Runs `steps` choices of `s` (argmax of its scores, then `observe`) and
/// returns the average FLOPs fraction spent per step.
fn paced_spend(s: &mut BudgetSelector, steps: usize) -> f64 {
    s.begin_episode();
    let frac = s.flops_frac().to_vec();
    let (mut spent, mut sc) = (0.0, [0.0f32; 2]);
    for _ in 0..steps {
        s.scores(&[0.0], &mut Default::default(), &mut sc);
        let k = usize::from(sc[1] > sc[0]);
        spent += frac[k];
        s.observe(k, true);
    }
    spent / steps as f64
}

#[test]
fn pacing_makes_the_realised_cost_track_the_budget() {
    // The network prefers the dear candidate everywhere (bias +1 on its
    // score); at the base price 1 it wins, so without pacing the selector
    // spends the whole largest candidate at every budget.
    let base = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.8, None);
    let mut p = vec![0.0; base.num_params()];
    p[5] = 1.0; // bias of candidate 1's score (weights 0..4, biases 4..6)
    let mut fixed = base.clone();
    fixed.set_params_flat(&p).unwrap();
    for b in [0.3, 0.5, 0.7] {
        fixed.set_budget(b).unwrap();
        assert_eq!(paced_spend(&mut fixed, 400), 1.0);
    }
    // With pacing the price rises while the episode overspends, and the
    // average spend settles on the request.
    let mut paced = base.with_pacing(1.0, 10.0, 0.0).unwrap();
    paced.set_params_flat(&p).unwrap();
    for b in [0.3, 0.5, 0.7] {
        paced.set_budget(b).unwrap();
        let c = paced_spend(&mut paced, 400);
        assert!((c - b).abs() / b < 0.05, "budget {b}: spent {c}");
        assert!(paced.overspend().abs() < 20.0, "{}", paced.overspend());
    }
    // begin_episode clears the pacing state
    paced.begin_episode();
    assert_eq!(paced.overspend(), 0.0);
    // bad pacing settings are refused with their field's name
    let e = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.8, None)
        .with_pacing(-1.0, 10.0, 0.0)
        .unwrap_err();
    assert!(e.to_string().contains("pacing_gain"), "{e}");
    let bad = BudgetConfig {
        pacing_horizon: 0.0,
        ..cfg()
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("pacing_horizon")
    );
}
