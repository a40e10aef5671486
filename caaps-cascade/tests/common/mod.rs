//! A task whose right cascade is known: `x ~ U(-1, 1)` at every step, the
//! reward is 1 when the action has the sign of `x`. The cheap candidate
//! (linear, 2 FLOPs) always says +1, the expensive one (`[8]`, 32 FLOPs)
//! always says -1. So the right cascade runs the cheap stage and escalates
//! exactly when `x < 0`; a plain selector picks B exactly when `x < 0`.
#![allow(dead_code)]

use std::sync::Arc;

use caaps_core::rng::{Rng, rng};
use caaps_core::{
    Activation, CostModel, Env, EnvRegistry, Head, Mlp, PolicySet, RolloutSpec, SelectorTask,
    Space, Step,
};
use rand::RngExt;

pub const STEPS: usize = 20;

pub struct SignEnv {
    obs_space: Space,
    act_space: Space,
    rng: Rng,
    x: [f64; 1],
    t: usize,
}

impl SignEnv {
    pub const ID: &'static str = "Sign-v0";
    pub fn new() -> Self {
        SignEnv {
            obs_space: Space::uniform_box(1, -1.0, 1.0),
            act_space: Space::uniform_box(1, -1.0, 1.0),
            rng: rng(0),
            x: [0.0],
            t: 0,
        }
    }
}

impl Env for SignEnv {
    fn id(&self) -> &str {
        Self::ID
    }
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(STEPS)
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(s) = seed {
            self.rng = rng(s);
        }
        self.t = 0;
        self.x[0] = self.rng.random::<f64>() * 2.0 - 1.0;
        &self.x
    }
    fn step(&mut self, action: &[f64]) -> caaps_core::Result<Step<'_>> {
        let reward = if action[0] * self.x[0] > 0.0 {
            1.0
        } else {
            0.0
        };
        self.t += 1;
        self.x[0] = self.rng.random::<f64>() * 2.0 - 1.0;
        Ok(Step {
            obs: &self.x,
            reward,
            terminated: false,
            truncated: self.t >= STEPS,
        })
    }
    fn state(&self) -> Vec<f64> {
        vec![self.x[0], self.t as f64]
    }
    fn set_state(&mut self, s: &[f64]) -> caaps_core::Result<()> {
        self.x[0] = s[0];
        self.t = s[1] as usize;
        Ok(())
    }
    fn obs(&self) -> &[f64] {
        &self.x
    }
}

fn constant_policy(hidden: &[usize], a: f32) -> Mlp {
    let mut m = Mlp::new(1, hidden, 1, Activation::Tanh, Head::Gaussian);
    let last = m.layers_mut().len() - 1;
    m.layers_mut()[last].b[0] = a;
    m
}

pub fn registry() -> EnvRegistry {
    let mut reg = EnvRegistry::new();
    reg.register(SignEnv::ID, "sign test task", || Box::new(SignEnv::new()));
    reg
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
