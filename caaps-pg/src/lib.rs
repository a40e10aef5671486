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
//!
//! [`train_policy_set`] trains the four candidate shapes of SPEC.md from one
//! config in one call and writes core model files with their training
//! curves (the function the CLI calls). [`distill()`] copies a teacher into
//! smaller candidates by DAgger, and [`finetune_policy`] continues PPO from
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
//! ## Gradients: hand-written backpropagation over faer products
//!
//! [`grad`] runs the candidate and selector MLPs on minibatches and
//! back-propagates by hand (`dW += X^T D`, `db += sum D`, `dX = D W^T`,
//! then `* (1 - h^2)`); the three products per layer go through faer
//! 0.24's sequential `matmul`. Every gradient is checked against central
//! finite differences in the tests: the MLP alone (tanh and ReLU), the
//! full PPO minibatch loss (clipped surrogate, clipped value loss, entropy,
//! Gaussian and categorical heads) and the REINFORCE loss through the
//! softmax with temperature. An autodiff crate was not needed: the nets are
//! small dense stacks with two heads, and the backward pass is 40 lines.
//!
//! `cargo bench -p caaps-pg --bench grad` decides the product kernel:
//! forward + backward of a 250-row minibatch (SB3's 8000 frames / 32
//! minibatches), measured on the shared project machine (2 cores, busy):
//!
//! | network | faer `matmul` (used) | hand-written 4x16 register tile |
//! |---|---|---|
//! | `[64, 64, 64]` | 0.45 ms (0.61 ms in a second run) | 0.70 ms (1.18 ms) |
//! | `[64, 64]` | 0.21 ms (0.27 ms) | 0.47 ms (0.72 ms) |
//!
//! faer's small-matrix kernels win by 1.5-2.7x, so the library uses them
//! (with `Par::Seq`: results do not depend on the number of threads).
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
//! Measured (100 evaluation episodes, deterministic action, seed 0, one
//! thread; `cargo run --release -p caaps-pg --example ppo_train -- ENV
//! HIDDEN UPDATES FRAMES [SEED] [key=value]`):
//!
//! | env | shape | budget | settings | return |
//! |---|---|---|---|---|
//! | CartPole-v1 | `[64]` | 15 x 32000 frames | Table A.1, `clip_range_vf=null` | 500.0 +- 0.0 |
//! | CartPole-v1 | `[64,64]` | 15 x 32000 | same | 500.0 +- 0.0 |
//! | CartPole-v1 | `[64,64,64]` | 15 x 32000 | same | 500.0 +- 0.0 |
//! | Pendulum-v1 | `[64,64]` | 30 x 8000 frames | Table A.1 | -162.4 +- 22.5 |
//! | Pendulum-v1 | `[64,64]` | 40 x 32000 frames | Table A.1 | -148.9 +- 19.8 |
//!
//! With value clipping at 0.2 (the Table A.1 default) CartPole reaches 500
//! during training and then falls back to about 250: the clip holds the
//! value function within 0.2 of its old prediction per update, too slow
//! for the growing returns once episodes reach the limit. Without it (or
//! without observation normalisation) it stays at 500. Pendulum learns
//! with either setting.
//!
//! Speed (training frames per second, one thread each, Pendulum-v1,
//! policy `[64, 64, 64]`, value `[64, 64]`, 8000 frames per update, 32
//! minibatches, 10 epochs, same machine at the same time):
//! Stable-Baselines3 2.9.2 (`scripts/peers/sb3_ppo_peer.py
//! Pendulum-v1 40000 64,64,64 1`) against caaps-pg (`ppo_train
//! Pendulum-v1 64,64,64 5 8000`, `RAYON_NUM_THREADS=1`, wall clock
//! including start-up):
//!
//! | machine load | SB3 | caaps-pg | ratio |
//! |---|---|---|---|
//! | busy (load average 5.5 on 2 cores) | 1553 frames/s | 18742 frames/s | 12x |
//! | quiet (load average 1.4) | 2693 frames/s | 47949-51946 frames/s | 18-19x |
//!
//! ## REINFORCE ([`reinforce`])
//!
//! On the softmax selector with the augmented reward `r - w p(chosen)`
//! (plus the switching penalty), a baseline (none, running mean per time
//! step, or a learned value network of the state and the elapsed time,
//! the default), an entropy bonus, normalised advantages (Monte-Carlo, or
//! GAE over decisions with `gae_lambda < 1`) and a clipped Adam step.
//!
//! Convergence on the test task whose answer is known (candidate A right
//! for `x > 0`, B for `x < 0`; 8 episodes of 20 steps per iteration; a run
//! converges when the argmax selector is right on 95% of a grid of `x`;
//! `cargo test -p caaps-pg --release --test reinforce -- --ignored
//! --nocapture`):
//!
//! | baseline | 30 iterations | 60 iterations |
//! |---|---|---|
//! | none | 13/20 seeds | 19/20 |
//! | running mean | 19/20 | 20/20 |
//! | value network (default) | 20/20 | 20/20 |
//!
//! On Pendulum-v1 over four PPO candidates (`w = 1`) it is less reliable:
//! in the comparison below one run in three ends far below the others at
//! each budget (-322.7, -319.5), the instability the thesis reported,
//! while its best run (-210.2 at 7482 FLOPs per step) is the best selector
//! of the table.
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
//! Comparison at equal environment steps (`cargo run --release --example
//! hybrid_selector`, Pendulum-v1, four PPO candidates, `w = 1`, thesis
//! costs, CEM with 20 samples / 5 elites / 2 rollouts / common random
//! numbers for both CEM and the hybrid; each trained selector scored as
//! deployed, argmax, on 100 fresh episodes; augmented return, higher is
//! better; seeds 0, 1, 2):
//!
//! | env steps | CEM | REINFORCE | hybrid |
//! |---|---|---|---|
//! | 240 000 | -271.7, -242.4, -237.1 (mean -250.4) | -228.8, -234.1, -322.7 (mean -261.9) | -236.1, -230.9, -229.8 (mean -232.3) |
//! | 480 000 | -270.8, -243.1, -237.8 (mean -250.6) | -210.2, -319.5, -231.4 (mean -253.7) | -229.6, -229.9, -229.0 (mean -229.5) |
//!
//! The hybrid beats CEM alone on every seed at both budgets and REINFORCE
//! alone on the mean and the worst case (REINFORCE's best run is better);
//! it is the only method whose three runs agree within 7. What it finds is
//! close to running the large candidate everywhere (about 16 000 FLOPs per
//! step), not yet a cheaper mix. On the sign task, where REINFORCE needs a
//! median of 480 steps, the hybrid and CEM both need a median of 3200
//! (`cargo test -p caaps-pg --release --test hybrid -- --ignored
//! --nocapture`): there the gradient alone is best.

pub mod adam;
pub mod config;
pub mod distill;
pub mod error;
pub mod grad;
pub mod hybrid;
pub mod ppo;
pub mod reinforce;

pub use adam::{Adam, AdamConfig};
pub use config::{Baseline, PgConfig, PpoConfig, ReinforceConfig};
pub use distill::{DistillConfig, DistillReport, FinetuneConfig, check_distilled_with, distill};
pub use error::{PgError, Result};
pub use hybrid::{Hybrid, HybridConfig, HybridState};
pub use ppo::{
    BestPolicy, Finetuned, Ppo, PpoProblem, PpoState, evaluate_policy, finetune_policy, shape_name,
    shape_stem, thesis_shapes, train_policy, train_policy_set,
};
pub use reinforce::{Reinforce, ReinforceState, run_selector_episode};
