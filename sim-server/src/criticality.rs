//! How communication-critical a scenario is (docs/design.md, "Calibrating a family"): over the
//! planning instances (a communicating mobile agent at a frame before it parks), how often a
//! threat (another agent whose footprint comes within `radius` metres of the ego's within the
//! horizon T⁺·frame_dt) is not in the ego's lidar now, and how often such a hidden threat is in
//! the lidar of a communicating peer within radio range.

use crate::footprint::Obb;
use crate::groundtruth::GroundTruth;
use crate::sensors::{Observation, Sensors};

/// Counts over planning instances; fractions are `count / instances`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Criticality {
    pub instances: usize,
    /// Instances with at least one threat.
    pub threatened: usize,
    /// Instances with at least one threat the ego's lidar does not see.
    pub hidden: usize,
    /// Instances with at least one hidden threat that a peer in radio range sees.
    pub hidden_seen_by_peer: usize,
}

impl Criticality {
    pub fn add(&mut self, o: &Criticality) {
        self.instances += o.instances;
        self.threatened += o.threatened;
        self.hidden += o.hidden;
        self.hidden_seen_by_peer += o.hidden_seen_by_peer;
    }

    pub fn fraction(&self, count: usize) -> f64 {
        if self.instances == 0 {
            0.0
        } else {
            count as f64 / self.instances as f64
        }
    }
}

/// Measures the planning instances of the egos `egos` (agent ids; `None` = every
/// communicating agent at `n_com`), with peers the first `n_com` of the communicating order.
pub fn measure(gt: &GroundTruth, n_com: usize, egos: Option<&[usize]>, radius: f64) -> Criticality {
    let peers = gt.communicating(n_com);
    let egos: Vec<usize> = egos.map_or_else(|| peers.clone(), <[usize]>::to_vec);
    let mut sensors = Sensors::new(&gt.sensors);
    let frames = gt.frames();
    let horizon_steps = gt.t_future * gt.frame_steps();
    let mut out = Criticality::default();
    // Observations of every peer, computed once per frame.
    let mut views: Vec<Observation> = vec![Observation::default(); peers.len()];
    for k in 0..frames.saturating_sub(gt.t_future) {
        for (p, &id) in peers.iter().enumerate() {
            sensors.observe(gt, id, k, &mut views[p]);
        }
        let mut own = Observation::default();
        for &ego in &egos {
            let a = &gt.agents[ego];
            if a.is_static || a.arrived_by(gt.frame_time(k)) {
                continue;
            }
            out.instances += 1;
            let here = gt.pose_at_frame(ego, k);
            match peers.iter().position(|&p| p == ego) {
                Some(p) => own.clone_from(&views[p]),
                None => sensors.observe(gt, ego, k, &mut own),
            }
            let step0 = k * gt.frame_steps();
            let threats: Vec<usize> = (0..gt.agents.len())
                .filter(|&j| j != ego)
                .filter(|&j| {
                    let b = &gt.agents[j];
                    (step0 + 1..=step0 + horizon_steps).any(|s| {
                        let s = s.min(a.poses.len() - 1);
                        let mine = Obb::new(&a.poses[s], a.length, a.width).inflated(radius / 2.0);
                        mine.overlaps(
                            &Obb::new(&b.poses[s], b.length, b.width).inflated(radius / 2.0),
                        )
                    })
                })
                .collect();
            if threats.is_empty() {
                continue;
            }
            out.threatened += 1;
            let hidden: Vec<usize> = threats
                .into_iter()
                .filter(|j| own.visible.binary_search(j).is_err())
                .collect();
            if hidden.is_empty() {
                continue;
            }
            out.hidden += 1;
            let seen = peers.iter().zip(&views).any(|(&p, view)| {
                p != ego
                    && gt.pose_at_frame(p, k).distance(&here) <= gt.radio_range
                    && hidden.iter().any(|j| view.visible.binary_search(j).is_ok())
            });
            if seen {
                out.hidden_seen_by_peer += 1;
            }
        }
    }
    out
}
