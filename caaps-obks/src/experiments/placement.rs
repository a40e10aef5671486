//! The random-placement experiment (thesis Fig. 4.1): random poses on
//! generated maps, each checked by ACE and OBKS; per CFA level the
//! fraction called safe, the query times, and ACE's false rejections
//! against OBKS (and its unsound calls, which must be none).

use std::time::Instant;

use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::{MapFeatures, Progress, THESIS_CFAS, check_cfas, map_features, mean, seed_for};
use crate::ace::Ace;
use crate::config::{CheckerKind, CostModelKind, CostModels, RoverConfig, TerrainConfig};
use crate::error::{ObksError, Result};
use crate::obks::Obks;
use crate::rover::PlanarPose;
use crate::terrain::Terrain;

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
    /// The cost models the per-query times are also priced under.
    pub costs: CostModels,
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
            costs: CostModels::default(),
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
    /// ACE only: poses ACE called safe that OBKS settles unsafe (must be 0).
    pub unsound: Option<usize>,
    /// ACE only: poses ACE called safe that OBKS could not settle, with no
    /// joint at a bound ([`crate::obks::ObksReport::unsettled`]).
    pub unsettled: Option<usize>,
    /// Mean per-query cost under the flight model (ms; the rover's
    /// computer; ACE's scanned queries priced at their extra cost).
    pub flight_query_ms: f64,
    /// ACE only: per bound term ([`crate::ace::ACE_TERMS`] order), the fraction of
    /// OBKS-safe poses on which that term crosses its limit (whatever the
    /// others do).
    pub term_rejection_rate: Option<Vec<f64>>,
    /// ACE only: per bound term, the fraction of OBKS-safe poses on which
    /// it is the only term that rejects.
    pub sole_rejection_rate: Option<Vec<f64>>,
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
    caaps_core::config::at_least_one("maps_per_cfa", cfg.maps_per_cfa)?;
    caaps_core::config::at_least_one("poses_per_map", cfg.poses_per_map)?;
    cfg.costs.validate()?;
    let flight = cfg.costs.model(CostModelKind::Flight);
    let ace = Ace::new(&cfg.rover)?;
    let obks = Obks::new(&cfg.rover)?;
    let border = ace.rover().reach() + ace.margin() + 0.6;
    let total = cfg.cfas.len() * cfg.maps_per_cfa;
    let mut rows = Vec::new();
    let mut maps = Vec::new();
    for (ci, &cfa) in cfg.cfas.iter().enumerate() {
        let (mut ta, mut to) = (Vec::new(), Vec::new());
        let (mut safe_a, mut safe_o, mut false_rej, mut unsound, mut n) = (0, 0, 0, 0, 0);
        let (mut unsettled, mut scanned) = (0, 0);
        let (mut term, mut sole) = ([0usize; 6], [0usize; 6]);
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
            let mut rng = caaps_core::rng::rng(caaps_core::rng::derive_seed(
                seed,
                caaps_core::streams::ROVER_PLACEMENT,
                0,
            ));
            let (mut ma, mut mo) = (Vec::new(), Vec::new());
            let (mut sa, mut so) = (0, 0);
            for _ in 0..cfg.poses_per_map {
                let pose = PlanarPose::new(
                    rng.random_range(border..w - border),
                    rng.random_range(border..h - border),
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                );
                let t0 = Instant::now();
                let rep = ace.check(&terrain, &maps_a, &pose)?;
                let t1 = Instant::now();
                let orep = obks.check(&terrain, &pose, None)?;
                let t2 = Instant::now();
                let o = orep.verdict.safe;
                let a = rep.verdict.safe;
                scanned += rep.scanned as usize;
                if o {
                    let crossed = ace.crossed_terms(&rep);
                    let k = crossed.iter().filter(|&&c| c).count();
                    for (t, &c) in crossed.iter().enumerate() {
                        term[t] += c as usize;
                        sole[t] += (c && k == 1) as usize;
                    }
                }
                ma.push((t1 - t0).as_secs_f64() * 1e6);
                mo.push((t2 - t1).as_secs_f64() * 1e6);
                sa += a as usize;
                so += o as usize;
                false_rej += (o && !a) as usize;
                unsound += (a && !o && !orep.unsettled()) as usize;
                unsettled += (a && !o && orep.unsettled()) as usize;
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
            unsettled: Some(unsettled),
            flight_query_ms: 1e-3
                * (flight.ace_check_us + flight.ace_scan_us * scanned as f64 / n.max(1) as f64),
            term_rejection_rate: Some(
                term.iter()
                    .map(|&c| c as f64 / safe_o.max(1) as f64)
                    .collect(),
            ),
            sole_rejection_rate: Some(
                sole.iter()
                    .map(|&c| c as f64 / safe_o.max(1) as f64)
                    .collect(),
            ),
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
            unsettled: None,
            flight_query_ms: 1e-3 * flight.obks_check_us,
            term_rejection_rate: None,
            sole_rejection_rate: None,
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

use caaps_core::stats::upper_median as median;
