//! One episode of the evaluation, every n_com of the sweep and every planner at once, in stages
//! that take and return data: observe a frame, build the perfect-forecast maps (the
//! [`Contributor`]s), answer one ego's query ([`Exchange`], then the link conditions decide
//! which replies arrive), fuse per (n_com, planner) ([`Fused`]) and score ([`InstanceRow`]).
//! A caller that wants more than the record (the picture, an explanation, the exchange cache)
//! watches every scored [`Instance`] instead of steering the stages; [`Engine::replay`] runs
//! the last two stages on what the cache kept.
//!
//! Why at once: a vehicle's observation, forecast and maps do not depend on how many others
//! communicate (the communicating sets are nested, [`GroundTruth::communicating`]), and a
//! peer's reply to an ego depends only on the two of them. So each communicating vehicle of
//! the largest n_com forecasts once per frame, each peer answers each ego once per
//! self-exclusion mode, and each (n_com, planner) only re-fuses a subset of those replies.
//! Every planner is then scored on the very same instances, so the ablations are paired.
//!
//! The arithmetic is the runtime's own: [`Vehicle`] for history, forecast and maps and
//! `mate_exchange` for every rule of the exchange (who hears whom, the link, the receipt, the
//! fusion), the planner crate's [`Responder`] for replies, [`Scorer`] for the collisions. The in-process reference run
//! ([`crate::reference`]) and the distributed run produce the `mate` planner's rankings for one
//! n_com; a test checks that this engine gives the same.

use super::cache::{CachedInstance, EntryReader, Item};
use super::exchange::{Exchange, SendBudget, Wanted};
use super::planner::{PerPlanner, Planner};
use super::record::{EpisodeRecord, InstanceRow, RankCurve, StageSeconds};
use mate_agent::quality::Confusion;
use mate_agent::vehicle::{ForecastModel, FrameState, Vehicle, VehicleConfig};
use mate_planner::distance::DistanceTransform;
use mate_planner::{
    CostParams, Dictionary, DictionaryId, DictionarySet, Forecast, Maps, Occupancy, Plan,
    PlannerConfig, Responder,
};
use mate_scenario::Scenario;
use mate_sim::scoring::{InstanceTruth, Scorer};
use mate_sim::segmentation::{future_segmentation, future_segmentation_of};
use mate_sim::{GroundTruth, Observation, Sensors};
use mate_wire::message::{self, FrameId, Query};
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::Instant;

/// Seconds since `started`.
fn since(started: Instant) -> f64 {
    started.elapsed().as_secs_f64()
}

/// The reference run's error: both wrap the same vehicle, generation, scoring and planner errors.
pub use crate::reference::ReferenceError as EngineError;

/// The fixed parts of an evaluation of one family.
pub struct Engine {
    pub scenario: Scenario,
    /// n_com values, ascending.
    pub sweep: Vec<usize>,
    model: Arc<dyn ForecastModel>,
    pub(super) vehicle_cfg: VehicleConfig,
    pub(super) set: Arc<DictionarySet>,
    pub(super) scorer: Scorer,
}

/// One episode's world and vehicles, advanced a frame at a time (stage 1).
#[derive(Clone)]
pub struct Episode {
    pub seed: u64,
    /// The ground truth (or a closed loop's, `super::drive`) and the communicating vehicles
    /// of the largest n_com by slot.
    pub world: mate_sim::episode::Episode,
    /// Per n_com of the sweep: how many of `comm` communicate. The sets are nested prefixes,
    /// so slot s talks at n_com when s < size(n_com).
    sizes: Vec<usize>,
    vehicles: Vec<Vehicle>,
    /// By slot, rebuilt in place each frame (a fresh set per frame costs page faults).
    perfect: Vec<PerfectMaps>,
    pub(super) sensors: Sensors,
    pub(super) observations: Vec<Observation>,
}

/// Which vehicles forecast as they observe a frame ([`Episode::observe_all`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Forecasting {
    /// None, and their histories are not kept: for planners that need no maps.
    Off,
    /// Those the scenario asks to (`Observation::forecast`).
    AsAsked,
    /// As asked, in a frame where some vehicle plans; in one where none does, each only takes
    /// the frame into its history. Only the exchange of an ego that plans reads the maps, so
    /// this changes nothing but the time: a closed loop's frames before its drivers depart and
    /// after they have all arrived or collided.
    WhereSomeonePlans,
}

/// One frame's observations ([`Episode::observe_all`]).
pub(super) struct Observed {
    /// Every communicating vehicle's, by slot.
    pub observations: Vec<message::Observation>,
    /// The queries of those that plan (none without forecasts).
    pub queries: Vec<(usize, Query)>,
}

/// A vehicle's maps of a perfect forecast of what it sees now: the true future of itself and
/// the vehicles in its lidar.
#[derive(Clone)]
struct PerfectMaps {
    /// The frame they are of.
    at: Option<FrameId>,
    /// Every class an obstacle: what it answers from.
    served: Maps,
    /// Others only: what its own candidates are sampled against.
    own: Maps,
}

/// A vehicle with maps of the current frame: its forecast's and, once
/// [`Engine::build_perfect_maps`] has built them, its perfect forecast's.
pub struct Contributor<'a> {
    pub maps: FrameState<'a>,
    perfect: Option<&'a PerfectMaps>,
}

impl<'a> Contributor<'a> {
    fn perfect(&self) -> &'a PerfectMaps {
        self.perfect
            .expect("the perfect maps are built before an exchange that wants them")
    }

    /// The perfect maps it answers from (every class an obstacle).
    pub(super) fn perfect_served(&self) -> &'a Maps {
        &self.perfect().served
    }

    /// The perfect maps its own candidates are sampled against.
    pub(super) fn perfect_own(&self) -> &'a Maps {
        &self.perfect().own
    }
}

/// One instance at one n_com: how many peers the ego heard and every planner's fused plan.
pub struct Fused {
    pub n_com: usize,
    /// The first `heard` peers of the [`Exchange`] are in the run...
    pub heard: usize,
    /// ...and this many of their replies arrived.
    pub replies: usize,
    /// None for keep speed, which fuses nothing.
    pub plans: PerPlanner<Option<Plan>>,
}

/// One scored instance as an observer sees it: what every stage produced for it.
pub struct Instance<'a> {
    pub episode: &'a Episode,
    pub frame: usize,
    pub slot: usize,
    /// The ego's agent id.
    pub vehicle: usize,
    pub dict: &'a Dictionary,
    pub ego: &'a Contributor<'a>,
    /// As the peers answered (what the cache keeps).
    pub exchange: &'a Exchange,
    /// As the ego received it, through the run's reply encoding and pose widening: what the
    /// planners fused.
    pub received: &'a Exchange,
    pub truth: &'a InstanceTruth,
    /// Per n_com of the sweep, in its order; None where the ego does not communicate.
    pub fused: &'a [Option<Fused>],
    pub row: &'a InstanceRow,
}

/// What a caller does with each instance once it is scored; `Break` ends the episode there.
pub type Observer<'o> = dyn FnMut(&Instance<'_>) -> ControlFlow<()> + 'o;

pub(super) fn frame_id(k: usize) -> FrameId {
    FrameId {
        episode: 0,
        frame: k as u32,
    }
}

impl Episode {
    /// What the sensors and the scorer see now.
    pub fn gt(&self) -> &GroundTruth {
        self.world.truth()
    }

    /// The communicating vehicles (agent ids), by slot.
    pub fn comm(&self) -> &[usize] {
        &self.world.comm
    }

    /// The vehicle in `slot`.
    pub fn vehicle(&self, slot: usize) -> &Vehicle {
        &self.vehicles[slot]
    }

    /// Stage 1: every communicating vehicle observes frame `k`, forecasts and builds its maps
    /// when the scenario asks it to, and returns its query when it plans. Counts forecasts.
    pub(super) fn observe(
        &mut self,
        k: usize,
        forecasts: &mut u64,
    ) -> Result<Vec<(usize, Query)>, EngineError> {
        let observed = self.observe_all(k, Forecasting::AsAsked)?;
        *forecasts += observed.observations.iter().filter(|m| m.forecast).count() as u64;
        Ok(observed.queries)
    }

    /// Every communicating vehicle observes frame `k` and, as `forecasting` says, forecasts
    /// and builds its maps.
    pub(super) fn observe_all(
        &mut self,
        k: usize,
        forecasting: Forecasting,
    ) -> Result<Observed, EngineError> {
        let mut observations: Vec<message::Observation> = (0..self.world.comm.len())
            .map(|slot| {
                self.world.observation(
                    &mut self.sensors,
                    slot,
                    frame_id(k),
                    &mut self.observations[slot],
                )
            })
            .collect();
        let someone_plans = observations.iter().any(|m| m.plan);
        let mut queries = Vec::new();
        for (slot, msg) in observations.iter_mut().enumerate() {
            let forecast = msg.forecast;
            match forecasting {
                Forecasting::Off => continue,
                Forecasting::AsAsked => {}
                Forecasting::WhereSomeonePlans => msg.forecast &= someone_plans,
            }
            if let Some(q) = self.vehicles[slot].on_observation(msg)? {
                queries.push((slot, q));
            }
            msg.forecast = forecast;
        }
        Ok(Observed {
            observations,
            queries,
        })
    }

    /// Every vehicle with both its maps and its perfect maps of frame `k`, by slot.
    pub(super) fn contributors(&self, k: usize) -> Vec<Option<Contributor<'_>>> {
        let at = frame_id(k);
        self.vehicles
            .iter()
            .zip(&self.perfect)
            .map(|(v, perfect)| {
                let maps = v.maps_of_frame(at)?;
                let perfect = (perfect.at == Some(at)).then_some(perfect);
                Some(Contributor { maps, perfect })
            })
            .collect()
    }

    /// The forecast confusion of every ego that plans at frame `k`.
    fn add_confusion(&self, k: usize, queries: &[(usize, Query)], confusion: &mut Confusion) {
        for &(slot, _) in queries {
            if let Some(state) = self.vehicles[slot].frame_state() {
                let labels = future_segmentation(self.gt(), self.comm()[slot], k);
                confusion.add(state.forecast.data(), &labels);
            }
        }
    }
}

impl Engine {
    pub fn new(
        scenario: Scenario,
        mut sweep: Vec<usize>,
        model: Arc<dyn ForecastModel>,
        planner: PlannerConfig,
        oracle_cost: CostParams,
    ) -> Result<Self, EngineError> {
        sweep.sort_unstable();
        sweep.dedup();
        let vehicle_cfg = VehicleConfig::from_scenario(&scenario, planner);
        Ok(Self {
            scenario,
            sweep,
            model,
            vehicle_cfg,
            set: Arc::new(DictionarySet::new(Default::default())?),
            scorer: Scorer::with_oracle_cost(oracle_cost)?,
        })
    }

    /// The cost the reference oracles plan with.
    pub fn oracle_cost(&self) -> CostParams {
        self.scorer.oracle_cost()
    }

    /// The oracle's plan of `dict`'s candidates against `labels`, a true future [T⁺, S, S]:
    /// the oracle of the tables, with its cost and rule.
    pub fn oracle_plan(
        &self,
        dict: &Dictionary,
        labels: &[u8],
    ) -> Result<mate_planner::Plan, mate_planner::Error> {
        mate_planner::oracle::oracle_plan(
            dict,
            self.vehicle_cfg.grid,
            labels,
            self.scorer.oracle_cost(),
            self.scorer.oracle_rule(),
        )
    }

    /// The runtime configuration the `mate` planner runs with.
    pub fn config(&self) -> &VehicleConfig {
        &self.vehicle_cfg
    }

    pub fn planners(&self) -> &'static [Planner] {
        &Planner::ALL
    }

    /// Runs episode `seed`.
    pub fn episode(&self, seed: u64) -> Result<EpisodeRecord, EngineError> {
        self.run(seed, &mut |_| ControlFlow::Continue(()))
    }

    /// Runs episode `seed`, showing `observer` every instance once it is scored; the record
    /// holds the instances up to the one the observer stopped at.
    pub fn run(&self, seed: u64, observer: &mut Observer) -> Result<EpisodeRecord, EngineError> {
        let mut episode = self.start(seed)?;
        let mut record = EpisodeRecord {
            seed,
            replies: Default::default(),
            instances: Vec::new(),
            confusion: Confusion::new(episode.gt().t_future),
            rank_curve: RankCurve::default(),
            seconds: StageSeconds::default(),
        };
        let seconds = &mut record.seconds;
        let mut responder = Responder::new();
        let mut edt = DistanceTransform::new();
        'frames: for k in 0..episode.gt().frames() {
            let started = Instant::now();
            let queries = episode.observe(k, &mut seconds.agent_frames)?;
            seconds.forecast += since(started);
            episode.add_confusion(k, &queries, &mut record.confusion);
            if queries.is_empty() {
                continue;
            }
            let started = Instant::now();
            let mut budget = SendBudget::new(k);
            self.build_perfect_maps(&mut episode, k, &mut edt)?;
            seconds.perfect_maps += since(started);
            let contributors = episode.contributors(k);
            for (slot, query) in queries {
                let Some(ego) = &contributors[slot] else {
                    continue;
                };
                let started = Instant::now();
                let vehicle = episode.comm()[slot];
                let id = DictionaryId(query.dictionary);
                let visible = &episode.observations[slot].visible;
                let truth = self.scorer.truth(episode.gt(), vehicle, k, id, visible)?;
                seconds.scoring += since(started);
                seconds.instances += 1;

                let started = Instant::now();
                let dict = self.set.get(id)?;
                let mut exchange = self.exchange(
                    dict,
                    slot,
                    &query.pose.pose(),
                    ego,
                    &contributors,
                    &mut responder,
                    Wanted::All,
                );
                self.apply_link(&mut exchange, episode.seed, &mut budget);
                let fused_from = self.as_received(&exchange, k, &mut record.replies)?;
                seconds.replies += since(started);
                let started = Instant::now();
                let (fused, row) = self.fuse_and_score(
                    (k, slot, vehicle),
                    &fused_from,
                    &truth,
                    (&episode.sizes, episode.gt()),
                    &mut record.rank_curve,
                )?;
                seconds.fusion += since(started);
                let flow = observer(&Instance {
                    episode: &episode,
                    frame: k,
                    slot,
                    vehicle,
                    dict,
                    ego,
                    exchange: &exchange,
                    received: &fused_from,
                    truth: &truth,
                    fused: &fused,
                    row: &row,
                });
                record.instances.push(row);
                if flow.is_break() {
                    break 'frames;
                }
            }
        }
        for v in &episode.vehicles {
            record.seconds.vehicles.add(&v.times);
        }
        Ok(record)
    }

    /// The sizes of the communicating sets of `gt`, by n_com of the sweep.
    fn sizes(&self, gt: &GroundTruth) -> Vec<usize> {
        self.sweep
            .iter()
            .map(|&n| gt.communicating(n).len())
            .collect()
    }

    fn start(&self, seed: u64) -> Result<Episode, EngineError> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let sizes = self.sizes(&gt);
        let largest = self.sweep.last().copied().unwrap_or(0);
        self.start_with(
            seed,
            mate_sim::episode::Episode::new(gt, largest, None),
            sizes,
        )
    }

    /// An episode of `world`, whose communicating vehicles are the largest n_com's, nested as
    /// `sizes` says (one per n_com of the sweep).
    pub(super) fn start_with(
        &self,
        seed: u64,
        world: mate_sim::episode::Episode,
        sizes: Vec<usize>,
    ) -> Result<Episode, EngineError> {
        let comm = &world.comm;
        let vehicles = (0..comm.len() as u32)
            .map(|i| {
                Vehicle::new(
                    i,
                    self.vehicle_cfg.clone(),
                    self.set.clone(),
                    self.model.clone(),
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let cfg = &self.vehicle_cfg;
        let perfect = (0..comm.len())
            .map(|_| {
                Ok(PerfectMaps {
                    at: None,
                    served: Maps::new(cfg.grid, cfg.planner.cost, Occupancy::EgoAndAllo)?,
                    own: Maps::new(cfg.grid, cfg.planner.cost, Occupancy::AlloOnly)?,
                })
            })
            .collect::<Result<Vec<_>, mate_planner::Error>>()?;
        Ok(Episode {
            seed,
            perfect,
            sensors: Sensors::with_conditions(&self.scenario.sensors, &self.scenario.conditions),
            observations: vec![Observation::default(); comm.len()],
            world,
            sizes,
            vehicles,
        })
    }

    /// Stage 2: the perfect-forecast maps of every vehicle with maps of frame `k`.
    pub(super) fn build_perfect_maps(
        &self,
        episode: &mut Episode,
        k: usize,
        edt: &mut DistanceTransform,
    ) -> Result<(), mate_planner::Error> {
        let at = frame_id(k);
        for (slot, v) in episode.vehicles.iter().enumerate() {
            if v.maps_of_frame(at).is_none() {
                continue;
            }
            let visible = &episode.observations[slot].visible;
            let labels = future_segmentation_of(episode.gt(), episode.comm()[slot], k, &|j| {
                visible.contains(&j)
            });
            let truth = Forecast::from_labels(self.vehicle_cfg.grid, &labels)?;
            let perfect = &mut episode.perfect[slot];
            perfect.served.update(&truth, edt);
            perfect.own.update_beside(&truth, edt, &perfect.served);
            perfect.at = Some(at);
        }
        Ok(())
    }

    /// Replays episode `seed` from its exchange cache entry: stages 4 and 5 only, on the
    /// exchanges and truths a run of [`Engine::run`] wrote. Gives that run's record but for
    /// the seconds. Stops between instances once `stop` holds (the record is then partial).
    pub fn replay(
        &self,
        seed: u64,
        entry: &mut EntryReader,
        stop: &dyn Fn() -> bool,
    ) -> crate::Result<EpisodeRecord> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let sizes = self.sizes(&gt);
        let mut record = EpisodeRecord {
            seed,
            replies: Default::default(),
            instances: Vec::new(),
            confusion: Confusion::new(gt.t_future),
            rank_curve: RankCurve::default(),
            seconds: StageSeconds::default(),
        };
        let mut budget = SendBudget::default();
        loop {
            let started = Instant::now();
            let item = entry.next_item()?;
            record.seconds.cache += since(started);
            let mut cached = match item {
                Item::Instance(i) => i,
                Item::End(confusion) => {
                    record.confusion = confusion;
                    return Ok(record);
                }
            };
            let started = Instant::now();
            self.apply_link(&mut cached.exchange, seed, budget.at_frame(cached.frame));
            let fused_from =
                self.as_received(&cached.exchange, cached.frame, &mut record.replies)?;
            let (_, row) = self.fuse_and_score(
                (cached.frame, cached.slot, cached.vehicle),
                &fused_from,
                &cached.truth,
                (&sizes, &gt),
                &mut record.rank_curve,
            )?;
            record.seconds.fusion += since(started);
            record.seconds.instances += 1;
            record.seconds.cached_instances += 1;
            record.instances.push(row);
            if stop() {
                return Ok(record);
            }
        }
    }

    /// Reads episode `seed`'s cache entry as [`Engine::replay`] does and shows `visit` every
    /// instance once the link has decided which replies arrived, with the sizes of the
    /// communicating sets by n_com of the sweep: for comparisons that fuse the same exchanges
    /// otherwise (`--compare-liars`, [`super::liars`]).
    pub(super) fn replay_exchanges(
        &self,
        seed: u64,
        entry: &mut EntryReader,
        visit: &mut dyn FnMut(&CachedInstance, &[usize]) -> crate::Result<()>,
    ) -> crate::Result<()> {
        let gt = GroundTruth::generate(&self.scenario, seed)?;
        let sizes = self.sizes(&gt);
        let mut budget = SendBudget::default();
        loop {
            let mut cached = match entry.next_item()? {
                Item::Instance(i) => i,
                Item::End(_) => return Ok(()),
            };
            self.apply_link(&mut cached.exchange, seed, budget.at_frame(cached.frame));
            visit(&cached, &sizes)?;
        }
    }

    /// Stages 4 and 5 of one instance (`at`: frame, slot and agent id of the ego): every
    /// (n_com, planner) fused and scored; `mate` at the largest n_com joins `curve`. `world`:
    /// the [`Episode`]'s sizes and ground truth.
    fn fuse_and_score(
        &self,
        at: (usize, usize, usize),
        exchange: &Exchange,
        truth: &InstanceTruth,
        world: (&[usize], &GroundTruth),
        curve: &mut RankCurve,
    ) -> Result<(Vec<Option<Fused>>, InstanceRow), mate_planner::Error> {
        let (frame, slot, vehicle) = at;
        let (sizes, gt) = world;
        let fused = self.fuse_sweep(exchange, slot, sizes)?;
        let row = InstanceRow::score(frame, slot, vehicle, truth, &fused, gt);
        if let Some(Some(largest)) = fused.last()
            && let Some(mate) = &largest.plans[Planner::Mate]
        {
            curve.add(&mate.scores, &mate.ranking, truth);
        }
        Ok((fused, row))
    }

    /// Stage 4 for every n_com of the sweep (None where the ego at `slot` does not
    /// communicate); `sizes` as [`Episode`]'s.
    fn fuse_sweep(
        &self,
        exchange: &Exchange,
        slot: usize,
        sizes: &[usize],
    ) -> Result<Vec<Option<Fused>>, mate_planner::Error> {
        self.sweep
            .iter()
            .zip(sizes)
            .map(|(&n_com, &size)| {
                (slot < size)
                    .then(|| self.fuse(exchange, n_com, exchange.heard(size)))
                    .transpose()
            })
            .collect()
    }

    /// Stage 4: every planner's fused plan at `n_com`, the ego hearing the first `heard` peers.
    pub(super) fn fuse(
        &self,
        exchange: &Exchange,
        n_com: usize,
        heard: usize,
    ) -> Result<Fused, mate_planner::Error> {
        let mut plans = PerPlanner::default();
        for planner in Planner::ALL {
            plans[planner] = self.fuse_one(exchange, planner, heard)?;
        }
        Ok(Fused {
            n_com,
            heard,
            replies: exchange.arrived(heard),
            plans,
        })
    }

    /// Stage 4 for one planner; None for keep speed, which fuses nothing.
    pub(super) fn fuse_one(
        &self,
        exchange: &Exchange,
        planner: Planner,
        heard: usize,
    ) -> Result<Option<Plan>, mate_planner::Error> {
        let contributions = exchange.contributions(planner, heard);
        if contributions.is_empty() {
            return Ok(None);
        }
        planner
            .fusion(&self.vehicle_cfg)
            .plan(&contributions)
            .map(Some)
    }
}

#[cfg(test)]
pub(crate) mod tests;
