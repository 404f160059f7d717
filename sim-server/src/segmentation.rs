//! BEV semantic segmentation (paper eq. 1 classes, `mate_wire::Class`): the vehicle's own
//! footprint is Ego, every other agent's footprint is Allo whether or not the lidar sees it,
//! everything else Null. Buildings are not a class: they occlude the lidar and show in the
//! lidar raster, but segmentation targets and collision scoring are about agents only.

use crate::groundtruth::GroundTruth;
use mate_wire::{BevGrid, Class, Pose2};

/// Writes the segmentation of `agent` with every agent at `poses` (world), in the frame of
/// `frame_pose` (the agent's pose at the time the raster is taken, or earlier for forecast
/// targets). `include(j)` selects which other agents are drawn.
pub fn segment(
    gt: &GroundTruth,
    grid: &BevGrid,
    agent: usize,
    frame_pose: &Pose2,
    poses: &[Pose2],
    include: &dyn Fn(usize) -> bool,
    out: &mut [u8],
) {
    out.fill(Class::Null as u8);
    let reach = grid.half_extent() * std::f64::consts::SQRT_2;
    for (j, a) in gt.agents.iter().enumerate() {
        if j == agent || !include(j) {
            continue;
        }
        let rel = poses[j].relative_to(frame_pose);
        if rel.x.hypot(rel.y) > reach + a.length.hypot(a.width) / 2.0 {
            continue;
        }
        grid.fill_box(&rel, a.length, a.width, Class::Allo as u8, out);
    }
    let me = &gt.agents[agent];
    grid.fill_box(
        &poses[agent].relative_to(frame_pose),
        me.length,
        me.width,
        Class::Ego as u8,
        out,
    );
}

/// Forecast targets of `agent` at perception frame `frame`: for t = 1..=T⁺ the segmentation
/// of frame `frame + t` (clamped to the last frame), drawn in the frame of the agent's pose at
/// `frame`. Layout [T⁺, S, S], row-major.
pub fn future_segmentation(gt: &GroundTruth, agent: usize, frame: usize) -> Vec<u8> {
    future_segmentation_of(gt, agent, frame, &|_| true)
}

/// As [`future_segmentation`], drawing only the other agents that `include` accepts (e.g. the
/// ones the agent's lidar sees now, for a visible-only oracle).
pub fn future_segmentation_of(
    gt: &GroundTruth,
    agent: usize,
    frame: usize,
    include: &dyn Fn(usize) -> bool,
) -> Vec<u8> {
    let grid = gt.sensors.raster.grid();
    let cells = grid.cells();
    let mut out = vec![0u8; gt.t_future * cells];
    let origin = gt.pose_at_frame(agent, frame);
    let mut poses = Vec::with_capacity(gt.agents.len());
    for (t, chunk) in out.chunks_exact_mut(cells).enumerate() {
        poses.clear();
        poses.extend((0..gt.agents.len()).map(|j| gt.pose_at_frame(j, frame + t + 1)));
        segment(gt, &grid, agent, &origin, &poses, include, chunk);
    }
    out
}
