//! `mate-planner`: the planning core of a MATE vehicle (Glaser & Kira, "Communication-Critical Planning via
//! Multi-Agent Trajectory Exchange", Methodology): everything between the forecaster's output
//! and a ranked list of candidates, free of Zenoh and of the model so that it is tested exactly
//! and shared by the agent process, the simulator's oracle and the in-process reference run.
//!
//! # Layout
//! - [`dictionary`]: the shared trajectory dictionary (N × W waypoints per speed bin, stable ids).
//! - [`forecast`]: the P tensor [T⁺][3][S][S]; one-hot forecasts from ground-truth labels.
//! - [`distance`]: exact Euclidean distance transform and signed distance field (eq. 2).
//! - [`costmap`]: B = max(P_ego, P_allo) > θ, D = SDF(B), C = cost(D) (eq. 2).
//! - [`entropy`]: the uncertainty map U (eq. 3).
//! - [`sampling`]: R_e^a and the reply, C and U bilinearly sampled at every waypoint (eq. 4–5).
//! - [`exclusion`]: keeping the querying ego's own predicted occupancy out of its costs.
//! - [`fusion`]: fusing replies (eq. 6 and an entropy-weighted mean), argsort and top-k (eq. 7).
//! - [`pose`]: pose uncertainty as entropy of a peer's samples.
//! - [`route`]: which near-tied candidates lead a closed-loop driver along its route.
//! - [`config`]: [`PlannerConfig`], the cost, self-exclusion and fusion a vehicle plans with.
//! - [`oracle`]: the same pipeline fed with ground-truth future occupancy.
//! - [`error`]: the one error type.

pub mod config;
pub mod costmap;
pub mod dictionary;
pub mod distance;
pub mod entropy;
pub mod error;
pub mod exclusion;
pub mod forecast;
pub mod fusion;
pub mod oracle;
pub mod pose;
pub mod route;
pub mod sampling;

pub use config::PlannerConfig;
pub use costmap::{CostMap, CostParams, Occupancy};
pub use dictionary::{
    Dictionary, DictionaryId, DictionarySet, DictionarySetParams, Limits, Waypoint,
};
pub use entropy::{EntropyMap, MAX_ENTROPY};
pub use error::Error;
pub use exclusion::{FootprintExclusion, SelfExclusion};
pub use forecast::Forecast;
pub use fusion::{FusionRule, Plan};
pub use mate_wire::compact::ReplyEncoding;
pub use pose::PoseSigma;
pub use sampling::{Maps, Reply, Responder};
