//! Switching control (thesis future work 6): core's switching penalty and
//! minimum dwell reduce switches, for the plain selector and for both
//! variants of this crate. On the sign task the best policy without them
//! switches about every other step (the right candidate changes with the
//! i.i.d. sign of `x`).

mod common;

use caaps_cascade::{
    BudgetConfig, CascadeConfig, CascadeTrainer, evaluate_budget_curve, train_budget, train_cascade,
};
use caaps_cem::{Cem, CemConfig};
use caaps_core::{
    Agent, BlackBox, EvalReport, Executor, RolloutSpec, SelectMode, SelectorTask, SerialEvaluator,
    evaluate,
};
use common::{seeds, sign_task};

fn cem() -> CemConfig {
    CemConfig::default()
        .samples(30)
        .elites(6)
        .epochs(8)
        .init_var(1.0)
}

fn spec(penalty: f64) -> RolloutSpec {
    RolloutSpec {
        w: 0.1,
        switch_penalty: penalty,
        ..Default::default()
    }
}

fn plain(task: &SelectorTask, dwell: usize) -> EvalReport {
    let obj = task.objective(SelectMode::Argmax);
    let out = Executor::new(Cem::new(cem()).unwrap(), 1)
        .run(&BlackBox::new(&obj, &SerialEvaluator))
        .unwrap();
    let params = out.state.mean.clone();
    let mut f = task.factory.clone();
    f.min_dwell = dwell;
    evaluate(
        &task.maker,
        || Ok(Box::new(f.meta_policy(&params)?) as Box<dyn Agent>),
        &seeds(30),
        &task.spec,
    )
    .unwrap()
}

#[test]
fn penalty_and_dwell_reduce_switches_of_the_plain_selector() {
    let free = plain(&sign_task(spec(0.0), 4), 1);
    let penalised = plain(&sign_task(spec(2.0), 4), 1);
    let dwell = plain(&sign_task(spec(0.0), 4), 4);
    eprintln!(
        "plain: switches/step free {:.3}, penalised {:.3}, dwell 4 {:.3}",
        free.switches_per_step, penalised.switches_per_step, dwell.switches_per_step
    );
    assert!(free.switches_per_step > 0.35);
    assert!(penalised.switches_per_step < 0.5 * free.switches_per_step);
    assert!(dwell.switches_per_step <= 0.25 + 1e-9);
    // held steps do not run the selector
    assert!(dwell.selector_flops_per_step < free.selector_flops_per_step);
}

fn cascade(penalty: f64, dwell: usize) -> EvalReport {
    let task = sign_task(spec(penalty), 4);
    let cfg = CascadeConfig {
        gate_hidden: vec![],
        min_dwell: dwell,
        ..Default::default()
    };
    let t = train_cascade(&cfg, &task, &CascadeTrainer::Cem(cem()), 1, None, None).unwrap();
    t.evaluate(&task.maker, &seeds(30), &task.spec).unwrap()
}

#[test]
fn penalty_and_dwell_reduce_switches_of_the_cascade() {
    let free = cascade(0.0, 1);
    let penalised = cascade(2.0, 1);
    let dwell = cascade(0.0, 4);
    eprintln!(
        "cascade: switches/step free {:.3}, penalised {:.3}, dwell 4 {:.3}",
        free.switches_per_step, penalised.switches_per_step, dwell.switches_per_step
    );
    assert!(free.switches_per_step > 0.35);
    assert!(penalised.switches_per_step < 0.5 * free.switches_per_step);
    assert!(dwell.switches_per_step <= 0.25 + 1e-9);
    // held steps run neither the cheaper stages nor the gates
    assert!(dwell.selector_flops_per_step < free.selector_flops_per_step);
}

#[test]
fn the_dwell_bounds_switches_of_the_budget_selector() {
    let task = sign_task(RolloutSpec::default(), 4);
    let mk = |d| BudgetConfig {
        budget_min: 0.3,
        budget_max: 0.7,
        hidden: Some(vec![4]),
        count_selector: false,
        min_dwell: d,
        curve_points: 3,
        ..Default::default()
    };
    let c = CemConfig::default()
        .samples(20)
        .elites(4)
        .epochs(4)
        .init_var(1.0);
    for d in [1, 5] {
        let t = train_budget(&mk(d), &task, &c, 3, None, None).unwrap();
        let curve = evaluate_budget_curve(&t, &task, &mk(d).curve_budgets(), &seeds(20)).unwrap();
        for p in &curve.points {
            eprintln!(
                "budget dwell {d}: b {:.2} switches/step {:.3}",
                p.budget, p.switches_per_step
            );
            if d == 5 {
                assert!(p.switches_per_step <= 0.2 + 1e-9);
            }
        }
    }
}
