//! A forecaster without a network: the objects of the vehicle's own lidar history, tracked
//! ([`crate::tracker`]) and rolled out over the T⁺ future frames at the velocity the track
//! filter estimated, spread along their heading over the speed changes its uncertainty and the
//! traffic's accelerations allow. It reads the forecaster's own input tensor (the History: T⁻
//! lidar rasters and the vehicle's own footprint, each aligned to the current frame), so it
//! runs wherever the network does and sees exactly what the network sees.
//!
//! Every raster of the input is in the current frame, a frame fixed in the world, so the
//! tracker runs on them as on world rasters. The vehicle's own future is its footprints'
//! motion (the last frame's displacement and turn) held on. A moving track (over
//! [`KinematicParams::moving_speed`]) is drawn as a car box along its velocity, placed behind
//! the faces the lidar saw; a still one as the cells it was seen as. Occupancy of a cell is
//! the probability mass of the track's positions that cover it: five positions along its
//! heading, at −2 … 2 sigmas of the spread, with normal weights.

use crate::tracker::{Track, Tracker, TrackerParams};
use mate_planner::forecast::Forecast;
use mate_wire::defaults::T_FUTURE;
use mate_wire::history::input_channels;
use mate_wire::{BevGrid, Class, Pose2};

/// The version of what the tracker and the roll-out draw. The evaluation's stores and
/// exchange caches know the kinematic and combined forecasters by it (with the network's
/// hash for the combined one), so bump it whenever a change here or in `tracker` changes a
/// forecast: entries of an earlier version are then computed again, not replayed.
pub const VERSION: u32 = 1;

/// What the roll-out assumes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KinematicParams {
    /// Largest speed change of the traffic, m/s²: the spread a track's position gains.
    pub accel: f64,
    /// Tracks at least this fast are vehicles in motion, m/s.
    pub moving_speed: f64,
    /// The box a moving track is drawn as, metres.
    pub car_length: f64,
    pub car_width: f64,
    /// A still track whose outline is at least this long is a vehicle, drawn as the box along
    /// its outline's principal axis; a shorter one is drawn as its cells, metres.
    pub min_vehicle_m: f64,
}

impl Default for KinematicParams {
    fn default() -> Self {
        Self {
            accel: 3.0,
            moving_speed: 1.0,
            car_length: 4.5,
            car_width: 1.8,
            min_vehicle_m: 1.5,
        }
    }
}

/// The forecaster: the input tensor's geometry and the roll-out's assumptions.
#[derive(Clone, Debug)]
pub struct Kinematic {
    grid: BevGrid,
    t_past: usize,
    frame_dt: f64,
    params: KinematicParams,
    tracker: TrackerParams,
}

/// Sigmas of the five positions a track is drawn at, and their weights.
const SAMPLES: [(f64, f64); 5] = [
    (-2.0, 0.054),
    (-1.0, 0.244),
    (0.0, 0.404),
    (1.0, 0.244),
    (2.0, 0.054),
];

impl Kinematic {
    pub fn new(grid: BevGrid, t_past: usize, frame_dt: f64) -> Self {
        Self {
            grid,
            t_past,
            frame_dt,
            params: KinematicParams::default(),
            tracker: TrackerParams::default(),
        }
    }

    /// The tracks after the input's T⁻ frames, in the current frame.
    pub fn tracks(&self, input: &[f32]) -> Vec<Track> {
        let cells = self.grid.cells();
        let origin = Pose2::default();
        let mut tracker = Tracker::new(self.tracker);
        let mut hits = vec![0u8; cells];
        for k in 0..self.t_past {
            let plane = &input[2 * k * cells..(2 * k + 1) * cells];
            for (h, &v) in hits.iter_mut().zip(plane) {
                *h = u8::from(v > 0.5);
            }
            tracker.update(&self.grid, &origin, &hits, self.frame_dt);
        }
        tracker.tracks().to_vec()
    }

    /// The vehicle's own displacement over the last input frame, in the current frame: from
    /// its footprint's centre one frame before to now.
    fn own_motion(&self, input: &[f32]) -> (f64, f64) {
        let cells = self.grid.cells();
        let s = self.grid.size;
        let centre = |k: usize| {
            let plane = &input[(2 * k + 1) * cells..(2 * k + 2) * cells];
            let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
            for (i, _) in plane.iter().enumerate().filter(|(_, v)| **v > 0.5) {
                let (x, y) = self.grid.cell_center(i / s, i % s);
                (sx, sy, n) = (sx + x, sy + y, n + 1.0);
            }
            (n > 0.0).then(|| (sx / n, sy / n))
        };
        let last = self.t_past - 1;
        match (centre(last), last.checked_sub(1).and_then(centre)) {
            (Some(now), Some(before)) => (now.0 - before.0, now.1 - before.1),
            _ => (0.0, 0.0),
        }
    }

    /// The forecast's planes [T⁺][3][S][S] from `input`.
    fn roll_out(&self, input: &[f32]) -> Vec<f32> {
        let cells = self.grid.cells();
        let s = self.grid.size;
        let tracks = self.tracks(input);
        let (dx, dy) = self.own_motion(input);
        let mut out = vec![0f32; T_FUTURE * 3 * cells];
        let mut mask = vec![0u8; cells];
        let mut allo = vec![0f32; cells];
        for t in 0..T_FUTURE {
            let tau = (t + 1) as f64 * self.frame_dt;
            allo.fill(0.0);
            for track in &tracks {
                self.draw(track, tau, &mut mask, &mut allo);
            }
            // The vehicle's own footprint, moved on by its last frame's displacement per frame.
            mask.fill(0);
            let steps = (t + 1) as f64;
            let footprint = &input[(2 * self.t_past - 1) * cells..2 * self.t_past * cells];
            for (i, _) in footprint.iter().enumerate().filter(|(_, v)| **v > 0.5) {
                let (x, y) = self.grid.cell_center(i / s, i % s);
                if let Some((r, c)) = self.grid.cell_of(x + dx * steps, y + dy * steps) {
                    mask[r * s + c] = 1;
                }
            }
            let base = t * 3 * cells;
            for i in 0..cells {
                let e = f32::from(mask[i]);
                let a = allo[i].min(1.0 - e);
                out[base + Class::Ego as usize * cells + i] = e;
                out[base + Class::Allo as usize * cells + i] = a;
                out[base + Class::Null as usize * cells + i] = 1.0 - e - a;
            }
        }
        out
    }

    /// Adds `track`'s occupancy `tau` seconds on into `allo`.
    fn draw(&self, track: &Track, tau: f64, mask: &mut [u8], allo: &mut [f32]) {
        let (x, y) = track.position();
        let (vx, vy) = track.velocity();
        let speed = track.speed();
        let moving = speed >= self.params.moving_speed;
        let axis = if moving {
            Some((vx / speed, vy / speed))
        } else {
            principal_axis(&track.points, self.params.min_vehicle_m)
        };
        let Some((ux, uy)) = axis else {
            // Too small for a vehicle (a pedestrian): the cells it was seen in and their
            // neighbours, moved on at its velocity.
            let s = self.grid.size as i64;
            for &(px, py) in &track.points {
                let Some((r, c)) = self.grid.cell_of(px + vx * tau, py + vy * tau) else {
                    continue;
                };
                for (dr, dc) in [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)] {
                    let (r, c) = (r as i64 + dr, c as i64 + dc);
                    if (0..s).contains(&r) && (0..s).contains(&c) {
                        allo[(r * s + c) as usize] = 1.0;
                    }
                }
            }
            return;
        };
        let heading = uy.atan2(ux);
        let (along, across) = self.box_offset(track, (x, y), (ux, uy));
        let spread = if moving {
            (track.position_sigma().powi(2)
                + (track.speed_sigma() * tau).powi(2)
                + (self.params.accel * tau * tau / 4.0).powi(2))
            .sqrt()
        } else {
            0.0
        };
        for (k, weight) in SAMPLES {
            let d = speed * tau + k * spread + along;
            let centre = Pose2::new(x + ux * d - uy * across, y + uy * d + ux * across, heading);
            mask.fill(0);
            self.grid.fill_box(
                &centre,
                self.params.car_length,
                self.params.car_width,
                1,
                mask,
            );
            for (a, &m) in allo.iter_mut().zip(mask.iter()) {
                if m != 0 {
                    *a += weight as f32;
                }
            }
        }
    }

    /// Where a car box's centre lies from the centroid of the faces the lidar saw, along and
    /// across its heading `u`: behind those faces, as seen from the sensor (the origin).
    fn box_offset(&self, track: &Track, (x, y): (f64, f64), (ux, uy): (f64, f64)) -> (f64, f64) {
        let (hl, hw) = (self.params.car_length / 2.0, self.params.car_width / 2.0);
        let span = |f: &dyn Fn(f64, f64) -> f64| {
            track
                .points
                .iter()
                .map(|&(px, py)| f(px - x, py - y))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                })
        };
        let (a_lo, a_hi) = span(&|dx, dy| dx * ux + dy * uy);
        let (c_lo, c_hi) = span(&|dx, dy| -dx * uy + dy * ux);
        // The sensor's side of the centroid, along and across: the seen faces are the box's
        // boundary on that side, and the box extends away from it.
        let (sa, sc) = (-x * ux - y * uy, x * uy - y * ux);
        let along = if sa < 0.0 { a_lo + hl } else { a_hi - hl };
        let across = if sc < 0.0 { c_lo + hw } else { c_hi - hw };
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        (finite(along), finite(across))
    }
}

/// The direction of the longest spread of `points` (a unit vector), if they span at least
/// `min_m` along it.
fn principal_axis(points: &[(f64, f64)], min_m: f64) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for &(x, y) in points {
        let (dx, dy) = (x - mx, y - my);
        (sxx, sxy, syy) = (sxx + dx * dx, sxy + dx * dy, syy + dy * dy);
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (uy, ux) = angle.sin_cos();
    let along = points.iter().map(|&(x, y)| (x - mx) * ux + (y - my) * uy);
    let (lo, hi) = along.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    (hi - lo >= min_m).then_some((ux, uy))
}

#[derive(Debug, thiserror::Error)]
pub enum KinematicError {
    #[error("forecaster input has {got} values, expected {expected}")]
    InputSize { got: usize, expected: usize },
    #[error(transparent)]
    Forecast(#[from] mate_planner::Error),
}

impl Kinematic {
    /// The forecast P [T⁺][3][S][S] from the input tensor (the History of T⁻ frames).
    pub fn predict(&self, input: &[f32]) -> Result<Forecast, KinematicError> {
        self.check(input)?;
        Ok(Forecast::new(self.grid, self.roll_out(input))?)
    }

    /// The prior planes a network reads beside the History ([`crate::prior`]): the
    /// roll-out's probability of another agent in each cell, [T⁺][S][S], into `out`.
    pub fn allo_planes(&self, input: &[f32], out: &mut [f32]) -> Result<(), KinematicError> {
        self.check(input)?;
        let cells = self.grid.cells();
        let expected = T_FUTURE * cells;
        if out.len() != expected {
            return Err(KinematicError::InputSize {
                got: out.len(),
                expected,
            });
        }
        let p = self.roll_out(input);
        for t in 0..T_FUTURE {
            let allo = (t * 3 + Class::Allo as usize) * cells;
            out[t * cells..(t + 1) * cells].copy_from_slice(&p[allo..allo + cells]);
        }
        Ok(())
    }

    fn check(&self, input: &[f32]) -> Result<(), KinematicError> {
        let expected = input_channels(self.t_past) * self.grid.cells();
        if input.len() != expected {
            return Err(KinematicError::InputSize {
                got: input.len(),
                expected,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::defaults::{FRAME_DT, T_PAST};
    use mate_wire::history::History;

    /// The History of a vehicle at rest at the origin that saw a car cross 12 m ahead at
    /// 8 m/s, its near face only.
    fn crossing_history(grid: &BevGrid) -> History {
        let mut h = History::new(*grid, T_PAST, 4.5, 1.8);
        let ego = Pose2::default();
        for k in 0..T_PAST {
            let mut hits = vec![0u8; grid.cells()];
            let y = -14.0 + 4.0 * k as f64;
            // The car's near face (x = 11.1 m, the side toward the ego) along its length.
            let mut face = vec![0u8; grid.cells()];
            grid.fill_box(&Pose2::new(11.35, y, 0.0), 0.5, 4.5, 1, &mut face);
            for (h, f) in hits.iter_mut().zip(&face) {
                *h |= f;
            }
            h.push(ego, &hits);
        }
        h
    }

    #[test]
    fn a_parked_car_is_a_box_behind_its_face_and_a_pedestrian_its_cells() {
        let grid = BevGrid::default();
        let mut history = History::new(grid, T_PAST, 4.5, 1.8);
        let mut hits = vec![0u8; grid.cells()];
        // The near side of a car parked along x, 8 m to the left (its side at y = 7.1), and a
        // pedestrian's returns 10 m ahead.
        grid.fill_box(&Pose2::new(5.0, 7.35, 0.0), 4.5, 0.5, 1, &mut hits);
        grid.fill_box(&Pose2::new(10.0, -3.0, 0.0), 0.5, 0.5, 1, &mut hits);
        for _ in 0..T_PAST {
            history.push(Pose2::default(), &hits);
        }
        let mut input = vec![0f32; input_channels(T_PAST) * grid.cells()];
        history.write_input(&mut input);
        let forecast = Kinematic::new(grid, T_PAST, FRAME_DT)
            .predict(&input)
            .unwrap();
        let allo = forecast.plane(T_FUTURE - 1, Class::Allo);
        let at = |x: f64, y: f64| {
            let (r, c) = grid.cell_of(x, y).unwrap();
            allo[r * grid.size + c]
        };
        // The car's far side (y = 8.9) is drawn, though no beam reached it; not beyond.
        assert!(at(5.0, 8.0) > 0.5 && at(5.0, 8.6) > 0.5, "{}", at(5.0, 8.6));
        assert!(at(5.0, 9.6) < 0.5 && at(5.0, 6.4) < 0.5);
        assert!(at(10.0, -3.0) > 0.5 && at(10.0, -4.5) < 0.5);
    }

    #[test]
    fn a_crossing_car_is_forecast_on_at_its_speed_behind_its_seen_face() {
        let grid = BevGrid::default();
        let history = crossing_history(&grid);
        let mut input = vec![0f32; input_channels(T_PAST) * grid.cells()];
        history.write_input(&mut input);
        let k = Kinematic::new(grid, T_PAST, FRAME_DT);
        let forecast = k.predict(&input).unwrap();
        // Now at y = 2 (the last frame); 1 s on at y = 10, the box x from 11.1 to 12.9.
        let t = 1;
        let allo = forecast.plane(t, Class::Allo);
        let at = |x: f64, y: f64| {
            let (r, c) = grid.cell_of(x, y).unwrap();
            allo[r * grid.size + c]
        };
        assert!(at(12.0, 10.0) > 0.5, "{}", at(12.0, 10.0));
        assert!(at(12.0, 2.0) < 0.1, "{}", at(12.0, 2.0));
        assert!(at(12.0, -6.0) < 0.1);
        // The ego stood: its own box stays at the origin; probabilities sum to 1.
        let ego = forecast.plane(t, Class::Ego);
        let (r, c) = grid.cell_of(0.0, 0.0).unwrap();
        assert_eq!(ego[r * grid.size + c], 1.0);
        let null = forecast.plane(t, Class::Null);
        for i in 0..grid.cells() {
            let sum = null[i] + ego[i] + allo[i];
            assert!((sum - 1.0).abs() < 1e-5 && allo[i] >= 0.0, "{i}: {sum}");
        }
    }
}
