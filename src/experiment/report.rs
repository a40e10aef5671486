//! The report of a study: `report.md` (the thesis' Tables B.1 and B.2 for
//! this run), `report.json` (for other tools) and the plots.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;

use super::config::ExperimentConfig;
use super::pipeline::{BaselineEval, CaapsEval, Evaluation};

/// Tolerance of "as good as the best single policy": 2% of its |return|.
pub const RETURN_TOLERANCE: f64 = 0.02;

/// Index of the best single policy (highest mean return).
pub fn best_baseline(baselines: &[BaselineEval]) -> Option<usize> {
    (0..baselines.len()).max_by(|a, b| {
        baselines[*a]
            .report
            .task_return
            .mean
            .total_cmp(&baselines[*b].report.task_return.mean)
    })
}

/// The meta-policy with the best trade-off: among those whose return is
/// within [`RETURN_TOLERANCE`] of the best single policy's (or above), the
/// one with the fewest FLOPs per step; if none is, the one with the highest
/// return.
pub fn best_tradeoff(baselines: &[BaselineEval], caaps: &[CaapsEval]) -> Option<usize> {
    let b = &baselines[best_baseline(baselines)?];
    let best = b.report.task_return.mean;
    let ok: Vec<usize> = (0..caaps.len())
        .filter(|i| caaps[*i].report.task_return.mean >= best - RETURN_TOLERANCE * best.abs())
        .collect();
    if ok.is_empty() {
        (0..caaps.len()).max_by(|x, y| {
            caaps[*x]
                .report
                .task_return
                .mean
                .total_cmp(&caaps[*y].report.task_return.mean)
        })
    } else {
        ok.into_iter().min_by(|x, y| {
            caaps[*x]
                .report
                .flops_per_step()
                .total_cmp(&caaps[*y].report.flops_per_step())
        })
    }
}

#[derive(Serialize)]
struct JsonBaseline<'a> {
    name: &'a str,
    shape: &'a [usize],
    flops: u64,
    cost: f64,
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
}

#[derive(Serialize)]
struct JsonReport<'a> {
    name: &'a str,
    env: &'a str,
    episodes: usize,
    cost_model: &'a str,
    costs: &'a [f64],
    cost_warnings: &'a [String],
    selector_flops: u64,
    baselines: Vec<JsonBaseline<'a>>,
    caaps: Vec<JsonCaaps<'a>>,
    best_baseline: Option<&'a str>,
    best_tradeoff_w: Option<f64>,
    similarity: &'a super::similarity::Similarity,
}

fn pct(a: f64, b: f64) -> String {
    if b == 0.0 {
        "-".into()
    } else {
        format!("{:.1}%", 100.0 * a / b)
    }
}

/// Writes `report.md`, `report.json` and the plots into `out`.
pub fn write_report(out: &Path, cfg: &ExperimentConfig, e: &Evaluation) -> Result<()> {
    let best_b = best_baseline(&e.baselines);
    let pick = best_tradeoff(&e.baselines, &e.caaps);
    let largest = (0..e.baselines.len()).max_by_key(|i| e.baselines[*i].flops);

    let json = JsonReport {
        name: &cfg.name,
        env: &e.env,
        episodes: cfg.evaluation.episodes,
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
                return_mean: b.report.task_return.mean,
                return_std: b.report.task_return.std,
                return_ci95: b.report.task_return.ci95,
                ns_per_step: b.ns_per_step,
            })
            .collect(),
        caaps: e
            .caaps
            .iter()
            .map(|c| JsonCaaps {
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
            })
            .collect(),
        best_baseline: best_b.map(|i| e.baselines[i].name.as_str()),
        best_tradeoff_w: pick.map(|i| e.caaps[i].w),
        similarity: &e.similarity,
    };
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&json)?,
    )
    .context("writing report.json")?;

    let mut md = String::new();
    writeln!(md, "# CAAPS study `{}` on {}\n", cfg.name, e.env)?;
    writeln!(
        md,
        "{} evaluation episodes per row, on the same seeds; returns are undiscounted task returns with 95% confidence intervals (Student's t). FLOPs follow the thesis convention (2 x fan_in x fan_out per weight matrix), averaged over evaluation steps. Selector trainer: `{}`.\n",
        cfg.evaluation.episodes,
        cfg.trainer.kind()
    )?;

    writeln!(md, "## Cost model: {}\n", e.cost_model)?;
    writeln!(
        md,
        "| candidate | FLOPs | raw cost | p |\n|---|---:|---:|---:|"
    )?;
    for (i, b) in e.baselines.iter().enumerate() {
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
        "| policy | FLOPs/step | return | ± 95% CI | std | inference ns/step |\n|---|---:|---:|---:|---:|---:|"
    )?;
    for (i, b) in e.baselines.iter().enumerate() {
        let mark = if Some(i) == best_b { " (best)" } else { "" };
        writeln!(
            md,
            "| {}{} | {} | {:.2} | {:.2} | {:.2} | {:.1} |",
            b.name,
            mark,
            b.flops,
            b.report.task_return.mean,
            b.report.task_return.ci95,
            b.report.task_return.std,
            b.ns_per_step
        )?;
    }

    writeln!(
        md,
        "\n## Table B.2: meta-policies, selector `{}` (selector FLOPs: {} per evaluation)\n",
        cfg.selector.kind(),
        e.selector_flops
    )?;
    let names = e.candidates.join(" / ");
    let wname = if cfg.selector.kind() == "budget" {
        "budget"
    } else {
        "w"
    };
    writeln!(
        md,
        "| {wname} | return | ± 95% CI | policy FLOPs/step | selector FLOPs/step | total | % of best's FLOPs | usage ({names}) | switches/step | inference ns/step | % of best's time |\n|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|"
    )?;
    for (i, c) in e.caaps.iter().enumerate() {
        let r = &c.report;
        let (bf, bns) = best_b
            .map(|b| (e.baselines[b].flops as f64, e.baselines[b].ns_per_step))
            .unwrap_or((0.0, 0.0));
        let mark = if Some(i) == pick { " **" } else { "" };
        writeln!(
            md,
            "| {}{mark} | {:.2} | {:.2} | {:.1} | {:.1} | {:.1} | {} | {} | {:.4} | {:.1} | {} |",
            c.w,
            r.task_return.mean,
            r.task_return.ci95,
            r.policy_flops_per_step,
            r.selector_flops_per_step,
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

    if let (Some(b), Some(p)) = (best_b, pick) {
        let b = &e.baselines[b];
        let c = &e.caaps[p];
        let br = b.report.task_return.mean;
        let cr = c.report.task_return.mean;
        let within = cr >= br - RETURN_TOLERANCE * br.abs();
        writeln!(md, "\n## Best trade-off\n")?;
        writeln!(
            md,
            "{wname} = {} (marked **): return {:.2} against {:.2} for the best single policy {} ({}), at {} of its FLOPs per step (selector included) and {} of its measured inference time per step.",
            c.w,
            cr,
            br,
            b.name,
            if within {
                "within 2% or above"
            } else {
                "more than 2% below"
            },
            pct(c.report.flops_per_step(), b.flops as f64),
            pct(c.ns_per_step, b.ns_per_step)
        )?;
        if let Some(l) = largest {
            let l = &e.baselines[l];
            writeln!(
                md,
                "Against the largest policy {}: {} of its FLOPs, {} of its inference time ({:.1} ns vs {:.1} ns per step).",
                l.name,
                pct(c.report.flops_per_step(), l.flops as f64),
                pct(c.ns_per_step, l.ns_per_step),
                c.ns_per_step,
                l.ns_per_step
            )?;
        }
        // The statistical reading of "as good as the best single policy":
        // mean return at least the lower end of its 95% interval.
        let lo = br - b.report.task_return.ci95;
        let cheapest = (0..e.caaps.len())
            .filter(|i| e.caaps[*i].report.task_return.mean >= lo)
            .min_by(|x, y| {
                e.caaps[*x]
                    .report
                    .flops_per_step()
                    .total_cmp(&e.caaps[*y].report.flops_per_step())
            });
        match cheapest {
            Some(i) => {
                let c = &e.caaps[i];
                writeln!(
                    md,
                    "Within the best single policy's 95% interval (return at least {:.2}): cheapest at {wname} = {}, return {:.2} ± {:.2} at {} of its FLOPs per step.",
                    lo,
                    c.w,
                    c.report.task_return.mean,
                    c.report.task_return.ci95,
                    pct(c.report.flops_per_step(), b.flops as f64)
                )?;
            }
            None => writeln!(
                md,
                "No meta-policy reaches the best single policy's 95% interval (return at least {lo:.2})."
            )?,
        }
    }

    writeln!(md, "\n## Candidate similarity\n")?;
    writeln!(
        md,
        "Row i, column j: on the states visited by candidate i, the mean disagreement of j's action with i's (box actions: |a_i - a_j| over the bounds' width; discrete: fraction of differing actions).\n"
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

    super::plots::write_plots(out, e, pick)?;
    writeln!(md, "\n## Plots\n")?;
    writeln!(md, "![return vs FLOPs](plots/return_vs_flops.svg)\n")?;
    writeln!(
        md,
        "Return against FLOPs per step: the single policies with the log-linear fit `return = a + b ln FLOPs` (above the line: better than the single-policy trade-off), and the meta-policies (thesis Figures 5.1 and 5.2).\n"
    )?;
    writeln!(md, "![choices](plots/trajectory.svg)\n")?;
    writeln!(
        md,
        "One evaluation episode of the meta-policy w = {}: which candidate acted at each step, over the state trajectory.",
        e.trajectory.w
    )?;
    std::fs::write(out.join("report.md"), md).context("writing report.md")?;
    Ok(())
}
