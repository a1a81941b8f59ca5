//! The per-stream signal chain the daemon runs on every block.
//!
//! Two branches from the same raw input, because the two consumers want
//! different things (paper sec. 3.2 and 3.3):
//! - comfort: band-pass 1-10 Hz (Butterworth, order 4 per edge = 8 poles by
//!   default), then 1 s running RMS at every sample, peak |a| and MTVV;
//! - OMA: the RAW signal low-passed and decimated by 64 (5120 -> 80 Hz, flat
//!   to 20 Hz; see [`crate::dsp::decimate`] for the measured attenuation).
//!   Band-passing before OMA would distort modes 2 and 3 (10.96, 15.01 Hz).
//!
//! Everything is block-size invariant; [`SignalChain::reset`] zeroes all
//! state so nothing is spliced across a data gap.

use super::butterworth::{butter, BandKind, Sos};
use super::decimate::PIECE_ROWS;
use super::decimate::{Decimator, DecimatorDesign};
use super::running_rms::{Mtvv, Peak, RunningRmsBank};
use super::sos_filter::{fill_padded, padded, FilterBank};
use super::weighting::Weighting;
use super::{check_fs, check_shape, DspError};
use crate::block::AccelBlock;

#[derive(Debug, Clone, PartialEq)]
pub struct ChainConfig {
    pub sample_rate_hz: f64,
    pub n_channels: usize,
    /// Comfort band-pass -3 dB edges.
    pub band_low_hz: f64,
    pub band_high_hz: f64,
    /// Prototype order, scipy's convention: order N gives 2N poles.
    pub band_order: usize,
    /// ISO 2631-1 running RMS integration time tau.
    pub rms_window_s: f64,
    /// Spacing of the running-RMS samples reported in [`ChainOutput::rms_ticks`].
    pub rms_report_interval_s: f64,
    pub decimation_factor: usize,
    pub decimator: DecimatorDesign,
    /// Run the comfort branch (band-pass, running RMS, peak, MTVV). Off, the
    /// chain only decimates: `rms`, `block_peak` stay zero, no RMS ticks.
    pub comfort: bool,
    /// The frequency weighting of each channel for the weighted running RMS
    /// beside the band-passed one (ISO 2631-1 Wk / Wd, BS 6841 Wb); empty:
    /// none. Needs the comfort branch and a rate of at least
    /// [`super::weighting::MIN_RATE_HZ`].
    pub weightings: Vec<Weighting>,
}

impl ChainConfig {
    /// The paper's processing for `n_channels` at 5120 Hz: band-pass 1-10 Hz
    /// order 4, 1 s RMS reported every 0.1 s, decimation by 64.
    pub fn new(n_channels: usize) -> ChainConfig {
        ChainConfig {
            sample_rate_hz: 5120.0,
            n_channels,
            band_low_hz: 1.0,
            band_high_hz: 10.0,
            band_order: 4,
            rms_window_s: 1.0,
            rms_report_interval_s: 0.1,
            decimation_factor: 64,
            decimator: DecimatorDesign::default(),
            comfort: true,
            weightings: Vec::new(),
        }
    }
}

/// What one call of [`SignalChain::process`] produced. Reuse one value across
/// calls: the chain clears it and refills it, growing buffers only when a
/// block is larger than any before.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChainOutput {
    pub n_channels: usize,
    /// Index (since the last reset, at the input rate) of the block's first sample.
    pub first_sample_index: u64,
    /// Band-passed running RMS of each channel at the block's last sample.
    pub rms: Vec<f64>,
    /// Max |band-passed a| of each channel within this block.
    pub block_peak: Vec<f64>,
    /// Decimated raw signal, interleaved rows of `n_channels`.
    pub decimated: Vec<f64>,
    /// For each decimated row, the offset in this block of the input sample it
    /// stands for (use `AccelBlock::sample_time_ns`).
    pub decimated_offsets: Vec<usize>,
    /// Index (since reset, at the output rate) of the first decimated row.
    pub decimated_first_index: u64,
    /// Running RMS every report interval, interleaved rows of `n_channels`.
    pub rms_ticks: Vec<f64>,
    /// For each RMS row, the block offset of the sample ending its window.
    pub rms_tick_offsets: Vec<usize>,
    /// For each RMS row, the largest running RMS of each channel since the
    /// previous row (so that MTVV over any run of intervals is exact).
    pub rms_tick_max: Vec<f64>,
    /// For each RMS row, the largest |band-passed a| since the previous row.
    pub abs_tick_max: Vec<f64>,
    /// With weightings: the weighted running RMS at each RMS row, and its
    /// largest value since the previous row (rows as `rms_ticks`).
    pub weighted_ticks: Vec<f64>,
    pub weighted_tick_max: Vec<f64>,
    /// With weightings: the sum of the weighted a^4 dt per channel since
    /// the last reset (the vibration dose value is its fourth root), summed
    /// sample by sample so that it is the same whatever the blocks.
    pub weighted_fourth: Vec<f64>,
}

impl ChainOutput {
    pub fn new() -> ChainOutput {
        ChainOutput::default()
    }

    pub fn n_decimated(&self) -> usize {
        self.decimated_offsets.len()
    }

    pub fn n_rms_ticks(&self) -> usize {
        self.rms_tick_offsets.len()
    }
}

/// Band-pass + running RMS / peak / MTVV, and anti-alias + decimation, for
/// one stream of interleaved blocks.
#[derive(Debug, Clone)]
pub struct SignalChain {
    cfg: ChainConfig,
    band_sos: Sos,
    bandpass: FilterBank,
    rms: RunningRmsBank,
    decimator: Decimator,
    report_every: usize,
    report_phase: usize,
    seen: u64,
    /// The piece being processed as padded f64 rows: raw, and band-passed.
    raw: Vec<f64>,
    bp: Vec<f64>,
    // Maxima of mean square and |a| since the last report tick, per channel.
    iv_ms: Vec<f64>,
    iv_abs: Vec<f64>,
    weighted: Option<Weighted>,
}

/// The weighted branch: one filter bank per weighting in use (over all
/// channels: the common case is one), each channel's RMS taken from its own.
#[derive(Debug, Clone)]
struct Weighted {
    banks: Vec<FilterBank>,
    /// Channel -> its bank.
    bank_of: Vec<usize>,
    rms: RunningRmsBank,
    /// Each bank's output for the piece (padded rows).
    out: Vec<Vec<f64>>,
    row: Vec<f64>,
    iv_ms: Vec<f64>,
    fourth: Vec<f64>,
    dt: f64,
}

impl SignalChain {
    pub fn new(cfg: &ChainConfig) -> Result<SignalChain, DspError> {
        check_fs(cfg.sample_rate_hz)?;
        if cfg.n_channels == 0 {
            return Err(DspError::NoChannels);
        }
        let fs = cfg.sample_rate_hz;
        let band_sos = butter(
            cfg.band_order,
            BandKind::BandPass(cfg.band_low_hz, cfg.band_high_hz),
            fs,
        )?;
        let bandpass = FilterBank::new(&band_sos, cfg.n_channels)?;
        let rms = RunningRmsBank::new(cfg.n_channels, cfg.rms_window_s, fs)?;
        let decimator =
            Decimator::with_design(fs, cfg.decimation_factor, cfg.n_channels, &cfg.decimator)?;
        let weighted = if cfg.comfort && !cfg.weightings.is_empty() {
            if cfg.weightings.len() != cfg.n_channels {
                return Err(DspError::Parameter(format!(
                    "{} weightings for {} channels",
                    cfg.weightings.len(),
                    cfg.n_channels
                )));
            }
            let mut kinds: Vec<Weighting> = Vec::new();
            let bank_of = cfg
                .weightings
                .iter()
                .map(|w| match kinds.iter().position(|k| k == w) {
                    Some(i) => i,
                    None => {
                        kinds.push(*w);
                        kinds.len() - 1
                    }
                })
                .collect();
            let banks = kinds
                .iter()
                .map(|w| FilterBank::new(&w.sos(fs)?, cfg.n_channels))
                .collect::<Result<Vec<_>, _>>()?;
            Some(Weighted {
                out: vec![Vec::new(); banks.len()],
                banks,
                bank_of,
                rms: RunningRmsBank::new(cfg.n_channels, cfg.rms_window_s, fs)?,
                row: vec![0.0; cfg.n_channels],
                iv_ms: vec![0.0; cfg.n_channels],
                fourth: vec![0.0; cfg.n_channels],
                dt: 1.0 / fs,
            })
        } else {
            None
        };
        let every = (cfg.rms_report_interval_s * fs).round();
        if !(1.0..1e12).contains(&every) {
            return Err(DspError::Parameter(format!(
                "RMS report interval {} s",
                cfg.rms_report_interval_s
            )));
        }
        Ok(SignalChain {
            cfg: cfg.clone(),
            band_sos,
            bandpass,
            rms,
            decimator,
            report_every: every as usize,
            report_phase: 0,
            seen: 0,
            raw: Vec::new(),
            bp: Vec::new(),
            iv_ms: vec![0.0; cfg.n_channels],
            iv_abs: vec![0.0; cfg.n_channels],
            weighted,
        })
    }

    pub fn config(&self) -> &ChainConfig {
        &self.cfg
    }

    pub fn bandpass_sos(&self) -> &Sos {
        &self.band_sos
    }

    pub fn decimator(&self) -> &Decimator {
        &self.decimator
    }

    pub fn fs_out(&self) -> f64 {
        self.decimator.fs_out()
    }

    /// Samples in one RMS report interval.
    pub fn report_every(&self) -> usize {
        self.report_every
    }

    /// Input samples (rows) processed since construction / reset.
    pub fn samples_seen(&self) -> u64 {
        self.seen
    }

    /// Peak |band-passed a| of channel `c` since the last tracker reset; its
    /// `at_sample` counts input samples since the last [`Self::reset`].
    pub fn peak(&self, c: usize) -> Option<Peak> {
        self.rms.peak(c)
    }

    /// MTVV (max of the 1 s running RMS) of channel `c` since the last
    /// tracker reset.
    pub fn mtvv(&self, c: usize) -> Option<Mtvv> {
        self.rms.mtvv(c)
    }

    /// Current running RMS of channel `c`.
    pub fn rms(&self, c: usize) -> f64 {
        self.rms.rms(c)
    }

    /// Restart peak / MTVV (e.g. per walking trial); filters keep running.
    pub fn reset_trackers(&mut self) {
        self.rms.reset_trackers();
    }

    /// Forget all state (after a data gap): filters, RMS window, trackers,
    /// decimation and report counters, sample counter.
    pub fn reset(&mut self) {
        self.bandpass.reset();
        self.rms.reset();
        self.decimator.reset();
        self.report_phase = 0;
        self.seen = 0;
        self.iv_ms.iter_mut().for_each(|v| *v = 0.0);
        self.iv_abs.iter_mut().for_each(|v| *v = 0.0);
        if let Some(w) = self.weighted.as_mut() {
            w.banks.iter_mut().for_each(FilterBank::reset);
            w.rms.reset();
            w.iv_ms.iter_mut().for_each(|v| *v = 0.0);
            w.fourth.iter_mut().for_each(|v| *v = 0.0);
        }
    }

    /// Whether the chain computes the weighted running RMS.
    pub fn is_weighted(&self) -> bool {
        self.weighted.is_some()
    }

    /// Processes an interleaved block of `n_channels` columns into `out`.
    pub fn process(&mut self, data: &[f32], out: &mut ChainOutput) -> Result<(), DspError> {
        check_shape(data.len(), self.cfg.n_channels)?;
        let n = self.cfg.n_channels;
        out.n_channels = n;
        out.first_sample_index = self.seen;
        out.decimated_first_index = self.decimator.emitted();
        out.decimated.clear();
        out.decimated_offsets.clear();
        out.rms_ticks.clear();
        out.rms_tick_offsets.clear();
        out.rms_tick_max.clear();
        out.abs_tick_max.clear();
        out.block_peak.clear();
        out.block_peak.resize(n, 0.0);
        out.rms.resize(n, 0.0);
        out.weighted_ticks.clear();
        out.weighted_tick_max.clear();
        out.weighted_fourth.clear();

        let (mut raw, mut bp) = (std::mem::take(&mut self.raw), std::mem::take(&mut self.bp));
        for (i, piece) in data.chunks(PIECE_ROWS * n).enumerate() {
            let k0 = i * PIECE_ROWS;
            fill_padded(piece, n, &mut raw);
            if self.cfg.comfort {
                bp.resize(raw.len(), 0.0);
                self.bandpass.process_padded_into(&raw, &mut bp);
                if let Some(w) = self.weighted.as_mut() {
                    for (bank, o) in w.banks.iter_mut().zip(w.out.iter_mut()) {
                        o.resize(raw.len(), 0.0);
                        bank.process_padded_into(&raw, o);
                    }
                }
                self.comfort_rows(&bp, k0, out);
            }
            self.decimator.process_padded(
                &mut raw,
                k0,
                &mut out.decimated,
                &mut out.decimated_offsets,
            );
        }
        self.raw = raw;
        self.bp = bp;
        self.seen += (data.len() / n) as u64;
        if self.cfg.comfort {
            self.rms.rms_into(&mut out.rms);
        }
        if let Some(w) = &self.weighted {
            out.weighted_fourth.extend_from_slice(&w.fourth);
        }
        Ok(())
    }

    /// Band-passed padded rows, the first at block offset `k0`: the row
    /// loop compiled for AVX2 when the CPU has it (the per-channel updates
    /// are vector loops), for the baseline target otherwise; the same
    /// operations either way.
    fn comfort_rows(&mut self, bp: &[f64], k0: usize, out: &mut ChainOutput) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            unsafe { self.comfort_rows_avx2(bp, k0, out) };
            return;
        }
        self.comfort_rows_generic(bp, k0, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn comfort_rows_avx2(&mut self, bp: &[f64], k0: usize, out: &mut ChainOutput) {
        self.comfort_rows_generic(bp, k0, out);
    }

    #[inline(always)]
    fn comfort_rows_generic(&mut self, bp: &[f64], k0: usize, out: &mut ChainOutput) {
        let n = self.cfg.n_channels;
        let stride = padded(n);
        for (r, row) in bp.chunks_exact(stride).enumerate() {
            if let Some(w) = self.weighted.as_mut() {
                for (c, (x, b)) in w.row.iter_mut().zip(&w.bank_of).enumerate() {
                    *x = w.out[*b][r * stride + c];
                }
                for (f, x) in w.fourth.iter_mut().zip(&w.row) {
                    let x2 = x * x;
                    *f += x2 * x2 * w.dt;
                }
                w.rms.push_row(&w.row);
                w.rms.max_mean_square_into(&mut w.iv_ms);
            }
            self.comfort_row(&row[..n], k0 + r, out);
        }
    }

    /// One band-passed row (block offset `k`): peaks, running RMS, the
    /// interval maxima and, every report interval, a tick.
    #[inline(always)]
    fn comfort_row(&mut self, row: &[f64], k: usize, out: &mut ChainOutput) {
        let n = row.len();
        for ((p, ip), b) in out
            .block_peak
            .iter_mut()
            .zip(self.iv_abs.iter_mut())
            .zip(row)
        {
            let a = b.abs();
            *p = p.max(a);
            *ip = ip.max(a);
        }
        self.rms.push_row(row);
        self.rms.max_mean_square_into(&mut self.iv_ms);
        self.report_phase += 1;
        if self.report_phase == self.report_every {
            self.report_phase = 0;
            let at = out.rms_ticks.len();
            out.rms_ticks.resize(at + n, 0.0);
            self.rms.rms_into(&mut out.rms_ticks[at..]);
            out.rms_tick_offsets.push(k);
            out.rms_tick_max.extend(self.iv_ms.iter().map(|m| m.sqrt()));
            out.abs_tick_max.extend_from_slice(&self.iv_abs);
            self.iv_ms.iter_mut().for_each(|v| *v = 0.0);
            self.iv_abs.iter_mut().for_each(|v| *v = 0.0);
            if let Some(w) = self.weighted.as_mut() {
                let at = out.weighted_ticks.len();
                out.weighted_ticks.resize(at + n, 0.0);
                w.rms.rms_into(&mut out.weighted_ticks[at..]);
                out.weighted_tick_max
                    .extend(w.iv_ms.iter().map(|m| m.sqrt()));
                w.iv_ms.iter_mut().for_each(|v| *v = 0.0);
            }
        }
    }

    /// [`Self::process`] on an [`AccelBlock`], checking its shape and rate.
    pub fn process_block(
        &mut self,
        block: &AccelBlock,
        out: &mut ChainOutput,
    ) -> Result<(), DspError> {
        if block.n_channels() != self.cfg.n_channels {
            return Err(DspError::Shape {
                len: block.data.len(),
                n_channels: self.cfg.n_channels,
            });
        }
        if block.sample_rate_hz != self.cfg.sample_rate_hz {
            return Err(DspError::SampleRate(block.sample_rate_hz));
        }
        self.process(&block.data, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::sos_filter::SosFilter;
    use crate::dsp::testutil::chunks;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};
    use std::f64::consts::PI;
    use std::sync::Arc;

    const FS: f64 = 5120.0;

    /// 2 channels: a 7.66 Hz mode (amplitude 0.8 and -0.4) plus seeded noise.
    fn signal(n: usize) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut x = Vec::with_capacity(2 * n);
        for k in 0..n {
            let m = (2.0 * PI * 7.66 * k as f64 / FS).sin();
            let e0: f64 = StandardNormal.sample(&mut rng);
            let e1: f64 = StandardNormal.sample(&mut rng);
            x.push((0.8 * m + 0.05 * e0) as f32);
            x.push((-0.4 * m + 0.05 * e1) as f32);
        }
        x
    }

    /// decimated, their input indices, RMS ticks, their indices, block peaks, chain.
    type Run = (
        Vec<f64>,
        Vec<u64>,
        Vec<f64>,
        Vec<u64>,
        Vec<f64>,
        SignalChain,
    );

    /// Concatenation of all outputs of a stream fed in `block`-sized pieces.
    fn run(cfg: &ChainConfig, x: &[f32], block: usize) -> Run {
        let mut chain = SignalChain::new(cfg).unwrap();
        let n = cfg.n_channels;
        let mut out = ChainOutput::new();
        let (mut dec, mut dec_at, mut ticks, mut tick_at, mut peaks) =
            (vec![], vec![], vec![], vec![], vec![0.0; n]);
        for r in chunks(x.len() / n, block) {
            chain.process(&x[r.start * n..r.end * n], &mut out).unwrap();
            dec.extend_from_slice(&out.decimated);
            dec_at.extend(
                out.decimated_offsets
                    .iter()
                    .map(|o| out.first_sample_index + *o as u64),
            );
            ticks.extend_from_slice(&out.rms_ticks);
            tick_at.extend(
                out.rms_tick_offsets
                    .iter()
                    .map(|o| out.first_sample_index + *o as u64),
            );
            for (p, b) in peaks.iter_mut().zip(&out.block_peak) {
                *p = b.max(*p);
            }
        }
        (dec, dec_at, ticks, tick_at, peaks, chain)
    }

    #[test]
    fn chain_is_block_size_invariant() {
        let cfg = ChainConfig::new(2);
        let x = signal(12_000);
        let want = run(&cfg, &x, 12_000);
        for block in [1usize, 7, 256] {
            let got = run(&cfg, &x, block);
            assert_eq!(got.0, want.0, "decimated, block {block}");
            assert_eq!(got.1, want.1);
            assert_eq!(got.2, want.2, "rms ticks, block {block}");
            assert_eq!(got.3, want.3);
            assert_eq!(got.4, want.4);
            for c in 0..2 {
                assert_eq!(got.5.mtvv(c), want.5.mtvv(c));
                assert_eq!(got.5.peak(c), want.5.peak(c));
            }
        }
        // Decimated rows at input 0, 64, ..; RMS ticks at 511, 1023, ..
        assert_eq!(want.1.len(), 12_000usize.div_ceil(64));
        assert!(want.1.iter().enumerate().all(|(j, &k)| k == 64 * j as u64));
        assert_eq!(want.3.len(), 12_000 / 512);
        assert!(want
            .3
            .iter()
            .enumerate()
            .all(|(j, &k)| k == 512 * (j as u64 + 1) - 1));
    }

    #[test]
    fn interval_maxima_cover_mtvv_and_peak_exactly_whatever_the_blocks() {
        let cfg = ChainConfig::new(2);
        let x = signal(20 * 512);
        let collect = |block: usize| {
            let mut chain = SignalChain::new(&cfg).unwrap();
            let mut out = ChainOutput::new();
            let (mut rmax, mut amax) = (vec![], vec![]);
            for r in chunks(x.len() / 2, block) {
                chain.process(&x[r.start * 2..r.end * 2], &mut out).unwrap();
                rmax.extend_from_slice(&out.rms_tick_max);
                amax.extend_from_slice(&out.abs_tick_max);
            }
            (rmax, amax, chain)
        };
        let (rmax, amax, chain) = collect(20 * 512);
        assert_eq!(rmax.len(), 40);
        for c in 0..2 {
            let m = rmax
                .iter()
                .skip(c)
                .step_by(2)
                .fold(0.0f64, |a, v| a.max(*v));
            let p = amax
                .iter()
                .skip(c)
                .step_by(2)
                .fold(0.0f64, |a, v| a.max(*v));
            assert!((m - chain.mtvv(c).unwrap().value()).abs() < 1e-12, "{m}");
            assert_eq!(p, chain.peak(c).unwrap().value());
        }
        // Each interval maximum is at least the RMS at its own tick.
        let (ticks, ..) = {
            let r = run(&cfg, &x, 256);
            (r.2, ())
        };
        assert!(ticks.iter().zip(&rmax).all(|(t, m)| m >= t));
        for block in [1usize, 7, 256] {
            let (r, a, _) = collect(block);
            assert_eq!((r, a), (rmax.clone(), amax.clone()), "block {block}");
        }
    }

    #[test]
    fn branches_agree_with_their_parts_run_separately() {
        let cfg = ChainConfig::new(2);
        let n = 3 * 5120;
        let x = signal(n);
        let (dec, _, ticks, _, peaks, chain) = run(&cfg, &x, 256);
        // Comfort branch: channel 1 band-passed alone, RMS recomputed directly.
        let sos = butter(4, BandKind::BandPass(1.0, 10.0), FS).unwrap();
        let mut f = SosFilter::new(&sos);
        let bp: Vec<f64> = (0..n)
            .map(|k| f.process_sample(x[2 * k + 1] as f64))
            .collect();
        let k = n - 1;
        let direct = (bp[k + 1 - 5120..=k].iter().map(|v| v * v).sum::<f64>() / 5120.0).sqrt();
        assert!((chain.rms(1) - direct).abs() < 1e-12);
        let last_tick = ticks[ticks.len() - 1];
        let kt = 512 * (n / 512) - 1;
        let direct_t = (bp[kt + 1 - 5120..=kt].iter().map(|v| v * v).sum::<f64>() / 5120.0).sqrt();
        assert!((last_tick - direct_t).abs() < 1e-12);
        let pk = bp.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert_eq!(peaks[1], pk);
        assert_eq!(chain.peak(1).unwrap().value(), pk);
        // The 7.66 Hz mode sits in the band, gain ~0.96: RMS ~ 0.4 * g / sqrt 2.
        let g = sos.frequency_response(7.66, FS).0;
        assert!((direct - 0.4 * g / 2f64.sqrt()).abs() < 0.01, "{direct}");
        // OMA branch: identical to a standalone decimator on the raw input.
        let mut d = Decimator::new(FS, 64, 2).unwrap();
        let mut want = Vec::new();
        d.process(&x, &mut want).unwrap();
        assert_eq!(dec, want);
        // Inter-channel ratio of the mode survives decimation (-0.4 / 0.8).
        let (mut s01, mut s00) = (0.0, 0.0);
        for row in dec.chunks_exact(2).skip(80) {
            s01 += row[0] * row[1];
            s00 += row[0] * row[0];
        }
        assert!((s01 / s00 + 0.5).abs() < 0.01, "ratio {}", s01 / s00);
    }

    #[test]
    fn without_comfort_the_chain_decimates_the_same_and_nothing_else() {
        let cfg = ChainConfig::new(2);
        let x = signal(12_000);
        let want = run(&cfg, &x, 256);
        let off = ChainConfig {
            comfort: false,
            ..cfg
        };
        for block in [1usize, 7, 256, 12_000] {
            let got = run(&off, &x, block);
            assert_eq!(got.0, want.0, "decimated, block {block}");
            assert_eq!(got.1, want.1);
            assert!(got.2.is_empty() && got.3.is_empty());
            assert_eq!(got.4, vec![0.0; 2]);
            assert_eq!(got.5.mtvv(0).unwrap().at_sample(), None);
        }
    }

    #[test]
    fn reset_makes_the_chain_start_afresh() {
        let cfg = ChainConfig::new(2);
        let x = signal(3000);
        let mut chain = SignalChain::new(&cfg).unwrap();
        let mut a = ChainOutput::new();
        chain.process(&x, &mut a).unwrap();
        chain.process(&x, &mut a).unwrap();
        assert_eq!(a.first_sample_index, 3000);
        chain.reset();
        let mut b = ChainOutput::new();
        chain.process(&x, &mut b).unwrap();
        let mut fresh = SignalChain::new(&cfg).unwrap();
        let mut c = ChainOutput::new();
        fresh.process(&x, &mut c).unwrap();
        assert_eq!(b, c);
        assert_eq!(chain.mtvv(0), fresh.mtvv(0));
    }

    #[test]
    fn process_block_checks_shape_and_rate() {
        let cfg = ChainConfig::new(2);
        let mut chain = SignalChain::new(&cfg).unwrap();
        let mut out = ChainOutput::new();
        let mut block = AccelBlock {
            first_sample_ns: 0,
            seq: 0,
            sample_rate_hz: FS,
            channels: Arc::from(vec!["A1".to_string(), "A2".to_string()]),
            data: signal(256),
        };
        chain.process_block(&block, &mut out).unwrap();
        assert_eq!((out.n_decimated(), out.n_rms_ticks()), (4, 0));
        block.sample_rate_hz = 4096.0;
        assert!(chain.process_block(&block, &mut out).is_err());
        block.sample_rate_hz = FS;
        block.channels = Arc::from(vec!["A1".to_string()]);
        assert!(chain.process_block(&block, &mut out).is_err());
        assert!(chain.process(&[0.0; 3], &mut out).is_err());
        let mut bad = ChainConfig::new(2);
        bad.band_high_hz = 3000.0;
        assert!(SignalChain::new(&bad).is_err());
        bad = ChainConfig::new(0);
        assert!(SignalChain::new(&bad).is_err());
    }

    /// The weighted branch: a sine's weighted running RMS is the sine's RMS
    /// times the weighting's gain (Wk on one channel, Wd on the other); the
    /// VDV integrand sums to the offline `vdv` of the same filter's output;
    /// all of it bit-identical whatever the block size; the band-passed
    /// figures unchanged by it.
    #[test]
    fn the_weighted_branch_gives_the_weightings_gain_and_the_dose() {
        use crate::dsp::{vdv, SosFilter};
        let fs = 5120.0;
        let (f, amp) = (8.0, 0.6);
        let rows = 20 * 5120;
        let x: Vec<f32> = (0..rows)
            .flat_map(|k| {
                let v = (amp * (2.0 * std::f64::consts::PI * f * k as f64 / fs).sin()) as f32;
                [v, v]
            })
            .collect();
        let mut cfg = ChainConfig::new(2);
        cfg.weightings = vec![Weighting::Wk, Weighting::Wd];
        let plain = run(&ChainConfig::new(2), &x, 4096);
        let collect = |block: usize| {
            let mut chain = SignalChain::new(&cfg).unwrap();
            assert!(chain.is_weighted());
            let mut out = ChainOutput::new();
            let (mut ticks, mut tmax, mut fourth, mut bp) = (vec![], vec![], [0.0f64; 2], vec![]);
            for r in chunks(rows, block) {
                chain.process(&x[r.start * 2..r.end * 2], &mut out).unwrap();
                ticks.extend_from_slice(&out.weighted_ticks);
                tmax.extend_from_slice(&out.weighted_tick_max);
                bp.extend_from_slice(&out.rms_ticks);
                fourth.copy_from_slice(&out.weighted_fourth);
            }
            (ticks, tmax, fourth, bp)
        };
        let want = collect(rows);
        assert_eq!(want.3, plain.2, "the band-passed ticks do not change");
        assert_eq!(want.0.len(), plain.2.len());
        for block in [1usize, 7, 512] {
            let got = collect(block);
            let first_diff = |a: &[f64], b: &[f64]| a.iter().zip(b).position(|(x, y)| x != y);
            assert_eq!(
                first_diff(&got.0, &want.0),
                None,
                "weighted ticks, block {block}"
            );
            assert_eq!(
                first_diff(&got.1, &want.1),
                None,
                "weighted maxima, block {block}"
            );
            assert_eq!(got.2, want.2, "the dose, block {block}");
            assert_eq!(
                first_diff(&got.3, &want.3),
                None,
                "band-passed ticks, block {block}"
            );
        }
        let last = &want.0[want.0.len() - 2..];
        for (c, w) in [Weighting::Wk, Weighting::Wd].into_iter().enumerate() {
            let expect = amp / 2f64.sqrt() * w.analog_gain(f);
            assert!(
                (last[c] / expect - 1.0).abs() < 0.01,
                "{w:?}: {} vs {expect}",
                last[c]
            );
            let mut filt = SosFilter::new(&w.sos(fs).unwrap());
            let y: Vec<f64> = x
                .iter()
                .step_by(2)
                .map(|v| filt.process_sample(*v as f64))
                .collect();
            let offline = vdv(&y, fs);
            let online = want.2[c].powf(0.25);
            assert!(
                (online / offline - 1.0).abs() < 1e-9,
                "{online} vs {offline}"
            );
        }
        // Wk passes 8 Hz nearly whole, Wd weights it down (ISO 2631-1 Table 3).
        assert!(last[0] > 2.0 * last[1]);
    }
}
