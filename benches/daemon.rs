//! Daemon benchmark on SYNTHETIC data (18 channels at 5120 Hz: the truth
//! simulator's ambient response of the reference bridge, seeded):
//!
//! 1. `spanwatch run` on a 60 s recording replayed at real time, recorder and
//!    OMA on (window 600 s, first analysis after 20 s of data, then every 60 s
//!    as configured): process CPU time over the run (/proc/PID/stat) as % of
//!    one core, and the latency of each block from its arrival at the
//!    pipeline's queue to the end of its processing (RMS/comfort events out),
//!    p50/p99 over the run from `/status`.
//! 2. `spanwatch run` on an 11-minute recording as fast as possible, OMA on
//!    with the full 10-minute window analysed once it is full: VmHWM.
//!
//! Baselines measured in the same run: `spanwatch replay` of the same 60 s
//! recording (the bare pipeline, as fast as possible: its CPU time and
//! VmHWM), and the in-process `Pipeline::push` time per block.

use spanwatch::config::Config;
use spanwatch::pipeline::{Pipeline, PipelineOptions};
use spanwatch::record::reader::{Item, Reader};
use spanwatch::synth::{self, Scenario};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The bench's campaign: the truth simulator's ambient response of the
/// reference bridge (its three modes under random forcing), so that OMA in
/// the daemon does the work it does on site and tracks modes. (Pure sines
/// with random phases per channel, used before, have no modal shape and zero
/// damping: automated selection rightly found no modes in them.)
fn write_recording(path: &Path, seconds: f64) {
    let sc = Scenario::from_toml(&format!(
        "name = \"daemon-bench\"\ndescription = \"synthetic: daemon benchmark, ambient\"\nsensor_noise_rms_mps2 = 2e-4\n[campaign]\nkind = \"ambient\"\nduration_s = {seconds}\nmode_rms_mps2 = [0.008, 0.004, 0.004]\nforce_lowpass_hz = 40.0\n"
    ))
    .unwrap();
    synth::synthesize(&sc, 7, path).unwrap();
}

fn config(dir: &Path, rec: &Path, speed: f64, recording: bool, window: (f64, f64, f64)) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let head = &base[..base.find("[oma.window]").unwrap()];
    let text = format!(
        "{head}[oma.window]\nlength_s = {}\nmin_length_s = {}\nupdate_interval_s = {}\n\n[source]\nkind = \"mcap\"\npath = \"{}\"\nspeed = {speed}\n\n[recording]\nenabled = {recording}\ndir = \"{}\"\nrotate_mb = 512\nrotate_minutes = 60\n\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"addr\"\n",
        window.0,
        window.1,
        window.2,
        rec.display(),
        dir.join("rec").display()
    );
    let p = dir.join(format!("bench-{speed}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn proc_cpu_s(pid: u32) -> f64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after = s.rsplit_once(')').map(|x| x.1).unwrap_or("");
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    // Fields 14, 15 (utime, stime) are 12, 13 after the state field; in ticks.
    let tck = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (f.get(11).unwrap_or(&0.0) + f.get(12).unwrap_or(&0.0)) / tck
}

fn vm_hwm_mib(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .unwrap_or(0.0)
        / 1024.0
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

struct RunResult {
    cpu_s: f64,
    wall_s: f64,
    hwm_mib: f64,
    status: serde_json::Value,
    metrics: String,
}

/// Runs the daemon until its replay ended and `until(metrics)` holds.
fn run_daemon(cfg: &Path, until: impl Fn(&str) -> bool) -> RunResult {
    let addr_file = cfg.parent().unwrap().join("addr");
    let _ = std::fs::remove_file(&addr_file);
    let mut child = Command::new(env!("CARGO_BIN_EXE_spanwatch"))
        .args(["run", "--config"])
        .arg(cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let addr = loop {
        if let Ok(a) = std::fs::read_to_string(&addr_file) {
            if !a.trim().is_empty() {
                break a.trim().to_string();
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let pid = child.id();
    let (c0, t0) = (proc_cpu_s(pid), Instant::now());
    loop {
        std::thread::sleep(Duration::from_millis(200));
        let m = get(&addr, "/metrics");
        if metric(&m, "spanwatch_source_done") == 1.0 && until(&m) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(1800),
            "daemon bench timed out"
        );
    }
    let r = RunResult {
        cpu_s: proc_cpu_s(pid) - c0,
        wall_s: t0.elapsed().as_secs_f64(),
        hwm_mib: vm_hwm_mib(pid),
        status: serde_json::from_str(&get(&addr, "/status")).unwrap(),
        metrics: get(&addr, "/metrics"),
    };
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let st = child.wait().unwrap();
    assert!(st.success());
    r
}

fn main() {
    let dir = std::env::temp_dir().join(format!("spanwatch-bench-daemon-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let short = dir.join("60s.mcap");
    write_recording(&short, 60.0);

    // Baseline 1: the bare pipeline in-process, per block.
    let cfg = Config::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    )))
    .unwrap();
    let mut p = Pipeline::new(
        &cfg,
        PipelineOptions {
            emit_decimated: true,
            capture_trials: false,
            ..Default::default()
        },
    );
    let mut ev = Vec::new();
    let mut push_s = Vec::new();
    for it in Reader::open(&short).unwrap() {
        let Item::Accel(b) = it else { continue };
        let t = Instant::now();
        p.push(&b, &mut ev);
        push_s.push(t.elapsed().as_secs_f64());
        ev.clear();
    }
    push_s.sort_by(f64::total_cmp);
    let q = |v: &[f64], q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    let (push50, push99) = (q(&push_s, 0.5), q(&push_s, 0.99));

    // Baseline 2: `spanwatch replay` of the same recording.
    let t = Instant::now();
    let child = Command::new(env!("CARGO_BIN_EXE_spanwatch"))
        .args(["replay", "--quiet", "--json"])
        .arg(&short)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let mut child = child;
    let (mut cpu_replay, mut hwm_replay) = (0.0, 0.0);
    while child.try_wait().unwrap().is_none() {
        cpu_replay = proc_cpu_s(pid);
        hwm_replay = vm_hwm_mib(pid);
        std::thread::sleep(Duration::from_millis(20));
    }
    let wall_replay = t.elapsed().as_secs_f64();

    // 1: real time, OMA after 20 s.
    let rt = run_daemon(&config(&dir, &short, 1.0, true, (600.0, 20.0, 60.0)), |m| {
        metric(m, "spanwatch_oma_runs_total") + metric(m, "spanwatch_oma_failures_total") >= 1.0
    });
    let lat = &rt.status["latency_ms"];
    let (p50, p99) = (lat["p50"].as_f64().unwrap(), lat["p99"].as_f64().unwrap());
    let cpu_pct = 100.0 * rt.cpu_s / rt.wall_s;

    // 2: the full 10-minute window.
    let long = dir.join("11min.mcap");
    write_recording(&long, 660.0);
    let _ = std::fs::remove_file(&short);
    let full = run_daemon(
        &config(&dir, &long, 0.0, false, (600.0, 590.0, 60.0)),
        |m| {
            metric(m, "spanwatch_oma_runs_total") + metric(m, "spanwatch_oma_failures_total") >= 1.0
        },
    );

    println!("daemon bench (synthetic data, 18 ch at 5120 Hz, blocks of 256 rows)");
    println!(
        "baseline: Pipeline::push per block in-process: p50 {:.3} ms, p99 {:.3} ms",
        push50 * 1e3,
        push99 * 1e3
    );
    println!(
        "baseline: spanwatch replay of 60 s: {:.2} s CPU in {:.2} s wall, VmHWM {:.1} MiB",
        cpu_replay, wall_replay, hwm_replay
    );
    println!(
        "run, real time, 60 s, recorder + OMA ({} run(s), {} modes tracked): CPU {:.2} s in {:.1} s = {:.2} % of one core (target < 5 %); {:.2} x replay's CPU",
        metric(&rt.metrics, "spanwatch_oma_runs_total"),
        rt.status["modes"].as_array().map_or(0, |m| m.len()),
        rt.cpu_s,
        rt.wall_s,
        cpu_pct,
        rt.cpu_s / cpu_replay
    );
    println!(
        "run, block arrival -> RMS/comfort events: p50 {p50:.3} ms, p99 {p99:.3} ms (target p99 < 10 ms), max {:.3} ms over {} blocks; p99 = {:.2} x push p99",
        lat["max"].as_f64().unwrap_or(f64::NAN),
        lat["count"],
        p99 * 1e-3 / push99
    );
    println!(
        "run, 11 min as fast as possible, full 600 s OMA window analysed ({} run(s)): VmHWM {:.1} MiB (target < 100 MiB) = {:.2} x replay's; {:.1} s wall, {:.1} s CPU",
        metric(&full.metrics, "spanwatch_oma_runs_total"),
        full.hwm_mib,
        full.hwm_mib / hwm_replay,
        full.wall_s,
        full.cpu_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}
