//! The exchange cache: per episode, what no fusion rule, rank tolerance, link condition, reply
//! encoding or lying peer can change. That is every instance's [`Exchange`] (the ego's own map
//! sampled and every peer's replies, from the forecast in both self-exclusion modes and from
//! the perfect forecast) and its collision truth, with the episode's forecast confusion. A run
//! that changes only those settings replays fusion and scoring from it ([`Engine::replay`])
//! instead of observing, forecasting and sampling again, which is nine tenths of the work.
//!
//! `DIR/<family>/cache/<digest>/` holds the entries of one set of inputs ([`Key`], written
//! there as `key.json`; `<digest>` is [`Key::digest`]), so runs of other inputs (a sweep's
//! points) keep their entries side by side. `<seed>.bin` holds one episode, zstd-compressed,
//! written under a temporary name and renamed once complete, so a run that dies leaves no torn
//! entry. Opening a directory with another key empties it first.
//!
//! The key names inputs, not code: after a change to the forecasting, maps, sampling or
//! collision checks, bump [`FORMAT`]. A test (`engine::tests`,
//! `the_cache_format_changes_with_what_the_cache_keeps`) holds the digest of a fixed
//! episode's cached replies and truths beside the format they were recorded with, and fails
//! when one changes without the other.
//!
//! [`Engine::replay`]: super::Engine::replay

use super::engine::Instance;
use super::exchange::{Exchange, PeerReplies};
use super::planner::PerExclusion;
use crate::error::{EvalError, OnFile, Result};
use mate_agent::quality::Confusion;
use mate_planner::{CostParams, DictionaryId, Reply, SelfExclusion};
use mate_scenario::Scenario;
use mate_sim::scoring::InstanceTruth;
use mate_wire::Pose2;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// The layout of an entry; bumped with it (and with any change to what the key's inputs
/// produce), so that entries of another layout are dropped instead of misread.
pub const FORMAT: u32 = 3;

/// zstd's fastest levels compress these entries about as well as its default, at a fraction of
/// the time.
const LEVEL: i32 = 1;

/// What an entry depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Key {
    pub format: u32,
    pub family: String,
    /// FNV-1a of the scenario as loaded, without its suite and its link conditions: the
    /// world, the sensing, the timing, the radio and the communication order. The link acts
    /// after the exchange ([`super::Engine::replay`] applies it), so it is not an input.
    pub scenario_hash: String,
    /// FNV-1a of the ONNX model's bytes.
    pub model_hash: String,
    /// The largest n_com of the sweep: who forecasts and answers.
    pub largest_n_com: usize,
    /// What the maps' cost and the peers' self-exclusion are (replies depend on both).
    pub cost: CostParams,
    pub exclusion: SelfExclusion,
    /// The reference oracles' cost (part of the collision truth).
    pub oracle_cost: CostParams,
}

impl Key {
    /// FNV-1a of the key: the name of its entries' directory.
    pub fn digest(&self) -> Result<String> {
        let json = serde_json::to_vec(self)?;
        Ok(format!("{:016x}", mate_planner::dictionary::fnv1a64(&json)))
    }

    pub fn new(
        sc: &Scenario,
        model_hash: &str,
        largest_n_com: usize,
        planner: &mate_planner::PlannerConfig,
        oracle_cost: CostParams,
    ) -> Result<Self> {
        let mut world = sc.clone();
        world.suite = Default::default();
        world.conditions.link = Default::default();
        let json = serde_json::to_vec(&world)?;
        Ok(Self {
            format: FORMAT,
            family: sc.name.clone(),
            scenario_hash: format!("{:016x}", mate_planner::dictionary::fnv1a64(&json)),
            model_hash: model_hash.to_owned(),
            largest_n_com,
            cost: planner.cost,
            exclusion: planner.exclusion,
            oracle_cost,
        })
    }
}

/// One family's cache directory, opened for one [`Key`].
pub struct Cache {
    dir: PathBuf,
}

/// What [`Cache::open`] found.
pub enum Opened {
    /// The key matched: this many entries are there.
    Kept(usize),
    /// Another key's entries (this many) were deleted.
    Emptied(usize),
    New,
}

impl Cache {
    /// Opens `dir` for `key`, deleting the entries of any other key.
    pub fn open(dir: &Path, key: &Key) -> Result<(Self, Opened)> {
        std::fs::create_dir_all(dir).on_file("creating", dir)?;
        let cache = Self {
            dir: dir.to_owned(),
        };
        let key_path = dir.join("key.json");
        let found = std::fs::read(&key_path)
            .ok()
            .and_then(|b| serde_json::from_slice::<Key>(&b).ok());
        let entries = cache.entries()?;
        if found.as_ref() == Some(key) {
            return Ok((cache, Opened::Kept(entries.len())));
        }
        for e in &entries {
            std::fs::remove_file(e).on_file("removing", e)?;
        }
        std::fs::write(&key_path, serde_json::to_string_pretty(key)?)
            .on_file("writing", &key_path)?;
        let opened = if found.is_some() || !entries.is_empty() {
            Opened::Emptied(entries.len())
        } else {
            Opened::New
        };
        Ok((cache, opened))
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Every entry file (and temporary file a dead run left).
    fn entries(&self) -> Result<Vec<PathBuf>> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(&self.dir).on_file("reading", &self.dir)? {
            let path = e.on_file("reading", &self.dir)?.path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.ends_with(".bin") || name.ends_with(".tmp") {
                out.push(path);
            }
        }
        Ok(out)
    }

    fn entry(&self, seed: u64) -> PathBuf {
        self.dir.join(format!("{seed}.bin"))
    }

    pub fn has(&self, seed: u64) -> bool {
        self.entry(seed).exists()
    }

    /// Episode `seed`'s entry, if there is one.
    pub fn reader(&self, seed: u64) -> Result<Option<EntryReader>> {
        let path = self.entry(seed);
        let file = match File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).on_file("opening", &path),
        };
        let input = zstd::stream::Decoder::new(file).on_file("reading", &path)?;
        Ok(Some(EntryReader {
            input: BufReader::new(input),
            path,
        }))
    }

    /// A new entry for episode `seed`, visible once [`EntryWriter::finish`]ed.
    pub fn writer(&self, seed: u64) -> Result<EntryWriter> {
        let final_path = self.entry(seed);
        let path = self.dir.join(format!("{seed}.{}.tmp", std::process::id()));
        let file = File::create(&path).on_file("creating", &path)?;
        let encoder =
            zstd::stream::Encoder::new(BufWriter::new(file), LEVEL).on_file("writing", &path)?;
        Ok(EntryWriter {
            out: Some(encoder),
            path,
            final_path,
            buf: Vec::new(),
        })
    }
}

/// An entry being written: instances as they are scored, then the confusion.
pub struct EntryWriter {
    /// None once finished.
    out: Option<zstd::stream::Encoder<'static, BufWriter<File>>>,
    path: PathBuf,
    final_path: PathBuf,
    buf: Vec<u8>,
}

const INSTANCE: u8 = 1;
const END: u8 = 0;

impl EntryWriter {
    pub fn add(&mut self, i: &Instance<'_>) -> Result<()> {
        let b = &mut self.buf;
        b.clear();
        b.push(INSTANCE);
        for v in [i.frame, i.slot, i.vehicle] {
            put_u32(b, v as u32);
        }
        put_truth(b, i.truth);
        put_exchange(b, i.exchange);
        let out = self.out.as_mut().expect("finish takes the entry by value");
        out.write_all(b).on_file("writing", &self.path)
    }

    /// Completes the entry with the episode's `confusion` and makes it visible.
    pub fn finish(mut self, confusion: &Confusion) -> Result<()> {
        let json = serde_json::to_vec(confusion)?;
        let mut b = vec![END];
        put_u32(&mut b, json.len() as u32);
        b.extend_from_slice(&json);
        let mut out = self
            .out
            .take()
            .expect("an entry is finished once, by value");
        let written = out.write_all(&b).and_then(|_| out.finish()?.flush());
        written.on_file("writing", &self.path)?;
        std::fs::rename(&self.path, &self.final_path).on_file("writing", &self.final_path)?;
        self.path = PathBuf::new();
        Ok(())
    }
}

impl Drop for EntryWriter {
    /// An entry left unfinished (an error, a stop) is not kept.
    fn drop(&mut self) {
        if !self.path.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// One instance as the cache holds it.
pub struct CachedInstance {
    pub frame: usize,
    pub slot: usize,
    pub vehicle: usize,
    pub truth: InstanceTruth,
    pub exchange: Exchange,
}

/// An entry read back in the order it was written.
pub struct EntryReader {
    input: BufReader<zstd::stream::Decoder<'static, BufReader<File>>>,
    path: PathBuf,
}

/// What comes next in an entry.
pub enum Item {
    Instance(Box<CachedInstance>),
    /// The end, with the episode's confusion.
    End(Confusion),
}

impl EntryReader {
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn next_item(&mut self) -> Result<Item> {
        self.read_item().map_err(|e| EvalError::CacheEntry {
            path: self.path.clone(),
            what: e.to_string(),
        })
    }

    fn read_item(&mut self) -> Decoded<Item> {
        let r = &mut self.input;
        match get_u8(r)? {
            INSTANCE => {
                let frame = get_u32(r)? as usize;
                let slot = get_u32(r)? as usize;
                let vehicle = get_u32(r)? as usize;
                let truth = get_truth(r)?;
                let exchange = get_exchange(r, slot)?;
                Ok(Item::Instance(Box::new(CachedInstance {
                    frame,
                    slot,
                    vehicle,
                    truth,
                    exchange,
                })))
            }
            END => {
                let n = get_u32(r)? as usize;
                let mut json = vec![0; n];
                r.read_exact(&mut json)?;
                Ok(Item::End(serde_json::from_slice(&json)?))
            }
            tag => Err(Undecodable::Shape(format!("unknown item {tag}"))),
        }
    }
}

fn put_u32(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}

fn get_u8(r: &mut impl Read) -> std::io::Result<u8> {
    let mut x = [0u8; 1];
    r.read_exact(&mut x)?;
    Ok(x[0])
}

fn get_u32(r: &mut impl Read) -> std::io::Result<u32> {
    let mut x = [0u8; 4];
    r.read_exact(&mut x)?;
    Ok(u32::from_le_bytes(x))
}

/// `None` of a partner.
const NO_PARTNER: u32 = u32::MAX;

fn put_truth(b: &mut Vec<u8>, t: &InstanceTruth) {
    put_u32(b, t.collides.len() as u32);
    b.extend(t.collides.iter().map(|&c| c as u8));
    for p in &t.partner {
        put_u32(b, p.unwrap_or(NO_PARTNER));
    }
    b.push(t.oracle as u8);
    b.push(t.visible_oracle as u8);
}

fn get_truth(r: &mut impl Read) -> Decoded<InstanceTruth> {
    let n = get_u32(r)? as usize;
    let mut collides = vec![0u8; n];
    r.read_exact(&mut collides)?;
    let partner = (0..n)
        .map(|_| Ok(Some(get_u32(r)?).filter(|&p| p != NO_PARTNER)))
        .collect::<std::io::Result<_>>()?;
    Ok(InstanceTruth {
        collides: collides.into_iter().map(|c| c != 0).collect(),
        partner,
        oracle: get_u8(r)? != 0,
        visible_oracle: get_u8(r)? != 0,
    })
}

/// Replies are written as the bits of their floats split into four byte planes, which lets
/// zstd see the runs of equal exponents; the second self-exclusion mode is written as its XOR
/// with the first, which it equals but where a peer's own footprint was cleared.
fn put_exchange(b: &mut Vec<u8>, x: &Exchange) {
    put_pose(b, &x.ego_pose);
    b.extend_from_slice(&x.dictionary.0.to_le_bytes());
    put_u32(b, x.peers.len() as u32);
    put_modes(b, &x.own);
    put_reply(b, &x.own_perfect, None);
    for p in &x.peers {
        put_u32(b, p.slot as u32);
        put_pose(b, &p.pose);
        put_modes(b, &p.forecast);
        put_reply(b, &p.perfect, None);
    }
}

fn get_exchange(r: &mut impl Read, slot: usize) -> Decoded<Exchange> {
    let ego_pose = get_pose(r)?;
    let mut dictionary = [0u8; 8];
    r.read_exact(&mut dictionary)?;
    let dictionary = DictionaryId(u64::from_le_bytes(dictionary));
    let peers = get_u32(r)? as usize;
    let own = get_modes(r)?;
    let own_perfect = get_reply(r, None)?;
    let peers = (0..peers)
        .map(|_| {
            Ok(PeerReplies {
                slot: get_u32(r)? as usize,
                pose: get_pose(r)?,
                forecast: get_modes(r)?,
                perfect: get_reply(r, None)?,
                arrived: true,
            })
        })
        .collect::<Decoded<_>>()?;
    Ok(Exchange {
        slot,
        ego_pose,
        dictionary,
        own,
        own_perfect,
        peers,
    })
}

fn put_pose(b: &mut Vec<u8>, p: &Pose2) {
    for v in [p.x, p.y, p.theta] {
        b.extend_from_slice(&v.to_le_bytes());
    }
}

fn get_pose(r: &mut impl Read) -> Decoded<Pose2> {
    let mut v = [0f64; 3];
    for x in &mut v {
        let mut bytes = [0u8; 8];
        r.read_exact(&mut bytes)?;
        *x = f64::from_le_bytes(bytes);
    }
    Ok(Pose2::new(v[0], v[1], v[2]))
}

fn put_modes(b: &mut Vec<u8>, m: &PerExclusion<Reply>) {
    put_reply(b, &m.footprint, None);
    put_reply(b, &m.off, Some(&m.footprint));
}

fn get_modes(r: &mut impl Read) -> Decoded<PerExclusion<Reply>> {
    let footprint = get_reply(r, None)?;
    let off = get_reply(r, Some(&footprint))?;
    Ok(PerExclusion { footprint, off })
}

fn put_reply(b: &mut Vec<u8>, reply: &Reply, base: Option<&Reply>) {
    put_u32(b, reply.candidates() as u32);
    put_u32(b, reply.waypoints() as u32);
    put_floats(b, reply.cost(), base.map(Reply::cost));
    put_floats(b, reply.entropy(), base.map(Reply::entropy));
}

fn get_reply(r: &mut impl Read, base: Option<&Reply>) -> Decoded<Reply> {
    let candidates = get_u32(r)? as usize;
    let waypoints = get_u32(r)? as usize;
    let n = candidates * waypoints;
    if base.is_some_and(|b| b.cost().len() != n) {
        return Err(Undecodable::Shape(
            "a reply's second mode has another shape than its first".into(),
        ));
    }
    let cost = get_floats(r, n, base.map(Reply::cost))?;
    let entropy = get_floats(r, n, base.map(Reply::entropy))?;
    Ok(Reply::from_parts(candidates, waypoints, cost, entropy)?)
}

fn put_floats(b: &mut Vec<u8>, v: &[f32], base: Option<&[f32]>) {
    let bits = |i: usize| v[i].to_bits() ^ base.map_or(0, |b| b[i].to_bits());
    for plane in 0..4 {
        b.extend((0..v.len()).map(|i| (bits(i) >> (8 * plane)) as u8));
    }
}

fn get_floats(r: &mut impl Read, n: usize, base: Option<&[f32]>) -> Decoded<Vec<f32>> {
    let mut planes = vec![0u8; 4 * n];
    r.read_exact(&mut planes)?;
    Ok((0..n)
        .map(|i| {
            let bits = (0..4).fold(0u32, |acc, plane| {
                acc | (planes[plane * n + i] as u32) << (8 * plane)
            });
            f32::from_bits(bits ^ base.map_or(0, |b| b[i].to_bits()))
        })
        .collect())
}

/// Why an entry does not decode (a truncated or foreign file).
#[derive(Debug, thiserror::Error)]
enum Undecodable {
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    Reply(#[from] mate_planner::Error),
    #[error("{0}")]
    Shape(String),
}

type Decoded<T> = std::result::Result<T, Undecodable>;

#[cfg(test)]
mod tests {
    use super::*;

    const SCENARIO: &str = "
communication: {n_com: [1, 3]}
groups:
  - {name: traffic, kind: car, count: 4, speed: [6, 9], start: {circle: {center: [0, 0], radius: 25}}, goal: {across: {center: [0, 0], radius: 25, spread_deg: 60}}}
";

    fn key(sc: &Scenario, model: &Path) -> Key {
        let hash = crate::store::hash_file(model).unwrap();
        let planner = mate_planner::PlannerConfig::default();
        Key::new(sc, &hash, 3, &planner, mate_sim::scoring::ORACLE_COST).unwrap()
    }

    /// Opens `dir` for `key` and says what it found, leaving one finished entry behind.
    fn open_and_fill(dir: &Path, key: &Key) -> &'static str {
        let (cache, opened) = Cache::open(dir, key).unwrap();
        let found = match opened {
            Opened::Kept(1) => "kept",
            Opened::Kept(_) => "kept another count",
            Opened::Emptied(1) => "emptied",
            Opened::Emptied(_) => "emptied another count",
            Opened::New => "new",
        };
        if !cache.has(1) {
            let w = cache.writer(1).unwrap();
            w.finish(&Confusion::new(5)).unwrap();
        }
        found
    }

    #[test]
    fn changing_the_model_file_or_the_sensing_empties_the_cache() {
        let dir = std::env::temp_dir().join(format!("mate-cache-key-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (model_a, model_b) = (dir.join("a.onnx"), dir.join("b.onnx"));
        std::fs::write(&model_a, b"weights a").unwrap();
        std::fs::write(&model_b, b"weights b").unwrap();
        let sc = Scenario::from_str(SCENARIO, "four.yaml").unwrap();
        let mut fewer_beams = sc.clone();
        fewer_beams.sensors.lidar.beams /= 2;
        let mut other_suite = sc.clone();
        other_suite.suite.episodes += 1;
        let cache = dir.join("cache");
        assert_eq!(open_and_fill(&cache, &key(&sc, &model_a)), "new");
        assert_eq!(open_and_fill(&cache, &key(&sc, &model_a)), "kept");
        // The suite names seeds, which name the entries: not part of the key.
        assert_eq!(open_and_fill(&cache, &key(&other_suite, &model_a)), "kept");
        assert_eq!(open_and_fill(&cache, &key(&sc, &model_b)), "emptied");
        assert_eq!(
            open_and_fill(&cache, &key(&fewer_beams, &model_b)),
            "emptied"
        );
        // A fusion setting is not part of it either.
        let mut planner = mate_planner::PlannerConfig::default();
        planner.tolerance += 0.1;
        let same = Key::new(
            &fewer_beams,
            &crate::store::hash_file(&model_b).unwrap(),
            3,
            &planner,
            mate_sim::scoring::ORACLE_COST,
        )
        .unwrap();
        assert_eq!(same, key(&fewer_beams, &model_b));
        // Nor the link: it acts on the replies after the exchange.
        let lossy = fewer_beams
            .with_overrides("four.yaml", &["conditions.link.loss=0.3".parse().unwrap()])
            .unwrap();
        assert_eq!(key(&lossy, &model_b), key(&fewer_beams, &model_b));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn floats_and_their_xor_with_a_base_round_trip_bit_for_bit() {
        let v = [0.0f32, -0.0, 1.5, f32::MIN_POSITIVE, 1e-40, 3.0e38, 0.125];
        let base = [0.0f32, 0.0, 1.5, 2.0, 1e-40, -1.0, 7.0];
        for b in [None, Some(&base[..])] {
            let mut bytes = Vec::new();
            put_floats(&mut bytes, &v, b);
            let back = get_floats(&mut bytes.as_slice(), v.len(), b).unwrap();
            let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&back), bits(&v));
        }
    }
}
