//! The replay path end to end (issue 2's benchmark): decode + fault check +
//! band-pass + running RMS/peak/MTVV + comfort + decimation over a recording,
//! through `cli::replay::process_recording`, exactly what `spanwatch replay`
//! runs. Compared in the same run with a plain sequential read of the file.
//! Peak RSS (VmHWM, reset before each phase) for a 2- and a 10-minute file shows
//! memory flat in the recording's length. Each file is replayed as written
//! (uncompressed chunks, spanwatch's writer) and as a zstd copy of the same
//! chunks at libzstd level 3 (what the Python and ROS 2 writers make), each
//! set against a plain read of its own bytes.
//!
//! The real-time figures are for one core: run it as
//! `taskset -c 0 target/release/deps/replay-<hash>` (the output says how many
//! cores the process may use; with two, decoding runs on the second).
//!
//! `SPANWATCH_BENCH_MINUTES=a,b` overrides the two lengths.

#[path = "../tests/common/mcap_chunks.rs"]
mod mcap_chunks;

use spanwatch::block::AccelBlock;
use spanwatch::campaign::{reference_layout, CampaignInfo};
use spanwatch::cli::replay::process_recording;
use spanwatch::config::Config;
use spanwatch::pipeline::PipelineOptions;
use spanwatch::record::{Writer, WriterOptions};
use std::io::Read;
use std::sync::Arc;
use std::time::Instant;

const RATE: f64 = 5120.0;
const N_CH: usize = 18;
const BLOCK: usize = 256;

fn status_kb(field: &str) -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with(field))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

fn cpu_s() -> f64 {
    spanwatch::cli::oma::cpu_time_s()
}

/// Synthetic data: a 7.6 Hz mode plus a 2.1 Hz component per channel.
fn write_file(path: &std::path::Path, minutes: u64) {
    let layout = reference_layout(9.7);
    let channels: Arc<[String]> = layout
        .iter()
        .map(|s| s.id.clone())
        .collect::<Vec<_>>()
        .into();
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "bench".into(),
        description: "synthetic: replay benchmark".into(),
        synthetic: true,
        ..Default::default()
    };
    let mut w = Writer::create(path, &info, &layout, &WriterOptions::default()).unwrap();
    let n_blocks = minutes * 60 * RATE as u64 / BLOCK as u64;
    let mut data = vec![0f32; BLOCK * N_CH];
    for seq in 0..n_blocks {
        for (i, v) in data.iter_mut().enumerate() {
            let k = (seq as usize * BLOCK + i / N_CH) as f64 / RATE;
            let c = (i % N_CH) as f64 + 1.0;
            *v = (0.01 * c * (2.0 * std::f64::consts::PI * 7.6 * k).sin()
                + 0.003 * (2.0 * std::f64::consts::PI * 2.1 * k).sin()) as f32;
        }
        w.write_block(&AccelBlock {
            first_sample_ns: 1_767_225_600_000_000_000
                + (seq as f64 * BLOCK as f64 * 1e9 / RATE) as u64,
            seq,
            sample_rate_hz: RATE,
            channels: Arc::clone(&channels),
            data: data.clone(),
        })
        .unwrap();
    }
    w.finish().unwrap();
}

fn plain_read(path: &std::path::Path) -> f64 {
    let t = Instant::now();
    let mut f = std::io::BufReader::with_capacity(1 << 18, std::fs::File::open(path).unwrap());
    let mut buf = vec![0u8; 1 << 18];
    let mut sum = 0u64;
    loop {
        let n = f.read(&mut buf).unwrap();
        if n == 0 {
            break;
        }
        sum = sum.wrapping_add(buf[..n].iter().map(|&b| b as u64).sum::<u64>());
    }
    std::hint::black_box(sum);
    t.elapsed().as_secs_f64()
}

fn main() {
    let minutes: Vec<u64> = std::env::var("SPANWATCH_BENCH_MINUTES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![2, 10]);
    let cfg = Config::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml"),
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("spanwatch-bench-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("replay path: decode + faults + health + band-pass 1-10 Hz order 4 + running RMS/peak/MTVV + comfort + decimate x64; {cores} core(s) available (decoding on its own thread with 2 or more)");
    for &m in &minutes {
        let path = dir.join(format!("{m}min.mcap"));
        write_file(&path, m);
        let zpath = dir.join(format!("{m}min-zstd.mcap"));
        let plain = std::fs::read(&path).unwrap();
        let zbytes = mcap_chunks::recompress_with(&plain, "zstd", 1, |p| {
            let mut out = vec![0u8; zstd_safe::compress_bound(p.len())];
            let n = zstd_safe::compress(&mut out[..], p, 3).expect("zstd level 3");
            out.truncate(n);
            out
        });
        std::fs::write(&zpath, &zbytes).unwrap();
        drop((plain, zbytes));
        let real_s = (m * 60) as f64;
        let samples = real_s * RATE * N_CH as f64;
        let mut first: Option<(f64, Vec<f64>)> = None;
        for (label, p) in [("uncompressed", &path), ("zstd level 3", &zpath)] {
            let bytes = std::fs::metadata(p).unwrap().len();
            plain_read(p);
            let read_s = plain_read(p);
            let opts = PipelineOptions {
                capture_trials: false,
                ..PipelineOptions::default()
            };
            reset_peak();
            let hwm0 = status_kb("VmRSS:");
            let (c0, t0) = (cpu_s(), Instant::now());
            let report = process_recording(p, &cfg, opts, false).unwrap();
            let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_s() - c0);
            let hwm = status_kb("VmHWM:");
            assert_eq!(report.channels.len(), N_CH);
            // The same figures from both copies, to the bit.
            let rms: Vec<f64> = report.channels.iter().map(|c| c.rms_mps2).collect();
            let versus = match &first {
                None => {
                    first = Some((wall, rms));
                    String::new()
                }
                Some((w, r)) => {
                    assert_eq!(&rms, r, "zstd copy replays differently");
                    format!("; {:.2}x the uncompressed replay's wall time", wall / w)
                }
            };
            println!(
                "{m:>3} min {label} ({:.0} MB): wall {wall:.3} s, CPU {cpu:.3} s -> {:.1} M channel-samples/s, {:.0}x real time (wall), {:.0}x (CPU); plain read {read_s:.3} s (replay / read = {:.1}){versus}",
                bytes as f64 / 1e6,
                samples / wall / 1e6,
                real_s / wall,
                real_s / cpu,
                wall / read_s
            );
            println!(
                "         peak RSS during replay {:.1} MiB (RSS before {:.1} MiB)",
                hwm as f64 / 1024.0,
                hwm0 as f64 / 1024.0
            );
        }
        std::fs::remove_file(&path).ok();
        std::fs::remove_file(&zpath).ok();
    }
    std::fs::remove_dir_all(&dir).ok();
}
