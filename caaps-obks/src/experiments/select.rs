//! The learned checker selector experiment (thesis Fig. 4.3): training
//! maps with CFA drawn uniformly from a range and held-out maps per CFA
//! level, both checkers driven over each (`select_map`), the label the
//! better of the two; the selector ([`crate::select::train_selector`]) is
//! trained on the training maps' [`SelectorFeatures`] and scored on the
//! held-out ones against always-ACE, always-OBKS and the oracle.

use std::time::Instant;

use caaps_core::{MlpSelector, Summary};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::{Progress, TraverseRun, checker_for, clear_start, protocol};
use crate::config::{CheckerKind, CostModelKind, SelectConfig, TerrainConfig, TimeBasis};
use crate::error::{ObksError, Result};
use crate::planner::Planner;
use crate::select::{
    CHECKERS, FEATURE_NAMES, SelectorFeatures, accuracy, checker_index, predict, selector_features,
    thread_count, train_selector,
};
use crate::terrain::Terrain;

use caaps_core::streams::{
    ROVER_SELECTOR as STREAM_SELECTOR, ROVER_TEST as STREAM_TEST, ROVER_TRAIN as STREAM_TRAIN,
    ROVER_TRAIN_CFA as STREAM_TRAIN_CFA,
};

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

/// One (CFA, policy) row of the held-out table; intervals are Student-t
/// 95 % half-widths over the maps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectRow {
    /// CFA (`None`: every held-out level together).
    pub cfa: Option<f64>,
    /// How the checker was chosen.
    pub policy: SelectPolicy,
    /// Held-out maps at this CFA.
    pub maps: usize,
    /// Fraction of traversals that reached the goal.
    pub success_rate: f64,
    /// Half-width of its 95 % interval.
    pub success_ci95: f64,
    /// Mean measured total planning time per traversal (s, wall time here).
    pub mean_planning_time_s: f64,
    /// Half-width of its 95 % interval.
    pub planning_time_ci95: f64,
    /// Mean planning time per traversal under the cost model in use
    /// (`planner.cost_model`, s).
    pub mean_modeled_time_s: f64,
    /// Mean planning time per traversal under this machine's fitted model (s).
    pub mean_model_time_s: f64,
    /// Mean planning time per traversal under the flight model (s).
    pub mean_flight_time_s: f64,
    /// Half-width of its 95 % interval.
    pub flight_time_ci95: f64,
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
    /// Held-out table over every level together, per policy.
    pub overall: Vec<SelectRow>,
    /// Every map.
    pub maps: Vec<SelectMapRecord>,
    /// Wall time of the training step alone (s).
    pub train_time_s: f64,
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
        let run = TraverseRun::from_outcome(kind, out, &cfg.planner.costs);
        modeled.push(match cfg.planner.cost_model {
            CostModelKind::Measured => run.model_time_s,
            CostModelKind::Flight => run.flight_time_s,
        });
        runs.push(run);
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
    let threads = thread_count(cfg.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| {
            ObksError::from(caaps_core::ConfigError::other(
                "select.threads",
                format!("{threads} threads: {e}"),
            ))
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
    // The training target follows the cost model: with `cost_weighted`, a
    // map counts in proportion to what a wrong pick would cost on it (its
    // rows repeated), so the fit spends its capacity where the choice
    // matters, not on the many maps where both checkers cost about the same.
    let train_maps: Vec<&SelectMapRecord> =
        maps.iter().filter(|m| m.split == Split::Train).collect();
    let (xfit, yfit) = if cfg.cost_weighted {
        let reps = cost_weights(&train_maps);
        let mut x = Vec::new();
        let mut y = Vec::new();
        for ((row, &label), &r) in xtr.iter().zip(&ytr).zip(&reps) {
            for _ in 0..r {
                x.push(row.clone());
                y.push(label);
            }
        }
        (x, y)
    } else {
        (xtr.clone(), ytr.clone())
    };
    let t0 = Instant::now();
    let selector = train_selector(
        &xfit,
        &yfit,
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
        let at: Vec<&SelectMapRecord> = test.iter().copied().filter(|m| m.cfa == cfa).collect();
        for policy in SelectPolicy::ALL {
            rows.push(policy_row(Some(cfa), policy, &at));
        }
    }
    let overall = SelectPolicy::ALL
        .iter()
        .map(|&p| policy_row(None, p, &test))
        .collect();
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
        overall,
        maps,
        train_time_s,
    })
}

/// Most copies of one training map under `cost_weighted`.
pub const MAX_COST_WEIGHT: usize = 9;

/// Copies of each training map under `cost_weighted`: `1 + round(4 r /
/// mean r)`, at most [`MAX_COST_WEIGHT`], with `r` the regret of the wrong
/// pick (the modeled time difference of the two checkers; the largest
/// weight where only one checker reaches the goal).
fn cost_weights(maps: &[&SelectMapRecord]) -> Vec<usize> {
    let regret: Vec<Option<f64>> = maps
        .iter()
        .map(|m| {
            (m.runs[0].success == m.runs[1].success)
                .then(|| (m.modeled_time_s[0] - m.modeled_time_s[1]).abs())
        })
        .collect();
    let timed: Vec<f64> = regret.iter().flatten().copied().collect();
    let mean = if timed.is_empty() {
        1.0
    } else {
        timed.iter().sum::<f64>() / timed.len() as f64
    };
    regret
        .iter()
        .map(|r| match r {
            None => MAX_COST_WEIGHT,
            Some(r) if mean > 0.0 => (1 + (4.0 * r / mean).round() as usize).min(MAX_COST_WEIGHT),
            Some(_) => 1,
        })
        .collect()
}

/// The row of `policy` over the held-out maps `at` (of level `cfa`, or of
/// every level).
fn policy_row(cfa: Option<f64>, policy: SelectPolicy, at: &[&SelectMapRecord]) -> SelectRow {
    let frac = |n: usize| n as f64 / at.len().max(1) as f64;
    let picks: Vec<(CheckerKind, &SelectMapRecord)> =
        at.iter().map(|m| (policy.pick(m), *m)).collect();
    let of = |f: &dyn Fn(CheckerKind, &SelectMapRecord) -> f64| {
        Summary::of(&picks.iter().map(|(k, m)| f(*k, m)).collect::<Vec<_>>())
    };
    let success = of(&|k, m| m.run(k).success as u8 as f64);
    let wall = of(&|k, m| m.run(k).planning_time_s);
    let flight = of(&|k, m| m.run(k).flight_time_s);
    SelectRow {
        cfa,
        policy,
        maps: at.len(),
        success_rate: success.mean,
        success_ci95: success.ci95,
        mean_planning_time_s: wall.mean,
        planning_time_ci95: wall.ci95,
        mean_modeled_time_s: of(&|k, m| m.modeled_time_s[checker_index(k)]).mean,
        mean_model_time_s: of(&|k, m| m.run(k).model_time_s).mean,
        mean_flight_time_s: flight.mean,
        flight_time_ci95: flight.ci95,
        accuracy: frac(picks.iter().filter(|(k, m)| *k == m.best).count()),
        obks_fraction: frac(
            picks
                .iter()
                .filter(|(k, _)| *k == CheckerKind::Obks)
                .count(),
        ),
    }
}
