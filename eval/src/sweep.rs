//! `coordinator eval --sweep KEY=V1,V2,…`: the evaluation once per value of one scenario field,
//! each point a `--set KEY=V` with its own store in `OUT/conditions/<KEY>=<V>/`, all reading
//! and writing one exchange cache (`--cache`, default OUT), where each set of inputs has its
//! own entries. A field that acts after the exchange, such as the link conditions, and a point
//! that equals a run already cached (the ideal value) then cost a replay. Per family it writes
//! the largest n_com against the value, paired on the same instances:
//! `OUT/conditions/<family>/<KEY>.md|csv` and `<KEY>.png`.
//!
//! Several `--sweep` flags with as many values each vary together (a [`Joint`] sweep): point i
//! sets every key's i-th value, e.g. position and heading noise as one level of positioning.
//! Its points are `OUT/conditions/<KEY1>=<V1>,<KEY2>=<V2>/` and its tables `<KEY1>+<KEY2>.*`.

use super::report::{FamilyResult, Table, change, mcnemar_p, p_value, pct};
use super::{EvalOptions, Planner, Stop, evaluate, plot};
use crate::error::{OnFile, Result};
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

/// One or more fields varied together, point by point.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Joint {
    parts: Vec<Sweep>,
}

impl Joint {
    /// The sweeps of every `--sweep` flag, which must have as many values each.
    pub fn new(parts: Vec<Sweep>) -> Result<Self, String> {
        let Some(first) = parts.first() else {
            return Err("no --sweep given".into());
        };
        if let Some(other) = parts.iter().find(|p| p.values.len() != first.values.len()) {
            return Err(format!(
                "--sweep {} has {} values and --sweep {} has {}; sweeps given together vary \
                 together and need as many values each",
                first.key,
                first.values.len(),
                other.key,
                other.values.len()
            ));
        }
        Ok(Self { parts })
    }

    /// The name of the tables: the keys joined by `+`.
    pub fn name(&self) -> String {
        self.keys().join("+")
    }

    /// The name for a reader: the keys after the first written without the prefix they share
    /// with it, e.g. `conditions.pose_noise.sigma_m / sigma_deg`.
    pub fn title(&self) -> String {
        let keys = self.keys();
        let first = keys[0];
        let prefix = first.rfind('.').map_or("", |i| &first[..=i]);
        let rest = keys[1..]
            .iter()
            .map(|k| k.strip_prefix(prefix).unwrap_or(k));
        std::iter::once(first)
            .chain(rest)
            .collect::<Vec<_>>()
            .join(" / ")
    }

    fn keys(&self) -> Vec<&str> {
        self.parts.iter().map(|p| p.key.as_str()).collect()
    }

    /// How many points.
    pub fn points(&self) -> usize {
        self.parts[0].values.len()
    }

    /// Point `i` as the tables show it: the values joined by ` / `.
    pub fn label(&self, i: usize) -> String {
        let values: Vec<&str> = self.parts.iter().map(|p| p.values[i].as_str()).collect();
        values.join(" / ")
    }

    /// The `--set`s of point `i`.
    pub fn sets(&self, i: usize) -> Vec<Override> {
        self.parts
            .iter()
            .map(|p| Override {
                key: p.key.clone(),
                value: p.values[i].clone(),
            })
            .collect()
    }

    /// Where point `i` keeps its stores.
    pub fn point_dir(&self, out: &Path, i: usize) -> PathBuf {
        let sets: Vec<String> = self.sets(i).iter().map(ToString::to_string).collect();
        out.join("conditions").join(sets.join(","))
    }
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
    sweep: &Joint,
    stop: &Stop,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<FamilySweep>> {
    let mut families: Vec<FamilySweep> = Vec::new();
    for i in 0..sweep.points() {
        let mut point = opts.clone();
        point.out = sweep.point_dir(&opts.out, i);
        let sets = sweep.sets(i);
        let shown: Vec<String> = sets.iter().map(ToString::to_string).collect();
        point.sets.extend(sets);
        progress(&format!("sweep: {}", shown.join(" ")));
        let label = sweep.label(i);
        for r in evaluate(&point, stop, progress)? {
            match families.iter_mut().find(|f| f.family == r.family) {
                Some(f) => f.points.push((label.clone(), r)),
                None => families.push(FamilySweep {
                    family: r.family.clone(),
                    points: vec![(label.clone(), r)],
                }),
            }
        }
    }
    for f in &families {
        write_family(&opts.out, sweep, f)?;
    }
    Ok(families)
}

fn write_family(out: &Path, sweep: &Joint, f: &FamilySweep) -> Result<()> {
    let dir = out.join("conditions").join(&f.family);
    std::fs::create_dir_all(&dir).on_file("creating", &dir)?;
    let (key, title) = (sweep.name(), sweep.title());
    let t = table(&title, &f.points);
    for (ext, text) in [("md", t.markdown()), ("csv", t.csv())] {
        let p = dir.join(format!("{key}.{ext}"));
        std::fs::write(&p, text).on_file("writing", &p)?;
    }
    // Numeric values are plotted at their value (a joint sweep's at its first key's), anything
    // else at its position.
    let first = |v: &str| v.split(" / ").next().unwrap_or_default().parse().ok();
    let numeric: Option<Vec<f64>> = f.points.iter().map(|(v, _)| first(v)).collect();
    let xs = numeric.unwrap_or_else(|| (0..f.points.len()).map(|i| i as f64).collect());
    let points: Vec<(f64, &FamilyResult)> =
        xs.into_iter().zip(f.points.iter().map(|p| &p.1)).collect();
    plot::collision_vs_condition(&f.family, &title, &points, &dir.join(format!("{key}.png")))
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
        let one = Joint::new(vec![s.clone()]).unwrap();
        assert_eq!(
            one.point_dir(Path::new("out"), 1),
            point_dir(Path::new("out"), &s.key, "0.3")
        );
        assert_eq!(one.name(), s.key);
    }

    #[test]
    fn sweeps_given_together_vary_together() {
        let m: Sweep = "conditions.pose_noise.sigma_m=0,0.5".parse().unwrap();
        let d: Sweep = "conditions.pose_noise.sigma_deg=0,2".parse().unwrap();
        let j = Joint::new(vec![m.clone(), d]).unwrap();
        assert_eq!(
            j.name(),
            "conditions.pose_noise.sigma_m+conditions.pose_noise.sigma_deg"
        );
        assert_eq!(j.label(1), "0.5 / 2");
        assert_eq!(j.title(), "conditions.pose_noise.sigma_m / sigma_deg");
        assert_eq!(
            j.point_dir(Path::new("out"), 1),
            Path::new(
                "out/conditions/conditions.pose_noise.sigma_m=0.5,conditions.pose_noise.sigma_deg=2"
            )
        );
        let three: Sweep = "conditions.lidar.dropout=0,0.3,0.6".parse().unwrap();
        let e = Joint::new(vec![m, three]).unwrap_err();
        assert!(e.contains("as many values"), "{e}");
    }
}
