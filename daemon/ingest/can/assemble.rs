//! Frames -> [`AccelBlock`]s: per-node clock alignment, placement of samples on
//! the host grid, bounded waiting, gaps, receive-time outliers and host clock
//! steps (see the module root for the rules, "Clocks that jump" in particular);
//! and the reverse, blocks -> frames, for synthetic candump logs and tests.

use super::frame::{self, AnnounceFrame, CanFrame, DataFrame, FrameError, Message, SampleFormat};
use super::CanLayout;
use crate::block::AccelBlock;
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::sync::Arc;
use std::time::Instant;

/// A frame and the host time it was received.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TimedFrame {
    pub rx_ns: u64,
    pub frame: CanFrame,
}

/// Frames in a row that must agree before a shift of their receive times is
/// taken for a host clock step, or a shift of one node's times for a node
/// clock jump (module root, "Clocks that jump"). A few edited, corrupted or
/// mis-stamped frames are outliers, not a step.
pub const CONFIRM_FRAMES: u32 = 16;
/// ... and the data time (node time) those frames must span: a burst of bad
/// frames in a fraction of a millisecond is not a step either. 20 ms is a
/// fifth of the default `window_us`, so blocks still complete while a step
/// is being confirmed.
pub const CONFIRM_SPAN_NS: i128 = 20_000_000;

/// How far before its clock's expectation (the lower envelope of the
/// latency) a frame may be received and still count as on time, once the
/// clock has a full bucket. A frame cannot arrive before it is sent, so
/// only the fit's error puts one below the line, and an error beyond the
/// 50 us grid tolerance already shows as off-grid frames: 1 ms leaves the
/// fit room to correct itself while keeping any earlier frame (an outlier,
/// or a backward host step of more than 1 ms) out of the fit, where one
/// such frame would pull the line down for `buckets` x `bucket_frames`
/// frames (4 s) and put the node off the grid meanwhile.
pub const EARLY_NS: i128 = 1_000_000;

/// What the assembler reports besides blocks.
#[derive(Debug, Clone, PartialEq)]
pub enum Fault {
    Malformed {
        rx_ns: u64,
        error: FrameError,
    },
    /// Reported once per unknown node id.
    UnknownNode {
        node: u8,
    },
    ChannelsOutOfLayout {
        node: u8,
        offset: u8,
        count: u8,
    },
    FormatMismatch {
        node: u8,
        got: SampleFormat,
    },
    AnnounceMismatch {
        node: u8,
    },
    /// An aligned frame this far off the sample grid; dropped.
    OffGrid {
        node: u8,
        off_ns: i64,
    },
    /// The node clock jumped (or the node announced a new boot): alignment restarts.
    ClockJump {
        node: u8,
    },
    /// `frames` frames of `node` in a row, the first received at `rx_ns`,
    /// disagreed with the node's clock by `offset_ns` (receive time minus the
    /// expected one) and the disagreement did not last: neither the host
    /// clock nor the node clock stepped. The assembler's clock did not move.
    /// The frames whose node time agreed with the assembler's clock were
    /// placed by it (their receive time was the outlier); `dropped` did not
    /// (their node time was the outlier, or both were).
    TimeOutlier {
        node: u8,
        rx_ns: u64,
        offset_ns: i128,
        frames: u32,
        dropped: u32,
    },
    /// The host clock stepped by `step_ns` (every node's frames shifted alike
    /// from receive time `rx_ns` on, in the new host time): the receive times
    /// are mapped back by it, nothing is lost, and the blocks from the next
    /// one emitted on are stamped in the new host time (a time jump of
    /// `step_ns` between two blocks of contiguous `seq`).
    HostClockStep {
        rx_ns: u64,
        step_ns: i128,
    },
    /// A frame whose samples lie beyond the blocks the assembler holds
    /// ([`Assembler::max_pending_rows`]); dropped.
    TooEarly {
        node: u8,
    },
    /// The seq counter skipped `count` frames.
    FramesLost {
        node: u8,
        count: u16,
    },
    /// A frame for a block already emitted or given up.
    Late {
        node: u8,
    },
    /// `blocks` blocks from `first_sample_ns` on given up because these
    /// nodes had not delivered all of them in time (`blocks` > 1 only for a
    /// run of blocks no node delivered anything of).
    BlockDropped {
        first_sample_ns: u64,
        blocks: u64,
        missing: Vec<u8>,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    Block(AccelBlock),
    Fault(Fault),
}

/// Lower-envelope line fit of `rx - node_time` against node time.
#[derive(Debug, Clone)]
struct Clock {
    t_ref: u64,
    d_ref: i128,
    buckets: VecDeque<(f64, f64)>,
    cur: Option<(f64, f64)>,
    cur_n: u32,
    seen: u32,
    a: f64,
    b: f64,
}

impl Clock {
    fn new(t: u64, d: i128) -> Clock {
        Clock {
            t_ref: t,
            d_ref: d,
            buckets: VecDeque::new(),
            cur: None,
            cur_n: 0,
            seen: 0,
            a: 0.0,
            b: 0.0,
        }
    }

    fn add(&mut self, t: u64, d: i128, bucket_frames: u32, buckets: u32) {
        let x = (t as i128 - self.t_ref as i128) as f64;
        let y = (d - self.d_ref) as f64;
        if self.cur.is_none_or(|(_, m)| y < m) {
            self.cur = Some((x, y));
        }
        self.cur_n += 1;
        self.seen = self.seen.saturating_add(1);
        if self.cur_n >= bucket_frames {
            self.buckets.extend(self.cur.take());
            self.cur_n = 0;
            while self.buckets.len() > buckets as usize {
                self.buckets.pop_front();
            }
        }
        self.fit(buckets);
    }

    fn fit(&mut self, buckets: u32) {
        // The running minimum of a partial bucket is biased high by the few
        // frames it has seen, and close in time to the last bucket: it would
        // make the slope noise. It serves only until the first bucket is full.
        // Two bucket minima can lie as close as two frames (the first's at
        // its end, the second's at its start): their slope is noise too,
        // hundreds of ppm, off the grid within a bucket (seen at lock-in with
        // 300 us of latency jitter). Three span at least a bucket. Until then
        // the offset is the latest minimum, the least extrapolated.
        if self.buckets.len() < buckets.min(3) as usize {
            self.a = self
                .buckets
                .back()
                .or(self.cur.as_ref())
                .map_or(0.0, |c| c.1);
            self.b = 0.0;
            return;
        }
        let n = self.buckets.len() as f64;
        let mx = self.buckets.iter().map(|p| p.0).sum::<f64>() / n;
        let my = self.buckets.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = self.buckets.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
        let sxy: f64 = self.buckets.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        self.b = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        self.a = my - self.b * mx;
    }

    /// Host time of node time `t`, ns (i128: node clocks may be anywhere).
    fn host(&self, t: u64) -> i128 {
        let x = (t as i128 - self.t_ref as i128) as f64;
        t as i128 + self.d_ref + (self.a + self.b * x).round() as i128
    }
}

/// A run of one node's frames that disagree with its clock (module root,
/// "Clocks that jump"): an outlier if it ends, a node clock jump if it lasts.
#[derive(Debug, Clone)]
struct JumpRun {
    /// First frame's receive time (as received) and its offset from the clock.
    rx_ns: u64,
    offset_ns: i128,
    /// The node's offset `rx - node_time - rows/fs` the run agrees on
    /// (continuous host time), its lowest.
    dt: i128,
    node_from: u64,
    node_to: u64,
    frames: u32,
    dropped: u32,
    /// Some frame's node time disagreed with the assembler's clock too.
    off_host: bool,
    /// [`Assembler::on_time`] when the run began: a frame of another node on
    /// time since then shows the host clock is fine, so the node's is not.
    on_time_at: u64,
}

/// A run of frames, of any nodes, whose receive times are shifted alike while
/// their node times agree with the assembler's clock: a host clock step
/// once it lasts (any frame on time ends it).
#[derive(Debug, Clone)]
struct StepRun {
    rx_ns: u64,
    /// The lowest shift seen: the step plus the least latency, as the
    /// clocks' envelope measures it.
    shift: i128,
    from: i128,
    to: i128,
    frames: u32,
}

#[derive(Debug)]
struct Node {
    id: u8,
    col: usize,
    n_ch: usize,
    scale: f64,
    format: SampleFormat,
    full_mask: u32,
    clock: Option<Clock>,
    last_seq: Option<u16>,
    boot: Option<u32>,
    jump: Option<JumpRun>,
    /// Sample index -> (row values, mask of channels present).
    rows: BTreeMap<i64, ([f32; 16], u32)>,
    /// Block index -> rows of it that are complete.
    complete: BTreeMap<i64, usize>,
}

/// What to do with a data frame, by how its times agree with its node's
/// clock and with the assembler's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    /// No clock yet (first frame, or after a restart): it starts one.
    Fresh,
    /// Receive time as the clock expects: fitted, moves the assembler's clock.
    OnTime,
    /// Receive time off, node time consistent: placed, not fitted.
    Place,
    /// Node time off: dropped.
    Drop,
}

/// Pure assembler: time comes only from the frames' receive times, `tick`
/// and `idle`.
///
/// Time is kept on a *continuous* host timeline: receive times less `epoch`,
/// the sum of the host clock steps recognised so far. Clock fits, the grid
/// and `now` live on it, so a step changes nothing of them; only the stamps
/// of the blocks (continuous + `epoch`) jump.
pub struct Assembler {
    layout: CanLayout,
    channels: Arc<[String]>,
    nodes: Vec<Node>,
    unknown: HashSet<u8>,
    t0: Option<i128>,
    next_block: i64,
    first_block: Option<i64>,
    /// The latest continuous host time seen to pass: receive times of frames
    /// on time (never an outlier's), `tick`, `idle`. None before the first.
    now: Option<i128>,
    /// `now` after the last `push`: what `idle` counts silence from.
    now_at_push: Option<i128>,
    /// Host clock steps recognised so far: host time = continuous + epoch.
    epoch: i128,
    step: Option<StepRun>,
    /// Frames on time so far (see [`JumpRun::on_time_at`]).
    on_time: u64,
    /// Blocks from `next_block` on that may hold rows (the bound on memory).
    horizon: i64,
}

impl Assembler {
    /// `layout` must have passed [`CanLayout::validate`].
    pub fn new(layout: &CanLayout) -> Assembler {
        let mut col = 0;
        let nodes = layout
            .nodes
            .iter()
            .map(|n| {
                let node = Node {
                    id: n.node,
                    col,
                    n_ch: n.channels.len(),
                    scale: n.scale,
                    format: n.format,
                    full_mask: (1u32 << n.channels.len()) - 1,
                    clock: None,
                    last_seq: None,
                    boot: None,
                    jump: None,
                    rows: BTreeMap::new(),
                    complete: BTreeMap::new(),
                };
                col += n.channels.len();
                node
            })
            .collect();
        // A frame is placed only if its receive time is within `restart_us`
        // of its clock's expectation, or its node time within `restart_us`
        // ahead of `now`; `next_block` is never more than `window_us` and a
        // block behind `now`. So rows lie within (window + restart) of the
        // block being waited for, plus the block itself and one for rounding.
        let t = &layout.timing;
        let block_ns = layout.block_samples as f64 * 1e9 / layout.sample_rate_hz;
        let reach_ns = (t.window_us as f64 + t.restart_us as f64) * 1e3;
        let horizon = ((reach_ns / block_ns).ceil() + 2.0).min(1e6) as i64;
        Assembler {
            layout: layout.clone(),
            channels: layout.channels(),
            nodes,
            unknown: HashSet::new(),
            t0: None,
            next_block: 0,
            first_block: None,
            now: None,
            now_at_push: None,
            epoch: 0,
            step: None,
            on_time: 0,
            horizon,
        }
    }

    fn period_ns(&self) -> f64 {
        1e9 / self.layout.sample_rate_hz
    }

    /// Continuous host time of the start of block `b`.
    fn block_start_ns(&self, b: i64) -> i128 {
        let t0 = self.t0.unwrap_or(0);
        t0 + (b as f64 * self.layout.block_samples as f64 * self.period_ns()).round() as i128
    }

    /// Host time (the stamp) of continuous time `t`, in the current epoch.
    fn stamp(&self, t: i128) -> u64 {
        (t + self.epoch).clamp(0, u64::MAX as i128) as u64
    }

    /// Rows per node the assembler holds at most, whatever the input: the
    /// bound on its memory (`rows` of 16 samples per node, one `complete`
    /// entry per block of them).
    pub fn max_pending_rows(&self) -> usize {
        self.horizon as usize * self.layout.block_samples
    }

    /// Rows the fullest node holds now.
    pub fn pending_rows(&self) -> usize {
        self.nodes.iter().map(|n| n.rows.len()).max().unwrap_or(0)
    }

    /// The host time the assembler has seen pass, in the current host time
    /// (outliers do not move it; a step does, as it moves the host clock).
    pub fn now_ns(&self) -> Option<u64> {
        self.now.map(|t| self.stamp(t))
    }

    /// The same on the continuous timeline, which neither outliers nor host
    /// clock steps move: the clock to pace a replay by.
    pub fn elapsed_ns(&self) -> Option<u64> {
        self.now.map(|t| t.clamp(0, u64::MAX as i128) as u64)
    }

    /// Host clock steps recognised so far, ns.
    pub fn host_steps_ns(&self) -> i128 {
        self.epoch
    }

    fn pass(&mut self, t: i128) {
        self.now = Some(self.now.map_or(t, |n| n.max(t)));
    }

    /// Feeds one frame received at host time `rx_ns`.
    pub fn push(&mut self, rx_ns: u64, f: &CanFrame, out: &mut Vec<Output>) {
        match frame::decode(f) {
            Err(error) => out.push(Output::Fault(Fault::Malformed { rx_ns, error })),
            Ok(Message::Sync(_)) => {}
            Ok(Message::Announce(a)) => self.announce(&a, out),
            Ok(Message::Data(d)) => self.data(rx_ns, &d, out),
        }
        self.advance(out);
        self.now_at_push = self.now;
    }

    /// Lets host time pass without frames (a silent bus still gives up
    /// blocks). `now_ns` is on the clock of the receive times; a clock that
    /// may step (the wall clock of a live host) should use [`Assembler::idle`]:
    /// a forward step here gives up the blocks pending at once (O(pending)
    /// work) and makes the frames of the step's size late.
    pub fn tick(&mut self, now_ns: u64, out: &mut Vec<Output>) {
        self.pass(now_ns as i128 - self.epoch);
        self.advance(out);
    }

    /// Lets time pass by a monotonic measure: no frame for `silent_ns` since
    /// the last [`Assembler::push`]. Immune to steps of the host's wall clock.
    pub fn idle(&mut self, silent_ns: u64, out: &mut Vec<Output>) {
        if let Some(t) = self.now_at_push {
            self.pass(t + silent_ns as i128);
        }
        self.advance(out);
    }

    /// The input has ended (a log's end, a source stopping): emits the part of
    /// the pending block that every node has delivered, a shorter block, so
    /// the last good samples are not lost. Whatever follows a hole in it is
    /// reported as dropped; runs of off-time frames still open are reported.
    pub fn finish(&mut self, out: &mut Vec<Output>) {
        self.advance(out);
        self.step = None;
        for n in &mut self.nodes {
            if let Some(j) = n.jump.take() {
                out.push(Output::Fault(outlier(n.id, &j)));
            }
        }
        if self.t0.is_none() || self.nodes.iter().all(|n| n.rows.is_empty()) {
            return;
        }
        let bs = self.layout.block_samples as i64;
        let b = self.next_block;
        let from = b * bs;
        let mut rows = 0usize;
        while (rows as i64) < bs
            && self.nodes.iter().all(|n| {
                n.rows
                    .get(&(from + rows as i64))
                    .is_some_and(|(_, mask)| *mask == n.full_mask)
            })
        {
            rows += 1;
        }
        let start = self.stamp(self.block_start_ns(b));
        if rows > 0 {
            let w = self.channels.len();
            let mut data = vec![0f32; rows * w];
            for n in &self.nodes {
                for (k, (_, (row, _))) in n.rows.range(from..from + rows as i64).enumerate() {
                    data[k * w + n.col..k * w + n.col + n.n_ch].copy_from_slice(&row[..n.n_ch]);
                }
            }
            let first = *self.first_block.get_or_insert(b);
            out.push(Output::Block(AccelBlock {
                first_sample_ns: start,
                seq: (b - first) as u64,
                sample_rate_hz: self.layout.sample_rate_hz,
                channels: self.channels.clone(),
                data,
            }));
        }
        let rest = from + rows as i64;
        let missing: Vec<u8> = self
            .nodes
            .iter()
            .filter(|n| n.rows.range(rest..).next().is_some())
            .map(|n| n.id)
            .collect();
        if !missing.is_empty() && self.first_block.is_some() {
            let t = self.t0.unwrap_or(0) + (rest as f64 * self.period_ns()).round() as i128;
            out.push(Output::Fault(Fault::BlockDropped {
                first_sample_ns: self.stamp(t),
                blocks: 1,
                missing,
            }));
        }
        for n in &mut self.nodes {
            n.rows.clear();
            n.complete.clear();
        }
        self.next_block = b + 1;
    }

    fn node_index(&mut self, id: u8, out: &mut Vec<Output>) -> Option<usize> {
        let i = self.nodes.iter().position(|n| n.id == id);
        if i.is_none() && self.unknown.insert(id) {
            out.push(Output::Fault(Fault::UnknownNode { node: id }));
        }
        i
    }

    fn announce(&mut self, a: &AnnounceFrame, out: &mut Vec<Output>) {
        let Some(i) = self.node_index(a.node, out) else {
            return;
        };
        let rate = self.layout.sample_rate_hz;
        let n = &mut self.nodes[i];
        let scale_ok = ((a.scale as f64 - n.scale) / n.scale).abs() < 1e-6;
        if a.format != n.format
            || a.channels as usize != n.n_ch
            || a.sample_rate_hz as f64 != rate
            || !scale_ok
        {
            out.push(Output::Fault(Fault::AnnounceMismatch { node: a.node }));
        }
        if n.boot.is_some_and(|b| b != a.boot_count) {
            n.clock = None;
            n.last_seq = None;
            n.jump = None;
            out.push(Output::Fault(Fault::ClockJump { node: a.node }));
        }
        n.boot = Some(a.boot_count);
    }

    /// Sorts a data frame of node `i` by how its receive time and node time
    /// agree with the node's clock and the assembler's (module root, "Clocks
    /// that jump"); tracks the runs of frames that do not, and recognises a
    /// host clock step (changing `epoch`) or a node clock jump (dropping the
    /// node's clock) when one lasts.
    fn judge(&mut self, i: usize, rx_ns: u64, d: &DataFrame, out: &mut Vec<Output>) -> Verdict {
        let restart = self.layout.timing.restart_us as i128 * 1000;
        let window = self.layout.timing.window_us as i128 * 1000;
        let rows_ns = (d.rows as f64 * self.period_ns()).round() as i128;
        let rx_c = rx_ns as i128 - self.epoch;
        let nt = d.node_time_ns;
        let Some(clock) = &self.nodes[i].clock else {
            return Verdict::Fresh;
        };
        // The frame cannot leave before its last row is sampled: the clock
        // expects it at `pred` at the earliest (the least latency).
        let pred = clock.host(nt) + rows_ns;
        let offset = rx_c - pred;
        // Received before it was sent, by more than the envelope's error:
        // impossible, once the envelope has a full bucket (before, its
        // running minimum may sit high by the latency spread).
        let early = if clock.buckets.is_empty() {
            restart
        } else {
            EARLY_NS.min(restart)
        };
        if (-early..=restart).contains(&offset) {
            self.on_time += 1;
            // Any frame on time ends a step run: a step shifts every frame.
            self.step = None;
            if let Some(j) = self.nodes[i].jump.take() {
                out.push(Output::Fault(outlier(self.nodes[i].id, &j)));
            }
            return Verdict::OnTime;
        }
        // Does the node time agree with the assembler's clock? Frames come up
        // to `window` late; `restart` ahead covers a step being confirmed.
        let host_ok = self
            .now
            .is_some_and(|now| (-(restart + window)..=restart).contains(&(pred - now)));
        if host_ok {
            let mut s = match self.step.take() {
                Some(s) if (offset - s.shift).abs() <= restart => s,
                _ => StepRun {
                    rx_ns,
                    shift: offset,
                    from: pred,
                    to: pred,
                    frames: 0,
                },
            };
            s.shift = s.shift.min(offset);
            s.from = s.from.min(pred);
            s.to = s.to.max(pred);
            s.frames += 1;
            if s.frames >= CONFIRM_FRAMES && s.to - s.from >= CONFIRM_SPAN_NS {
                self.epoch += s.shift;
                out.push(Output::Fault(Fault::HostClockStep {
                    rx_ns: s.rx_ns,
                    step_ns: s.shift,
                }));
                // The nodes' runs were this step, not their clocks.
                for n in &mut self.nodes {
                    n.jump = None;
                }
                self.on_time += 1;
                return Verdict::OnTime;
            }
            self.step = Some(s);
        }
        let dt = rx_c - nt as i128 - rows_ns;
        let on_time = self.on_time;
        let n = &mut self.nodes[i];
        let mut j = match n.jump.take() {
            Some(j) if (dt - j.dt).abs() <= restart => j,
            other => {
                if let Some(o) = other {
                    out.push(Output::Fault(outlier(n.id, &o)));
                }
                JumpRun {
                    rx_ns,
                    offset_ns: offset,
                    dt,
                    node_from: nt,
                    node_to: nt,
                    frames: 0,
                    dropped: 0,
                    off_host: false,
                    on_time_at: on_time,
                }
            }
        };
        j.dt = j.dt.min(dt);
        j.node_from = j.node_from.min(nt);
        j.node_to = j.node_to.max(nt);
        j.frames += 1;
        j.off_host |= !host_ok;
        // A node clock jump: the node's frames disagree alike for long enough,
        // and either their node times disagree with the assembler's clock or
        // other nodes' frames were on time meanwhile (the host clock is fine).
        if j.frames >= CONFIRM_FRAMES
            && (j.node_to - j.node_from) as i128 >= CONFIRM_SPAN_NS
            && (j.off_host || self.on_time > j.on_time_at)
        {
            n.clock = None;
            n.last_seq = Some(d.seq);
            out.push(Output::Fault(Fault::ClockJump { node: n.id }));
            return Verdict::Fresh;
        }
        if host_ok {
            n.jump = Some(j);
            Verdict::Place
        } else {
            j.dropped += 1;
            n.jump = Some(j);
            Verdict::Drop
        }
    }

    fn data(&mut self, rx_ns: u64, d: &DataFrame, out: &mut Vec<Output>) {
        let Some(i) = self.node_index(d.node, out) else {
            return;
        };
        let period = self.period_ns();
        let n = &mut self.nodes[i];
        if d.format != n.format {
            out.push(Output::Fault(Fault::FormatMismatch {
                node: d.node,
                got: d.format,
            }));
            return;
        }
        if d.channel_offset as usize + d.channel_count as usize > n.n_ch {
            out.push(Output::Fault(Fault::ChannelsOutOfLayout {
                node: d.node,
                offset: d.channel_offset,
                count: d.channel_count,
            }));
            return;
        }
        if let Some(last) = n.last_seq {
            let step = d.seq.wrapping_sub(last);
            if (1..0x8000).contains(&step) {
                if step > 1 {
                    out.push(Output::Fault(Fault::FramesLost {
                        node: d.node,
                        count: step - 1,
                    }));
                }
                n.last_seq = Some(d.seq);
            }
        } else {
            n.last_seq = Some(d.seq);
        }
        let verdict = self.judge(i, rx_ns, d, out);
        // `judge` may have recognised a host clock step: times from here on
        // are on the continuous timeline of the new epoch.
        let rx_c = rx_ns as i128 - self.epoch;
        let timing = &self.layout.timing;
        let (lock_frames, bucket_frames, buckets) =
            (timing.lock_frames, timing.bucket_frames, timing.buckets);
        let latency = timing.latency_us as i128 * 1000;
        // The frame cannot leave before its last row is sampled: what is left
        // of rx - node_time is transport latency plus the clock offset.
        let dt = rx_c - d.node_time_ns as i128 - (d.rows as f64 * period).round() as i128;
        match verdict {
            Verdict::Drop => return,
            Verdict::Place => {}
            Verdict::OnTime => {
                self.pass(rx_c);
                // Give up what this time expires before placing the frame, so
                // that it lands within the horizon after a legitimate silence.
                self.advance(out);
            }
            Verdict::Fresh => {}
        }
        let n = &mut self.nodes[i];
        if matches!(verdict, Verdict::OnTime | Verdict::Fresh) {
            n.clock
                .get_or_insert_with(|| Clock::new(d.node_time_ns, dt))
                .add(d.node_time_ns, dt, bucket_frames, buckets);
        }
        let Some(clock) = n.clock.as_ref() else {
            return;
        };
        if clock.seen < lock_frames {
            return;
        }
        let aligned = clock.host(d.node_time_ns) - latency;
        let t0 = *self.t0.get_or_insert(aligned);
        let x = (aligned - t0) as f64 / period;
        let idx = x.round();
        let off_ns = ((x - idx) * period).round() as i64;
        if off_ns.unsigned_abs() > self.layout.timing.grid_tolerance_us * 1000 {
            out.push(Output::Fault(Fault::OffGrid {
                node: d.node,
                off_ns,
            }));
            return;
        }
        let first = idx as i64;
        let bs = self.layout.block_samples as i64;
        if first < self.next_block * bs {
            out.push(Output::Fault(Fault::Late { node: d.node }));
            return;
        }
        if first.saturating_add(d.rows as i64) > (self.next_block + self.horizon) * bs {
            out.push(Output::Fault(Fault::TooEarly { node: d.node }));
            return;
        }
        let c = d.channel_count as usize;
        for k in 0..d.rows as usize {
            let s = first + k as i64;
            let entry = n.rows.entry(s).or_insert(([0.0; 16], 0));
            let before = entry.1 == n.full_mask;
            for j in 0..c {
                let ch = d.channel_offset as usize + j;
                if entry.1 & (1 << ch) == 0 {
                    entry.0[ch] = (d.samples[k * c + j] as f64 * n.scale) as f32;
                    entry.1 |= 1 << ch;
                }
            }
            if !before && entry.1 == n.full_mask {
                *n.complete.entry(s.div_euclid(bs)).or_insert(0) += 1;
            }
        }
    }

    fn expired(&self, b: i64) -> bool {
        let window = self.layout.timing.window_us as i128 * 1000;
        self.now
            .is_some_and(|now| now > self.block_start_ns(b + 1) + window)
    }

    /// Emits the blocks that are complete or expired, in order. Work is
    /// O(blocks holding rows) whatever `now` is: a run of blocks nobody
    /// delivered anything of is given up in one step.
    fn advance(&mut self, out: &mut Vec<Output>) {
        if self.t0.is_none() {
            return;
        }
        let bs = self.layout.block_samples;
        let bsi = bs as i64;
        loop {
            let b = self.next_block;
            let ready = self
                .nodes
                .iter()
                .all(|n| n.complete.get(&b).copied().unwrap_or(0) == bs);
            if !ready && !self.expired(b) {
                return;
            }
            let start = self.stamp(self.block_start_ns(b));
            let empty = self
                .nodes
                .iter()
                .all(|n| n.rows.range(b * bsi..(b + 1) * bsi).next().is_none());
            if !ready && empty {
                // Skip to the first block that holds rows or is not expired.
                let with_rows = self
                    .nodes
                    .iter()
                    .filter_map(|n| {
                        n.rows
                            .range(b * bsi..)
                            .next()
                            .map(|(s, _)| s.div_euclid(bsi))
                    })
                    .min()
                    .unwrap_or(i64::MAX);
                let now = self.now.unwrap_or(i128::MIN);
                let window = self.layout.timing.window_us as i128 * 1000;
                let block_ns = bs as f64 * self.period_ns();
                let guess = ((now - window - self.t0.unwrap_or(0)) as f64 / block_ns).floor();
                let mut live = (guess.clamp(-9e15, 9e15) as i64 - 1).max(b + 1);
                while live < with_rows && self.expired(live) {
                    live += 1;
                }
                let to = live.min(with_rows);
                if self.first_block.is_some() {
                    out.push(Output::Fault(Fault::BlockDropped {
                        first_sample_ns: start,
                        blocks: (to - b) as u64,
                        missing: self.nodes.iter().map(|n| n.id).collect(),
                    }));
                }
                for n in &mut self.nodes {
                    n.complete = n.complete.split_off(&to);
                }
                self.next_block = to;
                continue;
            }
            if ready {
                let mut data = vec![0f32; bs * self.channels.len()];
                for n in &self.nodes {
                    for (k, (_, (row, _))) in n.rows.range(b * bsi..(b + 1) * bsi).enumerate() {
                        let at = k * self.channels.len() + n.col;
                        data[at..at + n.n_ch].copy_from_slice(&row[..n.n_ch]);
                    }
                }
                let first = *self.first_block.get_or_insert(b);
                out.push(Output::Block(AccelBlock {
                    first_sample_ns: start,
                    seq: (b - first) as u64,
                    sample_rate_hz: self.layout.sample_rate_hz,
                    channels: self.channels.clone(),
                    data,
                }));
            } else if self.first_block.is_some() {
                let missing = self
                    .nodes
                    .iter()
                    .filter(|n| n.complete.get(&b).copied().unwrap_or(0) != bs)
                    .map(|n| n.id)
                    .collect();
                out.push(Output::Fault(Fault::BlockDropped {
                    first_sample_ns: start,
                    blocks: 1,
                    missing,
                }));
            }
            let keep_from = (b + 1) * bsi;
            for n in &mut self.nodes {
                n.rows = n.rows.split_off(&keep_from);
                n.complete.remove(&b);
            }
            self.next_block = b + 1;
        }
    }
}

/// The fault of a run of off-time frames that ended without being a jump.
fn outlier(node: u8, j: &JumpRun) -> Fault {
    Fault::TimeOutlier {
        node,
        rx_ns: j.rx_ns,
        offset_ns: j.offset_ns,
        frames: j.frames,
        dropped: j.dropped,
    }
}

/// [`Assembler`] for a live bus: silence is measured on the monotonic clock
/// ([`Assembler::idle`]), so a step of the host's wall clock (NTP's first
/// sync on a box without RTC, an operator's `date -s`) never gives up blocks
/// or makes frames late; receive times (kernel, wall clock) only stamp.
pub struct LiveAssembler {
    pub asm: Assembler,
    last_push: Instant,
}

impl LiveAssembler {
    pub fn new(layout: &CanLayout) -> LiveAssembler {
        LiveAssembler {
            asm: Assembler::new(layout),
            last_push: Instant::now(),
        }
    }

    pub fn push(&mut self, rx_ns: u64, f: &CanFrame, out: &mut Vec<Output>) {
        self.asm.push(rx_ns, f, out);
        self.last_push = Instant::now();
    }

    /// No frame lately: lets the time since the last frame pass.
    pub fn idle(&mut self, out: &mut Vec<Output>) {
        let silent = self.last_push.elapsed().as_nanos().min(u64::MAX as u128) as u64;
        self.asm.idle(silent, out);
    }
}

/// A node's clock in a synthetic log: `node = host + offset + drift * (host - start)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeClock {
    pub offset_ns: i64,
    pub drift_ppm: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    #[error("channel {0:?} of the CAN layout is not in the blocks")]
    MissingChannel(String),
    #[error("block at {rate} Hz, the CAN layout says {layout} Hz")]
    RateMismatch { rate: f64, layout: f64 },
    #[error("channel {channel}: {value} m/s^2 exceeds the {format:?} range at this scale")]
    OutOfRange {
        channel: String,
        value: f32,
        format: SampleFormat,
    },
    #[error(transparent)]
    Frame(#[from] FrameError),
}

struct Pending {
    first_ns: u64,
    samples: Vec<i32>,
    rows: u8,
}

/// Turns a stream of blocks into the frames the nodes would send, with receive
/// times `transport_ns` after each frame's last row.
pub struct FrameEncoder {
    layout: CanLayout,
    clocks: Vec<NodeClock>,
    seq: Vec<u16>,
    pending: Vec<Option<Pending>>,
    cols: Option<(Arc<[String]>, Vec<usize>)>,
    start_ns: Option<u64>,
    next_ns: Option<(u64, u64)>,
    pub transport_ns: u64,
}

impl FrameEncoder {
    pub fn new(layout: &CanLayout) -> FrameEncoder {
        let n = layout.nodes.len();
        FrameEncoder {
            layout: layout.clone(),
            clocks: vec![NodeClock::default(); n],
            seq: vec![0; n],
            pending: (0..n).map(|_| None).collect(),
            cols: None,
            start_ns: None,
            next_ns: None,
            transport_ns: 150_000,
        }
    }

    /// Sets the clock of node `node` (by its CAN id).
    pub fn with_clock(mut self, node: u8, clock: NodeClock) -> Self {
        if let Some(i) = self.layout.nodes.iter().position(|n| n.node == node) {
            self.clocks[i] = clock;
        }
        self
    }

    fn columns(&mut self, b: &AccelBlock) -> Result<Vec<usize>, EncodeError> {
        if let Some((ch, cols)) = &self.cols {
            if Arc::ptr_eq(ch, &b.channels) || **ch == *b.channels {
                return Ok(cols.clone());
            }
        }
        let cols = self
            .layout
            .channels()
            .iter()
            .map(|c| {
                b.channels
                    .iter()
                    .position(|x| x == c)
                    .ok_or_else(|| EncodeError::MissingChannel(c.clone()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.cols = Some((b.channels.clone(), cols.clone()));
        Ok(cols)
    }

    pub fn push_block(
        &mut self,
        b: &AccelBlock,
        out: &mut Vec<TimedFrame>,
    ) -> Result<(), EncodeError> {
        if b.sample_rate_hz != self.layout.sample_rate_hz {
            return Err(EncodeError::RateMismatch {
                rate: b.sample_rate_hz,
                layout: self.layout.sample_rate_hz,
            });
        }
        let cols = self.columns(b)?;
        // A frame never straddles a gap in the input: it would splice.
        if self
            .next_ns
            .is_some_and(|(seq, t)| seq != b.seq || t.abs_diff(b.first_sample_ns) > 1000)
        {
            self.flush(out)?;
        }
        self.start_ns.get_or_insert(b.first_sample_ns);
        let width = b.n_channels();
        let mut col = 0;
        let mut frames = Vec::new();
        for (i, node) in self.layout.nodes.clone().iter().enumerate() {
            let (lo, hi) = node.format.range();
            let full = node.rows();
            for k in 0..b.n_samples() {
                let p = self.pending[i].get_or_insert_with(|| Pending {
                    first_ns: b.sample_time_ns(k),
                    samples: Vec::new(),
                    rows: 0,
                });
                for j in 0..node.channels.len() {
                    let v = b.data[k * width + cols[col + j]];
                    let raw = (v as f64 / node.scale).round();
                    if !(raw >= lo as f64 && raw <= hi as f64) {
                        return Err(EncodeError::OutOfRange {
                            channel: node.channels[j].clone(),
                            value: v,
                            format: node.format,
                        });
                    }
                    p.samples.push(raw as i32);
                }
                p.rows += 1;
                if p.rows == full {
                    frames.push(self.emit(i)?);
                }
            }
            col += node.channels.len();
        }
        frames.sort_by_key(|f| f.rx_ns);
        out.extend(frames);
        self.next_ns = Some((b.seq + 1, b.end_ns()));
        Ok(())
    }

    /// Sends what is left as short frames (end of stream or before a gap).
    pub fn flush(&mut self, out: &mut Vec<TimedFrame>) -> Result<(), EncodeError> {
        let mut frames = Vec::new();
        for i in 0..self.pending.len() {
            if self.pending[i].is_some() {
                frames.push(self.emit(i)?);
            }
        }
        frames.sort_by_key(|f| f.rx_ns);
        out.extend(frames);
        self.next_ns = None;
        Ok(())
    }

    fn emit(&mut self, i: usize) -> Result<TimedFrame, EncodeError> {
        let p = self.pending[i].take().expect("pending frame");
        let node = &self.layout.nodes[i];
        let c = self.clocks[i];
        let start = self.start_ns.unwrap_or(p.first_ns);
        let since = p.first_ns as i128 - start as i128;
        let node_time = p.first_ns as i128
            + c.offset_ns as i128
            + (c.drift_ppm * 1e-6 * since as f64).round() as i128;
        let d = DataFrame {
            node: node.node,
            seq: self.seq[i],
            node_time_ns: node_time.max(0) as u64,
            format: node.format,
            channel_offset: 0,
            channel_count: node.channels.len() as u8,
            rows: p.rows,
            samples: p.samples,
        };
        self.seq[i] = self.seq[i].wrapping_add(1);
        let rx = p.first_ns
            + (p.rows as f64 * 1e9 / self.layout.sample_rate_hz).round() as u64
            + self.transport_ns;
        Ok(TimedFrame {
            rx_ns: rx,
            frame: d.encode()?,
        })
    }
}

/// All frames of a block stream (short frames at gaps and at the end).
pub fn blocks_to_frames<'a>(
    blocks: impl IntoIterator<Item = &'a AccelBlock>,
    layout: &CanLayout,
) -> Result<Vec<TimedFrame>, EncodeError> {
    let mut enc = FrameEncoder::new(layout);
    let mut out = Vec::new();
    for b in blocks {
        enc.push_block(b, &mut out)?;
    }
    enc.flush(&mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const T_START: u64 = 1_700_000_000_000_000_000;
    const SCALE: f64 = 1.0 / 1024.0 / 1024.0; // exact in binary: raw*scale is exact in f32

    /// `n` contiguous reference-layout blocks whose samples are integer
    /// multiples of the scale (so quantisation is exact).
    fn blocks(n: usize, seed: u64) -> Vec<AccelBlock> {
        let l = CanLayout::reference(SCALE);
        let ch = l.channels();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|b| AccelBlock {
                first_sample_ns: T_START + (b as f64 * 256.0 * 1e9 / 5120.0) as u64,
                seq: b as u64,
                sample_rate_hz: 5120.0,
                channels: ch.clone(),
                data: (0..256 * 18)
                    .map(|_| (rng.random_range(-4_000_000i32..4_000_000) as f64 * SCALE) as f32)
                    .collect(),
            })
            .collect()
    }

    /// Receive times jittered by 0..300 us of extra latency, then sorted: the
    /// bus delivers in rx order.
    fn jitter(frames: &mut [TimedFrame], seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for f in frames.iter_mut() {
            f.rx_ns += rng.random_range(0..300_000);
        }
        frames.sort_by_key(|f| f.rx_ns);
    }

    fn layout() -> CanLayout {
        let mut l = CanLayout::reference(SCALE);
        l.timing.latency_us = 150; // the encoder's transport latency
        l
    }

    /// Runs the frames through an assembler, checking after every one that
    /// its memory stays within its stated bound and that one frame yields
    /// at most a few faults and the blocks it completes or expires.
    fn run(l: &CanLayout, frames: &[TimedFrame]) -> (Vec<AccelBlock>, Vec<Fault>) {
        let mut a = Assembler::new(l);
        let mut out = Vec::new();
        let horizon = a.max_pending_rows() / l.block_samples;
        for f in frames {
            let before = out.len();
            a.push(f.rx_ns, &f.frame, &mut out);
            assert!(
                out.len() - before <= 2 * horizon + 4,
                "{} outputs for one frame",
                out.len() - before
            );
            assert!(a.pending_rows() <= a.max_pending_rows());
        }
        split(out)
    }

    fn split(out: Vec<Output>) -> (Vec<AccelBlock>, Vec<Fault>) {
        let (mut bl, mut fa) = (Vec::new(), Vec::new());
        for o in out {
            match o {
                Output::Block(b) => bl.push(b),
                Output::Fault(f) => fa.push(f),
            }
        }
        (bl, fa)
    }

    /// Every output row equals the input row at the same time, exactly.
    fn check_rows_exact(inp: &[AccelBlock], outp: &[AccelBlock]) {
        let all: Vec<f32> = inp.iter().flat_map(|b| b.data.iter().copied()).collect();
        for b in outp {
            let g = (b.first_sample_ns as f64 - T_START as f64) * 5120.0 / 1e9;
            let gi = g.round();
            // Aligned to a few us of a 195 us sample period.
            assert!(
                (g - gi).abs() < 0.05,
                "block at {g} samples is off the input grid"
            );
            let s = gi as usize * 18;
            assert_eq!(b.data[..], all[s..s + b.data.len()], "block seq {}", b.seq);
        }
    }

    #[test]
    fn in_order_frames_give_contiguous_exact_blocks() {
        let inp = blocks(12, 1);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 2);
        let (out, faults) = run(&layout(), &frames);
        assert!(faults.is_empty(), "{faults:?}");
        // 12 blocks in, minus 128 frames of lock-in (640 samples = 2.5 blocks)
        // and the trailing partial one.
        assert!(out.len() >= 8, "{} blocks", out.len());
        for (i, b) in out.iter().enumerate() {
            assert_eq!(b.seq, i as u64);
            assert_eq!(b.n_samples(), 256);
            assert_eq!(&*b.channels, &*layout().channels());
        }
        check_rows_exact(&inp, &out);
    }

    #[test]
    fn finish_emits_the_delivered_tail_and_reports_what_follows_a_hole() {
        let inp = blocks(12, 3);
        let l = layout();
        let frames = blocks_to_frames(&inp, &l).unwrap();
        let mut a = Assembler::new(&l);
        let mut out = Vec::new();
        for f in &frames {
            a.push(f.rx_ns, &f.frame, &mut out);
        }
        let full: usize = out
            .iter()
            .map(|o| match o {
                Output::Block(b) => b.n_samples(),
                _ => 0,
            })
            .sum();
        a.finish(&mut out);
        let blocks: Vec<&AccelBlock> = out
            .iter()
            .filter_map(|o| match o {
                Output::Block(b) => Some(b),
                _ => None,
            })
            .collect();
        let tail = blocks.last().unwrap();
        // Everything from the frame that completes the lock on comes out
        // (the first lock_frames - 1 frames of 5 rows only train the clock).
        let lead_in = (l.timing.lock_frames as usize - 1) * 5;
        assert_eq!(full + tail.n_samples(), 12 * 256 - lead_in);
        assert!(tail.n_samples() < 256);
        assert_eq!(tail.seq, blocks[blocks.len() - 2].seq + 1);
        let owned: Vec<AccelBlock> = blocks.iter().map(|b| (*b).clone()).collect();
        check_rows_exact(&inp, &owned);
        assert!(out.iter().all(|o| matches!(o, Output::Block(_))));
        // Idempotent: nothing is left to emit.
        let mut again = Vec::new();
        a.finish(&mut again);
        assert!(again.is_empty(), "{again:?}");

        // A hole in the pending block: its delivered prefix comes out, the
        // rest is reported dropped, never spliced.
        let mut a = Assembler::new(&l);
        let mut out = Vec::new();
        let cut = frames.len() - 60;
        for (i, f) in frames.iter().enumerate() {
            // One node (node 1's data frames) goes silent for 20 frames.
            let node1 = f.frame.id == 0x081;
            if !(node1 && (cut..cut + 20).contains(&i)) {
                a.push(f.rx_ns, &f.frame, &mut out);
            }
        }
        a.finish(&mut out);
        assert!(
            out.iter()
                .any(|o| matches!(o, Output::Fault(Fault::BlockDropped { .. }))),
            "{:?}",
            out.iter()
                .filter(|o| matches!(o, Output::Fault(_)))
                .collect::<Vec<_>>()
        );
        let owned: Vec<AccelBlock> = out
            .into_iter()
            .filter_map(|o| match o {
                Output::Block(b) => Some(b),
                _ => None,
            })
            .collect();
        check_rows_exact(&inp, &owned);
    }

    #[test]
    fn quantisation_error_is_at_most_half_a_step() {
        let mut inp = blocks(6, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for b in &mut inp {
            for v in &mut b.data {
                *v += (rng.random_range(-0.5..0.5) * SCALE) as f32;
            }
        }
        let frames = blocks_to_frames(&inp, &layout()).unwrap();
        let (out, _) = run(&layout(), &frames);
        assert!(!out.is_empty());
        let all: Vec<f32> = inp.iter().flat_map(|b| b.data.iter().copied()).collect();
        let mut worst = 0f64;
        for b in &out {
            let s = ((b.first_sample_ns - T_START) as f64 * 5120.0 / 1e9).round() as usize * 18;
            for (x, y) in b.data.iter().zip(&all[s..]) {
                worst = worst.max((*x as f64 - *y as f64).abs());
            }
        }
        assert!(
            worst <= SCALE * 0.5 * (1.0 + 1e-3),
            "worst {worst}, scale {SCALE}"
        );
        assert!(worst > SCALE * 0.3, "the perturbation should show: {worst}");
    }

    /// Lock-in with 0-300 us of latency jitter stays on the grid, whatever
    /// the draw: with two buckets the slope came from two minima that may lie
    /// a few frames apart (seed 21 put node 4 360 ppm off, 3 blocks dropped).
    #[test]
    fn lock_in_with_jitter_stays_on_the_grid() {
        for seed in 0..24 {
            let inp = blocks(12, 100 + seed);
            let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
            jitter(&mut frames, seed);
            let (out, faults) = run(&layout(), &frames);
            assert!(
                faults.is_empty(),
                "seed {seed}: {:?}",
                &faults[..faults.len().min(3)]
            );
            assert!(out.len() >= 8);
            check_rows_exact(&inp, &out);
        }
        let inp = blocks(24, 21);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 22);
        assert!(run(&layout(), &frames).1.is_empty());
    }

    #[test]
    fn lost_frame_gives_a_seq_jump_and_no_splice() {
        let inp = blocks(12, 5);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        // Drop node 3's frame carrying samples 2000..2005 (block 7 of the input).
        let lost = frames
            .iter()
            .position(|f| f.frame.id == 0x083 && f.rx_ns > T_START + 2000 * 195_312)
            .unwrap();
        let lost_t = frames[lost].rx_ns;
        frames.remove(lost);
        jitter(&mut frames, 6);
        let (out, faults) = run(&layout(), &frames);
        assert!(
            faults.contains(&Fault::FramesLost { node: 3, count: 1 }),
            "{faults:?}"
        );
        assert!(faults
            .iter()
            .any(|f| matches!(f, Fault::BlockDropped { missing, .. } if missing == &vec![3])));
        let jumps: Vec<_> = out
            .windows(2)
            .filter(|w| w[1].seq != w[0].seq + 1)
            .collect();
        assert_eq!(jumps.len(), 1);
        let (before, after) = (&jumps[0][0], &jumps[0][1]);
        assert_eq!(after.seq - before.seq, 2, "one block lost");
        assert!(before.end_ns() < lost_t && after.first_sample_ns > lost_t - 2_000_000);
        // Time jumps with seq: the block after the gap is where it belongs.
        assert_eq!(
            after.first_sample_ns,
            before.first_sample_ns + 2 * 50_000_000
        );
        check_rows_exact(&inp, &out);
    }

    #[test]
    fn reordering_within_the_window_changes_nothing_late_frames_drop_a_block() {
        let inp = blocks(12, 7);
        let frames = blocks_to_frames(&inp, &layout()).unwrap();
        let (ref_out, _) = run(&layout(), &frames);
        let mut swapped = frames.clone();
        for i in (900..frames.len() - 6).step_by(37) {
            // Deliver a later frame first, within a few ms.
            swapped.swap(i, i + 5);
        }
        let (out, faults) = run(&layout(), &swapped);
        assert_eq!(out, ref_out);
        assert!(faults
            .iter()
            .all(|f| !matches!(f, Fault::BlockDropped { .. } | Fault::Late { .. })));
        // One frame 200 ms late (window 100 ms): its block is given up.
        let mut late = frames.clone();
        let f = late.remove(frames.len() / 2);
        let at = late
            .iter()
            .position(|g| g.rx_ns > f.rx_ns + 200_000_000)
            .unwrap();
        late.insert(at, f);
        let (out, faults) = run(&layout(), &late);
        assert!(faults.iter().any(|f| matches!(f, Fault::Late { .. })));
        assert!(faults
            .iter()
            .any(|f| matches!(f, Fault::BlockDropped { .. })));
        assert_eq!(out.len(), ref_out.len() - 1);
        check_rows_exact(&inp, &out);
    }

    #[test]
    fn node_clock_offset_and_drift_are_aligned() {
        let inp = blocks(84, 9); // 4.2 s: 50 ppm is 210 us, beyond the 50 us grid tolerance
        let enc = FrameEncoder::new(&layout()).with_clock(
            2,
            NodeClock {
                offset_ns: 3_000_000,
                drift_ppm: 50.0,
            },
        );
        let mut enc = enc.with_clock(
            5,
            NodeClock {
                offset_ns: -1_700_000_000_000_000_000,
                drift_ppm: -80.0,
            },
        );
        let mut frames = Vec::new();
        for b in &inp {
            enc.push_block(b, &mut frames).unwrap();
        }
        jitter(&mut frames, 10);
        let (out, faults) = run(&layout(), &frames);
        assert!(faults.is_empty(), "{:?}", &faults[..faults.len().min(5)]);
        assert!(out.len() >= 80);
        assert!(out.windows(2).all(|w| w[1].seq == w[0].seq + 1));
        check_rows_exact(&inp, &out);
        // Without the drift estimate (one never-ending bucket: offset only, a
        // running minimum) the slow node 5 drifts off the grid.
        let mut stiff = layout();
        stiff.timing.bucket_frames = u32::MAX;
        let (_, faults) = run(&stiff, &frames);
        assert!(faults
            .iter()
            .any(|f| matches!(f, Fault::OffGrid { node: 5, .. })));
    }

    #[test]
    fn node_restart_is_a_gap_then_data_again() {
        let inp = blocks(20, 11);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        // Node 4 reboots at ~0.5 s: its clock restarts at 0 and seq at 0.
        let t_boot = T_START + 500_000_000;
        for (seq, f) in frames
            .iter_mut()
            .filter(|f| f.frame.id == 0x084 && f.rx_ns > t_boot)
            .enumerate()
        {
            let Message::Data(mut d) = frame::decode(&f.frame).unwrap() else {
                unreachable!()
            };
            d.node_time_ns -= t_boot - 10_000_000;
            d.seq = seq as u16;
            f.frame = d.encode().unwrap();
        }
        let (out, faults) = run(&layout(), &frames);
        assert!(faults.contains(&Fault::ClockJump { node: 4 }));
        let jumps = out.windows(2).filter(|w| w[1].seq != w[0].seq + 1).count();
        assert_eq!(jumps, 1);
        assert!(out.last().unwrap().first_sample_ns > t_boot + 200_000_000);
        check_rows_exact(&inp, &out);
    }

    #[test]
    fn bad_frames_are_faults_not_panics() {
        let l = layout();
        let mut a = Assembler::new(&l);
        let mut out = Vec::new();
        a.push(
            1,
            &CanFrame::fd(0x083, false, true, false, &[0; 12]).unwrap(),
            &mut out,
        );
        a.push(
            2,
            &CanFrame::fd(0x099, false, true, false, &[0; 64]).unwrap(),
            &mut out,
        );
        a.push(
            3,
            &CanFrame::fd(0x099, false, true, false, &[0; 64]).unwrap(),
            &mut out,
        );
        assert!(matches!(
            out[0],
            Output::Fault(Fault::Malformed { rx_ns: 1, .. })
        ));
        // Node 0x19 is not in the layout; reported once. (All-zero bytes fail
        // version first, so build a valid frame.)
        let d = DataFrame {
            node: 0x19,
            seq: 0,
            node_time_ns: 0,
            format: SampleFormat::I24,
            channel_offset: 0,
            channel_count: 3,
            rows: 5,
            samples: vec![0; 15],
        }
        .encode()
        .unwrap();
        out.clear();
        a.push(4, &d, &mut out);
        a.push(5, &d, &mut out);
        assert_eq!(out, vec![Output::Fault(Fault::UnknownNode { node: 0x19 })]);
    }

    /// Fuzz finding (tests/fuzz-regressions/candump/clock-slope.log): with
    /// 2-frame buckets, frames 3-4 set a slope of -1 (node clock running, receive
    /// time still), frame 5 is 1 ns of node time after frame 3 and 90 ms early
    /// (within the restart tolerance), frame 6 is 1e19 ns of node time before
    /// them and on the old line. The new line through frames 3 and 5 has a
    /// slope of -9e7 and put frame 6 at ~9e26 ns: `first + k` overflowed
    /// (a panic in debug builds, rows at i64::MIN in release ones).
    #[test]
    fn a_fit_that_puts_a_frame_far_from_its_receive_time_places_nothing_there() {
        let mut l = CanLayout::reference(SCALE);
        l.timing.lock_frames = 2;
        l.timing.bucket_frames = 2;
        l.timing.buckets = 2;
        let (rx0, t_ref) = (T_START, 15_000_000_000_000_000_000u64);
        let xy: [(i128, i128); 6] = [
            (0, 0),
            (50_000_000, -50_000_000),
            (100_000_000, -100_000_000),
            (100_000_000, -50_000_000),
            (100_000_001, -100_000_001 - 90_000_000),
            (
                100_000_001 - 10_000_000_000_000_000_000,
                10_000_000_000_000_000_000 - 100_000_001,
            ),
        ];
        let frames: Vec<TimedFrame> = xy
            .iter()
            .enumerate()
            .map(|(k, &(x, y))| TimedFrame {
                rx_ns: (rx0 as i128 + x + y) as u64,
                frame: DataFrame {
                    node: 1,
                    seq: k as u16,
                    node_time_ns: (t_ref as i128 + x) as u64,
                    format: SampleFormat::I24,
                    channel_offset: 0,
                    channel_count: 3,
                    rows: 5,
                    samples: vec![k as i32; 15],
                }
                .encode()
                .unwrap(),
            })
            .collect();
        let mut a = Assembler::new(&l);
        let mut out = Vec::new();
        for f in &frames[..5] {
            a.push(f.rx_ns, &f.frame, &mut out);
        }
        assert!(!out
            .iter()
            .any(|o| matches!(o, Output::Fault(Fault::ClockJump { .. }))));
        out.clear();
        a.push(frames[5].rx_ns, &frames[5].frame, &mut out);
        // Since clocks that jump are judged (issue 11), the frame is an
        // outlier that moves no clock; before, it was a clock jump. Either
        // way it must not be placed by the absurd line.
        assert!(
            matches!(
                &out[..],
                [Output::Fault(
                    Fault::TimeOutlier { node: 1, .. } | Fault::ClockJump { node: 1 }
                )]
            ),
            "{out:?}"
        );
        a.finish(&mut out);
        for o in &out {
            if let Output::Block(b) = o {
                assert!(b.first_sample_ns.abs_diff(rx0) < 1_000_000_000, "{b:?}");
            }
        }
    }

    /// A node's data frames (by index into `frames`) with their node time
    /// moved by `by` ns.
    fn shift_node_time(
        frames: &mut [TimedFrame],
        which: impl Fn(usize, &TimedFrame) -> bool,
        by: i128,
    ) {
        for (i, f) in frames.iter_mut().enumerate() {
            if !which(i, f) {
                continue;
            }
            let Ok(Message::Data(mut d)) = frame::decode(&f.frame) else {
                continue;
            };
            d.node_time_ns = (d.node_time_ns as i128 + by).clamp(0, u64::MAX as i128) as u64;
            f.frame = d.encode().unwrap();
        }
    }

    fn node_of(f: &TimedFrame) -> u8 {
        (f.frame.id & 0x7F) as u8
    }

    /// One frame received far off, ahead or behind (10 s, an hour, the year
    /// 2096, u64::MAX, the epoch, or only 50 ms early): it moves no clock.
    /// Its samples are placed by its node time, the blocks are the clean
    /// run's to the bit (stamps too), and it is one fault. Before, the first
    /// two dropped every block up to the outlier's time and every later frame
    /// as late; the third spun for hours (issue 11).
    #[test]
    fn one_frame_received_far_off_moves_no_clock() {
        let inp = blocks(24, 21);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 22);
        let (clean, faults) = run(&layout(), &frames);
        assert!(faults.is_empty(), "{faults:?}");
        assert!(clean.len() >= 20);
        let at = frames.len() / 2;
        let t = frames[at].rx_ns;
        let node = node_of(&frames[at]);
        for rx in [
            t + 10_000_000_000,
            t + 3_600_000_000_000,
            4_000_000_000_000_000_000,
            u64::MAX,
            t - 10_000_000_000,
            t - 3_600_000_000_000,
            0,
            t - 50_000_000,
        ] {
            let mut bad = frames.clone();
            bad[at].rx_ns = rx;
            let (out, faults) = run(&layout(), &bad);
            assert!(
                out == clean,
                "rx {rx}: {} blocks, not the clean {}",
                out.len(),
                clean.len()
            );
            match &faults[..] {
                [Fault::TimeOutlier {
                    node: n,
                    rx_ns,
                    offset_ns,
                    frames: 1,
                    dropped: 0,
                }] => {
                    assert_eq!((*n, *rx_ns), (node, rx));
                    // The receive time's error, less the latency jitter.
                    let err = rx as i128 - t as i128;
                    assert!((offset_ns - err).abs() < 1_000_000, "{offset_ns} vs {err}");
                }
                other => panic!("rx {rx}: {other:?}"),
            }
        }
    }

    /// A host clock step (every frame from one on received `step` later, as
    /// after NTP's first sync, or earlier): recognised once, after
    /// CONFIRM_FRAMES frames over CONFIRM_SPAN_NS; nothing lost: the same
    /// samples in the same blocks with contiguous seq, and the stamps from
    /// the first block emitted after the confirmation on moved by the step.
    #[test]
    fn a_host_clock_step_is_recognised_once_and_loses_nothing() {
        let inp = blocks(24, 23);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 24);
        let (clean, _) = run(&layout(), &frames);
        let from = frames.len() / 2;
        let t_step = frames[from].rx_ns;
        for step in [
            10_000_000_000i128,
            -5_000_000_000,
            3_600_000_000_000,
            -3_600_000_000_000,
            150_000_000,
            -150_000_000,
            -2_000_000,
            2_300_000_000_000_000_000,
        ] {
            let mut stepped = frames.clone();
            for f in &mut stepped[from..] {
                f.rx_ns = (f.rx_ns as i128 + step) as u64;
            }
            let (out, faults) = run(&layout(), &stepped);
            let got = match &faults[..] {
                [Fault::HostClockStep { rx_ns, step_ns }] => {
                    assert_eq!(*rx_ns, stepped[from].rx_ns);
                    *step_ns
                }
                other => panic!("step {step}: {other:?}"),
            };
            // The step as the envelope sees it: within the latency jitter.
            assert!((got - step).abs() < 300_000, "{got} vs {step}");
            assert_eq!(out.len(), clean.len(), "step {step}");
            let k = out
                .iter()
                .zip(&clean)
                .position(|(a, b)| a.first_sample_ns != b.first_sample_ns)
                .expect("the stamps move");
            for (i, (a, b)) in out.iter().zip(&clean).enumerate() {
                assert!(a.seq == b.seq && a.data == b.data, "step {step}: block {i}");
                let moved = a.first_sample_ns as i128 - b.first_sample_ns as i128;
                assert_eq!(moved, if i < k { 0 } else { got }, "step {step}: block {i}");
            }
            // The switch comes with the confirmation, 20 ms into the step.
            let switch = clean[k].end_ns() as i128 - t_step as i128;
            assert!(
                (CONFIRM_SPAN_NS..CONFIRM_SPAN_NS + 60_000_000).contains(&switch),
                "step {step}: the first block stamped anew ends {switch} ns after it"
            );
        }
    }

    /// One frame whose node time is off (an hour either way, 0, the end of
    /// u64, or 150 ms: ahead of the host clock or behind it): dropped and
    /// counted; the node's clock is kept, so only the block(s) holding that
    /// frame's rows are lost. Before, each such frame restarted the node's
    /// alignment twice (out, and back), losing the lock-in's 2.5 blocks more.
    #[test]
    fn one_frame_with_its_node_time_off_costs_its_block_only() {
        let inp = blocks(24, 27);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 28);
        let (clean, _) = run(&layout(), &frames);
        let at = frames.len() / 2;
        let node = node_of(&frames[at]);
        let Ok(Message::Data(d)) = frame::decode(&frames[at].frame) else {
            unreachable!()
        };
        let rows = (d.node_time_ns, d.node_time_ns + 5 * 195_313);
        for by in [
            3_600_000_000_000i128,
            -3_600_000_000_000,
            -(d.node_time_ns as i128),
            u64::MAX as i128,
            150_000_000,
            -150_000_000,
        ] {
            let mut bad = frames.clone();
            shift_node_time(&mut bad, |i, _| i == at, by);
            let (out, faults) = run(&layout(), &bad);
            let outliers: Vec<_> = faults
                .iter()
                .filter(|f| matches!(f, Fault::TimeOutlier { .. }))
                .collect();
            assert!(
                matches!(outliers[..], [Fault::TimeOutlier { node: n, frames: 1, .. }] if *n == node),
                "node time {by:+}: {faults:?}"
            );
            assert!(
                faults.iter().all(|f| matches!(
                    f,
                    Fault::TimeOutlier { .. } | Fault::Late { .. } | Fault::BlockDropped { .. }
                )),
                "node time {by:+}: {faults:?}"
            );
            // Every clean block the frame has no row in is there, as it was
            // (node time is host time in this log).
            for b in &clean {
                let touched = b.first_sample_ns < rows.1 && b.end_ns() > rows.0;
                assert_eq!(
                    out.contains(b),
                    !touched,
                    "node time {by:+}: block {}",
                    b.seq
                );
            }
        }
    }

    /// A node's clock jumps (its node time steps by 150 ms back, or an hour
    /// ahead) while the others stay on time: that node restarts its
    /// alignment (one ClockJump), the host clock is not taken to have
    /// stepped, and the data go on after its lock-in, placed exactly.
    #[test]
    fn a_node_clock_jump_restarts_that_node_only() {
        let inp = blocks(24, 29);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 30);
        let from = frames.len() / 3;
        for by in [-150_000_000i128, 3_600_000_000_000] {
            let mut bad = frames.clone();
            shift_node_time(&mut bad, |i, f| i >= from && node_of(f) == 2, by);
            let (out, faults) = run(&layout(), &bad);
            let jumps: Vec<_> = faults
                .iter()
                .filter(|f| matches!(f, Fault::ClockJump { .. } | Fault::HostClockStep { .. }))
                .collect();
            assert_eq!(jumps, vec![&Fault::ClockJump { node: 2 }], "{by:+}");
            check_rows_exact(&inp, &out);
            let gaps = out.windows(2).filter(|w| w[1].seq != w[0].seq + 1).count();
            assert_eq!(gaps, 1, "{by:+}");
            assert!(
                out.last().unwrap().end_ns() > inp.last().unwrap().first_sample_ns - 100_000_000
            );
        }
    }

    /// `tick` with a time far ahead (a wall clock stepped by an hour, or to
    /// the end of u64) gives up the pending blocks one by one and the rest
    /// of time as one fault: O(1), where it walked every block up to it.
    #[test]
    fn any_time_jump_costs_constant_work() {
        let inp = blocks(12, 25);
        let frames = blocks_to_frames(&inp, &layout()).unwrap();
        let half = frames.len() / 2;
        for ahead in [3_600_000_000_000u64, u64::MAX - frames[half].rx_ns] {
            let mut a = Assembler::new(&layout());
            let horizon = a.max_pending_rows() / 256;
            let mut out = Vec::new();
            for f in &frames[..half] {
                a.push(f.rx_ns, &f.frame, &mut out);
            }
            out.clear();
            let t = std::time::Instant::now();
            a.tick(frames[half].rx_ns + ahead, &mut out);
            assert!(t.elapsed().as_millis() < 100, "{:?}", t.elapsed());
            assert!(out.len() <= horizon + 1, "{} outputs", out.len());
            let (blocks, faults) = split(out);
            assert!(blocks.is_empty());
            let skipped: u64 = faults
                .iter()
                .map(|f| match f {
                    Fault::BlockDropped { blocks, .. } => *blocks,
                    other => panic!("{other:?}"),
                })
                .sum();
            assert!(
                skipped as f64 > ahead as f64 / 50e6 * 0.99,
                "{skipped} blocks"
            );
            // What follows is late (tick's clock is the receive times'), and
            // holds no memory.
            let mut out = Vec::new();
            for f in &frames[half..] {
                a.push(f.rx_ns, &f.frame, &mut out);
                assert_eq!(a.pending_rows(), 0);
            }
            assert!(out
                .iter()
                .all(|o| matches!(o, Output::Fault(Fault::Late { .. }))));
        }
    }

    /// Silence as `idle` measures it (monotonic time since the last push)
    /// gives up the pending block once the window has passed, as the
    /// receive times would.
    #[test]
    fn idle_gives_up_blocks_by_the_time_since_the_last_frame() {
        let inp = blocks(12, 31);
        let frames = blocks_to_frames(&inp, &layout()).unwrap();
        let mut a = Assembler::new(&layout());
        let mut out = Vec::new();
        for f in &frames[..frames.len() - 40] {
            a.push(f.rx_ns, &f.frame, &mut out);
        }
        let pending = a.pending_rows();
        assert!(pending > 0);
        out.clear();
        a.idle(50_000_000, &mut out);
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(a.pending_rows(), pending);
        a.idle(200_000_000, &mut out);
        assert!(matches!(
            out.first(),
            Some(Output::Fault(Fault::BlockDropped { blocks: 1, .. }))
        ));
        assert!(out
            .iter()
            .all(|o| matches!(o, Output::Fault(Fault::BlockDropped { .. }))));
        assert_eq!(a.pending_rows(), 0);
    }

    /// The live loop's idle ticks do not read the wall clock: frames stamped
    /// by a clock two years behind this machine's (as a host without RTC
    /// before NTP) keep their pending block through an idle tick, which
    /// `tick(SystemTime::now())`, the loop's call before, gave up.
    #[test]
    fn live_idle_ignores_the_wall_clock() {
        let inp = blocks(12, 37);
        let frames = blocks_to_frames(&inp, &layout()).unwrap();
        let mut live = LiveAssembler::new(&layout());
        let mut out = Vec::new();
        for f in &frames[..frames.len() - 40] {
            live.push(f.rx_ns, &f.frame, &mut out);
        }
        let pending = live.asm.pending_rows();
        assert!(pending > 0);
        out.clear();
        live.idle(&mut out);
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(live.asm.pending_rows(), pending);
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        live.asm.tick(wall, &mut out);
        assert_eq!(live.asm.pending_rows(), 0, "the wall clock gives them up");
    }

    /// A stretch of garbage times (random receive times, random node times)
    /// in the middle of a stream: memory and output per frame stay bounded
    /// (checked frame by frame in `run`), nothing is placed wrong, and the
    /// blocks come back after it.
    #[test]
    fn garbage_times_stay_bounded_and_the_stream_recovers() {
        let inp = blocks(40, 33);
        let mut frames = blocks_to_frames(&inp, &layout()).unwrap();
        jitter(&mut frames, 34);
        let mut rng = ChaCha8Rng::seed_from_u64(35);
        let from = frames.len() / 3;
        for i in from..from + 600 {
            if rng.random_range(0..2) == 0 {
                frames[i].rx_ns = rng.random();
            } else {
                let by = rng.random_range(-(1i128 << 62)..(1i128 << 62));
                shift_node_time(&mut frames[i..i + 1], |_, _| true, by);
            }
        }
        let (out, faults) = run(&layout(), &frames);
        check_rows_exact(&inp, &out);
        assert!(faults.len() < 2000, "{} faults", faults.len());
        assert!(out.last().unwrap().end_ns() > inp.last().unwrap().first_sample_ns - 100_000_000);
        assert!(!faults
            .iter()
            .any(|f| matches!(f, Fault::HostClockStep { .. })));
    }

    /// Writes a candump log of synthetic frames to `$SPANWATCH_CANDUMP_OUT`
    /// and a JSON sidecar (`<path>.json`) of every frame for
    /// tests/interop/check_candump.py.
    #[test]
    #[ignore]
    fn interop_candump_log() {
        use super::super::candump::{write_log, LogLine};
        let path = std::env::var("SPANWATCH_CANDUMP_OUT").expect("set SPANWATCH_CANDUMP_OUT");
        let mut frames = blocks_to_frames(&blocks(3, 12), &layout()).unwrap();
        // Round rx to the microseconds a log keeps; add the other frame kinds.
        let mut extra = vec![
            TimedFrame {
                rx_ns: T_START,
                frame: frame::SyncFrame {
                    host_time_ns: T_START,
                }
                .encode(),
            },
            TimedFrame {
                rx_ns: T_START + 1_000,
                frame: AnnounceFrame {
                    node: 1,
                    format: SampleFormat::I24,
                    channels: 3,
                    rows: 5,
                    sample_rate_hz: 5120,
                    scale: SCALE as f32,
                    boot_count: 1,
                }
                .encode()
                .unwrap(),
            },
            TimedFrame {
                rx_ns: T_START + 2_000,
                frame: CanFrame::classic(0x1ABC_DEF0, true, &[1, 2, 3]).unwrap(),
            },
            TimedFrame {
                rx_ns: T_START + 3_000,
                frame: CanFrame::fd(0x0123_4567, true, false, true, &[0xFF; 12]).unwrap(),
            },
        ];
        extra.append(&mut frames);
        let lines: Vec<LogLine> = extra
            .iter()
            .map(|f| LogLine {
                time_ns: f.rx_ns / 1000 * 1000,
                iface: "can0".into(),
                frame: f.frame.clone(),
            })
            .collect();
        let mut file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        write_log(&mut file, &lines).unwrap();
        drop(file);
        let side: Vec<serde_json::Value> = lines
            .iter()
            .map(|l| {
                serde_json::json!({
                    "time_us": l.time_ns / 1000,
                    "channel": l.iface,
                    "id": l.frame.id,
                    "extended": l.frame.extended,
                    "fd": l.frame.fd,
                    "brs": l.frame.brs,
                    "esi": l.frame.esi,
                    "data": l.frame.data().iter().map(|b| format!("{b:02x}")).collect::<String>(),
                })
            })
            .collect();
        std::fs::write(
            format!("{path}.json"),
            serde_json::to_string(&side).unwrap(),
        )
        .unwrap();
        // The log reads back to the same frames here too.
        let text = std::fs::read_to_string(&path).unwrap();
        let back: Vec<LogLine> = super::super::candump::Reader::new(text.as_bytes())
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(back, lines);
    }
}
