//! A PNG of one frame, what a user looks at first to trust the simulator. Left: the world
//! (buildings grey, every footprint with its id and a heading tick, straight routes faint, the
//! chosen agent's lidar rays and returns in red with its range circle). Right, top: that
//! agent's BEV lidar raster (returns black, its own footprint pale red for orientation);
//! bottom: its BEV segmentation (ego red, allo blue). Footprint colours: the chosen agent red,
//! communicating agents blue, silent ones grey; static agents are drawn darker.

use crate::groundtruth::GroundTruth;
use crate::sensors::{Observation, render_observation};
use mate_scenario::Extent;
use mate_wire::Class;
use std::path::Path;
use tiny_skia::{
    Color, FillRule, Paint, PathBuilder, Pixmap, PremultipliedColorU8, Rect, Stroke, Transform,
};

const WORLD_PX: f64 = 800.0;
const CELL_PX: usize = 3;
const MARGIN: usize = 16;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("agent {agent} does not exist (the scenario has {count} agents)")]
    NoAgent { agent: usize, count: usize },
    #[error("frame {frame} does not exist (the episode has frames 0..={last})")]
    NoFrame { frame: usize, last: usize },
    #[error("the image would be empty")]
    Empty,
    #[error("{path}: cannot write PNG: {message}")]
    Write { path: String, message: String },
}

/// Draws frame `frame` with `agent`'s sensors.
pub fn render(gt: &GroundTruth, agent: usize, frame: usize) -> Result<Pixmap, RenderError> {
    if agent >= gt.agents.len() {
        return Err(RenderError::NoAgent {
            agent,
            count: gt.agents.len(),
        });
    }
    if frame >= gt.frames() {
        return Err(RenderError::NoFrame {
            frame,
            last: gt.frames() - 1,
        });
    }
    let view = WorldView::new(gt.extent);
    let layout = Layout::new(&view, gt.sensors.raster.size);
    let mut pm = Pixmap::new(layout.width, layout.height).ok_or(RenderError::Empty)?;
    pm.fill(Color::WHITE);
    let obs = render_observation(gt, agent, frame);
    draw_map(&mut pm, &view, gt);
    draw_routes(&mut pm, &view, gt);
    let returns = draw_lidar(&mut pm, &view, &obs, gt.sensors.lidar.range);
    draw_footprints(&mut pm, &view, gt, agent, frame);
    for &(x, y) in &returns {
        let (px, py) = view.px(x, y);
        if let Some(rect) = Rect::from_xywh(px - 1.5, py - 1.5, 3.0, 3.0) {
            pm.fill_rect(rect, &paint(200, 0, 0, 255), Transform::identity(), None);
        }
    }
    draw_panels(&mut pm, &layout, &obs, agent, frame);
    Ok(pm)
}

/// The world panel's mapping from world metres (y up) to pixels (y down), the extent's
/// longer side `WORLD_PX` pixels.
struct WorldView {
    extent: Extent,
    scale: f64,
}

impl WorldView {
    fn new(extent: Extent) -> Self {
        let e = extent;
        let scale = WORLD_PX / (e.max[0] - e.min[0]).max(e.max[1] - e.min[1]);
        Self { extent, scale }
    }

    fn px(&self, x: f64, y: f64) -> (f32, f32) {
        let e = &self.extent;
        (
            ((x - e.min[0]) * self.scale) as f32,
            ((e.max[1] - y) * self.scale) as f32,
        )
    }

    /// The closed polygon through `pts`, world metres.
    fn polygon(&self, pts: &[(f64, f64)]) -> Option<tiny_skia::Path> {
        let mut pb = PathBuilder::new();
        for (i, &(x, y)) in pts.iter().enumerate() {
            let (px, py) = self.px(x, y);
            if i == 0 {
                pb.move_to(px, py)
            } else {
                pb.line_to(px, py)
            }
        }
        pb.close();
        pb.finish()
    }

    fn line(&self, a: (f64, f64), b: (f64, f64)) -> Option<tiny_skia::Path> {
        let mut pb = PathBuilder::new();
        let (ax, ay) = self.px(a.0, a.1);
        let (bx, by) = self.px(b.0, b.1);
        pb.move_to(ax, ay);
        pb.line_to(bx, by);
        pb.finish()
    }
}

/// The image: the world panel on the left, the two egocentric panels stacked on the right.
struct Layout {
    world_w: u32,
    world_h: u32,
    width: u32,
    height: u32,
    /// Cells per side of the egocentric rasters.
    cells: usize,
}

impl Layout {
    fn new(view: &WorldView, cells: usize) -> Self {
        let e = &view.extent;
        let panel = cells * CELL_PX;
        let world_w = ((e.max[0] - e.min[0]) * view.scale).ceil() as u32;
        let world_h = ((e.max[1] - e.min[1]) * view.scale).ceil() as u32;
        Self {
            world_w,
            world_h,
            width: world_w + (panel + 2 * MARGIN) as u32,
            height: world_h.max((2 * panel + 3 * MARGIN) as u32),
            cells,
        }
    }
}

fn paint(r: u8, g: u8, b: u8, a: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(r, g, b, a);
    p.anti_alias = true;
    p
}

fn thin() -> Stroke {
    Stroke {
        width: 1.0,
        ..Stroke::default()
    }
}

/// The extent's outline and the buildings.
fn draw_map(pm: &mut Pixmap, view: &WorldView, gt: &GroundTruth) {
    let e = &view.extent;
    if let Some(p) = view.polygon(&[
        (e.min[0], e.min[1]),
        (e.max[0], e.min[1]),
        (e.max[0], e.max[1]),
        (e.min[0], e.max[1]),
    ]) {
        pm.stroke_path(
            &p,
            &paint(160, 160, 160, 255),
            &thin(),
            Transform::identity(),
            None,
        );
    }
    for b in gt.building_boxes() {
        if let Some(p) = view.polygon(&b.corners()) {
            pm.fill_path(
                &p,
                &paint(176, 176, 176, 255),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
}

/// Every mobile agent's straight route, start to goal.
fn draw_routes(pm: &mut Pixmap, view: &WorldView, gt: &GroundTruth) {
    for a in gt.agents.iter().filter(|a| !a.is_static) {
        let (s, g) = (a.poses[0], a.poses[a.poses.len() - 1]);
        if let Some(p) = view.line((s.x, s.y), (g.x, g.y)) {
            pm.stroke_path(
                &p,
                &paint(215, 215, 215, 255),
                &thin(),
                Transform::identity(),
                None,
            );
        }
    }
}

/// The chosen agent's range circle and the rays that hit something; returns the hit points,
/// drawn later on top of the footprints.
fn draw_lidar(pm: &mut Pixmap, view: &WorldView, obs: &Observation, range: f64) -> Vec<(f64, f64)> {
    let me = obs.pose;
    let circle: Vec<(f64, f64)> = (0..96)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 96.0;
            (me.x + range * a.cos(), me.y + range * a.sin())
        })
        .collect();
    if let Some(p) = view.polygon(&circle) {
        pm.stroke_path(
            &p,
            &paint(240, 150, 150, 255),
            &thin(),
            Transform::identity(),
            None,
        );
    }
    let beams = obs.scan.len();
    let mut returns = Vec::new();
    for (i, &r) in obs.scan.iter().enumerate() {
        let a = me.theta + i as f64 * std::f64::consts::TAU / beams as f64;
        let end = (me.x + r as f64 * a.cos(), me.y + r as f64 * a.sin());
        if (r as f64) < range {
            returns.push(end);
            if let Some(p) = view.line((me.x, me.y), end) {
                pm.stroke_path(
                    &p,
                    &paint(230, 40, 40, 40),
                    &thin(),
                    Transform::identity(),
                    None,
                );
            }
        }
    }
    returns
}

/// Every footprint at `frame` with its heading tick and id: `agent` red, communicating agents
/// blue, silent ones grey, static ones darker.
fn draw_footprints(
    pm: &mut Pixmap,
    view: &WorldView,
    gt: &GroundTruth,
    agent: usize,
    frame: usize,
) {
    let max_com = gt.n_com.iter().copied().max().unwrap_or(0);
    for (j, a) in gt.agents.iter().enumerate() {
        let pose = gt.pose_at_frame(j, frame);
        let fp = a.footprint(&pose);
        let (r, g, b) = if j == agent {
            (214, 39, 40)
        } else if a.comm_rank.is_some_and(|r| r < max_com) {
            (31, 119, 180)
        } else {
            (127, 127, 127)
        };
        let shade = |c: u8| if a.is_static { c / 2 } else { c };
        if let Some(p) = view.polygon(&fp.corners()) {
            pm.fill_path(
                &p,
                &paint(shade(r), shade(g), shade(b), 220),
                FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
        let front = pose.transform_point(a.length / 2.0 + 1.0, 0.0);
        if let Some(p) = view.line((pose.x, pose.y), front) {
            pm.stroke_path(
                &p,
                &paint(0, 0, 0, 255),
                &thin(),
                Transform::identity(),
                None,
            );
        }
        let (px, py) = view.px(pose.x + fp.radius, pose.y + fp.radius);
        draw_number(pm, px as i64 + 2, py as i64 - 6, j, [0, 0, 0]);
    }
}

/// The egocentric panels: the lidar raster above the segmentation, labelled with the agent
/// and the frame. Drawn on a clean strip, since buildings may reach past the extent.
fn draw_panels(pm: &mut Pixmap, layout: &Layout, obs: &Observation, agent: usize, frame: usize) {
    let Layout {
        world_w,
        world_h,
        width,
        height,
        cells,
    } = *layout;
    let white = paint(255, 255, 255, 255);
    if let Some(strip) =
        Rect::from_xywh(world_w as f32, 0.0, (width - world_w) as f32, height as f32)
    {
        pm.fill_rect(strip, &white, Transform::identity(), None);
    }
    if world_h < height
        && let Some(strip) = Rect::from_xywh(
            0.0,
            world_h as f32,
            world_w as f32,
            (height - world_h) as f32,
        )
    {
        pm.fill_rect(strip, &white, Transform::identity(), None);
    }
    let x0 = world_w as usize + MARGIN;
    let hits_color = |i: usize| match (obs.hits[i], obs.segmentation[i]) {
        (1, _) => [0, 0, 0],
        (_, c) if c == Class::Ego as u8 => [250, 200, 200],
        _ => [255, 255, 255],
    };
    draw_raster(pm, x0, MARGIN, cells, &hits_color);
    let seg_color = |i: usize| match obs.segmentation[i] {
        c if c == Class::Ego as u8 => [214, 39, 40],
        c if c == Class::Allo as u8 => [31, 119, 180],
        _ => [255, 255, 255],
    };
    draw_raster(pm, x0, 2 * MARGIN + cells * CELL_PX, cells, &seg_color);
    draw_number(pm, x0 as i64, 2, agent, [214, 39, 40]);
    draw_number(pm, x0 as i64 + 40, 2, frame, [0, 0, 0]);
}

/// Renders and writes a PNG.
pub fn render_png(
    gt: &GroundTruth,
    agent: usize,
    frame: usize,
    path: &Path,
) -> Result<(), RenderError> {
    let pm = render(gt, agent, frame)?;
    pm.save_png(path).map_err(|e| RenderError::Write {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

fn put(pm: &mut Pixmap, x: i64, y: i64, rgb: [u8; 3]) {
    let (w, h) = (pm.width() as i64, pm.height() as i64);
    if x < 0 || y < 0 || x >= w || y >= h {
        return;
    }
    if let Some(c) = PremultipliedColorU8::from_rgba(rgb[0], rgb[1], rgb[2], 255) {
        pm.pixels_mut()[(y * w + x) as usize] = c;
    }
}

/// A raster of `size`² cells, `CELL_PX` pixels each, with a grey border.
fn draw_raster(
    pm: &mut Pixmap,
    x0: usize,
    y0: usize,
    size: usize,
    color: &dyn Fn(usize) -> [u8; 3],
) {
    for r in 0..size {
        for c in 0..size {
            let rgb = color(r * size + c);
            for dy in 0..CELL_PX {
                for dx in 0..CELL_PX {
                    put(
                        pm,
                        (x0 + c * CELL_PX + dx) as i64,
                        (y0 + r * CELL_PX + dy) as i64,
                        rgb,
                    );
                }
            }
        }
    }
    let n = (size * CELL_PX) as i64;
    for k in -1..=n {
        for (x, y) in [(k, -1), (k, n), (-1, k), (n, k)] {
            put(pm, x0 as i64 + x, y0 as i64 + y, [150, 150, 150]);
        }
    }
}

/// 3×5 pixel digits, scaled ×2: enough to label agent ids and the frame without a font.
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b010, 0b010, 0b010],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

fn draw_number(pm: &mut Pixmap, x: i64, y: i64, n: usize, rgb: [u8; 3]) {
    for (k, ch) in n.to_string().bytes().enumerate() {
        let glyph = DIGITS[(ch - b'0') as usize];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..3 {
                if bits & (0b100 >> col) != 0 {
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        put(
                            pm,
                            x + k as i64 * 8 + col * 2 + dx,
                            y + row as i64 * 2 + dy,
                            rgb,
                        );
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_scenario::Scenario;

    #[test]
    fn renders_and_rejects_bad_indices() {
        let text = "
timing: {duration: 10}
map: {buildings: [{center: [0, 12], size: [6, 4]}]}
groups:
  - {name: a, kind: car, speed: [5, 8], start: {point: [-20, 0]}, goal: {point: [20, 0]}}
  - {name: b, kind: truck, static: true, start: {point: [0, -8]}}
";
        let gt = GroundTruth::generate(&Scenario::from_str(text, "r.yaml").unwrap(), 0).unwrap();
        let pm = render(&gt, 0, 4).unwrap();
        assert_eq!(pm.width(), 800 + 288 + 32);
        // Some pixel is the chosen agent's red, some the building grey.
        let has = |rgb: [u8; 3]| {
            pm.pixels()
                .iter()
                .any(|p| [p.red(), p.green(), p.blue()] == rgb)
        };
        assert!(has([214, 39, 40]) && has([176, 176, 176]) && has([0, 0, 0]));
        assert!(matches!(
            render(&gt, 2, 0),
            Err(RenderError::NoAgent { .. })
        ));
        assert!(matches!(
            render(&gt, 0, 99),
            Err(RenderError::NoFrame { .. })
        ));
    }
}
