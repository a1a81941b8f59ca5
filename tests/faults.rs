//! Data faults end to end: `replay` and the daemon report the same faults on
//! the same (synthetic, hand-made) recording; blocks the pipeline cannot
//! process cost a fault, never the process or the good blocks around them;
//! the exit codes say which case it was.

mod common;
use common::daemon::*;
use common::*;
use std::path::{Path, PathBuf};

const BLOCK_S: f64 = 256.0 / FS;

/// A small sine per channel (never stuck, dead or clipped by itself), and a
/// 0.2 m/s^2 burst at 5 Hz on A07 from 20 to 24 s.
fn quiet_sines(c: usize, t: f64) -> f64 {
    let base = sine(0.01 * (1.0 + 0.1 * c as f64), 6.0 + 0.3 * c as f64, t);
    let burst = if c == 6 && (20.0..24.0).contains(&t) {
        sine(0.2, 5.0, t)
    } else {
        0.0
    };
    base + burst
}

/// 40 s with one of each fault: block 100 (5.0 s) lost, A05 NaN 8.0-8.1 s,
/// A03 frozen 12-16 s, A07's burst clipped at 0.1 m/s^2, A15 dead 24-38 s.
fn faulty_recording(path: &Path) {
    write_with(
        path,
        &Recipe {
            seconds: 40.0,
            signal: &quiet_sines,
            trials: vec![],
            drop_blocks: vec![100],
            nan_runs: vec![(4, 8.0, 8.1)],
        },
        &Damage {
            stuck: vec![(2, 12.0, 16.0)],
            clipped: vec![(6, 20.0, 24.0, 0.1)],
            dead: vec![(14, 24.0, 38.0)],
            odd_rate: vec![],
        },
    );
}

/// The daemon's configuration: the reference bridge, `source`, HTTP on an
/// ephemeral port with its address file in `dir`.
fn daemon_config(dir: &Path, source: &str) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let head = &base[..base.find("\n[source]").unwrap()];
    let text = format!(
        "{head}\n[source]\n{source}\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"{}\"\n",
        dir.join("addr").display()
    );
    let p = dir.join("spanwatch.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// (kind, channel, t_ns) of each fault `replay --json` counts (recoveries
/// left out), with the daemon's name for the kind.
fn replay_faults(v: &serde_json::Value) -> Vec<(String, Option<String>, u64)> {
    v["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["active"] != false)
        .map(|f| {
            let kind = match f["kind"].as_str().unwrap() {
                "seq_gap" | "time_gap" => "gap",
                "non_finite" => "nan",
                "channel_stuck" => "stuck",
                "channel_dead" => "dead",
                "channel_clipped" => "clipped",
                other => other,
            };
            (
                kind.to_string(),
                f["channel"].as_str().map(String::from),
                f["t_ns"].as_u64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn replay_and_the_daemon_report_the_same_five_faults() {
    let dir = fresh_dir("faults-parity");
    let rec = dir.join("faulty.mcap");
    faulty_recording(&rec);

    let out = spanwatch(&["replay", rec.to_str().unwrap(), "--json"]);
    assert_eq!(
        out.status.code(),
        Some(3),
        "data faults, complete output: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let got = replay_faults(&v);
    let at = |s: f64| T0_NS + (s * 1e9) as u64;
    // What was put in, and where each check can first see it.
    let want: [(&str, Option<&str>, f64, f64); 5] = [
        ("gap", None, 5.05, 5.05),
        ("nan", Some("A05"), 8.0, 8.0),
        ("stuck", Some("A03"), 14.0, 14.0),
        ("clipped", Some("A07"), 20.0, 20.1),
        ("dead", Some("A15"), 34.0, 34.0 + BLOCK_S),
    ];
    assert_eq!(got.len(), 5, "{got:?}");
    for ((kind, ch, t), (wk, wch, from, to)) in got.iter().zip(want) {
        assert_eq!((kind.as_str(), ch.as_deref()), (wk, wch), "{got:?}");
        assert!(
            *t + 1_000_000 >= at(from) && *t <= at(to) + 1_000_000,
            "{kind} at {} s, expected in [{from}, {to}]",
            (*t - T0_NS) as f64 * 1e-9
        );
    }
    // The recoveries are listed too: A03 moves at 16 s, A15 lives at 38 s.
    let recovered: Vec<&str> = v["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["active"] == false)
        .map(|f| f["channel"].as_str().unwrap())
        .collect();
    assert!(
        recovered.contains(&"A03") && recovered.contains(&"A15"),
        "{recovered:?}"
    );
    let table = spanwatch(&["replay", rec.to_str().unwrap()]);
    assert_eq!(table.status.code(), Some(3));
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("5 data fault(s)"), "{text}");
    assert!(
        text.contains("channel A03 is stuck") && text.contains("channel A15 is dead"),
        "{text}"
    );

    let cfg = daemon_config(
        &dir,
        &format!(
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\n",
            rec.display()
        ),
    );
    let d = start(&cfg);
    wait_for("the replay to end", 60.0, || {
        status(d.addr)["source_done"] == true
    });
    let st = status(d.addr);
    let daemon: Vec<(String, Option<String>, u64)> = st["faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["kind"].as_str().unwrap().to_string(),
                f["channel"].as_str().map(String::from),
                f["t_ns"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(daemon.len(), got.len(), "daemon {daemon:?}\nreplay {got:?}");
    let block_ns = (BLOCK_S * 1e9) as u64;
    for (d, r) in daemon.iter().zip(&got) {
        assert_eq!(
            (&d.0, &d.1),
            (&r.0, &r.1),
            "daemon {daemon:?}\nreplay {got:?}"
        );
        assert!(d.2.abs_diff(r.2) <= block_ns, "{d:?} vs {r:?}");
    }
    let by_kind = &st["faults_by_kind"];
    for k in ["gap", "nan", "stuck", "clipped", "dead"] {
        assert_eq!(by_kind[k], 1, "{by_kind}");
    }
    // Nothing active at the end: A03 and A15 recovered, A07's clip aged out.
    assert_eq!(st["health"], serde_json::json!([]), "{}", st["health"]);
}

/// The walking-like recording of tests/replay.rs (two trials on A11, a small
/// sine elsewhere) with one block made odd or lost.
fn walking(path: &Path, drop: Vec<u64>, odd_rate: Vec<(u64, f64)>) {
    let sig = |c: usize, t: f64| match c {
        10 => sine(1.2, 5.0, t) * on(t, 5.0, 15.0) + sine(0.3, 5.0, t) * on(t, 20.0, 25.0),
        _ => sine(0.01, 7.0, t),
    };
    write_with(
        path,
        &Recipe {
            seconds: 30.0,
            signal: &sig,
            trials: vec![trial("S1-T1", 5.0, 14.0), trial("S1-T2", 20.0, 24.0)],
            drop_blocks: drop,
            nan_runs: vec![],
        },
        &Damage {
            odd_rate,
            ..Damage::default()
        },
    );
}

fn on(t: f64, a: f64, b: f64) -> f64 {
    if (a..b).contains(&t) {
        1.0
    } else {
        0.0
    }
}

/// Block 340 (17 s, between the trials) declares `rate`: replay goes on,
/// processes the other 599 blocks exactly as if 340 were lost, lists the
/// fault and exits 3.
fn one_odd_block(name: &str, rate: f64) -> serde_json::Value {
    let odd = tmp(&format!("{name}-odd.mcap"));
    let lost = tmp(&format!("{name}-lost.mcap"));
    walking(&odd, vec![], vec![(340, rate)]);
    walking(&lost, vec![340], vec![]);
    let out = spanwatch(&["replay", odd.to_str().unwrap(), "--json"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(!err.contains("memory allocation"), "{err}");
    let v = json(&out);
    let w = json(&spanwatch(&["replay", lost.to_str().unwrap(), "--json"]));
    assert_eq!(
        (v["blocks"].as_u64(), w["blocks"].as_u64()),
        (Some(600), Some(599))
    );
    assert_eq!(v["skipped_blocks"], 1);
    assert_eq!(v["used_samples"], w["used_samples"]);
    assert_eq!(v["used_samples"].as_u64(), Some(599 * 256));
    for key in ["trials", "channels"] {
        let (a, b) = (v[key].as_array().unwrap(), w[key].as_array().unwrap());
        assert_eq!(a.len(), b.len());
        assert!(!a.is_empty());
        for (x, y) in a.iter().zip(b) {
            for fig in ["rms_mps2", "peak_mps2", "mtvv_mps2"] {
                let (p, q) = (x[fig].as_f64(), y[fig].as_f64());
                if let (Some(p), Some(q)) = (p, q) {
                    assert!(
                        (p - q).abs() <= 1e-9 * q.abs().max(1e-9),
                        "{key} {fig}: {p} vs {q}"
                    );
                }
            }
        }
    }
    let faults = v["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    let f = &faults[0];
    assert_eq!(f["kind"], "unusable_stream");
    assert_eq!(f["seq"], 340);
    assert_eq!(f["sample_rate_hz"].as_f64(), Some(rate));
    assert!((f["t_s"].as_f64().unwrap() - 17.0).abs() < 1e-6, "{f}");
    f.clone()
}

#[test]
fn a_block_declaring_1e9_hz_is_one_fault_and_the_rest_is_processed() {
    let f = one_odd_block("rate-1e9", 1e9);
    assert!(f["key"].is_null(), "{f}");
    assert!(
        f["description"]
            .as_str()
            .unwrap()
            .contains("100000 Hz accepted"),
        "{f}"
    );
}

#[test]
fn a_block_at_16_hz_is_one_fault_naming_the_band_and_the_rest_is_processed() {
    let f = one_odd_block("rate-16", 16.0);
    assert_eq!(f["key"], "processing.bandpass_high_hz");
    let d = f["description"].as_str().unwrap();
    assert!(
        d.contains("16 Hz") && d.contains("processing.bandpass_high_hz"),
        "{d}"
    );
}

#[test]
fn a_recording_entirely_at_16_hz_says_so_and_exits_65() {
    let path = tmp("rate-16-all.mcap");
    walking(&path, vec![], (0..600).map(|k| (k, 16.0)).collect());
    for json_out in [true, false] {
        let mut args = vec!["replay", path.to_str().unwrap()];
        if json_out {
            args.push("--json");
        }
        let out = spanwatch(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(65), "{err}");
        assert!(err.contains("no usable data"), "{err}");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains("16 Hz") && text.contains("processing.bandpass_high_hz"),
            "the output names the rate and the key: {text}"
        );
        if json_out {
            let v = json(&out);
            assert_eq!(v["skipped_blocks"], 600);
            assert_eq!(v["used_samples"], 0);
            assert_eq!(
                v["faults"].as_array().unwrap().len(),
                1,
                "one fault, not 600"
            );
        } else {
            assert!(text.contains("no usable data"), "{text}");
        }
    }
}

#[test]
fn the_daemon_counts_pipeline_faults_and_survives_a_1e9_hz_block() {
    let dir = fresh_dir("faults-daemon-1e9");
    let rec = dir.join("odd.mcap");
    walking(&rec, vec![], vec![(340, 1e9)]);
    let cfg = daemon_config(
        &dir,
        &format!(
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\nat_end = \"exit\"\n",
            rec.display()
        ),
    );
    let out = spanwatch(&["run", "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("replay ended: 600 blocks, 2 trials, 1 faults"),
        "the summary counts the pipeline's fault: {err}"
    );
}

#[test]
fn a_candump_log_of_garbage_is_no_usable_data_for_the_daemon() {
    let dir = fresh_dir("faults-candump-garbage");
    let log = dir.join("garbage.log");
    std::fs::write(
        &log,
        "not a candump line\n\u{1}\u{2}\u{3} nor this\n(12.5) can0 XYZ#zz\n",
    )
    .unwrap();
    let cfg = daemon_config(
        &dir,
        &format!(
            "kind = \"candump\"\npath = \"{}\"\nspeed = 0.0\nat_end = \"exit\"\n",
            log.display()
        ),
    );
    let out = spanwatch(&["run", "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(65), "{err}");
    assert!(err.contains("no usable data: 0 block(s) read"), "{err}");
    // Three bad lines and the no-data fault, all in the summary.
    assert!(
        err.contains("candump replay ended: 0 blocks, 4 faults"),
        "{err}"
    );
}
