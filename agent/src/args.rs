//! Command-line arguments shared by every binary that plans: `agent run`, `coordinator run`
//! (which passes them on to its agents) and `coordinator eval` (for its `mate` planner).

use crate::vehicle::VehicleConfig;
use mate_planner::FusionRule;

/// `--fusion`, `--tolerance` and `--safe-distance`.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct PlannerArgs {
    /// Fusion rule: waypoint-weighted-mean | entropy-weighted-mean | sum-cost-over-entropy
    /// (paper eq. 6).
    #[arg(long, default_value = "waypoint-weighted-mean")]
    pub fusion: FusionRule,
    /// Rank tolerance: candidates whose fused cost is within this of the best are taken in
    /// dictionary order (keep speed first). Defaults to the rule's (0.6 for
    /// waypoint-weighted-mean, 0.2 for entropy-weighted-mean, 0 for eq. 6).
    #[arg(long)]
    pub tolerance: Option<f32>,
    /// Distance from a waypoint to the nearest occupied cell at and beyond which its cost is
    /// 0, metres (the cost rises linearly to 1 at the lethal distance, 1 m). Default 2.
    #[arg(long)]
    pub safe_distance: Option<f32>,
}

impl PlannerArgs {
    /// Sets the rule, the tolerance and the cost's safe distance of `cfg`.
    pub fn apply(&self, cfg: &mut VehicleConfig) {
        cfg.rule = self.fusion;
        cfg.tolerance = self
            .tolerance
            .unwrap_or_else(|| self.fusion.default_tolerance());
        if let Some(d) = self.safe_distance {
            cfg.cost.safe_distance = d;
        }
    }

    /// The same choice as `agent run` arguments.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = vec!["--fusion".to_string(), self.fusion.name().to_string()];
        if let Some(t) = self.tolerance {
            args.extend(["--tolerance".to_string(), t.to_string()]);
        }
        if let Some(d) = self.safe_distance {
            args.extend(["--safe-distance".to_string(), d.to_string()]);
        }
        args
    }
}
