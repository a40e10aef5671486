//! A task whose right cascade is known: `x ~ U(-1, 1)` at every step, the
//! reward is 1 when the action has the sign of `x`. The cheap candidate
//! (linear, 2 FLOPs) always says +1, the expensive one (`[8]`, 32 FLOPs)
//! always says -1. So the right cascade runs the cheap stage and escalates
//! exactly when `x < 0`; a plain selector picks B exactly when `x < 0`.
#![allow(dead_code)]

use std::sync::Arc;

pub use caaps_core::testing::{SignEnv, constant_policy};

use caaps_core::{CostModel, EnvRegistry, PolicySet, RolloutSpec, SelectorTask};

pub const STEPS: usize = SignEnv::STEPS;

pub fn registry() -> EnvRegistry {
    caaps_core::testing::sign_registry()
}

pub fn sign_set() -> Arc<PolicySet> {
    Arc::new(
        PolicySet::new(vec![
            ("cheap+1".into(), constant_policy(&[], 1.0)),
            ("dear-1".into(), constant_policy(&[8], -1.0)),
        ])
        .unwrap(),
    )
}

/// The sign task with linear FLOPs costs (p = 1/16 and 1).
pub fn sign_task(spec: RolloutSpec, rollouts: usize) -> SelectorTask {
    SelectorTask::new(
        &registry(),
        SignEnv::ID,
        sign_set(),
        &CostModel::Linear,
        spec,
        rollouts,
        None,
    )
    .unwrap()
}

/// Seeds for evaluation episodes.
pub fn seeds(n: u64) -> Vec<u64> {
    (0..n)
        .map(|i| caaps_core::derive_seed(4242, 1, i))
        .collect()
}
