//! MuJoCo locomotion environments with Gymnasium 1.4's v5 definitions
//! (feature `mujoco`).
//!
//! | id | model file | frame skip | obs | act | reset noise (qpos / qvel) |
//! |---|---|---|---|---|---|
//! | `Hopper-v5` | `hopper.xml` | 4 | 11 | 3 | uniform / uniform, 0.005 |
//! | `HalfCheetah-v5` | `half_cheetah.xml` | 5 | 17 | 6 | uniform / normal, 0.1 |
//! | `Humanoid-v5` | `humanoid.xml` | 5 | 348 | 17 | uniform / uniform, 0.01 |
//! | `Walker2d-v5` | `walker2d_v5.xml` | 4 | 17 | 6 | uniform / uniform, 0.005 |
//! | `Ant-v5` | `ant.xml` | 5 | 105 | 8 | uniform / normal, 0.1 |
//! | `InvertedPendulum-v5` | `inverted_pendulum.xml` | 2 | 4 | 1 | uniform / uniform, 0.01 |
//!
//! Everything follows the v5 classes with their default arguments:
//!
//! - **Observations** (`float64`): `qpos` without the x position (Hopper,
//!   HalfCheetah, Walker2d) or without x and y (Ant, Humanoid), then `qvel`
//!   (clipped to ±10 for Hopper and Walker2d). Ant appends `cfrc_ext` of
//!   every body but the world, clipped to ±1; Humanoid appends `cinert`,
//!   `cvel`, `qfrc_actuator[6:]` and `cfrc_ext` (348 values).
//!   InvertedPendulum observes `qpos` and `qvel`.
//! - **Rewards**: `forward_reward_weight * x_velocity` (x velocity of
//!   `qpos[0]`, of Ant's torso body, of Humanoid's centre of mass, over
//!   `dt = timestep * frame_skip`), plus `healthy_reward` while healthy,
//!   minus `ctrl_cost_weight * sum(action²)`, minus for Ant
//!   `5e-4 * sum(clip(cfrc_ext, -1, 1)²)` and for Humanoid
//!   `min(5e-7 * sum(cfrc_ext²), 10)`. InvertedPendulum gives 1 per step
//!   until it terminates. The weights: Hopper and Walker2d ctrl 1e-3,
//!   healthy 1; HalfCheetah ctrl 0.1; Ant ctrl 0.5, healthy 1; Humanoid
//!   forward 1.25, ctrl 0.1, healthy 5.
//! - **Termination** when unhealthy: Hopper `z > 0.7`, `|angle| < 0.2`,
//!   `|state[2:]| < 100`; Walker2d `0.8 < z < 2`, `|angle| < 1`; Ant finite
//!   state and `0.2 <= z <= 1`; Humanoid `1 < z < 2`; InvertedPendulum
//!   `|pole angle| > 0.2`. HalfCheetah never terminates.
//! - **Time limit** 1000 steps (`truncated`).
//!
//! Gymnasium's action space is `float32`: actions are rounded to `f32`, and
//! the control cost is summed in `f32` in NumPy's order as Gymnasium's is
//! (Humanoid's sums the `float64` `data.ctrl`). Reset noise is drawn from
//! [`caaps_core::Rng`], so a seed gives other initial states than in Python;
//! a trajectory from the same initial state is the same to round-off (see
//! `tests/mujoco_conformance.rs`).
//!
//! The model files are Gymnasium's (`assets/mujoco/`, MIT licence), built
//! into the library. Each is compiled once per process and shared by all
//! environments of the task.
//!
//! Building needs the MuJoCo 3.17.0 shared library: run
//! `scripts/setup-mujoco.sh` and export the `MUJOCO_DYNAMIC_LINK_DIR` it
//! prints (see `assets/mujoco/README.md`).

mod env;
mod numpy;
mod task;

use caaps_core::EnvRegistry;

pub use env::{MAX_EPISODE_STEPS, MujocoEnv};
pub use task::MujocoTask;

/// Registers the six MuJoCo environments under their Gymnasium ids.
///
/// A maker whose model MuJoCo cannot compile (which only happens with a
/// MuJoCo library of another version) returns the error.
pub fn register(registry: &mut EnvRegistry) {
    for task in MujocoTask::ALL {
        registry.register_fallible(task.id(), task.description(), move || {
            Ok(Box::new(MujocoEnv::new(task)?))
        });
    }
    registry.register_fallible(
        HUMANOID_45,
        "Humanoid-v5 without cinert, cvel, qfrc_actuator, cfrc_ext in the observation (45-dim obs; Gymnasium's include_*_in_observation=False)",
        || {
            let inner = MujocoEnv::new(MujocoTask::Humanoid)?;
            Ok(Box::new(crate::wrappers::ObsPrefix::new(
                Box::new(inner),
                45,
                HUMANOID_45,
            )))
        },
    );
}

/// Id of `Humanoid-v5` made with Gymnasium's
/// `include_cinert_in_observation=False, include_cvel_in_observation=False,
/// include_qfrc_actuator_in_observation=False,
/// include_cfrc_ext_in_observation=False`: the observation is `qpos[2:]`
/// and `qvel` (45 values, the size of the thesis' PyBullet humanoid's 44),
/// rewards and termination are `Humanoid-v5`'s.
pub const HUMANOID_45: &str = "Humanoid-v5-45obs";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_makes_every_task() {
        let mut reg = EnvRegistry::new();
        register(&mut reg);
        for task in MujocoTask::ALL {
            let env = reg.make(task.id()).unwrap();
            assert_eq!(env.id(), task.id());
            assert_eq!(MujocoTask::from_id(task.id()), Some(task));
        }
        assert!(MujocoEnv::from_id("Swimmer-v5").is_err());
    }

    #[test]
    fn the_45_observation_humanoid_is_the_prefix_of_the_full_one() {
        let mut reg = EnvRegistry::new();
        register(&mut reg);
        let mut full = reg.make("Humanoid-v5").unwrap();
        let mut small = reg.make(HUMANOID_45).unwrap();
        assert_eq!(small.observation_space().flat_dim(), 45);
        assert_eq!(small.id(), HUMANOID_45);
        let o = full.reset(Some(4)).to_vec();
        assert_eq!(small.reset(Some(4)), &o[..45]);
        let a = vec![0.1; 17];
        for _ in 0..20 {
            let f = full.step(&a).unwrap();
            let (fo, fr, ft) = (f.obs[..45].to_vec(), f.reward, f.terminated);
            let s = small.step(&a).unwrap();
            assert_eq!((s.obs, s.reward, s.terminated), (&fo[..], fr, ft));
        }
        assert_eq!(small.state(), full.state());
    }
}
