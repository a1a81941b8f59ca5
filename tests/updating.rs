//! `spanwatch sensitivity` and `spanwatch update` (issue 14 items 2-3): exit
//! codes, determinism, and the paper's case.

mod common;
use common::{json, spanwatch, tmp};

fn ok(args: &[&str]) -> serde_json::Value {
    let out = spanwatch(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&out)
}

#[test]
fn sensitivity_is_the_same_whatever_the_thread_count_and_writes_the_heat_map() {
    let report = tmp("sensitivity-report");
    let a = ok(&[
        "sensitivity",
        "--samples",
        "40",
        "--seed",
        "5",
        "--threads",
        "1",
        "--json",
    ]);
    let b = ok(&[
        "sensitivity",
        "--samples",
        "40",
        "--seed",
        "5",
        "--threads",
        "2",
        "--json",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(a, b);
    let c = ok(&["sensitivity", "--samples", "40", "--seed", "6", "--json"]);
    assert_ne!(
        a["parameters"], c["parameters"],
        "another seed, another design"
    );
    // Table 3's 19 and the clamp slip; without the connection table 3's
    // alone, the same samples of them.
    assert_eq!(a["parameters"].as_array().unwrap().len(), 20);
    assert_eq!(a["parameters"][19]["name"], "clamp_slip");
    let paper = ok(&[
        "sensitivity",
        "--samples",
        "40",
        "--seed",
        "5",
        "--no-connection",
        "--json",
    ]);
    assert_eq!(paper["parameters"].as_array().unwrap().len(), 19);
    assert_ne!(paper["parameters"][0]["rho"], a["parameters"][0]["rho"]);
    assert_eq!(a["responses"].as_array().unwrap().len(), 7);
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("Spearman"));
    assert!(html.contains("k_slip/k_slip,0") && html.contains("log-uniform"));
}

#[test]
fn sensitivity_arguments_out_of_range_are_exit_64_with_the_range() {
    for args in [
        vec!["sensitivity", "--samples", "5"],
        vec!["sensitivity", "--threshold", "1.5"],
        vec!["sensitivity", "--threshold", "-0.1"],
    ] {
        let out = spanwatch(&args);
        assert_eq!(out.status.code(), Some(64), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("allowed"), "{args:?}: {err}");
    }
}

const SMALL: [&str; 6] = ["--runs", "2", "--population", "6", "--generations", "3"];

fn update(extra: &[&str]) -> std::process::Output {
    let mut args = vec!["update"];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    spanwatch(&args)
}

#[test]
fn update_is_deterministic_and_reports_tables_4_to_6() {
    let model = tmp("updated-model.json");
    let report = tmp("update-report");
    let a = update(&["--threads", "1", "--json"]);
    let b = update(&[
        "--threads",
        "2",
        "--json",
        "--output",
        model.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let (a, b) = (json(&a), json(&b));
    assert_eq!(a, b);
    let modes = a["modes"].as_array().unwrap();
    assert_eq!(modes.len(), 3);
    for k in [
        "measured_hz",
        "before_hz",
        "after_hz",
        "mac_before",
        "mac_after",
    ] {
        assert!(modes[0][k].is_number(), "{k}");
    }
    // The paper's table 1 targets and the reference deck before updating.
    assert_eq!(modes[1]["measured_hz"].as_f64(), Some(10.96));
    assert!((modes[0]["before_hz"].as_f64().unwrap() - 7.81).abs() < 0.01);
    assert_eq!(a["sag_mm"]["measured"].as_f64(), Some(12.8));
    let params = a["parameters"].as_array().unwrap();
    let names: Vec<&str> = params.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "rho_gfrp",
            "e1_st",
            "g12_st",
            "e2_d",
            "g12_d",
            "e1_c",
            "e_c",
            "clamp_slip"
        ]
    );
    assert_eq!(params[7]["beyond_paper"], serde_json::Value::Bool(true));
    for p in params {
        for k in ["initial", "updated", "change_pct"] {
            assert!(p[k].is_number(), "{k}");
        }
    }
    assert!(a["j1_after"].as_f64().unwrap() <= a["j1_before"].as_f64().unwrap());
    // The modal model file is one `predict` reads (ModalModel).
    let text = std::fs::read_to_string(&model).unwrap();
    let mm: spanwatch::model::ModalModel = serde_json::from_str(&text).unwrap();
    assert_eq!(mm.modes.len(), 3);
    mm.validate().unwrap();
    assert!(mm.modes[0].modal_mass_kg > 300.0 && mm.modes[0].modal_mass_kg < 500.0);
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(html.contains("Table 6") && html.contains("<svg"));
    // `predict` takes it: the first mode by default, all with --all-modes.
    let p = ok(&["predict", "--structure", model.to_str().unwrap(), "--json"]);
    assert_eq!(
        p["structure"]["modes"][0]["frequency_hz"].as_f64(),
        Some(mm.modes[0].frequency_hz)
    );
    assert_eq!(p["structure"]["modes"].as_array().unwrap().len(), 1);
    let p = ok(&[
        "predict",
        "--structure",
        model.to_str().unwrap(),
        "--all-modes",
        "--json",
    ]);
    assert_eq!(p["structure"]["modes"].as_array().unwrap().len(), 3);
    // Without the connection: the paper's seven.
    let c = json(&update(&["--no-connection", "--json"]));
    assert_eq!(c["parameters"].as_array().unwrap().len(), 7);
}

#[test]
fn update_takes_targets_from_a_file_and_parameters_from_a_sensitivity() {
    // Measured modes as `oma --json` gives them: shapes keyed by channel.
    let targets = tmp("targets.json");
    let cfg = spanwatch::config::Config::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    )))
    .unwrap();
    let m = cfg.structural_model();
    let sensors = cfg.sensor_layout().unwrap();
    let modes: Vec<serde_json::Value> = (0..3)
        .map(|j| {
            let shape: serde_json::Map<String, serde_json::Value> = sensors
                .iter()
                .map(|s| (s.id.clone(), serde_json::json!(m.phi(j, s.x_m, s.y_m))))
                .collect();
            serde_json::json!({"frequency_hz": m.modes[j].frequency_hz, "damping_ratio": 0.01, "shape": shape})
        })
        .collect();
    std::fs::write(&targets, serde_json::json!({"modes": modes}).to_string()).unwrap();
    let from_file = json(&update(&["--targets", targets.to_str().unwrap(), "--json"]));
    let default = json(&update(&["--json"]));
    // The same targets (the shapes through JSON: MACs equal to rounding).
    for (a, b) in from_file["modes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(default["modes"].as_array().unwrap())
    {
        for k in [
            "measured_hz",
            "before_hz",
            "after_hz",
            "mac_before",
            "mac_after",
        ] {
            let (x, y) = (a[k].as_f64().unwrap(), b[k].as_f64().unwrap());
            assert!((x - y).abs() < 1e-9, "{k}: {x} vs {y}");
        }
    }
    let sens = tmp("sens.json");
    std::fs::write(&sens, r#"{"influential": ["e1_c", "rho_gfrp"]}"#).unwrap();
    let r = json(&update(&[
        "--parameters-from",
        sens.to_str().unwrap(),
        "--json",
    ]));
    let names: Vec<&str> = r["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["e1_c", "rho_gfrp", "clamp_slip"]);
    // A sensitivity that found the clamp slip influential: it once.
    std::fs::write(&sens, r#"{"influential": ["clamp_slip", "e1_c"]}"#).unwrap();
    let r = json(&update(&[
        "--parameters-from",
        sens.to_str().unwrap(),
        "--json",
    ]));
    let names: Vec<&str> = r["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["clamp_slip", "e1_c"]);
}

#[test]
fn update_exit_codes() {
    for (args, code) in [
        (vec!["--runs", "0"], 64),
        (vec!["--weights", "0.5,0.5,0.5"], 64),
        (vec!["--parameters", "e1_c,bogus"], 64),
        (vec!["--sag", "-3"], 64),
        (vec!["--targets", "/nonexistent/targets.json"], 66),
    ] {
        let mut a = vec!["update"];
        a.extend_from_slice(&args);
        let out = spanwatch(&a);
        assert_eq!(
            out.status.code(),
            Some(code),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let err = String::from_utf8_lossy(&spanwatch(&["update", "--runs", "0"]).stderr).to_string();
    assert!(err.contains("allowed 1..=100"), "{err}");
    let bad = tmp("bad-targets.json");
    std::fs::write(&bad, "{\"modes\": 3}").unwrap();
    let out = spanwatch(&["update", "--targets", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(65));
    let out = spanwatch(&["predict", "--structure", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(65));
    let out = spanwatch(&["predict", "--structure", "/nonexistent/model.json"]);
    assert_eq!(out.status.code(), Some(66));
}

#[test]
#[ignore = "the paper's case with the full budget (4 runs x 20 x 100): 35-70 s on two shared cores in the dev profile; run with --ignored"]
fn the_papers_case_is_reproduced_better_than_the_paper() {
    let r = json(&spanwatch(&["update", "--json"]));
    for m in r["modes"].as_array().unwrap() {
        let e = m["error_after_pct"].as_f64().unwrap();
        assert!(e.abs() < 2.0, "{m}");
        assert!(m["mac_after"].as_f64().unwrap() >= 0.97, "{m}");
    }
    assert!(r["sag_mm"]["error_after_pct"].as_f64().unwrap().abs() < 2.0);
}

/// `update` says how far it is on a terminal (a pty from util-linux's
/// `script`): one line per finished run, the best J1 so far. Not in a pipe,
/// not with `--quiet`, so scripts and the journal get only results.
#[test]
fn update_reports_progress_on_a_terminal_only() {
    let on_tty = |extra: &str| {
        let cmd = format!(
            "{} update {} --json {extra}",
            env!("CARGO_BIN_EXE_spanwatch"),
            SMALL.join(" ")
        );
        let out = std::process::Command::new("script")
            .args(["-qefc", &cmd, "/dev/null"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("util-linux script");
        assert!(out.status.success(), "{cmd}: {out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let text = on_tty("");
    for k in ["update: run 1/2 (best ", "update: run 2/2 (best "] {
        assert!(text.contains(k), "{k:?} missing on the terminal:\n{text}");
    }
    assert!(!on_tty("--quiet").contains("update: run"));
    let piped = update(&["--json"]);
    assert!(piped.status.success());
    assert!(!String::from_utf8_lossy(&piped.stderr).contains("update: run"));
}

/// `[bridge] deck` names the deck's FE description: the reference deck
/// printed by `config --print-deck` gives what the built-in one gives,
/// a heavier deck lowers every frequency by the mass ratio's square root
/// (within the share of the mass the panels carry), and a broken file or a
/// bridge the reference deck does not fit is exit 78 naming file and key.
#[test]
fn update_builds_the_fe_model_from_the_configured_deck_file() {
    let dir = tmp("structure-file");
    std::fs::create_dir_all(&dir).unwrap();
    let deck = spanwatch(&["config", "--print-deck"]);
    assert!(deck.status.success());
    let deck = String::from_utf8(deck.stdout).unwrap();
    std::fs::write(dir.join("deck.toml"), &deck).unwrap();
    let heavy = deck.replacen(
        "areal_mass_kg_per_m2 = 17.06",
        "areal_mass_kg_per_m2 = 34.12",
        1,
    );
    assert_ne!(heavy, deck, "the deck's areal mass is in the printed file");
    std::fs::write(dir.join("heavy.toml"), &heavy).unwrap();
    let reference = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let config_with = |name: &str, extra: &str, span: &str| {
        let text = reference
            .replacen("span_m = 9.7", &format!("span_m = {span}\n{extra}"), 1)
            .replace(
                "../replay-data/",
                &format!("{}/replay-data/", env!("CARGO_MANIFEST_DIR")),
            );
        assert!(text.contains(extra));
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let before = |cfg: &std::path::Path| -> Vec<f64> {
        let out = update(&["--json", "--config", cfg.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        json(&out)["modes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["before_hz"].as_f64().unwrap())
            .collect()
    };
    let built_in = before(&config_with("plain-cfg.toml", "", "9.7"));
    let printed = before(&config_with(
        "printed-cfg.toml",
        "deck = \"deck.toml\"",
        "9.7",
    ));
    assert_eq!(
        built_in, printed,
        "the printed reference deck is the built-in one"
    );
    let heavier = before(&config_with(
        "heavy-cfg.toml",
        "deck = \"heavy.toml\"",
        "9.7",
    ));
    for (a, b) in built_in.iter().zip(&heavier) {
        // Doubling the panels' mass (about a third of the deck's) lowers
        // each frequency, by less than doubling all the mass would.
        assert!(b < a && *b > a / 2f64.sqrt(), "{a} -> {b}");
    }

    // A deck file with a bad value: exit 78, the file and its key.
    std::fs::write(
        dir.join("bad.toml"),
        deck.replacen("overhang_m = 0.15", "overhang_m = \"x\"", 1),
    )
    .unwrap();
    let out = update(&[
        "--config",
        config_with("bad-cfg.toml", "deck = \"bad.toml\"", "9.7")
            .to_str()
            .unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("overhang_m"),
        "{err}"
    );
    // check-config meshes and solves a configured deck, and refuses a broken one.
    let out = spanwatch(&["check-config", dir.join("heavy-cfg.toml").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = text
        .lines()
        .find(|l| l.contains("bridge.deck"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        line.contains("ok") && line.contains(&format!("{:.2}", heavier[0])),
        "{line}"
    );
    let out = spanwatch(&["check-config", dir.join("bad-cfg.toml").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stdout).contains("PROBLEM bridge.deck"));
    // A 14 m bridge with no deck file: the reference deck does not fit.
    let out = update(&[
        "--config",
        config_with("long-cfg.toml", "", "14.0").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(
        err.contains("bridge.deck") && err.contains("--print-deck"),
        "{err}"
    );
}

/// A report directory that cannot be made is exit 73 naming it, whichever
/// command writes the page (one `cli::write_page` for all of them).
#[test]
fn a_report_directory_that_cannot_be_made_is_exit_73() {
    let blocked = tmp("report-blocked-by-a-file");
    std::fs::write(&blocked, "a file where the report directory would go").unwrap();
    let dir = blocked.join("report");
    let d = dir.to_str().unwrap();
    let mut update_args = vec!["update", "--report", d];
    update_args.extend_from_slice(&SMALL);
    for args in [
        vec!["predict", "--report", d],
        vec!["sensitivity", "--samples", "10", "--report", d],
        update_args,
    ] {
        let out = spanwatch(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(73), "{args:?}: {err}");
        assert!(err.contains(&format!("report {d}")), "{args:?}: {err}");
    }
}
