//! `spanwatch synth` with an `[environment]` (issue 13, item 5) end to end:
//! the readings it writes are the ones `spanwatch replay --json` lists, the
//! truth beside the recording holds the temperatures they came from.
//! SYNTHETIC: 5 minutes of the temperature-3h recipe's bridge and channels.

mod common;
use common::*;

const SITE: &str = "benches/environment/site-256hz.toml";

#[test]
fn synthesized_readings_are_what_replay_lists() {
    let dir = tmp("synth-environment");
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("env.toml");
    std::fs::write(
        &scenario,
        r#"
name = "env-5min"
description = "5 minutes, 6 channels, air and deck temperature every 30 s"
sample_rate_hz = 256.0
layout = [
  { id = "A04", x_m = 2.425, y_m = -0.75, axis = "z" },
  { id = "A06", x_m = 2.425, y_m = 0.75, axis = "z" },
  { id = "A10", x_m = 4.85, y_m = -0.75, axis = "z" },
  { id = "A11", x_m = 4.85, y_m = 0.0, axis = "z" },
  { id = "A12", x_m = 4.85, y_m = 0.75, axis = "z" },
  { id = "A17", x_m = 7.275, y_m = 0.0, axis = "z" },
]
[campaign]
kind = "ambient"
duration_s = 300.0
[environment]
start_hour = 10.0
air_mean_c = 5.0
air_amplitude_c = 10.0
drift_sd_c = 1.0
interval_s = 30.0
humidity_mean_pct = 75.0
deck_sensor = "deck"
truth_interval_s = 30.0
stiffness_changes = [{ t_s = 150.0, mode = 1, factor = 0.97 }]
"#,
    )
    .unwrap();
    let rec = dir.join("env.mcap");
    let out = spanwatch(&[
        "synth",
        scenario.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--seed",
        "11",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("env.truth.json")).unwrap()).unwrap();
    let env = &truth["environment"];
    let series = env["series"].as_array().unwrap();
    assert_eq!(series.len(), 10);
    assert_eq!(env["changes"][0]["t_s"], 150.0);
    let range = |key: &str| {
        series
            .iter()
            .map(|p| p[key].as_f64().unwrap())
            .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)))
    };

    let out = spanwatch(&["replay", rec.to_str().unwrap(), "--json", "--config", SITE]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    assert_eq!(v["blocks"], 300);
    let listed = v["environment"].as_array().unwrap();
    assert_eq!(listed.len(), 2, "{listed:?}");
    for (sensor, key, noise) in [("air", "air_c", 0.1), ("deck", "structure_c", 0.2)] {
        let s = listed
            .iter()
            .find(|s| s["latest"]["sensor"] == sensor)
            .unwrap_or_else(|| panic!("no {sensor} in {listed:?}"));
        assert_eq!(s["readings"], 10, "{s}");
        assert_eq!(s["stale"], false);
        // The last reading at 270 s.
        assert_eq!(
            s["latest"]["time_ns"].as_u64().unwrap(),
            T0_NS + 270_000_000_000
        );
        assert_eq!(s["latest"]["humidity_pct"].is_number(), sensor == "air");
        // What the sensor read is the truth's temperature within 5 SDs of
        // its noise (and the 0.01 degC the reading is rounded to).
        let (lo, hi) = range(key);
        let (min, max) = (
            s["min_temperature_c"].as_f64().unwrap(),
            s["max_temperature_c"].as_f64().unwrap(),
        );
        assert!(
            min > lo - 5.0 * noise - 0.01 && max < hi + 5.0 * noise + 0.01,
            "{sensor}: read {min}..{max}, truth {lo}..{hi}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
