//! Choice: what the ego does with the contributions it has (its own map first, then the
//! accepted replies in peer order). A [`FusionSpec`] is the whole fusion: the rule with its ε
//! (paper eq. 6 or a weighted mean, `mate_planner::fusion`), `robust-waypoint-mean`'s
//! parameters and the rank tolerance (eq. 7 with near ties in dictionary order). A
//! closed-loop driver then takes its near ties toward its route ([`toward_route`],
//! `mate_planner::route`).

use mate_planner::fusion::{Plan, RobustParams, plan_with};
use mate_planner::route::{Route, route_penalty};
use mate_planner::{Dictionary, FusionRule, PlannerConfig, Reply};
use mate_wire::Pose2;
use serde::{Deserialize, Serialize};
use std::borrow::Borrow;

/// One way to fuse and rank.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FusionSpec {
    pub rule: FusionRule,
    pub epsilon: f32,
    /// Rank tolerance, in units of the rule's F; 0 is the paper's plain argsort.
    pub tolerance: f32,
    /// Only `robust-waypoint-mean` reads them.
    pub robust: RobustParams,
}

impl FusionSpec {
    /// `rule` with its own ε, the default robust parameters and `tolerance`.
    pub fn new(rule: FusionRule, tolerance: f32) -> Self {
        Self {
            rule,
            epsilon: rule.default_epsilon(),
            tolerance,
            robust: RobustParams::DEFAULT,
        }
    }

    /// What a vehicle planning with `planner` fuses with.
    pub fn of(planner: &PlannerConfig) -> Self {
        Self::new(planner.rule, planner.tolerance)
    }

    /// Fuses `contributions` (the ego's own first) and ranks them.
    pub fn plan<R: Borrow<Reply>>(&self, contributions: &[R]) -> Result<Plan, mate_planner::Error> {
        plan_with(
            self.rule,
            self.robust,
            self.epsilon,
            self.tolerance,
            contributions,
        )
    }

    /// [`FusionSpec::plan`], then, for a driver with a `route`, its near ties taken toward it
    /// from world pose `ego` over `dict`.
    pub fn choose<R: Borrow<Reply>>(
        &self,
        contributions: &[R],
        dict: &Dictionary,
        ego: &Pose2,
        route: Option<&Route>,
    ) -> Result<Plan, mate_planner::Error> {
        Ok(toward_route(
            self.plan(contributions)?,
            self.tolerance,
            dict,
            ego,
            route,
        ))
    }
}

/// Whether a closed-loop driver takes its near ties toward its route: the same rule for every
/// planner of the evaluation, `prefer` (what `agent run` does) or `off` (the ablation: each
/// planner's own ranking alone).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RouteRule {
    #[default]
    Prefer,
    Off,
}

impl RouteRule {
    pub const ALL: [RouteRule; 2] = [RouteRule::Prefer, RouteRule::Off];

    pub fn name(self) -> &'static str {
        match self {
            RouteRule::Prefer => "prefer",
            RouteRule::Off => "off",
        }
    }

    /// The route a driver's choice sees under this rule.
    pub fn route(self, route: Option<&Route>) -> Option<&Route> {
        match self {
            RouteRule::Prefer => route,
            RouteRule::Off => None,
        }
    }
}

impl std::fmt::Display for RouteRule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`RouteRule::ALL`].
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown route rule `{0}`: expected `prefer` or `off`")]
pub struct UnknownRouteRule(pub String);

impl std::str::FromStr for RouteRule {
    type Err = UnknownRouteRule;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RouteRule::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| UnknownRouteRule(s.to_string()))
    }
}

/// `plan` with the candidates within `tolerance` of the best re-ranked by how near their ends
/// lead to `route` (none: the plan as it is).
pub fn toward_route(
    plan: Plan,
    tolerance: f32,
    dict: &Dictionary,
    ego: &Pose2,
    route: Option<&Route>,
) -> Plan {
    match route {
        Some(r) => plan.toward(tolerance, &route_penalty(dict, ego, r)),
        None => plan,
    }
}
