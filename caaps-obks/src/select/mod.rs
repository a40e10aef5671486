//! The learned checker selector (thesis Fig. 4.3): map features, labels and
//! the training of a [`caaps_core::MlpSelector`] that scores the checkers
//! a study chooses among (`select.checkers`, in that order) from a map.
//!
//! The thesis trained a 4-layer CNN on the raw 30 m x 30 m height map. Ours
//! reads [`SelectorFeatures`], a few numbers a rover computes from its map
//! and rock detections: rock density by size class, a CFA estimate,
//! roughness, rock and slope statistics along the corridor from the start
//! to the goal. The selector is core's one-hidden-layer tanh MLP (the
//! thesis' CAAPS selector shape, `4 K = 8` hidden units) with the
//! training set's feature statistics as its input normaliser, so a saved
//! model file ([`caaps_core::model::save_selector`]) is self-contained.
//!
//! Training ([`train_selector`]) is classification, run by core's
//! [`caaps_core::Executor`] either way: the [`SelectorFit`] trainer
//! (full-batch softmax cross-entropy with Adam, backpropagation of
//! `caaps_nn::grad`, one epoch per iteration), or caaps-cem's
//! [`caaps_cem::Cem`] maximising training accuracy through a
//! [`caaps_core::FnObjective`] on a [`caaps_core::RayonEvaluator`]. Both are
//! deterministic in the seed and independent of the thread count.
//!
//! Files: this one holds the features, the dataset checks, the normaliser,
//! prediction and [`train_selector`]; `fit.rs` the [`SelectorFit`] trainer,
//! its problem [`FitSet`] and its state [`SelectorFitState`].
//!
//! ```
//! use caaps_obks::config::{GradientTrainConfig, SelectTrainer};
//! use caaps_obks::select::{accuracy, train_selector};
//!
//! // One feature; class 1 above 0.5.
//! let x: Vec<Vec<f64>> = (0..40).map(|i| vec![i as f64 / 40.0]).collect();
//! let y: Vec<usize> = x.iter().map(|v| (v[0] > 0.5) as usize).collect();
//! let trainer = SelectTrainer::Gradient(GradientTrainConfig::default());
//! let sel = train_selector(&x, &y, 2, &[4], &trainer, 1, 1)?;
//! assert!(accuracy(&sel, &x, &y) > 0.9);
//! # Ok::<(), caaps_obks::error::ObksError>(())
//! ```

use caaps_cem::Cem;
use caaps_core::{
    BlackBox, Executor, FnObjective, ForwardBuf, MlpSelector, RayonEvaluator, RunningNorm, Selector,
};
use serde::{Deserialize, Serialize};

use crate::config::{CheckerKind, SelectTrainer};
use crate::error::{ObksError, Result};
use crate::planner::CostMap;
use crate::rover::PlanarPose;
use crate::terrain::Terrain;

mod fit;

pub use fit::{FitSet, SelectorFit, SelectorFitState};

/// Every fixed checker, in report order: ACE, OBKS, and the ACE>OBKS
/// cascade.
pub const CHECKERS: [CheckerKind; 3] = [CheckerKind::Ace, CheckerKind::Obks, CheckerKind::AceObks];

/// Names of the entries of [`SelectorFeatures::to_vec`], in order.
pub const FEATURE_NAMES: [&str; 16] = [
    "rocks_10_20cm_per_100m2",
    "rocks_20_30cm_per_100m2",
    "rocks_30_50cm_per_100m2",
    "rocks_ge_50cm_per_100m2",
    "cfa_estimate",
    "corridor_cfa_estimate",
    "corridor_rocks_ge_30cm_per_100m2",
    "corridor_rocks_ge_50cm_per_100m2",
    "corridor_max_rock_height",
    "corridor_mean_roughness",
    "corridor_p90_roughness",
    "corridor_max_roughness",
    "corridor_frac_rough_10cm",
    "corridor_frac_rough_20cm",
    "corridor_slope_deg",
    "corridor_height_std",
];

/// What the selector sees of a map. Rock statistics come from the rock list
/// (a rover's rock detections), roughness from the coarse cost map (height
/// range per cell), slope from a plane fit to the heights; the generator's
/// CFA parameter itself is not a feature.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectorFeatures {
    /// Rocks of diameter in [0.1, 0.2) m per 100 m^2 (whole map).
    pub rocks_10_20cm_per_100m2: f64,
    /// Rocks in [0.2, 0.3) m per 100 m^2.
    pub rocks_20_30cm_per_100m2: f64,
    /// Rocks in [0.3, 0.5) m per 100 m^2.
    pub rocks_30_50cm_per_100m2: f64,
    /// Rocks >= 0.5 m per 100 m^2.
    pub rocks_ge_50cm_per_100m2: f64,
    /// Sum of rock footprint areas over the map area (overlaps counted
    /// twice): the rover's estimate of the CFA.
    pub cfa_estimate: f64,
    /// The same over the corridor.
    pub corridor_cfa_estimate: f64,
    /// Rocks >= 0.3 m centred in the corridor, per 100 m^2 of corridor.
    pub corridor_rocks_ge_30cm_per_100m2: f64,
    /// Rocks >= 0.5 m in the corridor, per 100 m^2.
    pub corridor_rocks_ge_50cm_per_100m2: f64,
    /// Tallest rock in the corridor (m).
    pub corridor_max_rock_height: f64,
    /// Mean coarse-cell height range in the corridor (m).
    pub corridor_mean_roughness: f64,
    /// 90th percentile of it (m).
    pub corridor_p90_roughness: f64,
    /// Largest (m).
    pub corridor_max_roughness: f64,
    /// Fraction of corridor cells with a range above 0.1 m.
    pub corridor_frac_rough_10cm: f64,
    /// Fraction above 0.2 m.
    pub corridor_frac_rough_20cm: f64,
    /// Slope of the least-squares plane through the corridor heights (deg).
    pub corridor_slope_deg: f64,
    /// Standard deviation of the corridor heights about that plane (m).
    pub corridor_height_std: f64,
}

impl SelectorFeatures {
    /// The features as the selector's input, in [`FEATURE_NAMES`] order.
    pub fn to_vec(&self) -> Vec<f64> {
        vec![
            self.rocks_10_20cm_per_100m2,
            self.rocks_20_30cm_per_100m2,
            self.rocks_30_50cm_per_100m2,
            self.rocks_ge_50cm_per_100m2,
            self.cfa_estimate,
            self.corridor_cfa_estimate,
            self.corridor_rocks_ge_30cm_per_100m2,
            self.corridor_rocks_ge_50cm_per_100m2,
            self.corridor_max_rock_height,
            self.corridor_mean_roughness,
            self.corridor_p90_roughness,
            self.corridor_max_roughness,
            self.corridor_frac_rough_10cm,
            self.corridor_frac_rough_20cm,
            self.corridor_slope_deg,
            self.corridor_height_std,
        ]
    }
}

/// Distance from `(x, y)` to the segment `a`-`b`.
fn seg_dist(x: f64, y: f64, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x - a[0] - t * dx).hypot(y - a[1] - t * dy)
}

/// Features of `terrain` for a traverse from `start` to `goal`: corridor
/// statistics over the points within `half_width` m of the start-goal
/// segment, roughness on coarse cells of `cost_cell` m (the planner's).
pub fn selector_features(
    terrain: &Terrain,
    start: &PlanarPose,
    goal: [f64; 2],
    half_width: f64,
    cost_cell: f64,
) -> SelectorFeatures {
    let raw = terrain.raw();
    let area = (raw.width() * raw.height()).max(1e-9);
    let a = [start.x, start.y];
    let len = (goal[0] - a[0]).hypot(goal[1] - a[1]);
    let corridor_area = (2.0 * half_width * len + std::f64::consts::PI * half_width.powi(2))
        .min(area)
        .max(1e-9);
    let rocks = terrain.rocks();
    let count = |lo: f64, hi: f64| {
        100.0
            * rocks
                .iter()
                .filter(|r| r.diameter >= lo && r.diameter < hi)
                .count() as f64
            / area
    };
    let disc = |d: f64| std::f64::consts::FRAC_PI_4 * d * d;
    let in_corr = |x: f64, y: f64| seg_dist(x, y, a, goal) <= half_width;
    let corr: Vec<_> = rocks.iter().filter(|r| in_corr(r.x, r.y)).collect();
    let corr_count =
        |lo: f64| 100.0 * corr.iter().filter(|r| r.diameter >= lo).count() as f64 / corridor_area;

    // Coarse cells whose centre lies in the corridor: roughness and heights.
    let cm = CostMap::new(terrain, cost_cell);
    let per = ((cost_cell / raw.resolution()).round()).max(1.0);
    let cell = per * raw.resolution();
    let (mut rough, mut pts) = (Vec::new(), Vec::new());
    let mut y = 0.5 * cell;
    while y < raw.height() {
        let mut x = 0.5 * cell;
        while x < raw.width() {
            if in_corr(x, y)
                && let Some(r) = cm.at(x, y)
            {
                rough.push(r);
                pts.push([x, y, raw.nearest(x, y)]);
            }
            x += cell;
        }
        y += cell;
    }
    rough.sort_by(f64::total_cmp);
    let n = rough.len().max(1) as f64;
    let (slope_deg, height_std) = plane_fit(&pts);
    SelectorFeatures {
        rocks_10_20cm_per_100m2: count(0.0, 0.2),
        rocks_20_30cm_per_100m2: count(0.2, 0.3),
        rocks_30_50cm_per_100m2: count(0.3, 0.5),
        rocks_ge_50cm_per_100m2: count(0.5, f64::INFINITY),
        cfa_estimate: rocks.iter().map(|r| disc(r.diameter)).sum::<f64>() / area,
        corridor_cfa_estimate: corr.iter().map(|r| disc(r.diameter)).sum::<f64>() / corridor_area,
        corridor_rocks_ge_30cm_per_100m2: corr_count(0.3),
        corridor_rocks_ge_50cm_per_100m2: corr_count(0.5),
        corridor_max_rock_height: corr.iter().map(|r| r.height).fold(0.0, f64::max),
        corridor_mean_roughness: rough.iter().sum::<f64>() / n,
        corridor_p90_roughness: rough
            .get((0.9 * rough.len() as f64) as usize)
            .copied()
            .unwrap_or(0.0),
        corridor_max_roughness: rough.last().copied().unwrap_or(0.0),
        corridor_frac_rough_10cm: rough.iter().filter(|&&v| v > 0.1).count() as f64 / n,
        corridor_frac_rough_20cm: rough.iter().filter(|&&v| v > 0.2).count() as f64 / n,
        corridor_slope_deg: slope_deg,
        corridor_height_std: height_std,
    }
}

/// Least-squares plane `z = c0 + c1 x + c2 y`: its slope (deg) and the
/// residual standard deviation. Degenerate point sets give `(0, 0)`.
fn plane_fit(pts: &[[f64; 3]]) -> (f64, f64) {
    if pts.len() < 3 {
        return (0.0, 0.0);
    }
    let n = pts.len() as f64;
    let (mx, my, mz) = pts.iter().fold((0.0, 0.0, 0.0), |(a, b, c), p| {
        (a + p[0] / n, b + p[1] / n, c + p[2] / n)
    });
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let (x, y, z) = (p[0] - mx, p[1] - my, p[2] - mz);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
        sxz += x * z;
        syz += y * z;
    }
    let det = sxx * syy - sxy * sxy;
    if det.abs() < 1e-12 {
        return (0.0, 0.0);
    }
    let c1 = (sxz * syy - syz * sxy) / det;
    let c2 = (syz * sxx - sxz * sxy) / det;
    let var = pts
        .iter()
        .map(|p| (p[2] - mz - c1 * (p[0] - mx) - c2 * (p[1] - my)).powi(2))
        .sum::<f64>()
        / n;
    (c1.hypot(c2).atan().to_degrees(), var.sqrt())
}

/// Checks a training set of rows `x` and labels `y` for `k` candidates
/// (as many rows as labels, at least one, all of one width, finite, labels
/// below `k`); returns the width.
fn check_dataset(x: &[Vec<f64>], y: &[usize], k: usize) -> Result<usize> {
    if x.is_empty() || x.len() != y.len() {
        return Err(ObksError::InvalidDataset(format!(
            "{} feature rows for {} labels",
            x.len(),
            y.len()
        )));
    }
    let d = x[0].len();
    if d == 0 {
        return Err(ObksError::InvalidDataset("rows have no features".into()));
    }
    for (i, row) in x.iter().enumerate() {
        if row.len() != d {
            return Err(ObksError::InvalidDataset(format!(
                "row {i} has {} features, row 0 has {d}",
                row.len()
            )));
        }
        if let Some(v) = row.iter().find(|v| !v.is_finite()) {
            return Err(ObksError::InvalidDataset(format!(
                "row {i} has a non-finite feature ({v})"
            )));
        }
    }
    if let Some(l) = y.iter().find(|&&l| l >= k) {
        return Err(ObksError::InvalidDataset(format!(
            "label {l} for {k} candidates"
        )));
    }
    Ok(d)
}

/// The input normaliser of a training set: per-feature mean and
/// (population) variance.
pub fn fit_normalizer(x: &[Vec<f64>]) -> RunningNorm {
    let d = x.first().map_or(0, Vec::len);
    let n = x.len().max(1) as f64;
    let mut mean = vec![0.0; d];
    for row in x {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v / n;
        }
    }
    let mut var = vec![0.0; d];
    for row in x {
        for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (v - m).powi(2) / n;
        }
    }
    RunningNorm::from_stats(mean, var, n)
}

/// The candidate `selector` picks for each row of `x` (argmax of the
/// scores; ties go to the lower index).
pub fn predict(selector: &MlpSelector, x: &[Vec<f64>]) -> Vec<usize> {
    let mut buf = ForwardBuf::for_mlp(selector.net());
    let mut s = vec![0.0f32; selector.num_candidates()];
    x.iter()
        .map(|row| {
            selector.scores(row, &mut buf, &mut s);
            let mut best = 0;
            for (i, v) in s.iter().enumerate() {
                if *v > s[best] {
                    best = i;
                }
            }
            best
        })
        .collect()
}

/// Fraction of rows whose prediction equals the label.
pub fn accuracy(selector: &MlpSelector, x: &[Vec<f64>], y: &[usize]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let p = predict(selector, x);
    p.iter().zip(y).filter(|(a, b)| a == b).count() as f64 / x.len() as f64
}

/// `threads` workers, 0 meaning one per core.
pub(crate) fn thread_count(threads: usize) -> usize {
    if threads > 0 {
        threads
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Train a selector over `classes` checkers on feature rows `x` with labels
/// `y` (indices into the study's checker list): hidden widths `hidden`, trainer
/// `trainer`, seed `seed`; `threads` workers for the CEM evaluator (0 =
/// one per core). The result carries `x`'s normaliser.
///
/// Either trainer runs through core's [`Executor`] (without checkpoints):
/// the gradient one as [`SelectorFit`] on a [`FitSet`] of `x`, CEM on a
/// [`BlackBox`] of training accuracy. A gradient run whose loss turns
/// non-finite stops there ([`caaps_core::CoreError::Diverged`], as
/// [`ObksError::Core`]); a trained selector with a non-finite parameter is
/// an [`ObksError::InvalidDataset`] ("training diverged").
pub fn train_selector(
    x: &[Vec<f64>],
    y: &[usize],
    classes: usize,
    hidden: &[usize],
    trainer: &SelectTrainer,
    seed: u64,
    threads: usize,
) -> Result<MlpSelector> {
    train_selector_with_costs(x, y, None, classes, hidden, trainer, seed, threads)
}

/// [`train_selector`] with, optionally, what each checker costs on each
/// row (`costs[i][k]`, finite and at least 0; the labels `y` are then only
/// what the fit's `accuracy` is measured against). With costs the gradient
/// trainer minimises the expected cost under the selector's softmax
/// ([`FitSet::with_costs`]) and the CEM trainer maximises minus the mean
/// cost of the selector's picks.
#[allow(clippy::too_many_arguments)]
pub fn train_selector_with_costs(
    x: &[Vec<f64>],
    y: &[usize],
    costs: Option<&[Vec<f64>]>,
    classes: usize,
    hidden: &[usize],
    trainer: &SelectTrainer,
    seed: u64,
    threads: usize,
) -> Result<MlpSelector> {
    let k = classes;
    if k < 2 {
        return Err(ObksError::InvalidDataset(format!(
            "{k} classes: a selector chooses among at least 2"
        )));
    }
    let d = check_dataset(x, y, k)?;
    let norm = fit_normalizer(x);
    let mut sel = MlpSelector::with_hidden(d, hidden, k).with_norm(Some(norm.clone()));
    match trainer {
        SelectTrainer::Gradient(g) => {
            let mut data = FitSet::new(x, y, k, &norm)?;
            if let Some(c) = costs {
                data = data.with_costs(c)?;
            }
            let fit = SelectorFit::new(g.clone(), &sel, seed);
            let run = Executor::new(fit, seed).run(&data)?;
            run.state.apply_to(&mut sel)?;
        }
        SelectTrainer::Cem(c) => {
            let template = sel.clone();
            if let Some(c) = costs {
                // The same checks as the gradient path's.
                FitSet::new(x, y, k, &norm)?.with_costs(c)?;
            }
            let objective = FnObjective::new(template.num_params(), |p: &[f64], _seed| {
                let mut s = template.clone();
                match (s.set_params_flat(p), costs) {
                    (Err(_), _) => f64::NEG_INFINITY,
                    (Ok(()), None) => accuracy(&s, x, y),
                    (Ok(()), Some(c)) => {
                        let picks = predict(&s, x);
                        -picks.iter().zip(c).map(|(&p, row)| row[p]).sum::<f64>() / x.len() as f64
                    }
                }
            });
            let evaluator = RayonEvaluator::with_threads(thread_count(threads))?;
            let run = Executor::new(Cem::new(c.clone())?, seed)
                .run(&BlackBox::new(&objective, &evaluator))?;
            sel.set_params_flat(run.trainer.solution(&run.state))?;
        }
    }
    if let Some(at) = sel.net().find_non_finite() {
        return Err(ObksError::InvalidDataset(format!(
            "training diverged: {at} is not finite"
        )));
    }
    Ok(sel)
}
