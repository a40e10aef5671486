//! `CartPole-v1`: balance a pole on a cart by pushing the cart left or right
//! (Barto, Sutton & Anderson, 1983; Gymnasium's `CartPoleEnv`).

use std::f64::consts::PI;

use caaps_core::{Env, Result, Rng, Space, Step};

use crate::util::{check_state, classic_env_accessors, f32_round, finish_step, uniform};

const GRAVITY: f64 = 9.8;
const MASSCART: f64 = 1.0;
const MASSPOLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASSPOLE + MASSCART;
/// Half the pole's length.
const LENGTH: f64 = 0.5;
const POLEMASS_LENGTH: f64 = MASSPOLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
/// Seconds between state updates.
const TAU: f64 = 0.02;
/// 12 degrees, evaluated in Gymnasium's order `12 * 2 * pi / 360`.
const THETA_THRESHOLD_RADIANS: f64 = 12.0 * 2.0 * PI / 360.0;
const X_THRESHOLD: f64 = 2.4;

/// Gymnasium 1.4.0's `CartPole-v1` (default arguments, so
/// `sutton_barto_reward=False`), with its `TimeLimit` of 500 steps.
///
/// - State `[x, x_dot, theta, theta_dot]` in `f64`, explicit Euler
///   integration with `tau = 0.02`, exactly Gymnasium's operation order.
/// - Observation: the state rounded through `f32`; bounds
///   `±[4.8, inf, 0.4189 (24 deg), inf]` (as `f32`).
/// - Action: `Discrete(2)`, `0` pushes left, `1` pushes right, passed as
///   `[0.0]` or `[1.0]`; anything else is an [`caaps_core::CoreError::InvalidAction`].
/// - Reward `1` per step, including the terminating one. The episode
///   terminates when `|x| > 2.4` or `|theta| > 12 deg`.
/// - Reset draws each state variable uniformly from `[-0.05, 0.05)`.
///
/// **Stepping after termination** behaves as in Gymnasium (which only warns):
/// the dynamics go on, `terminated` is recomputed from the state, and every
/// terminated step after the first one earns reward `0`. `truncated` is
/// `true` from step 500 on (Gymnasium's `TimeLimit` has the same `>=` test).
///
/// A new environment has already been reset with seed 0.
#[derive(Clone, Debug)]
pub struct CartPole {
    state: [f64; 4],
    obs: [f64; 4],
    steps: usize,
    steps_beyond_terminated: Option<usize>,
    rng: Rng,
    observation_space: Space,
    action_space: Space,
}

impl CartPole {
    /// The registry id.
    pub const ID: &'static str = "CartPole-v1";
    /// Gymnasium's `max_episode_steps` for this id.
    pub const MAX_EPISODE_STEPS: usize = 500;

    /// A new environment, reset with seed 0.
    pub fn new() -> Self {
        let high = [
            f32_round(X_THRESHOLD * 2.0),
            f64::INFINITY,
            f32_round(THETA_THRESHOLD_RADIANS * 2.0),
            f64::INFINITY,
        ];
        let mut env = Self {
            state: [0.0; 4],
            obs: [0.0; 4],
            steps: 0,
            steps_beyond_terminated: None,
            rng: caaps_core::rng::rng(0),
            observation_space: Space::Box {
                low: high.iter().map(|h| -h).collect(),
                high: high.to_vec(),
            },
            action_space: Space::Discrete { n: 2 },
        };
        env.reset(Some(0));
        env
    }

    fn update_obs(&mut self) {
        for (o, s) in self.obs.iter_mut().zip(&self.state) {
            *o = f32_round(*s);
        }
    }
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for CartPole {
    classic_env_accessors!();

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = caaps_core::rng::rng(seed);
        }
        for s in &mut self.state {
            *s = uniform(&mut self.rng, -0.05, 0.05);
        }
        self.steps = 0;
        self.steps_beyond_terminated = None;
        self.update_obs();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.action_space.check_action(action)?;
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = if action[0] == 1.0 {
            FORCE_MAG
        } else {
            -FORCE_MAG
        };
        let costheta = theta.cos();
        let sintheta = theta.sin();
        let temp = (force + POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
        let thetaacc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / TOTAL_MASS));
        let xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
        // Gymnasium's default integrator is "euler": positions advance with
        // the old velocities.
        let x = x + TAU * x_dot;
        let x_dot = x_dot + TAU * xacc;
        let theta = theta + TAU * theta_dot;
        let theta_dot = theta_dot + TAU * thetaacc;
        self.state = [x, x_dot, theta, theta_dot];

        // Gymnasium's `x < -2.4 or x > 2.4 or theta < -t or theta > t`.
        let terminated = !(-X_THRESHOLD..=X_THRESHOLD).contains(&x)
            || !(-THETA_THRESHOLD_RADIANS..=THETA_THRESHOLD_RADIANS).contains(&theta);
        let reward = if !terminated {
            1.0
        } else if let Some(n) = self.steps_beyond_terminated.as_mut() {
            *n += 1;
            0.0
        } else {
            self.steps_beyond_terminated = Some(0);
            1.0
        };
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
        check_state(Self::ID, state, 4)?;
        self.state.copy_from_slice(state);
        self.update_obs();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncates_at_500_and_not_before() {
        let mut env = CartPole::new();
        env.reset(Some(3));
        for t in 1..=CartPole::MAX_EPISODE_STEPS {
            // Keep the pole upright by hand: set_state does not reset the
            // step counter, so only the time limit can end the episode.
            env.set_state(&[0.0; 4]).unwrap();
            let s = env.step(&[(t % 2) as f64]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, t == CartPole::MAX_EPISODE_STEPS, "step {t}");
            assert_eq!(s.reward, 1.0);
        }
        env.reset(None);
        assert!(!env.step(&[0.0]).unwrap().truncated);
    }

    #[test]
    fn first_push_from_rest_by_hand() {
        // From the upright rest state a push right gives temp = 10/1.1,
        // thetaacc = -temp / (0.5 (4/3 - 0.1/1.1)), and Euler moves only the
        // velocities in the first step.
        let mut env = CartPole::new();
        env.set_state(&[0.0; 4]).unwrap();
        env.step(&[1.0]).unwrap();
        let temp = 10.0 / 1.1;
        let thetaacc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1));
        let xacc = temp - 0.05 * thetaacc / 1.1;
        let s = env.state();
        assert_eq!(s[0], 0.0);
        assert_eq!(s[2], 0.0);
        assert!((s[1] - 0.02 * xacc).abs() < 1e-15);
        assert!((s[3] - 0.02 * thetaacc).abs() < 1e-15);
    }

    #[test]
    fn reward_after_termination_is_zero() {
        let mut env = CartPole::new();
        env.set_state(&[2.39, 1.0, 0.0, 0.0]).unwrap();
        let s = env.step(&[1.0]).unwrap();
        assert!(s.terminated);
        assert_eq!(s.reward, 1.0);
        let s = env.step(&[1.0]).unwrap();
        assert!(s.terminated);
        assert_eq!(s.reward, 0.0);
        env.reset(None);
        assert_eq!(env.step(&[1.0]).unwrap().reward, 1.0);
    }

    #[test]
    fn rejects_invalid_actions() {
        let mut env = CartPole::new();
        for bad in [[2.0], [-1.0], [0.5], [f64::NAN]] {
            assert!(env.step(&bad).is_err(), "{bad:?}");
        }
        assert!(env.step(&[0.0, 1.0]).is_err());
        assert!(env.step(&[]).is_err());
        assert!(env.set_state(&[0.0; 3]).is_err());
    }

    #[test]
    fn reset_is_seeded_and_within_bounds() {
        let mut a = CartPole::new();
        let mut b = CartPole::new();
        let oa = a.reset(Some(42)).to_vec();
        assert_eq!(oa, b.reset(Some(42)).to_vec());
        assert_ne!(oa, b.reset(Some(43)).to_vec());
        for _ in 0..100 {
            a.reset(None);
            assert!(a.state().iter().all(|v| (-0.05..0.05).contains(v)));
        }
    }
}
