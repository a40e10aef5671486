//! # caaps-obks: the rover study of the thesis (chapter 4)
//!
//! A six-wheel rocker-bogie rover (Mars 2020 class geometry) plans paths on
//! rocky height maps; every candidate pose is checked by one of two
//! checkers:
//!
//! - **ACE** ([`ace`]): fast, non-iterative, conservative bounds on wheel
//!   heights, suspension angles, attitude and belly clearance. It may call a
//!   safe pose unsafe, never the reverse (property-tested against OBKS).
//! - **OBKS** ([`obks`]): optimization-based kinematic settling, a 6x6
//!   bounded nonlinear least-squares problem (`r_i(u) = wheel_z_i(u) -
//!   R_wheel - h(x_i(u), y_i(u))` for the six wheels, unknowns
//!   `u = (z, roll, pitch, delta, bogie_l, bogie_r)`) solved by a bounded
//!   Levenberg-Marquardt that implements argmin's `Solver` trait.
//!
//! Files: [`terrain`] (Golombek-Rapp rock fields, contact-patch dilation,
//! bilinear interpolation), [`rover`] (geometry, forward kinematics,
//! analytic Jacobian, safety criteria), [`obks`], [`ace`], [`planner`]
//! (ENav-style arc-primitive planner over a [`planner::SafetyChecker`]),
//! [`select`] (the learned checker selector of Fig. 4.3: map features,
//! labels, training), [`experiments`] (Figures 4.1-4.3 as library entry
//! points, one file per experiment, and
//! [`experiments::run_experiment_from_file`], what
//! `caaps rover placement|traverse|select [CONFIG] --out DIR` calls),
//! [`config`] (every choice the thesis leaves open as a documented,
//! validated field; `docs/THESIS.md#rover-study`;
//! [`config::StudyConfig`] is the one TOML file of all three experiments)
//! and [`error`].
//!
//! ```
//! use caaps_obks::{ace::Ace, config::RoverConfig, obks::Obks, rover::PlanarPose};
//! use caaps_obks::terrain::{HeightMap, Terrain};
//!
//! // A 10 m x 10 m flat map at 0.05 m, 0.2 m contact patch.
//! let raw = HeightMap::flat(201, 201, 0.05, 0.0)?;
//! let terrain = Terrain::from_height_map(raw, 0.2)?;
//! let cfg = RoverConfig::default();
//! let pose = PlanarPose::new(5.0, 5.0, 0.3);
//!
//! let obks = Obks::new(&cfg)?;
//! let report = obks.check(&terrain, &pose, None)?;
//! assert!(report.verdict.safe);
//! // On flat ground the body sits exactly one wheel radius up, level.
//! assert!((report.settled.u[0] - 0.263).abs() < 1e-9);
//!
//! let ace = Ace::new(&cfg)?;
//! let maps = ace.prepare(&terrain);
//! assert!(ace.check(&terrain, &maps, &pose)?.verdict.safe);
//! # Ok::<(), caaps_obks::error::ObksError>(())
//! ```
//!
//! # Solver choices
//!
//! - **Step strategy.** The projected step (freeze variables at an active
//!   bound whose gradient points out, solve the free block, project,
//!   backtrack) is the default and much cheaper than the exact box QP per
//!   step (clarabel), which stays selectable (`obks.step = "box_qp"`); both
//!   reach the same settled states in the tests (flat ground,
//!   hand-computed steps, the property tests).
//! - **Inner linear solve.** faer is tuned for large matrices; at 6x6 a
//!   stack-allocated hand Cholesky is the faster solve, so it is the
//!   default backend (`obks.linear_solver = "fixed6"`); faer and nalgebra
//!   stay selectable. faer is still the type of the argmin-facing Jacobian
//!   (`argmin::core::Jacobian` for [`obks::SettleProblem`] returns a
//!   `faer::Mat<f64>`).
//! - **SciPy peer.** `bench/scipy_obks_peer.py` solves the same residual
//!   (same geometry, contact map, bilinear interpolation, box, start) with
//!   `scipy.optimize.least_squares(method="trf", bounds=...)`, the
//!   comparison a user would make first.
//!
//! # The learned checker selector (Fig. 4.3)
//!
//! Both checkers drive every map; the label is the one that reaches the
//! goal, then the one with the lower planning time under the cost model in
//! use (`planner.cost_model`: `flight`, the default, prices the work on the
//! rover's computer by [`config::FlightCostModel`], the thesis' 13.7 ms per
//! OBKS query; `measured` by this machine's [`config::PlanningCostModel`]).
//! Either is deterministic in the work done, so labels do not depend on
//! machine load or thread count; every report gives the measured wall time
//! and the flight model's time side by side. A core [`caaps_core::MlpSelector`] (16
//! map features -> 8 tanh -> 2 scores, the thesis' CAAPS selector shape,
//! with the training set's normaliser) is trained by softmax cross-entropy
//! with Adam (`caaps_nn::grad`; the core `Trainer` [`select::SelectorFit`],
//! one epoch per iteration), or by caaps-cem on training accuracy
//! (`select.trainer = { kind = "cem" }`), either run by core's `Executor`,
//! and saved as `selector.safetensors`.
//!
//! # Cargo features
//!
//! - **`plots`** (default): the experiments draw their figures
//!   (`fig4_1`, `fig4_2`, `fig4_3`, SVG and PNG) with plotters. Without it
//!   (`--no-default-features`) plotters is not built and the `write_*`
//!   functions of [`experiments`] write the markdown tables, JSON results
//!   and (for `select`) the model file only; everything else, every number
//!   included, is the same.
//!
//! # Running the study
//!
//! ```text
//! caaps rover placement [CONFIG] --out OUT     # Fig. 4.1: fraction safe, query time per CFA
//! caaps rover traverse  [CONFIG] --out OUT     # Fig. 4.2: 20 m traversals
//! caaps rover select    [CONFIG] --out OUT     # Fig. 4.3: the learned checker selector
//! cargo run --release -p caaps-obks --example rover_study -- select OUT [CONFIG]
//! cargo bench -p caaps-obks --bench settle
//! ```
//!
//! What they measure (query costs, the SciPy comparison, placement,
//! traversals and the selector's accuracy against the thesis') is in
//! docs/RESULTS.md, "Rover study"; what the thesis reports, and which
//! choices of this crate it leaves open, in `docs/THESIS.md#rover-study`.

pub mod ace;
pub mod config;
pub mod error;
pub mod experiments;
pub mod obks;
pub mod planner;
pub mod rover;
pub mod select;
pub mod terrain;

pub use ace::{Ace, AceMaps, AceReport};
pub use config::{CheckerKind, RoverConfig, TerrainConfig};
pub use config::{SelectConfig, StudyConfig};
pub use error::{ObksError, Result};
pub use experiments::{Experiment, run_experiment_from_file, run_select, write_select};
pub use obks::{Obks, ObksReport, ObksSolver, ObksState, SettleProblem, Settled};
pub use planner::{AceChecker, AceObksChecker, ObksChecker, Planner, SafetyChecker};
pub use rover::{PlanarPose, Rover, Verdict};
pub use terrain::{HeightMap, Terrain};
