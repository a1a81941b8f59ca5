//! Stable replay of the fuzzers' findings and of a curated corpus.
//!
//! `tests/fuzz-regressions/<target>/` holds every input that crashed, hung or
//! blew the memory of a fuzz target (minimized with `cargo fuzz tmin`);
//! `tests/fuzz-corpus/<target>/` a few dozen small inputs picked from the
//! fuzzers' corpora for coverage. Each goes through the target's own entry
//! point in `spanwatch::fuzzing` (the fuzz targets in `fuzz/` are one-line
//! calls of the same functions), so a fixed bug stays fixed without nightly.
//!
//! The ignored test `write_seed_corpora` writes the fuzzers' seed corpora
//! (`fuzz/seeds/<target>/`, not committed) from the library's own writers.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use spanwatch::fuzzing;

type Entry = fn(&[u8]);

const TARGETS: [(&str, Entry); 5] = [
    ("mcap_reader", fuzzing::mcap_reader),
    ("candump", fuzzing::candump),
    ("can_frame", fuzzing::can_frame),
    ("config", fuzzing::config),
    ("http_request", fuzzing::http_request),
];

/// libFuzzer's `-timeout=10` of the fuzzing runs; the test build is slower
/// than the fuzzers' optimized one, so this is generous for what took
/// microseconds there, and still catches a hang.
const MAX_PER_INPUT: Duration = Duration::from_secs(10);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.file_name().is_none_or(|n| n != "README.md"))
        .collect();
    v.sort();
    v
}

/// Runs every file of `<base>/<target>/` through its entry point; returns
/// how many ran. A panic fails the test naming the file.
fn replay(base: &str) -> Vec<(&'static str, usize)> {
    let mut counts = Vec::new();
    for (target, entry) in TARGETS {
        let dir = root().join(base).join(target);
        let inputs = files(&dir);
        for p in &inputs {
            let data = std::fs::read(p).unwrap();
            let t = Instant::now();
            let r = std::panic::catch_unwind(|| entry(&data));
            assert!(r.is_ok(), "{} panics {target}", p.display());
            let took = t.elapsed();
            assert!(took < MAX_PER_INPUT, "{}: {took:?}", p.display());
        }
        counts.push((target, inputs.len()));
    }
    counts
}

/// Peak resident memory of this process (Linux), to bound the inputs that
/// once made a parser allocate without limit.
fn peak_rss_mb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024)
}

#[test]
fn fuzz_findings_replay_without_panic_hang_or_blow_up() {
    let counts = replay("tests/fuzz-regressions");
    let total: usize = counts.iter().map(|c| c.1).sum();
    assert!(total > 0, "no regression inputs found: {counts:?}");
    if let Some(mb) = peak_rss_mb() {
        // libFuzzer's -rss_limit_mb=2048 of the fuzzing runs.
        assert!(mb < 2048, "peak RSS {mb} MB");
    }
}

#[test]
fn curated_corpus_replays_for_every_target() {
    let counts = replay("tests/fuzz-corpus");
    for (target, n) in counts {
        assert!(n >= 5, "{target}: only {n} corpus files");
    }
}

/// The bundled configuration, the input the config target's seeds start
/// from, parses (a target that only ever saw errors would test little).
#[test]
fn config_entry_point_accepts_the_bundled_configuration() {
    let cfg = std::fs::read(root().join("config/frp-footbridge.toml")).unwrap();
    let text = std::str::from_utf8(&cfg).unwrap();
    spanwatch::config::Config::parse(text, Path::new("fuzz.toml")).unwrap();
    fuzzing::config(&cfg);
}

/// `candump/future-timestamp.log`: three frames of node 1 (enough for the
/// fuzz target's fast-locking layout to set the block grid) and one line
/// stamped `(4000000000.000000)`. It once made `Assembler::advance` walk
/// every 50 ms block up to year 2096 (100 % CPU, memory growing); the fuzz
/// target held it off with a bound on the span of stamps. The assembler now
/// bounds its work whatever the times, the bound is gone, and the whole
/// target runs on this input in well under a second.
#[test]
fn far_future_candump_line_is_cheap_for_the_assembler() {
    let log =
        std::fs::read_to_string(root().join("tests/fuzz-regressions/candump/future-timestamp.log"))
            .unwrap();
    let times: Vec<u64> = log
        .lines()
        .map(|l| {
            spanwatch::ingest::can::candump::parse_line(l)
                .unwrap()
                .time_ns
        })
        .collect();
    let span = times.iter().max().unwrap() - times.iter().min().unwrap();
    assert!(span > 50 * 365 * 86_400 * 1_000_000_000, "{span}");
    let t = Instant::now();
    fuzzing::candump(log.as_bytes());
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
}

// ---- seed corpora ---------------------------------------------------------

use spanwatch::block::AccelBlock;
use spanwatch::campaign::{reference_layout, CampaignInfo, Trial};
use spanwatch::ingest::can::assemble::blocks_to_frames;
use spanwatch::ingest::can::candump::{format_line, LogLine};
use spanwatch::ingest::can::frame::{AnnounceFrame, SampleFormat, SyncFrame};
use spanwatch::ingest::can::{CanFrame, CanLayout};
use spanwatch::record::cdr;
use spanwatch::record::{Writer, WriterOptions};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::sync::Arc;

fn small_blocks(n: u64, n_ch: usize, n_samples: usize) -> Vec<AccelBlock> {
    let channels: Arc<[String]> = (1..=n_ch).map(|i| format!("A{i:02}")).collect();
    (0..n)
        .map(|b| AccelBlock {
            first_sample_ns: 1_767_225_600_000_000_000 + b * n_samples as u64 * 195_312,
            seq: b,
            sample_rate_hz: 5120.0,
            channels: channels.clone(),
            data: (0..n_ch * n_samples)
                .map(|i| ((b as usize * 31 + i) % 97) as f32 * 1e-3 - 0.05)
                .collect(),
        })
        .collect()
}

fn mcap_file(bl: &[AccelBlock], chunk_size: u64) -> Vec<u8> {
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "seed span".into(),
        description: "fuzz seed".into(),
        synthetic: true,
        extra: BTreeMap::new(),
    };
    let mut w = Writer::new(
        Cursor::new(Vec::new()),
        &info,
        &reference_layout(9.7),
        &WriterOptions { chunk_size },
    )
    .unwrap();
    for (i, b) in bl.iter().enumerate() {
        w.write_block(b).unwrap();
        if i % 4 == 1 {
            let t0 = b.first_sample_ns;
            w.write_trial(&Trial {
                trial: format!("S1-T{i}"),
                subject: "S1".into(),
                mass_kg: 71.8,
                step_hz: 1.9,
                speed_mps: 1.3,
                direction: "+x".into(),
                lane_y_m: 0.0,
                enter_ns: t0,
                exit_ns: t0 + 7_000_000_000,
            })
            .unwrap();
            w.write_json("/spanwatch/rms", "spanwatch.Rms", t0, &[i])
                .unwrap();
        }
    }
    w.finish().unwrap().into_inner()
}

/// The same file with every chunk CRC and the summary CRC set to 0 ("not
/// computed" in MCAP): mutations inside chunks then reach the record parser
/// and the CDR decoder instead of stopping at the CRC check.
fn without_crcs(mut f: Vec<u8>) -> Vec<u8> {
    let mut at = 8;
    while at + 9 <= f.len() {
        let op = f[at];
        let len = u64::from_le_bytes(f[at + 1..at + 9].try_into().unwrap()) as usize;
        let body = at + 9;
        if body + len > f.len() {
            break;
        }
        match op {
            0x06 => f[body + 24..body + 28].fill(0),
            0x02 => f[body + 16..body + 20].fill(0),
            _ => {}
        }
        at = body + len;
    }
    f
}

fn frame_input(f: &CanFrame) -> Vec<u8> {
    let flags = u8::from(f.extended)
        | (u8::from(f.fd) << 1)
        | (u8::from(f.brs) << 2)
        | (u8::from(f.esi) << 3);
    let mut v = vec![flags];
    v.extend_from_slice(&f.id.to_le_bytes());
    v.extend_from_slice(f.data());
    v
}

#[test]
#[ignore = "writes fuzz/seeds/; run by hand before fuzzing (README \"Fuzzing\")"]
fn write_seed_corpora() {
    let seeds = root().join("fuzz/seeds");
    let put = |target: &str, name: &str, bytes: &[u8]| {
        let d = seeds.join(target);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(name), bytes).unwrap();
    };

    // mcap_reader: small files of many chunks, the same without CRCs, cut
    // ones (metadata from the head of the file), a real synthetic campaign
    // slice, and bare CDR payloads.
    let bl = small_blocks(12, 3, 8);
    let f = mcap_file(&bl, 600);
    put("mcap_reader", "small-chunks.mcap", &f);
    put(
        "mcap_reader",
        "small-chunks-nocrc.mcap",
        &without_crcs(f.clone()),
    );
    put("mcap_reader", "cut-two-thirds.mcap", &f[..f.len() * 2 / 3]);
    put(
        "mcap_reader",
        "one-chunk.mcap",
        &without_crcs(mcap_file(&bl[..3], 1 << 20)),
    );
    put("mcap_reader", "empty.mcap", &mcap_file(&[], 1 << 20));
    let recipe = std::fs::read_to_string(root().join("replay-data/ambient-10min.recipe.toml"))
        .unwrap()
        .replace("duration_s = 600.0", "duration_s = 0.1");
    let sc: spanwatch::synth::Recipe = toml::from_str(&recipe).unwrap();
    let (_, w) = spanwatch::synth::generate(&sc.scenario, 7, Cursor::new(Vec::new())).unwrap();
    put(
        "mcap_reader",
        "synth-ambient-0.1s.mcap",
        &without_crcs(w.into_inner()),
    );
    let mut buf = Vec::new();
    for (i, b) in small_blocks(3, 2, 4).iter().chain(&bl[..2]).enumerate() {
        cdr::encode(b, &mut buf);
        put("mcap_reader", &format!("accel-{i}.cdr"), &buf);
    }

    // candump: a synthetic campaign's log (long enough for the reference
    // timing to lock: 128 frames a node), its first lines, hand-written lines.
    let tmp = std::env::temp_dir().join(format!("spanwatch-seed-{}.log", std::process::id()));
    let mut sc2 = sc.scenario.clone();
    if let spanwatch::synth::Campaign::Ambient(a) = &mut sc2.campaign {
        a.duration_s = 0.25;
    }
    spanwatch::cli::synth::write_candump(&sc2, 7, &tmp).unwrap();
    let log = std::fs::read_to_string(&tmp).unwrap();
    std::fs::remove_file(&tmp).unwrap();
    put("candump", "synth-ambient-0.25s.log", log.as_bytes());
    let first: Vec<&str> = log.lines().take(60).collect();
    put(
        "candump",
        "synth-first-60.log",
        (first.join("\n") + "\n").as_bytes(),
    );
    put(
        "candump",
        "hand.log",
        b"(1700000000.123456) can0 123#DEADBEEF\n(0.5) vcan1 12345678##1AABBCC00112233\n\
(1.000001) can0 083##3\n(1.0) can0 7FF#\n(1.1) can0 123#R\n(1.1) can0 20000080#0000000000000000\n\
(1.2) can0 000#0011223344556677\n",
    );

    // can_frame: the encoder's data, announce and sync frames.
    let layout = CanLayout::reference(1.0 / (1 << 20) as f64);
    let blocks = small_blocks(1, 18, 16)
        .into_iter()
        .map(|mut b| {
            b.channels = layout.channels();
            b.data
                .iter_mut()
                .for_each(|v| *v = (*v as f64 * 1024.0).round() as f32 / 1024.0);
            b
        })
        .collect::<Vec<_>>();
    for (i, f) in blocks_to_frames(&blocks, &layout)
        .unwrap()
        .iter()
        .take(8)
        .enumerate()
    {
        put(
            "can_frame",
            &format!("data-{i}.bin"),
            &frame_input(&f.frame),
        );
    }
    for (fmt, ch) in [(SampleFormat::I24, 3), (SampleFormat::I16, 16)] {
        let a = AnnounceFrame {
            node: 5,
            format: fmt,
            channels: ch,
            rows: 1,
            sample_rate_hz: 5120,
            scale: 1e-6,
            boot_count: 3,
        };
        put(
            "can_frame",
            &format!("announce-{ch}.bin"),
            &frame_input(&a.encode().unwrap()),
        );
    }
    let s = SyncFrame {
        host_time_ns: 1_767_225_600_000_000_000,
    };
    put("can_frame", "sync.bin", &frame_input(&s.encode()));
    let lines: Vec<String> = blocks_to_frames(&blocks, &layout)
        .unwrap()
        .into_iter()
        .take(12)
        .map(|f| {
            format_line(&LogLine {
                time_ns: f.rx_ns,
                iface: "can0".into(),
                frame: f.frame,
            })
        })
        .collect();
    put(
        "candump",
        "encoded-12.log",
        (lines.join("\n") + "\n").as_bytes(),
    );

    // config: the bundled reference configuration and variants of sources.
    let cfg = std::fs::read_to_string(root().join("config/frp-footbridge.toml")).unwrap();
    put("config", "frp-footbridge.toml", cfg.as_bytes());
    let minimal =
        "[bridge]\nname = \"b\"\nspan_m = 9.7\nwidth_m = 2.0\nlinear_mass_kg_per_m = 80.0\n\
[[bridge.modes]]\nfrequency_hz = 7.66\ndamping_ratio = 0.014\nmodal_mass_kg = 405.0\n\
shape = {kind = \"bending\", half_waves = 1}\n";
    put("config", "minimal.toml", minimal.as_bytes());
    put(
        "config",
        "sources.toml",
        format!(
            "{minimal}[source]\nkind = \"candump\"\npath = \"x.log\"\nspeed = 0\n\
[sensors]\nlayout = \"list\"\ncomfort_channel = \"A1\"\n[[sensors.channels]]\nid = \"A1\"\nx_m = 4.85\ny_m = 0.0\naxis = \"z\"\n\
[[alerts.hooks]]\nname = \"h\"\nevents = [\"comfort\"]\ncommand = [\"true\"]\n"
        )
        .as_bytes(),
    );

    // http_request: what clients send.
    for (i, r) in [
        &b"GET /status HTTP/1.1\r\nHost: 127.0.0.1:9808\r\nUser-Agent: curl/8\r\nAccept: */*\r\n\r\n"[..],
        b"HEAD /health HTTP/1.0\r\n\r\n",
        b"GET /metrics?x=1 HTTP/1.1\r\nConnection: close\r\n\r\n",
        b"POST /status HTTP/1.1\r\nContent-Length: 2\r\n\r\n{}",
        b"GET / HTTP/1.1\r\nHost: a\r\n",
        b"garbage\r\n\r\n",
    ]
    .iter()
    .enumerate()
    {
        put("http_request", &format!("req-{i}.txt"), r);
    }
}
