//! Statistics of evaluation results: the Student-t summary of one set of
//! episodes ([`Summary`]), paired differences of two agents on the same
//! episodes ([`paired`]), and across-seed aggregates ([`bootstrap_ci`],
//! [`iqm`]) in the manner of Agarwal et al., "Deep Reinforcement Learning at
//! the Edge of the Statistical Precipice" (NeurIPS 2021) and its `rliable`
//! library: a percentile bootstrap of the mean over training runs, and the
//! interquartile mean where there are enough runs for it to differ from the
//! mean.
//!
//! ```
//! use caaps_core::stats::{paired, bootstrap_ci, iqm};
//! // Two agents on the same four episodes: the second is better by 1 on each.
//! let d = paired(&[1.0, 5.0, -2.0, 0.0], &[2.0, 6.0, -1.0, 1.0]).unwrap();
//! assert_eq!((d.mean, d.ci95), (1.0, 0.0));
//! let (lo, hi) = bootstrap_ci(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.95, 2000, 7);
//! assert!(lo < 3.0 && 3.0 < hi && lo >= 1.0 && hi <= 5.0);
//! assert_eq!(iqm(&[0.0, 1.0, 2.0, 3.0, 100.0, -100.0, 1.5, 2.5]), 1.75);
//! ```

use rand::RngExt;
use serde::{Deserialize, Serialize};

pub use crate::math::{Summary, t975};
use crate::rng::rng;

/// The mean and 95% interval of a difference.
///
/// # Examples
///
/// ```
/// use caaps_core::stats::Difference;
/// let d = Difference { mean: 0.5, ci95: 0.2 };
/// assert_eq!((d.lo(), d.hi()), (0.3, 0.7));
/// assert_eq!(d.sign(), 1); // clearly above zero
/// assert_eq!(Difference { mean: 0.1, ci95: 0.2 }.sign(), 0); // holds zero
/// assert_eq!(Difference { mean: -0.5, ci95: 0.2 }.sign(), -1);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    /// Mean difference.
    pub mean: f64,
    /// Half-width of its 95% interval (Student's t over the pairs).
    pub ci95: f64,
}

impl Difference {
    /// Lower end of the interval.
    pub fn lo(&self) -> f64 {
        self.mean - self.ci95
    }

    /// Upper end of the interval.
    pub fn hi(&self) -> f64 {
        self.mean + self.ci95
    }

    /// +1 if the interval lies above zero, -1 if below, 0 if it holds zero.
    pub fn sign(&self) -> i8 {
        if self.lo() > 0.0 {
            1
        } else if self.hi() < 0.0 {
            -1
        } else {
            0
        }
    }
}

/// The paired difference `b - a` of two agents' results on the same
/// episodes (same seeds, same order): mean and Student-t 95% interval of the
/// per-episode differences. `None` if the lengths differ or are below 2.
///
/// Pairing removes the episode-to-episode variation both agents share (the
/// initial state), so two agents whose intervals overlap can still differ
/// clearly.
///
/// # Examples
///
/// ```
/// use caaps_core::Summary;
/// use caaps_core::stats::paired;
/// // Episodes differ a lot; the second agent is better by about 0.5 on each.
/// let a = [10.0, -50.0, 30.0, 0.0, 22.0];
/// let b = [10.6, -49.6, 30.5, 0.4, 22.6];
/// let d = paired(&a, &b).unwrap();
/// assert!((d.mean - 0.5).abs() < 1e-12 && d.sign() == 1);
/// assert!(Summary::of(&a).ci95 > 10.0); // unpaired intervals would overlap
/// assert!(paired(&a, &b[..4]).is_none());
/// ```
pub fn paired(a: &[f64], b: &[f64]) -> Option<Difference> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
    let s = Summary::of(&d);
    Some(Difference {
        mean: s.mean,
        ci95: s.ci95,
    })
}

/// Percentile bootstrap interval of the mean of `xs` at `level` (e.g.
/// 0.95): `resamples` resamples with replacement drawn from a generator
/// seeded with `seed`, so the interval is reproducible. An empty input
/// gives `(NaN, NaN)`; a single value gives it as both ends.
///
/// # Examples
///
/// ```
/// use caaps_core::stats::bootstrap_ci;
/// let seeds = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]; // one mean per training seed
/// let (lo, hi) = bootstrap_ci(&seeds, 0.95, 5000, 1);
/// assert!(lo < 3.875 && 3.875 < hi); // brackets the mean
/// assert_eq!((lo, hi), bootstrap_ci(&seeds, 0.95, 5000, 1)); // reproducible
/// let (lo50, hi50) = bootstrap_ci(&seeds, 0.5, 5000, 1);
/// assert!(lo < lo50 && hi50 < hi); // a lower level, a narrower interval
/// assert_eq!(bootstrap_ci(&[2.0], 0.95, 100, 0), (2.0, 2.0));
/// ```
pub fn bootstrap_ci(xs: &[f64], level: f64, resamples: usize, seed: u64) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mut r = rng(seed);
    let mut means: Vec<f64> = (0..resamples.max(1))
        .map(|_| (0..n).map(|_| xs[r.random_range(0..n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let alpha = (1.0 - level.clamp(0.0, 1.0)) / 2.0;
    (quantile(&means, alpha), quantile(&means, 1.0 - alpha))
}

/// The `q` quantile of sorted values, linear between order statistics
/// (numpy's default). NaN for an empty input; `q` is clamped to `[0, 1]`.
///
/// # Examples
///
/// ```
/// use caaps_core::stats::quantile;
/// let v = [0.0, 10.0, 20.0];
/// assert_eq!(quantile(&v, 0.5), 10.0);
/// assert_eq!(quantile(&v, 0.25), 5.0); // between the first two
/// assert_eq!(quantile(&v, 2.0), 20.0);
/// assert!(quantile(&[], 0.5).is_nan());
/// ```
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The mean of `xs`, summed in order; NaN for an empty input (a table
/// shows it as `-`).
///
/// # Examples
///
/// ```
/// use caaps_core::stats::mean;
/// assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
/// assert!(mean(&[]).is_nan());
/// ```
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// The upper median: the value at index `n / 2` of the sorted values (an
/// observed value, never an interpolation; for an even count the upper of
/// the two middle ones). Sorts `xs` in place; NaN for an empty input. The
/// rover study reports query times with it.
///
/// # Examples
///
/// ```
/// use caaps_core::stats::upper_median;
/// assert_eq!(upper_median(&mut [3.0, 1.0, 2.0]), 2.0);
/// assert_eq!(upper_median(&mut [4.0, 1.0, 3.0, 2.0]), 3.0);
/// assert!(upper_median(&mut []).is_nan());
/// ```
pub fn upper_median(xs: &mut [f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Interquartile mean: the mean of the middle 50% of the values, with the
/// values at the 25% and 75% boundaries weighted by the part of them
/// inside (`scipy.stats.trim_mean(x, 0.25)` for `n` a multiple of 4, the
/// exact fractional version otherwise). NaN for an empty input.
///
/// # Examples
///
/// ```
/// use caaps_core::stats::iqm;
/// assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0]), 2.5); // the mean of 2 and 3
/// // Outliers do not move it.
/// assert_eq!(iqm(&[-1e9, 2.0, 3.0, 1e9]), 2.5);
/// // n = 5 keeps [1.25, 3.75): 3/4 of the 2nd value, the 3rd, 3/4 of the 4th.
/// assert_eq!(iqm(&[10.0, 1.0, 2.0, 3.0, -10.0]), (0.75 * 1.0 + 2.0 + 0.75 * 3.0) / 2.5);
/// assert!(iqm(&[]).is_nan());
/// ```
pub fn iqm(xs: &[f64]) -> f64 {
    let n = xs.len();
    if n == 0 {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    // Each value covers [i, i+1) of [0, n); keep [n/4, 3n/4).
    let (a, b) = (n as f64 / 4.0, 3.0 * n as f64 / 4.0);
    let mut sum = 0.0;
    for (i, x) in v.iter().enumerate() {
        let (lo, hi) = (i as f64, i as f64 + 1.0);
        let w = (hi.min(b) - lo.max(a)).max(0.0);
        sum += w * x;
    }
    sum / (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_difference_removes_the_shared_variation() {
        // Episodes differ a lot, the second agent is better by 0.5 +- 0.1.
        let a = [10.0, -50.0, 30.0, 0.0, 22.0];
        let b = [10.6, -49.6, 30.5, 0.4, 22.6];
        let d = paired(&a, &b).unwrap();
        assert!((d.mean - 0.5).abs() < 1e-12);
        assert_eq!(d.sign(), 1);
        // Unpaired intervals overlap completely.
        assert!(Summary::of(&a).ci95 > 10.0);
        assert!(paired(&a, &b[..4]).is_none());
        assert!(paired(&a[..1], &b[..1]).is_none());
        let tie = paired(&[1.0, 2.0, 3.0], &[1.5, 1.5, 3.0]).unwrap();
        assert_eq!(tie.sign(), 0);
        assert_eq!(paired(&b, &a).unwrap().sign(), -1);
    }

    #[test]
    fn bootstrap_is_reproducible_and_brackets_the_mean() {
        let xs = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0];
        let a = bootstrap_ci(&xs, 0.95, 5000, 1);
        assert_eq!(a, bootstrap_ci(&xs, 0.95, 5000, 1));
        let m = xs.iter().sum::<f64>() / 8.0;
        assert!(a.0 < m && m < a.1, "{a:?}");
        // A wider level gives a wider interval.
        let b = bootstrap_ci(&xs, 0.5, 5000, 1);
        assert!(b.0 > a.0 && b.1 < a.1);
        assert_eq!(bootstrap_ci(&[2.0], 0.95, 100, 0), (2.0, 2.0));
        assert!(bootstrap_ci(&[], 0.95, 100, 0).0.is_nan());
    }

    #[test]
    fn iqm_and_quantile_known_answers() {
        assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        // n = 5: keep [1.25, 3.75): 0.75 of the 2nd, the 3rd, 0.75 of the 4th.
        let v = iqm(&[10.0, 1.0, 2.0, 3.0, -10.0]);
        assert!((v - (0.75 * 1.0 + 2.0 + 0.75 * 3.0) / 2.5).abs() < 1e-12);
        assert!(iqm(&[]).is_nan());
        assert_eq!(quantile(&[0.0, 10.0], 0.25), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, 3.0], 1.0), 3.0);
    }
}
