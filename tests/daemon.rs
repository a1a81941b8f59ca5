//! `spanwatch run` end to end: the binary on an accelerated replay of a
//! hand-made recording, on an ephemeral port; /metrics scraped, webhook
//! alerts received on a local server, SIGTERM and the recording read back,
//! kill -9 mid-run and the readable prefix read back, and the exit codes.

mod common;
use common::daemon::*;
use common::*;
use spanwatch::record::reader::{Item, Reader};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// A11 rings at 2 m/s^2 (running RMS ~1.3: CL3) from 3 to 7 s; the other
/// channels carry a small sine (never stuck or dead); block 60 is lost.
fn signal_fn(c: usize, t: f64) -> f64 {
    let burst = if (3.0..7.0).contains(&t) {
        sine(2.0, 6.0, t)
    } else {
        0.0
    };
    (if c == 10 { burst } else { 0.0 }) + sine(0.01, 3.0 + 0.1 * c as f64, t)
}

#[test]
fn accelerated_replay_metrics_webhook_sigterm_and_the_recording() {
    let dir = fresh_dir("run-main");
    let rec = dir.join("in.mcap");
    let seconds = 12.0;
    write(
        &rec,
        &Recipe {
            seconds,
            signal: &signal_fn,
            trials: vec![],
            drop_blocks: vec![60],
            nan_runs: vec![],
        },
    );
    let written = (seconds * FS / 256.0) as u64 - 1;
    let (url, alerts) = webhook_server();
    let hooks = format!(
        "[[alerts.hooks]]\nname = \"test\"\nevents = [\"comfort\", \"fault\"]\nwebhook = \"{url}\"\ntimeout_s = 2.0\nretries = 1\nmax_per_minute = 1000\n"
    );
    let cfg = config(&dir, &rec, 8.0, &hooks);
    // A recording from 2020 in the recording directory: retention
    // (keep_days = 30) deletes it at start.
    std::fs::create_dir_all(dir.join("rec")).unwrap();
    let stale = dir.join("rec/spanwatch-20200101T000000Z-0000.mcap");
    std::fs::write(&stale, b"old").unwrap();
    std::fs::File::options()
        .write(true)
        .open(&stale)
        .unwrap()
        .set_modified(std::time::UNIX_EPOCH + Duration::from_secs(1_577_836_800))
        .unwrap();
    let mut d = start(&cfg);
    assert_eq!(get(d.addr, "/health"), (200, "ok\n".into()));
    wait_for("the replay to end", 20.0, || {
        status(d.addr)["source_done"] == true
    });
    let (code, m) = get(d.addr, "/metrics");
    assert_eq!(code, 200);
    assert_eq!(metric(&m, "spanwatch_blocks_total"), Some(written as f64));
    assert_eq!(
        metric(&m, "spanwatch_samples_total"),
        Some((written * 256) as f64)
    );
    assert_eq!(
        metric(&m, "spanwatch_faults_total{kind=\"gap\"}"),
        Some(1.0)
    );
    assert!(
        metric(&m, "spanwatch_comfort_changes_total").unwrap() >= 2.0,
        "{m}"
    );
    assert_eq!(metric(&m, "spanwatch_source_done"), Some(1.0));
    // The last block was taken during this replay (wall clock, seconds).
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    let last = metric(&m, "spanwatch_last_block_timestamp_seconds").unwrap();
    assert!(
        now - 60.0 < last && last <= now + 1.0,
        "{last} vs now {now}"
    );
    let info = format!(
        "spanwatch_build_info{{version=\"{}\"}}",
        env!("CARGO_PKG_VERSION")
    );
    assert_eq!(metric(&m, &info), Some(1.0));
    assert_eq!(metric(&m, "spanwatch_recordings_pruned_total"), Some(1.0));
    assert!(!stale.exists());
    // At the end A11 is quiet again: its running RMS is the 0.01 sine's.
    let a11 = metric(
        &m,
        "spanwatch_rms_meters_per_second_squared{channel=\"A11\"}",
    )
    .unwrap();
    assert!(a11 < 0.01, "{a11}");
    // Beside it the ISO 2631-1 Wk-weighted running RMS (5120 Hz: weighted).
    let wk = metric(
        &m,
        "spanwatch_weighted_rms_meters_per_second_squared{channel=\"A11\",weighting=\"Wk\"}",
    )
    .unwrap();
    assert!(wk.is_finite() && wk > 0.0 && wk < 0.02, "{wk}");
    promtool(&m);

    let st = status(d.addr);
    assert_eq!(st["channels"].as_array().unwrap().len(), 18);
    assert!(
        st["latency_ms"]["p99"].as_f64().unwrap() < 50.0,
        "{}",
        st["latency_ms"]
    );
    wait_for("webhook alerts", 10.0, || {
        let a = alerts.lock().unwrap();
        a.iter()
            .any(|v| v["kind"] == "comfort" && v["subkind"] == "entered" && v["channel"] == "A11")
            && a.iter()
                .any(|v| v["kind"] == "fault" && v["subkind"] == "gap")
    });
    let entered = alerts
        .lock()
        .unwrap()
        .iter()
        .filter(|v| v["kind"] == "comfort" && v["subkind"] == "entered")
        .map(|v| v["detail"]["to"].as_str().unwrap().to_string())
        .collect::<Vec<_>>();
    assert!(entered.contains(&"CL3".to_string()), "{entered:?}");
    wait_for("the hook counter", 5.0, || {
        metric(
            &get(d.addr, "/metrics").1,
            "spanwatch_hook_deliveries_total{hook=\"test\"}",
        )
        .unwrap_or(0.0)
            >= 2.0
    });

    signal(&d.child, libc::SIGTERM);
    assert!(wait_exit(&mut d.child, 10.0).success());
    let (seqs, topics, damaged) = read_recordings(&dir.join("rec"));
    let expected: Vec<u64> = (0..written + 1).filter(|k| *k != 60).collect();
    assert_eq!(
        seqs, expected,
        "every block that went in is in the recording"
    );
    assert_eq!(
        damaged,
        vec![false],
        "SIGTERM finalises the file with its summary"
    );
    for t in ["/spanwatch/rms", "/spanwatch/faults", "/spanwatch/alerts"] {
        assert!(
            topics.iter().any(|x| x == t),
            "no {t} in {:?}",
            topics.len()
        );
    }
}

fn promtool(metrics: &str) {
    let required = std::env::var("SPANWATCH_REQUIRE_PROMTOOL").is_ok_and(|v| v == "1");
    let child = Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) => {
            assert!(!required, "promtool required but not runnable: {e}");
            eprintln!("note: promtool not found ({e}); /metrics not checked with it");
            return;
        }
    };
    child
        .stdin
        .take()
        .unwrap()
        .write_all(metrics.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "promtool check metrics: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn kill_9_mid_run_leaves_a_readable_prefix() {
    let dir = fresh_dir("run-kill");
    let rec = dir.join("in.mcap");
    write(
        &rec,
        &Recipe {
            seconds: 10.0,
            signal: &signal_fn,
            trials: vec![],
            drop_blocks: vec![],
            nan_runs: vec![],
        },
    );
    let cfg = config(&dir, &rec, 2.0, "");
    let mut d = start(&cfg);
    // 2.5 s of wall time at 2x: ~5 s of data, ~100 blocks.
    wait_for("blocks", 10.0, || {
        status(d.addr)["blocks"].as_u64().unwrap() >= 100
    });
    let seen = status(d.addr)["blocks"].as_u64().unwrap();
    signal(&d.child, libc::SIGKILL);
    let st = wait_exit(&mut d.child, 5.0);
    assert!(!st.success());
    let (seqs, _, damaged) = read_recordings(&dir.join("rec"));
    assert_eq!(damaged, vec![true], "a killed daemon writes no summary");
    assert_eq!(
        seqs,
        (0..seqs.len() as u64).collect::<Vec<_>>(),
        "a contiguous prefix"
    );
    // Chunks close every 0.5 s of wall time: at 2x at most ~1 s of data
    // (20 blocks) plus the recorder queue's lag may be lost.
    assert!(
        seqs.len() as u64 + 40 >= seen,
        "read {} of {seen} blocks",
        seqs.len()
    );
}

#[test]
fn exit_codes_for_missing_input_bad_config_and_no_can() {
    let dir = fresh_dir("run-codes");
    let cfg = config(&dir, &dir.join("missing.mcap"), 1.0, "");
    let out = spanwatch(&["run", "--config", cfg.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(66),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("listen = \"127.0.0.1:0\"", "listen = \"nowhere\"");
    std::fs::write(&cfg, text).unwrap();
    let out = spanwatch(&["run", "--config", cfg.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("http.listen"));

    let base = std::fs::read_to_string(&cfg).unwrap();
    let head = &base[..base.find("\n[source]").unwrap()];
    std::fs::write(
        &cfg,
        format!("{head}\n[source]\nkind = \"socketcan\"\ninterface = \"vcan0\"\n"),
    )
    .unwrap();
    let out = spanwatch(&["run", "--config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(69), "{err}");
    if !Path::new("/proc/net/can").exists() {
        assert!(err.contains("the kernel has no CAN support"), "{err}");
    }
}

/// Ambient vibration of the reference bridge with its first mode 7 % lower
/// than configured (a stiffness loss): the daemon's OMA window must track
/// all three modes, the first at the shifted frequency, and raise one
/// `modal_shift` alert for it alone, against the configured baseline.
#[test]
fn oma_in_the_daemon_tracks_the_modes_and_alerts_a_shifted_one() {
    let dir = fresh_dir("run-oma");
    let shift = -0.07;
    let (rec, _) = synth(
        &dir,
        "ambient",
        &format!(
            "name = \"daemon-oma-test\"\ndescription = \"synthetic: 150 s ambient, mode 1 shifted\"\nsensor_noise_rms_mps2 = 2e-4\n[campaign]\nkind = \"ambient\"\nduration_s = 150.0\nmode_rms_mps2 = [0.008, 0.004, 0.004]\nforce_lowpass_hz = 40.0\n[frequency_shift]\nvalue = {shift}\nmodes = \"first\"\n"
        ),
        41,
        false,
    );
    let (url, alerts) = webhook_server();
    let cfg = config_with(
        &dir,
        &format!(
            // speed 0: every scheduled analysis runs (the source waits for
            // OMA), so the tracks are the same on every run and machine.
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\n",
            rec.display()
        ),
        &hook(&url, "\"modal_shift\""),
        &[
            ("length_s = 600.0", "length_s = 150.0"),
            ("update_interval_s = 60.0", "update_interval_s = 30.0"),
        ],
    );
    let d = start(&cfg);
    wait_for("the replay to end and an analysis", 240.0, || {
        let st = status(d.addr);
        st["source_done"] == true && !st["modes"].as_array().unwrap().is_empty()
    });
    let st = status(d.addr);
    let modes = st["modes"].as_array().unwrap().clone();
    let f = |m: &serde_json::Value| m["frequency_hz"].as_f64().unwrap();
    let near = |target: f64| {
        modes
            .iter()
            .find(|m| (f(m) / target - 1.0).abs() < 0.01)
            .unwrap_or_else(|| panic!("no mode within 1 % of {target} Hz in {modes:?}"))
    };
    let m1 = near(7.66 * (1.0 + shift));
    assert_eq!(m1["reference"], "config");
    assert_eq!(m1["mode"], "1", "the first configured mode");
    assert_eq!(m1["reference_frequency_hz"].as_f64(), Some(7.66));
    let zeta = m1["damping_ratio"].as_f64().unwrap();
    assert!((zeta - 0.014).abs() < 0.004, "mode 1 damping {zeta}");
    near(10.96);
    near(15.01);
    wait_for("the modal_shift alert", 10.0, || {
        !alerts_of(&alerts, "modal_shift").is_empty()
    });
    let (_, m) = get(d.addr, "/metrics");
    assert!(
        metric(&m, "spanwatch_oma_runs_total").unwrap() >= 1.0,
        "{m}"
    );
    let series = "spanwatch_mode_reference_frequency_hertz{mode=\"1\",reference=\"config\"}";
    assert_eq!(metric(&m, series), Some(7.66), "{m}");
    assert!(
        metric(
            &m,
            "spanwatch_alerts_total{kind=\"modal_shift\",channel=\"\"}"
        )
        .unwrap()
            >= 1.0,
        "{m}"
    );
    promtool(&m);
    stop(d);
    let shifts = alerts_of(&alerts, "modal_shift");
    assert_eq!(shifts.len(), 1, "only mode 1 moved: {shifts:?}");
    let rel = shifts[0]["detail"]["relative_shift"].as_f64().unwrap();
    assert!((rel - shift).abs() < 0.01, "{rel}");
    assert_eq!(shifts[0]["detail"]["track"], m1["track"]);

    // The daemon's own recording, replayed with a report: the tracked modes
    // come back from its /spanwatch/modes messages as the tracks figure.
    let recorded: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(recorded.len(), 1);
    let report = dir.join("report");
    let out = spanwatch(&[
        "replay",
        "--quiet",
        "--json",
        recorded[0].to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("Tracked modes over time"), "no tracks figure");
    // The page says what it was made from: the input's SHA-256 as
    // sha256sum prints it, the command, the configuration and the version.
    let sum = std::process::Command::new("sha256sum")
        .arg(&recorded[0])
        .output()
        .unwrap();
    let sum = String::from_utf8_lossy(&sum.stdout);
    let sum = sum.split_whitespace().next().unwrap();
    assert_eq!(sum.len(), 64);
    assert!(html.contains(&format!("SHA-256 {sum}")), "input hash");
    assert!(html.contains("replay --quiet --json"), "command line");
    assert!(html.contains(&format!("spanwatch {}", env!("CARGO_PKG_VERSION"))));
    assert!(html.contains("<th>configuration</th>"));
    assert!(
        html.contains(&format!("{} track(s)", modes.len())),
        "track count"
    );
}

/// Walking crossings (trial messages present) through the daemon's live
/// comparison. Walkers as MSDA bodies: the embedded HSI model predicts
/// them and nothing is raised. The same crossings as moving forces (the
/// bridge without HSI, responding ~2.6x more): every crossing exceeds the
/// prediction and raises `prediction_exceeded`.
/// One walker, two crossings at 1.9 Hz and 1.3 m/s; `hsi` false: moving forces.
fn walking_scenario(hsi: bool) -> String {
    format!(
        "name = \"daemon-walking-test\"\ndescription = \"synthetic: 2 crossings at 1.9 Hz, hsi = {hsi}\"\n[campaign]\nkind = \"walking\"\nquiet_s = 6.0\nspeed_sd_mps = 0.0\nsubjects = [ {{ id = \"S1\", mass_kg = 71.8 }} ]\nseries = [ {{ subjects = [\"S1\"], step_hz = 1.9, speed_mps = 1.3, crossings = 2 }} ]\n[hsi]\nenabled = {hsi}\n"
    )
}

#[test]
fn prediction_exceeded_only_when_the_bridge_outgrows_the_model() {
    let dir = fresh_dir("run-predict");
    let mut ratios = Vec::new();
    for hsi in [true, false] {
        let (rec, _) = synth(
            &dir,
            &format!("walk-{hsi}"),
            &walking_scenario(hsi),
            7,
            false,
        );
        let (url, alerts) = webhook_server();
        let cfg = config_with(
            &dir,
            &format!(
                "kind = \"mcap\"\npath = \"{}\"\nspeed = 20.0\n",
                rec.display()
            ),
            &hook(&url, "\"prediction_exceeded\""),
            &[],
        );
        let d = start(&cfg);
        wait_for("the replay to end and two comparisons", 240.0, || {
            let st = status(d.addr);
            st["source_done"] == true && st["crossings"].as_array().unwrap().len() == 2
        });
        let st = status(d.addr);
        let r: Vec<f64> = st["crossings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["ratio"].as_f64().unwrap())
            .collect();
        // Each walker takes the deck above the CL1 the HIVOSS crowd check
        // allows for such traffic (TC1): the 4th harmonic the guide leaves out.
        for c in st["crossings"].as_array().unwrap() {
            let d = &c["design_check"];
            assert_eq!(d["guide_class"], "CL1", "{d}");
            assert_eq!(d["beyond_guide"], d["measured_class"] != "CL1", "{d}");
            // One walker at a time, counted from the logged trial windows.
            assert_eq!(d["walkers"], 1, "{d}");
            assert_eq!(d["walkers_from"], "trials", "{d}");
            assert_eq!(d["traffic_class"], "TC1", "{d}");
        }
        if !hsi {
            wait_for("two prediction_exceeded alerts", 10.0, || {
                alerts_of(&alerts, "prediction_exceeded").len() == 2
            });
        }
        stop(d);
        let raised = alerts_of(&alerts, "prediction_exceeded");
        assert_eq!(raised.len(), if hsi { 0 } else { 2 }, "hsi {hsi}: {r:?}");
        ratios.push(r);
    }
    for r in &ratios[0] {
        assert!((0.85..1.15).contains(r), "HSI walkers: ratio {r}");
    }
    for r in &ratios[1] {
        // Without the bodies' damping the 4th-harmonic resonance is ~1.4x
        // higher (the identified VDLFs, not ISO's: that is the MF model's 2.6x).
        assert!((1.3..1.8).contains(r), "moving forces: ratio {r}");
    }
}

/// The candump source under `run`: the same synthetic campaign as a
/// recording and as a `candump -l` log with frames cut out of it. The log's
/// samples are the recording's within the 1e-6 m/s^2 quantisation, the cut
/// becomes a gap (never spliced), and everything after it is processed.
#[test]
fn a_candump_log_with_lost_frames_runs_through_the_same_pipeline() {
    let dir = fresh_dir("run-candump");
    let (rec, log) = synth(
        &dir,
        "amb",
        "name = \"daemon-candump-test\"\ndescription = \"synthetic: 12 s ambient\"\n[campaign]\nkind = \"ambient\"\nduration_s = 12.0\nmode_rms_mps2 = [0.02, 0.01, 0.01]\nforce_lowpass_hz = 40.0\n",
        5,
        true,
    );
    // Cut 0.5 s of frames of every node out of the middle of the log.
    let text = std::fs::read_to_string(&log).unwrap();
    let t0: f64 = text.lines().next().unwrap()[1..18].parse().unwrap();
    let mut kept = String::new();
    let mut cut = 0;
    for l in text.lines() {
        let t: f64 = l[1..18].parse().unwrap();
        if (4.0..4.5).contains(&(t - t0)) {
            cut += 1;
        } else {
            kept.push_str(l);
            kept.push('\n');
        }
    }
    assert!(cut > 0);
    let cut_log = dir.join("cut.log");
    std::fs::write(&cut_log, kept).unwrap();

    let cfg = config_with(
        &dir,
        &format!(
            "kind = \"candump\"\npath = \"{}\"\nspeed = 0.0\n",
            cut_log.display()
        ),
        "",
        &[],
    );
    let d = start(&cfg);
    wait_for("the replay to end", 240.0, || {
        status(d.addr)["source_done"] == true
    });
    let (_, m) = get(d.addr, "/metrics");
    stop(d);
    assert!(
        metric(&m, "spanwatch_faults_total{kind=\"gap\"}").unwrap() >= 1.0,
        "{m}"
    );

    // What the daemon recorded from the log, against the synth's recording.
    let blocks = |p: &Path| -> Vec<spanwatch::block::AccelBlock> {
        Reader::open(p)
            .unwrap()
            .filter_map(|it| match it {
                Item::Accel(b) => Some(b),
                _ => None,
            })
            .collect()
    };
    let original = blocks(&rec);
    assert_eq!(original.len(), 240);
    let files: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1);
    let got = blocks(&files[0]);
    // The host grid starts at the first frame after clock lock, so its
    // blocks need not start where the recording's do: compare sample by
    // sample. Times are late by the synthetic nodes' 150 us transport
    // latency (the reference layout's `latency_us` is 0).
    let period_ns = 1e9 / FS;
    let n_ch = 18;
    let row = |n: usize| {
        let b = &original[n / 256];
        &b.data[(n % 256) * n_ch..(n % 256 + 1) * n_ch]
    };
    let mut covered = vec![false; 240 * 256];
    for b in &got {
        assert_eq!(*b.channels, *original[0].channels);
        let pos = (b.first_sample_ns - T0_NS) as f64 - 150e3;
        let n0 = (pos / period_ns).round();
        assert!(
            (pos - n0 * period_ns).abs() < 5e3,
            "block at {pos} ns is off the grid"
        );
        for k in 0..b.data.len() / n_ch {
            let n = n0 as usize + k;
            let worst = b.data[k * n_ch..(k + 1) * n_ch]
                .iter()
                .zip(row(n))
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(worst <= 0.6e-6, "sample {n} differs by {worst}");
            assert!(!covered[n], "sample {n} twice");
            covered[n] = true;
        }
    }
    // Lost: the clock-lock lead-in, and the blocks the cut touches (a block
    // is given up whole when a node has not delivered all of it). Nothing else.
    let lost_s: Vec<f64> = (0..covered.len())
        .filter(|&n| !covered[n])
        .map(|n| n as f64 / FS)
        .collect();
    let lead_in = lost_s.iter().take_while(|&&t| t < 1.0).count();
    // The frames that train the clock alignment (lock_frames = 128 frames
    // of 5 rows) carry no samples out.
    assert_eq!(lead_in, 127 * 5, "samples before lock");
    let rest = &lost_s[lead_in..];
    assert!(
        rest.iter().all(|&t| (3.9..4.6).contains(&t)),
        "lost outside the cut: {:?}",
        rest.iter()
            .filter(|&&t| !(3.9..4.6).contains(&t))
            .take(5)
            .collect::<Vec<_>>()
    );
    let n_rest = rest.len() as f64;
    assert!(
        (0.5 * FS..=0.6 * FS).contains(&n_rest),
        "{n_rest} samples lost for a 0.5 s cut"
    );
}

/// The same walking campaign as a candump log carries no trial messages:
/// the daemon must find both crossings in the response itself, estimate the
/// step frequency from its 4th harmonic and still match the HSI prediction.
#[test]
fn crossings_are_found_in_the_response_when_no_trial_messages_come() {
    let dir = fresh_dir("run-detect");
    let (_, log) = synth(&dir, "walk", &walking_scenario(true), 7, true);
    let cfg = config_with(
        &dir,
        &format!(
            "kind = \"candump\"\npath = \"{}\"\nspeed = 20.0\n",
            log.display()
        ),
        "",
        &[],
    );
    let d = start(&cfg);
    wait_for("the replay to end", 240.0, || {
        status(d.addr)["source_done"] == true
    });
    wait_for("the comparisons", 10.0, || {
        status(d.addr)["crossings"].as_array().unwrap().len() >= 2
    });
    let st = status(d.addr);
    stop(d);
    let c = st["crossings"].as_array().unwrap();
    assert_eq!(c.len(), 2, "{c:?}");
    for x in c {
        assert_eq!(x["source"], "response");
        let step = x["step_hz"].as_f64().unwrap();
        assert!((step - 1.9).abs() < 0.03, "step frequency {step}");
        let r = x["ratio"].as_f64().unwrap();
        assert!((0.8..1.2).contains(&r), "ratio {r}: {x}");
    }
}

/// A walker's 4th step harmonic (7.6 Hz, beside mode 1) is a sinusoid that
/// SSI-data reports as an almost undamped mode. With the OMA window fed the
/// walking response (`oma_ambient_only = false`) the daemon tracks it; by
/// default the forced response is kept out of the window and it does not.
#[test]
fn forced_response_is_kept_out_of_the_oma_window() {
    let dir = fresh_dir("run-oma-gate");
    let (rec, _) = synth(&dir, "walk", &walking_scenario(true), 11, false);
    let mut tracked = Vec::new();
    for ambient_only in [false, true] {
        let cfg = config_with(
            &dir,
            &format!(
                "kind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\n",
                rec.display()
            ),
            "",
            &[
                ("length_s = 600.0", "length_s = 15.0"),
                ("min_length_s = 120.0", "min_length_s = 8.0"),
                ("update_interval_s = 60.0", "update_interval_s = 4.0"),
                (
                    "[oma.window]",
                    &format!("[live]\noma_ambient_only = {ambient_only}\n\n[oma.window]"),
                ),
            ],
        );
        let d = start(&cfg);
        wait_for("the replay to end", 240.0, || {
            status(d.addr)["source_done"] == true
        });
        // At speed 0 every analysis finished before the data went on.
        let st = status(d.addr);
        let (_, m) = get(d.addr, "/metrics");
        stop(d);
        let excluded = metric(&m, "spanwatch_oma_excluded_blocks_total").unwrap();
        assert_eq!(excluded > 0.0, ambient_only, "{excluded} blocks excluded");
        let near_mode_1: Vec<(f64, f64)> = st["modes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                (
                    m["frequency_hz"].as_f64().unwrap(),
                    m["damping_ratio"].as_f64().unwrap(),
                )
            })
            .filter(|(f, _)| (f / 7.6 - 1.0).abs() < 0.03)
            .collect();
        eprintln!("oma_ambient_only = {ambient_only}: near 7.6 Hz {near_mode_1:?}, {excluded} blocks excluded");
        tracked.push(near_mode_1);
    }
    assert!(
        tracked[0].iter().any(|&(_, z)| z < 0.005),
        "walking data in the window: the harmonic as a mode below 0.5 % damping, got {:?}",
        tracked[0]
    );
    assert!(
        tracked[1].iter().all(|&(_, z)| z >= 0.005),
        "forced response kept out: no such mode, got {:?}",
        tracked[1]
    );
}
