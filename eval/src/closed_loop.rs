//! `coordinator eval --closed-loop OTHERS`: every family's suite driven closed-loop by every
//! [`Driver`] at every n_com of its sweep ([`super::drive`]). One [`DriveEpisode`] per seed
//! goes to `OUT/closed-loop-<others>/<family>/episodes.jsonl` as it finishes (resumable, as
//! the open-loop store, [`super::store`]); then the tables (`drive.md|csv`: every planner at
//! every n_com; `paired.md|csv`: `mate` against each other planner on the same drivers at the
//! largest n_com), the plots (`success_vs_ncom.png`, `at_fault_vs_ncom.png`) and the first
//! seed driven by `mate` at the largest n_com (`paths.png`, [`super::paths`]).

use super::drive::{DriveRun, Driver};
use super::planner::Planner;
use super::plot::{CollisionChart, Series, n_com_label};
use super::report::{Table, mcnemar_p};
use super::store::{self, Record, Store};
use super::{EvalOptions, Interrupted, Stop};
use crate::error::{At, EvalError, OnFile, Result};
use mate_sim::drive::{Others, Outcome, Summary, summary};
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
    pub others: Others,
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
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DriveRow {
    pub n_com: usize,
    pub driver: Driver,
    pub summary: Summary,
    /// Others that collided with one another, over all episodes.
    pub background_collisions: usize,
}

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
}

/// Drives every family of `opts` with the others behaving as `others`; writes
/// `OUT/closed-loop-<others>/<family>/`. Once `stop` holds it returns [`Interrupted`], every
/// finished seed kept.
pub fn evaluate(
    opts: &EvalOptions,
    others: Others,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<FamilyDrive>> {
    let model_hash = store::hash_file(&opts.model)?;
    let mut results = Vec::new();
    for path in &opts.scenarios {
        let (sc, seeds, engine) = super::family_engine(opts, path)?;
        let dir = opts
            .out
            .join(format!("closed-loop-{others}"))
            .join(&sc.name);
        let header = store::Header {
            closed_loop: Some(others),
            drivers: Driver::ALL.to_vec(),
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
        let drive_seed = |seed: u64| -> Result<DriveEpisode> {
            let started = Instant::now();
            let mut runs = Vec::new();
            for &n in &engine.sweep {
                for driver in Driver::ALL {
                    if stop() {
                        return Err(EvalError::Stopped);
                    }
                    runs.push(engine.drive(seed, n, driver, others)?);
                }
            }
            Ok(DriveEpisode {
                seed,
                runs,
                seconds: started.elapsed().as_secs_f64(),
            })
        };
        let mut done = 0;
        super::in_parallel(&todo, opts.threads, stop, &drive_seed, &mut |record| {
            store.append(&record)?;
            done += 1;
            progress(&format!(
                "{} closed loop ({others}): seed {} done ({}/{}, {:.0} s)",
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
        let result = FamilyDrive::of(&sc.name, others, &engine.sweep, &store.records(&seeds)?);
        write_family(&dir, &result)?;
        if let (Some(&seed), Some(&n)) = (seeds.first(), engine.sweep.last()) {
            let (run, driven) = engine.drive_with_paths(seed, n, Driver::MATE, others)?;
            let base = mate_sim::GroundTruth::generate(&engine.scenario, seed)?;
            let drivers: Vec<usize> = run.outcomes.iter().map(|o| o.agent).collect();
            super::paths::driven_paths(
                &format!(
                    "{}: seed {seed} driven by mate at n_com = {n}, the others {others}",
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
    pub fn of(family: &str, others: Others, sweep: &[usize], records: &[DriveEpisode]) -> Self {
        let outcomes = |n: usize, d: Driver| -> Vec<(u64, &Outcome)> {
            records
                .iter()
                .flat_map(|r| {
                    r.runs
                        .iter()
                        .filter(move |run| run.n_com == n && run.driver == d)
                        .flat_map(move |run| run.outcomes.iter().map(move |o| (r.seed, o)))
                })
                .collect()
        };
        let rows = sweep
            .iter()
            .flat_map(|&n| Driver::ALL.into_iter().map(move |driver| (n, driver)))
            .map(|(n_com, driver)| {
                let list: Vec<Outcome> = outcomes(n_com, driver)
                    .into_iter()
                    .map(|(_, o)| o.clone())
                    .collect();
                DriveRow {
                    n_com,
                    driver,
                    summary: summary(&list),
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
        let mate = outcomes(largest, Driver::MATE);
        let paired = Driver::ALL
            .into_iter()
            .filter(|&d| d != Driver::MATE)
            .map(|other| {
                let theirs = outcomes(largest, other);
                let mut p = Paired {
                    n_com: largest,
                    other,
                    drivers: 0,
                    at_fault_only_mate: 0,
                    at_fault_only_other: 0,
                    success_only_mate: 0,
                    success_only_other: 0,
                };
                for (seed, a) in &mate {
                    let Some((_, b)) = theirs.iter().find(|(s, b)| s == seed && b.agent == a.agent)
                    else {
                        continue;
                    };
                    p.drivers += 1;
                    let fault = |o: &Outcome| o.collision.is_some_and(|c| c.at_fault);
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
                }
                p
            })
            .collect();
        Self {
            family: family.to_string(),
            others,
            seeds: [
                records.first().map_or(0, |r| r.seed),
                records.last().map_or(0, |r| r.seed),
            ],
            episodes: records.len(),
            rows,
            paired,
            seconds: records.iter().map(|r| r.seconds).sum(),
        }
    }

    fn row(&self, n_com: usize, driver: Driver) -> Option<&Summary> {
        self.rows
            .iter()
            .find(|r| r.n_com == n_com && r.driver == driver)
            .map(|r| &r.summary)
    }

    /// Every planner at every n_com, per driver and episode.
    pub fn drive_table(&self) -> Table {
        let mut t = Table::new(&[
            "n_com",
            "planner",
            "drivers",
            "collided %",
            "at fault %",
            "success %",
            "route completion %",
            "mean delay s",
            "TTC ≤ 1 s %",
            "hard brakes / driver",
            "mean max |jerk| m/s³",
            "others collided / episode",
        ]);
        for r in &self.rows {
            let s = &r.summary;
            t.push(vec![
                r.n_com.to_string(),
                r.driver.to_string(),
                s.drivers.to_string(),
                pct(s.collisions, s.drivers),
                pct(s.at_fault_collisions, s.drivers),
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
                    .filter(|r| r.driver == driver && r.summary.drivers > 0)
                    .map(|r| (r.n_com as f64, 100.0 * rate(&r.summary)))
                    .collect(),
            })
            .collect()
    }

    fn plot(&self, what: &str, rate: &dyn Fn(&Summary) -> f64, path: &Path) -> Result<()> {
        let chart = CollisionChart {
            caption: format!(
                "{}: closed loop, others {}: {what} vs n_com (seeds {}–{})",
                self.family, self.others, self.seeds[0], self.seeds[1]
            ),
            x_desc: "n_com (communicating vehicles)".into(),
            x_label: &n_com_label,
            x_labels: None,
            min_pad: 0.5,
        };
        chart.draw_series(&self.series(rate), &format!("{what} (%)"), path)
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
    for (name, table) in [("drive", r.drive_table()), ("paired", r.paired_table())] {
        write(&format!("{name}.md"), table.markdown())?;
        write(&format!("{name}.csv"), table.csv())?;
    }
    write("result.json", serde_json::to_string_pretty(r)?)?;
    r.plot(
        "success rate",
        &|s| rate(s.successes, s.drivers),
        &dir.join("success_vs_ncom.png"),
    )?;
    r.plot(
        "at-fault collision rate",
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
            },
        ];
        let f = FamilyDrive::of("two", Others::Reactive, &[2], &records);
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
        assert!(
            f.drive_table()
                .markdown()
                .contains("| 2 | mate | 3 | 66.7 | 33.3 | 33.3 |")
        );
    }
}
