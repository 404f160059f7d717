//! A tracker of what the vehicle's lidar sees, from its own sensing only: each frame's lidar-hit
//! raster and its own pose, never the ground truth. It finds the objects (clusters of
//! neighbouring hit cells), associates them with its tracks across frames (nearest first,
//! within a gate around each track's prediction) and filters each track's world position and
//! velocity with a constant-velocity Kalman filter. A track unseen for a few frames (occluded)
//! coasts on its prediction and is picked up again where it reappears. Deterministic.
//!
//! The routes of the simulator's vehicles are straight, so a constant-velocity model is the
//! kinematics they have; a turning object is followed with the lag its process noise allows.

use mate_wire::{BevGrid, Pose2};
use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};

/// What the tracker assumes about the objects and the lidar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerParams {
    /// Gate around a moving track's predicted position, metres.
    pub gate_m: f64,
    /// Gate around a track seen once (its velocity unknown): as far as an object can move
    /// in one frame, metres.
    pub first_gate_m: f64,
    /// Frames a track may go unseen before it is dropped.
    pub max_missed: usize,
    /// White-acceleration process noise, m/s² (one sigma).
    pub accel_sigma: f64,
    /// Measurement noise of a cluster's centroid, metres (one sigma): the visible faces
    /// change with the viewpoint.
    pub centroid_sigma: f64,
    /// Initial speed uncertainty of a new track, m/s (one sigma).
    pub speed_sigma: f64,
    /// Clusters longer than this are structure (a building's wall), not an object, metres.
    pub max_extent_m: f64,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            gate_m: 3.0,
            first_gate_m: 10.0,
            max_missed: 3,
            accel_sigma: 3.0,
            centroid_sigma: 0.5,
            speed_sigma: 8.0,
            max_extent_m: 10.0,
        }
    }
}

/// One object as the tracker holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub id: u32,
    /// World x, y (m) and vx, vy (m/s).
    pub state: Vector4<f64>,
    pub covariance: Matrix4<f64>,
    /// Frames it was associated with a cluster.
    pub seen: usize,
    /// Frames since it was last seen (0: seen this frame).
    pub missed: usize,
    /// The world points (cell centres) of the cluster it was last seen as.
    pub points: Vec<(f64, f64)>,
}

impl Track {
    pub fn position(&self) -> (f64, f64) {
        (self.state[0], self.state[1])
    }

    pub fn velocity(&self) -> (f64, f64) {
        (self.state[2], self.state[3])
    }

    pub fn speed(&self) -> f64 {
        self.state[2].hypot(self.state[3])
    }

    /// One sigma of the speed estimate along the track's heading, m/s (of the speed's
    /// magnitude where it stands still).
    pub fn speed_sigma(&self) -> f64 {
        let p = self.covariance.fixed_view::<2, 2>(2, 2);
        let (vx, vy) = self.velocity();
        let v = vx.hypot(vy);
        if v < 1e-6 {
            return (p[(0, 0)] + p[(1, 1)]).max(0.0).sqrt();
        }
        let u = Vector2::new(vx / v, vy / v);
        (u.transpose() * p * u)[(0, 0)].max(0.0).sqrt()
    }

    /// One sigma of the position estimate (the larger axis), metres.
    pub fn position_sigma(&self) -> f64 {
        let p = self.covariance.fixed_view::<2, 2>(0, 0);
        p.symmetric_eigenvalues().max().max(0.0).sqrt()
    }
}

/// A cluster of hit cells in world coordinates.
#[derive(Clone, Debug)]
struct Cluster {
    centroid: (f64, f64),
    points: Vec<(f64, f64)>,
}

/// The tracks of one vehicle, updated once per frame.
#[derive(Clone, Debug)]
pub struct Tracker {
    params: TrackerParams,
    tracks: Vec<Track>,
    next_id: u32,
}

impl Tracker {
    pub fn new(params: TrackerParams) -> Self {
        Self {
            params,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    pub fn clear(&mut self) {
        self.tracks.clear();
        self.next_id = 0;
    }

    /// Every track: seen this frame, or coasting for at most `max_missed` frames.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Takes one frame: the vehicle at `pose` (world) saw `hits` (its lidar raster on `grid`),
    /// `dt` seconds after the previous frame.
    pub fn update(&mut self, grid: &BevGrid, pose: &Pose2, hits: &[u8], dt: f64) {
        let clusters = clusters(grid, pose, hits, self.params.max_extent_m);
        for t in &mut self.tracks {
            predict(t, dt, self.params.accel_sigma);
        }
        // Every (track, cluster) pair within its gate: tracks with a velocity first (their
        // gate is tight), then those seen once; nearest first within each.
        let mut pairs: Vec<(bool, f64, usize, usize)> = Vec::new();
        for (ti, t) in self.tracks.iter().enumerate() {
            let once = t.seen <= 1;
            let gate = if once {
                self.params.first_gate_m
            } else {
                self.params.gate_m
            };
            for (ci, c) in clusters.iter().enumerate() {
                let d = (c.centroid.0 - t.state[0]).hypot(c.centroid.1 - t.state[1]);
                if d <= gate {
                    pairs.push((once, d, ti, ci));
                }
            }
        }
        pairs.sort_by(|a, b| {
            (a.0.cmp(&b.0))
                .then(a.1.total_cmp(&b.1))
                .then(a.2.cmp(&b.2))
                .then(a.3.cmp(&b.3))
        });
        let mut track_taken = vec![false; self.tracks.len()];
        let mut cluster_taken = vec![false; clusters.len()];
        for (_, _, ti, ci) in pairs {
            if track_taken[ti] || cluster_taken[ci] {
                continue;
            }
            track_taken[ti] = true;
            cluster_taken[ci] = true;
            let t = &mut self.tracks[ti];
            correct(t, clusters[ci].centroid, self.params.centroid_sigma);
            t.seen += 1;
            t.missed = 0;
            t.points = clusters[ci].points.clone();
        }
        for (t, taken) in self.tracks.iter_mut().zip(&track_taken) {
            if !taken {
                t.missed += 1;
            }
        }
        let max_missed = self.params.max_missed;
        self.tracks.retain(|t| t.missed <= max_missed);
        for (c, taken) in clusters.into_iter().zip(cluster_taken) {
            if !taken {
                let track = self.new_track(c);
                self.tracks.push(track);
            }
        }
    }

    fn new_track(&mut self, c: Cluster) -> Track {
        let (p, v) = (
            self.params.centroid_sigma.powi(2),
            self.params.speed_sigma.powi(2),
        );
        let id = self.next_id;
        self.next_id += 1;
        Track {
            id,
            state: Vector4::new(c.centroid.0, c.centroid.1, 0.0, 0.0),
            covariance: Matrix4::from_diagonal(&Vector4::new(p, p, v, v)),
            seen: 1,
            missed: 0,
            points: c.points,
        }
    }
}

/// The constant-velocity prediction over `dt`, with white-acceleration noise.
fn predict(t: &mut Track, dt: f64, accel_sigma: f64) {
    let mut f = Matrix4::identity();
    f[(0, 2)] = dt;
    f[(1, 3)] = dt;
    let q = accel_sigma.powi(2);
    let (a, b, c) = (dt.powi(4) / 4.0 * q, dt.powi(3) / 2.0 * q, dt.powi(2) * q);
    let mut noise = Matrix4::zeros();
    for (i, j) in [(0, 2), (1, 3)] {
        noise[(i, i)] = a;
        noise[(i, j)] = b;
        noise[(j, i)] = b;
        noise[(j, j)] = c;
    }
    t.state = f * t.state;
    t.covariance = f * t.covariance * f.transpose() + noise;
}

/// The Kalman update with a measured centroid.
fn correct(t: &mut Track, (x, y): (f64, f64), sigma: f64) {
    let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
    let r = Matrix2::identity() * sigma.powi(2);
    let innovation = Vector2::new(x, y) - h * t.state;
    let s = h * t.covariance * h.transpose() + r;
    let Some(s_inv) = s.try_inverse() else {
        return;
    };
    let gain = t.covariance * h.transpose() * s_inv;
    t.state += gain * innovation;
    t.covariance = (Matrix4::identity() - gain * h) * t.covariance;
}

/// Hit cells this many cells apart (Chebyshev) belong to one object: the beams of a far or
/// slanted face can miss a cell between two they hit.
const GAP: i64 = 2;

/// The connected groups of hit cells (neighbours within [`GAP`]), as world points, without
/// those longer than `max_extent_m`.
fn clusters(grid: &BevGrid, pose: &Pose2, hits: &[u8], max_extent_m: f64) -> Vec<Cluster> {
    let s = grid.size;
    let mut label = vec![usize::MAX; hits.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..hits.len() {
        if hits[start] == 0 || label[start] != usize::MAX {
            continue;
        }
        let id = out.len();
        label[start] = id;
        stack.push(start);
        let mut cells = Vec::new();
        while let Some(i) = stack.pop() {
            cells.push(i);
            let (r, c) = (i / s, i % s);
            for dr in -GAP..=GAP {
                for dc in -GAP..=GAP {
                    let (nr, nc) = (r as i64 + dr, c as i64 + dc);
                    if nr < 0 || nc < 0 || nr >= s as i64 || nc >= s as i64 {
                        continue;
                    }
                    let j = nr as usize * s + nc as usize;
                    if hits[j] != 0 && label[j] == usize::MAX {
                        label[j] = id;
                        stack.push(j);
                    }
                }
            }
        }
        cells.sort_unstable();
        let points: Vec<(f64, f64)> = cells
            .iter()
            .map(|&i| {
                let (x, y) = grid.cell_center(i / s, i % s);
                pose.transform_point(x, y)
            })
            .collect();
        out.push(Cluster {
            centroid: mean(&points),
            points,
        });
    }
    out.retain(|c| extent(&c.points) <= max_extent_m);
    out
}

fn mean(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len().max(1) as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(sx, sy), &(x, y)| (sx + x, sy + y));
    (sx / n, sy / n)
}

/// The largest distance between two of `points`, metres.
fn extent(points: &[(f64, f64)]) -> f64 {
    let mut far = 0.0f64;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            far = far.max((a.0 - b.0).hypot(a.1 - b.1));
        }
    }
    far
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::defaults::FRAME_DT;

    /// The raster a vehicle at `ego` sees of boxes (world pose, length, width), as the
    /// simulator's lidar takes it: 360 beams from its centre, 20 m, each marking the cell of
    /// its first hit.
    fn scene(grid: &BevGrid, ego: &Pose2, boxes: &[(Pose2, f64, f64)]) -> Vec<u8> {
        let mut hits = vec![0u8; grid.cells()];
        let local: Vec<(Pose2, f64, f64)> = boxes
            .iter()
            .map(|(p, l, w)| (p.relative_to(ego), *l, *w))
            .collect();
        let inside = |x: f64, y: f64| {
            local.iter().any(|(p, l, w)| {
                let (u, v) = p.inverse_transform_point(x, y);
                u.abs() <= l / 2.0 && v.abs() <= w / 2.0
            })
        };
        for beam in 0..360 {
            let (s, c) = (beam as f64).to_radians().sin_cos();
            let hit = (1..=400)
                .map(|k| k as f64 * 0.05)
                .map(|d| (d * c, d * s))
                .find(|&(x, y)| inside(x, y));
            if let Some((r, col)) = hit.and_then(|(x, y)| grid.cell_of(x, y)) {
                hits[r * grid.size + col] = 1;
            }
        }
        hits
    }

    fn run(frames: usize, boxes: impl Fn(usize) -> Vec<(Pose2, f64, f64)>) -> Tracker {
        let grid = BevGrid::default();
        let ego = Pose2::new(0.0, 0.0, 0.0);
        let mut tracker = Tracker::new(TrackerParams::default());
        for k in 0..frames {
            tracker.update(&grid, &ego, &scene(&grid, &ego, &boxes(k)), FRAME_DT);
        }
        tracker
    }

    fn car_at(x: f64, y: f64, heading: f64) -> (Pose2, f64, f64) {
        (Pose2::new(x, y, heading), 4.5, 1.8)
    }

    #[test]
    fn a_straight_car_is_one_track_at_its_speed() {
        // 10 m/s across the ego's front, 12 m ahead.
        let t = run(6, |k| vec![car_at(12.0, -15.0 + 5.0 * k as f64, FRAC_PI_2)]);
        let tracks = t.tracks();
        assert_eq!(tracks.len(), 1, "{tracks:?}");
        let (vx, vy) = tracks[0].velocity();
        assert!((vy - 10.0).abs() < 1.0 && vx.abs() < 1.0, "{vx} {vy}");
        assert!(tracks[0].speed_sigma() < 2.0, "{}", tracks[0].speed_sigma());
    }

    #[test]
    fn a_turning_car_stays_one_track_and_its_velocity_turns() {
        // Around a circle of radius 8 m centred 12 m ahead, at 4 m/s (0.5 rad/s).
        let at = |k: usize| {
            let a = -FRAC_PI_2 + 0.25 * k as f64;
            car_at(12.0 + 8.0 * a.cos(), 8.0 * a.sin(), a + FRAC_PI_2)
        };
        let t = run(7, |k| vec![at(k)]);
        // One track followed it all along (a fragment of its changing outline may start a
        // track of its own for a frame).
        let followed: Vec<&Track> = t.tracks().iter().filter(|t| t.seen >= 3).collect();
        assert_eq!(followed.len(), 1, "{:?}", t.tracks());
        assert_eq!(followed[0].seen, 7);
        let (vx, vy) = followed[0].velocity();
        let heading = vy.atan2(vx);
        // After 6 frames the car heads at 1.5 rad; the filter lags behind it, but turns.
        assert!(heading > 0.6 && heading < 1.7, "{heading}");
    }

    #[test]
    fn two_cars_passing_close_keep_their_own_tracks() {
        // Opposite directions 2.6 m apart (centre to centre), passing 15 m ahead at 8 m/s.
        let t = run(7, |k| {
            let d = 4.0 * k as f64;
            vec![
                car_at(15.0, -12.0 + d, FRAC_PI_2),
                car_at(17.6, 12.0 - d, -FRAC_PI_2),
            ]
        });
        let moving: Vec<&Track> = t.tracks().iter().filter(|t| t.seen >= 5).collect();
        assert_eq!(moving.len(), 2, "{:?}", t.tracks());
        // No swap: the near lane's track still goes +y, the far lane's −y. The far car is
        // half hidden behind the near one while they pass, which slows its centroid.
        for track in moving {
            let (x, vy) = (track.position().0, track.velocity().1);
            let expected = if x < 16.3 { 8.0 } else { -8.0 };
            assert!((vy - expected).abs() < 3.0, "{track:?}");
        }
    }

    #[test]
    fn an_occluded_car_coasts_and_is_picked_up_where_it_reappears() {
        // Seen for 4 frames, hidden for 2, seen again: the same track, still at its speed.
        let t = run(8, |k| {
            if (4..6).contains(&k) {
                vec![]
            } else {
                vec![car_at(12.0, -16.0 + 4.0 * k as f64, FRAC_PI_2)]
            }
        });
        let tracks = t.tracks();
        assert_eq!(tracks.len(), 1, "{tracks:?}");
        assert_eq!((tracks[0].id, tracks[0].seen, tracks[0].missed), (0, 6, 0));
        assert!((tracks[0].velocity().1 - 8.0).abs() < 1.0);
        // Hidden for longer than it may coast, it is gone.
        let gone = run(9, |k| {
            if k >= 4 {
                vec![]
            } else {
                vec![car_at(12.0, -16.0 + 4.0 * k as f64, FRAC_PI_2)]
            }
        });
        assert!(gone.tracks().is_empty());
    }

    #[test]
    fn a_wall_is_structure_not_a_track() {
        let t = run(3, |_| vec![(Pose2::new(10.0, 0.0, FRAC_PI_2), 20.0, 1.0)]);
        assert!(t.tracks().is_empty(), "{:?}", t.tracks());
    }

    use std::f64::consts::FRAC_PI_2;
}
