//! Interop: files spanwatch writes decode with other people's readers:
//! MCAP recordings with the Python `mcap` + `mcap-ros2-support` readers,
//! candump logs with python-can.
//!
//! The Python side is `tests/interop/*.py`. The interpreter is
//! `$SPANWATCH_PYTHON` (CI sets it to a venv with tests/interop/requirements.txt);
//! without it the tests say so and pass, unless `SPANWATCH_REQUIRE_INTEROP=1`.

mod common;
use common::*;
use std::process::Command;

/// A small walking scenario (synthetic): 2 subjects x 1 crossing, a gap and a
/// NaN run, so every topic and an irregular seq appear in the file.
const SCENARIO: &str = r#"
name = "interop"
description = "synthetic: tiny campaign for the interop tests"
[campaign]
kind = "walking"
lead_in_s = 1.0
quiet_s = 2.0
subjects = [{ id = "S1", mass_kg = 71.8 }, { id = "S2", mass_kg = 68.8 }]
series = [{ subjects = ["S1", "S2"], step_hz = 1.9, speed_mps = 1.3, crossings = 1 }]
[faults]
gaps = [{ t_s = 4.0, duration_s = 0.2 }]
nan_runs = [{ channel = "A05", t_s = 6.0, duration_s = 0.1 }]
"#;

fn python() -> Option<String> {
    match std::env::var("SPANWATCH_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            assert!(
                std::env::var("SPANWATCH_REQUIRE_INTEROP").as_deref() != Ok("1"),
                "SPANWATCH_REQUIRE_INTEROP=1 but SPANWATCH_PYTHON is not set"
            );
            eprintln!("interop: SPANWATCH_PYTHON not set, Python readers not run (CI runs them)");
            None
        }
    }
}

fn run_py(py: &str, script: &str, args: &[&str]) {
    let out = Command::new(py)
        .arg(format!(
            "{}/tests/interop/{script}",
            env!("CARGO_MANIFEST_DIR")
        ))
        .args(args)
        .output()
        .expect("run python");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(out.status.success(), "{script} failed:\n{text}");
}

fn synth_files(name: &str, candump: bool) -> (std::path::PathBuf, std::path::PathBuf) {
    let scen = tmp(&format!("{name}.toml"));
    std::fs::write(&scen, SCENARIO).unwrap();
    let mcap = tmp(&format!("{name}.mcap"));
    let log = tmp(&format!("{name}.log"));
    let mut args = vec![
        "synth",
        scen.to_str().unwrap(),
        "-o",
        mcap.to_str().unwrap(),
        "--seed",
        "7",
    ];
    if candump {
        args.extend(["--candump", log.to_str().unwrap()]);
    }
    let out = spanwatch(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (mcap, log)
}

#[test]
fn python_mcap_readers_decode_every_topic_of_written_files() {
    let Some(py) = python() else { return };
    let (mcap, _) = synth_files("interop-mcap", false);
    run_py(&py, "check_mcap.py", &[mcap.to_str().unwrap()]);
    // A hand-made file too (different writer path: tests/common).
    let hand = tmp("interop-hand.mcap");
    write(
        &hand,
        &Recipe {
            seconds: 3.0,
            signal: &|c, t| sine(0.01 * c as f64, 5.0, t),
            trials: vec![trial("S1-T1", 1.0, 2.0)],
            drop_blocks: vec![5],
            nan_runs: vec![],
        },
    );
    run_py(&py, "check_mcap.py", &[hand.to_str().unwrap()]);
}

#[test]
fn python_can_reads_the_candump_log_frame_for_frame() {
    let (_, log) = synth_files("interop-can", true);
    // Our own reading of the log is the sidecar python-can is held to.
    let text = std::fs::read_to_string(&log).unwrap();
    let mut frames = Vec::new();
    for line in spanwatch::ingest::can::candump::Reader::new(text.as_bytes()) {
        let l = line.expect("spanwatch reads its own log");
        let f = &l.frame;
        frames.push(serde_json::json!({
            "time_us": l.time_ns / 1000,
            "channel": l.iface,
            "id": f.id,
            "extended": f.extended,
            "fd": f.fd,
            "brs": f.brs,
            "esi": f.esi,
            "data": f.data().iter().map(|b| format!("{b:02x}")).collect::<String>(),
        }));
    }
    // 6 nodes, 5 rows per i24 frame: ~1024 frames/s per node over the campaign.
    assert!(frames.len() > 6 * 1000 * 10, "{} frames", frames.len());
    let side = tmp("interop-can.log.json");
    std::fs::write(&side, serde_json::to_string(&frames).unwrap()).unwrap();
    let Some(py) = python() else { return };
    run_py(
        &py,
        "check_candump.py",
        &[log.to_str().unwrap(), side.to_str().unwrap()],
    );
}

/// Index of the 5120 Hz sample nearest to `t_ns` (clock alignment leaves a
/// sub-microsecond residue).
fn sample_index(t_ns: u64) -> i64 {
    ((t_ns as f64 - T0_NS as f64) * FS / 1e9).round() as i64
}

#[test]
fn candump_log_assembles_back_into_the_recorded_blocks() {
    use spanwatch::ingest::can::assemble::{Assembler, Output};
    use spanwatch::ingest::can::CanLayout;
    let (mcap, log) = synth_files("roundtrip-can", true);
    let mut layout = CanLayout::reference(spanwatch::cli::synth::CANDUMP_SCALE);
    // The synthetic nodes' frames arrive 150 us after their last row.
    layout.timing.latency_us = 150;
    let mut asm = Assembler::new(&layout);
    let text = std::fs::read_to_string(&log).unwrap();
    let mut out = Vec::new();
    let mut last = 0;
    for line in spanwatch::ingest::can::candump::Reader::new(text.as_bytes()) {
        let l = line.unwrap();
        last = l.time_ns;
        asm.push(l.time_ns, &l.frame, &mut out);
    }
    asm.tick(last + 1_000_000_000, &mut out);
    let blocks: Vec<_> = out
        .iter()
        .filter_map(|o| {
            if let Output::Block(b) = o {
                Some(b)
            } else {
                None
            }
        })
        .collect();
    assert!(!blocks.is_empty());
    // Every assembled sample equals the recording's sample at the same time
    // (within the 1e-6 m/s^2 quantisation), whatever the block boundaries.
    let mut recorded = std::collections::HashMap::new();
    for item in spanwatch::record::Reader::open(&mcap).unwrap() {
        if let spanwatch::record::Item::Accel(b) = item {
            for k in 0..b.n_samples() {
                recorded.insert(
                    sample_index(b.sample_time_ns(k)),
                    b.data[k * 18..(k + 1) * 18].to_vec(),
                );
            }
        }
    }
    let mut compared = 0;
    for b in &blocks {
        for k in 0..b.n_samples() {
            let t = b.sample_time_ns(k);
            if let Some(want) = recorded.get(&sample_index(t)) {
                for (c, (&a, &w)) in b.data[k * 18..(k + 1) * 18].iter().zip(want).enumerate() {
                    if w.is_finite() {
                        assert!((a - w).abs() <= 6e-7, "t {t} c {c}: {a} vs {w}");
                    }
                }
                compared += 1;
            }
        }
    }
    assert!(compared > 5120 * 5, "only {compared} samples compared");
}

/// Recordings as the Python `mcap` writer makes them (tests/interop/write_foreign.py):
/// zstd (its default), lz4, uncompressed, unchunked, and zstd without any summary, each
/// with a foreign ros2msg topic, a schemaless JSON topic, an attachment and foreign
/// metadata. Each must hold what the script wrote (its expected.json) and replay to the
/// same report as the uncompressed file, number for number; the uncompressed one must
/// replay as its copy written by spanwatch itself does.
#[test]
fn recordings_from_the_python_mcap_writer_replay_alike_in_every_compression() {
    use common::foreign::{check_against_expected, replay_json};
    use common::mcap_chunks::chunk_compressions;
    let Some(py) = python() else { return };
    let dir = tmp("python-writer");
    run_py(&py, "write_foreign.py", &[dir.to_str().unwrap()]);
    let expected: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("expected.json")).unwrap()).unwrap();
    let baseline_path = dir.join("none.mcap");
    let baseline = replay_json(&baseline_path);
    assert_eq!(baseline["blocks"], expected["blocks"]);
    let trials = baseline["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 1);
    assert!(trials[0]["mtvv_mps2"].as_f64().unwrap() > 0.1, "{trials:?}");
    assert!(
        baseline["faults"].as_array().unwrap().len() == 1,
        "the dropped block is the one fault: {}",
        baseline["faults"]
    );

    // The same data through spanwatch's own writer (its framing, uncompressed), in
    // the same order (a trial after the block that starts at its entry).
    let base = check_against_expected(&baseline_path, &expected);
    let own = dir.join("spanwatch-copy.mcap");
    let src = spanwatch::record::Reader::open(&baseline_path).unwrap();
    let (sensors, _) = src.sensors().unwrap();
    let mut w = spanwatch::record::Writer::create(
        &own,
        &src.campaign().unwrap(),
        &sensors,
        &Default::default(),
    )
    .unwrap();
    let mut trials = base.trials.iter().peekable();
    for b in &base.blocks {
        while let Some(t) = trials.next_if(|t| t.enter_ns < b.first_sample_ns) {
            w.write_trial(t).unwrap();
        }
        w.write_block(b).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(replay_json(&own), baseline, "spanwatch's copy");

    for v in expected["variants"].as_array().unwrap() {
        let v = v.as_str().unwrap();
        let path = dir.join(format!("{v}.mcap"));
        let bytes = std::fs::read(&path).unwrap();
        // What the writer made: chunks of the named compression, or none.
        let chunks = chunk_compressions(&bytes);
        match v {
            "unchunked" => assert!(chunks.is_empty()),
            _ => {
                let name = v.split('-').next().unwrap().replace("none", "");
                assert!(
                    chunks.len() > 1 && chunks.iter().all(|c| *c == name),
                    "{v}: {chunks:?}"
                );
            }
        }
        let summary = mcap::Summary::read(&bytes).unwrap();
        assert_eq!(summary.is_none(), v == "zstd-bare", "{v}");
        let read = check_against_expected(&path, &expected);
        assert!(read.blocks == base.blocks, "{v}: blocks differ");
        assert_eq!(replay_json(&path), baseline, "{v}");
    }
}

/// The daemon's own recording of a walking replay: every derived topic
/// (`/spanwatch/rms`, `modes`, `crossings`, `alerts`, `faults`) carries its
/// real JSON schema (`daemon/record/schemas`), and every message the daemon
/// wrote validates against it with Python's `jsonschema`, an implementation
/// that is not ours. A field added to a message and not to its schema (the
/// schemas are closed) fails here.
#[test]
fn the_daemons_derived_topics_validate_against_their_json_schemas() {
    use common::daemon::*;
    let Some(py) = python() else { return };
    let dir = fresh_dir("interop-derived");
    // Synthetic: two crossings, a gap and a NaN run (the first crossing, cut
    // by the gap, is not compared), OMA on a 15 s window over the forced
    // response, so all five topics get messages.
    let scenario = "name = \"interop-derived\"\ndescription = \"synthetic: 2 crossings, a gap, a NaN run\"\n[campaign]\nkind = \"walking\"\nquiet_s = 6.0\nspeed_sd_mps = 0.0\nsubjects = [ { id = \"S1\", mass_kg = 71.8 } ]\nseries = [ { subjects = [\"S1\"], step_hz = 1.9, speed_mps = 1.3, crossings = 2 } ]\n[faults]\ngaps = [{ t_s = 4.0, duration_s = 0.2 }]\nnan_runs = [{ channel = \"A05\", t_s = 6.0, duration_s = 0.1 }]\n";
    let (rec, _) = synth(&dir, "walk", scenario, 5, false);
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
                "[live]\noma_ambient_only = false\n\n[oma.window]",
            ),
        ],
    );
    let d = start(&cfg);
    wait_for("the replay to end", 240.0, || {
        status(d.addr)["source_done"] == true
    });
    stop(d);
    let recorded: Vec<_> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(recorded.len(), 1, "{recorded:?}");
    let mut args = vec![recorded[0].to_str().unwrap()];
    for t in spanwatch::record::topics::DERIVED {
        args.extend(["--require", t.topic]);
    }
    run_py(&py, "check_mcap.py", &args);
}
