//! The table of a run: one row per decoder, as aligned text for the terminal and as Markdown
//! for `--out`.

use crate::campaign::{FindingKind, Report};
use mate_wire::table::Table;

const COLUMNS: usize = 10;

const HEADER: [&str; COLUMNS] = [
    "target",
    "inputs",
    "decoded",
    "rejected",
    "crashes",
    "over bound",
    "peak alloc (B)",
    "at input of (B)",
    "max % of bound",
    "time (s)",
];

fn row(r: &Report) -> [String; COLUMNS] {
    [
        r.target.clone(),
        r.inputs.to_string(),
        r.decoded.to_string(),
        r.rejected.to_string(),
        r.crashes().to_string(),
        r.over_bound().to_string(),
        r.peak_alloc.to_string(),
        r.peak_len.to_string(),
        format!("{:.1}", r.peak_share),
        format!("{:.1}", r.elapsed.as_secs_f64()),
    ]
}

/// Aligned columns, numbers right-aligned.
pub fn text(reports: &[Report]) -> String {
    let rows: Vec<[String; COLUMNS]> = reports.iter().map(row).collect();
    let width = |c: usize| {
        rows.iter()
            .map(|r| r[c].len())
            .chain([HEADER[c].len()])
            .max()
            .unwrap_or(0)
    };
    let widths: Vec<usize> = (0..HEADER.len()).map(width).collect();
    let line = |cells: &[String]| {
        let mut out = format!("{:<w$}", cells[0], w = widths[0]);
        for (c, cell) in cells.iter().enumerate().skip(1) {
            out.push_str(&format!("  {cell:>w$}", w = widths[c]));
        }
        out.push('\n');
        out
    };
    let header: Vec<String> = HEADER.iter().map(|h| h.to_string()).collect();
    let mut out = line(&header);
    for r in &rows {
        out.push_str(&line(r));
    }
    out
}

/// A Markdown table, with every finding (kind, message, saved input) listed under it.
pub fn markdown(reports: &[Report]) -> String {
    let mut table = Table::new(&HEADER).right_aligned_from(1);
    for r in reports {
        table.push(row(r).to_vec());
    }
    let mut out = table.markdown();
    let findings: Vec<String> = reports
        .iter()
        .flat_map(|r| {
            r.findings.iter().map(move |f| {
                let kind = match f.kind {
                    FindingKind::Panic => "panic",
                    FindingKind::Allocation => "allocation over bound",
                };
                let saved = match &f.saved {
                    Ok(p) => format!("`{}`", p.display()),
                    Err(e) => e.clone(),
                };
                format!(
                    "- `{}`: {kind}: {} ({saved})",
                    r.target,
                    f.message.replace('\n', " ")
                )
            })
        })
        .collect();
    if !findings.is_empty() {
        out.push_str("\nFindings:\n\n");
        out.push_str(&findings.join("\n"));
        out.push('\n');
    }
    out
}
