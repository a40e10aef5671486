//! The 20 m traversal experiment (thesis Fig. 4.2): the arc planner drives
//! each map of each CFA level once per checker; per level the success
//! rate, the path-generation time and the path inefficiency.
//! [`TraverseRun`] is also what the selector experiment records per
//! checker and map.

use serde::{Deserialize, Serialize};

use super::{
    MapFeatures, Progress, THESIS_CFAS, check_cfas, checker_for, clear_start, map_features, mean,
    protocol, seed_for,
};
use crate::config::{
    CheckerKind, CostModelKind, CostModels, PlannerConfig, RoverConfig, TerrainConfig,
};
use crate::error::Result;
use crate::planner::{Planner, TraverseEnd, TraverseOutcome};
use crate::terrain::Terrain;
use caaps_core::Summary;

/// 20 m traversal experiment (Fig. 4.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TraverseConfig {
    /// CFA levels.
    pub cfas: Vec<f64>,
    /// Maps per CFA.
    pub maps_per_cfa: usize,
    /// Run seed.
    pub seed: u64,
    /// Terrain (its `cfa` is overridden per level).
    pub terrain: TerrainConfig,
    /// Rover and checkers.
    pub rover: RoverConfig,
    /// Planner and protocol.
    pub planner: PlannerConfig,
    /// Checkers to run on every map.
    pub checkers: Vec<CheckerKind>,
}

impl Default for TraverseConfig {
    fn default() -> Self {
        Self {
            cfas: THESIS_CFAS.to_vec(),
            maps_per_cfa: 2,
            seed: 2,
            terrain: TerrainConfig::default(),
            rover: RoverConfig::default(),
            planner: PlannerConfig::default(),
            checkers: crate::select::CHECKERS.to_vec(),
        }
    }
}

/// One checker's traversal on one map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraverseRun {
    /// Checker.
    pub checker: CheckerKind,
    /// Reached the goal.
    pub success: bool,
    /// Why it ended.
    pub end: TraverseEnd,
    /// Total planning time (s, measured wall time on this machine).
    pub planning_time_s: f64,
    /// Wall time of the checker's per-map preparation (s).
    pub prepare_time_s: f64,
    /// Wall time of the coarse cost map (s).
    pub cost_map_time_s: f64,
    /// Planning time under this machine's fitted cost model (s,
    /// `planner.costs.measured`; map preparation included).
    pub model_time_s: f64,
    /// Planning time under the flight cost model (s, `planner.costs.flight`:
    /// the rover's computer; map preparation included).
    pub flight_time_s: f64,
    /// Planning cycles.
    pub cycles: usize,
    /// Mean planning time per cycle (s).
    pub mean_cycle_time_s: f64,
    /// Pose checks run.
    pub pose_checks: usize,
    /// Of them, checks on ACE's costlier path (bounded again over the
    /// oriented wheel boxes).
    pub scans: usize,
    /// Driven length (m).
    pub driven: f64,
    /// Driven / straight-line length.
    pub inefficiency: f64,
}

impl TraverseRun {
    /// The record of `checker`'s traversal `out`.
    /// `costs` prices its work under both cost models.
    pub(super) fn from_outcome(
        checker: CheckerKind,
        out: TraverseOutcome,
        costs: &CostModels,
    ) -> Self {
        let pose_checks = out.cycles.iter().map(|c| c.pose_checks).sum();
        let cycles = out.cycles.len();
        let scans = out.scans;
        let price = |k: CostModelKind| costs.model(k).time_s(checker, cycles, pose_checks, scans);
        TraverseRun {
            checker,
            success: out.success,
            end: out.end,
            planning_time_s: out.planning_time_s,
            prepare_time_s: out.prepare_time_s,
            cost_map_time_s: out.cost_map_time_s,
            model_time_s: price(CostModelKind::Measured),
            flight_time_s: price(CostModelKind::Flight),
            cycles,
            mean_cycle_time_s: out.mean_cycle_time_s(),
            pose_checks,
            scans,
            driven: out.driven,
            inefficiency: out.inefficiency,
        }
    }
}

/// One map of the traversal experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraverseMapRecord {
    /// CFA.
    pub cfa: f64,
    /// Map seed.
    pub seed: u64,
    /// Features.
    pub features: MapFeatures,
    /// Runs per checker.
    pub runs: Vec<TraverseRun>,
}

/// One (CFA, checker) row of the traversal table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraverseRow {
    /// CFA.
    pub cfa: f64,
    /// Checker.
    pub checker: CheckerKind,
    /// Traversals.
    pub runs: usize,
    /// Fraction that reached the goal.
    pub success_rate: f64,
    /// Mean total path-generation time per traversal (s, measured here).
    pub mean_planning_time_s: f64,
    /// Half-width of its 95 % interval over maps (Student's t).
    pub planning_time_ci95: f64,
    /// Mean planning time per traversal under the flight cost model (s).
    pub mean_flight_time_s: f64,
    /// Half-width of its 95 % interval over maps.
    pub flight_time_ci95: f64,
    /// Mean pose checks per traversal.
    pub mean_pose_checks: f64,
    /// Mean path-generation time per cycle (ms).
    pub mean_cycle_time_ms: f64,
    /// Mean inefficiency over successful traversals.
    pub mean_inefficiency: f64,
}

/// Result of [`run_traverse`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraverseResult {
    /// The config that produced it.
    pub config: TraverseConfig,
    /// Table rows.
    pub rows: Vec<TraverseRow>,
    /// Per-map records.
    pub maps: Vec<TraverseMapRecord>,
}

/// Run the traversal experiment: start at the left middle of each map,
/// heading +x, goal `goal_distance` straight ahead (the protocol's start
/// footprint levelled).
pub fn run_traverse(
    cfg: &TraverseConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<TraverseResult> {
    check_cfas(&cfg.cfas)?;
    caaps_core::config::at_least_one("maps_per_cfa", cfg.maps_per_cfa)?;
    if cfg.checkers.is_empty() {
        return Err(caaps_core::ConfigError::other("checkers", "the list is empty").into());
    }
    let planner = Planner::new(&cfg.planner)?;
    let mut checkers = cfg
        .checkers
        .iter()
        .map(|&k| Ok((k, checker_for(k, &cfg.rover)?)))
        .collect::<Result<Vec<_>>>()?;
    let (start, goal) = protocol(&cfg.terrain, &cfg.planner)?;
    let total = cfg.cfas.len() * cfg.maps_per_cfa * checkers.len();
    let mut done = 0;
    let mut maps = Vec::new();
    for (ci, &cfa) in cfg.cfas.iter().enumerate() {
        for m in 0..cfg.maps_per_cfa {
            let seed = seed_for(cfg.seed, ci, m);
            let tcfg = TerrainConfig {
                cfa,
                ..cfg.terrain.clone()
            };
            let mut terrain =
                Terrain::generate(&tcfg, cfg.rover.geometry.contact_patch_radius, seed)?;
            clear_start(&mut terrain, &start);
            let mut runs = Vec::new();
            for (kind, checker) in checkers.iter_mut() {
                progress(Progress {
                    stage: "traverse",
                    done,
                    total,
                });
                let out = planner.traverse(&terrain, checker.as_mut(), start, goal)?;
                runs.push(TraverseRun::from_outcome(*kind, out, &cfg.planner.costs));
                done += 1;
            }
            maps.push(TraverseMapRecord {
                cfa,
                seed,
                features: map_features(&terrain, cfg.planner.cost_cell),
                runs,
            });
        }
    }
    progress(Progress {
        stage: "traverse",
        done: total,
        total,
    });
    let mut rows = Vec::new();
    for &cfa in &cfg.cfas {
        for &kind in &cfg.checkers {
            let runs: Vec<&TraverseRun> = maps
                .iter()
                .filter(|m| m.cfa == cfa)
                .flat_map(|m| m.runs.iter().filter(|r| r.checker == kind))
                .collect();
            let ok: Vec<f64> = runs
                .iter()
                .filter(|r| r.success)
                .map(|r| r.inefficiency)
                .collect();
            let wall = Summary::of(&runs.iter().map(|r| r.planning_time_s).collect::<Vec<_>>());
            let flight = Summary::of(&runs.iter().map(|r| r.flight_time_s).collect::<Vec<_>>());
            rows.push(TraverseRow {
                cfa,
                checker: kind,
                runs: runs.len(),
                success_rate: ok.len() as f64 / runs.len().max(1) as f64,
                mean_planning_time_s: wall.mean,
                planning_time_ci95: wall.ci95,
                mean_flight_time_s: flight.mean,
                flight_time_ci95: flight.ci95,
                mean_pose_checks: mean(
                    &runs
                        .iter()
                        .map(|r| r.pose_checks as f64)
                        .collect::<Vec<_>>(),
                ),
                mean_cycle_time_ms: 1e3
                    * mean(&runs.iter().map(|r| r.mean_cycle_time_s).collect::<Vec<_>>()),
                mean_inefficiency: mean(&ok),
            });
        }
    }
    Ok(TraverseResult {
        config: cfg.clone(),
        rows,
        maps,
    })
}
