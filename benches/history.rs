//! History and long-term monitoring benchmark (issue 13, item 6), on
//! SYNTHETIC data:
//!
//! (a) `benches/environment/temperature-3h.toml` (3 h, 6 vertical channels
//!     at 256 Hz, air temperature every 60 s, a hidden mode-1 stiffness
//!     change) through `spanwatch run` at `speed = 0` with the reference
//!     configuration's OMA (window 600 s, every 60 s of data, first analysis
//!     once the window is full: `min_length_s = 600`), the history database
//!     and the baseline on (training, its 7-day default), the recorder off:
//!     wall time from spawn to `source_done`, VmHWM read before SIGTERM, and
//!     the number of analyses (`/metrics` and `spanwatch history --json`),
//!     which must be `(3 h - 600 s) / 60 s + 1` = 171 (nothing skipped).
//!     Beside it, measured in the same run: `spanwatch replay` of the same
//!     file (the bare pipeline, no OMA): wall and VmHWM.
//! (b) The history database over a simulated year of 1-minute analyses
//!     (525,600 OMA entries of 3 modes with 6-channel shapes, each with its
//!     air reading in `environment`, 1,051,200 entries), written through the
//!     daemon's writer (`history::writer::run` behind its 4096-entry queue:
//!     it commits what has queued, up to 1024 entries a transaction, as in a
//!     fast replay), then the same year at site pace (one analysis and its
//!     reading a transaction, as a daemon running in real time commits them);
//!     file sizes; `Store::read` of one day, one month (30 days) and the whole
//!     year; `spanwatch history --db F --from --to` (text) for one day.
//!
//! `SPANWATCH_BENCH_HISTORY_DAYS=N` simulates N days instead of 365 (the
//! table says what was run); `SPANWATCH_BENCH_HISTORY_SKIP_DAEMON=1` runs (b)
//! only.

use spanwatch::history::{self, EnvRow, ModeEntry, OmaEntry, Range, Store};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_spanwatch");
/// 2026-01-01T00:00:00Z.
const YEAR_START_NS: u64 = 1_767_225_600_000_000_000;
const MINUTE_NS: u64 = 60_000_000_000;
const DAY_NS: u64 = 86_400_000_000_000;

fn status_kib(pid: u32, key: &str) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .unwrap_or(f64::NAN)
}

fn proc_cpu_s(pid: u32) -> f64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after = s.rsplit_once(')').map(|x| x.1).unwrap_or("");
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    let tck = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (f.get(11).unwrap_or(&0.0) + f.get(12).unwrap_or(&0.0)) / tck
}

fn get(addr: &str, path: &str) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut b = String::new();
    s.read_to_string(&mut b).unwrap();
    b.split_once("\r\n\r\n")
        .map(|x| x.1.to_string())
        .unwrap_or_default()
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or(f64::NAN)
}

struct Proc {
    wall_s: f64,
    cpu_s: f64,
    hwm_mib: f64,
}

/// `spanwatch replay --quiet --json FILE`, polled for CPU time and VmHWM.
fn replay(rec: &Path) -> Proc {
    let t = Instant::now();
    let mut child = Command::new(BIN)
        .args(["replay", "--quiet", "--json"])
        .arg(rec)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let (mut cpu, mut hwm) = (0.0, 0.0);
    let st = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        cpu = proc_cpu_s(pid);
        hwm = status_kib(pid, "VmHWM:") / 1024.0;
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(st.success(), "replay failed");
    Proc {
        wall_s: t.elapsed().as_secs_f64(),
        cpu_s: cpu,
        hwm_mib: hwm,
    }
}

fn daemon_config(dir: &Path, rec: &Path) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let head = &base[..base.find("[oma.window]").unwrap()];
    let text = format!(
        "{head}[oma.window]\nlength_s = 600.0\nmin_length_s = 600.0\nupdate_interval_s = 60.0\n\n[source]\nkind = \"mcap\"\npath = \"{}\"\nspeed = 0.0\n\n[recording]\nenabled = false\ndir = \"{}\"\nrotate_mb = 512\nrotate_minutes = 60\n\n[history]\nenabled = true\ndb = \"history.sqlite\"\n\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"addr\"\n",
        rec.display(),
        dir.join("rec").display()
    );
    let p = dir.join("daemon.toml");
    std::fs::write(&p, text).unwrap();
    p
}

struct DaemonRun {
    proc: Proc,
    metrics: String,
    log: String,
}

/// `spanwatch run` from spawn to `source_done` (at speed 0 the pipeline
/// waits for each analysis, so every one is done then); VmHWM before SIGTERM.
fn run_daemon(cfg: &Path) -> DaemonRun {
    let dir = cfg.parent().unwrap();
    let addr_file = dir.join("addr");
    let _ = std::fs::remove_file(&addr_file);
    let log_path = dir.join("daemon.log");
    let t0 = Instant::now();
    let mut child = Command::new(BIN)
        .args(["run", "--config"])
        .arg(cfg)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log_path).unwrap())
        .spawn()
        .unwrap();
    let pid = child.id();
    let addr = loop {
        if let Ok(a) = std::fs::read_to_string(&addr_file) {
            if !a.trim().is_empty() {
                break a.trim().to_string();
            }
        }
        assert!(child.try_wait().unwrap().is_none(), "daemon exited");
        std::thread::sleep(Duration::from_millis(10));
    };
    loop {
        let m = get(&addr, "/metrics");
        if metric(&m, "spanwatch_source_done") == 1.0 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3600),
            "daemon bench timed out"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let cpu_s = proc_cpu_s(pid);
    let hwm_mib = status_kib(pid, "VmHWM:") / 1024.0;
    let metrics = get(&addr, "/metrics");
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    assert!(child.wait().unwrap().success());
    DaemonRun {
        proc: Proc {
            wall_s,
            cpu_s,
            hwm_mib,
        },
        metrics,
        log: std::fs::read_to_string(&log_path).unwrap_or_default(),
    }
}

fn part_a(dir: &Path) {
    let recipe = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/environment/temperature-3h.toml"
    );
    let rec = dir.join("temperature-3h.mcap");
    let t = Instant::now();
    let out = Command::new(BIN)
        .args(["synth", recipe, "-o"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let synth_s = t.elapsed().as_secs_f64();
    let data_s: f64 = 10800.0;
    let mb = std::fs::metadata(&rec).unwrap().len() as f64 / 1e6;

    let rp = replay(&rec);
    let cfg = daemon_config(dir, &rec);
    let run = run_daemon(&cfg);
    let runs = metric(&run.metrics, "spanwatch_oma_runs_total");
    let failures = metric(&run.metrics, "spanwatch_oma_failures_total");
    let skipped = metric(&run.metrics, "spanwatch_oma_skipped_total");
    let written = metric(&run.metrics, "spanwatch_history_written_total");
    let dropped = metric(&run.metrics, "spanwatch_history_dropped_total");
    // The history after the daemon's exit (its writer flushed).
    let h = Command::new(BIN)
        .args(["history", "--json", "--db"])
        .arg(dir.join("history.sqlite"))
        .output()
        .unwrap();
    assert!(h.status.success(), "{}", String::from_utf8_lossy(&h.stderr));
    let h: serde_json::Value = serde_json::from_slice(&h.stdout).unwrap();
    let analyses = h["history"]["analyses"].as_array().unwrap();
    let mode_rows: usize = analyses
        .iter()
        .map(|a| a["modes"].as_array().map_or(0, |m| m.len()))
        .sum();
    let windows: Vec<f64> = analyses
        .iter()
        .filter_map(|a| a["window_s"].as_f64())
        .collect();
    let expected = ((data_s - 600.0) / 60.0).floor() as usize + 1;

    println!("history bench (a): SYNTHETIC temperature-3h ({mb:.0} MB, 3 h, 6 ch at 256 Hz; synth {synth_s:.1} s)");
    println!("  spanwatch run: the reference configuration's [oma] (cross-check on; its block rows and orders,");
    println!("  sized for 18 channels, are derived for 6: the log line below),");
    println!("  window 600 s, every 60 s of data from the first full window, speed 0, history on, recorder off");
    println!(
        "  {:<44} {:>8} {:>8} {:>10} {:>11}",
        "what", "wall s", "CPU s", "VmHWM MiB", "x real time"
    );
    for (what, p) in [
        ("spanwatch replay (no OMA, baseline)", &rp),
        ("spanwatch run (OMA every 60 s + history)", &run.proc),
    ] {
        println!(
            "  {:<44} {:>8.2} {:>8.2} {:>10.1} {:>11.0}",
            what,
            p.wall_s,
            p.cpu_s,
            p.hwm_mib,
            data_s / p.wall_s
        );
    }
    println!(
        "  run / replay: wall {:.1}x, VmHWM {:.2}x; per analysis {:.3} s wall",
        run.proc.wall_s / rp.wall_s,
        run.proc.hwm_mib / rp.hwm_mib,
        (run.proc.wall_s - rp.wall_s) / runs
    );
    println!(
        "  analyses: /metrics {runs} run, {failures} failed, {skipped} skipped; history {} analyses ({} mode rows, windows {:.0}..{:.0} s); expected (10800 - 600) / 60 + 1 = {expected}",
        analyses.len(),
        mode_rows,
        windows.iter().copied().fold(f64::MAX, f64::min),
        windows.iter().copied().fold(f64::MIN, f64::max),
    );
    println!("  history writer: {written} written, {dropped} dropped");
    for l in run
        .log
        .lines()
        .filter(|l| l.contains("baseline") || l.contains("OMA:"))
        .take(4)
    {
        println!("  log: {l}");
    }
    let _ = std::fs::remove_file(&rec);
    assert_eq!(
        runs + failures,
        expected as f64,
        "every scheduled analysis runs"
    );
    assert_eq!(
        analyses.len() as f64,
        runs,
        "every analysis is in the history"
    );
}

/// A cheap deterministic noise source (the figures do not depend on it).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    }
}

const CHANNELS: [&str; 6] = ["A04", "A06", "A10", "A11", "A12", "A17"];

/// Minute `k` of the year: the air reading and the analysis, as the daemon
/// makes them (3 configured modes, 6-channel shapes, the baseline's view).
fn minute(k: u64, rng: &mut Lcg) -> (EnvRow, OmaEntry) {
    let t_ns = YEAR_START_NS + k * MINUTE_NS;
    let day = k as f64 / 1440.0;
    let air = 8.0 - 10.0 * (2.0 * std::f64::consts::PI * day / 365.0).cos()
        + 6.0 * (2.0 * std::f64::consts::PI * (day - 0.375)).sin()
        + rng.next();
    let hum = 75.0 + 10.0 * rng.next();
    let env = EnvRow {
        t_ns,
        sensor: "air".into(),
        temperature_c: air,
        humidity_pct: Some(hum),
        wind_mps: None,
    };
    let modes = [7.66, 10.96, 15.01]
        .iter()
        .enumerate()
        .map(|(i, f0)| {
            let f = f0 * (1.0 - 0.0025 * (air - 1.5)) * (1.0 + 0.001 * rng.next());
            let shape = CHANNELS
                .iter()
                .enumerate()
                .map(|(c, id)| {
                    (
                        id.to_string(),
                        ((c as f64 + 1.0) * (i as f64 + 1.0)).sin() + 0.01 * rng.next(),
                    )
                })
                .collect();
            ModeEntry {
                track: i as u64,
                mode: Some(i as u64),
                frequency_hz: f,
                damping_ratio: 0.012 + 0.004 * rng.next(),
                frequency_std_hz: Some(0.004 + 0.002 * rng.next()),
                damping_std: Some(0.001 + 0.0005 * rng.next()),
                mac_reference: Some(0.98 + 0.01 * rng.next()),
                shape,
                baseline_state: Some("compensated".into()),
                expected_hz: Some(f * (1.0 + 0.0005 * rng.next())),
                structure_c: Some(air - 0.5),
                residual_rel: Some(0.0009 * rng.next()),
                shift_rel: Some(0.0009 * rng.next()),
                ewma_rel: Some(0.0005 * rng.next()),
                limit_rel: Some(0.0026),
                alert: false,
            }
        })
        .collect();
    let oma = OmaEntry {
        t_ns,
        window_s: 600.0,
        channels: 6,
        air_c: Some(air),
        environment: serde_json::json!([{"sensor": "air", "t_ns": t_ns, "temperature_c": air, "humidity_pct": hum, "state": "ok"}]),
        modes,
    };
    (env, oma)
}

fn file_mb(db: &Path) -> f64 {
    let mut b = 0;
    for ext in ["", "-wal", "-shm"] {
        b += std::fs::metadata(format!("{}{ext}", db.display())).map_or(0, |m| m.len());
    }
    b as f64 / 1e6
}

fn best_of<T>(n: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::MAX;
    let mut out = None;
    for _ in 0..n {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.unwrap())
}

fn part_b(dir: &Path, days: u64) {
    let n = days * 1440;
    let me = std::process::id();

    // 1. Through the daemon's writer, as fast as it takes them.
    let db = dir.join("year-writer.sqlite");
    let store = Store::open(&db).unwrap();
    let (tx, rx) = history::writer::channel(4096);
    let stats = tx.stats().clone();
    let t = Instant::now();
    let writer = {
        let stats = stats.clone();
        std::thread::spawn(move || {
            history::writer::run(store, rx, stats, None, |e| panic!("history write: {e}"))
        })
    };
    let mut rng = Lcg(13);
    let mut retries = 0u64;
    // The daemon's senders drop on a full queue; the bench waits instead,
    // so that all of the year goes in (the waits are counted).
    let send = |e: history::Entry, retries: &mut u64| {
        while !tx.send(e.clone()) {
            *retries += 1;
            std::thread::sleep(Duration::from_micros(200));
        }
    };
    for k in 0..n {
        let (env, oma) = minute(k, &mut rng);
        send(history::Entry::Environment(env), &mut retries);
        send(history::Entry::Oma(oma), &mut retries);
    }
    drop(tx);
    let store = writer.join().unwrap();
    let writer_s = t.elapsed().as_secs_f64();
    let written = stats.written.load(Ordering::Relaxed);
    assert_eq!(written, 2 * n, "every entry written");
    drop(store);
    let writer_mb = file_mb(&db);

    // 2. Site pace: one analysis and its reading per transaction.
    let db2 = dir.join("year-site.sqlite");
    let mut store2 = Store::open(&db2).unwrap();
    let mut rng = Lcg(13);
    let t = Instant::now();
    for k in 0..n {
        let (env, oma) = minute(k, &mut rng);
        store2
            .write(|b| {
                b.environment(&env)?;
                b.oma(&oma)
            })
            .unwrap();
    }
    let site_s = t.elapsed().as_secs_f64();
    drop(store2);
    let site_mb = file_mb(&db2);
    let _ = std::fs::remove_file(&db2);
    let _ = std::fs::remove_file(format!("{}-wal", db2.display()));
    let _ = std::fs::remove_file(format!("{}-shm", db2.display()));

    // 3. Queries (read-only, as `spanwatch history` opens the file).
    let ro = Store::open_read_only(&db).unwrap();
    let mid = YEAR_START_NS + (days / 2) * DAY_NS;
    let day = Range {
        from_ns: Some(mid),
        to_ns: Some(mid + DAY_NS - 1),
    };
    let month_days = 30.min(days);
    let month = Range {
        from_ns: Some(
            mid.saturating_sub((month_days / 2) * DAY_NS)
                .max(YEAR_START_NS),
        ),
        to_ns: Some(
            mid.saturating_sub((month_days / 2) * DAY_NS)
                .max(YEAR_START_NS)
                + month_days * DAY_NS
                - 1,
        ),
    };
    let (day_s, hd) = best_of(5, || ro.read(day).unwrap());
    let (month_s, hm) = best_of(3, || ro.read(month).unwrap());
    let (nd, nm) = (hd.analyses.len(), hm.analyses.len());
    drop((hd, hm));
    let rss0 = status_kib(me, "VmRSS:") / 1024.0;
    let (all_s, ha) = best_of(1, || ro.read(Range::default()).unwrap());
    let rss1 = status_kib(me, "VmRSS:") / 1024.0;
    let na = ha.analyses.len();
    let ne = ha.environment.len();
    drop(ha);
    drop(ro);

    // 4. `spanwatch history --db F --from --to` (the tables), one day.
    let (from, to) = (
        (mid / 1_000_000_000).to_string(),
        ((mid + DAY_NS - 1) / 1_000_000_000).to_string(),
    );
    let (cli_s, out) = best_of(3, || {
        Command::new(BIN)
            .args([
                "history",
                "--db",
                db.to_str().unwrap(),
                "--from",
                &from,
                "--to",
                &to,
            ])
            .output()
            .unwrap()
    });
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (cli_json_s, out_json) = best_of(3, || {
        Command::new(BIN)
            .args([
                "history",
                "--json",
                "--db",
                db.to_str().unwrap(),
                "--from",
                &from,
                "--to",
                &to,
            ])
            .output()
            .unwrap()
    });
    assert!(out_json.status.success());

    let what = if days == 365 {
        "a simulated year".to_string()
    } else {
        format!("{days} simulated days (NOT a year)")
    };
    println!();
    println!(
        "history bench (b): {what}: {n} analyses x 3 modes (6-channel shapes) + {n} air readings"
    );
    println!(
        "  {:<62} {:>9} {:>12} {:>9}",
        "what", "total s", "per analysis", "file MB"
    );
    println!(
        "  {:<62} {:>9.2} {:>9.1} us {:>9.1}",
        "insert, daemon's writer (queue 4096, <= 1024 entries a tx)",
        writer_s,
        writer_s / n as f64 * 1e6,
        writer_mb
    );
    println!(
        "  {:<62} {:>9.2} {:>9.1} us {:>9.1}",
        "insert, one analysis + reading a transaction (site pace)",
        site_s,
        site_s / n as f64 * 1e6,
        site_mb
    );
    println!("  (writer: the producer waited {retries} times for a full queue; {written} entries written)");
    println!("  {:<62} {:>9} {:>12}", "query", "wall s", "analyses");
    println!(
        "  {:<62} {:>9.4} {:>12}",
        "Store::read, one day (best of 5)", day_s, nd
    );
    println!(
        "  {:<62} {:>9.3} {:>12}",
        format!("Store::read, {month_days} days (best of 3)"),
        month_s,
        nm
    );
    println!(
        "  {:<62} {:>9.2} {:>12}",
        format!("Store::read, everything ({days} days, once; VmRSS {rss0:.0} -> {rss1:.0} MiB)"),
        all_s,
        na
    );
    println!(
        "  {:<62} {:>9.3} {:>12}",
        format!(
            "spanwatch history --db F --from --to, one day (text, {} kB)",
            out.stdout.len() / 1000
        ),
        cli_s,
        nd
    );
    println!(
        "  {:<62} {:>9.3} {:>12}",
        format!(
            "spanwatch history --json, the same day ({} kB)",
            out_json.stdout.len() / 1000
        ),
        cli_json_s,
        nd
    );
    assert_eq!(na as u64, n);
    assert_eq!(ne as u64, n);
    assert_eq!(nd, 1440.min(n as usize));
}

fn main() {
    let dir = std::env::temp_dir().join(format!("spanwatch-bench-history-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let days: u64 = std::env::var("SPANWATCH_BENCH_HISTORY_DAYS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(365);
    if std::env::var_os("SPANWATCH_BENCH_HISTORY_SKIP_DAEMON").is_none() {
        part_a(&dir);
    }
    part_b(&dir, days);
    let _ = std::fs::remove_dir_all(&dir);
}
