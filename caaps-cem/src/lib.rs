//! # caaps-cem
//!
//! The Cross-Entropy Method, the trainer of the thesis (Algorithm 2, with
//! Table A.2 as the defaults; `docs/THESIS.md#cem-training`), as a [`caaps_core::Trainer`] over any
//! [`caaps_core::Objective`]: the CAAPS selector objective
//! (`SelectorTask::objective(SelectMode::Argmax)`), a policy's weights
//! ([`PolicyFactory`] with `RolloutObjective`), or any function
//! ([`caaps_core::FnObjective`]).
//!
//! - [`CemConfig`]: serde configuration (`kind = "cem"`), [`Default`] =
//!   Table A.2 (1000 samples, 20 elites, 100 epochs, initial mean 0,
//!   initial variance 10; the table's 10 rollouts per sample are the
//!   objective's). Validated once ([`CemConfig::check`]); every bad value is
//!   its own [`CemError`] variant naming the field.
//! - Options, each off by default, each from the literature: extra variance
//!   noise with a decay ([`NoiseSchedule`]; Szita & Lorincz 2006, CEM-RL),
//!   log-weighted elites ([`EliteWeights::Log`]) and antithetic sampling
//!   (CEM-RL's sepCEM, Pourchot & Sigaud 2019), elitism (sepCEM), best-so-far
//!   tracking, a variance floor, common random numbers.
//! - [`Cem`]: the trainer. Run it with core's [`caaps_core::Executor`]
//!   (progress, metrics per epoch, checkpoints, exact resume). Its epoch is
//!   also public in two halves, [`Cem::sample_population`] and
//!   [`Cem::update`], for hybrids (CEM-RL in caaps-pg) that change members
//!   in between.
//! - [`CemState`]: the diagonal Gaussian and the remembered samples; all of
//!   it is checkpointed.
//!
//! Results depend on the seed only: member `i` of an epoch is evaluated
//! with a seed derived from the epoch's generator and `i`, never from a
//! thread, so 1 and 2 threads give the same bits.
//!
//! ```
//! use caaps_cem::{Cem, CemConfig};
//! use caaps_core::{BlackBox, Executor, FnObjective, SerialEvaluator};
//!
//! // Maximise -|x - 1|^2 in 5 dimensions.
//! let objective = FnObjective::new(5, |x: &[f64], _seed| {
//!     -x.iter().map(|v| (v - 1.0).powi(2)).sum::<f64>()
//! });
//! let config = CemConfig::default().samples(50).elites(10).epochs(40);
//! let cem = Cem::new(config)?;
//! let run = Executor::new(cem, 7).run(&BlackBox::new(&objective, &SerialEvaluator))?;
//! assert_eq!(run.iters, 40);
//! assert!(run.state.mean.iter().all(|m| (m - 1.0).abs() < 1e-3));
//! assert!(run.last_metrics.get("best").unwrap() > -1e-5);
//!
//! // Every bad value is a typed error that names its field.
//! let err = Cem::new(CemConfig::default().elites(2000)).unwrap_err();
//! assert_eq!(err.field(), Some("elites"));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Speed
//!
//! `cargo bench -p caaps-cem --bench pendulum` times Table A.2 epochs on
//! the CAAPS Pendulum-v1 selector objective (four random-weight candidates
//! `[]`, `[64]`, `[64,64]`, `[64,64,64]`, thesis selector with 132
//! parameters; 1000 samples x 10 rollouts x 200 steps = 2e6 meta-policy
//! steps per epoch), and with `CEM_BENCH_FULL=1` the whole 100-epoch run
//! through `Executor`. The trainer's own work (sampling, ranking, refit) is
//! a fraction of a percent of an epoch: the time is in the rollouts.
//! Measured numbers, with one and two threads and against the numpy peer:
//! docs/RESULTS.md, "CEM" and "Meta-policy rollout against the numpy peer".

mod cem;
mod config;
mod error;
mod policy;
mod state;

pub use cem::{Cem, EpochStats};
pub use config::{CemConfig, EliteWeights, NoiseSchedule, ValidCemConfig};
pub use error::{CemError, Result};
pub use policy::PolicyFactory;
pub use state::{CemState, Member};
