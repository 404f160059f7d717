//! `coordinator`: parses the command line and calls the library ([`mate_coordinator`]).

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use mate_agent::vehicle::VehicleConfig;
use mate_cli::interrupt;
use mate_cli::{
    EpisodeArgs, ModelArgs, NetArgs, PlannerArgs, ScenarioArg, ScenariosArg, parse_non_negative,
    parse_safe_distance,
};
use mate_coordinator::bench::{self, BenchConfig};
use mate_coordinator::eval;
use mate_coordinator::router;
use mate_coordinator::run::{self, RunOptions};
use mate_coordinator::summary;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
#[command(
    name = "coordinator",
    version,
    about = "Runs a MATE experiment: a Zenoh router, sim-server and one agent process per \
             communicating vehicle, for each n_com of a sweep; prints the paper-style table"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario file: for each n_com, start `sim-server serve` and n_com `agent run`
    /// processes on one Zenoh router (embedded on a free loopback port unless --connect names
    /// one), collect their reports, print the table and write DIR/summary.json.
    Run(RunArgs),
    /// The evaluation: every family's held-out suite (the scenario file's `suite`) over its
    /// n_com sweep, every planner and ablation on the same instances, in this process. Writes
    /// OUT/<family>/ tables (Markdown, CSV) and resumes from OUT/<family>/episodes.jsonl.
    Eval(EvalArgs),
    /// Why each planner chose what it chose on one planning instance: the best candidates by
    /// fused cost and whether they collide, and what each contributor (the ego's own map, each
    /// peer heard) reported for the plan and for keeping speed. Runs the evaluation's engine on
    /// one episode, up to that frame.
    Explain(ExplainArgs),
    /// Measure one exchange round (query → replies → fused ranking) over real Zenoh sessions on
    /// loopback: latency p50/p99 and bytes per reply, payload and on the wire.
    BenchExchange(BenchArgs),
    /// One family at several fleet sizes, at constant density (every group keeps its share,
    /// every vehicle communicates), one distributed run each: the exchange round p50/p99, and
    /// per agent and frame the queries and replies received, the bytes on the wire, the CPU of
    /// each stage and the peak memory of an agent process. Prints the table and writes
    /// OUT/scale.md and OUT/n<N>/summary.json.
    BenchScale(BenchScaleArgs),
    /// What a peer that floods its neighbours with queries costs the others: one distributed
    /// run without a flooder, then for each --factors F one where slot 0 sends each query F
    /// times, with the agents' per-ego query limit and without. Only the other agents are
    /// counted: exchanges that ran to the deadline, round p50/p99, queries answered and
    /// dropped, CPU. Prints the table and writes OUT/flood.md and OUT/<case>/.
    BenchFlood(BenchFloodArgs),
    /// A Zenoh router for a run on several hosts, so that none needs zenohd.
    ///
    /// The router `run` embeds (router mode, multicast scouting and gossip off), listening on
    /// --listen. Start it where every host can reach it, then `sim-server serve` and each
    /// `agent run` on any host with `--connect tcp/ROUTER_HOST:PORT` and the same `--run`
    /// (coordinator/README.md, "Agents on several hosts"). Prints `router listening on
    /// ENDPOINT` on stdout once it listens, then routes until SIGINT or SIGTERM (exit status
    /// 130 or 143).
    Router {
        /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (every interface of this host) or
        /// tcp/10.0.0.5:7447 (one); repeatable.
        #[arg(long, value_name = "ENDPOINT", required = true)]
        listen: Vec<String>,
        /// Any other zenoh setting of the router, as KEY:VALUE with a JSON5 value; repeatable.
        #[arg(long, value_name = "KEY:VALUE")]
        cfg: Vec<String>,
        /// Admit only the users of this credentials directory (`coordinator credentials`),
        /// each to its role: the sim-server and agents then need `--credentials`.
        #[arg(long, value_name = "DIR")]
        secure: Option<PathBuf>,
    },
    /// Fresh credentials for a secure run on several hosts: DIR/dictionary.txt for
    /// `coordinator router --secure DIR`, and one `user:password` file per process,
    /// DIR/sim-server.cred and DIR/agent-K.cred for K in 0..AGENTS, for their `--credentials`
    /// (directory mode 0700, files 0600; copy each file only to the host of its process).
    /// What a recording of `--record` holds: every entity path with its rows, the frames on
    /// its `sim_time` timeline and its size, read back with Rerun's decoder. Needs a
    /// coordinator built with `--features record`.
    Recording {
        #[arg(value_name = "FILE")]
        file: PathBuf,
    },
    Credentials {
        /// Directory to write (created; existing credentials are replaced).
        #[arg(value_name = "DIR")]
        dir: PathBuf,
        /// Agent slots to make credentials for: 0..AGENTS (the run's largest n_com).
        #[arg(long, value_parser = mate_cli::parse_positive)]
        agents: usize,
    },
}

#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// Vehicles, the ego included.
    #[arg(long, default_value_t = 15)]
    agents: usize,
    #[arg(long, default_value_t = 500, value_parser = mate_cli::parse_positive)]
    rounds: usize,
    /// Pause between rounds, ms (a real run has one round per 0.5 s frame).
    #[arg(long, default_value_t = 20)]
    interval_ms: u64,
    /// Also write the figures here as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// The dense baseline: each peer answers with its whole cost, entropy and occupancy
    /// maps (T⁺ × S × S) instead of the sampled reply, and the ego samples them itself
    /// (same ranking, only the bytes differ).
    #[arg(long, conflicts_with = "compare")]
    dense: bool,
    /// Run the sampled exchange, then the dense baseline, and print both tables and their
    /// ratio (--json then holds {"sampled": …, "dense": …}).
    #[arg(long)]
    compare: bool,
    /// How the peers encode their sampled replies (see `run --help`); the dense baseline is
    /// f32 either way.
    #[arg(long, default_value_t = mate_planner::ReplyEncoding::default())]
    reply_encoding: mate_planner::ReplyEncoding,
}

#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// One family per file, e.g. scenarios/ for all of them.
    #[command(flatten)]
    scenarios: ScenariosArg,
    #[arg(long, default_value = "results")]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Episodes evaluated in parallel.
    #[arg(long, default_value_t = 2, value_parser = mate_cli::parse_positive)]
    threads: usize,
    /// The reference oracles' d_safe, metres. Default 1.25 (mate_sim::scoring::ORACLE_COST).
    /// For checking how strong the reference is with another cost; the tables are for the
    /// default.
    #[arg(long, value_parser = parse_safe_distance)]
    oracle_safe_distance: Option<f32>,
    /// The reference oracles' footprint offset, metres. Default 1.5 (ORACLE_COST).
    #[arg(long, value_parser = parse_non_negative)]
    oracle_footprint_offset: Option<f64>,
    /// Where the exchange cache lives: DIR/<family>/cache holds every episode's replies and
    /// collision truth, which no fusion rule, tolerance or link setting changes; a run with
    /// other such settings (and another --out) replays them instead of forecasting again.
    /// Default: --out. 1.4 GB for the three shipped suites.
    #[arg(long, value_name = "DIR", conflicts_with = "no_cache")]
    cache: Option<PathBuf>,
    /// Run without the exchange cache: neither read nor write it.
    #[arg(long)]
    no_cache: bool,
    /// Evaluate once per value of one scenario field, e.g. `conditions.link.loss=0,0.1,0.3`:
    /// each point is a `--set` with its store in OUT/conditions/<KEY>=<V>/, and
    /// OUT/conditions/<family>/<KEY>.md|csv|png puts the largest n_com against the value.
    /// Link conditions, and a point equal to a run already cached, replay the exchange cache;
    /// any other point computes (and caches) its exchanges.
    /// Given several times with as many values each, the fields vary together (point i sets
    /// every key's i-th value; tables OUT/conditions/<family>/<KEY1>+<KEY2>.*).
    #[arg(long, value_name = "KEY=V1,V2,...")]
    sweep: Vec<eval::sweep::Sweep>,
    /// Evaluate once per reply encoding (see --reply-encoding), e.g.
    /// `f32,q8+zstd,q4+zstd`: each with its store in OUT/encodings/<E>/, replaying one exchange
    /// cache; OUT/encodings/<family>.md|csv puts each encoding's bytes per reply and top-1 at
    /// the largest n_com against the first's, paired on the same instances.
    #[arg(
        long,
        value_name = "E1,E2,...",
        value_delimiter = ',',
        conflicts_with = "sweep"
    )]
    compare_encodings: Vec<mate_planner::ReplyEncoding>,
    /// Lying peers (agent/src/lie.rs): for each number of liars, e.g. `0,1,2,4`, and each
    /// mode of --lie, make that many communicating vehicles lie and fuse with today's rule
    /// (--fusion), the robust rule (--robust) and the ego's own map, paired on the same
    /// instances at the largest n_com, replaying one exchange cache; writes
    /// OUT/liars/<family>.md|csv (and the plain evaluation in OUT/liars/plain/).
    #[arg(
        long,
        value_name = "K1,K2,...",
        value_delimiter = ',',
        conflicts_with_all = ["sweep", "compare_encodings"]
    )]
    compare_liars: Vec<usize>,
    /// Closed loop (src/eval/closed_loop.rs): every planner (mate, paper-eq6, ego-only,
    /// perfect-forecast, keep-speed and the oracle) drives each suite episode at every n_com,
    /// each communicating mobile vehicle executing the first frame of its top-1 plan; the
    /// others `non-reactive`ly replay their ground truth or keep their routes `reactive`ly.
    /// Resumable; writes OUT/closed-loop-<OTHERS>/<family>/ (drive.md|csv, paired.md|csv,
    /// success_vs_ncom.png, at_fault_vs_ncom.png, and paths.png: the first seed driven by mate
    /// at the largest n_com).
    #[arg(
        long,
        value_name = "OTHERS",
        conflicts_with_all = ["sweep", "compare_encodings", "compare_liars"]
    )]
    closed_loop: Option<mate_sim::drive::Others>,
    /// Instead of evaluating, record these seeds of every family for the Rerun viewer, e.g.
    /// `0,7`: one OUT/<family>/recordings/<family>-seed-<S>.rrd each, the episode open-loop
    /// with the world, each ego's lidar, forecast, cost and entropy maps, the exchange with
    /// its bytes, the candidates by fused cost and the collisions (docs/record.md). Needs a
    /// coordinator built with `--features record`.
    #[arg(
        long,
        value_name = "SEEDS",
        value_delimiter = ',',
        conflicts_with_all = ["sweep", "compare_encodings", "compare_liars", "closed_loop"]
    )]
    record: Vec<u64>,
    /// With --compare-liars: the lie modes, e.g. `free,inverted` (default: all four).
    #[arg(
        long = "lie",
        value_name = "MODES",
        value_delimiter = ',',
        requires = "compare_liars"
    )]
    lie_modes: Vec<mate_agent::lie::LieMode>,
    /// With --compare-liars: parameters of the robust rule `robust-waypoint-mean` to measure,
    /// `gate=G,floor=F` (repeatable; default its own, planner/src/fusion.rs `RobustParams`).
    #[arg(long, value_name = "gate=G,floor=F", requires = "compare_liars")]
    robust: Vec<mate_planner::fusion::RobustParams>,
    #[command(
        flatten,
        next_help_heading = "Episodes (default: each file's suite; --episodes N runs its first N seeds, --seed S starts at S, for tuning on seeds the tables never use)"
    )]
    episodes: EpisodeArgs,
    #[command(flatten, next_help_heading = "The `mate` planner")]
    planner: PlannerArgs,
}

#[derive(Debug, clap::Args)]
struct ExplainArgs {
    #[command(flatten)]
    scenario: ScenarioArg,
    /// Episode seed (`seed` in OUT/<family>/episodes.jsonl).
    #[arg(long)]
    seed: u64,
    /// Perception frame of the instance (`frame` there).
    #[arg(long)]
    frame: u32,
    /// The planning vehicle (`vehicle` there); default: the designed ego, the first of the
    /// communicating order.
    #[arg(long)]
    vehicle: Option<u32>,
    /// The n_com to show; default: the largest of the file's sweep.
    #[arg(long)]
    n_com: Option<usize>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten, next_help_heading = "The `mate` planner")]
    planner: PlannerArgs,
}

#[derive(Debug, clap::Args)]
struct BenchScaleArgs {
    /// Fleet sizes, comma-separated, e.g. 10,25,50,100 for scenarios/city.yaml.
    #[arg(long, value_delimiter = ',', required = true)]
    agents: Vec<usize>,
    /// Every option of `coordinator run`; --out is the table's directory (default
    /// runs/scale-<family>), --n-com is set per fleet.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, clap::Args)]
struct BenchFloodArgs {
    /// Copies of each query the flooder sends, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "10", value_parser = clap::value_parser!(u32).range(2..))]
    factors: Vec<u32>,
    /// Every option of `coordinator run`; --out is the table's directory (default
    /// runs/flood-<family>); only the largest --n-com is run.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Clone, Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    scenario: ScenarioArg,
    /// Comma-separated n_com sweep; defaults to the file's `communication.n_com`.
    #[arg(long, value_delimiter = ',')]
    n_com: Vec<usize>,
    /// Output directory for summary.json and the per-n_com reports (serve-n<N>.json).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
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
    /// Authenticate every process to the embedded router and let each do only its role:
    /// fresh user/password credentials per run in OUT/credentials (mode 0700/0600) and the
    /// router's access control (the sim-server alone publishes observations and control,
    /// agent K alone replies on its eval keys and publishes its plan).
    #[arg(long, conflicts_with_all = ["connect", "in_process"])]
    secure: bool,
    /// Closed loop: each communicating mobile vehicle drives the first frame of its top-1 plan,
    /// then observes, forecasts, exchanges and plans again; the other vehicles
    /// `non-reactive`ly replay their ground truth or keep their routes `reactive`ly (an
    /// intelligent-driver speed law). Adds the drivers' table: collisions (any and at fault),
    /// success, route completion, delay, time-to-collision, comfort
    /// (sim-server/src/drive/mod.rs says how each is defined). Default: the paper's open loop.
    #[arg(long, value_name = "OTHERS")]
    closed_loop: Option<mate_sim::drive::Others>,
    #[command(flatten, next_help_heading = "A flooding peer (bench-flood)")]
    flood: mate_cli::FloodArgs,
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
    /// Make this many communicating vehicles lie to the others (agent/src/lie.rs says which
    /// and how), with --lie; they still plan honestly. Distributed runs only.
    #[arg(long, default_value_t = 0, requires = "lie")]
    liars: usize,
    /// What the liars send: free | random | inverted | replay.
    #[arg(long, requires = "liars")]
    lie: Option<mate_agent::lie::LieMode>,
    /// After the run, record each of its episodes for the Rerun viewer to
    /// DIR/<family>-seed-<S>.rrd: the in-process engine runs the episode again at the run's
    /// largest n_com and logs the world, each ego's lidar, forecast, cost and entropy maps, the
    /// exchange with its bytes, the candidates by fused cost and the collisions
    /// (docs/record.md). Open loop only. Needs a coordinator built with `--features record`.
    #[arg(long, value_name = "DIR", conflicts_with = "closed_loop")]
    record: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    mate_cli::init_logging();
    if let Err(e) = interrupt::install() {
        eprintln!("coordinator: {e}");
        return std::process::ExitCode::FAILURE;
    }
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("coordinator: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let result = rt.block_on(run(cli));
    // A blocking task still running (an explanation cut short) is not waited for.
    rt.shutdown_timeout(Duration::from_millis(100));
    // A command stopped by a signal said what it kept; it ends with that signal's status.
    let interrupted = interrupt::exit_status().map(|s| std::process::ExitCode::from(s as u8));
    match result {
        Ok(()) => interrupted.unwrap_or(std::process::ExitCode::SUCCESS),
        Err(e) => {
            eprintln!("coordinator: {e:#}");
            interrupted.unwrap_or(std::process::ExitCode::FAILURE)
        }
    }
}

/// Runs `work` until it ends or a stop is asked for: for commands that keep nothing.
async fn unless_interrupted(work: impl std::future::Future<Output = Result<()>>) -> Result<()> {
    tokio::select! {
        r = work => r,
        _ = interrupt::wait() => Err(anyhow::anyhow!("interrupted; nothing to keep")),
    }
}

async fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Run(a) => run_cmd(a).await,
        Command::Eval(a) => tokio::task::spawn_blocking(move || eval_cmd(a)).await?,
        Command::Explain(a) => unless_interrupted(explain_cmd(a)).await,
        Command::BenchExchange(a) => unless_interrupted(bench_cmd(a)).await,
        Command::BenchScale(a) => bench_scale_cmd(a).await,
        Command::BenchFlood(a) => bench_flood_cmd(a).await,
        Command::Recording { file } => recording_cmd(&file),
        Command::Credentials { dir, agents } => {
            mate_net::secure::write_credentials(&dir, agents as u32)?;
            println!(
                "credentials for the sim-server and agents 0..{agents} in {}",
                dir.display()
            );
            Ok(())
        }
        Command::Router {
            listen,
            cfg,
            secure,
        } => {
            let net = mate_net::NetSettings {
                listen,
                cfg,
                secure,
                ..Default::default()
            };
            let mut print = |line: &str| println!("{line}");
            Ok(router::run(&net, interrupt::wait(), &mut print).await?)
        }
    }
}

async fn explain_cmd(a: ExplainArgs) -> Result<()> {
    let key = eval::explain::InstanceKey {
        frame: a.frame,
        vehicle: a.vehicle,
    };
    let text = tokio::task::spawn_blocking(move || {
        eval::explain::explain(
            &a.scenario.scenario,
            &a.scenario.sets,
            &a.model.model,
            a.planner.config(),
            a.seed,
            key,
            a.n_com,
        )
    })
    .await??;
    print!("{text}");
    Ok(())
}

async fn bench_cmd(a: BenchArgs) -> Result<()> {
    if a.agents < 2 {
        bail!("--agents: expected at least 2 (an ego and a peer)");
    }
    let cfg = BenchConfig {
        agents: a.agents,
        rounds: a.rounds,
        interval: Duration::from_millis(a.interval_ms),
        query_deadline: Duration::from_secs(1),
        reply_encoding: a.reply_encoding,
    };
    let text = if a.compare {
        let sampled = bench::run_mode(&cfg, bench::Mode::Sampled).await?;
        print!("{}", bench::table(&sampled));
        let dense = bench::run_mode(&cfg, bench::Mode::Dense).await?;
        print!("\n{}", bench::table(&dense));
        print!("\n{}", bench::comparison(&sampled, &dense));
        #[derive(serde::Serialize)]
        struct Both {
            sampled: bench::BenchReport,
            dense: bench::BenchReport,
        }
        serde_json::to_string_pretty(&Both { sampled, dense })?
    } else {
        let mode = if a.dense {
            bench::Mode::Dense
        } else {
            bench::Mode::Sampled
        };
        let report = bench::run_mode(&cfg, mode).await?;
        print!("{}", bench::table(&report));
        serde_json::to_string_pretty(&report)?
    };
    if let Some(path) = a.json {
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// `coordinator run`'s arguments, checked and resolved against the scenario file.
fn run_options(a: RunArgs) -> Result<RunOptions> {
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
    let lies = a.lie.map(|mode| mate_agent::lie::Lies {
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
        vehicle: VehicleConfig::from_scenario(&sc, a.planner.config()),
        scenario: sc,
        in_process: a.in_process,
        net: a.net.settings(),
        agent_args: [
            a.planner.to_args(),
            a.net.routing_args(),
            lie_args,
            flood_args,
        ]
        .concat(),
        bin_dir,
        frame_deadline_ms: a.frame_deadline_ms,
        query_deadline_ms: a.query_deadline_ms,
        lies,
        secure: a.secure,
        closed_loop: a.closed_loop,
        flood: a.flood.any().then_some(summary::Flood {
            flooders: a.flood.flooders,
            factor: a.flood.flood_factor,
            query_limit: !a.flood.no_query_limit,
        }),
    })
}

async fn bench_scale_cmd(a: BenchScaleArgs) -> Result<()> {
    let sc = a.run.scenario.load()?;
    let out = a
        .run
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("scale-{}", sc.name)));
    let mut rows = Vec::new();
    for &n in &a.agents {
        let mut run = a.run.clone();
        run.scenario
            .sets
            .extend(mate_coordinator::scale::fleet_sets(&sc, n)?);
        run.n_com = vec![n];
        run.out = Some(out.join(format!("n{n}")));
        let opts = run_options(run)?;
        eprintln!("bench-scale: {n} agents");
        let summary = run::run(&opts, &interrupt::requested, &mut |l| eprintln!("{l}")).await?;
        if summary.interrupted {
            bail!("interrupted at {n} agents");
        }
        rows.extend(summary.configs);
    }
    let table = mate_coordinator::scale::table(&rows);
    print!("{table}");
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("scale.md"), &table)?;
    eprintln!("wrote {}", out.join("scale.md").display());
    Ok(())
}

async fn bench_flood_cmd(a: BenchFloodArgs) -> Result<()> {
    use mate_coordinator::flood::{FloodCase, FloodRow, table};
    let sc = a.run.scenario.load()?;
    let out = a
        .run
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("flood-{}", sc.name)));
    let n = a
        .run
        .n_com
        .iter()
        .chain(&sc.communication.n_com)
        .copied()
        .max()
        .unwrap_or(0);
    let mut rows = Vec::new();
    for case in FloodCase::all(&a.factors) {
        let mut run = a.run.clone();
        (
            run.flood.flooders,
            run.flood.flood_factor,
            run.flood.no_query_limit,
        ) = case.run_flags();
        run.n_com = vec![n];
        let dir = out.join(case.name());
        run.out = Some(dir.clone());
        let opts = run_options(run)?;
        eprintln!("bench-flood: {}", case.name());
        let summary = run::run(&opts, &interrupt::requested, &mut |l| eprintln!("{l}")).await?;
        if summary.interrupted {
            bail!("interrupted at {}", case.name());
        }
        let read = |name: String| -> Result<serde_json::Value> {
            let path = dir.join(name);
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            Ok(serde_json::from_str(&text)?)
        };
        let serve = serde_json::from_value(read(format!("serve-n{n}.json"))?)?;
        let agents: Vec<_> = serde_json::from_value(read(format!("agents-n{n}.json"))?)?;
        rows.push(FloodRow::of(case, &serve, &agents));
    }
    let table = table(&rows);
    print!("{table}");
    std::fs::write(out.join("flood.md"), &table)?;
    eprintln!("wrote {}", out.join("flood.md").display());
    Ok(())
}

/// Why `--record` and `recording` fail in a default build.
#[cfg(not(feature = "record"))]
const WITHOUT_RECORD: &str = "this coordinator was built without recordings: build it with \
     `cargo build --release -p mate-coordinator --features record` (docs/record.md)";

async fn run_cmd(a: RunArgs) -> Result<()> {
    let record = a.record.clone();
    #[cfg(not(feature = "record"))]
    if record.is_some() {
        bail!("--record: {WITHOUT_RECORD}");
    }
    let opts = run_options(a)?;
    let summary = run::run(&opts, &interrupt::requested, &mut |l| eprintln!("{l}")).await?;
    print!("{}", summary::table(&summary));
    if summary.interrupted {
        let last = summary.configs.last().map_or(0, |c| c.instances);
        eprintln!(
            "interrupted: summary.json holds {} n_com, the last with the {last} instances scored \
             until then",
            summary.configs.len()
        );
    }
    eprintln!("wrote {}", opts.out.join("summary.json").display());
    if let Some(dir) = record
        && !summary.interrupted
    {
        record_run(&opts, &dir)?;
    }
    Ok(())
}

/// `run --record DIR`: the run's episodes again, in process, recorded.
#[cfg(feature = "record")]
fn record_run(opts: &RunOptions, dir: &Path) -> Result<()> {
    // The recording shows the largest n_com only; fusing the others too would cost time.
    let mut sc = opts.scenario.clone();
    sc.communication.n_com = opts.sweep.iter().copied().max().into_iter().collect();
    let engine = eval::scenario_engine(
        &sc,
        &opts.model,
        opts.vehicle.planner,
        mate_sim::scoring::ORACLE_COST,
    )?;
    let seeds: Vec<u64> = (opts.seed..opts.seed + opts.episodes as u64).collect();
    eval::recording::record_seeds(&engine, &seeds, dir, &mut |l| eprintln!("{l}"))?;
    Ok(())
}

#[cfg(not(feature = "record"))]
fn record_run(_: &RunOptions, _: &Path) -> Result<()> {
    bail!("--record: {WITHOUT_RECORD}")
}

#[cfg(feature = "record")]
fn recording_cmd(file: &Path) -> Result<()> {
    let c = eval::recording::read_recording(file)?;
    println!(
        "{}: {:.2} MB, {} frames on {}",
        file.display(),
        c.bytes as f64 / 1e6,
        c.times,
        eval::recording::TIMELINE
    );
    for (entity, rows) in &c.entities {
        println!("{rows:>6}  {entity}");
    }
    Ok(())
}

#[cfg(not(feature = "record"))]
fn recording_cmd(_: &Path) -> Result<()> {
    bail!("{WITHOUT_RECORD}")
}

/// `--oracle-safe-distance` and `--oracle-footprint-offset` over ORACLE_COST.
fn oracle_cost(a: &EvalArgs) -> Result<mate_planner::CostParams> {
    let mut cost = mate_sim::scoring::ORACLE_COST;
    cost.safe_distance = a.oracle_safe_distance.unwrap_or(cost.safe_distance);
    if let Some(o) = a.oracle_footprint_offset {
        cost.footprint_offset = o as f32;
    }
    // The flags are checked where they are parsed; this guards the constant they start from.
    cost.validate().context("mate_sim::scoring::ORACLE_COST")?;
    Ok(cost)
}

fn eval_cmd(a: EvalArgs) -> Result<()> {
    let scenarios = a
        .scenarios
        .files()
        .context("reading the scenario directories")?;
    if scenarios.is_empty() {
        bail!("no scenario files in {:?}", a.scenarios.scenarios);
    }
    if !a.model.model.exists() {
        bail!("--model {}: no such file", a.model.model.display());
    }
    let opts = eval::EvalOptions {
        scenarios,
        out: a.out.clone(),
        model: a.model.model.clone(),
        episodes: a.episodes.episodes,
        first_seed: a.episodes.seed,
        threads: a.threads,
        planner: a.planner.config(),
        oracle_cost: oracle_cost(&a)?,
        cache: (!a.no_cache).then(|| a.cache.clone().unwrap_or_else(|| a.out.clone())),
        sets: a.scenarios.sets.clone(),
    };
    let started = Instant::now();
    if !a.record.is_empty() {
        #[cfg(not(feature = "record"))]
        bail!("--record: {WITHOUT_RECORD}");
        #[cfg(feature = "record")]
        {
            eval::recording::record_families(&opts, &a.record, &mut |l| eprintln!("{l}"))?;
            return Ok(());
        }
    }
    if let Some(others) = a.closed_loop {
        let families =
            eval::closed_loop::evaluate(&opts, others, &interrupt::requested, &mut |l| {
                eprintln!("{l}")
            })?;
        for f in &families {
            println!(
                "\n## {}: closed loop, the others {others} (seeds {}–{})\n\n{}\n{}",
                f.family,
                f.seeds[0],
                f.seeds[1],
                f.drive_table().markdown(),
                f.paired_table().markdown()
            );
        }
        eprintln!(
            "closed loop took {:.0} s; tables in {}",
            started.elapsed().as_secs_f64(),
            a.out.join(format!("closed-loop-{others}")).display()
        );
        return Ok(());
    }
    if !a.sweep.is_empty() {
        let sweep = eval::sweep::Joint::new(a.sweep.clone()).map_err(anyhow::Error::msg)?;
        let families = eval::sweep::run(&opts, &sweep, &interrupt::requested, &mut |l| {
            eprintln!("{l}")
        })?;
        for f in &families {
            println!(
                "\n## {}: {} at the largest n_com\n\n{}",
                f.family,
                sweep.title(),
                eval::sweep::table(&sweep.title(), &f.points).markdown()
            );
        }
        eprintln!(
            "sweep took {:.0} s; tables in {}",
            started.elapsed().as_secs_f64(),
            a.out.join("conditions").display()
        );
        return Ok(());
    }
    if !a.compare_liars.is_empty() {
        let spec = eval::liars::LiarSpec {
            counts: a.compare_liars.clone(),
            modes: if a.lie_modes.is_empty() {
                mate_agent::lie::LieMode::ALL.to_vec()
            } else {
                a.lie_modes.clone()
            },
            robust: if a.robust.is_empty() {
                vec![mate_planner::fusion::RobustParams::DEFAULT]
            } else {
                a.robust.clone()
            },
        };
        let families = eval::liars::run(&opts, &spec, &interrupt::requested, &mut |l| {
            eprintln!("{l}")
        })?;
        for f in &families {
            println!(
                "\n## {}: lying peers at n_com = {}\n\n{}",
                f.family,
                f.n_com,
                eval::liars::table(f).markdown()
            );
        }
        eprintln!(
            "comparison took {:.0} s; tables in {}",
            started.elapsed().as_secs_f64(),
            a.out.join("liars").display()
        );
        return Ok(());
    }
    if !a.compare_encodings.is_empty() {
        let families = eval::encodings::run(
            &opts,
            &a.compare_encodings,
            &interrupt::requested,
            &mut |l| eprintln!("{l}"),
        )?;
        for f in &families {
            println!(
                "\n## {}: reply encodings at the largest n_com\n\n{}",
                f.family,
                eval::encodings::table(&f.points).markdown()
            );
        }
        eprintln!(
            "comparison took {:.0} s; tables in {}",
            started.elapsed().as_secs_f64(),
            a.out.join("encodings").display()
        );
        return Ok(());
    }
    let results = eval::evaluate(&opts, &interrupt::requested, &mut |l| eprintln!("{l}"))?;
    for r in &results {
        println!(
            "\n## {} (seeds {}..={}, {} episodes)\n\n{}\n{}\n{}",
            r.family,
            r.seeds[0],
            r.seeds[1],
            r.episodes,
            r.collision_table().markdown(),
            r.ablation_table().markdown(),
            r.forecast_table().markdown()
        );
    }
    eprintln!(
        "evaluation took {:.0} s; tables in {}",
        started.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_values_are_refused_by_flag_name() {
        for args in [
            ["run", "s.yaml", "--frame-deadline-ms", "0"],
            ["run", "s.yaml", "--query-deadline-ms", "0"],
            ["run", "s.yaml", "--episodes", "0"],
            ["run", "s.yaml", "--fusion", "mean"],
            ["eval", "scenarios/", "--threads", "0"],
        ] {
            let e = Cli::try_parse_from(std::iter::once("coordinator").chain(args))
                .err()
                .unwrap();
            assert!(e.to_string().contains(args[2]), "{args:?}: {e}");
        }
    }

    #[test]
    fn bad_oracle_flags_are_refused_by_name() {
        for (flag, bad) in [
            ("--oracle-safe-distance", "0.2"),
            ("--oracle-safe-distance", "NaN"),
            ("--oracle-footprint-offset", "-1"),
        ] {
            let arg = format!("{flag}={bad}");
            let e = Cli::try_parse_from(["coordinator", "eval", "scenarios/", arg.as_str()])
                .err()
                .unwrap();
            assert!(e.to_string().contains(flag), "{arg}: {e}");
        }
        let Command::Eval(a) = Cli::try_parse_from([
            "coordinator",
            "eval",
            "scenarios/",
            "--oracle-safe-distance",
            "1.5",
            "--oracle-footprint-offset",
            "0",
        ])
        .unwrap()
        .command
        else {
            panic!("not eval")
        };
        let cost = oracle_cost(&a).unwrap();
        assert_eq!((cost.safe_distance, cost.footprint_offset), (1.5, 0.0));
    }
}
