//! One fuzzing campaign of one decoder: `inputs` mutated inputs from a seeded RNG, each decoded
//! under `catch_unwind` and the counting allocator. A panic (in the decoder or a violated
//! property) and an allocation above [`allocation_bound`] are findings; each one's input is
//! saved so that `mate-fuzz --replay FILE --target NAME` reproduces it.

use crate::alloc::measure;
use crate::corpus::seeds;
use crate::mutate::Mutator;
use crate::targets::{Decoder, Verdict};
use mate_wire::fnv1a64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The most one input may make a decoder hold allocated at once: [`FIXED_ALLOWANCE`] plus
/// [`BYTES_PER_INPUT_BYTE`] per input byte.
pub fn allocation_bound(len: usize) -> usize {
    FIXED_ALLOWANCE + BYTES_PER_INPUT_BYTE * len
}

/// No length prefix can make a decoder preallocate: postcard gives serde no size hint for a
/// sequence longer than the bytes left, and serde_json and yaml_serde give none. What does
/// not grow with the input is working memory: a reply's validation builds two N·W f32 vectors
/// and its packed body (about 20 kB), zstd its decompression context, the parsers their
/// buffers. 1 MiB is ample for that, and far below what a lying length could ask for.
pub const FIXED_ALLOWANCE: usize = 1 << 20;

/// A decoded value is at most a few times its encoding (a varint u16 in one byte becomes two,
/// a Vec's capacity doubles, a YAML scalar becomes an event with its mark, a JSON number an
/// f64); 64 bounds that for every format here while an input that asks for more than its
/// size in memory stands out.
pub const BYTES_PER_INPUT_BYTE: usize = 64;

/// Findings whose inputs are saved, per campaign; the rest are only counted.
const SAVED_FINDINGS: usize = 8;

#[derive(Clone, Debug)]
pub struct Config {
    /// Inputs to run.
    pub inputs: u64,
    /// The run's seed; each decoder's RNG is seeded from it and the decoder's name, so one
    /// decoder run alone sees the inputs it sees in a run of all.
    pub seed: u64,
    /// Where a finding's input is saved.
    pub finding_dir: PathBuf,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FindingKind {
    Panic,
    Allocation,
}

#[derive(Clone, Debug)]
pub struct Finding {
    pub kind: FindingKind,
    /// The panic's message, or the bytes allocated against the bound.
    pub message: String,
    /// Its input's file, or why it could not be saved.
    pub saved: Result<PathBuf, String>,
}

/// What one campaign did.
#[derive(Clone, Debug)]
pub struct Report {
    pub target: String,
    pub inputs: u64,
    pub decoded: u64,
    pub rejected: u64,
    pub findings: Vec<Finding>,
    /// Findings beyond the saved ones.
    pub unsaved: u64,
    /// The most one input made the decoder hold at once, and that input's length.
    pub peak_alloc: usize,
    pub peak_len: usize,
    /// The highest share of its bound one input allocated, per cent.
    pub peak_share: f64,
    pub longest_input: usize,
    pub elapsed: Duration,
}

impl Report {
    pub fn crashes(&self) -> usize {
        self.count(FindingKind::Panic)
    }

    pub fn over_bound(&self) -> usize {
        self.count(FindingKind::Allocation)
    }

    fn count(&self, kind: FindingKind) -> usize {
        self.findings.iter().filter(|f| f.kind == kind).count()
    }

    pub fn passed(&self) -> bool {
        self.findings.is_empty() && self.unsaved == 0
    }
}

/// The RNG of one decoder in a run of `seed`.
pub fn rng(decoder: Decoder, seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ fnv1a64(decoder.name().as_bytes()))
}

/// Pool entries besides the seeds: accepted inputs, kept as starting points.
const POOL_EXTRA: usize = 512;

/// Runs one campaign; `progress` hears the inputs done so far now and then.
pub fn run(decoder: Decoder, config: &Config, progress: &mut dyn FnMut(u64)) -> Report {
    let start = Instant::now();
    let mut pool = seeds(decoder);
    let n_seeds = pool.len();
    let mut mutator = Mutator::new(rng(decoder, config.seed), decoder.is_text());
    // A second stream for pool choices, so mutations stay the same whatever is accepted.
    let mut keep = rng(decoder, config.seed.wrapping_add(1));
    let mut report = Report {
        target: decoder.name(),
        inputs: 0,
        decoded: 0,
        rejected: 0,
        findings: Vec::new(),
        unsaved: 0,
        peak_alloc: 0,
        peak_len: 0,
        peak_share: 0.0,
        longest_input: 0,
        elapsed: Duration::ZERO,
    };
    // The seeds go first, unmutated: a decoder must accept every one of them.
    let mut seeds_left = n_seeds;
    for n in 0..config.inputs {
        let input = if seeds_left > 0 {
            seeds_left -= 1;
            pool[n_seeds - 1 - seeds_left].clone()
        } else {
            mutator.next(&pool)
        };
        let (outcome, bytes) = measure(|| catch_unwind(AssertUnwindSafe(|| decoder.check(&input))));
        report.inputs += 1;
        report.longest_input = report.longest_input.max(input.len());
        if bytes > report.peak_alloc {
            (report.peak_alloc, report.peak_len) = (bytes, input.len());
        }
        let bound = allocation_bound(input.len());
        report.peak_share = report.peak_share.max(100.0 * bytes as f64 / bound as f64);
        let find = |kind, message: String, report: &mut Report| {
            if report.findings.len() < SAVED_FINDINGS {
                let saved = save(&config.finding_dir, decoder, config.seed, n, &input);
                report.findings.push(Finding {
                    kind,
                    message,
                    saved,
                });
            } else {
                report.unsaved += 1;
            }
        };
        match outcome {
            Ok(Verdict::Decoded) => {
                report.decoded += 1;
                if pool.len() < n_seeds + POOL_EXTRA {
                    pool.push(input.clone());
                } else {
                    let slot = keep.random_range(n_seeds..pool.len());
                    pool[slot] = input.clone();
                }
            }
            Ok(Verdict::Rejected) => report.rejected += 1,
            Err(payload) => find(FindingKind::Panic, panic_message(&*payload), &mut report),
        }
        if bytes > bound {
            let message = format!("{bytes} bytes allocated for an input of {}", input.len());
            find(FindingKind::Allocation, message, &mut report);
        }
        if n % 4096 == 4095 {
            progress(n + 1);
        }
    }
    progress(config.inputs);
    report.elapsed = start.elapsed();
    report
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".into()
    }
}

fn save(dir: &Path, decoder: Decoder, seed: u64, n: u64, input: &[u8]) -> Result<PathBuf, String> {
    let path = dir.join(format!("{}-seed{seed}-input{n}.bin", decoder.name()));
    std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&path, input))
        .map(|()| path)
        .map_err(|e| format!("cannot save into {}: {e}", dir.display()))
}
