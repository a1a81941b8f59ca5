//! The daemon under test: `spanwatch run` started on a configuration whose
//! `[http]` listens on an ephemeral port with an `address_file` named `addr`
//! beside it; plain-HTTP GETs of its routes; polling with a deadline.

use spanwatch::record::reader::{Item, Reader};
use std::io::{Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub fn fresh_dir(name: &str) -> PathBuf {
    let d = super::tmp(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub struct Daemon {
    pub child: Child,
    pub addr: std::net::SocketAddr,
    /// The daemon's stderr (its log), written to a file beside the config.
    pub log_path: PathBuf,
}

impl Daemon {
    /// The log so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log_path).unwrap_or_default()
    }
}

/// A failed assertion must not leave the daemon running: it would hold the
/// test harness's output pipes open and hang the run. Its log is shown then.
impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        if std::thread::panicking() {
            eprintln!(
                "--- daemon log ({}):\n{}",
                self.log_path.display(),
                self.log()
            );
        }
    }
}

/// Starts `spanwatch run` on `cfg`, whose `[http]` writes its address to
/// `addr` beside it, and waits for that file (the daemon is listening).
pub fn start(cfg: &Path) -> Daemon {
    let dir = cfg.parent().unwrap();
    let addr_file = dir.join("addr");
    let _ = std::fs::remove_file(&addr_file);
    let log_path = dir.join("daemon.log");
    let child = Command::new(env!("CARGO_BIN_EXE_spanwatch"))
        .args(["run", "--config"])
        .arg(cfg)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    let mut d = Daemon {
        child,
        addr: "0.0.0.0:0".parse().unwrap(),
        log_path,
    };
    let t = Instant::now();
    let addr = loop {
        if let Ok(a) = std::fs::read_to_string(&addr_file) {
            if let Ok(a) = a.trim().parse() {
                break a;
            }
        }
        if let Some(st) = d.child.try_wait().unwrap() {
            panic!("daemon exited with {st} before listening:\n{}", d.log());
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "daemon not listening:\n{}",
            d.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    d.addr = addr;
    assert!(
        d.log().contains(&format!("listening on http://{addr}")),
        "{}",
        d.log()
    );
    d
}

pub fn get(addr: std::net::SocketAddr, path: &str) -> (u16, String) {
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

pub fn status(addr: std::net::SocketAddr) -> serde_json::Value {
    serde_json::from_str(&get(addr, "/status").1).unwrap()
}

pub fn wait_for(what: &str, secs: f64, mut f: impl FnMut() -> bool) {
    let t = Instant::now();
    while !f() {
        assert!(
            t.elapsed().as_secs_f64() < secs,
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The reference configuration with the test's source, recording, HTTP and hooks.
pub fn config(dir: &Path, recording: &Path, speed: f64, hooks: &str) -> PathBuf {
    let source = format!(
        "kind = \"mcap\"\npath = \"{}\"\nspeed = {speed}\n",
        recording.display()
    );
    config_with(dir, &source, hooks, &[])
}

/// As [`config`] with any `[source]` and textual edits (`from`, `to`) of the
/// reference configuration's head; each `from` must be there.
pub fn config_with(dir: &Path, source: &str, hooks: &str, edits: &[(&str, &str)]) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let mut head = base[..base.find("\n[source]").unwrap()].to_string();
    for (from, to) in edits {
        assert!(head.contains(from), "the reference config has no {from:?}");
        head = head.replacen(from, to, 1);
    }
    let text = format!(
        "{head}\n[source]\n{source}\n[recording]\nenabled = true\ndir = \"{}\"\nrotate_mb = 512\nrotate_minutes = 60\nflush_s = 0.5\nkeep_days = 30\n\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"{}\"\n{hooks}",
        dir.join("rec").display(),
        dir.join("addr").display()
    );
    let p = dir.join("spanwatch.toml");
    std::fs::write(&p, text).unwrap();
    p
}

pub fn metric(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
}

/// A webhook receiver on 127.0.0.1: every POST body, answered 200.
pub fn webhook_server() -> (String, Arc<Mutex<Vec<serde_json::Value>>>) {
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

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: a plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

pub fn wait_exit(child: &mut Child, secs: f64) -> std::process::ExitStatus {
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
pub fn read_recordings(dir: &Path) -> (Vec<u64>, Vec<String>, Vec<bool>) {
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

/// A SYNTHETIC campaign from a scenario (TOML) through `spanwatch synth`,
/// optionally also as a candump log.
pub fn synth(
    dir: &Path,
    name: &str,
    scenario: &str,
    seed: u64,
    candump: bool,
) -> (PathBuf, PathBuf) {
    let sc = dir.join(format!("{name}.scenario.toml"));
    std::fs::write(&sc, scenario).unwrap();
    let out = dir.join(format!("{name}.mcap"));
    let log = dir.join(format!("{name}.log"));
    let seed = seed.to_string();
    let mut args = vec![
        "synth",
        sc.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--seed",
        &seed,
    ];
    if candump {
        args.extend(["--candump", log.to_str().unwrap()]);
    }
    let o = super::spanwatch(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (out, log)
}

pub fn alerts_of(alerts: &Mutex<Vec<serde_json::Value>>, kind: &str) -> Vec<serde_json::Value> {
    let a = alerts.lock().unwrap();
    a.iter().filter(|v| v["kind"] == kind).cloned().collect()
}

pub fn hook(url: &str, events: &str) -> String {
    format!(
        "[[alerts.hooks]]\nname = \"test\"\nevents = [{events}]\nwebhook = \"{url}\"\ntimeout_s = 2.0\nretries = 1\nmax_per_minute = 1000\n"
    )
}

pub fn stop(mut d: Daemon) {
    signal(&d.child, libc::SIGTERM);
    assert!(wait_exit(&mut d.child, 10.0).success());
}
