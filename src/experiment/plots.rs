//! Plots of a study, each as SVG and PNG (plotters):
//!
//! - `return_vs_flops`: the single policies' return against FLOPs per step
//!   (log axis) with the log-linear fit `return = a + b ln FLOPs` and the
//!   regions above (better than the single-policy trade-off) and below it,
//!   and the meta-policies on the same axes (thesis Figures 5.1, 5.2);
//! - `trajectory`: for the first test episode of the headline meta-policy, which candidate acted at
//!   each step, above the state trajectory.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::error::{ExperimentError, Result};
use super::study::Evaluation;
use super::study::layout::Layout;

/// Least-squares fit `y = a + b ln x`; `None` with fewer than two distinct x.
pub fn log_linear_fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let lx: Vec<f64> = points.iter().map(|p| p.0.ln()).collect();
    let mx = lx.iter().sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = lx.iter().map(|x| (x - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = lx
        .iter()
        .zip(points)
        .map(|(x, p)| (x - mx) * (p.1 - my))
        .sum();
    let b = sxy / sxx;
    Some((my - b * mx, b))
}

fn draw_flops<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    e: &Evaluation,
    pick: Option<usize>,
    front: &[usize],
) -> Result<(), String> {
    let err = |x: DrawingAreaErrorKind<DB::ErrorType>| format!("{x:?}");
    root.fill(&WHITE).map_err(err)?;
    let base: Vec<(f64, f64, f64)> = e
        .baselines
        .iter()
        .map(|b| {
            (
                b.flops.max(1) as f64,
                b.report.task_return.mean,
                b.report.task_return.ci95,
            )
        })
        .collect();
    let meta: Vec<(f64, f64, f64, f64)> = e
        .caaps
        .iter()
        .map(|c| {
            (
                c.report.flops_per_step().max(1.0),
                c.report.task_return.mean,
                c.report.task_return.ci95,
                c.w,
            )
        })
        .collect();
    let xs = base.iter().map(|p| p.0).chain(meta.iter().map(|p| p.0));
    let (xmin, xmax) = xs.fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
    let ys = base
        .iter()
        .flat_map(|p| [p.1 - p.2, p.1 + p.2])
        .chain(meta.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]));
    let (ymin, ymax) = ys
        .filter(|y| y.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
            (a.min(y), b.max(y))
        });
    let pad = ((ymax - ymin) * 0.08).max(1e-6);
    let (ylo, yhi) = (ymin - pad, ymax + pad);
    let (xlo, xhi) = (xmin / 1.6, xmax * 1.6);
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{}: return vs FLOPs per step", e.env),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((xlo..xhi).log_scale(), ylo..yhi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("FLOPs per step (log scale)")
        .y_desc("return")
        .draw()
        .map_err(err)?;
    let fit_pts: Vec<(f64, f64)> = base.iter().map(|p| (p.0, p.1)).collect();
    if let Some((a, b)) = log_linear_fit(&fit_pts) {
        let line: Vec<(f64, f64)> = (0..=60)
            .map(|i| {
                let x = xlo * (xhi / xlo).powf(i as f64 / 60.0);
                (x, (a + b * x.ln()).clamp(ylo, yhi))
            })
            .collect();
        let mut above = line.clone();
        above.push((xhi, yhi));
        above.push((xlo, yhi));
        let mut below = line.clone();
        below.push((xhi, ylo));
        below.push((xlo, ylo));
        chart
            .draw_series(std::iter::once(Polygon::new(above, GREEN.mix(0.08))))
            .map_err(err)?
            .label("above the single-policy trade-off")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 18, y + 5)], GREEN.mix(0.3).filled())
            });
        chart
            .draw_series(std::iter::once(Polygon::new(below, RED.mix(0.06))))
            .map_err(err)?
            .label("below it")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], RED.mix(0.25).filled()));
        chart
            .draw_series(LineSeries::new(line, BLACK.stroke_width(1)))
            .map_err(err)?
            .label(format!("fit: {a:.1} + {b:.2} ln FLOPs"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
    }
    // The Pareto front of the single policies as a staircase: the best
    // return a single policy gives at each FLOPs budget.
    if !front.is_empty() {
        let mut stairs = Vec::new();
        for (k, i) in front.iter().enumerate() {
            let (x, y) = (base[*i].0, base[*i].1);
            if k > 0 {
                stairs.push((x, stairs.last().map_or(y, |p: &(f64, f64)| p.1)));
            }
            stairs.push((x, y));
        }
        if let Some(last) = stairs.last().copied() {
            stairs.push((xhi, last.1));
        }
        chart
            .draw_series(LineSeries::new(stairs, BLUE.mix(0.7).stroke_width(2)))
            .map_err(err)?
            .label("Pareto front of single policies")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
    }
    chart
        .draw_series(
            base.iter()
                .map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, BLUE.filled(), 8)),
        )
        .map_err(err)?;
    chart
        .draw_series(
            base.iter()
                .map(|p| Circle::new((p.0, p.1), 5, BLUE.filled())),
        )
        .map_err(err)?
        .label("single policies")
        .legend(|(x, y)| Circle::new((x + 9, y), 5, BLUE.filled()));
    chart
        .draw_series(e.baselines.iter().zip(&base).map(|(b, p)| {
            EmptyElement::at((p.0, p.1))
                + Text::new(
                    b.name.clone(),
                    (8, -16),
                    ("sans-serif", 13).into_font().color(&BLUE),
                )
        }))
        .map_err(err)?;
    chart
        .draw_series(
            meta.iter()
                .map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, RED.filled(), 8)),
        )
        .map_err(err)?;
    chart
        .draw_series(meta.iter().enumerate().map(|(i, p)| {
            let size = if Some(i) == pick { 8 } else { 5 };
            TriangleMarker::new((p.0, p.1), size, RED.filled())
        }))
        .map_err(err)?
        .label("CAAPS meta-policies (w)")
        .legend(|(x, y)| TriangleMarker::new((x + 9, y), 5, RED.filled()));
    chart
        .draw_series(meta.iter().map(|p| {
            EmptyElement::at((p.0, p.1))
                + Text::new(
                    format!("w={}", p.3),
                    (8, 6),
                    ("sans-serif", 13).into_font().color(&RED),
                )
        }))
        .map_err(err)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

fn draw_trajectory<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    e: &Evaluation,
) -> Result<(), String> {
    let err = |x: DrawingAreaErrorKind<DB::ErrorType>| format!("{x:?}");
    root.fill(&WHITE).map_err(err)?;
    let steps = &e.trajectory.steps;
    let n = steps.len().max(1) as f64;
    let k = e.candidates.len();
    let (top, bottom) = root.split_vertically(220);
    let mut c1 = ChartBuilder::on(&top)
        .caption(
            format!(
                "{}: candidate acting at each step (w = {})",
                e.env, e.trajectory.w
            ),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..n, -0.5..(k as f64 - 0.5))
        .map_err(err)?;
    let names = e.candidates.clone();
    c1.configure_mesh()
        .y_labels(k)
        .y_label_formatter(&|y| {
            let i = y.round();
            if (y - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                names[i as usize].clone()
            } else {
                String::new()
            }
        })
        .disable_x_mesh()
        .draw()
        .map_err(err)?;
    c1.draw_series(steps.iter().enumerate().map(|(t, s)| {
        Rectangle::new(
            [
                (t as f64, s.candidate as f64 - 0.4),
                (t as f64 + 1.0, s.candidate as f64 + 0.4),
            ],
            Palette99::pick(s.candidate).filled(),
        )
    }))
    .map_err(err)?;
    let dims = steps.first().map(|s| s.obs.len()).unwrap_or(0).min(4);
    let ys = steps.iter().flat_map(|s| s.obs.iter().take(dims).copied());
    let (ymin, ymax) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    let (ymin, ymax) = if ymin.is_finite() {
        (ymin, ymax.max(ymin + 1e-6))
    } else {
        (-1.0, 1.0)
    };
    let pad = (ymax - ymin) * 0.05;
    let mut c2 = ChartBuilder::on(&bottom)
        .caption(
            "state trajectory (observation dimensions), coloured by the acting candidate",
            ("sans-serif", 16),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..n, (ymin - pad)..(ymax + pad))
        .map_err(err)?;
    c2.configure_mesh()
        .x_desc("step")
        .y_desc("observation")
        .draw()
        .map_err(err)?;
    for d in 0..dims {
        c2.draw_series(LineSeries::new(
            steps.iter().enumerate().map(|(t, s)| (t as f64, s.obs[d])),
            BLACK.mix(0.35),
        ))
        .map_err(err)?
        .label(format!("obs[{d}]"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.35)));
        c2.draw_series(steps.iter().enumerate().map(|(t, s)| {
            Circle::new(
                (t as f64, s.obs[d]),
                2,
                Palette99::pick(s.candidate).filled(),
            )
        }))
        .map_err(err)?;
    }
    c2.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Writes every plot, SVG and PNG, into `out/plots/`.
/// `pick` is the headline meta-policy, `front` the single policies on the
/// Pareto front (indices into `e.baselines`, cheapest first).
pub fn write_plots(out: &Path, e: &Evaluation, pick: Option<usize>, front: &[usize]) -> Result<()> {
    let l = Layout::new(out);
    let dir = l.plots_dir();
    std::fs::create_dir_all(&dir).map_err(|e| ExperimentError::io("creating", &dir, e))?;
    let size = (900, 620);
    svg(&l.plot("return_vs_flops", "svg"), size, |root| {
        draw_flops(root, e, pick, front)
    })?;
    png(&l.plot("return_vs_flops", "png"), size, |root| {
        draw_flops(root, e, pick, front)
    })?;
    let size = (1000, 640);
    svg(&l.plot("trajectory", "svg"), size, |root| {
        draw_trajectory(root, e)
    })?;
    png(&l.plot("trajectory", "png"), size, |root| {
        draw_trajectory(root, e)
    })?;
    Ok(())
}

/// Draws an SVG in memory and writes it atomically to `p`.
fn svg(
    p: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
) -> Result<()> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        draw(&root).map_err(|message| ExperimentError::Plot {
            path: p.to_path_buf(),
            message,
        })?;
    }
    caaps_core::write_atomic(p, text.as_bytes())?;
    Ok(())
}

/// Draws a PNG into `<name>.tmp.png` beside `p` (the encoder picks the
/// format from the extension), then renames it over `p`, so that a killed
/// run never leaves a torn image.
fn png(
    p: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<(), String>,
) -> Result<()> {
    let tmp = p.with_extension("tmp.png");
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        draw(&root).map_err(|message| ExperimentError::Plot {
            path: p.to_path_buf(),
            message,
        })?;
    }
    std::fs::rename(&tmp, p).map_err(|e| ExperimentError::io("writing", p, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_log_line() {
        let pts: Vec<(f64, f64)> = [10.0, 100.0, 1000.0f64]
            .iter()
            .map(|x| (*x, 3.0 + 2.0 * x.ln()))
            .collect();
        let (a, b) = log_linear_fit(&pts).unwrap();
        assert!((a - 3.0).abs() < 1e-9 && (b - 2.0).abs() < 1e-9);
        assert!(log_linear_fit(&pts[..1]).is_none());
    }
}
