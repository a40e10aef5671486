//! The CAAPS experiment end to end: one config, one command, the thesis'
//! tables and plots.
//!
//! [`Study`] runs the stages of `caaps run CONFIG.toml`:
//!
//! 1. train (PPO) or load the candidate policy set;
//! 2. train one selector per `w` with the configured trainer;
//! 3. evaluate the single policies (candidates and distilled baselines)
//!    and every meta-policy on the same validation episodes and the same
//!    test episodes, time their inference, measure candidate similarity;
//! 4. write `report.md`, `report.json` and the plots: choices on
//!    validation, numbers on test, paired differences and Pareto verdicts
//!    ([`protocol`]); with several training seeds (`seeds = [...]`), each
//!    seed in a folder of its own and the across-seed report beside them.
//!
//! Each stage's results live in the output folder and a stage whose
//! results exist is skipped, so a killed run resumes (the trainers
//! themselves checkpoint inside a stage).

pub mod config;
pub mod lock;
pub mod pipeline;
pub mod plots;
pub mod protocol;
pub mod report;
pub mod similarity;

pub use config::ExperimentConfig;
pub use pipeline::{Evaluation, Study};
