//! The planning instance `bev.png` shows ([`super::plot::bev`]), chosen while an episode runs
//! from what the engine's stages produced: the first instance at the largest n_com where the
//! exchange avoided the collision the ego's own map chose, else the first with a reply.

use super::engine::{Engine, EngineError, Fused, Instance};
use super::planner::Planner;
use super::record::EpisodeRecord;
use mate_wire::Class;
use mate_wire::defaults::T_FUTURE;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;

/// One planning instance as pictures show it: the ego's forecast, own cost map and entropy map
/// at the last forecast frame t = T⁺, its candidates and their fused cost under the `mate`
/// planner at the largest n_com. Planes are S × S row-major in the ego's grid (row 0 far
/// front, column 0 far left). Kept in memory only, not in `episodes.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Picture {
    pub seed: u64,
    pub frame: u32,
    pub vehicle: u32,
    pub n_com: usize,
    /// Peer replies fused into `scores`.
    pub replies: u32,
    pub grid: mate_wire::BevGrid,
    /// The forecast frame of the planes (0-based; T⁺ − 1).
    pub t: usize,
    /// max(P_ego, P_allo) at frame `t`.
    pub forecast: Vec<f32>,
    /// C^t of the ego's own map (others only, as the ego fuses it).
    pub cost: Vec<f32>,
    /// U^t.
    pub entropy: Vec<f32>,
    /// Ego-frame waypoint positions (x forward, y left, metres), candidate-major.
    pub positions: Vec<[f32; 2]>,
    pub waypoints: usize,
    /// Fused cost F per candidate (may be infinite).
    pub scores: Vec<f32>,
    /// The `mate` planner's ranking (best first).
    pub ranking: Vec<usize>,
}

impl Picture {
    /// Instance `i` under `mate` at `largest`, the largest n_com of the sweep.
    fn of(i: &Instance, largest: &Fused) -> Option<Self> {
        let mate = largest.plans[Planner::Mate].as_ref()?;
        let t = T_FUTURE - 1;
        let maps = &i.ego.maps;
        let fc = maps.forecast;
        let forecast = fc
            .plane(t, Class::Ego)
            .iter()
            .zip(fc.plane(t, Class::Allo))
            .map(|(a, b)| a.max(*b))
            .collect();
        Some(Self {
            seed: i.episode.seed,
            frame: i.frame as u32,
            vehicle: i.vehicle as u32,
            n_com: largest.n_com,
            replies: largest.replies as u32,
            grid: *maps.own.grid(),
            t,
            forecast,
            cost: maps.own.cost_map().cost(t).to_vec(),
            entropy: maps.own.entropy_map().frame(t).to_vec(),
            positions: i.dict.positions_f32().to_vec(),
            waypoints: i.dict.waypoints_per_candidate(),
            scores: mate.scores.clone(),
            ranking: mate.ranking.clone(),
        })
    }
}

/// The choice so far: a telling instance, else the first with a reply.
#[derive(Default)]
struct Choice {
    telling: Option<Picture>,
    fallback: Option<Picture>,
}

impl Choice {
    fn see(&mut self, i: &Instance) {
        if self.telling.is_some() {
            return;
        }
        let pos = i.fused.len().saturating_sub(1);
        let (Some(Some(largest)), Some(planned)) = (i.fused.last(), i.row.at(pos)) else {
            return;
        };
        if largest.replies == 0 {
            return;
        }
        let collides = |p: Planner| planned.outcomes[p].top1;
        let telling = !collides(Planner::Mate) && collides(Planner::EgoOnly);
        if telling {
            self.telling = Picture::of(i, largest);
        } else if self.fallback.is_none() {
            self.fallback = Picture::of(i, largest);
        }
    }

    fn into_picture(self) -> Option<Picture> {
        self.telling.or(self.fallback)
    }
}

/// Runs episode `seed` and chooses its picture.
pub fn episode_with_picture(
    engine: &Engine,
    seed: u64,
    stop: &dyn Fn() -> bool,
) -> Result<(EpisodeRecord, Option<Picture>), EngineError> {
    let mut choice = Choice::default();
    let record = engine.run(seed, &mut |i| {
        if stop() {
            return ControlFlow::Break(());
        }
        choice.see(i);
        ControlFlow::Continue(())
    })?;
    Ok((record, choice.into_picture()))
}

/// Only the picture of episode `seed`: runs until the first telling instance.
pub fn picture(engine: &Engine, seed: u64) -> Result<Option<Picture>, EngineError> {
    let mut choice = Choice::default();
    engine.run(seed, &mut |i| {
        choice.see(i);
        if choice.telling.is_some() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    Ok(choice.into_picture())
}
