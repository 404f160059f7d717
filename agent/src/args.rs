//! Command-line arguments shared by every binary that plans: `agent run`, `coordinator run`
//! (which passes them on to its agents) and `coordinator eval` (for its `mate` planner).

use crate::vehicle::VehicleConfig;
use mate_planner::{FusionRule, SelfExclusion};

/// `--fusion`, `--tolerance`, the cost's `--safe-distance`, `--footprint-offset` and
/// `--theta`, and the footprint self-exclusion's box.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct PlannerArgs {
    /// Fusion rule: waypoint-weighted-mean | entropy-weighted-mean | sum-cost-over-entropy
    /// (paper eq. 6).
    #[arg(long, default_value = "waypoint-weighted-mean")]
    pub fusion: FusionRule,
    /// Rank tolerance: candidates whose fused cost is within this of the best are taken in
    /// dictionary order (keep speed first). Defaults to the rule's (0.2 for the two weighted
    /// means, 0 = plain argsort for eq. 6).
    #[arg(long)]
    pub tolerance: Option<f32>,
    /// Distance from a waypoint to the nearest occupied cell at and beyond which its cost is
    /// 0, metres (the cost rises linearly to 1 at the lethal distance, 1 m). Default 2.
    #[arg(long, value_parser = parse_safe_distance)]
    pub safe_distance: Option<f32>,
    /// The cost is also sampled this far ahead of and behind each waypoint along its heading
    /// (the car's front and rear), and the waypoint costs the largest of the three, metres.
    /// 0 samples the centre only, as the paper does. Default 1.5.
    #[arg(long, value_parser = parse_non_negative)]
    pub footprint_offset: Option<f64>,
    /// θ of eq. 2: a cell is an obstacle when its forecast probability of a vehicle exceeds
    /// this. Default 0.5.
    #[arg(long, value_parser = parse_probability)]
    pub theta: Option<f32>,
    /// Footprint self-exclusion: growth of the cleared box on every side of the querying car,
    /// metres. Default 1.
    #[arg(long, value_parser = parse_non_negative)]
    pub exclusion_margin: Option<f64>,
    /// Footprint self-exclusion: further growth front and back per second of look-ahead, m/s.
    /// Default 4.
    #[arg(long, value_parser = parse_non_negative)]
    pub exclusion_growth: Option<f64>,
}

/// A finite length or growth ≥ 0.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(g) if g.is_finite() && g >= 0.0 => Ok(g),
        Ok(g) => Err(format!("{g}: must be finite and at least 0")),
        Err(e) => Err(e.to_string()),
    }
}

/// A probability strictly between 0 and 1.
fn parse_probability(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(p) if p > 0.0 && p < 1.0 => Ok(p),
        Ok(p) => Err(format!("{p}: must lie strictly between 0 and 1")),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite distance beyond the lethal one, so that the cost ramp exists.
pub fn parse_safe_distance(s: &str) -> Result<f32, String> {
    let lethal = mate_planner::CostParams::default().lethal_distance;
    match s.parse::<f32>() {
        Ok(d) if d.is_finite() && d > lethal => Ok(d),
        Ok(d) => Err(format!(
            "{d} m: must be finite and above the lethal distance, {lethal} m"
        )),
        Err(e) => Err(e.to_string()),
    }
}

impl PlannerArgs {
    /// Sets the rule, the tolerance, the cost's safe distance, footprint offset and θ, and
    /// (when the self-exclusion is the footprint box) its growth in `cfg`; unset flags keep
    /// `cfg`'s values.
    pub fn apply(&self, cfg: &mut VehicleConfig) {
        cfg.rule = self.fusion;
        cfg.tolerance = self
            .tolerance
            .unwrap_or_else(|| self.fusion.default_tolerance());
        if let Some(d) = self.safe_distance {
            cfg.cost.safe_distance = d;
        }
        if let Some(o) = self.footprint_offset {
            cfg.cost.footprint_offset = o as f32;
        }
        if let Some(t) = self.theta {
            cfg.cost.theta = t;
        }
        if let SelfExclusion::Footprint(fx) = &mut cfg.exclusion {
            fx.margin = self.exclusion_margin.unwrap_or(fx.margin);
            fx.along_growth = self.exclusion_growth.unwrap_or(fx.along_growth);
        }
    }

    /// The same choice as `agent run` arguments.
    pub fn to_args(&self) -> Vec<String> {
        let set = [
            flag("--tolerance", self.tolerance),
            flag("--safe-distance", self.safe_distance),
            flag("--footprint-offset", self.footprint_offset),
            flag("--theta", self.theta),
            flag("--exclusion-margin", self.exclusion_margin),
            flag("--exclusion-growth", self.exclusion_growth),
        ];
        let fusion = ["--fusion".to_string(), self.fusion.name().to_string()];
        fusion
            .into_iter()
            .chain(set.into_iter().flatten().flatten())
            .collect()
    }
}

/// `[name, value]` when the flag was given.
fn flag(name: &str, value: Option<impl ToString>) -> Option<[String; 2]> {
    value.map(|v| [name.to_string(), v.to_string()])
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        planner: PlannerArgs,
    }

    #[test]
    fn planner_args_are_validated_and_round_trip_to_agent_args() {
        for bad in ["0.5", "1", "NaN", "inf", "two"] {
            let e = Cli::try_parse_from(["x", "--safe-distance", bad])
                .err()
                .unwrap();
            assert!(e.to_string().contains("--safe-distance"), "{bad}: {e}");
        }
        for bad in ["0", "1", "NaN", "1.5"] {
            let e = Cli::try_parse_from(["x", "--theta", bad]).err().unwrap();
            assert!(e.to_string().contains("--theta"), "{bad}: {e}");
        }
        for bad in ["-0.5", "NaN", "inf"] {
            let arg = format!("--exclusion-margin={bad}");
            let e = Cli::try_parse_from(["x", arg.as_str()]).err().unwrap();
            assert!(e.to_string().contains("--exclusion-margin"), "{bad}: {e}");
        }
        let cli = Cli::try_parse_from([
            "x",
            "--tolerance",
            "0.3",
            "--safe-distance",
            "2.5",
            "--exclusion-margin",
            "1.5",
            "--exclusion-growth",
            "0",
            "--footprint-offset",
            "1.5",
            "--theta",
            "0.4",
        ])
        .unwrap();
        let args = cli.planner.to_args();
        let again = Cli::try_parse_from(std::iter::once("x".to_string()).chain(args)).unwrap();
        assert_eq!(again.planner.safe_distance, Some(2.5));
        assert_eq!(again.planner.tolerance, Some(0.3));
        assert_eq!(again.planner.exclusion_margin, Some(1.5));
        assert_eq!(again.planner.exclusion_growth, Some(0.0));
        assert_eq!(again.planner.footprint_offset, Some(1.5));
        assert_eq!(again.planner.theta, Some(0.4));
        assert_eq!(again.planner.fusion, FusionRule::WaypointWeightedMean);
    }
}
