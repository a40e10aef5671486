//! The Monte Carlo experiments of thesis chapter 4, as library entry points
//! the CLI calls (`caaps rover placement|traverse|select`): each takes a
//! config and a progress callback and returns a serialisable result;
//! `write_*` turn a result into markdown + JSON tables and (with the
//! `plots` feature) SVG + PNG plots (Figures 4.1, 4.2 and 4.3).
//!
//! `caaps rover select` ([`run_select`], [`write_select`]) trains the learned
//! checker selector of Fig. 4.3 on generated maps; [`run_experiment_from_file`]
//! drives any of the three from one TOML file ([`StudyConfig`]).
//!
//! Every map is recorded with its [`MapFeatures`] next to each checker's
//! outcome on it (success, planning time), so the results double as training
//! data for a learned checker selector (Fig. 4.3).
//!
//! Files: this one holds what the experiments share ([`Experiment`],
//! [`run_study`], [`run_experiment_from_file`], [`Progress`], the CFA
//! levels, map seeds and the traversal protocol's start and goal);
//! `placement.rs` (Fig. 4.1), `traverse.rs` (Fig. 4.2) and `select.rs`
//! (Fig. 4.3) one experiment each, its config, records and result;
//! `features.rs` the per-map [`MapFeatures`]; `output.rs` the tables, JSON
//! and model files (`write_*`); `plot.rs` the figures (`plots` feature).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::{CheckerKind, PlannerConfig, RoverConfig, StudyConfig, TerrainConfig};
use crate::error::{ObksError, Result};
use crate::planner::{AceChecker, AceObksChecker, ObksChecker, SafetyChecker};
use crate::rover::PlanarPose;
use crate::terrain::Terrain;

mod features;
mod output;
mod placement;
#[cfg(feature = "plots")]
mod plot;
mod select;
mod traverse;

pub use features::{MapFeatures, map_features};
pub use output::{write_placement, write_select, write_traverse};
pub use placement::{
    PlacementConfig, PlacementMapRecord, PlacementOutcome, PlacementResult, PlacementRow,
    run_placement,
};
pub use select::{
    MAX_COST_WEIGHT, PairedDiff, SelectMapRecord, SelectPolicy, SelectResults, SelectRow, Split,
    run_select, select_terrain, test_map_seed,
};
pub use traverse::{
    TraverseConfig, TraverseMapRecord, TraverseResult, TraverseRow, TraverseRun, run_traverse,
};

/// The thesis' CFA levels.
pub const THESIS_CFAS: [f64; 8] = [0.01, 0.03, 0.05, 0.07, 0.10, 0.12, 0.15, 0.20];

/// A progress report.
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// What is running.
    pub stage: &'a str,
    /// Units done.
    pub done: usize,
    /// Units in total.
    pub total: usize,
}

/// The seed of map `map` at CFA level `cfa_index` of a run seeded `seed`
/// (placement and traverse).
fn seed_for(seed: u64, cfa_index: usize, map: usize) -> u64 {
    use caaps_core::streams::ROVER_CFA_BASE;
    caaps_core::rng::derive_seed(seed, ROVER_CFA_BASE + cfa_index as u64, map as u64)
}

/// The CFA levels of a placement or traverse config: at least one, each in
/// [0, 0.5].
fn check_cfas(cfas: &[f64]) -> Result<()> {
    // Each CFA has seed streams of its own (core's registry reserves
    // `ROVER_MAX_CFAS` of them).
    let max = caaps_core::streams::ROVER_MAX_CFAS;
    if cfas.is_empty() || cfas.len() as u64 > max {
        return Err(caaps_core::ConfigError::other(
            "cfas",
            format!("{} CFA levels, expected 1 to {max}", cfas.len()),
        )
        .into());
    }
    for &c in cfas {
        caaps_core::config::in_range("cfas", c, caaps_core::config::Interval::closed(0.0, 0.5))?;
    }
    Ok(())
}

use caaps_core::stats::mean;

/// The planner-facing checker of `kind`.
fn checker_for(kind: CheckerKind, rover: &RoverConfig) -> Result<Box<dyn SafetyChecker>> {
    Ok(match kind {
        CheckerKind::Ace => Box::new(AceChecker::new(rover)?),
        CheckerKind::Obks => Box::new(ObksChecker::new(rover)?),
        CheckerKind::AceObks => Box::new(AceObksChecker::new(rover)?),
    })
}

/// The protocol places the rover on the map: a rock under its start pose
/// would end the run before it began, so the start footprint is levelled
/// (the thesis' start locations are valid by construction).
fn clear_start(terrain: &mut Terrain, start: &PlanarPose) {
    terrain.level_box(start.x - 2.0, start.x + 2.0, start.y - 2.0, start.y + 2.0);
}

/// The start and goal of the traversal protocol on a map of this config:
/// start at the left middle of the map, heading +x, goal
/// `goal_distance` straight ahead.
fn protocol(terrain: &TerrainConfig, planner: &PlannerConfig) -> Result<(PlanarPose, [f64; 2])> {
    let sx = terrain.size_x;
    let gd = planner.goal_distance;
    crate::config::goal_fits(terrain, planner)?;
    let start = PlanarPose::new(0.5 * (sx - gd), 0.5 * terrain.size_y, 0.0);
    Ok((start, [start.x + gd, start.y]))
}

// ---------------------------------------------------------------------------
// The CLI's entry point.
// ---------------------------------------------------------------------------
/// An experiment of the rover study, as named on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Experiment {
    /// Random placement (Fig. 4.1): [`run_placement`], [`write_placement`].
    Placement,
    /// 20 m traversals (Fig. 4.2): [`run_traverse`], [`write_traverse`].
    Traverse,
    /// Learned checker selector (Fig. 4.3): [`run_select`], [`write_select`].
    Select,
}

impl std::str::FromStr for Experiment {
    type Err = ObksError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "placement" => Ok(Experiment::Placement),
            "traverse" => Ok(Experiment::Traverse),
            "select" => Ok(Experiment::Select),
            other => Err(ObksError::UnknownExperiment(other.to_string())),
        }
    }
}

impl Experiment {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Experiment::Placement => "placement",
            Experiment::Traverse => "traverse",
            Experiment::Select => "select",
        }
    }
}

/// Run one experiment from a [`StudyConfig`] and write its outputs (plus
/// the config used, as `<name>_config.toml`) into `out`; returns the paths
/// written.
pub fn run_study(
    which: Experiment,
    cfg: &StudyConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<Vec<PathBuf>> {
    let mut files = match which {
        Experiment::Placement => write_placement(&run_placement(&cfg.placement, progress)?, out)?,
        Experiment::Traverse => write_traverse(&run_traverse(&cfg.traverse, progress)?, out)?,
        Experiment::Select => write_select(&run_select(&cfg.select, progress)?, out)?,
    };
    let p_cfg = out.join(format!("{}_config.toml", which.name()));
    caaps_core::write_atomic(&p_cfg, cfg.to_toml_string()?.as_bytes())?;
    files.push(p_cfg);
    Ok(files)
}

/// What `caaps rover placement|traverse|select [CONFIG] --out DIR` calls:
/// load the TOML `config` (or the defaults when `None`), run the experiment
/// named `which`, write its tables, plots (and, for `select`, the model
/// file) into `out`. Returns the paths written.
pub fn run_experiment_from_file(
    which: &str,
    config: Option<&Path>,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<Vec<PathBuf>> {
    let which: Experiment = which.parse()?;
    let cfg = StudyConfig::load(config)?;
    run_study(which, &cfg, out, progress)
}
