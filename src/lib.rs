//! # caaps
//!
//! Context-Aware Adaptive Policy Selection: a small learned selector picks,
//! at every step, which of several pre-trained policies of different cost
//! acts, trained to maximise task reward minus `w` times the compute it
//! spends (the thesis' method, `docs/THESIS.md#the-problem`).
//!
//! This facade re-exports every crate of the workspace under one name:
//!
//! | module | crate | what it holds |
//! |---|---|---|
//! | [`core`] | caaps-core | environments, policies, cost models, selectors, the meta-policy, rollouts, objectives, the trainer loop, model files |
//! | [`envs`] | caaps-envs | Gymnasium classic control ports; MuJoCo v5 tasks behind the `mujoco` feature |
//! | [`cem`] | caaps-cem | the Cross-Entropy Method trainer |
//! | [`pg`] | caaps-pg | PPO for candidates, REINFORCE and a CEM-RL hybrid for selectors, DAgger distillation |
//! | [`cascade`] | caaps-cascade | cascade and budget-conditioned selectors |
//! | [`obks`] | caaps-obks | the rover study (terrain, ACE, OBKS, planner) |
//!
//! and holds the experiment pipeline behind the `caaps` binary
//! ([`experiment`]: a study config, its stages, the evaluation protocol and
//! the report). Each crate's docs open with a runnable example; the README
//! shows the library path from a policy set to a trained selector.

pub use caaps_cascade as cascade;
pub use caaps_cem as cem;
pub use caaps_core as core;
pub use caaps_envs as envs;
pub use caaps_nn as nn;
pub use caaps_obks as obks;
pub use caaps_pg as pg;

pub mod experiment;
