//! `coordinator eval --closed-loop OTHERS`: every family's suite driven closed-loop by every
//! [`Driver`] at every n_com of its sweep ([`super::drive`]). One [`DriveEpisode`] per seed
//! goes to `OUT/<rules>/<family>/episodes.jsonl` as it finishes (`closed-loop-<others>`, with
//! `-route-off` for the route ablation, [`DriveRules::dir_name`]; resumable, as
//! the open-loop store, [`super::store`]); then the tables (`drive.md|csv`: every planner at
//! every n_com; `paired.md|csv`: `mate` against each other planner on the same drivers at the
//! largest n_com), the plots (`score_vs_ncom.png`, `success_vs_ncom.png`,
//! `at_fault_vs_ncom.png`) and the first
//! seed driven by `mate` at the largest n_com (`paths.png`, [`super::paths`]).

use super::bootstrap;
use super::drive::{DriveRules, DriveRun, Driver, Sharing};
use super::planner::Planner;
use super::plot::{CollisionChart, Series, n_com_label};
use super::report::{Table, mcnemar_p};
use super::store::{self, Record, Store};
use super::{EvalOptions, Interrupted, Stop};
use crate::error::{At, EvalError, OnFile, Result};
use mate_sim::drive::{CollisionKind, Outcome, Summary, summary};
use plotters::style::RGBColor;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// One seed: every (n_com, planner) episode driven from it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriveEpisode {
    pub seed: u64,
    pub runs: Vec<DriveRun>,
    /// Wall time of all of them, seconds.
    pub seconds: f64,
    /// How many of their frames were stepped once for several planners (`Engine::drive_all`).
    #[serde(default)]
    pub sharing: Sharing,
}

impl DriveEpisode {
    /// Seed `seed` driven by every [`Driver`] at every n_com of `engine`'s sweep, the drivers
    /// of one n_com sharing their frames until their choices differ if `share_frames`
    /// (`Engine::drive_all`). Checks `stop` before each n_com.
    pub fn drive(
        engine: &super::Engine,
        seed: u64,
        rules: DriveRules,
        share_frames: bool,
        stop: &Stop,
    ) -> Result<DriveEpisode> {
        let started = Instant::now();
        let (mut runs, mut sharing) = (Vec::new(), Sharing::default());
        for &n in &engine.sweep {
            if stop() {
                return Err(EvalError::Stopped);
            }
            let groups: Vec<&[Driver]> = if share_frames {
                vec![&Driver::ALL]
            } else {
                Driver::ALL.iter().map(std::slice::from_ref).collect()
            };
            for drivers in groups {
                let (driven, shared) = engine.drive_all(seed, n, drivers, rules)?;
                runs.extend(driven);
                sharing += shared;
            }
        }
        Ok(DriveEpisode {
            seed,
            runs,
            seconds: started.elapsed().as_secs_f64(),
            sharing,
        })
    }
}

impl Record for DriveEpisode {
    fn seed(&self) -> u64 {
        self.seed
    }
}

/// One family's closed-loop figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FamilyDrive {
    pub family: String,
    /// The others' behaviour and the route rule (`others`, `route` in result.json).
    #[serde(flatten)]
    pub rules: DriveRules,
    /// First and last seed.
    pub seeds: [u64; 2],
    pub episodes: usize,
    /// By n_com, then in [`Driver::ALL`] order.
    pub rows: Vec<DriveRow>,
    /// `mate` against each other planner at the largest n_com.
    pub paired: Vec<Paired>,
    /// Sum of the episodes' wall times, seconds (the run's own wall time is shorter with
    /// threads).
    pub seconds: f64,
    /// Frames stepped against frames driven, over all episodes.
    pub sharing: Sharing,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DriveRow {
    pub n_com: usize,
    pub driver: Driver,
    #[serde(flatten)]
    pub figures: DriveFigures,
    /// Others that collided with one another, over all episodes.
    pub background_collisions: usize,
}

/// What a row of the tables says of a set of drivers, episode by episode: also what
/// `mate.summarize` gives for a policy driven from Python.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriveFigures {
    pub summary: Summary,
    /// 95 % interval of the mean driving score, resampling episodes ([`bootstrap`]).
    pub score_interval: Option<[f64; 2]>,
    /// The drivers' first collisions by class (their side of it), in [`KINDS`] order.
    pub kinds: [usize; KINDS.len()],
}

impl DriveFigures {
    /// The figures of the drivers' outcomes, one list per episode.
    pub fn of<'a>(episodes: &[impl AsRef<[&'a Outcome]>]) -> Self {
        let list: Vec<Outcome> = episodes
            .iter()
            .flat_map(|os| os.as_ref().iter().map(|&o| o.clone()))
            .collect();
        let scores: Vec<Vec<f64>> = episodes
            .iter()
            .map(|os| os.as_ref().iter().map(|o| o.score()).collect())
            .collect();
        DriveFigures {
            summary: summary(&list),
            score_interval: bootstrap::mean_interval(&scores),
            kinds: KINDS.map(|k| {
                list.iter()
                    .filter(|o| o.collision.is_some_and(|c| c.kind == k))
                    .count()
            }),
        }
    }
}

/// The collision classes in the order of the tables: the at-fault ones first.
pub const KINDS: [CollisionKind; 5] = [
    CollisionKind::ActiveFront,
    CollisionKind::StoppedTrack,
    CollisionKind::ActiveLateral,
    CollisionKind::ActiveRear,
    CollisionKind::StoppedEgo,
];

/// `mate` and `other` on the same drivers (seed, vehicle): in how many only one of them
/// collided at fault, and only one succeeded.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Paired {
    pub n_com: usize,
    pub other: Driver,
    pub drivers: usize,
    pub at_fault_only_mate: u64,
    pub at_fault_only_other: u64,
    pub success_only_mate: u64,
    pub success_only_other: u64,
    /// Mean over the drivers of mate's driving score minus the other's, and its 95 % interval
    /// resampling episodes.
    pub score_difference: f64,
    pub score_difference_interval: Option<[f64; 2]>,
}

impl Paired {
    /// `mate`'s and `other`'s outcomes, per seed, matched by seed and vehicle.
    fn of(
        other: Driver,
        n_com: usize,
        mate: &[(u64, Vec<&Outcome>)],
        theirs: &[(u64, Vec<&Outcome>)],
    ) -> Paired {
        let mut p = Paired {
            n_com,
            other,
            drivers: 0,
            at_fault_only_mate: 0,
            at_fault_only_other: 0,
            success_only_mate: 0,
            success_only_other: 0,
            score_difference: 0.0,
            score_difference_interval: None,
        };
        let fault = |o: &Outcome| o.collision.is_some_and(|c| c.at_fault);
        let mut differences = Vec::new();
        for (seed, ours) in mate {
            let Some((_, theirs)) = theirs.iter().find(|(s, _)| s == seed) else {
                continue;
            };
            let mut episode = Vec::new();
            for a in ours {
                let Some(b) = theirs.iter().find(|b| b.agent == a.agent) else {
                    continue;
                };
                p.drivers += 1;
                match (fault(a), fault(b)) {
                    (true, false) => p.at_fault_only_mate += 1,
                    (false, true) => p.at_fault_only_other += 1,
                    _ => {}
                }
                match (a.success, b.success) {
                    (true, false) => p.success_only_mate += 1,
                    (false, true) => p.success_only_other += 1,
                    _ => {}
                }
                episode.push(a.score() - b.score());
            }
            differences.push(episode);
        }
        if p.drivers > 0 {
            p.score_difference = differences.iter().flatten().sum::<f64>() / p.drivers as f64;
        }
        p.score_difference_interval = bootstrap::mean_interval(&differences);
        p
    }
}

/// Drives every family of `opts` by `rules`; writes `OUT/<rules' dir_name>/<family>/`. Once `stop` holds it returns [`Interrupted`], every
/// finished seed kept.
pub fn evaluate(
    opts: &EvalOptions,
    rules: DriveRules,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<FamilyDrive>> {
    let model_hash = opts.forecaster_key()?;
    let mut results = Vec::new();
    for path in &opts.scenarios {
        let (sc, seeds, engine) = super::family_engine(opts, path)?;
        let dir = opts.out.join(rules.dir_name()).join(&sc.name);
        let header = store::Header {
            closed_loop: Some(rules.others),
            route_rule: Some(rules.route),
            drivers: Driver::ALL.to_vec(),
            drive_rules: Some(store::DRIVE_RULES),
            reserving_rules: (rules.others == mate_sim::drive::Others::Reserving)
                .then_some(store::RESERVING_RULES),
            ..super::store_header(opts, path, &engine, &model_hash)?
        };
        let mut store: Store<DriveEpisode> = Store::open(&dir.join("episodes.jsonl"), &header)?;
        let todo: Vec<u64> = seeds.iter().copied().filter(|s| !store.has(*s)).collect();
        if todo.len() < seeds.len() {
            progress(&format!(
                "{}: {} of {} seeds already in {}, driving {}",
                sc.name,
                seeds.len() - todo.len(),
                seeds.len(),
                store.path().display(),
                todo.len()
            ));
        }
        let drive_seed =
            |seed: u64| DriveEpisode::drive(&engine, seed, rules, opts.share_frames, stop);
        let mut done = 0;
        super::in_parallel(&todo, opts.threads, stop, &drive_seed, &mut |record| {
            store.append(&record)?;
            done += 1;
            progress(&format!(
                "{} closed loop ({rules}): seed {} done ({}/{}, {:.0} s)",
                sc.name,
                record.seed,
                done,
                todo.len(),
                record.seconds
            ));
            Ok(())
        })
        .at(|| format!("{}: closed loop", sc.name))?;
        if stop() {
            return Err(Interrupted {
                family: sc.name.clone(),
                kept: seeds.iter().filter(|s| store.has(**s)).count(),
                of: seeds.len(),
                store: store.path().to_owned(),
            }
            .into());
        }
        let result = FamilyDrive::of(&sc.name, rules, &engine.sweep, &store.records(&seeds)?);
        write_family(&dir, &result)?;
        if let (Some(&seed), Some(&n)) = (seeds.first(), engine.sweep.last()) {
            let (run, driven) = engine.drive_with_paths(seed, n, Driver::MATE, rules)?;
            let base = mate_sim::GroundTruth::generate(&engine.scenario, seed)?;
            let drivers: Vec<usize> = run.outcomes.iter().map(|o| o.agent).collect();
            super::paths::driven_paths(
                &format!(
                    "{}: seed {seed} driven by mate at n_com = {n}, {rules}",
                    sc.name
                ),
                &base,
                &driven,
                &drivers,
                &run.outcomes,
                &dir.join("paths.png"),
            )?;
        }
        progress(&format!(
            "{}: closed-loop tables in {}",
            sc.name,
            dir.display()
        ));
        results.push(result);
    }
    Ok(results)
}

impl FamilyDrive {
    /// Aggregates `records` (one per seed) over the drivers of every (n_com, planner).
    pub fn of(family: &str, rules: DriveRules, sweep: &[usize], records: &[DriveEpisode]) -> Self {
        // Per seed, the outcomes of (n, d)'s drivers.
        let by_seed = |n: usize, d: Driver| -> Vec<(u64, Vec<&Outcome>)> {
            records
                .iter()
                .map(|r| {
                    let runs = r
                        .runs
                        .iter()
                        .filter(|run| run.n_com == n && run.driver == d);
                    (r.seed, runs.flat_map(|run| &run.outcomes).collect())
                })
                .collect()
        };
        let rows = sweep
            .iter()
            .flat_map(|&n| Driver::ALL.into_iter().map(move |driver| (n, driver)))
            .map(|(n_com, driver)| {
                let seeds = by_seed(n_com, driver);
                let episodes: Vec<&Vec<&Outcome>> = seeds.iter().map(|(_, os)| os).collect();
                DriveRow {
                    n_com,
                    driver,
                    figures: DriveFigures::of(&episodes),
                    background_collisions: records
                        .iter()
                        .flat_map(|r| &r.runs)
                        .filter(|run| run.n_com == n_com && run.driver == driver)
                        .map(|run| run.background_collisions)
                        .sum(),
                }
            })
            .collect();
        let largest = sweep.iter().copied().max().unwrap_or(0);
        let mate = by_seed(largest, Driver::MATE);
        let paired = Driver::ALL
            .into_iter()
            .filter(|&d| d != Driver::MATE)
            .map(|other| Paired::of(other, largest, &mate, &by_seed(largest, other)))
            .collect();
        Self {
            family: family.to_string(),
            rules,
            seeds: [
                records.first().map_or(0, |r| r.seed),
                records.last().map_or(0, |r| r.seed),
            ],
            episodes: records.len(),
            rows,
            paired,
            seconds: records.iter().map(|r| r.seconds).sum(),
            sharing: records.iter().fold(Sharing::default(), |mut sum, r| {
                sum += r.sharing;
                sum
            }),
        }
    }

    fn row(&self, n_com: usize, driver: Driver) -> Option<&Summary> {
        self.rows
            .iter()
            .find(|r| r.n_com == n_com && r.driver == driver)
            .map(|r| &r.figures.summary)
    }

    /// Its tables by the name of their files: `drive`, `paired`.
    pub fn tables(&self) -> [(&'static str, Table); 2] {
        [
            ("drive", self.drive_table()),
            ("paired", self.paired_table()),
        ]
    }

    /// Every planner at every n_com, per driver and episode.
    pub fn drive_table(&self) -> Table {
        let mut t = Table::new(&[
            "n_com",
            "planner",
            "drivers",
            "score",
            "score 95 % interval",
            "collided %",
            "at fault %",
            "front / stopped-track / lateral / rear / stopped-ego",
            "success %",
            "route completion %",
            "mean delay s",
            "TTC ≤ 1 s %",
            "hard brakes / driver",
            "mean max |jerk| m/s³",
            "others collided / episode",
        ]);
        for r in &self.rows {
            let s = &r.figures.summary;
            t.push(vec![
                r.n_com.to_string(),
                r.driver.to_string(),
                s.drivers.to_string(),
                score(s.drivers, s.mean_score),
                interval(r.figures.score_interval),
                pct(s.collisions, s.drivers),
                pct(s.at_fault_collisions, s.drivers),
                r.figures.kinds.map(|k| k.to_string()).join(" / "),
                pct(s.successes, s.drivers),
                format!("{:.1}", 100.0 * s.mean_route_completion),
                s.mean_delay_s.map_or("–".into(), |d| format!("{d:.2}")),
                pct(s.ttc_below_1s, s.drivers),
                if s.drivers == 0 {
                    "–".into()
                } else {
                    format!("{:.2}", s.hard_brakes as f64 / s.drivers as f64)
                },
                format!("{:.1}", s.mean_max_abs_jerk),
                format!(
                    "{:.2}",
                    r.background_collisions as f64 / self.episodes.max(1) as f64
                ),
            ]);
        }
        t
    }

    /// `mate` against every other planner on the same drivers at the largest n_com, with the
    /// exact McNemar p on the drivers where only one of the two collided at fault (succeeded).
    pub fn paired_table(&self) -> Table {
        let mut t = Table::new(&[
            "n_com",
            "mate vs",
            "drivers",
            "at fault: mate %",
            "it %",
            "only mate / only it",
            "McNemar p",
            "success: mate %",
            "it %",
            "only mate / only it",
            "McNemar p",
            "score: mate",
            "it",
            "mate − it",
            "95 % interval",
        ]);
        for p in &self.paired {
            let (Some(mate), Some(other)) =
                (self.row(p.n_com, Driver::MATE), self.row(p.n_com, p.other))
            else {
                continue;
            };
            t.push(vec![
                p.n_com.to_string(),
                p.other.to_string(),
                p.drivers.to_string(),
                pct(mate.at_fault_collisions, mate.drivers),
                pct(other.at_fault_collisions, other.drivers),
                format!("{} / {}", p.at_fault_only_mate, p.at_fault_only_other),
                p_value(p.at_fault_only_mate, p.at_fault_only_other),
                pct(mate.successes, mate.drivers),
                pct(other.successes, other.drivers),
                format!("{} / {}", p.success_only_mate, p.success_only_other),
                p_value(p.success_only_mate, p.success_only_other),
                score(mate.drivers, mate.mean_score),
                score(other.drivers, other.mean_score),
                score(p.drivers, p.score_difference),
                interval(p.score_difference_interval),
            ]);
        }
        t
    }

    /// One line per planner of `rate` (in %) against n_com.
    fn series(&self, rate: &dyn Fn(&Summary) -> f64) -> Vec<Series> {
        let colors = [
            (Driver::MATE, RGBColor(214, 39, 40), false),
            (
                Driver::Planner(Planner::PaperEq6),
                RGBColor(255, 127, 14),
                false,
            ),
            (
                Driver::Planner(Planner::EgoOnly),
                RGBColor(31, 119, 180),
                false,
            ),
            (
                Driver::Planner(Planner::PerfectForecast),
                RGBColor(44, 160, 44),
                false,
            ),
            (
                Driver::Planner(Planner::KeepSpeed),
                RGBColor(148, 103, 189),
                false,
            ),
            (Driver::Oracle, RGBColor(0, 0, 0), true),
        ];
        colors
            .into_iter()
            .map(|(driver, color, dashed)| Series {
                name: driver.to_string(),
                color,
                dashed,
                points: self
                    .rows
                    .iter()
                    .filter(|r| r.driver == driver && r.figures.summary.drivers > 0)
                    .map(|r| (r.n_com as f64, 100.0 * rate(&r.figures.summary)))
                    .collect(),
            })
            .collect()
    }

    /// `what` (its axis `y_desc`, the value × 100) against n_com, one line per planner.
    fn plot(
        &self,
        what: &str,
        y_desc: &str,
        rate: &dyn Fn(&Summary) -> f64,
        path: &Path,
    ) -> Result<()> {
        let chart = CollisionChart {
            caption: format!(
                "{}: closed loop, {}: {what} vs n_com (seeds {}–{})",
                self.family, self.rules, self.seeds[0], self.seeds[1]
            ),
            x_desc: "n_com (communicating vehicles)".into(),
            x_label: &n_com_label,
            x_labels: None,
            min_pad: 0.5,
        };
        chart.draw_series(&self.series(rate), y_desc, path)
    }
}

fn rate(count: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        count as f64 / of as f64
    }
}

fn pct(count: usize, of: usize) -> String {
    if of == 0 {
        "–".into()
    } else {
        format!("{:.1}", 100.0 * rate(count, of))
    }
}

/// A mean driving score, to three places ("–" over no driver).
fn score(drivers: usize, mean: f64) -> String {
    if drivers == 0 {
        "–".into()
    } else {
        format!("{mean:.3}")
    }
}

fn interval(i: Option<[f64; 2]>) -> String {
    i.map_or("–".into(), |[lo, hi]| format!("[{lo:.3}, {hi:.3}]"))
}

fn p_value(b: u64, c: u64) -> String {
    let p = mcnemar_p(b, c);
    if p < 0.001 {
        "<0.001".into()
    } else {
        format!("{p:.3}")
    }
}

fn write_family(dir: &Path, r: &FamilyDrive) -> Result<()> {
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).on_file("writing", &p)
    };
    for (name, table) in r.tables() {
        write(&format!("{name}.md"), table.markdown())?;
        write(&format!("{name}.csv"), table.csv())?;
    }
    write("result.json", serde_json::to_string_pretty(r)?)?;
    r.plot(
        "driving score",
        "mean driving score (× 100)",
        &|s| s.mean_score,
        &dir.join("score_vs_ncom.png"),
    )?;
    r.plot(
        "success rate",
        "success rate (%)",
        &|s| rate(s.successes, s.drivers),
        &dir.join("success_vs_ncom.png"),
    )?;
    r.plot(
        "at-fault collision rate",
        "at-fault collision rate (%)",
        &|s| rate(s.at_fault_collisions, s.drivers),
        &dir.join("at_fault_vs_ncom.png"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_sim::drive::{Collision, Comfort};

    fn outcome(agent: usize, at_fault: Option<bool>, success: bool) -> Outcome {
        Outcome {
            agent,
            collision: at_fault.map(|at_fault| Collision {
                time_s: 3.0,
                other: 9,
                kind: if at_fault {
                    CollisionKind::ActiveFront
                } else {
                    CollisionKind::ActiveRear
                },
                at_fault,
            }),
            success,
            route_completion: if success { 1.0 } else { 0.5 },
            time_to_goal_s: success.then_some(12.0),
            gt_arrival_s: Some(11.0),
            min_ttc_s: None,
            comfort: Comfort::default(),
        }
    }

    fn run(driver: Driver, outcomes: Vec<Outcome>) -> DriveRun {
        DriveRun {
            n_com: 2,
            driver,
            outcomes,
            background_collisions: 0,
        }
    }

    #[test]
    fn drivers_are_paired_by_seed_and_vehicle() {
        let records = vec![
            DriveEpisode {
                seed: 0,
                runs: vec![
                    run(
                        Driver::MATE,
                        vec![outcome(1, None, true), outcome(2, Some(true), false)],
                    ),
                    run(
                        Driver::Planner(Planner::EgoOnly),
                        vec![outcome(1, Some(true), false), outcome(2, Some(true), false)],
                    ),
                ],
                seconds: 1.0,
                sharing: Sharing::default(),
            },
            DriveEpisode {
                seed: 1,
                runs: vec![
                    run(Driver::MATE, vec![outcome(1, Some(false), false)]),
                    run(
                        Driver::Planner(Planner::EgoOnly),
                        vec![outcome(1, None, true)],
                    ),
                ],
                seconds: 2.0,
                sharing: Sharing::default(),
            },
        ];
        let f = FamilyDrive::of("two", DriveRules::default(), &[2], &records);
        let mate = f.row(2, Driver::MATE).unwrap();
        assert_eq!(
            (
                mate.drivers,
                mate.collisions,
                mate.at_fault_collisions,
                mate.successes
            ),
            (3, 2, 1, 1)
        );
        let vs = f
            .paired
            .iter()
            .find(|p| p.other == Driver::Planner(Planner::EgoOnly))
            .unwrap();
        assert_eq!(vs.drivers, 3);
        assert_eq!((vs.at_fault_only_mate, vs.at_fault_only_other), (0, 1));
        assert_eq!((vs.success_only_mate, vs.success_only_other), (1, 1));
        // A planner that did not run pairs with nobody and has an empty row.
        let oracle = f.paired.iter().find(|p| p.other == Driver::Oracle).unwrap();
        assert_eq!(oracle.drivers, 0);
        assert_eq!(f.row(2, Driver::Oracle).unwrap().drivers, 0);
        assert_eq!(f.seconds, 3.0);
        // Scores: the clean success 1, the at-fault crash 0, the one hit from behind at half
        // way (5 · 0.5 + 5 + 2) / 12; ego-only's clean success in seed 1 against it. Resampling
        // the two seeds gives means of 1/2 (seed 0 twice), 1.79/3 or 0.79 (seed 1 twice).
        let hit_behind = (5.0 * 0.5 + 5.0 + 2.0) / 12.0;
        assert!((mate.mean_score - (1.0 + hit_behind) / 3.0).abs() < 1e-12);
        assert!((vs.score_difference - (1.0 + 0.0 + hit_behind - 1.0) / 3.0).abs() < 1e-12);
        let table = f.drive_table().markdown();
        assert!(
            table.contains(
                "| 2 | mate | 3 | 0.597 | [0.500, 0.792] | 66.7 | 33.3 | 1 / 0 / 0 / 1 / 0 | 33.3 |"
            ),
            "{table}"
        );
    }
}
