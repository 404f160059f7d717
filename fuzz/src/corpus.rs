//! The seed corpus: valid encodings of each message built from realistic values, the shipped
//! scenario files, and gt.json files generated from small scenarios. Seeds are the same on
//! every run (fixed values and a fixed RNG), so a run is reproducible from its seed alone.

use crate::targets::{CELLS, DENSE_CELLS, Decoder, VALUES};
use mate_scenario::Scenario;
use mate_sim::GroundTruth;
use mate_wire::compact::UNKNOWN_ENTROPY;
use mate_wire::defaults::CANDIDATES;
use mate_wire::message::{
    Control, DenseReplyMsg, FrameId, Observation, PlanMsg, Query, ReplyMsg, encode,
};
use mate_wire::{Pose2, fnv1a64};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The scenario files of the repository, as shipped.
pub const SCENARIOS: [&str; 4] = [
    include_str!("../../scenarios/blind_corner.yaml"),
    include_str!("../../scenarios/city.yaml"),
    include_str!("../../scenarios/crisscross.yaml"),
    include_str!("../../scenarios/red_light.yaml"),
];

/// The smallest valid scenario, and one that fits a few seconds, for gt.json seeds.
const MINIMAL: &str = "
groups:
  - name: cars
    kind: car
    count: 3
    speed: [5, 10]
    start: {box: {center: [0, -30], size: [20, 2]}}
    goal: {box: {center: [0, 30], size: [20, 2]}}
";

const SHORT: &str = "
timing: {duration: 5}
map: {buildings: [{center: [20, 20], size: [6, 4], heading_deg: 30}]}
groups:
  - name: ego
    kind: car
    speed: [8, 12]
    start: {box: {center: [0, -12], size: [0.5, 2]}}
    goal: {box: {center: [0, 12], size: [0.5, 2]}}
  - name: crosser
    kind: car
    speed: [8, 12]
    start: {box: {center: [12, 0], size: [2, 0.5]}}
    goal: {box: {center: [-12, 0], size: [2, 0.5]}}
    pace: {with: ego, at: [0, 0], offset: [-1, 1]}
  - name: post
    kind: infrastructure
    start: {point: [5, 5]}
";

fn at(i: u32) -> FrameId {
    FrameId {
        episode: i,
        frame: 10 + 3 * i,
    }
}

fn pose(rng: &mut ChaCha8Rng) -> Pose2 {
    Pose2::new(
        rng.random_range(-60.0..60.0),
        rng.random_range(-60.0..60.0),
        rng.random_range(-3.1..3.1),
    )
}

/// C and U as a peer samples them: mostly free and known, some lethal, some unknown.
fn reply(rng: &mut ChaCha8Rng, peer: u32) -> ReplyMsg {
    let cost = (0..VALUES)
        .map(|_| match rng.random_range(0..10) {
            0..=5 => 0.0,
            6 => 1.0,
            _ => rng.random_range(0.0..1.0),
        })
        .collect();
    let entropy = (0..VALUES)
        .map(|_| match rng.random_range(0..10) {
            0..=1 => UNKNOWN_ENTROPY,
            2..=5 => 0.0,
            _ => rng.random_range(0.0..UNKNOWN_ENTROPY),
        })
        .collect();
    ReplyMsg {
        peer,
        at: at(peer),
        pose: pose(rng).into(),
        cost,
        entropy,
    }
}

/// Seeds of one decoder: a few valid encodings (and, for text, the files).
pub fn seeds(decoder: Decoder) -> Vec<Vec<u8>> {
    let mut rng = ChaCha8Rng::seed_from_u64(fnv1a64(decoder.name().as_bytes()));
    let rng = &mut rng;
    match decoder {
        Decoder::Observation => (0..3)
            .map(|i| {
                let density = [0.02, 0.1, 0.5][i as usize];
                encode(&Observation {
                    at: at(i),
                    seed: rng.random(),
                    scenario: if i == 0 { 0 } else { rng.random() },
                    vehicle: i,
                    length: 4.5,
                    width: 1.8,
                    pose: pose(rng).into(),
                    hits: (0..CELLS).map(|_| rng.random_bool(density) as u8).collect(),
                    forecast: true,
                    plan: i % 2 == 0,
                    route: None,
                    speed: None,
                    sent_us: 0,
                    reply_deadline_us: None,
                })
            })
            .collect(),
        Decoder::Query => (0..3)
            .map(|i| {
                encode(&Query {
                    ego: i,
                    at: at(i),
                    pose: pose(rng).into(),
                    dictionary: rng.random(),
                })
            })
            .collect(),
        Decoder::Reply => (0..2).map(|i| encode(&reply(rng, i))).collect(),
        Decoder::DenseReply => (0..3)
            .map(|i| {
                let cells: Vec<u8> = (0..DENSE_CELLS).map(|_| rng.random_range(0..4)).collect();
                encode(&DenseReplyMsg {
                    peer: i,
                    at: at(i),
                    pose: pose(rng).into(),
                    cost: (0..DENSE_CELLS)
                        .map(|_| rng.random_range(0.0..1.0))
                        .collect(),
                    entropy: (0..DENSE_CELLS)
                        .map(|_| rng.random_range(0.0..UNKNOWN_ENTROPY))
                        .collect(),
                    occupied: DenseReplyMsg::pack_cells(&cells),
                })
            })
            .collect(),
        Decoder::Plan => (0..3)
            .map(|i| {
                let mut ranking: Vec<u16> = (0..CANDIDATES as u16).collect();
                ranking.shuffle(rng);
                encode(&PlanMsg {
                    agent: i,
                    at: at(i),
                    dictionary: rng.random(),
                    ranking,
                    replies: i * 2,
                    payload_bytes: rng.random_range(0..100_000),
                    reply_bytes: rng.random_range(0..100_000),
                    latency_us: rng.random_range(0..1_000_000),
                    timed_out: i == 2,
                    stamps: Default::default(),
                })
            })
            .collect(),
        Decoder::Control => vec![encode(&Control::Done)],
        Decoder::Compact(e) => (0..2).map(|i| e.encode(&reply(rng, i))).collect(),
        Decoder::Scenario => SCENARIOS
            .iter()
            .chain([&MINIMAL, &SHORT])
            .map(|s| s.as_bytes().to_vec())
            .collect(),
        Decoder::GroundTruth => ground_truths(),
    }
}

/// gt.json of the short scenario for two seeds, and of the minimal one cut to 5 s.
fn ground_truths() -> Vec<Vec<u8>> {
    let mut minimal = Scenario::from_str(MINIMAL, "minimal.yaml").ok();
    if let Some(m) = &mut minimal {
        m.timing.duration = 12.0;
    }
    let short = Scenario::from_str(SHORT, "short.yaml").ok();
    [(short.clone(), 1), (short, 2), (minimal, 3)]
        .into_iter()
        .filter_map(|(s, seed)| GroundTruth::generate(s.as_ref()?, seed).ok())
        .map(|gt| gt.to_json().into_bytes())
        .collect()
}
