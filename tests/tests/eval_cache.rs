//! `coordinator eval`'s exchange cache as a user meets it: a second run that reads another
//! run's cache gives the same store and tables as computing everything again, with the same
//! settings and with another fusion setting; a link sweep replays it; and an unreadable entry
//! is recomputed.

use mate_e2e::{bin_dir, eval_outputs, eval_store, model, scored_eval_store, scratch};
use std::path::Path;
use std::process::Output;
use std::time::Duration;

const GUARD: Duration = Duration::from_secs(300);
/// `--episodes` of every run below.
const EPISODES: usize = 3;

fn eval(out: &Path, extra: &[&str]) -> Output {
    let Some(model) = model() else {
        unreachable!("checked by the caller")
    };
    let (out, model) = (out.display().to_string(), model.display().to_string());
    let episodes = EPISODES.to_string();
    let mut args = vec![
        "eval",
        "scenarios/blind_corner.yaml",
        "--episodes",
        &episodes,
        "--model",
        &model,
        "--out",
        &out,
    ];
    args.extend_from_slice(extra);
    let o = mate_e2e::run_capturing(&bin_dir().join("coordinator"), &args, GUARD);
    assert!(
        o.status.success(),
        "eval {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn replayed(o: &Output) -> usize {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.contains("from the cache"))
        .count()
}

#[test]
fn a_cached_run_equals_an_uncached_one_and_a_bad_entry_is_recomputed() {
    if model().is_none() {
        return;
    }
    let root = scratch("eval-cache");
    let family = |run: &str| root.join(run).join("blind_corner");
    let first = eval(&root.join("first"), &[]);
    assert_eq!(replayed(&first), 0);
    // One directory per set of inputs, named by the key's digest.
    let digests: Vec<_> = std::fs::read_dir(family("first").join("cache"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(digests.len(), 1, "{digests:?}");
    let cache_dir = digests[0].clone();
    assert!(cache_dir.join("key.json").exists());
    let entries = std::fs::read_dir(&cache_dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "bin"))
        .count();
    // The first seed runs in full for its picture, so it is not cached.
    assert_eq!(entries, 2);

    // What the runs below are compared with: every episode, and scored instances.
    let first_store = scored_eval_store(&family("first").join("episodes.jsonl"), EPISODES);
    assert!(!eval_outputs(&family("first")).is_empty());
    let cache = root.join("first").display().to_string();
    let again = eval(&root.join("again"), &["--cache", &cache]);
    assert_eq!(replayed(&again), 2);
    assert_eq!(
        eval_store(&family("again").join("episodes.jsonl")),
        first_store
    );
    assert_eq!(
        eval_outputs(&family("again")),
        eval_outputs(&family("first"))
    );

    let other = ["--tolerance", "0.35", "--fusion", "entropy-weighted-mean"];
    let from_cache = eval(
        &root.join("other-cached"),
        &[&other[..], &["--cache", &cache]].concat(),
    );
    assert_eq!(replayed(&from_cache), 2);
    let computed = eval(&root.join("other"), &[&other[..], &["--no-cache"]].concat());
    assert_eq!(replayed(&computed), 0);
    assert!(!family("other").join("cache").exists());
    let store = scored_eval_store(&family("other").join("episodes.jsonl"), EPISODES);
    assert_eq!(
        eval_store(&family("other-cached").join("episodes.jsonl")),
        store
    );
    assert_ne!(
        store.1, first_store.1,
        "the fusion setting changes what is scored"
    );

    // A link sweep replays the same cache: its ideal point is the first run's episodes, and
    // a lossy point fuses fewer replies.
    let sweep = root.join("sweep");
    let o = eval(
        &sweep,
        &["--cache", &cache, "--sweep", "conditions.link.loss=0,0.5"],
    );
    assert_eq!(replayed(&o), 4, "two points of two cached episodes each");
    let point = |v: &str| {
        eval_store(
            &sweep
                .join("conditions")
                .join(format!("conditions.link.loss={v}"))
                .join("blind_corner/episodes.jsonl"),
        )
    };
    assert_eq!(point("0").1, first_store.1);
    assert!(point("0.5").0.contains("conditions.link.loss=0.5"));
    let table =
        std::fs::read_to_string(sweep.join("conditions/blind_corner/conditions.link.loss.md"))
            .unwrap();
    let replies: Vec<f64> = table
        .lines()
        .skip(2)
        .map(|l| l.split('|').nth(4).unwrap().trim().parse().unwrap())
        .collect();
    assert_eq!(replies.len(), 2, "{table}");
    assert!(replies[1] < replies[0], "{table}");
    assert!(
        sweep
            .join("conditions/blind_corner/conditions.link.loss.png")
            .exists()
    );

    // A torn entry (a disk error, a copy cut short) is recomputed, not misread.
    let victim = std::fs::read_dir(&cache_dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "bin"))
        .unwrap();
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes[..bytes.len() / 2]).unwrap();
    let repaired = eval(&root.join("repaired"), &["--cache", &cache]);
    assert_eq!(replayed(&repaired), 1);
    assert_eq!(
        eval_store(&family("repaired").join("episodes.jsonl")),
        first_store
    );
    let _ = std::fs::remove_dir_all(&root);
}
