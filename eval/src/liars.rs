//! `coordinator eval --compare-liars K1,K2,… --lie MODES`: lying peers ([`mate_exchange::lie`])
//! against today's fusion (the `mate` planner's rule), the robust fusion
//! (`robust-waypoint-mean`, with each `--robust` parameter set) and the ego's own map, paired
//! on the same instances. Per family it first runs the plain evaluation into
//! `OUT/liars/plain/` (which fills or replays the exchange cache), then replays the cache once
//! more and, per instance at the largest n_com, makes each liar's reply the lie of every
//! (mode, K), fuses and scores top-1. The lie acts on what the liar sends, so it is applied
//! before the reply encoding (`--reply-encoding`), as `Vehicle::answer` does. Writes
//! `OUT/liars/<family>.md|csv`.
//!
//! Which vehicles lie is [`Lies::slots`]: the same for every planner, so instances pair. K = 0
//! is the plain evaluation's `mate` and `ego-only` at the largest n_com, instance by instance
//! (a test checks it).

use super::cache::CachedInstance;
use super::exchange::{Exchange, PeerReplies};
use super::planner::Planner;
use super::record::ReplyTally;
use super::report::{Table, change, mcnemar_p, p_value, pct};
use super::{EvalOptions, Stop, evaluate};
use crate::error::{At, EvalError, OnFile, Result};
use mate_exchange::FusionSpec;
use mate_exchange::lie::{self, FirstReplies, LieKey, LieMode, Lies};
use mate_planner::fusion::{RobustParams, consistent};
use mate_planner::{FusionRule, Reply};
use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What the comparison varies.
#[derive(Clone, Debug)]
pub struct LiarSpec {
    /// Numbers of liars; 0 is the honest baseline (run once, whatever the modes).
    pub counts: Vec<usize>,
    pub modes: Vec<LieMode>,
    /// The robust fusion's parameters to measure, each a column group.
    pub robust: Vec<RobustParams>,
}

impl LiarSpec {
    /// The points of the table: K = 0 once, then every mode × K > 0.
    fn points(&self) -> Vec<Option<Lies>> {
        let mut out = Vec::new();
        if self.counts.contains(&0) {
            out.push(None);
        }
        for &mode in &self.modes {
            for &liars in self.counts.iter().filter(|&&k| k > 0) {
                out.push(Some(Lies { liars, mode }));
            }
        }
        out
    }
}

/// One family's outcomes, instance by instance at the largest n_com (every vector in the
/// same instance order).
pub struct FamilyLiars {
    pub family: String,
    pub n_com: usize,
    pub ego_only: Vec<bool>,
    pub points: Vec<PointOutcomes>,
    /// The robust parameter sets of the columns after today's fusion.
    pub robust: Vec<RobustParams>,
    pub today: FusionRule,
}

/// One (mode, K): per fusion (today's, then each robust set) the top-1 of every instance.
pub struct PointOutcomes {
    pub lies: Option<Lies>,
    pub top1: Vec<Vec<bool>>,
    /// Instances where a liar's reply reached the ego.
    pub liar_heard: u64,
    /// Per robust set: (honest replies kept, honest replies, liars' kept, liars' replies).
    pub gate: Vec<[u64; 4]>,
}

/// Runs the comparison on every family of `opts` and writes the tables.
pub fn run(
    opts: &EvalOptions,
    spec: &LiarSpec,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<FamilyLiars>> {
    let mut plain = opts.clone();
    plain.out = opts.out.join("liars").join("plain");
    if plain.cache.is_none() {
        return Err(EvalError::Unsupported(
            "--compare-liars replays the exchange cache: drop --no-cache".into(),
        ));
    }
    progress("liars: the plain evaluation first (it fills or replays the exchange cache)");
    evaluate(&plain, stop, progress)?;
    let mut out = Vec::new();
    for path in &opts.scenarios {
        let (engine, seeds, cache) = super::engine_for(&plain, path, progress)?;
        progress(&format!(
            "{}: liars over {} episodes from the exchange cache",
            engine.scenario.name,
            seeds.len()
        ));
        let f = family(&engine, &seeds, &cache, spec, opts.threads, stop)?;
        write_family(&opts.out.join("liars"), &f)?;
        out.push(f);
    }
    Ok(out)
}

/// Every episode of `seeds` replayed from `cache`, on `threads` threads.
fn family(
    engine: &super::Engine,
    seeds: &[u64],
    cache: &super::cache::Cache,
    spec: &LiarSpec,
    threads: usize,
    stop: &Stop,
) -> Result<FamilyLiars> {
    let points = spec.points();
    let next = AtomicUsize::new(0);
    let mut episodes: Vec<(u64, Episode)> = Vec::new();
    std::thread::scope(|scope| -> Result<()> {
        let mut workers = Vec::new();
        for _ in 0..threads.max(1) {
            workers.push(scope.spawn(|| -> Result<Vec<(u64, Episode)>> {
                let mut done = Vec::new();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&seed) = seeds.get(i) else { break };
                    if stop() {
                        return Err(EvalError::Stopped);
                    }
                    // The plain evaluation runs its first seed in full, for the picture,
                    // without writing it to the cache.
                    if !cache.has(seed) {
                        super::cached_episode(engine, seed, Some(cache), stop)?;
                    }
                    let mut entry = cache.reader(seed)?.ok_or_else(|| EvalError::Contents {
                        path: cache.dir().to_owned(),
                        what: format!("seed {seed} is not in this exchange cache"),
                    })?;
                    let e = episode(engine, seed, &mut entry, &points, &spec.robust)
                        .at(|| format!("seed {seed}"))?;
                    done.push((seed, e));
                }
                Ok(done)
            }));
        }
        for w in workers {
            let done = w.join().unwrap_or_else(|p| std::panic::resume_unwind(p))?;
            episodes.extend(done);
        }
        Ok(())
    })?;
    episodes.sort_by_key(|(seed, _)| *seed);
    let rules = 1 + spec.robust.len();
    let mut f = FamilyLiars {
        family: engine.scenario.name.clone(),
        n_com: engine.sweep.last().copied().unwrap_or(0),
        ego_only: Vec::new(),
        points: points
            .iter()
            .map(|&lies| PointOutcomes {
                lies,
                top1: vec![Vec::new(); rules],
                liar_heard: 0,
                gate: vec![[0; 4]; spec.robust.len()],
            })
            .collect(),
        robust: spec.robust.clone(),
        today: engine.config().planner.rule,
    };
    for (_, e) in episodes {
        f.ego_only.extend(e.ego_only);
        for (p, q) in f.points.iter_mut().zip(e.points) {
            for (a, b) in p.top1.iter_mut().zip(q.top1) {
                a.extend(b);
            }
            p.liar_heard += q.liar_heard;
            for (a, b) in p.gate.iter_mut().zip(q.gate) {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
            }
        }
    }
    Ok(f)
}

/// One episode's outcomes, as [`FamilyLiars`] holds them.
struct Episode {
    ego_only: Vec<bool>,
    points: Vec<PointOutcomes>,
}

fn episode(
    engine: &super::Engine,
    seed: u64,
    entry: &mut super::cache::EntryReader,
    points: &[Option<Lies>],
    robust: &[RobustParams],
) -> Result<Episode> {
    let cfg = engine.config();
    let pool = Lies::pool(&engine.scenario);
    let today = Planner::Mate.fusion(cfg);
    let robust_with = |robust| FusionSpec {
        robust,
        ..FusionSpec::new(FusionRule::RobustWaypointMean, today.tolerance)
    };
    let mut out = Episode {
        ego_only: Vec::new(),
        points: points
            .iter()
            .map(|&lies| PointOutcomes {
                lies,
                top1: vec![Vec::new(); 1 + robust.len()],
                liar_heard: 0,
                gate: vec![[0; 4]; robust.len()],
            })
            .collect(),
    };
    // A replaying liar's first reply to each ego, by liar slot.
    let mut first: HashMap<usize, FirstReplies<PeerReplies>> = HashMap::new();
    let mut tally = ReplyTally::default();
    engine.replay_exchanges(seed, entry, &mut |c: &CachedInstance, sizes: &[usize]| {
        let ex = &c.exchange;
        let size = sizes.last().copied().unwrap_or(0);
        if c.slot >= size {
            return Ok(());
        }
        let heard = ex.heard(size);
        for p in &ex.peers {
            let told = first.entry(p.slot).or_default();
            told.remember(ex.slot as u32, || p.clone());
        }
        let top1 = |ranking: &[usize]| ranking.first().is_some_and(|&i| c.truth.collides[i]);
        let own = ex.contributions(Planner::EgoOnly, heard);
        let ego = today.plan(&own)?;
        out.ego_only.push(top1(&ego.ranking));
        for (point, &lies) in out.points.iter_mut().zip(points) {
            let liars: Vec<usize> = lies
                .map(|l| {
                    l.slots(seed, pool)
                        .into_iter()
                        .map(|s| s as usize)
                        .collect()
                })
                .unwrap_or_default();
            let lied = match lies {
                Some(l) if !liars.is_empty() => {
                    Cow::Owned(lie_exchange(ex, l.mode, &liars, seed, c.frame, &first)?)
                }
                _ => Cow::Borrowed(ex),
            };
            let received = engine.as_received(&lied, c.frame, &mut tally)?;
            let contributions = received.contributions(Planner::Mate, heard);
            let is_liar: Vec<bool> = contributions
                .iter()
                .map(|k| k.slot != ex.slot && liars.contains(&k.slot))
                .collect();
            point.liar_heard += is_liar.iter().any(|&l| l) as u64;
            let p = today.plan(&contributions)?;
            point.top1[0].push(top1(&p.ranking));
            for (j, &params) in robust.iter().enumerate() {
                let p = robust_with(params).plan(&contributions)?;
                point.top1[1 + j].push(top1(&p.ranking));
                let keep = consistent(params, &contributions);
                let g = &mut point.gate[j];
                for (&kept, &liar) in keep.iter().zip(&is_liar).skip(1) {
                    let at = if liar { 2 } else { 0 };
                    g[at] += kept as u64;
                    g[at + 1] += 1;
                }
            }
        }
        Ok(())
    })?;
    Ok(out)
}

/// `ex` with the replies of the peers in `liars` made lies of `mode` (every self-exclusion
/// mode and the perfect forecast's alike); `first` holds each liar's first reply to each ego.
fn lie_exchange(
    ex: &Exchange,
    mode: LieMode,
    liars: &[usize],
    seed: u64,
    frame: usize,
    first: &HashMap<usize, FirstReplies<PeerReplies>>,
) -> Result<Exchange> {
    let mut out = ex.clone();
    for p in out.peers.iter_mut().filter(|p| liars.contains(&p.slot)) {
        let key = LieKey {
            seed,
            frame: frame as u32,
            liar: p.slot as u32,
            ego: ex.slot as u32,
        };
        let older = first.get(&p.slot).and_then(|f| f.get(ex.slot as u32));
        let told = |reply: &Reply, older: Option<&Reply>| -> Result<Reply> {
            let (n, w) = (reply.candidates(), reply.waypoints());
            let (mut c, mut u) = reply.clone().into_parts();
            lie::lie(
                mode,
                key,
                &mut c,
                &mut u,
                older.map(|o| (o.cost(), o.entropy())),
            );
            Ok(Reply::from_parts(n, w, c, u)?)
        };
        p.forecast.footprint = told(&p.forecast.footprint, older.map(|o| &o.forecast.footprint))?;
        p.forecast.off = told(&p.forecast.off, older.map(|o| &o.forecast.off))?;
        p.perfect = told(&p.perfect, older.map(|o| &o.perfect))?;
    }
    Ok(out)
}

/// Instances where only `a` collides, and where only `b` does.
fn split(a: &[bool], b: &[bool]) -> (u64, u64) {
    a.iter().zip(b).fold((0, 0), |(x, y), (&a, &b)| {
        (x + (a && !b) as u64, y + (b && !a) as u64)
    })
}

fn rate(v: &[bool]) -> f64 {
    v.iter().filter(|&&x| x).count() as f64 / v.len().max(1) as f64
}

/// A column label for robust set `p` (just "robust" for the default).
fn robust_name(p: &RobustParams) -> String {
    if *p == RobustParams::DEFAULT {
        "robust".into()
    } else {
        format!("robust({p})")
    }
}

/// One row per (mode, K): the liars' reach, ego-only's top-1, and per fusion its top-1 with
/// the paired change against ego-only (relative %, the discordant split, exact McNemar p);
/// per robust set also against today's fusion, and the share of honest and lying replies its
/// gate kept.
pub fn table(f: &FamilyLiars) -> Table {
    let mut head: Vec<String> = [
        "lie",
        "liars",
        "instances",
        "liar heard %",
        "ego-only top-1",
    ]
    .map(String::from)
    .to_vec();
    let names: Vec<String> = std::iter::once(f.today.name().to_string())
        .chain(f.robust.iter().map(robust_name))
        .collect();
    for n in &names {
        head.extend([
            format!("{n} top-1"),
            "Δ vs ego-only %".into(),
            "only it / only ego".into(),
            "McNemar p".into(),
        ]);
    }
    for n in names.iter().skip(1) {
        head.extend([
            format!("{n} Δ vs {} %", f.today.name()),
            "only it / only today".into(),
            "McNemar p".into(),
            "honest kept %".into(),
            "liars kept %".into(),
        ]);
    }
    let mut t = Table::with_head(head);
    let ego = rate(&f.ego_only);
    for p in &f.points {
        let n = f.ego_only.len();
        let mut cells = vec![
            p.lies.map_or("none".into(), |l| l.mode.to_string()),
            p.lies.map_or(0, |l| l.liars).to_string(),
            n.to_string(),
            pct(p.liar_heard as f64 / n.max(1) as f64),
            pct(ego),
        ];
        for top1 in &p.top1 {
            let (only_it, only_ego) = split(top1, &f.ego_only);
            cells.extend([
                pct(rate(top1)),
                change(rate(top1), ego),
                format!("{only_it} / {only_ego}"),
                p_value(mcnemar_p(only_it, only_ego)),
            ]);
        }
        let today = &p.top1[0];
        for (top1, g) in p.top1.iter().skip(1).zip(&p.gate) {
            let (only_it, only_today) = split(top1, today);
            let share = |kept: u64, all: u64| {
                if all == 0 {
                    "–".into()
                } else {
                    pct(kept as f64 / all as f64)
                }
            };
            cells.extend([
                change(rate(top1), rate(today)),
                format!("{only_it} / {only_today}"),
                p_value(mcnemar_p(only_it, only_today)),
                share(g[0], g[1]),
                share(g[2], g[3]),
            ]);
        }
        t.push(cells);
    }
    t
}

fn write_family(dir: &Path, f: &FamilyLiars) -> Result<()> {
    std::fs::create_dir_all(dir).on_file("creating", dir)?;
    let t = table(f);
    for (ext, text) in [("md", t.markdown()), ("csv", t.csv())] {
        let p = dir.join(format!("{}.{ext}", f.family));
        std::fs::write(&p, text).on_file("writing", &p)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::tests::four_cars;
    use mate_sim::scoring::ORACLE_COST;
    use std::ops::ControlFlow;

    #[test]
    fn no_liars_reproduce_the_plain_figures_and_lies_pair_on_the_same_instances() {
        let (sc, engine) = four_cars(vec![1, 3]);
        let dir = std::env::temp_dir().join(format!("mate-liars-{}", std::process::id()));
        let planner = &engine.config().planner;
        let key = crate::cache::Key::new(&sc, "model", 3, planner, ORACLE_COST).unwrap();
        let (cache, _) = crate::cache::Cache::open(&dir, &key).unwrap();
        let seeds = [7u64, 8];
        let mut plain = Vec::new();
        for &seed in &seeds {
            let mut w = cache.writer(seed).unwrap();
            let rec = engine
                .run(seed, &mut |i| {
                    w.add(i).unwrap();
                    ControlFlow::Continue(())
                })
                .unwrap();
            w.finish(&rec.confusion).unwrap();
            plain.push(rec);
        }
        let spec = LiarSpec {
            counts: vec![0, 1, 3],
            modes: LieMode::ALL.to_vec(),
            robust: vec![RobustParams::DEFAULT, RobustParams::OFF],
        };
        let f = family(&engine, &seeds, &cache, &spec, 2, &|| false).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        let last = engine.sweep.len() - 1;
        let of = |p: Planner| -> Vec<bool> {
            plain
                .iter()
                .flat_map(|r| &r.instances)
                .filter_map(|i| Some(i.outcome(last, p)?.top1))
                .collect()
        };
        assert!(!f.ego_only.is_empty());
        assert_eq!(f.ego_only, of(Planner::EgoOnly));
        assert_eq!(f.points.len(), 1 + 4 * 2);
        let honest = &f.points[0];
        assert!(honest.lies.is_none() && honest.liar_heard == 0);
        assert_eq!(
            honest.top1[0],
            of(Planner::Mate),
            "K = 0 is the plain table's mate"
        );
        // Without gate and floor the robust rule is today's, with or without liars.
        for p in &f.points {
            assert_eq!(p.top1[0], p.top1[2], "{:?}", p.lies);
            assert_eq!(p.top1[0].len(), f.ego_only.len());
        }
        // Three liars of the four cars' three slots: every reply an ego hears is a lie.
        let all_free = f
            .points
            .iter()
            .find(|p| {
                p.lies
                    == Some(Lies {
                        liars: 3,
                        mode: LieMode::Free,
                    })
            })
            .unwrap();
        assert!(all_free.liar_heard > 0);
        assert_eq!(all_free.gate[0][1], 0, "no honest replies");
        let t = table(&f);
        assert_eq!(t.markdown().lines().count(), 2 + f.points.len());
    }
}
