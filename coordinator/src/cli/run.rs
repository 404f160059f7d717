//! `coordinator run`: one scenario over its n_com sweep, distributed or in process.

use super::record;
use anyhow::{Context, Result, bail};
use mate_agent::vehicle::VehicleConfig;
use mate_cli::interrupt;
use mate_cli::{EpisodeArgs, ModelArgs, NetArgs, PlannerArgs, ScenarioArg};
use mate_coordinator::run::{self, RunOptions};
use mate_coordinator::summary::{self, RunMode};
use std::path::{Path, PathBuf};

/// `--restart`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Restart {
    OnFailure,
    Never,
}

#[derive(Clone, Debug, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub(super) scenario: ScenarioArg,
    /// Comma-separated n_com sweep; defaults to the file's `communication.n_com`.
    #[arg(long, value_delimiter = ',')]
    pub(super) n_com: Vec<usize>,
    /// Output directory for summary.json and the per-n_com reports (serve-n<N>.json).
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    /// What every agent plans with: the network (--model), the kinematic roll-out of its own
    /// lidar tracks, or the two combined (agent/src/forecasters.rs).
    #[arg(long, value_enum, default_value_t)]
    forecaster: mate_agent::forecasters::ForecasterKind,
    /// Run the same pipeline in this process, without child processes or Zenoh (the
    /// reference the distributed run must match).
    #[arg(long)]
    in_process: bool,
    /// The sim-server's wait for one frame's plans, ms.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..))]
    frame_deadline_ms: u64,
    /// An ego's wait for its peers' replies, ms.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    query_deadline_ms: u64,
    /// Directory of the sim-server and agent executables; defaults to the coordinator's own.
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Encrypt every link to the embedded router and let each process do only its role:
    /// mutual TLS with fresh certificates per run in OUT/credentials (an authority, one
    /// certificate per process; keys mode 0600), and the router's access control keyed on
    /// the certificates' names (the sim-server alone publishes observations and control,
    /// agent K alone replies on its eval keys and publishes its plan).
    #[arg(long, conflicts_with_all = ["connect", "in_process"])]
    secure: bool,
    /// How --secure authenticates: tls, or password (Zenoh's user/password: authenticated,
    /// not encrypted).
    #[arg(long, requires = "secure", default_value_t = mate_net::secure::Auth::Tls)]
    auth: mate_net::secure::Auth,
    /// Closed loop: each communicating mobile vehicle drives the first frame of its top-1 plan,
    /// then observes, forecasts, exchanges and plans again; the other vehicles
    /// `non-reactive`ly replay their ground truth or keep their routes `reactive`ly (an
    /// intelligent-driver speed law), `reserving` their conflict zones first if asked. Adds
    /// the drivers' table: nuPlan's driving score, collisions (any and at fault, by nuPlan's
    /// collision classes), success, route completion, delay, time-to-collision, comfort
    /// (sim-server/src/drive/mod.rs says how each is defined). Default: the paper's open loop.
    #[arg(long, value_name = "OTHERS")]
    closed_loop: Option<mate_sim::drive::Others>,
    /// What to do with an agent that fails (exits with an error or is killed) during a
    /// distributed run: start it again, at most --max-restarts times, and it rejoins at the
    /// next frame, declining until it has T⁻ frames of history; or `never`, and the run goes
    /// on without it. The summary lists each restart and absence with the instances lost.
    #[arg(long, value_enum, default_value_t = Restart::OnFailure)]
    restart: Restart,
    /// Restarts per agent under --restart on-failure.
    #[arg(long, default_value_t = 3)]
    max_restarts: u32,
    #[command(flatten, next_help_heading = "A flooding peer (bench-flood)")]
    pub(super) flood: mate_cli::FloodArgs,
    #[command(
        flatten,
        next_help_heading = "On the clock (docs/clock.md; default: lockstep)"
    )]
    pub(super) clock: mate_cli::ClockArgs,
    #[command(flatten, next_help_heading = "A slow agent (on the clock)")]
    pub(super) stall: mate_cli::StallArgs,
    #[command(
        flatten,
        next_help_heading = "Episodes (default: 1 from the file's `seed`)"
    )]
    episodes: EpisodeArgs,
    #[command(
        flatten,
        next_help_heading = "Zenoh (without --connect the coordinator embeds a router on a free loopback port; with it, e.g. a zenohd that agents on other hosts also reach, none)"
    )]
    net: NetArgs,
    #[command(flatten, next_help_heading = "Planner (passed to every agent)")]
    planner: PlannerArgs,
    /// Make this many communicating vehicles lie to the others (exchange/src/lie.rs says which
    /// and how), with --lie; they still plan honestly. Distributed runs only.
    #[arg(long, default_value_t = 0, requires = "lie")]
    liars: usize,
    /// What the liars send: free | random | inverted | replay.
    #[arg(long, requires = "liars")]
    lie: Option<mate_exchange::lie::LieMode>,
    /// After the run, record each of its episodes for the Rerun viewer to
    /// DIR/<family>-seed-<S>.rrd: the in-process engine runs the episode again at the run's
    /// largest n_com and logs the world, each ego's lidar, forecast, cost and entropy maps, the
    /// exchange with its bytes, the candidates by fused cost and the collisions
    /// (docs/record.md). Open loop only. Needs a coordinator built with `--features record`.
    #[arg(long, value_name = "DIR", conflicts_with = "closed_loop")]
    record: Option<PathBuf>,
}

impl RunArgs {
    pub(super) fn episodes_or_one(&self) -> usize {
        self.episodes.episodes.unwrap_or(1)
    }

    pub(super) fn seed_or(&self, seed: u64) -> u64 {
        self.episodes.seed.unwrap_or(seed)
    }

    pub(super) fn closed_loop_label(&self) -> String {
        self.closed_loop
            .map_or(String::new(), |o| format!(", closed loop, {o} others"))
    }

    pub(super) fn model_path(&self) -> &Path {
        &self.model.model
    }
}

/// `coordinator run`'s arguments, checked and resolved against the scenario file.
pub(super) fn run_options(a: RunArgs) -> Result<RunOptions> {
    let sc = a.scenario.load()?;
    let sweep = if a.n_com.is_empty() {
        sc.communication.n_com.clone()
    } else {
        a.n_com.clone()
    };
    if sweep.is_empty() || sweep.contains(&0) {
        bail!("--n-com: every value must be at least 1");
    }
    let eligible = sc.eligible_count();
    if let Some(&n) = sweep.iter().find(|&&n| n > eligible) {
        bail!(
            "--n-com {n}: {} has {eligible} vehicles that may communicate, so at most {eligible}",
            a.scenario.scenario.display()
        );
    }
    let lies = a.lie.map(|mode| mate_exchange::lie::Lies {
        liars: a.liars,
        mode,
    });
    if lies.is_some_and(|l| l.liars > 0) && a.in_process {
        bail!(
            "--liars: the in-process reference does not lie; lies travel on the wire of a \
             distributed run, and `coordinator eval --compare-liars` measures them"
        );
    }
    let flood_args = a.flood.to_args();
    if a.flood.any() && a.in_process {
        bail!("--flooders, --no-query-limit: the in-process reference has no queries to flood");
    }
    if a.in_process && (a.clock.clock.is_some() || a.stall.any()) {
        bail!("--clock, --stalled: the in-process reference runs in lockstep, without processes");
    }
    let lie_args = lies
        .map(|l| {
            vec![
                "--liars".to_string(),
                l.liars.to_string(),
                "--lie".to_string(),
                l.mode.to_string(),
            ]
        })
        .unwrap_or_default();
    let bin_dir = match a.bin_dir {
        Some(d) => d,
        None => std::env::current_exe()?
            .parent()
            .map(Path::to_path_buf)
            .context("locating the coordinator's directory")?,
    };
    Ok(RunOptions {
        scenario_file: a.scenario.scenario,
        sets: a.scenario.sets,
        seed: a.episodes.seed.unwrap_or(sc.seed),
        episodes: a.episodes.episodes.unwrap_or(1),
        sweep,
        out: a
            .out
            .unwrap_or_else(|| PathBuf::from("runs").join(&sc.name)),
        model: a.model.model,
        forecaster: a.forecaster,
        vehicle: VehicleConfig::from_scenario(&sc, a.planner.config()),
        scenario: sc,
        mode: if a.in_process {
            RunMode::InProcess
        } else {
            RunMode::Distributed
        },
        net: a.net.settings(),
        agent_args: [
            vec!["--forecaster".to_string(), a.forecaster.flag().to_string()],
            a.planner.to_args(),
            a.net.routing_args(),
            lie_args,
            flood_args,
            a.stall.to_args(),
        ]
        .concat(),
        sim_args: [
            a.closed_loop
                .iter()
                .flat_map(|o| ["--closed-loop".to_string(), o.to_string()])
                .collect(),
            a.clock.to_args(),
        ]
        .concat(),
        bin_dir,
        frame_deadline_ms: a.frame_deadline_ms,
        query_deadline_ms: a.query_deadline_ms,
        lies,
        secure: a.secure.then_some(a.auth),
        closed_loop: a.closed_loop,
        max_restarts: match a.restart {
            Restart::OnFailure => a.max_restarts,
            Restart::Never => 0,
        },
        stall: a.stall.any().then_some(summary::Stall {
            stalled: a.stall.stalled,
            stall_ms: a.stall.stall_ms,
        }),
        flood: a.flood.any().then_some(summary::Flood {
            flooders: a.flood.flooders,
            factor: a.flood.flood_factor,
            query_limit: !a.flood.no_query_limit,
        }),
    })
}

pub async fn run_cmd(a: RunArgs) -> Result<()> {
    let record = a.record.clone();
    #[cfg(not(feature = "record"))]
    if record.is_some() {
        bail!("--record: {}", record::WITHOUT_RECORD);
    }
    let opts = run_options(a)?;
    let summary = run::run(&opts, &interrupt::requested, &mut |l| eprintln!("{l}")).await?;
    print!("{}", summary::table(&summary));
    if let Some(why) = &summary.failure {
        eprintln!("wrote {}", opts.out.join("summary.json").display());
        bail!("{why}");
    }
    if summary.interrupted {
        let last = summary.configs.last().map_or(0, |c| c.instances);
        eprintln!(
            "interrupted: summary.json holds {} n_com, the last with the {last} instances scored \
             until then",
            summary.configs.len()
        );
    }
    eprintln!("wrote {}", opts.out.join("summary.json").display());
    match record {
        Some(dir) if summary.interrupted => {
            eprintln!(
                "--record: not recorded, the run was interrupted ({})",
                dir.display()
            )
        }
        Some(dir) => record::record_run(&opts, &dir)?,
        None => {}
    }
    Ok(())
}
