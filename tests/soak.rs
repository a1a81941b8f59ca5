//! Accelerated soak (issue 11): `spanwatch run` replays hours of data time
//! as fast as it can (`speed = 0`) with recording rotation and retention,
//! comfort and fault alerts fed to a hook, and HTTP polled throughout; the
//! daemon's RSS, open descriptors, threads and queue depths are sampled over
//! the run, every block is accounted for and the retained recording is read
//! back.
//!
//! The data are SYNTHETIC: 18 channels of the reference layout at 100 Hz in
//! 1 s blocks; two modes (7.66 Hz bending, 10.96 Hz torsion) driven by
//! seeded white noise through exact second-order resonators, sensor noise,
//! and every 20 minutes a 20 s resonant walk (0.9 m/s^2 at midspan: CL2).
//! Faults: a 2-block sequence gap every 2 h (and at a quarter of a short
//! run), a NaN second on one channel every 3 h (and at half), a channel
//! frozen for 30 s at three quarters.
//!
//! `one_hour_of_data` runs in `cargo test` (seconds); the 24-hour run is
//! `cargo test --test soak -- --ignored --nocapture`
//! (figures in the README, "Soak").

mod common;
use common::daemon::*;
use spanwatch::block::AccelBlock;
use spanwatch::campaign::{reference_layout, CampaignInfo};
use spanwatch::record::reader::{Item, Reader};
use spanwatch::record::writer::{Writer, WriterOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const RATE: f64 = 100.0;
const ROWS: usize = 100;
const T0_NS: u64 = 1_767_225_600_000_000_000;
const WALK_EVERY_S: u64 = 1200;
const WALK_S: f64 = 20.0;

/// What the recording holds, for the accounting at the end.
struct Plan {
    blocks: u64,
    dropped: Vec<u64>,
    nan_blocks: Vec<(u64, usize)>,
    stuck: (u64, u64, usize),
    walks: u64,
}

impl Plan {
    fn new(hours: f64) -> Plan {
        let blocks = (hours * 3600.0) as u64;
        let gap_every = 7200.min(blocks / 4);
        let nan_every = 10_800.min(blocks / 2);
        let mut dropped = Vec::new();
        let mut k = gap_every;
        while k + 2 < blocks {
            dropped.extend([k, k + 1]);
            k += gap_every.max(7200);
        }
        let mut nan_blocks = Vec::new();
        let mut k = nan_every;
        let mut ch = 0;
        while k < blocks {
            nan_blocks.push((k + 7, ch % 18));
            ch += 5;
            k += nan_every.max(10_800);
        }
        let s = blocks * 3 / 4;
        Plan {
            blocks,
            dropped,
            nan_blocks,
            stuck: (s, s + 30, 3),
            walks: (blocks.saturating_sub(300)).div_ceil(WALK_EVERY_S),
        }
    }
}

/// Seeded xorshift with a sum-of-uniforms normal: cheap, deterministic.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        (0..4).map(|_| self.uniform()).sum::<f64>() - 2.0
    }
}

/// A damped oscillator's acceleration response to white noise, advanced one
/// sample at a time (the exact discrete poles of `f_hz`, `zeta`).
struct Resonator {
    a1: f64,
    a2: f64,
    y1: f64,
    y2: f64,
}

impl Resonator {
    fn new(f_hz: f64, zeta: f64) -> Resonator {
        let w = 2.0 * std::f64::consts::PI * f_hz;
        let r = (-zeta * w / RATE).exp();
        let wd = w * (1.0 - zeta * zeta).sqrt() / RATE;
        Resonator {
            a1: 2.0 * r * wd.cos(),
            a2: -r * r,
            y1: 0.0,
            y2: 0.0,
        }
    }
    fn step(&mut self, x: f64) -> f64 {
        let y = self.a1 * self.y1 + self.a2 * self.y2 + x;
        self.y2 = self.y1;
        self.y1 = y;
        y
    }
}

fn write_recording(path: &Path, plan: &Plan, seed: u64) {
    let sensors = reference_layout(9.7);
    let channels: Arc<[String]> = sensors.iter().map(|s| s.id.clone()).collect();
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "test".into(),
        description: "synthetic: accelerated-soak ambient with walks and faults".into(),
        synthetic: true,
        extra: Default::default(),
    };
    let mut w = Writer::create(path, &info, &sensors, &WriterOptions::default()).unwrap();
    // Mode shapes at the 18 sensors: sections at x/L = 1/8..6/8, three
    // stringers at y = -0.75, 0, +0.75 m.
    let shape: Vec<(f64, f64)> = (0..18)
        .map(|c| {
            let b = (std::f64::consts::PI * ((c / 3) + 1) as f64 / 8.0).sin();
            (b, b * [-1.0, 0.0, 1.0][c % 3])
        })
        .collect();
    let mut noise = Noise(seed | 1);
    let (mut m1, mut m2) = (Resonator::new(7.66, 0.014), Resonator::new(10.96, 0.013));
    let mut frozen = 0.0f32;
    let mut data = Vec::with_capacity(ROWS * 18);
    for k in 0..plan.blocks {
        data.clear();
        for i in 0..ROWS {
            let t = (k as usize * ROWS + i) as f64 / RATE;
            // ~5 mm/s^2 of ambient response in mode 1, half in mode 2.
            let q1 = m1.step(0.0011 * noise.normal());
            let q2 = m2.step(0.0009 * noise.normal());
            let into =
                t - 300.0 - ((t - 300.0) / WALK_EVERY_S as f64).floor() * WALK_EVERY_S as f64;
            let walk = if t >= 300.0 && into < WALK_S {
                let e = (std::f64::consts::PI * into / WALK_S).sin();
                0.9 * e * e * (2.0 * std::f64::consts::PI * 7.6 * t).sin()
            } else {
                0.0
            };
            for (c, &(p1, p2)) in shape.iter().enumerate() {
                let mut v = ((q1 + walk) * p1 + q2 * p2 + 0.0005 * noise.normal()) as f32;
                if plan.nan_blocks.contains(&(k, c)) {
                    v = f32::NAN;
                }
                if c == plan.stuck.2 && (plan.stuck.0..plan.stuck.1).contains(&k) {
                    if k == plan.stuck.0 && i == 0 {
                        frozen = v;
                    }
                    v = frozen;
                }
                data.push(v);
            }
        }
        if plan.dropped.contains(&k) {
            continue;
        }
        w.write_block(&AccelBlock {
            first_sample_ns: T0_NS + k * 1_000_000_000,
            seq: k,
            sample_rate_hz: RATE,
            channels: channels.clone(),
            data: data.clone(),
        })
        .unwrap();
    }
    w.finish().unwrap();
}

fn soak_config(dir: &Path, rec: &Path, rotate_mb: u64, keep_gb: f64) -> PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let mut head = base[..base.find("\n[source]").unwrap()].to_string();
    for (from, to) in [
        ("oma_rate_hz = 80.0 ", "decimation = 1 "),
        ("length_s = 600.0", "length_s = 300.0"),
        ("update_interval_s = 60.0", "update_interval_s = 600.0"),
    ] {
        assert!(head.contains(from), "{from}");
        head = head.replacen(from, to, 1);
    }
    let text = format!(
        r#"{head}
[source]
kind = "mcap"
path = "{rec}"
speed = 0.0

[recording]
enabled = true
dir = "{dir}/rec"
rotate_mb = {rotate_mb}
rotate_minutes = 60
flush_s = 1.0
keep_gb = {keep_gb}

[http]
listen = "127.0.0.1:0"
address_file = "{dir}/addr"

[[alerts.hooks]]
name = "count"
events = ["comfort", "fault"]
command = ["sh", "-c", "cat >> {dir}/hook.log; echo >> {dir}/hook.log"]
timeout_s = 5.0
retries = 0
max_per_minute = 600
"#,
        rec = rec.display(),
        dir = dir.display(),
    );
    let p = dir.join("spanwatch.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// One look at the daemon: data time reached and its resources.
#[derive(Debug, Clone, Copy)]
struct Sample {
    blocks: u64,
    rss_kb: u64,
    fds: usize,
    threads: usize,
    ingest_q: u64,
    recorder_q: u64,
    predict_q: u64,
}

fn proc_sample(pid: u32) -> Option<(u64, usize, usize)> {
    let st = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb = |key: &str| -> Option<u64> {
        st.lines()
            .find(|l| l.starts_with(key))?
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count();
    Some((kb("VmRSS:")?, fds, kb("Threads:")? as usize))
}

fn soak(name: &str, hours: f64, rotate_mb: u64, keep_gb: f64) {
    let dir = fresh_dir(name);
    let rec = dir.join("in.mcap");
    let plan = Plan::new(hours);
    let t = Instant::now();
    write_recording(&rec, &plan, 20261217);
    let written = plan.blocks - plan.dropped.len() as u64;
    eprintln!(
        "soak {name}: {hours} h of data, {written} blocks, {:.0} MB, written in {:.1} s",
        std::fs::metadata(&rec).unwrap().len() as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let d = start(&soak_config(&dir, &rec, rotate_mb, keep_gb));
    let pid = d.child.id();
    let addr = d.addr;
    let samples = Arc::new(Mutex::new(Vec::<Sample>::new()));
    let polls = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    // HTTP polled throughout: /status every 100 ms, /metrics and /health
    // every other turn; a resource sample with each /status.
    let poller = {
        let (samples, polls, done) = (samples.clone(), polls.clone(), done.clone());
        std::thread::spawn(move || {
            let mut turn = 0u64;
            while !done.load(Ordering::Relaxed) {
                let st = status(addr);
                if turn.is_multiple_of(2) {
                    assert_eq!(get(addr, "/metrics").0, 200);
                    let (code, body) = get(addr, "/health");
                    assert!(code == 200 || code == 503, "{code} {body}");
                }
                polls.fetch_add(1, Ordering::Relaxed);
                if let Some((rss_kb, fds, threads)) = proc_sample(pid) {
                    let q = |n: &str| st["queues"][n]["depth"].as_u64().unwrap();
                    samples.lock().unwrap().push(Sample {
                        blocks: st["blocks"].as_u64().unwrap(),
                        rss_kb,
                        fds,
                        threads,
                        ingest_q: q("ingest"),
                        recorder_q: q("recorder"),
                        predict_q: q("predict"),
                    });
                }
                if st["source_done"] == true {
                    break;
                }
                turn += 1;
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };
    let t = Instant::now();
    wait_for("the soak replay to end", 3600.0 * 4.0, || {
        poller.is_finished() || status(addr)["source_done"] == true
    });
    done.store(true, Ordering::Relaxed);
    poller.join().expect("the HTTP poller failed");
    let wall = t.elapsed().as_secs_f64();
    // The recorder counts a block once a flush (every flush_s) put it in a
    // file: give it that long.
    wait_for("the recorder to catch up", 30.0, || {
        status(addr)["recorded_blocks"].as_u64() == Some(written)
    });
    let st = status(addr);
    let mt = get(addr, "/metrics").1;
    let mut d = d;
    signal(&d.child, libc::SIGTERM);
    assert!(wait_exit(&mut d.child, 60.0).success(), "{}", d.log());

    // ---- resources over the run
    let s = samples.lock().unwrap().clone();
    assert!(s.len() >= 10, "{} samples", s.len());
    // Warm-up: the first quarter of the data (OMA windows analysed, the
    // allocator's per-thread arenas grown, histories filled).
    let warm = s.iter().position(|x| x.blocks >= written / 4).unwrap_or(0);
    let at = |f: f64| s[((s.len() - 1) as f64 * f) as usize];
    eprintln!(
        "soak {name}: {:.1} s wall ({:.0} x real time), {} HTTP polls",
        wall,
        hours * 3600.0 / wall,
        polls.load(Ordering::Relaxed)
    );
    eprintln!("  at data  blocks  RSS MB  fds  threads  queues ingest/recorder/predict");
    for f in [0.0, 0.1, 0.25, 0.5, 0.75, 1.0] {
        let x = at(f);
        eprintln!(
            "  {:>5.0} %  {:>6}  {:>6.1}  {:>3}  {:>7}  {}/{}/{}",
            f * 100.0,
            x.blocks,
            x.rss_kb as f64 / 1024.0,
            x.fds,
            x.threads,
            x.ingest_q,
            x.recorder_q,
            x.predict_q
        );
    }
    let after = &s[warm..];
    let max = |f: fn(&Sample) -> u64| after.iter().map(f).max().unwrap();
    let min = |f: fn(&Sample) -> u64| after.iter().map(f).min().unwrap();
    let rss_warm = s[warm].rss_kb;
    let rss_end = s.last().unwrap().rss_kb;
    eprintln!(
        "  after warm-up: RSS {:.1}..{:.1} MB (at warm-up {:.1}, at end {:.1}); fds {}..{}; threads {}..{}; queue max ingest {} recorder {} predict {}",
        min(|x| x.rss_kb) as f64 / 1024.0,
        max(|x| x.rss_kb) as f64 / 1024.0,
        rss_warm as f64 / 1024.0,
        rss_end as f64 / 1024.0,
        min(|x| x.fds as u64),
        max(|x| x.fds as u64),
        min(|x| x.threads as u64),
        max(|x| x.threads as u64),
        max(|x| x.ingest_q),
        max(|x| x.recorder_q),
        max(|x| x.predict_q)
    );
    // Flat: past the warm-up (filters, windows, histories filled) memory
    // may move with the OMA window's matrices and the allocator, not with
    // data time. One sample can catch an analysis at its peak and the next
    // miss it (the same binary gave 50 and 78 MB at the warm-up sample), so
    // the later half's peak is held to the earlier half's: 16 MB + 20 % is
    // far below what one leaked block per second (7 KB) over 24 h would
    // add (600 MB).
    let (early, late) = after.split_at(after.len() / 2);
    let peak = |xs: &[Sample]| xs.iter().map(|x| x.rss_kb).max().unwrap_or(0);
    assert!(
        peak(late) <= peak(early) + peak(early) / 5 + 16 * 1024,
        "RSS grew: peak {} kB in the earlier half after warm-up, {} kB in the later",
        peak(early),
        peak(late)
    );
    // Descriptors: the recording file, the listener, polls and hook pipes
    // in flight come and go; nothing accumulates.
    assert!(max(|x| x.fds as u64) <= min(|x| x.fds as u64) + 16);
    assert!(max(|x| x.threads as u64) <= min(|x| x.threads as u64) + 4);

    // ---- every block accounted for
    let blocks = st["blocks"].as_u64().unwrap();
    assert_eq!(blocks, written, "received by the pipeline");
    assert_eq!(st["ingest_dropped_blocks"], 0);
    assert_eq!(st["skipped_blocks"], 0);
    assert_eq!(st["samples"].as_u64().unwrap(), written * ROWS as u64);
    assert_eq!(st["recorded_blocks"].as_u64().unwrap(), written, "{st}");
    assert_eq!(st["recorder_lost_blocks"], 0);
    let by_kind = &st["faults_by_kind"];
    let gaps = plan.dropped.len() as u64 / 2;
    assert_eq!(by_kind["gap"].as_u64().unwrap_or(0), gaps, "{by_kind}");
    assert_eq!(
        by_kind["nan"].as_u64().unwrap_or(0),
        plan.nan_blocks.len() as u64,
        "{by_kind}"
    );
    assert_eq!(by_kind["stuck"].as_u64().unwrap_or(0), 1, "{by_kind}");
    let crossings = st["crossings"].as_array().unwrap().len() as u64;
    let comfort = metric(&mt, "spanwatch_comfort_changes_total").unwrap();
    let oma_runs = metric(&mt, "spanwatch_oma_runs_total").unwrap();
    let pruned = metric(&mt, "spanwatch_recordings_pruned_total").unwrap();
    let files = metric(&mt, "spanwatch_recording_files_total").unwrap();
    eprintln!(
        "  {} walks -> {} crossings listed, {} comfort changes, {} OMA runs, {} files ({} pruned), faults {}",
        plan.walks, crossings, comfort, oma_runs, files, pruned, by_kind
    );
    assert!(comfort >= plan.walks as f64, "every walk lifts the class");
    assert!(
        oma_runs >= (hours * 6.0).floor() - 1.0,
        "{oma_runs} OMA runs"
    );
    // Hooks: each alert delivered to the hook is one JSON line in its log.
    let hook_lines = std::fs::read_to_string(dir.join("hook.log"))
        .unwrap_or_default()
        .lines()
        .filter(|l| l.starts_with('{'))
        .count();
    let hooks = &st["hooks"]["count"];
    eprintln!("  hook: {hook_lines} alerts delivered; {hooks}");
    assert!(hook_lines as f64 >= comfort, "{hook_lines} hook lines");

    // ---- the retained recording reads back: the newest files, contiguous
    // to the last block, undamaged.
    let mut kept: Vec<PathBuf> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    kept.sort();
    let mut seqs = Vec::new();
    for f in &kept {
        for it in Reader::open(f).unwrap() {
            match it {
                Item::Accel(b) => seqs.push(b.seq),
                Item::Damage { reason, .. } => panic!("{f:?}: {reason:?}"),
                _ => {}
            }
        }
    }
    assert_eq!(seqs.last().copied(), Some(plan.blocks - 1));
    let first = seqs[0];
    let want: Vec<u64> = (first..plan.blocks)
        .filter(|k| !plan.dropped.contains(k))
        .collect();
    assert_eq!(
        seqs, want,
        "the retained files hold every block from {first}"
    );
    if pruned > 0.0 {
        assert!(first > 0);
    }
    eprintln!(
        "  retained {} files, blocks {first}..{} ({} blocks) read back complete",
        kept.len(),
        plan.blocks - 1,
        seqs.len()
    );
}

#[test]
fn one_hour_of_data() {
    // 26 MB of input: 1 MB files, 10 MB kept (retention prunes).
    soak("soak-1h", 1.0, 1, 0.01);
}

#[test]
#[ignore = "24 h of data time, minutes: cargo test --test soak -- --ignored --nocapture"]
fn twenty_four_hours_of_data() {
    soak("soak-24h", 24.0, 16, 0.1);
}
