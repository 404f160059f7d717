//! What a planning vehicle is configured with, in one plain struct that every binary's
//! `mate_cli::PlannerArgs` converts into and the libraries take.

use crate::costmap::CostParams;
use crate::error::Error;
use crate::exclusion::SelfExclusion;
use crate::fusion::FusionRule;
use mate_wire::compact::ReplyEncoding;

/// The cost, the self-exclusion, the fusion rule and its rank tolerance. `Default` is the
/// shipped planner, the one every published figure was measured with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerConfig {
    pub cost: CostParams,
    pub exclusion: SelfExclusion,
    pub rule: FusionRule,
    /// Rank tolerance ([`crate::fusion::rank_within`]), in units of the rule's F.
    pub tolerance: f32,
    /// Whether the fusion treats the known pose uncertainty as entropy of the peers' samples
    /// ([`crate::pose`]); without pose noise either way is the same.
    pub pose_uncertainty: bool,
    /// How peers' replies travel ([`mate_wire::compact`]): the ego fuses them as decoded.
    pub reply_encoding: ReplyEncoding,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self::with_rule(FusionRule::WaypointWeightedMean)
    }
}

impl PlannerConfig {
    /// The defaults with `rule` and that rule's own tolerance.
    pub fn with_rule(rule: FusionRule) -> Self {
        Self {
            cost: CostParams::default(),
            exclusion: SelfExclusion::default(),
            rule,
            tolerance: rule.default_tolerance(),
            pose_uncertainty: true,
            reply_encoding: ReplyEncoding::default(),
        }
    }

    pub fn validate(&self) -> Result<(), Error> {
        self.cost.validate()?;
        self.exclusion.validate()
    }
}
