//! `coordinator`: parses the command line and calls the library ([`mate_coordinator`]); each
//! command's arguments and body are in [`cli`].

mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};
use mate_cli::interrupt;
use mate_coordinator::router;
use std::path::PathBuf;
use std::time::Duration;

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
    Run(cli::run::RunArgs),
    /// The evaluation: every family's held-out suite (the scenario file's `suite`) over its
    /// n_com sweep, every planner and ablation on the same instances, in this process. Writes
    /// OUT/<family>/ tables (Markdown, CSV) and resumes from OUT/<family>/episodes.jsonl.
    Eval(cli::eval::EvalArgs),
    /// Why each planner chose what it chose on one planning instance: the best candidates by
    /// fused cost and whether they collide, and what each contributor (the ego's own map, each
    /// peer heard) reported for the plan and for keeping speed. Runs the evaluation's engine on
    /// one episode, up to that frame.
    Explain(cli::eval::ExplainArgs),
    /// Forecaster training samples from closed-loop episodes: each episode driven by one
    /// planner's drivers at one n_com (as `eval --closed-loop` drives it), then cut into X.npy,
    /// Y.npy and meta.json by `sim-server export`'s rules, so that a driver's history is one its
    /// own plans made rather than the recorded one (models/README.md). Ctrl-C keeps the
    /// episodes that finished.
    Export(cli::export::ExportArgs),
    /// Measure one exchange round (query → replies → fused ranking) over real Zenoh sessions on
    /// loopback: latency p50/p99 and bytes per reply, payload and on the wire.
    BenchExchange(cli::bench::BenchArgs),
    /// One family at several fleet sizes, at constant density (every group keeps its share,
    /// every vehicle communicates), one distributed run each: the exchange round p50/p99, and
    /// per agent and frame the queries and replies received, the bytes on the wire, the CPU of
    /// each stage and the peak memory of an agent process. Prints the table and writes
    /// OUT/scale.md and OUT/n<N>/summary.json.
    BenchScale(cli::bench::BenchScaleArgs),
    /// What a peer that floods its neighbours with queries costs the others: one distributed
    /// run without a flooder, then for each --factors F one where slot 0 sends each query F
    /// times, with the agents' per-ego query limit and without. Only the other agents are
    /// counted: exchanges that ran to the deadline, round p50/p99, queries answered and
    /// dropped, CPU. Prints the table and writes OUT/flood.md and OUT/<case>/.
    BenchFlood(cli::bench::BenchFloodArgs),
    /// Lockstep against frames on the wall clock (`run --clock`, docs/clock.md): one
    /// distributed run in lockstep, then one per --rates factor, the same seeds and the
    /// largest n_com each time. Per run: the share of plans on time, replies an ego had by its
    /// deadline, top-1 collisions (open loop) or drivers at fault (closed loop), the missed
    /// plans' fallbacks, and observation sent → plan received. Prints the table and writes
    /// OUT/clock.md, OUT/clock.json and OUT/<run>/.
    BenchClock(cli::bench::BenchClockArgs),
    /// A Zenoh router for a run on several hosts, so that none needs zenohd.
    ///
    /// The router `run` embeds (router mode, multicast scouting and gossip off), listening on
    /// --listen. Start it where every host can reach it, then `sim-server serve` and each
    /// `agent run` on any host with `--connect tcp/ROUTER_HOST:PORT` (tls/… for a secure
    /// router with certificates) and the same `--run`
    /// (coordinator/README.md, "Agents on several hosts"). Prints `router listening on
    /// ENDPOINT` on stdout once it listens, then routes until SIGINT or SIGTERM (exit status
    /// 130 or 143).
    Router {
        /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (every interface of this host) or
        /// tcp/10.0.0.5:7447 (one), tls/0.0.0.0:7447 with certificates; repeatable.
        #[arg(long, value_name = "ENDPOINT", required = true)]
        listen: Vec<String>,
        /// Any other zenoh setting of the router, as KEY:VALUE with a JSON5 value; repeatable.
        #[arg(long, value_name = "KEY:VALUE")]
        cfg: Vec<String>,
        /// Admit only the processes of this credentials directory (`coordinator
        /// credentials`), each to its role: the sim-server and agents then need
        /// `--credentials`. With certificates every --listen must be tls/.
        #[arg(long, value_name = "DIR")]
        secure: Option<PathBuf>,
    },
    /// What a recording of `--record` holds: every entity path with its rows, the frames on
    /// its `sim_time` timeline and its size, read back with Rerun's decoder. Needs a
    /// coordinator built with `--features record`.
    Recording {
        #[arg(value_name = "FILE")]
        file: PathBuf,
    },
    /// Fresh credentials for a secure run on several hosts.
    ///
    /// With certificates (the default): the run's authority DIR/ca.pem and, per process, a
    /// certificate and its key signed by it, valid 30 days: DIR/router.pem|key for
    /// `coordinator router --secure DIR`, DIR/sim-server.pem|key and DIR/agent-K.pem|key for
    /// K in 0..AGENTS, for `--credentials DIR/<user>.pem`. The authority's key is not kept.
    /// With --auth password: DIR/dictionary.txt for the router and DIR/<user>.cred per process
    /// (not encrypted). Directory mode 0700, keys and passwords 0600; copy to each host the
    /// files of its process and ca.pem only.
    Credentials {
        /// Directory to write (created; existing credentials are replaced).
        #[arg(value_name = "DIR")]
        dir: PathBuf,
        /// Agent slots to make credentials for: 0..AGENTS (the run's largest n_com).
        #[arg(long, value_parser = mate_cli::parse_positive)]
        agents: usize,
        /// tls (mutual TLS: encrypted and authenticated) or password (authenticated only).
        #[arg(long, default_value_t = mate_net::secure::Auth::Tls)]
        auth: mate_net::secure::Auth,
        /// An address or host name the processes reach the router at (its certificate must
        /// name it; 127.0.0.1 and localhost always are); repeatable.
        #[arg(long, value_name = "HOST")]
        router_host: Vec<String>,
    },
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
        Command::Run(a) => cli::run::run_cmd(a).await,
        Command::Eval(a) => tokio::task::spawn_blocking(move || cli::eval::eval_cmd(a)).await?,
        Command::Explain(a) => unless_interrupted(cli::eval::explain_cmd(a)).await,
        Command::Export(a) => {
            tokio::task::spawn_blocking(move || cli::export::export_cmd(a)).await?
        }
        Command::BenchExchange(a) => unless_interrupted(cli::bench::bench_cmd(a)).await,
        Command::BenchScale(a) => cli::bench::bench_scale_cmd(a).await,
        Command::BenchFlood(a) => cli::bench::bench_flood_cmd(a).await,
        Command::BenchClock(a) => cli::bench::bench_clock_cmd(a).await,
        Command::Recording { file } => cli::record::recording_cmd(&file),
        Command::Credentials {
            dir,
            agents,
            auth,
            router_host,
        } => {
            mate_net::secure::write_credentials(&dir, agents as u32, auth, &router_host)?;
            println!(
                "{auth} credentials for the router, the sim-server and agents 0..{agents} in {}",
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
            ["export", "s.yaml", "--driver", "nobody"],
            ["export", "s.yaml", "--closed-loop", "politely"],
        ] {
            let e = Cli::try_parse_from(std::iter::once("coordinator").chain(args))
                .err()
                .unwrap();
            assert!(e.to_string().contains(args[2]), "{args:?}: {e}");
        }
    }
}
