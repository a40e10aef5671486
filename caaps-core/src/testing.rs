//! Tasks whose right selection is known, for testing selectors and their
//! trainers (the thesis found plain policy gradient unstable for selectors:
//! a trainer has to show that it converges where the answer is known).
//!
//! [`SignEnv`] (`Sign-v0`): at every step `x ~ U(-1, 1)` is observed and the
//! reward is 1 when the action has the sign of `x`, else 0; 20 steps. With
//! a candidate that always answers +1 and one that always answers -1, the
//! right selector picks the first exactly when `x > 0`.

use rand::RngExt;

use crate::env::{Env, EnvRegistry, Step};
use crate::error::Result;
use crate::mlp::{Activation, Head, Mlp};
use crate::rng::{Rng, rng};
use crate::space::Space;

/// The sign task (see the module docs).
///
/// # Examples
///
/// ```
/// use caaps_core::Env;
/// use caaps_core::testing::SignEnv;
/// let mut env = SignEnv::new();
/// assert_eq!((env.id(), env.max_episode_steps()), (SignEnv::ID, Some(SignEnv::STEPS)));
/// let x = env.reset(Some(4))[0];
/// assert!((-1.0..1.0).contains(&x));
/// assert_eq!(SignEnv::new().reset(Some(4)), [x]); // the seed fixes the episode
/// assert_eq!(env.step(&[-x])?.reward, 0.0); // the wrong sign
/// assert_eq!(env.state(), [env.obs()[0], 1.0]); // (x, t)
/// assert!(env.set_state(&[0.5]).is_err());
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub struct SignEnv {
    obs_space: Space,
    act_space: Space,
    rng: Rng,
    x: [f64; 1],
    t: usize,
}

impl SignEnv {
    /// Registry id.
    pub const ID: &'static str = "Sign-v0";
    /// Episode length.
    pub const STEPS: usize = 20;

    /// A new environment, seeded with 0.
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

impl Default for SignEnv {
    fn default() -> Self {
        Self::new()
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
        Some(Self::STEPS)
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(s) = seed {
            self.rng = rng(s);
        }
        self.t = 0;
        self.x[0] = self.rng.random::<f64>() * 2.0 - 1.0;
        &self.x
    }
    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        self.act_space.check_action(action)?;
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
            truncated: self.t >= Self::STEPS,
        })
    }
    fn state(&self) -> Vec<f64> {
        vec![self.x[0], self.t as f64]
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        if s.len() != 2 {
            return Err(crate::error::CoreError::Dimension {
                what: "Sign-v0 state".into(),
                expected: 2,
                got: s.len(),
            });
        }
        self.x[0] = s[0];
        self.t = s[1] as usize;
        Ok(())
    }
    fn obs(&self) -> &[f64] {
        &self.x
    }
}

/// A registry holding [`SignEnv`].
///
/// # Examples
///
/// ```
/// use caaps_core::testing::{SignEnv, sign_registry};
/// let reg = sign_registry();
/// assert_eq!(reg.specs().len(), 1);
/// assert_eq!(reg.make(SignEnv::ID)?.action_space().flat_dim(), 1);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn sign_registry() -> EnvRegistry {
    let mut reg = EnvRegistry::new();
    reg.register(SignEnv::ID, "sign test task", || Box::new(SignEnv::new()));
    reg
}

/// A one-input, one-output policy of hidden widths `hidden` with zero
/// weights that always answers `a` (its output bias).
///
/// # Examples
///
/// ```
/// use caaps_core::Policy;
/// use caaps_core::testing::constant_policy;
/// let minus = constant_policy(&[4, 4], -1.0);
/// let mut a = [0.0];
/// for x in [-0.9, 0.0, 0.7] {
///     minus.act(&[x], &mut a);
///     assert_eq!(a, [-1.0]);
/// }
/// assert_eq!(minus.flops(), 2 * (4 + 16 + 4)); // the cost of its shape
/// ```
pub fn constant_policy(hidden: &[usize], a: f32) -> Mlp {
    let mut m = Mlp::new(1, hidden, 1, Activation::Tanh, Head::Gaussian);
    let last = m.layers_mut().len() - 1;
    m.layers_mut()[last].b[0] = a;
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_right_sign_is_rewarded() {
        let mut env = SignEnv::new();
        let x = env.reset(Some(3))[0];
        let s = env.step(&[x.signum()]).unwrap();
        assert_eq!(s.reward, 1.0);
        let x = s.obs[0];
        assert_eq!(env.step(&[-x.signum()]).unwrap().reward, 0.0);
        use crate::policy::Policy;
        let mut a = [0.0];
        constant_policy(&[4], -1.0).act(&[0.3], &mut a);
        assert_eq!(a[0], -1.0);
    }
}
