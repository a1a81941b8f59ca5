//! Temperature-compensated `modal_shift` and the history database end to
//! end (issue 13, items 2, 3 and 5):
//! a SYNTHETIC 6-hour ambient recording of 6 channels at 256 Hz whose
//! frequencies follow a lagged deck temperature (an accelerated 3-hour
//! "day", so that a training period and a change fit in a test) and whose
//! mode-1 stiffness drops 3 % (frequency -1.5 %) at 5 h, which the daemon
//! is not told. Replayed through `spanwatch run` at speed 0 (every analysis
//! runs, so the alerts are the same on every run).
//!
//! The training (4 h) covers a whole cycle: trained on half a 6 h cycle
//! instead, the fitted slope was 12 % off and two false alerts followed when
//! the temperature left the training range (measured while writing this test).

mod common;
use common::daemon::*;
use common::spanwatch;
use serde_json::Value;
use std::path::{Path, PathBuf};

const CHANGE_S: f64 = 18000.0;
const FACTOR: f64 = 0.97;

fn scenario() -> String {
    format!(
        r#"name = "baseline-e2e"
description = "SYNTHETIC: 6 h ambient, 6 vertical channels at 256 Hz, deck temperature cycling every 3 h, mode 1 stiffness -3 % at 5 h"
sample_rate_hz = 256.0
block_samples = 256
sensor_noise_rms_mps2 = 2e-4
layout = [
  {{ id = "A04", x_m = 2.425, y_m = -0.75, axis = "z" }},
  {{ id = "A06", x_m = 2.425, y_m = 0.75, axis = "z" }},
  {{ id = "A10", x_m = 4.85, y_m = -0.75, axis = "z" }},
  {{ id = "A11", x_m = 4.85, y_m = 0.0, axis = "z" }},
  {{ id = "A12", x_m = 4.85, y_m = 0.75, axis = "z" }},
  {{ id = "A17", x_m = 7.275, y_m = 0.0, axis = "z" }},
]

[campaign]
kind = "ambient"
duration_s = 21600.0
mode_rms_mps2 = [0.008, 0.004, 0.004]
force_lowpass_hz = 40.0

[environment]
start_hour = 0.0
period_h = 3.0
air_mean_c = 12.0
air_amplitude_c = 8.0
air_max_hour = 1.5
drift_sd_c = 0.3
drift_tau_h = 1.0
structure_tau_h = 0.25
reference_c = 12.0
alpha_per_c = [-0.0025]
interval_s = 60.0
air_sensor = "air"
noise_c = 0.1

[[environment.stiffness_changes]]
t_s = {CHANGE_S}
mode = 1
factor = {FACTOR}
"#
    )
}

/// The recording, made by each test in its own directory (the tests run in
/// parallel; the same seed gives the same bytes).
fn recording(name: &str) -> (PathBuf, Value) {
    let dir = fresh_dir(&format!("baseline-data-{name}"));
    let (rec, _) = synth(&dir, "baseline-e2e", &scenario(), 7, false);
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(rec.with_extension("truth.json")).unwrap())
            .unwrap();
    (rec, truth)
}

fn daemon_config(dir: &Path, rec: &Path, hooks: &str, baseline: &str) -> PathBuf {
    config_with(
        dir,
        &format!(
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\n",
            rec.display()
        ),
        &format!("{hooks}\n{baseline}"),
        &[
            ("length_s = 600.0", "length_s = 300.0"),
            ("update_interval_s = 60.0", "update_interval_s = 120.0"),
            // Sized for 6 channels and a debug build: 90 analyses in about a minute.
            ("block_rows = 20 ", "block_rows = 24 "),
            ("max_order = 160", "max_order = 48"),
        ],
    )
}

const BASELINE: &str = "[oma.selection]\ncross_check = false\n[baseline]\ntraining_s = 14400.0\nlag_candidates_h = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0]\n";

/// Runs the daemon on `rec` to the end; the modal_shift alerts and the
/// recorded mode rows.
fn replay(dir: &Path, rec: &Path, extra: &str, baseline: &str) -> (Vec<Value>, String) {
    let (url, alerts) = webhook_server();
    let cfg = daemon_config(
        dir,
        rec,
        &format!("{}{extra}", hook(&url, "\"modal_shift\"")),
        baseline,
    );
    let d = start(&cfg);
    // The change is an hour before the end: its alert is long raised
    // when the source is done.
    wait_for("the replay to end", 600.0, || {
        status(d.addr)["source_done"] == true
    });
    let log = d.log();
    stop(d);
    (alerts_of(&alerts, "modal_shift"), log)
}

/// `spanwatch history --db DB --json`.
fn history_json(db: &Path) -> Value {
    let out = spanwatch(&["history", "--db", db.to_str().unwrap(), "--json"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // No range given: the last week of data, and it says so.
    assert!(err.contains("the last 7 days of data"), "{err}");
    serde_json::from_slice(&out.stdout).unwrap()
}

fn t_s(alert: &Value, start_ns: u64) -> f64 {
    (alert["t_ns"].as_u64().unwrap() - start_ns) as f64 * 1e-9
}

#[test]
fn a_hidden_stiffness_loss_is_found_once_against_the_temperature_swing() {
    let (rec, truth) = recording("compensated");
    let start_ns = truth["start_ns"].as_u64().unwrap();
    let dir = fresh_dir("baseline-compensated");
    let (alerts, log) = replay(&dir, &rec, "", BASELINE);
    eprintln!("{log}");
    assert!(log.contains("baseline trained"), "{log}");
    // Exactly one compensated alert, after the change, within 20 minutes.
    let times: Vec<f64> = alerts.iter().map(|a| t_s(a, start_ns)).collect();
    eprintln!("SYNTHETIC baseline e2e: modal_shift at {times:?} s (change at {CHANGE_S} s)");
    assert_eq!(alerts.len(), 1, "{alerts:#?}");
    let a = &alerts[0];
    assert_eq!(a["detail"]["compensated"], true, "{a}");
    let t = t_s(a, start_ns);
    assert!(t > CHANGE_S && t < CHANGE_S + 1200.0, "alert at {t} s");
    let truth_shift = FACTOR.sqrt() - 1.0;
    let shift = a["detail"]["relative_shift"].as_f64().unwrap();
    eprintln!("compensated shift {shift:.4} against the truth {truth_shift:.4}");
    assert!(
        (shift - truth_shift).abs() < 0.003,
        "shift {shift} vs {truth_shift}"
    );
    assert!(a["detail"]["temperature_c"].as_f64().is_some(), "{a}");
    let limits = a["detail"]["limits"].as_array().unwrap();
    assert!(limits[1].as_f64().unwrap() < 0.01, "{limits:?}");
    // The history database holds every analysis, the alert, and the baseline.
    let db = dir.join("history.sqlite");
    let h = history_json(&db);
    let analyses = h["history"]["analyses"].as_array().unwrap();
    let oma_runs = analyses.len();
    assert!(oma_runs >= 170, "{oma_runs} analyses in the history");
    let db_alerts: Vec<&Value> = h["history"]["alerts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["kind"] == "modal_shift")
        .collect();
    assert_eq!(db_alerts.len(), 1, "{db_alerts:#?}");
    assert_eq!(db_alerts[0]["t_ns"], a["t_ns"]);
    assert_eq!(db_alerts[0]["detail"]["compensated"], true);
    let mode1: Vec<&Value> = analyses
        .iter()
        .flat_map(|a| a["modes"].as_array().unwrap())
        .filter(|m| m["mode"] == 0)
        .collect();
    let compensated = mode1
        .iter()
        .filter(|m| m["baseline_state"] == "compensated")
        .count();
    assert!(compensated > 20, "{compensated} compensated mode-1 rows");
    assert!(
        mode1.iter().filter(|m| m["alert"] == true).count() == 1,
        "one mode-1 row carries the alert"
    );
    // Each mode row: spread, MAC to the configured (sine) shape, the shape.
    let m = mode1.last().unwrap();
    assert!(m["frequency_std_hz"].as_f64().is_some(), "{m}");
    assert!(m["mac_reference"].as_f64().unwrap() > 0.9, "{m}");
    assert_eq!(m["shape"].as_array().unwrap().len(), 6, "{m}");
    assert!(analyses.last().unwrap()["air_c"].as_f64().is_some());
    assert!(
        h["history"]["environment"].as_array().unwrap().len() >= 300,
        "the air readings (one a minute)"
    );
    assert!(h["baseline"]["epoch"] == 0, "{}", h["baseline"]);
    // The time in each comfort class per day: every channel's days add up
    // to the recording's 6 h (but the few seconds of warm-up), all in CL1
    // (ambient).
    let days = h["history"]["time_in_class"].as_array().unwrap();
    let channels: std::collections::BTreeSet<&str> = days
        .iter()
        .map(|r| r["channel"].as_str().unwrap())
        .collect();
    assert_eq!(channels.len(), 6, "{days:?}");
    for ch in channels {
        let secs: Vec<f64> = (0..4)
            .map(|k| {
                days.iter()
                    .filter(|r| r["channel"] == ch)
                    .map(|r| r["seconds"][k].as_f64().unwrap())
                    .sum()
            })
            .collect();
        let total: f64 = secs.iter().sum();
        assert!((21_590.0..=21_600.0).contains(&total), "{ch}: {secs:?}");
        assert_eq!(secs[0], total, "{ch}: ambient is CL1: {secs:?}");
    }
    let day0 = days[0]["day"].as_str().unwrap();
    assert_eq!(
        day0,
        spanwatch::comfort::day_name((start_ns / 86_400_000_000_000) as i64)
    );
    // The report: frequency against temperature with the model, the control chart.
    let out = spanwatch(&[
        "history",
        "--db",
        db.to_str().unwrap(),
        "--report",
        dir.join("report").to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let page = std::fs::read_to_string(dir.join("report/index.html")).unwrap();
    for want in [
        "frequency against the structure",
        "model fitted in training",
        "compensated residual (control chart)",
        "modal_shift",
    ] {
        assert!(page.contains(want), "the report lacks {want:?}");
    }
    assert!(
        page.matches("<svg").count() >= 4 * 3,
        "figures for each mode"
    );
    // The tables: a range with only the change's hour.
    let text = spanwatch(&[
        "history",
        "--db",
        db.to_str().unwrap(),
        "--from",
        &((start_ns / 1_000_000_000) + CHANGE_S as u64).to_string(),
        "--to",
        &((start_ns / 1_000_000_000) + CHANGE_S as u64 + 3600).to_string(),
    ]);
    let text = String::from_utf8_lossy(&text.stdout).to_string();
    let n: usize = text
        .split(" OMA analyses")
        .next()
        .and_then(|h| h.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        (29..=31).contains(&n),
        "an hour of 2-minute analyses: {n}\n{text}"
    );
    assert!(text.contains("modal_shift/frequency"), "{text}");

    // A restart with the kept baseline: compensated from the first analysis.
    let (url, _alerts) = webhook_server();
    let cfg = daemon_config(&dir, &rec, &hook(&url, "\"modal_shift\""), BASELINE);
    let d = start(&cfg);
    wait_for("a first analysis after the restart", 300.0, || {
        status(d.addr)["modes"]
            .as_array()
            .is_some_and(|m| !m.is_empty())
    });
    let st = status(d.addr);
    let log = d.log();
    stop(d);
    assert!(log.contains("loaded"), "{log}");
    // The history survived the restart and goes on.
    let after = history_json(&db);
    assert!(
        after["history"]["analyses"].as_array().unwrap().len() > oma_runs,
        "the restarted daemon appends to the history"
    );
    let m1 = st["modes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["reference_frequency_hz"].as_f64() == Some(7.66))
        .cloned()
        .unwrap_or_else(|| panic!("{st}"));
    assert_eq!(m1["baseline"]["state"], "compensated", "{m1}");
}

/// The same data without compensation: the absolute rule at its default
/// (5 %) cannot see a 1.5 % change under a temperature swing of about
/// +-1.5 %, and tightened to 1 % it alarms before the change.
#[test]
fn without_compensation_the_same_data_alarm_falsely_or_miss() {
    let (rec, truth) = recording("uncompensated");
    let start_ns = truth["start_ns"].as_u64().unwrap();
    // The swing in the truth: mode 1 before the change.
    let f1: Vec<f64> = truth["environment"]["series"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["t_s"].as_f64().unwrap() < CHANGE_S)
        .map(|p| p["frequencies_hz"][0].as_f64().unwrap())
        .collect();
    let (lo, hi) = f1
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), f| (a.min(*f), b.max(*f)));
    eprintln!("SYNTHETIC: mode 1 from {lo:.3} to {hi:.3} Hz before the change");
    assert!((hi - lo) / 7.66 > 0.02, "the swing must exceed the change");
    assert!(
        lo / 7.66 - 1.0 > -0.05 && hi / 7.66 - 1.0 < 0.05,
        "inside the 5 % band"
    );
    let dir = fresh_dir("baseline-uncompensated");
    let off = "[oma.selection]\ncross_check = false\n[baseline]\nenabled = false\n";
    let (alerts, _) = replay(&dir, &rec, "", off);
    assert!(alerts.is_empty(), "5 % misses the change: {alerts:#?}");
    let dir = fresh_dir("baseline-uncompensated-tight");
    let (alerts, _) = replay(
        &dir,
        &rec,
        "",
        &format!("{off}[live]\nmodal_shift_rel = 0.01\n"),
    );
    let before: Vec<f64> = alerts
        .iter()
        .map(|a| t_s(a, start_ns))
        .filter(|t| *t < CHANGE_S)
        .collect();
    eprintln!("SYNTHETIC, absolute rule at 1 %: modal_shift before the change at {before:?} s");
    assert!(
        !before.is_empty(),
        "the temperature swing alone crosses 1 %"
    );
}

/// No temperature sensor (the configured one never reports): the
/// output-only fallback (PCA of the tracked frequencies) takes over after
/// the training and finds the same hidden change, names the mode that
/// changed (not the others its residual leaks into) and says which method
/// it used.
#[test]
fn without_a_temperature_sensor_the_output_only_fallback_finds_the_change() {
    let (rec, truth) = recording("pca");
    let start_ns = truth["start_ns"].as_u64().unwrap();
    let dir = fresh_dir("baseline-pca");
    let cfg = BASELINE.replace(
        "[baseline]\n",
        "[baseline]\ntemperature_sensor = \"deck-probe\"\n",
    );
    let (alerts, log) = replay(&dir, &rec, "", &cfg);
    assert!(log.contains("output-only baseline (PCA"), "{log}");
    assert!(
        log.contains("output-only (PCA) compensation instead"),
        "{log}"
    );
    let found: Vec<(f64, u64, f64, String)> = alerts
        .iter()
        .map(|a| {
            (
                t_s(a, start_ns),
                a["detail"]["mode"].as_u64().unwrap_or(u64::MAX),
                a["detail"]["relative_shift"].as_f64().unwrap_or(f64::NAN),
                a["detail"]["method"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    eprintln!(
        "SYNTHETIC, no temperature, PCA fallback: modal_shift (t_s, mode, shift, method) {found:?}"
    );
    assert!(
        found.iter().all(|a| a.0 > CHANGE_S && a.3 == "pca"),
        "none before the change, all output-only: {found:?}"
    );
    // One alert, on mode 1 (the others only see its leak), and its shift
    // estimated from all three modes' residuals.
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].1, 0, "{found:?}");
    assert!(found[0].0 < CHANGE_S + 1200.0, "{found:?}");
    let truth_shift = FACTOR.sqrt() - 1.0;
    assert!(
        (found[0].2 - truth_shift).abs() < 0.004,
        "shift {} against the truth {truth_shift}",
        found[0].2
    );
}

/// Issue 13 item 4: a replay at speed 0 waits for every analysis, so two
/// runs of the same recording give the same analyses, to the bit, and the
/// same alerts, with none skipped.
#[test]
fn a_replay_at_speed_zero_is_the_same_on_every_run() {
    let (rec, _) = recording("twice");
    let run = |name: &str| {
        let dir = fresh_dir(&format!("baseline-twice-{name}"));
        let (url, alerts) = webhook_server();
        let cfg = daemon_config(&dir, &rec, &hook(&url, "\"modal_shift\""), BASELINE);
        let d = start(&cfg);
        wait_for("the replay to end", 600.0, || {
            status(d.addr)["source_done"] == true
        });
        let skipped = metric(&get(d.addr, "/metrics").1, "spanwatch_oma_skipped_total");
        stop(d);
        let h = history_json(&dir.join("history.sqlite"));
        let alerts: Vec<Value> = alerts_of(&alerts, "modal_shift")
            .into_iter()
            .map(|a| serde_json::json!([a["t_ns"], a["detail"]]))
            .collect();
        (h["history"]["analyses"].clone(), alerts, skipped)
    };
    let (a1, al1, s1) = run("a");
    let (a2, al2, s2) = run("b");
    assert_eq!(s1, Some(0.0), "no analysis skipped");
    assert_eq!(s2, Some(0.0));
    let n = a1.as_array().unwrap().len();
    assert!(n >= 170, "{n} analyses");
    assert!(a1 == a2, "the analyses differ between two runs");
    assert_eq!(al1, al2);
    assert_eq!(al1.len(), 1);
}
