//! Crossings found in the response itself, for streams without
//! `/campaign/trial` messages, and the walker's step frequency from the data.
//!
//! **Onset and decay.** A crossing starts when the comfort channel's running
//! RMS (the pipeline's `Rms` events) rises above `detect_on_mps2`, and ends
//! once it has stayed below `detect_off_mps2` for `detect_hold_s` (two
//! thresholds and a hold: a response hovering at one level does not flicker).
//! Events shorter than `detect_min_s` are knocks, not crossings; one longer
//! than `detect_max_s` is closed there. A gap or fault abandons an open
//! crossing: nothing is measured across a gap.
//!
//! **Step frequency.** On a footbridge tuned like the reference one a walker
//! excites the first vertical mode through a harmonic of the step frequency
//! (the 4th at 1.9 Hz on 7.6 Hz). During the build-up (onset - one RMS window
//! to the largest running RMS) the forced response at `h * f_step` dominates
//! the spectrum: the free response at the modal frequency decays within a
//! few seconds (1.4 % damping: time constant 1.5 s). So the step frequency is
//! the dominant frequency of the build-up (Hann window, zero-padded FFT,
//! parabolic interpolation of the peak) divided by the harmonic number
//! nearest to `dominant / nominal_step_hz`. This is unique while the step
//! frequency lies within `nominal * [1 - 1/(2h), 1 + 1/(2h))` (h = 4, nominal
//! 1.9 Hz: 1.66 to 2.14 Hz); outside it the harmonic number is off by one and
//! so is the estimate, by about a quarter.
//!
//! **Measured figures.** MTVV is the largest running-RMS event within the
//! crossing (10 Hz events of the 1 s running RMS: within 1 % of the true
//! maximum). The peak is taken from the decimated comfort signal band-passed
//! as configured, so it can read up to `1 - cos(pi f / fs_dec)` low (4 % at
//! 7.6 Hz and 80 Hz). A crossing with a trial message uses the pipeline's
//! exact full-rate figures instead.

use crate::dsp::{butter, BandKind, SosFilter};
use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;
use serde::Serialize;
use std::collections::VecDeque;

#[derive(Debug, Clone)]
pub struct DetectorConfig {
    pub on_mps2: f64,
    pub off_mps2: f64,
    pub hold_s: f64,
    pub min_s: f64,
    pub max_s: f64,
    pub nominal_step_hz: f64,
    pub step_length_m: f64,
    pub band_low_hz: f64,
    pub band_high_hz: f64,
    pub band_order: usize,
    pub rms_window_s: f64,
}

impl DetectorConfig {
    pub fn from_config(cfg: &crate::config::Config) -> DetectorConfig {
        let l = &cfg.live;
        let p = &cfg.processing;
        DetectorConfig {
            on_mps2: l.detect_on_mps2,
            off_mps2: l.detect_off_mps2,
            hold_s: l.detect_hold_s,
            min_s: l.detect_min_s,
            max_s: l.detect_max_s,
            nominal_step_hz: l.nominal_step_hz,
            step_length_m: l.step_length_m,
            band_low_hz: p.bandpass_low_hz,
            band_high_hz: p.bandpass_high_hz,
            band_order: p.bandpass_order,
            rms_window_s: p.rms_window_s,
        }
    }
}

/// A crossing found in the response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectedCrossing {
    /// Running RMS above the on threshold / below the off threshold.
    pub start_ns: u64,
    pub end_ns: u64,
    /// Dominant frequency of the build-up, its harmonic number, and the
    /// step frequency it gives (`None` when the build-up was too short).
    pub dominant_hz: Option<f64>,
    pub harmonic: Option<u32>,
    pub step_hz: Option<f64>,
    /// step_hz x step length.
    pub speed_mps: Option<f64>,
    pub peak_mps2: f64,
    pub mtvv_mps2: f64,
}

struct Active {
    start_ns: u64,
    below_since: Option<u64>,
    mtvv: f64,
    t_mtvv: u64,
}

pub struct CrossingDetector {
    cfg: DetectorConfig,
    /// Decimated comfort-channel samples: the first one's time, the rate.
    buf: VecDeque<f64>,
    buf_t0_ns: u64,
    fs: f64,
    active: Option<Active>,
}

impl CrossingDetector {
    pub fn new(cfg: DetectorConfig) -> CrossingDetector {
        CrossingDetector {
            cfg,
            buf: VecDeque::new(),
            buf_t0_ns: 0,
            fs: 0.0,
            active: None,
        }
    }

    pub fn active(&self) -> bool {
        self.active.is_some()
    }

    /// New thresholds (a configuration reload); an open crossing goes on.
    pub fn set_config(&mut self, cfg: DetectorConfig) {
        self.cfg = cfg;
    }

    /// Seconds kept before an onset: settling of the band-pass plus the RMS lag.
    fn lead_s(&self) -> f64 {
        2.0 / self.cfg.band_low_hz + self.cfg.rms_window_s
    }

    /// Decimated comfort-channel samples starting at `first_t_ns`; `fresh` =
    /// not contiguous with the previous ones (a gap: an open crossing is dropped).
    pub fn samples(&mut self, first_t_ns: u64, fs: f64, x: impl Iterator<Item = f64>, fresh: bool) {
        if fresh || fs != self.fs || self.buf.is_empty() {
            if fresh {
                self.active = None;
            }
            self.buf.clear();
            self.buf_t0_ns = first_t_ns;
            self.fs = fs;
        }
        self.buf.extend(x);
        // Keep the lead, or everything from the lead before an open crossing.
        let keep_from = match &self.active {
            Some(a) => a.start_ns.saturating_sub((self.lead_s() * 1e9) as u64),
            None => self.end_ns().saturating_sub((self.lead_s() * 1e9) as u64),
        };
        let drop = self.index_at(keep_from).min(self.buf.len());
        if drop > 0 {
            self.buf.drain(..drop);
            self.buf_t0_ns += (drop as f64 * 1e9 / self.fs).round() as u64;
        }
    }

    fn end_ns(&self) -> u64 {
        self.buf_t0_ns + (self.buf.len() as f64 * 1e9 / self.fs.max(1e-9)).round() as u64
    }

    fn index_at(&self, t_ns: u64) -> usize {
        if t_ns <= self.buf_t0_ns || self.fs <= 0.0 {
            return 0;
        }
        ((t_ns - self.buf_t0_ns) as f64 * self.fs / 1e9).round() as usize
    }

    /// A fault or gap in the stream: an open crossing is abandoned.
    pub fn interrupt(&mut self) {
        self.active = None;
        self.buf.clear();
    }

    /// The comfort channel's running RMS at `t_ns`; returns a crossing when
    /// one has just ended.
    pub fn rms(&mut self, t_ns: u64, rms: f64) -> Option<DetectedCrossing> {
        if !rms.is_finite() {
            return None;
        }
        let c = &self.cfg;
        match self.active.as_mut() {
            None => {
                if rms > c.on_mps2 {
                    self.active = Some(Active {
                        start_ns: t_ns,
                        below_since: None,
                        mtvv: rms,
                        t_mtvv: t_ns,
                    });
                }
                None
            }
            Some(a) => {
                if rms > a.mtvv {
                    a.mtvv = rms;
                    a.t_mtvv = t_ns;
                }
                if rms < c.off_mps2 {
                    let since = *a.below_since.get_or_insert(t_ns);
                    if (t_ns - since) as f64 * 1e-9 >= c.hold_s {
                        return self.close(since);
                    }
                } else {
                    a.below_since = None;
                }
                if (t_ns.saturating_sub(a.start_ns)) as f64 * 1e-9 >= c.max_s {
                    return self.close(t_ns);
                }
                None
            }
        }
    }

    /// The stream has ended: a crossing whose response has already fallen
    /// below the off threshold is closed there (the hold can no longer run
    /// out); one still above it is incomplete and dropped.
    pub fn finish(&mut self) -> Option<DetectedCrossing> {
        let since = self.active.as_ref()?.below_since;
        match since {
            Some(t) => self.close(t),
            None => {
                self.active = None;
                None
            }
        }
    }

    fn close(&mut self, end_ns: u64) -> Option<DetectedCrossing> {
        let a = self.active.take()?;
        if ((end_ns - a.start_ns) as f64 * 1e-9) < self.cfg.min_s || self.fs <= 0.0 {
            return None;
        }
        let lag = (self.cfg.rms_window_s * 1e9) as u64;
        let from = self.index_at(a.start_ns.saturating_sub(lag));
        let to_max = self.index_at(a.t_mtvv).min(self.buf.len());
        let to_end = self.index_at(end_ns).min(self.buf.len());
        let x: Vec<f64> = self.buf.iter().copied().collect();
        let peak = band_peak(&x, from, to_end, self.fs, &self.cfg).unwrap_or(f64::NAN);
        let (dominant, harmonic, step) = if to_max > from + (2.0 * self.fs) as usize {
            let d = dominant_frequency(
                &x[from..to_max],
                self.fs,
                self.cfg.band_low_hz,
                self.cfg.band_high_hz.min(0.45 * self.fs),
            );
            match d {
                Some(f) => {
                    let h = ((f / self.cfg.nominal_step_hz).round() as u32).max(1);
                    (Some(f), Some(h), Some(f / h as f64))
                }
                None => (None, None, None),
            }
        } else {
            (None, None, None)
        };
        Some(DetectedCrossing {
            start_ns: a.start_ns,
            end_ns,
            dominant_hz: dominant,
            harmonic,
            step_hz: step,
            speed_mps: step.map(|s| s * self.cfg.step_length_m),
            peak_mps2: peak,
            mtvv_mps2: a.mtvv,
        })
    }
}

/// Largest |band-passed x| over `from..to`; the filter runs from the start of
/// `x` (the lead lets it settle).
fn band_peak(x: &[f64], from: usize, to: usize, fs: f64, c: &DetectorConfig) -> Option<f64> {
    if c.band_high_hz >= 0.5 * fs {
        return None;
    }
    let sos = butter(
        c.band_order,
        BandKind::BandPass(c.band_low_hz, c.band_high_hz),
        fs,
    )
    .ok()?;
    let mut f = SosFilter::new(&sos);
    let mut peak = 0.0f64;
    for (k, v) in x.iter().enumerate().take(to) {
        let y = f.process_sample(*v);
        if k >= from {
            peak = peak.max(y.abs());
        }
    }
    Some(peak)
}

/// Frequency of the largest spectral peak of `x` within `[lo, hi]` Hz: Hann
/// window, mean removed, zero-padded to 8x (at least) for a fine grid, and a
/// parabola through the log magnitudes of the top bin and its neighbours.
pub fn dominant_frequency(x: &[f64], fs: f64, lo: f64, hi: f64) -> Option<f64> {
    let n = x.len();
    if n < 8 || fs.is_nan() || fs <= 0.0 || hi.is_nan() || hi <= lo {
        return None;
    }
    let nfft = (8 * n).next_power_of_two();
    let mean = x.iter().sum::<f64>() / n as f64;
    let mut buf: Vec<Complex64> = (0..nfft)
        .map(|k| {
            if k < n {
                let w = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * k as f64 / (n - 1) as f64).cos();
                Complex64::new((x[k] - mean) * w, 0.0)
            } else {
                Complex64::new(0.0, 0.0)
            }
        })
        .collect();
    FftPlanner::new().plan_fft_forward(nfft).process(&mut buf);
    let df = fs / nfft as f64;
    let k_lo = ((lo / df).ceil() as usize).max(1);
    let k_hi = ((hi / df).floor() as usize).min(nfft / 2 - 1);
    if k_hi <= k_lo {
        return None;
    }
    let mag = |k: usize| buf[k].norm().max(1e-300).ln();
    let k = (k_lo..=k_hi).max_by(|&a, &b| mag(a).total_cmp(&mag(b)))?;
    if buf[k].norm() == 0.0 {
        return None;
    }
    let (a, b, c) = (mag(k - 1), mag(k), mag(k + 1));
    let den = a - 2.0 * b + c;
    let delta = if den.abs() > 0.0 {
        0.5 * (a - c) / den
    } else {
        0.0
    };
    Some((k as f64 + delta.clamp(-0.5, 0.5)) * df)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::AccelBlock;
    use crate::config::Config;
    use crate::model::{self, Direction, Path, SensorPoint, SimConfig, StepFrequency};
    use crate::pipeline::{Event, Pipeline, PipelineOptions};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    use std::sync::Arc;

    #[test]
    fn dominant_frequency_of_a_sine_is_found_between_bins() {
        let fs = 80.0;
        let x: Vec<f64> = (0..400)
            .map(|k| (2.0 * std::f64::consts::PI * 7.437 * k as f64 / fs).sin())
            .collect();
        let f = dominant_frequency(&x, fs, 1.0, 10.0).unwrap();
        assert!((f - 7.437).abs() < 0.005, "{f}");
        // A stronger component outside the band is ignored.
        let y: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(k, v)| v + 5.0 * (2.0 * std::f64::consts::PI * 15.0 * k as f64 / fs).sin())
            .collect();
        let f = dominant_frequency(&y, fs, 1.0, 10.0).unwrap();
        assert!((f - 7.437).abs() < 0.01, "{f}");
    }

    pub(crate) const ONE_CHANNEL: &str = r#"
[bridge]
name = "t"
span_m = 9.7
[[bridge.modes]]
frequency_hz = 7.66
damping_ratio = 0.014
modal_mass_kg = 405.0
shape = { kind = "bending", half_waves = 1 }
[[bridge.prediction_modes]]
frequency_hz = 7.63
damping_ratio = 0.0155
modal_mass_kg = 405.0
shape = { kind = "bending", half_waves = 1 }
[sensors]
layout = "list"
comfort_channel = "A11"
channels = [{ id = "A11", x_m = 4.85, y_m = 0.0 }]
"#;

    /// Quiet, one walker simulated with the embedded MSDA model (the truth
    /// simulator `synth` uses), quiet again; seeded sensor noise.
    fn synthetic_crossing(step_hz: f64, seed: u64) -> (Vec<AccelBlock>, f64) {
        let cfg = Config::parse(ONE_CHANNEL, std::path::Path::new("t.toml")).unwrap();
        let pred = model::predict(
            &cfg.prediction_model(),
            &cfg.walker.msda(72.0),
            &StepFrequency::Constant { hz: step_hz },
            &Path::Crossing {
                speed_mps: 1.3,
                lane_y_m: 0.0,
                direction: Direction::Forward,
            },
            &[SensorPoint {
                x_m: 4.85,
                y_m: 0.0,
            }],
            &SimConfig {
                tail_s: 6.0,
                ..SimConfig::default()
            },
        )
        .unwrap();
        let fs = pred.sample_rate_hz;
        let lead = (8.0 * fs) as usize;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 2e-3).unwrap();
        let mut x: Vec<f32> = vec![0.0; lead];
        x.extend(pred.accel[0].iter().map(|v| *v as f32));
        x.extend(std::iter::repeat_n(0.0, (6.0 * fs) as usize));
        for v in &mut x {
            *v += noise.sample(&mut rng) as f32;
        }
        let ch: Arc<[String]> = vec!["A11".to_string()].into();
        let blocks = x
            .chunks(256)
            .enumerate()
            .map(|(k, c)| AccelBlock {
                first_sample_ns: 1_000_000_000_000 + (k as f64 * 256.0 * 1e9 / fs).round() as u64,
                seq: k as u64,
                sample_rate_hz: fs,
                channels: ch.clone(),
                data: c.to_vec(),
            })
            .collect();
        (blocks, pred.exit_s)
    }

    fn detect(blocks: &[AccelBlock]) -> Vec<DetectedCrossing> {
        detect_then(blocks, false)
    }

    /// As [`detect`]; `end` = then the stream ends ([`CrossingDetector::finish`]).
    fn detect_then(blocks: &[AccelBlock], end: bool) -> Vec<DetectedCrossing> {
        let cfg = Config::parse(ONE_CHANNEL, std::path::Path::new("t.toml")).unwrap();
        let mut p = Pipeline::new(
            &cfg,
            PipelineOptions {
                emit_decimated: true,
                ..PipelineOptions::default()
            },
        );
        let mut d = CrossingDetector::new(DetectorConfig::from_config(&cfg));
        let mut ev = Vec::new();
        let mut found = Vec::new();
        for b in blocks {
            p.push(b, &mut ev);
            for e in ev.drain(..) {
                match e {
                    Event::Decimated {
                        first_t_ns,
                        sample_rate_hz,
                        rows,
                        fresh,
                        ..
                    } => d.samples(first_t_ns, sample_rate_hz, rows.into_iter(), fresh),
                    Event::Rms { t_ns, rms, .. } => found.extend(d.rms(t_ns, rms[0])),
                    _ => {}
                }
            }
        }
        if end {
            found.extend(d.finish());
        }
        found
    }

    #[test]
    fn finds_a_simulated_crossing_and_its_step_frequency() {
        for (step, seed) in [(1.80, 1), (1.90, 2), (2.00, 3)] {
            let (blocks, exit_s) = synthetic_crossing(step, seed);
            let found = detect(&blocks);
            assert_eq!(found.len(), 1, "step {step}: {found:?}");
            let c = &found[0];
            let start = (c.start_ns - blocks[0].first_sample_ns) as f64 * 1e-9;
            // The walker steps on at 8 s and off at 8 + exit_s.
            assert!(
                start > 8.0 && start < 8.0 + 0.5 * exit_s,
                "step {step}: start {start}"
            );
            let end = (c.end_ns - blocks[0].first_sample_ns) as f64 * 1e-9;
            assert!(end > 8.0 + exit_s, "step {step}: end {end}");
            assert_eq!(c.harmonic, Some(4), "step {step}: {c:?}");
            let est = c.step_hz.unwrap();
            assert!((est - step).abs() < 0.02, "step {step}: estimated {est}");
            assert!(c.peak_mps2 >= c.mtvv_mps2, "{c:?}");
        }
    }

    #[test]
    fn noise_alone_and_a_knock_are_not_crossings() {
        let (mut blocks, _) = synthetic_crossing(1.9, 4);
        let n = blocks.len();
        // Only the 8 s of noise before the walker.
        blocks.truncate((8.0 * 5120.0 / 256.0) as usize);
        assert!(detect(&blocks).is_empty());
        // A 0.3 s burst in the noise: RMS rises, but for less than min_s.
        for b in blocks.iter_mut().skip(10).take(6) {
            for (k, v) in b.data.iter_mut().enumerate() {
                *v += (0.5 * (k as f64 * 0.3).sin()) as f32;
            }
        }
        assert!(detect(&blocks).is_empty(), "of {n} blocks");
    }

    #[test]
    fn a_stream_ending_after_the_decay_closes_the_crossing_one_ending_during_it_does_not() {
        let (blocks, exit_s) = synthetic_crossing(1.9, 5);
        let full = detect(&blocks);
        assert_eq!(full.len(), 1);
        let t_of = |c: &DetectedCrossing| (c.end_ns - blocks[0].first_sample_ns) as f64 * 1e-9;
        let end = t_of(&full[0]);
        // Cut 1 s after the response fell below the off threshold: the 2 s
        // hold cannot run out, so only finish() reports it, ending where
        // the full stream's crossing ends.
        let cut = ((end + 1.0) * 5120.0 / 256.0) as usize;
        assert!(detect(&blocks[..cut]).is_empty());
        let closed = detect_then(&blocks[..cut], true);
        assert_eq!(closed.len(), 1);
        assert_eq!(closed[0].end_ns, full[0].end_ns);
        assert_eq!(closed[0].mtvv_mps2, full[0].mtvv_mps2);
        assert_eq!(closed[0].step_hz, full[0].step_hz);
        // Cut while the walker is still on the deck: incomplete, dropped.
        let mid = ((8.0 + 0.8 * exit_s) * 5120.0 / 256.0) as usize;
        assert!(detect_then(&blocks[..mid], true).is_empty());
    }
}
