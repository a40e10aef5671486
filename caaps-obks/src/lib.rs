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
//! points, and [`experiments::run_experiment_from_file`], what
//! `caaps rover placement|traverse|select [CONFIG] --out DIR` calls),
//! [`config`] (every CHOICE of `ROVER.md` as a documented, validated field;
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
//! # Solver choices and measured cost
//!
//! Numbers: `cargo bench -p caaps-obks --bench settle`, release profile, on
//! the shared 2-core development machine (load 2-4 from other builds, so
//! treat them as +-30 %), a 12 m x 12 m map at 7 % CFA, 256 random queries
//! cycled, criterion median per query:
//!
//! | what | median per query |
//! |---|---|
//! | OBKS settle, projected step, hand 6x6 Cholesky (default) | 1.5 us |
//! | OBKS settle, projected step, nalgebra `Matrix6` Cholesky | 1.5 us |
//! | OBKS settle, projected step, faer `Mat` LLT | 2.2 us |
//! | OBKS settle, exact box QP per step (clarabel) | 31 us |
//! | OBKS check (settle + belly clearance over every cell + wheel drop) | 7.8 us |
//! | ACE check | 0.71 us |
//! | 6x6 SPD solve alone: hand / nalgebra / faer | 96 ns / 189 ns / 630 ns |
//! | ACE per-map preparation (filters, 12 m map) | 4.9 ms |
//!
//! - **Step strategy.** The projected step (freeze variables at an active
//!   bound whose gradient points out, solve the free block, project,
//!   backtrack) is the default: about 20x cheaper than the exact box QP,
//!   whose interior-point solve costs more than a whole projected settle,
//!   while both reach the same settled states in the tests (flat ground,
//!   hand-computed steps, the property tests). The QP step stays selectable
//!   (`obks.step = "box_qp"`).
//! - **Inner linear solve.** faer is tuned for large matrices; at 6x6 its
//!   LLT (with the `Mat` allocation) costs 630 ns against 96 ns for a
//!   stack-allocated hand Cholesky, so the default backend is the hand solve
//!   (`obks.linear_solver = "fixed6"`); faer and nalgebra stay selectable.
//!   faer is still the type of the argmin-facing Jacobian
//!   (`argmin::core::Jacobian` for [`obks::SettleProblem`] returns a
//!   `faer::Mat<f64>`).
//! - **SciPy peer.** `bench/scipy_obks_peer.py` solves the same residual
//!   (same geometry, contact map, bilinear interpolation, box, start) with
//!   `scipy.optimize.least_squares(method="trf", bounds=...)`: 2522 us
//!   median per query against 1.37 us for OBKS (best of 5 per query, 200
//!   queries; 199 of 200 settled states agree within 0.02), a ratio of
//!   about 1800x. ACE is about 11x cheaper per query than an OBKS check.
//!
//! Commands (workspace root):
//!
//! ```text
//! cargo bench -p caaps-obks --bench settle
//! python3 -m venv ../obks-venv && ../obks-venv/bin/pip install numpy scipy
//! cargo run --release -p caaps-obks --example export_peer_case -- /tmp/obks_peer_case.json
//! ../obks-venv/bin/python caaps-obks/bench/scipy_obks_peer.py /tmp/obks_peer_case.json
//! cargo run --release -p caaps-obks --example rover_experiments -- /tmp/rover_out 2
//! ```
//!
//! # What the experiments show (default sizes, 2 maps per CFA)
//!
//! Random placement (200 poses per CFA): OBKS calls 97-100 % of poses safe
//! up to 7 % CFA and 60 % at 20 %; ACE falls from 100 % at 1 % to 42 % at
//! 7 % and 0.5 % at 20 % (false-rejection rate 0 -> 0.57 -> 0.99), and never
//! calls safe a pose OBKS settles unsafe. In that loop (30 m maps, cold
//! caches) ACE answers in a median 1.6-1.9 us per query, OBKS in 13-15 us.
//! In 20 m traversals both checkers succeed up to 7 % CFA, with ACE's path
//! inefficiency rising to 1.2 at 7 % against 1.01 for OBKS; from 10 % on,
//! ACE's conservatism leaves it without any passing path while OBKS still
//! reaches the goal: the qualitative finding of thesis Figures 4.1 and 4.2.
//! (At 1-5 % the two planners' times per cycle are within noise of each
//! other here, about 1-2 ms, dominated by ranking the 1694 candidates.)
//!
//! # The learned checker selector (Fig. 4.3)
//!
//! Both checkers drive every map; the label is the one that reaches the
//! goal, then the one with the lower planning time (by default the
//! deterministic [`config::PlanningCostModel`], calibrated on measured
//! times, so labels do not depend on machine load or thread count). A
//! core [`caaps_core::MlpSelector`] (16 map features -> 8 tanh -> 2 scores,
//! the thesis' CAAPS selector shape, with the training set's normaliser)
//! is trained by softmax cross-entropy with Adam (`caaps_pg::grad`), or by
//! caaps-cem on training accuracy (`select.trainer = { kind = "cem" }`),
//! and saved as `selector.safetensors`. Default run (240 training maps
//! with CFA uniform in 1-20 %, 96 held-out maps, 12 per thesis level;
//! 45-85 s on the shared 2 cores):
//!
//! | held out | ours | thesis (CNN on the raw map) |
//! |---|---|---|
//! | picks the best checker | 92.7 % (majority class: 69.8 %) | 92 % (planning time) |
//! | picks a checker that succeeds whenever one does | 99.0 % | 81 % (success) |
//!
//! | CFA % | 1 | 3 | 5 | 7 | 10 | 12 | 15 | 20 |
//! |---|---|---|---|---|---|---|---|---|
//! | success, always ACE | 1.00 | 1.00 | 0.75 | 0.17 | 0 | 0 | 0 | 0 |
//! | success, always OBKS | 1.00 | 1.00 | 1.00 | 1.00 | 1.00 | 1.00 | 1.00 | 0.92 |
//! | success, selector | 1.00 | 1.00 | 0.92 | 1.00 | 1.00 | 1.00 | 1.00 | 0.92 |
//! | planning time (ms, measured), ACE | 36 | 32 | 107 | 106 | 28 | 12 | 5 | 3 |
//! | planning time (ms, measured), OBKS | 35 | 38 | 39 | 43 | 49 | 50 | 60 | 39 |
//! | planning time (ms, measured), selector | 36 | 32 | 61 | 43 | 49 | 50 | 60 | 39 |
//!
//! (ACE's small times from 10 % on are failed traversals that stop at the
//! first cycle without a passing path.) The crossover sits at 3-5 % CFA
//! here, lower than the thesis' 7 %: our ACE is more conservative than
//! the flight one. Commands:
//!
//! ```text
//! cargo run --release -p caaps-obks --example rover_study -- select /tmp/rover_select
//! cargo run --release -p caaps-obks --example rover_study -- traverse /tmp/rover_traverse rover.toml
//! ```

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
pub use planner::{AceChecker, ObksChecker, Planner, SafetyChecker};
pub use rover::{PlanarPose, Rover, Verdict};
pub use terrain::{HeightMap, Terrain};
