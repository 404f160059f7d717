//! Scenario files (`scenarios/*.yaml`): the map, vehicle groups, sensors, timing, radio range
//! and seed of one scenario family. Every struct denies unknown fields, so a typo is an error,
//! and every default lives in one `Default` impl below, taken from `mate_wire::defaults`.
//!
//! Parsing is two steps: serde_yaml checks syntax and types (its errors carry line and
//! column), then [`Scenario::validate`] checks what types cannot say (ranges, references
//! between groups, counts against the n_com sweep) and names the offending field.

use mate_wire::defaults as wire;
use mate_wire::{BevGrid, Pose2};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::fmt;
use std::path::Path;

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
    /// Default footprint (length along the heading, width), metres (DESIGN.md defaults).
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

/// One scenario family, as read from its YAML file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Family name; defaults to the file stem.
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Seed used when the command line gives none.
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub timing: Timing,
    #[serde(default)]
    pub sensors: SensorConfig,
    #[serde(default)]
    pub communication: Communication,
    #[serde(default)]
    pub map: MapConfig,
    #[serde(default)]
    pub generation: GenerationConfig,
    /// The fixed held-out evaluation suite (`coordinator eval`).
    #[serde(default)]
    pub suite: Suite,
    pub groups: Vec<Group>,
}

/// Seeds `first_seed .. first_seed + episodes`. Training and validation seeds start at
/// [`FIRST_TRAINING_SEED`] (models/README.md), so a suite must end below it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Suite {
    pub first_seed: u64,
    pub episodes: usize,
}

/// The lowest seed models/train.py draws (its validation seeds; training seeds are higher).
pub const FIRST_TRAINING_SEED: u64 = 900_000;

impl Default for Suite {
    fn default() -> Self {
        Self {
            first_seed: 0,
            episodes: 100,
        }
    }
}

impl Suite {
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.episodes as u64)
            .map(|e| self.first_seed + e)
            .collect()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Simulation step, seconds: one ground-truth pose per step.
    pub dt: f64,
    /// Perception frame period, seconds; a whole multiple of `dt`.
    pub frame_dt: f64,
    /// Episode length, seconds: every vehicle must reach its goal by then.
    pub duration: f64,
    /// Past frames the forecaster sees (T⁻) and future frames it predicts (T⁺).
    pub t_past: usize,
    pub t_future: usize,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            dt: wire::SIM_DT,
            frame_dt: wire::FRAME_DT,
            duration: 20.0,
            t_past: wire::T_PAST,
            t_future: wire::T_FUTURE,
        }
    }
}

impl Timing {
    /// Sim steps per perception frame.
    pub fn frame_steps(&self) -> usize {
        (self.frame_dt / self.dt).round().max(1.0) as usize
    }

    /// Poses per agent: t = 0, dt, …, duration.
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize + 1
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    pub lidar: LidarConfig,
    pub raster: RasterConfig,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarConfig {
    /// Beams per scan, evenly spaced counter-clockwise from straight ahead.
    pub beams: usize,
    /// Range limit, metres.
    pub range: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: wire::LIDAR_BEAMS,
            range: wire::LIDAR_RANGE,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RasterConfig {
    /// Cells per side.
    pub size: usize,
    /// Metres per cell.
    pub resolution: f64,
}

impl Default for RasterConfig {
    fn default() -> Self {
        Self {
            size: wire::RASTER_SIZE,
            resolution: wire::RASTER_RESOLUTION,
        }
    }
}

impl RasterConfig {
    pub fn grid(&self) -> BevGrid {
        BevGrid {
            size: self.size,
            resolution: self.resolution,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Communication {
    /// Peers further apart than this (metres) do not hear each other.
    pub radio_range: f64,
    /// The n_com sweep: a run with n_com = n lets the first n of the communicating order talk.
    pub n_com: Vec<usize>,
}

impl Default for Communication {
    fn default() -> Self {
        Self {
            radio_range: wire::RADIO_RANGE,
            n_com: vec![1],
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// World rectangle drawn by `render`; purely for display.
    pub extent: Extent,
    /// Shorthand for a four-way junction whose corners are buildings.
    pub junction: Option<Junction>,
    /// Further buildings: they occlude lidar, nothing else.
    pub buildings: Vec<BuildingSpec>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Extent {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Default for Extent {
    fn default() -> Self {
        Self {
            min: [-60.0, -60.0],
            max: [60.0, 60.0],
        }
    }
}

/// Two perpendicular roads crossing at `center`, axis-aligned; the four corner blocks are
/// buildings of `block` × `block` metres set back `road_half_width + sidewalk` from the axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Junction {
    #[serde(default)]
    pub center: [f64; 2],
    pub road_half_width: f64,
    #[serde(default = "default_sidewalk")]
    pub sidewalk: f64,
    #[serde(default = "default_block")]
    pub block: f64,
}

fn default_sidewalk() -> f64 {
    2.0
}

fn default_block() -> f64 {
    50.0
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuildingSpec {
    pub center: [f64; 2],
    /// Extent along the heading and across it, metres.
    pub size: [f64; 2],
    #[serde(default)]
    pub heading_deg: f64,
}

/// A building in the world: an oriented box, world metres and radians.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Building {
    pub center: [f64; 2],
    pub length: f64,
    pub width: f64,
    pub heading: f64,
}

impl Building {
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.center[0], self.center[1], self.heading)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GenerationConfig {
    /// Minimum gap between any two footprints in the ground truth, metres.
    pub clearance: f64,
    /// Speed-profile draws per vehicle and route before its route is re-drawn.
    pub max_redraws: usize,
    /// Route re-draws (fresh start and goal) per vehicle before the attempt restarts.
    pub max_replacements: usize,
    /// Whole-scenario attempts (fresh start and goal positions) before giving up.
    pub max_attempts: usize,
    /// Position draws per vehicle when placing starts and goals.
    pub placement_tries: usize,
}

impl Default for GenerationConfig {
    fn default() -> Self {
        Self {
            clearance: 0.5,
            max_redraws: 300,
            max_replacements: 5,
            max_attempts: 20,
            placement_tries: 200,
        }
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

/// Where a start or goal is drawn, world metres. Written as a one-key map, e.g.
/// `{box: {center: [0, -40], size: [0.4, 10]}}`.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Region {
    /// Exactly this point.
    Point([f64; 2]),
    /// Uniform in an axis-aligned rectangle.
    Box { center: [f64; 2], size: [f64; 2] },
    /// Uniform inside a disc.
    Disc { center: [f64; 2], radius: f64 },
    /// Uniform on a circle (its boundary), optionally only on an arc of angles in degrees.
    Circle {
        center: [f64; 2],
        radius: f64,
        arc_deg: Option<[f64; 2]>,
    },
    /// The i-th vehicle of the group at `origin + i·step`, jittered by ±`jitter` metres
    /// along `step`: queues and rows of parked vehicles.
    Row {
        origin: [f64; 2],
        step: [f64; 2],
        jitter: f64,
    },
    /// Goals only: on the circle of `radius` around `center`, opposite the start's bearing
    /// from `center`, ± half of `spread_deg`.
    Across {
        center: [f64; 2],
        radius: f64,
        spread_deg: f64,
    },
}

/// serde_yaml 0.9 reads enums only from `!tags`; this reads the one-key map instead, inside
/// the map itself, so every error in a region keeps its path and line.
impl<'de> Deserialize<'de> for Region {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(rename_all = "snake_case")]
        enum Key {
            Point,
            Box,
            Disc,
            Circle,
            Row,
            Across,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct BoxSpec {
            center: [f64; 2],
            size: [f64; 2],
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct DiscSpec {
            center: [f64; 2],
            radius: f64,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct CircleSpec {
            center: [f64; 2],
            radius: f64,
            #[serde(default)]
            arc_deg: Option<[f64; 2]>,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct RowSpec {
            origin: [f64; 2],
            step: [f64; 2],
            #[serde(default)]
            jitter: f64,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct AcrossSpec {
            center: [f64; 2],
            radius: f64,
            spread_deg: f64,
        }
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Region;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a region: a map with one key of `point`, `box`, `disc`, `circle`, `row`, `across`")
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<Region, A::Error> {
                use serde::de::Error;
                let Some(key) = map.next_key::<Key>()? else {
                    return Err(A::Error::custom(
                        "an empty region; expected one key of `point`, `box`, `disc`, `circle`, `row`, `across`",
                    ));
                };
                let region = match key {
                    Key::Point => Region::Point(map.next_value()?),
                    Key::Box => {
                        let b: BoxSpec = map.next_value()?;
                        Region::Box {
                            center: b.center,
                            size: b.size,
                        }
                    }
                    Key::Disc => {
                        let d: DiscSpec = map.next_value()?;
                        Region::Disc {
                            center: d.center,
                            radius: d.radius,
                        }
                    }
                    Key::Circle => {
                        let c: CircleSpec = map.next_value()?;
                        Region::Circle {
                            center: c.center,
                            radius: c.radius,
                            arc_deg: c.arc_deg,
                        }
                    }
                    Key::Row => {
                        let r: RowSpec = map.next_value()?;
                        Region::Row {
                            origin: r.origin,
                            step: r.step,
                            jitter: r.jitter,
                        }
                    }
                    Key::Across => {
                        let a: AcrossSpec = map.next_value()?;
                        Region::Across {
                            center: a.center,
                            radius: a.radius,
                            spread_deg: a.spread_deg,
                        }
                    }
                };
                if let Some(extra) = map.next_key::<String>()? {
                    return Err(A::Error::custom(format!(
                        "a region with exactly one key, `{extra}` is a second one"
                    )));
                }
                Ok(region)
            }
        }
        d.deserialize_map(V)
    }
}

impl Region {
    /// Draws a point for the `index`-th vehicle of its group; `start` is that vehicle's start
    /// (used by `across`).
    pub fn sample<R: Rng>(&self, rng: &mut R, index: usize, start: (f64, f64)) -> (f64, f64) {
        let mut uniform = |lo: f64, hi: f64| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        match *self {
            Region::Point([x, y]) => (x, y),
            Region::Box { center, size } => (
                center[0] + uniform(-size[0] / 2.0, size[0] / 2.0),
                center[1] + uniform(-size[1] / 2.0, size[1] / 2.0),
            ),
            Region::Disc { center, radius } => {
                let r = radius * uniform(0.0, 1.0).sqrt();
                let a = uniform(0.0, TAU);
                (center[0] + r * a.cos(), center[1] + r * a.sin())
            }
            Region::Circle {
                center,
                radius,
                arc_deg,
            } => {
                let [lo, hi] = arc_deg.unwrap_or([0.0, 360.0]);
                let a = uniform(lo, hi).to_radians();
                (center[0] + radius * a.cos(), center[1] + radius * a.sin())
            }
            Region::Row {
                origin,
                step,
                jitter,
            } => {
                let norm = step[0].hypot(step[1]).max(1e-12);
                let j = uniform(-jitter, jitter);
                let k = index as f64;
                (
                    origin[0] + k * step[0] + j * step[0] / norm,
                    origin[1] + k * step[1] + j * step[1] / norm,
                )
            }
            Region::Across {
                center,
                radius,
                spread_deg,
            } => {
                let bearing = (start.1 - center[1]).atan2(start.0 - center[0]);
                let half = spread_deg.to_radians() / 2.0;
                let a = bearing + std::f64::consts::PI + uniform(-half, half);
                (center[0] + radius * a.cos(), center[1] + radius * a.sin())
            }
        }
    }
}

/// A scenario file that cannot be used. Display: `FILE: line L column C: field `x`: …`.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("{file}: {}{message}", location_prefix(*line, *column))]
    Parse {
        file: String,
        line: Option<usize>,
        column: Option<usize>,
        message: String,
    },
    #[error("{file}: field `{field}`: expected {expected}")]
    Invalid {
        file: String,
        field: String,
        expected: String,
    },
}

fn location_prefix(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("line {l} column {c}: "),
        (Some(l), None) => format!("line {l}: "),
        _ => String::new(),
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Io {
            file: file.clone(),
            error,
        })?;
        Self::from_str(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors and gives the default
    /// family name (its stem).
    pub fn from_str(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario =
            serde_yaml::from_str(text).map_err(|e| parse_error(file, &e))?;
        if scenario.name.is_empty() {
            scenario.name = Path::new(file)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        scenario.validate(file)?;
        Ok(scenario)
    }

    /// Every building of the map (junction corners first), world metres and radians.
    pub fn buildings(&self) -> Vec<Building> {
        let mut out = Vec::new();
        if let Some(j) = &self.map.junction {
            let near = j.road_half_width + j.sidewalk;
            let mid = near + j.block / 2.0;
            for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
                out.push(Building {
                    center: [j.center[0] + sx * mid, j.center[1] + sy * mid],
                    length: j.block,
                    width: j.block,
                    heading: 0.0,
                });
            }
        }
        out.extend(self.map.buildings.iter().map(|b| Building {
            center: b.center,
            length: b.size[0],
            width: b.size[1],
            heading: b.heading_deg.to_radians(),
        }));
        out
    }

    /// Vehicles in total.
    pub fn agent_count(&self) -> usize {
        self.groups.iter().map(|g| g.count).sum()
    }

    /// Vehicles allowed to communicate, i.e. the length of the communicating order.
    pub fn eligible_count(&self) -> usize {
        self.groups.iter().map(Group::communicating).sum()
    }

    /// Checks what the types cannot: ranges, references and counts.
    pub fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let bad = |field: &str, expected: String| ScenarioError::Invalid {
            file: file.to_string(),
            field: field.to_string(),
            expected,
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("a positive number, got {v}")))
            }
        };
        let range = |field: &str, r: [f64; 2], min: f64| {
            if r.iter().all(|v| v.is_finite()) && r[0] >= min && r[0] <= r[1] {
                Ok(())
            } else {
                Err(bad(
                    field,
                    format!(
                        "[low, high] with {min} <= low <= high, got [{}, {}]",
                        r[0], r[1]
                    ),
                ))
            }
        };

        let suite_end = self
            .suite
            .first_seed
            .saturating_add(self.suite.episodes as u64);
        if self.suite.episodes == 0 || suite_end > FIRST_TRAINING_SEED {
            return Err(bad(
                "suite",
                format!(
                    "at least one episode, all seeds below the training seeds ({FIRST_TRAINING_SEED}); got first_seed {} and {} episodes",
                    self.suite.first_seed, self.suite.episodes
                ),
            ));
        }
        let t = &self.timing;
        positive("timing.dt", t.dt)?;
        positive("timing.frame_dt", t.frame_dt)?;
        let ratio = t.frame_dt / t.dt;
        if (ratio - ratio.round()).abs() > 1e-6 || ratio.round() < 1.0 {
            return Err(bad(
                "timing.frame_dt",
                format!(
                    "a whole multiple of timing.dt = {}, got {}",
                    t.dt, t.frame_dt
                ),
            ));
        }
        positive("timing.duration", t.duration)?;
        if t.duration / t.dt > 1e6 {
            return Err(bad(
                "timing.duration",
                "at most a million steps of timing.dt".into(),
            ));
        }
        if t.t_past == 0 || t.t_future == 0 {
            return Err(bad(
                "timing.t_past",
                "t_past and t_future of at least 1 frame".into(),
            ));
        }
        let needed = (t.t_past + t.t_future) as f64 * t.frame_dt;
        if t.duration + 1e-9 < needed {
            return Err(bad(
                "timing.duration",
                format!(
                    "at least (t_past + t_future) · frame_dt = {needed} s, got {}",
                    t.duration
                ),
            ));
        }

        let s = &self.sensors;
        if s.lidar.beams == 0 || s.lidar.beams > 100_000 {
            return Err(bad(
                "sensors.lidar.beams",
                format!("1 to 100000 beams, got {}", s.lidar.beams),
            ));
        }
        positive("sensors.lidar.range", s.lidar.range)?;
        if s.raster.size < 2 || s.raster.size > 4096 {
            return Err(bad(
                "sensors.raster.size",
                format!("2 to 4096 cells, got {}", s.raster.size),
            ));
        }
        positive("sensors.raster.resolution", s.raster.resolution)?;

        let c = &self.communication;
        if !non_negative(c.radio_range) {
            return Err(bad(
                "communication.radio_range",
                format!("a distance >= 0, got {}", c.radio_range),
            ));
        }
        let eligible = self.eligible_count();
        if c.n_com.is_empty() {
            return Err(bad(
                "communication.n_com",
                "a non-empty list of vehicle counts".into(),
            ));
        }
        for (i, &n) in c.n_com.iter().enumerate() {
            if n == 0 || n > eligible {
                return Err(bad(
                    &format!("communication.n_com[{i}]"),
                    format!("1 to {eligible} (the vehicles allowed to communicate), got {n}"),
                ));
            }
        }

        let e = &self.map.extent;
        if !(e.min[0] < e.max[0]
            && e.min[1] < e.max[1]
            && e.min.iter().chain(&e.max).all(|v| v.is_finite()))
        {
            return Err(bad(
                "map.extent",
                "finite min below max on both axes".into(),
            ));
        }
        if let Some(j) = &self.map.junction {
            if !j.center.iter().all(|v| v.is_finite()) {
                return Err(bad(
                    "map.junction.center",
                    "a point of finite coordinates".into(),
                ));
            }
            positive("map.junction.road_half_width", j.road_half_width)?;
            positive("map.junction.block", j.block)?;
            if !non_negative(j.sidewalk) {
                return Err(bad(
                    "map.junction.sidewalk",
                    format!("a width >= 0, got {}", j.sidewalk),
                ));
            }
        }
        for (i, b) in self.map.buildings.iter().enumerate() {
            positive(
                &format!("map.buildings[{i}].size"),
                b.size[0].min(b.size[1]),
            )?;
            if !(b.center.iter().all(|v| v.is_finite()) && b.heading_deg.is_finite()) {
                return Err(bad(
                    &format!("map.buildings[{i}]"),
                    "a finite centre and heading".into(),
                ));
            }
        }

        let g = &self.generation;
        if !non_negative(g.clearance) {
            return Err(bad(
                "generation.clearance",
                format!("a gap >= 0 m, got {}", g.clearance),
            ));
        }
        for (field, v) in [
            ("max_redraws", g.max_redraws),
            ("max_attempts", g.max_attempts),
            ("placement_tries", g.placement_tries),
        ] {
            if v == 0 {
                return Err(bad(&format!("generation.{field}"), "at least 1".into()));
            }
        }

        if self.groups.is_empty() {
            return Err(bad("groups", "at least one vehicle group".into()));
        }
        for (gi, grp) in self.groups.iter().enumerate() {
            let f = |name: &str| format!("groups[{gi}].{name}");
            if grp.name.is_empty() {
                return Err(bad(&f("name"), "a non-empty name".into()));
            }
            if self.groups[..gi].iter().any(|o| o.name == grp.name) {
                return Err(bad(
                    &f("name"),
                    format!("a name no other group uses, `{}` is taken", grp.name),
                ));
            }
            if grp.count == 0 || grp.count > 10_000 {
                return Err(bad(
                    &f("count"),
                    format!("1 to 10000 vehicles, got {}", grp.count),
                ));
            }
            if grp.heading_deg.is_some_and(|h| !h.is_finite()) {
                return Err(bad(&f("heading_deg"), "a finite angle in degrees".into()));
            }
            let (l, w) = grp.footprint();
            positive(&f("length"), l)?;
            positive(&f("width"), w)?;
            if grp.communicating() > grp.count {
                return Err(bad(
                    &f("communicating"),
                    format!("at most count = {}, got {}", grp.count, grp.communicating()),
                ));
            }
            check_region(&grp.start, false).map_err(|m| bad(&f("start"), m))?;
            if grp.is_static() {
                for (name, present) in [
                    ("goal", grp.goal.is_some()),
                    ("speed", grp.speed.is_some()),
                    ("delay", grp.delay.is_some()),
                    ("speed_change_every", grp.speed_change_every.is_some()),
                    ("pace", grp.pace.is_some()),
                ] {
                    if present {
                        return Err(bad(
                            &f(name),
                            "no such field on a static group (static vehicles and infrastructure do not move)".into(),
                        ));
                    }
                }
                continue;
            }
            if grp.heading_deg.is_some() {
                return Err(bad(
                    &f("heading_deg"),
                    "no heading on a mobile group (it faces from start to goal); set `static: true` to park it".into(),
                ));
            }
            let Some(goal) = &grp.goal else {
                return Err(bad(
                    &f("goal"),
                    "a goal region for a mobile group (or `static: true`)".into(),
                ));
            };
            check_region(goal, true).map_err(|m| bad(&f("goal"), m))?;
            let Some(speed) = grp.speed else {
                return Err(bad(
                    &f("speed"),
                    "a speed range [low, high] in m/s for a mobile group".into(),
                ));
            };
            range(&f("speed"), speed, 0.0)?;
            positive(&f("speed"), speed[0])?;
            if let Some(d) = grp.delay {
                range(&f("delay"), d, 0.0)?;
            }
            if let Some(k) = grp.speed_change_every {
                positive(&f("speed_change_every"), k)?;
            }
            if let Some(p) = &grp.pace {
                if grp.delay.is_some() {
                    return Err(bad(
                        &f("delay"),
                        "either `delay` or `pace`, not both (pace sets the departure)".into(),
                    ));
                }
                let earlier = self.groups[..gi].iter().find(|o| o.name == p.with);
                match earlier {
                    Some(o) if !o.is_static() => {}
                    Some(_) => {
                        return Err(bad(
                            &f("pace.with"),
                            format!("a mobile group, `{}` is static", p.with),
                        ));
                    }
                    None => {
                        return Err(bad(
                            &f("pace.with"),
                            format!(
                                "the name of a mobile group listed before this one, got `{}`",
                                p.with
                            ),
                        ));
                    }
                }
                if !(p.offset[0].is_finite()
                    && p.offset[1].is_finite()
                    && p.offset[0] <= p.offset[1])
                {
                    return Err(bad(
                        &f("pace.offset"),
                        "[low, high] seconds with low <= high".into(),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// False for NaN and infinities as well as negatives.
fn non_negative(v: f64) -> bool {
    v.is_finite() && v >= 0.0
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

fn check_region(r: &Region, is_goal: bool) -> Result<(), String> {
    let numbers: Vec<f64> = match r {
        Region::Point(p) => p.to_vec(),
        Region::Box { center, size } => [*center, *size].concat(),
        Region::Disc { center, radius } => vec![center[0], center[1], *radius],
        Region::Circle {
            center,
            radius,
            arc_deg,
        } => [
            center.as_slice(),
            &[*radius],
            &arc_deg.unwrap_or([0.0, 360.0]),
        ]
        .concat(),
        Region::Row {
            origin,
            step,
            jitter,
        } => [origin.as_slice(), step, &[*jitter]].concat(),
        Region::Across {
            center,
            radius,
            spread_deg,
        } => vec![center[0], center[1], *radius, *spread_deg],
    };
    if !numbers.iter().all(|v| v.is_finite()) {
        return Err("a region of finite numbers".into());
    }
    match r {
        Region::Box { size, .. } if !(non_negative(size[0]) && non_negative(size[1])) => {
            Err("a box with sizes >= 0".into())
        }
        Region::Disc { radius, .. } | Region::Circle { radius, .. } if !positive(*radius) => {
            Err(format!("a radius > 0, got {radius}"))
        }
        Region::Row { jitter, .. } if !non_negative(*jitter) => {
            Err("a row with jitter >= 0".into())
        }
        Region::Across { .. } if !is_goal => Err(
            "one of point, box, disc, circle or row (`across` is relative to a start: goals only)"
                .into(),
        ),
        Region::Across {
            radius, spread_deg, ..
        } if !(positive(*radius) && (0.0..=360.0).contains(spread_deg)) => {
            Err("an `across` region with radius > 0 and 0 <= spread_deg <= 360".into())
        }
        _ => Ok(()),
    }
}

/// serde_yaml renders "path: message at line L column C"; reshape it to the project's form
/// ("line L column C: field `path`: message") with the location taken from the error itself.
fn parse_error(file: &str, e: &serde_yaml::Error) -> ScenarioError {
    let (line, column) = match e.location() {
        Some(loc) => (Some(loc.line()), Some(loc.column())),
        None => (None, None),
    };
    let mut message = e.to_string();
    if let Some(at) = message.rfind(" at line ") {
        message.truncate(at);
    }
    // A leading "groups[1].speed: " is the path to the field; unknown-field errors name the
    // offending key themselves.
    if let Some((path, rest)) = message.split_once(": ")
        && !path.contains(' ')
        && !path.is_empty()
    {
        message = format!("field `{path}`: {rest}");
    }
    ScenarioError::Parse {
        file: file.to_string(),
        line,
        column,
        message,
    }
}

impl fmt::Display for AgentKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "
groups:
  - name: cars
    kind: car
    count: 3
    speed: [5, 10]
    start: {box: {center: [0, -30], size: [20, 2]}}
    goal: {box: {center: [0, 30], size: [20, 2]}}
";

    #[test]
    fn minimal_file_takes_the_defaults() {
        let s = Scenario::from_str(MINIMAL, "dir/minimal.yaml").unwrap();
        assert_eq!(s.name, "minimal");
        assert_eq!(s.timing.dt, wire::SIM_DT);
        assert_eq!(s.timing.frame_steps(), 5);
        assert_eq!(s.sensors.lidar.beams, wire::LIDAR_BEAMS);
        assert_eq!(s.sensors.raster.grid(), BevGrid::default());
        assert_eq!(s.communication.radio_range, wire::RADIO_RANGE);
        assert_eq!(s.groups[0].footprint(), (4.5, 1.8));
        assert_eq!(s.eligible_count(), 3);
    }

    fn err(text: &str) -> String {
        Scenario::from_str(text, "bad.yaml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn unknown_field_names_file_line_and_field() {
        let text = MINIMAL.replace("    count: 3", "    count: 3\n    colour: red");
        let e = err(&text);
        assert!(e.starts_with("bad.yaml: line 6 column 5: "), "{e}");
        assert!(e.contains("unknown field `colour`"), "{e}");
        assert!(e.contains("groups[0]"), "{e}");
    }

    #[test]
    fn wrong_type_names_the_field() {
        let e = err(&MINIMAL.replace("speed: [5, 10]", "speed: fast"));
        assert!(e.starts_with("bad.yaml: line "), "{e}");
        assert!(e.contains("groups[0].speed"), "{e}");
        let e = err(&MINIMAL.replace("kind: car", "kind: bicycle"));
        assert!(
            e.contains("unknown variant `bicycle`") && e.contains("groups[0].kind"),
            "{e}"
        );
        let e = err(&MINIMAL.replace("{box: {center: [0, 30], size: [20, 2]}}", "{square: 3}"));
        assert!(e.contains("groups[0].goal") && e.contains("square"), "{e}");
        let e = err("groups: [\n  - name: x\n    kind: car\n  bad indentation");
        assert!(e.starts_with("bad.yaml: line "), "{e}");
    }

    #[test]
    fn inconsistent_values_name_the_field_and_what_is_expected() {
        let cases = [
            (
                MINIMAL.replace("[5, 10]", "[10, 5]"),
                "field `groups[0].speed`: expected [low, high]",
            ),
            (
                format!("{MINIMAL}communication: {{n_com: [1, 4]}}\n"),
                "field `communication.n_com[1]`: expected 1 to 3",
            ),
            (
                format!("{MINIMAL}timing: {{frame_dt: 0.25}}\n"),
                "field `timing.frame_dt`: expected a whole multiple",
            ),
            (
                MINIMAL.replace(
                    "    goal:",
                    "    pace: {with: nobody, at: [0, 0], offset: [0, 1]}\n    goal:",
                ),
                "groups[0].pace.with",
            ),
            (
                MINIMAL.replace("{box: {center: [0, -30]", "{across: {center: [0, -30]"),
                "groups[0].start",
            ),
            (
                MINIMAL.replace("    speed: [5, 10]\n", ""),
                "field `groups[0].speed`: expected a speed range",
            ),
            (
                MINIMAL.replace("    count: 3", "    count: 3\n    static: true"),
                "field `groups[0].goal`: expected no such field",
            ),
            (
                MINIMAL.replace("    count: 3", "    count: 3\n    communicating: 4"),
                "groups[0].communicating",
            ),
        ];
        for (text, want) in cases {
            let e = err(&text);
            assert!(
                e.starts_with("bad.yaml: ") && e.contains(want),
                "{e}\n  wanted: {want}"
            );
        }
    }

    #[test]
    fn regions_sample_inside_themselves() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let across = Region::Across {
            center: [0.0, 0.0],
            radius: 50.0,
            spread_deg: 0.0,
        };
        let (x, y) = across.sample(&mut rng, 0, (50.0, 0.0));
        assert!((x + 50.0).abs() < 1e-9 && y.abs() < 1e-9);
        let row = Region::Row {
            origin: [5.0, -10.0],
            step: [0.0, -10.0],
            jitter: 0.0,
        };
        assert_eq!(row.sample(&mut rng, 2, (0.0, 0.0)), (5.0, -30.0));
        let circle = Region::Circle {
            center: [1.0, 1.0],
            radius: 3.0,
            arc_deg: None,
        };
        for _ in 0..10 {
            let (x, y) = circle.sample(&mut rng, 0, (0.0, 0.0));
            assert!(((x - 1.0).hypot(y - 1.0) - 3.0).abs() < 1e-9);
        }
    }
}
