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
//!
//! ```no_run
//! use caaps::experiment::{ExperimentConfig, Quiet, Study};
//!
//! # fn main() -> Result<(), caaps::experiment::ExperimentError> {
//! let cfg = ExperimentConfig::from_file("examples/configs/pendulum.toml".as_ref())?;
//! let mut study = Study::new(cfg, false)?; // checks, writes nothing
//! study.open(&mut Quiet)?; // the folder's lock, torn files, config.toml
//! study.run(&mut Quiet)?; // every stage not done yet
//! # Ok(())
//! # }
//! ```
//!
//! The stages print nothing: what a study does is told to the
//! [`StudyObserver`] its caller passes ([`Printer`], the `caaps`
//! command's, prints one line per event), and errors are
//! [`ExperimentError`]s.

pub mod config;
pub mod error;
pub mod lock;
pub mod plots;
pub mod protocol;
pub mod report;
pub mod similarity;
pub mod study;
pub mod zoo;

/// The former name of [`study`].
pub use study as pipeline;

pub use config::ExperimentConfig;
pub use error::ExperimentError;
pub use study::{BaselineEval, CaapsEval, Evaluation, Protocol, Trajectory};
pub use study::{Channel, Printer, Quiet, Stage, Study, StudyEvent, StudyObserver};
