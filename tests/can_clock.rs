//! Clocks that jump (issue 11), end to end: a synthetic campaign from the
//! truth simulator as a `candump -l` log (`spanwatch synth --candump`), with
//! lines edited as a hostile or unlucky user would: one line stamped in the
//! year 2096 (`(4000000000.000000)`), one 10 s or an hour ahead, and the host
//! clock stepping for good by +10 s or -5 s from the middle of the log on.
//! Each goes through the candump source (`run_candump`, what `spanwatch run`
//! with `[source] kind = "candump"` uses) and the pipeline's fault checker;
//! the year-2096 line also through the daemon.

mod common;
use common::daemon::*;
use common::*;
use spanwatch::block::AccelBlock;
use spanwatch::ingest::can::assemble::{Assembler, Fault as CanFault, Output};
use spanwatch::ingest::can::candump::Reader;
use spanwatch::ingest::can::CanLayout;
use spanwatch::ingest::candump_source::run_candump;
use spanwatch::ingest::source::SourceItem;
use spanwatch::pipeline::faults::{Fault, FaultChecker};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// 4.8 s of ambient response: 96 blocks of 256 samples in the recording.
const SCENARIO: &str = "name = \"can-clock-test\"\ndescription = \"synthetic: 4.8 s ambient\"\n[campaign]\nkind = \"ambient\"\nduration_s = 4.8\nmode_rms_mps2 = [0.02, 0.01, 0.01]\nforce_lowpass_hz = 40.0\n";

/// The campaign's candump log, made once per test process.
fn clean_log() -> PathBuf {
    static LOG: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    LOG.get_or_init(|| {
        let dir = fresh_dir("can-clock");
        let sc = dir.join("amb.scenario.toml");
        std::fs::write(&sc, SCENARIO).unwrap();
        let (mcap, log) = (dir.join("amb.mcap"), dir.join("amb.log"));
        let o = spanwatch(&[
            "synth",
            sc.to_str().unwrap(),
            "-o",
            mcap.to_str().unwrap(),
            "--seed",
            "3",
            "--candump",
            log.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let recorded = spanwatch::record::Reader::open(&mcap)
            .unwrap()
            .filter(|i| matches!(i, spanwatch::record::Item::Accel(_)))
            .count();
        assert_eq!(recorded, 96);
        log
    })
    .clone()
}

/// The log's lines with the stamp (`(seconds.micros)`) of each line `i` for
/// which `edit(i, t_us)` says so replaced.
fn edited(name: &str, edit: impl Fn(usize, i128) -> Option<i128>) -> PathBuf {
    let text = std::fs::read_to_string(clean_log()).unwrap();
    let mut out = String::with_capacity(text.len());
    let mut changed = 0;
    for (i, l) in text.lines().enumerate() {
        let close = l.find(')').unwrap();
        let (s, us) = l[1..close].split_once('.').unwrap();
        let t_us = s.parse::<i128>().unwrap() * 1_000_000 + us.parse::<i128>().unwrap();
        match edit(i, t_us) {
            Some(t) => {
                out.push_str(&format!(
                    "({}.{:06}){}\n",
                    t / 1_000_000,
                    t % 1_000_000,
                    &l[close + 1..]
                ));
                changed += 1;
            }
            None => {
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    assert!(changed > 0);
    let p = clean_log().with_file_name(name);
    std::fs::write(&p, out).unwrap();
    p
}

fn lines() -> usize {
    std::fs::read_to_string(clean_log())
        .unwrap()
        .lines()
        .count()
}

/// The layout `spanwatch run` uses for the synthetic nodes.
fn layout() -> CanLayout {
    CanLayout::reference(spanwatch::cli::synth::CANDUMP_SCALE)
}

struct Assembled {
    blocks: Vec<AccelBlock>,
    faults: Vec<CanFault>,
    /// The most rows a node held, and the assembler's bound.
    peak_rows: usize,
    bound: usize,
}

/// The log through an assembler, line by line as the candump source feeds
/// it, checking memory and output per line as it goes.
fn assemble(p: &Path) -> Assembled {
    let l = layout();
    let mut asm = Assembler::new(&l);
    let horizon = asm.max_pending_rows() / l.block_samples;
    let mut out = Vec::new();
    let mut peak_rows = 0;
    let text = std::fs::read_to_string(p).unwrap();
    for line in Reader::new(text.as_bytes()) {
        let line = line.unwrap();
        let before = out.len();
        asm.push(line.time_ns, &line.frame, &mut out);
        assert!(
            out.len() - before <= 2 * horizon + 4,
            "{} outputs for one line",
            out.len() - before
        );
        peak_rows = peak_rows.max(asm.pending_rows());
    }
    asm.finish(&mut out);
    let (mut blocks, mut faults) = (Vec::new(), Vec::new());
    for o in out {
        match o {
            Output::Block(b) => blocks.push(b),
            Output::Fault(f) => faults.push(f),
        }
    }
    Assembled {
        blocks,
        faults,
        peak_rows,
        bound: asm.max_pending_rows(),
    }
}

/// `run_candump` as fast as it goes, on its own thread, stopped after 20 s:
/// the blocks, the CAN fault descriptions and the wall time.
fn replay(p: &Path) -> (Vec<AccelBlock>, Vec<String>, Duration) {
    let stop = Arc::new(AtomicBool::new(false));
    let (p, s) = (p.to_path_buf(), stop.clone());
    let t = Instant::now();
    let h = std::thread::spawn(move || {
        let (mut blocks, mut faults) = (Vec::new(), Vec::new());
        let st = run_candump(
            &p,
            &layout(),
            0.0,
            &mut |i: SourceItem| {
                match i {
                    SourceItem::Block(b) => blocks.push(b),
                    SourceItem::Fault { description, .. } => faults.push(description),
                    SourceItem::Trial(_) => {}
                }
                true
            },
            &s,
        )
        .unwrap();
        (st, blocks, faults)
    });
    while !h.is_finished() && t.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    stop.store(true, Ordering::Relaxed);
    let (st, blocks, faults) = h.join().unwrap();
    let took = t.elapsed();
    assert!(!st.stopped, "the replay had to be stopped after {took:?}");
    (blocks, faults, took)
}

/// What the pipeline's first stage makes of the blocks: its faults, and
/// the number of gap-free runs.
fn downstream(blocks: &[AccelBlock]) -> (Vec<Fault>, usize) {
    let mut fc = FaultChecker::new();
    let mut faults = Vec::new();
    let mut runs = 0;
    for b in blocks {
        runs += fc.check(b, &mut faults).iter().filter(|s| s.fresh).count();
    }
    (faults, runs)
}

/// The clean log: the baseline every case is held to. 96 blocks recorded;
/// the assembler's start after clock lock (127 frames of 5 rows per node)
/// leaves 93 full blocks and a short tail.
#[test]
fn the_clean_log_gives_every_block_after_lock_in() {
    let a = assemble(&clean_log());
    assert!(a.faults.is_empty(), "{:?}", a.faults);
    let samples: usize = a.blocks.iter().map(|b| b.n_samples()).sum();
    assert_eq!(samples, 96 * 256 - 127 * 5);
    assert_eq!(a.blocks.len(), 94);
    assert!(a.peak_rows <= a.bound);
    let (faults, runs) = downstream(&a.blocks);
    assert!(faults.is_empty() && runs == 1, "{faults:?}");
}

/// One line stamped far ahead (the year 2096, +10 s, +1 h): the replay
/// ends in well under a second where it spun forever (2096: 100 % CPU,
/// +300 MB/s, deaf to SIGTERM) or kept 45 of the 94 blocks, 14620 frames
/// late after the line (+10 s, +1 h; the hour also as 71998 faults); the blocks are the clean log's, every one, to the bit; the
/// assembler held at most its bound of rows; one fault says what happened.
#[test]
fn one_line_stamped_far_ahead_changes_nothing_but_a_fault() {
    let clean = assemble(&clean_log());
    let mid = lines() / 2;
    for (name, stamp) in [
        ("year-2096.log", None),
        ("plus-10s.log", Some(10_000_000i128)),
        ("plus-1h.log", Some(3_600_000_000)),
    ] {
        let p = edited(name, |i, t| {
            (i == mid).then(|| stamp.map_or(4_000_000_000_000_000, |d| t + d))
        });
        let a = assemble(&p);
        assert!(
            a.blocks == clean.blocks,
            "{name}: {} blocks, clean {}",
            a.blocks.len(),
            clean.blocks.len()
        );
        assert!(
            matches!(
                a.faults[..],
                [CanFault::TimeOutlier {
                    frames: 1,
                    dropped: 0,
                    ..
                }]
            ),
            "{name}: {:?}",
            a.faults
        );
        assert!(
            a.peak_rows <= a.bound,
            "{name}: {} rows held, bound {}",
            a.peak_rows,
            a.bound
        );
        let (blocks, faults, took) = replay(&p);
        eprintln!(
            "{name}: {} blocks in {took:?}, at most {} rows held (bound {})",
            blocks.len(),
            a.peak_rows,
            a.bound
        );
        assert!(took < Duration::from_secs(5), "{name}: {took:?}");
        assert!(blocks == clean.blocks, "{name}");
        assert!(
            faults.len() == 1 && faults[0].starts_with("CAN: TimeOutlier"),
            "{name}: {faults:?}"
        );
    }
}

/// The host clock steps for good from the middle of the log on, by +10 s
/// (NTP's first sync) or -5 s: recognised once (HostClockStep, within
/// 0.3 ms of the step), nothing lost (the clean log's samples in the clean
/// log's blocks, seq contiguous), the stamps from one block on moved by the
/// step, and the pipeline sees the jump as a fault (a time gap, time going
/// backwards) and starts a fresh segment: no splice. Before, +10 s lost 4
/// blocks (and reported 204 empty ones dropped), -5 s kept 46 of 94.
#[test]
fn a_host_clock_step_in_the_log_is_recognised_and_loses_nothing() {
    let clean = assemble(&clean_log());
    let mid = lines() / 2;
    for (name, step_us) in [
        ("step-plus-10s.log", 10_000_000i128),
        ("step-minus-5s.log", -5_000_000),
    ] {
        let p = edited(name, |i, t| (i >= mid).then_some(t + step_us));
        let a = assemble(&p);
        let step = match &a.faults[..] {
            [CanFault::HostClockStep { step_ns, .. }] => *step_ns,
            other => panic!("{name}: {other:?}"),
        };
        assert!((step - step_us * 1000).abs() < 300_000, "{name}: {step}");
        assert_eq!(a.blocks.len(), clean.blocks.len(), "{name}");
        let k = a
            .blocks
            .iter()
            .zip(&clean.blocks)
            .position(|(x, y)| x.first_sample_ns != y.first_sample_ns)
            .unwrap();
        for (i, (x, y)) in a.blocks.iter().zip(&clean.blocks).enumerate() {
            assert!(x.seq == y.seq && x.data == y.data, "{name}: block {i}");
            let moved = x.first_sample_ns as i128 - y.first_sample_ns as i128;
            assert_eq!(moved, if i < k { 0 } else { step }, "{name}: block {i}");
        }
        assert!(a.peak_rows <= a.bound);
        let (faults, runs) = downstream(&a.blocks);
        assert_eq!(runs, 2, "{name}: {faults:?}");
        match (&faults[..], step > 0) {
            ([Fault::TimeGap { missing_ns, .. }], true) => {
                assert!((*missing_ns as i128 - step).abs() < 1000)
            }
            ([Fault::TimeBackwards { .. }], false) => {}
            (other, _) => panic!("{name}: {other:?}"),
        }
        let (blocks, faults, took) = replay(&p);
        eprintln!(
            "{name}: {} blocks in {took:?}, step {step} ns from block {k}",
            blocks.len()
        );
        assert!(took < Duration::from_secs(5), "{name}: {took:?}");
        assert!(blocks == a.blocks, "{name}");
        assert!(
            faults.len() == 1 && faults[0].starts_with("CAN: HostClockStep"),
            "{name}: {faults:?}"
        );
    }
}

/// The daemon on the year-2096 log: the replay ends promptly, every block
/// reaches the pipeline, the process stays small (peak RSS), and SIGTERM
/// stops it at once.
#[test]
fn the_daemon_replays_a_log_with_a_line_in_2096_and_stops_on_sigterm() {
    let mid = lines() / 2;
    let log = edited("daemon-2096.log", |i, _| {
        (i == mid).then_some(4_000_000_000_000_000)
    });
    let dir = fresh_dir("can-clock-daemon");
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    ))
    .unwrap();
    let head = &base[..base.find("\n[source]").unwrap()];
    let cfg = dir.join("spanwatch.toml");
    std::fs::write(
        &cfg,
        format!(
            "{head}\n[source]\nkind = \"candump\"\npath = \"{}\"\nspeed = 0.0\n\n[recording]\nenabled = false\ndir = \"{}\"\nrotate_mb = 512\nrotate_minutes = 60\nflush_s = 0.5\nkeep_days = 30\n\n[http]\nlisten = \"127.0.0.1:0\"\naddress_file = \"{}\"\n",
            log.display(),
            dir.join("rec").display(),
            dir.join("addr").display()
        ),
    )
    .unwrap();
    let mut d = start(&cfg);
    let t = Instant::now();
    wait_for("the replay to end", 30.0, || {
        status(d.addr)["source_done"] == true
    });
    let took = t.elapsed();
    let (_, m) = get(d.addr, "/metrics");
    let blocks: f64 = m
        .lines()
        .find_map(|l| l.strip_prefix("spanwatch_blocks_total "))
        .unwrap()
        .parse()
        .unwrap();
    let hwm_kb: u64 = std::fs::read_to_string(format!("/proc/{}/status", d.child.id()))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse().ok())
        .unwrap();
    eprintln!(
        "daemon: {blocks} blocks in {took:?}, peak RSS {} MB",
        hwm_kb / 1024
    );
    assert_eq!(blocks, 94.0);
    assert!(hwm_kb < 512 * 1024, "peak RSS {hwm_kb} kB");
    // SAFETY: a plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(d.child.id() as i32, libc::SIGTERM) }, 0);
    let t = Instant::now();
    let status = loop {
        if let Some(s) = d.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "no exit 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
}
