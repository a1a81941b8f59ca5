//! `spanwatch replay` end to end on hand-made recordings whose figures have
//! closed forms (a sine's RMS is A/sqrt 2 times the band-pass gain).

mod common;
use common::*;
use spanwatch::dsp::{butter, BandKind};

fn bandpass_gain(f: f64) -> f64 {
    butter(4, BandKind::BandPass(1.0, 10.0), FS)
        .unwrap()
        .frequency_response(f, FS)
        .0
}

/// Raised-cosine fade in over 1 s from `a` and out over 1 s up to `b`, so that
/// the band-pass sees no switch-on transient and the plateau is a pure sine.
fn taper(t: f64, a: f64, b: f64) -> f64 {
    if t < a || t > b {
        0.0
    } else if t < a + 1.0 {
        0.5 - 0.5 * (std::f64::consts::PI * (t - a)).cos()
    } else if t > b - 1.0 {
        0.5 - 0.5 * (std::f64::consts::PI * (b - t)).cos()
    } else {
        1.0
    }
}

fn walking_like(c: usize, t: f64) -> f64 {
    match c {
        // A11: a 5 Hz burst of 1.2 m/s^2 during trial 1, 0.3 during trial 2.
        10 => sine(1.2, 5.0, t) * taper(t, 5.0, 15.0) + sine(0.3, 5.0, t) * taper(t, 20.0, 25.0),
        _ => sine(0.01, 7.0, t) * taper(t, 0.0, 1e9),
    }
}

#[test]
fn replay_reports_each_trial_with_closed_form_figures() {
    let path = tmp("walking.mcap");
    write(
        &path,
        &Recipe {
            seconds: 30.0,
            signal: &walking_like,
            trials: vec![trial("S1-T1", 5.0, 14.0), trial("S1-T2", 20.0, 24.0)],
            drop_blocks: vec![],
            nan_runs: vec![],
        },
    );
    let out = spanwatch(&["replay", path.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let trials = v["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    let g = bandpass_gain(5.0);
    let t1 = &trials[0];
    assert_eq!(t1["trial"], "S1-T1");
    assert_eq!(t1["step_hz"], 1.9);
    let mtvv = t1["mtvv_mps2"].as_f64().unwrap();
    assert!(
        (mtvv / (1.2 * g / 2f64.sqrt()) - 1.0).abs() < 0.005,
        "MTVV {mtvv}"
    );
    let peak = t1["peak_mps2"].as_f64().unwrap();
    assert!((peak / (1.2 * g) - 1.0).abs() < 0.03, "peak {peak}");
    assert_eq!(t1["comfort_class"], "CL2");
    assert_eq!(t1["en1990_exceeded"], true);
    let t2 = &trials[1];
    assert!((t2["mtvv_mps2"].as_f64().unwrap() / (0.3 * g / 2f64.sqrt()) - 1.0).abs() < 0.005);
    assert_eq!(t2["comfort_class"], "CL1");
    assert_eq!(v["channels"].as_array().unwrap().len(), 18);
    assert!(v["faults"].as_array().unwrap().is_empty());
    assert!(v["campaign"]["synthetic"].as_bool().unwrap());

    let table = spanwatch(&["replay", path.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(
        text.contains("S1-T2") && text.contains("CL2") && text.contains("synthetic"),
        "{text}"
    );
}

#[test]
fn ambient_replay_gives_per_channel_rms() {
    let path = tmp("ambient.mcap");
    let sig = |c: usize, t: f64| sine(0.01 * (c + 1) as f64, 6.0, t) * taper(t, 0.0, 1e9);
    write(
        &path,
        &Recipe {
            seconds: 12.0,
            signal: &sig,
            trials: vec![],
            drop_blocks: vec![],
            nan_runs: vec![],
        },
    );
    let v = json(&spanwatch(&["replay", path.to_str().unwrap(), "--json"]));
    assert!(v["trials"].as_array().unwrap().is_empty());
    let g = bandpass_gain(6.0);
    for (c, ch) in v["channels"].as_array().unwrap().iter().enumerate() {
        let want = 0.01 * (c + 1) as f64 * g / 2f64.sqrt();
        let rms = ch["rms_mps2"].as_f64().unwrap();
        // The fade-in and the first second of the running RMS ramp up: the
        // mean over 12 s is a little below the plateau's.
        assert!(
            rms < want * 1.001 && rms > want * 0.9,
            "{}: {rms} vs {want}",
            ch["id"]
        );
        let peak = ch["peak_mps2"].as_f64().unwrap();
        assert!((peak / (0.01 * (c + 1) as f64 * g) - 1.0).abs() < 0.03);
    }
}

#[test]
fn gaps_and_nan_runs_are_reported_with_time_and_channel_and_not_spliced() {
    let path = tmp("faulty.mcap");
    write(
        &path,
        &Recipe {
            seconds: 30.0,
            signal: &walking_like,
            trials: vec![trial("S1-T1", 5.0, 14.0), trial("S1-T2", 20.0, 24.0)],
            // Block 100 starts at 5.0 s; A05 (column 4) is NaN from 8.0 to 8.1 s.
            drop_blocks: vec![100],
            nan_runs: vec![(4, 8.0, 8.1)],
        },
    );
    let out = spanwatch(&["replay", path.to_str().unwrap(), "--json"]);
    // Read to the end, output complete, data faults in it: exit 3.
    assert_eq!(out.status.code(), Some(3));
    let v = json(&out);
    let faults = v["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 2, "{faults:?}");
    assert_eq!(faults[0]["kind"], "seq_gap");
    assert_eq!(faults[0]["expected_seq"], 100);
    assert!((faults[0]["t_s"].as_f64().unwrap() - 5.05).abs() < 1e-3);
    assert_eq!(faults[1]["kind"], "non_finite");
    assert_eq!(faults[1]["channel"], "A05");
    assert_eq!(faults[1]["samples"], 512);
    assert!((faults[1]["t_s"].as_f64().unwrap() - 8.0).abs() < 1e-3);
    let trials = v["trials"].as_array().unwrap();
    assert_eq!(trials[0]["interrupted"], true);
    // After each restart the filters settle (2 s) and the RMS window fills
    // (1 s) before figures count again: no restart transient in the MTVV.
    let g = bandpass_gain(5.0);
    let m0 = trials[0]["mtvv_mps2"].as_f64().unwrap();
    assert!((m0 / (1.2 * g / 2f64.sqrt()) - 1.0).abs() < 0.005, "{m0}");
    assert!((trials[0]["peak_mps2"].as_f64().unwrap() / (1.2 * g) - 1.0).abs() < 0.01);
    assert_eq!(trials[1]["interrupted"], false);
    // The clean trial's figures are unaffected by the faults before it.
    assert!(
        (trials[1]["mtvv_mps2"].as_f64().unwrap() / (0.3 * g / 2f64.sqrt()) - 1.0).abs() < 0.005
    );
}

#[test]
fn truncated_recording_uses_the_prefix_and_reports_the_offset() {
    let path = tmp("truncated.mcap");
    write(
        &path,
        &Recipe {
            seconds: 30.0,
            signal: &walking_like,
            trials: vec![trial("S1-T1", 5.0, 14.0)],
            drop_blocks: vec![],
            nan_runs: vec![],
        },
    );
    let len = std::fs::metadata(&path).unwrap().len();
    let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.set_len(len * 6 / 10).unwrap();
    let out = spanwatch(&["replay", path.to_str().unwrap(), "--json"]);
    assert_eq!(
        out.status.code(),
        Some(65),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let blocks = v["blocks"].as_u64().unwrap();
    assert!(blocks > 300 && blocks < 600 * 6 / 10, "{blocks}");
    let off = v["damage"]["byte_offset"].as_u64().unwrap();
    assert!(off <= len * 6 / 10 && off > len / 3, "{off}");
    assert!(String::from_utf8_lossy(&out.stderr).contains(&format!("byte {off}")));
    // The trial ended before the damage: it is complete.
    assert_eq!(v["trials"][0]["interrupted"], false);
}

#[test]
fn bad_configuration_exits_78_with_file_key_and_line() {
    let path = tmp("bad.toml");
    let good = std::fs::read_to_string("config/frp-footbridge.toml").unwrap();
    let bad = good.replace("bandpass_order = 4", "bandpass_order = 40");
    let line = bad
        .lines()
        .position(|l| l.starts_with("bandpass_order"))
        .unwrap()
        + 1;
    std::fs::write(&path, bad).unwrap();
    for args in [
        vec!["check-config", path.to_str().unwrap()],
        vec!["replay", "nothing.mcap", "--config", path.to_str().unwrap()],
    ] {
        let out = spanwatch(&args);
        assert_eq!(out.status.code(), Some(78));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("bad.toml:{line}: key `processing.bandpass_order`")),
            "{err}"
        );
    }
    let out = spanwatch(&["check-config", "config/frp-footbridge.toml"]);
    assert!(out.status.success());
}

#[test]
fn missing_recording_is_exit_66() {
    let out = spanwatch(&["replay", "/nonexistent/x.mcap"]);
    assert_eq!(out.status.code(), Some(66));
}

#[test]
fn a_directory_is_missing_input_and_another_file_is_not_a_recording() {
    let dir = common::daemon::fresh_dir("replay-not-a-recording");
    for cmd in ["replay", "oma"] {
        let out = spanwatch(&[cmd, dir.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(66), "{cmd}: {err}");
        assert!(err.contains("is a directory, not a recording"), "{err}");
        assert!(out.stdout.is_empty(), "no empty table for a directory");
    }
    let text = dir.join("notes.txt");
    std::fs::write(&text, "a README, a CSV: anything but MCAP\n").unwrap();
    let out = spanwatch(&["replay", text.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(65), "{err}");
    assert!(err.contains("not an MCAP recording"), "{err}");
    assert!(!err.contains("damaged at byte 0"), "{err}");
    // A recording cut before its magic ends is still a truncated recording.
    let short = dir.join("short.mcap");
    std::fs::write(&short, [0x89u8, b'M', b'C']).unwrap();
    let out = spanwatch(&["replay", short.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(65));
}

/// A walker's 4th step harmonic (7.6 Hz, a pure sinusoid: zero damping)
/// during a logged trial of a hand-made SYNTHETIC recording: `oma` cuts the
/// trial out by default and says so, as the daemon keeps forced response out
/// of its window; `--include-forced` keeps it, and the harmonic comes out as
/// a "mode" of almost no damping, which is why it is not the default.
#[test]
fn oma_leaves_walking_trials_out_unless_asked() {
    let path = tmp("oma-forced.mcap");
    let signal = |c: usize, t: f64| {
        let shape = ((c % 6) as f64 + 1.0) / 6.0;
        let forced = if (10.0..170.0).contains(&t) {
            sine(0.3 * shape, 7.6, t)
        } else {
            0.0
        };
        forced + sine(0.002, 2.0 + 0.37 * c as f64, t)
    };
    write(
        &path,
        &Recipe {
            seconds: 180.0,
            signal: &signal,
            trials: vec![trial("S1-T1", 10.0, 170.0)],
            drop_blocks: vec![],
            nan_runs: vec![],
        },
    );
    let run = |extra: &[&str]| {
        let mut args = vec!["oma", path.to_str().unwrap(), "--json", "--quiet"];
        args.extend(extra);
        let o = spanwatch(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        json(&o)
    };
    let near_harmonic = |v: &serde_json::Value| {
        v["modes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| (m["frequency_hz"].as_f64().unwrap() - 7.6).abs() < 0.05)
            .count()
    };
    let default = run(&[]);
    let warnings = default["reliability"]["warnings"].to_string();
    assert!(warnings.contains("forced_response_excluded"), "{warnings}");
    assert_eq!(near_harmonic(&default), 0, "{}", default["modes"]);
    let forced = run(&["--include-forced"]);
    assert!(!forced["reliability"]["warnings"]
        .to_string()
        .contains("forced_response_excluded"));
    assert!(near_harmonic(&forced) >= 1, "{}", forced["modes"]);
    let zeta = forced["modes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| (m["frequency_hz"].as_f64().unwrap() - 7.6).abs() < 0.05)
        .unwrap()["damping_ratio"]
        .as_f64()
        .unwrap();
    assert!(zeta < 0.005, "the harmonic's damping {zeta}");
}
