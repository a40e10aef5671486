//! The Monte Carlo experiments of thesis chapter 4, as library entry points
//! the CLI calls (`caaps rover placement|traverse`): each takes a config and
//! a progress callback and returns a serialisable result; `write_*` turn a
//! result into markdown + JSON tables and SVG + PNG plots (Figures 4.1 and
//! 4.2).
//!
//! `caaps rover select` ([`run_select`], [`write_select`]) trains the learned
//! checker selector of Fig. 4.3 on generated maps; [`run_experiment_from_file`]
//! drives any of the three from one TOML file ([`StudyConfig`]).
//!
//! Every map is recorded with its [`MapFeatures`] next to each checker's
//! outcome on it (success, planning time), so the results double as training
//! data for a learned checker selector (Fig. 4.3).

use std::path::{Path, PathBuf};
use std::time::Instant;

use plotters::coord::Shift;
use plotters::prelude::*;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::ace::Ace;
use crate::config::{
    CheckerKind, PlannerConfig, RoverConfig, SelectConfig, SelectTrainer, StudyConfig,
    TerrainConfig, TimeBasis,
};
use crate::error::{ObksError, Result};
use crate::obks::Obks;
use crate::planner::{AceChecker, CostMap, ObksChecker, Planner, SafetyChecker, TraverseEnd};
use crate::rover::PlanarPose;
use crate::select::{
    CHECKERS, FEATURE_NAMES, SelectorFeatures, accuracy, checker_index, predict, selector_features,
    train_selector,
};
use crate::terrain::Terrain;
use caaps_core::MlpSelector;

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

fn seed_for(seed: u64, cfa_index: usize, map: usize) -> u64 {
    caaps_core::rng::derive_seed(seed, cfa_index as u64, map as u64)
}

fn check_cfas(cfas: &[f64]) -> Result<()> {
    if cfas.is_empty() {
        return Err(ObksError::InvalidExperiment {
            name: "cfas",
            value: 0.0,
        });
    }
    if let Some(&c) = cfas.iter().find(|c| !(0.0..=0.5).contains(*c)) {
        return Err(ObksError::InvalidExperiment {
            name: "cfas",
            value: c,
        });
    }
    Ok(())
}

/// Per-map features a checker selector can learn from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapFeatures {
    /// CFA the map was generated with.
    pub cfa: f64,
    /// Rocks per 100 m^2.
    pub rocks_per_100m2: f64,
    /// Rocks >= 0.3 m per 100 m^2.
    pub rocks_ge_30cm_per_100m2: f64,
    /// Tallest rock (m).
    pub max_rock_height: f64,
    /// Mean per-cell height range of the coarse cost map (m).
    pub mean_roughness: f64,
    /// 90th percentile of that range (m).
    pub p90_roughness: f64,
    /// Fraction of coarse cells with a range above 0.1 m.
    pub frac_rough_cells: f64,
}

/// Features of a terrain (coarse cells of `cell` m).
pub fn map_features(terrain: &Terrain, cell: f64) -> MapFeatures {
    let raw = terrain.raw();
    let area = raw.width() * raw.height();
    let rocks = terrain.rocks();
    let per100 = |n: usize| 100.0 * n as f64 / area.max(1e-9);
    let cm = CostMap::new(terrain, cell);
    let mut r = Vec::new();
    let mut y = 0.0;
    while y < raw.height() {
        let mut x = 0.0;
        while x < raw.width() {
            if let Some(v) = cm.at(x, y) {
                r.push(v);
            }
            x += cell;
        }
        y += cell;
    }
    r.sort_by(f64::total_cmp);
    let n = r.len().max(1) as f64;
    MapFeatures {
        cfa: terrain.cfa(),
        rocks_per_100m2: per100(rocks.len()),
        rocks_ge_30cm_per_100m2: per100(rocks.iter().filter(|k| k.diameter >= 0.3).count()),
        max_rock_height: rocks.iter().map(|k| k.height).fold(0.0, f64::max),
        mean_roughness: r.iter().sum::<f64>() / n,
        p90_roughness: r
            .get((0.9 * r.len() as f64) as usize)
            .copied()
            .unwrap_or(0.0),
        frac_rough_cells: r.iter().filter(|&&v| v > 0.1).count() as f64 / n,
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Random-placement experiment (Fig. 4.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlacementConfig {
    /// CFA levels.
    pub cfas: Vec<f64>,
    /// Maps per CFA.
    pub maps_per_cfa: usize,
    /// Random poses per map.
    pub poses_per_map: usize,
    /// Run seed (maps and poses derive from it).
    pub seed: u64,
    /// Terrain (its `cfa` is overridden per level).
    pub terrain: TerrainConfig,
    /// Rover and checkers.
    pub rover: RoverConfig,
}

impl Default for PlacementConfig {
    fn default() -> Self {
        Self {
            cfas: THESIS_CFAS.to_vec(),
            maps_per_cfa: 3,
            poses_per_map: 100,
            seed: 1,
            terrain: TerrainConfig::default(),
            rover: RoverConfig::default(),
        }
    }
}

/// One (CFA, checker) row of the placement table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacementRow {
    /// CFA.
    pub cfa: f64,
    /// Checker.
    pub checker: CheckerKind,
    /// Poses checked.
    pub poses: usize,
    /// Fraction called safe.
    pub fraction_safe: f64,
    /// Median query time (us).
    pub median_query_us: f64,
    /// Mean query time (us).
    pub mean_query_us: f64,
    /// ACE only: fraction of OBKS-safe poses ACE rejected.
    pub false_rejection_rate: Option<f64>,
    /// ACE only: poses ACE called safe but OBKS unsafe (must be 0).
    pub unsound: Option<usize>,
}

/// One checker's outcome on one map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacementOutcome {
    /// Checker.
    pub checker: CheckerKind,
    /// Fraction called safe.
    pub fraction_safe: f64,
    /// Median query time (us).
    pub median_query_us: f64,
}

/// One map of the placement experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacementMapRecord {
    /// CFA.
    pub cfa: f64,
    /// Map seed.
    pub seed: u64,
    /// Features.
    pub features: MapFeatures,
    /// Outcomes per checker.
    pub outcomes: Vec<PlacementOutcome>,
}

/// Result of [`run_placement`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlacementResult {
    /// The config that produced it.
    pub config: PlacementConfig,
    /// Table rows.
    pub rows: Vec<PlacementRow>,
    /// Per-map records.
    pub maps: Vec<PlacementMapRecord>,
}

/// Run the random-placement experiment.
pub fn run_placement(
    cfg: &PlacementConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<PlacementResult> {
    check_cfas(&cfg.cfas)?;
    if cfg.maps_per_cfa == 0 || cfg.poses_per_map == 0 {
        return Err(ObksError::InvalidExperiment {
            name: "maps_per_cfa/poses_per_map",
            value: 0.0,
        });
    }
    let ace = Ace::new(&cfg.rover)?;
    let obks = Obks::new(&cfg.rover)?;
    let border = ace.rover().reach() + ace.margin() + 0.6;
    let total = cfg.cfas.len() * cfg.maps_per_cfa;
    let mut rows = Vec::new();
    let mut maps = Vec::new();
    for (ci, &cfa) in cfg.cfas.iter().enumerate() {
        let (mut ta, mut to) = (Vec::new(), Vec::new());
        let (mut safe_a, mut safe_o, mut false_rej, mut unsound, mut n) = (0, 0, 0, 0, 0);
        for m in 0..cfg.maps_per_cfa {
            progress(Progress {
                stage: "placement",
                done: ci * cfg.maps_per_cfa + m,
                total,
            });
            let seed = seed_for(cfg.seed, ci, m);
            let tcfg = TerrainConfig {
                cfa,
                ..cfg.terrain.clone()
            };
            let terrain = Terrain::generate(&tcfg, cfg.rover.geometry.contact_patch_radius, seed)?;
            let maps_a = ace.prepare(&terrain);
            let (w, h) = (terrain.raw().width(), terrain.raw().height());
            if w < 2.0 * border || h < 2.0 * border {
                return Err(ObksError::MapTooSmall {
                    width: w,
                    height: h,
                    needed: 2.0 * border,
                });
            }
            let mut rng = caaps_core::rng::rng(caaps_core::rng::derive_seed(seed, 99, 0));
            let (mut ma, mut mo) = (Vec::new(), Vec::new());
            let (mut sa, mut so) = (0, 0);
            for _ in 0..cfg.poses_per_map {
                let pose = PlanarPose::new(
                    rng.random_range(border..w - border),
                    rng.random_range(border..h - border),
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                );
                let t0 = Instant::now();
                let a = ace.check(&terrain, &maps_a, &pose)?.verdict.safe;
                let t1 = Instant::now();
                let o = obks.check(&terrain, &pose, None)?.verdict.safe;
                let t2 = Instant::now();
                ma.push((t1 - t0).as_secs_f64() * 1e6);
                mo.push((t2 - t1).as_secs_f64() * 1e6);
                sa += a as usize;
                so += o as usize;
                false_rej += (o && !a) as usize;
                unsound += (a && !o) as usize;
            }
            let k = cfg.poses_per_map as f64;
            maps.push(PlacementMapRecord {
                cfa,
                seed,
                features: map_features(&terrain, cfg.rover.geometry.contact_patch_radius.max(0.5)),
                outcomes: vec![
                    PlacementOutcome {
                        checker: CheckerKind::Ace,
                        fraction_safe: sa as f64 / k,
                        median_query_us: median(&mut ma.clone()),
                    },
                    PlacementOutcome {
                        checker: CheckerKind::Obks,
                        fraction_safe: so as f64 / k,
                        median_query_us: median(&mut mo.clone()),
                    },
                ],
            });
            safe_a += sa;
            safe_o += so;
            n += cfg.poses_per_map;
            ta.extend(ma);
            to.extend(mo);
        }
        rows.push(PlacementRow {
            cfa,
            checker: CheckerKind::Ace,
            poses: n,
            fraction_safe: safe_a as f64 / n as f64,
            median_query_us: median(&mut ta.clone()),
            mean_query_us: mean(&ta),
            false_rejection_rate: Some(false_rej as f64 / safe_o.max(1) as f64),
            unsound: Some(unsound),
        });
        rows.push(PlacementRow {
            cfa,
            checker: CheckerKind::Obks,
            poses: n,
            fraction_safe: safe_o as f64 / n as f64,
            median_query_us: median(&mut to.clone()),
            mean_query_us: mean(&to),
            false_rejection_rate: None,
            unsound: None,
        });
    }
    progress(Progress {
        stage: "placement",
        done: total,
        total,
    });
    Ok(PlacementResult {
        config: cfg.clone(),
        rows,
        maps,
    })
}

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
            checkers: vec![CheckerKind::Ace, CheckerKind::Obks],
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
    /// Total planning time (s).
    pub planning_time_s: f64,
    /// Planning cycles.
    pub cycles: usize,
    /// Mean planning time per cycle (s).
    pub mean_cycle_time_s: f64,
    /// Pose checks run.
    pub pose_checks: usize,
    /// Driven length (m).
    pub driven: f64,
    /// Driven / straight-line length.
    pub inefficiency: f64,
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
    /// Mean total path-generation time per traversal (s).
    pub mean_planning_time_s: f64,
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

fn checker_for(kind: CheckerKind, rover: &RoverConfig) -> Result<Box<dyn SafetyChecker>> {
    Ok(match kind {
        CheckerKind::Ace => Box::new(AceChecker::new(rover)?),
        CheckerKind::Obks => Box::new(ObksChecker::new(rover)?),
    })
}

/// Run the traversal experiment: start at the left middle of each map,
/// heading +x, goal `goal_distance` straight ahead.
pub fn run_traverse(
    cfg: &TraverseConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<TraverseResult> {
    check_cfas(&cfg.cfas)?;
    if cfg.maps_per_cfa == 0 || cfg.checkers.is_empty() {
        return Err(ObksError::InvalidExperiment {
            name: "maps_per_cfa/checkers",
            value: 0.0,
        });
    }
    let planner = Planner::new(&cfg.planner)?;
    let mut checkers = cfg
        .checkers
        .iter()
        .map(|&k| Ok((k, checker_for(k, &cfg.rover)?)))
        .collect::<Result<Vec<_>>>()?;
    let sx = cfg.terrain.size_x;
    let gd = cfg.planner.goal_distance;
    if gd >= sx - 4.0 {
        return Err(ObksError::InvalidExperiment {
            name: "planner.goal_distance",
            value: gd,
        });
    }
    let start = PlanarPose::new(0.5 * (sx - gd), 0.5 * cfg.terrain.size_y, 0.0);
    let goal = [start.x + gd, start.y];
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
                runs.push(TraverseRun {
                    checker: *kind,
                    success: out.success,
                    end: out.end,
                    planning_time_s: out.planning_time_s,
                    cycles: out.cycles.len(),
                    mean_cycle_time_s: out.mean_cycle_time_s(),
                    pose_checks: out.cycles.iter().map(|c| c.pose_checks).sum(),
                    driven: out.driven,
                    inefficiency: out.inefficiency,
                });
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
            rows.push(TraverseRow {
                cfa,
                checker: kind,
                runs: runs.len(),
                success_rate: ok.len() as f64 / runs.len().max(1) as f64,
                mean_planning_time_s: mean(
                    &runs.iter().map(|r| r.planning_time_s).collect::<Vec<_>>(),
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

/// The protocol places the rover on the map: a rock under its start pose
/// would end the run before it began, so the start footprint is levelled
/// (the thesis' start locations are valid by construction).
fn clear_start(terrain: &mut Terrain, start: &PlanarPose) {
    terrain.level_box(start.x - 2.0, start.x + 2.0, start.y - 2.0, start.y + 2.0);
}

fn fmt(v: f64, p: usize) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.p$}")
    }
}

/// Write `placement.md`, `placement.json`, `fig4_1.svg`, `fig4_1.png` into
/// `dir`; returns the paths.
pub fn write_placement(result: &PlacementResult, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut md = String::from(
        "# Random placement (Fig. 4.1)\n\n| CFA % | checker | poses | fraction safe | median query (us) | mean query (us) | ACE false-rejection | ACE unsound |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in &result.rows {
        md += &format!(
            "| {:.0} | {} | {} | {:.3} | {} | {} | {} | {} |\n",
            r.cfa * 100.0,
            r.checker.name(),
            r.poses,
            r.fraction_safe,
            fmt(r.median_query_us, 2),
            fmt(r.mean_query_us, 2),
            r.false_rejection_rate
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "-".into()),
            r.unsound
                .map(|v| v.to_string())
                .unwrap_or_else(|| "-".into()),
        );
    }
    let keys: Vec<(CheckerKind, String)> = [CheckerKind::Ace, CheckerKind::Obks]
        .iter()
        .map(|&k| (k, k.name().to_uppercase()))
        .collect();
    let series = |f: &dyn Fn(&PlacementRow) -> f64| {
        cfa_lines(&result.rows, &keys, |r| r.checker, |r| r.cfa, f)
    };
    let panels = vec![
        Panel {
            title: "random placement: fraction safe".into(),
            y_label: "fraction safe".into(),
            series: series(&|r| r.fraction_safe),
        },
        Panel {
            title: "query time".into(),
            y_label: "median query time (us)".into(),
            series: series(&|r| r.median_query_us),
        },
    ];
    write_outputs(dir, "placement", "fig4_1", &md, result, &panels)
}

/// Write `traverse.md`, `traverse.json`, `fig4_2.svg`, `fig4_2.png` into
/// `dir`; returns the paths.
pub fn write_traverse(result: &TraverseResult, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut md = String::from(
        "# 20 m traversal (Fig. 4.2)\n\n| CFA % | checker | runs | success rate | mean path-generation time (s) | mean time per cycle (ms) | mean inefficiency |\n|---|---|---|---|---|---|---|\n",
    );
    for r in &result.rows {
        md += &format!(
            "| {:.0} | {} | {} | {:.2} | {} | {} | {} |\n",
            r.cfa * 100.0,
            r.checker.name(),
            r.runs,
            r.success_rate,
            fmt(r.mean_planning_time_s, 3),
            fmt(r.mean_cycle_time_ms, 2),
            fmt(r.mean_inefficiency, 3),
        );
    }
    let keys: Vec<(CheckerKind, String)> = result
        .config
        .checkers
        .iter()
        .map(|&k| (k, k.name().to_uppercase()))
        .collect();
    let series = |f: &dyn Fn(&TraverseRow) -> f64| {
        cfa_lines(&result.rows, &keys, |r| r.checker, |r| r.cfa, f)
    };
    let panels = vec![
        Panel {
            title: "traversal success".into(),
            y_label: "success rate".into(),
            series: series(&|r| r.success_rate),
        },
        Panel {
            title: "path generation".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_planning_time_s),
        },
        Panel {
            title: "path inefficiency".into(),
            y_label: "driven / straight line".into(),
            series: series(&|r| r.mean_inefficiency),
        },
    ];
    write_outputs(dir, "traverse", "fig4_2", &md, result, &panels)
}

/// Writes `<stem>.md` (the table `md`), `<stem>.json` (`result`) and the
/// figure `<fig>.svg` / `<fig>.png` into `dir`; returns the four paths.
fn write_outputs<T: serde::Serialize>(
    dir: &Path,
    stem: &str,
    fig: &str,
    md: &str,
    result: &T,
    panels: &[Panel],
) -> Result<Vec<PathBuf>> {
    let p_md = dir.join(format!("{stem}.md"));
    let p_js = dir.join(format!("{stem}.json"));
    caaps_core::write_atomic(&p_md, md.as_bytes())?;
    caaps_core::write_atomic(&p_js, serde_json::to_string_pretty(result)?.as_bytes())?;
    let p_svg = dir.join(format!("{fig}.svg"));
    let p_png = dir.join(format!("{fig}.png"));
    plot_panels(&p_svg, &p_png, panels)?;
    Ok(vec![p_md, p_js, p_svg, p_png])
}

/// One line per key over CFA (%): the rows of that key whose value is
/// finite, as `(100 cfa, value)` points in row order.
fn cfa_lines<R, K: Copy + PartialEq>(
    rows: &[R],
    keys: &[(K, String)],
    key_of: impl Fn(&R) -> K,
    cfa_of: impl Fn(&R) -> f64,
    value: &dyn Fn(&R) -> f64,
) -> Vec<(String, Vec<(f64, f64)>)> {
    keys.iter()
        .map(|(k, name)| {
            let pts = rows
                .iter()
                .filter(|r| key_of(r) == *k && value(r).is_finite())
                .map(|r| (100.0 * cfa_of(r), value(r)))
                .collect();
            (name.clone(), pts)
        })
        .collect()
}

/// One plot panel: lines over CFA (%).
struct Panel {
    title: String,
    y_label: String,
    series: Vec<(String, Vec<(f64, f64)>)>,
}

fn perr<E: std::fmt::Display>(e: E) -> ObksError {
    ObksError::Plot(e.to_string())
}

fn plot_panels(svg: &Path, png: &Path, panels: &[Panel]) -> Result<()> {
    let size = (420 * panels.len() as u32, 360);
    {
        let root = SVGBackend::new(svg, size).into_drawing_area();
        draw_panels(&root, panels)?;
        root.present().map_err(perr)?;
    }
    let root = BitMapBackend::new(png, size).into_drawing_area();
    draw_panels(&root, panels)?;
    root.present().map_err(perr)?;
    Ok(())
}

fn draw_panels<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[Panel]) -> Result<()> {
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((1, panels.len()));
    let colors = [RED, BLUE, GREEN, MAGENTA];
    for (area, p) in areas.iter().zip(panels) {
        let xs = p.series.iter().flat_map(|s| s.1.iter().map(|v| v.0));
        let ys: Vec<f64> = p
            .series
            .iter()
            .flat_map(|s| s.1.iter().map(|v| v.1))
            .collect();
        let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let (x0, x1) = if x0.is_finite() {
            (x0 - 0.5, x1 + 0.5)
        } else {
            (0.0, 1.0)
        };
        let ymax = ys.iter().copied().fold(0.0, f64::max);
        let y1 = if ymax > 0.0 { ymax * 1.15 } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, 0.0..y1)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("CFA (%)")
            .y_desc(p.y_label.as_str())
            .draw()
            .map_err(perr)?;
        for (i, (name, pts)) in p.series.iter().enumerate() {
            let c = colors[i % colors.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(perr)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 3, c.filled())))
                .map_err(perr)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// The learned checker selector (Fig. 4.3).
// ---------------------------------------------------------------------------

const STREAM_TRAIN: u64 = 0x7A1;
const STREAM_TEST: u64 = 0x7E5;
const STREAM_TRAIN_CFA: u64 = 0xCFA;
const STREAM_SELECTOR: u64 = 0x5E1;

/// Whether a map trained the selector or was held out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// A training map.
    Train,
    /// A held-out test map.
    Test,
}

/// One map of the selector experiment: its features, both checkers'
/// traversals, the label and the trained selector's pick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectMapRecord {
    /// Train or test.
    pub split: Split,
    /// CFA the map was generated with.
    pub cfa: f64,
    /// Map seed.
    pub seed: u64,
    /// The selector's input.
    pub features: SelectorFeatures,
    /// One traversal per checker, in [`CHECKERS`] order.
    pub runs: Vec<TraverseRun>,
    /// Modeled planning time (s) per checker, in [`CHECKERS`] order.
    pub modeled_time_s: Vec<f64>,
    /// The label: the checker that succeeds, then the faster (by
    /// `time_basis`).
    pub best: CheckerKind,
    /// The trained selector's pick.
    pub chosen: CheckerKind,
}

impl SelectMapRecord {
    fn run(&self, k: CheckerKind) -> &TraverseRun {
        &self.runs[checker_index(k)]
    }
}

/// A way of choosing the checker per map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectPolicy {
    /// ACE on every map.
    AlwaysAce,
    /// OBKS on every map.
    AlwaysObks,
    /// The learned selector's pick.
    Selector,
    /// The label (the best checker, known only in hindsight).
    Oracle,
}

impl SelectPolicy {
    /// All four, in table order.
    pub const ALL: [SelectPolicy; 4] = [
        SelectPolicy::AlwaysAce,
        SelectPolicy::AlwaysObks,
        SelectPolicy::Selector,
        SelectPolicy::Oracle,
    ];

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            SelectPolicy::AlwaysAce => "always ACE",
            SelectPolicy::AlwaysObks => "always OBKS",
            SelectPolicy::Selector => "selector",
            SelectPolicy::Oracle => "oracle",
        }
    }

    fn pick(self, m: &SelectMapRecord) -> CheckerKind {
        match self {
            SelectPolicy::AlwaysAce => CheckerKind::Ace,
            SelectPolicy::AlwaysObks => CheckerKind::Obks,
            SelectPolicy::Selector => m.chosen,
            SelectPolicy::Oracle => m.best,
        }
    }
}

/// One (CFA, policy) row of the held-out table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectRow {
    /// CFA.
    pub cfa: f64,
    /// How the checker was chosen.
    pub policy: SelectPolicy,
    /// Held-out maps at this CFA.
    pub maps: usize,
    /// Fraction of traversals that reached the goal.
    pub success_rate: f64,
    /// Mean measured total planning time per traversal (s).
    pub mean_planning_time_s: f64,
    /// Mean modeled planning time per traversal (s).
    pub mean_modeled_time_s: f64,
    /// Fraction of maps on which this policy picks the label.
    pub accuracy: f64,
    /// Fraction of maps on which it picks OBKS.
    pub obks_fraction: f64,
}

/// Result of [`run_select`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectResults {
    /// The config that produced it.
    pub config: SelectConfig,
    /// Names of the selector's inputs.
    pub feature_names: Vec<String>,
    /// The trained selector (scores for ACE, OBKS), with its normaliser.
    pub selector: MlpSelector,
    /// Accuracy on the training maps.
    pub train_accuracy: f64,
    /// Accuracy on the held-out maps (thesis: 81 % for success, 92 % for
    /// planning time, with a CNN on the raw map).
    pub test_accuracy: f64,
    /// The training majority label.
    pub majority_class: CheckerKind,
    /// Held-out accuracy of always predicting `majority_class`.
    pub majority_test_accuracy: f64,
    /// Held-out maps on which the pick reaches the goal whenever some
    /// checker does (success-prediction accuracy).
    pub test_success_accuracy: f64,
    /// Labels per checker on the training maps, in [`CHECKERS`] order.
    pub train_label_counts: Vec<usize>,
    /// Labels per checker on the held-out maps.
    pub test_label_counts: Vec<usize>,
    /// Held-out table, per CFA and policy.
    pub rows: Vec<SelectRow>,
    /// Every map.
    pub maps: Vec<SelectMapRecord>,
    /// Wall time of the training step alone (s).
    pub train_time_s: f64,
}

/// The start and goal of the traversal protocol on a map of this config.
fn protocol(terrain: &TerrainConfig, planner: &PlannerConfig) -> Result<(PlanarPose, [f64; 2])> {
    let sx = terrain.size_x;
    let gd = planner.goal_distance;
    if gd >= sx - 4.0 {
        return Err(ObksError::InvalidExperiment {
            name: "planner.goal_distance",
            value: gd,
        });
    }
    let start = PlanarPose::new(0.5 * (sx - gd), 0.5 * terrain.size_y, 0.0);
    Ok((start, [start.x + gd, start.y]))
}

struct MapJob {
    split: Split,
    cfa: f64,
    seed: u64,
}

/// Generate one map, drive both checkers over it, label it.
fn select_map(cfg: &SelectConfig, planner: &Planner, job: &MapJob) -> Result<SelectMapRecord> {
    let (start, goal) = protocol(&cfg.terrain, &cfg.planner)?;
    let tcfg = TerrainConfig {
        cfa: job.cfa,
        ..cfg.terrain.clone()
    };
    let mut terrain = Terrain::generate(&tcfg, cfg.rover.geometry.contact_patch_radius, job.seed)?;
    clear_start(&mut terrain, &start);
    let features = selector_features(
        &terrain,
        &start,
        goal,
        cfg.corridor_half_width,
        cfg.planner.cost_cell,
    );
    let mut runs = Vec::new();
    let mut modeled = Vec::new();
    for kind in CHECKERS {
        let mut checker = checker_for(kind, &cfg.rover)?;
        let out = planner.traverse(&terrain, checker.as_mut(), start, goal)?;
        let pose_checks = out.cycles.iter().map(|c| c.pose_checks).sum();
        modeled.push(cfg.cost_model.time_s(kind, out.cycles.len(), pose_checks));
        runs.push(TraverseRun {
            checker: kind,
            success: out.success,
            end: out.end,
            planning_time_s: out.planning_time_s,
            cycles: out.cycles.len(),
            mean_cycle_time_s: out.mean_cycle_time_s(),
            pose_checks,
            driven: out.driven,
            inefficiency: out.inefficiency,
        });
    }
    let time = |i: usize| match cfg.time_basis {
        TimeBasis::Modeled => modeled[i],
        TimeBasis::Measured => runs[i].planning_time_s,
    };
    // Success first, then time; exact ties go to ACE (the cheaper check).
    let (a, o) = (&runs[0], &runs[1]);
    let obks_better = (o.success && !a.success) || (o.success == a.success && time(1) < time(0));
    let best = if obks_better {
        CheckerKind::Obks
    } else {
        CheckerKind::Ace
    };
    Ok(SelectMapRecord {
        split: job.split,
        cfa: job.cfa,
        seed: job.seed,
        features,
        runs,
        modeled_time_s: modeled,
        best,
        chosen: best,
    })
}

/// Run the selector experiment: generate and label the training and
/// held-out maps (in parallel on `cfg.threads` workers), train the selector
/// on the training maps, score it and the fixed policies on the held-out
/// maps per CFA.
///
/// With `time_basis = "modeled"` every field but the measured times
/// (`planning_time_s`, `mean_cycle_time_s`, `mean_planning_time_s`,
/// `train_time_s`) depends on the seed only, not on the thread count.
pub fn run_select(cfg: &SelectConfig, progress: &mut dyn FnMut(Progress)) -> Result<SelectResults> {
    cfg.validate()?;
    let planner = Planner::new(&cfg.planner)?;
    let mut jobs = Vec::new();
    let mut cfa_rng = caaps_core::rng::rng(caaps_core::derive_seed(cfg.seed, STREAM_TRAIN_CFA, 0));
    let [lo, hi] = cfg.train_cfa_range;
    for i in 0..cfg.train_maps {
        let u: f64 = cfa_rng.random();
        jobs.push(MapJob {
            split: Split::Train,
            cfa: lo + (hi - lo) * u,
            seed: caaps_core::derive_seed(cfg.seed, STREAM_TRAIN, i as u64),
        });
    }
    for (ci, &cfa) in cfg.test_cfas.iter().enumerate() {
        for m in 0..cfg.test_maps_per_cfa {
            jobs.push(MapJob {
                split: Split::Test,
                cfa,
                seed: caaps_core::derive_seed(cfg.seed, STREAM_TEST + ci as u64, m as u64),
            });
        }
    }
    let threads = if cfg.threads > 0 {
        cfg.threads
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|_| ObksError::InvalidSelect {
            name: "threads",
            value: threads as f64,
        })?;
    let total = jobs.len();
    let mut maps = Vec::with_capacity(total);
    for chunk in jobs.chunks(2 * threads) {
        progress(Progress {
            stage: "select: maps",
            done: maps.len(),
            total,
        });
        let done: Vec<Result<SelectMapRecord>> = pool.install(|| {
            use rayon::prelude::*;
            chunk
                .par_iter()
                .with_max_len(1)
                .map(|j| select_map(cfg, &planner, j))
                .collect()
        });
        for r in done {
            maps.push(r?);
        }
    }
    progress(Progress {
        stage: "select: maps",
        done: total,
        total,
    });

    let xy = |split: Split| -> (Vec<Vec<f64>>, Vec<usize>) {
        maps.iter()
            .filter(|m| m.split == split)
            .map(|m| (m.features.to_vec(), checker_index(m.best)))
            .unzip()
    };
    let (xtr, ytr) = xy(Split::Train);
    let (xte, yte) = xy(Split::Test);
    let t0 = Instant::now();
    let selector = train_selector(
        &xtr,
        &ytr,
        &cfg.hidden,
        &cfg.trainer,
        caaps_core::derive_seed(cfg.seed, STREAM_SELECTOR, 0),
        cfg.threads,
    )?;
    let train_time_s = t0.elapsed().as_secs_f64();
    progress(Progress {
        stage: "select: trained",
        done: total,
        total,
    });
    for m in maps.iter_mut() {
        let p = predict(&selector, &[m.features.to_vec()])[0];
        m.chosen = CHECKERS[p];
    }
    let counts = |y: &[usize]| -> Vec<usize> {
        (0..CHECKERS.len())
            .map(|k| y.iter().filter(|&&l| l == k).count())
            .collect()
    };
    let train_label_counts = counts(&ytr);
    let test_label_counts = counts(&yte);
    // Majority label; a tie goes to ACE.
    let majority = if train_label_counts[1] > train_label_counts[0] {
        1
    } else {
        0
    };
    let frac = |n: usize, d: usize| n as f64 / d.max(1) as f64;
    let test: Vec<&SelectMapRecord> = maps.iter().filter(|m| m.split == Split::Test).collect();
    let test_success_accuracy = frac(
        test.iter()
            .filter(|m| m.run(m.chosen).success == m.run(m.best).success)
            .count(),
        test.len(),
    );
    let mut rows = Vec::new();
    for &cfa in &cfg.test_cfas {
        let at: Vec<&&SelectMapRecord> = test.iter().filter(|m| m.cfa == cfa).collect();
        for policy in SelectPolicy::ALL {
            let picks: Vec<(CheckerKind, &SelectMapRecord)> =
                at.iter().map(|m| (policy.pick(m), **m)).collect();
            rows.push(SelectRow {
                cfa,
                policy,
                maps: at.len(),
                success_rate: frac(
                    picks.iter().filter(|(k, m)| m.run(*k).success).count(),
                    at.len(),
                ),
                mean_planning_time_s: mean(
                    &picks
                        .iter()
                        .map(|(k, m)| m.run(*k).planning_time_s)
                        .collect::<Vec<_>>(),
                ),
                mean_modeled_time_s: mean(
                    &picks
                        .iter()
                        .map(|(k, m)| m.modeled_time_s[checker_index(*k)])
                        .collect::<Vec<_>>(),
                ),
                accuracy: frac(picks.iter().filter(|(k, m)| *k == m.best).count(), at.len()),
                obks_fraction: frac(
                    picks
                        .iter()
                        .filter(|(k, _)| *k == CheckerKind::Obks)
                        .count(),
                    at.len(),
                ),
            });
        }
    }
    Ok(SelectResults {
        config: cfg.clone(),
        feature_names: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
        train_accuracy: accuracy(&selector, &xtr, &ytr),
        test_accuracy: accuracy(&selector, &xte, &yte),
        majority_class: CHECKERS[majority],
        majority_test_accuracy: frac(yte.iter().filter(|&&l| l == majority).count(), yte.len()),
        test_success_accuracy,
        train_label_counts,
        test_label_counts,
        selector,
        rows,
        maps,
        train_time_s,
    })
}

/// Write `select.md`, `select.json`, `fig4_3.svg`, `fig4_3.png` and the
/// trained selector as a core model file `selector.safetensors` into `dir`;
/// returns the paths.
pub fn write_select(result: &SelectResults, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let c = &result.config;
    let n_test: usize = result.test_label_counts.iter().sum();
    let mut md = format!(
        "# Learned checker selector (Fig. 4.3)\n\n\
         {} training maps (CFA uniform in [{:.0}, {:.0}] %), {} held-out maps ({} per CFA level); \
         label = the checker that reaches the goal, then the one with the lower {} planning time. \
         Selector: {} features -> MLP {:?} -> 2 scores, trainer `{}`.\n\n\
         | | ours (held out) | thesis (CNN, test) |\n|---|---|---|\n\
         | best-checker accuracy | {:.1} % | 92 % (planning time) |\n\
         | picks a succeeding checker when one exists | {:.1} % | 81 % (success) |\n\
         | majority-class baseline (always {}) | {:.1} % | - |\n\
         | training accuracy | {:.1} % | - |\n\n\
         Labels (ACE / OBKS): training {} / {}, held out {} / {}.\n\n\
         | CFA % | policy | maps | success rate | mean planning time (s, measured) | mean planning time (s, modeled) | picks the label | picks OBKS |\n\
         |---|---|---|---|---|---|---|---|\n",
        c.train_maps,
        100.0 * c.train_cfa_range[0],
        100.0 * c.train_cfa_range[1],
        n_test,
        c.test_maps_per_cfa,
        match c.time_basis {
            TimeBasis::Modeled => "modeled",
            TimeBasis::Measured => "measured",
        },
        result.feature_names.len(),
        c.hidden,
        match c.trainer {
            SelectTrainer::Gradient(_) => "gradient",
            SelectTrainer::Cem(_) => "cem",
        },
        100.0 * result.test_accuracy,
        100.0 * result.test_success_accuracy,
        result.majority_class.name().to_uppercase(),
        100.0 * result.majority_test_accuracy,
        100.0 * result.train_accuracy,
        result.train_label_counts[0],
        result.train_label_counts[1],
        result.test_label_counts[0],
        result.test_label_counts[1],
    );
    for r in &result.rows {
        md += &format!(
            "| {:.0} | {} | {} | {:.2} | {} | {} | {:.2} | {:.2} |\n",
            r.cfa * 100.0,
            r.policy.name(),
            r.maps,
            r.success_rate,
            fmt(r.mean_planning_time_s, 4),
            fmt(r.mean_modeled_time_s, 4),
            r.accuracy,
            r.obks_fraction,
        );
    }
    let p_md = dir.join("select.md");
    let p_js = dir.join("select.json");
    let p_model = dir.join("selector.safetensors");
    caaps_core::write_atomic(&p_md, md.as_bytes())?;
    caaps_core::write_atomic(&p_js, serde_json::to_string_pretty(result)?.as_bytes())?;
    let mut extra = std::collections::BTreeMap::new();
    extra.insert(
        "features".to_string(),
        serde_json::to_string(&result.feature_names)?,
    );
    extra.insert(
        "test_accuracy".to_string(),
        format!("{}", result.test_accuracy),
    );
    caaps_core::model::save_selector(
        &p_model,
        &result.selector,
        &caaps_core::ModelMeta {
            env_id: Some("rover-checker-select".into()),
            name: Some(format!("rover selector {:?}", c.hidden)),
            candidates: Some(CHECKERS.iter().map(|k| k.name().to_string()).collect()),
            extra,
        },
    )?;
    let keys: Vec<(SelectPolicy, String)> = [
        SelectPolicy::AlwaysAce,
        SelectPolicy::AlwaysObks,
        SelectPolicy::Selector,
    ]
    .iter()
    .map(|&p| (p, p.name().to_string()))
    .collect();
    let series =
        |f: &dyn Fn(&SelectRow) -> f64| cfa_lines(&result.rows, &keys, |r| r.policy, |r| r.cfa, f);
    let panels = vec![
        Panel {
            title: "traversal success".into(),
            y_label: "success rate".into(),
            series: series(&|r| r.success_rate),
        },
        Panel {
            title: "path generation (measured)".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_planning_time_s),
        },
        Panel {
            title: "path generation (modeled)".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_modeled_time_s),
        },
    ];
    let p_svg = dir.join("fig4_3.svg");
    let p_png = dir.join("fig4_3.png");
    plot_panels(&p_svg, &p_png, &panels)?;
    Ok(vec![p_md, p_js, p_svg, p_png, p_model])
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
