//! Streaming decode of format v1 recordings: throughput against a plain
//! sequential read of the same bytes, and peak RSS against file length.
//!
//! Writes a 2-minute and a 10-minute file (18 channels, 5120 Hz, 256-sample
//! blocks) to a temp dir, then decodes each; then the same file with its
//! chunks recompressed as zstd and as lz4 (as other writers make them), each
//! decode against the uncompressed one's in the same run.
//! `SPANWATCH_BENCH_MINUTES=a,b` overrides the two lengths.
//!
//! The test encoders barely compress float32 samples (ruzstd's only level is
//! about zstd's level 1), so those copies show the decoders' overhead, not
//! real zstd work. For that, `SPANWATCH_BENCH_FILES=none.mcap,zstd.mcap,...`
//! decodes recordings of the same data written by another tool (e.g.
//! tests/interop/write_foreign.py, libzstd level 3) and sets each against the
//! first, best of 3.

#[path = "../tests/common/mcap_chunks.rs"]
mod mcap_chunks;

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
    /// First sample to the end of the last block.
    span_ns: u64,
}

fn decode(path: &std::path::Path) -> Run {
    reset_peak();
    let hwm_before_kb = status_kb("VmHWM:");
    let t = Instant::now();
    let r = Reader::open(path).unwrap();
    let (mut blocks, mut samples, mut checksum) = (0u64, 0u64, 0f64);
    let (mut first_ns, mut end_ns) = (None, 0u64);
    for item in r {
        match item {
            Item::Accel(b) => {
                first_ns.get_or_insert(b.first_sample_ns);
                end_ns = end_ns.max(b.end_ns());
                blocks += 1;
                samples += b.data.len() as u64;
                // Touch the data so the decode cannot be optimised away.
                let last = b.data[b.data.len() - 1];
                if last.is_finite() {
                    checksum += last.abs() as f64;
                }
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
        span_ns: end_ns.saturating_sub(first_ns.unwrap_or(end_ns)),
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
        compressed_copies(&dir, &path, &run, recorded_s);
        std::fs::remove_file(&path).ok();
    }
    if let Ok(files) = std::env::var("SPANWATCH_BENCH_FILES") {
        // (decode time, blocks, samples) of the first file.
        let mut base: Option<(f64, u64, u64)> = None;
        for file in files.split(',') {
            let path = std::path::Path::new(file);
            plain_read(path);
            let run = (0..3)
                .map(|_| decode(path))
                .min_by(|a, b| a.secs.total_cmp(&b.secs))
                .unwrap();
            let (base_s, blocks, samples) =
                *base.get_or_insert((run.secs, run.blocks, run.samples));
            assert_eq!((run.blocks, run.samples), (blocks, samples), "{file}");
            println!(
                "{file}: {:.1} MB, {} blocks | decode {:.3} s = {:.3e} ch-samples/s, {:.0}x real time, {:.2}x the first file's decode time",
                std::fs::metadata(path).unwrap().len() as f64 / 1e6,
                run.blocks,
                run.secs,
                run.samples as f64 / run.secs,
                run.span_ns as f64 * 1e-9 / run.secs,
                run.secs / base_s,
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `path` with its chunks recompressed as zstd and as lz4 (ruzstd's and
/// lz4_flex's encoders: about zstd level 1 and lz4's default), each decoded
/// and set against `run`, the uncompressed file's decode.
fn compressed_copies(dir: &std::path::Path, path: &std::path::Path, run: &Run, recorded_s: f64) {
    let bytes = std::fs::metadata(path).unwrap().len();
    let plain = std::fs::read(path).unwrap();
    let copies: Vec<_> = [
        mcap_chunks::Compression::Zstd,
        mcap_chunks::Compression::Lz4,
    ]
    .into_iter()
    .map(|c| {
        let cpath = dir.join(format!("copy-{}.mcap", c.name()));
        let t = Instant::now();
        std::fs::write(&cpath, mcap_chunks::recompress(&plain, c, 1)).unwrap();
        (c, cpath, t.elapsed().as_secs_f64())
    })
    .collect();
    drop(plain);
    for (c, cpath, compress_s) in copies {
        let cbytes = std::fs::metadata(&cpath).unwrap().len();
        plain_read(&cpath);
        let crun = decode(&cpath);
        assert_eq!(
            (crun.blocks, crun.samples, crun.checksum),
            (run.blocks, run.samples, run.checksum)
        );
        println!(
            "         {:<4}: {:.1} MB ({:.0} % of uncompressed; compressed by the test encoder in {compress_s:.1} s) | decode {:.3} s = {:.3e} ch-samples/s, {:.0}x real time, {:.2}x the uncompressed decode time; VmHWM +{} kB",
            c.name(),
            cbytes as f64 / 1e6,
            100.0 * cbytes as f64 / bytes as f64,
            crun.secs,
            crun.samples as f64 / crun.secs,
            recorded_s / crun.secs,
            crun.secs / run.secs,
            crun.hwm_after_kb.saturating_sub(crun.hwm_before_kb),
        );
        std::fs::remove_file(&cpath).ok();
    }
}
