//! `spanwatch run` end to end: the binary on an accelerated replay of a
//! hand-made recording, on an ephemeral port; /metrics scraped, webhook
//! alerts received on a local server, SIGTERM and the recording read back,
//! kill -9 mid-run and the readable prefix read back, and the exit codes.

mod common;
use common::*;
use spanwatch::record::reader::{Item, Reader};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The reference configuration with the test's source, recording, HTTP and hooks.
fn config(dir: &Path, recording: &Path, speed: f64, hooks: &str) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let head = &base[..base.find("\n[source]").unwrap()];
    let text = format!(
        "{head}\n[source]\nkind = \"mcap\"\npath = \"{}\"\nspeed = {speed}\n\n[recording]\nenabled = true\ndir = \"{}\"\nrotate_mb = 512\nrotate_minutes = 60\nflush_s = 0.5\n\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"{}\"\n{hooks}",
        recording.display(),
        dir.join("rec").display(),
        dir.join("addr").display()
    );
    let p = dir.join("spanwatch.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn fresh_dir(name: &str) -> PathBuf {
    let d = tmp(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Daemon {
    child: Child,
    addr: std::net::SocketAddr,
}

fn start(cfg: &Path) -> Daemon {
    let mut child = Command::new(env!("CARGO_BIN_EXE_spanwatch"))
        .args(["run", "--config"])
        .arg(cfg)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("spanwatch: listening on http://")
        .unwrap_or_else(|| panic!("first line: {line:?}"))
        .parse()
        .unwrap();
    // The address file says the same.
    let f = std::fs::read_to_string(cfg.parent().unwrap().join("addr")).unwrap();
    assert_eq!(f.trim(), format!("{addr}"));
    Daemon { child, addr }
}

fn get(addr: std::net::SocketAddr, path: &str) -> (u16, String) {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut buf = String::new();
    s.read_to_string(&mut buf).unwrap();
    let code = buf.split_whitespace().nth(1).unwrap().parse().unwrap();
    (code, buf.split_once("\r\n\r\n").unwrap().1.to_string())
}

fn status(addr: std::net::SocketAddr) -> serde_json::Value {
    serde_json::from_str(&get(addr, "/status").1).unwrap()
}

fn wait_for(what: &str, secs: f64, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed().as_secs_f64() < secs,
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn metric(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
}

/// A webhook receiver on 127.0.0.1: every POST body, answered 200.
fn webhook_server() -> (String, Arc<Mutex<Vec<serde_json::Value>>>) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/alerts", l.local_addr().unwrap());
    let got = Arc::new(Mutex::new(Vec::new()));
    let g = got.clone();
    std::thread::spawn(move || {
        for s in l.incoming() {
            let Ok(mut s) = s else { continue };
            let mut buf = Vec::new();
            let mut chunk = [0u8; 4096];
            let body = loop {
                let n = match s.read(&mut chunk) {
                    Ok(0) | Err(_) => break None,
                    Ok(n) => n,
                };
                buf.extend_from_slice(&chunk[..n]);
                let text = String::from_utf8_lossy(&buf).to_string();
                if let Some(i) = text.find("\r\n\r\n") {
                    let len: usize = text
                        .lines()
                        .find_map(|l| l.strip_prefix("Content-Length: "))
                        .and_then(|v| v.trim().parse().ok())
                        .unwrap_or(0);
                    if buf.len() >= i + 4 + len {
                        break Some(buf[i + 4..i + 4 + len].to_vec());
                    }
                }
            };
            if let Some(b) = body {
                if let Ok(v) = serde_json::from_slice(&b) {
                    g.lock().unwrap().push(v);
                }
            }
            let _ =
                s.write_all(b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
        }
    });
    (url, got)
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: a plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

fn wait_exit(child: &mut Child, secs: f64) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(t.elapsed().as_secs_f64() < secs, "daemon did not exit");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Blocks (by seq) and other topics of every recording in `dir`, in file
/// order, and whether each file ended in damage.
fn read_recordings(dir: &Path) -> (Vec<u64>, Vec<String>, Vec<bool>) {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let (mut seqs, mut topics, mut damaged) = (Vec::new(), Vec::new(), Vec::new());
    for f in files {
        let mut d = false;
        for it in Reader::open(&f).unwrap() {
            match it {
                Item::Accel(b) => seqs.push(b.seq),
                Item::Other { topic, .. } => topics.push(topic.to_string()),
                Item::Damage { .. } => d = true,
                _ => {}
            }
        }
        damaged.push(d);
    }
    (seqs, topics, damaged)
}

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
    // At the end A11 is quiet again: its running RMS is the 0.01 sine's.
    let a11 = metric(&m, "spanwatch_rms_mps2{channel=\"A11\"}").unwrap();
    assert!(a11 < 0.01, "{a11}");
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
