//! Streaming decode of format v1 recordings: throughput against a plain
//! sequential read of the same bytes, and peak RSS against file length.
//!
//! Writes a 2-minute and a 10-minute file (18 channels, 5120 Hz, 256-sample
//! blocks) to a temp dir, then decodes each. `SPANWATCH_BENCH_MINUTES=a,b`
//! overrides the two lengths.

use std::io::Read;
use std::sync::Arc;
use std::time::Instant;

use spanwatch::block::AccelBlock;
use spanwatch::campaign::{reference_layout, CampaignInfo};
use spanwatch::record::{Item, Reader, Writer, WriterOptions};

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

/// Resets VmHWM to the current RSS (Linux >= 4.0), so each phase's peak is its own.
fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

fn write_file(path: &std::path::Path, minutes: u64) -> u64 {
    let layout = reference_layout(9.7);
    let channels: Arc<[String]> = layout
        .iter()
        .map(|s| s.id.clone())
        .collect::<Vec<_>>()
        .into();
    let info = CampaignInfo {
        format: "1".into(),
        bridge: "bench".into(),
        description: "decode benchmark".into(),
        synthetic: true,
        ..Default::default()
    };
    let mut w = Writer::create(path, &info, &layout, &WriterOptions::default()).unwrap();
    let n_blocks = minutes * 60 * RATE as u64 / BLOCK as u64;
    let mut data = vec![0f32; BLOCK * N_CH];
    for seq in 0..n_blocks {
        for (i, v) in data.iter_mut().enumerate() {
            let k = seq as usize * BLOCK + i / N_CH;
            *v = (0.01
                * ((i % N_CH) as f64 + 1.0)
                * (2.0 * std::f64::consts::PI * 2.1 * k as f64 / RATE).sin())
                as f32;
        }
        let b = AccelBlock {
            first_sample_ns: 1_700_000_000_000_000_000
                + (seq as f64 * BLOCK as f64 * 1e9 / RATE) as u64,
            seq,
            sample_rate_hz: RATE,
            channels: Arc::clone(&channels),
            data: data.clone(),
        };
        w.write_block(&b).unwrap();
    }
    w.finish().unwrap();
    n_blocks
}

struct Run {
    secs: f64,
    blocks: u64,
    samples: u64,
    checksum: f64,
    hwm_before_kb: u64,
    hwm_after_kb: u64,
}

fn decode(path: &std::path::Path) -> Run {
    reset_peak();
    let hwm_before_kb = status_kb("VmHWM:");
    let t = Instant::now();
    let r = Reader::open(path).unwrap();
    let (mut blocks, mut samples, mut checksum) = (0u64, 0u64, 0f64);
    for item in r {
        match item {
            Item::Accel(b) => {
                blocks += 1;
                samples += b.data.len() as u64;
                // Touch the data so the decode cannot be optimised away.
                checksum += b.data[b.data.len() - 1].abs() as f64;
            }
            Item::Damage {
                byte_offset,
                reason,
            } => panic!("damage at {byte_offset}: {reason}"),
            Item::BadMessage { fault, .. } => panic!("bad message: {fault}"),
            _ => {}
        }
    }
    let secs = t.elapsed().as_secs_f64();
    Run {
        secs,
        blocks,
        samples,
        checksum,
        hwm_before_kb,
        hwm_after_kb: status_kb("VmHWM:"),
    }
}

fn plain_read(path: &std::path::Path) -> (f64, u64) {
    let t = Instant::now();
    let mut f = std::io::BufReader::with_capacity(1 << 18, std::fs::File::open(path).unwrap());
    let mut buf = vec![0u8; 1 << 16];
    let (mut n, mut x) = (0u64, 0u64);
    loop {
        let k = f.read(&mut buf).unwrap();
        if k == 0 {
            break;
        }
        n += k as u64;
        x = x.wrapping_add(buf[k - 1] as u64);
    }
    std::hint::black_box(x);
    (t.elapsed().as_secs_f64(), n)
}

fn main() {
    let minutes: Vec<u64> = std::env::var("SPANWATCH_BENCH_MINUTES")
        .ok()
        .map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect())
        .unwrap_or_else(|| vec![2, 10]);
    let dir = std::env::temp_dir().join(format!("spanwatch-decode-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    println!("peak-RSS reset via clear_refs: {}", reset_peak());
    for &m in &minutes {
        let path = dir.join(format!("{m}min.mcap"));
        let t = Instant::now();
        let n_blocks = write_file(&path, m);
        let write_s = t.elapsed().as_secs_f64();
        let bytes = std::fs::metadata(&path).unwrap().len();
        // Warm the page cache once so both timings below read from memory.
        plain_read(&path);
        let (base_s, base_n) = plain_read(&path);
        assert_eq!(base_n, bytes);
        let run = decode(&path);
        assert_eq!(run.blocks, n_blocks);
        let mb = bytes as f64 / 1e6;
        let recorded_s = m as f64 * 60.0;
        println!(
            "{m:>3} min: {mb:.1} MB, {} blocks; write {write_s:.2} s ({:.0}x real time)",
            run.blocks,
            recorded_s / write_s
        );
        println!(
            "         plain read {base_s:.3} s = {:.0} MB/s | decode {:.3} s = {:.0} MB/s, {:.3e} ch-samples/s, {:.0}x real time, {:.2}x plain-read time",
            mb / base_s,
            run.secs,
            mb / run.secs,
            run.samples as f64 / run.secs,
            recorded_s / run.secs,
            run.secs / base_s
        );
        println!(
            "         VmHWM before decode {} kB, after {} kB (+{} kB); checksum {:.3}",
            run.hwm_before_kb,
            run.hwm_after_kb,
            run.hwm_after_kb.saturating_sub(run.hwm_before_kb),
            run.checksum
        );
        std::fs::remove_file(&path).ok();
    }
    std::fs::remove_dir_all(&dir).ok();
}
