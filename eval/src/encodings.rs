//! `coordinator eval --compare-encodings E1,E2,…`: the evaluation once per reply encoding
//! (`--reply-encoding`), each with its store in `OUT/encodings/<E>/`, all replaying one
//! exchange cache (the encoding acts after the exchange: the cache keeps f32 replies). Per
//! family it writes `OUT/encodings/<family>.md|csv`: every encoding's bytes per reply and its
//! top-1 at the largest n_com against the first encoding's on the same instances, for `mate`
//! and the paper's eq. 6 (whose Σ C/U is the most sensitive to a quantised U near 0).

use super::record::EpisodeRecord;
use super::report::{FamilyResult, Table, change, mcnemar_p, p_value, pct};
use super::{EvalOptions, Planner, Stop, evaluate};
use crate::error::{OnFile, Result};
use mate_planner::ReplyEncoding;
use std::collections::HashMap;
use std::path::Path;

/// One family's results, one per encoding, the reference first.
pub struct FamilyEncodings {
    pub family: String,
    pub points: Vec<(ReplyEncoding, FamilyResult)>,
}

/// Runs every encoding of `encodings` (each resumable like a plain evaluation) and writes the
/// comparison tables.
pub fn run(
    opts: &EvalOptions,
    encodings: &[ReplyEncoding],
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<FamilyEncodings>> {
    let mut families: Vec<FamilyEncodings> = Vec::new();
    for &encoding in encodings {
        let mut point = opts.clone();
        point.out = opts.out.join("encodings").join(encoding.to_string());
        point.planner.reply_encoding = encoding;
        progress(&format!("reply encoding {encoding}"));
        for r in evaluate(&point, stop, progress)? {
            match families.iter_mut().find(|f| f.family == r.family) {
                Some(f) => f.points.push((encoding, r)),
                None => families.push(FamilyEncodings {
                    family: r.family.clone(),
                    points: vec![(encoding, r)],
                }),
            }
        }
    }
    let dir = opts.out.join("encodings");
    for f in &families {
        write_family(&dir, f)?;
    }
    Ok(families)
}

fn write_family(dir: &Path, f: &FamilyEncodings) -> Result<()> {
    std::fs::create_dir_all(dir).on_file("creating", dir)?;
    let t = table(&f.points);
    for (ext, text) in [("md", t.markdown()), ("csv", t.csv())] {
        let p = dir.join(format!("{}.{ext}", f.family));
        std::fs::write(&p, text).on_file("writing", &p)?;
    }
    Ok(())
}

/// Top-1 of `planner` at the largest n_com by instance (seed, frame, slot).
fn top1_by_instance(records: &[EpisodeRecord], planner: Planner) -> HashMap<(u64, u32, u32), bool> {
    let mut out = HashMap::new();
    for rec in records {
        for inst in &rec.instances {
            let last = inst.per_n_com.len().saturating_sub(1);
            if let Some(o) = inst.outcome(last, planner) {
                out.insert((rec.seed, inst.frame, inst.slot), o.top1);
            }
        }
    }
    out
}

/// Instances where only `a` collides, and where only `b` does, among those both planned.
fn split(a: &HashMap<(u64, u32, u32), bool>, b: &HashMap<(u64, u32, u32), bool>) -> (u64, u64) {
    let (mut only_a, mut only_b) = (0, 0);
    for (k, &x) in a {
        match b.get(k) {
            Some(&y) if x && !y => only_a += 1,
            Some(&y) if y && !x => only_b += 1,
            _ => {}
        }
    }
    (only_a, only_b)
}

/// One row per encoding: its mean payload bytes per reply and, at the largest n_com, `mate`'s
/// and eq. 6's top-1 against the first encoding's on the same instances.
pub fn table(points: &[(ReplyEncoding, FamilyResult)]) -> Table {
    let mut t = Table::new(&[
        "encoding",
        "B/reply",
        "÷ first",
        "max error C / U",
        "mate top-1",
        "Δ %",
        "only this / only first",
        "McNemar p",
        "paper-eq6 top-1",
        "Δ %",
        "only this / only first",
        "McNemar p",
        "mate Δ vs ego-only %",
    ]);
    let Some((_, first)) = points.first() else {
        return t;
    };
    let planners = [Planner::Mate, Planner::PaperEq6];
    let base: Vec<_> = planners
        .iter()
        .map(|&p| top1_by_instance(&first.records, p))
        .collect();
    for (encoding, r) in points {
        let Some(row) = r.rows.last() else { continue };
        let (dc, du) = encoding.max_error();
        let mut cells = vec![
            encoding.to_string(),
            r.payload.reply_bytes.to_string(),
            format!(
                "{:.1}",
                first.payload.reply_bytes as f64 / r.payload.reply_bytes.max(1) as f64
            ),
            format!("{dc:.3} / {du:.3}"),
        ];
        for (&planner, base) in planners.iter().zip(&base) {
            let (only_this, only_first) = split(&top1_by_instance(&r.records, planner), base);
            let reference = first.rows.last().map_or(0.0, |f| f.top1[planner]);
            cells.extend([
                pct(row.top1[planner]),
                change(row.top1[planner], reference),
                format!("{only_this} / {only_first}"),
                p_value(mcnemar_p(only_this, only_first)),
            ]);
        }
        cells.push(change(row.top1[Planner::Mate], row.top1[Planner::EgoOnly]));
        t.push(cells);
    }
    t
}
