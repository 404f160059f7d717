//! `--set KEY=VALUE` on the command line: one field of a loaded scenario replaced for one run,
//! e.g. `--set conditions.link.loss=0.3` or `--set groups.0.count=4`. KEY is the field's path
//! in the file (list items by index), VALUE a YAML value. The scenario is rebuilt from the
//! edited tree with the same strict parsing and [`Scenario::validate`], so a wrong key or value
//! is an error that names it.

use crate::{Scenario, ScenarioError};
use yaml_serde::Value;

/// One `KEY=VALUE`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Override {
    pub key: String,
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once('=') {
            Some((key, value)) if !key.trim().is_empty() => Ok(Self {
                key: key.trim().to_string(),
                value: value.trim().to_string(),
            }),
            _ => Err(format!(
                "expected KEY=VALUE, e.g. conditions.link.loss=0.3; got `{s}`"
            )),
        }
    }
}

impl std::fmt::Display for Override {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.key, self.value)
    }
}

impl Scenario {
    /// This scenario (read from `file`) with `sets` applied in order, validated again.
    pub fn with_overrides(&self, file: &str, sets: &[Override]) -> Result<Scenario, ScenarioError> {
        if sets.is_empty() {
            return Ok(self.clone());
        }
        let fail = |o: &Override, message: String| ScenarioError::Override {
            file: file.to_string(),
            set: o.to_string(),
            message,
        };
        let mut tree = yaml_serde::to_value(self)
            .map(untag)
            .map_err(|e| fail(&sets[0], format!("the scenario does not serialise: {e}")))?;
        for o in sets {
            let value: Value = yaml_serde::from_str(&o.value)
                .map_err(|e| fail(o, format!("the value is not YAML: {e}")))?;
            *field_mut(&mut tree, &o.key).map_err(|m| fail(o, m))? = value;
        }
        let scenario: Scenario = yaml_serde::from_value(tree).map_err(|e| {
            let keys: Vec<String> = sets.iter().map(|o| o.key.clone()).collect();
            ScenarioError::Override {
                file: file.to_string(),
                set: sets
                    .iter()
                    .map(Override::to_string)
                    .collect::<Vec<_>>()
                    .join(" "),
                message: format!("{e} (setting {})", keys.join(", ")),
            }
        })?;
        let applied: Vec<String> = sets.iter().map(Override::to_string).collect();
        scenario.validate(&format!("{file} with --set {}", applied.join(" ")))?;
        Ok(scenario.normalised())
    }
}

/// yaml_serde writes an enum as a `!tag value`, but the file's syntax (and the parser) is the
/// one-key map `{tag: value}` (`region.rs`); rewrite the tree to the file's syntax.
fn untag(v: Value) -> Value {
    match v {
        Value::Tagged(t) => {
            let tag = t.tag.to_string();
            let mut map = yaml_serde::Mapping::new();
            map.insert(
                Value::String(tag.trim_start_matches('!').to_string()),
                untag(t.value),
            );
            Value::Mapping(map)
        }
        Value::Mapping(m) => Value::Mapping(m.into_iter().map(|(k, v)| (k, untag(v))).collect()),
        Value::Sequence(s) => Value::Sequence(s.into_iter().map(untag).collect()),
        other => other,
    }
}

/// The node at dotted `key` in `tree`; an error names the first segment that is not there and
/// what is.
fn field_mut<'t>(tree: &'t mut Value, key: &str) -> Result<&'t mut Value, String> {
    let mut node = tree;
    let mut at = String::new();
    for seg in key.split('.') {
        let here = if at.is_empty() {
            "the scenario".to_string()
        } else {
            format!("`{at}`")
        };
        node = match node {
            Value::Mapping(map) => {
                let known: Vec<String> = map
                    .keys()
                    .filter_map(|k| k.as_str().map(str::to_string))
                    .collect();
                map.get_mut(seg).ok_or_else(|| {
                    format!("{here} has no field `{seg}`; it has {}", known.join(", "))
                })?
            }
            Value::Sequence(items) => {
                let n = items.len();
                seg.parse::<usize>()
                    .ok()
                    .and_then(|i| items.get_mut(i))
                    .ok_or_else(|| {
                        format!("{here} is a list of {n}; `{seg}` is not an index of it")
                    })?
            }
            _ => {
                return Err(format!(
                    "{here} is a value, not a section; `{seg}` cannot be in it"
                ));
            }
        };
        at = if at.is_empty() {
            seg.to_string()
        } else {
            format!("{at}.{seg}")
        };
    }
    Ok(node)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::MINIMAL;

    fn set(s: &str) -> Override {
        s.parse().unwrap()
    }

    #[test]
    fn pose_noise_lidar_and_send_budget_can_be_set() {
        let sc = Scenario::from_str(MINIMAL, "m.yaml").unwrap();
        let out = sc
            .with_overrides(
                "m.yaml",
                &[
                    set("conditions.pose_noise.sigma_m=0.5"),
                    set("conditions.lidar.range_m=15"),
                    set("conditions.lidar.groups=[cars]"),
                    set("conditions.link.send_budget_bps=2e5"),
                ],
            )
            .unwrap();
        assert_eq!(out.conditions.pose_noise.sigma_m, 0.5);
        assert_eq!(out.conditions.pose_noise.bias_share, 0.5);
        assert_eq!(out.conditions.lidar.range_m, Some(15.0));
        assert!(out.conditions.lidar.applies_to("cars"));
        assert_eq!(out.conditions.link.send_budget_bps, 2e5);
        // The sensor's own range is no degradation: the scenario equals the ideal one.
        let same = sc
            .with_overrides("m.yaml", &[set("conditions.lidar.range_m=20")])
            .unwrap();
        assert_eq!(same.conditions, sc.conditions);
        let e = sc
            .with_overrides("m.yaml", &[set("conditions.lidar.groups=[bikes]")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("conditions.lidar.groups[0]") && e.contains("bikes"),
            "{e}"
        );
    }

    #[test]
    fn a_set_replaces_one_field_and_leaves_the_rest() {
        let sc = Scenario::from_str(MINIMAL, "m.yaml").unwrap();
        let out = sc
            .with_overrides(
                "m.yaml",
                &[
                    set("conditions.link.loss=0.3"),
                    set("conditions.link.latency_ms = 50"),
                    set("groups.0.count=2"),
                ],
            )
            .unwrap();
        assert_eq!(out.conditions.link.loss, 0.3);
        assert_eq!(out.conditions.link.latency_ms, 50.0);
        assert_eq!(out.groups[0].count, 2);
        assert_eq!(out.name, sc.name);
        assert_eq!(out.timing, sc.timing);
        assert_eq!(sc.with_overrides("m.yaml", &[]).unwrap().groups[0].count, 3);
    }

    #[test]
    fn a_wrong_key_or_value_is_an_error_naming_it() {
        let sc = Scenario::from_str(MINIMAL, "m.yaml").unwrap();
        let err = |s: &str| {
            sc.with_overrides("m.yaml", &[set(s)])
                .unwrap_err()
                .to_string()
        };
        let e = err("conditions.link.lost=0.3");
        assert!(
            e.starts_with("m.yaml: --set conditions.link.lost=0.3: "),
            "{e}"
        );
        assert!(
            e.contains("`conditions.link` has no field `lost`") && e.contains("loss"),
            "{e}"
        );
        let e = err("conditions.link.loss=lots");
        assert!(
            e.contains("conditions.link.loss") && e.contains("invalid type"),
            "{e}"
        );
        let e = err("conditions.link.loss=1.5");
        assert!(
            e.contains("field `conditions.link.loss`: expected a probability"),
            "{e}"
        );
        let e = err("groups.3.count=1");
        assert!(e.contains("list of 1"), "{e}");
        let e = err("conditions.link.loss.x=1");
        assert!(e.contains("is a value, not a section"), "{e}");
        assert!("no-equals".parse::<Override>().is_err());
    }
}
