//! The argument blocks every MATE binary shares, one struct per concept, flattened into each
//! subcommand so that a flag is spelled and explained the same everywhere:
//! [`ScenarioArg`] / [`ScenariosArg`], [`ModelArgs`], [`EpisodeArgs`], [`PlannerArgs`] and
//! [`NetArgs`]. Each converts into the plain settings the libraries take
//! ([`mate_planner::PlannerConfig`], [`mate_net::NetSettings`]), and the blocks a coordinator
//! passes on to its children have `to_args()`, tested to round-trip.
//!
//! Also the one logging set-up of every process ([`init_logging`]) and the one handling of
//! SIGINT and SIGTERM ([`interrupt`]).

pub mod interrupt;

use mate_net::NetSettings;
use mate_planner::{FusionRule, PlannerConfig, ReplyEncoding, SelfExclusion};
use mate_scenario::{Override, Scenario, ScenarioError};
use std::path::PathBuf;

/// One scenario file, the first positional argument, and `--set` overrides of its fields.
#[derive(Clone, Debug, clap::Args)]
pub struct ScenarioArg {
    /// Scenario file (YAML), e.g. scenarios/crisscross.yaml.
    #[arg(value_name = "SCENARIO")]
    pub scenario: PathBuf,
    /// Replace one field of the scenario for this run, e.g. `--set conditions.link.loss=0.3`
    /// (repeatable). KEY is the field's path in the file, list items by index; VALUE is YAML.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<Override>,
}

impl ScenarioArg {
    /// The file, loaded and validated, with the overrides applied.
    pub fn load(&self) -> Result<Scenario, ScenarioError> {
        load_with(&self.scenario, &self.sets)
    }

    /// `SCENARIO --set …` for a child process.
    pub fn to_args(&self) -> Vec<String> {
        std::iter::once(self.scenario.display().to_string())
            .chain(set_args(&self.sets))
            .collect()
    }
}

/// `--set KEY=VALUE` for each override.
pub fn set_args(sets: &[Override]) -> Vec<String> {
    sets.iter()
        .flat_map(|o| ["--set".to_string(), o.to_string()])
        .collect()
}

/// `path` loaded with `sets` applied.
pub fn load_with(path: &std::path::Path, sets: &[Override]) -> Result<Scenario, ScenarioError> {
    Scenario::load(path)?.with_overrides(&path.display().to_string(), sets)
}

/// Several scenario files, or directories of them, and `--set` overrides for each.
#[derive(Clone, Debug, clap::Args)]
pub struct ScenariosArg {
    /// Scenario files (YAML), or directories whose *.yaml files are taken in name order.
    #[arg(value_name = "SCENARIO", required = true, num_args = 1..)]
    pub scenarios: Vec<PathBuf>,
    /// Replace one field of every scenario for this run, e.g. `--set conditions.link.loss=0.3`
    /// (repeatable). KEY is the field's path in the file, list items by index; VALUE is YAML.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<Override>,
}

impl ScenariosArg {
    /// The files named, directories expanded to their `*.yaml` files in name order.
    pub fn files(&self) -> std::io::Result<Vec<PathBuf>> {
        let mut out = Vec::new();
        for p in &self.scenarios {
            if p.is_dir() {
                let mut files: Vec<PathBuf> = std::fs::read_dir(p)?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|f| f.extension().is_some_and(|x| x == "yaml"))
                    .collect();
                files.sort();
                out.extend(files);
            } else {
                out.push(p.clone());
            }
        }
        Ok(out)
    }
}

/// `--model`.
#[derive(Clone, Debug, clap::Args)]
pub struct ModelArgs {
    /// The ONNX occupancy forecaster, run with tract (models/README.md says how it is trained).
    #[arg(long, value_name = "FILE", default_value = "models/forecaster.onnx")]
    pub model: PathBuf,
}

impl Default for ModelArgs {
    fn default() -> Self {
        Self {
            model: PathBuf::from("models/forecaster.onnx"),
        }
    }
}

/// `--episodes` and `--seed`: episode e of a run uses seed S + e. Each command says its
/// defaults in its own help.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct EpisodeArgs {
    /// Number of episodes.
    #[arg(long, value_name = "N", value_parser = parse_positive)]
    pub episodes: Option<usize>,
    /// First seed S.
    #[arg(long, value_name = "S", alias = "first-seed")]
    pub seed: Option<u64>,
}

impl EpisodeArgs {
    pub fn to_args(&self) -> Vec<String> {
        [flag("--episodes", self.episodes), flag("--seed", self.seed)]
            .into_iter()
            .flatten()
            .flatten()
            .collect()
    }
}

/// Which samples of each episode a forecaster training export keeps (`sim-server export`,
/// `coordinator export`), and whether it adds the kinematic prior.
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct SampleArgs {
    /// Keep every K-th eligible frame of each vehicle.
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = parse_positive)]
    pub stride: usize,
    /// Keep at most M samples per episode (a seeded random subset).
    #[arg(long, value_name = "M")]
    pub max_per_episode: Option<usize>,
    /// Also keep frames after a vehicle parked at its goal.
    #[arg(long)]
    pub include_arrived: bool,
    /// Also keep the views of static agents (roadside units, parked vehicles), which answer
    /// peers' queries like any contributor.
    #[arg(long)]
    pub include_static: bool,
    /// Add T⁺ input channels after the History's: the kinematic roll-out of the vehicle's own
    /// lidar tracks, its probability of another agent per cell and future frame, as bytes of
    /// 1/255 (mate-track's `prior`; meta.json says so). For a network trained on the prior.
    #[arg(long)]
    pub prior: bool,
}

/// `--connect`, `--listen`, `--cfg`: where a process's Zenoh session goes (after zenoh's
/// `examples/src/lib.rs`); `--routing` and `--routing-cell-m`: how an agent's queries find
/// its peers (`mate_agent::routing`).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct NetArgs {
    /// Router endpoint(s) to connect to, e.g. tcp/127.0.0.1:7447 (the coordinator's embedded
    /// router, or a zenohd when agents run on several hosts).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint(s) to listen on (not needed with a router).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Any other zenoh setting, as KEY:VALUE with a JSON5 value; repeatable.
    #[arg(long, value_name = "KEY:VALUE")]
    pub cfg: Vec<String>,
    /// Agents: how a query finds the peers. spatial (default): each agent serves the grid
    /// cells near it and an ego asks its own cell, so the router delivers a query only near
    /// its ego; flat: every query reaches every agent of the run. Every agent of a run must
    /// route alike.
    #[arg(long, value_enum, value_name = "HOW")]
    pub routing: Option<Routing>,
    /// Agents, spatial routing: side of a grid cell, metres. Default: half the radio range.
    #[arg(long, value_name = "METRES", value_parser = parse_positive_length)]
    pub routing_cell_m: Option<f64>,
    /// This process's credential from a secure run's credentials directory (`coordinator
    /// credentials`, or DIR/credentials of `coordinator run --secure`): its certificate
    /// `<user>.pem` (its key `<user>.key` and the run's `ca.pem` beside it; --connect must
    /// then be tls/…), or its `<user>.cred` password file. The router then admits it to its
    /// role only (mate_net::secure).
    #[arg(long, value_name = "FILE")]
    pub credentials: Option<PathBuf>,
}

/// A flooding peer, for `coordinator bench-flood`: `--flooders`, `--flood-factor` and
/// `--no-query-limit` (mate_agent::node).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct FloodArgs {
    /// Misbehave, for measurement: the agents of slots 0..K flood their peers, sending each
    /// of their queries --flood-factor times (the copies' replies are dropped). Distributed
    /// runs only.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub flooders: u32,
    /// Copies of each query a flooder sends.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub flood_factor: u32,
    /// Agents answer every query, however many an ego sends per frame (the baseline that
    /// shows what the per-ego limit is worth). Distributed runs only.
    #[arg(long)]
    pub no_query_limit: bool,
}

impl FloodArgs {
    /// Whether any flag is set, i.e. the run is not the honest default.
    pub fn any(&self) -> bool {
        self.flooders > 0 || self.no_query_limit
    }

    /// Copies of each query agent `id` sends: `--flood-factor` for a flooder, else 1.
    pub fn copies(&self, id: u32) -> u32 {
        if id < self.flooders {
            self.flood_factor
        } else {
            1
        }
    }

    /// The flags that are set, for an agent.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if self.flooders > 0 {
            args.extend([
                "--flooders".to_string(),
                self.flooders.to_string(),
                "--flood-factor".to_string(),
                self.flood_factor.to_string(),
            ]);
        }
        if self.no_query_limit {
            args.push("--no-query-limit".into());
        }
        args
    }
}

/// A deliberately slow agent, for measuring what one costs the others on the clock.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct StallArgs {
    /// Misbehave, for measurement: the agents of slots 0..K stall for --stall-ms after taking
    /// each observation, before they forecast (a process starved of CPU). Distributed runs only.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub stalled: u32,
    /// How long a stalled agent stalls per observation, ms.
    #[arg(long, default_value_t = 1000)]
    pub stall_ms: u64,
}

impl StallArgs {
    pub fn any(&self) -> bool {
        self.stalled > 0
    }

    /// How long agent `id` stalls per observation.
    pub fn of(&self, id: u32) -> std::time::Duration {
        if id < self.stalled {
            std::time::Duration::from_millis(self.stall_ms)
        } else {
            std::time::Duration::ZERO
        }
    }

    /// The flags that are set, for an agent.
    pub fn to_args(&self) -> Vec<String> {
        if !self.any() {
            return Vec::new();
        }
        vec![
            "--stalled".into(),
            self.stalled.to_string(),
            "--stall-ms".into(),
            self.stall_ms.to_string(),
        ]
    }
}

/// Frames on the wall clock instead of in lockstep (`sim-server serve --clock`).
#[derive(Clone, Copy, Debug, Default, clap::Args)]
pub struct ClockArgs {
    /// Publish frames on the wall clock, one every frame period / RATE (1 is real time, 2
    /// twice as fast), whatever the agents do. Each ego fuses the replies that have come by
    /// --reply-share of the frame and sends its plan; a plan that misses its frame is counted,
    /// and the vehicle goes on with its previous plan (closed loop), or the instance is
    /// scored as that plan's continuation, apart (open loop). Not reproducible: the same seed
    /// gives the same scenario but not the same outcomes. Default: lockstep.
    #[arg(long, value_name = "RATE", value_parser = positive_rate)]
    pub clock: Option<f64>,
    /// On the clock: the share of the frame after which an ego stops waiting for replies.
    #[arg(long, default_value_t = 0.8, requires = "clock", value_parser = share)]
    pub reply_share: f64,
}

fn positive_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(r) if r.is_finite() && r > 0.0 => Ok(r),
        _ => Err(format!("`{s}`: a real-time factor above 0, e.g. 1 or 0.5")),
    }
}

fn share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(r) if r > 0.0 && r < 1.0 => Ok(r),
        _ => Err(format!(
            "`{s}`: a share of the frame strictly between 0 and 1"
        )),
    }
}

impl ClockArgs {
    /// The flags that are set, for a sim-server.
    pub fn to_args(&self) -> Vec<String> {
        match self.clock {
            None => Vec::new(),
            Some(rate) => vec![
                "--clock".into(),
                rate.to_string(),
                "--reply-share".into(),
                self.reply_share.to_string(),
            ],
        }
    }
}

/// `--routing`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Routing {
    #[default]
    Spatial,
    Flat,
}

impl Routing {
    pub fn name(self) -> &'static str {
        match self {
            Self::Spatial => "spatial",
            Self::Flat => "flat",
        }
    }
}

impl From<&NetSettings> for NetArgs {
    fn from(s: &NetSettings) -> Self {
        Self {
            connect: s.connect.clone(),
            listen: s.listen.clone(),
            cfg: s.cfg.clone(),
            routing: None,
            routing_cell_m: None,
            credentials: s.credential.clone(),
        }
    }
}

impl NetArgs {
    pub fn settings(&self) -> NetSettings {
        NetSettings {
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            cfg: self.cfg.clone(),
            credential: self.credentials.clone(),
            secure: None,
        }
    }

    /// The same options as a child's arguments.
    pub fn to_args(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (name, values) in [
            ("--connect", &self.connect),
            ("--listen", &self.listen),
            ("--cfg", &self.cfg),
        ] {
            for v in values {
                out.push(name.to_string());
                out.push(v.clone());
            }
        }
        if let Some(c) = &self.credentials {
            out.extend(["--credentials".to_string(), c.display().to_string()]);
        }
        out.extend(self.routing_args());
        out
    }

    /// `--routing` and `--routing-cell-m` as given, for an agent.
    pub fn routing_args(&self) -> Vec<String> {
        [
            flag("--routing", self.routing.map(Routing::name)),
            flag("--routing-cell-m", self.routing_cell_m),
        ]
        .into_iter()
        .flatten()
        .flatten()
        .collect()
    }
}

/// `--fusion`, `--tolerance`, the cost's `--safe-distance`, `--footprint-offset` and `--theta`,
/// and the self-exclusion with its box. Unset flags keep [`PlannerConfig::default`].
#[derive(Clone, Debug, Default, clap::Args)]
pub struct PlannerArgs {
    /// Fusion rule (`sum-cost-over-entropy` is the paper's eq. 6; planner/src/fusion.rs says
    /// what each computes).
    #[arg(long, default_value = "waypoint-weighted-mean", value_parser = fusion_rules())]
    pub fusion: FusionRule,
    /// Rank tolerance: candidates whose fused cost is within this of the best are taken in
    /// dictionary order (keep speed first). Defaults to the rule's (0.2 for the two weighted
    /// means, 0 = plain argsort for eq. 6).
    #[arg(long)]
    pub tolerance: Option<f32>,
    /// Distance from a waypoint to the nearest occupied cell at and beyond which its cost is
    /// 0, metres (the cost rises linearly to 1 at the lethal distance, 1 m). Default 2.
    #[arg(long, value_parser = parse_safe_distance)]
    pub safe_distance: Option<f32>,
    /// The cost is also sampled this far ahead of and behind each waypoint along its heading
    /// (the car's front and rear), and the waypoint costs the largest of the three, metres.
    /// 0 samples the centre only, as the paper does. Default 1.5.
    #[arg(long, value_parser = parse_non_negative)]
    pub footprint_offset: Option<f64>,
    /// θ of eq. 2: a cell is an obstacle when its forecast probability of a vehicle exceeds
    /// this. Default 0.5.
    #[arg(long, value_parser = parse_probability)]
    pub theta: Option<f32>,
    /// How a peer keeps the querying ego's own predicted occupancy out of its costs: off |
    /// footprint (a box around the ego that grows along its path).
    #[arg(long, default_value = "footprint")]
    pub exclusion: SelfExclusion,
    /// Footprint self-exclusion: growth of the cleared box on every side of the querying car,
    /// metres. Default 1.
    #[arg(long, value_parser = parse_non_negative)]
    pub exclusion_margin: Option<f64>,
    /// Footprint self-exclusion: further growth front and back per second of look-ahead, m/s.
    /// Default 4.
    #[arg(long, value_parser = parse_non_negative)]
    pub exclusion_growth: Option<f64>,
    /// Fuse as if poses were exact: do not treat the scenario's pose noise
    /// (`conditions.pose_noise`) as entropy of the peers' samples (the ablation of
    /// planner/src/pose.rs). Without pose noise it changes nothing.
    #[arg(long)]
    pub plain_pose_fusion: bool,
    /// How peers encode their replies: f32 (4 bytes per value), f32+zstd (the same,
    /// compressed), qB (B bits per value, 2..8) or qB+zstd (quantised, then compressed).
    /// wire/src/compact.rs states each one's error; RESULTS.md "Compact replies" measures them.
    #[arg(long, default_value_t = ReplyEncoding::default())]
    pub reply_encoding: ReplyEncoding,
}

impl PlannerArgs {
    /// The defaults with every flag given applied.
    pub fn config(&self) -> PlannerConfig {
        let mut cfg = PlannerConfig::with_rule(self.fusion);
        if let Some(t) = self.tolerance {
            cfg.tolerance = t;
        }
        if let Some(d) = self.safe_distance {
            cfg.cost.safe_distance = d;
        }
        if let Some(o) = self.footprint_offset {
            cfg.cost.footprint_offset = o as f32;
        }
        if let Some(t) = self.theta {
            cfg.cost.theta = t;
        }
        cfg.exclusion = self.exclusion;
        if let SelfExclusion::Footprint(fx) = &mut cfg.exclusion {
            fx.margin = self.exclusion_margin.unwrap_or(fx.margin);
            fx.along_growth = self.exclusion_growth.unwrap_or(fx.along_growth);
        }
        cfg.pose_uncertainty = !self.plain_pose_fusion;
        cfg.reply_encoding = self.reply_encoding;
        cfg
    }

    /// The same choice as a child's arguments.
    pub fn to_args(&self) -> Vec<String> {
        let set = [
            flag("--tolerance", self.tolerance),
            flag("--safe-distance", self.safe_distance),
            flag("--footprint-offset", self.footprint_offset),
            flag("--theta", self.theta),
            flag("--exclusion-margin", self.exclusion_margin),
            flag("--exclusion-growth", self.exclusion_growth),
        ];
        let fixed = [
            ["--fusion".to_string(), self.fusion.name().to_string()],
            ["--exclusion".to_string(), self.exclusion.name().to_string()],
            [
                "--reply-encoding".to_string(),
                self.reply_encoding.to_string(),
            ],
        ];
        let plain = self
            .plain_pose_fusion
            .then(|| "--plain-pose-fusion".to_string());
        fixed
            .into_iter()
            .flatten()
            .chain(set.into_iter().flatten().flatten())
            .chain(plain)
            .collect()
    }
}

/// Every [`FusionRule`] by name, so that `--help` lists them and a new rule needs no change here.
fn fusion_rules() -> impl clap::builder::TypedValueParser<Value = FusionRule> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(FusionRule::ALL.map(FusionRule::name))
        .try_map(|name| name.parse::<FusionRule>())
}

/// `[name, value]` when the flag was given.
fn flag(name: &str, value: Option<impl ToString>) -> Option<[String; 2]> {
    value.map(|v| [name.to_string(), v.to_string()])
}

/// A whole number ≥ 1.
pub fn parse_positive(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        Ok(n) => Err(format!("{n}: must be at least 1")),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite length or growth ≥ 0.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(g) if g.is_finite() && g >= 0.0 => Ok(g),
        Ok(g) => Err(format!("{g}: must be finite and at least 0")),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite length > 0.
fn parse_positive_length(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(g) if g.is_finite() && g > 0.0 => Ok(g),
        Ok(g) => Err(format!("{g}: must be finite and above 0")),
        Err(e) => Err(e.to_string()),
    }
}

/// A probability strictly between 0 and 1.
fn parse_probability(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(p) if p > 0.0 && p < 1.0 => Ok(p),
        Ok(p) => Err(format!("{p}: must lie strictly between 0 and 1")),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite distance beyond the lethal one, so that the cost ramp exists.
pub fn parse_safe_distance(s: &str) -> Result<f32, String> {
    let lethal = mate_planner::CostParams::default().lethal_distance;
    match s.parse::<f32>() {
        Ok(d) if d.is_finite() && d > lethal => Ok(d),
        Ok(d) => Err(format!(
            "{d} m: must be finite and above the lethal distance, {lethal} m"
        )),
        Err(e) => Err(e.to_string()),
    }
}

/// The crates whose warnings a user sees by default; every other crate (Zenoh's among them)
/// logs errors only, since its warnings repeat per message ("Didn't receive final reply for
/// query … Timeout") and bury the run's own lines. `RUST_LOG` overrides all of it.
const OWN_TARGETS: [&str; 11] = [
    "mate_wire",
    "mate_scenario",
    "mate_planner",
    "mate_net",
    "mate_cli",
    "mate_sim",
    "mate_agent",
    "mate_coordinator",
    "agent",
    "sim_server",
    "coordinator",
];

/// Logs to stderr: this project's warnings and everyone's errors, or what `RUST_LOG` says.
pub fn init_logging() {
    let default = std::iter::once("error".to_string())
        .chain(OWN_TARGETS.iter().map(|t| format!("{t}=warn")))
        .collect::<Vec<_>>()
        .join(",");
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        planner: PlannerArgs,
        #[command(flatten)]
        episodes: EpisodeArgs,
        #[command(flatten)]
        net: NetArgs,
    }

    #[test]
    fn bad_values_are_refused_by_flag_name() {
        for (name, bad) in [
            ("--safe-distance", "0.5"),
            ("--safe-distance", "1"),
            ("--safe-distance", "NaN"),
            ("--safe-distance", "inf"),
            ("--safe-distance", "two"),
            ("--theta", "0"),
            ("--theta", "1"),
            ("--theta", "NaN"),
            ("--exclusion-margin", "-0.5"),
            ("--exclusion-margin", "NaN"),
            ("--exclusion", "box"),
            ("--fusion", "average"),
            ("--episodes", "0"),
            ("--seed", "-1"),
        ] {
            let arg = format!("{name}={bad}");
            let e = Cli::try_parse_from(["x", arg.as_str()]).err().unwrap();
            assert!(e.to_string().contains(name), "{arg}: {e}");
        }
    }

    #[derive(Parser)]
    struct WithScenario {
        #[command(flatten)]
        scenario: ScenarioArg,
    }

    #[test]
    fn a_scenario_and_its_sets_round_trip_to_child_arguments() {
        let cli = WithScenario::try_parse_from([
            "x",
            "s.yaml",
            "--set",
            "conditions.link.loss=0.3",
            "--set",
            "groups.0.count = 2",
        ])
        .unwrap();
        let args = std::iter::once("x".to_string()).chain(cli.scenario.to_args());
        let again = WithScenario::try_parse_from(args).unwrap();
        assert_eq!(again.scenario.scenario, PathBuf::from("s.yaml"));
        assert_eq!(again.scenario.sets, cli.scenario.sets);
        assert_eq!(again.scenario.sets[1].to_string(), "groups.0.count=2");
        let e = WithScenario::try_parse_from(["x", "s.yaml", "--set", "no-equals"])
            .err()
            .unwrap();
        assert!(e.to_string().contains("--set"), "{e}");
    }

    #[test]
    fn routing_round_trips_and_is_left_out_when_not_given() {
        let cli =
            Cli::try_parse_from(["x", "--routing", "flat", "--routing-cell-m", "20"]).unwrap();
        assert_eq!(
            cli.net.to_args(),
            ["--routing", "flat", "--routing-cell-m", "20"]
        );
        let again =
            Cli::try_parse_from(std::iter::once("x".to_string()).chain(cli.net.to_args())).unwrap();
        assert_eq!(again.net.routing, Some(Routing::Flat));
        assert_eq!(again.net.routing_cell_m, Some(20.0));
        // Settings carry no routing, so a child built from them gets none twice.
        assert!(NetArgs::from(&cli.net.settings()).routing_args().is_empty());
        for bad in [
            "--routing=radial",
            "--routing-cell-m=0",
            "--routing-cell-m=inf",
        ] {
            let e = Cli::try_parse_from(["x", bad]).err().unwrap();
            assert!(e.to_string().contains("--routing"), "{bad}: {e}");
        }
    }

    #[test]
    fn flood_flags_round_trip_and_pick_the_flooders() {
        #[derive(clap::Parser)]
        struct Agent {
            #[command(flatten)]
            flood: FloodArgs,
        }
        let honest = Agent::try_parse_from(["x"]).unwrap().flood;
        assert!(!honest.any() && honest.to_args().is_empty());
        assert_eq!(honest.copies(0), 1);
        let a = Agent::try_parse_from(["x", "--flooders", "2", "--flood-factor", "100"]).unwrap();
        let again =
            Agent::try_parse_from(std::iter::once("x".to_string()).chain(a.flood.to_args()))
                .unwrap();
        assert_eq!(
            (again.flood.copies(1), again.flood.copies(2)),
            (100, 1),
            "slots 0..2 flood"
        );
        assert!(Agent::try_parse_from(["x", "--flood-factor", "0"]).is_err());
    }

    #[test]
    fn the_defaults_are_the_shipped_planner() {
        let cli = Cli::try_parse_from(["x"]).unwrap();
        assert_eq!(cli.planner.config(), PlannerConfig::default());
        assert_eq!(PlannerArgs::default().config(), PlannerConfig::default());
    }

    #[test]
    fn blocks_round_trip_to_child_arguments() {
        let cli = Cli::try_parse_from([
            "x",
            "--tolerance",
            "0.3",
            "--safe-distance",
            "2.5",
            "--exclusion-margin",
            "1.5",
            "--exclusion-growth",
            "0",
            "--footprint-offset",
            "1.5",
            "--theta",
            "0.4",
            "--fusion",
            "entropy-weighted-mean",
            "--plain-pose-fusion",
            "--episodes",
            "3",
            "--first-seed",
            "7",
            "--connect",
            "tcp/127.0.0.1:7447",
            "--cfg",
            "a/b:1",
            "--credentials",
            "run/credentials/agent-3.cred",
        ])
        .unwrap();
        let args: Vec<String> = std::iter::once("x".to_string())
            .chain(cli.planner.to_args())
            .chain(cli.episodes.to_args())
            .chain(cli.net.to_args())
            .collect();
        let again = Cli::try_parse_from(args).unwrap();
        assert_eq!(again.planner.config(), cli.planner.config());
        let c = again.planner.config();
        assert_eq!(c.tolerance, 0.3);
        assert_eq!(c.cost.safe_distance, 2.5);
        assert_eq!(c.cost.theta, 0.4);
        assert_eq!(c.rule, FusionRule::EntropyWeightedMean);
        assert!(!c.pose_uncertainty);
        let SelfExclusion::Footprint(fx) = c.exclusion else {
            panic!("footprint")
        };
        assert_eq!((fx.margin, fx.along_growth), (1.5, 0.0));
        assert_eq!(
            (again.episodes.episodes, again.episodes.seed),
            (Some(3), Some(7))
        );
        assert_eq!(again.net.settings(), cli.net.settings());
        assert_eq!(again.net.settings().connect, ["tcp/127.0.0.1:7447"]);
        assert_eq!(
            again.net.settings().credential,
            Some(PathBuf::from("run/credentials/agent-3.cred"))
        );
        // Off drops the box's flags' meaning but still round-trips.
        let off = Cli::try_parse_from(["x", "--exclusion", "off"]).unwrap();
        assert_eq!(off.planner.config().exclusion, SelfExclusion::Off);
        let again =
            Cli::try_parse_from(std::iter::once("x".to_string()).chain(off.planner.to_args()))
                .unwrap();
        assert_eq!(again.planner.config(), off.planner.config());
    }
}
