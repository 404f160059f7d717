//! Scenario files (`scenarios/*.yaml`): the map, vehicle groups, sensors, timing, radio range
//! and seed of one scenario family. Every struct denies unknown fields, so a typo is an error,
//! and each section's defaults live in its `Default` impl (the shared ones taken from
//! `mate_wire::defaults`). The schema, field by field: `sim-server/README.md`.
//!
//! Parsing is two steps: yaml_serde checks syntax and types (its errors carry line and
//! column), then [`Scenario::validate`] checks what types cannot say (ranges, references
//! between groups, counts against the n_com sweep) and names the offending field.
//!
//! # Layout
//! One module per section of the file, each with its types and their defaults; everything
//! public is re-exported here.
//!
//! - `suite`: [`Suite`], the held-out evaluation seeds, and [`FIRST_TRAINING_SEED`].
//! - `timing`: [`Timing`]; `sensors`: [`SensorConfig`]; `communication`: [`Communication`];
//!   `generation`: [`GenerationConfig`].
//! - `conditions`: [`Conditions`], the world beyond the ideal one (links, positioning,
//!   lidars), and the seeded models every run shares ([`LinkConditions::fate`],
//!   [`PoseNoise::estimate`], [`LidarConditions::beam`]).
//! - `overrides`: [`Scenario::with_overrides`], the command line's `--set KEY=VALUE`.
//! - `map`: [`MapConfig`] and the [`Building`]s it makes.
//! - `group`: [`Group`], [`AgentKind`], [`Pace`].
//! - `region`: [`Region`], its one-key-map syntax and its sampling.
//! - `validation`: [`Scenario::validate`], one check per section.
//! - `error`: [`ScenarioError`], what every failure becomes.

mod communication;
mod conditions;
mod error;
mod generation;
mod group;
mod map;
mod overrides;
mod region;
mod sensors;
mod suite;
mod timing;
mod validation;

pub use communication::Communication;
pub use conditions::{Beam, Conditions, Fate, LidarConditions, LinkConditions, LinkKey, PoseNoise};
pub use error::ScenarioError;
pub use generation::GenerationConfig;
pub use group::{AgentKind, Group, Pace};
pub use map::{Building, BuildingSpec, Extent, Junction, MapConfig};
pub use overrides::Override;
pub use region::Region;
pub use sensors::{LidarConfig, RasterConfig, SensorConfig};
pub use suite::{FIRST_TRAINING_SEED, Suite};
pub use timing::Timing;

use serde::{Deserialize, Serialize};
use std::path::Path;

/// One scenario family, as read from its YAML file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Family name; defaults to the file stem.
    #[serde(default)]
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Seed used when the command line gives none.
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub timing: Timing,
    #[serde(default)]
    pub sensors: SensorConfig,
    #[serde(default)]
    pub communication: Communication,
    #[serde(default)]
    pub map: MapConfig,
    #[serde(default)]
    pub generation: GenerationConfig,
    /// The fixed held-out evaluation suite (`coordinator eval`).
    #[serde(default)]
    pub suite: Suite,
    /// Lossy and late links, noisy poses, degraded lidars; absent, the ideal world.
    #[serde(default)]
    pub conditions: Conditions,
    pub groups: Vec<Group>,
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Io {
            file: file.clone(),
            error,
        })?;
        Self::from_str(&text, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors and gives the default
    /// family name (its stem).
    pub fn from_str(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario =
            yaml_serde::from_str(text).map_err(|e| ScenarioError::parse(file, &e))?;
        if scenario.name.is_empty() {
            scenario.name = Path::new(file)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        scenario.validate(file)?;
        Ok(scenario.normalised())
    }

    /// Conditions that change nothing written as absent (`LidarConditions::normalised`).
    pub(crate) fn normalised(mut self) -> Self {
        let lidar = &self.sensors.lidar;
        self.conditions.lidar = self.conditions.lidar.normalised(lidar.range, lidar.beams);
        self
    }

    /// What every process of a run must agree on, as one number: FNV-1a of the scenario as
    /// loaded (its `--set`s applied), without its name, description and suite, which only
    /// label it. Processes on several hosts compare it so that a differing file or `--set`
    /// fails at once rather than drawing other conditions.
    pub fn digest(&self) -> u64 {
        let mut world = self.clone();
        world.name.clear();
        world.description.clear();
        world.suite = Suite::default();
        // Serialising plain data to YAML cannot fail; an empty text would still be a digest.
        let text = yaml_serde::to_string(&world).unwrap_or_default();
        mate_wire::fnv1a64(text.as_bytes())
    }

    /// Every building of the map (junction corners first), world metres and radians.
    pub fn buildings(&self) -> Vec<Building> {
        self.map.buildings()
    }

    /// Vehicles in total.
    pub fn agent_count(&self) -> usize {
        // Saturating: it may be asked of counts not validated yet.
        self.groups
            .iter()
            .map(|g| g.count)
            .fold(0, usize::saturating_add)
    }

    /// Vehicles allowed to communicate, i.e. the length of the communicating order.
    pub fn eligible_count(&self) -> usize {
        // Saturating, as `agent_count`: the n_com check runs before the counts are checked.
        self.groups
            .iter()
            .map(Group::communicating)
            .fold(0, usize::saturating_add)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mate_wire::BevGrid;
    use mate_wire::defaults as wire;

    /// The smallest valid scenario, shared by the crate's tests.
    pub(crate) const MINIMAL: &str = "
groups:
  - name: cars
    kind: car
    count: 3
    speed: [5, 10]
    start: {box: {center: [0, -30], size: [20, 2]}}
    goal: {box: {center: [0, 30], size: [20, 2]}}
";

    #[test]
    fn minimal_file_takes_the_defaults() {
        let s = Scenario::from_str(MINIMAL, "dir/minimal.yaml").unwrap();
        assert_eq!(s.name, "minimal");
        assert_eq!(s.timing.dt, wire::SIM_DT);
        assert_eq!(s.timing.frame_steps(), 5);
        assert_eq!(s.sensors.lidar.beams, wire::LIDAR_BEAMS);
        assert_eq!(s.sensors.raster.grid(), BevGrid::default());
        assert_eq!(s.communication.radio_range, wire::RADIO_RANGE);
        assert_eq!(s.groups[0].footprint(), (4.5, 1.8));
        assert_eq!(s.eligible_count(), 3);
    }

    fn err(text: &str) -> String {
        Scenario::from_str(text, "bad.yaml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn unknown_field_names_file_line_and_field() {
        let text = MINIMAL.replace("    count: 3", "    count: 3\n    colour: red");
        let e = err(&text);
        assert!(e.starts_with("bad.yaml: line 6 column 5: "), "{e}");
        assert!(e.contains("unknown field `colour`"), "{e}");
        assert!(e.contains("groups[0]"), "{e}");
    }

    #[test]
    fn wrong_type_names_the_field() {
        let e = err(&MINIMAL.replace("speed: [5, 10]", "speed: fast"));
        assert!(e.starts_with("bad.yaml: line "), "{e}");
        assert!(e.contains("groups[0].speed"), "{e}");
        let e = err(&MINIMAL.replace("kind: car", "kind: bicycle"));
        assert!(
            e.contains("unknown variant `bicycle`") && e.contains("groups[0].kind"),
            "{e}"
        );
        let e = err(&MINIMAL.replace("{box: {center: [0, 30], size: [20, 2]}}", "{square: 3}"));
        assert!(e.contains("groups[0].goal") && e.contains("square"), "{e}");
        let e = err("groups: [\n  - name: x\n    kind: car\n  bad indentation");
        assert!(e.starts_with("bad.yaml: line "), "{e}");
    }

    #[test]
    fn counts_beyond_any_sum_are_an_error_not_an_overflow() {
        // Issue #19's fuzzing (fuzz/README.md): the n_com check summed the groups' counts
        // before each count was checked, and u64::MAX plus another group overflowed.
        let huge = MINIMAL
            .replace("\ngroups:\n", "")
            .replace("name: cars", "name: more")
            .replace("count: 3", "count: 18446744073709551615");
        let e = err(&format!("{MINIMAL}{huge}"));
        assert!(
            e.contains("field `groups[1].count`: expected 1 to 10000 vehicles"),
            "{e}"
        );
    }

    #[test]
    fn inconsistent_values_name_the_field_and_what_is_expected() {
        let cases = [
            (
                MINIMAL.replace("[5, 10]", "[10, 5]"),
                "field `groups[0].speed`: expected [low, high]",
            ),
            (
                format!("{MINIMAL}communication: {{n_com: [1, 4]}}\n"),
                "field `communication.n_com[1]`: expected 1 to 3",
            ),
            (
                format!("{MINIMAL}timing: {{frame_dt: 0.25}}\n"),
                "field `timing.frame_dt`: expected a whole multiple",
            ),
            (
                MINIMAL.replace(
                    "    goal:",
                    "    pace: {with: nobody, at: [0, 0], offset: [0, 1]}\n    goal:",
                ),
                "groups[0].pace.with",
            ),
            (
                MINIMAL.replace("{box: {center: [0, -30]", "{across: {center: [0, -30]"),
                "groups[0].start",
            ),
            (
                MINIMAL.replace("    speed: [5, 10]\n", ""),
                "field `groups[0].speed`: expected a speed range",
            ),
            (
                MINIMAL.replace("    count: 3", "    count: 3\n    static: true"),
                "field `groups[0].goal`: expected no such field",
            ),
            (
                MINIMAL.replace("    count: 3", "    count: 3\n    communicating: 4"),
                "groups[0].communicating",
            ),
            (
                MINIMAL.replace(
                    "{box: {center: [0, -30], size: [20, 2]}}",
                    "{grid: {origin: [0, -30], step: [5, 0], columns: 0, row_step: [0, 5]}}",
                ),
                "field `groups[0].start`: expected a grid with at least 1 column",
            ),
        ];
        for (text, want) in cases {
            let e = err(&text);
            assert!(
                e.starts_with("bad.yaml: ") && e.contains(want),
                "{e}\n  wanted: {want}"
            );
        }
    }
}
