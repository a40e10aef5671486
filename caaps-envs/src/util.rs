//! Small helpers shared by the environments.

use caaps_core::env::check_finite;
use caaps_core::{CoreError, Result, Rng, Step};
use rand::RngExt;

/// Rounds through `f32`, as `np.array(..., dtype=np.float32)` does.
#[inline]
pub(crate) fn f32_round(x: f64) -> f64 {
    x as f32 as f64
}

/// `low + (high - low) * u` with `u` uniform in `[0, 1)`: numpy's
/// `Generator.uniform` formula (the stream itself is ChaCha8, not PCG64).
#[inline]
pub(crate) fn uniform(rng: &mut Rng, low: f64, high: f64) -> f64 {
    let u: f64 = rng.random();
    low + (high - low) * u
}

/// Checks a state handed to `set_state`: right length, all finite.
pub(crate) fn check_state(id: &str, state: &[f64], len: usize) -> Result<()> {
    if state.len() != len {
        return Err(CoreError::Dimension {
            what: format!("{id} state"),
            expected: len,
            got: state.len(),
        });
    }
    if let Some(i) = state.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::NonFinite {
            what: format!("{id} state element {i}"),
        });
    }
    Ok(())
}

/// The end of every classic `step`, after the observation is written:
/// counts the step, truncates at the time limit, refuses a non-finite
/// observation or reward (naming the environment and step), and returns
/// the [`Step`].
pub(crate) fn finish_step<'a>(
    id: &str,
    obs: &'a [f64],
    reward: f64,
    terminated: bool,
    steps: &mut usize,
    max_episode_steps: usize,
) -> Result<Step<'a>> {
    *steps += 1;
    check_finite(id, obs, reward, *steps)?;
    Ok(Step {
        obs,
        reward,
        terminated,
        truncated: *steps >= max_episode_steps,
    })
}

/// The [`caaps_core::Env`] methods every classic environment writes the
/// same way, from its `ID` and `MAX_EPISODE_STEPS` constants and its
/// `observation_space`, `action_space`, `state` and `obs` fields.
macro_rules! classic_env_accessors {
    () => {
        fn id(&self) -> &str {
            Self::ID
        }

        fn observation_space(&self) -> &Space {
            &self.observation_space
        }

        fn action_space(&self) -> &Space {
            &self.action_space
        }

        fn max_episode_steps(&self) -> Option<usize> {
            Some(Self::MAX_EPISODE_STEPS)
        }

        fn state(&self) -> Vec<f64> {
            self.state.to_vec()
        }

        fn obs(&self) -> &[f64] {
            &self.obs
        }
    };
}
pub(crate) use classic_env_accessors;
