//! The report of a study: `report.md` (the thesis' Tables B.1 and B.2 for
//! this run, under the evaluation protocol), `report.json` (for other
//! tools) and the plots; with several training seeds, the across-seed
//! report.
//!
//! Every choice is made on validation episodes (the best single policy,
//! the headline meta-policy); every number reported is on the test
//! episodes, with paired differences against the best single policy and a
//! Pareto verdict against every single policy ([`super::protocol`]).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use caaps_core::stats::{Difference, bootstrap_ci, iqm, paired};
use caaps_core::{EvalReport, derive_seed};

use super::config::ExperimentConfig;
use super::error::{ExperimentError, Result};
use super::protocol::{
    Candidate, Interval, Pareto, best_single, best_tradeoff, front, pareto_verdict,
};
use super::study::layout::{Layout, REPORT_JSON, REPORT_MD};
use super::study::{CaapsEval, Evaluation, Protocol};

/// Bootstrap resamples of the across-seed intervals.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;
// Seed stream of the across-seed bootstrap (fixed: the report of the same
// evaluations is the same file).
use caaps_core::streams::REPORT_BOOTSTRAP as STREAM_BOOTSTRAP;

fn returns(r: &EvalReport) -> Vec<f64> {
    r.episodes.iter().map(|e| e.task_return).collect()
}

/// A difference as an interval (NaN when it cannot be formed).
fn interval(d: Option<Difference>) -> Interval {
    d.map(Interval::from)
        .unwrap_or(Interval::new(f64::NAN, f64::NAN, f64::NAN))
}

/// What the protocol decides for one training seed, from its evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct Decisions {
    /// The best single policy, chosen on validation episodes.
    pub best: Option<usize>,
    /// Per meta-policy, on validation: paired difference to the best single
    /// policy and Pareto verdict (what the headline is chosen on).
    pub validation: Vec<Candidate>,
    /// The headline meta-policy, chosen on validation.
    pub headline: Option<usize>,
    /// Per meta-policy, on test: the paired difference (meta minus single)
    /// against every single policy.
    pub test_vs: Vec<Vec<Interval>>,
    /// Per meta-policy, on test: the Pareto verdict.
    pub test_pareto: Vec<Pareto>,
    /// The single policies on the front (test means), cheapest first.
    pub front: Vec<usize>,
}

impl Decisions {
    /// Applies the rules to an evaluation.
    pub fn of(e: &Evaluation) -> Self {
        let singles = &e.baselines;
        let best = best_single(
            &singles
                .iter()
                .map(|b| b.validation.task_return.mean)
                .collect::<Vec<_>>(),
        );
        // Meta minus every single policy, on validation or test episodes.
        let vs = |c: &CaapsEval, validation: bool| {
            let m = if validation { &c.validation } else { &c.report };
            singles
                .iter()
                .map(|b| {
                    let s = if validation { &b.validation } else { &b.report };
                    interval(paired(&returns(s), &returns(m)))
                })
                .collect::<Vec<_>>()
        };
        let flops_of = |f: &[Interval], flops: f64| -> Pareto {
            let pts: Vec<(f64, Interval)> = singles
                .iter()
                .zip(f)
                .map(|(b, d)| (b.flops as f64, *d))
                .collect();
            pareto_verdict(flops, &pts)
        };
        let validation: Vec<Candidate> = e
            .caaps
            .iter()
            .map(|c| {
                let d = vs(c, true);
                let flops = c.validation.flops_per_step();
                Candidate {
                    flops,
                    mean: c.validation.task_return.mean,
                    vs_best: best.map_or(Interval::new(f64::NAN, f64::NAN, f64::NAN), |b| d[b]),
                    pareto: flops_of(&d, flops),
                }
            })
            .collect();
        let test_vs: Vec<Vec<Interval>> = e.caaps.iter().map(|c| vs(c, false)).collect();
        let test_pareto = e
            .caaps
            .iter()
            .zip(&test_vs)
            .map(|(c, d)| flops_of(d, c.report.flops_per_step()))
            .collect();
        let front = front(
            &singles
                .iter()
                .map(|b| (b.flops as f64, b.report.task_return.mean))
                .collect::<Vec<_>>(),
        );
        Decisions {
            best,
            headline: best_tradeoff(&validation),
            validation,
            test_vs,
            test_pareto,
            front,
        }
    }

    /// The test-set paired difference of meta-policy `i` against the best
    /// single policy.
    pub fn test_vs_best(&self, i: usize) -> Interval {
        self.best
            .map_or(Interval::new(f64::NAN, f64::NAN, f64::NAN), |b| {
                self.test_vs[i][b]
            })
    }
}

/// A difference in report.json: mean, the half-width of the 95% interval
/// and its ends (a bootstrap interval over seeds need not be symmetric:
/// `ci95` is then half its width).
#[derive(Clone, Serialize)]
struct JsonDiff {
    mean: f64,
    ci95: f64,
    lo: f64,
    hi: f64,
}

impl From<Interval> for JsonDiff {
    fn from(i: Interval) -> Self {
        JsonDiff {
            mean: i.mean,
            ci95: (i.hi - i.lo) / 2.0,
            lo: i.lo,
            hi: i.hi,
        }
    }
}

#[derive(Serialize)]
struct JsonProtocol<'a> {
    validation_seed: u64,
    validation_episodes: usize,
    test_seed: u64,
    test_episodes: usize,
    training_seeds: &'a [u64],
}

#[derive(Serialize)]
struct JsonHeadline {
    w: f64,
    chosen_on: &'static str,
    return_mean: f64,
    return_ci95: f64,
    total_flops: f64,
    flops_fraction_of_best: f64,
    paired_vs_best: JsonDiff,
    pareto: &'static str,
}

#[derive(Serialize)]
struct JsonValidation {
    return_mean: f64,
    return_ci95: f64,
}

#[derive(Serialize)]
struct JsonBaseline<'a> {
    name: &'a str,
    shape: &'a [usize],
    flops: u64,
    cost: f64,
    source: &'a str,
    candidate: bool,
    file: &'a Path,
    validation: JsonValidation,
    return_mean: f64,
    return_std: f64,
    return_ci95: f64,
    ns_per_step: f64,
}

#[derive(Serialize)]
struct JsonCaaps<'a> {
    w: f64,
    trainer: &'a str,
    policy_flops: f64,
    selector_flops: f64,
    total_flops: f64,
    return_mean: f64,
    return_std: f64,
    return_ci95: f64,
    usage: &'a [f64],
    switches_per_step: f64,
    ns_per_step: f64,
    train_seconds: f64,
    selector_file: Option<&'a Path>,
    min_dwell: usize,
    validation: JsonValidation,
    paired_vs_best: JsonDiff,
    pareto: &'static str,
}

#[derive(Serialize)]
struct JsonReport<'a> {
    name: &'a str,
    env: &'a str,
    protocol: JsonProtocol<'a>,
    /// The test episodes per row (kept from before the protocol).
    episodes: usize,
    candidates: &'a [String],
    cost_model: &'a str,
    costs: &'a [f64],
    cost_warnings: &'a [String],
    selector_flops: u64,
    baselines: Vec<JsonBaseline<'a>>,
    caaps: Vec<JsonCaaps<'a>>,
    best_baseline: Option<&'a str>,
    best_tradeoff_w: Option<f64>,
    headline: Option<JsonHeadline>,
    front: Vec<&'a str>,
    similarity: &'a super::similarity::Similarity,
}

fn pct(a: f64, b: f64) -> String {
    if b == 0.0 {
        "-".into()
    } else {
        format!("{:.1}%", 100.0 * a / b)
    }
}

fn json_report<'a>(cfg: &'a ExperimentConfig, e: &'a Evaluation, d: &Decisions) -> JsonReport<'a> {
    let val = |r: &EvalReport| JsonValidation {
        return_mean: r.task_return.mean,
        return_ci95: r.task_return.ci95,
    };
    let best_flops = d.best.map_or(f64::NAN, |b| e.baselines[b].flops as f64);
    JsonReport {
        name: &cfg.name,
        env: &e.env,
        protocol: JsonProtocol::of(&e.protocol, &e.protocol.training_seeds),
        episodes: e.protocol.test_episodes,
        candidates: &e.candidates,
        cost_model: &e.cost_model,
        costs: &e.costs,
        cost_warnings: &e.cost_warnings,
        selector_flops: e.selector_flops,
        baselines: e
            .baselines
            .iter()
            .map(|b| JsonBaseline {
                name: &b.name,
                shape: &b.shape,
                flops: b.flops,
                cost: b.cost,
                source: &b.source,
                candidate: b.candidate,
                file: &b.file,
                validation: val(&b.validation),
                return_mean: b.report.task_return.mean,
                return_std: b.report.task_return.std,
                return_ci95: b.report.task_return.ci95,
                ns_per_step: b.ns_per_step,
            })
            .collect(),
        caaps: e
            .caaps
            .iter()
            .enumerate()
            .map(|(i, c)| JsonCaaps {
                w: c.w,
                trainer: &c.trainer,
                policy_flops: c.report.policy_flops_per_step,
                selector_flops: c.report.selector_flops_per_step,
                total_flops: c.report.flops_per_step(),
                return_mean: c.report.task_return.mean,
                return_std: c.report.task_return.std,
                return_ci95: c.report.task_return.ci95,
                usage: &c.report.usage,
                switches_per_step: c.report.switches_per_step,
                ns_per_step: c.ns_per_step,
                train_seconds: c.train_seconds,
                selector_file: c.selector_file.as_deref(),
                min_dwell: c.min_dwell,
                validation: val(&c.validation),
                paired_vs_best: d.test_vs_best(i).into(),
                pareto: d.test_pareto[i].as_str(),
            })
            .collect(),
        best_baseline: d.best.map(|i| e.baselines[i].name.as_str()),
        best_tradeoff_w: d.headline.map(|i| e.caaps[i].w),
        headline: d.headline.map(|i| {
            let c = &e.caaps[i];
            JsonHeadline {
                w: c.w,
                chosen_on: "validation",
                return_mean: c.report.task_return.mean,
                return_ci95: c.report.task_return.ci95,
                total_flops: c.report.flops_per_step(),
                flops_fraction_of_best: c.report.flops_per_step() / best_flops,
                paired_vs_best: d.test_vs_best(i).into(),
                pareto: d.test_pareto[i].as_str(),
            }
        }),
        front: d
            .front
            .iter()
            .map(|i| e.baselines[*i].name.as_str())
            .collect(),
        similarity: &e.similarity,
    }
}

/// "N validation episodes (seeds a..b)" and the same of the test episodes.
fn episode_ranges(p: &Protocol) -> (String, String) {
    let range = |what: &str, n: usize, from: u64| {
        format!("{n} {what} episodes (seeds {from}..{})", from + n as u64)
    };
    (
        range("validation", p.validation_episodes, p.validation_seed),
        range("test", p.test_episodes, p.test_seed),
    )
}

impl<'a> JsonProtocol<'a> {
    fn of(p: &Protocol, training_seeds: &'a [u64]) -> Self {
        JsonProtocol {
            validation_seed: p.validation_seed,
            validation_episodes: p.validation_episodes,
            test_seed: p.test_seed,
            test_episodes: p.test_episodes,
            training_seeds,
        }
    }
}

/// What a point of the study is called: `budget` for a budget-conditioned
/// selector, else `w`.
fn point_name(cfg: &ExperimentConfig) -> &'static str {
    if cfg.selector.kind() == "budget" {
        "budget"
    } else {
        "w"
    }
}

fn fmt_iv(i: &Interval) -> String {
    format!("{:+.2} [{:+.2}, {:+.2}]", i.mean, i.lo, i.hi)
}

/// Writes `report.md`, `report.json` and the plots into `out`.
pub fn write_report(out: &Path, cfg: &ExperimentConfig, e: &Evaluation) -> Result<()> {
    let d = Decisions::of(e);
    let json = json_report(cfg, e, &d);
    caaps_core::write_atomic(
        &Layout::new(out).report_json(),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )
    .map_err(|e| ExperimentError::from(e).on_file("writing", REPORT_JSON))?;

    let p = &e.protocol;
    let (val, test) = episode_ranges(p);
    let best_b = d.best;
    let pick = d.headline;
    let mut md = String::new();
    writeln!(md, "# CAAPS study `{}` on {}\n", cfg.name, e.env)?;
    writeln!(
        md,
        "**Protocol.** Choices (the best single policy, the headline `w`) are made on {val}; every number below is on {test}, the same episodes for every row, so differences are paired. Training seed {}. Returns are undiscounted task returns with 95% confidence intervals (Student's t); a paired difference is *meta-policy minus single policy* over the same test episodes. FLOPs follow the thesis convention (2 x fan_in x fan_out per weight matrix), averaged over test steps. Selector trainer: `{}`.\n",
        p.training_seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        cfg.trainer.kind()
    )?;

    writeln!(md, "## Cost model: {}\n", e.cost_model)?;
    writeln!(
        md,
        "| candidate | FLOPs | raw cost | p |\n|---|---:|---:|---:|"
    )?;
    for (i, b) in e.baselines.iter().filter(|b| b.candidate).enumerate() {
        writeln!(
            md,
            "| {} | {} | {:.4} | {:.4} |",
            b.name, b.flops, e.raw_costs[i], e.costs[i]
        )?;
    }
    for w in &e.cost_warnings {
        writeln!(md, "\n> **warning:** {w}")?;
    }

    writeln!(md, "\n## Table B.1: single policies\n")?;
    writeln!(
        md,
        "| policy | source | candidate | FLOPs/step | validation return | test return | ± 95% CI | std | on the front | inference ns/step |\n|---|---|---|---:|---:|---:|---:|---:|---|---:|"
    )?;
    for (i, b) in e.baselines.iter().enumerate() {
        let mark = if Some(i) == best_b { " (best)" } else { "" };
        writeln!(
            md,
            "| {}{} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {:.1} |",
            b.name,
            mark,
            b.source,
            if b.candidate { "yes" } else { "no" },
            b.flops,
            b.validation.task_return.mean,
            b.report.task_return.mean,
            b.report.task_return.ci95,
            b.report.task_return.std,
            if d.front.contains(&i) { "yes" } else { "" },
            b.ns_per_step
        )?;
    }
    writeln!(
        md,
        "\n(best): the best single policy, chosen on validation episodes. The front: the single policies that no cheaper one matches in test return."
    )?;

    writeln!(
        md,
        "\n## Table B.2: meta-policies, selector `{}` (selector FLOPs: {} per evaluation)\n",
        cfg.selector.kind(),
        e.selector_flops
    )?;
    let names = e.candidates.join(" / ");
    let wname = point_name(cfg);
    let (bf, bns, bname) = best_b
        .map(|b| {
            (
                e.baselines[b].flops as f64,
                e.baselines[b].ns_per_step,
                e.baselines[b].name.as_str(),
            )
        })
        .unwrap_or((0.0, 0.0, "-"));
    writeln!(
        md,
        "| {wname} | validation return | test return | ± 95% CI | paired vs {bname} [95% CI] | Pareto | total FLOPs/step | % of best's FLOPs | usage ({names}) | switches/step | inference ns/step | % of best's time |\n|---:|---:|---:|---:|---:|---|---:|---:|---|---:|---:|---:|"
    )?;
    for (i, c) in e.caaps.iter().enumerate() {
        let r = &c.report;
        let mark = if Some(i) == pick { " **" } else { "" };
        writeln!(
            md,
            "| {}{mark} | {:.2} | {:.2} | {:.2} | {} | {} | {:.1} | {} | {} | {:.4} | {:.1} | {} |",
            c.w,
            c.validation.task_return.mean,
            r.task_return.mean,
            r.task_return.ci95,
            fmt_iv(&d.test_vs_best(i)),
            d.test_pareto[i].as_str(),
            r.flops_per_step(),
            pct(r.flops_per_step(), bf),
            r.usage
                .iter()
                .map(|u| format!("{:.3}", u))
                .collect::<Vec<_>>()
                .join(" / "),
            r.switches_per_step,
            c.ns_per_step,
            pct(c.ns_per_step, bns),
        )?;
    }
    writeln!(
        md,
        "\nPareto: `above`, better (paired, test) than every single policy; `below`, some single policy that costs no more is better; `on`, neither."
    )?;

    if let (Some(b), Some(i)) = (best_b, pick) {
        let b = &e.baselines[b];
        let c = &e.caaps[i];
        writeln!(md, "\n## Headline (chosen on validation)\n")?;
        writeln!(
            md,
            "{wname} = {} (marked **), chosen on the validation episodes by the rule: the cheapest meta-policy above the front, else the cheapest not worse than the best single policy, else the highest return. On the test episodes: return {:.2} ± {:.2} against {:.2} ± {:.2} for the best single policy {}; paired difference {}; Pareto verdict `{}`; {} of its FLOPs per step (selector included) and {} of its measured inference time per step.",
            c.w,
            c.report.task_return.mean,
            c.report.task_return.ci95,
            b.report.task_return.mean,
            b.report.task_return.ci95,
            b.name,
            fmt_iv(&d.test_vs_best(i)),
            d.test_pareto[i].as_str(),
            pct(c.report.flops_per_step(), b.flops as f64),
            pct(c.ns_per_step, b.ns_per_step)
        )?;
        let metas: Vec<(f64, f64)> = e
            .caaps
            .iter()
            .map(|c| (c.report.flops_per_step(), c.report.task_return.mean))
            .collect();
        match super::protocol::cheapest_within_interval(
            b.report.task_return.mean,
            b.report.task_return.ci95,
            &metas,
        ) {
            Some(k) => writeln!(
                md,
                "\nThe unpaired reading of earlier reports (a test-set reading, not a choice): the cheapest meta-policy whose test return reaches the lower end of the best single policy's 95% interval is {wname} = {} ({:.2}, {} of its FLOPs).",
                e.caaps[k].w,
                e.caaps[k].report.task_return.mean,
                pct(e.caaps[k].report.flops_per_step(), b.flops as f64)
            )?,
            None => writeln!(
                md,
                "\nNo meta-policy's test return reaches the lower end of the best single policy's 95% interval."
            )?,
        }
    }

    writeln!(md, "\n## Candidate similarity\n")?;
    writeln!(
        md,
        "Row i, column j: on the states visited by candidate i (validation episodes), the mean disagreement of j's action with i's (box actions: |a_i - a_j| over the bounds' width; discrete: fraction of differing actions).\n"
    )?;
    let s = &e.similarity;
    writeln!(
        md,
        "| on states of \\ action of | {} |",
        s.names.join(" | ")
    )?;
    writeln!(md, "|---|{}", "---:|".repeat(s.names.len()))?;
    for (i, row) in s.disagreement.iter().enumerate() {
        writeln!(
            md,
            "| {} | {} |",
            s.names[i],
            row.iter()
                .map(|v| format!("{v:.3}"))
                .collect::<Vec<_>>()
                .join(" | ")
        )?;
    }

    super::plots::write_plots(out, e, pick, &d.front)?;
    writeln!(md, "\n## Plots\n")?;
    writeln!(md, "![return vs FLOPs](plots/return_vs_flops.svg)\n")?;
    writeln!(
        md,
        "Test return against FLOPs per step: the single policies with their Pareto front (staircase) and the log-linear fit `return = a + b ln FLOPs`, and the meta-policies (thesis Figures 5.1 and 5.2); the headline is the large marker.\n"
    )?;
    writeln!(md, "![choices](plots/trajectory.svg)\n")?;
    writeln!(
        md,
        "The first test episode of the headline meta-policy w = {}: which candidate acted at each step, over the state trajectory.",
        e.trajectory.w
    )?;
    caaps_core::write_atomic(&Layout::new(out).report_md(), md.as_bytes())
        .map_err(|e| ExperimentError::from(e).on_file("writing", REPORT_MD))?;
    Ok(())
}

/// An across-seed estimate: mean over seeds, percentile-bootstrap 95%
/// interval of that mean, and the interquartile mean (five seeds or more).
#[derive(Serialize)]
struct JsonAcross {
    mean: f64,
    ci95: f64,
    lo: f64,
    hi: f64,
    iqm: Option<f64>,
    per_seed: Vec<f64>,
}

fn across(xs: &[f64], stream_index: u64) -> (Interval, JsonAcross) {
    let mean = xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    let (lo, hi) = bootstrap_ci(
        xs,
        0.95,
        BOOTSTRAP_RESAMPLES,
        derive_seed(0, STREAM_BOOTSTRAP, stream_index),
    );
    (
        Interval::new(mean, lo, hi),
        JsonAcross {
            mean,
            ci95: (hi - lo) / 2.0,
            lo,
            hi,
            iqm: (xs.len() >= 5).then(|| iqm(xs)),
            per_seed: xs.to_vec(),
        },
    )
}

#[derive(Serialize)]
struct JsonAggBaseline<'a> {
    name: &'a str,
    source: &'a str,
    candidate: bool,
    flops: u64,
    validation_return: f64,
    test_return: JsonAcross,
}

#[derive(Serialize)]
struct JsonAggCaaps {
    w: f64,
    total_flops: f64,
    flops_fraction_of_best: f64,
    validation_return: f64,
    validation_paired_vs_best: JsonAcross,
    validation_pareto: &'static str,
    test_return: JsonAcross,
    paired_vs_best: JsonAcross,
    pareto: &'static str,
}

#[derive(Clone, Serialize)]
struct JsonAggHeadline {
    w: f64,
    chosen_on: &'static str,
    test_return: f64,
    total_flops: f64,
    flops_fraction_of_best: f64,
    paired_vs_best: JsonDiff,
    pareto: &'static str,
}

#[derive(Serialize)]
struct JsonAggregate<'a> {
    training_seeds: &'a [u64],
    bootstrap_resamples: usize,
    best_baseline: Option<&'a str>,
    baselines: Vec<JsonAggBaseline<'a>>,
    caaps: Vec<JsonAggCaaps>,
    headline: Option<JsonAggHeadline>,
    front: Vec<&'a str>,
}

#[derive(Serialize)]
struct JsonSeedsReport<'a> {
    name: &'a str,
    env: &'a str,
    protocol: JsonProtocol<'a>,
    candidates: &'a [String],
    seeds: Vec<JsonReport<'a>>,
    aggregate: JsonAggregate<'a>,
    headline: Option<JsonAggHeadline>,
}

/// Writes the across-seed `report.md` and `report.json` into `out` from the
/// evaluations of every training seed (same config but the seed, so the
/// same single policies and `w` in the same order). Choices are made on the
/// across-seed means of validation results; intervals are percentile
/// bootstraps over seeds of the per-seed test means (per-seed paired
/// differences for the comparisons).
pub fn write_seeds_report(out: &Path, cfg: &ExperimentConfig, evals: &[Evaluation]) -> Result<()> {
    let first = evals.first().ok_or(ExperimentError::NoSeedEvaluated)?;
    for e in evals {
        if e.baselines.len() != first.baselines.len() || e.caaps.len() != first.caaps.len() {
            return Err(ExperimentError::SeedsDiffer);
        }
    }
    let n_s = first.baselines.len();
    let seeds: Vec<u64> = evals
        .iter()
        .flat_map(|e| e.protocol.training_seeds.clone())
        .collect();
    let mean = |xs: &[f64]| xs.iter().sum::<f64>() / xs.len().max(1) as f64;
    let col = |f: &dyn Fn(&Evaluation) -> f64| evals.iter().map(f).collect::<Vec<f64>>();
    // Single policies.
    let s_test: Vec<Vec<f64>> = (0..n_s)
        .map(|j| col(&|e| e.baselines[j].report.task_return.mean))
        .collect();
    let s_val: Vec<Vec<f64>> = (0..n_s)
        .map(|j| col(&|e| e.baselines[j].validation.task_return.mean))
        .collect();
    let s_flops: Vec<f64> = first.baselines.iter().map(|b| b.flops as f64).collect();
    let best = best_single(&s_val.iter().map(|v| mean(v)).collect::<Vec<_>>());
    let best_flops = best.map_or(f64::NAN, |b| s_flops[b]);
    let mut k = 0u64;
    let mut next = || {
        k += 1;
        k
    };
    let baselines: Vec<JsonAggBaseline> = first
        .baselines
        .iter()
        .enumerate()
        .map(|(j, b)| JsonAggBaseline {
            name: &b.name,
            source: &b.source,
            candidate: b.candidate,
            flops: b.flops,
            validation_return: mean(&s_val[j]),
            test_return: across(&s_test[j], next()).1,
        })
        .collect();
    // Meta-policies.
    let mut cands = Vec::new();
    let mut caaps = Vec::new();
    let mut test_ivs = Vec::new();
    for (i, c) in first.caaps.iter().enumerate() {
        let m_test = col(&|e| e.caaps[i].report.task_return.mean);
        let m_val = col(&|e| e.caaps[i].validation.task_return.mean);
        let flops = mean(&col(&|e| e.caaps[i].report.flops_per_step()));
        let vflops = mean(&col(&|e| e.caaps[i].validation.flops_per_step()));
        let diffs = |m: &[f64], s: &[f64]| m.iter().zip(s).map(|(a, b)| a - b).collect::<Vec<_>>();
        let vs_test: Vec<(Interval, JsonAcross)> = (0..n_s)
            .map(|j| across(&diffs(&m_test, &s_test[j]), next()))
            .collect();
        let vs_val: Vec<(Interval, JsonAcross)> = (0..n_s)
            .map(|j| across(&diffs(&m_val, &s_val[j]), next()))
            .collect();
        let verdict = |vs: &[(Interval, JsonAcross)], f: f64| {
            let pts: Vec<(f64, Interval)> = s_flops
                .iter()
                .zip(vs)
                .map(|(sf, (iv, _))| (*sf, *iv))
                .collect();
            pareto_verdict(f, &pts)
        };
        let (tp, vp) = (verdict(&vs_test, flops), verdict(&vs_val, vflops));
        let nan = Interval::new(f64::NAN, f64::NAN, f64::NAN);
        cands.push(Candidate {
            flops: vflops,
            mean: mean(&m_val),
            vs_best: best.map_or(nan, |b| vs_val[b].0),
            pareto: vp,
        });
        test_ivs.push(best.map_or(nan, |b| vs_test[b].0));
        let mut vs_test = vs_test;
        let mut vs_val = vs_val;
        let pick = |v: &mut Vec<(Interval, JsonAcross)>| match best {
            Some(b) => v.swap_remove(b).1,
            None => across(&[], 0).1,
        };
        caaps.push(JsonAggCaaps {
            w: c.w,
            total_flops: flops,
            flops_fraction_of_best: flops / best_flops,
            validation_return: mean(&m_val),
            validation_paired_vs_best: pick(&mut vs_val),
            validation_pareto: vp.as_str(),
            test_return: across(&m_test, next()).1,
            paired_vs_best: pick(&mut vs_test),
            pareto: tp.as_str(),
        });
    }
    let headline_i = best_tradeoff(&cands);
    let headline = |i: usize| JsonAggHeadline {
        w: caaps[i].w,
        chosen_on: "validation",
        test_return: caaps[i].test_return.mean,
        total_flops: caaps[i].total_flops,
        flops_fraction_of_best: caaps[i].flops_fraction_of_best,
        paired_vs_best: test_ivs[i].into(),
        pareto: caaps[i].pareto,
    };
    let front_i = front(
        &s_flops
            .iter()
            .zip(&s_test)
            .map(|(f, t)| (*f, mean(t)))
            .collect::<Vec<_>>(),
    );

    // report.md
    let p = &first.protocol;
    let (val, test) = episode_ranges(p);
    let mut md = String::new();
    writeln!(
        md,
        "# CAAPS study `{}` on {}: {} training seeds\n",
        cfg.name,
        first.env,
        seeds.len()
    )?;
    writeln!(
        md,
        "**Protocol.** Training seeds {}; each seed retrains the candidates, the distilled policies and the selectors (folders `seed<k>/`, each with its own report). Choices are made on {val}: per seed in the per-seed reports, on the across-seed means here. Every number is on {test}, the same for every row and seed. Across seeds: the mean of the per-seed test means, a 95% percentile bootstrap interval over seeds ({} resamples) and, with five seeds or more, the interquartile mean; paired differences are *meta-policy minus single policy*, per seed on the same test episodes, then over seeds.\n",
        seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        BOOTSTRAP_RESAMPLES,
    )?;
    let wname = point_name(cfg);
    writeln!(md, "## Single policies\n")?;
    writeln!(
        md,
        "| policy | source | FLOPs/step | validation return | test return | 95% CI over seeds | IQM | per seed | on the front |\n|---|---|---:|---:|---:|---|---:|---|---|"
    )?;
    for (j, b) in baselines.iter().enumerate() {
        let t = &b.test_return;
        writeln!(
            md,
            "| {}{} | {} | {} | {:.2} | {:.2} | [{:.2}, {:.2}] | {} | {} | {} |",
            b.name,
            if Some(j) == best { " (best)" } else { "" },
            b.source,
            b.flops,
            b.validation_return,
            t.mean,
            t.lo,
            t.hi,
            t.iqm.map_or("-".into(), |v| format!("{v:.2}")),
            t.per_seed
                .iter()
                .map(|v| format!("{v:.1}"))
                .collect::<Vec<_>>()
                .join(", "),
            if front_i.contains(&j) { "yes" } else { "" }
        )?;
    }
    let bname = best.map_or("-", |b| first.baselines[b].name.as_str());
    writeln!(md, "\n## Meta-policies\n")?;
    writeln!(
        md,
        "| {wname} | total FLOPs/step | % of best's FLOPs | validation return | test return | 95% CI over seeds | paired vs {bname} | its 95% CI | IQM | Pareto |\n|---:|---:|---:|---:|---:|---|---:|---|---:|---|"
    )?;
    for (i, c) in caaps.iter().enumerate() {
        let (t, d) = (&c.test_return, &c.paired_vs_best);
        writeln!(
            md,
            "| {}{} | {:.1} | {} | {:.2} | {:.2} | [{:.2}, {:.2}] | {:+.2} | [{:+.2}, {:+.2}] | {} | {} |",
            c.w,
            if Some(i) == headline_i { " **" } else { "" },
            c.total_flops,
            pct(c.total_flops, best_flops),
            c.validation_return,
            t.mean,
            t.lo,
            t.hi,
            d.mean,
            d.lo,
            d.hi,
            d.iqm.map_or("-".into(), |v| format!("{v:+.2}")),
            c.pareto
        )?;
    }
    writeln!(md, "\n## Per seed\n")?;
    writeln!(
        md,
        "| seed | best single (validation) | headline {wname} (validation) | test return | paired vs best [95% CI] | Pareto | % of best's FLOPs |\n|---:|---|---:|---:|---|---|---:|"
    )?;
    let per_seed: Vec<JsonReport> = evals
        .iter()
        .map(|e| {
            let d = Decisions::of(e);
            json_report(cfg, e, &d)
        })
        .collect();
    for (e, r) in evals.iter().zip(&per_seed) {
        let h = r.headline.as_ref();
        writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            e.protocol
                .training_seeds
                .first()
                .copied()
                .unwrap_or_default(),
            r.best_baseline.unwrap_or("-"),
            h.map_or("-".into(), |h| h.w.to_string()),
            h.map_or("-".into(), |h| format!(
                "{:.2} ± {:.2}",
                h.return_mean, h.return_ci95
            )),
            h.map_or("-".into(), |h| format!(
                "{:+.2} [{:+.2}, {:+.2}]",
                h.paired_vs_best.mean, h.paired_vs_best.lo, h.paired_vs_best.hi
            )),
            h.map_or("-", |h| h.pareto),
            h.map_or("-".into(), |h| format!(
                "{:.1}%",
                100.0 * h.flops_fraction_of_best
            )),
        )?;
    }
    writeln!(md, "\n## Headline (chosen on validation, across seeds)\n")?;
    match headline_i {
        Some(i) => {
            let c = &caaps[i];
            writeln!(
                md,
                "{wname} = {} (marked **): test return {:.2} (95% CI over seeds [{:.2}, {:.2}]) against {:.2} for the best single policy {bname}; paired difference {:+.2} [{:+.2}, {:+.2}]; Pareto verdict `{}`; {} of the best single policy's FLOPs per step.",
                c.w,
                c.test_return.mean,
                c.test_return.lo,
                c.test_return.hi,
                best.map_or(f64::NAN, |b| mean(&s_test[b])),
                c.paired_vs_best.mean,
                c.paired_vs_best.lo,
                c.paired_vs_best.hi,
                c.pareto,
                pct(c.total_flops, best_flops),
            )?;
        }
        None => writeln!(md, "No meta-policy.")?,
    }
    caaps_core::write_atomic(&Layout::new(out).report_md(), md.as_bytes())
        .map_err(|e| ExperimentError::from(e).on_file("writing", REPORT_MD))?;

    let h_agg = headline_i.map(headline);
    let json = JsonSeedsReport {
        name: &cfg.name,
        env: &first.env,
        protocol: JsonProtocol::of(p, &seeds),
        candidates: &first.candidates,
        seeds: per_seed,
        headline: h_agg.clone(),
        aggregate: JsonAggregate {
            training_seeds: &seeds,
            bootstrap_resamples: BOOTSTRAP_RESAMPLES,
            best_baseline: best.map(|b| first.baselines[b].name.as_str()),
            headline: h_agg,
            baselines,
            caaps,
            front: front_i
                .iter()
                .map(|j| first.baselines[*j].name.as_str())
                .collect(),
        },
    };
    caaps_core::write_atomic(
        &Layout::new(out).report_json(),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )
    .map_err(|e| ExperimentError::from(e).on_file("writing", REPORT_JSON))?;
    Ok(())
}
