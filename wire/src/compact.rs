//! How a reply's sampled C and U travel ([`ReplyEncoding`]): as today's f32 ([`ReplyMsg`]), or
//! quantised to a few bits per value and optionally zstd-compressed ([`CompactReplyMsg`]).
//! Every process of a run uses the same encoding (`--reply-encoding`); the figures behind the
//! default are in RESULTS.md, "Compact replies".
//!
//! Quantisation with `b` bits, L = 2^b levels:
//! - C ∈ [0, 1] (values outside are clamped) to level round(C·(L−1)): 0 and 1, the free and
//!   the lethal cost, are exact; the error is at most 1 / (2(L−1)).
//! - U ∈ [0, ln 3]: the top level is reserved for U = ln 3, the unknown waypoint outside the
//!   peer's raster, which the fusion treats apart; a known U goes to round(U/ln 3·(L−1)),
//!   kept below the top, so known stays known. The error is at most ln 3 / (L−1).
//!
//! The levels are bit-packed, least significant bits first, C of every value then U of every
//! value, both waypoint-major (waypoint 0 of every candidate, then waypoint 1...): neighbouring
//! candidates of the dictionary are alike at the same waypoint, which is what the compressor
//! finds. Decoding checks the header, the body's exact unpacked length (decompression is
//! bounded by it: no allocation a sender can inflate) and that its padding bits are 0.

use crate::message::{DecodeError, FrameId, ReplyMsg, WirePose, decode, encode, invalid};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// ln 3: the entropy of three equally likely classes, that of an unknown waypoint.
pub const UNKNOWN_ENTROPY: f32 = 1.098_612_3;

/// zstd level of the compressed encodings: zstd's default, fast enough to leave the reply's
/// time to the sampling (`cargo bench -p mate-wire`).
const ZSTD_LEVEL: i32 = 3;

/// Serialised by its name (`q8+zstd`), as `--reply-encoding` takes it. The default is q6+zstd,
/// the smallest encoding that keeps both the default fusion and the paper's eq. 6 within
/// chance of f32 on every suite (RESULTS.md, "Compact replies").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum ReplyEncoding {
    /// 4 bytes per value, as postcard lays out f32: the reference.
    F32,
    /// The f32 values themselves, zstd-compressed: lossless.
    F32Zstd,
    /// `bits` per value (2..=8), bit-packed, zstd-compressed when `zstd`.
    Quantised { bits: u8, zstd: bool },
}

/// peer → ego in a quantised encoding: [`ReplyMsg`] with C and U as levels in `body`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompactReplyMsg {
    pub peer: u32,
    pub at: FrameId,
    pub pose: WirePose,
    /// Bits per level and whether `body` is zstd-compressed: must be the run's encoding.
    pub bits: u8,
    pub zstd: bool,
    pub body: Vec<u8>,
}

impl Default for ReplyEncoding {
    fn default() -> Self {
        Self::Quantised {
            bits: 6,
            zstd: true,
        }
    }
}

impl ReplyEncoding {
    /// Every encoding `coordinator eval --reply-encoding` measures, reference first.
    pub const MEASURED: [ReplyEncoding; 8] = [
        ReplyEncoding::F32,
        ReplyEncoding::F32Zstd,
        ReplyEncoding::Quantised {
            bits: 8,
            zstd: false,
        },
        ReplyEncoding::Quantised {
            bits: 4,
            zstd: false,
        },
        ReplyEncoding::Quantised {
            bits: 8,
            zstd: true,
        },
        ReplyEncoding::Quantised {
            bits: 6,
            zstd: true,
        },
        ReplyEncoding::Quantised {
            bits: 4,
            zstd: true,
        },
        ReplyEncoding::Quantised {
            bits: 3,
            zstd: true,
        },
    ];

    /// The largest error a decoded C and a decoded U can have, or (0, 0) for f32.
    pub fn max_error(self) -> (f32, f32) {
        match self {
            Self::F32 | Self::F32Zstd => (0.0, 0.0),
            Self::Quantised { bits, .. } => {
                let steps = ((1u32 << bits) - 1) as f32;
                (0.5 / steps, UNKNOWN_ENTROPY / steps)
            }
        }
    }

    /// How a [`CompactReplyMsg`] of this encoding says what it is: bits per value and
    /// compression; None for the plain [`ReplyMsg`].
    fn header(self) -> Option<(u8, bool)> {
        match self {
            Self::F32 => None,
            Self::F32Zstd => Some((LOSSLESS, true)),
            Self::Quantised { bits, zstd } => Some((bits, zstd)),
        }
    }

    /// The reply as it goes on the wire.
    pub fn encode(self, r: &ReplyMsg) -> Vec<u8> {
        let Some((bits, zstd)) = self.header() else {
            return encode(r);
        };
        let mut body = pack(r, bits);
        if zstd {
            body = compress(&body);
        }
        encode(&CompactReplyMsg {
            peer: r.peer,
            at: r.at,
            pose: r.pose,
            bits,
            zstd,
            body,
        })
    }

    /// Decodes a reply of this encoding with `values` (N·W) values each of C and U, and
    /// validates it: a reply of another encoding, of another shape or with set padding is an
    /// error.
    pub fn decode(self, bytes: &[u8], values: usize) -> Result<ReplyMsg, DecodeError> {
        let Some((bits, zstd)) = self.header() else {
            return ReplyMsg::decode(bytes, values);
        };
        const WHAT: &str = "compact reply";
        let m: CompactReplyMsg = decode(WHAT, bytes)?;
        if (m.bits, m.zstd) != (bits, zstd) {
            return Err(invalid(
                WHAT,
                format!(
                    "encoded with {} bits{}, the run uses {self}",
                    m.bits,
                    if m.zstd { " and zstd" } else { "" }
                ),
            ));
        }
        if !m.pose.is_finite() {
            return Err(invalid(WHAT, "pose is not finite"));
        }
        let packed = packed_len(values, bits);
        let body = if zstd {
            // Bounded by the one length a well-formed body has.
            let body = decompress(&m.body, packed)
                .map_err(|e| invalid(WHAT, format!("body does not decompress: {e}")))?;
            std::borrow::Cow::Owned(body)
        } else {
            std::borrow::Cow::Borrowed(&m.body)
        };
        if body.len() != packed {
            return Err(invalid(
                WHAT,
                format!("body of {} bytes, expected {packed}", body.len()),
            ));
        }
        let (cost, entropy) = if bits == LOSSLESS {
            unpack_f32(&body, values).ok_or(invalid(WHAT, "a value is not finite"))?
        } else {
            unpack(&body, values, bits).ok_or(invalid(WHAT, "padding is set"))?
        };
        Ok(ReplyMsg {
            peer: m.peer,
            at: m.at,
            pose: m.pose,
            cost,
            entropy,
        })
    }
}

// One zstd context per thread, reused: creating one per reply cost about 2 % of a closed-loop
// episode (docs/experiments.md). The bytes are those of `zstd::bulk::compress` at the level.
thread_local! {
    static COMPRESSOR: std::cell::RefCell<Option<zstd::bulk::Compressor<'static>>> =
        const { std::cell::RefCell::new(None) };
    static DECOMPRESSOR: std::cell::RefCell<Option<zstd::bulk::Decompressor<'static>>> =
        const { std::cell::RefCell::new(None) };
}

fn compress(body: &[u8]) -> Vec<u8> {
    COMPRESSOR.with_borrow_mut(|c| {
        if c.is_none() {
            *c = zstd::bulk::Compressor::new(ZSTD_LEVEL).ok();
        }
        // Compressing a slice into a Vec cannot fail.
        c.as_mut()
            .and_then(|c| c.compress(body).ok())
            .unwrap_or_else(|| body.to_vec())
    })
}

fn decompress(body: &[u8], capacity: usize) -> std::io::Result<Vec<u8>> {
    DECOMPRESSOR.with_borrow_mut(|d| {
        if d.is_none() {
            *d = Some(zstd::bulk::Decompressor::new()?);
        }
        d.as_mut().expect("set above").decompress(body, capacity)
    })
}

/// The `bits` of [`ReplyEncoding::F32Zstd`]: f32 as they are.
const LOSSLESS: u8 = 32;

/// Bytes of `values` levels of C and as many of U at `bits` each.
fn packed_len(values: usize, bits: u8) -> usize {
    // Quantised levels or, for LOSSLESS, the f32 themselves: 32 bits each either way.
    (2 * values * bits as usize).div_ceil(8)
}

fn cost_level(c: f32, top: u32) -> u32 {
    (c.clamp(0.0, 1.0) * top as f32).round() as u32
}

fn entropy_level(u: f32, top: u32) -> u32 {
    if u >= UNKNOWN_ENTROPY {
        return top;
    }
    ((u.max(0.0) / UNKNOWN_ENTROPY * top as f32).round() as u32).min(top - 1)
}

/// Candidate-major index of the `i`-th value in waypoint-major order.
fn waypoint_major(i: usize, values: usize, waypoints: usize) -> usize {
    let candidates = values / waypoints;
    let (k, c) = (i / candidates, i % candidates);
    c * waypoints + k
}

/// Waypoints per candidate of the dictionary every reply is sampled on. The layout needs it;
/// a reply whose length it does not divide is packed candidate-major.
const WAYPOINTS: usize = crate::defaults::WAYPOINTS;

fn order(values: usize) -> impl Fn(usize) -> usize {
    move |i| {
        if values.is_multiple_of(WAYPOINTS) {
            waypoint_major(i, values, WAYPOINTS)
        } else {
            i
        }
    }
}

fn pack(r: &ReplyMsg, bits: u8) -> Vec<u8> {
    if bits == LOSSLESS {
        let at = order(r.cost.len());
        let (c, u) = (&r.cost, &r.entropy);
        let values = (0..c.len())
            .map(|i| c[at(i)])
            .chain((0..c.len()).map(|i| u[at(i)]));
        return values.flat_map(f32::to_le_bytes).collect();
    }
    let top = (1u32 << bits) - 1;
    let values = r.cost.len();
    let at = order(values);
    let levels = (0..values)
        .map(|i| cost_level(r.cost[at(i)], top))
        .chain((0..values).map(|i| entropy_level(r.entropy[at(i)], top)));
    let mut out = vec![0u8; packed_len(values, bits)];
    for (n, level) in levels.enumerate() {
        let bit = n * bits as usize;
        let word = (level as u16) << (bit % 8);
        out[bit / 8] |= word as u8;
        if let Some(next) = out.get_mut(bit / 8 + 1) {
            *next |= (word >> 8) as u8;
        }
    }
    out
}

/// C and U back from `body`, or None if its padding bits are set.
fn unpack(body: &[u8], values: usize, bits: u8) -> Option<(Vec<f32>, Vec<f32>)> {
    let top = (1u32 << bits) - 1;
    let level = |n: usize| {
        let bit = n * bits as usize;
        let lo = body[bit / 8] as u16;
        let hi = body.get(bit / 8 + 1).copied().unwrap_or(0) as u16;
        (((hi << 8 | lo) >> (bit % 8)) as u32) & top
    };
    let used = 2 * values * bits as usize;
    if !used.is_multiple_of(8) && body.last().is_some_and(|&b| b >> (used % 8) != 0) {
        return None;
    }
    let at = order(values);
    let (mut cost, mut entropy) = (vec![0f32; values], vec![0f32; values]);
    for i in 0..values {
        cost[at(i)] = level(i) as f32 / top as f32;
        let u = level(values + i);
        entropy[at(i)] = if u == top {
            UNKNOWN_ENTROPY
        } else {
            u as f32 / top as f32 * UNKNOWN_ENTROPY
        };
    }
    Some((cost, entropy))
}

/// C and U back from the lossless `body`, or None if a value is not finite.
fn unpack_f32(body: &[u8], values: usize) -> Option<(Vec<f32>, Vec<f32>)> {
    let all: Vec<f32> = body
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if all.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let at = order(values);
    let (mut cost, mut entropy) = (vec![0f32; values], vec![0f32; values]);
    for i in 0..values {
        cost[at(i)] = all[i];
        entropy[at(i)] = all[values + i];
    }
    Some((cost, entropy))
}

impl fmt::Display for ReplyEncoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::F32 => f.write_str("f32"),
            Self::F32Zstd => f.write_str("f32+zstd"),
            Self::Quantised { bits, zstd: false } => write!(f, "q{bits}"),
            Self::Quantised { bits, zstd: true } => write!(f, "q{bits}+zstd"),
        }
    }
}

impl From<ReplyEncoding> for String {
    fn from(e: ReplyEncoding) -> String {
        e.to_string()
    }
}

impl TryFrom<String> for ReplyEncoding {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl FromStr for ReplyEncoding {
    type Err = String;
    /// `f32`, `f32+zstd`, `qB` or `qB+zstd` with B from 2 to 8.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => return Ok(Self::F32),
            "f32+zstd" => return Ok(Self::F32Zstd),
            _ => {}
        }
        let (bits, zstd) = match s.strip_suffix("+zstd") {
            Some(q) => (q, true),
            None => (s, false),
        };
        match bits.strip_prefix('q').and_then(|b| b.parse::<u8>().ok()) {
            Some(bits @ 2..=8) => Ok(Self::Quantised { bits, zstd }),
            _ => Err(format!(
                "unknown reply encoding {s:?}: f32, f32+zstd, qB or qB+zstd with B from 2 to 8"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose2;

    /// A reply with free, lethal, unknown and in-between values, like a peer's.
    fn reply(values: usize) -> ReplyMsg {
        let cost = (0..values)
            .map(|i| match i % 5 {
                0 | 1 => 0.0,
                2 => 1.0,
                _ => (i % 97) as f32 / 96.0,
            })
            .collect();
        let entropy = (0..values)
            .map(|i| match i % 7 {
                0 => UNKNOWN_ENTROPY,
                1 => 0.0,
                _ => (i % 89) as f32 / 88.0 * 1.0986,
            })
            .collect();
        ReplyMsg {
            peer: 2,
            at: FrameId {
                episode: 1,
                frame: 30,
            },
            pose: Pose2::new(4.0, -2.0, 0.25).into(),
            cost,
            entropy,
        }
    }

    #[test]
    fn every_encoding_round_trips_within_its_stated_error() {
        let r = reply(1200);
        for e in ReplyEncoding::MEASURED {
            let back = e.decode(&e.encode(&r), 1200).unwrap();
            let (dc, du) = e.max_error();
            assert_eq!((back.peer, back.at, back.pose), (r.peer, r.at, r.pose));
            for i in 0..1200 {
                assert!((back.cost[i] - r.cost[i]).abs() <= dc + 1e-6, "{e} C {i}");
                assert!(
                    (back.entropy[i] - r.entropy[i]).abs() <= du + 1e-6,
                    "{e} U {i}"
                );
                // Free, lethal and unknown are exact, and known stays known.
                if r.cost[i] == 0.0 || r.cost[i] == 1.0 {
                    assert_eq!(back.cost[i], r.cost[i], "{e} C {i}");
                }
                assert_eq!(
                    back.entropy[i] == UNKNOWN_ENTROPY,
                    r.entropy[i] == UNKNOWN_ENTROPY,
                    "{e} U {i}"
                );
            }
            // What the ego decodes encodes to the same bytes (the ego counts them so).
            assert_eq!(e.encode(&back), e.encode(&r), "{e}");
        }
    }

    #[test]
    fn the_reused_context_writes_what_a_fresh_one_writes() {
        // Bodies of different sizes and contents, one after another on the same thread.
        for n in [1200, 10, 4800, 1200, 0] {
            let body: Vec<u8> = (0..n).map(|i| (i * 7 % 13) as u8).collect();
            let packed = compress(&body);
            assert_eq!(
                packed,
                zstd::bulk::compress(&body, ZSTD_LEVEL).unwrap(),
                "{n}"
            );
            assert_eq!(decompress(&packed, n).unwrap(), body, "{n}");
        }
    }

    #[test]
    fn names_parse_back() {
        for e in ReplyEncoding::MEASURED {
            assert_eq!(e.to_string().parse::<ReplyEncoding>(), Ok(e));
        }
        for bad in ["q1", "q9", "f16", "q4+lz4", "", "q"] {
            assert!(bad.parse::<ReplyEncoding>().is_err(), "{bad}");
        }
    }

    #[test]
    fn malformed_compact_replies_are_errors() {
        let e = ReplyEncoding::Quantised {
            bits: 4,
            zstd: true,
        };
        let bytes = e.encode(&reply(1200));
        assert!(e.decode(&bytes, 1200).is_ok());
        // Another shape, another encoding, garbage, an f32 reply.
        assert!(e.decode(&bytes, 1199).is_err());
        assert!(e.decode(&bytes, 12000).is_err());
        let other = ReplyEncoding::Quantised {
            bits: 4,
            zstd: false,
        };
        assert!(other.decode(&bytes, 1200).is_err());
        assert!(e.decode(b"garbage bytes", 1200).is_err());
        assert!(e.decode(&encode(&reply(1200)), 1200).is_err());
        assert!(ReplyEncoding::F32.decode(&bytes, 1200).is_err());
        // A body that does not decompress, or decompresses to more than a reply.
        let mut m: CompactReplyMsg = decode("test", &bytes).unwrap();
        m.body[4] ^= 0xff;
        assert!(e.decode(&encode(&m), 1200).is_err());
        m.body = zstd::bulk::compress(&vec![0u8; 4 * 1200], 3).unwrap();
        assert!(e.decode(&encode(&m), 1200).is_err());
        // Set padding bits: 3 bits × 2 × 5 values = 30 bits, two of padding.
        let q3 = ReplyEncoding::Quantised {
            bits: 3,
            zstd: false,
        };
        let mut m: CompactReplyMsg = decode("test", &q3.encode(&reply(5))).unwrap();
        assert!(q3.decode(&encode(&m), 5).is_ok());
        *m.body.last_mut().unwrap() |= 0x80;
        assert!(q3.decode(&encode(&m), 5).is_err());
        // A non-finite pose.
        let mut m: CompactReplyMsg = decode("test", &bytes).unwrap();
        m.pose.x = f64::NAN;
        assert!(e.decode(&encode(&m), 1200).is_err());
    }
}
