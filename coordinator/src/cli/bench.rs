//! `coordinator bench-exchange`, `bench-scale` and `bench-flood`: measurements over real Zenoh
//! sessions and distributed runs.

use super::run::{RunArgs, run_options};
use anyhow::{Context, Result, bail};
use mate_cli::interrupt;
use mate_coordinator::bench::{self, BenchConfig};
use mate_coordinator::run;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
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
    #[arg(long, conflicts_with = "compare_tls")]
    compare: bool,
    /// Every session over mutual TLS with a certificate of its own and the router's access
    /// control, as `run --secure` has them (fresh credentials in a temporary directory).
    #[arg(long, conflicts_with = "compare_tls")]
    tls: bool,
    /// Run the exchange over plain TCP, then over mutual TLS, and print both tables and their
    /// ratio: what encryption costs (--json then holds {"tcp": …, "tls": …}).
    #[arg(long)]
    compare_tls: bool,
    /// How the peers encode their sampled replies (see `run --help`); the dense baseline is
    /// f32 either way.
    #[arg(long, default_value_t = mate_planner::ReplyEncoding::default())]
    reply_encoding: mate_planner::ReplyEncoding,
}

#[derive(Debug, clap::Args)]
pub struct BenchScaleArgs {
    /// Fleet sizes, comma-separated, e.g. 10,25,50,100 for scenarios/city.yaml.
    #[arg(long, value_delimiter = ',', required = true)]
    agents: Vec<usize>,
    /// Every option of `coordinator run`; --out is the table's directory (default
    /// runs/scale-<family>), --n-com is set per fleet.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, clap::Args)]
pub struct BenchClockArgs {
    /// Real-time factors, comma-separated (1 is real time).
    #[arg(long, value_delimiter = ',', default_value = "0.5,1,2,4")]
    rates: Vec<f64>,
    /// Run nothing: tabulate and plot the runs already in --out (OUT/lockstep/, OUT/x<RATE>/).
    #[arg(long)]
    from_runs: bool,
    /// Every option of `coordinator run`; --out is the table's directory (default
    /// runs/clock-<family>); only the largest --n-com is run, and --clock is set per run.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, clap::Args)]
pub struct BenchFloodArgs {
    /// Copies of each query the flooder sends, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "10", value_parser = clap::value_parser!(u32).range(2..))]
    factors: Vec<u32>,
    /// Every option of `coordinator run`; --out is the table's directory (default
    /// runs/flood-<family>); only the largest --n-com is run.
    #[command(flatten)]
    run: RunArgs,
}

pub async fn bench_cmd(a: BenchArgs) -> Result<()> {
    if a.agents < 2 {
        bail!("--agents: expected at least 2 (an ego and a peer)");
    }
    let cfg = BenchConfig {
        agents: a.agents,
        rounds: a.rounds,
        interval: Duration::from_millis(a.interval_ms),
        query_deadline: Duration::from_secs(1),
        reply_encoding: a.reply_encoding,
        tls: a.tls,
    };
    let mode = if a.dense {
        bench::Mode::Dense
    } else {
        bench::Mode::Sampled
    };
    let text = if a.compare_tls {
        let tcp = bench::run_mode(&cfg, mode).await?;
        print!("{}", bench::table(&tcp));
        let tls = bench::run_mode(&BenchConfig { tls: true, ..cfg }, mode).await?;
        print!("\n{}", bench::table(&tls));
        print!("\n{}", bench::tls_comparison(&tcp, &tls));
        #[derive(serde::Serialize)]
        struct Both {
            tcp: bench::BenchReport,
            tls: bench::BenchReport,
        }
        serde_json::to_string_pretty(&Both { tcp, tls })?
    } else if a.compare {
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
        let report = bench::run_mode(&cfg, mode).await?;
        print!("{}", bench::table(&report));
        serde_json::to_string_pretty(&report)?
    };
    if let Some(path) = a.json {
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

pub async fn bench_scale_cmd(a: BenchScaleArgs) -> Result<()> {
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

pub async fn bench_clock_cmd(a: BenchClockArgs) -> Result<()> {
    use mate_coordinator::clock::{ClockRow, table};
    if let Some(r) = a.rates.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        bail!("--rates {r}: every factor must be above 0");
    }
    let sc = a.run.scenario.load()?;
    let out = a
        .run
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("clock-{}", sc.name)));
    let n = a
        .run
        .n_com
        .iter()
        .chain(&sc.communication.n_com)
        .copied()
        .max()
        .unwrap_or(0);
    let mut rows = Vec::new();
    let cases = std::iter::once(None).chain(a.rates.iter().copied().map(Some));
    for rate in cases {
        let name = rate.map_or("lockstep".to_string(), |r| format!("x{r}"));
        let summary: mate_coordinator::Summary = if a.from_runs {
            let path = out.join(&name).join("summary.json");
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("--from-runs: reading {}", path.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?
        } else {
            let mut run = a.run.clone();
            run.clock.clock = rate;
            run.n_com = vec![n];
            run.out = Some(out.join(&name));
            let opts = run_options(run)?;
            eprintln!("bench-clock: {name}");
            run::run(&opts, &interrupt::requested, &mut |l| eprintln!("{l}")).await?
        };
        if summary.interrupted {
            bail!("interrupted at {name}");
        }
        rows.extend(summary.configs.iter().map(|c| ClockRow::of(rate, c)));
    }
    let text = format!(
        "{} ({} episode(s) from seed {}, n_com {n}{}; model {})\n\n{}",
        sc.name,
        a.run.episodes_or_one(),
        a.run.seed_or(sc.seed),
        a.run.closed_loop_label(),
        a.run.model_path().display(),
        table(&rows)
    );
    print!("{text}");
    std::fs::create_dir_all(&out)?;
    std::fs::write(out.join("clock.md"), &text)?;
    std::fs::write(out.join("clock.json"), serde_json::to_string_pretty(&rows)?)?;
    let caption = format!(
        "{}, n_com {n}{}: lockstep and on the clock",
        sc.name,
        a.run.closed_loop_label()
    );
    mate_coordinator::clock::plot(&rows, &caption, &out.join("clock.png"))?;
    eprintln!(
        "wrote {}, clock.json and clock.png",
        out.join("clock.md").display()
    );
    Ok(())
}

pub async fn bench_flood_cmd(a: BenchFloodArgs) -> Result<()> {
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
