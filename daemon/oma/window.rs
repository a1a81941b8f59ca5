//! Sliding analysis window for the daemon. `push` is cheap (a copy into the
//! window) and belongs on the ingest path; `record` takes a snapshot that
//! [`crate::oma::run_oma`] analyses elsewhere. A timestamp discontinuity opens
//! a new segment: segments are analysed as separate Hankel column blocks, so
//! no Hankel column ever spans a gap. `reset` forgets everything (e.g. after
//! a channel or sensor change).

use super::{run_oma, OmaConfig, OmaError, OmaResult, Record};
use crate::block::AccelBlock;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindowConfig {
    /// Span of data analysed (default 10 minutes, as in sec. 3.2).
    pub length_s: f64,
    /// Time between analyses.
    pub update_interval_s: f64,
    /// No analysis before this much gap-free-or-not data is held.
    pub min_length_s: f64,
}

impl Default for WindowConfig {
    fn default() -> Self {
        WindowConfig {
            length_s: 600.0,
            update_interval_s: 60.0,
            min_length_s: 120.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PushOutcome {
    /// Contiguous with the previous block.
    Appended,
    /// First block, or a gap (or a jump back in time) before it: a new segment.
    NewSegment,
}

#[derive(Debug, Clone)]
struct Segment {
    /// Time of the segment's first row ever pushed.
    origin_ns: u64,
    /// Rows trimmed from the front since; kept as a count so that trimming
    /// never accumulates rounding.
    dropped: u64,
    /// Row-major interleaved.
    data: VecDeque<f64>,
}

#[derive(Debug, Clone)]
pub struct OmaWindow {
    cfg: WindowConfig,
    sample_rate_hz: f64,
    channels: Vec<String>,
    segments: VecDeque<Segment>,
    last_update_ns: Option<u64>,
}

impl Segment {
    fn start_ns(&self, dt: f64) -> f64 {
        self.origin_ns as f64 + self.dropped as f64 * dt
    }
}

impl OmaWindow {
    pub fn new(
        cfg: WindowConfig,
        sample_rate_hz: f64,
        channels: Vec<String>,
    ) -> Result<OmaWindow, OmaError> {
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
            return Err(OmaError::BadSampleRate(sample_rate_hz));
        }
        if channels.is_empty() {
            return Err(OmaError::NoChannels);
        }
        if !(cfg.length_s > 0.0 && cfg.update_interval_s >= 0.0 && cfg.min_length_s >= 0.0) {
            return Err(OmaError::BadConfig(
                "window lengths must be positive".into(),
            ));
        }
        Ok(OmaWindow {
            cfg,
            sample_rate_hz,
            channels,
            segments: VecDeque::new(),
            last_update_ns: None,
        })
    }

    pub fn channels(&self) -> &[String] {
        &self.channels
    }

    fn rows(&self, s: &Segment) -> usize {
        s.data.len() / self.channels.len()
    }

    fn ns_per_sample(&self) -> f64 {
        1e9 / self.sample_rate_hz
    }

    /// Appends decimated row-major interleaved samples whose first row was
    /// acquired at `first_sample_ns`.
    pub fn push(&mut self, first_sample_ns: u64, data: &[f64]) -> Result<PushOutcome, OmaError> {
        let l = self.channels.len();
        if !data.len().is_multiple_of(l) {
            return Err(OmaError::RaggedData {
                len: data.len(),
                channels: l,
            });
        }
        if let Some(k) = data.iter().position(|v| !v.is_finite()) {
            return Err(OmaError::NonFinite { channel: k % l });
        }
        let dt = self.ns_per_sample();
        let contiguous = self.segments.back().is_some_and(|s| {
            let expected = s.start_ns(dt) + self.rows(s) as f64 * dt;
            (first_sample_ns as f64 - expected).abs() <= 0.5 * dt
        });
        let outcome = if contiguous {
            PushOutcome::Appended
        } else {
            self.segments.push_back(Segment {
                origin_ns: first_sample_ns,
                dropped: 0,
                data: VecDeque::new(),
            });
            PushOutcome::NewSegment
        };
        if let Some(s) = self.segments.back_mut() {
            s.data.extend(data.iter().copied());
        }
        self.trim();
        Ok(outcome)
    }

    /// [`push`](Self::push) for a decimated [`AccelBlock`]; its channels and
    /// rate must be the window's.
    pub fn push_block(&mut self, block: &AccelBlock) -> Result<PushOutcome, OmaError> {
        if block.channels.len() != self.channels.len()
            || block
                .channels
                .iter()
                .zip(&self.channels)
                .any(|(a, b)| a != b)
        {
            return Err(OmaError::ChannelMismatch {
                expected: self.channels.len(),
                got: block.channels.len(),
            });
        }
        if (block.sample_rate_hz - self.sample_rate_hz).abs() > 1e-9 * self.sample_rate_hz {
            return Err(OmaError::BadSampleRate(block.sample_rate_hz));
        }
        let data: Vec<f64> = block.data.iter().map(|&v| v as f64).collect();
        self.push(block.first_sample_ns, &data)
    }

    /// Drops rows older than `length_s` before the newest sample.
    fn trim(&mut self) {
        let dt = self.ns_per_sample();
        let l = self.channels.len();
        let Some(last) = self.segments.back() else {
            return;
        };
        let end = last.start_ns(dt) + self.rows(last) as f64 * dt;
        let cutoff = end - self.cfg.length_s * 1e9;
        while let Some(first) = self.segments.front_mut() {
            let rows = first.data.len() / l;
            let seg_end = first.start_ns(dt) + rows as f64 * dt;
            if seg_end <= cutoff {
                self.segments.pop_front();
                continue;
            }
            let drop = ((cutoff - first.start_ns(dt)) / dt - 1e-9).ceil();
            if drop > 0.0 {
                let drop = (drop as usize).min(rows);
                first.data.drain(..drop * l);
                first.dropped += drop as u64;
            }
            break;
        }
    }

    /// Forgets every row acquired at or after `t_ns` (e.g. the start of a
    /// forced response found only once it had built up); segments left
    /// empty go. The next push after it opens a new segment.
    pub fn truncate_from(&mut self, t_ns: u64) {
        let dt = self.ns_per_sample();
        let l = self.channels.len();
        while let Some(last) = self.segments.back_mut() {
            let start = last.start_ns(dt);
            let keep = ((t_ns as f64 - start) / dt - 1e-9).ceil().max(0.0) as usize;
            if keep == 0 {
                self.segments.pop_back();
                continue;
            }
            last.data
                .truncate(keep.saturating_mul(l).min(last.data.len()));
            break;
        }
    }

    /// Seconds of data held, all segments together.
    pub fn covered_s(&self) -> f64 {
        self.segments.iter().map(|s| self.rows(s)).sum::<usize>() as f64 / self.sample_rate_hz
    }

    pub fn n_segments(&self) -> usize {
        self.segments.len()
    }

    /// Forgets all data and the time of the last analysis.
    pub fn reset(&mut self) {
        self.segments.clear();
        self.last_update_ns = None;
    }

    /// Whether an analysis is due at `now_ns`: enough data and at least
    /// `update_interval_s` since the last [`mark_updated`](Self::mark_updated).
    pub fn due(&self, now_ns: u64) -> bool {
        if self.covered_s() + 0.5 / self.sample_rate_hz < self.cfg.min_length_s {
            return false;
        }
        match self.last_update_ns {
            None => true,
            Some(t) => now_ns.saturating_sub(t) as f64 >= self.cfg.update_interval_s * 1e9,
        }
    }

    pub fn mark_updated(&mut self, now_ns: u64) {
        self.last_update_ns = Some(now_ns);
    }

    /// A snapshot of the window, one record segment per gap-free segment.
    pub fn record(&self) -> Result<Record, OmaError> {
        let mut r = Record::new(self.sample_rate_hz, self.channels.clone())?;
        for s in &self.segments {
            let (a, b) = s.data.as_slices();
            if b.is_empty() {
                r.push_segment_interleaved(a)?;
            } else {
                let v: Vec<f64> = s.data.iter().copied().collect();
                r.push_segment_interleaved(&v)?;
            }
        }
        Ok(r)
    }

    /// Runs the analysis in place if it is due (for callers without a worker).
    pub fn update(&mut self, now_ns: u64, cfg: &OmaConfig) -> Result<Option<OmaResult>, OmaError> {
        if !self.due(now_ns) {
            return Ok(None);
        }
        let rec = self.record()?;
        self.mark_updated(now_ns);
        run_oma(&rec, cfg).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(len: f64) -> OmaWindow {
        let cfg = WindowConfig {
            length_s: len,
            update_interval_s: 1.0,
            min_length_s: 0.5,
        };
        OmaWindow::new(cfg, 10.0, vec!["a".into(), "b".into()]).unwrap()
    }

    fn rows(k0: usize, n: usize) -> Vec<f64> {
        (k0..k0 + n).flat_map(|k| [k as f64, -(k as f64)]).collect()
    }

    #[test]
    fn contiguous_blocks_append_and_old_rows_are_trimmed() {
        let mut w = window(2.0);
        assert_eq!(w.push(0, &rows(0, 5)).unwrap(), PushOutcome::NewSegment);
        assert_eq!(
            w.push(500_000_000, &rows(5, 5)).unwrap(),
            PushOutcome::Appended
        );
        assert!(!w.due(0) || w.covered_s() >= 0.5);
        assert_eq!(
            w.push(1_000_000_000, &rows(10, 15)).unwrap(),
            PushOutcome::Appended
        );
        // 25 rows at 10 Hz, 2 s kept: rows 5..25.
        assert!((w.covered_s() - 2.0).abs() < 1e-12);
        let r = w.record().unwrap();
        assert_eq!(r.n_segments(), 1);
        let s = r.segment(0).unwrap();
        assert_eq!(s[0], 5.0);
        assert_eq!(s[19], 24.0);
        assert_eq!(s[20], -5.0);
    }

    #[test]
    fn a_gap_opens_a_new_segment_and_reset_forgets() {
        let mut w = window(100.0);
        w.push(0, &rows(0, 10)).unwrap();
        // Next block expected at 1 s; it comes at 3 s.
        assert_eq!(
            w.push(3_000_000_000, &rows(30, 10)).unwrap(),
            PushOutcome::NewSegment
        );
        // A small jitter (0.2 sample) is not a gap.
        assert_eq!(
            w.push(4_020_000_000, &rows(40, 10)).unwrap(),
            PushOutcome::Appended
        );
        let r = w.record().unwrap();
        assert_eq!(r.n_segments(), 2);
        assert_eq!(r.segment(1).unwrap()[0], 30.0);
        assert!(w.due(0));
        w.mark_updated(10_000_000_000);
        assert!(!w.due(10_500_000_000));
        assert!(w.due(11_000_000_000));
        w.reset();
        assert_eq!(w.n_segments(), 0);
        assert!(!w.due(u64::MAX));
    }

    #[test]
    fn bad_blocks_are_errors() {
        let mut w = window(10.0);
        assert!(w.push(0, &[1.0, 2.0, 3.0]).is_err());
        assert_eq!(
            w.push(0, &[1.0, f64::INFINITY]).unwrap_err(),
            OmaError::NonFinite { channel: 1 }
        );
        let b = AccelBlock {
            first_sample_ns: 0,
            seq: 0,
            sample_rate_hz: 10.0,
            channels: vec!["a".to_string()].into(),
            data: vec![1.0],
        };
        assert!(matches!(
            w.push_block(&b),
            Err(OmaError::ChannelMismatch { .. })
        ));
    }

    #[test]
    fn truncate_from_drops_the_rows_from_then_on_and_never_splices() {
        let mut w = window(100.0);
        w.push(0, &rows(0, 10)).unwrap();
        w.push(3_000_000_000, &rows(30, 20)).unwrap();
        // Rows at 3.0..4.9 s; from 4.0 s on they go (rows 40..49).
        w.truncate_from(4_000_000_000);
        let r = w.record().unwrap();
        assert_eq!(r.n_segments(), 2);
        let s = r.segment(1).unwrap();
        assert_eq!(s.len(), 2 * 10);
        assert_eq!((s[0], s[9]), (30.0, 39.0));
        // The next block, though it starts where the dropped rows ended,
        // is a new segment: nothing is spliced across the hole.
        assert_eq!(
            w.push(5_000_000_000, &rows(50, 10)).unwrap(),
            PushOutcome::NewSegment
        );
        // Back past a whole segment: it goes, the earlier one stays.
        w.truncate_from(2_000_000_000);
        assert_eq!(w.n_segments(), 1);
        assert!((w.covered_s() - 1.0).abs() < 1e-12);
        w.truncate_from(0);
        assert_eq!(w.n_segments(), 0);
    }
}
