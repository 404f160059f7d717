//! Panels of figures against a real-time factor (`coordinator bench-clock`'s `clock.png`):
//! each panel is lines over the factors, on a log₂ axis, with a reference (lockstep) drawn
//! dashed across the whole axis.

use crate::error::Result;
use crate::plot::{FONT, err, fonts};
use plotters::prelude::*;
use std::path::Path;

/// One line: its legend, points (factor, value) and whether it is a reference, dashed and
/// flat at its first value.
pub struct RateSeries {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub reference: bool,
}

pub struct RatePanel {
    pub title: String,
    pub y_desc: String,
    pub series: Vec<RateSeries>,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(127, 127, 127),
];

/// Draws `panels` side by side into a PNG at `path`, under `caption`.
pub fn rate_panels(caption: &str, panels: &[RatePanel], path: &Path) -> Result<()> {
    fonts()?;
    let e = err(path);
    let root =
        BitMapBackend::new(path, (560 * panels.len().max(1) as u32, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(caption, (FONT, 22)).map_err(&e)?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (panel, area) in panels.iter().zip(&areas) {
        let factors = || {
            panel
                .series
                .iter()
                .filter(|s| !s.reference)
                .flat_map(|s| s.points.iter().map(|p| p.0.log2()))
        };
        let x_min = factors().fold(f64::INFINITY, f64::min);
        let x_max = factors().fold(f64::NEG_INFINITY, f64::max);
        let (x_min, x_max) = if x_min.is_finite() {
            (x_min - 0.3, x_max + 0.3)
        } else {
            (-1.0, 1.0)
        };
        let y_max = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .fold(1.0f64, f64::max)
            * 1.35;
        let mut chart = ChartBuilder::on(area)
            .caption(panel.title.as_str(), (FONT, 18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(x_min..x_max, 0.0..y_max)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("real-time factor (log scale)")
            .y_desc(panel.y_desc.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .x_labels(12)
            // Only the factors of the axis's whole powers of two are labelled.
            .x_label_formatter(&|x| {
                let r = x.round();
                if (x - r).abs() < 1e-6 {
                    format!("{}", 2f64.powf(r))
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|y| format!("{y:.0}"))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(&e)?;
        for (i, s) in panel.series.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let style = ShapeStyle::from(color).stroke_width(if s.reference { 2 } else { 3 });
            if s.reference {
                let y = s.points.first().map_or(0.0, |p| p.1);
                chart
                    .draw_series(DashedLineSeries::new([(x_min, y), (x_max, y)], 8, 5, style))
                    .map_err(&e)?
                    .label(s.name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            } else {
                let pts: Vec<(f64, f64)> = s.points.iter().map(|&(r, v)| (r.log2(), v)).collect();
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), style))
                    .map_err(&e)?
                    .label(s.name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                chart
                    .draw_series(
                        pts.iter()
                            .map(|&p| Circle::new(p, 4, ShapeStyle::from(color).filled())),
                    )
                    .map_err(&e)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}
