//! Forecaster training samples from closed-loop episodes (`coordinator export --closed-loop`):
//! each episode as one planner's drivers drove it at one n_com ([`Engine::drive_with_paths`]),
//! in place of its ground truth, cut into samples by `mate_sim::export`'s own rules. In the
//! ground truth's samples every history is the recorded one; here a driver's history is one its
//! own plans made, and the reactive others' histories answer them.

use super::drive::{DriveRules, Driver};
use super::engine::Engine;
use super::{Result, Stop, in_parallel};
use mate_scenario::Scenario;
use mate_sim::GroundTruth;
use mate_sim::export::{ExportError, ExportOptions, ExportSummary, Source, export_from};
use serde_json::json;
use std::collections::HashMap;
use std::path::Path;

/// Who drives the exported episodes, and how.
#[derive(Clone, Copy)]
pub struct Drive<'a> {
    /// `engines[i]` drives the export's scenario i.
    pub engines: &'a [Engine],
    /// The stores' key of the engines' forecaster, for meta.json.
    pub forecaster: &'a str,
    pub driver: Driver,
    pub rules: DriveRules,
    /// Communicating vehicles; None: each family's largest n_com.
    pub n_com: Option<usize>,
    /// Episodes driven at once.
    pub threads: usize,
}

/// Writes `X.npy`, `Y.npy` and `meta.json` into `out` as `mate_sim::export::export` does, from
/// every episode of `opts` driven closed-loop as `drive` says; meta.json's `episodes_from`
/// says so.
pub fn export(
    scenarios: &[(String, Scenario)],
    drive: Drive<'_>,
    opts: &ExportOptions,
    out: &Path,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<ExportSummary> {
    let engines = drive.engines;
    let n_com: Vec<usize> = engines
        .iter()
        .map(|e| drive.n_com.or(e.sweep.last().copied()).unwrap_or(0))
        .collect();
    let describe = json!({
        "kind": "closed loop",
        "driver": drive.driver.name(),
        "others": drive.rules.others.name(),
        "route_rule": drive.rules.route,
        "n_com": n_com,
        "forecaster": drive.forecaster,
    });
    // Episodes are driven `threads` seeds at a time, ahead of the samples that need them.
    let last = opts.seed.saturating_add(opts.episodes as u64);
    let mut ready: HashMap<(usize, u64), GroundTruth> = HashMap::new();
    let truth = move |family: usize, sc: &Scenario, seed: u64| {
        if let Some(gt) = ready.remove(&(family, seed)) {
            return Ok(gt);
        }
        let batch: Vec<u64> = (seed..last.max(seed + 1))
            .take(drive.threads.max(1))
            .collect();
        let engine = &engines[family];
        let work = |s: u64| -> Result<(u64, GroundTruth)> {
            let (_, gt) = engine.drive_with_paths(s, n_com[family], drive.driver, drive.rules)?;
            Ok((s, gt))
        };
        in_parallel(&batch, drive.threads, stop, &work, &mut |(s, gt)| {
            ready.insert((family, s), gt);
            Ok(())
        })
        .map_err(|e| ExportError::Episode {
            file: sc.name.clone(),
            message: format!("{e:#}"),
        })?;
        // A stop cuts the batch short: the export keeps the episodes before this one.
        ready.remove(&(family, seed)).ok_or(ExportError::Stopped)
    };
    let source = Source {
        describe: Some(describe),
        truth: Box::new(truth),
    };
    Ok(export_from(scenarios, opts, out, stop, progress, source)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::tests::four_cars;
    use mate_sim::drive::Others;
    use mate_sim::sensors::Sensors;

    /// The samples `sim-server export` would cut from `gt`: ((seed, agent, frame), x bytes,
    /// y labels) in file order.
    type Cut = Vec<((u64, usize, usize), Vec<u8>, Vec<u8>)>;

    fn cut(gt: &GroundTruth, opts: &ExportOptions, seed: u64) -> Cut {
        let mut sensors = Sensors::new(&gt.sensors);
        let mut out = Vec::new();
        mate_sim::export::visit_episode(gt, &mut sensors, opts, seed, |s| {
            let x = s.input.iter().map(|&v| v as u8).collect();
            out.push(((seed, s.agent, s.frame), x, s.target.to_vec()));
            Ok::<_, ()>(())
        })
        .unwrap();
        out
    }

    #[test]
    fn the_samples_are_cut_from_the_episodes_as_driven() {
        let (sc, engine) = four_cars(vec![1, 3]);
        let dir = std::env::temp_dir().join(format!("mate-samples-{}", std::process::id()));
        let opts = ExportOptions {
            episodes: 2,
            seed: 7,
            stride: 2,
            ..ExportOptions::default()
        };
        let rules = DriveRules {
            others: Others::Reactive,
            ..DriveRules::default()
        };
        let drive = Drive {
            engines: std::slice::from_ref(&engine),
            forecaster: "fixed",
            driver: Driver::MATE,
            rules,
            n_com: None,
            threads: 2,
        };
        let scenarios = [("four.yaml".to_string(), sc.clone())];
        let summary = export(&scenarios, drive, &opts, &dir, &|| false, &mut |_| {}).unwrap();
        assert!(!summary.interrupted);

        let (x_file, y_file) = (
            std::fs::read(dir.join("X.npy")).unwrap(),
            std::fs::read(dir.join("Y.npy")).unwrap(),
        );
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(meta["episodes_from"]["driver"], "mate");
        assert_eq!(meta["episodes_from"]["others"], "reactive");
        assert_eq!(
            meta["episodes_from"]["n_com"],
            json!([3]),
            "the largest n_com"
        );

        let (mut driven, mut recorded) = (Vec::new(), Vec::new());
        for seed in [7, 8] {
            let (_, gt) = engine
                .drive_with_paths(seed, 3, Driver::MATE, rules)
                .unwrap();
            driven.extend(cut(&gt, &opts, seed));
            recorded.extend(cut(&GroundTruth::generate(&sc, seed).unwrap(), &opts, seed));
        }
        assert_eq!(summary.samples, driven.len());
        let xs: Vec<u8> = driven.iter().flat_map(|(_, x, _)| x.clone()).collect();
        let ys: Vec<u8> = driven.iter().flat_map(|(_, _, y)| y.clone()).collect();
        assert_eq!(
            &x_file[128..],
            &xs[..],
            "X.npy holds the driven episodes' inputs"
        );
        assert_eq!(&y_file[128..], &ys[..], "and Y.npy their futures");
        // The same vehicle and frame in both: the drivers' plans made other histories.
        let (mut both, mut differ) = (0, 0);
        for (key, x, y) in &driven {
            if let Some((_, gx, gy)) = recorded.iter().find(|(k, _, _)| k == key) {
                both += 1;
                differ += usize::from(x != gx || y != gy);
            }
        }
        assert!(both > 0 && differ > 0, "{differ} of {both} samples differ");
    }
}
