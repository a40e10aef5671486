//! # caaps-envs
//!
//! Native Rust ports of Gymnasium 1.4.0's classic-control environments,
//! each implementing [`caaps_core::Env`]:
//!
//! | id | type | observation | action | time limit |
//! |---|---|---|---|---|
//! | `CartPole-v1` | [`CartPole`] | `Box(4)` | `Discrete(2)` | 500 |
//! | `Pendulum-v1` | [`Pendulum`] | `Box(3)` | `Box(1)` in `[-2, 2]` | 200 |
//! | `MountainCar-v0` | [`MountainCar`] | `Box(2)` | `Discrete(3)` | 200 |
//! | `MountainCarContinuous-v0` | [`MountainCarContinuous`] | `Box(2)` | `Box(1)` in `[-1, 1]` | 999 |
//! | `Acrobot-v1` | [`Acrobot`] | `Box(6)` | `Discrete(3)` | 500 |
//!
//! ## What "exact" means here
//!
//! - Dynamics, rewards, termination and clipping are Gymnasium's, with the
//!   floating-point operations in Gymnasium's order, so the internal `f64`
//!   state follows a Gymnasium run to round-off (bit for bit on the reference
//!   traces for CartPole, Pendulum and both mountain cars; see
//!   `tests/conformance.rs`).
//! - Observations are Gymnasium's `float32` values, stored as `f64`.
//! - `truncated` is Gymnasium's `TimeLimit`: `true` once the step count since
//!   the last reset reaches `max_episode_steps`, whether or not the episode
//!   also terminated. [`Env::set_state`](caaps_core::Env::set_state) does
//!   not touch the step count.
//! - Box actions are rounded to `f32` (the spaces' dtype) and clipped to the
//!   action bounds; where NumPy 2 then computes in `float32` (Pendulum's
//!   torque terms, MountainCarContinuous after its first step) so does the
//!   port. Discrete actions arrive as a one-element slice holding the index;
//!   anything else is a [`caaps_core::CoreError`].
//! - Reset noise comes from Gymnasium's distributions, drawn with
//!   [`caaps_core::Rng`] (ChaCha8) seeded by `reset(Some(seed))`. NumPy's
//!   PCG64 stream is *not* reproduced: the same seed gives a different
//!   initial state than in Python, so a reference trace is replayed from its
//!   recorded `init_state` through
//!   [`Env::set_state`](caaps_core::Env::set_state).
//! - [`Env::state`](caaps_core::Env::state) and
//!   [`Env::set_state`](caaps_core::Env::set_state) expose the variables
//!   Gymnasium keeps in `env.unwrapped.state`.
//! - Every environment is created already reset with seed 0, so `step` works
//!   without a first `reset` (Gymnasium would refuse).
//!
//! ## Example
//!
//! ```
//! use caaps_core::Env;
//!
//! let reg = caaps_envs::registry();
//! let mut env = reg.make("Pendulum-v1")?;
//! assert_eq!(env.observation_space().flat_dim(), 3);
//! env.reset(Some(7));
//! let mut ret = 0.0;
//! loop {
//!     // 3.0 is clipped to the torque limit 2.0.
//!     let step = env.step(&[3.0])?;
//!     ret += step.reward;
//!     if step.terminated || step.truncated {
//!         break;
//!     }
//! }
//! assert!(ret < 0.0);
//!
//! // Discrete actions are indices carried as f64.
//! let mut cartpole = caaps_envs::CartPole::new();
//! cartpole.reset(Some(0));
//! assert!(cartpole.step(&[1.0]).is_ok());
//! assert!(cartpole.step(&[2.0]).is_err());
//! # Ok::<(), caaps_core::CoreError>(())
//! ```

mod acrobot;
mod cartpole;
mod continuous_mountain_car;
mod mountain_car;
#[cfg(feature = "mujoco")]
pub mod mujoco;
mod pendulum;
pub mod trace;
mod util;
pub mod wrappers;

use caaps_core::EnvRegistry;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use continuous_mountain_car::MountainCarContinuous;
pub use mountain_car::MountainCar;
pub use pendulum::{Pendulum, angle_normalize};

/// Adds the five classic-control environments to `reg` (replacing any with
/// the same ids).
pub fn register_classic(reg: &mut EnvRegistry) {
    reg.register(
        CartPole::ID,
        "Gymnasium CartPole-v1: balance a pole on a cart; Discrete(2), 500 steps",
        || Box::new(CartPole::new()),
    );
    reg.register(
        Pendulum::ID,
        "Gymnasium Pendulum-v1: swing up a pendulum; Box(1) torque in [-2, 2], 200 steps",
        || Box::new(Pendulum::new()),
    );
    reg.register(
        MountainCar::ID,
        "Gymnasium MountainCar-v0: rock a car up a hill; Discrete(3), 200 steps",
        || Box::new(MountainCar::new()),
    );
    reg.register(
        MountainCarContinuous::ID,
        "Gymnasium MountainCarContinuous-v0: mountain car with a throttle; Box(1) in [-1, 1], 999 steps",
        || Box::new(MountainCarContinuous::new()),
    );
    reg.register(
        Acrobot::ID,
        "Gymnasium Acrobot-v1: swing up a two-link chain; Discrete(3), 500 steps",
        || Box::new(Acrobot::new()),
    );
}

/// The ids of the MuJoCo environments (feature `mujoco`), listed in every
/// build so that a build without the feature can say why it lacks them.
pub const MUJOCO_IDS: [&str; 7] = [
    "Hopper-v5",
    "HalfCheetah-v5",
    "Humanoid-v5",
    "Walker2d-v5",
    "Ant-v5",
    "InvertedPendulum-v5",
    "Humanoid-v5-45obs",
];

/// A registry with every environment of this crate. Without the `mujoco`
/// feature, asking it for a MuJoCo id says how to build with it.
pub fn registry() -> EnvRegistry {
    let mut reg = EnvRegistry::new();
    register_classic(&mut reg);
    #[cfg(feature = "mujoco")]
    mujoco::register(&mut reg);
    #[cfg(not(feature = "mujoco"))]
    for id in MUJOCO_IDS {
        reg.register_unavailable(
            id,
            "caaps-envs was built without its `mujoco` feature; build with \
             `--features mujoco` after `scripts/setup-mujoco.sh` (README: MuJoCo)",
        );
    }
    reg
}

#[cfg(test)]
mod tests {
    use caaps_core::{Env, Space};

    /// Without the feature a MuJoCo id says how to get it; with it,
    /// [`super::MUJOCO_IDS`] is exactly what the feature registers.
    #[test]
    fn mujoco_ids_are_registered_or_explained() {
        let reg = super::registry();
        #[cfg(not(feature = "mujoco"))]
        for id in super::MUJOCO_IDS {
            let e = reg.maker(id).err().unwrap().to_string();
            assert!(e.contains(id) && e.contains("--features mujoco"), "{e}");
        }
        #[cfg(feature = "mujoco")]
        {
            let ids: Vec<&str> = reg.specs()[5..].iter().map(|s| s.id.as_str()).collect();
            assert_eq!(ids, super::MUJOCO_IDS);
        }
        let e = reg.maker("Hopper-v9").err().unwrap().to_string();
        assert!(e.contains("unknown environment id"), "{e}");
    }

    #[test]
    fn registry_has_all_five_with_gymnasium_specs() {
        let mut reg = caaps_core::EnvRegistry::new();
        super::register_classic(&mut reg);
        let all = super::registry();
        let expected = [
            ("CartPole-v1", 4, Space::Discrete { n: 2 }, 500),
            ("Pendulum-v1", 3, Space::uniform_box(1, -2.0, 2.0), 200),
            ("MountainCar-v0", 2, Space::Discrete { n: 3 }, 200),
            (
                "MountainCarContinuous-v0",
                2,
                Space::uniform_box(1, -1.0, 1.0),
                999,
            ),
            ("Acrobot-v1", 6, Space::Discrete { n: 3 }, 500),
        ];
        assert_eq!(reg.specs().len(), expected.len());
        for (id, obs_dim, act, limit) in expected {
            let env: Box<dyn Env> = reg.make(id).unwrap();
            assert_eq!(env.id(), id);
            assert_eq!(env.observation_space().flat_dim(), obs_dim);
            assert_eq!(env.obs().len(), obs_dim);
            assert_eq!(env.action_space(), &act);
            assert_eq!(env.max_episode_steps(), Some(limit));
            assert!(all.make(id).is_ok());
        }
        assert!(reg.make("CartPole-v0").is_err());
    }

    #[test]
    fn observation_bounds_are_gymnasium_float32() {
        let reg = super::registry();
        let high = |id: &str| match reg.make(id).unwrap().observation_space() {
            Space::Box { high, .. } => high.clone(),
            Space::Discrete { .. } => unreachable!(),
        };
        assert_eq!(
            high("CartPole-v1"),
            vec![
                4.800000190734863,
                f64::INFINITY,
                0.41887903213500977,
                f64::INFINITY
            ]
        );
        assert_eq!(high("Pendulum-v1"), vec![1.0, 1.0, 8.0]);
        assert_eq!(
            high("MountainCar-v0"),
            vec![0.6000000238418579, 0.07000000029802322]
        );
        assert_eq!(
            high("Acrobot-v1"),
            vec![1.0, 1.0, 1.0, 1.0, 12.566370964050293, 28.274333953857422]
        );
    }
}
