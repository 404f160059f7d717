//! Egocentric sensing of one agent at one instant: 2D lidar scan, BEV lidar raster and BEV
//! semantic segmentation, all in the agent's own frame (+x forward, +y left; rasters on the
//! `mate_wire::BevGrid`). The lidar sits at the footprint's centre and never sees its own box.
//!
//! Built [`Sensors::with_conditions`], the scan of a frame is degraded as the scenario's
//! `conditions.lidar` says (per group) and the pose the vehicle reports is its estimate
//! (`conditions.pose_noise`); the segmentation, the visible list's truth and every collision
//! stay on the true pose.

use crate::footprint::Obb;
use crate::groundtruth::GroundTruth;
use crate::lidar::{CLUTTER, Lidar, NO_HIT};
use crate::raster::rasterize_hits;
use crate::segmentation::segment;
use mate_scenario::{Beam, LidarConditions, PoseNoise, SensorConfig};
use mate_wire::{BevGrid, Pose2};

/// What one agent perceives at one instant.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observation {
    /// World pose the observation was taken at.
    pub pose: Pose2,
    /// The vehicle's own estimate of `pose` (equal to it with exact positioning).
    pub estimate: Pose2,
    /// Range per beam, metres; the range limit where nothing was hit.
    pub scan: Vec<f32>,
    /// BEV lidar raster, S·S cells, 1 where a return lands.
    pub hits: Vec<u8>,
    /// BEV segmentation, S·S cells of `mate_wire::Class` (null / ego / allo).
    pub segmentation: Vec<u8>,
    /// Ids of the other agents at least one beam returned from, ascending.
    pub visible: Vec<usize>,
}

/// Reusable sensing state: beam table and scratch buffers, so the hot path does not allocate.
#[derive(Clone, Debug)]
pub struct Sensors {
    lidar: Lidar,
    grid: BevGrid,
    ranges: Vec<f64>,
    ids: Vec<u32>,
    obstacles: Vec<(Obb, u32)>,
    poses: Vec<Pose2>,
    seen: Vec<bool>,
    lidar_conditions: LidarConditions,
    pose_noise: PoseNoise,
}

impl Sensors {
    /// The sensors as built, in the ideal world.
    pub fn new(cfg: &SensorConfig) -> Self {
        Self::with_conditions(cfg, &Default::default())
    }

    /// The sensors degraded by a scenario's `conditions`.
    pub fn with_conditions(cfg: &SensorConfig, conditions: &mate_scenario::Conditions) -> Self {
        let lidar = Lidar::new(&cfg.lidar);
        Self {
            ranges: vec![0.0; lidar.beams],
            ids: vec![NO_HIT; lidar.beams],
            lidar,
            grid: cfg.raster.grid(),
            obstacles: Vec::new(),
            poses: Vec::new(),
            seen: Vec::new(),
            lidar_conditions: conditions.lidar.clone(),
            pose_noise: conditions.pose_noise.clone(),
        }
    }

    pub fn lidar(&self) -> &Lidar {
        &self.lidar
    }

    pub fn grid(&self) -> BevGrid {
        self.grid
    }

    /// Observation of `agent` at perception frame `frame`, with the conditions.
    pub fn observe(&mut self, gt: &GroundTruth, agent: usize, frame: usize, out: &mut Observation) {
        let mut poses = std::mem::take(&mut self.poses);
        poses.clear();
        poses.extend((0..gt.agents.len()).map(|j| gt.pose_at_frame(j, frame)));
        self.observe_in(gt, agent, &poses, Some(frame as u32), out);
        self.poses = poses;
    }

    /// Observation of `agent` at time `t` seconds (poses interpolated between sim steps), by
    /// the ideal sensors.
    pub fn observe_at(&mut self, gt: &GroundTruth, agent: usize, t: f64, out: &mut Observation) {
        let mut poses = std::mem::take(&mut self.poses);
        poses.clear();
        poses.extend((0..gt.agents.len()).map(|j| gt.pose_at(j, t)));
        self.observe_in(gt, agent, &poses, None, out);
        self.poses = poses;
    }

    /// Observation of `agent` with every agent at the given world `poses`, by the ideal
    /// sensors.
    pub fn observe_poses(
        &mut self,
        gt: &GroundTruth,
        agent: usize,
        poses: &[Pose2],
        out: &mut Observation,
    ) {
        self.observe_in(gt, agent, poses, None, out);
    }

    /// The observation, degraded by the conditions when it is of perception frame `frame`.
    fn observe_in(
        &mut self,
        gt: &GroundTruth,
        agent: usize,
        poses: &[Pose2],
        frame: Option<u32>,
        out: &mut Observation,
    ) {
        let me = poses[agent];
        let n = gt.agents.len();
        // Obstacles in the sensor frame; those out of range are dropped by the lidar itself.
        self.obstacles.clear();
        for (j, a) in gt.agents.iter().enumerate() {
            if j != agent {
                self.obstacles
                    .push((a.footprint(&poses[j]).relative_to(&me), j as u32));
            }
        }
        for (b, building) in gt.buildings.iter().enumerate() {
            let obb = Obb::new(&building.pose(), building.length, building.width);
            self.obstacles.push((obb.relative_to(&me), (n + b) as u32));
        }
        self.lidar
            .scan(&self.obstacles, &mut self.ranges, &mut self.ids);
        out.estimate = me;
        if let Some(frame) = frame {
            let key = (gt.seed, frame, agent as u32);
            if self.lidar_conditions.applies_to(&gt.agents[agent].group) {
                self.degrade_scan(key);
            }
            out.estimate = self.pose_noise.estimate(me, key.0, key.1, key.2);
        }

        out.pose = me;
        out.scan.clear();
        out.scan.extend(self.ranges.iter().map(|&r| r as f32));
        out.hits.resize(self.grid.cells(), 0);
        rasterize_hits(
            &self.grid,
            &self.lidar,
            &self.ranges,
            &self.ids,
            &mut out.hits,
        );
        out.segmentation.resize(self.grid.cells(), 0);
        segment(
            gt,
            &self.grid,
            agent,
            &me,
            poses,
            &|_| true,
            &mut out.segmentation,
        );

        self.seen.clear();
        self.seen.resize(n, false);
        for &id in &self.ids {
            if (id as usize) < n {
                self.seen[id as usize] = true;
            }
        }
        out.visible.clear();
        out.visible.extend((0..n).filter(|&j| self.seen[j]));
    }
}

impl Sensors {
    /// Applies `conditions.lidar` to the scan just cast: silent beams return nothing, a
    /// spurious return replaces a farther one, and no return lies beyond the reduced range.
    fn degrade_scan(&mut self, key: (u64, u32, u32)) {
        let (beams, range) = (self.lidar.beams, self.lidar.range);
        for (i, (r, id)) in self.ranges.iter_mut().zip(&mut self.ids).enumerate() {
            match self.lidar_conditions.beam(key, i, beams, range) {
                Beam::Silent => (*r, *id) = (range, NO_HIT),
                Beam::Spurious { range_m } => {
                    if range_m < *r {
                        (*r, *id) = (range_m, CLUTTER);
                    }
                }
                Beam::Measures { range_m } => {
                    if *r > range_m {
                        (*r, *id) = (range, NO_HIT);
                    }
                }
            }
        }
    }
}

/// Convenience: the observation of `agent` at perception frame `frame`.
pub fn render_observation(gt: &GroundTruth, agent: usize, frame: usize) -> Observation {
    let mut out = Observation::default();
    Sensors::new(&gt.sensors).observe(gt, agent, frame, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_scenario::Scenario;
    use mate_wire::Class;

    /// A hand-made world: ego at the origin facing +x, a car 8 m ahead, a truck hidden behind
    /// it, a car hidden behind a building to the left, a pedestrian in plain view to the right.
    fn world(heading: f64) -> GroundTruth {
        let text = "
timing: {duration: 5}
map:
  buildings: [{center: [0, 12], size: [6, 4]}]
groups:
  - {name: ego, kind: car, static: true, start: {point: [0, 0]}}
  - {name: front, kind: car, static: true, start: {point: [8, 0]}}
  - {name: hidden, kind: truck, static: true, start: {point: [15, 0]}}
  - {name: behind_building, kind: car, static: true, heading_deg: 90, start: {point: [0, 18]}}
  - {name: walker, kind: pedestrian, static: true, start: {point: [0, -6]}}
";
        let sc = Scenario::from_str(text, "occlusion.yaml").unwrap();
        let mut gt = GroundTruth::generate(&sc, 0).unwrap();
        // Rotate and shift the whole world: what the ego sees must not change.
        let world = Pose2::new(-30.0, 7.0, heading);
        for a in &mut gt.agents {
            for p in &mut a.poses {
                *p = world.compose(p);
            }
        }
        for b in &mut gt.buildings {
            let p = world.compose(&b.pose());
            b.center = [p.x, p.y];
            b.heading = p.theta;
        }
        gt
    }

    fn count(raster: &[u8], grid: &BevGrid, value: u8, near: (f64, f64), radius: f64) -> usize {
        (0..grid.cells())
            .filter(|&i| raster[i] == value)
            .filter(|&i| {
                let (x, y) = grid.cell_center(i / grid.size, i % grid.size);
                (x - near.0).hypot(y - near.1) <= radius
            })
            .count()
    }

    #[test]
    fn occluded_agents_are_absent_from_lidar_but_present_in_segmentation() {
        for heading in [0.0, 0.9, -2.4] {
            let gt = world(heading);
            let obs = render_observation(&gt, 0, 0);
            let grid = gt.sensors.raster.grid();
            assert_eq!(obs.visible, vec![1, 4], "heading {heading}");
            // Lidar returns: on the front car and the walker and the building, nothing behind.
            assert!(count(&obs.hits, &grid, 1, (7.0, 0.0), 1.5) > 0);
            assert!(count(&obs.hits, &grid, 1, (0.0, -6.0), 1.0) > 0);
            assert!(
                count(&obs.hits, &grid, 1, (0.0, 10.0), 3.5) > 0,
                "building face"
            );
            assert_eq!(
                count(&obs.hits, &grid, 1, (15.0, 0.0), 4.5),
                0,
                "truck is hidden"
            );
            assert_eq!(
                count(&obs.hits, &grid, 1, (0.0, 18.0), 3.0),
                0,
                "car behind building"
            );
            // Segmentation: every agent, hidden or not; the building is not a class.
            let allo = Class::Allo as u8;
            assert!(count(&obs.segmentation, &grid, allo, (15.0, 0.0), 1.0) > 0);
            assert!(count(&obs.segmentation, &grid, allo, (0.0, 18.0), 1.0) > 0);
            assert!(count(&obs.segmentation, &grid, allo, (8.0, 0.0), 1.0) > 0);
            assert!(count(&obs.segmentation, &grid, allo, (0.0, -6.0), 0.5) > 0);
            assert_eq!(count(&obs.segmentation, &grid, allo, (0.0, 12.0), 1.5), 0);
            assert!(count(&obs.segmentation, &grid, Class::Ego as u8, (0.0, 0.0), 1.0) > 0);
            // The scan: ahead hits the front car's rear face at 8 − 2.25 m.
            assert!((obs.scan[0] - 5.75).abs() < 1e-4, "{}", obs.scan[0]);
            assert_eq!(obs.scan[135], 20.0);
        }
    }

    fn observe_under(gt: &GroundTruth, lidar: LidarConditions, pose: PoseNoise) -> Observation {
        let c = mate_scenario::Conditions {
            lidar,
            pose_noise: pose,
            ..Default::default()
        };
        let mut out = Observation::default();
        Sensors::with_conditions(&gt.sensors, &c).observe(gt, 0, 0, &mut out);
        out
    }

    #[test]
    fn a_degraded_lidar_sees_less_and_a_noisy_vehicle_reports_its_estimate() {
        let gt = world(0.3);
        let ideal = render_observation(&gt, 0, 0);
        assert_eq!(ideal.estimate, ideal.pose);
        let hits = |o: &Observation| o.hits.iter().filter(|&&h| h == 1).count();
        // 7 m of range: the walker (6 m) stays, the front car's face (5.75 m) too, the
        // building (10 m) goes.
        let short = observe_under(
            &gt,
            LidarConditions {
                range_m: Some(7.0),
                ..Default::default()
            },
            PoseNoise::default(),
        );
        assert_eq!(short.visible, vec![1, 4]);
        assert!(hits(&short) < hits(&ideal));
        assert!(short.scan.iter().all(|&r| r <= 7.0 || r == 20.0));
        // Only the named group's vehicles suffer.
        let others = observe_under(
            &gt,
            LidarConditions {
                range_m: Some(7.0),
                groups: vec!["front".into()],
                ..Default::default()
            },
            PoseNoise::default(),
        );
        assert_eq!(others.hits, ideal.hits);
        let silent = observe_under(
            &gt,
            LidarConditions {
                dropout: 1.0,
                ..Default::default()
            },
            PoseNoise::default(),
        );
        assert!(silent.visible.is_empty() && hits(&silent) == 0);
        let clutter = observe_under(
            &gt,
            LidarConditions {
                spurious: 0.5,
                ..Default::default()
            },
            PoseNoise::default(),
        );
        assert!(hits(&clutter) > hits(&ideal));
        assert_eq!(clutter.visible, ideal.visible, "clutter is no vehicle");
        let noisy = observe_under(
            &gt,
            LidarConditions::default(),
            PoseNoise {
                sigma_m: 1.0,
                sigma_deg: 3.0,
                ..Default::default()
            },
        );
        assert_eq!(noisy.pose, ideal.pose);
        assert_ne!(noisy.estimate, ideal.pose);
        assert_eq!(noisy.hits, ideal.hits, "the lidar sees from the truth");
    }

    #[test]
    fn segmentation_cells_and_lidar_returns_land_on_world_obstacles() {
        let gt = world(0.7);
        let obs = render_observation(&gt, 0, 0);
        let grid = gt.sensors.raster.grid();
        // Every Allo cell, taken back to the world, lies inside some other agent's footprint.
        for i in 0..grid.cells() {
            if obs.segmentation[i] != Class::Allo as u8 {
                continue;
            }
            let (x, y) = grid.cell_center(i / grid.size, i % grid.size);
            let (wx, wy) = obs.pose.transform_point(x, y);
            let near = gt.agents[1..]
                .iter()
                .any(|a| a.footprint(&a.poses[0]).inflated(0.5).contains(wx, wy));
            assert!(near, "cell {i} at world ({wx}, {wy})");
        }
        // And each beam's return point in the world lies on an obstacle's boundary.
        let boxes: Vec<Obb> = gt.agents[1..]
            .iter()
            .map(|a| a.footprint(&a.poses[0]))
            .chain(gt.building_boxes())
            .collect();
        let lidar = Lidar::new(&gt.sensors.lidar);
        for (i, &r) in obs.scan.iter().enumerate() {
            if r >= 20.0 {
                continue;
            }
            let (dx, dy) = lidar.direction(i);
            let (wx, wy) = obs.pose.transform_point(r as f64 * dx, r as f64 * dy);
            assert!(
                boxes.iter().any(|b| b.inflated(1e-3).contains(wx, wy)),
                "beam {i}"
            );
        }
    }
}
