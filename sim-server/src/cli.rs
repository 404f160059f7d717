//! The `sim-server` commands: `serve` (lockstep frames over Zenoh, started by `coordinator
//! run`) and the offline ones: ground truth, training export, a picture, calibration figures.

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use mate_cli::{EpisodeArgs, NetArgs, ScenarioArg, ScenariosArg, parse_positive};
use mate_scenario::Scenario;
use mate_sim::GroundTruth;
use mate_sim::criticality::{self, Criticality};
use mate_sim::export::{ExportOptions, export};
use mate_sim::render::render_png;
use mate_wire::table::Table;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Parser)]
#[command(
    name = "sim-server",
    version,
    about = "CoBEV-Sim: collision-free scenarios, egocentric sensing, collision scoring"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Write the whole ground truth of one scenario instance as JSON.
    Generate(GenerateArgs),
    /// Write forecaster training tensors (X.npy, Y.npy, meta.json) for many episodes.
    Export(ExportArgs),
    /// Draw one frame: the world, every footprint, one agent's lidar, raster and segmentation.
    Render(RenderArgs),
    /// Measure how communication-critical a scenario family is over many seeds.
    Criticality(CriticalityArgs),
    /// Serve a distributed run (normally started by `coordinator run`): step the episodes in
    /// lockstep with the agents of `--run`, score every plan, write the report as JSON.
    Serve(ServeArgs),
}

#[derive(Debug, Args)]
pub struct ServeArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// Run name, the `<run>` in every key; the agents must be started with the same.
    #[arg(long)]
    pub run: String,
    /// Communicating vehicles (one agent process each, slots 0..N).
    #[arg(long, value_parser = parse_positive)]
    pub n_com: usize,
    /// Longest wait for one frame's plans, ms; a plan later than this is a missed deadline.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..))]
    pub frame_deadline_ms: u64,
    /// Longest wait for the agents to come alive, s.
    #[arg(long, default_value_t = 120, value_parser = clap::value_parser!(u64).range(1..))]
    pub startup_timeout_s: u64,
    /// Write the report (tallies, every instance's ranking and scores) here as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write every finished frame to FILE as it ends (JSON lines), so that the run's
    /// figures survive a killed sim-server (`mate_sim::serve::replay` reads them back). Removed
    /// once the report is written.
    #[arg(long, value_name = "FILE")]
    pub journal: Option<PathBuf>,
    #[command(flatten, next_help_heading = "On the clock")]
    pub clock: mate_cli::ClockArgs,
    /// Closed loop: each communicating mobile vehicle drives the first frame of its top-1
    /// plan, and the other vehicles `non-reactive`ly replay their ground truth or keep their
    /// routes `reactive`ly (an intelligent-driver speed law), `reserving` their conflict zones
    /// first if asked; the report then holds every
    /// driver's outcome (src/drive/mod.rs). Default: the paper's open loop.
    #[arg(long, value_name = "OTHERS")]
    pub closed_loop: Option<mate_sim::drive::Others>,
    #[command(
        flatten,
        next_help_heading = "Episodes (default: 1 from the file's `seed`)"
    )]
    pub episodes: EpisodeArgs,
    #[command(flatten, next_help_heading = "Zenoh")]
    pub net: NetArgs,
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    #[command(flatten)]
    pub scenario: ScenarioArg,
    /// Seed; defaults to the scenario file's `seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output JSON file.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// Give several to mix families in one directory.
    #[command(flatten)]
    pub scenarios: ScenariosArg,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten, next_help_heading = "Samples")]
    pub samples: mate_cli::SampleArgs,
    #[command(
        flatten,
        next_help_heading = "Episodes (per scenario: --episodes is required, --seed defaults to 0)"
    )]
    pub episodes: EpisodeArgs,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Scenario file (YAML) to generate from.
    #[arg(
        value_name = "SCENARIO",
        conflicts_with = "gt",
        required_unless_present = "gt"
    )]
    pub scenario: Option<PathBuf>,
    /// Or a ground truth written by `generate`.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Seed; defaults to the scenario file's `seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Perception frame to draw.
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Agent whose sensors are drawn; defaults to the first of the communicating order.
    #[arg(long)]
    pub agent: Option<usize>,
    /// Output PNG file.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct CriticalityArgs {
    #[command(flatten)]
    pub scenarios: ScenariosArg,
    /// A threat's footprint comes within this many metres of the ego's within the horizon.
    #[arg(long, default_value_t = 5.0)]
    pub radius: f64,
    /// Communicating agents; defaults to the largest of the scenario's n_com sweep.
    #[arg(long)]
    pub n_com: Option<usize>,
    #[command(flatten, next_help_heading = "Seeds (default: 20 from seed 0)")]
    pub episodes: EpisodeArgs,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Generate(a) => generate(a),
        Command::Export(a) => export_cmd(a),
        Command::Render(a) => render(a),
        Command::Criticality(a) => criticality_cmd(a),
        Command::Serve(a) => serve_cmd(a),
    }
}

fn serve_cmd(a: ServeArgs) -> Result<()> {
    use mate_sim::serve::{self, ServeConfig, ServeEvent};
    mate_cli::init_logging();
    let scenario = a.scenario.load()?;
    let eligible = scenario.eligible_count();
    if a.n_com > eligible {
        bail!(
            "--n-com {}: {} has {eligible} vehicles that may communicate, so at most {eligible}",
            a.n_com,
            a.scenario.scenario.display()
        );
    }
    let cfg = ServeConfig {
        run: a.run,
        seed: a.episodes.seed.unwrap_or(scenario.seed),
        scenario,
        episodes: a.episodes.episodes.unwrap_or(1),
        n_com: a.n_com,
        frame_deadline: std::time::Duration::from_millis(a.frame_deadline_ms),
        startup_timeout: std::time::Duration::from_secs(a.startup_timeout_s),
        net: a.net.settings(),
        closed_loop: a.closed_loop,
        journal: a.journal.clone(),
        clock: a.clock.clock.map(|rate| serve::Clock {
            rate,
            reply_share: a.clock.reply_share,
        }),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let mut events = |event: ServeEvent| match event {
        ServeEvent::Started { .. } => println!("{}", serve::STARTED_LINE),
        ServeEvent::Progress(line) => eprintln!("{line}"),
    };
    let report = rt.block_on(serve::run(cfg, &mut events, mate_cli::interrupt::wait()))?;
    if report.interrupted {
        eprintln!(
            "sim-server: interrupted; the report holds the {} instances scored until then",
            report.tally.instances
        );
    }
    let text = serde_json::to_string(&report)?;
    match &a.out {
        Some(path) => {
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?
        }
        None => println!("{text}"),
    }
    if let Some(journal) = &a.journal {
        let _ = std::fs::remove_file(journal);
    }
    Ok(())
}

fn generate(a: GenerateArgs) -> Result<()> {
    let path = &a.scenario.scenario;
    let sc = a.scenario.load()?;
    let seed = a.seed.unwrap_or(sc.seed);
    let gt = GroundTruth::generate(&sc, seed).with_context(|| path.display().to_string())?;
    gt.save(&a.out)?;
    eprintln!(
        "{}: {} agents, {} steps of {} s, {} frames -> {}",
        sc.name,
        gt.agents.len(),
        gt.steps(),
        gt.dt,
        gt.frames(),
        a.out.display()
    );
    Ok(())
}

fn export_cmd(a: ExportArgs) -> Result<()> {
    let Some(episodes) = a.episodes.episodes else {
        bail!("--episodes: expected the number of episodes per scenario");
    };
    let scenarios = a
        .scenarios
        .files()
        .context("reading the scenario directories")?
        .iter()
        .map(|p| {
            Ok((
                p.display().to_string(),
                mate_cli::load_with(p, &a.scenarios.sets)?,
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let opts = ExportOptions {
        episodes,
        seed: a.episodes.seed.unwrap_or(0),
        stride: a.samples.stride,
        max_per_episode: a.samples.max_per_episode,
        include_arrived: a.samples.include_arrived,
        include_static: a.samples.include_static,
        prior: a.samples.prior,
        ..ExportOptions::default()
    };
    let started = Instant::now();
    let stop = mate_cli::interrupt::requested;
    let summary = export(&scenarios, &opts, &a.out, &stop, &mut |line| {
        eprintln!("{line}")
    })?;
    eprintln!(
        "wrote {} samples to {} in {:.1} s{}",
        summary.samples,
        a.out.display(),
        started.elapsed().as_secs_f64(),
        if summary.interrupted {
            " (interrupted: the episodes that finished; meta.json says so)"
        } else {
            ""
        }
    );
    Ok(())
}

fn render(a: RenderArgs) -> Result<()> {
    let gt = match (&a.scenario, &a.gt) {
        (_, Some(path)) => GroundTruth::load(path)?,
        (Some(path), None) => {
            let sc = Scenario::load(path)?;
            GroundTruth::generate(&sc, a.seed.unwrap_or(sc.seed))
                .with_context(|| path.display().to_string())?
        }
        (None, None) => bail!("SCENARIO or --gt: expected one of them"),
    };
    let agent = a
        .agent
        .or_else(|| gt.communicating(1).first().copied())
        .unwrap_or(0);
    render_png(&gt, agent, a.frame, &a.out)?;
    eprintln!(
        "{}: frame {} of agent {} -> {}",
        gt.scenario,
        a.frame,
        agent,
        a.out.display()
    );
    Ok(())
}

fn criticality_cmd(a: CriticalityArgs) -> Result<()> {
    // Rows are printed as each scenario finishes.
    print!(
        "{}",
        Table::new(&[
            "scenario",
            "n_com",
            "egos",
            "instances",
            "threatened",
            "hidden",
            "hidden, seen by a peer",
        ])
        .markdown_head()
    );
    let (seeds, seed0) = (
        a.episodes.episodes.unwrap_or(20),
        a.episodes.seed.unwrap_or(0),
    );
    for path in &a
        .scenarios
        .files()
        .context("reading the scenario directories")?
    {
        let sc = mate_cli::load_with(path, &a.scenarios.sets)?;
        let n_com = a
            .n_com
            .unwrap_or_else(|| sc.communication.n_com.iter().copied().max().unwrap_or(1));
        let (mut first, mut all) = (Criticality::default(), Criticality::default());
        for s in 0..seeds as u64 {
            if mate_cli::interrupt::requested() {
                bail!("interrupted; the rows above are the scenarios that finished");
            }
            let gt = GroundTruth::generate(&sc, seed0 + s)
                .with_context(|| path.display().to_string())?;
            let ego = gt.communicating(1);
            first.add(&criticality::measure(&gt, n_com, Some(&ego), a.radius));
            all.add(&criticality::measure(&gt, n_com, None, a.radius));
        }
        for (who, c) in [("rank 0", first), ("all communicating", all)] {
            let pct = |x: f64| format!("{:.1} %", 100.0 * x);
            print!(
                "{}",
                Table::markdown_row(&[
                    sc.name.clone(),
                    n_com.to_string(),
                    who.to_string(),
                    c.instances.to_string(),
                    pct(c.fraction(c.threatened)),
                    pct(c.fraction(c.hidden)),
                    pct(c.fraction(c.hidden_seen_by_peer)),
                ])
            );
        }
    }
    Ok(())
}
