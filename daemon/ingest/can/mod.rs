//! CAN FD sensor nodes: the frame layout, candump logs, assembly of frames into
//! [`AccelBlock`](crate::block::AccelBlock)s, and the live SocketCAN source.
//!
//! # Frame layout, version 1 (the contract with the node firmware)
//!
//! ## Identifiers: 11-bit standard ids
//!
//! ```text
//! bit 10..7  message type   0 = SYNC, 1 = DATA, 2 = ANNOUNCE, 3 = ENVIRONMENT
//!                           (4..15 reserved)
//! bit  6..0  node id        1..=127 for sensor nodes; 0 = the host
//! id = type << 7 | node     DATA from node 3 = 0x083, ANNOUNCE from node 3 = 0x103,
//!                           SYNC (from the host) = 0x000
//! ```
//!
//! Why 11-bit and not 29-bit: bandwidth is this bus's binding constraint (see
//! below) and a 29-bit id costs 20 more bits at the slow arbitration rate, about
//! 20 us per frame at 1 Mbit/s, 14 % of a data frame's time at 5 Mbit/s. The
//! sensor bus is dedicated (at this load nothing else fits on it), so the prefix a
//! 29-bit id would give for sharing the bus is not needed. Lower ids win
//! arbitration: SYNC beats all data, data beats the rare announce frames.
//! Extended-id frames are not part of the layout and are reported as such.
//!
//! ## DATA frame: CAN FD, BRS set, exactly 64 bytes, all fields little-endian
//!
//! ```text
//! byte  0      layout version = 1
//! byte  1      sample format: 1 = i16 (2 bytes), 2 = i24 (3 bytes), two's complement
//! byte  2      channel offset: index (within the node) of the first channel carried
//! byte  3      channel count c, 1..=16 (offset + c <= 16)
//! byte  4      rows r >= 1: samples per channel in this frame, r*c*bytes <= 48
//! byte  5      reserved, 0
//! bytes 6..8   seq: u16 frame counter of the node, +1 per data frame, wraps
//! bytes 8..16  node time: u64 ns on the node's clock at the first row's sample
//! bytes 16..   samples, row-major: row k, channel j at 16 + bytes*(k*c + j)
//!              unused bytes up to 64 are 0
//! ```
//!
//! A full i24 frame of a 3-channel node has r = 5 (45 of the 48 payload bytes),
//! one every 5/5120 s = 976.5625 us, 1024 frames/s. A full i16 frame has r = 8
//! (640 frames/s). A node may send a shorter frame (fewer rows), for example the
//! last one before it stops; rows are placed by their time, not by counting.
//! A node with more than 16 channels, or more than fits a frame, splits them
//! over several frames with different offsets and the same node time.
//!
//! Physical value: `a [m/s^2] = raw * scale`, `scale` per node from the
//! configuration ([`CanLayout`]); the node also announces it. Quantisation
//! error is at most `scale / 2` (e.g. scale 1e-6 m/s^2/LSB gives i24 a range of
//! +-8.39 m/s^2 and a 0.5 um/s^2 error), then f32 rounding (relative 6e-8).
//!
//! The seq counter is u16: at 1024 frames/s it wraps after 64 s, so any loss
//! shorter than a minute is counted exactly (u8 would wrap in 0.25 s, shorter than
//! a bus-off recovery). Placement of samples does not depend on seq: the node
//! time does it, so a wrap never splices.
//!
//! ## ANNOUNCE frame: CAN FD, 16 bytes; at boot and every 10 s
//!
//! ```text
//! byte  0      layout version = 1
//! byte  1      sample format code (as in DATA)
//! byte  2      channels the node has (1..=16)
//! byte  3      rows in a full data frame
//! bytes 4..8   sample rate, u32 Hz
//! bytes 8..12  scale, f32 m/s^2 per LSB
//! bytes 12..16 boot count, u32, +1 at every boot (a change means a restart)
//! ```
//!
//! A host receiving an announce that disagrees with its configuration (format,
//! rate, channels, scale to 1e-6 relative) reports a fault and keeps using the
//! configuration; an announce with a new boot count restarts the node's clock
//! alignment.
//!
//! ## ENVIRONMENT frame: CAN FD, 12 bytes; every 10-60 s
//!
//! For environmental sensor nodes (or an accelerometer node's own
//! temperature sensor), id = 3 << 7 | node (0x189 from node 9): the highest
//! type, so readings never delay samples.
//!
//! ```text
//! byte  0      layout version = 1
//! byte  1      sensor index within the node (the reading's sensor id is
//!              `N<node, 2 digits>-E<index>`, e.g. N09-E1)
//! byte  2      flags: bit 0 = humidity present, bit 1 = wind present; others 0
//! byte  3      reserved, 0
//! bytes 4..6   temperature, i16 in 0.01 degC (-327.68..327.67)
//! bytes 6..8   relative humidity, u16 in 0.1 % (0 when absent)
//! bytes 8..10  mean wind speed, u16 in 0.01 m/s (0 when absent)
//! bytes 10..12 reserved, 0
//! ```
//!
//! A reading is stamped with its receive time (it is slow: the node clock adds
//! nothing) and becomes an `/environment` reading (docs/replay-format.md),
//! checked as one: outside -80..100 degC it is a bad input, not a reading.
//!
//! ## SYNC frame: classic CAN (so any controller can take part), 8 bytes
//!
//! `bytes 0..8`: u64 host time in ns since the Unix epoch at the start of
//! transmission, sent by the host at 8 Hz. Nodes must discipline the *sample
//! clock* of their ADC to it (a PLL on the received SYNC times), so that all
//! nodes sample on one common 5120 Hz grid: the host does not resample, it only
//! places each node's samples on that grid. The node timestamp may stay on a
//! free-running clock (any offset, drift within a few hundred ppm): the host
//! maps it (below).
//!
//! ## Bandwidth (why i24 needs an 8 Mbit/s data phase)
//!
//! Per node 5120 Hz x 3 channels x 3 bytes = 46 kB/s. A 64-byte CAN FD frame
//! with an 11-bit id takes ~32 arbitration-phase bits (SOF, id, control, ACK,
//! EOF, IFS, stuffing) and ~565 data-phase bits (DLC, 512 data bits, stuff
//! count, CRC-21, ~3 % dynamic stuffing; ~645 in the worst case):
//!
//! | format, frames/s (6 nodes) | 0.5/2 Mbit/s | 1/2 Mbit/s | 1/5 Mbit/s | 1/8 Mbit/s |
//! | --- | --- | --- | --- | --- |
//! | i24, r=5, 6144 | 212-249 % | 193-229 % | 88-104 % | 62-72 % |
//! | i16, r=8, 3840 | 132-156 % | 120-143 % | 55-65 % | 39-45 % |
//!
//! (bus load, typical to worst-case stuffing). At a 2 Mbit/s data phase the six
//! nodes do **not** fit in either format: one i24 node alone takes ~39 %. i24 for
//! 18 channels needs an 8 Mbit/s data phase (62-72 %, feasible with CAN SIC
//! transceivers on a bus of ~10 m as on this span) or two buses of three nodes
//! at 5 Mbit/s (44-52 % each, one interface per bus, a source per interface).
//! i16 fits one bus at 5 Mbit/s (55-65 %) at 16-bit resolution (with scale
//! 1e-4 m/s^2/LSB: +-3.3 m/s^2, 0.05 mm/s^2 error: enough for walking
//! responses, marginal for ambient OMA).
//!
//! ## Clock alignment on the host
//!
//! For each node the host estimates `host ~= node_time + a + b*(node_time - t_ref)`
//! from the pairs (receive time, node time): receive latency is positive and
//! jittery, so it keeps the minimum of `rx - node_time` over buckets of
//! `bucket_frames` frames and fits a line through the last `buckets` bucket
//! minima (lower envelope; offset and drift). The drift needs three minima:
//! two may lie a few frames apart, and their slope is noise; until then the
//! latest minimum gives the offset. A node's frames are used only once
//! `lock_frames` frames have been seen since its (re)start. Its samples go to
//! sample index `n = round((aligned - T0) * fs)` of the host grid (T0: the first
//! aligned frame of the source). A frame whose aligned time is more than
//! `grid_tolerance_us` off that grid is a fault and is dropped. A frame whose
//! receive time disagrees with its node's clock is judged as below ("Clocks
//! that jump"); an announce with a new boot count restarts the node's
//! alignment at once. `first_sample_ns` of the blocks is that host grid, late
//! by the minimum transport latency unless `latency_us` says it.
//!
//! ## Gaps, never splices
//!
//! A block of `block_samples` rows is emitted when every node has delivered every
//! sample of it. If the assembler's clock (`now`: the latest receive time of a
//! frame on time, or [`assemble::Assembler::tick`] / [`assemble::Assembler::idle`])
//! passes the block's end by more than `window_us`, the block is dropped whole and
//! the next emitted block's `seq` jumps (a run of blocks nothing was delivered of
//! is one `BlockDropped` fault with their count). Frames that arrive out of order
//! within the window are placed by their node time, so reordering costs nothing;
//! beyond it they are late and dropped. Duplicates are ignored.
//!
//! ## Clocks that jump
//!
//! Three clocks meet here: each node's, the host's (the receive times: the
//! kernel's wall clock, or a log's stamps) and the assembler's own, `now`. For
//! every data frame of a node that has a clock, the offset `rx - expected`
//! (expected: the fit's host time of the frame's last row, at the least
//! latency) says whether receive time and node time agree:
//!
//! - **On time**: offset within `[-EARLY_NS, +restart_us]` (1 ms, 100 ms).
//!   Latency is positive and may be large, so up to `restart_us` late is
//!   latency; a frame cannot arrive before it is sent, so one more than 1 ms
//!   early is not genuine (the fit's own error shows as off-grid frames
//!   beyond 50 us). Before the clock's first full bucket the early bound is
//!   `restart_us` too: a running minimum of a few frames sits high by the
//!   latency spread. Only frames on time are fitted and only they move `now`.
//! - **Off**: the rest. The frame's node time is then held against `now`: if
//!   its expected time is within `[-(window_us + restart_us), +restart_us]` of
//!   `now`, the node time agrees with the assembler's clock and the receive
//!   time is the suspect: the samples are placed by node time through the
//!   node's fit, as on-time ones are. Otherwise (the node time is the suspect,
//!   or both are) the frame is dropped.
//!
//! A run of off frames is judged when it ends or once it has lasted, never by
//! one frame:
//!
//! - **Outlier**: a node's run ends (a frame of it on time again, or off by a
//!   different amount). One `TimeOutlier` fault per run, with how many frames
//!   were placed and dropped; no clock moves, later frames are not late.
//! - **Host clock step**: [`assemble::CONFIRM_FRAMES`] (16) frames in a row, of
//!   any nodes, off by the same shift (within `restart_us`), their node times
//!   agreeing with `now`, spanning [`assemble::CONFIRM_SPAN_NS`] (20 ms) of
//!   data, and no frame on time among them (a step shifts every frame).
//!   Reported once (`HostClockStep`; the step is the run's lowest offset: step
//!   plus the least latency, as the envelope measures it) and added to the
//!   assembler's `epoch`. Node clocks, the grid and `now` live on a continuous
//!   timeline (receive times less `epoch`): a host step changes the mapping of
//!   host time, not the node clocks, so none of them moves, and the run's
//!   samples were already placed: nothing is lost. The stamps (continuous +
//!   `epoch`) jump by the step from the first block emitted after the
//!   confirmation on: downstream a time gap (forward) or time going backwards
//!   (backward) between blocks of contiguous `seq`, which the pipeline reports
//!   and does not splice across (a fresh segment).
//! - **Node clock jump**: 16 off frames in a row of one node, over 20 ms of its
//!   node time, agreeing on a new offset, while their node times disagree with
//!   `now` or frames of other nodes were on time meanwhile (so the host clock
//!   is fine): `ClockJump`, the node's alignment restarts (its lock-in again,
//!   a gap). With a single node, a node clock jump within `window_us +
//!   restart_us` of `now` cannot be told from a host step and is taken for one.
//!
//! Why these numbers. One edited line, a corrupted frame or a short burst of
//! them is not a step, a step persists: 16 frames and 20 ms (16-20 frames of
//! one i24 node, 120 of six). 20 ms is a fifth of `window_us`, so blocks still
//! complete while a step is being confirmed (`now` does not move meanwhile and
//! the run's frames are placed). `restart_us` (100 ms) is beyond any latency of
//! the bus and the receive path, and below the 128 ms from which NTP steps the
//! clock instead of slewing it (a slew is a drift the fit follows). A forward
//! host step smaller than `restart_us` looks like latency: the fit absorbs it
//! as its old buckets leave (up to `buckets` x `bucket_frames` frames, 4 s),
//! with off-grid frames meanwhile. A backward one of more than 1 ms is a step.
//!
//! The live source measures silence on the monotonic clock
//! ([`assemble::LiveAssembler`], `idle`): a step of the host's wall clock never
//! gives up blocks or makes frames late, wall time only stamps. `tick(now)`
//! takes host time on the receive times' clock (replays, tests): a forward
//! jump there gives up what is pending and makes the next frames late.
//!
//! ## Bounds
//!
//! Whatever the times: per frame, `tick` or `idle`, O(blocks held + nodes)
//! work and output: at most three faults of its own (a seq skip, the end of a
//! run or a step, a placement fault) and the blocks it completes or gives up,
//! each held block once and each run of empty ones as one fault (at most
//! 2 x horizon + 1 items). A node
//! holds rows only within `horizon = ceil((window_us + restart_us) / block) + 2`
//! blocks from the block waited for ([`assemble::Assembler::max_pending_rows`]:
//! 6 blocks, 1536 rows of 16 samples for the reference layout), and one
//! `complete` entry per such block; a frame beyond is dropped (`TooEarly`), one
//! before is `Late`. Besides: one run of off frames per node, one step run. A
//! candump replay paces by the assembler's continuous clock, so neither an
//! outlier's stamp nor a step is slept for.
//!
//! ## Channel mapping
//!
//! [`CanLayout`] lists the nodes; node channel `i` (offset + j of a frame) is
//! `nodes[..].channels[i]`. Block columns are the nodes in listed order, each
//! node's channels in index order (for the reference bridge A01..A18, node k
//! carrying section k's left, centre, right).

pub mod assemble;
pub mod candump;
pub mod frame;
pub mod socket;

use serde::Deserialize;
use std::collections::HashSet;
use std::sync::Arc;

pub use frame::{CanFrame, SampleFormat};

/// Which node carries which channels, at what scale. Part of the configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanLayout {
    #[serde(default = "default_rate")]
    pub sample_rate_hz: f64,
    #[serde(default = "default_block")]
    pub block_samples: usize,
    pub nodes: Vec<NodeLayout>,
    #[serde(default)]
    pub timing: Timing,
}

/// One sensor node.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeLayout {
    /// CAN node id, 1..=127.
    pub node: u8,
    /// Channel ids of the node's channels 0, 1, ...
    pub channels: Vec<String>,
    /// m/s^2 per LSB.
    pub scale: f64,
    #[serde(default)]
    pub format: SampleFormat,
    /// Rows of a full data frame (what the encoder writes); default: as many as fit.
    #[serde(default)]
    pub rows: Option<u8>,
}

impl NodeLayout {
    pub fn rows(&self) -> u8 {
        self.rows
            .unwrap_or_else(|| self.format.max_rows(self.channels.len().min(16) as u8) as u8)
    }
}

/// Clock alignment and latency bounds (see the module doc).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// How long after a block's end the assembler waits for its last frame.
    pub window_us: u64,
    /// How far off the sample grid an aligned frame may be.
    pub grid_tolerance_us: u64,
    /// Receive times this far from a node clock's expectation are off (a
    /// receive-time outlier, a host clock step or a node clock jump: module
    /// doc, "Clocks that jump"); also the tolerance a run of them agrees to.
    pub restart_us: u64,
    /// Frames seen before a node's samples are used.
    pub lock_frames: u32,
    pub bucket_frames: u32,
    pub buckets: u32,
    /// Known minimum transport latency, subtracted from the aligned times.
    pub latency_us: u64,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            window_us: 100_000,
            grid_tolerance_us: 50,
            restart_us: 100_000,
            lock_frames: 128,
            bucket_frames: 128,
            buckets: 32,
            latency_us: 0,
        }
    }
}

fn default_rate() -> f64 {
    5120.0
}

fn default_block() -> usize {
    256
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LayoutError {
    #[error("CAN layout: {0}")]
    Toml(String),
    #[error("CAN layout: sample rate {0} Hz (the pipeline accepts {min}..={max} Hz)", min = crate::pipeline::bounds::MIN_RATE_HZ, max = crate::pipeline::bounds::MAX_RATE_HZ)]
    BadRate(f64),
    #[error("CAN layout: block_samples must be at least 1")]
    BadBlock,
    /// The assembler sizes each block from the layout before any frame.
    #[error("CAN layout: {0} values per block (block_samples x channels), more than the {max} accepted", max = crate::pipeline::bounds::MAX_BLOCK_VALUES)]
    BlockTooLarge(usize),
    #[error("CAN layout: no nodes")]
    NoNodes,
    #[error("CAN layout: node id {0} (1..=127)")]
    BadNode(u8),
    #[error("CAN layout: node {0} listed twice")]
    DuplicateNode(u8),
    #[error("CAN layout: node {node} has {count} channels (1..=16)")]
    BadChannelCount { node: u8, count: usize },
    #[error("CAN layout: channel id {0:?} empty or used twice")]
    BadChannelId(String),
    #[error("CAN layout: node {node} scale {scale} is not a positive finite number")]
    BadScale { node: u8, scale: f64 },
    #[error("CAN layout: node {node}: {rows} rows do not fit a frame")]
    BadRows { node: u8, rows: u8 },
    #[error("CAN layout: timing: {0} must be at least {1}")]
    BadTiming(&'static str, u32),
}

impl CanLayout {
    pub fn from_toml(text: &str) -> Result<CanLayout, LayoutError> {
        let layout: CanLayout =
            toml::from_str(text).map_err(|e| LayoutError::Toml(e.to_string()))?;
        layout.validate()?;
        Ok(layout)
    }

    pub fn validate(&self) -> Result<(), LayoutError> {
        use crate::pipeline::bounds::{MAX_BLOCK_VALUES, MAX_RATE_HZ, MIN_RATE_HZ};
        if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&self.sample_rate_hz) {
            return Err(LayoutError::BadRate(self.sample_rate_hz));
        }
        if self.block_samples == 0 {
            return Err(LayoutError::BadBlock);
        }
        if self.nodes.is_empty() {
            return Err(LayoutError::NoNodes);
        }
        let mut nodes = HashSet::new();
        let mut ids = HashSet::new();
        for n in &self.nodes {
            if n.node == 0 || n.node > frame::MAX_NODE {
                return Err(LayoutError::BadNode(n.node));
            }
            if !nodes.insert(n.node) {
                return Err(LayoutError::DuplicateNode(n.node));
            }
            if n.channels.is_empty() || n.channels.len() > frame::MAX_CHANNELS as usize {
                return Err(LayoutError::BadChannelCount {
                    node: n.node,
                    count: n.channels.len(),
                });
            }
            for c in &n.channels {
                if c.is_empty() || !ids.insert(c.as_str()) {
                    return Err(LayoutError::BadChannelId(c.clone()));
                }
            }
            if !(n.scale.is_finite() && n.scale > 0.0) {
                return Err(LayoutError::BadScale {
                    node: n.node,
                    scale: n.scale,
                });
            }
            let rows = n.rows();
            // A node whose channels do not fit one frame must split them;
            // the encoder here does it with a row count that fits them all.
            let per = (n.channels.len() as u8).min(frame::MAX_CHANNELS);
            if rows == 0 || rows as usize > n.format.max_rows(per) {
                return Err(LayoutError::BadRows { node: n.node, rows });
            }
        }
        let values = self.block_samples.saturating_mul(ids.len());
        if values > MAX_BLOCK_VALUES {
            return Err(LayoutError::BlockTooLarge(values));
        }
        let t = &self.timing;
        for (name, v, min) in [
            ("lock_frames", t.lock_frames, 1),
            ("bucket_frames", t.bucket_frames, 1),
            ("buckets", t.buckets, 2),
        ] {
            if v < min {
                return Err(LayoutError::BadTiming(name, min));
            }
        }
        Ok(())
    }

    /// Channel ids in block column order.
    pub fn channels(&self) -> Arc<[String]> {
        self.nodes
            .iter()
            .flat_map(|n| n.channels.iter().cloned())
            .collect()
    }

    /// The reference bridge: nodes 1..=6, node k carrying A(3k-2)..A(3k),
    /// i24 at `scale` m/s^2 per LSB.
    pub fn reference(scale: f64) -> CanLayout {
        CanLayout {
            sample_rate_hz: default_rate(),
            block_samples: default_block(),
            nodes: (1..=6u8)
                .map(|k| NodeLayout {
                    node: k,
                    channels: (0..3)
                        .map(|j| format!("A{:02}", 3 * (k as usize - 1) + j + 1))
                        .collect(),
                    scale,
                    format: SampleFormat::I24,
                    rows: None,
                })
                .collect(),
            timing: Timing::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_layout_and_orders_columns() {
        let l = CanLayout::from_toml(
            r#"
            [[nodes]]
            node = 2
            channels = ["A04", "A05"]
            scale = 1e-6
            [[nodes]]
            node = 1
            channels = ["A01"]
            scale = 2e-6
            format = "i16"
            [timing]
            window_us = 5000
            "#,
        )
        .unwrap();
        assert_eq!(&*l.channels(), &["A04", "A05", "A01"]);
        assert_eq!(l.sample_rate_hz, 5120.0);
        assert_eq!(l.timing.window_us, 5000);
        assert_eq!(l.timing.grid_tolerance_us, 50);
        assert_eq!(l.nodes[0].rows(), 8); // 48 / (2 ch * 3 B)
        assert_eq!(l.nodes[1].rows(), 24); // 48 / (1 ch * 2 B)
    }

    #[test]
    fn rejects_bad_layouts() {
        let bad = |s: &str| CanLayout::from_toml(s).unwrap_err();
        assert!(matches!(
            bad("[[nodes]]\nnode = 1\nchannels = [\"A\"]\nscale = 1.0\ncolour = 3"),
            LayoutError::Toml(_)
        ));
        assert_eq!(bad("nodes = []"), LayoutError::NoNodes);
        assert_eq!(
            bad("[[nodes]]\nnode = 0\nchannels = [\"A\"]\nscale = 1.0"),
            LayoutError::BadNode(0)
        );
        assert_eq!(
            bad("[[nodes]]\nnode = 1\nchannels = [\"A\"]\nscale = 1.0\n[[nodes]]\nnode = 1\nchannels = [\"B\"]\nscale = 1.0"),
            LayoutError::DuplicateNode(1)
        );
        assert_eq!(
            bad("[[nodes]]\nnode = 1\nchannels = [\"A\", \"A\"]\nscale = 1.0"),
            LayoutError::BadChannelId("A".into())
        );
        assert_eq!(
            bad("[[nodes]]\nnode = 1\nchannels = [\"A\"]\nscale = -1.0"),
            LayoutError::BadScale {
                node: 1,
                scale: -1.0
            }
        );
        assert_eq!(
            bad("[[nodes]]\nnode = 1\nchannels = [\"A\",\"B\",\"C\"]\nscale = 1.0\nrows = 6"),
            LayoutError::BadRows { node: 1, rows: 6 }
        );
        // The assembler sizes its blocks from these before any frame: they
        // are held to the pipeline's bounds.
        let node = "[[nodes]]\nnode = 1\nchannels = [\"A\"]\nscale = 1.0";
        assert_eq!(
            bad(&format!("sample_rate_hz = 1e9\n{node}")),
            LayoutError::BadRate(1e9)
        );
        assert_eq!(
            bad(&format!("block_samples = 10000000\n{node}")),
            LayoutError::BlockTooLarge(10_000_000)
        );
    }

    #[test]
    fn reference_layout_is_a01_to_a18() {
        let l = CanLayout::reference(1e-6);
        l.validate().unwrap();
        let ch = l.channels();
        assert_eq!(ch.len(), 18);
        assert_eq!(
            (ch[0].as_str(), ch[10].as_str(), ch[17].as_str()),
            ("A01", "A11", "A18")
        );
        assert_eq!(l.nodes[3].channels[1], "A11");
        assert_eq!(l.nodes[0].rows(), 5);
    }
}
