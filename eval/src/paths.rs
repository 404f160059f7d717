//! One closed-loop episode as a PNG ([`driven_paths`]): where each driver went against where
//! its ground truth went, with every collision marked at the driver's pose and both parties'
//! footprints, so that a collision in the tables can be looked at rather than guessed at.
//! World metres on both axes, at equal scale; buildings light grey.

use super::plot::{FONT, err, fonts};
use crate::Result;
use mate_sim::GroundTruth;
use mate_sim::drive::Outcome;
use mate_sim::footprint::Obb;
use mate_wire::Pose2;
use plotters::coord::types::RangedCoordf64;
use plotters::element::ComposedElement;
use plotters::prelude::*;
use std::path::Path;

/// One colour per driver (0xRRGGBB), cycled; no red or orange, which mark collisions.
const PALETTE: [u32; 10] = [
    0x1f77b4, 0x2ca02c, 0x9467bd, 0x8c564b, 0xe377c2, 0xbcbd22, 0x17becf, 0x000080, 0x008080,
    0x800080,
];
const AT_FAULT: RGBColor = RGBColor(230, 0, 0);
const NOT_AT_FAULT: RGBColor = RGBColor(255, 140, 0);
/// Bitmap size, pixels; the chart inside it is square.
const SIZE: (u32, u32) = (1000, 1000);
const LABELS: u32 = 48;

type Point = (f64, f64);
/// Pixels from a mark's anchor.
type Pixel = (i32, i32);
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn colour(k: usize) -> RGBColor {
    let h = PALETTE[k % PALETTE.len()];
    RGBColor((h >> 16) as u8, (h >> 8) as u8, h as u8)
}

fn outline(b: &Obb) -> Vec<Point> {
    let c = b.corners();
    vec![c[0], c[1], c[2], c[3], c[0]]
}

/// The positions of `poses`, a parked run as one point (a zero-length segment bends a
/// thick line's end).
fn xy(poses: &[Pose2]) -> Vec<Point> {
    let mut v: Vec<Point> = poses.iter().map(|p| (p.x, p.y)).collect();
    v.dedup();
    v
}

/// The centre and half side of a square window, metres, around every pose of both episodes
/// and every building (the map's extent if there are none), 5 m to spare.
fn window(base: &GroundTruth, driven: &GroundTruth) -> (Point, f64) {
    let agents = [base, driven].into_iter().flat_map(|gt| &gt.agents);
    let corners = base.building_boxes().into_iter().flat_map(|b| b.corners());
    let (lo, hi) = agents
        .flat_map(|a| xy(&a.poses))
        .chain(corners)
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .fold(None, |b: Option<(Point, Point)>, (x, y)| {
            let ((x0, y0), (x1, y1)) = b.unwrap_or(((x, y), (x, y)));
            Some(((x0.min(x), y0.min(y)), (x1.max(x), y1.max(y))))
        })
        .unwrap_or((
            (base.extent.min[0], base.extent.min[1]),
            (base.extent.max[0], base.extent.max[1]),
        ));
    let half = (hi.0 - lo.0).max(hi.1 - lo.1) / 2.0 + 5.0;
    (((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0), half)
}

/// One closed-loop episode as a picture: `base` is the episode's ground truth, `driven` the same
/// episode as driven (same agents, every pose per sim step, possibly more steps than `base`:
/// the closed loop appends a margin), `drivers` the agent ids that drove their plans, `outcomes`
/// their outcomes. Ground truth is drawn light (dashed in the driver's colour for drivers),
/// driven paths solid (thin grey for the others), each driver's end footprint filled and, if it
/// succeeded, a black dot at its goal; a collision is a red ✕ (at fault) or an orange ○ (not)
/// at the driver's pose then, with both parties' footprints outlined.
pub fn driven_paths(
    caption: &str,
    base: &GroundTruth,
    driven: &GroundTruth,
    drivers: &[usize],
    outcomes: &[Outcome],
    path: &Path,
) -> Result<()> {
    fonts()?;
    let e = err(path);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let area = root.titled(caption, (FONT, 24)).map_err(&e)?;
    // Pad the longer side so that the plotting area is square: equal spans, equal scale.
    let (w, h) = area.dim_in_pixel();
    let (pw, ph) = (w.saturating_sub(LABELS), h.saturating_sub(LABELS));
    let side = pw.min(ph);
    let pad = pw - side;
    let area = area.margin(0, ph - side, pad / 2, pad - pad / 2);
    let ((cx, cy), half) = window(base, driven);
    let mut chart = ChartBuilder::on(&area)
        .margin(16)
        .x_label_area_size(LABELS)
        .y_label_area_size(LABELS)
        .build_cartesian_2d((cx - half)..(cx + half), (cy - half)..(cy + half))
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .light_line_style(RGBColor(240, 240, 240))
        .draw()
        .map_err(&e)?;
    draw_paths(&mut chart, base, driven, drivers, outcomes).map_err(&e)?;
    draw_collisions(&mut chart, driven, outcomes).map_err(&e)?;
    legend(&mut chart).map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// Buildings, then every agent's paths, then each driver's end footprint and goal.
fn draw_paths<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    base: &GroundTruth,
    driven: &GroundTruth,
    drivers: &[usize],
    outcomes: &[Outcome],
) -> Drawn<DB> {
    let grey = RGBColor(215, 215, 215).filled();
    let boxes = base.building_boxes();
    chart.draw_series(
        boxes
            .iter()
            .map(|b| Polygon::new(b.corners().to_vec(), grey)),
    )?;
    let driven_of = |i: usize| driven.agents.get(i).map_or(&[][..], |d| &d.poses[..]);
    for (i, a) in base.agents.iter().enumerate().filter(|(_, a)| !a.is_static) {
        if let Some(k) = drivers.iter().position(|&d| d == a.id) {
            let style = colour(k).mix(0.45).stroke_width(2);
            chart.draw_series(DashedLineSeries::new(xy(&a.poses), 8, 6, style))?;
        } else {
            chart.draw_series([
                PathElement::new(xy(&a.poses), RGBColor(225, 225, 235).stroke_width(1)),
                PathElement::new(xy(driven_of(i)), RGBColor(150, 150, 150).stroke_width(1)),
            ])?;
        }
    }
    for (k, &id) in drivers.iter().enumerate() {
        let (Some(a), Some(d)) = (base.agents.get(id), driven.agents.get(id)) else {
            continue;
        };
        let c = colour(k);
        chart.draw_series([PathElement::new(xy(&d.poses), c.stroke_width(3))])?;
        let end = d.poses.last().map(|p| a.footprint(p).corners().to_vec());
        chart.draw_series(end.map(|c4| Polygon::new(c4, c.filled())))?;
        let success = outcomes.iter().any(|o| o.agent == id && o.success);
        let goal = a.poses.last().filter(|_| success);
        chart.draw_series(goal.map(|g| Circle::new((g.x, g.y), 4, BLACK.filled())))?;
    }
    Ok(())
}

/// Each driver's collision at its step (`time_s / dt`, clamped to the episode): both
/// footprints outlined, the mark on the driver's pose.
fn draw_collisions<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    driven: &GroundTruth,
    outcomes: &[Outcome],
) -> Drawn<DB> {
    let pose_at = |id: usize, step: usize| {
        let a = driven.agents.get(id)?;
        let p = a.poses.get(step.min(a.poses.len().checked_sub(1)?))?;
        Some((a, *p))
    };
    for o in outcomes {
        let Some(c) = o.collision else { continue };
        let step = (c.time_s / driven.dt).round().max(0.0) as usize;
        let Some((a, p)) = pose_at(o.agent, step) else {
            continue;
        };
        let other = pose_at(c.other, step).map(|(b, q)| b.footprint(&q));
        let boxes = std::iter::once(a.footprint(&p)).chain(other);
        chart.draw_series(boxes.map(|b| PathElement::new(outline(&b), BLACK.stroke_width(2))))?;
        if c.at_fault {
            chart.draw_series([cross((p.x, p.y))])?;
        } else {
            chart.draw_series([ring((p.x, p.y))])?;
        }
    }
    Ok(())
}

/// The at-fault mark: two short crossing lines, pixels around `at`.
fn cross<C, DB: DrawingBackend>(at: C) -> Cross<C, DB> {
    let style = AT_FAULT.stroke_width(3);
    EmptyElement::at(at)
        + PathElement::new(vec![(-8, -8), (8, 8)], style)
        + PathElement::new(vec![(-8, 8), (8, -8)], style)
}
type Cross<C, DB> = ComposedElement<C, DB, PathElement<Pixel>, PathElement<Pixel>>;

/// The not-at-fault mark: an open circle.
fn ring<C, DB: DrawingBackend>(at: C) -> Ring<C, DB> {
    let style = NOT_AT_FAULT.stroke_width(2);
    EmptyElement::at(at) + Circle::new((0, 0), 9, style) + Circle::new((0, 0), 8, style)
}
type Ring<C, DB> = ComposedElement<C, DB, Circle<Pixel, i32>, Circle<Pixel, i32>>;

/// The legend, upper left: one empty series per entry, each with its key.
fn legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Drawn<DB> {
    let none = std::iter::empty::<Circle<Point, i32>>;
    let dashed = colour(0).mix(0.45).stroke_width(2);
    let solid = colour(0).stroke_width(3);
    chart
        .draw_series(none())?
        .label("ground truth (dashed)")
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (8, 0)], dashed)
                + PathElement::new(vec![(13, 0), (20, 0)], dashed)
        });
    chart
        .draw_series(none())?
        .label("driven")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], solid));
    chart
        .draw_series(none())?
        .label("collision at fault ✕")
        .legend(|(x, y)| cross((x + 10, y)));
    chart
        .draw_series(none())?
        .label("not at fault ○")
        .legend(|(x, y)| ring((x + 10, y)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 16))
        .draw()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_scenario::{AgentKind, Building};
    use mate_sim::Agent;
    use mate_sim::drive::{Collision, CollisionKind, Comfort};

    /// A car at 10 m/s from `(x, y)` along `theta`, `steps` poses, parked after `stop`.
    fn car(id: usize, (x, y, theta): (f64, f64, f64), steps: usize, stop: usize) -> Agent {
        let (length, width) = AgentKind::Car.footprint();
        let at = |k: usize| k.min(stop) as f64;
        let poses =
            (0..steps).map(|k| Pose2::new(x + at(k) * theta.cos(), y + at(k) * theta.sin(), theta));
        Agent {
            id,
            kind: AgentKind::Car,
            group: "cars".into(),
            length,
            width,
            communicating: true,
            comm_rank: Some(id),
            is_static: false,
            arrival: Some(stop as f64 * 0.1),
            poses: poses.collect(),
        }
    }

    fn world(agents: Vec<Agent>) -> GroundTruth {
        let house = Building {
            center: [12.0, 12.0],
            length: 8.0,
            width: 6.0,
            heading: 0.3,
        };
        GroundTruth {
            scenario: "hand".into(),
            seed: 0,
            dt: 0.1,
            frame_dt: 0.5,
            t_past: 5,
            t_future: 5,
            radio_range: 60.0,
            n_com: vec![2],
            sensors: Default::default(),
            extent: Default::default(),
            agents,
            buildings: vec![house],
        }
    }

    #[test]
    fn a_collision_draws_a_png_of_the_size_with_a_red_cross() {
        let north = std::f64::consts::FRAC_PI_2;
        // Ground truth: car 1 crosses the junction after car 0; driven (with a margin of
        // steps), both reach it at 2 s and stay there.
        let base = world(vec![
            car(0, (-20.0, 0.0, 0.0), 41, 40),
            car(1, (0.0, -45.0, north), 71, 70),
        ]);
        let driven = world(vec![
            car(0, (-20.0, 0.0, 0.0), 90, 20),
            car(1, (0.0, -22.0, north), 90, 20),
        ]);
        let outcome = |agent, other, at_fault| Outcome {
            agent,
            collision: Some(Collision {
                time_s: 2.0,
                other,
                kind: if at_fault {
                    CollisionKind::ActiveFront
                } else {
                    CollisionKind::ActiveLateral
                },
                at_fault,
            }),
            success: false,
            route_completion: 0.5,
            time_to_goal_s: None,
            gt_arrival_s: Some(4.0),
            min_ttc_s: Some(0.0),
            comfort: Comfort::default(),
        };
        let outcomes = [outcome(0, 1, true), outcome(1, 0, false)];
        let dir = std::env::temp_dir().join(format!("mate-paths-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("paths.png");
        driven_paths("two cars", &base, &driven, &[0, 1], &outcomes, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();

        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), SIZE);
        // Red only where the ✕ is, the middle of the picture (the legend's is in a corner).
        let (w, n) = (info.width as usize, info.color_type.samples());
        let pixels = buf[..info.buffer_size()].chunks(n).enumerate();
        let middle = |i: usize| (300..700).contains(&(i % w)) && (300..700).contains(&(i / w));
        let red = pixels
            .filter(|(i, px)| middle(*i) && px[0] > 200 && px[1] < 40 && px[2] < 40)
            .count();
        assert!(red > 20, "{red} red pixels: no ✕");
    }
}
