//! `coordinator bench-scale`: the same family at several fleet sizes, at constant vehicle
//! density, one distributed run each, and what one agent received, sent and spent per frame.
//!
//! A fleet of N keeps every group's share: group g's `count` becomes count_g · N / total, so a
//! family whose groups fill a grid of junctions row by row (`scenarios/city.yaml`) keeps its
//! first N / (cars per junction) junctions, and its density; every vehicle communicates
//! (`communication.n_com=[N]`).

use crate::summary::ConfigSummary;
use anyhow::{Result, bail};
use mate_scenario::{Override, Scenario};

/// The `--set`s that make `sc` a fleet of `n` communicating vehicles.
pub fn fleet_sets(sc: &Scenario, n: usize) -> Result<Vec<Override>> {
    let total: usize = sc.groups.iter().map(|g| g.count).sum();
    let mut sets = Vec::new();
    for (i, g) in sc.groups.iter().enumerate() {
        if !(g.count * n).is_multiple_of(total) || g.count * n < total {
            bail!(
                "{n} vehicles: group {} ({} of {total}) does not scale to a whole, non-zero \
                 count; pick N so that every group's share is one",
                g.name,
                g.count
            );
        }
        sets.push(Override {
            key: format!("groups.{i}.count"),
            value: (g.count * n / total).to_string(),
        });
    }
    sets.push(Override {
        key: "communication.n_com".into(),
        value: format!("[{n}]"),
    });
    Ok(sets)
}

/// One row per fleet size: the exchange round, what one agent received and sent per frame,
/// its CPU per frame and its memory.
pub fn table(rows: &[ConfigSummary]) -> String {
    let mut t = mate_wire::table::Table::new(&[
        "agents",
        "instances",
        "lost",
        "round p50 / p99 ms",
        "queries / agent / frame",
        "replies / agent / frame",
        "wire kB / agent / frame",
        "CPU ms / agent-frame",
        "stage wall ms / agent-frame: forecast, maps, answer, fuse",
        "peak RSS MB / agent (max)",
    ]);
    for c in rows {
        let a = &c.per_agent;
        t.push(vec![
            a.agents.to_string(),
            c.instances.to_string(),
            c.lost_instances.to_string(),
            format!("{:.1} / {:.1}", c.latency_p50_ms, c.latency_p99_ms),
            format!("{:.1}", a.queries),
            format!("{:.1}", a.replies),
            format!("{:.1}", a.wire_bytes / 1e3),
            format!("{:.1}", a.cpu_ms),
            format!(
                "{:.1}, {:.1}, {:.2}, {:.2}",
                a.forecast_ms, a.maps_ms, a.answer_ms, a.fuse_ms
            ),
            format!("{:.0} ({:.0})", a.peak_rss_mb, a.max_peak_rss_mb),
        ]);
    }
    t.markdown()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fleet_keeps_every_groups_share() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/city.yaml");
        let sc = mate_scenario::Scenario::load(std::path::Path::new(path)).unwrap();
        let sets = fleet_sets(&sc, 25).unwrap();
        let smaller = sc.with_overrides("city.yaml", &sets).unwrap();
        assert!(smaller.groups.iter().all(|g| g.count == 5));
        assert_eq!(smaller.communication.n_com, vec![25]);
        assert!(fleet_sets(&sc, 12).is_err());
        assert!(fleet_sets(&sc, 0).is_err());
    }
}
