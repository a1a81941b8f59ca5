//! The Grafana dashboard (`monitoring/grafana/spanwatch.json`) against a real
//! Prometheus server (Debian's `prometheus`, which `.ci/run` installs): a
//! daemon replays a SYNTHETIC ambient campaign while Prometheus scrapes it
//! every second with the rules of `monitoring/prometheus/` loaded, and every
//! query of every panel must return data (a series with a finite value).

mod common;
use common::daemon::*;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The server, killed when the test ends however it ends.
struct Prometheus {
    child: Child,
    addr: std::net::SocketAddr,
    log: std::path::PathBuf,
}

impl Drop for Prometheus {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            let log = std::fs::read_to_string(&self.log).unwrap_or_default();
            eprintln!(
                "--- prometheus log:\n{}",
                &log[log.len().saturating_sub(4000)..]
            );
        }
    }
}

/// HTTP/1.0 GET (no chunked body to decode): status and body.
fn get10(addr: std::net::SocketAddr, path: &str) -> Option<(u16, String)> {
    let mut s = std::net::TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(10))).ok()?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: x\r\n\r\n").ok()?;
    let mut buf = String::new();
    s.read_to_string(&mut buf).ok()?;
    let code = buf.split_whitespace().nth(1)?.parse().ok()?;
    Some((code, buf.split_once("\r\n\r\n")?.1.to_string()))
}

fn encode(q: &str) -> String {
    q.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn start_prometheus(dir: &Path, target: std::net::SocketAddr) -> Option<Prometheus> {
    let required = std::env::var("SPANWATCH_REQUIRE_PROMETHEUS").is_ok_and(|v| v == "1");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let rules =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("monitoring/prometheus/spanwatch-rules.yml");
    let cfg = dir.join("prometheus.yml");
    std::fs::write(
        &cfg,
        format!(
            "global:\n  scrape_interval: 1s\n  evaluation_interval: 1s\nrule_files:\n  - {}\nscrape_configs:\n  - job_name: spanwatch\n    static_configs:\n      - targets: [\"{target}\"]\n",
            rules.display()
        ),
    )
    .unwrap();
    let log = dir.join("prometheus.log");
    let child = Command::new("prometheus")
        .arg(format!("--config.file={}", cfg.display()))
        .arg(format!(
            "--storage.tsdb.path={}",
            dir.join("tsdb").display()
        ))
        .arg(format!("--web.listen-address=127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn();
    match child {
        Ok(child) => Some(Prometheus {
            child,
            addr: format!("127.0.0.1:{port}").parse().unwrap(),
            log,
        }),
        Err(e) => {
            assert!(!required, "prometheus required but not runnable: {e}");
            eprintln!("note: prometheus not found ({e}); the dashboard is not tested");
            None
        }
    }
}

/// Every `expr` of every panel, Grafana's variables replaced as a
/// dashboard showing all bridges over the test's few minutes would.
fn panel_queries() -> Vec<(String, String)> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/monitoring/grafana/spanwatch.json"
    ))
    .unwrap();
    let dash: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut ids = std::collections::BTreeSet::new();
    let mut out = Vec::new();
    for p in dash["panels"].as_array().unwrap() {
        assert!(ids.insert(p["id"].as_u64().unwrap()), "duplicate panel id");
        assert_eq!(p["datasource"]["uid"], "${datasource}", "{}", p["title"]);
        let targets = p["targets"].as_array().unwrap();
        assert!(!targets.is_empty(), "{} has no query", p["title"]);
        for t in targets {
            let expr = t["expr"]
                .as_str()
                .unwrap()
                .replace("$instance", ".+")
                .replace("$__rate_interval", "5s")
                .replace("$__range", "5m");
            assert!(!expr.contains('$'), "an unknown variable in {expr}");
            out.push((p["title"].as_str().unwrap().to_string(), expr));
        }
    }
    out
}

#[test]
fn every_dashboard_panel_returns_data_from_a_real_prometheus() {
    let queries = panel_queries();
    assert!(queries.len() >= 15, "{} queries", queries.len());
    let dir = fresh_dir("grafana");
    let (rec, _) = synth(
        &dir,
        "ambient",
        "name = \"grafana-test\"\ndescription = \"synthetic: 100 s ambient\"\nsensor_noise_rms_mps2 = 2e-4\n[campaign]\nkind = \"ambient\"\nduration_s = 100.0\nmode_rms_mps2 = [0.008, 0.004, 0.004]\nforce_lowpass_hz = 40.0\n",
        7,
        false,
    );
    // Four times real time: 25 s of data flowing while Prometheus scrapes.
    let cfg = config_with(
        &dir,
        &format!(
            "kind = \"mcap\"\npath = \"{}\"\nspeed = 4.0\n",
            rec.display()
        ),
        "",
        &[
            ("length_s = 600.0", "length_s = 60.0"),
            ("update_interval_s = 60.0", "update_interval_s = 20.0"),
            ("min_length_s = 120.0", "min_length_s = 40.0"),
        ],
    );
    let d = start(&cfg);
    let Some(prom) = start_prometheus(&dir, d.addr) else {
        return;
    };
    let t0 = now_s();
    wait_for("prometheus ready", 60.0, || {
        get10(prom.addr, "/-/ready").is_some_and(|(c, _)| c == 200)
    });
    let query = |q: &str| -> serde_json::Value {
        let (code, body) = get10(
            prom.addr,
            &format!(
                "/api/v1/query_range?query={}&start={t0:.3}&end={:.3}&step=1",
                encode(q),
                now_s()
            ),
        )
        .unwrap_or_else(|| panic!("no answer to {q}"));
        assert_eq!(code, 200, "{q}: {body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v["status"], "success", "{q}: {body}");
        v
    };
    let finite = |v: &serde_json::Value| -> usize {
        v["data"]["result"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|s| s["values"].as_array().unwrap())
            .filter(|p| {
                p[1].as_str()
                    .and_then(|x| x.parse::<f64>().ok())
                    .is_some_and(f64::is_finite)
            })
            .count()
    };
    wait_for("the daemon scraped", 60.0, || {
        finite(&query("up{job=\"spanwatch\"} == 1")) > 0
    });
    wait_for("the replay to end with modes", 120.0, || {
        let st = status(d.addr);
        st["source_done"] == true && !st["modes"].as_array().unwrap().is_empty()
    });
    // A few scrapes after the last analysis.
    let t = Instant::now();
    wait_for("the modes scraped", 30.0, || {
        t.elapsed() > Duration::from_secs(3) && finite(&query("spanwatch_mode_frequency_hertz")) > 0
    });
    for (title, q) in &queries {
        let v = query(q);
        assert!(finite(&v) > 0, "panel {title:?}: {q} gave no data: {v}");
    }
    // The rules file loaded in the same server.
    let (code, rules) = get10(prom.addr, "/api/v1/rules").unwrap();
    assert_eq!(code, 200);
    assert!(
        rules.contains("SpanwatchNoData") && rules.contains("\"health\":\"ok\""),
        "{rules}"
    );
    assert!(!rules.contains("\"health\":\"err\""), "{rules}");
    stop(d);
}
