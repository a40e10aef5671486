//! The experiments' written outputs: the markdown tables and JSON results
//! of each ([`write_placement`], [`write_traverse`], [`write_select`], the
//! last also the selector's model file), and the hand-off of each result to
//! its figure in `plot.rs` (`plots` feature).

use std::path::{Path, PathBuf};

use super::{PlacementResult, SelectResults, TraverseResult};
use crate::config::{SelectTrainer, TimeBasis};
use crate::error::Result;
use crate::select::CHECKERS;

/// Write `placement.md`, `placement.json` and (with the `plots` feature)
/// `fig4_1.svg`, `fig4_1.png` into `dir`; returns the paths.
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
    let files = write_tables(dir, "placement", &md, result)?;
    #[cfg(feature = "plots")]
    let files = [files, super::plot::placement_figure(result, dir)?].concat();
    Ok(files)
}

/// Write `traverse.md`, `traverse.json` and (with the `plots` feature)
/// `fig4_2.svg`, `fig4_2.png` into `dir`; returns the paths.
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
    let files = write_tables(dir, "traverse", &md, result)?;
    #[cfg(feature = "plots")]
    let files = [files, super::plot::traverse_figure(result, dir)?].concat();
    Ok(files)
}

/// Write `select.md`, `select.json`, (with the `plots` feature)
/// `fig4_3.svg`, `fig4_3.png`, and the trained selector as a core model file
/// `selector.safetensors` into `dir`; returns the paths (the model file
/// last).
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
            candidates: Some(CHECKERS.iter().map(|k| k.name().to_string()).collect()),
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
