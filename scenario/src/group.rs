//! Vehicle groups: `count` road users of one kind that share their start and goal regions,
//! speeds and communication settings, so a family of 30 cars is one entry, not thirty.

use crate::region::Region;
use serde::{Deserialize, Serialize};
use std::fmt;

/// What kind of road user an agent is; decides its default footprint and whether it moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    Car,
    Truck,
    Pedestrian,
    /// Road infrastructure (smart traffic light, roadside unit): static, may communicate.
    Infrastructure,
}

impl AgentKind {
    /// Default footprint (length along the heading, width), metres (docs/design.md,
    /// "Defaults").
    pub fn footprint(self) -> (f64, f64) {
        match self {
            AgentKind::Car => (4.5, 1.8),
            AgentKind::Truck => (8.0, 2.5),
            AgentKind::Pedestrian => (0.8, 0.8),
            AgentKind::Infrastructure => (1.0, 1.0),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            AgentKind::Car => "car",
            AgentKind::Truck => "truck",
            AgentKind::Pedestrian => "pedestrian",
            AgentKind::Infrastructure => "infrastructure",
        }
    }
}

impl fmt::Display for AgentKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// `count` vehicles of one kind sharing regions, speeds and communication settings.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    pub name: String,
    pub kind: AgentKind,
    #[serde(default = "default_count")]
    pub count: usize,
    /// Footprint override, metres; defaults from `kind`.
    pub length: Option<f64>,
    pub width: Option<f64>,
    /// How many of this group (the first ones) may communicate; default all of them.
    pub communicating: Option<usize>,
    /// Rank in the communicating order: lower comes first, ties are shuffled per seed.
    #[serde(default)]
    pub comm_priority: u32,
    /// Parked for the whole episode at its start position (infrastructure always is).
    #[serde(default, rename = "static")]
    pub is_static: bool,
    /// Heading of static vehicles, degrees counter-clockwise from +x.
    pub heading_deg: Option<f64>,
    pub start: Region,
    /// Mobile vehicles drive the straight segment start → goal, then park at the goal.
    pub goal: Option<Region>,
    /// Speed range, m/s: every speed of the profile is drawn from it.
    pub speed: Option<[f64; 2]>,
    /// Wait at the start before driving, seconds (drawn per vehicle).
    pub delay: Option<[f64; 2]>,
    /// Seconds between speed knots (speed varies linearly between them); absent = constant.
    pub speed_change_every: Option<f64>,
    /// Time the vehicle to reach a point together with another group's first vehicle.
    pub pace: Option<Pace>,
}

fn default_count() -> usize {
    1
}

impl Group {
    /// Footprint (length, width), metres.
    pub fn footprint(&self) -> (f64, f64) {
        let (l, w) = self.kind.footprint();
        (self.length.unwrap_or(l), self.width.unwrap_or(w))
    }

    pub fn is_static(&self) -> bool {
        self.is_static || self.kind == AgentKind::Infrastructure
    }

    pub fn communicating(&self) -> usize {
        self.communicating.unwrap_or(self.count)
    }
}

/// Pacing: the vehicle's departure is shifted so that its centre passes closest to `at`
/// `offset` seconds (drawn uniformly) after the first vehicle of group `with` does. A shift
/// before t = 0 means the vehicle enters the episode already driving.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pace {
    pub with: String,
    pub at: [f64; 2],
    pub offset: [f64; 2],
}
