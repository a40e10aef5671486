//! The figures (built only with the `plots` feature, which brings in
//! plotters): Fig. 4.1 (placement), 4.2 (traverse) and 4.3 (the selector),
//! each a row of panels of lines over CFA (%), written as SVG and PNG.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{PlacementResult, PlacementRow, SelectPolicy, SelectResults, SelectRow};
use super::{TraverseResult, TraverseRow};
use crate::config::CheckerKind;
use crate::error::{ObksError, Result};

/// Fig. 4.1 (fraction safe, query time per checker, measured and under
/// the flight model) as
/// `fig4_1.svg` and `fig4_1.png` in `dir`; returns the two paths.
pub(super) fn placement_figure(result: &PlacementResult, dir: &Path) -> Result<Vec<PathBuf>> {
    let keys: Vec<(CheckerKind, String)> = [CheckerKind::Ace, CheckerKind::Obks]
        .iter()
        .map(|&k| (k, k.label().to_string()))
        .collect();
    let series = |f: &dyn Fn(&PlacementRow) -> f64| {
        cfa_lines(&result.rows, &keys, |r| r.checker, |r| r.cfa, f)
    };
    let panels = vec![
        Panel {
            title: "random placement: fraction safe".into(),
            y_label: "fraction safe".into(),
            series: series(&|r| r.fraction_safe),
        },
        Panel {
            title: "query time (measured, this machine)".into(),
            y_label: "median query time (us)".into(),
            series: series(&|r| r.median_query_us),
        },
        Panel {
            title: "query time (flight model)".into(),
            y_label: "query time (ms)".into(),
            series: series(&|r| r.flight_query_ms),
        },
    ];
    write_figure(dir, "fig4_1", &panels)
}

/// Fig. 4.2 (success, planning time measured and under the flight model,
/// inefficiency per checker) as
/// `fig4_2.svg` and `fig4_2.png` in `dir`; returns the two paths.
pub(super) fn traverse_figure(result: &TraverseResult, dir: &Path) -> Result<Vec<PathBuf>> {
    let keys: Vec<(CheckerKind, String)> = result
        .config
        .checkers
        .iter()
        .map(|&k| (k, k.label().to_string()))
        .collect();
    let series = |f: &dyn Fn(&TraverseRow) -> f64| {
        cfa_lines(&result.rows, &keys, |r| r.checker, |r| r.cfa, f)
    };
    let panels = vec![
        Panel {
            title: "traversal success".into(),
            y_label: "success rate".into(),
            series: series(&|r| r.success_rate),
        },
        Panel {
            title: "path generation (measured)".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_planning_time_s),
        },
        Panel {
            title: "path generation (flight model)".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_flight_time_s),
        },
        Panel {
            title: "path inefficiency".into(),
            y_label: "driven / straight line".into(),
            series: series(&|r| r.mean_inefficiency),
        },
    ];
    write_figure(dir, "fig4_2", &panels)
}

/// Fig. 4.3 (success, measured and flight-model planning time per policy) as
/// `fig4_3.svg` and `fig4_3.png` in `dir`; returns the two paths.
pub(super) fn select_figure(result: &SelectResults, dir: &Path) -> Result<Vec<PathBuf>> {
    let keys: Vec<(SelectPolicy, String)> = SelectPolicy::all(&crate::select::CHECKERS)
        .into_iter()
        .filter(|p| *p != SelectPolicy::Oracle)
        .map(|p| (p, p.name()))
        .collect();
    let series = |f: &dyn Fn(&SelectRow) -> f64| {
        cfa_lines(
            &result.rows,
            &keys,
            |r| r.policy,
            |r| r.cfa.unwrap_or(f64::NAN),
            f,
        )
    };
    let panels = vec![
        Panel {
            title: "traversal success".into(),
            y_label: "success rate".into(),
            series: series(&|r| r.success_rate),
        },
        Panel {
            title: "path generation (measured)".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_planning_time_s),
        },
        Panel {
            title: "path generation (flight model)".into(),
            y_label: "mean planning time (s)".into(),
            series: series(&|r| r.mean_flight_time_s),
        },
    ];
    write_figure(dir, "fig4_3", &panels)
}

/// Draws `panels` as `<fig>.svg` and `<fig>.png` in `dir`; returns the two
/// paths.
fn write_figure(dir: &Path, fig: &str, panels: &[Panel]) -> Result<Vec<PathBuf>> {
    let p_svg = dir.join(format!("{fig}.svg"));
    let p_png = dir.join(format!("{fig}.png"));
    plot_panels(&p_svg, &p_png, panels)?;
    Ok(vec![p_svg, p_png])
}

/// One line per key over CFA (%): the rows of that key whose value is
/// finite, as `(100 cfa, value)` points in row order.
fn cfa_lines<R, K: Copy + PartialEq>(
    rows: &[R],
    keys: &[(K, String)],
    key_of: impl Fn(&R) -> K,
    cfa_of: impl Fn(&R) -> f64,
    value: &dyn Fn(&R) -> f64,
) -> Vec<(String, Vec<(f64, f64)>)> {
    keys.iter()
        .map(|(k, name)| {
            let pts = rows
                .iter()
                .filter(|r| key_of(r) == *k && value(r).is_finite())
                .map(|r| (100.0 * cfa_of(r), value(r)))
                .collect();
            (name.clone(), pts)
        })
        .collect()
}

/// One plot panel: lines over CFA (%).
struct Panel {
    title: String,
    y_label: String,
    series: Vec<(String, Vec<(f64, f64)>)>,
}

/// A plotters error as the crate's.
fn perr<E: std::fmt::Display>(e: E) -> ObksError {
    ObksError::Plot(e.to_string())
}

/// Draws `panels` side by side into `svg` and `png`.
fn plot_panels(svg: &Path, png: &Path, panels: &[Panel]) -> Result<()> {
    let size = (420 * panels.len() as u32, 360);
    {
        let root = SVGBackend::new(svg, size).into_drawing_area();
        draw_panels(&root, panels)?;
        root.present().map_err(perr)?;
    }
    let root = BitMapBackend::new(png, size).into_drawing_area();
    draw_panels(&root, panels)?;
    root.present().map_err(perr)?;
    Ok(())
}

/// Draws `panels` side by side on `root`, each with its own axes.
fn draw_panels<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[Panel]) -> Result<()> {
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((1, panels.len()));
    let colors = [RED, BLUE, GREEN, MAGENTA];
    for (area, p) in areas.iter().zip(panels) {
        let xs = p.series.iter().flat_map(|s| s.1.iter().map(|v| v.0));
        let ys: Vec<f64> = p
            .series
            .iter()
            .flat_map(|s| s.1.iter().map(|v| v.1))
            .collect();
        let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let (x0, x1) = if x0.is_finite() {
            (x0 - 0.5, x1 + 0.5)
        } else {
            (0.0, 1.0)
        };
        let ymax = ys.iter().copied().fold(0.0, f64::max);
        let y1 = if ymax > 0.0 { ymax * 1.15 } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, 0.0..y1)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("CFA (%)")
            .y_desc(p.y_label.as_str())
            .draw()
            .map_err(perr)?;
        for (i, (name, pts)) in p.series.iter().enumerate() {
            let c = colors[i % colors.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(perr)?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 3, c.filled())))
                .map_err(perr)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    Ok(())
}
