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
/// A short `spanwatch update` (1 run, 6 x 2) writing its modal model to
/// `model`; `flag` is `--json` or `--quiet`.
fn quick_update(model: &std::path::Path, flag: &str) {
    let out = spanwatch(&[
        "update",
        "--runs",
        "1",
        "--population",
        "6",
        "--generations",
        "2",
        flag,
        "--output",
        model.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_configured_prediction_model_is_the_updated_one() {
    let dir = tmp("prediction-model");
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("updated.json");
    quick_update(&model, "--json");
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

/// `update --output` writes the FE modes' own shapes (issue 14): each mode
/// a `profile` (transverse factor at the antinode; along the span an end
/// offset and harmonics) with the modal mass of its unit point, so the model
/// loaded through `[bridge] prediction_model` gives at the sensors the FE's
/// mass-normalised shapes, and `predict` on it follows the FE shape where
/// the configured sine kinds would not.
///
/// Tolerance: the profile is separable, T(y) ((1 - a) S(x) + a), T taken at
/// the antinode across (exact on the deck lines, where the sensors are) and
/// S five harmonics fitted on the 16 stations inside the span; what is left
/// is the FE shape's departure from that form. Measured: 0.17 % of the
/// mode's largest sensor value for mode 1, 1.05 % for the torsional modes
/// (at 3/8 and 5/8 of the span). 1.5 % is allowed; the configured sine
/// kinds miss the torsional modes by 10 % and more (their vertical part is
/// far leaner than a sine near the supports), which the test also checks.
#[test]
fn the_updated_model_carries_the_fe_shapes_and_predicts_with_them() {
    use spanwatch::model::{ModalModel, ShapeKind};
    let dir = tmp("fe-shapes");
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("updated.json");
    quick_update(&model, "--quiet");
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let reference = std::fs::read_to_string(reference_cfg()).unwrap();
    let cfg = dir.join("with-model.toml");
    std::fs::write(
        &cfg,
        reference.replacen(
            "span_m = 9.7",
            "span_m = 9.7\nprediction_model = \"updated.json\"",
            1,
        ),
    )
    .unwrap();
    let predict = |extra: &[&str]| {
        let mut a = vec![
            "predict",
            "--model",
            "msda",
            "--mass",
            "70",
            "--step-hz",
            "1.9",
            "--json",
        ];
        a.extend_from_slice(extra);
        let out = spanwatch(&a);
        assert!(
            out.status.success(),
            "{a:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        json(&out)
    };
    let p = predict(&["--config", cfg.to_str().unwrap()]);
    // The loaded model: every mode a profile, its values over sqrt(m) the
    // FE's mass-normalised shape at every sensor.
    let loaded: ModalModel = serde_json::from_value(p["structure"].clone()).unwrap();
    assert_eq!(loaded.modes.len(), 3);
    let layout = spanwatch::campaign::reference_layout(9.7);
    let ids: Vec<String> = serde_json::from_value(file["sensors"].clone()).unwrap();
    let fe: Vec<Vec<f64>> = serde_json::from_value(file["shapes_at_sensors"].clone()).unwrap();
    let at = |id: &str| {
        let s = layout.iter().find(|s| s.id == id).unwrap();
        (s.x_m, s.y_m)
    };
    let a11 = ids.iter().position(|i| i == "A11").unwrap();
    let a12 = ids.iter().position(|i| i == "A12").unwrap();
    // The configured kinds with the modal mass of their unit point from the
    // same FE shapes (what update wrote before): mode 1 bending, unit at
    // A11 (midspan centre), modes 2-3 torsion, unit at A12 (midspan, outer
    // stringer).
    let sine_phi = |k: usize, x: f64, y: f64| {
        let s = (std::f64::consts::PI * x / 9.7).sin();
        if k == 0 {
            s * fe[0][a11]
        } else {
            s * y / 0.75 * fe[k][a12]
        }
    };
    for (k, mode) in loaded.modes.iter().enumerate() {
        assert!(
            matches!(mode.shape, ShapeKind::Profile { .. }),
            "mode {k}: {:?}",
            mode.shape
        );
        let big = fe[k].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let (mut worst, mut sine_worst) = (0.0f64, 0.0f64);
        for (id, want) in ids.iter().zip(&fe[k]) {
            let (x, y) = at(id);
            let got = loaded.phi(k, x, y) / mode.modal_mass_kg.sqrt();
            worst = worst.max((got - want).abs() / big);
            sine_worst = sine_worst.max((sine_phi(k, x, y) - want).abs() / big);
        }
        eprintln!("mode {k}: profile vs FE {worst:.5}, sine kind vs FE {sine_worst:.5}");
        assert!(
            worst < if k == 0 { 0.003 } else { 0.015 },
            "mode {k}: {worst}"
        );
        if k > 0 {
            assert!(sine_worst > 0.10, "mode {k}: {sine_worst}");
        }
    }

    let mut sine = file.clone();
    for k in 0..3 {
        let (shape, unit) = if k == 0 {
            (
                serde_json::json!({"kind": "bending", "half_waves": 1}),
                fe[0][a11],
            )
        } else {
            (
                serde_json::json!({"kind": "torsion", "half_waves": 1, "half_width_m": 0.75}),
                fe[k][a12],
            )
        };
        sine["modes"][k]["shape"] = shape;
        sine["modes"][k]["modal_mass_kg"] = serde_json::json!(1.0 / (unit * unit));
    }
    let sine_path = dir.join("sine.json");
    std::fs::write(&sine_path, sine.to_string()).unwrap();
    let q = predict(&["--structure", sine_path.to_str().unwrap(), "--all-modes"]);
    // Centre-line sensors, centre lane: only mode 1 moves them, so the
    // response at each over the comfort channel's is mode 1's shape ratio:
    // the FE's (fuller than the sine: +0.6 % at L/8) with the profile, the
    // sine's with the sine.
    let mtvv = |r: &serde_json::Value, id: &str| {
        r["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["id"] == id)
            .map(|s| num(s, "mtvv_mps2"))
            .unwrap()
    };
    let mut moved = 0;
    for (s, id) in ids.iter().enumerate() {
        let (x, y) = at(id);
        if y != 0.0 || id == "A11" {
            continue;
        }
        let fe_ratio = fe[0][s] / fe[0][a11];
        let sine_ratio = (std::f64::consts::PI * x / 9.7).sin();
        let with_fe = mtvv(&p, id) / mtvv(&p, "A11");
        let with_sine = mtvv(&q, id) / mtvv(&q, "A11");
        eprintln!(
            "{id} x {x:.3}: shape FE {fe_ratio:.5} sine {sine_ratio:.5}; predicted {with_fe:.5} / {with_sine:.5}"
        );
        assert!((with_sine - sine_ratio).abs() < 1e-4, "{id}");
        assert!((with_fe - fe_ratio).abs() < 5e-4, "{id}");
        let d = fe_ratio - sine_ratio;
        if d.abs() > 1e-3 {
            assert_eq!((with_fe - with_sine).signum(), d.signum(), "{id}");
            moved += 1;
        }
    }
    assert!(
        moved >= 2,
        "mode 1 departs from the sine at {moved} sensors"
    );

    // Off-centre lane: the twist (right minus left stringer: the torsional
    // modes alone, mode 1 being symmetric) near the ends against midspan.
    // The FE's torsional shapes are lean near the supports, so the twist
    // predicted at L/8 is about their ratio there (0.21-0.24), where the
    // sine kinds give sin(pi/8) = 0.383.
    let twist = |extra: &[&str], name: &str| {
        let h = dir.join(name);
        let mut a = vec![
            "predict",
            "--model",
            "msda",
            "--mass",
            "70",
            "--step-hz",
            "1.9",
            "--lane",
            "0.6",
            "--history",
            h.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        let out = spanwatch(&a);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = std::fs::read_to_string(&h).unwrap();
        let mut lines = text.lines();
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |id: &str| head.iter().position(|c| *c == id).unwrap();
        let (a01, a03, a10, a12) = (col("A01"), col("A03"), col("A10"), col("A12"));
        let (mut end, mut mid) = (0.0, 0.0);
        for l in lines {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            end += (v[a03] - v[a01]).powi(2);
            mid += (v[a12] - v[a10]).powi(2);
        }
        (end / mid).sqrt()
    };
    let with_fe = twist(&["--config", cfg.to_str().unwrap()], "fe.csv");
    let with_sine = twist(
        &["--structure", sine_path.to_str().unwrap(), "--all-modes"],
        "sine.csv",
    );
    let a03 = ids.iter().position(|i| i == "A03").unwrap();
    let rho: Vec<f64> = (1..3).map(|k| fe[k][a03] / fe[k][a12]).collect();
    eprintln!(
        "twist L/8 over midspan: FE {with_fe:.4} (shape ratios {rho:?}), sine {with_sine:.4}"
    );
    assert!(
        (with_sine - (std::f64::consts::PI / 8.0).sin()).abs() < 2e-3,
        "{with_sine}"
    );
    let (lo, hi) = (rho[0].min(rho[1]), rho[0].max(rho[1]));
    assert!(
        with_fe > lo - 0.03 && with_fe < hi + 0.03,
        "{with_fe} {rho:?}"
    );
}

/// `predict --crowd`: the HIVOSS / Setra check of the reference bridge at
/// every traffic class, and of the same deck with its first mode moved
/// (a hypothetical, SYNTHETIC configuration) into the walking range.
#[test]
fn the_crowd_check_gives_the_guides_class_and_says_what_it_misses() {
    let out = spanwatch(&["predict", "--crowd", "all", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let c = &v["crowd"];
    let classes = c["classes"].as_array().unwrap();
    let names: Vec<&str> = classes
        .iter()
        .map(|r| r["traffic_class"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["TC1", "TC2", "TC3", "TC4", "TC5"]);
    // 7.66, 10.96 and 15.01 Hz: outside the guide's ranges at every density.
    for r in classes {
        assert_eq!(r["comfort_class"], "CL1", "{r}");
        assert_eq!(num(r, "accel_mps2"), 0.0);
        assert_eq!(r["modes"].as_array().unwrap().len(), 3);
    }
    // TC1 is 15 pedestrians whatever the deck: on 9.7 m x 1.5 m that is 1.03 P/m².
    assert!((num(&classes[0], "density_per_m2") - 15.0 / 14.55).abs() < 1e-9);
    // One walker's 4th harmonic does what the guide's crowd cannot.
    assert_eq!(v["sensors"][0]["comfort_class"], "CL2");
    let note = c["note"].as_str().expect("a note");
    assert!(
        note.contains("no harmonic above the second") && note.contains("CL2"),
        "{note}"
    );

    let dir = tmp("predict-crowd");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("lively.toml");
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    assert!(base.contains("frequency_hz = 7.66\n"));
    std::fs::write(
        &cfg,
        base.replacen("frequency_hz = 7.66\n", "frequency_hz = 2.0\n", 1),
    )
    .unwrap();
    let out = spanwatch(&[
        "predict",
        "--crowd",
        "TC3",
        "--json",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    let r = &v["crowd"]["classes"][0];
    // By hand: 7.275 pedestrians, n' = 10.8 sqrt(0.014 x 7.275) / 14.55,
    // 280 N each, on |sin| over the deck (2 L B / pi), 2 x 0.014 x 405 kg.
    let s = 9.7 * 1.5;
    let n_eq = 10.8 * (0.014f64 * 0.5 * s).sqrt() / s;
    let want = 280.0 * n_eq * (2.0 * s / std::f64::consts::PI) / (2.0 * 0.014 * 405.0);
    let got = num(&r["modes"][0], "accel_mps2");
    assert!((got / want - 1.0).abs() < 1e-4, "{got} vs {want}");
    assert_eq!(num(r, "accel_mps2"), got, "mode 1 governs");
    let class = if want < 0.5 {
        "CL1"
    } else if want < 1.0 {
        "CL2"
    } else if want < 2.5 {
        "CL3"
    } else {
        "CL4"
    };
    assert_eq!(r["comfort_class"], class, "{want}");
    assert!(v["crowd"]["note"].is_null());
    // Bad densities are usage errors with the range.
    for bad in ["TC6", "-1", "100", "lots"] {
        let out = spanwatch(&["predict", "--crowd", bad]);
        assert_eq!(out.status.code(), Some(64), "{bad}");
    }
}
