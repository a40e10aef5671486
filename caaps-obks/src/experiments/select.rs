//! The learned checker selector experiment (thesis Fig. 4.3): training
//! maps with CFA drawn uniformly from a range and held-out maps per CFA
//! level, every checker driven over each (`select_map`), the label the
//! best of the selector's (`select.checkers`); the selector
//! ([`crate::select::train_selector`]) is trained on the training maps'
//! [`SelectorFeatures`] and scored on the held-out ones against each fixed
//! checker and the oracle.

use std::path::Path;
use std::time::Instant;

use caaps_core::{MlpSelector, Summary};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::{Progress, TraverseRun, checker_for, clear_start, protocol};
use crate::config::{
    CheckerKind, CostModelKind, RegretRule, SelectConfig, SelectObjective, TerrainConfig, TimeBasis,
};
use crate::error::{ObksError, Result};
use crate::planner::Planner;
use crate::rover::PlanarPose;
use crate::select::{
    CHECKERS, FEATURE_NAMES, SelectorFeatures, accuracy, predict, selector_features, thread_count,
    train_selector_with_costs,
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

/// One map of the selector experiment: its features, every checker's
/// traversal, the label and the trained selector's pick.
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
    /// One traversal per checker: the selector's (`select.checkers`, in
    /// order), then every other fixed checker of [`crate::select::CHECKERS`]
    /// (reported beside them, never picked).
    pub runs: Vec<TraverseRun>,
    /// Modeled planning time (s) per run, in `runs` order.
    pub modeled_time_s: Vec<f64>,
    /// The label: the selector's checker that succeeds, then the faster
    /// (by `time_basis`).
    pub best: CheckerKind,
    /// The trained selector's pick.
    pub chosen: CheckerKind,
}

impl SelectMapRecord {
    /// Position of `k` among the map's runs (`select.checkers` order).
    fn index(&self, k: CheckerKind) -> usize {
        self.runs
            .iter()
            .position(|r| r.checker == k)
            .expect("every pick is one of the map's checkers")
    }
    fn run(&self, k: CheckerKind) -> &TraverseRun {
        &self.runs[self.index(k)]
    }
}

/// A way of choosing the checker per map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectPolicy {
    /// The same checker on every map.
    Always(CheckerKind),
    /// The learned selector's pick.
    Selector,
    /// The label (the best of the selector's checkers, known only in
    /// hindsight).
    Oracle,
}

impl SelectPolicy {
    /// Every policy over `checkers`, in table order: each of them fixed,
    /// the selector, the oracle.
    pub fn all(checkers: &[CheckerKind]) -> Vec<SelectPolicy> {
        checkers
            .iter()
            .map(|&k| SelectPolicy::Always(k))
            .chain([SelectPolicy::Selector, SelectPolicy::Oracle])
            .collect()
    }

    /// Short name (`"always ACE"`, `"selector"`).
    pub fn name(self) -> String {
        match self {
            SelectPolicy::Always(k) => format!("always {}", k.label()),
            SelectPolicy::Selector => "selector".into(),
            SelectPolicy::Oracle => "oracle".into(),
        }
    }

    fn pick(self, m: &SelectMapRecord) -> CheckerKind {
        match self {
            SelectPolicy::Always(k) => k,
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
    /// Fraction of maps on which it picks each checker, in
    /// `select.checkers` order.
    pub pick_fractions: Vec<f64>,
}

/// The selector against one fixed checker on the same held-out maps, under
/// the flight model: the per-map difference of planning times, paired.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedDiff {
    /// The fixed checker.
    pub against: CheckerKind,
    /// Mean over the held-out maps of (selector's pick - `against`) flight
    /// planning time (s).
    pub mean_diff_s: f64,
    /// Half-width of its Student-t 95 % interval over the maps.
    pub ci95_s: f64,
    /// `mean_diff_s` over `against`'s mean flight time.
    pub relative: f64,
}

/// Result of [`run_select`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectResults {
    /// The config that produced it.
    pub config: SelectConfig,
    /// Names of the selector's inputs.
    pub feature_names: Vec<String>,
    /// The checkers chosen among, in the selector's output order.
    pub checkers: Vec<CheckerKind>,
    /// The trained selector (a score per checker), with its normaliser.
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
    /// Labels per checker on the training maps, in `checkers` order.
    pub train_label_counts: Vec<usize>,
    /// Labels per checker on the held-out maps.
    pub test_label_counts: Vec<usize>,
    /// Held-out table, per CFA and policy.
    pub rows: Vec<SelectRow>,
    /// Held-out table over every level together, per policy.
    pub overall: Vec<SelectRow>,
    /// The selector against each fixed checker over every held-out map,
    /// paired, under the flight model.
    pub paired: Vec<PairedDiff>,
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

/// The checkers every map is driven with: `arms` (the selector's, in
/// order), then the other fixed checkers of [`CHECKERS`].
fn driven(arms: &[CheckerKind]) -> Vec<CheckerKind> {
    let rest = CHECKERS.iter().filter(|k| !arms.contains(k));
    arms.iter().chain(rest).copied().collect()
}

/// The seed of held-out map `map` at `cfg.test_cfas[cfa_index]`.
pub fn test_map_seed(cfg: &SelectConfig, cfa_index: usize, map: usize) -> u64 {
    caaps_core::derive_seed(cfg.seed, STREAM_TEST + cfa_index as u64, map as u64)
}

/// A map of the selector experiment at `cfa` from map seed `seed` (a
/// [`test_map_seed`], say), as every checker drives it: the terrain with
/// its start levelled, the start pose and the goal.
pub fn select_terrain(
    cfg: &SelectConfig,
    cfa: f64,
    seed: u64,
) -> Result<(Terrain, PlanarPose, [f64; 2])> {
    let (start, goal) = protocol(&cfg.terrain, &cfg.planner)?;
    let tcfg = TerrainConfig {
        cfa,
        ..cfg.terrain.clone()
    };
    let mut terrain = Terrain::generate(&tcfg, cfg.rover.geometry.contact_patch_radius, seed)?;
    clear_start(&mut terrain, &start);
    Ok((terrain, start, goal))
}

/// A run's planning time by `basis`: `modeled` (its modeled time) or its
/// measured wall time.
fn basis_time(basis: TimeBasis, run: &TraverseRun, modeled: f64) -> f64 {
    match basis {
        TimeBasis::Modeled => modeled,
        TimeBasis::Measured => run.planning_time_s,
    }
}

/// The label of a map whose runs are in [`driven`] order: over the
/// selector's checkers, success first, then time (by `time_basis`); exact
/// ties go to the earlier checker.
fn label(cfg: &SelectConfig, runs: &[TraverseRun], modeled: &[f64]) -> CheckerKind {
    let time = |i: usize| basis_time(cfg.time_basis, &runs[i], modeled[i]);
    let mut b = 0;
    for i in 1..cfg.checkers.len() {
        if (runs[i].success && !runs[b].success)
            || (runs[i].success == runs[b].success && time(i) < time(b))
        {
            b = i;
        }
    }
    cfg.checkers[b]
}

/// The maps of an earlier run (`select.maps_from`), checked against `cfg`
/// and relabelled for its checkers: each map's runs put in [`driven`]
/// order for `cfg.checkers`, its label recomputed, in the order `jobs`
/// lists them.
fn reuse_maps(cfg: &SelectConfig, path: &Path, jobs: &[MapJob]) -> Result<Vec<SelectMapRecord>> {
    let field = "select.maps_from";
    let bad = |why: String| -> ObksError {
        caaps_core::ConfigError::other(field, format!("{}: {why}", path.display())).into()
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let prev: SelectResults =
        serde_json::from_str(&text).map_err(|e| bad(format!("not a select.json ({e})")))?;
    // The fields that shape the maps, compared as JSON so the first that
    // differs can be named.
    let shaping = |c: &SelectConfig| -> Result<serde_json::Map<String, serde_json::Value>> {
        let mut v = match serde_json::to_value(c)? {
            serde_json::Value::Object(m) => m,
            _ => unreachable!("a config serialises to a table"),
        };
        for free in [
            "threads",
            "hidden",
            "time_basis",
            "cost_weighted",
            "regret",
            "objective",
            "maps_from",
            "checkers",
            "trainer",
        ] {
            v.remove(free);
        }
        Ok(v)
    };
    let (want, had) = (shaping(cfg)?, shaping(&prev.config)?);
    if let Some(key) = want.keys().find(|k| want.get(*k) != had.get(*k)) {
        return Err(bad(format!(
            "its maps were driven with another `select.{key}` ({} there, {} here)",
            had.get(key).map_or("none".into(), |v| v.to_string()),
            want[key]
        )));
    }
    if prev.maps.len() != jobs.len() {
        return Err(bad(format!(
            "{} maps, {} expected",
            prev.maps.len(),
            jobs.len()
        )));
    }
    let order = driven(&cfg.checkers);
    prev.maps
        .into_iter()
        .zip(jobs)
        .map(|(mut m, j)| {
            if m.split != j.split || m.seed != j.seed || m.cfa != j.cfa {
                return Err(bad(format!(
                    "map seed {} is not the map this config generates there",
                    m.seed
                )));
            }
            let mut runs = Vec::with_capacity(order.len());
            let mut modeled = Vec::with_capacity(order.len());
            for k in &order {
                let i =
                    m.runs.iter().position(|r| r.checker == *k).ok_or_else(|| {
                        bad(format!("map seed {} has no {} run", m.seed, k.label()))
                    })?;
                runs.push(m.runs[i].clone());
                modeled.push(m.modeled_time_s[i]);
            }
            m.best = label(cfg, &runs, &modeled);
            m.chosen = m.best;
            m.runs = runs;
            m.modeled_time_s = modeled;
            Ok(m)
        })
        .collect()
}

/// Generate one map, drive every checker over it, label it.
fn select_map(cfg: &SelectConfig, planner: &Planner, job: &MapJob) -> Result<SelectMapRecord> {
    let (terrain, start, goal) = select_terrain(cfg, job.cfa, job.seed)?;
    let features = selector_features(
        &terrain,
        &start,
        goal,
        cfg.corridor_half_width,
        cfg.planner.cost_cell,
    );
    let mut runs = Vec::new();
    let mut modeled = Vec::new();
    for kind in driven(&cfg.checkers) {
        let mut checker = checker_for(kind, &cfg.rover)?;
        let out = planner.traverse(&terrain, checker.as_mut(), start, goal)?;
        let run = TraverseRun::from_outcome(kind, out, &cfg.planner.costs);
        modeled.push(match cfg.planner.cost_model {
            CostModelKind::Measured => run.model_time_s,
            CostModelKind::Flight => run.flight_time_s,
        });
        runs.push(run);
    }
    let best = label(cfg, &runs, &modeled);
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
                seed: test_map_seed(cfg, ci, m),
            });
        }
    }
    let maps = match &cfg.maps_from {
        Some(path) => reuse_maps(cfg, path, &jobs)?,
        None => drive_maps(cfg, &planner, &jobs, progress)?,
    };
    fit_and_score(cfg, maps, progress)
}

/// Every map of `jobs` generated and driven, on `cfg.threads` workers.
fn drive_maps(
    cfg: &SelectConfig,
    planner: &Planner,
    jobs: &[MapJob],
    progress: &mut dyn FnMut(Progress),
) -> Result<Vec<SelectMapRecord>> {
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
                .map(|j| select_map(cfg, planner, j))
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
    Ok(maps)
}

/// The selector trained on the training maps and every policy scored on
/// the held-out ones.
fn fit_and_score(
    cfg: &SelectConfig,
    mut maps: Vec<SelectMapRecord>,
    progress: &mut dyn FnMut(Progress),
) -> Result<SelectResults> {
    let total = maps.len();

    let xy = |split: Split| -> (Vec<Vec<f64>>, Vec<usize>) {
        maps.iter()
            .filter(|m| m.split == split)
            .map(|m| (m.features.to_vec(), m.index(m.best)))
            .unzip()
    };
    let k = cfg.checkers.len();
    let (xtr, ytr) = xy(Split::Train);
    let (xte, yte) = xy(Split::Test);
    // The training target follows the cost model: with `cost_weighted`, a
    // map counts in proportion to what a wrong pick would cost on it (its
    // rows repeated), so the fit spends its capacity where the choice
    // matters, not on the many maps where both checkers cost about the same.
    let train_maps: Vec<&SelectMapRecord> =
        maps.iter().filter(|m| m.split == Split::Train).collect();
    let costs = (cfg.objective == SelectObjective::ExpectedTime)
        .then(|| pick_costs(&train_maps, k, cfg.time_basis));
    let (xfit, yfit) = if cfg.cost_weighted && costs.is_none() {
        let reps = cost_weights(&train_maps, k, cfg.regret);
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
    let selector = train_selector_with_costs(
        &xfit,
        &yfit,
        costs.as_deref(),
        k,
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
        m.chosen = cfg.checkers[p];
    }
    let counts = |y: &[usize]| -> Vec<usize> {
        (0..k)
            .map(|k| y.iter().filter(|&&l| l == k).count())
            .collect()
    };
    let train_label_counts = counts(&ytr);
    let test_label_counts = counts(&yte);
    // Majority label; a tie goes to the earlier checker.
    let majority = (0..k).fold(0, |b, i| {
        if train_label_counts[i] > train_label_counts[b] {
            i
        } else {
            b
        }
    });
    let policies = SelectPolicy::all(&CHECKERS);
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
        for &policy in &policies {
            rows.push(policy_row(Some(cfa), policy, &cfg.checkers, &at));
        }
    }
    let overall = policies
        .iter()
        .map(|&p| policy_row(None, p, &cfg.checkers, &test))
        .collect();
    let paired = CHECKERS
        .iter()
        .map(|&k| {
            let d: Vec<f64> = test
                .iter()
                .map(|m| m.run(m.chosen).flight_time_s - m.run(k).flight_time_s)
                .collect();
            let base = Summary::of(
                &test
                    .iter()
                    .map(|m| m.run(k).flight_time_s)
                    .collect::<Vec<_>>(),
            );
            let s = Summary::of(&d);
            PairedDiff {
                against: k,
                mean_diff_s: s.mean,
                ci95_s: s.ci95,
                relative: s.mean / base.mean,
            }
        })
        .collect();
    Ok(SelectResults {
        config: cfg.clone(),
        feature_names: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
        train_accuracy: accuracy(&selector, &xtr, &ytr),
        test_accuracy: accuracy(&selector, &xte, &yte),
        majority_class: cfg.checkers[majority],
        majority_test_accuracy: frac(yte.iter().filter(|&&l| l == majority).count(), yte.len()),
        test_success_accuracy,
        train_label_counts,
        test_label_counts,
        checkers: cfg.checkers.clone(),
        selector,
        rows,
        overall,
        paired,
        maps,
        train_time_s,
    })
}

/// Most copies of one training map under `cost_weighted`.
pub const MAX_COST_WEIGHT: usize = 9;

/// Copies of each training map under `cost_weighted`: `1 + round(4 r /
/// mean r)`, at most [`MAX_COST_WEIGHT`], with `r` what a wrong pick costs
/// by `rule`. [`RegretRule::Worst`]: the largest modeled time of another
/// checker less the label's (the largest weight where some checker fails
/// where the label succeeds). [`RegretRule::Cheapest`]: the smallest, over
/// the checkers that succeed as the label does (the largest weight where
/// none does). With two checkers both are their time difference, or the
/// largest weight where only one reaches the goal.
///
/// Why the worst wrong pick by default: with the cascade beside
/// OBKS, the cheapest wrong pick on a map where ACE's false rejections make
/// it search for a minute is the other of the two, a few hundred
/// milliseconds away, so the map where picking ACE costs most counted
/// least (docs/RESULTS.md, "A third checker", has the run that showed it).
fn cost_weights(maps: &[&SelectMapRecord], arms: usize, rule: RegretRule) -> Vec<usize> {
    let regret: Vec<Option<f64>> = maps
        .iter()
        .map(|m| {
            let b = m.index(m.best);
            // The selector's checkers come first in `runs`.
            let others = (0..arms).filter(|&i| i != b);
            if rule == RegretRule::Worst
                && others
                    .clone()
                    .any(|i| m.runs[i].success != m.runs[b].success)
            {
                return None;
            }
            let others = others.filter(|&i| m.runs[i].success == m.runs[b].success);
            let regrets = others.map(|i| m.modeled_time_s[i] - m.modeled_time_s[b]);
            match rule {
                RegretRule::Worst => regrets.max_by(f64::total_cmp),
                RegretRule::Cheapest => regrets.min_by(f64::total_cmp),
            }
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

/// What each of the selector's `arms` checkers costs on each training map
/// under `select.objective = "expected_time"`: its planning time (by
/// `basis`, as the label) less the label's where it reaches the goal as the label does (at least
/// 0: the label is the fastest of those), and the slowest time of any
/// training traversal where it fails and the label does not. Divided
/// by the mean of the positive prices, so the loss is of order 1 whatever
/// the cost model's scale.
fn pick_costs(maps: &[&SelectMapRecord], arms: usize, basis: TimeBasis) -> Vec<Vec<f64>> {
    let time = |m: &SelectMapRecord, i: usize| basis_time(basis, &m.runs[i], m.modeled_time_s[i]);
    let slowest = maps
        .iter()
        .flat_map(|m| (0..arms).map(move |i| time(m, i)))
        .fold(0.0, f64::max);
    let mut costs: Vec<Vec<f64>> = maps
        .iter()
        .map(|m| {
            let b = m.index(m.best);
            (0..arms)
                .map(|i| {
                    if m.runs[i].success == m.runs[b].success {
                        (time(m, i) - time(m, b)).max(0.0)
                    } else {
                        slowest
                    }
                })
                .collect()
        })
        .collect();
    let positive: Vec<f64> = costs
        .iter()
        .flatten()
        .copied()
        .filter(|&c| c > 0.0)
        .collect();
    if !positive.is_empty() {
        let mean = positive.iter().sum::<f64>() / positive.len() as f64;
        for c in costs.iter_mut().flatten() {
            *c /= mean;
        }
    }
    costs
}

/// The row of `policy` over the held-out maps `at` (of level `cfa`, or of
/// every level) with their `checkers`.
fn policy_row(
    cfa: Option<f64>,
    policy: SelectPolicy,
    checkers: &[CheckerKind],
    at: &[&SelectMapRecord],
) -> SelectRow {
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
        mean_modeled_time_s: of(&|k, m| m.modeled_time_s[m.index(k)]).mean,
        mean_model_time_s: of(&|k, m| m.run(k).model_time_s).mean,
        mean_flight_time_s: flight.mean,
        flight_time_ci95: flight.ci95,
        accuracy: frac(picks.iter().filter(|(k, m)| *k == m.best).count()),
        pick_fractions: checkers
            .iter()
            .map(|c| frac(picks.iter().filter(|(k, _)| k == c).count()))
            .collect(),
    }
}
