//! `MountainCar-v0`: drive an under-powered car up a hill by rocking it
//! (Moore, 1990; Gymnasium's `MountainCarEnv`).

use caaps_core::{Env, Result, Rng, Space, Step};

use crate::util::{check_state, classic_env_accessors, f32_round, finish_step, uniform};

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;

/// Gymnasium 1.4.0's `MountainCar-v0` (default `goal_velocity = 0`), with
/// its `TimeLimit` of 200 steps.
///
/// - State `[position, velocity]` in `f64`.
/// - Observation: the state rounded through `f32`, bounds
///   `[-1.2, -0.07]..[0.6, 0.07]` (as `f32`).
/// - Action: `Discrete(3)` (`0` accelerate left, `1` coast, `2` accelerate
///   right), passed as `[0.0]`, `[1.0]` or `[2.0]`.
/// - Dynamics: `velocity += (action - 1) 0.001 - 0.0025 cos(3 position)`,
///   clipped to `[-0.07, 0.07]`; `position += velocity`, clipped to
///   `[-1.2, 0.6]`; at the left wall a negative velocity becomes 0.
/// - Reward `-1` per step; terminates when `position >= 0.5` (and
///   `velocity >= 0`); `truncated` from step 200 on.
/// - Reset: position uniform in `[-0.6, -0.4)`, velocity 0.
///
/// A new environment has already been reset with seed 0.
#[derive(Clone, Debug)]
pub struct MountainCar {
    state: [f64; 2],
    obs: [f64; 2],
    steps: usize,
    rng: Rng,
    observation_space: Space,
    action_space: Space,
}

impl MountainCar {
    /// The registry id.
    pub const ID: &'static str = "MountainCar-v0";
    /// Gymnasium's `max_episode_steps` for this id.
    pub const MAX_EPISODE_STEPS: usize = 200;

    /// A new environment, reset with seed 0.
    pub fn new() -> Self {
        let mut env = Self {
            state: [0.0; 2],
            obs: [0.0; 2],
            steps: 0,
            rng: caaps_core::rng::rng(0),
            observation_space: Space::Box {
                low: vec![f32_round(MIN_POSITION), f32_round(-MAX_SPEED)],
                high: vec![f32_round(MAX_POSITION), f32_round(MAX_SPEED)],
            },
            action_space: Space::Discrete { n: 3 },
        };
        env.reset(Some(0));
        env
    }

    fn update_obs(&mut self) {
        self.obs = [f32_round(self.state[0]), f32_round(self.state[1])];
    }
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCar {
    classic_env_accessors!();

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = caaps_core::rng::rng(seed);
        }
        self.state = [uniform(&mut self.rng, -0.6, -0.4), 0.0];
        self.steps = 0;
        self.update_obs();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.action_space.check_action(action)?;
        let [mut position, mut velocity] = self.state;
        velocity += (action[0] - 1.0) * FORCE + (3.0 * position).cos() * -GRAVITY;
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        self.state = [position, velocity];

        let terminated = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        let reward = -1.0;
        self.update_obs();
        finish_step(
            Self::ID,
            &self.obs,
            reward,
            terminated,
            &mut self.steps,
            Self::MAX_EPISODE_STEPS,
        )
    }

    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        check_state(Self::ID, state, 2)?;
        self.state.copy_from_slice(state);
        self.update_obs();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncates_at_200() {
        let mut env = MountainCar::new();
        env.reset(Some(5));
        // Pushing left all the time never reaches the goal on the right.
        for t in 1..=MountainCar::MAX_EPISODE_STEPS {
            let s = env.step(&[0.0]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.reward, -1.0);
            assert_eq!(s.truncated, t == MountainCar::MAX_EPISODE_STEPS, "step {t}");
        }
    }

    #[test]
    fn left_wall_stops_the_car() {
        let mut env = MountainCar::new();
        env.set_state(&[-1.19, -0.05]).unwrap();
        env.step(&[0.0]).unwrap();
        assert_eq!(env.state(), vec![-1.2, 0.0]);
    }

    #[test]
    fn speed_is_clipped_and_goal_terminates() {
        let mut env = MountainCar::new();
        env.set_state(&[0.45, 0.069]).unwrap();
        let s = env.step(&[2.0]).unwrap();
        assert!(s.terminated);
        assert_eq!(s.reward, -1.0);
        let st = env.state();
        // velocity = 0.069 + 0.001 - 0.0025 cos(1.35) < 0.07: not clipped.
        let v = 0.069 + (0.001 + (3.0 * 0.45_f64).cos() * -0.0025);
        assert_eq!(st[1], v);
        // Here cos(3 position) < 0, so gravity pushes past the speed limit.
        env.set_state(&[-0.9, 0.0699]).unwrap();
        env.step(&[2.0]).unwrap();
        assert_eq!(env.state()[1], 0.07);
    }

    #[test]
    fn rejects_invalid_actions() {
        let mut env = MountainCar::new();
        for bad in [[3.0], [-1.0], [1.5]] {
            assert!(env.step(&bad).is_err(), "{bad:?}");
        }
    }
}
