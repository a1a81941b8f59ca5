//! How small a stiffness change the temperature-compensated `modal_shift`
//! finds, and how often it alarms without one (issue 13, item 5):
//! measurements, not checks, so `#[ignore]`d; run in the release profile,
//! one test at a time (each replays hours through `spanwatch run`):
//!
//!     cargo test --release --test baseline_sensitivity -- --ignored --test-threads 1 --nocapture
//!
//! The scenario is `tests/baseline.rs`'s (SYNTHETIC: 6 channels at 256 Hz,
//! an accelerated 3-hour "day" of 8 degC amplitude, a 0.25 h structure lag,
//! -0.25 %/degC, training 4 h, OMA every 120 s on 300 s windows), with the
//! mode-1 frequency dropping by `df` at 5 h of 6 h (stiffness factor
//! (1 - df)^2), several seeds per `df`; and one change-free run
//! (`SPANWATCH_SENSITIVITY_HOURS`, default 48) for the false alarms.
//! A detection: exactly one compensated `modal_shift` of mode 1 within
//! [`DELAY_S`] after the change and no `modal_shift` before it (or of
//! another mode). Each run prints the mode-1 swing before the change (from
//! the truth file) and the trained limits (the daemon's "baseline trained"
//! log line).

mod common;
use common::daemon::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Instant;

const NOMINAL_HZ: f64 = 7.66;
const TRAINING_S: f64 = 14400.0;
/// The stated detection delay.
const DELAY_S: f64 = 1800.0;

fn scenario(duration_s: f64, change: Option<(f64, f64)>) -> String {
    let change = change.map_or(String::new(), |(t_s, factor)| {
        format!("\n[[environment.stiffness_changes]]\nt_s = {t_s}\nmode = 1\nfactor = {factor}\n")
    });
    format!(
        r#"name = "baseline-sensitivity"
description = "SYNTHETIC: ambient, 6 vertical channels at 256 Hz, deck temperature cycling every 3 h, maybe a hidden mode-1 stiffness change"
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
duration_s = {duration_s}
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
{change}"#
    )
}

const BASELINE: &str = "[oma.selection]\ncross_check = false\n[baseline]\ntraining_s = 14400.0\nlag_candidates_h = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0]\n";

/// tests/baseline.rs's daemon configuration, without the recorder (a
/// 48-hour replay would record another 1 GB).
fn daemon_config(dir: &Path, rec: &Path, hooks: &str) -> PathBuf {
    let p = config_with(
        dir,
        &format!(
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\n",
            rec.display()
        ),
        &format!("{hooks}\n{BASELINE}"),
        &[
            ("length_s = 600.0", "length_s = 300.0"),
            ("update_interval_s = 60.0", "update_interval_s = 120.0"),
            ("block_rows = 20 ", "block_rows = 24 "),
            ("max_order = 160", "max_order = 48"),
        ],
    );
    let text = std::fs::read_to_string(&p).unwrap();
    let off = text.replacen(
        "[recording]\nenabled = true",
        "[recording]\nenabled = false",
        1,
    );
    assert_ne!(off, text);
    std::fs::write(&p, off).unwrap();
    p
}

struct Run {
    /// (t_s from the start, mode key, compensated, relative_shift)
    alerts: Vec<(f64, Option<u64>, bool, f64)>,
    /// Mode 1's trained limit (fraction) and the log line.
    limit_rel: Option<f64>,
    trained: String,
    /// Mode 1 (min, max) relative to nominal, from the truth, before `until_s`.
    swing: (f64, f64),
    analyses: f64,
    wall_s: f64,
}

fn run(name: &str, seed: u64, duration_s: f64, change: Option<(f64, f64)>) -> Run {
    let dir = fresh_dir(&format!("sensitivity-{name}"));
    let (rec, _) = synth(
        &dir,
        "sensitivity",
        &scenario(duration_s, change),
        seed,
        false,
    );
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(rec.with_extension("truth.json")).unwrap())
            .unwrap();
    let start_ns = truth["start_ns"].as_u64().unwrap();
    let until_s = change.map_or(duration_s, |c| c.0);
    let f1: Vec<f64> = truth["environment"]["series"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["t_s"].as_f64().unwrap() < until_s)
        .map(|p| p["frequencies_hz"][0].as_f64().unwrap())
        .collect();
    let swing = f1.iter().fold((f64::MAX, f64::MIN), |(a, b), f| {
        (a.min(f / NOMINAL_HZ - 1.0), b.max(f / NOMINAL_HZ - 1.0))
    });

    let (url, got) = webhook_server();
    let cfg = daemon_config(&dir, &rec, &hook(&url, "\"modal_shift\""));
    let t = Instant::now();
    let d = start(&cfg);
    wait_for("the replay to end", 7200.0, || {
        status(d.addr)["source_done"] == true
    });
    let wall_s = t.elapsed().as_secs_f64();
    let (_, m) = get(d.addr, "/metrics");
    let analyses = metric(&m, "spanwatch_oma_runs_total").unwrap_or(f64::NAN);
    // Hooks are delivered asynchronously: give the last one a moment.
    std::thread::sleep(std::time::Duration::from_millis(500));
    let log = d.log();
    stop(d);
    let trained = log
        .lines()
        .find(|l| l.contains("mode 0: baseline trained"))
        .unwrap_or("")
        .to_string();
    let limit_rel = trained
        .split("limits +-")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|v| v.trim_end_matches(',').parse::<f64>().ok())
        .map(|p| p / 100.0);
    let alerts = alerts_of(&got, "modal_shift")
        .iter()
        .map(|a| {
            (
                (a["t_ns"].as_u64().unwrap() - start_ns) as f64 * 1e-9,
                a["detail"]["mode"].as_u64(),
                a["detail"]["compensated"] == true,
                a["detail"]["relative_shift"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    Run {
        alerts,
        limit_rel,
        trained,
        swing,
        analyses,
        wall_s,
    }
}

#[test]
#[ignore = "a measurement: 60 replays of 6 h (see the module doc)"]
fn smallest_change_detected_against_the_temperature_swing() {
    let change_s = 18000.0;
    let seeds: u64 = std::env::var("SPANWATCH_SENSITIVITY_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let mut rows = Vec::new();
    for df in [0.0025, 0.0035, 0.005, 0.0075, 0.010, 0.015] {
        let factor = (1.0 - df) * (1.0 - df);
        let (mut detected, mut late, mut delays, mut shifts, mut false_alarms) =
            (0, 0, vec![], vec![], 0);
        for seed in 1..=seeds {
            let r = run(
                &format!("{df}-{seed}"),
                seed,
                21600.0,
                Some((change_s, factor)),
            );
            let before = r.alerts.iter().filter(|a| a.0 < change_s).count();
            let after: Vec<_> = r.alerts.iter().filter(|a| a.0 >= change_s).collect();
            let one = before == 0 && after.len() == 1 && after[0].1 == Some(0) && after[0].2;
            let hit = one && after[0].0 - change_s <= DELAY_S;
            // Alarms before the change, and any but the one for mode 1 after it.
            false_alarms += before
                + after
                    .iter()
                    .enumerate()
                    .filter(|(k, a)| *k > 0 || a.1 != Some(0) || !a.2)
                    .count();
            if hit {
                detected += 1;
            } else if one {
                late += 1;
            }
            if one {
                delays.push(after[0].0 - change_s);
                shifts.push(after[0].3);
            }
            eprintln!(
                "df -{:.2} % seed {seed}: {} analyses in {:.0} s; mode 1 swing before the change {:+.2} .. {:+.2} %; {}; alerts {:?} (t_s, mode, compensated, shift); {}",
                df * 100.0,
                r.analyses,
                r.wall_s,
                r.swing.0 * 100.0,
                r.swing.1 * 100.0,
                r.trained,
                r.alerts,
                if hit { "DETECTED" } else if one { "LATE" } else { "not detected" }
            );
            rows.push((df, seed, r.swing, r.limit_rel, hit));
        }
        let mut d = delays.clone();
        d.sort_by(f64::total_cmp);
        eprintln!(
            "SUMMARY df -{:.2} % (stiffness x{factor:.5}): detected {detected}/{seeds} within {:.0} min, {late} later (within the hour of data after the change); delays median {:.0} max {:.0} min; compensated shift at the alert {:?} %; false alarms {false_alarms}",
            df * 100.0,
            DELAY_S / 60.0,
            d.get(d.len() / 2).map_or(f64::NAN, |v| v / 60.0),
            d.last().map_or(f64::NAN, |v| v / 60.0),
            shifts.iter().map(|s| (s * 1e4).round() / 100.0).collect::<Vec<_>>(),
        );
    }
    let limits: Vec<f64> = rows.iter().filter_map(|r| r.3).collect();
    let swings: Vec<f64> = rows.iter().map(|r| (r.2 .1 - r.2 .0) * 100.0).collect();
    let lo: f64 = rows.iter().map(|r| r.2 .0).fold(f64::MAX, f64::min);
    let hi: f64 = rows.iter().map(|r| r.2 .1).fold(f64::MIN, f64::max);
    eprintln!(
        "SUMMARY trained mode-1 limits +-{:.3} .. {:.3} %; mode-1 swing before the change {:+.2} .. {:+.2} % of {NOMINAL_HZ} Hz, peak to peak {:.2} .. {:.2} %",
        limits.iter().copied().fold(f64::MAX, f64::min) * 100.0,
        limits.iter().copied().fold(f64::MIN, f64::max) * 100.0,
        lo * 100.0,
        hi * 100.0,
        swings.iter().copied().fold(f64::MAX, f64::min),
        swings.iter().copied().fold(f64::MIN, f64::max),
    );
}

#[test]
#[ignore = "a measurement: 3 replays of 48 h (see the module doc)"]
fn false_alarms_over_a_long_change_free_run() {
    let hours: f64 = std::env::var("SPANWATCH_SENSITIVITY_HOURS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(48.0);
    let runs: u64 = std::env::var("SPANWATCH_SENSITIVITY_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let (mut alarms, mut compensated, mut days) = (0, 0, 0.0);
    for seed in 11..11 + runs {
        let r = run(&format!("change-free-{seed}"), seed, hours * 3600.0, None);
        eprintln!(
            "change-free {hours} h (seed {seed}): {} analyses in {:.0} s; mode 1 swing {:+.2} .. {:+.2} %; {}; alerts {:?} (t_s, mode, compensated, shift)",
            r.analyses,
            r.wall_s,
            r.swing.0 * 100.0,
            r.swing.1 * 100.0,
            r.trained,
            r.alerts
        );
        alarms += r.alerts.len();
        compensated += r.alerts.iter().filter(|a| a.2).count();
        days += (hours * 3600.0 - TRAINING_S) / 86400.0;
    }
    eprintln!(
        "SUMMARY change-free: {runs} runs of {hours} h: {alarms} modal_shift ({compensated} compensated) over {days:.2} monitored days (each after {:.0} h of training) = {:.2} false alarms / day",
        TRAINING_S / 3600.0,
        alarms as f64 / days
    );
}
