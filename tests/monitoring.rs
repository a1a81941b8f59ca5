//! The Prometheus rules in `monitoring/prometheus/`: valid and passing their
//! own unit tests under `promtool` (Debian's `prometheus` package, which
//! `.ci/run` installs), and written against the metrics the daemon really
//! exports, names and label names alike.

use spanwatch::service::metrics::render;
use spanwatch::service::state::Shared;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

const RULES: &str = "monitoring/prometheus/spanwatch-rules.yml";
const RULE_TESTS: &str = "monitoring/prometheus/spanwatch-rules.test.yml";

fn promtool(args: &[&str]) -> Option<String> {
    let required = std::env::var("SPANWATCH_REQUIRE_PROMTOOL").is_ok_and(|v| v == "1");
    match Command::new("promtool").args(args).output() {
        Ok(out) => {
            let text = format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(out.status.success(), "promtool {args:?}:\n{text}");
            Some(text)
        }
        Err(e) => {
            assert!(!required, "promtool required but not runnable: {e}");
            eprintln!("note: promtool not found ({e}); rules not checked with it");
            None
        }
    }
}

#[test]
fn the_rules_are_valid_and_pass_their_unit_tests() {
    if let Some(out) = promtool(&["check", "rules", RULES]) {
        assert!(out.contains("SUCCESS"), "{out}");
    }
    if let Some(out) = promtool(&["test", "rules", RULE_TESTS]) {
        assert!(out.contains("SUCCESS"), "{out}");
    }
}

/// Series of a daemon that has seen a channel, a hook, a mode and a block.
fn exported() -> BTreeMap<String, BTreeSet<BTreeSet<String>>> {
    let s = Shared::new();
    {
        let mut l = s.live();
        l.channels = vec!["A11".into()];
        l.rms = vec![0.1];
        l.comfort_class = vec![1];
        l.class_seconds = vec![[1.0, 0.0, 0.0, 0.0]];
        l.latency.push(0.001);
    }
    s.hook("ops", |h| h.delivered += 1);
    let mut out: BTreeMap<String, BTreeSet<BTreeSet<String>>> = BTreeMap::new();
    for line in render(&s).lines().filter(|l| !l.starts_with('#')) {
        let (name, labels) = series(line.rsplit_once(' ').unwrap().0);
        out.entry(name).or_default().insert(labels);
    }
    out
}

/// `name{a="x",b="y"}` -> (name, {a, b}).
fn series(s: &str) -> (String, BTreeSet<String>) {
    let (name, rest) = s.split_once('{').unwrap_or((s, ""));
    let labels = rest
        .trim_end_matches('}')
        .split(',')
        .filter_map(|kv| kv.split_once('=').map(|(k, _)| k.trim().to_string()))
        .collect();
    (name.trim().to_string(), labels)
}

fn names_in(text: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    for (k, _) in text.match_indices("spanwatch_") {
        let before = text[..k].chars().last();
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        let name: String = text[k..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        names.insert(name);
    }
    names
}

#[test]
fn the_rules_use_the_metrics_the_daemon_exports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rules = std::fs::read_to_string(root.join(RULES)).unwrap();
    let tests = std::fs::read_to_string(root.join(RULE_TESTS)).unwrap();
    let have = exported();
    let used = names_in(&rules);
    assert!(used.len() >= 12, "{used:?}");
    for name in &used {
        assert!(
            have.contains_key(name),
            "{RULES} uses {name}, which /metrics does not export"
        );
    }
    // The unit tests' input series look like the daemon's: the same names
    // with the same label names (but for the target's own job/instance).
    let mut checked = 0;
    for line in tests.lines() {
        let Some(rest) = line.trim().strip_prefix("- series: '") else {
            continue;
        };
        let (name, mut labels) = series(rest.trim_end_matches('\''));
        if name == "up" {
            continue;
        }
        labels.remove("instance");
        labels.remove("job");
        let sets = have
            .get(&name)
            .unwrap_or_else(|| panic!("{RULE_TESTS}: {name} is not exported"));
        assert!(
            sets.contains(&labels),
            "{RULE_TESTS}: {name} with labels {labels:?}; /metrics has {sets:?}"
        );
        checked += 1;
    }
    assert!(checked >= 15, "{checked} input series checked");
}
