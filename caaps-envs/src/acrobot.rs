//! `Acrobot-v1`: swing the tip of a two-link chain, actuated only at the
//! middle joint, above a line (Sutton, 1996; Gymnasium's `AcrobotEnv`, which
//! follows RLPy and Sutton & Barto's book).

use std::f64::consts::PI;

use caaps_core::{Env, Result, Rng, Space, Step};

use crate::util::{check_state, classic_env_accessors, f32_round, finish_step, uniform};

const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const G: f64 = 9.8;
/// Maximal angular velocities of the two joints.
const MAX_VEL_1: f64 = 4.0 * PI;
const MAX_VEL_2: f64 = 9.0 * PI;
/// Torque of each discrete action.
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];

/// Gymnasium 1.4.0's `Acrobot-v1` (book dynamics, no torque noise), with its
/// `TimeLimit` of 500 steps.
///
/// - State `[theta1, theta2, dtheta1, dtheta2]` in `f64`; `theta1` is the
///   first link's angle from hanging down, `theta2` the second link's angle
///   relative to the first.
/// - Observation `[cos theta1, sin theta1, cos theta2, sin theta2, dtheta1,
///   dtheta2]` rounded through `f32`, bounds `±[1, 1, 1, 1, 4 pi, 9 pi]`
///   (as `f32`).
/// - Action: `Discrete(3)`, torque `-1`, `0` or `+1` on the middle joint,
///   passed as `[0.0]`, `[1.0]` or `[2.0]`.
/// - Dynamics: one classic Runge-Kutta-4 step of `dt = 0.2` over the
///   torque-augmented state (Gymnasium's `rk4` with `t = [0, dt]`), then the
///   angles are wrapped into `[-pi, pi]` (`wrap`) and the velocities bounded
///   to `±4 pi`, `±9 pi` (`bound`), in Gymnasium's operation order.
/// - Reward `-1` per step, `0` on the terminating step; terminates when the
///   tip is more than one link length above the pivot,
///   `-cos theta1 - cos(theta2 + theta1) > 1`; `truncated` from step 500 on.
/// - Reset draws each state variable uniformly from `[-0.1, 0.1)` and rounds
///   it through `f32` (Gymnasium casts the initial state to `float32`).
///
/// Squares are computed as `x * x`; Gymnasium's `x ** 2` goes through libm's
/// `pow`, which differs by one ulp in about 0.1 % of the cases.
///
/// A new environment has already been reset with seed 0.
#[derive(Clone, Debug)]
pub struct Acrobot {
    state: [f64; 4],
    obs: [f64; 6],
    steps: usize,
    rng: Rng,
    observation_space: Space,
    action_space: Space,
}

/// Time derivative of `[theta1, theta2, dtheta1, dtheta2]` under torque `a`
/// (Gymnasium's `_dsdt` with `book_or_nips = "book"`; the torque's own
/// derivative, 0, is left out).
fn dsdt(s: &[f64; 4], a: f64) -> [f64; 4] {
    let (m1, m2) = (LINK_MASS_1, LINK_MASS_2);
    let l1 = LINK_LENGTH_1;
    let (lc1, lc2) = (LINK_COM_POS_1, LINK_COM_POS_2);
    let (i1, i2) = (LINK_MOI, LINK_MOI);
    let [theta1, theta2, dtheta1, dtheta2] = *s;
    let (sin2, cos2) = theta2.sin_cos();
    let d1 = m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * cos2) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * cos2) + i2;
    let phi2 = m2 * lc2 * G * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * (dtheta2 * dtheta2) * sin2
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin2
        + (m1 * lc1 + m2 * l1) * G * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * (dtheta1 * dtheta1) * sin2 - phi2)
        / (m2 * (lc2 * lc2) + i2 - (d2 * d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2]
}

/// `y + h k`, elementwise.
#[inline]
fn axpy(y: &[f64; 4], h: f64, k: &[f64; 4]) -> [f64; 4] {
    std::array::from_fn(|i| y[i] + h * k[i])
}

/// One RK4 step of length `dt` (Gymnasium's `rk4(derivs, y0, [0, dt])`).
/// The torque is constant over the step (its derivative is 0), so it is
/// passed alongside instead of augmenting the state.
fn rk4(y0: &[f64; 4], a: f64, dt: f64) -> [f64; 4] {
    let dt2 = dt / 2.0;
    let k1 = dsdt(y0, a);
    let k2 = dsdt(&axpy(y0, dt2, &k1), a);
    let k3 = dsdt(&axpy(y0, dt2, &k2), a);
    let k4 = dsdt(&axpy(y0, dt, &k3), a);
    let h = dt / 6.0;
    std::array::from_fn(|i| y0[i] + h * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// Gymnasium's `wrap`: shifts `x` by whole periods `M - m` into `[m, M]`.
///
/// Gymnasium's loops, one period at a time, so the angles a step produces
/// (within a period or two of the range) come out bit for bit as in Python.
/// An angle far outside (a state set by hand with huge speeds: found by
/// fuzzing the trace replay) first jumps most of the way with `rem_euclid`,
/// where the loops would run for hours, or forever once `x - diff == x`; an
/// infinite or NaN angle is returned as is (the step's finiteness check
/// reports it).
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    if !x.is_finite() {
        return x;
    }
    if (x - m).abs() > 64.0 * diff {
        x = m + (x - m).rem_euclid(diff);
    }
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

/// Gymnasium's `bound`: `min(max(x, m), M)`.
fn bound(x: f64, m: f64, big_m: f64) -> f64 {
    let x = if m > x { m } else { x };
    if big_m < x { big_m } else { x }
}

impl Acrobot {
    /// The registry id.
    pub const ID: &'static str = "Acrobot-v1";
    /// Gymnasium's `max_episode_steps` for this id.
    pub const MAX_EPISODE_STEPS: usize = 500;

    /// A new environment, reset with seed 0.
    pub fn new() -> Self {
        let high = [
            1.0,
            1.0,
            1.0,
            1.0,
            f32_round(MAX_VEL_1),
            f32_round(MAX_VEL_2),
        ];
        let mut env = Self {
            state: [0.0; 4],
            obs: [0.0; 6],
            steps: 0,
            rng: caaps_core::rng::rng(0),
            observation_space: Space::Box {
                low: high.iter().map(|h| -h).collect(),
                high: high.to_vec(),
            },
            action_space: Space::Discrete { n: 3 },
        };
        env.reset(Some(0));
        env
    }

    fn update_obs(&mut self) {
        let [t1, t2, dt1, dt2] = self.state;
        self.obs = [
            f32_round(t1.cos()),
            f32_round(t1.sin()),
            f32_round(t2.cos()),
            f32_round(t2.sin()),
            f32_round(dt1),
            f32_round(dt2),
        ];
    }

    fn terminal(&self) -> bool {
        let [t1, t2, ..] = self.state;
        -t1.cos() - (t2 + t1).cos() > 1.0
    }
}

impl Default for Acrobot {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for Acrobot {
    classic_env_accessors!();

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = caaps_core::rng::rng(seed);
        }
        for s in &mut self.state {
            *s = f32_round(uniform(&mut self.rng, -0.1, 0.1));
        }
        self.steps = 0;
        self.update_obs();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.action_space.check_action(action)?;
        let torque = AVAIL_TORQUE[action[0] as usize];
        let ns = rk4(&self.state, torque, DT);
        self.state = [
            wrap(ns[0], -PI, PI),
            wrap(ns[1], -PI, PI),
            bound(ns[2], -MAX_VEL_1, MAX_VEL_1),
            bound(ns[3], -MAX_VEL_2, MAX_VEL_2),
        ];
        let terminated = self.terminal();
        let reward = if terminated { 0.0 } else { -1.0 };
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
    fn truncates_at_500() {
        let mut env = Acrobot::new();
        env.reset(Some(4));
        for t in 1..=Acrobot::MAX_EPISODE_STEPS {
            // No torque from near rest: the chain never swings up.
            let s = env.step(&[1.0]).unwrap();
            assert!(!s.terminated, "step {t}");
            assert_eq!(s.reward, -1.0);
            assert_eq!(s.truncated, t == Acrobot::MAX_EPISODE_STEPS, "step {t}");
        }
    }

    #[test]
    fn upright_terminates_with_reward_zero() {
        let mut env = Acrobot::new();
        env.set_state(&[PI - 0.01, 0.0, 0.0, 0.0]).unwrap();
        let s = env.step(&[1.0]).unwrap();
        assert!(s.terminated);
        assert_eq!(s.reward, 0.0);
    }

    #[test]
    fn wraps_angles_and_bounds_velocities() {
        assert_eq!(wrap(0.5, -PI, PI), 0.5);
        assert!((wrap(PI + 0.5, -PI, PI) - (0.5 - PI)).abs() < 1e-15);
        assert!((wrap(-PI - 0.5 - 4.0 * PI, -PI, PI) - (PI - 0.5)).abs() < 1e-12);
        // Far outside or infinite: no endless loop (found by fuzzing).
        assert!((-PI..=PI).contains(&wrap(1e17, -PI, PI)));
        assert!((-PI..=PI).contains(&wrap(-3.0e6, -PI, PI)));
        assert_eq!(wrap(f64::INFINITY, -PI, PI), f64::INFINITY);
        assert!(wrap(f64::NAN, -PI, PI).is_nan());
        assert_eq!(bound(20.0, -MAX_VEL_1, MAX_VEL_1), MAX_VEL_1);
        assert_eq!(bound(-40.0, -MAX_VEL_2, MAX_VEL_2), -MAX_VEL_2);
        let mut env = Acrobot::new();
        env.set_state(&[0.0, 0.0, 100.0, -100.0]).unwrap();
        env.step(&[2.0]).unwrap();
        // Such speeds leave the bounds within the step (direction aside).
        let s = env.state();
        assert_eq!(s[2].abs(), MAX_VEL_1);
        assert_eq!(s[3].abs(), MAX_VEL_2);
        assert!(s[..2].iter().all(|t| (-PI..=PI).contains(t)));
    }

    #[test]
    fn hanging_at_rest_stays_at_rest_without_torque() {
        let mut env = Acrobot::new();
        env.set_state(&[0.0; 4]).unwrap();
        for _ in 0..10 {
            env.step(&[1.0]).unwrap();
        }
        // cos(-pi/2) is 6e-17, not 0, so the chain drifts by round-off only.
        assert!(
            env.state().iter().all(|v| v.abs() < 1e-13),
            "{:?}",
            env.state()
        );
    }

    #[test]
    fn reset_is_float32() {
        let mut env = Acrobot::new();
        env.reset(Some(11));
        assert!(
            env.state()
                .iter()
                .all(|&v| f32_round(v) == v && v.abs() <= 0.1)
        );
    }
}
