//! One target per decoder of untrusted input. A target decodes arbitrary bytes and, where the
//! decoder accepts them, checks a property of what it returned; a violated property panics,
//! which is how a fuzzer learns of it (as a libFuzzer target would). Shapes are the defaults
//! a run uses (an S × S raster, N · W sampled values, N candidates), except the dense reply,
//! whose validation does not depend on the shape and whose default seed (370 kB) would make
//! every input a copy of it.

use mate_scenario::{Override, Scenario};
use mate_sim::GroundTruth;
use mate_wire::compact::{ReplyEncoding, UNKNOWN_ENTROPY};
use mate_wire::defaults::{CANDIDATES, RASTER_SIZE, WAYPOINTS};
use mate_wire::message::{
    Control, DecodeError, DenseReplyMsg, Observation, PlanMsg, Query, ReplyMsg, encode,
};
use serde::Serialize;
use std::fmt::Debug;

/// Raster cells of an observation.
pub const CELLS: usize = RASTER_SIZE * RASTER_SIZE;
/// Sampled values of C (and of U) in a reply.
pub const VALUES: usize = CANDIDATES * WAYPOINTS;
/// Cells of the dense reply's maps: T⁺ = 3 frames of 5 × 5, not a multiple of 4, so the
/// occupancy has padding bits to check.
pub const DENSE_CELLS: usize = 3 * 5 * 5;
/// The file name the text decoders are given (it names the scenario when the text does not).
pub const FILE: &str = "fuzz.yaml";

/// What a decoder made of one input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Accepted, and the property held.
    Decoded,
    /// Refused with an error (the right answer to most fuzzed inputs).
    Rejected,
}

/// The decoders under test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decoder {
    Observation,
    Query,
    Reply,
    DenseReply,
    Plan,
    Control,
    Compact(ReplyEncoding),
    Scenario,
    GroundTruth,
}

impl Decoder {
    /// Every decoder: each wire message, each reply encoding, the scenario and gt.json.
    pub fn all() -> Vec<Decoder> {
        let mut all = vec![
            Decoder::Observation,
            Decoder::Query,
            Decoder::Reply,
            Decoder::DenseReply,
            Decoder::Plan,
            Decoder::Control,
        ];
        all.extend(encodings().into_iter().map(Decoder::Compact));
        all.extend([Decoder::Scenario, Decoder::GroundTruth]);
        all
    }

    /// Its name on the command line and in the table.
    pub fn name(self) -> String {
        match self {
            Decoder::Observation => "observation".into(),
            Decoder::Query => "query".into(),
            Decoder::Reply => "reply".into(),
            Decoder::DenseReply => "dense-reply".into(),
            Decoder::Plan => "plan".into(),
            Decoder::Control => "control".into(),
            Decoder::Compact(e) => format!("compact-{e}"),
            Decoder::Scenario => "scenario".into(),
            Decoder::GroundTruth => "gt-json".into(),
        }
    }

    pub fn by_name(name: &str) -> Option<Decoder> {
        Decoder::all().into_iter().find(|d| d.name() == name)
    }

    /// Text formats get text mutations (numbers, tokens) besides the byte-level ones.
    pub fn is_text(self) -> bool {
        matches!(self, Decoder::Scenario | Decoder::GroundTruth)
    }

    /// Decodes `bytes` and checks the decoded value; panics if a property does not hold.
    pub fn check(self, bytes: &[u8]) -> Verdict {
        match self {
            Decoder::Observation => wire(bytes, |b| Observation::decode(b, CELLS)),
            Decoder::Query => wire(bytes, Query::decode),
            Decoder::Reply => wire(bytes, |b| ReplyMsg::decode(b, VALUES)),
            Decoder::DenseReply => wire(bytes, |b| DenseReplyMsg::decode(b, DENSE_CELLS)),
            Decoder::Plan => wire(bytes, |b| PlanMsg::decode(b, CANDIDATES)),
            Decoder::Control => wire(bytes, Control::decode),
            Decoder::Compact(e) => compact(e, bytes),
            Decoder::Scenario => scenario(bytes),
            Decoder::GroundTruth => ground_truth(bytes),
        }
    }
}

/// Every reply encoding there is: f32, f32+zstd, and 2 to 8 bits with and without zstd (a
/// superset of `ReplyEncoding::MEASURED`).
pub fn encodings() -> Vec<ReplyEncoding> {
    let mut all = vec![ReplyEncoding::F32, ReplyEncoding::F32Zstd];
    for bits in 2..=8 {
        for zstd in [false, true] {
            all.push(ReplyEncoding::Quantised { bits, zstd });
        }
    }
    all
}

/// A postcard message: what decodes re-encodes canonically, no longer than the input (postcard
/// ignores trailing bytes, never needs more than it read), and decodes back to itself.
fn wire<T: PartialEq + Debug + Serialize>(
    bytes: &[u8],
    decode: impl Fn(&[u8]) -> Result<T, DecodeError>,
) -> Verdict {
    let m = match decode(bytes) {
        Ok(m) => m,
        Err(e) => return rejected(&e),
    };
    let again = encode(&m);
    assert!(
        again.len() <= bytes.len(),
        "re-encoded to {} bytes from {}",
        again.len(),
        bytes.len()
    );
    match decode(&again) {
        Ok(back) => assert_eq!(back, m, "re-encoded message decodes to another"),
        Err(e) => panic!("re-encoded message does not decode: {e}"),
    }
    Verdict::Decoded
}

/// A compact reply: values within their ranges, and a fixed point of encode ∘ decode (what an
/// ego decodes is what it would send on; quantised levels map back to themselves).
fn compact(e: ReplyEncoding, bytes: &[u8]) -> Verdict {
    let r = match e.decode(bytes, VALUES) {
        Ok(r) => r,
        Err(err) => return rejected(&err),
    };
    assert_eq!((r.cost.len(), r.entropy.len()), (VALUES, VALUES));
    assert!(r.pose.is_finite(), "non-finite pose {:?}", r.pose);
    let finite = r.cost.iter().chain(&r.entropy).all(|v| v.is_finite());
    assert!(finite, "a non-finite value");
    if let ReplyEncoding::Quantised { .. } = e {
        assert!(
            r.cost.iter().all(|c| (0.0..=1.0).contains(c)),
            "C out of [0, 1]"
        );
        let known = |u: &f32| (0.0..=UNKNOWN_ENTROPY).contains(u);
        assert!(r.entropy.iter().all(known), "U out of [0, ln 3]");
    }
    match e.decode(&e.encode(&r), VALUES) {
        Ok(back) => assert_eq!(back, r, "{e}: decode ∘ encode changes a decoded reply"),
        Err(err) => panic!("{e}: a decoded reply does not decode once re-encoded: {err}"),
    }
    Verdict::Decoded
}

/// A scenario: parsing and validation; what is accepted survives the rebuild every `--set`
/// makes (written to a YAML tree, read back strictly, validated again) as the same world
/// (same digest), and its derived figures do not panic.
fn scenario(bytes: &[u8]) -> Verdict {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Verdict::Rejected;
    };
    let s = match Scenario::from_str(text, FILE) {
        Ok(s) => s,
        Err(e) => return rejected(&e),
    };
    // The identity `--set`: the seed set to itself.
    let same = Override {
        key: "seed".into(),
        value: s.seed.to_string(),
    };
    match s.with_overrides(FILE, &[same]) {
        Ok(back) => assert_eq!(back.digest(), s.digest(), "rebuilt, another world"),
        Err(e) => panic!("an accepted scenario, rebuilt by --set, is refused: {e}"),
    }
    std::hint::black_box((s.buildings(), s.agent_count(), s.eligible_count()));
    Verdict::Decoded
}

/// A gt.json: what is accepted round-trips through `to_json`, and every pose lookup the
/// simulator makes on it (each agent, first and last frame, any time) answers.
fn ground_truth(bytes: &[u8]) -> Verdict {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return Verdict::Rejected;
    };
    let gt = match GroundTruth::from_json(text, "gt.json") {
        Ok(gt) => gt,
        Err(e) => return rejected(&e),
    };
    match GroundTruth::from_json(&gt.to_json(), "gt.json") {
        Ok(back) => assert_eq!(back, gt, "gt.json written back reads as another"),
        Err(e) => panic!("an accepted gt.json, written back, is refused: {e}"),
    }
    let last = gt.frames() - 1;
    for a in 0..gt.agents.len() {
        std::hint::black_box((
            gt.pose_at_frame(a, 0),
            gt.pose_at_frame(a, last),
            gt.pose_at(a, gt.duration() / 2.0),
            gt.pose_at(a, gt.frame_time(last + 1)),
        ));
    }
    std::hint::black_box((gt.communicating(usize::MAX), gt.building_boxes()));
    Verdict::Decoded
}

/// A refusal; its message is rendered too, as every receiver logs it.
fn rejected(e: &dyn std::fmt::Display) -> Verdict {
    std::hint::black_box(e.to_string());
    Verdict::Rejected
}
