//! `/environment` end to end (issue 13, item 1): read by `replay` and the
//! daemon, held until the next reading, a sensor that stops reporting is a
//! fault, the daemon records the readings. SYNTHETIC recording: quiet sines
//! and two temperature sensors, T02 falling silent at 60 s.

mod common;
use common::daemon::*;
use common::*;
use spanwatch::campaign::{reference_layout, CampaignInfo, EnvReading};
use spanwatch::record::reader::{Item, Reader};
use spanwatch::record::writer::{Writer, WriterOptions};
use std::path::Path;
use std::sync::Arc;

const SECONDS: u64 = 120;

fn reading(sensor: &str, t_s: u64, temp: f64) -> EnvReading {
    EnvReading {
        time_ns: T0_NS + t_s * 1_000_000_000,
        sensor: sensor.into(),
        temperature_c: temp,
        humidity_pct: Some(80.0),
        wind_mps: None,
    }
}

/// 120 s of 18 quiet channels at 5120 Hz; T01 every 10 s (5 -> 6.1 degC),
/// T02 every 10 s until 60 s; one reading at 1e6 degC (a bad message).
fn write_recording(path: &Path) {
    let sensors = reference_layout(9.7);
    let channels: Arc<[String]> = sensors.iter().map(|s| s.id.clone()).collect();
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "test".into(),
        description: "synthetic: quiet sines with two temperature sensors".into(),
        synthetic: true,
        extra: Default::default(),
    };
    let mut w = Writer::create(path, &info, &sensors, &WriterOptions::default()).unwrap();
    let rows = 2560usize;
    for k in 0..(SECONDS * 2) {
        let t0 = k as f64 * 0.5;
        if k % 20 == 0 {
            let s = t0 as u64;
            w.write_environment(&reading("T01", s, 5.0 + 0.01 * s as f64))
                .unwrap();
            if s <= 60 {
                w.write_environment(&reading("T02", s, 7.0)).unwrap();
            }
            if s == 30 {
                w.write_environment(&reading("T03", s, 1e6)).unwrap();
            }
        }
        let mut data = Vec::with_capacity(rows * 18);
        for i in 0..rows {
            let t = t0 + i as f64 / FS;
            for c in 0..18 {
                data.push(sine(0.01, 6.0 + 0.2 * c as f64, t) as f32);
            }
        }
        w.write_block(&spanwatch::block::AccelBlock {
            first_sample_ns: T0_NS + k * 500_000_000,
            seq: k,
            sample_rate_hz: FS,
            channels: channels.clone(),
            data,
        })
        .unwrap();
    }
    w.finish().unwrap();
}

fn cfg_extra() -> &'static str {
    "[environment]\nstale_s = 30.0\n"
}

#[test]
fn replay_holds_readings_and_reports_a_sensor_that_stops() {
    let dir = fresh_dir("env-replay");
    let rec = dir.join("env.mcap");
    write_recording(&rec);
    let cfg = config(&dir, &rec, 0.0, cfg_extra());
    let out = spanwatch(&[
        "replay",
        rec.to_str().unwrap(),
        "--json",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let env = v["environment"].as_array().unwrap();
    assert_eq!(env.len(), 2, "{env:?}");
    let t01 = &env[0];
    assert_eq!(t01["latest"]["sensor"], "T01");
    assert_eq!(t01["readings"], 12);
    assert_eq!(t01["min_temperature_c"], 5.0);
    assert!((t01["max_temperature_c"].as_f64().unwrap() - 6.1).abs() < 1e-9);
    assert_eq!(t01["stale"], false);
    assert_eq!(env[1]["latest"]["sensor"], "T02");
    assert_eq!(env[1]["readings"], 7);
    assert_eq!(env[1]["stale"], true);
    let faults = v["faults"].as_array().unwrap();
    let stale: Vec<&serde_json::Value> = faults
        .iter()
        .filter(|f| f["kind"] == "environment_stale")
        .collect();
    assert_eq!(stale.len(), 1, "{faults:?}");
    assert_eq!(stale[0]["sensor"], "T02");
    // Silent from 60 s: stale once 30 s have passed, at the next block end.
    let t = stale[0]["t_s"].as_f64().unwrap();
    assert!((90.0..=91.0).contains(&t), "{t}");
    // The 1e6 degC reading is a bad message, not a reading.
    assert!(
        faults.iter().any(|f| f["kind"] == "bad_message"
            && f["description"]
                .as_str()
                .unwrap()
                .contains("temperature_c 1000000")),
        "{faults:?}"
    );
    let table = spanwatch(&[
        "replay",
        rec.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(
        text.contains("environment T01: 12 reading(s), 5.0..6.1 degC, last 6.1 degC"),
        "{text}"
    );
    assert!(
        text.contains("environmental sensor T02 stopped reporting"),
        "{text}"
    );
}

#[test]
fn the_daemon_shows_records_and_judges_the_readings() {
    let dir = fresh_dir("env-daemon");
    let rec = dir.join("env.mcap");
    write_recording(&rec);
    let d = start(&config(&dir, &rec, 0.0, cfg_extra()));
    wait_for("the replay to end", 60.0, || {
        status(d.addr)["source_done"] == true
    });
    let st = status(d.addr);
    let env = st["environment"].as_array().unwrap();
    assert_eq!(env.len(), 2, "{env:?}");
    assert_eq!(env[0]["latest"]["temperature_c"].as_f64(), Some(6.1));
    assert_eq!(env[1]["stale"], true, "{env:?}");
    assert_eq!(st["faults_by_kind"]["environment_stale"], 1, "{st}");
    let alerts = st["alerts"].as_array().unwrap();
    assert!(
        alerts
            .iter()
            .any(|a| a["subkind"] == "environment_stale" && a["channel"] == "T02"),
        "{alerts:?}"
    );
    stop(d);
    // The recording carries every good reading, in the contract's form.
    let mut got = Vec::new();
    for f in std::fs::read_dir(dir.join("rec")).unwrap() {
        let p = f.unwrap().path();
        if p.extension().is_some_and(|x| x == "mcap") {
            for it in Reader::open(&p).unwrap() {
                if let Item::Environment(r) = it {
                    got.push(r);
                }
            }
        }
    }
    got.sort_by(|a, b| (a.time_ns, &a.sensor).cmp(&(b.time_ns, &b.sensor)));
    assert_eq!(got.len(), 12 + 7, "{got:?}");
    assert_eq!(got[0], reading("T01", 0, 5.0));
}
