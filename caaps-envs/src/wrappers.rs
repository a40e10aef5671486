//! Environment wrappers.

use caaps_core::{Env, Result, Space, Step};

/// Keeps the first `n` entries of another environment's observation.
///
/// Gymnasium's MuJoCo v5 tasks drop observation parts through constructor
/// flags; where the dropped parts come last this wrapper is that flag. For
/// `Humanoid-v5` with `include_cinert_in_observation`,
/// `include_cvel_in_observation`, `include_qfrc_actuator_in_observation`
/// and `include_cfrc_ext_in_observation` all `False`, the observation is
/// `qpos[2:]` then `qvel` (45 values): the first 45 of the default 348.
/// Rewards, termination and the state are the inner environment's.
pub struct ObsPrefix {
    inner: Box<dyn Env>,
    id: String,
    space: Space,
    n: usize,
}

impl ObsPrefix {
    /// The first `n` observation entries of `inner`, under the id `id`.
    ///
    /// # Panics
    /// If `n` is 0 or more than the inner observation's length, or the
    /// inner observation space is not a box.
    pub fn new(inner: Box<dyn Env>, n: usize, id: impl Into<String>) -> Self {
        let Space::Box { low, high } = inner.observation_space() else {
            panic!("ObsPrefix needs a box observation space");
        };
        assert!(
            n > 0 && n <= low.len(),
            "ObsPrefix: {n} entries of a {}-entry observation",
            low.len()
        );
        let space = Space::Box {
            low: low[..n].to_vec(),
            high: high[..n].to_vec(),
        };
        ObsPrefix {
            inner,
            id: id.into(),
            space,
            n,
        }
    }
}

impl Env for ObsPrefix {
    fn id(&self) -> &str {
        &self.id
    }
    fn observation_space(&self) -> &Space {
        &self.space
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.inner.max_episode_steps()
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        let n = self.n;
        &self.inner.reset(seed)[..n]
    }
    fn step(&mut self, action: &[f64]) -> Result<Step<'_>> {
        let n = self.n;
        let st = self.inner.step(action)?;
        Ok(Step {
            obs: &st.obs[..n],
            ..st
        })
    }
    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }
    fn set_state(&mut self, state: &[f64]) -> Result<()> {
        self.inner.set_state(state)
    }
    fn obs(&self) -> &[f64] {
        &self.inner.obs()[..self.n]
    }
}
