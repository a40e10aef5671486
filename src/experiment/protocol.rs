//! The decision rules of a study, on plain numbers: which single policy is
//! the best, where a meta-policy stands against the Pareto front of the
//! single policies, and which meta-policy is the headline.
//!
//! The same rules serve one training seed (intervals from the paired
//! differences over test episodes) and several (intervals from a bootstrap
//! over seeds): they only see an [`Interval`] per comparison.
//!
//! ```
//! use caaps::experiment::protocol::{Interval, Pareto, pareto_verdict};
//! // A meta-policy at 600 FLOPs against two single policies: a cheaper one
//! // (512 FLOPs) that is clearly better, and a dearer one it beats.
//! let vs = [(512.0, Interval::new(-2.0, -3.0, -1.0)), (9000.0, Interval::new(1.0, 0.5, 1.5))];
//! assert_eq!(pareto_verdict(600.0, &vs), Pareto::Below);
//! ```

use serde::{Deserialize, Serialize};

use caaps_core::stats::Difference;

/// A mean with the ends of its 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The estimate.
    pub mean: f64,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Interval {
    /// An interval from its mean and ends.
    pub fn new(mean: f64, lo: f64, hi: f64) -> Self {
        Interval { mean, lo, hi }
    }

    /// +1 if the interval lies above zero, -1 if below, 0 if it holds zero
    /// (or is not a number).
    pub fn sign(&self) -> i8 {
        if self.lo > 0.0 {
            1
        } else if self.hi < 0.0 {
            -1
        } else {
            0
        }
    }
}

impl From<Difference> for Interval {
    fn from(d: Difference) -> Self {
        Interval::new(d.mean, d.lo(), d.hi())
    }
}

/// Where a meta-policy stands against the front of single policies in
/// (FLOPs per step, return).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pareto {
    /// Better than every single policy (its paired difference lies above
    /// zero against each): in particular against every one that costs at
    /// least as much, and no cheaper one is as good.
    Above,
    /// Neither above nor dominated: tied with a single policy of its cost
    /// or less, or better than the cheaper ones and worse than a dearer one.
    On,
    /// Dominated: some single policy that costs no more is better (its
    /// paired difference lies below zero against it).
    Below,
}

impl Pareto {
    /// The name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Pareto::Above => "above",
            Pareto::On => "on",
            Pareto::Below => "below",
        }
    }
}

/// The verdict of a meta-policy of `flops` FLOPs per step, given for each
/// single policy its FLOPs and the interval of the difference *meta minus
/// single* (paired). Without single policies: [`Pareto::On`].
pub fn pareto_verdict(flops: f64, vs: &[(f64, Interval)]) -> Pareto {
    if vs.is_empty() {
        return Pareto::On;
    }
    if vs.iter().any(|(f, d)| *f <= flops && d.sign() < 0) {
        Pareto::Below
    } else if vs.iter().all(|(_, d)| d.sign() > 0) {
        Pareto::Above
    } else {
        Pareto::On
    }
}

/// The single policies on the front: sorted by FLOPs, each one that no
/// cheaper-or-equal one matches in mean return. `points` are (FLOPs,
/// mean return); returns indices into it, cheapest first.
pub fn front(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    // Cheapest first; at equal cost the better one first.
    order.sort_by(|a, b| {
        points[*a]
            .0
            .total_cmp(&points[*b].0)
            .then(points[*b].1.total_cmp(&points[*a].1))
    });
    let mut best = f64::NEG_INFINITY;
    order
        .into_iter()
        .filter(|i| {
            let keep = points[*i].1 > best;
            best = best.max(points[*i].1);
            keep
        })
        .collect()
}

/// Index of the best single policy: the highest mean return (the first on
/// ties). Callers pass validation means: it is a choice.
pub fn best_single(means: &[f64]) -> Option<usize> {
    (0..means.len()).fold(None, |b, i| match b {
        Some(j) if means[j] >= means[i] => Some(j),
        _ => Some(i),
    })
}

/// What the headline rule knows of one meta-policy, measured on validation
/// episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Total FLOPs per step (selector included).
    pub flops: f64,
    /// Mean return.
    pub mean: f64,
    /// Difference to the best single policy (paired).
    pub vs_best: Interval,
    /// Its Pareto verdict.
    pub pareto: Pareto,
}

/// The headline meta-policy (the best trade-off), chosen on validation
/// results: the cheapest of those `above` the front; else the cheapest of
/// those not worse than the best single policy (interval of the difference
/// reaching zero or above); else the one with the highest mean return.
/// Ties in FLOPs go to the higher return, then the first.
pub fn best_tradeoff(c: &[Candidate]) -> Option<usize> {
    let cheapest = |keep: &dyn Fn(&Candidate) -> bool| {
        (0..c.len()).filter(|i| keep(&c[*i])).min_by(|a, b| {
            c[*a]
                .flops
                .total_cmp(&c[*b].flops)
                .then(c[*b].mean.total_cmp(&c[*a].mean))
        })
    };
    cheapest(&|x| x.pareto == Pareto::Above)
        .or_else(|| cheapest(&|x| x.vs_best.hi >= 0.0))
        .or_else(|| best_single(&c.iter().map(|x| x.mean).collect::<Vec<_>>()))
}

/// The interval rule, the thesis-style reading kept beside the paired one:
/// the cheapest meta-policy whose mean return reaches the lower end of the
/// best single policy's 95% interval (`best_mean - best_ci95`). `metas`
/// are (FLOPs, mean return).
pub fn cheapest_within_interval(
    best_mean: f64,
    best_ci95: f64,
    metas: &[(f64, f64)],
) -> Option<usize> {
    let lo = best_mean - best_ci95;
    (0..metas.len())
        .filter(|i| metas[*i].1 >= lo)
        .min_by(|a, b| metas[*a].0.total_cmp(&metas[*b].0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iv(mean: f64, half: f64) -> Interval {
        Interval::new(mean, mean - half, mean + half)
    }

    #[test]
    fn verdicts_on_known_inputs() {
        // Better than every single policy: above.
        let vs = [
            (10.0, iv(3.0, 1.0)),
            (500.0, iv(2.0, 1.0)),
            (9000.0, iv(0.5, 0.2)),
        ];
        assert_eq!(pareto_verdict(600.0, &vs), Pareto::Above);
        // Better than the best (dearest) single policy but dominated by a
        // cheaper one: below.
        let vs = [(512.0, iv(-1.0, 0.5)), (9000.0, iv(2.0, 0.5))];
        assert_eq!(pareto_verdict(600.0, &vs), Pareto::Below);
        // A dearer single policy that is better does not dominate: on.
        let vs = [(512.0, iv(1.0, 0.5)), (9000.0, iv(-2.0, 0.5))];
        assert_eq!(pareto_verdict(600.0, &vs), Pareto::On);
        // Ties: an interval holding zero is neither better nor worse.
        let vs = [(512.0, iv(0.1, 0.5)), (9000.0, iv(2.0, 0.5))];
        assert_eq!(pareto_verdict(600.0, &vs), Pareto::On);
        // A single policy of exactly the same cost that is better dominates.
        assert_eq!(
            pareto_verdict(600.0, &[(600.0, iv(-1.0, 0.1))]),
            Pareto::Below
        );
        // An interval touching zero is a tie.
        assert_eq!(
            pareto_verdict(600.0, &[(100.0, Interval::new(1.0, 0.0, 2.0))]),
            Pareto::On
        );
        assert_eq!(pareto_verdict(1.0, &[]), Pareto::On);
        // NaN intervals are ties, never verdicts.
        assert_eq!(
            pareto_verdict(1.0, &[(0.0, iv(f64::NAN, f64::NAN))]),
            Pareto::On
        );
    }

    #[test]
    fn the_front_keeps_what_no_cheaper_policy_matches() {
        // (FLOPs, return): [] -500, [64] -139.4 (distilled), [64,64] -145,
        // [64,64,64] -140: only [] and [64] are on the front.
        let p = [
            (6.0, -500.0),
            (512.0, -139.4),
            (8704.0, -145.0),
            (17000.0, -140.0),
        ];
        assert_eq!(front(&p), vec![0, 1]);
        // Equal cost: the better one; equal return at higher cost: off.
        let p = [(10.0, 1.0), (10.0, 2.0), (20.0, 2.0), (30.0, 3.0)];
        assert_eq!(front(&p), vec![1, 3]);
        assert!(front(&[]).is_empty());
    }

    #[test]
    fn best_single_takes_the_first_of_ties() {
        assert_eq!(best_single(&[1.0, 3.0, 3.0, 2.0]), Some(1));
        assert_eq!(best_single(&[]), None);
    }

    #[test]
    fn the_headline_rule() {
        let c = |flops, mean, vs_best, pareto| Candidate {
            flops,
            mean,
            vs_best,
            pareto,
        };
        // The cheapest above the front wins over a cheaper tie.
        let cs = [
            c(100.0, -150.0, iv(-0.5, 1.0), Pareto::On),
            c(300.0, -140.0, iv(1.0, 0.5), Pareto::Above),
            c(200.0, -141.0, iv(0.8, 0.5), Pareto::Above),
        ];
        assert_eq!(best_tradeoff(&cs), Some(2));
        // None above: the cheapest not worse than the best single policy.
        let cs = [
            c(100.0, -160.0, iv(-5.0, 1.0), Pareto::Below),
            c(300.0, -141.0, iv(-0.2, 0.5), Pareto::On),
            c(200.0, -142.0, iv(-0.4, 0.5), Pareto::On),
        ];
        assert_eq!(best_tradeoff(&cs), Some(2));
        // All worse: the highest return.
        let cs = [
            c(100.0, -160.0, iv(-5.0, 1.0), Pareto::Below),
            c(300.0, -150.0, iv(-3.0, 0.5), Pareto::Below),
        ];
        assert_eq!(best_tradeoff(&cs), Some(1));
        // Equal FLOPs: the higher return.
        let cs = [
            c(100.0, -150.0, iv(0.0, 1.0), Pareto::On),
            c(100.0, -149.0, iv(0.0, 1.0), Pareto::On),
        ];
        assert_eq!(best_tradeoff(&cs), Some(1));
        assert_eq!(best_tradeoff(&[]), None);
    }

    #[test]
    fn the_interval_rule() {
        // Best single: -140 +- 2, so -142 is the bar.
        let metas = [(500.0, -143.0), (900.0, -141.0), (700.0, -142.0)];
        assert_eq!(cheapest_within_interval(-140.0, 2.0, &metas), Some(2));
        assert_eq!(cheapest_within_interval(-140.0, 0.5, &metas), None);
    }
}
