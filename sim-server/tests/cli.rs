//! The `sim-server` binary: its commands write what they promise, and a bad scenario file
//! exits non-zero with one line naming the file, the field and what is expected.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim-server"))
}

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name)
}

/// One test's own directory under the temp dir, removed with its contents when the test ends,
/// passing or failing, so test runs leave nothing behind.
struct Scratch(PathBuf);

impl Scratch {
    fn new(test: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("mate-sim-cli-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn generate_writes_the_documented_schema() {
    let scratch = Scratch::new("generate");
    let out = scratch.path("gt.json");
    let o = bin()
        .arg("generate")
        .arg(scenario("red_light.yaml"))
        .args(["--seed", "4", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["dt"], 0.1);
    let agents = v["agents"].as_array().unwrap();
    assert_eq!(agents.len(), 8);
    for a in agents {
        for key in ["id", "kind", "length", "width", "communicating", "poses"] {
            assert!(a.get(key).is_some(), "agent lacks `{key}`");
        }
        assert_eq!(a["poses"].as_array().unwrap().len(), 151);
        assert_eq!(a["poses"][0].as_array().unwrap().len(), 3);
    }
    assert_eq!(v["buildings"].as_array().unwrap().len(), 4);
    assert!(mate_sim::GroundTruth::load(&out).is_ok());
}

#[test]
fn render_and_export_write_files() {
    let scratch = Scratch::new("render-export");
    let png = scratch.path("frame.png");
    let o = bin()
        .arg("render")
        .arg(scenario("blind_corner.yaml"))
        .args(["--seed", "2", "--frame", "6", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");

    let dir = scratch.path("export");
    let o = bin()
        .arg("export")
        .arg(scenario("red_light.yaml"))
        .arg(scenario("blind_corner.yaml"))
        .args([
            "--episodes",
            "2",
            "--seed",
            "100",
            "--max-per-episode",
            "6",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("red_light: episode 2/2"),
        "progress on stderr: {}",
        stderr(&o)
    );
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["x"]["shape"], serde_json::json!([24, 10, 96, 96]));
    assert_eq!(meta["samples"]["family"].as_array().unwrap().len(), 24);
    assert_eq!(meta["scenarios"][1]["seeds"], serde_json::json!([100, 101]));
}

fn run_bad(scratch: &Scratch, text: &str) -> String {
    let path = scratch.path("bad.yaml");
    std::fs::write(&path, text).unwrap();
    let o = bin()
        .arg("generate")
        .arg(&path)
        .args(["--out"])
        .arg(scratch.path("never.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    assert!(
        e.contains(&path.display().to_string()),
        "names the file: {e}"
    );
    assert!(!e.contains("panicked"), "{e}");
    e
}

#[test]
fn bad_scenario_files_exit_nonzero_with_one_message() {
    let scratch = Scratch::new("bad");
    let good = std::fs::read_to_string(scenario("crisscross.yaml")).unwrap();
    let e = run_bad(
        &scratch,
        &good.replace("    count: 30", "    count: 30\n    colour: red"),
    );
    assert!(
        e.contains("line ") && e.contains("column ") && e.contains("unknown field `colour`"),
        "{e}"
    );
    let e = run_bad(
        &scratch,
        &good.replace("speed: [6.0, 14.0]", "speed: [14.0, 6.0]"),
    );
    assert!(
        e.contains("field `groups[0].speed`: expected [low, high]"),
        "{e}"
    );
    let e = run_bad(
        &scratch,
        &good.replace("n_com: [1, 5, 10, 15]", "n_com: [1, 5, 10, 35]"),
    );
    assert!(
        e.contains("field `communication.n_com[3]`: expected 1 to 30"),
        "{e}"
    );
    let e = run_bad(&scratch, &good.replace("kind: car", "kind: tank"));
    assert!(
        e.contains("line ") && e.contains("unknown variant `tank`"),
        "{e}"
    );
    let e = run_bad(&scratch, "groups: [ {name: a, kind: car");
    assert!(e.contains("line "), "{e}");
    let e = run_bad(&scratch, "");
    assert!(e.contains("groups"), "{e}");
    let o = bin()
        .args(["generate", "/nonexistent/x.yaml", "--out", "/tmp/x.json"])
        .output()
        .unwrap();
    assert!(
        !o.status.success() && stderr(&o).contains("/nonexistent/x.yaml: cannot read"),
        "{}",
        stderr(&o)
    );
}
