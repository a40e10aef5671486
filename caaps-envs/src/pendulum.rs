//! `Pendulum-v1`: swing a torque-limited pendulum up and keep it upright
//! (Gymnasium's `PendulumEnv`).

use std::f64::consts::PI;

use caaps_core::{Env, Result, Rng, Space, Step};

use crate::util::{check_state, classic_env_accessors, f32_round, finish_step, uniform};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;
const M: f64 = 1.0;
const L: f64 = 1.0;
/// Gymnasium's default gravity.
const DEFAULT_G: f64 = 10.0;
/// `0.001 * u**2` is a Python float times a `float32`, so NumPy 2 computes it
/// in `float32` with the constant rounded to `float32`.
const TORQUE_COST_32: f32 = 0.001_f64 as f32;
/// `3.0 / (m * l**2)`, a Python float, multiplies the `float32` torque in
/// `float32`.
const TORQUE_GAIN_32: f32 = (3.0 / (M * (L * L))) as f32;

/// Gymnasium's `angle_normalize`: `((x + pi) % (2 pi)) - pi`, with Python's
/// floored modulo (the result has the sign of the divisor), so the result
/// lies in `[-pi, pi)`.
pub fn angle_normalize(x: f64) -> f64 {
    py_mod(x + PI, 2.0 * PI) - PI
}

/// NumPy's `remainder` for `f64` (as in `npy_divmod`): `fmod`, moved into the
/// divisor's sign, zero carrying the divisor's sign.
fn py_mod(a: f64, b: f64) -> f64 {
    // The usual case, exact and without the slow `fmod` call.
    if 0.0 < a && a < b {
        return a;
    }
    let m = a % b;
    if m == 0.0 {
        0.0_f64.copysign(b)
    } else if (b < 0.0) != (m < 0.0) {
        m + b
    } else {
        m
    }
}

/// Gymnasium 1.4.0's `Pendulum-v1` (default `g = 10`), with its `TimeLimit`
/// of 200 steps.
///
/// - State `[theta, theta_dot]` in `f64`, `theta = 0` upright.
/// - Observation `[cos theta, sin theta, theta_dot]` rounded through `f32`,
///   bounds `±[1, 1, 8]`.
/// - Action: `Box(1)` torque in `[-2, 2]`. The action is rounded to `f32`
///   (the action space's dtype, and what Gymnasium's samplers and the
///   reference traces pass) and clipped to `[-2, 2]`. As in NumPy 2, the
///   torque terms `3 u` and `0.001 u^2` are then computed in `f32`.
/// - Reward `-(angle_normalize(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2)`,
///   computed from the state *before* the step.
/// - Dynamics: `theta_dot += (3 g / (2 l) sin theta + 3 / (m l^2) u) dt`,
///   clipped to `[-8, 8]`, then `theta += theta_dot dt` with `dt = 0.05`
///   (semi-implicit Euler); `theta` itself is never wrapped.
/// - Never terminates; `truncated` from step 200 on.
/// - Reset draws `theta` uniformly from `[-pi, pi)` and `theta_dot` from
///   `[-1, 1)`.
///
/// Squares are computed as correctly rounded products `x * x`. NumPy's
/// `x ** 2` goes through libm's `pow`/`powf`, which differ from it by one ulp
/// in about 0.1 % of the cases; that touches only the reward, by at most
/// ~6e-11 (one `f32` ulp of `0.001 u^2`), never the dynamics.
///
/// A new environment has already been reset with seed 0.
#[derive(Clone, Debug)]
pub struct Pendulum {
    g: f64,
    state: [f64; 2],
    /// `sin(state[0])`, computed once for the observation and reused by the
    /// next step's dynamics.
    sin_theta: f64,
    obs: [f64; 3],
    steps: usize,
    rng: Rng,
    observation_space: Space,
    action_space: Space,
}

impl Pendulum {
    /// The registry id.
    pub const ID: &'static str = "Pendulum-v1";
    /// Gymnasium's `max_episode_steps` for this id.
    pub const MAX_EPISODE_STEPS: usize = 200;

    /// A new environment with Gymnasium's default gravity `g = 10`, reset
    /// with seed 0.
    pub fn new() -> Self {
        Self::with_gravity(DEFAULT_G)
    }

    /// A new environment with gravity `g` (Gymnasium's `g` argument of
    /// `gym.make("Pendulum-v1", g=...)`), reset with seed 0.
    pub fn with_gravity(g: f64) -> Self {
        let mut env = Self {
            g,
            state: [0.0; 2],
            sin_theta: 0.0,
            obs: [0.0; 3],
            steps: 0,
            rng: caaps_core::rng::rng(0),
            observation_space: Space::Box {
                low: vec![-1.0, -1.0, -MAX_SPEED],
                high: vec![1.0, 1.0, MAX_SPEED],
            },
            action_space: Space::uniform_box(1, -f64::from(MAX_TORQUE), f64::from(MAX_TORQUE)),
        };
        env.reset(Some(0));
        env
    }

    /// The gravity constant `g`.
    pub fn gravity(&self) -> f64 {
        self.g
    }

    fn update_obs(&mut self) {
        let [theta, theta_dot] = self.state;
        let (sin, cos) = theta.sin_cos();
        self.sin_theta = sin;
        self.obs = [f32_round(cos), f32_round(sin), f32_round(theta_dot)];
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for Pendulum {
    classic_env_accessors!();

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = caaps_core::rng::rng(seed);
        }
        self.state = [
            uniform(&mut self.rng, -PI, PI),
            uniform(&mut self.rng, -1.0, 1.0),
        ];
        self.steps = 0;
        self.update_obs();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.action_space.check_action(action)?;
        let [th, thdot] = self.state;
        let u = (action[0] as f32).clamp(-MAX_TORQUE, MAX_TORQUE);

        let an = angle_normalize(th);
        let costs = an * an + 0.1 * (thdot * thdot) + f64::from(TORQUE_COST_32 * (u * u));
        let newthdot = thdot
            + (3.0 * self.g / (2.0 * L) * self.sin_theta + f64::from(TORQUE_GAIN_32 * u)) * DT;
        let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
        let newth = th + newthdot * DT;
        self.state = [newth, newthdot];

        let reward = -costs;
        self.update_obs();
        finish_step(
            Self::ID,
            &self.obs,
            reward,
            false,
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
    fn clips_torque_to_two() {
        let mut a = Pendulum::new();
        let mut b = Pendulum::new();
        for (big, edge) in [(5.0, 2.0), (-7.5, -2.0), (2.0000001, 2.0)] {
            a.set_state(&[0.3, -0.2]).unwrap();
            b.set_state(&[0.3, -0.2]).unwrap();
            let ra = a.step(&[big]).unwrap().reward;
            let rb = b.step(&[edge]).unwrap().reward;
            assert_eq!(ra, rb);
            assert_eq!(a.state(), b.state());
        }
    }

    #[test]
    fn hand_checked_step() {
        // Horizontal, at rest, no torque: theta_dot = 15 * 1 * 0.05, and the
        // cost is (pi/2)^2 from the state before the step.
        let mut env = Pendulum::new();
        env.set_state(&[PI / 2.0, 0.0]).unwrap();
        let s = env.step(&[0.0]).unwrap();
        assert!((s.reward + (PI / 2.0) * (PI / 2.0)).abs() < 1e-14);
        assert!(!s.terminated);
        let st = env.state();
        assert!((st[1] - 0.75).abs() < 1e-15);
        assert!((st[0] - (PI / 2.0 + 0.0375)).abs() < 1e-15);
        // Upright at rest stays put with reward 0.
        env.set_state(&[0.0, 0.0]).unwrap();
        let s = env.step(&[0.0]).unwrap();
        assert_eq!(s.reward, 0.0);
        assert_eq!(s.obs, &[1.0, 0.0, 0.0]);
    }

    #[test]
    fn speed_is_clipped_to_eight() {
        let mut env = Pendulum::new();
        env.set_state(&[PI / 2.0, 7.9]).unwrap();
        env.step(&[2.0]).unwrap();
        assert_eq!(env.state()[1], 8.0);
        assert_eq!(env.obs()[2], 8.0);
    }

    #[test]
    fn truncates_at_200_never_terminates() {
        let mut env = Pendulum::new();
        env.reset(Some(1));
        for t in 1..=Pendulum::MAX_EPISODE_STEPS {
            let s = env.step(&[if t % 3 == 0 { 3.0 } else { -1.0 }]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, t == Pendulum::MAX_EPISODE_STEPS, "step {t}");
        }
    }

    #[test]
    fn angle_normalize_matches_python() {
        assert_eq!(angle_normalize(0.0), 0.0);
        assert_eq!(angle_normalize(PI), -PI);
        assert!((angle_normalize(2.0 * PI + 0.1) - 0.1).abs() < 1e-12);
        assert!((angle_normalize(-2.0 * PI - 0.1) + 0.1).abs() < 1e-12);
        assert!((angle_normalize(-PI - 0.5) - (PI - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_actions() {
        let mut env = Pendulum::new();
        assert!(env.step(&[f64::NAN]).is_err());
        assert!(env.step(&[0.0, 0.0]).is_err());
        assert!(env.set_state(&[0.0, f64::INFINITY]).is_err());
    }
}
