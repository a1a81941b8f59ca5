//! `spanwatch predict` against the paper's figures (sec. 4.4, 4.6, 5.1) and
//! the cross-checks between walker models.

mod common;
use common::{json, spanwatch, tmp};

fn sensors(model: &str, extra: &[&str]) -> Vec<serde_json::Value> {
    let mut args = vec!["predict", "--model", model, "--json"];
    args.extend_from_slice(extra);
    let out = spanwatch(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&out)["sensors"].as_array().unwrap().clone()
}

fn num(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"))
}

#[test]
fn identified_walker_peak_is_near_the_papers_and_models_agree() {
    let msda = sensors("msda", &[]);
    let msd = sensors("msd", &[]);
    let mf = sensors("mf", &[]);
    assert_eq!(msda[0]["id"], "A11", "comfort channel first");
    // Sec. 4.6: 1.30 m/s^2 (paper); W_h = walker weight gives 1.35, see README.
    let peak = num(&msda[0], "raw_peak_mps2");
    assert!((1.28..1.40).contains(&peak), "{peak}");
    // Sec. 5.1: MSD + external force against the closed loop.
    assert!((num(&msd[0], "mtvv_mps2") / num(&msda[0], "mtvv_mps2") - 1.0).abs() < 0.01);
    // Sec. 4.4: the moving force far above (MTVV ratio about 2.6 in the paper).
    let ratio = num(&mf[0], "mtvv_mps2") / num(&msda[0], "mtvv_mps2");
    assert!((2.3..3.0).contains(&ratio), "{ratio}");
    assert_eq!(msda[0]["comfort_class"], "CL2");
    assert_eq!(mf[0]["comfort_class"], "CL3");
}

#[test]
fn off_centre_lane_twists_the_deck_only_with_the_torsional_modes() {
    let centre = sensors("msda", &["--all-modes"]);
    let off = sensors("msda", &["--all-modes", "--lane", "0.6"]);
    let get = |v: &[serde_json::Value], id: &str| {
        v.iter()
            .find(|s| s["id"] == id)
            .map(|s| num(s, "mtvv_mps2"))
            .unwrap()
    };
    // Centre lane: left and right stringers alike (torsion not excited).
    assert!((get(&centre, "A10") / get(&centre, "A12") - 1.0).abs() < 0.01);
    // Lane at +0.6 m: the right stringer (y = +0.75) moves more than the left.
    assert!(
        get(&off, "A12") > 1.03 * get(&off, "A10"),
        "{} {}",
        get(&off, "A12"),
        get(&off, "A10")
    );
}

#[test]
fn time_history_is_written_on_request() {
    let path = tmp("history.csv");
    let out = spanwatch(&["predict", "--history", path.to_str().unwrap()]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,walker_x_m,A01,"));
    let rows = lines.count();
    // 9.7 m at 1.3 m/s plus the 2 s free-decay tail, at 5120 Hz.
    let want = ((9.7 / 1.3 + 2.0) * 5120.0) as usize;
    assert!(rows.abs_diff(want) <= 2, "{rows} vs {want}");
}

#[test]
fn arguments_out_of_range_are_usage_errors_with_the_range() {
    for (args, flag, range) in [
        (&["--step-hz", "0"][..], "--step-hz", "[1, 3.5] Hz"),
        (&["--speed", "100"][..], "--speed", "[0.3, 6] m/s"),
        (&["--lane", "5"][..], "--lane", "[-0.75, 0.75] m"),
        (&["--mass", "1e9"][..], "--mass", "[20, 200] kg"),
        (&["--mass", "-70"][..], "--mass", "[20, 200] kg"),
        (&["--speed", "nan"][..], "--speed", "[0.3, 6] m/s"),
    ] {
        let mut a = vec!["predict", "--model", "msda"];
        a.extend_from_slice(args);
        let out = spanwatch(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{args:?}: {err}");
        assert!(err.contains(flag) && err.contains(range), "{args:?}: {err}");
    }
    // The edges are allowed.
    let out = spanwatch(&[
        "predict", "--model", "msda", "--lane", "-0.75", "--mass", "200",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn step_frequency_outside_iso_range_is_a_usage_error() {
    let out = spanwatch(&["predict", "--model", "mf", "--step-hz", "3.0"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(!String::from_utf8_lossy(&out.stderr).is_empty());
}

/// `identify --runs 0` is a usage error with the range, before any input is
/// read (it was exit 65 after reading the whole campaign).
#[test]
fn identify_runs_out_of_range_is_a_usage_error() {
    for runs in ["0", "1001"] {
        let out = spanwatch(&["identify", "/nonexistent/walking.mcap", "--runs", runs]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{err}");
        assert!(err.contains("--runs") && err.contains("1..=1000"), "{err}");
    }
}

/// `--help` gives the exit codes and the units; a positional says what it is.
#[test]
fn help_documents_exit_codes_units_and_positionals() {
    let top = spanwatch(&["--help"]);
    let text = String::from_utf8_lossy(&top.stdout);
    for code in ["0 ", "3 ", "64", "65", "66", "69", "70", "73", "78"] {
        assert!(
            text.contains(&format!("\n  {code}")),
            "exit code {code}: {text}"
        );
    }
    assert!(text.contains("Units: SI"), "{text}");
    let oma = spanwatch(&["oma", "--help"]);
    assert!(String::from_utf8_lossy(&oma.stdout).contains("<FILE>  The recording"));
}

/// `[bridge] prediction_model` takes the modal model `update --output`
/// writes as the prediction model: `predict` then simulates on the updated
/// modes (the same as `predict --structure FILE --all-modes`), and a file that
/// is missing, of another bridge or with a bad mode is exit 78 naming it.
#[test]
fn the_configured_prediction_model_is_the_updated_one() {
    let dir = tmp("prediction-model");
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("updated.json");
    let out = spanwatch(&[
        "update",
        "--runs",
        "1",
        "--population",
        "6",
        "--generations",
        "2",
        "--json",
        "--output",
        model.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let reference = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let config = |name: &str, model_file: &str| {
        let p = dir.join(name);
        let text = reference.replacen(
            "span_m = 9.7",
            &format!("span_m = 9.7\nprediction_model = \"{model_file}\""),
            1,
        );
        std::fs::write(&p, text).unwrap();
        p
    };
    let args = [
        "--model",
        "msda",
        "--mass",
        "70",
        "--step-hz",
        "1.9",
        "--speed",
        "1.3",
        "--json",
    ];
    let with = |cfg: &std::path::Path, extra: &[&str]| {
        let mut a = vec!["predict", "--config", cfg.to_str().unwrap()];
        a.extend_from_slice(&args);
        a.extend_from_slice(extra);
        let out = spanwatch(&a);
        assert!(
            out.status.success(),
            "{a:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        json(&out)
    };
    let cfg = config("with-model.toml", "updated.json");
    let p = with(&cfg, &[]);
    assert_eq!(
        p["structure"]["modes"], file["modes"],
        "the file's modes are predicted on"
    );
    let plain = reference_cfg();
    let q = with(
        &plain,
        &["--structure", model.to_str().unwrap(), "--all-modes"],
    );
    assert_eq!(
        p["sensors"], q["sensors"],
        "same as predict --structure FILE --all-modes"
    );

    let fails = |cfg: &std::path::Path| {
        let mut a = vec!["predict", "--config", cfg.to_str().unwrap()];
        a.extend_from_slice(&args);
        let out = spanwatch(&a);
        assert_eq!(
            out.status.code(),
            Some(78),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = fails(&config("missing.toml", "none.json"));
    assert!(
        e.contains("bridge.prediction_model") && e.contains("none.json"),
        "{e}"
    );
    let mut other = file.clone();
    other["span_m"] = serde_json::json!(14.0);
    std::fs::write(dir.join("other.json"), other.to_string()).unwrap();
    let e = fails(&config("other.toml", "other.json"));
    assert!(e.contains("14 m span"), "{e}");
    let mut bad = file.clone();
    bad["modes"][0]["damping_ratio"] = serde_json::json!(1.4);
    std::fs::write(dir.join("bad.json"), bad.to_string()).unwrap();
    let e = fails(&config("bad.toml", "bad.json"));
    assert!(
        e.contains("bad.json") && e.contains("modes[0].damping_ratio"),
        "{e}"
    );
}

fn reference_cfg() -> std::path::PathBuf {
    std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
}
