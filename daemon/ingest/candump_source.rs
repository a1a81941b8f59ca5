//! Replay of a `candump -l` log through the same [`Assembler`] the live
//! SocketCAN source uses, paced by the log's receive timestamps.

use super::can::assemble::{Assembler, Output};
use super::can::candump::Reader;
use super::can::CanLayout;
use super::mcap_source::ReplayStats;
use super::source::{Pacer, Sink, SourceItem};
use std::fs::File;
use std::io::BufReader;
use std::path::Path;
use std::sync::atomic::AtomicBool;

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
    let mut last_ns = 0u64;
    for line in Reader::new(BufReader::with_capacity(1 << 16, f)) {
        match line {
            Ok(l) => {
                if !pacer.wait(l.time_ns, stop) {
                    st.stopped = true;
                    return Ok(st);
                }
                last_ns = last_ns.max(l.time_ns);
                asm.push(l.time_ns, &l.frame, &mut out);
            }
            Err(e) => {
                st.faults += 1;
                if !sink.put(SourceItem::Fault {
                    t_ns: last_ns,
                    kind: "bad_input",
                    description: e.to_string(),
                }) {
                    st.stopped = true;
                    return Ok(st);
                }
            }
        }
        if !forward(&mut out, sink, &mut st, last_ns) {
            return Ok(st);
        }
    }
    // The log's end is not a loss: the samples of the trailing partial
    // block that every node delivered go out as a shorter block.
    asm.finish(&mut out);
    forward(&mut out, sink, &mut st, last_ns);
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
}
