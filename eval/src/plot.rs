//! The evaluation's figures as PNG, next to the tables in `OUT/<family>/`:
//! - `collision_vs_ncom.png`: top-1 collision rate of the main planners and the references
//!   (random, oracle, visible oracle) against n_com ([`collision_vs_ncom`]);
//! - `rank_vs_cost.png`: mean normalised fused cost and collision rate per rank position of the
//!   `mate` planner at the largest n_com ([`rank_vs_cost`]);
//! - `bev.png`: one planning instance, the ego's forecast, cost map and entropy map with its
//!   candidates coloured by fused cost ([`bev`]).
//!
//! Text is drawn with DejaVu Sans, embedded in the binary (`assets/`), so no system font
//! configuration is needed.

use super::picture::Picture;
use super::planner::Planner;
use super::report::{FamilyResult, Row};
use crate::error::{EvalError, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::Path;
use std::sync::OnceLock;

static DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
pub(super) const FONT: &str = "sans-serif";

/// Registers the embedded font with plotters (once per process).
pub(super) fn fonts() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| register_font(FONT, FontStyle::Normal, DEJAVU_SANS).is_ok());
    if ok {
        Ok(())
    } else {
        Err(EvalError::Plot(
            "the embedded DejaVu Sans font does not load".into(),
        ))
    }
}

pub(super) fn err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> EvalError + '_ {
    move |e| EvalError::Plot(format!("drawing {}: {e:?}", path.display()))
}

/// Writes every plot of a family into `dir` (`bev.png` only with a picture).
pub fn write_all(dir: &Path, r: &FamilyResult, picture: Option<&Picture>) -> Result<()> {
    collision_vs_ncom(r, &dir.join("collision_vs_ncom.png"))?;
    rank_vs_cost(r, &dir.join("rank_vs_cost.png"))?;
    if let Some(p) = picture {
        bev(&r.family, p, &dir.join("bev.png"))?;
    }
    Ok(())
}

fn seeds_label(r: &FamilyResult) -> String {
    format!(
        "seeds {}–{}, {} episodes",
        r.seeds[0], r.seeds[1], r.episodes
    )
}

/// One line of a plot: its legend, colour, whether dashed (the references), and points.
pub(super) struct Series {
    pub name: String,
    pub color: RGBColor,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

/// Top-1 collision rate (%) of the planners shown, then of the references, over `rows`, each
/// at its x (n_com, or a swept condition).
fn collision_series(rows: &[(f64, &Row)]) -> Vec<Series> {
    let line = |name: &str, color, dashed, rate: &dyn Fn(&Row) -> f64| Series {
        name: name.to_string(),
        color,
        dashed,
        points: rows
            .iter()
            .map(|&(x, row)| (x, 100.0 * rate(row)))
            .collect(),
    };
    let planners = [
        (Planner::Mate, RGBColor(214, 39, 40)),
        (Planner::PaperEq6, RGBColor(255, 127, 14)),
        (Planner::EgoOnly, RGBColor(31, 119, 180)),
        (Planner::PerfectForecast, RGBColor(44, 160, 44)),
        (Planner::KeepSpeed, RGBColor(148, 103, 189)),
    ];
    let mut series: Vec<Series> = planners
        .into_iter()
        .map(|(p, color)| line(p.name(), color, false, &|row| row.top1[p]))
        .collect();
    series.extend([
        line("random", RGBColor(127, 127, 127), true, &|row| row.random),
        line("oracle", RGBColor(0, 0, 0), true, &|row| row.oracle),
        line("visible oracle", RGBColor(23, 190, 207), true, &|row| {
            row.visible_oracle
        }),
    ]);
    series
}

/// Top-1 collision rate (%) against n_com: mate, paper-eq6, ego-only, perfect-forecast,
/// keep-speed, random, oracle and visible oracle.
pub fn collision_vs_ncom(r: &FamilyResult, path: &Path) -> Result<()> {
    let rows: Vec<(f64, &Row)> = r
        .rows
        .iter()
        .filter(|row| row.instances > 0)
        .map(|row| (row.n_com as f64, row))
        .collect();
    let chart = CollisionChart {
        caption: format!(
            "{}: top-1 collision rate vs n_com ({})",
            r.family,
            seeds_label(r)
        ),
        x_desc: "n_com (communicating vehicles)".into(),
        x_label: &n_com_label,
        x_labels: None,
        min_pad: 0.5,
    };
    chart.draw(&rows, path)
}

/// Top-1 collision rate (%) at the largest n_com against a swept condition (`--sweep`), one
/// point per value of `points` (x, the family's result there).
pub fn collision_vs_condition(
    family: &str,
    key: &str,
    points: &[(f64, &FamilyResult)],
    path: &Path,
) -> Result<()> {
    let rows: Vec<(f64, &Row)> = points
        .iter()
        .filter_map(|&(x, r)| Some((x, r.rows.last()?)))
        .collect();
    let n_com = rows.first().map_or(0, |(_, row)| row.n_com);
    let chart = CollisionChart {
        // The scenario's fields under conditions: say what they are without the section.
        caption: format!(
            "{family}: top-1 collision rate vs {} at n_com = {n_com}",
            key.strip_prefix("conditions.").unwrap_or(key)
        ),
        x_desc: key.to_string(),
        // Three decimals at most, without trailing zeros (0.6, not 0.6000000000000001).
        x_label: &|x| {
            let s = format!("{x:.3}");
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        },
        x_labels: Some(rows.len().max(2)),
        min_pad: 0.02,
    };
    chart.draw(&rows, path)
}

/// A chart of [`collision_series`] (or any series of rates in %) against some x.
pub(super) struct CollisionChart<'a> {
    pub caption: String,
    pub x_desc: String,
    pub x_label: &'a dyn Fn(&f64) -> String,
    /// How many x labels; None: one per whole unit of the range (n_com), 2 to 20.
    pub x_labels: Option<usize>,
    /// The least margin left and right of the points, in x units.
    pub min_pad: f64,
}

/// The n_com axis of [`CollisionChart`].
pub(super) fn n_com_label(x: &f64) -> String {
    format!("{x:.0}")
}

impl CollisionChart<'_> {
    fn draw(&self, rows: &[(f64, &Row)], path: &Path) -> Result<()> {
        self.draw_series(&collision_series(rows), "top-1 collision rate (%)", path)
    }

    /// `series` (values in %) against x, the y axis described by `y_desc`.
    pub(super) fn draw_series(&self, series: &[Series], y_desc: &str, path: &Path) -> Result<()> {
        fonts()?;
        let e = err(path);
        let xs = || series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
        let x_min = xs().fold(f64::INFINITY, f64::min);
        let x_max = xs().fold(f64::NEG_INFINITY, f64::max);
        let (x_min, x_max) = if x_min.is_finite() {
            (x_min, x_max)
        } else {
            (1.0, 1.0)
        };
        let pad = ((x_max - x_min) * 0.04).max(self.min_pad);
        let y_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(1.0f64, f64::max)
        // Headroom for the legend in the upper right.
        * 1.55;

        let root = BitMapBackend::new(path, (1000, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(&e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(self.caption.as_str(), (FONT, 24))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d((x_min - pad)..(x_max + pad), 0.0..y_max)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc(self.x_desc.as_str())
            .y_desc(y_desc)
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .x_labels(
                self.x_labels
                    .unwrap_or(((x_max - x_min) as usize + 2).clamp(2, 20)),
            )
            .x_label_formatter(self.x_label)
            .y_label_formatter(&|y| format!("{y:.0}"))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(&e)?;
        for Series {
            name,
            color,
            dashed,
            points,
        } in series
        {
            let style = ShapeStyle::from(color).stroke_width(if *dashed { 2 } else { 3 });
            if *dashed {
                chart
                    .draw_series(DashedLineSeries::new(points.iter().copied(), 8, 5, style))
                    .map_err(&e)?
                    .label(name.as_str())
                    .legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (8, 0)], style)
                            + PathElement::new(vec![(12, 0), (20, 0)], style)
                    });
            } else {
                chart
                    .draw_series(LineSeries::new(points.iter().copied(), style))
                    .map_err(&e)?
                    .label(name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                chart
                    .draw_series(
                        points
                            .iter()
                            .map(|&p| Circle::new(p, 4, ShapeStyle::from(color).filled())),
                    )
                    .map_err(&e)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 16))
            .draw()
            .map_err(&e)?;
        root.present().map_err(&e)?;
        Ok(())
    }
}

/// Mean normalised fused cost (top) and collision rate (bottom) per rank position, `mate` at
/// the largest n_com.
pub fn rank_vs_cost(r: &FamilyResult, path: &Path) -> Result<()> {
    fonts()?;
    let e = err(path);
    let c = &r.rank_curve;
    let n = c.instances.max(1) as f64;
    let cost: Vec<(f64, f64)> = c
        .cost_sum
        .iter()
        .enumerate()
        .map(|(i, &s)| ((i + 1) as f64, s / n))
        .collect();
    let coll: Vec<(f64, f64)> = c
        .collisions
        .iter()
        .enumerate()
        .map(|(i, &k)| ((i + 1) as f64, 100.0 * k as f64 / n))
        .collect();
    let ranks = cost.len().max(1) as f64;
    let n_com = r.rows.last().map_or(0, |row| row.n_com);

    let root = BitMapBackend::new(path, (1000, 760)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root
        .titled(
            &format!(
                "{}: mate at n_com = {n_com}, per rank ({} instances, {})",
                r.family,
                c.instances,
                seeds_label(r)
            ),
            (FONT, 24),
        )
        .map_err(&e)?;
    let panels = root.split_evenly((2, 1));
    let draw = |area: &DrawingArea<BitMapBackend, Shift>,
                points: &[(f64, f64)],
                y_desc: &str,
                color: RGBColor,
                x_desc: &str|
     -> Result<()> {
        let y_max = points.iter().map(|p| p.1).fold(0.0f64, f64::max);
        let y_max = if y_max > 0.0 { y_max * 1.1 } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .margin(14)
            .x_label_area_size(if x_desc.is_empty() { 30 } else { 48 })
            .y_label_area_size(72)
            .build_cartesian_2d(0.5..ranks + 0.5, 0.0..y_max)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(&e)?;
        let style = ShapeStyle::from(color).stroke_width(2);
        chart
            .draw_series(LineSeries::new(points.iter().copied(), style))
            .map_err(&e)?;
        chart
            .draw_series(
                points
                    .iter()
                    .map(|&p| Circle::new(p, 3, ShapeStyle::from(color).filled())),
            )
            .map_err(&e)?;
        Ok(())
    };
    draw(
        &panels[0],
        &cost,
        "mean fused cost F / max F",
        RGBColor(31, 119, 180),
        "",
    )?;
    draw(
        &panels[1],
        &coll,
        "collision rate (%)",
        RGBColor(214, 39, 40),
        "rank of the candidate (1 = chosen)",
    )?;
    root.present().map_err(&e)?;
    Ok(())
}

/// Linear interpolation through colour anchors, `v` in [0, 1].
fn ramp(anchors: &[(u8, u8, u8)], v: f64) -> RGBColor {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let x = v * (anchors.len() - 1) as f64;
    let i = (x.floor() as usize).min(anchors.len() - 2);
    let f = x - i as f64;
    let (a, b) = (anchors[i], anchors[i + 1]);
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Background planes: dark blue (0) to pale yellow (1), kept light so trajectories stand out.
const PLANE: [(u8, u8, u8); 4] = [
    (20, 20, 40),
    (70, 70, 110),
    (170, 165, 150),
    (250, 245, 210),
];
/// Trajectories: blue (low fused cost) through green and orange to red (high).
const TRAJ: [(u8, u8, u8); 5] = [
    (40, 120, 255),
    (0, 200, 200),
    (60, 210, 60),
    (255, 170, 0),
    (230, 20, 20),
];

/// The parts of polyline `points` inside the square [−h, h]², each a polyline that ends where
/// the original crosses the edge. plotters pulls points outside a chart onto its border, which
/// drew every candidate longer than the raster as a line along the top edge.
fn clip_to_square(points: &[(f64, f64)], h: f64) -> Vec<Vec<(f64, f64)>> {
    let inside = |p: (f64, f64)| p.0.abs() <= h && p.1.abs() <= h;
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut run: Vec<(f64, f64)> = Vec::new();
    if let Some(&first) = points.first().filter(|&&p| inside(p)) {
        run.push(first);
    }
    for seg in points.windows(2) {
        let (a, b) = (seg[0], seg[1]);
        // Liang–Barsky: the parameter range [t0, t1] of a + t·(b − a) inside the square.
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let sides = [(-dx, a.0 + h), (dx, h - a.0), (-dy, a.1 + h), (dy, h - a.1)];
        let visible = sides.iter().all(|&(q, r)| {
            if q == 0.0 {
                return r >= 0.0;
            }
            let t = r / q;
            if q < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            t0 <= t1
        });
        if !visible {
            continue;
        }
        let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
        if t0 > 0.0 || run.is_empty() {
            if run.len() > 1 {
                runs.push(std::mem::take(&mut run));
            }
            run.clear();
            run.push(at(t0));
        }
        run.push(at(t1));
        if t1 < 1.0 {
            runs.push(std::mem::take(&mut run));
        }
    }
    if run.len() > 1 {
        runs.push(run);
    }
    runs
}

/// Where the parts of `bev.png` go, in pixels: three square panels side by side under two
/// lines of title, the colour bars below.
struct BevLayout {
    /// A panel's raster, square.
    side: u32,
    /// Room for the axis labels left of and below a raster.
    label: u32,
    margin: u32,
    /// Height of the title lines.
    top: u32,
    /// Height of the colour bars.
    bottom: u32,
}

impl BevLayout {
    fn for_grid(cells: usize) -> Self {
        let scale = (400 / cells).max(1) as u32;
        Self {
            side: cells as u32 * scale,
            label: 44,
            margin: 20,
            top: 86,
            bottom: 110,
        }
    }

    fn panel_width(&self) -> u32 {
        self.side + self.label + self.margin
    }

    fn size(&self) -> (u32, u32) {
        (
            3 * self.panel_width() + self.margin,
            self.top + self.side + self.label + self.bottom,
        )
    }
}

/// The trajectories' colour scale: fused cost F from the lowest finite one (0) to the highest
/// (1); an infinite F is drawn as the highest.
struct CostScale {
    lo: f32,
    hi: f32,
}

impl CostScale {
    fn of(scores: &[f32]) -> Self {
        let finite = || scores.iter().copied().filter(|v| v.is_finite());
        if finite().next().is_none() {
            return Self { lo: 0.0, hi: 1.0 };
        }
        Self {
            lo: finite().fold(f32::INFINITY, f32::min),
            hi: finite().fold(f32::NEG_INFINITY, f32::max),
        }
    }

    fn norm(&self, v: f32) -> f64 {
        if !v.is_finite() {
            1.0
        } else if self.hi > self.lo {
            ((v - self.lo) / (self.hi - self.lo)) as f64
        } else {
            0.0
        }
    }
}

/// A polyline in chart coordinates, metres (right, up).
type Run = Vec<(f64, f64)>;

/// The candidates as every panel draws them: the others worst first, so that the cheapest lie
/// on top, each with its colour; then the chosen one.
struct CandidatePaths {
    others: Vec<(RGBColor, Vec<Run>)>,
    chosen: Option<Vec<Run>>,
}

impl CandidatePaths {
    fn of(p: &Picture, scale: &CostScale) -> Self {
        let h = p.grid.half_extent();
        let w = p.waypoints.max(1);
        // Ego frame (x forward, y left) to the chart's (right, up).
        let to_chart = |xy: &[f32; 2]| (-(xy[1] as f64), xy[0] as f64);
        // Candidates longer than the raster's half-extent are cut at its edge.
        let runs = |i: usize| {
            let mut v = vec![(0.0, 0.0)];
            v.extend(
                p.positions
                    .get(i * w..(i + 1) * w)
                    .unwrap_or(&[])
                    .iter()
                    .map(to_chart),
            );
            clip_to_square(&v, h)
        };
        let mut order: Vec<usize> = (0..p.scores.len()).collect();
        order.sort_by(|&a, &b| scale.norm(p.scores[b]).total_cmp(&scale.norm(p.scores[a])));
        let chosen = p.ranking.first().copied();
        Self {
            others: order
                .into_iter()
                .filter(|&i| Some(i) != chosen)
                .map(|i| (ramp(&TRAJ, scale.norm(p.scores[i])), runs(i)))
                .collect(),
            chosen: chosen.map(runs),
        }
    }
}

/// One planning instance: forecast, cost map and entropy map of the ego (heading up, left on
/// the left), each with the 80 candidates coloured by their fused cost; the chosen one in white.
pub fn bev(family: &str, p: &Picture, path: &Path) -> Result<()> {
    fonts()?;
    let e = err(path);
    let s = p.grid.size;
    if s == 0
        || [&p.forecast, &p.cost, &p.entropy]
            .iter()
            .any(|v| v.len() != s * s)
    {
        return Err(EvalError::Plot(format!("picture planes are not {s} × {s}")));
    }
    let layout = BevLayout::for_grid(s);
    let scale = CostScale::of(&p.scores);
    let candidates = CandidatePaths::of(p, &scale);
    let root = BitMapBackend::new(path, layout.size()).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    bev_titles(&root, &layout, family, p).map_err(&e)?;
    let max_entropy = mate_planner::entropy::MAX_ENTROPY as f64;
    let planes: [(&str, &[f32], f64); 3] = [
        ("forecast max(P_ego, P_allo)", &p.forecast, 1.0),
        ("cost map C (own, others only)", &p.cost, 1.0),
        ("entropy map U", &p.entropy, max_entropy),
    ];
    for (k, (title, plane, max)) in planes.into_iter().enumerate() {
        let x0 = (layout.margin + k as u32 * layout.panel_width()) as i32;
        let area = root.clone().shrink(
            (x0, layout.top as i32 - 26),
            (
                layout.side + layout.label + 10,
                layout.side + layout.label + 26,
            ),
        );
        bev_panel(
            &area,
            &layout,
            (title, plane),
            p,
            |v| v as f64 / max,
            &candidates,
            path,
        )?;
    }
    // Colour bars: trajectory cost and plane value.
    let bar_y = (layout.top + layout.side + layout.label + 30) as i32;
    let infinite = p.scores.iter().filter(|v| !v.is_finite()).count();
    colour_bar(
        &root,
        (layout.margin as i32 + layout.label as i32, bar_y),
        &TRAJ,
        [format!("{:.3}", scale.lo), format!("{:.3}", scale.hi)],
        &if infinite > 0 {
            format!("trajectory: fused cost F ({infinite} infinite, drawn red)")
        } else {
            "trajectory: fused cost F".to_string()
        },
    )
    .map_err(&e)?;
    colour_bar(
        &root,
        (
            (layout.margin + layout.panel_width() + layout.label) as i32,
            bar_y,
        ),
        &PLANE,
        ["0".into(), format!("1 (entropy: ln 3 = {max_entropy:.2})")],
        "map value (probability, cost, entropy)",
    )
    .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// The two title lines: which instance, and how to read the panels.
fn bev_titles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &BevLayout,
    family: &str,
    p: &Picture,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let s = p.grid.size;
    let h = p.grid.half_extent();
    root.draw(&Text::new(
        format!(
            "{family}: seed {}, frame {}, vehicle {} planning at n_com = {} ({} peer replies)",
            p.seed, p.frame, p.vehicle, p.n_com, p.replies
        ),
        (layout.margin as i32, 12),
        (FONT, 24),
    ))?;
    root.draw(&Text::new(
        format!(
            "heading up, {:.0} m × {:.0} m, {s} × {s} cells; maps at forecast frame t = {} of {}; \
             {} candidates coloured by mate's fused cost (cut at the edge), chosen one white",
            2.0 * h,
            2.0 * h,
            p.t + 1,
            mate_wire::defaults::T_FUTURE,
            p.scores.len()
        ),
        (layout.margin as i32, 46),
        (FONT, 16),
    ))
}

/// One panel: `title`, the plane of the picture behind it (`value` maps a cell to [0, 1]),
/// the ego and the candidates on top.
fn bev_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    layout: &BevLayout,
    (title, plane): (&str, &[f32]),
    p: &Picture,
    value: impl Fn(f32) -> f64,
    candidates: &CandidatePaths,
    path: &Path,
) -> Result<()> {
    let e = err(path);
    let s = p.grid.size;
    let h = p.grid.half_extent();
    let res = p.grid.resolution;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .x_label_area_size(layout.label - 4)
        .y_label_area_size(layout.label)
        .build_cartesian_2d(-h..h, -h..h)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .label_style((FONT, 13))
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&|x| format!("{:.0}", 0.0 - x))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .x_desc("left (m)")
        .y_desc("front (m)")
        .axis_desc_style((FONT, 13))
        .draw()
        .map_err(&e)?;
    chart
        .draw_series((0..s * s).map(|i| {
            let (r, c) = (i / s, i % s);
            // Cell (r, c): forward (S/2 − r)·res at its top edge, left (S/2 − c)·res.
            let top_edge = (s as f64 / 2.0 - r as f64) * res;
            let left_edge = -(s as f64 / 2.0 - c as f64) * res;
            Rectangle::new(
                [(left_edge, top_edge), (left_edge + res, top_edge - res)],
                ramp(&PLANE, value(plane[i])).filled(),
            )
        }))
        .map_err(&e)?;
    // The ego (drawn first: slow candidates are short and must stay visible).
    chart
        .draw_series(std::iter::once(Circle::new((0.0, 0.0), 4, WHITE.filled())))
        .map_err(&e)?;
    for (color, runs) in &candidates.others {
        chart
            .draw_series(
                runs.iter()
                    .map(|run| PathElement::new(run.clone(), color.stroke_width(2))),
            )
            .map_err(&e)?;
    }
    if let Some(runs) = &candidates.chosen {
        for style in [BLACK.stroke_width(6), WHITE.stroke_width(3)] {
            chart
                .draw_series(runs.iter().map(|run| PathElement::new(run.clone(), style)))
                .map_err(&e)?;
        }
    }
    Ok(())
}

/// A horizontal colour bar of `anchors` at `(x0, y)`, `name` above it and `ends` (left,
/// right) below.
fn colour_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    (x0, y): (i32, i32),
    anchors: &[(u8, u8, u8)],
    [left, right]: [String; 2],
    name: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let len = 300;
    for j in 0..len {
        root.draw(&Rectangle::new(
            [(x0 + j, y), (x0 + j + 1, y + 18)],
            ramp(anchors, j as f64 / (len - 1) as f64).filled(),
        ))?;
    }
    root.draw(&Rectangle::new(
        [(x0, y), (x0 + len, y + 18)],
        BLACK.stroke_width(1),
    ))?;
    root.draw(&Text::new(name.to_string(), (x0, y - 24), (FONT, 16)))?;
    root.draw(&Text::new(left, (x0, y + 24), (FONT, 14)))?;
    let right_w = root
        .estimate_text_size(&right, &TextStyle::from((FONT, 14).into_font()))?
        .0 as i32;
    root.draw(&Text::new(right, (x0 + len - right_w, y + 24), (FONT, 14)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::PerPlanner;
    use crate::record::{RankCurve, StageSeconds};
    use crate::report::Payload;
    use mate_agent::quality::Confusion;
    use mate_wire::BevGrid;

    fn family() -> FamilyResult {
        let planners = Planner::ALL.to_vec();
        let position = |p: Planner| planners.iter().position(|&q| q == p).unwrap();
        let rows = [1usize, 5, 10, 15]
            .iter()
            .enumerate()
            .map(|(i, &n_com)| Row {
                n_com,
                instances: 100 * (i as u64 + 1),
                replies_per_instance: i as f64,
                top1: PerPlanner::from_fn(|p| 0.3 - 0.02 * (i + position(p)) as f64),
                topk: PerPlanner::from_fn(|_| 0.3),
                first_ego_top1: PerPlanner::from_fn(|_| 0.2),
                first_ego_instances: 50,
                only_with_exchange: 3,
                only_without_exchange: 5,
                partners: PerPlanner::default(),
                random: 0.4,
                oracle: 0.05,
                visible_oracle: 0.15,
                floor: 0.01,
                egos_per_frame: 1.0 + i as f64,
            })
            .collect();
        let rank_curve = RankCurve {
            instances: 10,
            cost_sum: (0..80).map(|r| 0.1 * r as f64).collect(),
            collisions: (0..80).map(|r| r / 10).collect(),
        };
        FamilyResult {
            family: "synthetic".into(),
            seeds: [1000, 1009],
            episodes: 10,
            planners,
            rows,
            egos: Vec::new(),
            forecast: Confusion::new(mate_wire::defaults::T_FUTURE).report(),
            forecast_samples: 0,
            rank_curve,
            seconds: StageSeconds::default(),
            suite: Default::default(),
            payload: Payload::of(80, mate_wire::defaults::WAYPOINTS),
            records: Vec::new(),
        }
    }

    fn picture() -> Picture {
        let grid = BevGrid::default();
        let s = grid.size;
        let plane = |f: &dyn Fn(usize, usize) -> f32| {
            (0..s * s).map(|i| f(i / s, i % s)).collect::<Vec<f32>>()
        };
        let w = 10;
        let n = 80;
        let positions = (0..n)
            .flat_map(|i| {
                let a = (i as f32 / n as f32 - 0.5) * 1.5;
                (1..=w).map(move |k| [2.0 * k as f32 * a.cos(), 2.0 * k as f32 * a.sin()])
            })
            .collect();
        let mut scores: Vec<f32> = (0..n).map(|i| ((i as f32) - 40.0).abs()).collect();
        scores[3] = f32::INFINITY;
        let mut ranking: Vec<usize> = (0..n).collect();
        ranking.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
        Picture {
            seed: 1000,
            frame: 12,
            vehicle: 3,
            n_com: 15,
            replies: 4,
            grid,
            t: 4,
            forecast: plane(&|r, c| ((r / 8 + c / 8) % 2) as f32),
            cost: plane(&|r, _| r as f32 / s as f32),
            entropy: plane(&|_, c| c as f32 / s as f32 * 1.0986),
            positions,
            waypoints: w,
            scores,
            ranking,
        }
    }

    #[test]
    fn paths_are_cut_at_the_square_not_pulled_onto_its_edge() {
        let h = 24.0;
        // Straight ahead to 30 m: one run, ending on the edge.
        let ahead = clip_to_square(&[(0.0, 0.0), (0.0, 10.0), (0.0, 20.0), (0.0, 30.0)], h);
        assert_eq!(
            ahead,
            vec![vec![(0.0, 0.0), (0.0, 10.0), (0.0, 20.0), (0.0, 24.0)]]
        );
        // Out through the top, back in through the side: two runs, every point inside.
        let out_and_back = [
            (0.0, 20.0),
            (0.0, 28.0),
            (30.0, 28.0),
            (30.0, 20.0),
            (20.0, 20.0),
        ];
        let runs = clip_to_square(&out_and_back, h);
        assert_eq!(runs.len(), 2);
        assert_eq!(runs[0], vec![(0.0, 20.0), (0.0, 24.0)]);
        assert_eq!(runs[1], vec![(24.0, 20.0), (20.0, 20.0)]);
        // A diagonal through a corner region that never enters: nothing.
        assert!(clip_to_square(&[(30.0, 0.0), (60.0, 30.0)], h).is_empty());
        // Starting outside and entering: the run starts on the edge.
        let entering = clip_to_square(&[(0.0, -30.0), (0.0, 0.0)], h);
        assert_eq!(entering, vec![vec![(0.0, -24.0), (0.0, 0.0)]]);
    }

    fn decode(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.len() > 1000, "{} is nearly empty", path.display());
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        // Not a blank image: some pixels are neither white nor one colour.
        let first = &buf[..3];
        assert!(buf.chunks(3).any(|px| px != first));
        (info.width, info.height)
    }

    #[test]
    fn plots_are_png_files_that_decode() {
        let dir = std::env::temp_dir().join(format!("mate-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write_all(&dir, &family(), Some(&picture())).unwrap();
        assert_eq!(decode(&dir.join("collision_vs_ncom.png")), (1000, 640));
        assert_eq!(decode(&dir.join("rank_vs_cost.png")), (1000, 760));
        let (w, h) = decode(&dir.join("bev.png"));
        assert!(w > 3 * 96 * 4 && h > 96 * 4, "{w} × {h}");
        // Without a picture there is no bev.png; empty rows still draw.
        let empty = dir.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let mut r = family();
        r.rows.clear();
        r.rank_curve = RankCurve::default();
        write_all(&empty, &r, None).unwrap();
        assert!(empty.join("collision_vs_ncom.png").exists());
        assert!(!empty.join("bev.png").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
