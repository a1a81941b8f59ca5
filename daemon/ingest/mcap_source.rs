//! Replay of a format v1 recording as a live source, paced at `speed` times
//! real time (0 = as fast as possible) by the blocks' sample times.

use super::source::{Pacer, Sink, SourceItem};
use crate::campaign::{CampaignInfo, Sensor};
use crate::record::reader::{Item, Reader};
use crate::record::RecordError;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct OpenError {
    pub path: PathBuf,
    #[source]
    pub source: RecordError,
}

pub struct McapSource {
    reader: Reader<BufReader<File>>,
    pacer: Pacer,
}

/// What a replay went through.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayStats {
    pub blocks: u64,
    pub trials: u64,
    pub faults: u64,
    /// The sink refused an item (the daemon is stopping).
    pub stopped: bool,
}

impl McapSource {
    pub fn open(path: &Path, speed: f64) -> Result<McapSource, OpenError> {
        let reader = Reader::open(path).map_err(|source| OpenError {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(McapSource {
            reader,
            pacer: Pacer::new(speed),
        })
    }

    pub fn campaign(&self) -> Option<CampaignInfo> {
        self.reader.campaign()
    }

    pub fn sensors(&self) -> Option<Vec<Sensor>> {
        self.reader.sensors().map(|s| s.0)
    }

    /// Streams the recording into `sink` until its end, damage, or `stop`.
    pub fn run(mut self, sink: &mut dyn Sink, stop: &AtomicBool) -> ReplayStats {
        let mut st = ReplayStats::default();
        let mut last_ns = 0u64;
        let put = |sink: &mut dyn Sink, item, st: &mut ReplayStats| {
            let ok = sink.put(item);
            st.stopped |= !ok;
            ok
        };
        for item in self.reader.by_ref() {
            let ok = match item {
                Item::Accel(b) => {
                    // A block is released when its last sample has been taken.
                    if !self.pacer.wait_with(b.end_ns(), stop, &mut || sink.idle()) {
                        st.stopped = true;
                        break;
                    }
                    last_ns = b.end_ns();
                    st.blocks += 1;
                    put(sink, SourceItem::Block(b), &mut st)
                }
                Item::Trial(t) => {
                    st.trials += 1;
                    put(sink, SourceItem::Trial(t), &mut st)
                }
                Item::Environment(r) => put(sink, SourceItem::Environment(r), &mut st),
                Item::BadMessage {
                    byte_offset,
                    log_time,
                    topic,
                    fault,
                } => {
                    st.faults += 1;
                    put(
                        sink,
                        SourceItem::Fault {
                            t_ns: log_time,
                            kind: "bad_message",
                            description: format!(
                                "bad message on {topic} at byte {byte_offset}: {fault}"
                            ),
                        },
                        &mut st,
                    )
                }
                Item::Damage {
                    byte_offset,
                    reason,
                } => {
                    st.faults += 1;
                    put(
                        sink,
                        SourceItem::Fault {
                            t_ns: last_ns,
                            kind: "damaged_input",
                            description: format!(
                                "recording damaged at byte {byte_offset}: {reason}"
                            ),
                        },
                        &mut st,
                    )
                }
                Item::Metadata { .. } | Item::Other { .. } => true,
            };
            if !ok {
                break;
            }
        }
        st
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::AccelBlock;
    use crate::campaign::reference_layout;
    use crate::record::writer::{Writer, WriterOptions};
    use std::sync::Arc;
    use std::time::Instant;

    fn recording(path: &Path, blocks: u64) {
        let sensors = reference_layout(9.7);
        let ch: Arc<[String]> = vec!["A11".to_string()].into();
        let mut w = Writer::create(
            path,
            &CampaignInfo::default(),
            &sensors[..1],
            &WriterOptions::default(),
        )
        .unwrap();
        for k in 0..blocks {
            w.write_block(&AccelBlock {
                first_sample_ns: 1_000_000_000 + k * 50_000_000,
                seq: k,
                sample_rate_hz: 5120.0,
                channels: ch.clone(),
                data: vec![k as f32; 256],
            })
            .unwrap();
        }
        let mut raw = w.finish().unwrap().into_inner().unwrap();
        use std::io::Write;
        raw.flush().unwrap();
    }

    #[test]
    fn replays_every_block_in_order_paced_by_speed() {
        let dir = std::env::temp_dir().join(format!("spanwatch-mcapsrc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.mcap");
        recording(&p, 20); // 1 s of data
        let mut got = Vec::new();
        let t = Instant::now();
        let st = McapSource::open(&p, 4.0).unwrap().run(
            &mut |i: SourceItem| {
                if let SourceItem::Block(b) = i {
                    got.push(b.seq);
                }
                true
            },
            &AtomicBool::new(false),
        );
        let el = t.elapsed().as_secs_f64();
        assert_eq!(got, (0..20).collect::<Vec<_>>());
        assert_eq!((st.blocks, st.stopped), (20, false));
        // 19 block intervals of 50 ms at 4x: 0.2375 s.
        assert!(el > 0.23 && el < 0.6, "{el}");
        // A sink that refuses stops the replay.
        let mut n = 0;
        let st = McapSource::open(&p, 0.0).unwrap().run(
            &mut |_: SourceItem| {
                n += 1;
                n < 3
            },
            &AtomicBool::new(false),
        );
        assert!(st.stopped && st.blocks == 3);
        assert!(McapSource::open(&dir.join("missing.mcap"), 1.0).is_err());
    }
}
