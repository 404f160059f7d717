//! `coordinator eval --sweep KEY=V1,V2,…`: the evaluation once per value of one scenario field,
//! each point a `--set KEY=V` with its own store in `OUT/conditions/<KEY>=<V>/`, all reading
//! and writing one exchange cache (`--cache`, default OUT). A field that acts after the
//! exchange, such as the link conditions, then costs a replay per point. Per family it writes
//! the largest n_com against the value, paired on the same instances:
//! `OUT/conditions/<family>/<KEY>.md|csv` and `<KEY>.png`.

use super::report::{FamilyResult, Table, change, mcnemar_p, p_value, pct};
use super::{EvalOptions, Planner, Stop, evaluate, plot};
use anyhow::{Context, Result};
use mate_scenario::Override;
use std::path::{Path, PathBuf};

/// One field and the values it takes, in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sweep {
    pub key: String,
    pub values: Vec<String>,
}

impl std::str::FromStr for Sweep {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("expected KEY=V1,V2,…, e.g. conditions.link.loss=0,0.3; got `{s}`");
        let (key, values) = s.split_once('=').ok_or_else(bad)?;
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).collect();
        if key.trim().is_empty() || values.iter().any(String::is_empty) {
            return Err(bad());
        }
        Ok(Self {
            key: key.trim().to_string(),
            values,
        })
    }
}

/// Where the point `KEY=value` keeps its stores and tables.
pub fn point_dir(out: &Path, key: &str, value: &str) -> PathBuf {
    out.join("conditions").join(format!("{key}={value}"))
}

/// One family's results, one per value of the sweep.
pub struct FamilySweep {
    pub family: String,
    pub points: Vec<(String, FamilyResult)>,
}

/// Runs every point of `sweep` (each resumable like a plain evaluation) and writes the sweep's
/// tables and plots.
pub fn run(
    opts: &EvalOptions,
    sweep: &Sweep,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<FamilySweep>> {
    let mut families: Vec<FamilySweep> = Vec::new();
    for value in &sweep.values {
        let mut point = opts.clone();
        point.out = point_dir(&opts.out, &sweep.key, value);
        // The link acts after the exchange, so its points share the cache; any other field is
        // part of the cache's key, and a shared cache would be emptied at every point.
        point.cache = match &opts.cache {
            Some(_) if !sweep.key.starts_with("conditions.link.") => Some(point.out.clone()),
            shared => shared.clone(),
        };
        point.sets.push(Override {
            key: sweep.key.clone(),
            value: value.clone(),
        });
        progress(&format!("sweep: {}={value}", sweep.key));
        for r in evaluate(&point, stop, progress)? {
            match families.iter_mut().find(|f| f.family == r.family) {
                Some(f) => f.points.push((value.clone(), r)),
                None => families.push(FamilySweep {
                    family: r.family.clone(),
                    points: vec![(value.clone(), r)],
                }),
            }
        }
    }
    for f in &families {
        write_family(&opts.out, &sweep.key, f)?;
    }
    Ok(families)
}

fn write_family(out: &Path, key: &str, f: &FamilySweep) -> Result<()> {
    let dir = out.join("conditions").join(&f.family);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let t = table(key, &f.points);
    for (ext, text) in [("md", t.markdown()), ("csv", t.csv())] {
        let p = dir.join(format!("{key}.{ext}"));
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    // Numeric values are plotted at their value, anything else at its position.
    let numeric: Option<Vec<f64>> = f.points.iter().map(|(v, _)| v.parse().ok()).collect();
    let xs = numeric.unwrap_or_else(|| (0..f.points.len()).map(|i| i as f64).collect());
    let points: Vec<(f64, &FamilyResult)> =
        xs.into_iter().zip(f.points.iter().map(|p| &p.1)).collect();
    plot::collision_vs_condition(&f.family, key, &points, &dir.join(format!("{key}.png")))
}

/// The largest n_com of each point: the replies that arrived and every reference's top-1, with
/// mate against the ego's own map on the same instances (the split and its McNemar p).
pub fn table(key: &str, points: &[(String, FamilyResult)]) -> Table {
    let (mate, ego) = (Planner::Mate, Planner::EgoOnly);
    let mut t = Table::new(&[
        key,
        "n_com",
        "instances",
        "replies/ego",
        "mate top-1",
        "ego-only top-1",
        "Δ vs ego-only %",
        "only with / only without exchange",
        "McNemar p",
        "perfect-forecast top-1",
        "oracle",
        "visible oracle",
    ]);
    for (value, r) in points {
        let Some(row) = r.rows.last() else { continue };
        t.push(vec![
            value.clone(),
            row.n_com.to_string(),
            row.instances.to_string(),
            format!("{:.1}", row.replies_per_instance),
            pct(row.top1[mate]),
            pct(row.top1[ego]),
            change(row.top1[mate], row.top1[ego]),
            format!("{} / {}", row.only_with_exchange, row.only_without_exchange),
            p_value(mcnemar_p(row.only_with_exchange, row.only_without_exchange)),
            pct(row.top1[Planner::PerfectForecast]),
            pct(row.oracle),
            pct(row.visible_oracle),
        ]);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sweep_is_a_key_and_its_values() {
        let s: Sweep = "conditions.link.loss = 0, 0.3,0.8".parse().unwrap();
        assert_eq!(s.key, "conditions.link.loss");
        assert_eq!(s.values, ["0", "0.3", "0.8"]);
        for bad in ["conditions.link.loss", "=0.3", "conditions.link.loss=0,,1"] {
            assert!(bad.parse::<Sweep>().is_err(), "{bad}");
        }
        assert_eq!(
            point_dir(Path::new("out"), &s.key, "0.3"),
            Path::new("out/conditions/conditions.link.loss=0.3")
        );
    }
}
