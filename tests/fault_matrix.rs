//! The fault matrix: every fault the daemon promises to survive, driven end
//! to end through `spanwatch run`, each with its observable outcome (alert,
//! metric, log line, exit code) and the check that nothing already good is
//! lost. `MATRIX` is the published table (README, "Fault matrix"); each row
//! has one test below, named in the table.
//!
//! The recordings are SYNTHETIC (hand-made sines, or the truth simulator).
//! Storage rows run the daemon in a user + mount namespace on a small tmpfs
//! (`unshare`, `nsenter` from util-linux): without namespaces they say so
//! and pass, unless `SPANWATCH_REQUIRE_NAMESPACES=1` (CI sets it).

mod common;
use common::daemon::*;
use common::*;
use spanwatch::block::AccelBlock;
use spanwatch::campaign::{reference_layout, CampaignInfo};
use spanwatch::record::reader::{Damage, Item, Reader};
use spanwatch::record::writer::{Writer, WriterOptions};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// (fault, what the daemon does, what is kept, the test).
pub const MATRIX: &[(&str, &str, &str, &str)] = &[
    (
        "lost blocks (sequence gap)",
        "fault `gap`: alert, `spanwatch_faults_total{kind=\"gap\"}`, log line",
        "every other block processed and recorded",
        "sequence_gap",
    ),
    (
        "NaN/inf run in one channel",
        "fault `nan` naming the channel",
        "every block processed and recorded",
        "non_finite_run",
    ),
    (
        "time going backwards",
        "fault `time_backwards`",
        "the blocks after it processed (a new segment)",
        "time_backwards",
    ),
    (
        "stuck, dead and clipped channels",
        "faults `stuck`, `dead`, `clipped` naming the channel (the same as `replay` reports), cleared when the channel recovers",
        "every block processed and recorded",
        "stuck_dead_and_clipped_channels",
    ),
    (
        "one block declaring 1e9 Hz",
        "fault `unusable_stream` naming the rate; the block skipped, no allocation from its rate",
        "every other block processed; all recorded as received",
        "absurd_block_rate",
    ),
    (
        "a candump line stamped in 2096",
        "`can` fault `TimeOutlier`; memory flat, SIGTERM obeyed",
        "every block",
        "the_daemon_replays_a_log_with_a_line_in_2096_and_stops_on_sigterm (tests/can_clock.rs)",
    ),
    (
        "host clock steps +10 s and -5 s (candump replay)",
        "`can` fault `HostClockStep`, the clock re-anchored, stamps move by the step",
        "every block, same samples, contiguous seq",
        "a_host_clock_step_in_the_log_is_recognised_and_loses_nothing (tests/can_clock.rs)",
    ),
    (
        "lost CAN frames (candump log)",
        "`can` faults (`FramesLost`)",
        "the blocks every node delivered",
        "lost_can_frames",
    ),
    (
        "source stalls 11 s and resumes",
        "`/health` stays 200 (the source waits, alive); fault `gap` after",
        "every block before and after",
        "source_stalls_and_resumes",
    ),
    (
        "hook that hangs",
        "killed with its children at `timeout_s`; `spanwatch_hook_failures_total`; log line",
        "monitoring, other alerts",
        "hook_that_hangs",
    ),
    (
        "hook that exits non-zero",
        "retried, then a log line with its status and stderr",
        "monitoring",
        "hook_that_fails",
    ),
    (
        "hook that prints megabytes to stderr",
        "log line with at most 2 KiB of it",
        "monitoring, the journal",
        "hook_that_prints_megabytes",
    ),
    (
        "hook that does not read its stdin",
        "delivered (EPIPE ignored, no SIGPIPE death)",
        "the daemon; exit 0 at SIGTERM",
        "hook_that_ignores_stdin",
    ),
    (
        "webhook that never answers",
        "timed out, retried, counted as failed",
        "the other hooks' deliveries",
        "webhook_that_never_answers",
    ),
    (
        "HTTP client sending one byte a second",
        "cut after 10 s",
        "`/health` answers meanwhile",
        "slow_http_client",
    ),
    (
        "500 idle HTTP connections",
        "over `http.max_connections`: 503 at once, `spanwatch_http_rejected_total`",
        "descriptors bounded; `/health` answers at once",
        "many_idle_clients",
    ),
    (
        "recording directory fills",
        "log `recording stopped: No space left`, `fault` alert `recording`, `/health` 503, retried; resumes when space returns",
        "monitoring; every file readable; recorded + lost = processed",
        "disk_fills_and_space_returns",
    ),
    (
        "recording directory turns read-only",
        "as a full disk (`Read-only file system`); resumes once writable",
        "monitoring; every file readable",
        "directory_turns_read_only",
    ),
    (
        "history database that cannot be opened (not SQLite, another application's)",
        "error line, fault `history` (alert, faults table), `/health` 503 `history down`, `spanwatch_history_up 0`; the file untouched",
        "monitoring and recording: every block processed and recorded",
        "history_database_unusable",
    ),
    (
        "SIGHUP",
        "reload: live sections applied, others named as needing a restart; a bad file changes nothing",
        "state, data, the running configuration on error",
        "sighup_reloads",
    ),
    (
        "SIGTERM twice",
        "exit 0 once drained",
        "the recording finished (summary), every processed block in it",
        "sigterm_twice",
    ),
    (
        "SIGKILL mid-chunk",
        "(nothing: killed)",
        "the recording reads to its last flush (`flush_s`)",
        "kill_9_mid_run_leaves_a_readable_prefix (tests/daemon.rs)",
    ),
    (
        "stderr closed (`2>&1 | head -1`)",
        "log lines lost, EPIPE ignored",
        "the daemon; exit 0 at SIGTERM",
        "closed_stderr",
    ),
];

#[test]
fn the_readme_publishes_the_matrix() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    for (fault, does, kept, test) in MATRIX {
        let row = format!("| {fault} | {does} | {kept} | `{test}` |");
        assert!(readme.contains(&row), "README lacks the row\n{row}");
    }
}

// ---------------------------------------------------------------- helpers

/// Quiet ambient-like sines on every channel, and a strong burst on A11
/// from 3.5 to 4.5 s, past the filters' settling (comfort alerts).
fn quiet(c: usize, t: f64) -> f64 {
    let burst = if (3.5..4.5).contains(&t) {
        sine(1.5, 6.0, t)
    } else {
        0.0
    };
    (if c == 10 { burst } else { 0.0 }) + sine(0.01, 3.0 + 0.1 * c as f64, t)
}

fn recipe(
    seconds: f64,
    drop_blocks: Vec<u64>,
    nan_runs: Vec<(usize, f64, f64)>,
) -> Recipe<'static> {
    Recipe {
        seconds,
        signal: &quiet,
        trials: vec![],
        drop_blocks,
        nan_runs,
    }
}

fn blocks_of(seconds: f64) -> u64 {
    (seconds * FS / 256.0).round() as u64
}

/// Every block (by seq) in the files of `dir`, and each file's damage.
fn recorded(dir: &Path) -> (Vec<u64>, Vec<Option<Damage>>) {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let (mut seqs, mut damage) = (Vec::new(), Vec::new());
    for f in files {
        let mut d = None;
        let mut prev: Option<u64> = None;
        for it in Reader::open(&f).unwrap() {
            match it {
                Item::Accel(b) => {
                    assert!(prev.is_none_or(|p| b.seq > p), "{f:?}: out of order");
                    prev = Some(b.seq);
                    seqs.push(b.seq);
                }
                Item::Damage { reason, .. } => d = Some(reason),
                _ => {}
            }
        }
        damage.push(d);
    }
    (seqs, damage)
}

fn metrics(d: &Daemon) -> String {
    get(d.addr, "/metrics").1
}

fn m(text: &str, series: &str) -> f64 {
    metric(text, series).unwrap_or_else(|| panic!("no {series} in\n{text}"))
}

fn sigterm(mut d: Daemon) -> String {
    signal(&d.child, libc::SIGTERM);
    assert!(wait_exit(&mut d.child, 20.0).success(), "{}", d.log());
    d.log()
}

fn fault_hook(command: &str, extra: &str) -> String {
    format!("[[alerts.hooks]]\nname = \"h\"\nevents = [\"fault\", \"comfort\"]\ncommand = {command}\ntimeout_s = 1.0\nretries = 0\nmax_per_minute = 1000\n{extra}")
}

/// Replays `rec` at `speed` with `hooks` until the source is done.
fn replay_through(dir: &Path, rec: &Path, speed: f64, hooks: &str) -> Daemon {
    let d = start(&config(dir, rec, speed, hooks));
    wait_for("the replay to end", 60.0, || {
        status(d.addr)["source_done"] == true
    });
    d
}

/// Processes whose command line contains `pattern` (argv joined by spaces).
fn processes_matching(pattern: &str) -> usize {
    std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| std::fs::read(e.ok()?.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(pattern))
        .count()
}

// ----------------------------------------------------------- stream faults

#[test]
fn sequence_gap() {
    let dir = fresh_dir("fm-gap");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(4.0, (40..45).collect(), vec![]));
    let d = replay_through(&dir, &rec, 0.0, "");
    let mt = metrics(&d);
    assert_eq!(m(&mt, "spanwatch_faults_total{kind=\"gap\"}"), 1.0);
    let n = blocks_of(4.0) - 5;
    assert_eq!(status(d.addr)["blocks"], n);
    let log = sigterm(d);
    assert!(log.contains("fault gap: "), "{log}");
    let (seqs, damage) = recorded(&dir.join("rec"));
    let want: Vec<u64> = (0..blocks_of(4.0))
        .filter(|k| !(40..45).contains(k))
        .collect();
    assert_eq!(seqs, want);
    assert!(damage.iter().all(Option::is_none), "{damage:?}");
}

#[test]
fn non_finite_run() {
    let dir = fresh_dir("fm-nan");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(4.0, vec![], vec![(4, 2.0, 2.1)]));
    let d = replay_through(&dir, &rec, 0.0, "");
    let st = status(d.addr);
    assert_eq!(st["blocks"], blocks_of(4.0));
    let f = st["faults"].as_array().unwrap();
    assert!(
        f.iter()
            .any(|x| x["kind"] == "nan" && x["description"].as_str().unwrap().contains("A05")),
        "{f:?}"
    );
    sigterm(d);
    assert_eq!(recorded(&dir.join("rec")).0.len() as u64, blocks_of(4.0));
}

#[test]
fn time_backwards() {
    let dir = fresh_dir("fm-back");
    let rec = dir.join("in.mcap");
    let sensors = reference_layout(9.7);
    let channels: Arc<[String]> = sensors
        .iter()
        .map(|s| s.id.clone())
        .collect::<Vec<_>>()
        .into();
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "test".into(),
        description: "synthetic: a clock that steps back 1 s".into(),
        synthetic: true,
        extra: Default::default(),
    };
    let mut w = Writer::create(&rec, &info, &sensors, &WriterOptions::default()).unwrap();
    let n = 80u64;
    for k in 0..n {
        // From block 40 on, the source's clock reads 1 s earlier.
        let back = if k >= 40 { 1_000_000_000 } else { 0 };
        w.write_block(&AccelBlock {
            first_sample_ns: T0_NS + k * 50_000_000 - back,
            seq: k,
            sample_rate_hz: FS,
            channels: channels.clone(),
            data: (0..256 * 18)
                .map(|i| (i as f32 * 0.37).sin() * 0.01)
                .collect(),
        })
        .unwrap();
    }
    w.finish().unwrap();
    let d = replay_through(&dir, &rec, 0.0, "");
    let mt = metrics(&d);
    assert_eq!(
        m(&mt, "spanwatch_faults_total{kind=\"time_backwards\"}"),
        1.0,
        "{mt}"
    );
    assert_eq!(status(d.addr)["blocks"], n);
    sigterm(d);
    assert_eq!(recorded(&dir.join("rec")).0.len() as u64, n);
}

/// A02 frozen 1-5 s, A15 reading an unpowered sensor's offset 0.5-6 s
/// (`dead_s` lowered to 2 s), A11's burst clipped at 0.5 m/s^2.
#[test]
fn stuck_dead_and_clipped_channels() {
    let dir = fresh_dir("fm-health");
    let rec = dir.join("in.mcap");
    write_with(
        &rec,
        &recipe(6.0, vec![], vec![]),
        &common::Damage {
            stuck: vec![(1, 1.0, 5.0)],
            clipped: vec![(10, 3.5, 4.5, 0.5)],
            dead: vec![(14, 0.5, 6.0)],
            odd_rate: vec![],
        },
    );
    let d = replay_through(&dir, &rec, 0.0, "[health]\ndead_s = 2.0\n");
    let st = status(d.addr);
    assert_eq!(st["blocks"], blocks_of(6.0));
    let f = st["faults"].as_array().unwrap();
    let named = |kind: &str, ch: &str| {
        f.iter()
            .filter(|x| x["kind"] == kind && x["channel"] == ch)
            .count()
    };
    assert_eq!(
        (
            named("stuck", "A02"),
            named("dead", "A15"),
            named("clipped", "A11")
        ),
        (1, 1, 1),
        "{f:?}"
    );
    assert_eq!(f.len(), 3, "{f:?}");
    // A02 moves again at 5 s: no longer active at the end; A15 still dead.
    let active = st["health"].to_string();
    assert!(
        active.contains("A15") && !active.contains("A02"),
        "{active}"
    );
    let mt = metrics(&d);
    for k in ["stuck", "dead", "clipped"] {
        assert_eq!(
            m(&mt, &format!("spanwatch_faults_total{{kind=\"{k}\"}}")),
            1.0
        );
    }
    sigterm(d);
    assert_eq!(recorded(&dir.join("rec")).0.len() as u64, blocks_of(6.0));
}

/// Block 40 declares 1e9 Hz (it would need a 144 GB buffer).
#[test]
fn absurd_block_rate() {
    let dir = fresh_dir("fm-rate");
    let rec = dir.join("in.mcap");
    write_with(
        &rec,
        &recipe(4.0, vec![], vec![]),
        &common::Damage {
            odd_rate: vec![(40, 1e9)],
            ..common::Damage::default()
        },
    );
    let d = replay_through(&dir, &rec, 0.0, "");
    let st = status(d.addr);
    let f = st["faults"].as_array().unwrap();
    assert_eq!(f.len(), 1, "{f:?}");
    assert_eq!(f[0]["kind"], "unusable_stream");
    assert!(
        f[0]["description"].as_str().unwrap().contains("1000000000"),
        "{f:?}"
    );
    // Received = processed + skipped.
    assert_eq!(st["blocks"], blocks_of(4.0), "{st}");
    assert_eq!(st["skipped_blocks"], 1, "{st}");
    assert_eq!(st["samples"], (blocks_of(4.0) - 1) * 256, "{st}");
    assert_eq!(m(&metrics(&d), "spanwatch_skipped_blocks_total"), 1.0);
    let log = sigterm(d);
    assert!(!log.contains("memory allocation"), "{log}");
    let (seqs, damage) = recorded(&dir.join("rec"));
    assert_eq!(seqs, (0..blocks_of(4.0)).collect::<Vec<_>>());
    assert!(damage.iter().all(Option::is_none), "{damage:?}");
}

#[test]
fn lost_can_frames() {
    let dir = fresh_dir("fm-can");
    let scenario = "name = \"fm-can\"\ndescription = \"synthetic: ambient for the CAN row\"\nsample_rate_hz = 5120.0\nblock_samples = 256\n[campaign]\nkind = \"ambient\"\nduration_s = 4.0\nmode_rms_mps2 = [0.008, 0.004, 0.004]\n";
    let (_, log) = synth(&dir, "amb", scenario, 3, true);
    let text = std::fs::read_to_string(&log).unwrap();
    // Drop one line in 2000: a frame of some node goes missing about three
    // times a second (a block holds ~300 frames: a few blocks in ten lose one).
    let kept: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(i, _)| i % 2000 != 1000)
        .map(|(_, l)| l)
        .collect();
    let cut = dir.join("cut.log");
    std::fs::write(&cut, kept.join("\n") + "\n").unwrap();
    let cfg = config_with(
        &dir,
        &format!(
            "kind = \"candump\"\npath = \"{}\"\nspeed = 0.0\n",
            cut.display()
        ),
        "",
        &[],
    );
    let d = start(&cfg);
    wait_for("the replay to end", 60.0, || {
        status(d.addr)["source_done"] == true
    });
    let st = status(d.addr);
    let by_kind = &st["faults_by_kind"];
    assert!(by_kind["can"].as_u64().unwrap_or(0) > 0, "{by_kind}");
    let f = st["faults"].as_array().unwrap();
    assert!(
        f.iter()
            .any(|x| x["description"].as_str().unwrap().contains("FramesLost")),
        "{f:?}"
    );
    // A lost frame costs the block it is in, no more.
    let blocks = st["blocks"].as_u64().unwrap();
    let lost_lines = (text.lines().count() / 2000) as u64;
    assert!(
        blocks + lost_lines + 2 >= blocks_of(4.0),
        "{blocks} blocks, {lost_lines} lines cut"
    );
    sigterm(d);
}

#[test]
fn source_stalls_and_resumes() {
    let dir = fresh_dir("fm-stall");
    let rec = dir.join("in.mcap");
    let sensors = reference_layout(9.7);
    let channels: Arc<[String]> = sensors
        .iter()
        .map(|s| s.id.clone())
        .collect::<Vec<_>>()
        .into();
    let mut w = Writer::create(
        &rec,
        &CampaignInfo {
            format: "1".into(),
            bridge: "test".into(),
            description: "synthetic: a source silent for 11 s".into(),
            synthetic: true,
            extra: Default::default(),
        },
        &sensors,
        &WriterOptions::default(),
    )
    .unwrap();
    let n = 40u64;
    for k in 0..n {
        let stall = if k >= 20 { 11_000_000_000 } else { 0 };
        w.write_block(&AccelBlock {
            first_sample_ns: T0_NS + k * 50_000_000 + stall,
            seq: k,
            sample_rate_hz: FS,
            channels: channels.clone(),
            data: (0..256 * 18)
                .map(|i| (i as f32 * 0.37).sin() * 0.01)
                .collect(),
        })
        .unwrap();
    }
    w.finish().unwrap();
    let d = start(&config(&dir, &rec, 1.0, ""));
    // Well into the silence, past the 10 s stall limit of a thread that
    // does not turn: the source waits on purpose and says so.
    wait_for("the first half", 10.0, || {
        status(d.addr)["blocks"].as_u64().unwrap() >= 20
    });
    std::thread::sleep(Duration::from_secs(11));
    assert_eq!(status(d.addr)["blocks"], 20, "still in the silence");
    assert_eq!(get(d.addr, "/health"), (200, "ok\n".into()));
    wait_for("the replay to end", 20.0, || {
        status(d.addr)["source_done"] == true
    });
    let st = status(d.addr);
    assert_eq!(st["blocks"], n);
    assert_eq!(st["faults_by_kind"]["gap"], 1, "{}", st["faults_by_kind"]);
    sigterm(d);
}

// ------------------------------------------------------------------ hooks

#[test]
fn hook_that_hangs() {
    let dir = fresh_dir("fm-hang");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(3.0, vec![30], vec![]));
    // The hook and a child of its own both hang; the marker finds them.
    let hooks = fault_hook("[\"sh\", \"-c\", \"sleep 317 & sleep 317\"]", "");
    let d = replay_through(&dir, &rec, 0.0, &hooks);
    wait_for("the hook's failures", 20.0, || {
        metric(&metrics(&d), "spanwatch_hook_failures_total{hook=\"h\"}").unwrap_or(0.0) >= 1.0
    });
    // Each attempt ends at timeout_s with its whole process group.
    std::thread::sleep(Duration::from_millis(1500));
    let alerts = status(d.addr)["hooks"]["h"].clone();
    let log = sigterm(d);
    assert!(log.contains("timed out after 1 s"), "{log}");
    assert_eq!(
        processes_matching("sleep 317"),
        0,
        "hook processes outlived their timeout; {alerts}"
    );
}

#[test]
fn hook_that_fails() {
    let dir = fresh_dir("fm-fail");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(3.0, vec![30], vec![]));
    let hooks = fault_hook("[\"sh\", \"-c\", \"echo boom >&2; exit 3\"]", "")
        .replace("retries = 0", "retries = 1");
    let d = replay_through(&dir, &rec, 0.0, &hooks);
    wait_for("the hook's failures", 20.0, || {
        metric(&metrics(&d), "spanwatch_hook_failures_total{hook=\"h\"}").unwrap_or(0.0) >= 1.0
    });
    let mt = metrics(&d);
    assert!(m(&mt, "spanwatch_hook_retries_total{hook=\"h\"}") >= 1.0);
    let log = sigterm(d);
    assert!(log.contains("exit status: 3: boom"), "{log}");
}

#[test]
fn hook_that_prints_megabytes() {
    let dir = fresh_dir("fm-chatty");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(3.0, vec![30], vec![]));
    let hooks = fault_hook(
        "[\"sh\", \"-c\", \"head -c 5000000 /dev/zero | tr '\\\\000' x >&2; exit 1\"]",
        "",
    )
    .replace("timeout_s = 1.0", "timeout_s = 10.0");
    let d = replay_through(&dir, &rec, 0.0, &hooks);
    wait_for("the hook's failures", 30.0, || {
        metric(&metrics(&d), "spanwatch_hook_failures_total{hook=\"h\"}").unwrap_or(0.0) >= 1.0
    });
    let log = sigterm(d);
    let line = log
        .lines()
        .find(|l| l.contains("not delivered"))
        .unwrap_or_else(|| panic!("no failure line in {} bytes of log", log.len()));
    assert!(line.contains("xxxx"), "{line}");
    assert!(line.len() < 2048 + 300, "a {} byte log line", line.len());
    assert!(log.len() < 100_000, "the log holds {} bytes", log.len());
}

#[test]
fn hook_that_ignores_stdin() {
    let dir = fresh_dir("fm-true");
    let rec = dir.join("in.mcap");
    // Gaps after the burst: a gap restarts the filters' settling.
    write(&rec, &recipe(7.0, vec![110, 125], vec![]));
    // `true` exits before the alert is written to its stdin: the write gets
    // EPIPE (SIGPIPE would have killed the daemon, a death systemd counts
    // as clean).
    let d = replay_through(&dir, &rec, 0.0, &fault_hook("[\"true\"]", ""));
    let mut seen = String::new();
    wait_for("deliveries", 20.0, || {
        seen = metrics(&d);
        // Two gaps, and the comfort class entered and left.
        metric(&seen, "spanwatch_hook_deliveries_total{hook=\"h\"}").unwrap_or(0.0) >= 4.0
    });
    assert_eq!(get(d.addr, "/health").0, 200);
    sigterm(d);
}

#[test]
fn webhook_that_never_answers() {
    let dir = fresh_dir("fm-mute");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(3.0, vec![30], vec![]));
    // Accepts and holds every connection, never answering.
    let mute = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let mute_url = format!("http://{}/x", mute.local_addr().unwrap());
    std::thread::spawn(move || {
        let mut held = Vec::new();
        for s in mute.incoming() {
            held.push(s);
        }
    });
    let (url, got) = webhook_server();
    let hooks = format!(
        "[[alerts.hooks]]\nname = \"mute\"\nevents = [\"fault\"]\nwebhook = \"{mute_url}\"\ntimeout_s = 1.0\nretries = 1\nmax_per_minute = 1000\n[[alerts.hooks]]\nname = \"ok\"\nevents = [\"fault\"]\nwebhook = \"{url}\"\ntimeout_s = 2.0\nretries = 1\nmax_per_minute = 1000\n"
    );
    let d = replay_through(&dir, &rec, 0.0, &hooks);
    wait_for("the mute hook's failure", 20.0, || {
        metric(&metrics(&d), "spanwatch_hook_failures_total{hook=\"mute\"}").unwrap_or(0.0) >= 1.0
    });
    let mt = metrics(&d);
    assert!(
        m(&mt, "spanwatch_hook_deliveries_total{hook=\"ok\"}") >= 1.0,
        "{mt}"
    );
    assert!(!alerts_of(&got, "fault").is_empty());
    let log = sigterm(d);
    assert!(log.contains("webhook: timed out after 1 s"), "{log}");
}

// ------------------------------------------------------------------- HTTP

#[test]
fn slow_http_client() {
    let dir = fresh_dir("fm-slow");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(2.0, vec![], vec![]));
    let d = replay_through(&dir, &rec, 0.0, "");
    let addr = d.addr;
    let t0 = Instant::now();
    let slow = std::thread::spawn(move || {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let req = b"GET /health HTTP/1.1\r\nHost: x\r\n\r\n";
        for b in req.iter() {
            if s.write_all(&[*b]).is_err() {
                return (t0.elapsed(), true);
            }
            // A closed connection shows as EOF (or a reset) on read.
            let mut buf = [0u8; 64];
            match s.read(&mut buf) {
                Ok(0) => return (t0.elapsed(), true),
                Ok(_) => return (t0.elapsed(), false),
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {
                    return (t0.elapsed(), true)
                }
                Err(_) => {}
            }
            std::thread::sleep(Duration::from_millis(900));
        }
        (t0.elapsed(), false)
    });
    // Meanwhile everyone else is served at once.
    for _ in 0..5 {
        std::thread::sleep(Duration::from_secs(1));
        let t = Instant::now();
        assert_eq!(get(addr, "/health").0, 200);
        assert!(t.elapsed() < Duration::from_millis(500));
    }
    let (when, cut) = slow.join().unwrap();
    assert!(cut, "the slow client was answered or never cut");
    assert!(
        when >= Duration::from_secs(9) && when < Duration::from_secs(14),
        "cut after {when:?}"
    );
    sigterm(d);
}

fn open_fds(pid: u32) -> usize {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|d| d.count())
        .unwrap_or(0)
}

#[test]
fn many_idle_clients() {
    let dir = fresh_dir("fm-many");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(2.0, vec![], vec![]));
    let d = replay_through(&dir, &rec, 0.0, "");
    let before = open_fds(d.child.id());
    let idle: Vec<TcpStream> = (0..500)
        .map(|_| TcpStream::connect(d.addr).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    let during = open_fds(d.child.id());
    // A probe is answered at once: 503, or closed if even the turning-away
    // slots are taken; never left waiting.
    let t = Instant::now();
    let mut s = TcpStream::connect(d.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let _ = s.write_all(b"GET /health HTTP/1.1\r\nHost: x\r\n\r\n");
    let mut reply = String::new();
    let _ = s.read_to_string(&mut reply);
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "answered after {:?}",
        t.elapsed()
    );
    assert!(
        reply.is_empty() || reply.starts_with("HTTP/1.1 503"),
        "{reply}"
    );
    // The daemon holds at most max_connections (64) served and as many
    // being turned away.
    assert!(
        during <= before + 2 * 64 + 8,
        "{before} -> {during} descriptors"
    );
    let rejected = m(
        &metrics_when_free(&d, idle),
        "spanwatch_http_rejected_total",
    );
    assert!(rejected >= 400.0, "{rejected} rejected");
    assert_eq!(get(d.addr, "/health").0, 200);
    sigterm(d);
}

/// Closes the idle connections, then waits for a slot and scrapes.
fn metrics_when_free(d: &Daemon, idle: Vec<TcpStream>) -> String {
    drop(idle);
    let mut out = String::new();
    wait_for("a free slot", 10.0, || {
        let (code, body) = get(d.addr, "/metrics");
        out = body;
        code == 200
    });
    out
}

// --------------------------------------------------------------- storage

/// `unshare`, with a user namespace unless we are root.
fn namespaces() -> Option<Vec<&'static str>> {
    let root = unsafe { libc::geteuid() } == 0;
    let args: Vec<&str> = if root {
        vec!["--mount", "--propagation", "private"]
    } else {
        vec![
            "--user",
            "--map-root-user",
            "--mount",
            "--propagation",
            "private",
        ]
    };
    let ok = Command::new("unshare")
        .args(&args)
        .args(["sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt && true"])
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        return Some(args);
    }
    assert!(
        std::env::var("SPANWATCH_REQUIRE_NAMESPACES").as_deref() != Ok("1"),
        "SPANWATCH_REQUIRE_NAMESPACES=1 but unshare cannot make a mount namespace"
    );
    eprintln!("fault matrix: no mount namespaces here; storage rows not run (CI runs them)");
    None
}

/// The daemon in its own mount namespace with `rec` (its recording
/// directory) on a tmpfs of `size`, holding a `filler` of `fill` bytes.
/// When the daemon exits, the shell copies the recordings to `out`.
struct Boxed {
    sh: Child,
    pid: i32,
    user_ns: bool,
    d: Daemon,
}

fn start_boxed(dir: &Path, cfg: &Path, ns: &[&str], opts: &str, fill: u64) -> Boxed {
    let rec = dir.join("rec");
    let out = dir.join("out");
    std::fs::create_dir_all(&rec).unwrap();
    std::fs::create_dir_all(&out).unwrap();
    let addr_file = dir.join("addr");
    let _ = std::fs::remove_file(&addr_file);
    let log_path = dir.join("daemon.log");
    let script = format!(
        "mount -t tmpfs -o {opts} tmpfs {rec} && {{ [ {fill} = 0 ] || head -c {fill} /dev/zero > {rec}/filler; }} && \
         {bin} run --config {cfg} 2> {log} & echo $! > {dir}/pid; wait $!; st=$?; cp -a {rec}/. {out}/; exit $st",
        rec = rec.display(),
        bin = env!("CARGO_BIN_EXE_spanwatch"),
        cfg = cfg.display(),
        log = log_path.display(),
        dir = dir.display(),
        out = out.display(),
    );
    let sh = Command::new("unshare")
        .args(ns)
        .args(["sh", "-c", &script])
        .spawn()
        .unwrap();
    let t = Instant::now();
    let addr = loop {
        if let Ok(a) = std::fs::read_to_string(&addr_file) {
            if let Ok(a) = a.trim().parse() {
                break a;
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "boxed daemon not listening"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let pid: i32 = std::fs::read_to_string(dir.join("pid"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    // A handle for the harness's log and Drop; the child is the shell.
    let d = Daemon {
        child: Command::new("true").spawn().unwrap(),
        addr,
        log_path,
    };
    Boxed {
        sh,
        pid,
        user_ns: ns.contains(&"--user"),
        d,
    }
}

impl Drop for Boxed {
    fn drop(&mut self) {
        if let Ok(None) = self.sh.try_wait() {
            // SAFETY: kill(2) on the daemon we started, then its shell.
            unsafe { libc::kill(self.pid, libc::SIGKILL) };
            let _ = self.sh.kill();
            let _ = self.sh.wait();
        }
    }
}

impl Boxed {
    /// Runs `cmd` inside the daemon's mount namespace.
    fn inside(&self, cmd: &str) {
        let pid = self.pid.to_string();
        let mut args = vec!["-t", pid.as_str(), "-m"];
        if self.user_ns {
            args.extend(["-U", "--preserve-credentials"]);
        }
        let st = Command::new("nsenter")
            .args(&args)
            .args(["sh", "-c", cmd])
            .status()
            .unwrap();
        assert!(st.success(), "nsenter {cmd}");
    }

    fn stop(mut self) -> (String, std::process::ExitStatus) {
        // SAFETY: kill(2) on the daemon we started.
        unsafe { libc::kill(self.pid, libc::SIGTERM) };
        let t = Instant::now();
        let st = loop {
            if let Some(s) = self.sh.try_wait().unwrap() {
                break s;
            }
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "boxed daemon did not stop"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        (self.d.log(), st)
    }
}

/// What every storage row checks once the daemon stopped: each file reads
/// without a hole and the blocks in them are exactly those the daemon
/// counted as recorded; recorded + not recorded = processed.
fn check_books(dir: &Path, log: &str) -> (u64, u64) {
    let (seqs, damage) = recorded(&dir.join("out"));
    // At most the file that failed ends without its summary.
    assert!(
        damage.iter().filter(|d| d.is_some()).count() <= 2,
        "{damage:?}"
    );
    let line = log
        .lines()
        .find(|l| l.contains(" blocks processed"))
        .unwrap_or_else(|| panic!("{log}"));
    let num = |word: &str| -> u64 {
        let i = line.find(word).unwrap_or_else(|| panic!("{line}"));
        line[..i]
            .split_whitespace()
            .last()
            .unwrap()
            .trim_start_matches(',')
            .parse()
            .unwrap()
    };
    let (processed, recorded_n, lost) = (
        num(" blocks processed"),
        num(" recorded"),
        num(" not recorded"),
    );
    assert_eq!(seqs.len() as u64, recorded_n, "{line}");
    assert_eq!(recorded_n + lost, processed, "{line}");
    (recorded_n, lost)
}

#[test]
fn disk_fills_and_space_returns() {
    let Some(ns) = namespaces() else { return };
    let dir = fresh_dir("fm-full");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(24.0, vec![], vec![]));
    let cfg = config(&dir, &rec, 3.0, "");
    // 12 MB of tmpfs, 11 MB of it taken: about 1 s of data fit. Once the
    // filler goes, the 12 MB hold all 8.8 MB of the recording, so the disk
    // fills once however long the test takes to notice (with 6 MB, a slow
    // machine saw the resumed file fill it a second and third time: the
    // daemon was right, the expectation of one fault was not).
    let b = start_boxed(&dir, &cfg, &ns, "size=12m", 11_000_000);
    wait_for("the disk to fill", 30.0, || {
        !status(b.d.addr)["recorder_down"].is_null()
    });
    let (code, body) = get(b.d.addr, "/health");
    assert_eq!(code, 503);
    assert!(
        body.contains("recording down: ") && body.contains("No space left"),
        "{body}"
    );
    assert_eq!(m(&metrics(&b.d), "spanwatch_recording_up"), 0.0);
    // Monitoring goes on while recording is down.
    let n0 = status(b.d.addr)["blocks"].as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    assert!(status(b.d.addr)["blocks"].as_u64().unwrap() > n0);
    b.inside(&format!("rm {}/filler", dir.join("rec").display()));
    wait_for("recording to resume", 70.0, || {
        status(b.d.addr)["recorder_down"].is_null()
    });
    assert_eq!(get(b.d.addr, "/health").0, 200);
    let faults = status(b.d.addr)["faults_by_kind"]["recording"].clone();
    assert_eq!(faults, 1, "one recording fault");
    wait_for("the replay to end", 30.0, || {
        status(b.d.addr)["source_done"] == true
    });
    let (log, st) = b.stop();
    assert!(st.success(), "{st}: {log}");
    assert!(
        log.contains("recording stopped: ") && log.contains("No space left on device"),
        "{log}"
    );
    assert!(log.contains("recording resumed in "), "{log}");
    let (rec_n, lost) = check_books(&dir, &log);
    assert!(lost > 0 && rec_n > lost, "recorded {rec_n}, lost {lost}");
}

#[test]
fn directory_turns_read_only() {
    let Some(ns) = namespaces() else { return };
    let dir = fresh_dir("fm-ro");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(24.0, vec![], vec![]));
    let cfg = config(&dir, &rec, 3.0, "");
    // Read-only from the start (a file system remounted read-only after
    // errors; Linux refuses to remount one read-only while files are open
    // for writing, so the test cannot turn it mid-file).
    let b = start_boxed(&dir, &cfg, &ns, "size=64m,ro", 0);
    wait_for("the recorder to notice", 20.0, || {
        !status(b.d.addr)["recorder_down"].is_null()
    });
    let down = status(b.d.addr)["recorder_down"]["error"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(down.contains("Read-only file system"), "{down}");
    let (code, body) = get(b.d.addr, "/health");
    assert_eq!(code, 503, "{body}");
    // Monitoring goes on.
    let n0 = status(b.d.addr)["blocks"].as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    assert!(status(b.d.addr)["blocks"].as_u64().unwrap() > n0);
    let r = dir.join("rec").display().to_string();
    b.inside(&format!("mount -o remount,rw {r}"));
    wait_for("recording to resume", 70.0, || {
        status(b.d.addr)["recorder_down"].is_null()
    });
    wait_for("the replay to end", 30.0, || {
        status(b.d.addr)["source_done"] == true
    });
    let (log, st) = b.stop();
    assert!(st.success(), "{st}: {log}");
    let (rec_n, lost) = check_books(&dir, &log);
    assert!(lost > 0 && rec_n > lost, "recorded {rec_n}, lost {lost}");
}

// ---------------------------------------------------------------- signals

#[test]
fn sighup_reloads() {
    let dir = fresh_dir("fm-hup");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(2.0, vec![], vec![]));
    let cfg = config(&dir, &rec, 0.0, "");
    let d = start(&cfg);
    wait_for("the replay to end", 30.0, || {
        status(d.addr)["source_done"] == true
    });
    let good = std::fs::read_to_string(&cfg).unwrap();
    // Live: new class limits and a hook. Not live: the band-pass.
    let edited = good
        .replace(
            "class_limits_mps2 = [0.5, 1.0, 2.5]",
            "class_limits_mps2 = [0.4, 0.9, 2.0]",
        )
        .replace("bandpass_high_hz = 10.0", "bandpass_high_hz = 12.0")
        + "[[alerts.hooks]]\nname = \"new\"\ncommand = [\"true\"]\n";
    std::fs::write(&cfg, &edited).unwrap();
    signal(&d.child, libc::SIGHUP);
    wait_for("the reload", 10.0, || {
        status(d.addr)["config"]["generation"] == 1
    });
    let st = status(d.addr);
    assert_eq!(
        st["comfort_limits"]["class_limits_mps2"],
        serde_json::json!([0.4, 0.9, 2.0])
    );
    assert_eq!(
        st["config"]["pending_restart"],
        serde_json::json!(["processing"])
    );
    assert!(st["hooks"]["new"].is_object(), "{}", st["hooks"]);
    // A file that does not load changes nothing, and the daemon goes on.
    std::fs::write(&cfg, "[bridge\n").unwrap();
    signal(&d.child, libc::SIGHUP);
    wait_for("the refused reload", 10.0, || {
        metric(&metrics(&d), "spanwatch_config_reload_errors_total") == Some(1.0)
    });
    let st = status(d.addr);
    assert_eq!(st["config"]["generation"], 1);
    assert!(st["config"]["last_reload_error"]
        .as_str()
        .unwrap()
        .contains("spanwatch.toml:1"));
    assert_eq!(
        st["comfort_limits"]["class_limits_mps2"],
        serde_json::json!([0.4, 0.9, 2.0])
    );
    assert_eq!(get(d.addr, "/health").0, 200);
    let log = sigterm(d);
    assert!(
        log.contains("reloaded ") && log.contains("kept until a restart: [processing]"),
        "{log}"
    );
    assert!(
        log.contains("reload refused, the running configuration stays"),
        "{log}"
    );
}

#[test]
fn sigterm_twice() {
    let dir = fresh_dir("fm-term2");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(20.0, vec![], vec![]));
    let mut d = start(&config(&dir, &rec, 2.0, ""));
    wait_for("data", 10.0, || {
        status(d.addr)["blocks"].as_u64().unwrap() > 40
    });
    signal(&d.child, libc::SIGTERM);
    std::thread::sleep(Duration::from_millis(30));
    signal(&d.child, libc::SIGTERM);
    assert!(wait_exit(&mut d.child, 20.0).success());
    let log = d.log();
    let (seqs, damage) = recorded(&dir.join("rec"));
    assert!(damage.iter().all(Option::is_none), "{damage:?}");
    assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>());
    let line = log
        .lines()
        .find(|l| l.contains(" blocks processed"))
        .unwrap();
    assert!(
        line.contains(&format!("{} blocks processed", seqs.len())),
        "{line}"
    );
}

#[test]
fn history_database_unusable() {
    let dir = fresh_dir("fm-history");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(4.0, vec![], vec![]));
    let db = dir.join("history.sqlite");
    let garbage = b"not a database, an operator's notes\n".repeat(200);
    std::fs::write(&db, &garbage).unwrap();
    let (url, alerts) = webhook_server();
    let hooks = format!(
        "{}\n[history]\nenabled = true\ndb = \"{}\"\n",
        hook(&url, "\"fault\""),
        db.display()
    );
    let d = replay_through(&dir, &rec, 0.0, &hooks);
    let st = status(d.addr);
    assert_eq!(st["blocks"], blocks_of(4.0), "monitoring went on");
    assert!(st["history_down"].is_string(), "{}", st["history_down"]);
    let (code, body) = get(d.addr, "/health");
    assert_eq!(code, 503, "{body}");
    assert!(body.contains("history down"), "{body}");
    assert_eq!(m(&metrics(&d), "spanwatch_history_up"), 0.0);
    assert_eq!(st["faults_by_kind"]["history"], 1);
    wait_for("the history fault alert", 10.0, || {
        alerts_of(&alerts, "fault")
            .iter()
            .any(|a| a["subkind"] == "history" && a["detail"]["db"] == db.display().to_string())
    });
    let log = sigterm(d);
    assert!(
        log.contains("history: ") && log.contains("monitoring goes on without a history"),
        "{log}"
    );
    assert_eq!(
        std::fs::read(&db).unwrap(),
        garbage,
        "the file is untouched"
    );
    let (seqs, _) = recorded(&dir.join("rec"));
    assert_eq!(seqs, (0..blocks_of(4.0)).collect::<Vec<_>>());
}

#[test]
fn closed_stderr() {
    let dir = fresh_dir("fm-epipe");
    let rec = dir.join("in.mcap");
    write(&rec, &recipe(4.0, vec![20, 40, 60], vec![]));
    let cfg = config(&dir, &rec, 0.0, "");
    let mut child = Command::new(env!("CARGO_BIN_EXE_spanwatch"))
        .args(["run", "--config"])
        .arg(&cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // `| head -1`: read one line and close the pipe.
    let mut err = child.stderr.take().unwrap();
    let mut first = [0u8; 1];
    err.read_exact(&mut first).unwrap();
    drop(err);
    let addr_file = dir.join("addr");
    wait_for("the address", 30.0, || addr_file.exists());
    let addr = std::fs::read_to_string(&addr_file)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    wait_for("the replay to end", 30.0, || {
        status(addr)["source_done"] == true
    });
    // The gaps were logged into a closed pipe.
    assert_eq!(status(addr)["faults_by_kind"]["gap"], 3);
    assert_eq!(get(addr, "/health").0, 200);
    signal(&child, libc::SIGTERM);
    assert!(wait_exit(&mut child, 20.0).success());
}
