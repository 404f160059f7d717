//! `DIR/<family>/episodes.jsonl`: a header line naming what the episodes were computed with,
//! then one [`EpisodeRecord`] per line (a closed-loop evaluation's store holds
//! `super::closed_loop::DriveEpisode`s the same way), appended and flushed as each episode finishes. A run
//! that dies loses at most the episodes in flight; a restart reads what is there (dropping a
//! torn last line) and runs only the rest. A header that does not match the current model,
//! scenario file, sweep or planner settings, or a line layout of another build ([`FORMAT`]), is
//! an error rather than a silent mix of two configurations.

use super::planner::Planner;
use super::record::EpisodeRecord;
use crate::error::{EvalError, OnFile, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

/// The layout of an [`EpisodeRecord`] line; changed with it, so that a store another layout
/// wrote is refused instead of misread. Stores without one are of layout 1.
pub const FORMAT: u32 = 3;

/// What a set of episodes depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT`] of the build that wrote it (a header to open a store with says [`FORMAT`]).
    #[serde(default = "first_format")]
    pub format: u32,
    pub family: String,
    /// FNV-1a of the scenario file's bytes.
    pub scenario_hash: String,
    /// The `--set` overrides applied to it (absent when none, as in stores without them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sets: Vec<String>,
    /// FNV-1a of the ONNX model's bytes.
    pub model_hash: String,
    pub sweep: Vec<usize>,
    pub planners: Vec<Planner>,
    /// The `mate` planner's fusion rule and rank tolerance.
    pub rule: mate_planner::FusionRule,
    pub tolerance: f32,
    /// The cost of every planner (`--safe-distance`).
    pub cost: mate_planner::CostParams,
    /// The peers' self-exclusion of every planner but `no-exclusion`.
    pub exclusion: mate_planner::SelfExclusion,
    /// The reference oracles' cost (`--oracle-safe-distance`, `--oracle-footprint-offset`).
    pub oracle_cost: mate_planner::CostParams,
    /// Whether the fusion treats pose noise as entropy (false with `--plain-pose-fusion`;
    /// absent in stores from before the flag, which fused without pose noise).
    #[serde(default = "yes")]
    pub pose_uncertainty: bool,
    /// How the peers' replies were encoded (`--reply-encoding`); absent for f32, so stores
    /// from before the flag, which are f32, still match.
    #[serde(default = "f32_replies", skip_serializing_if = "is_f32")]
    pub reply_encoding: mate_planner::ReplyEncoding,
    /// A closed-loop evaluation's: how the others behaved, and the planners that drove.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closed_loop: Option<mate_sim::drive::Others>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub drivers: Vec<super::drive::Driver>,
    /// A closed-loop evaluation's route rule (absent before it could be turned off: prefer).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_rule: Option<mate_exchange::choice::RouteRule>,
    /// A closed-loop evaluation's outcome rules, [`DRIVE_RULES`]; absent in stores written
    /// before the collision classes, whose faults were another rule's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive_rules: Option<u32>,
    /// With reserving others, the version of their rules, [`RESERVING_RULES`]; absent in
    /// stores of the other modes and in those of the first reserving rules.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reserving_rules: Option<u32>,
}

/// The version of the closed loop's outcome rules (`mate_sim::drive`): changed with them, so
/// that a closed-loop store scored by other rules is refused instead of mixed in.
pub const DRIVE_RULES: u32 = 2;

/// The version of the reserving others' rules (`mate_sim::drive`, `reservation.rs`), in the
/// headers of `--closed-loop reserving` stores only: changed with them, since the other modes'
/// stores are still good. 2: a plan foresees who will wait for it (2026-12-25).
pub const RESERVING_RULES: u32 = 2;

/// A line of a store: one episode's record, known by its seed.
pub trait Record: Serialize + serde::de::DeserializeOwned + Clone {
    fn seed(&self) -> u64;
}

impl Record for EpisodeRecord {
    fn seed(&self) -> u64 {
        self.seed
    }
}

fn f32_replies() -> mate_planner::ReplyEncoding {
    mate_planner::ReplyEncoding::F32
}

fn is_f32(e: &mate_planner::ReplyEncoding) -> bool {
    *e == mate_planner::ReplyEncoding::F32
}

fn first_format() -> u32 {
    1
}

fn yes() -> bool {
    true
}

pub struct Store<R = EpisodeRecord> {
    path: PathBuf,
    file: File,
    records: BTreeMap<u64, R>,
}

pub fn hash_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).on_file("reading", path)?;
    Ok(format!(
        "{:016x}",
        mate_planner::dictionary::fnv1a64(&bytes)
    ))
}

impl<R: Record> Store<R> {
    /// Opens (or creates) `path` for `header`.
    pub fn open(path: &Path, header: &Header) -> Result<Self> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).on_file("creating", dir)?;
        }
        let mut records = BTreeMap::new();
        let mut keep_bytes = 0u64;
        if path.exists() {
            let reader = BufReader::new(File::open(path).on_file("opening", path)?);
            for (i, line) in reader.split(b'\n').enumerate() {
                let line = line.on_file("reading", path)?;
                if i == 0 {
                    let found: Header =
                        serde_json::from_slice(&line).map_err(|e| EvalError::Contents {
                            path: path.to_owned(),
                            what: format!("line 1 is not an evaluation header: {e}"),
                        })?;
                    if found.format != FORMAT {
                        return Err(EvalError::Contents {
                            path: path.to_owned(),
                            what: format!(
                                "holds episodes in the layout of format {} (this build writes \
                                 {FORMAT}); delete it or pass another --out",
                                found.format
                            ),
                        });
                    }
                    // Compared as written, not as parsed: a field that an older build did not
                    // write would parse to today's default and pass for today's setting.
                    let as_written: serde_json::Value = serde_json::from_slice(&line)?;
                    let now: serde_json::Value =
                        serde_json::from_str(&serde_json::to_string(header)?)?;
                    if as_written != now {
                        return Err(EvalError::Contents {
                            path: path.to_owned(),
                            what: format!(
                                "holds episodes of another configuration\n  there: {}\n  now:   \
                                 {}\ndelete it or pass another --out",
                                serde_json::to_string(&found)?,
                                serde_json::to_string(header)?
                            ),
                        });
                    }
                } else {
                    // A line cut short by a crash ends the usable part of the file.
                    let Ok(rec) = serde_json::from_slice::<R>(&line) else {
                        break;
                    };
                    records.insert(rec.seed(), rec);
                }
                keep_bytes += line.len() as u64 + 1;
            }
        }
        let header = serde_json::to_string(header)?;
        let file = reopen(path, keep_bytes, &header).on_file("opening for writing", path)?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            records,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn has(&self, seed: u64) -> bool {
        self.records.contains_key(&seed)
    }

    pub fn append(&mut self, rec: &R) -> Result<()> {
        let mut line = serde_json::to_vec(rec)?;
        line.push(b'\n');
        self.file
            .write_all(&line)
            .and_then(|_| self.file.sync_data())
            .on_file("appending to", &self.path)?;
        self.records.insert(rec.seed(), rec.clone());
        Ok(())
    }

    /// The records of `seeds`, in that order; every one must be present.
    pub fn records(&self, seeds: &[u64]) -> Result<Vec<R>> {
        seeds
            .iter()
            .map(|s| {
                self.records
                    .get(s)
                    .cloned()
                    .ok_or_else(|| EvalError::Contents {
                        path: self.path.clone(),
                        what: format!("no episode for seed {s}"),
                    })
            })
            .collect()
    }
}

/// `path` cut to its first `keep_bytes` (the header and every whole record), or to `header`
/// alone when it keeps nothing, and opened for appending.
fn reopen(path: &Path, keep_bytes: u64, header: &str) -> std::io::Result<File> {
    let mut file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)?;
    if keep_bytes == 0 {
        file.set_len(0)?;
        writeln!(file, "{header}")?;
    } else {
        file.set_len(keep_bytes)?;
    }
    OpenOptions::new().append(true).open(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{RankCurve, StageSeconds};
    use mate_agent::quality::Confusion;

    fn record(seed: u64) -> EpisodeRecord {
        EpisodeRecord {
            seed,
            replies: Default::default(),
            instances: Vec::new(),
            confusion: Confusion::new(5),
            rank_curve: RankCurve::default(),
            seconds: StageSeconds::default(),
        }
    }

    fn header(sweep: Vec<usize>) -> Header {
        Header {
            sets: Vec::new(),
            format: FORMAT,
            family: "f".into(),
            scenario_hash: "1".into(),
            model_hash: "2".into(),
            sweep,
            planners: vec![Planner::Mate],
            rule: Default::default(),
            tolerance: 0.6,
            cost: Default::default(),
            exclusion: Default::default(),
            oracle_cost: Default::default(),
            pose_uncertainty: true,
            reply_encoding: Default::default(),
            closed_loop: None,
            drivers: Vec::new(),
            route_rule: None,
            drive_rules: None,
            reserving_rules: None,
        }
    }

    #[test]
    fn resumes_after_a_torn_line_and_refuses_another_configuration_or_layout() {
        let dir = std::env::temp_dir().join(format!("mate-store-{}", std::process::id()));
        let path = dir.join("episodes.jsonl");
        let _ = std::fs::remove_dir_all(&dir);
        {
            let mut s = Store::open(&path, &header(vec![1, 5])).unwrap();
            s.append(&record(3)).unwrap();
            s.append(&record(4)).unwrap();
        }
        // A crash mid-write leaves half a line.
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"seed\": 5, \"instan").unwrap();
        drop(f);
        {
            let mut s = Store::open(&path, &header(vec![1, 5])).unwrap();
            assert!(s.has(3) && s.has(4) && !s.has(5));
            s.append(&record(5)).unwrap();
            assert_eq!(s.records(&[5, 3]).unwrap()[0].seed, 5);
            assert!(s.records(&[6]).is_err());
        }
        let s: Store = Store::open(&path, &header(vec![1, 5])).unwrap();
        assert!(s.has(5), "the torn line was cut before appending");
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count(), 4);
        let err = Store::<EpisodeRecord>::open(&path, &header(vec![1, 10]))
            .err()
            .unwrap();
        assert!(
            format!("{err:#}").contains("another configuration"),
            "{err:#}"
        );
        // An older build's header lacks fields it did not know; their defaults today may not
        // be what it ran with.
        let (first, rest) = text.split_once('\n').unwrap();
        let mut older: serde_json::Value = serde_json::from_str(first).unwrap();
        older["cost"]
            .as_object_mut()
            .unwrap()
            .remove("footprint_offset")
            .unwrap();
        std::fs::write(&path, format!("{older}\n{rest}")).unwrap();
        let err = Store::<EpisodeRecord>::open(&path, &header(vec![1, 5]))
            .err()
            .unwrap();
        assert!(
            format!("{err:#}").contains("another configuration"),
            "{err:#}"
        );
        // A store of the line layout before `format` was written is refused as such.
        let mut first_layout: serde_json::Value = serde_json::from_str(first).unwrap();
        first_layout
            .as_object_mut()
            .unwrap()
            .remove("format")
            .unwrap();
        std::fs::write(&path, format!("{first_layout}\n{rest}")).unwrap();
        let err = Store::<EpisodeRecord>::open(&path, &header(vec![1, 5]))
            .err()
            .unwrap();
        assert!(format!("{err:#}").contains("layout of format 1"), "{err:#}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
