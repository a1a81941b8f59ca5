//! `spanwatch oma` on SHORT, FEW-CHANNEL, SYNTHETIC records (issue 12, items 3
//! and 5): a 12 s hammer test of 3 channels at 7314.3 Hz with DC offsets and
//! one clipped channel (benches/short-records/hammer-3ch-7314hz.toml, made by
//! `spanwatch synth` with a fixed seed), checked against the generator's
//! truth file; and shortened copies of it, where the record is too short for
//! some or all of its modes and must say so instead of reporting them.

mod common;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

const CASE: &str = "benches/short-records/hammer-3ch-7314hz.toml";
const SITE: &str = "benches/short-records/site-7314hz.toml";
const BAND: &str = "8-55";

fn scenario_text() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(CASE)).unwrap()
}

/// `spanwatch synth` of `scenario` with `seed`: the recording and its truth.
fn synth(name: &str, scenario: &str, seed: u64) -> (PathBuf, Value) {
    let dir = tmp(&format!("short-records-{name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let sc = dir.join("scenario.toml");
    std::fs::write(&sc, scenario).unwrap();
    let out = dir.join(format!("{name}.mcap"));
    let seed = seed.to_string();
    let o = spanwatch(&[
        "synth",
        sc.to_str().unwrap(),
        "--seed",
        &seed,
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("truth.json")).unwrap())
            .unwrap();
    (out, truth)
}

fn oma(file: &Path) -> Value {
    let o = spanwatch(&[
        "oma",
        file.to_str().unwrap(),
        "--config",
        SITE,
        "--band",
        BAND,
        "--json",
        "--quiet",
    ]);
    assert!(
        o.status.success(),
        "oma failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    json(&o)
}

fn f64s(v: &Value, key: &str) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|m| m[key].as_f64().unwrap())
        .collect()
}

/// The same scenario, `seconds` long, one hit early on, no clipping.
fn shortened(seconds: f64) -> String {
    let text = scenario_text();
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with("[faults]") {
            break; // the clipping section is last
        }
        if line.trim_start().starts_with("{ t_s = ") {
            if line.contains("t_s = 0.8,") {
                out.push_str(&line.replace("t_s = 0.8,", "t_s = 0.05,"));
                out.push('\n');
            }
            continue;
        }
        if line.starts_with("duration_s = ") {
            out.push_str(&format!("duration_s = {seconds}\n"));
            continue;
        }
        out.push_str(line);
        out.push('\n');
    }
    assert!(out.contains(&format!("duration_s = {seconds}")));
    assert_eq!(out.matches("{ t_s = 0.05,").count(), 1, "{out}");
    out
}

#[test]
fn hammer_record_of_three_channels_at_7314_hz_gives_the_true_modes_and_nothing_else() {
    let (file, truth) = synth("hammer3", &scenario_text(), 1);
    assert_eq!(truth["scenario"]["sample_rate_hz"].as_f64(), Some(7314.3));
    let tf = f64s(&truth["modes_at_channels"], "frequency_hz");
    assert!(tf.len() >= 3, "truth: {tf:?}");
    let r = oma(&file);
    assert_eq!(r["channels"].as_array().unwrap().len(), 3);
    assert!(
        r["sample_rate_hz"].as_f64().unwrap() < 7314.3,
        "decimated for OMA"
    );
    // The clipped channel is named, not silently used.
    let warnings = r["reliability"]["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w["code"].as_str().unwrap().starts_with("clipped")
                && w["message"].as_str().unwrap().contains("C2")),
        "{warnings:?}"
    );
    assert_ne!(r["reliability"]["verdict"], "insufficient");
    assert_true_modes_only(&r, &truth, "hammer record");
}

/// Every true mode of `truth` once in `r`, within 1 % in frequency and 25 %
/// in damping, and no reported mode left over.
fn assert_true_modes_only(r: &Value, truth: &Value, what: &str) {
    let tf = f64s(&truth["modes_at_channels"], "frequency_hz");
    let tz = f64s(&truth["modes_at_channels"], "damping_ratio");
    let f = f64s(&r["modes"], "frequency_hz");
    let z = f64s(&r["modes"], "damping_ratio");
    eprintln!("SYNTHETIC {what}: true {tf:?} / {tz:?}, found {f:?} / {z:?}");
    let mut used = vec![false; f.len()];
    for (t, zt) in tf.iter().zip(&tz) {
        let k = (0..f.len())
            .filter(|&k| !used[k])
            .min_by(|&a, &b| (f[a] - t).abs().total_cmp(&(f[b] - t).abs()));
        let k = k.unwrap_or_else(|| panic!("true mode {t} Hz not found in {f:?}"));
        assert!((f[k] - t).abs() < 0.01 * t, "{t} Hz found at {} Hz", f[k]);
        assert!(
            (z[k] - zt).abs() < 0.25 * zt,
            "{t} Hz: damping {} vs true {zt}",
            z[k]
        );
        used[k] = true;
    }
    // Nothing spurious: no reported mode is left over.
    assert!(
        used.iter().all(|&u| u),
        "spurious modes in {f:?} (true {tf:?})"
    );
}

/// The hammer scenario with `faults` (a TOML array) as its `kind` faults
/// (`stuck`, `dead`).
fn with_faults(kind: &str, faults: &str) -> String {
    let text = scenario_text();
    assert!(text.trim_end().ends_with(']'), "[faults] is last");
    format!("{}\n{kind} = {faults}\n", text.trim_end())
}

fn warning<'a>(r: &'a Value, code: &str) -> Option<&'a Value> {
    r["reliability"]["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == code)
}

/// A converter that stops updating repeats its last word: channel health
/// (the pipeline's stuck check, run on the raw samples beside the
/// decimation) names it, its stretch is cut from every channel, or the
/// channel is left out when it is stuck over most of the record. Before,
/// the frozen stretch went into SSI (a C1-only duplicate of two modes and
/// two true modes lost) and a channel frozen throughout was called clipped.
#[test]
fn a_stuck_channel_is_named_and_kept_out_of_the_analysis() {
    let (r, truth) = oma_with_faults("stuck-stretch", "stuck", "C1", 3.0, 3.0);
    let w = warning(&r, "stuck").unwrap_or_else(|| panic!("{:#}", r["reliability"]));
    let msg = w["message"].as_str().unwrap();
    assert!(msg.starts_with("C1 stuck for 3.0 s"), "{msg}");
    assert_eq!(channels(&r), ["C1", "C2", "C3"]);
    // 12 s less the 3 s stretch, its filter memory and the clipped hits.
    let seconds = r["seconds"].as_f64().unwrap();
    assert!(seconds < 12.0 - 3.0, "{seconds} s analysed");
    assert_true_modes_only(&r, &truth, "hammer record, C1 stuck 3-6 s");

    let (r, _) = oma_with_faults("stuck-channel", "stuck", "C3", 0.0, 1e6);
    let w =
        warning(&r, "stuck_channel_dropped").unwrap_or_else(|| panic!("{:#}", r["reliability"]));
    assert!(
        w["message"].as_str().unwrap().starts_with("C3 stuck"),
        "{w}"
    );
    assert!(
        warning(&r, "clipped_channel_dropped").is_none(),
        "a stuck channel is not clipped"
    );
    assert_eq!(channels(&r), ["C1", "C2"]);
    assert!(!r["modes"].as_array().unwrap().is_empty());

    // An unpowered sensor (its offset and a few LSB, `synth` fault `dead`)
    // over the whole record: left out the same way, as dead.
    let (r, _) = oma_with_faults("dead-channel", "dead", "C3", 0.0, 1e6);
    let w = warning(&r, "dead_channel_dropped").unwrap_or_else(|| panic!("{:#}", r["reliability"]));
    assert!(w["message"].as_str().unwrap().starts_with("C3 dead"), "{w}");
    assert_eq!(channels(&r), ["C1", "C2"]);
}

/// `oma` of the hammer record with one `kind` fault on `channel` from
/// `t_s` for `duration_s`: the report and the truth.
fn oma_with_faults(
    name: &str,
    kind: &str,
    channel: &str,
    t_s: f64,
    duration_s: f64,
) -> (Value, Value) {
    let fault = format!("[{{ channel = \"{channel}\", t_s = {t_s}, duration_s = {duration_s} }}]");
    let (file, truth) = synth(name, &with_faults(kind, &fault), 1);
    (oma(&file), truth)
}

fn channels(r: &Value) -> Vec<&str> {
    r["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect()
}

#[test]
fn too_short_records_say_so_instead_of_reporting_modes() {
    // 0.3 s: fewer Hankel columns than rows, fewer than 20 cycles at 55 Hz.
    let (file, _) = synth("short03", &shortened(0.3), 7);
    let r = oma(&file);
    assert_eq!(r["reliability"]["verdict"], "insufficient", "{r:#}");
    assert!(r["modes"].as_array().unwrap().is_empty());
    let codes: Vec<&str> = r["reliability"]["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["code"].as_str().unwrap())
        .collect();
    assert!(codes.contains(&"too_short"), "{codes:?}");
    let o = spanwatch(&[
        "oma",
        file.to_str().unwrap(),
        "--config",
        SITE,
        "--band",
        BAND,
        "--quiet",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("insufficient") && text.contains("too_short"),
        "{text}"
    );

    // 1.2 s: the modes above 20 cycles may be reported, the lowest (12.4 Hz,
    // about 14 cycles) must not be, and is listed as rejected for it.
    let (file, truth) = synth("short12", &shortened(1.2), 7);
    let r = oma(&file);
    let seconds = r["reliability"]["seconds"].as_f64().unwrap();
    let lowest = f64s(&truth["modes_at_channels"], "frequency_hz")
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    assert!(lowest * seconds < 20.0, "{lowest} Hz x {seconds} s");
    for m in r["modes"].as_array().unwrap() {
        let f = m["frequency_hz"].as_f64().unwrap();
        assert!(f * seconds >= 20.0, "{f} Hz reported from {seconds} s");
        assert!((f - lowest).abs() > 0.02 * lowest);
    }
    let rejected = r["rejected"].as_array().unwrap();
    assert!(
        rejected.iter().any(|m| m["code"] == "few_cycles"
            && (m["frequency_hz"].as_f64().unwrap() - lowest).abs() < 0.02 * lowest),
        "{rejected:?}"
    );
    assert_eq!(r["reliability"]["verdict"], "limited");
}

/// `oma --band` and `replay --channel` on the 3-channel 7314.3 Hz record with
/// the DEFAULT configuration (18 reference sensors, SSI sizes for them, OMA at
/// 80 Hz): the recording's own layout is used and said, the OMA rate follows
/// the band (x32, 228.6 Hz, for a 55 Hz top), the comfort channel is asked for
/// or chosen and said.
#[test]
fn the_default_configuration_fits_another_bridges_record() {
    let (file, truth) = synth("default-config", &scenario_text(), 2);
    let f = file.to_str().unwrap();
    let o = spanwatch(&["oma", f, "--band", BAND, "--json", "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "{err}");
    assert_eq!(
        err.lines().filter(|l| l.contains("note:")).count(),
        1,
        "{err}"
    );
    assert!(err.contains("the recording's layout used"), "{err}");
    let r = json(&o);
    assert_eq!(r["decimation"], 32, "{}", r["sample_rate_hz"]);
    assert_eq!(
        r["band_hz"][1].as_f64(),
        Some(55.0),
        "band kept, not clamped"
    );
    let tf = f64s(&truth["modes_at_channels"], "frequency_hz");
    let found = f64s(&r["modes"], "frequency_hz");
    for t in &tf {
        assert!(
            found.iter().any(|f| (f - t).abs() < 0.01 * t),
            "true {t} Hz not in {found:?}"
        );
    }
    assert_eq!(found.len(), tf.len(), "{found:?} against {tf:?}");

    let o = spanwatch(&["replay", f, "--json", "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    // Exit 3: C2's clipping is a data fault.
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("comfort channel C2 (vertical, nearest mid-length"),
        "{err}"
    );
    assert_eq!(json(&o)["comfort_channel"], "C2");
    let o = spanwatch(&["replay", f, "--json", "--quiet", "--channel", "C3"]);
    assert_eq!(json(&o)["comfort_channel"], "C3");
    let o = spanwatch(&["replay", f, "--quiet", "--channel", "A11"]);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(64), "{err}");
    assert!(err.contains("C1, C2, C3"), "{err}");
}

/// One channel at 100 Hz (the traffic case) with the default configuration:
/// no decimation (100 Hz is below twice the 80 Hz target) instead of a fixed
/// x64 to 1.56 Hz, and the modes in the default 0-20 Hz band.
#[test]
fn a_100_hz_single_channel_record_is_analysed_at_its_own_rate() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/short-records/traffic-1ch-100hz.toml"),
    )
    .unwrap()
    // Three minutes are enough here (12 in the bench).
    .replace("duration_s = 720.0", "duration_s = 180.0");
    assert!(
        text.contains("duration_s = 180.0"),
        "recipe changed: update the test"
    );
    let (file, truth) = synth("traffic-100hz", &text, 1);
    let o = spanwatch(&["oma", file.to_str().unwrap(), "--json", "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = json(&o);
    assert_eq!(r["decimation"], 1);
    assert_eq!(r["sample_rate_hz"].as_f64(), Some(100.0));
    let found = f64s(&r["modes"], "frequency_hz");
    let tf: Vec<f64> = f64s(&truth["modes_at_channels"], "frequency_hz")
        .into_iter()
        .filter(|f| *f < 20.0)
        .collect();
    eprintln!("SYNTHETIC traffic record, 3 min: true {tf:?}, found {found:?}");
    // The two lowest modes carry most of the traffic's energy; every mode
    // reported is a true one.
    for t in &tf[..2] {
        assert!(
            found.iter().any(|f| (f - t).abs() < 0.02 * t),
            "{t} Hz not in {found:?}"
        );
    }
    for f in &found {
        assert!(
            tf.iter().any(|t| (f - t).abs() < 0.02 * t),
            "spurious {f} Hz (true {tf:?})"
        );
    }
}
