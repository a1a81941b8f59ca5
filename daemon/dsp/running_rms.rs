//! ISO 2631-1 running RMS with linear integration (the basis of MTVV),
//! peak and MTVV trackers.
//!
//! a_rms(t) = sqrt(1/tau * integral_{t-tau}^{t} a^2 dt), tau = 1 s, evaluated
//! at every sample as sqrt(sum of the last W squares / W), W = round(tau fs)
//! (the rectangle rule of the integral: dt = 1/fs, tau = W/fs).
//!
//! Start-up: before W samples have been seen, the sum runs over the samples
//! available and is still divided by W. That is the ISO integral for a signal
//! that is zero before t = 0 (zero-padded history), so the running RMS ramps
//! up over the first tau and never overstates a short start.
//!
//! Drift: the running sum is updated as `sum += x^2 - oldest^2`, and every W
//! samples (each time the ring wraps) it is recomputed exactly from the ring.
//! Rounding therefore never accumulates beyond one window: the error is at
//! most about W * eps * (largest square in the last 2 W samples), whatever the
//! stream length. Negative round-off is clamped to 0.
//!
//! MTVV is the maximum of the running RMS; it is tracked on the mean square
//! (monotonic in the RMS) so that no square root is taken per sample.

use super::sos_filter::Sample;
use super::{check_fs, check_shape, DspError};

fn window_len(window_s: f64, fs: f64) -> Result<usize, DspError> {
    check_fs(fs)?;
    if !(window_s.is_finite() && window_s > 0.0) {
        return Err(DspError::Parameter(format!(
            "RMS window must be > 0 s, got {window_s}"
        )));
    }
    let w = (window_s * fs).round();
    if !(1.0..=1e9).contains(&w) {
        return Err(DspError::Parameter(format!("RMS window of {w} samples")));
    }
    Ok(w as usize)
}

/// Maximum |a| seen since the last reset and the sample at which it occurred.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Peak {
    value: f64,
    at: Option<u64>,
}

impl Peak {
    pub fn new() -> Peak {
        Peak::default()
    }

    /// Offers sample `x` taken at sample index `index`; the first occurrence
    /// of the maximum is kept.
    #[inline(always)]
    pub fn update(&mut self, x: f64, index: u64) {
        let a = x.abs();
        if a > self.value || self.at.is_none() {
            self.value = a;
            self.at = Some(index);
        }
    }

    /// Max |a| (0 before any sample).
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Sample index (counted from the owner's start / reset) of the maximum.
    pub fn at_sample(&self) -> Option<u64> {
        self.at
    }

    pub fn at_seconds(&self, fs: f64) -> Option<f64> {
        self.at.map(|k| k as f64 / fs)
    }

    pub fn reset(&mut self) {
        *self = Peak::default();
    }
}

/// Maximum of the running RMS (MTVV, ISO 2631-1) and when it occurred.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mtvv {
    max_mean_square: f64,
    at: Option<u64>,
}

impl Mtvv {
    pub fn new() -> Mtvv {
        Mtvv::default()
    }

    /// Offers a running mean square (RMS^2) at sample `index`.
    #[inline(always)]
    pub fn update_mean_square(&mut self, ms: f64, index: u64) {
        if ms > self.max_mean_square || self.at.is_none() {
            self.max_mean_square = ms;
            self.at = Some(index);
        }
    }

    pub fn update_rms(&mut self, rms: f64, index: u64) {
        self.update_mean_square(rms * rms, index);
    }

    /// MTVV in the signal's unit (0 before any sample).
    pub fn value(&self) -> f64 {
        self.max_mean_square.sqrt()
    }

    /// Sample index at which the running RMS window ending there was largest.
    pub fn at_sample(&self) -> Option<u64> {
        self.at
    }

    pub fn at_seconds(&self, fs: f64) -> Option<f64> {
        self.at.map(|k| k as f64 / fs)
    }

    pub fn reset(&mut self) {
        *self = Mtvv::default();
    }
}

/// Single-channel running RMS.
#[derive(Debug, Clone)]
pub struct RunningRms {
    ring: Vec<f64>,
    inv_w: f64,
    pos: usize,
    sum: f64,
}

impl RunningRms {
    pub fn new(window_s: f64, fs: f64) -> Result<RunningRms, DspError> {
        let w = window_len(window_s, fs)?;
        Ok(RunningRms {
            ring: vec![0.0; w],
            inv_w: 1.0 / w as f64,
            pos: 0,
            sum: 0.0,
        })
    }

    /// Window length W in samples.
    pub fn window_len(&self) -> usize {
        self.ring.len()
    }

    /// Adds one sample; returns the running RMS ending at it.
    #[inline]
    pub fn push(&mut self, x: f64) -> f64 {
        let sq = x * x;
        self.sum += sq - self.ring[self.pos];
        self.ring[self.pos] = sq;
        self.pos += 1;
        if self.pos == self.ring.len() {
            self.pos = 0;
            self.sum = self.ring.iter().sum();
        }
        self.rms()
    }

    pub fn mean_square(&self) -> f64 {
        (self.sum * self.inv_w).max(0.0)
    }

    pub fn rms(&self) -> f64 {
        self.mean_square().sqrt()
    }

    pub fn reset(&mut self) {
        self.ring.iter_mut().for_each(|v| *v = 0.0);
        self.pos = 0;
        self.sum = 0.0;
    }
}

/// Running RMS, peak and MTVV of every channel of an interleaved stream.
#[derive(Debug, Clone)]
pub struct RunningRmsBank {
    n_channels: usize,
    fs: f64,
    window: usize,
    inv_w: f64,
    /// Squares, row-major `ring[pos * n_channels + c]`, so one sample row is
    /// one contiguous read-modify-write.
    ring: Vec<f64>,
    pos: usize,
    sums: Vec<f64>,
    seen: u64,
    // Peak and MTVV trackers by field, one value per channel, so that the
    // row update is a vector loop; `tracking` is false until the first row
    // after a tracker reset (every channel gets its first value together).
    peak_val: Vec<f64>,
    peak_at: Vec<u64>,
    ms_max: Vec<f64>,
    ms_at: Vec<u64>,
    tracking: bool,
}

impl RunningRmsBank {
    pub fn new(n_channels: usize, window_s: f64, fs: f64) -> Result<RunningRmsBank, DspError> {
        if n_channels == 0 {
            return Err(DspError::NoChannels);
        }
        let w = window_len(window_s, fs)?;
        Ok(RunningRmsBank {
            n_channels,
            fs,
            window: w,
            inv_w: 1.0 / w as f64,
            ring: vec![0.0; w * n_channels],
            pos: 0,
            sums: vec![0.0; n_channels],
            seen: 0,
            peak_val: vec![0.0; n_channels],
            peak_at: vec![0; n_channels],
            ms_max: vec![0.0; n_channels],
            ms_at: vec![0; n_channels],
            tracking: false,
        })
    }

    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    pub fn window_len(&self) -> usize {
        self.window
    }

    /// Samples (rows) seen since construction or [`Self::reset`]; peak and
    /// MTVV sample indices count from the same origin.
    pub fn samples_seen(&self) -> u64 {
        self.seen
    }

    /// Feeds an interleaved block (f32 or f64).
    pub fn process<T: Sample>(&mut self, data: &[T]) -> Result<(), DspError> {
        check_shape(data.len(), self.n_channels)?;
        for row in data.chunks_exact(self.n_channels) {
            self.push_row(row);
        }
        Ok(())
    }

    /// One row: every channel's square enters its window, trackers updated
    /// (`Peak::update`, `Mtvv::update_mean_square`, channel by channel).
    #[inline(always)]
    pub(crate) fn push_row<T: Sample>(&mut self, row: &[T]) {
        let idx = self.seen;
        let n = self.n_channels;
        let inv_w = self.inv_w;
        let first = !self.tracking;
        let row = &row[..n];
        let slot = &mut self.ring[self.pos * n..self.pos * n + n];
        let (sums, pv, pa) = (
            &mut self.sums[..n],
            &mut self.peak_val[..n],
            &mut self.peak_at[..n],
        );
        let (mv, ma) = (&mut self.ms_max[..n], &mut self.ms_at[..n]);
        // The window sums for every channel, and whether any tracker moves:
        // rarely, once the first seconds are seen, so the updates below are
        // a branch taken now and then (a vector loop storing a select into
        // the trackers becomes masked stores, which are slow).
        let mut moves = first;
        for c in 0..n {
            let x = row[c].to_f64();
            let sq = x * x;
            let sum = sums[c] + (sq - slot[c]);
            sums[c] = sum;
            slot[c] = sq;
            moves |= (x.abs() > pv[c]) | (sum * inv_w > mv[c]);
        }
        if moves {
            for c in 0..n {
                let a = row[c].to_f64().abs();
                if a > pv[c] || first {
                    pv[c] = a;
                    pa[c] = idx;
                }
                let ms = sums[c] * inv_w;
                if ms > mv[c] || first {
                    mv[c] = ms;
                    ma[c] = idx;
                }
            }
        }
        self.tracking = true;
        self.seen += 1;
        self.pos += 1;
        if self.pos == self.window {
            self.pos = 0;
            self.resum();
        }
    }

    /// `acc[c]` = max(`acc[c]`, [`Self::mean_square`]`(c)`) for every channel.
    #[inline(always)]
    pub(crate) fn max_mean_square_into(&self, acc: &mut [f64]) {
        for (m, s) in acc.iter_mut().zip(&self.sums) {
            *m = m.max((s * self.inv_w).max(0.0));
        }
    }

    /// Exact recomputation of every channel's window sum from the ring.
    fn resum(&mut self) {
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        for row in self.ring.chunks_exact(self.n_channels) {
            for (s, v) in self.sums.iter_mut().zip(row) {
                *s += v;
            }
        }
    }

    pub fn mean_square(&self, c: usize) -> f64 {
        self.sums.get(c).map_or(0.0, |s| (s * self.inv_w).max(0.0))
    }

    /// Current running RMS of channel `c` (0 for an unknown channel).
    pub fn rms(&self, c: usize) -> f64 {
        self.mean_square(c).sqrt()
    }

    /// Writes every channel's current running RMS into `out`.
    pub fn rms_into(&self, out: &mut [f64]) {
        for (o, s) in out.iter_mut().zip(&self.sums) {
            *o = (s * self.inv_w).max(0.0).sqrt();
        }
    }

    pub fn peak(&self, c: usize) -> Option<Peak> {
        (c < self.n_channels).then(|| Peak {
            value: self.peak_val[c],
            at: self.tracking.then_some(self.peak_at[c]),
        })
    }

    pub fn mtvv(&self, c: usize) -> Option<Mtvv> {
        (c < self.n_channels).then(|| Mtvv {
            max_mean_square: self.ms_max[c],
            at: self.tracking.then_some(self.ms_at[c]),
        })
    }

    pub fn sample_rate_hz(&self) -> f64 {
        self.fs
    }

    /// Clears peak and MTVV (e.g. at the start of a walking trial) but keeps
    /// the running window, which is physical history.
    pub fn reset_trackers(&mut self) {
        self.peak_val.iter_mut().for_each(|v| *v = 0.0);
        self.ms_max.iter_mut().for_each(|v| *v = 0.0);
        self.tracking = false;
    }

    /// Forgets everything: window, trackers and the sample counter.
    pub fn reset(&mut self) {
        self.ring.iter_mut().for_each(|v| *v = 0.0);
        self.sums.iter_mut().for_each(|v| *v = 0.0);
        self.pos = 0;
        self.seen = 0;
        self.reset_trackers();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::testutil::chunks;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    /// Oracle: the zero-padded window sum recomputed from scratch.
    fn direct_ms(x: &[f64], k: usize, w: usize) -> f64 {
        let lo = (k + 1).saturating_sub(w);
        x[lo..=k].iter().map(|v| v * v).sum::<f64>() / w as f64
    }

    #[test]
    fn sine_with_whole_periods_gives_amplitude_over_sqrt2() {
        let fs = 5120.0;
        let a = 1.3;
        let mut r = RunningRms::new(1.0, fs).unwrap();
        // 5 Hz: exactly 5 periods per 1 s window, so after the first second
        // the window mean of sin^2 is exactly 1/2.
        let x: Vec<f64> = (0..3 * 5120)
            .map(|k| a * (2.0 * PI * 5.0 * k as f64 / fs).sin())
            .collect();
        for (k, &v) in x.iter().enumerate() {
            let rms = r.push(v);
            if k >= 5120 {
                assert!((rms - a / 2f64.sqrt()).abs() < 1e-12, "k={k}: {rms}");
            }
        }
    }

    #[test]
    fn sine_with_fractional_periods_stays_within_derived_bound() {
        // Over a window of T = 1 s the mean of sin^2(w t + p) is
        // 1/2 - sin(w T) cos(2 w t_c + ..) / (2 w T): the deviation from 1/2
        // is at most |sin(w T)| / (2 w T). For 7.66 Hz: |sin(2 pi 7.66)| /
        // (4 pi 7.66) = 0.00929, i.e. RMS = A / sqrt(2) * sqrt(1 +- 2 * 0.00929).
        let fs = 5120.0;
        let f = 7.66;
        let mut r = RunningRms::new(1.0, fs).unwrap();
        let w = 2.0 * PI * f;
        let dev = (w * 1.0).sin().abs() / (2.0 * w * 1.0);
        let (lo, hi) = ((0.5 - dev).sqrt(), (0.5 + dev).sqrt());
        let (mut min, mut max) = (f64::INFINITY, 0.0f64);
        for k in 0..4 * 5120 {
            let rms = r.push((w * k as f64 / fs).sin());
            if k >= 5120 {
                min = min.min(rms);
                max = max.max(rms);
            }
        }
        // Rectangle-rule slack 1e-6 on top of the continuous bound.
        assert!(
            min >= lo - 1e-6 && max <= hi + 1e-6,
            "{min}..{max} outside {lo}..{hi}"
        );
        // The bound is tight: the ripple really reaches most of it.
        assert!(
            max - min > 0.8 * (hi - lo),
            "ripple {} vs bound {}",
            max - min,
            hi - lo
        );
    }

    #[test]
    fn step_ramps_linearly_then_holds_and_startup_is_zero_padded() {
        let fs = 100.0;
        let mut bank = RunningRmsBank::new(1, 1.0, fs).unwrap();
        // Zero for 50 samples, then 2.0: mean square ramps as 4 n / 100.
        let x: Vec<f64> = (0..300).map(|k| if k < 50 { 0.0 } else { 2.0 }).collect();
        for (k, v) in x.iter().enumerate() {
            bank.process(&[*v]).unwrap();
            let n_on = (k + 1).saturating_sub(50).min(100) as f64;
            let want = (4.0 * n_on / 100.0).sqrt();
            assert!(
                (bank.rms(0) - want).abs() < 1e-12,
                "k={k}: {} vs {want}",
                bank.rms(0)
            );
        }
        assert_eq!(bank.peak(0).unwrap().value(), 2.0);
        assert_eq!(bank.peak(0).unwrap().at_sample(), Some(50));
        assert!((bank.mtvv(0).unwrap().value() - 2.0).abs() < 1e-12);
        // First sample at which the window is full of 2.0: index 149.
        assert_eq!(bank.mtvv(0).unwrap().at_sample(), Some(149));
        assert_eq!(bank.mtvv(0).unwrap().at_seconds(fs), Some(1.49));
        bank.reset_trackers();
        assert_eq!(bank.peak(0).unwrap().at_sample(), None);
        assert!(
            (bank.rms(0) - 2.0).abs() < 1e-12,
            "window survives a tracker reset"
        );
        bank.reset();
        assert_eq!((bank.rms(0), bank.samples_seen()), (0.0, 0));
    }

    #[test]
    fn long_stream_does_not_drift_from_direct_recomputation() {
        // 1.2 M samples (1200 windows) of noise whose amplitude jumps between
        // 1e-3 and 1 (60 dB) every 1.7 windows: a loud window followed by a
        // quiet one is where a running sum loses the quiet part.
        let fs = 1000.0;
        let w = 1000;
        let n = 1_200_000;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let x: Vec<f64> = (0..n)
            .map(|k| {
                let loud = (k / 1700) % 2 == 0;
                let a = if loud { 1.0 } else { 1e-3 };
                a * (rng.random::<f64>() * 2.0 - 1.0)
            })
            .collect();
        let mut r = RunningRms::new(1.0, fs).unwrap();
        let mut bank = RunningRmsBank::new(1, 1.0, fs).unwrap();
        let mut worst = 0.0f64;
        for (k, &v) in x.iter().enumerate() {
            r.push(v);
            bank.process(&[v]).unwrap();
            if k % 997 == 0 || (k > n - 3000 && k % 10 == 0) {
                let want = direct_ms(&x, k, w);
                let got = r.mean_square();
                worst = worst.max(((got - want) / want).abs());
                assert_eq!(got, bank.mean_square(0));
            }
        }
        // Bound from the module doc: W eps (1.0 / 1e-6) ~ 2e-7 relative on a
        // quiet window right after a loud one; in practice far smaller.
        assert!(worst < 1e-7, "worst relative error {worst}");
    }

    #[test]
    fn bank_is_block_size_invariant() {
        let n_ch = 3;
        let n = 3000;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let x: Vec<f32> = (0..n * n_ch).map(|_| rng.random::<f32>() - 0.5).collect();
        let mut reference: Option<(Vec<f64>, Vec<Peak>, Vec<Mtvv>)> = None;
        for block in [1usize, 7, 256, n] {
            let mut b = RunningRmsBank::new(n_ch, 0.2, 5120.0).unwrap();
            for r in chunks(n, block) {
                b.process(&x[r.start * n_ch..r.end * n_ch]).unwrap();
            }
            let mut rms = vec![0.0; n_ch];
            b.rms_into(&mut rms);
            let peaks = (0..n_ch).map(|c| b.peak(c).unwrap()).collect();
            let mtvv = (0..n_ch).map(|c| b.mtvv(c).unwrap()).collect();
            let got = (rms, peaks, mtvv);
            match &reference {
                None => reference = Some(got),
                Some(want) => assert_eq!(&got, want, "block {block}"),
            }
        }
        // Peak index agrees with a direct search.
        let (_, peaks, _) = reference.unwrap();
        let (k, v) = (0..n)
            .map(|k| (k, x[k * n_ch + 1].abs()))
            .fold((0, 0.0f32), |m, e| if e.1 > m.1 { e } else { m });
        assert_eq!(peaks[1].at_sample(), Some(k as u64));
        assert_eq!(peaks[1].value(), v as f64);
    }

    #[test]
    fn bad_windows_are_errors() {
        assert!(RunningRms::new(0.0, 100.0).is_err());
        assert!(RunningRms::new(1.0, 0.0).is_err());
        assert!(RunningRmsBank::new(0, 1.0, 100.0).is_err());
        let mut b = RunningRmsBank::new(2, 1.0, 100.0).unwrap();
        assert!(b.process(&[1.0f32]).is_err());
    }
}
