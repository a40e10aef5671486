//! # caaps-pg
//!
//! Policy-gradient trainers for caaps, each a core [`caaps_core::Trainer`]
//! run by core's [`caaps_core::Executor`] (observers, checkpoints, exact
//! resume), configured by a serde struct whose `Default` is the thesis'
//! setting and validated once with a typed error per bad value
//! ([`PgError::field`] names it):
//!
//! | trainer | config (`kind`) | problem | trains |
//! |---|---|---|---|
//! | [`Ppo`] | [`PpoConfig`] (`"ppo"`) | [`PpoProblem`] (an environment) | candidate policies |
//! | [`Reinforce`] | [`ReinforceConfig`] (`"reinforce"`) | [`caaps_core::SelectorTask`] | the softmax selector |
//! | [`Hybrid`] | [`HybridConfig`] (`"hybrid"`) | [`caaps_core::SelectorTask`] | the selector, CEM-RL style |
//! | [`Dagger`] | [`DistillConfig`] (`[policies.distill]`) | [`DaggerTask`] (a teacher and its environment) | a student copying the teacher |
//!
//! [`train_policy_set`] trains the thesis' four candidate shapes
//! (`docs/THESIS.md#candidates-and-their-cost`) from one
//! config in one call and writes core model files with their training
//! curves (the function the CLI calls). [`distill()`] copies a teacher into
//! smaller candidates by DAgger (a [`Dagger`] run to the end), and [`finetune_policy`] continues PPO from
//! a trained policy ([`Ppo::starting_from`], with
//! [`PpoConfig::value_warmup`] updates that train only the fresh value
//! network first).
//!
//! ```
//! use caaps_core::Executor;
//! use caaps_pg::{Ppo, PpoConfig, PpoProblem, evaluate_policy};
//!
//! let registry = caaps_envs::registry();
//! let problem = PpoProblem::new(&registry, "CartPole-v1")?;
//! let cfg = PpoConfig { updates: 3, frames_per_update: 2000, n_minibatches: 4, ..Default::default() };
//! let run = Executor::new(Ppo::new(cfg, &[64])?, 0).run(&problem)?;
//! assert_eq!(run.state.frames, 6000);
//! let report = evaluate_policy(&problem.maker, &run.state.policy, 10, 1)?;
//! assert!(report.task_return.mean > 9.0); // CartPole gives at least 9 steps
//!
//! // every bad value is rejected with the field it came from
//! let bad = PpoConfig { clip_range: 0.0, ..Default::default() };
//! assert_eq!(bad.validate().unwrap_err().field(), Some("clip_range"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Gradients
//!
//! The batched forward and backward passes of the MLPs and Adam are
//! caaps-nn's ([`caaps_nn::grad`], [`caaps_nn::Adam`]), shared with the
//! cascade's gates and the rover's selector. The PPO and REINFORCE losses
//! written over them are checked against central finite differences in
//! this crate's tests.
//!
//! ## PPO ([`ppo`])
//!
//! PPO2's algorithm with the thesis' Table A.1 as defaults: clipped
//! surrogate, GAE, value clipping (PPO2's `max` form), a separate `[64, 64]`
//! tanh value network (SB3's `net_arch=dict(pi=hidden, vf=[64, 64])`),
//! running observation normalisation (saved in the policy file), reward
//! scaling by the running std of the discounted return, per-minibatch
//! advantage normalisation, one Adam (`eps = 1e-5`) over all parameters
//! with global gradient-norm clipping, orthogonal initialisation, Gaussian
//! head with state-independent log std or categorical head. Episodes cut by
//! the time limit are bootstrapped with `gamma V(s_T)`. Each update starts
//! from fresh resets seeded by the iteration's generator, so a resumed run
//! is bit-identical to an uninterrupted one (tested).
//!
//! Table A.1's value clip (0.2) is too slow for CartPole's growing returns
//! once episodes reach the time limit; `clip_range_vf = None` is the
//! override. The example `ppo_train` (`cargo run --release -p caaps-pg
//! --example ppo_train -- ENV HIDDEN UPDATES FRAMES [SEED] [key=value]`)
//! trains one policy; its returns, and its speed against Stable-Baselines3,
//! are in docs/RESULTS.md, "PPO".
//!
//! ## REINFORCE ([`reinforce`])
//!
//! On the softmax selector with the augmented reward `r - w p(chosen)`
//! (plus the switching penalty), a baseline (none, running mean per time
//! step, or a learned value network of the state and the elapsed time,
//! the default), an entropy bonus, normalised advantages (Monte-Carlo, or
//! GAE over decisions with `gae_lambda < 1`) and a clipped Adam step.
//!
//! Its convergence is tested on a task whose answer is known
//! ([`caaps_core::testing`]; `cargo test -p caaps-pg --release --test
//! reinforce -- --ignored --nocapture` runs it over 20 seeds). On Pendulum
//! it varies more from run to run than CEM, the instability the thesis
//! reported (`docs/THESIS.md#cem-training`); docs/RESULTS.md, "REINFORCE
//! and the hybrid", has both.
//!
//! ## Hybrid ([`hybrid`])
//!
//! CEM-RL's scheme on caaps-cem's sample/update split: half of each CEM
//! population takes REINFORCE steps (GAE(0.9) advantages from the shared
//! critic) before evaluation, the moved members go back into the CEM
//! update, and all members share one learned baseline fitted to every
//! episode of the generation. See the module docs for why this design and
//! not ERL. The gradient step size (0.3) is on the scale of the CEM
//! distribution (initial variance 1): with 0.01 the members hardly moved
//! and the hybrid was no better than CEM.
//!
//! `cargo run --release --example hybrid_selector` compares it with CEM
//! and REINFORCE alone at equal environment steps (Pendulum-v1, four PPO
//! candidates, `w = 1`); the outcome is in docs/RESULTS.md, "REINFORCE and
//! the hybrid".

pub mod config;
pub mod distill;
pub mod error;
pub mod hybrid;
pub mod policy_set;
pub mod ppo;
pub mod reinforce;

pub use config::{Baseline, PgConfig, PpoConfig, ReinforceConfig};
pub use distill::{
    Dagger, DaggerState, DaggerTask, DistillConfig, DistillReport, FinetuneConfig, Teacher,
    TeacherRule, check_distilled_with, dagger_checkpoint, distill, distill_in, distilled_with,
};
pub use error::{PgError, Result};
pub use hybrid::{Hybrid, HybridConfig, HybridState};
pub use policy_set::{
    Finetuned, check_policy_file, finetune_policy, shape_name, shape_seed, shape_stem,
    thesis_shapes, train_policy, train_policy_set,
};
pub use ppo::{BestPolicy, Ppo, PpoProblem, PpoState, evaluate_policy};
pub use reinforce::{Reinforce, ReinforceState, run_selector_episode};
