//! A selector task whose right answer is known: candidate A (action +1) is
//! right for x > 0, candidate B (action -1) for x < 0.
#![allow(dead_code)]

use std::sync::Arc;

use caaps_core::rng::{Rng, rng};
use caaps_core::{
    Activation, CostModel, Env, EnvRegistry, Head, Mlp, MlpSelector, PolicySet, RolloutSpec,
    Selector, SelectorTask, Space, Step,
};
use rand::RngExt;

/// `x` is drawn uniformly from [-1, 1] at every step; the reward is 1 when
/// the action has the sign of `x`, else 0; 20 steps.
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
        Some(20)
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
            truncated: self.t >= 20,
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

fn constant_policy(a: f32) -> Mlp {
    let mut m = Mlp::new(1, &[], 1, Activation::Tanh, Head::Gaussian);
    m.layers_mut()[0].b[0] = a;
    m
}

/// The task: candidates A (+1) and B (-1), equal cost, `w = 0`.
pub fn sign_task(rollouts: usize) -> SelectorTask {
    let mut reg = EnvRegistry::new();
    reg.register(SignEnv::ID, "sign test task", || Box::new(SignEnv::new()));
    let set = PolicySet::new(vec![
        ("A".into(), constant_policy(1.0)),
        ("B".into(), constant_policy(-1.0)),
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
