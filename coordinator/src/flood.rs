//! `coordinator bench-flood`: what a peer that floods its neighbours with queries costs the
//! others. One distributed run without a flooder, then for each factor F one where the agent of
//! slot 0 sends each of its queries F times, with the agents' per-ego query limit
//! (`mate_agent::node`) and without it. The table is about the other agents only: their
//! exchanges that ran to the query deadline, their round latency, the queries they answered
//! and dropped, and their CPU; and the frames the sim-server waited past its deadline for.

use crate::summary::{PerAgent, quantile_ms};
use mate_agent::node::NodeReport;
use mate_sim::serve::ServeReport;

/// One run of the bench: how much slot 0 floods, and whether the others limit it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FloodCase {
    /// Copies of each query slot 0 sends; 1 is no flood.
    pub factor: u32,
    pub query_limit: bool,
}

impl FloodCase {
    /// No flood, then each factor with the limit and without.
    pub fn all(factors: &[u32]) -> Vec<Self> {
        let honest = Self {
            factor: 1,
            query_limit: true,
        };
        let flooded = factors.iter().flat_map(|&factor| {
            [true, false].map(|query_limit| Self {
                factor,
                query_limit,
            })
        });
        std::iter::once(honest).chain(flooded).collect()
    }

    /// The run's directory name.
    pub fn name(&self) -> String {
        match (self.factor, self.query_limit) {
            (1, _) => "no-flood".into(),
            (f, true) => format!("flood{f}"),
            (f, false) => format!("flood{f}-no-limit"),
        }
    }

    /// The flags of `coordinator run` that make this case.
    pub fn run_flags(&self) -> (u32, u32, bool) {
        let flooders = u32::from(self.factor > 1);
        (flooders, self.factor, !self.query_limit)
    }
}

/// What the agents other than the flooder saw in one run.
#[derive(Clone, Debug)]
pub struct FloodRow {
    pub case: FloodCase,
    /// Their planned frames, and of those the exchanges that ran to the query deadline.
    pub exchanges: usize,
    pub timed_out: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    /// Queries they answered or declined, and dropped by the limit, per agent and frame.
    pub decided: f64,
    pub rate_limited: f64,
    pub cpu_ms: f64,
    /// Frames of the run the sim-server closed at its deadline, and instances it lost.
    pub missed_deadlines: u64,
    pub lost_instances: u64,
    /// Query copies the flooder sent.
    pub flood_sent: u64,
}

impl FloodRow {
    /// The row of `case` from its sim-server report and its agents' reports; slot 0 is the
    /// flooder whenever the case floods, and is left out either way so that rows compare alike.
    pub fn of(case: FloodCase, serve: &ServeReport, agents: &[NodeReport]) -> Self {
        let others: Vec<NodeReport> = agents.iter().filter(|a| a.id != 0).cloned().collect();
        let latencies: Vec<u64> = others
            .iter()
            .flat_map(|a| a.latencies_us.iter().copied())
            .collect();
        let frames: u64 = others.iter().map(|a| a.counters.observations).sum();
        let per_frame = |x: u64| x as f64 / frames.max(1) as f64;
        Self {
            case,
            exchanges: latencies.len(),
            timed_out: others.iter().map(|a| a.queries_timed_out).sum(),
            p50_ms: quantile_ms(&latencies, 0.5),
            p99_ms: quantile_ms(&latencies, 0.99),
            decided: PerAgent::of(&others).queries,
            rate_limited: per_frame(others.iter().map(|a| a.rate_limited).sum()),
            cpu_ms: PerAgent::of(&others).cpu_ms,
            missed_deadlines: serve.missed_deadlines,
            lost_instances: serve.lost_instances,
            flood_sent: agents.iter().map(|a| a.flood_sent).sum(),
        }
    }
}

pub fn table(rows: &[FloodRow]) -> String {
    let mut t = mate_wire::table::Table::new(&[
        "flooder (slot 0)",
        "query limit",
        "others' exchanges",
        "timed out",
        "round p50 / p99 ms",
        "queries decided / agent / frame",
        "dropped by the limit / agent / frame",
        "CPU ms / agent-frame",
        "frames past the deadline",
        "lost instances",
        "copies sent",
    ]);
    for r in rows {
        let flood = match r.case.factor {
            1 => "none".to_string(),
            f => format!("{f}× queries"),
        };
        let limit = if r.case.query_limit { "on" } else { "off" };
        t.push(vec![
            flood,
            limit.to_string(),
            r.exchanges.to_string(),
            r.timed_out.to_string(),
            format!("{:.1} / {:.1}", r.p50_ms, r.p99_ms),
            format!("{:.2}", r.decided),
            format!("{:.2}", r.rate_limited),
            format!("{:.1}", r.cpu_ms),
            r.missed_deadlines.to_string(),
            r.lost_instances.to_string(),
            r.flood_sent.to_string(),
        ]);
    }
    t.markdown()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cases_are_a_baseline_then_each_factor_with_and_without_the_limit() {
        let cases = FloodCase::all(&[10, 100]);
        let names: Vec<String> = cases.iter().map(FloodCase::name).collect();
        assert_eq!(
            names,
            [
                "no-flood",
                "flood10",
                "flood10-no-limit",
                "flood100",
                "flood100-no-limit"
            ]
        );
        assert_eq!(cases[0].run_flags(), (0, 1, false));
        assert_eq!(cases[2].run_flags(), (1, 10, true));
    }
}
