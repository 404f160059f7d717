//! What crosses the wire, encoded with postcard. Every decoder validates what it can (shape,
//! finiteness) and returns [`DecodeError`] instead of panicking: a malformed payload is counted
//! and dropped by its receiver.

use crate::pose::Pose2;
use serde::{Deserialize, Serialize};

/// Planning instances are identified by (episode, frame).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct FrameId {
    pub episode: u32,
    pub frame: u32,
}

/// A world pose as it travels: x, y in metres, θ in radians.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WirePose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl From<Pose2> for WirePose {
    fn from(p: Pose2) -> Self {
        Self {
            x: p.x,
            y: p.y,
            theta: p.theta,
        }
    }
}

impl WirePose {
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.x, self.y, self.theta)
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// sim-server → agent: one perception frame of the vehicle in this agent's slot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub at: FrameId,
    /// The episode's seed: with the frame and the two slots it keys every draw of the link
    /// conditions (`mate_scenario::LinkConditions::fate`), so every run draws the same.
    pub seed: u64,
    /// The digest of the scenario the sim-server runs, `--set`s included
    /// (`mate_scenario::Scenario::digest`): an agent whose own differs refuses to run, since
    /// it would draw other conditions. 0 where no sim-server sends it (in-process paths).
    pub scenario: u64,
    /// The vehicle in this slot this episode (for logs; the agent only needs its own geometry).
    pub vehicle: u32,
    /// The vehicle's footprint, metres (for its own History channel).
    pub length: f32,
    pub width: f32,
    pub pose: WirePose,
    /// Lidar-hit raster, S × S, 0 or 1, row-major (`BevGrid` layout).
    pub hits: Vec<u8>,
    /// Forecast and answer peers this frame (the frame is inside some ego's planning window).
    pub forecast: bool,
    /// This vehicle is a planning instance this frame: query, fuse, send a plan.
    pub plan: bool,
    /// In a closed-loop run, where this vehicle is driving to (it then prefers candidates
    /// that follow it, `mate_planner::route`); None in an open-loop run.
    pub route: Option<Route>,
    /// In a closed-loop run, the vehicle's own speed as its odometry measures it, m/s: the
    /// plan it chooses is driven from this speed. None: the agent takes the distance between
    /// its last two poses over the frame, as the open-loop figures always have.
    pub speed: Option<f32>,
    /// When the sim-server sent this frame, µs since the Unix epoch ([`now_us`]).
    pub sent_us: u64,
    /// On the clock (`sim-server serve --clock`): the wall-clock time, µs since the Unix
    /// epoch, at which the ego stops waiting for replies and fuses what it has. None in
    /// lockstep, where the query deadline alone ends the wait.
    pub reply_deadline_us: Option<u64>,
}

/// The wall clock, µs since the Unix epoch: the time base of every stamp on the wire. On the
/// clock, the processes of a run must share it (one host, or hosts synchronised as vehicles
/// are by GNSS or PTP); in lockstep the stamps only split the frame's time into stages.
pub fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// When an ego's planning instance passed each stage, µs since the Unix epoch ([`now_us`]),
/// stamped by the agent; the sim-server adds when the frame was sent and the plan came back.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stamps {
    /// The observation arrived.
    pub observed_us: u64,
    /// The forecast and maps were done and the query went out.
    pub queried_us: u64,
    /// Each reply that arrived while the ego waited, µs after `queried_us`, in arrival order.
    pub replies_us: Vec<u32>,
    /// The wait ended (every peer answered, the query deadline or the reply deadline) and
    /// fusion began.
    pub fusing_us: u64,
    /// The plan was sent.
    pub sent_us: u64,
}

/// Replies one stamp list may hold: one per agent of the largest fleet measured, with room
/// to spare (`PlanMsg::decode` refuses more).
pub const MAX_STAMPED_REPLIES: usize = 4096;

/// A closed-loop driver's route: the straight segment from `start` to `goal` (world metres)
/// that its ground truth drives, and the speed it cruises at there, m/s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Route {
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub speed: f64,
}

impl Route {
    pub fn is_finite(&self) -> bool {
        self.start
            .iter()
            .chain(&self.goal)
            .chain([&self.speed])
            .all(|v| v.is_finite())
    }
}

/// ego → peers, on `mate/<run>/agent/*/eval`: only who, when, where and which dictionary.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Query {
    pub ego: u32,
    pub at: FrameId,
    pub pose: WirePose,
    pub dictionary: u64,
}

/// peer → ego: C and U sampled at every waypoint (candidate-major, N·W each), and where the
/// peer was, so the ego can check the radio range itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplyMsg {
    pub peer: u32,
    pub at: FrameId,
    pub pose: WirePose,
    pub cost: Vec<f32>,
    pub entropy: Vec<f32>,
}

/// peer → ego, the dense baseline of `coordinator bench-exchange --dense` (not used by runs):
/// instead of sampling, the peer ships its whole maps of the frame and the ego samples them
/// itself. C^{1:T⁺} and U^{1:T⁺} are [T⁺][S][S] row-major f32; `occupied` is B^{1:T⁺} in the
/// same order, two bits per cell (another vehicle, the peer itself), four cells per byte, least
/// significant bits first ([`DenseReplyMsg::pack_cells`]), which the ego needs to redo the
/// peer's self-exclusion. Postcard lays f32 out as 4 bytes and u8 as 1, so the payload is
/// 8·T⁺·S² + T⁺·S²/4 bytes plus a header of about 40.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DenseReplyMsg {
    pub peer: u32,
    pub at: FrameId,
    pub pose: WirePose,
    pub cost: Vec<f32>,
    pub entropy: Vec<f32>,
    pub occupied: Vec<u8>,
}

/// agent → sim-server: the ranking of one planning instance and what it took.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanMsg {
    pub agent: u32,
    pub at: FrameId,
    pub dictionary: u64,
    /// All N candidate indices, best first.
    pub ranking: Vec<u16>,
    /// Peer replies fused (the ego's own map not counted).
    pub replies: u32,
    /// Exchange payload of this instance: the query plus every fused reply, bytes.
    pub payload_bytes: u64,
    /// Of which the fused replies.
    pub reply_bytes: u64,
    /// Query sent → ranking ready, microseconds.
    pub latency_us: u64,
    /// The query ended by its deadline rather than by every peer finishing.
    pub timed_out: bool,
    pub stamps: Stamps,
}

/// sim-server → agents on `mate/<run>/control`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Control {
    /// The run is over: report and exit.
    Done,
}

#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("undecodable {what} ({len} bytes): {source}")]
    Postcard {
        what: &'static str,
        len: usize,
        source: postcard::Error,
    },
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
}

pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    // Serialising these plain structs into a Vec cannot fail.
    postcard::to_allocvec(msg).unwrap_or_default()
}

pub(crate) fn decode<'a, T: Deserialize<'a>>(
    what: &'static str,
    bytes: &'a [u8],
) -> Result<T, DecodeError> {
    postcard::from_bytes(bytes).map_err(|source| DecodeError::Postcard {
        what,
        len: bytes.len(),
        source,
    })
}

pub(crate) fn invalid(what: &'static str, reason: impl Into<String>) -> DecodeError {
    DecodeError::Invalid {
        what,
        reason: reason.into(),
    }
}

impl Observation {
    pub fn decode(bytes: &[u8], cells: usize) -> Result<Self, DecodeError> {
        let o: Self = decode("observation", bytes)?;
        if o.hits.len() != cells {
            return Err(invalid(
                "observation",
                format!("raster has {} cells, expected {cells}", o.hits.len()),
            ));
        }
        if !(o.pose.is_finite() && o.length.is_finite() && o.width.is_finite()) {
            return Err(invalid("observation", "pose or footprint is not finite"));
        }
        if o.hits.iter().any(|&h| h > 1) {
            return Err(invalid("observation", "a raster cell is neither 0 nor 1"));
        }
        if o.route.is_some_and(|r| !r.is_finite()) {
            return Err(invalid("observation", "route is not finite"));
        }
        if o.speed.is_some_and(|v| !(v.is_finite() && v >= 0.0)) {
            return Err(invalid(
                "observation",
                "speed is not finite and non-negative",
            ));
        }
        Ok(o)
    }
}

impl Query {
    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        let q: Self = decode("query", bytes)?;
        if !q.pose.is_finite() {
            return Err(invalid("query", "pose is not finite"));
        }
        Ok(q)
    }
}

impl ReplyMsg {
    /// Decodes and checks that cost and entropy hold `values` finite numbers each.
    pub fn decode(bytes: &[u8], values: usize) -> Result<Self, DecodeError> {
        let r: Self = decode("reply", bytes)?;
        if r.cost.len() != values || r.entropy.len() != values {
            return Err(invalid(
                "reply",
                format!(
                    "{} cost and {} entropy values, expected {values} each",
                    r.cost.len(),
                    r.entropy.len()
                ),
            ));
        }
        if !r.pose.is_finite() || r.cost.iter().chain(&r.entropy).any(|v| !v.is_finite()) {
            return Err(invalid("reply", "a value is not finite"));
        }
        Ok(r)
    }
}

/// Cells of B per byte of [`DenseReplyMsg::occupied`].
const CELLS_PER_BYTE: usize = 4;

impl DenseReplyMsg {
    /// Decodes and checks that cost and entropy hold `cells` (T⁺·S·S) finite numbers each and
    /// `occupied` exactly ⌈cells / 4⌉ bytes, its padding bits 0.
    pub fn decode(bytes: &[u8], cells: usize) -> Result<Self, DecodeError> {
        let r: Self = decode("dense reply", bytes)?;
        if r.cost.len() != cells || r.entropy.len() != cells {
            return Err(invalid(
                "dense reply",
                format!(
                    "{} cost and {} entropy values, expected {cells} each",
                    r.cost.len(),
                    r.entropy.len()
                ),
            ));
        }
        if r.occupied.len() != cells.div_ceil(CELLS_PER_BYTE) {
            return Err(invalid(
                "dense reply",
                format!(
                    "{} occupancy bytes, expected {} for {cells} cells",
                    r.occupied.len(),
                    cells.div_ceil(CELLS_PER_BYTE)
                ),
            ));
        }
        let tail = cells % CELLS_PER_BYTE;
        if tail != 0 && r.occupied.last().is_some_and(|&b| b >> (2 * tail) != 0) {
            return Err(invalid("dense reply", "occupancy padding bits are set"));
        }
        if !r.pose.is_finite() || r.cost.iter().chain(&r.entropy).any(|v| !v.is_finite()) {
            return Err(invalid("dense reply", "a value is not finite"));
        }
        Ok(r)
    }

    /// The low two bits of every cell, four cells per byte, least significant first: the
    /// `occupied` layout.
    pub fn pack_cells(cells: &[u8]) -> Vec<u8> {
        cells
            .chunks(CELLS_PER_BYTE)
            .map(|c| {
                c.iter()
                    .enumerate()
                    .fold(0u8, |b, (i, &v)| b | ((v & 3) << (2 * i)))
            })
            .collect()
    }

    /// `occupied` back as one byte (0..=3) per cell, `cells` of them.
    pub fn occupied_cells(&self, cells: usize) -> Vec<u8> {
        (0..cells)
            .map(|i| {
                let byte = self.occupied.get(i / CELLS_PER_BYTE).copied().unwrap_or(0);
                (byte >> (2 * (i % CELLS_PER_BYTE))) & 3
            })
            .collect()
    }
}

impl PlanMsg {
    /// Decodes and checks that the ranking is a permutation of `candidates` indices.
    pub fn decode(bytes: &[u8], candidates: usize) -> Result<Self, DecodeError> {
        let p: Self = decode("plan", bytes)?;
        let mut seen = vec![false; candidates];
        if p.ranking.len() != candidates {
            return Err(invalid(
                "plan",
                format!("ranking of {}, expected {candidates}", p.ranking.len()),
            ));
        }
        for &i in &p.ranking {
            match seen.get_mut(i as usize) {
                Some(s) if !*s => *s = true,
                _ => return Err(invalid("plan", "ranking is not a permutation")),
            }
        }
        if p.stamps.replies_us.len() > MAX_STAMPED_REPLIES {
            return Err(invalid(
                "plan",
                format!(
                    "{} reply stamps, at most {MAX_STAMPED_REPLIES}",
                    p.stamps.replies_us.len()
                ),
            ));
        }
        Ok(p)
    }
}

impl Control {
    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        decode("control", bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(n: usize) -> ReplyMsg {
        ReplyMsg {
            peer: 3,
            at: FrameId {
                episode: 1,
                frame: 9,
            },
            pose: Pose2::new(1.0, 2.0, 0.5).into(),
            cost: vec![0.25; n],
            entropy: vec![0.5; n],
        }
    }

    #[test]
    fn a_full_reply_is_under_ten_kilobytes() {
        let bytes = encode(&reply(1200));
        assert!(bytes.len() > 9600 && bytes.len() < 9700, "{}", bytes.len());
        assert_eq!(ReplyMsg::decode(&bytes, 1200).unwrap(), reply(1200));
    }

    fn cell_values(cells: usize) -> Vec<u8> {
        (0..cells)
            .map(|i| (i % 7 == 0) as u8 | (((i % 5 == 1) as u8) << 1))
            .collect()
    }

    fn dense(cells: usize) -> DenseReplyMsg {
        DenseReplyMsg {
            peer: 4,
            at: FrameId {
                episode: 2,
                frame: 11,
            },
            pose: Pose2::new(-3.0, 7.5, -1.25).into(),
            cost: (0..cells).map(|i| (i % 97) as f32 / 96.0).collect(),
            entropy: (0..cells).map(|i| (i % 13) as f32 / 12.0).collect(),
            occupied: DenseReplyMsg::pack_cells(&cell_values(cells)),
        }
    }

    #[test]
    fn a_dense_reply_round_trips_and_is_validated() {
        // The bench's size: T⁺ = 5 frames of 96 × 96.
        let cells = 5 * 96 * 96;
        let d = dense(cells);
        let bytes = encode(&d);
        assert!(
            bytes.len() > 8 * cells + cells / 4 && bytes.len() < 8 * cells + cells / 4 + 64,
            "{}",
            bytes.len()
        );
        assert_eq!(DenseReplyMsg::decode(&bytes, cells).unwrap(), d);
        assert_eq!(d.occupied_cells(cells), cell_values(cells));
        // A cell count that is not a multiple of 4: the padding must stay 0.
        let odd = dense(21);
        assert_eq!(odd.occupied.len(), 6);
        assert_eq!(DenseReplyMsg::decode(&encode(&odd), 21).unwrap(), odd);
        let mut padded = odd.clone();
        padded.occupied[5] |= 0x80;
        assert!(DenseReplyMsg::decode(&encode(&padded), 21).is_err());
        // Wrong shapes, NaN, infinity, a non-finite pose and garbage are errors.
        assert!(DenseReplyMsg::decode(&bytes, cells - 1).is_err());
        let mut short = d.clone();
        short.entropy.pop();
        assert!(DenseReplyMsg::decode(&encode(&short), cells).is_err());
        let mut few_bits = d.clone();
        few_bits.occupied.pop();
        assert!(DenseReplyMsg::decode(&encode(&few_bits), cells).is_err());
        let mut nan = d.clone();
        nan.cost[123] = f32::NAN;
        assert!(DenseReplyMsg::decode(&encode(&nan), cells).is_err());
        let mut inf = d.clone();
        inf.entropy[cells - 1] = f32::INFINITY;
        assert!(DenseReplyMsg::decode(&encode(&inf), cells).is_err());
        let mut pose = d.clone();
        pose.pose.theta = f64::NAN;
        assert!(DenseReplyMsg::decode(&encode(&pose), cells).is_err());
        assert!(DenseReplyMsg::decode(b"garbage bytes", cells).is_err());
        // A sampled reply is not a dense one.
        assert!(DenseReplyMsg::decode(&encode(&reply(1200)), 1200).is_err());
    }

    #[test]
    fn malformed_payloads_are_errors() {
        assert!(ReplyMsg::decode(&encode(&reply(1199)), 1200).is_err());
        let mut nan = reply(1200);
        nan.entropy[7] = f32::NAN;
        assert!(ReplyMsg::decode(&encode(&nan), 1200).is_err());
        assert!(ReplyMsg::decode(b"garbage bytes", 1200).is_err());
        assert!(Query::decode(&[0xff; 3]).is_err());
        assert!(Control::decode(&[]).is_err());
        let plan = PlanMsg {
            agent: 0,
            at: FrameId {
                episode: 0,
                frame: 4,
            },
            dictionary: 1,
            ranking: vec![1, 0, 1],
            replies: 0,
            payload_bytes: 0,
            reply_bytes: 0,
            latency_us: 0,
            timed_out: false,
            stamps: Stamps::default(),
        };
        assert!(PlanMsg::decode(&encode(&plan), 3).is_err());
        let ok = PlanMsg {
            ranking: vec![2, 0, 1],
            ..plan
        };
        assert_eq!(PlanMsg::decode(&encode(&ok), 3).unwrap(), ok);
        let flooded = PlanMsg {
            stamps: Stamps {
                replies_us: vec![0; MAX_STAMPED_REPLIES + 1],
                ..Stamps::default()
            },
            ..ok
        };
        assert!(PlanMsg::decode(&encode(&flooded), 3).is_err());
    }
}
