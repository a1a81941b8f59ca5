//! What the OMA input goes through before SSI, for records that are not the
//! clean stationary ambient data SSI assumes:
//!
//! - [`Record::detrended`]: the least-squares line of every channel of every
//!   segment is removed (a DC offset of a few mg, a slow drift); SSI itself
//!   removes only the mean;
//! - [`ClipScan`]: clipped stretches of the RAW signal (a channel saturated
//!   at its input range): runs of at least `min_run` consecutive samples
//!   exactly at the channel's largest or smallest value. A clipped waveform
//!   carries harmonics and intermodulation of the clipped modes that SSI
//!   would fit as modes, and the anti-alias filter spreads them over its
//!   memory, so the stretches are given to [`Exclusions`] widened by it;
//! - [`Exclusions`]: time intervals cut out of every channel: the rows
//!   inside them are dropped and the segment is split there (no Hankel
//!   column spans a cut, as none spans a gap); the first rows of every
//!   segment (the anti-alias filter's start-up transient, which a DC offset
//!   turns into a step response) are dropped the same way.

use super::{OmaError, Record};

impl Record {
    /// The record with the least-squares line removed from every channel of
    /// every segment.
    pub fn detrended(&self) -> Record {
        let l = self.channels.len();
        let segments = self
            .segments
            .iter()
            .map(|seg| {
                let n = seg.len() / l;
                let mut out = seg.clone();
                for c in 0..l {
                    detrend_in_place(&mut out[c * n..(c + 1) * n]);
                }
                out
            })
            .collect();
        Record {
            sample_rate_hz: self.sample_rate_hz,
            channels: self.channels.clone(),
            segments,
        }
    }

    /// The record without channel `drop` (by index); `None` if it is the last one.
    pub fn without_channel(&self, drop: usize) -> Option<Record> {
        let l = self.channels.len();
        if drop >= l || l == 1 {
            return None;
        }
        let mut channels = self.channels.clone();
        channels.remove(drop);
        let segments = self
            .segments
            .iter()
            .map(|seg| {
                let n = seg.len() / l;
                let mut out = Vec::with_capacity(n * (l - 1));
                for c in (0..l).filter(|&c| c != drop) {
                    out.extend_from_slice(&seg[c * n..(c + 1) * n]);
                }
                out
            })
            .collect();
        Some(Record {
            sample_rate_hz: self.sample_rate_hz,
            channels,
            segments,
        })
    }
}

/// Removes the least-squares line a + b k from `x` (the mean alone for fewer
/// than 2 samples).
pub fn detrend_in_place(x: &mut [f64]) {
    let n = x.len();
    if n == 0 {
        return;
    }
    let nf = n as f64;
    let mean = x.iter().sum::<f64>() / nf;
    if n < 2 {
        x.iter_mut().for_each(|v| *v -= mean);
        return;
    }
    let km = (nf - 1.0) / 2.0;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (k, v) in x.iter().enumerate() {
        let dk = k as f64 - km;
        sxy += dk * (v - mean);
        sxx += dk * dk;
    }
    let b = sxy / sxx;
    for (k, v) in x.iter_mut().enumerate() {
        *v -= mean + b * (k as f64 - km);
    }
}

/// One clipped stretch of a raw channel: samples [first_ns, end_ns) at `value`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipRun {
    pub first_ns: u64,
    pub end_ns: u64,
    pub value: f32,
    pub samples: usize,
}

/// Streaming clip detector over raw blocks, one state per channel. Only runs
/// at the channel's running extreme are kept (a run below it can never end up
/// at the final extreme), so memory stays small whatever the record length.
#[derive(Debug, Clone)]
pub struct ClipScan {
    min_run: usize,
    ch: Vec<ClipChannel>,
}

#[derive(Debug, Clone, Default)]
struct ClipChannel {
    max: Option<f32>,
    min: Option<f32>,
    /// Current run of equal samples: value, first time, count, last time.
    run: Option<(f32, u64, usize, u64)>,
    runs: Vec<ClipRun>,
}

impl ClipChannel {
    /// One finite sample `v` at `t`.
    fn sample(&mut self, min_run: usize, dt_ns: u64, v: f32, t: u64) {
        let new_max = self.max.is_none_or(|m| v > m);
        let new_min = self.min.is_none_or(|m| v < m);
        if new_max {
            self.max = Some(v);
            self.runs.retain(|r| r.value < 0.0 || r.value >= v);
        }
        if new_min {
            self.min = Some(v);
            self.runs.retain(|r| r.value > 0.0 || r.value <= v);
        }
        match self.run.as_mut() {
            Some((rv, _, count, last)) if *rv == v && t == *last + dt_ns => {
                *count += 1;
                *last = t;
            }
            _ => {
                self.close(min_run, dt_ns);
                self.run = Some((v, t, 1, t));
            }
        }
    }

    fn close(&mut self, min_run: usize, dt_ns: u64) {
        if let Some((v, t0, count, t_last)) = self.run.take() {
            if count >= min_run && (Some(v) == self.max || Some(v) == self.min) {
                self.runs.push(ClipRun {
                    first_ns: t0,
                    end_ns: t_last + dt_ns,
                    value: v,
                    samples: count,
                });
            }
        }
    }
}

impl ClipScan {
    /// `min_run` consecutive equal samples at the extreme make a clip (3:
    /// a sampled crest repeats a value only if it is flat).
    pub fn new(n_channels: usize, min_run: usize) -> ClipScan {
        ClipScan {
            min_run: min_run.max(2),
            ch: vec![ClipChannel::default(); n_channels],
        }
    }

    /// Starts again (a new stream with another channel count).
    pub fn reset(&mut self, n_channels: usize) {
        self.ch = vec![ClipChannel::default(); n_channels];
    }

    pub fn n_channels(&self) -> usize {
        self.ch.len()
    }

    /// One raw block: `data` row-major with `n_channels` columns, sample k
    /// at `t0_ns + k dt_ns` (non-finite samples end a run and are skipped).
    pub fn push(&mut self, t0_ns: u64, dt_ns: u64, data: &[f32]) {
        let l = self.ch.len();
        if l == 0 {
            return;
        }
        if data.iter().fold(true, |ok, v| ok & v.is_finite()) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked on the line above.
                unsafe { self.push_finite_avx2(t0_ns, dt_ns, data) };
                return;
            }
            self.push_finite(t0_ns, dt_ns, data);
        } else {
            self.push_each(t0_ns, dt_ns, data);
        }
    }

    /// [`Self::push`] sample by sample.
    fn push_each(&mut self, t0_ns: u64, dt_ns: u64, data: &[f32]) {
        let l = self.ch.len();
        let min_run = self.min_run;
        for (k, row) in data.chunks_exact(l).enumerate() {
            let t = t0_ns + k as u64 * dt_ns;
            for (c, &v) in row.iter().enumerate() {
                let s = &mut self.ch[c];
                if !v.is_finite() {
                    s.close(min_run, dt_ns);
                    continue;
                }
                s.sample(min_run, dt_ns, v, t);
            }
        }
    }

    /// [`Self::push_finite`] compiled for AVX2 (the row test is a vector
    /// loop over the channels); the same operations.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn push_finite_avx2(&mut self, t0_ns: u64, dt_ns: u64, data: &[f32]) {
        self.push_finite(t0_ns, dt_ns, data);
    }

    /// [`Self::push`] of a block without a non-finite sample. Almost every
    /// sample differs from the one before and lies strictly inside the
    /// channel's range: all it does is start a run of one, which can never
    /// be a clip. Rows are scanned for the others (all channels at once);
    /// only their channels go through [`ClipChannel::sample`], after the run
    /// of one the skipped samples left is put in place.
    #[inline(always)]
    fn push_finite(&mut self, t0_ns: u64, dt_ns: u64, data: &[f32]) {
        let l = self.ch.len();
        let min_run = self.min_run;
        let t = |k: usize| t0_ns + k as u64 * dt_ns;
        let mut max: Vec<f32> = self
            .ch
            .iter()
            .map(|s| s.max.unwrap_or(f32::NEG_INFINITY))
            .collect();
        let mut min: Vec<f32> = self
            .ch
            .iter()
            .map(|s| s.min.unwrap_or(f32::INFINITY))
            .collect();
        // Row of each channel's last `sample` call (usize::MAX: none in this block).
        let mut exact = vec![usize::MAX; l];
        let mut hot: Vec<bool> = vec![false; l];
        let mut prev: &[f32] = &[];
        for (k, row) in data.chunks_exact(l).enumerate() {
            let follow = k == 0
                || row
                    .iter()
                    .zip(prev)
                    .zip(max.iter().zip(&min))
                    .zip(&hot)
                    .fold(false, |f, (((v, p), (hi, lo)), h)| {
                        f | (v == p) | (v >= hi) | (v <= lo) | *h
                    });
            if follow {
                for (c, &v) in row.iter().enumerate() {
                    let (p, hi, lo) = (prev.get(c), max[c], min[c]);
                    if !(k == 0 || p == Some(&v) || v >= hi || v <= lo || hot[c]) {
                        continue;
                    }
                    let s = &mut self.ch[c];
                    if k > 0 && exact[c] != k - 1 {
                        s.run = Some((prev[c], t(k - 1), 1, t(k - 1)));
                    }
                    s.sample(min_run, dt_ns, v, t(k));
                    exact[c] = k;
                    hot[c] = s.run.is_some_and(|r| r.2 > 1);
                    max[c] = s.max.unwrap_or(f32::NEG_INFINITY);
                    min[c] = s.min.unwrap_or(f32::INFINITY);
                }
            }
            prev = row;
        }
        let last = data.len() / l - 1;
        for (c, s) in self.ch.iter_mut().enumerate() {
            if exact[c] != last {
                s.run = Some((prev[c], t(last), 1, t(last)));
            }
        }
    }

    /// A gap in the stream: runs do not continue across it.
    pub fn break_runs(&mut self, dt_ns: u64) {
        let min_run = self.min_run;
        for s in &mut self.ch {
            s.close(min_run, dt_ns);
        }
    }

    /// Clipped runs of every channel (at its final largest or smallest value).
    pub fn finish(mut self, dt_ns: u64) -> Vec<Vec<ClipRun>> {
        self.break_runs(dt_ns);
        self.ch
            .into_iter()
            .map(|s| {
                s.runs
                    .into_iter()
                    .filter(|r| Some(r.value) == s.max || Some(r.value) == s.min)
                    .collect()
            })
            .collect()
    }
}

/// Time intervals [from_ns, to_ns) to cut out of an OMA record.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Exclusions {
    intervals: Vec<(u64, u64)>,
}

impl Exclusions {
    pub fn add(&mut self, from_ns: u64, to_ns: u64) {
        if to_ns > from_ns {
            self.intervals.push((from_ns, to_ns));
        }
    }

    /// Merged, sorted intervals.
    pub fn merged(&self) -> Vec<(u64, u64)> {
        let mut v = self.intervals.clone();
        v.sort_unstable();
        let mut out: Vec<(u64, u64)> = Vec::new();
        for (a, b) in v {
            match out.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => out.push((a, b)),
            }
        }
        out
    }

    pub fn total_ns(&self) -> u64 {
        self.merged().iter().map(|(a, b)| b - a).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.intervals.is_empty()
    }
}

/// Gap-free rows with their start time, as the pipeline delivers them.
#[derive(Debug, Clone, Default)]
pub struct TimedSegment {
    pub first_ns: u64,
    /// Row-major interleaved.
    pub rows: Vec<f64>,
}

/// Builds a record from gap-free timed segments at `fs`: drops the first
/// `skip_s` of each segment and every row inside an exclusion, splitting the
/// segment there.
pub fn record_from_segments(
    fs: f64,
    channels: Vec<String>,
    segments: &[TimedSegment],
    skip_s: f64,
    exclude: &Exclusions,
) -> Result<Record, OmaError> {
    let l = channels.len();
    let mut rec = Record::new(fs, channels)?;
    let cuts = exclude.merged();
    let skip = (skip_s * fs).ceil() as usize;
    for s in segments {
        if !s.rows.len().is_multiple_of(l.max(1)) {
            return Err(OmaError::RaggedData {
                len: s.rows.len(),
                channels: l,
            });
        }
        let n = s.rows.len() / l;
        let mut start = None::<usize>;
        for k in skip..=n {
            let inside = k < n && {
                let t = s.first_ns + (k as f64 * 1e9 / fs).round() as u64;
                cuts.iter().any(|&(a, b)| t >= a && t < b)
            };
            let keep = k < n && !inside;
            match (keep, start) {
                (true, None) => start = Some(k),
                (false, Some(a)) => {
                    rec.push_segment_interleaved(&s.rows[a * l..k * l])?;
                    start = None;
                }
                _ => {}
            }
        }
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detrend_removes_offset_and_slope_only() {
        let mut x: Vec<f64> = (0..200)
            .map(|k| 0.03 + 1e-4 * k as f64 + (0.3 * k as f64).sin())
            .collect();
        let pure: Vec<f64> = (0..200).map(|k| (0.3 * k as f64).sin()).collect();
        detrend_in_place(&mut x);
        // The sine's own projection on the line is small but not zero: compare
        // with the detrended sine.
        let mut p = pure.clone();
        detrend_in_place(&mut p);
        for (a, b) in x.iter().zip(&p) {
            assert!((a - b).abs() < 1e-12);
        }
        let mean = x.iter().sum::<f64>() / 200.0;
        assert!(mean.abs() < 1e-12);
        let slope: f64 = x
            .iter()
            .enumerate()
            .map(|(k, v)| (k as f64 - 99.5) * v)
            .sum();
        assert!(slope.abs() < 1e-9);
    }

    fn clipped_sine(level: f32, n: usize) -> Vec<f32> {
        (0..n)
            .map(|k| (0.02 * (k as f32 * 0.05).sin() + 0.01).clamp(-level, level))
            .collect()
    }

    /// The row scan of finite blocks finds what the sample-by-sample scan
    /// finds: runs at both rails, plateaus inside the range, a new extreme
    /// that outdates earlier runs, whatever the blocks.
    #[test]
    fn the_row_scan_finds_what_the_sample_scan_finds() {
        let (l, n) = (3, 3000);
        let data: Vec<f32> = (0..n * l)
            .map(|i| {
                let (k, c) = (i / l, i % l);
                let x = (0.9 * ((k * (c + 1)) as f32 * 0.01).sin()).clamp(-0.6, 0.7);
                let x = if (k / 40) % 7 == 3 {
                    (x * 8.0).round() / 8.0
                } else {
                    x
                };
                if k > 2000 && c == 1 {
                    x * 1.5
                } else {
                    x
                }
            })
            .collect();
        let scan = |block: usize, each: bool| {
            let mut s = ClipScan::new(l, 3);
            for (j, b) in data.chunks(block * l).enumerate() {
                let t0 = (j * block) as u64 * 100;
                if each {
                    s.push_each(t0, 100, b);
                } else {
                    s.push_finite(t0, 100, b);
                }
            }
            format!("{:?}", s.finish(100))
        };
        let want = scan(n, true);
        assert!(want.matches("ClipRun").count() > 10, "{want}");
        for block in [1, 7, 256, n] {
            assert_eq!(scan(block, false), want, "block {block}");
        }
    }

    #[test]
    fn clip_scan_finds_runs_at_the_rail_and_not_crests() {
        // One channel clipped at +-0.015 (the +0.01 offset makes only the top
        // reach it), one unclipped: a crest sampled finely never repeats.
        let a = clipped_sine(0.015, 2000);
        let b: Vec<f32> = (0..2000).map(|k| 0.02 * (k as f32 * 0.05).sin()).collect();
        let data: Vec<f32> = a.iter().zip(&b).flat_map(|(x, y)| [*x, *y]).collect();
        let mut scan = ClipScan::new(2, 3);
        // In blocks of 256 rows so that runs cross block edges.
        for (k, chunk) in data.chunks(512).enumerate() {
            scan.push(k as u64 * 256 * 1000, 1000, chunk);
        }
        let runs = scan.finish(1000);
        assert!(runs[1].is_empty(), "{:?}", runs[1]);
        // sin > 0.25 once a period of 2 pi / 0.05 = 125.7 samples: 15-16 periods.
        assert!((15..=16).contains(&runs[0].len()), "{:?}", runs[0]);
        for r in &runs[0] {
            assert_eq!(r.value, 0.015);
            // Duration of sin(x) > 0.25 per period: (pi - 2 asin 0.25) / 0.05 = 52 samples.
            assert!((50..=54).contains(&r.samples), "{r:?}");
            assert_eq!(r.end_ns - r.first_ns, r.samples as u64 * 1000);
        }
    }

    #[test]
    fn record_from_segments_skips_the_start_and_cuts_exclusions() {
        let fs = 100.0;
        let rows: Vec<f64> = (0..1000).flat_map(|k| [k as f64, -(k as f64)]).collect();
        let seg = TimedSegment {
            first_ns: 1_000_000_000,
            rows,
        };
        let mut ex = Exclusions::default();
        // Rows 300..400 (t = 4 s .. 5 s) and an overlapping 4.5..5.5 s.
        ex.add(4_000_000_000, 5_000_000_000);
        ex.add(4_500_000_000, 5_500_000_000);
        assert_eq!(ex.merged(), vec![(4_000_000_000, 5_500_000_000)]);
        let r = record_from_segments(fs, vec!["a".into(), "b".into()], &[seg], 0.5, &ex).unwrap();
        assert_eq!(r.n_segments(), 2);
        // 50 skipped at the start, 150 cut: 50..300 and 450..1000.
        let s0 = r.segment(0).unwrap();
        assert_eq!(s0.len(), 2 * 250);
        assert_eq!((s0[0], s0[249]), (50.0, 299.0));
        let s1 = r.segment(1).unwrap();
        assert_eq!(s1.len(), 2 * 550);
        assert_eq!((s1[0], s1[550]), (450.0, -450.0));
        assert_eq!(r.n_samples(), 800);
    }

    #[test]
    fn without_channel_keeps_the_others() {
        let r = Record::from_interleaved(
            10.0,
            vec!["a".into(), "b".into(), "c".into()],
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        )
        .unwrap();
        let w = r.without_channel(1).unwrap();
        assert_eq!(w.channels(), &["a".to_string(), "c".to_string()]);
        assert_eq!(w.segment(0).unwrap(), &[1.0, 4.0, 3.0, 6.0]);
        assert!(Record::from_interleaved(10.0, vec!["a".into()], &[1.0])
            .unwrap()
            .without_channel(0)
            .is_none());
    }
}
