//! The daemon under test: `spanwatch run` started on a configuration whose
//! `[http]` listens on an ephemeral port with an `address_file` named `addr`
//! beside it; plain-HTTP GETs of its routes; polling with a deadline.

use std::io::{BufRead, BufReader, Read, Write};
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
}

/// A failed assertion must not leave the daemon running: it would hold the
/// test harness's output pipes open and hang the run.
impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

pub fn start(cfg: &Path) -> Daemon {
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
