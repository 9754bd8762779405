//! The paper's figures as PNG: Fig. 7 (estimated worker positions over the map, per
//! mode) and Fig. 8 (robot–worker distance-error histograms, per mode).
//!
//! Drawn with plotters' bitmap backend; text uses the embedded DejaVu Sans, so no system
//! font or font library is needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::eval::{Experiment, ModeRun, Scores, is_person_estimate};

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    /// The figure's file.
    pub path: String,
    /// What plotters said.
    pub message: String,
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is embedded and valid; a failure would only mean text is not drawn.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

fn title(run: &ModeRun) -> String {
    match run.name.as_str() {
        "lidar_only" => "LiDAR only".to_string(),
        "fusion" => "Sensor fusion".to_string(),
        other => other.replace('_', " "),
    }
}

/// Fig. 7: every person estimate over the corridor, with the true paths.
pub fn positions_figure(path: &Path, exp: &Experiment, metrics: &[Scores]) -> Result<(), PlotError> {
    register_font();
    let err = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let root = BitMapBackend::new(path, (1600, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, exp.runs.len().max(1)));
    let (mut x_hi, mut y_hi) = (0.0f64, 0.0f64);
    for p in &exp.corridor {
        x_hi = x_hi.max(p[0]);
        y_hi = y_hi.max(p[1]);
    }
    let extent = x_hi.max(y_hi) + 0.5;
    for ((panel, run), m) in panels.iter().zip(&exp.runs).zip(metrics) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{} — {} estimates", title(run), m.estimates), ("sans-serif", 26))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(52)
            .build_cartesian_2d(0.0..extent, 0.0..extent)
            .map_err(|e| err(&e))?;
        chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").label_style(("sans-serif", 16)).draw().map_err(|e| err(&e))?;
        let mut outline: Vec<(f64, f64)> = exp.corridor.iter().map(|p| (p[0], p[1])).collect();
        if let Some(first) = outline.first().copied() {
            outline.push(first);
        }
        chart.draw_series(LineSeries::new(outline, BLACK.stroke_width(2))).map_err(|e| err(&e))?;
        let estimates = exp
            .truth
            .iter()
            .zip(&run.tracks)
            .flat_map(|(_, tracks)| tracks.iter().filter(|t| is_person_estimate(run.mode, t)).map(|t| (t.x, t.y)));
        chart
            .draw_series(estimates.map(|p| Circle::new(p, 2, RGBColor(214, 39, 40).mix(0.35).filled())))
            .map_err(|e| err(&e))?
            .label("estimated worker position")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, RGBColor(214, 39, 40).filled()));
        let ids: std::collections::BTreeSet<u32> = exp.truth.iter().flat_map(|t| t.workers.iter().map(|w| w.id)).collect();
        for (k, id) in ids.iter().enumerate() {
            let path_xy: Vec<(f64, f64)> =
                exp.truth.iter().filter_map(|t| t.workers.iter().find(|w| w.id == *id)).map(|w| (w.x, w.y)).collect();
            let series = chart.draw_series(LineSeries::new(path_xy, RGBColor(40, 40, 40).stroke_width(1))).map_err(|e| err(&e))?;
            if k == 0 {
                series.label("true worker paths").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(40, 40, 40)));
            }
        }
        let robot: Vec<(f64, f64)> = exp.truth.iter().map(|t| (t.robot_true[0], t.robot_true[1])).collect();
        chart
            .draw_series(LineSeries::new(robot, RGBColor(31, 119, 180).stroke_width(3)))
            .map_err(|e| err(&e))?
            .label("true robot path")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(31, 119, 180).stroke_width(3)));
        chart
            .draw_series(std::iter::once(TriangleMarker::new((exp.poster[0], exp.poster[1]), 8, RGBColor(148, 103, 189).filled())))
            .map_err(|e| err(&e))?
            .label("poster (false positive)")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, RGBColor(148, 103, 189).filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Fig. 8: histogram of robot–worker distance errors per mode, mean marked.
pub fn distance_error_figure(path: &Path, exp: &Experiment, metrics: &[Scores]) -> Result<(), PlotError> {
    register_font();
    let err = |e: &dyn std::fmt::Display| PlotError { path: path.display().to_string(), message: e.to_string() };
    let root = BitMapBackend::new(path, (1600, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, exp.runs.len().max(1)));
    let (bin, bins) = (0.05f64, 20usize);
    let counts: Vec<Vec<u32>> = metrics
        .iter()
        .map(|m| {
            let mut c = vec![0u32; bins];
            for e in &m.distance_errors_m {
                let k = ((e / bin) as usize).min(bins - 1);
                c[k] += 1;
            }
            c
        })
        .collect();
    let y_max = counts.iter().flatten().copied().max().unwrap_or(1).max(1);
    for (((panel, run), m), c) in panels.iter().zip(&exp.runs).zip(metrics).zip(&counts) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{} — mean error {:.2} m", title(run), m.mean_distance_error_m), ("sans-serif", 26))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..bin * bins as f64, 0u32..(y_max + y_max / 10 + 1))
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("|estimated - true| robot-worker distance (m); last bin: 0.95 m and more")
            .y_desc("estimates")
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(|e| err(&e))?;
        chart
            .draw_series(c.iter().enumerate().map(|(k, &n)| {
                let x0 = k as f64 * bin;
                Rectangle::new([(x0 + 0.003, 0), (x0 + bin - 0.003, n)], RGBColor(31, 119, 180).mix(0.75).filled())
            }))
            .map_err(|e| err(&e))?;
        let mean = m.mean_distance_error_m;
        chart
            .draw_series(LineSeries::new(vec![(mean, 0), (mean, y_max)], RGBColor(214, 39, 40).stroke_width(3)))
            .map_err(|e| err(&e))?
            .label(format!("mean {mean:.2} m"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(214, 39, 40).stroke_width(3)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
