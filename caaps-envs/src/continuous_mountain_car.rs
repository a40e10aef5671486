//! `MountainCarContinuous-v0`: the mountain car with a continuous throttle
//! (Gymnasium's `Continuous_MountainCarEnv`).
//!
//! This environment keeps its state as a NumPy `float32` array after every
//! step (but as `float64` right after `reset`), and NumPy 2 evaluates
//! `float32` scalars combined with Python floats in `float32`. Over a
//! 999-step episode the difference to an all-`f64` computation reaches 1e-5,
//! the size of the observation tolerance, so this port follows NumPy's
//! promotion rules operation by operation.

use caaps_core::{Env, Result, Rng, Space, Step};

use crate::util::{check_state, classic_env_accessors, f32_round, finish_step, uniform};

const MIN_ACTION: f32 = -1.0;
const MAX_ACTION: f32 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const POWER: f64 = 0.0015;

// The constants as NumPy 2 casts them when they meet a float32 scalar.
const MIN_POSITION_32: f32 = MIN_POSITION as f32;
const MAX_POSITION_32: f32 = MAX_POSITION as f32;
const MAX_SPEED_32: f32 = MAX_SPEED as f32;
const GOAL_POSITION_32: f32 = GOAL_POSITION as f32;
const POWER_32: f32 = POWER as f32;

/// Gymnasium 1.4.0's `MountainCarContinuous-v0` (default
/// `goal_velocity = 0`), with its `TimeLimit` of 999 steps.
///
/// - State `[position, velocity]`; observation the same (as `f32`), bounds
///   `[-1.2, -0.07]..[0.6, 0.07]` (as `f32`).
/// - Action: `Box(1)` force in `[-1, 1]`, rounded to `f32` (the action
///   space's dtype, what Gymnasium's samplers and the reference traces pass)
///   and clipped to `[-1, 1]` for the dynamics.
/// - Dynamics: `velocity += force 0.0015 - 0.0025 cos(3 position)`, clipped
///   to `±0.07`; `position += velocity`, clipped to `[-1.2, 0.6]`; at the
///   left wall a negative velocity becomes 0.
/// - Reward `100` on reaching `position >= 0.45` (with `velocity >= 0`),
///   which terminates, minus `0.1 a^2` every step. As in Gymnasium, the
///   action cost uses the **unclipped** action: `[1.5]` pushes like `[1.0]`
///   but costs `0.225`.
/// - `truncated` from step 999 on.
/// - Reset: position uniform in `[-0.6, -0.4)`, velocity 0.
///
/// Precision follows NumPy 2 exactly: after `reset` the state is `f64`
/// (Gymnasium stores `np.array([uniform, 0])`), and the first step computes
/// in `f64`; every step stores the state as `f32` and later steps compute in
/// `f32` wherever NumPy does (a clipped action is a Python float and
/// computes in `f64` until it meets the state). [`Env::set_state`] takes
/// the state as `f32` when both values are exactly `f32` numbers (as every
/// state after a Gymnasium step is) and as `f64` otherwise (as after
/// Gymnasium's `reset`).
///
/// A new environment has already been reset with seed 0.
#[derive(Clone, Debug)]
pub struct MountainCarContinuous {
    state: [f64; 2],
    /// Whether Gymnasium would hold `state` as a `float32` array.
    state_is_f32: bool,
    obs: [f64; 2],
    steps: usize,
    rng: Rng,
    observation_space: Space,
    action_space: Space,
}

impl MountainCarContinuous {
    /// The registry id.
    pub const ID: &'static str = "MountainCarContinuous-v0";
    /// Gymnasium's `max_episode_steps` for this id.
    pub const MAX_EPISODE_STEPS: usize = 999;

    /// A new environment, reset with seed 0.
    pub fn new() -> Self {
        let mut env = Self {
            state: [0.0; 2],
            state_is_f32: false,
            obs: [0.0; 2],
            steps: 0,
            rng: caaps_core::rng::rng(0),
            observation_space: Space::Box {
                low: vec![f32_round(MIN_POSITION), f32_round(-MAX_SPEED)],
                high: vec![f32_round(MAX_POSITION), f32_round(MAX_SPEED)],
            },
            action_space: Space::uniform_box(1, f64::from(MIN_ACTION), f64::from(MAX_ACTION)),
        };
        env.reset(Some(0));
        env
    }

    fn update_obs(&mut self) {
        self.obs = [f32_round(self.state[0]), f32_round(self.state[1])];
    }

    /// One step from a `float32` state: `position` and `velocity` are NumPy
    /// `float32` scalars, so everything they touch is `float32`.
    fn dynamics_f32(&self, a: f32, clipped: Option<f64>) -> (f32, f32) {
        let (position, velocity) = (self.state[0] as f32, self.state[1] as f32);
        // `3 * position` stays float32; math.cos returns a Python float.
        let gravity = 0.0025 * f64::from(3.0 * position).cos();
        let mut velocity = match clipped {
            // float32 force: float32 product and difference.
            None => velocity + (a * POWER_32 - gravity as f32),
            // Python-float force: the difference is a Python float, rounded
            // to float32 when added to the float32 velocity.
            Some(force) => velocity + (force * POWER - gravity) as f32,
        };
        velocity = velocity.clamp(-MAX_SPEED_32, MAX_SPEED_32);
        let position = (position + velocity).clamp(MIN_POSITION_32, MAX_POSITION_32);
        if position == MIN_POSITION_32 && velocity < 0.0 {
            velocity = 0.0;
        }
        (position, velocity)
    }

    /// One step from a `float64` state (the first step after `reset`).
    fn dynamics_f64(&self, a: f32, clipped: Option<f64>) -> (f64, f64) {
        let [position, velocity] = self.state;
        let gravity = 0.0025 * (3.0 * position).cos();
        let dv = match clipped {
            None => f64::from(a * POWER_32 - gravity as f32),
            Some(force) => force * POWER - gravity,
        };
        let mut velocity = (velocity + dv).clamp(-MAX_SPEED, MAX_SPEED);
        let position = (position + velocity).clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        (position, velocity)
    }
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCarContinuous {
    classic_env_accessors!();

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = caaps_core::rng::rng(seed);
        }
        self.state = [uniform(&mut self.rng, -0.6, -0.4), 0.0];
        self.state_is_f32 = false;
        self.steps = 0;
        self.update_obs();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.action_space.check_action(action)?;
        let a = action[0] as f32;
        // Python's `min(max(a, -1.0), 1.0)` keeps the float32 action when it
        // is in range and returns the Python-float bound otherwise.
        let clipped = if a < MIN_ACTION {
            Some(f64::from(MIN_ACTION))
        } else if a > MAX_ACTION {
            Some(f64::from(MAX_ACTION))
        } else {
            None
        };
        let (terminated, position, velocity) = if self.state_is_f32 {
            let (p, v) = self.dynamics_f32(a, clipped);
            (
                p >= GOAL_POSITION_32 && v >= 0.0,
                f64::from(p),
                f64::from(v),
            )
        } else {
            let (p, v) = self.dynamics_f64(a, clipped);
            (p >= GOAL_POSITION && v >= 0.0, f32_round(p), f32_round(v))
        };
        self.state = [position, velocity];
        self.state_is_f32 = true;

        // `math.pow(action[0], 2)` of the unclipped float32 action is exact
        // in f64.
        let a = f64::from(a);
        let reward = if terminated { 100.0 } else { 0.0 } - a * a * 0.1;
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
        self.state_is_f32 = state.iter().all(|&v| f32_round(v) == v);
        self.update_obs();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clips_force_but_charges_the_unclipped_action() {
        let mut a = MountainCarContinuous::new();
        let mut b = MountainCarContinuous::new();
        for start in [[-0.5, 0.0], [-0.5, 0.01]] {
            a.set_state(&start).unwrap();
            b.set_state(&start).unwrap();
            let ra = a.step(&[1.5]).unwrap().reward;
            let rb = b.step(&[1.0]).unwrap().reward;
            // Equal up to rounding: a clipped force is a Python float and
            // rounds differently from the float32 force 1.0, in Gymnasium too.
            close(&a.state(), &b.state());
            assert_eq!(rb, -0.1);
            assert!((ra + 0.225).abs() < 1e-12, "{ra}");
        }
        a.set_state(&[-0.5, 0.0]).unwrap();
        b.set_state(&[-0.5, 0.0]).unwrap();
        a.step(&[-4.0]).unwrap();
        b.step(&[-1.0]).unwrap();
        close(&a.state(), &b.state());
    }

    fn close(a: &[f64], b: &[f64]) {
        assert!(
            a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-8),
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn goal_pays_100_and_terminates() {
        let mut env = MountainCarContinuous::new();
        env.set_state(&[0.44, 0.05]).unwrap();
        let s = env.step(&[0.5]).unwrap();
        assert!(s.terminated);
        assert!((s.reward - (100.0 - 0.025)).abs() < 1e-12);
    }

    #[test]
    fn truncates_at_999() {
        let mut env = MountainCarContinuous::new();
        env.reset(Some(2));
        for t in 1..=MountainCarContinuous::MAX_EPISODE_STEPS {
            // Coasting never reaches the goal from the valley.
            let s = env.step(&[0.0]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.reward, 0.0);
            assert_eq!(
                s.truncated,
                t == MountainCarContinuous::MAX_EPISODE_STEPS,
                "step {t}"
            );
        }
    }

    #[test]
    fn state_is_float32_after_a_step() {
        let mut env = MountainCarContinuous::new();
        env.reset(Some(9));
        assert!(!env.state_is_f32);
        env.step(&[0.3]).unwrap();
        assert!(env.state_is_f32);
        assert!(env.state().iter().all(|&v| v as f32 as f64 == v));
        assert_eq!(env.obs(), env.state().as_slice());
        env.set_state(&[-0.4726076625357092, 0.0]).unwrap();
        assert!(!env.state_is_f32);
    }

    #[test]
    fn left_wall_stops_the_car() {
        let mut env = MountainCarContinuous::new();
        env.set_state(&[-1.19, -0.05]).unwrap();
        env.step(&[-1.0]).unwrap();
        assert_eq!(env.state(), vec![f32_round(-1.2), 0.0]);
    }
}
