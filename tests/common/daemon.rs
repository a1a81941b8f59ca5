//! The daemon under test: `spanwatch run` started on a configuration whose
//! `[http]` listens on an ephemeral port with an `address_file` named `addr`
//! beside it; plain-HTTP GETs of its routes; polling with a deadline.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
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
