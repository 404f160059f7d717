//! The one error type of the planning core.

use thiserror::Error;

/// Everything the planning core can refuse. Each message names the input and the fix.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    #[error(
        "forecast has {got} values, expected {expected} = [{frames} frames][3 classes][{size}][{size}] f32 probabilities"
    )]
    ForecastShape {
        got: usize,
        expected: usize,
        frames: usize,
        size: usize,
    },

    #[error("label raster value {value} at index {index} is not a class (0 null, 1 ego, 2 allo)")]
    BadLabel { index: usize, value: u8 },

    #[error("invalid dictionary parameters: {0}")]
    InvalidDictionary(String),

    #[error("invalid cost or grid parameters: {0}")]
    InvalidCost(String),

    #[error("invalid self-exclusion parameters: {0}")]
    InvalidExclusion(String),

    #[error(
        "no dictionary with id {0:016x} in this set: sender and receiver use different dictionary parameters"
    )]
    UnknownDictionary(u64),

    #[error(
        "reply has {got} cost and {got_entropy} entropy values, expected {expected} = {candidates} candidates × {waypoints} waypoints each"
    )]
    ReplyShape {
        got: usize,
        got_entropy: usize,
        expected: usize,
        candidates: usize,
        waypoints: usize,
    },

    #[error("reply value {index} is not finite (cost {cost}, entropy {entropy})")]
    ReplyNotFinite {
        index: usize,
        cost: f32,
        entropy: f32,
    },

    #[error("replies to fuse disagree in shape: {0}")]
    FusionShape(String),

    #[error("nothing to fuse: pass at least the ego's own reply")]
    NoContributions,

    #[error(
        "unknown fusion rule {0:?}; expected \"waypoint-weighted-mean\", \"entropy-weighted-mean\" or \"sum-cost-over-entropy\""
    )]
    UnknownFusionRule(String),

    #[error("unknown self-exclusion {0:?}; expected \"off\" or \"footprint\"")]
    UnknownSelfExclusion(String),
}
