//! The cascade: candidates run cheapest first, and a learned gate after
//! each stage decides to act with that stage or to escalate to the next.
//!
//! # One step
//!
//! With stages `s_0, ..., s_{S-1}` (candidate indices, non-decreasing
//! FLOPs) and gates `g_0, ..., g_{S-2}`:
//!
//! ```text
//! for k in 0..S:
//!     a = policy[s_k](obs)                  # the stage runs
//!     if k == S - 1: act with a             # the last stage always acts
//!     z = g_k([norm(obs), a])               # the gate sees the stage's output
//!     if not escalate(z): act with a        # stop here
//! ```
//!
//! `escalate(z)` is `z > 0` for the deterministic cascade (CEM, evaluation)
//! and a Bernoulli draw with `P(escalate) = sigmoid(z / T)` for the
//! stochastic one (REINFORCE training).
//!
//! # Accounting: escalation is not free
//!
//! A step that stops at stage `k` ran stages `0..=k` and gates `0..=min(k,
//! S-2)`. Its [`Decision`] says so:
//!
//! - `candidate` = `s_k`, the stage whose action was applied;
//! - `policy_flops` = `sum_{j <= k} FLOPs(s_j)` (every stage run);
//! - `selector_flops` = the FLOPs of every gate run;
//! - `cost` = `sum_{j <= k} p(s_j)` + (with `charge_gates`, the default)
//!   `n_gates_run * FLOPs(gate) / FLOPs(largest candidate)`.
//!
//! [`Decision`]: caaps_core::Decision
//!
//! The stages' `p` come from the task's cost model, so a cascade that
//! escalates from the linear policy to `[64, 64]` under the thesis model
//! on Pendulum pays `0.2 + 0.7 + 1.0` if it passes through `[64]`; that is
//! why `stages` can skip candidates. Gates are charged by the linear FLOPs
//! ratio and not by the cost model because the thesis' `ceil(ln F)` would
//! price an 80-FLOP gate at half of a 17 000-FLOP policy.
//!
//! # Dwell
//!
//! With `min_dwell = d > 1` the exit stage is kept for `d` steps, and in
//! between only that stage runs (no cheaper stages, no gates), the analogue
//! of core's [`caaps_core::MetaPolicy::with_min_dwell`]. Switches are
//! counted by core's rollout from `candidate`, so
//! `RolloutSpec::switch_penalty` applies to cascades unchanged.
//!
//! # Where the parts live
//!
//! | file | what it holds |
//! |---|---|
//! | `agent.rs` | the agent: [`Cascade`] (one step, its [`caaps_core::Agent`] impl), [`GateMode`], [`GateRecord`], and [`CascadeFactory`], which builds cascades from flat gate parameters |
//! | `params.rs` | the flat parameter layout of the gates (gate 0 first), shared by the factory, the trainer and the file |
//! | `trainer.rs` | training: [`CascadeTask`] (what both trainers work on), the recorded episode ([`CascadeEpisode`], [`run_cascade_episode`]), REINFORCE ([`CascadeReinforce`], [`CascadeReinforceState`], [`gate_gradient`]) |
//! | `file.rs` | the trained cascade: [`TrainedCascade`], writing and reading it ([`gate_path`], [`load_cascade`]), and [`train_cascade`], which runs a trainer and returns it |

mod agent;
mod file;
mod params;
mod trainer;

pub use agent::{Cascade, CascadeFactory, GateMode, GateRecord};
pub(crate) use file::executor;
pub use file::{TrainedCascade, gate_path, load_cascade, train_cascade, train_cascade_on};
pub use trainer::{
    CascadeEpisode, CascadeReinforce, CascadeReinforceState, CascadeTask, gate_gradient,
    run_cascade_episode,
};
