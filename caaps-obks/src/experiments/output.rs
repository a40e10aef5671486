//! The experiments' written outputs: the markdown tables and JSON results
//! of each ([`write_placement`], [`write_traverse`], [`write_select`], the
//! last also the selector's model file), and the hand-off of each result to
//! its figure in `plot.rs` (`plots` feature).

use std::path::{Path, PathBuf};

use super::{PlacementResult, SelectPolicy, SelectResults, TraverseResult};
use crate::ace::ACE_TERMS;
use crate::config::CheckerKind;
use crate::config::{CostModelKind, CostModels, SelectObjective, SelectTrainer, TimeBasis};
use crate::error::Result;

/// Write `placement.md`, `placement.json` and (with the `plots` feature)
/// `fig4_1.svg`, `fig4_1.png` into `dir`; returns the paths.
pub fn write_placement(result: &PlacementResult, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let flight = result.config.costs.model(CostModelKind::Flight);
    let mut md = format!(
        "# Random placement (Fig. 4.1)\n\n\
         Query cost under the flight model (the rover's computer, `costs.flight`): \
         OBKS {:.2} ms (the thesis' Jetson TX2), ACE {:.2} ms on its square boxes and {:.2} ms more \
         when the oriented boxes bound a pose again (OBKS times this project's measured ratios).\n\n\
         | CFA % | checker | poses | fraction safe | median query (us, measured) | mean query (us, measured) | query (ms, flight) | ACE false-rejection | ACE unsound |\n|---|---|---|---|---|---|---|---|---|\n",
        1e-3 * flight.obks_check_us,
        1e-3 * flight.ace_check_us,
        1e-3 * flight.ace_scan_us,
    );
    for r in &result.rows {
        md += &format!(
            "| {:.0} | {} | {} | {:.3} | {} | {} | {:.2} | {} | {} |\n",
            r.cfa * 100.0,
            r.checker.name(),
            r.poses,
            r.fraction_safe,
            fmt(r.median_query_us, 2),
            fmt(r.mean_query_us, 2),
            r.flight_query_ms,
            r.false_rejection_rate
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "-".into()),
            r.unsound
                .map(|v| v.to_string())
                .unwrap_or_else(|| "-".into()),
        );
    }
    let (poses, unsound, unsettled) = result
        .rows
        .iter()
        .filter_map(|r| r.unsound.map(|u| (r.poses, u, r.unsettled.unwrap_or(0))))
        .fold((0, 0, 0), |(p, u, s), (a, b, c)| (p + a, u + b, s + c));
    md += &format!(
        "\nOver all levels: {poses} poses, {unsound} called safe by ACE that OBKS settles unsafe; \
         {unsettled} called safe by ACE that OBKS could not settle (a stall above its tolerance with \
         no joint at a bound, called unsupported).\n\n\
         ## ACE's false rejections by bound term\n\n\
         Fraction of the poses OBKS settles safe on which each bound term crosses its limit \
         (alone: the only term that does).\n\n| CFA % | false rejections |"
    );
    for t in ACE_TERMS {
        md += &format!(" {t} | {t} alone |");
    }
    md += "\n|---|---|";
    md += &"---|---|".repeat(ACE_TERMS.len());
    md += "\n";
    for r in &result.rows {
        let (Some(term), Some(sole)) = (&r.term_rejection_rate, &r.sole_rejection_rate) else {
            continue;
        };
        md += &format!(
            "| {:.0} | {:.3} |",
            r.cfa * 100.0,
            r.false_rejection_rate.unwrap_or(f64::NAN)
        );
        for (a, b) in term.iter().zip(sole) {
            md += &format!(" {a:.3} | {b:.3} |");
        }
        md += "\n";
    }
    let files = write_tables(dir, "placement", &md, result)?;
    #[cfg(feature = "plots")]
    let files = [files, super::plot::placement_figure(result, dir)?].concat();
    Ok(files)
}

/// Write `traverse.md`, `traverse.json` and (with the `plots` feature)
/// `fig4_2.svg`, `fig4_2.png` into `dir`; returns the paths.
pub fn write_traverse(result: &TraverseResult, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let mut md = format!(
        "# 20 m traversal (Fig. 4.2)\n\n\
         Planning time measured (wall time on this machine) and under the flight cost model \
         (the rover's computer, {}), mean over maps ± 95 % interval.\n\n\
         | CFA % | checker | runs | success rate | planning time (s, measured) | planning time (s, flight) | mean time per cycle (ms, measured) | pose checks | mean inefficiency |\n|---|---|---|---|---|---|---|---|---|\n",
        flight_note(&result.config.planner.costs),
    );
    for r in &result.rows {
        md += &format!(
            "| {:.0} | {} | {} | {:.2} | {} ± {} | {} ± {} | {} | {:.0} | {} |\n",
            r.cfa * 100.0,
            r.checker.name(),
            r.runs,
            r.success_rate,
            fmt(r.mean_planning_time_s, 3),
            fmt(r.planning_time_ci95, 3),
            fmt(r.mean_flight_time_s, 2),
            fmt(r.flight_time_ci95, 2),
            fmt(r.mean_cycle_time_ms, 2),
            r.mean_pose_checks,
            fmt(r.mean_inefficiency, 3),
        );
    }
    let files = write_tables(dir, "traverse", &md, result)?;
    #[cfg(feature = "plots")]
    let files = [files, super::plot::traverse_figure(result, dir)?].concat();
    Ok(files)
}

/// The flight model's per-unit costs, for a report's preamble.
fn flight_note(costs: &CostModels) -> String {
    let f = costs.model(CostModelKind::Flight);
    format!(
        "OBKS check {:.2} ms, ACE check {:.2} ms (+{:.2} ms scanned), ranking {:.1} ms per cycle, cost map {:.1} ms and \
         ACE filters {:.1} ms per map; this machine's fitted model: {:.1} us, {:.1} us, {:.2} ms, {:.1} ms, {:.1} ms",
        1e-3 * f.obks_check_us,
        1e-3 * f.ace_check_us,
        1e-3 * f.ace_scan_us,
        1e-3 * f.cycle_us,
        1e-3 * f.cost_map_us,
        1e-3 * f.ace_prepare_us,
        costs.measured.obks_check_us,
        costs.measured.ace_check_us,
        1e-3 * costs.measured.cycle_us,
        1e-3 * costs.measured.cost_map_us,
        1e-3 * costs.measured.ace_prepare_us,
    )
}

/// Write `select.md`, `select.json`, (with the `plots` feature)
/// `fig4_3.svg`, `fig4_3.png`, and the trained selector as a core model file
/// `selector.safetensors` into `dir`; returns the paths (the model file
/// last).
pub fn write_select(result: &SelectResults, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let c = &result.config;
    let n_test: usize = result.test_label_counts.iter().sum();
    let labels = slash(
        &result
            .checkers
            .iter()
            .map(|k| k.label())
            .collect::<Vec<_>>(),
    );
    let mut md = format!(
        "# Learned checker selector (Fig. 4.3)\n\n\
         {} training maps (CFA uniform in [{:.0}, {:.0}] %), {} held-out maps ({} per CFA level); \
         label = the checker that reaches the goal, then the one with the lower {} planning time. \
         Selector: {} features -> MLP {:?} -> {} scores ({}), trainer `{}`, fit to {}.{}\n\n\
         | | ours (held out) | thesis (CNN, test) |\n|---|---|---|\n\
         | best-checker accuracy | {:.1} % | 92 % (planning time) |\n\
         | picks a succeeding checker when one exists | {:.1} % | 81 % (success) |\n\
         | majority-class baseline (always {}) | {:.1} % | - |\n\
         | training accuracy | {:.1} % | - |\n\n\
         Labels ({}): training {}, held out {}.\n\n\
         Planning time measured (wall time on this machine) and under the flight cost model \
         ({}); labels by the `{}` model. Mean over maps ± 95 % interval.\n\n\
         | CFA % | policy | maps | success rate | planning time (s, measured) | planning time (s, flight) | picks the label | picks ({}) |\n\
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
        result.checkers.len(),
        labels,
        match c.trainer {
            SelectTrainer::Gradient(_) => "gradient",
            SelectTrainer::Cem(_) => "cem",
        },
        match (c.objective, c.cost_weighted) {
            (SelectObjective::ExpectedTime, _) => "the expected planning time of its pick",
            (SelectObjective::Label, true) => "the labels, each map weighted by its regret",
            (SelectObjective::Label, false) => "the labels",
        },
        c.maps_from.as_ref().map_or(String::new(), |p| format!(
            " The maps and their traversals are those of `{}`.",
            p.display()
        )),
        100.0 * result.test_accuracy,
        100.0 * result.test_success_accuracy,
        result.majority_class.name().to_uppercase(),
        100.0 * result.majority_test_accuracy,
        100.0 * result.train_accuracy,
        labels,
        slash(&result.train_label_counts),
        slash(&result.test_label_counts),
        flight_note(&c.planner.costs),
        c.planner.cost_model.name(),
        labels,
    );
    for r in result.rows.iter().chain(&result.overall) {
        md += &format!(
            "| {} | {} | {} | {:.2} ± {:.2} | {} ± {} | {} ± {} | {:.2} | {} |\n",
            r.cfa
                .map(|c| format!("{:.0}", 100.0 * c))
                .unwrap_or_else(|| "all".into()),
            r.policy.name(),
            r.maps,
            r.success_rate,
            r.success_ci95,
            fmt(r.mean_planning_time_s, 4),
            fmt(r.planning_time_ci95, 4),
            fmt(r.mean_flight_time_s, 2),
            fmt(r.flight_time_ci95, 2),
            r.accuracy,
            // A fixed checker that is not among the choices (the cascade
            // beside an ACE/OBKS selector) picks none of them: a dash, not
            // a row of zeros.
            if r.maps > 0 && r.pick_fractions.iter().sum::<f64>() == 0.0 {
                "-".to_string()
            } else {
                slash(
                    &r.pick_fractions
                        .iter()
                        .map(|f| format!("{f:.2}"))
                        .collect::<Vec<_>>(),
                )
            },
        );
    }
    md += &select_verdict(result);
    let mut files = write_tables(dir, "select", &md, result)?;
    let p_model = dir.join("selector.safetensors");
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
            candidates: Some(
                result
                    .checkers
                    .iter()
                    .map(|k| k.name().to_string())
                    .collect(),
            ),
            extra,
            ..Default::default()
        },
    )?;
    #[cfg(feature = "plots")]
    files.extend(super::plot::select_figure(result, dir)?);
    files.push(p_model);
    Ok(files)
}

/// Writes `<stem>.md` (the table `md`) and `<stem>.json` (`result`) into
/// `dir`; returns the two paths.
fn write_tables<T: serde::Serialize>(
    dir: &Path,
    stem: &str,
    md: &str,
    result: &T,
) -> Result<Vec<PathBuf>> {
    let p_md = dir.join(format!("{stem}.md"));
    let p_js = dir.join(format!("{stem}.json"));
    caaps_core::write_atomic(&p_md, md.as_bytes())?;
    caaps_core::write_atomic(&p_js, serde_json::to_string_pretty(result)?.as_bytes())?;
    Ok(vec![p_md, p_js])
}

/// `v` with `p` decimals; NaN (a mean over nothing) as `-`.
fn fmt(v: f64, p: usize) -> String {
    if v.is_nan() {
        "-".into()
    } else {
        format!("{v:.p$}")
    }
}

/// `items` joined by `" / "`.
fn slash<T: std::fmt::Display>(items: &[T]) -> String {
    items
        .iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(" / ")
}

/// The selector against the fixed checkers under the flight model, as the
/// report's closing lines: its planning time over every level against
/// always-OBKS (the thesis' checker that succeeds most) and every other
/// fixed checker, against the fastest fixed checker that succeeds as often
/// as always-OBKS, against always-ACE at each level where ACE succeeds as
/// often as OBKS, and its success rate.
fn select_verdict(result: &SelectResults) -> String {
    let find = |rows: &[super::SelectRow], cfa: Option<f64>, p: SelectPolicy| {
        rows.iter().find(|r| r.cfa == cfa && r.policy == p).cloned()
    };
    let (Some(sel), Some(obks)) = (
        find(&result.overall, None, SelectPolicy::Selector),
        find(
            &result.overall,
            None,
            SelectPolicy::Always(CheckerKind::Obks),
        ),
    ) else {
        return String::new();
    };
    let pct = |a: f64, b: f64| 100.0 * (a / b - 1.0);
    let mut md = format!(
        "\nUnder the flight model, over every level: the selector plans in {:.2} s against {:.2} s \
         for always-OBKS ({:+.1} %), succeeding on {:.2} of the maps against {:.2}",
        sel.mean_flight_time_s,
        obks.mean_flight_time_s,
        pct(sel.mean_flight_time_s, obks.mean_flight_time_s),
        sel.success_rate,
        obks.success_rate,
    );
    let fixed: Vec<super::SelectRow> = crate::select::CHECKERS
        .iter()
        .filter_map(|&k| find(&result.overall, None, SelectPolicy::Always(k)))
        .collect();
    for r in fixed.iter().filter(|r| r.policy != obks.policy) {
        md += &format!(
            "; {} plans in {:.2} s ({:+.1} % against always-OBKS), succeeding on {:.2}",
            r.policy.name(),
            r.mean_flight_time_s,
            pct(r.mean_flight_time_s, obks.mean_flight_time_s),
            r.success_rate,
        );
    }
    md += ".\n";
    if !result.paired.is_empty() {
        md += &format!(
            "Paired over the {} held-out maps (selector's pick minus the fixed checker, flight model, \
             mean ± 95 % interval): {}.\n",
            result.test_label_counts.iter().sum::<usize>(),
            result
                .paired
                .iter()
                .map(|p| format!(
                    "against always-{} {:+.2} ± {:.2} s ({:+.1} %)",
                    p.against.label(),
                    p.mean_diff_s,
                    p.ci95_s,
                    100.0 * p.relative
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(best) = fixed
        .iter()
        .filter(|r| r.success_rate >= obks.success_rate)
        .min_by(|a, b| a.mean_flight_time_s.total_cmp(&b.mean_flight_time_s))
    {
        md += &format!(
            "Against the fastest fixed checker that succeeds as often as always-OBKS ({}): \
             {:.2} s against {:.2} s ({:+.1} %).\n",
            best.policy.name(),
            sel.mean_flight_time_s,
            best.mean_flight_time_s,
            pct(sel.mean_flight_time_s, best.mean_flight_time_s),
        );
    }
    let mut levels = Vec::new();
    for r in &result.rows {
        let Some(cfa) = r.cfa else { continue };
        if r.policy != SelectPolicy::Selector {
            continue;
        }
        let (Some(a), Some(o)) = (
            find(
                &result.rows,
                Some(cfa),
                SelectPolicy::Always(CheckerKind::Ace),
            ),
            find(
                &result.rows,
                Some(cfa),
                SelectPolicy::Always(CheckerKind::Obks),
            ),
        ) else {
            continue;
        };
        if a.success_rate >= o.success_rate {
            levels.push(format!(
                "{:.0} % ({:.2} s against {:.2} s)",
                100.0 * cfa,
                r.mean_flight_time_s,
                a.mean_flight_time_s
            ));
        }
    }
    if !levels.is_empty() {
        md += &format!(
            "Where ACE succeeds as often as OBKS, the selector against always-ACE: {}.\n",
            levels.join(", ")
        );
    }
    md
}
