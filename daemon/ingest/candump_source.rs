//! Replay of a `candump -l` log through the same [`Assembler`] the live
//! SocketCAN source uses, paced by the log's receive timestamps as the
//! assembler's clock reads them (outliers and host clock steps taken out).

use super::can::assemble::{Assembler, Output};
use super::can::candump::{CandumpError, Reader};
use super::can::CanLayout;
use super::mcap_source::ReplayStats;
use super::source::{Pacer, Sink, SourceItem};
use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

/// Hands the assembler's output to the sink; false when the sink refused.
pub fn forward(
    out: &mut Vec<Output>,
    sink: &mut dyn Sink,
    st: &mut ReplayStats,
    now_ns: u64,
) -> bool {
    for o in out.drain(..) {
        let item = match o {
            Output::Block(b) => {
                st.blocks += 1;
                SourceItem::Block(b)
            }
            Output::Fault(f) => {
                st.faults += 1;
                SourceItem::Fault {
                    t_ns: now_ns,
                    kind: "can",
                    description: format!("CAN: {f:?}"),
                }
            }
        };
        if !sink.put(item) {
            st.stopped = true;
            return false;
        }
    }
    true
}

/// Replays the log at `speed` (0: as fast as possible) into `sink` until its
/// end, a stop request or a refusing sink. Pacing follows the assembler's
/// continuous clock ([`Assembler::elapsed_ns`]), not the lines' stamps: one
/// line stamped years ahead is an outlier that moves neither, and a host
/// clock step in the log is not waited for. `stop` is seen at every line
/// (and every 100 ms of a wait). A read error ends the replay: it would
/// repeat at every further read.
pub fn run_candump(
    path: &Path,
    layout: &CanLayout,
    speed: f64,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
) -> std::io::Result<ReplayStats> {
    let f = File::open(path)?;
    let mut asm = Assembler::new(layout);
    let mut pacer = Pacer::new(speed);
    let mut st = ReplayStats::default();
    let mut out = Vec::new();
    // Faults are stamped with the assembler's host time, which an outlier
    // line does not move; before it has one, with the line's own time.
    let mut stamp = 0u64;
    for line in Reader::new(BufReader::with_capacity(1 << 16, f)) {
        if stop.load(Ordering::Relaxed) {
            st.stopped = true;
            return Ok(st);
        }
        match line {
            Ok(l) => {
                asm.push(l.time_ns, &l.frame, &mut out);
                stamp = asm.now_ns().unwrap_or(l.time_ns);
                if let Some(t) = asm.elapsed_ns() {
                    if !pacer.wait(t, stop) {
                        st.stopped = true;
                        return Ok(st);
                    }
                }
            }
            Err(CandumpError::Io(e)) => return Err(e),
            Err(e) => {
                st.faults += 1;
                if !sink.put(SourceItem::Fault {
                    t_ns: stamp,
                    kind: "bad_input",
                    description: e.to_string(),
                }) {
                    st.stopped = true;
                    return Ok(st);
                }
            }
        }
        if !forward(&mut out, sink, &mut st, stamp) {
            return Ok(st);
        }
    }
    // The log's end is not a loss: the samples of the trailing partial
    // block that every node delivered go out as a shorter block.
    asm.finish(&mut out);
    forward(&mut out, sink, &mut st, stamp);
    Ok(st)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::AccelBlock;
    use crate::ingest::can::assemble::blocks_to_frames;
    use crate::ingest::can::candump::{write_log, LogLine};

    #[test]
    fn a_log_of_encoded_blocks_replays_to_the_same_samples() {
        let scale = 1.0 / 1024.0 / 1024.0;
        let mut layout = CanLayout::reference(scale);
        layout.timing.latency_us = 150; // the encoder's transport latency
        let ch = layout.channels();
        let t0 = 1_700_000_000_000_000_000u64;
        let blocks: Vec<AccelBlock> = (0..40u64)
            .map(|b| AccelBlock {
                first_sample_ns: t0 + (b as f64 * 256.0 * 1e9 / 5120.0) as u64,
                seq: b,
                sample_rate_hz: 5120.0,
                channels: ch.clone(),
                data: (0..256 * 18)
                    .map(|i| {
                        (((i as i64 * 7919 + b as i64 * 104729) % 4_000_000 - 2_000_000) as f64
                            * scale) as f32
                    })
                    .collect(),
            })
            .collect();
        let frames = blocks_to_frames(&blocks, &layout).unwrap();
        let dir = std::env::temp_dir().join(format!("spanwatch-candumpsrc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.log");
        let lines: Vec<LogLine> = frames
            .iter()
            .map(|f| LogLine {
                time_ns: f.rx_ns / 1000 * 1000,
                iface: "can0".into(),
                frame: f.frame.clone(),
            })
            .collect();
        let mut w = std::io::BufWriter::new(File::create(&p).unwrap());
        write_log(&mut w, lines.iter()).unwrap();
        drop(w);
        let mut got = Vec::new();
        let mut faults = Vec::new();
        let st = run_candump(
            &p,
            &layout,
            0.0,
            &mut |i: SourceItem| {
                match i {
                    SourceItem::Block(b) => got.push(b),
                    SourceItem::Fault { description, .. } => faults.push(description),
                    _ => {}
                }
                true
            },
            &AtomicBool::new(false),
        )
        .unwrap();
        // 40 blocks in, less the clock lock-in (128 frames, 2.5 blocks).
        assert!(st.blocks >= 36, "{st:?}");
        assert!(faults.is_empty() && st.faults == 0, "{faults:?}");
        // Every emitted row is the input row at the same time, exactly.
        let all: Vec<f32> = blocks.iter().flat_map(|b| b.data.iter().copied()).collect();
        for (i, b) in got.iter().enumerate() {
            assert_eq!(b.seq, i as u64);
            let g = (b.first_sample_ns as f64 - t0 as f64) * 5120.0 / 1e9;
            assert!((g - g.round()).abs() < 0.05, "off grid: {g}");
            let s = g.round() as usize * 18;
            assert_eq!(b.data[..], all[s..s + b.data.len()], "block {i}");
        }
    }

    /// The log of `n` encoded blocks as lines, and its layout.
    fn lines_of(n: u64) -> (Vec<LogLine>, CanLayout) {
        let scale = 1.0 / 1024.0 / 1024.0;
        let mut layout = CanLayout::reference(scale);
        layout.timing.latency_us = 150;
        let ch = layout.channels();
        let t0 = 1_700_000_000_000_000_000u64;
        let blocks: Vec<AccelBlock> = (0..n)
            .map(|b| AccelBlock {
                first_sample_ns: t0 + (b as f64 * 256.0 * 1e9 / 5120.0) as u64,
                seq: b,
                sample_rate_hz: 5120.0,
                channels: ch.clone(),
                data: (0..256 * 18)
                    .map(|i| ((i as i64 * 31 + b as i64 * 17) % 2000 - 1000) as f32 * scale as f32)
                    .collect(),
            })
            .collect();
        let lines = blocks_to_frames(&blocks, &layout)
            .unwrap()
            .into_iter()
            .map(|f| LogLine {
                time_ns: f.rx_ns / 1000 * 1000,
                iface: "can0".into(),
                frame: f.frame,
            })
            .collect();
        (lines, layout)
    }

    fn write(name: &str, lines: &[LogLine]) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("spanwatch-candumpsrc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        let mut w = std::io::BufWriter::new(File::create(&p).unwrap());
        write_log(&mut w, lines.iter()).unwrap();
        p
    }

    /// Runs a replay on its own thread, stopping it after `limit`; returns
    /// the stats, the blocks and the CAN fault descriptions, and how long it ran.
    fn replay(
        p: &Path,
        layout: &CanLayout,
        speed: f64,
        limit: std::time::Duration,
    ) -> (
        ReplayStats,
        Vec<AccelBlock>,
        Vec<String>,
        std::time::Duration,
    ) {
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let (p, layout, s) = (p.to_path_buf(), layout.clone(), stop.clone());
        let t = std::time::Instant::now();
        let h = std::thread::spawn(move || {
            let (mut blocks, mut faults) = (Vec::new(), Vec::new());
            let st = run_candump(
                &p,
                &layout,
                speed,
                &mut |i: SourceItem| {
                    match i {
                        SourceItem::Block(b) => blocks.push(b),
                        SourceItem::Fault { description, .. } => faults.push(description),
                        _ => {}
                    }
                    true
                },
                &s,
            )
            .unwrap();
            (st, blocks, faults)
        });
        while !h.is_finished() && t.elapsed() < limit {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        stop.store(true, Ordering::Relaxed);
        let (st, blocks, faults) = h.join().unwrap();
        (st, blocks, faults, t.elapsed())
    }

    /// A line stamped an hour or 70 years ahead, replayed at 10x real
    /// time: the replay takes the log's time (0.6 s at 10x), neither sleeps
    /// for the stamp nor spins, and gives the clean log's blocks. Before, the
    /// hour was slept for (stopped here after 10 s) and the year 2096 spun in
    /// the assembler, deaf to `stop`.
    #[test]
    fn a_line_stamped_far_ahead_neither_sleeps_nor_spins() {
        let (lines, layout) = lines_of(120);
        let clean = write("clean.log", &lines);
        let limit = std::time::Duration::from_secs(10);
        let (_, want, faults, _) = replay(&clean, &layout, 0.0, limit);
        assert!(faults.is_empty(), "{faults:?}");
        for stamp in [
            lines[lines.len() / 2].time_ns + 3_600_000_000_000,
            4_000_000_000_000_000_000,
        ] {
            let mut bad = lines.clone();
            bad[lines.len() / 2].time_ns = stamp;
            let p = write("far.log", &bad);
            let (st, got, faults, took) = replay(&p, &layout, 10.0, limit);
            assert!(!st.stopped, "stamp {stamp}: stopped after {took:?}");
            assert!(took.as_secs_f64() < 2.0, "stamp {stamp}: {took:?}");
            assert!(
                got == want,
                "stamp {stamp}: {} blocks, clean {}",
                got.len(),
                want.len()
            );
            assert_eq!(faults.len(), 1, "{faults:?}");
            assert!(faults[0].starts_with("CAN: TimeOutlier"), "{faults:?}");
        }
    }

    /// A stop request is seen within 100 ms while a real-time replay waits.
    #[test]
    fn stop_is_seen_within_100_ms() {
        let (lines, layout) = lines_of(40);
        let p = write("stop.log", &lines);
        let (st, _, _, took) = replay(&p, &layout, 1.0, std::time::Duration::from_millis(300));
        assert!(st.stopped);
        assert!(took.as_millis() < 420, "{took:?}");
    }

    /// A read error ends the replay with it: it would come back at every
    /// read (here a directory: EISDIR), and before, the loop reported it
    /// forever.
    #[test]
    fn a_read_error_ends_the_replay() {
        let (_, layout) = lines_of(1);
        let dir =
            std::env::temp_dir().join(format!("spanwatch-candumpsrc-dir-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut faults = 0;
        let r = run_candump(
            &dir,
            &layout,
            0.0,
            &mut |_: SourceItem| {
                faults += 1;
                faults < 1000
            },
            &AtomicBool::new(false),
        );
        assert!(r.is_err(), "{r:?}");
        assert_eq!(faults, 0);
    }
}
