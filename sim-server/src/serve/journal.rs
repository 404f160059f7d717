//! The sim-server's journal (`sim-server serve --journal FILE`): one JSON line per finished
//! frame, flushed as it is written, with the report's counters as they stand and what the
//! frame added (its scored instances and latencies, and an ended episode's outcomes). A
//! sim-server that is killed writes no report; whoever ran it reads the journal back into one
//! ([`replay`]) that holds every whole frame. The finished report supersedes it.

use super::{DriveRecord, ServeReport, StageTimes};
use crate::scoring::InstanceRecord;
use mate_wire::message::FrameId;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

pub struct Journal {
    path: PathBuf,
    out: BufWriter<File>,
    /// Instances, latencies, stage times and drive records already written.
    written: (usize, usize, usize, usize),
}

#[derive(Serialize)]
struct LineRef<'a> {
    at: FrameId,
    /// The report without its lists.
    counters: &'a ServeReport,
    instances: &'a [InstanceRecord],
    latencies_us: &'a [u64],
    stages: &'a [StageTimes],
    drives: &'a [DriveRecord],
}

#[derive(Deserialize)]
struct Line {
    at: FrameId,
    counters: ServeReport,
    instances: Vec<InstanceRecord>,
    latencies_us: Vec<u64>,
    #[serde(default)]
    stages: Vec<StageTimes>,
    drives: Vec<DriveRecord>,
}

impl Journal {
    /// Starts an empty journal at `path` (an old one is replaced).
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(Self {
            path: path.to_owned(),
            out: BufWriter::new(File::create(path)?),
            written: (0, 0, 0, 0),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends frame `at`: `report` as it stands after the frame.
    pub fn frame(&mut self, at: FrameId, report: &mut ServeReport) -> std::io::Result<()> {
        // The lists leave the report for the moment it is written, so that the line holds
        // only their new entries and no copy is made.
        let instances = std::mem::take(&mut report.instances);
        let latencies = std::mem::take(&mut report.latencies_us);
        let stages = std::mem::take(&mut report.stages);
        let drives = std::mem::take(&mut report.drives);
        let (i, l, s, d) = self.written;
        let line = LineRef {
            at,
            counters: report,
            instances: instances.get(i..).unwrap_or_default(),
            latencies_us: latencies.get(l..).unwrap_or_default(),
            stages: stages.get(s..).unwrap_or_default(),
            drives: drives.get(d..).unwrap_or_default(),
        };
        let written = serde_json::to_writer(&mut self.out, &line).map_err(std::io::Error::from);
        self.written = (instances.len(), latencies.len(), stages.len(), drives.len());
        report.instances = instances;
        report.latencies_us = latencies;
        report.stages = stages;
        report.drives = drives;
        written?;
        self.out.write_all(b"\n")?;
        self.out.flush()
    }
}

/// The report of every whole frame in the journal at `path`, and the last of those frames,
/// marked `interrupted`; `None` when it holds no whole frame. A line cut short (the writer
/// was killed in the middle of it) ends the journal.
pub fn replay(path: &Path) -> std::io::Result<Option<(FrameId, ServeReport)>> {
    let mut last: Option<(FrameId, ServeReport)> = None;
    let (mut instances, mut latencies, mut stages, mut drives) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for line in BufReader::new(File::open(path)?).lines() {
        let Ok(line) = serde_json::from_str::<Line>(&line?) else {
            break;
        };
        instances.extend(line.instances);
        latencies.extend(line.latencies_us);
        stages.extend(line.stages);
        drives.extend(line.drives);
        last = Some((line.at, line.counters));
    }
    Ok(last.map(|(at, mut report)| {
        report.instances = instances;
        report.latencies_us = latencies;
        report.stages = stages;
        report.drives = drives;
        report.interrupted = true;
        (at, report)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(frame: u32, slot: u32) -> InstanceRecord {
        InstanceRecord {
            episode: 0,
            frame,
            slot,
            vehicle: slot,
            dictionary: 1,
            ranking: vec![3, 1, 2],
            replies: slot,
            payload_bytes: 100 + frame as u64,
            score: Default::default(),
        }
    }

    #[test]
    fn the_journal_reads_back_into_the_report_up_to_the_last_whole_frame() {
        let path = std::env::temp_dir().join(format!("mate-journal-{}", std::process::id()));
        let mut journal = Journal::create(&path).unwrap();
        let mut report = ServeReport::default();
        let mut after_two = None;
        for frame in 0..3 {
            let at = FrameId { episode: 0, frame };
            for slot in 0..2 {
                let r = record(frame, slot);
                report.tally.add(&r.score, r.replies, r.payload_bytes, 7);
                report.instances.push(r);
                report.latencies_us.push(frame as u64 * 10 + slot as u64);
                report.stages.push(StageTimes {
                    slot,
                    wait_us: frame,
                    ..StageTimes::default()
                });
            }
            report.lost_instances = frame as u64;
            journal.frame(at, &mut report).unwrap();
            if frame == 1 {
                after_two = Some(report.clone());
            }
        }
        let (at, back) = replay(&path).unwrap().unwrap();
        assert_eq!(at.frame, 2);
        assert_eq!(
            back,
            ServeReport {
                interrupted: true,
                ..report.clone()
            }
        );
        // A last line cut short (the writer killed while writing it) is not a frame.
        let text = std::fs::read_to_string(&path).unwrap();
        let cut = text.trim_end().rfind('\n').unwrap() + 40;
        std::fs::write(&path, &text[..cut]).unwrap();
        let (at, back) = replay(&path).unwrap().unwrap();
        assert_eq!(at.frame, 1);
        assert_eq!(
            back,
            ServeReport {
                interrupted: true,
                ..after_two.unwrap()
            }
        );
        std::fs::write(&path, "").unwrap();
        assert!(replay(&path).unwrap().is_none());
        std::fs::remove_file(&path).unwrap();
    }
}
