//! The registry of seed streams: every `stream` argument of
//! [`crate::derive_seed`] in the workspace, in one place, so that two uses
//! cannot pick the same one by accident (a test checks that none
//! collide, ranges included).
//!
//! A stream names one family of draws of a run (the resets of PPO's
//! periodic evaluations, the members of a CEM population, ...); the index
//! names the item in it. The values are the ones the code has always used
//! (changing one changes every result that depends on it), which is why
//! they are hand-picked words rather than a counter.
//!
//! ```
//! use caaps_core::{derive_seed, streams};
//! let first_reset = derive_seed(7, streams::PPO_EVAL, 0);
//! assert_ne!(first_reset, derive_seed(7, streams::CEM_EVAL, 0));
//! ```

/// caaps-core: the [`crate::Trainer::init`] generator of the [`crate::Executor`].
pub const TRAINER_INIT: u64 = 0x1417;
/// caaps-core: iteration `i`'s generator of the [`crate::Executor`].
pub const TRAINER_ITER: u64 = 0x17E8;
/// caaps-core: the episode seeds of [`crate::RolloutObjective`].
pub const OBJECTIVE_ROLLOUT: u64 = 0x5EED;
/// caaps-core: an agent's own generator in [`crate::run_episode`].
pub const ROLLOUT_AGENT: u64 = 0xA6E7;
/// caaps-cem: population member `i`'s evaluation seed.
pub const CEM_EVAL: u64 = 0xCE3E;
/// caaps-pg: the run seed of one shape of a policy set (indexed by a
/// digest of the shape).
pub const PPO_SHAPE: u64 = 0x5AA9;
/// caaps-pg: the resets of `evaluate_policy`.
pub const PPO_EVAL: u64 = 0xE7A1;
/// caaps-pg: the hybrid's member evaluations.
pub const HYBRID_EVAL: u64 = 0xE7A;
/// caaps-pg: REINFORCE's episode resets.
pub const REINFORCE_ENV: u64 = 0xE11;
/// caaps-pg: REINFORCE's sampling of the selector.
pub const REINFORCE_AGENT: u64 = 0xA9E;
/// caaps-pg: DAgger's episode resets.
pub const DISTILL_EPISODE: u64 = 0xD157;
/// caaps-pg: a DAgger student's initial weights.
pub const DISTILL_INIT: u64 = 0xD158;
/// caaps-pg: DAgger's minibatch shuffles.
pub const DISTILL_TRAIN: u64 = 0xD159;
/// caaps-cascade: a cascade episode's reset.
pub const CASCADE_ENV: u64 = 0xCA5E;
/// caaps-cascade: a cascade's gate sampling.
pub const CASCADE_AGENT: u64 = 0xCA5A;
/// caaps-cascade: the budget selector's rollouts.
pub const BUDGET_ROLLOUT: u64 = 0xB0D6;
/// caaps-cascade: the budgets drawn for the budget selector's rollouts.
pub const BUDGET_DRAW: u64 = 0xB0D7;
/// caaps (the study): selector `i`'s training seed.
pub const STUDY_SELECTOR: u64 = 0x5E1E;
/// caaps (the study): the DAgger seed of student `i`.
pub const STUDY_DISTILL: u64 = 0xD1D1;
/// caaps (the study): a distilled student's PPO fine-tuning seed.
pub const STUDY_FINETUNE: u64 = 0xF17E;
/// caaps (the study): the DAgger seed of distilled baseline `j`.
pub const STUDY_BASELINE: u64 = 0xBA5E;
/// caaps (the study): the episodes on which agents are timed.
pub const STUDY_TIMING: u64 = 77;
/// caaps (the report): the bootstrap over training seeds.
pub const REPORT_BOOTSTRAP: u64 = 0xB007;
/// caaps-obks: the placement experiment's per-CFA terrain of map `m`
/// (the stream is the CFA's index, `0..ROVER_MAX_CFAS`).
pub const ROVER_CFA_BASE: u64 = 0;
/// caaps-obks: the most CFA values (rock densities) an experiment may
/// list; the streams `ROVER_CFA_BASE..+ROVER_MAX_CFAS` and
/// `ROVER_TEST..+ROVER_MAX_CFAS` are reserved.
pub const ROVER_MAX_CFAS: u64 = 64;
/// caaps-obks: the placement experiment's own generator.
pub const ROVER_PLACEMENT: u64 = 99;
/// caaps-obks: the selector study's training maps.
pub const ROVER_TRAIN: u64 = 0x7A1;
/// caaps-obks: the selector study's test maps of CFA `c` (stream
/// `ROVER_TEST + c`).
pub const ROVER_TEST: u64 = 0x7E5;
/// caaps-obks: the CFAs drawn for the selector study's training maps.
pub const ROVER_TRAIN_CFA: u64 = 0xCFA;
/// caaps-obks: the rover selector's training seed, and inside it the
/// initial weights of the gradient fit.
pub const ROVER_SELECTOR: u64 = 0x5E1;

/// Not a stream but a fixed seed: the first reset of PPO's periodic
/// evaluations (`eval_every`), the same for every update so the kept
/// policy is chosen on the same episodes.
pub const PPO_SELECTION_SEED: u64 = 0x5E1E_C7ED_BE57;

/// Every stream, with its name and how many consecutive values it takes
/// (1 for a single stream, the reserved width for a range), for the
/// collision check.
pub const ALL: &[(&str, u64, u64)] = &[
    ("TRAINER_INIT", TRAINER_INIT, 1),
    ("TRAINER_ITER", TRAINER_ITER, 1),
    ("OBJECTIVE_ROLLOUT", OBJECTIVE_ROLLOUT, 1),
    ("ROLLOUT_AGENT", ROLLOUT_AGENT, 1),
    ("CEM_EVAL", CEM_EVAL, 1),
    ("PPO_SHAPE", PPO_SHAPE, 1),
    ("PPO_EVAL", PPO_EVAL, 1),
    ("HYBRID_EVAL", HYBRID_EVAL, 1),
    ("REINFORCE_ENV", REINFORCE_ENV, 1),
    ("REINFORCE_AGENT", REINFORCE_AGENT, 1),
    ("DISTILL_EPISODE", DISTILL_EPISODE, 1),
    ("DISTILL_INIT", DISTILL_INIT, 1),
    ("DISTILL_TRAIN", DISTILL_TRAIN, 1),
    ("CASCADE_ENV", CASCADE_ENV, 1),
    ("CASCADE_AGENT", CASCADE_AGENT, 1),
    ("BUDGET_ROLLOUT", BUDGET_ROLLOUT, 1),
    ("BUDGET_DRAW", BUDGET_DRAW, 1),
    ("STUDY_SELECTOR", STUDY_SELECTOR, 1),
    ("STUDY_DISTILL", STUDY_DISTILL, 1),
    ("STUDY_FINETUNE", STUDY_FINETUNE, 1),
    ("STUDY_BASELINE", STUDY_BASELINE, 1),
    ("STUDY_TIMING", STUDY_TIMING, 1),
    ("REPORT_BOOTSTRAP", REPORT_BOOTSTRAP, 1),
    ("ROVER_CFA_BASE", ROVER_CFA_BASE, ROVER_MAX_CFAS),
    ("ROVER_PLACEMENT", ROVER_PLACEMENT, 1),
    ("ROVER_TRAIN", ROVER_TRAIN, 1),
    ("ROVER_TEST", ROVER_TEST, ROVER_MAX_CFAS),
    ("ROVER_TRAIN_CFA", ROVER_TRAIN_CFA, 1),
    ("ROVER_SELECTOR", ROVER_SELECTOR, 1),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_two_streams_collide() {
        for (i, (a, sa, na)) in ALL.iter().enumerate() {
            for (b, sb, nb) in &ALL[i + 1..] {
                let overlap = sa < &(sb + nb) && sb < &(sa + na);
                assert!(
                    !overlap,
                    "streams {a} ({sa:#x}+{na}) and {b} ({sb:#x}+{nb}) overlap"
                );
            }
        }
    }

    #[test]
    fn the_registry_lists_every_stream_once() {
        // 27 streams and 2 reserved ranges (a new one must be added to `ALL`).
        assert_eq!(ALL.len(), 29);
        let mut names: Vec<_> = ALL.iter().map(|(n, ..)| *n).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), ALL.len());
    }
}
