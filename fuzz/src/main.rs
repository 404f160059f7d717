//! `mate-fuzz`: runs the mutation fuzzer over every decoder (or the ones named), prints the
//! table and writes it as Markdown with `--out`; exits non-zero on any finding.

use anyhow::{Context, bail};
use clap::Parser;
use mate_fuzz::campaign::{BYTES_PER_INPUT_BYTE, FIXED_ALLOWANCE};
use mate_fuzz::{Config, Decoder, Report, alloc, report};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Parser, Debug)]
#[command(about = "Mutation fuzzing of every decoder of untrusted input")]
struct Args {
    /// Inputs per decoder (the seeds first, then mutants).
    #[arg(long, default_value_t = 100_000)]
    inputs: u64,
    /// Only this decoder (repeatable); `--list` names them. Default: all.
    #[arg(long = "target")]
    targets: Vec<String>,
    /// The run's seed: the same seed gives the same inputs.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the table as Markdown to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Where inputs that crash or over-allocate are saved.
    #[arg(long, default_value = "target/fuzz-findings")]
    findings: PathBuf,
    /// Run the one `--target` on this file's bytes, panics not caught, and report.
    #[arg(long)]
    replay: Option<PathBuf>,
    /// Write each decoder's seeds into DIR/<target>/ (a libFuzzer corpus) and exit.
    #[arg(long, value_name = "DIR")]
    write_seeds: Option<PathBuf>,
    /// List the decoders and exit.
    #[arg(long)]
    list: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.list {
        for d in Decoder::all() {
            println!("{}", d.name());
        }
        return Ok(());
    }
    let decoders = if args.targets.is_empty() {
        Decoder::all()
    } else {
        args.targets
            .iter()
            .map(|t| Decoder::by_name(t).with_context(|| format!("no target `{t}` (see --list)")))
            .collect::<anyhow::Result<Vec<_>>>()?
    };
    if let Some(dir) = &args.write_seeds {
        return write_seeds(dir, &decoders);
    }
    if let Some(file) = &args.replay {
        let [decoder] = decoders[..] else {
            bail!("--replay needs exactly one --target");
        };
        let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
        let (verdict, peak) = alloc::measure(|| decoder.check(&bytes));
        println!(
            "{}: {verdict:?}, {peak} bytes allocated at peak for {} bytes of input (bound {})",
            decoder.name(),
            bytes.len(),
            mate_fuzz::allocation_bound(bytes.len())
        );
        return Ok(());
    }
    let config = Config {
        inputs: args.inputs,
        seed: args.seed,
        finding_dir: args.findings.clone(),
    };
    // Caught panics are findings with their message in the table, not noise on stderr.
    std::panic::set_hook(Box::new(|_| {}));
    let mut reports: Vec<Report> = Vec::new();
    for decoder in decoders {
        let name = decoder.name();
        let mut progress = Progress::new(&name, args.inputs);
        let r = mate_fuzz::run(decoder, &config, &mut |n| progress.show(n));
        progress.done(&r);
        reports.push(r);
    }
    let _ = std::panic::take_hook();
    print!("{}", report::text(&reports));
    if let Some(out) = &args.out {
        write_table(out, &args, &reports)?;
    }
    let failed: Vec<&Report> = reports.iter().filter(|r| !r.passed()).collect();
    for r in &failed {
        for f in &r.findings {
            match &f.saved {
                Ok(p) => eprintln!(
                    "{}: {:?}: {} (input saved to {})",
                    r.target,
                    f.kind,
                    f.message,
                    p.display()
                ),
                Err(e) => eprintln!("{}: {:?}: {} ({e})", r.target, f.kind, f.message),
            }
        }
    }
    if !failed.is_empty() {
        bail!(
            "{} of {} decoders have findings",
            failed.len(),
            reports.len()
        );
    }
    Ok(())
}

/// `--write-seeds DIR`: every decoder's seed corpus, one file per seed in DIR/<decoder>/.
fn write_seeds(dir: &std::path::Path, decoders: &[Decoder]) -> anyhow::Result<()> {
    for d in decoders {
        let sub = dir.join(d.name());
        std::fs::create_dir_all(&sub).with_context(|| format!("creating {}", sub.display()))?;
        for (i, seed) in mate_fuzz::corpus::seeds(*d).iter().enumerate() {
            let file = sub.join(format!("seed-{i}"));
            std::fs::write(&file, seed).with_context(|| format!("writing {}", file.display()))?;
        }
    }
    Ok(())
}

/// `--out FILE`: the campaign's table, with the command that produced it.
fn write_table(out: &std::path::Path, args: &Args, reports: &[Report]) -> anyhow::Result<()> {
    let command: Vec<String> = std::env::args().collect();
    let text = format!(
        "Command: `{}` (seed {}, {} inputs per decoder).\n\
         Allocation bound per input: {} B + {} × input length.\n\n{}",
        command.join(" "),
        args.seed,
        args.inputs,
        FIXED_ALLOWANCE,
        BYTES_PER_INPUT_BYTE,
        report::markdown(reports)
    );
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    eprintln!("table written to {}", out.display());
    Ok(())
}

/// Progress on stderr: a line rewritten in place on a terminal, one every 30 s otherwise.
struct Progress {
    name: String,
    total: u64,
    start: Instant,
    last: Instant,
    terminal: bool,
}

impl Progress {
    fn new(name: &str, total: u64) -> Self {
        let now = Instant::now();
        Self {
            name: name.to_string(),
            total,
            start: now,
            last: now,
            terminal: std::io::stderr().is_terminal(),
        }
    }

    fn show(&mut self, n: u64) {
        let every = if self.terminal { 0.25 } else { 30.0 };
        if self.last.elapsed() < Duration::from_secs_f64(every) || n == self.total {
            return;
        }
        self.last = Instant::now();
        let rate = n as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
        let line = format!(
            "{}: {n}/{} inputs, {rate:.0}/s, ~{:.0} s left",
            self.name,
            self.total,
            (self.total - n) as f64 / rate.max(1e-9)
        );
        if self.terminal {
            eprint!("\r{line}\x1b[K");
            let _ = std::io::stderr().flush();
        } else {
            eprintln!("{line}");
        }
    }

    fn done(&self, r: &Report) {
        let status = if r.passed() { "ok" } else { "FINDINGS" };
        let line = format!(
            "{}: {} inputs in {:.1} s, {} decoded, {} rejected, {status}",
            self.name,
            r.inputs,
            r.elapsed.as_secs_f64(),
            r.decoded,
            r.rejected
        );
        if self.terminal {
            eprintln!("\r{line}\x1b[K");
        } else {
            eprintln!("{line}");
        }
    }
}
