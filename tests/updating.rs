//! `spanwatch sensitivity` and `spanwatch update` (issue 14 items 2-3): exit
//! codes, determinism, and the paper's case.

mod common;
use common::{json, spanwatch, tmp};

fn ok(args: &[&str]) -> serde_json::Value {
    let out = spanwatch(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&out)
}

#[test]
fn sensitivity_is_the_same_whatever_the_thread_count_and_writes_the_heat_map() {
    let report = tmp("sensitivity-report");
    let a = ok(&["sensitivity", "--samples", "40", "--seed", "5", "--threads", "1", "--json"]);
    let b = ok(&[
        "sensitivity",
        "--samples",
        "40",
        "--seed",
        "5",
        "--threads",
        "2",
        "--json",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(a, b);
    let c = ok(&["sensitivity", "--samples", "40", "--seed", "6", "--json"]);
    assert_ne!(a["parameters"], c["parameters"], "another seed, another design");
    assert_eq!(a["parameters"].as_array().unwrap().len(), 19);
    assert_eq!(a["responses"].as_array().unwrap().len(), 7);
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("Spearman"));
}

#[test]
fn sensitivity_arguments_out_of_range_are_exit_64_with_the_range() {
    for args in [
        vec!["sensitivity", "--samples", "5"],
        vec!["sensitivity", "--threshold", "1.5"],
        vec!["sensitivity", "--threshold", "-0.1"],
    ] {
        let out = spanwatch(&args);
        assert_eq!(out.status.code(), Some(64), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("allowed"), "{args:?}: {err}");
    }
}
