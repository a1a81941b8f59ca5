//! Anti-alias low-pass and decimation by an integer factor, multichannel
//! interleaved, stateful and block-size invariant.
//!
//! # Design (default, factor 64: 5120 Hz -> 80 Hz)
//!
//! Two cascaded stages, each a Butterworth IIR low-pass followed by keeping
//! every m-th sample:
//!
//! | stage | rate in | factor | filter |
//! | --- | --- | --- | --- |
//! | 1 | 5120 Hz | 8 | order 6, -3 dB at 80 Hz (= output rate), 3 sections |
//! | 2 | 640 Hz | 8 | order 12, -3 dB at 27 Hz (0.3375 x output rate), 6 sections |
//!
//! Cost: 3 sections per input sample plus 6 per 8 input samples, i.e. 3.75
//! biquads per input channel-sample. Stage 1 only has to protect what folds
//! onto 0..60 Hz at 640 Hz (|f - 640 k| < 60), which it rejects by > 100 dB;
//! stage 2 does the sharp cut at a rate where it is cheap.
//!
//! Measured (tests `passband_is_flat_to_20_hz`, `aliases_are_suppressed_*`,
//! figures printed by the ignored test `print_measured_response`; unit sine
//! in as f32, amplitude of the decimated output after 1 s of settling):
//! - passband: 7.66, 10.96, 15.01 Hz pass at 0.0000 dB (|error| < 1e-5 dB),
//!   20 Hz (top of the OMA band) at -0.003 dB: flat within 0.01 dB on 0..20 Hz
//!   (the test asserts 0.001 dB up to 15 Hz, 0.01 dB at 20 Hz);
//! - stopband, residual after decimation (folds to): 45 Hz -54.4 dB (35 Hz),
//!   50 Hz -65.8 dB (30 Hz), 55 Hz -76.2 dB (25 Hz), 60 Hz -85.8 dB (20 Hz),
//!   100 Hz -159 dB, 620 Hz -109 dB and 645 Hz -111.6 dB (fold through stage
//!   1 onto 20 and 5 Hz), 500 / 2555 Hz < -165 dB (f32 input rounding floor).
//!   Everything that folds onto the 0..20 Hz OMA band (input >= 60 Hz) is
//!   below -85 dB (dense design check, 0.25 Hz grid, 60..2560 Hz); the tests
//!   assert -84 dB there, -65 dB at 50 Hz and -54 dB at 45 Hz. Only
//!   40..45 Hz, folding onto 35..40 Hz, keeps more (-42..-54 dB).
//!
//! # Any rate (`derived_factor`)
//!
//! `[processing] oma_rate_hz` (80 by default) is a target: the factor is the
//! largest integer at or below `fs / target` made of the primes 2, 3, 5, 7,
//! split into stages of at most 8 (the largest applied last), each non-final
//! stage order 6 at -3 dB on the output rate, the final one as above. The
//! flat passband is a quarter of the output rate whatever the factor; design
//! figures (`derived_designs_are_flat_and_reject_what_folds_onto_the_band`
//! asserts 0.01 dB and -85 dB; the ignored `print_derived_designs` prints):
//!
//! | input | factor (stages) | output | passband 0..fs_out/4 | worst alias onto it |
//! | --- | --- | --- | --- | --- |
//! | 5120 Hz | 64 (8, 8) | 80 Hz | 0.003 dB | -85.8 dB |
//! | 1651.6 Hz | 20 (4, 5) | 82.58 Hz | 0.003 dB | -89.9 dB |
//! | 7314.3 Hz | 90 (5, 3, 6) | 81.27 Hz | 0.003 dB | -88.0 dB |
//! | 2000 Hz | 25 (5, 5) | 80 Hz | 0.003 dB | -87.2 dB |
//! | 25600 Hz | 320 (8, 5, 8) | 80 Hz | 0.003 dB | -86.0 dB |
//! | 48000 Hz | 600 (5, 5, 4, 6) | 80 Hz | 0.003 dB | -88.1 dB |
//! | 400 Hz | 5 (5) | 80 Hz | 0.003 dB | -89.8 dB |
//! | 250 Hz | 3 (3) | 83.33 Hz | 0.002 dB | -103.9 dB |
//! | 100 Hz | 1 (none) | 100 Hz | (the sensor's own filter) | |
//!
//! Phase is not linear (IIR); every channel goes through identical filters,
//! so inter-channel phase, which is what OMA needs, is preserved exactly.
//! [`Decimator::group_delay_s`] gives the delay at a passband frequency
//! (54 ms at 7.66 Hz, 67 ms at 20 Hz for the default design).
//!
//! Output sample j of the decimated stream is the filtered input sample
//! `j * factor` counted from construction or the last [`Decimator::reset`];
//! the counter phase carries across blocks.

use super::butterworth::{butter, BandKind, Sos};
use super::sos_filter::{fill_padded, padded, FilterBank, Sample};
use super::{check_fs, check_shape, DspError};
use rustfft::num_complex::Complex64;

/// How [`Decimator`] splits and filters; the defaults are documented in the
/// module doc.
#[derive(Debug, Clone, PartialEq)]
pub struct DecimatorDesign {
    /// Butterworth order of every stage but the last.
    pub pre_order: usize,
    /// Butterworth order of the last stage (the sharp one).
    pub final_order: usize,
    /// -3 dB frequency of the last stage, as a fraction of the output rate.
    pub final_cutoff_fraction: f64,
    /// Largest factor of one stage.
    pub max_stage_factor: usize,
}

impl Default for DecimatorDesign {
    fn default() -> Self {
        DecimatorDesign {
            pre_order: 6,
            final_order: 12,
            final_cutoff_fraction: 0.3375,
            max_stage_factor: 8,
        }
    }
}

#[derive(Debug, Clone)]
struct Stage {
    factor: usize,
    fs_in: f64,
    sos: Sos,
    bank: FilterBank,
    phase: usize,
}

/// Multistage anti-alias filter + decimator for interleaved channels.
#[derive(Debug, Clone)]
pub struct Decimator {
    n_channels: usize,
    fs_in: f64,
    factor: usize,
    stages: Vec<Stage>,
    /// Padded rows of the piece being processed ([`Decimator::process`]).
    input: Vec<f64>,
    /// Input offset of each row still in the piece, compacted with it.
    at: Vec<usize>,
    offsets: Vec<usize>,
    /// Decimated samples emitted since construction / reset.
    emitted: u64,
}

/// Rows filtered per pass: a pass keeps its rows (padded f64) in L1.
pub(crate) const PIECE_ROWS: usize = 128;

/// Splits `factor` into stage factors <= `max` (prime factors larger than
/// `max` get a stage of their own), in the order they are applied: the
/// largest last, the others largest first. The last stage's factor is the
/// margin between the rate the stage before it leaves and what folds onto
/// the band there (x4 before the final stage kept only -74 dB at 1651.6 Hz,
/// x5 keeps -85 dB: the derived-design test).
fn split_factor(factor: usize, max: usize) -> Vec<usize> {
    let mut primes = Vec::new();
    let mut n = factor;
    let mut p = 2;
    while p * p <= n {
        while n.is_multiple_of(p) {
            primes.push(p);
            n /= p;
        }
        p += 1;
    }
    if n > 1 {
        primes.push(n);
    }
    primes.sort_unstable_by(|a, b| b.cmp(a));
    let mut stages: Vec<usize> = Vec::new();
    for p in primes {
        match stages.iter_mut().find(|s| **s * p <= max) {
            Some(s) => *s *= p,
            None => stages.push(p),
        }
    }
    stages.sort_unstable_by(|a, b| b.cmp(a));
    stages.rotate_left(1);
    stages
}

/// The decimation factor that brings `fs_in` to at least `target_hz`: the
/// largest integer not above `fs_in / target_hz` whose prime factors all fit
/// in one stage (<= `max_stage_factor`, i.e. 2, 3, 5, 7 by default), so the
/// cascade is made of ordinary stages whatever the rate; 1 (no decimation)
/// when the stream is below twice the target.
///
/// The output rate is at least the target and below 1.2 x the target from
/// 5 x the target up (the widest gap between 7-smooth numbers there is
/// 10 -> 12; tested), below 1.5 x from 2 x up: for a target of 80 Hz,
/// 1651.6 Hz -> 20 (82.6 Hz), 7314.3 Hz -> 90 (81.3 Hz), 5120 Hz -> 64
/// (80 Hz), 100 Hz -> 1 (100 Hz).
pub fn derived_factor(fs_in: f64, target_hz: f64, max_stage_factor: usize) -> usize {
    if !(fs_in.is_finite() && target_hz.is_finite() && target_hz > 0.0) || fs_in <= target_hz {
        return 1;
    }
    let max = max_stage_factor.max(2);
    let smooth = |mut n: usize| {
        for p in 2..=max {
            while n.is_multiple_of(p) {
                n /= p;
            }
        }
        n == 1
    };
    let mut m = ((fs_in / target_hz).floor() as usize).max(1);
    while m > 1 && !smooth(m) {
        m -= 1;
    }
    m
}

impl Decimator {
    /// Default design (module doc) for `factor` at input rate `fs_in`.
    pub fn new(fs_in: f64, factor: usize, n_channels: usize) -> Result<Decimator, DspError> {
        Self::with_design(fs_in, factor, n_channels, &DecimatorDesign::default())
    }

    pub fn with_design(
        fs_in: f64,
        factor: usize,
        n_channels: usize,
        d: &DecimatorDesign,
    ) -> Result<Decimator, DspError> {
        check_fs(fs_in)?;
        if factor == 0 {
            return Err(DspError::Factor(factor));
        }
        if n_channels == 0 {
            return Err(DspError::NoChannels);
        }
        if d.max_stage_factor < 2
            || !(d.final_cutoff_fraction > 0.0 && d.final_cutoff_fraction < 0.5)
        {
            return Err(DspError::Parameter(format!("bad decimator design {d:?}")));
        }
        let fs_out = fs_in / factor as f64;
        let mut stages = Vec::new();
        if factor > 1 {
            let split = split_factor(factor, d.max_stage_factor);
            let mut rate = fs_in;
            for (i, &m) in split.iter().enumerate() {
                let last = i + 1 == split.len();
                let (order, fc) = if last {
                    (d.final_order, d.final_cutoff_fraction * fs_out)
                } else {
                    // Pass the whole final band untouched; what must go is
                    // what folds onto it at this stage's output rate.
                    (d.pre_order, fs_out.min(0.45 * rate))
                };
                let sos = butter(order, BandKind::LowPass(fc), rate)?;
                let bank = FilterBank::new(&sos, n_channels)?;
                stages.push(Stage {
                    factor: m,
                    fs_in: rate,
                    sos,
                    bank,
                    phase: 0,
                });
                rate /= m as f64;
            }
        }
        Ok(Decimator {
            n_channels,
            fs_in,
            factor,
            stages,
            input: Vec::new(),
            at: Vec::new(),
            offsets: Vec::new(),
            emitted: 0,
        })
    }

    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    pub fn factor(&self) -> usize {
        self.factor
    }

    pub fn fs_out(&self) -> f64 {
        self.fs_in / self.factor as f64
    }

    /// `(factor, input rate, designed SOS)` of each stage.
    pub fn stages(&self) -> impl Iterator<Item = (usize, f64, &Sos)> {
        self.stages.iter().map(|s| (s.factor, s.fs_in, &s.sos))
    }

    /// Number of decimated rows emitted since construction or reset; the next
    /// emitted row has this index at the output rate.
    pub fn emitted(&self) -> u64 {
        self.emitted
    }

    /// Complex response of the anti-alias cascade at a frequency that every
    /// stage passes (i.e. below the output Nyquist); each stage evaluated at
    /// its own rate.
    pub fn response(&self, f_hz: f64) -> Complex64 {
        self.stages.iter().fold(Complex64::new(1.0, 0.0), |h, s| {
            h * s.sos.response(f_hz, s.fs_in)
        })
    }

    /// Group delay of the anti-alias cascade in seconds at `f_hz`.
    pub fn group_delay_s(&self, f_hz: f64) -> f64 {
        self.stages
            .iter()
            .map(|s| s.sos.group_delay_samples(f_hz, s.fs_in) / s.fs_in)
            .sum()
    }

    /// Amplitude a full-rate sine at `f_hz` keeps in the decimated output,
    /// following it through every stage's filter and fold. Design check
    /// used by tests; the time-domain tests measure the same thing.
    pub fn alias_gain(&self, f_hz: f64) -> f64 {
        let mut f = f_hz;
        let mut g = 1.0;
        for s in &self.stages {
            g *= s.sos.response(f, s.fs_in).norm();
            let out = s.fs_in / s.factor as f64;
            f = f.rem_euclid(out);
            if f > out / 2.0 {
                f = out - f;
            }
        }
        g
    }

    /// Zero all filter state and the decimation counter.
    pub fn reset(&mut self) {
        for s in &mut self.stages {
            s.bank.reset();
            s.phase = 0;
        }
        self.emitted = 0;
    }

    /// Filters and decimates an interleaved block, appending the decimated
    /// rows (interleaved, f64) to `out`. Returns the number of rows appended.
    /// `out` is only grown, never cleared, so a reused buffer stops allocating.
    pub fn process<T: Sample>(
        &mut self,
        input: &[T],
        out: &mut Vec<f64>,
    ) -> Result<usize, DspError> {
        check_shape(input.len(), self.n_channels)?;
        let n = self.n_channels;
        let before = out.len();
        let mut buf = std::mem::take(&mut self.input);
        let mut offsets = std::mem::take(&mut self.offsets);
        for (i, piece) in input.chunks(PIECE_ROWS * n).enumerate() {
            fill_padded(piece, n, &mut buf);
            offsets.clear();
            self.process_padded(&mut buf, i * PIECE_ROWS, out, &mut offsets);
        }
        self.input = buf;
        self.offsets = offsets;
        Ok((out.len() - before) / n)
    }

    /// Decimates padded rows (`sos_filter::fill_padded`), consuming them:
    /// each stage filters every row it is given, then keeps the rows its
    /// counter selects for the next. Appends the decimated rows (unpadded)
    /// to `out` and, for each, `offset0` + its row index in `x` to `offsets`.
    pub(crate) fn process_padded(
        &mut self,
        x: &mut [f64],
        offset0: usize,
        out: &mut Vec<f64>,
        offsets: &mut Vec<usize>,
    ) {
        let p = padded(self.n_channels);
        let mut rows = x.len() / p;
        self.at.clear();
        self.at.extend(offset0..offset0 + rows);
        for s in self.stages.iter_mut() {
            if rows == 0 {
                return;
            }
            s.bank.process_padded(&mut x[..rows * p]);
            let mut kept = 0;
            for r in 0..rows {
                if s.phase == 0 {
                    if kept != r {
                        x.copy_within(r * p..(r + 1) * p, kept * p);
                        self.at[kept] = self.at[r];
                    }
                    kept += 1;
                }
                s.phase += 1;
                if s.phase == s.factor {
                    s.phase = 0;
                }
            }
            rows = kept;
        }
        for (row, &at) in x.chunks_exact(p).take(rows).zip(&self.at) {
            out.extend_from_slice(&row[..self.n_channels]);
            offsets.push(at);
        }
        self.emitted += rows as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::testutil::{chunks, fit_sine};
    use std::f64::consts::PI;

    const FS: f64 = 5120.0;

    /// Decimated output of a unit sine at f (f32 input, like the sensors).
    fn decimate_sine(dec: &mut Decimator, f: f64, seconds: f64) -> Vec<f64> {
        let n = (seconds * FS) as usize;
        let x: Vec<f32> = (0..n)
            .map(|k| (2.0 * PI * f * k as f64 / FS).sin() as f32)
            .collect();
        let mut out = Vec::new();
        dec.process(&x, &mut out).unwrap();
        out
    }

    #[test]
    fn default_design_is_two_stages_of_8() {
        let d = Decimator::new(FS, 64, 1).unwrap();
        let s: Vec<(usize, f64, usize)> = d
            .stages()
            .map(|(m, r, sos)| (m, r, sos.n_sections()))
            .collect();
        assert_eq!(s, vec![(8, 5120.0, 3), (8, 640.0, 6)]);
        assert_eq!(d.fs_out(), 80.0);
        assert_eq!(split_factor(64, 8), vec![8, 8]);
        assert_eq!(split_factor(60, 8), vec![5, 2, 6]);
        assert_eq!(split_factor(13, 8), vec![13]);
    }

    #[test]
    fn passband_is_flat_to_20_hz() {
        for &(f, tol_db) in &[(7.66, 0.001), (15.0, 0.001), (20.0, 0.01)] {
            let mut d = Decimator::new(FS, 64, 1).unwrap();
            let y = decimate_sine(&mut d, f, 4.0);
            // Skip 1 s of start-up; output sample j is at time j / 80 s.
            let (amp, ph) = fit_sine(&y[80..], f, 80.0, 80);
            let db = 20.0 * amp.log10();
            assert!(db.abs() < tol_db, "{f} Hz passes at {db} dB");
            // And it agrees with the design's response, phase included.
            let h = d.response(f);
            assert!(
                (amp - h.norm()).abs() < 1e-6,
                "{f} Hz: {amp} vs {}",
                h.norm()
            );
            let dphi = (ph - h.arg() + 3.0 * PI).rem_euclid(2.0 * PI) - PI;
            assert!(dphi.abs() < 1e-5, "{f} Hz: phase {ph} vs {}", h.arg());
        }
        let d = Decimator::new(FS, 64, 1).unwrap();
        let gd = d.group_delay_s(7.66);
        assert!(gd > 0.01 && gd < 0.1, "group delay at 7.66 Hz {gd} s");
    }

    #[test]
    fn aliases_are_suppressed_below_stated_levels() {
        // (input Hz, where it folds at 80 Hz, limit dB). The limits are the
        // ones the module doc states.
        let cases = [
            (45.0, 35.0, -54.0),
            (50.0, 30.0, -65.0),
            (60.0, 20.0, -84.0),
            (100.0, 20.0, -84.0),
            (500.0, 20.0, -84.0),
            (645.0, 5.0, -84.0),
            (1285.0, 5.0, -84.0),
            (2555.0, 5.0, -84.0),
        ];
        for (f, alias, limit) in cases {
            let mut d = Decimator::new(FS, 64, 1).unwrap();
            let y = decimate_sine(&mut d, f, 3.0);
            let (amp, _) = fit_sine(&y[80..], alias, 80.0, 80);
            let rms = (y[80..].iter().map(|v| v * v).sum::<f64>() / (y.len() - 80) as f64).sqrt();
            let db = 20.0 * amp.max(rms * 2f64.sqrt()).max(1e-300).log10();
            assert!(
                db < limit,
                "{f} Hz -> {alias} Hz residual {db} dB, limit {limit}"
            );
            // The design predicts it, down to the f32 rounding floor (-140 dB).
            let pred = 20.0 * d.alias_gain(f).log10();
            assert!(pred < limit);
            if pred > -120.0 {
                assert!(
                    (db - pred).abs() < 0.5,
                    "{f} Hz: measured {db} dB, predicted {pred} dB"
                );
            }
        }
    }

    #[test]
    fn derived_factors_keep_the_rate_at_or_above_the_target() {
        for (fs, m) in [
            (5120.0, 64),
            (1651.6, 20),
            (7314.3, 90),
            (100.0, 1),
            (159.9, 1),
            (160.0, 2),
            (1e5, 1250),
        ] {
            assert_eq!(derived_factor(fs, 80.0, 8), m, "{fs} Hz");
        }
        // Over every rate from 2 x to 2000 x the target: at least the
        // target, below 1.5 x it, below 1.2 x from 5 x up; the stages all
        // fit the stage limit.
        let mut ratio = 2.0;
        while ratio < 2000.0 {
            let m = derived_factor(ratio * 80.0, 80.0, 8);
            let out = ratio / m as f64;
            assert!(
                out >= 1.0 && out < if ratio >= 5.0 { 1.2 } else { 1.5 },
                "{ratio}: x{m} -> {out}"
            );
            assert!(split_factor(m, 8).iter().all(|&s| s <= 8), "{m}");
            ratio *= 1.0007;
        }
        assert_eq!(derived_factor(f64::NAN, 80.0, 8), 1);
    }

    /// (input rate, worst gain in dB on the flat passband 0..fs_out/4, worst
    /// alias folding onto it, from 0.75 fs_out up to the input Nyquist).
    fn design_figures(fs: f64) -> (usize, f64, f64) {
        let m = derived_factor(fs, 80.0, 8);
        let d = Decimator::new(fs, m, 1).unwrap();
        let out = d.fs_out();
        let (mut pass, mut alias) = (0.0f64, f64::NEG_INFINITY);
        let mut f = 0.05;
        while f <= out / 4.0 {
            pass = pass.max((20.0 * d.response(f).norm().log10()).abs());
            f += 0.05;
        }
        let step = (fs / 2.0 - 0.75 * out) / 20_000.0;
        let mut f = 0.75 * out;
        while f < fs / 2.0 {
            alias = alias.max(20.0 * d.alias_gain(f).log10());
            f += step;
        }
        (m, pass, alias)
    }

    #[test]
    fn derived_designs_are_flat_and_reject_what_folds_onto_the_band() {
        // The module doc's figures for the rates spanwatch meets (a target of 80 Hz).
        for fs in [
            5120.0, 1651.6, 7314.3, 2000.0, 25600.0, 48000.0, 400.0, 250.0,
        ] {
            let (m, pass, alias) = design_figures(fs);
            assert!(pass < 0.01, "{fs} Hz x{m}: passband {pass} dB");
            assert!(alias < -85.0, "{fs} Hz x{m}: alias {alias} dB");
        }
    }

    #[test]
    #[ignore = "prints the derived designs' figures for the module doc"]
    fn print_derived_designs() {
        for fs in [
            5120.0, 1651.6, 7314.3, 2000.0, 25600.0, 48000.0, 400.0, 250.0, 200.0,
        ] {
            let (m, pass, alias) = design_figures(fs);
            let d = Decimator::new(fs, m, 1).unwrap();
            let stages: Vec<usize> = d.stages().map(|s| s.0).collect();
            println!(
                "{fs} Hz: x{m} {stages:?} -> {:.2} Hz, passband {pass:.4} dB, alias {alias:.1} dB",
                d.fs_out()
            );
        }
    }

    #[test]
    fn design_rejects_everything_folding_onto_oma_band() {
        // Dense check of the design (not time domain): every input frequency
        // from 60 Hz to Nyquist, step 0.25 Hz, keeps < -84 dB.
        let d = Decimator::new(FS, 64, 1).unwrap();
        let mut worst = f64::NEG_INFINITY;
        let mut f = 60.0;
        while f < FS / 2.0 {
            worst = worst.max(20.0 * d.alias_gain(f).log10());
            f += 0.25;
        }
        assert!(worst < -84.0, "worst {worst} dB");
    }

    #[test]
    fn decimation_is_block_size_invariant() {
        let n_ch = 2;
        let n = 5000;
        let x: Vec<f32> = (0..n * n_ch)
            .map(|i| {
                let k = (i / n_ch) as f64;
                ((2.0 * PI * 7.0 * k / FS).sin()
                    + 0.5 * (2.0 * PI * 900.0 * k / FS).sin() * (i % n_ch + 1) as f64)
                    as f32
            })
            .collect();
        let mut reference: Option<Vec<f64>> = None;
        for block in [1usize, 7, 256, n] {
            let mut d = Decimator::new(FS, 64, n_ch).unwrap();
            let mut out = Vec::new();
            let mut rows = 0;
            for r in chunks(n, block) {
                rows += d
                    .process(&x[r.start * n_ch..r.end * n_ch], &mut out)
                    .unwrap();
            }
            // Rows at input indices 0, 64, ..: ceil(5000 / 64) = 79.
            assert_eq!(rows, 79);
            assert_eq!(d.emitted(), 79);
            match &reference {
                None => reference = Some(out),
                Some(want) => assert_eq!(&out, want, "block size {block}"),
            }
        }
        // Reset restarts the counter and state.
        let mut d = Decimator::new(FS, 64, n_ch).unwrap();
        let mut a = Vec::new();
        d.process(&x, &mut a).unwrap();
        d.reset();
        let mut b = Vec::new();
        d.process(&x, &mut b).unwrap();
        assert_eq!(a, b);
        assert!(d.process(&x[..3], &mut b).is_err());
    }

    /// Prints the figures quoted in the module doc:
    /// `cargo test --lib decimate -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn print_measured_response() {
        for f in [7.66, 10.96, 15.01, 20.0] {
            let mut d = Decimator::new(FS, 64, 1).unwrap();
            let y = decimate_sine(&mut d, f, 4.0);
            let (amp, _) = fit_sine(&y[80..], f, 80.0, 80);
            println!(
                "pass {f} Hz: {:.5} dB, group delay {:.2} ms",
                20.0 * amp.log10(),
                1e3 * d.group_delay_s(f)
            );
        }
        for f in [
            40.0, 45.0, 50.0, 55.0, 60.0, 100.0, 500.0, 620.0, 645.0, 1285.0, 2555.0,
        ] {
            let mut d = Decimator::new(FS, 64, 1).unwrap();
            let y = decimate_sine(&mut d, f, 3.0);
            let rms = (y[80..].iter().map(|v| v * v).sum::<f64>() / (y.len() - 80) as f64).sqrt();
            println!(
                "stop {f} Hz: measured {:.1} dB, design {:.1} dB",
                20.0 * (rms * 2f64.sqrt()).log10(),
                20.0 * d.alias_gain(f).log10()
            );
        }
    }
}
