//! The CAAPS experiment end to end: one config, one command, the thesis'
//! tables and plots.
//!
//! [`Study`] runs the stages of `caaps run CONFIG.toml`:
//!
//! 1. train (PPO) or load the candidate policy set;
//! 2. train one selector per `w` with the configured trainer;
//! 3. evaluate the single policies and every meta-policy on the same fixed
//!    evaluation seeds, time their inference, measure candidate similarity;
//! 4. write `report.md`, `report.json` and the plots.
//!
//! Each stage's results live in the output folder and a stage whose
//! results exist is skipped, so a killed run resumes (the trainers
//! themselves checkpoint inside a stage).

pub mod config;
pub mod pipeline;
pub mod plots;
pub mod report;
pub mod similarity;

pub use config::ExperimentConfig;
pub use pipeline::{Evaluation, Study};
