//! SVG plots of the benchmark (plotters' SVG backend: no fonts needed).

use super::SceneResult;
use anyhow::{Result, anyhow};
use plotters::prelude::*;
use std::path::Path;

const COLORS: [RGBColor; 4] = [
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0x94, 0x67, 0xbd),
];

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("plotting: {e}")
}

/// Bounds of positive values, widened a little, for a log axis.
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return 1e-3..1.0;
    }
    lo / 1.5..hi * 1.5
}

/// relMSE against wall time, log-log, one line per integrator.
pub fn convergence(path: &Path, scene: &SceneResult) -> Result<()> {
    let root = SVGBackend::new(path, (720, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let points = || scene.integrators.iter().flat_map(|r| r.points.iter());
    let x = log_range(points().map(|p| p.seconds));
    let y = log_range(points().map(|p| p.rel_mse));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: time against error", scene.name),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x.log_scale(), y.log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("seconds")
        .y_desc("relMSE")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(err)?;
    for (i, r) in scene.integrators.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let line: Vec<(f64, f64)> = r
            .points
            .iter()
            .filter(|p| p.seconds > 0.0 && p.rel_mse > 0.0)
            .map(|p| (p.seconds, p.rel_mse))
            .collect();
        chart
            .draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))
            .map_err(err)?
            .label(format!("{:?}", r.integrator).to_lowercase())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(line.into_iter().map(|p| Circle::new(p, 3, color.filled())))
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// The wavefront's live paths per bounce, as a share of the camera paths.
pub fn live_paths(path: &Path, scenes: &[SceneResult]) -> Result<()> {
    let root = SVGBackend::new(path, (720, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let curves: Vec<(&str, Vec<(f64, f64)>)> = scenes
        .iter()
        .filter_map(|s| {
            let live = s
                .integrators
                .iter()
                .find_map(|r| r.live_paths_per_bounce.as_ref())?;
            let first = *live.first()? as f64;
            let share = live
                .iter()
                .enumerate()
                .map(|(b, &n)| (b as f64, (n as f64 / first).max(1e-6)))
                .collect();
            Some((s.name.as_str(), share))
        })
        .collect();
    let bounces = curves.iter().map(|c| c.1.len()).max().unwrap_or(1).max(2) as f64;
    let mut chart = ChartBuilder::on(&root)
        .caption("Live paths per bounce (wavefront)", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..bounces - 1.0, (1e-6..1.5).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("bounce")
        .y_desc("share of camera paths")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(err)?;
    for (i, (name, line)) in curves.into_iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(line, color.stroke_width(2)))
            .map_err(err)?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}
