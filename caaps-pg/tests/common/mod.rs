//! A selector task whose right answer is known: candidate A (action +1) is
//! right for x > 0, candidate B (action -1) for x < 0.
#![allow(dead_code)]

use std::sync::Arc;

pub use caaps_core::testing::{SignEnv, constant_policy};

use caaps_core::{CostModel, MlpSelector, PolicySet, RolloutSpec, Selector, SelectorTask};

/// The task: candidates A (+1) and B (-1), equal cost, `w = 0`.
pub fn sign_task(rollouts: usize) -> SelectorTask {
    let reg = caaps_core::testing::sign_registry();
    let set = PolicySet::new(vec![
        ("A".into(), constant_policy(&[], 1.0)),
        ("B".into(), constant_policy(&[], -1.0)),
    ])
    .unwrap();
    SelectorTask::new(
        &reg,
        SignEnv::ID,
        Arc::new(set),
        &CostModel::Thesis,
        RolloutSpec::default(),
        rollouts,
        None,
    )
    .unwrap()
}

/// Fraction of a grid of x in [-1, 1] on which the argmax selector picks
/// the right candidate.
pub fn sign_accuracy(sel: &MlpSelector) -> f64 {
    let mut buf = caaps_core::ForwardBuf::default();
    let mut s = [0.0f32; 2];
    let n = 200;
    let mut ok = 0;
    for i in 0..n {
        let x = -1.0 + (i as f64 + 0.5) * 2.0 / n as f64;
        sel.scores(&[x], &mut buf, &mut s);
        let pick = caaps_core::math::argmax(&s);
        if (x > 0.0 && pick == 0) || (x < 0.0 && pick == 1) {
            ok += 1;
        }
    }
    ok as f64 / n as f64
}
