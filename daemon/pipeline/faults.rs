//! Faults inside the data stream: lost blocks, time going backwards, a change
//! of layout, non-finite samples. The checker never repairs data; it cuts the
//! stream into segments that are contiguous in time so that no filter, RMS
//! window or OMA window is ever spliced across a fault.

use crate::block::AccelBlock;
use serde::Serialize;

/// One fault, with where and when it happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Fault {
    /// `seq` jumped: blocks were lost.
    SeqGap {
        t_ns: u64,
        expected_seq: u64,
        got_seq: u64,
    },
    /// The block starts later than the previous one ended although `seq` is
    /// contiguous (a source that lost samples without counting them).
    TimeGap { t_ns: u64, missing_ns: u64 },
    /// The block starts before the previous one ended.
    TimeBackwards { t_ns: u64, previous_end_ns: u64 },
    /// Sample rate or channel list changed between blocks.
    LayoutChange { t_ns: u64, reason: String },
    /// `data.len()` is not a multiple of the channel count: block dropped.
    BadBlock { t_ns: u64, seq: u64, reason: String },
    /// A run of NaN or infinite samples in one channel.
    NonFinite {
        t_ns: u64,
        channel: String,
        samples: usize,
    },
    /// Blocks of a layout (sample rate, channels) that cannot be processed:
    /// a rate outside the accepted range, a configured band that does not
    /// fit the rate (`key` names the configuration key), or buffers beyond
    /// the bounds. Reported once per run of such blocks; they are skipped.
    UnusableStream {
        t_ns: u64,
        seq: u64,
        sample_rate_hz: f64,
        channels: usize,
        key: Option<String>,
        reason: String,
    },
    /// A channel's samples are all identical (`active`), or move again.
    ChannelStuck {
        t_ns: u64,
        channel: String,
        active: bool,
    },
    /// A channel reads only its noise floor, or shows a signal again.
    ChannelDead {
        t_ns: u64,
        channel: String,
        active: bool,
    },
    /// A channel sits on its largest value for several samples (its sensor
    /// or converter saturates), or has not for a while.
    ChannelClipped {
        t_ns: u64,
        channel: String,
        active: bool,
    },
    /// An environmental sensor silent for `environment.stale_s` of data
    /// time (`active`), or reporting again (`!active`).
    EnvironmentStale {
        t_ns: u64,
        sensor: String,
        active: bool,
    },
}

impl Fault {
    pub fn t_ns(&self) -> u64 {
        match self {
            Fault::SeqGap { t_ns, .. }
            | Fault::TimeGap { t_ns, .. }
            | Fault::TimeBackwards { t_ns, .. }
            | Fault::LayoutChange { t_ns, .. }
            | Fault::BadBlock { t_ns, .. }
            | Fault::NonFinite { t_ns, .. }
            | Fault::UnusableStream { t_ns, .. }
            | Fault::ChannelStuck { t_ns, .. }
            | Fault::ChannelDead { t_ns, .. }
            | Fault::ChannelClipped { t_ns, .. }
            | Fault::EnvironmentStale { t_ns, .. } => *t_ns,
        }
    }

    /// The channel a fault is about, if it is about one.
    pub fn channel(&self) -> Option<&str> {
        match self {
            Fault::NonFinite { channel, .. }
            | Fault::ChannelStuck { channel, .. }
            | Fault::ChannelDead { channel, .. }
            | Fault::ChannelClipped { channel, .. } => Some(channel),
            Fault::EnvironmentStale { sensor, .. } => Some(sensor),
            _ => None,
        }
    }

    /// Whether the stream was cut here (nothing is spliced across it).
    /// Channel health states do not cut: the samples are still processed.
    pub fn cuts_stream(&self) -> bool {
        !matches!(
            self,
            Fault::ChannelStuck { .. }
                | Fault::ChannelDead { .. }
                | Fault::ChannelClipped { .. }
                | Fault::EnvironmentStale { .. }
        )
    }

    /// The end of an earlier fault (a channel healthy again), not a fault
    /// of its own: listed, but not counted.
    pub fn is_recovery(&self) -> bool {
        matches!(
            self,
            Fault::ChannelStuck { active: false, .. }
                | Fault::ChannelDead { active: false, .. }
                | Fault::ChannelClipped { active: false, .. }
                | Fault::EnvironmentStale { active: false, .. }
        )
    }

    /// Short description for a terminal table.
    pub fn describe(&self) -> String {
        match self {
            Fault::SeqGap {
                expected_seq,
                got_seq,
                ..
            } => format!(
                "seq gap: expected {expected_seq}, got {got_seq} ({} blocks lost)",
                got_seq.wrapping_sub(*expected_seq)
            ),
            Fault::TimeGap { missing_ns, .. } => {
                format!(
                    "time gap of {:.3} s with contiguous seq",
                    *missing_ns as f64 * 1e-9
                )
            }
            Fault::TimeBackwards {
                t_ns,
                previous_end_ns,
            } => format!(
                "time went backwards by {:.3} s",
                (*previous_end_ns - *t_ns) as f64 * 1e-9
            ),
            Fault::LayoutChange { reason, .. } => format!("layout change: {reason}"),
            Fault::BadBlock { seq, reason, .. } => format!("block seq {seq} dropped: {reason}"),
            Fault::NonFinite {
                channel, samples, ..
            } => format!("{samples} non-finite samples in {channel}"),
            Fault::UnusableStream {
                sample_rate_hz,
                channels,
                key,
                reason,
                ..
            } => format!(
                "blocks at {sample_rate_hz} Hz x {channels} channels skipped: {}{reason}",
                key.as_ref().map(|k| format!("{k}: ")).unwrap_or_default()
            ),
            Fault::ChannelStuck {
                channel, active, ..
            } => health_text(channel, *active, "stuck"),
            Fault::ChannelDead {
                channel, active, ..
            } => health_text(channel, *active, "dead"),
            Fault::ChannelClipped {
                channel, active, ..
            } => health_text(channel, *active, "clipped"),
            Fault::EnvironmentStale { sensor, active, .. } => {
                if *active {
                    format!("environmental sensor {sensor} stopped reporting")
                } else {
                    format!("environmental sensor {sensor} reports again")
                }
            }
        }
    }
}

fn health_text(channel: &str, active: bool, state: &str) -> String {
    let verb = if active { "is" } else { "is no longer" };
    format!("channel {channel} {verb} {state}")
}

/// Rows `start..end` of a block, all finite; `fresh` says the segment is not
/// contiguous with what came before (stateful processing must restart).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    pub start: usize,
    pub end: usize,
    pub fresh: bool,
}

#[derive(Debug, Default)]
pub struct FaultChecker {
    prev: Option<Prev>,
    /// Half a sample period of slack for rounding of `first_sample_ns`.
    tolerance_ns: u64,
    // Open non-finite runs per channel: (start time, count); reported when they end.
    open_runs: Vec<Option<(u64, usize)>>,
}

#[derive(Debug)]
struct Prev {
    seq: u64,
    end_ns: u64,
    rate: f64,
    channels: std::sync::Arc<[String]>,
    /// Whether the last row of the previous block was usable, i.e. whether
    /// the next block may continue its segment.
    ended_clean: bool,
    /// The previous block was dropped: its end time is unknown, so only seq
    /// continuity can be checked.
    after_drop: bool,
}

impl FaultChecker {
    pub fn new() -> FaultChecker {
        FaultChecker::default()
    }

    /// Checks one block; pushes its faults and returns its usable segments.
    pub fn check(&mut self, b: &AccelBlock, faults: &mut Vec<Fault>) -> Vec<Segment> {
        let t = b.first_sample_ns;
        let nch = b.n_channels();
        if let Err(e) = super::bounds::check_block(b) {
            faults.push(Fault::BadBlock {
                t_ns: t,
                seq: b.seq,
                reason: e.to_string(),
            });
            self.skip(b);
            return Vec::new();
        }
        let mut continuous = false;
        let mut contiguous = false;
        if let Some(p) = &self.prev {
            let layout_same = p.rate == b.sample_rate_hz && p.channels[..] == b.channels[..];
            if !layout_same {
                faults.push(Fault::LayoutChange {
                    t_ns: t,
                    reason: if p.rate != b.sample_rate_hz {
                        format!("sample rate {} -> {} Hz", p.rate, b.sample_rate_hz)
                    } else {
                        format!(
                            "channels {} -> {}",
                            p.channels.join(","),
                            b.channels.join(",")
                        )
                    },
                });
            } else if b.seq != p.seq.wrapping_add(1) {
                faults.push(Fault::SeqGap {
                    t_ns: t,
                    expected_seq: p.seq.wrapping_add(1),
                    got_seq: b.seq,
                });
            } else if p.after_drop {
                continuous = true;
            } else if t.saturating_add(self.tolerance_ns) < p.end_ns {
                faults.push(Fault::TimeBackwards {
                    t_ns: t,
                    previous_end_ns: p.end_ns,
                });
            } else if t > p.end_ns.saturating_add(self.tolerance_ns) {
                faults.push(Fault::TimeGap {
                    t_ns: t,
                    missing_ns: t - p.end_ns,
                });
            } else {
                continuous = true;
                contiguous = p.ended_clean;
            }
        }
        if self.open_runs.len() != nch || !continuous {
            self.flush_runs(&b.channels, faults);
            self.open_runs = vec![None; nch];
        }
        self.tolerance_ns = (0.5e9 / b.sample_rate_hz) as u64;

        let rows = b.n_samples();
        let mut segments = Vec::new();
        let mut seg_start: Option<usize> = None;
        let mut fresh = !contiguous;
        // The usual block, every value finite and no run open, is one
        // segment: the row loop below would find exactly that.
        let all_finite = self.open_runs.iter().all(Option::is_none)
            && b.data.iter().fold(true, |ok, v| ok & v.is_finite());
        if all_finite && rows > 0 {
            seg_start = Some(0);
        }
        for r in (0..rows).filter(|_| !all_finite) {
            let row = &b.data[r * nch..(r + 1) * nch];
            let mut ok = true;
            for (c, v) in row.iter().enumerate() {
                if v.is_finite() {
                    if let Some((start, n)) = self.open_runs[c].take() {
                        faults.push(Fault::NonFinite {
                            t_ns: start,
                            channel: b.channels[c].clone(),
                            samples: n,
                        });
                    }
                } else {
                    ok = false;
                    match &mut self.open_runs[c] {
                        Some((_, n)) => *n += 1,
                        None => self.open_runs[c] = Some((b.sample_time_ns(r), 1)),
                    }
                }
            }
            match (ok, seg_start) {
                (true, None) => seg_start = Some(r),
                (false, Some(s)) => {
                    segments.push(Segment {
                        start: s,
                        end: r,
                        fresh,
                    });
                    seg_start = None;
                    fresh = true;
                }
                (false, None) => fresh = true,
                (true, Some(_)) => {}
            }
        }
        if let Some(s) = seg_start {
            segments.push(Segment {
                start: s,
                end: rows,
                fresh,
            });
        }
        let ended_clean = seg_start.is_some() || (rows == 0 && contiguous);
        self.prev = Some(Prev {
            seq: b.seq,
            end_ns: b.end_ns(),
            rate: b.sample_rate_hz,
            channels: b.channels.clone(),
            ended_clean,
            after_drop: false,
        });
        segments
    }

    /// A block that is not processed (dropped as bad, or skipped with its
    /// stream): it breaks continuity like a lost one, without a seq gap.
    pub fn skip(&mut self, b: &AccelBlock) {
        if let Some(p) = self.prev.as_mut() {
            p.ended_clean = false;
            p.after_drop = true;
            p.seq = b.seq;
        }
    }

    /// Reports non-finite runs still open at the end of the stream.
    pub fn finish(&mut self, faults: &mut Vec<Fault>) {
        if let Some(p) = self.prev.take() {
            self.flush_runs(&p.channels, faults);
        }
    }

    fn flush_runs(&mut self, channels: &[String], faults: &mut Vec<Fault>) {
        for (c, run) in self.open_runs.iter_mut().enumerate() {
            if let Some((start, n)) = run.take() {
                faults.push(Fault::NonFinite {
                    t_ns: start,
                    channel: channels.get(c).cloned().unwrap_or_default(),
                    samples: n,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn block(seq: u64, t_ns: u64, rows: usize, nch: usize) -> AccelBlock {
        AccelBlock {
            first_sample_ns: t_ns,
            seq,
            sample_rate_hz: 1000.0,
            channels: (0..nch).map(|c| format!("C{c}")).collect::<Vec<_>>().into(),
            data: (0..rows * nch).map(|i| i as f32 * 1e-3).collect(),
        }
    }

    #[test]
    fn contiguous_blocks_give_one_fresh_start_then_continuations() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        let s0 = fc.check(&block(0, 0, 10, 2), &mut f);
        let s1 = fc.check(&block(1, 10_000_000, 10, 2), &mut f);
        assert!(f.is_empty(), "{f:?}");
        assert_eq!(
            s0,
            vec![Segment {
                start: 0,
                end: 10,
                fresh: true
            }]
        );
        assert_eq!(
            s1,
            vec![Segment {
                start: 0,
                end: 10,
                fresh: false
            }]
        );
    }

    #[test]
    fn seq_jump_is_a_gap_and_restarts_processing() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        fc.check(&block(0, 0, 10, 2), &mut f);
        let s = fc.check(&block(3, 30_000_000, 10, 2), &mut f);
        assert_eq!(
            f,
            vec![Fault::SeqGap {
                t_ns: 30_000_000,
                expected_seq: 1,
                got_seq: 3
            }]
        );
        assert!(s[0].fresh);
    }

    #[test]
    fn time_backwards_and_time_gap_are_reported() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        fc.check(&block(0, 100_000_000, 10, 1), &mut f);
        fc.check(&block(1, 50_000_000, 10, 1), &mut f);
        assert!(matches!(
            f[0],
            Fault::TimeBackwards {
                t_ns: 50_000_000,
                previous_end_ns: 110_000_000
            }
        ));
        let s = fc.check(&block(2, 200_000_000, 10, 1), &mut f);
        assert!(
            matches!(
                f[1],
                Fault::TimeGap {
                    missing_ns: 140_000_000,
                    ..
                }
            ),
            "{f:?}"
        );
        assert!(s[0].fresh);
    }

    #[test]
    fn ragged_block_is_dropped_and_breaks_continuity() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        fc.check(&block(0, 0, 10, 3), &mut f);
        let mut bad = block(1, 10_000_000, 10, 3);
        bad.data.pop();
        assert!(fc.check(&bad, &mut f).is_empty());
        assert!(matches!(&f[0], Fault::BadBlock { seq: 1, .. }));
        let s = fc.check(&block(2, 20_000_000, 10, 3), &mut f);
        assert_eq!(
            f.len(),
            1,
            "seq 2 follows the dropped seq 1: no second fault"
        );
        assert!(s[0].fresh, "but the stream restarts");
    }

    #[test]
    fn nan_run_splits_segments_and_is_reported_once_with_channel_and_time() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        let mut b = block(0, 0, 10, 2);
        for r in 4..7 {
            b.data[r * 2 + 1] = f32::NAN;
        }
        b.data[8 * 2] = f32::INFINITY;
        let s = fc.check(&b, &mut f);
        assert_eq!(
            s,
            vec![
                Segment {
                    start: 0,
                    end: 4,
                    fresh: true
                },
                Segment {
                    start: 7,
                    end: 8,
                    fresh: true
                },
                Segment {
                    start: 9,
                    end: 10,
                    fresh: true
                },
            ]
        );
        assert_eq!(
            f,
            vec![
                Fault::NonFinite {
                    t_ns: 4_000_000,
                    channel: "C1".into(),
                    samples: 3
                },
                Fault::NonFinite {
                    t_ns: 8_000_000,
                    channel: "C0".into(),
                    samples: 1
                },
            ]
        );
    }

    #[test]
    fn nan_run_across_blocks_counts_once_and_next_block_is_fresh() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        let mut a = block(0, 0, 10, 1);
        a.data[9] = f32::NAN;
        let mut b = block(1, 10_000_000, 10, 1);
        b.data[0] = f32::NAN;
        b.data[1] = f32::NAN;
        fc.check(&a, &mut f);
        let s = fc.check(&b, &mut f);
        assert_eq!(
            s,
            vec![Segment {
                start: 2,
                end: 10,
                fresh: true
            }]
        );
        assert_eq!(
            f,
            vec![Fault::NonFinite {
                t_ns: 9_000_000,
                channel: "C0".into(),
                samples: 3
            }]
        );
    }

    #[test]
    fn layout_change_is_reported() {
        let mut fc = FaultChecker::new();
        let mut f = Vec::new();
        fc.check(&block(0, 0, 10, 2), &mut f);
        let mut b = block(1, 10_000_000, 10, 2);
        b.channels = Arc::from(vec!["C0".to_string(), "X".to_string()]);
        let s = fc.check(&b, &mut f);
        assert!(matches!(&f[0], Fault::LayoutChange { .. }));
        assert!(s[0].fresh);
    }
}
