//! Welch power spectral density: periodic Hann window, configurable segment
//! length and overlap (default 50 %), mean removed per segment, one-sided,
//! density scaling in (unit)^2/Hz — the same estimate as
//! `scipy.signal.welch(x, fs, window='hann', nperseg=L, noverlap=L/2,
//! detrend='constant', scaling='density')`. Cross-PSD with scipy's
//! convention `Pxy = conj(X) Y`.
//!
//! Integrating the density over frequency gives the variance (Parseval).

use super::{check_fs, DspError};
use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};
use std::f64::consts::PI;
use std::sync::Arc;

#[derive(Debug, Clone, PartialEq)]
pub struct WelchConfig {
    /// Samples per segment (also the FFT length), >= 2.
    pub segment_len: usize,
    /// Samples shared by consecutive segments, < segment_len.
    pub overlap: usize,
    /// Subtract each segment's mean before windowing (scipy's 'constant').
    pub detrend_mean: bool,
}

impl WelchConfig {
    /// Hann, 50 % overlap, mean removed.
    pub fn new(segment_len: usize) -> WelchConfig {
        WelchConfig {
            segment_len,
            overlap: segment_len / 2,
            detrend_mean: true,
        }
    }
}

/// A one-sided spectrum: `values[i]` at `freqs[i] = i fs / segment_len`.
#[derive(Debug, Clone, PartialEq)]
pub struct WelchPsd<T = f64> {
    pub freqs: Vec<f64>,
    pub values: Vec<T>,
    pub n_segments: usize,
}

impl WelchPsd<f64> {
    /// Frequency resolution (bin width) in Hz.
    pub fn df(&self) -> f64 {
        self.freqs.get(1).copied().unwrap_or(0.0)
    }

    /// Integral of the density over all bins (rectangle rule) = variance.
    pub fn integral(&self) -> f64 {
        self.values.iter().sum::<f64>() * self.df()
    }

    /// Frequency of the largest bin.
    pub fn peak_freq(&self) -> f64 {
        let i = (0..self.values.len()).fold(0, |m, i| {
            if self.values[i] > self.values[m] {
                i
            } else {
                m
            }
        });
        self.freqs[i]
    }
}

/// Reusable Welch estimator (window and FFT plan built once).
pub struct Welch {
    cfg: WelchConfig,
    fs: f64,
    window: Vec<f64>,
    scale: f64,
    fft: Arc<dyn Fft<f64>>,
}

impl std::fmt::Debug for Welch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Welch")
            .field("cfg", &self.cfg)
            .field("fs", &self.fs)
            .finish()
    }
}

impl Welch {
    pub fn new(cfg: &WelchConfig, fs: f64) -> Result<Welch, DspError> {
        check_fs(fs)?;
        if cfg.segment_len < 2 || cfg.overlap >= cfg.segment_len {
            return Err(DspError::Parameter(format!(
                "bad Welch segmentation {cfg:?}"
            )));
        }
        let n = cfg.segment_len;
        let window: Vec<f64> = (0..n)
            .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos())
            .collect();
        let scale = 1.0 / (fs * window.iter().map(|w| w * w).sum::<f64>());
        let fft = FftPlanner::new().plan_fft_forward(n);
        Ok(Welch {
            cfg: cfg.clone(),
            fs,
            window,
            scale,
            fft,
        })
    }

    fn n_segments(&self, len: usize) -> usize {
        let l = self.cfg.segment_len;
        if len < l {
            0
        } else {
            (len - l) / (l - self.cfg.overlap) + 1
        }
    }

    fn spectrum(&self, seg: &[f64], buf: &mut [Complex64]) {
        let mean = if self.cfg.detrend_mean {
            seg.iter().sum::<f64>() / seg.len() as f64
        } else {
            0.0
        };
        for ((b, &x), &w) in buf.iter_mut().zip(seg).zip(&self.window) {
            *b = Complex64::new((x - mean) * w, 0.0);
        }
        self.fft.process(buf);
    }

    fn one_sided_factor(&self, i: usize) -> f64 {
        let n = self.cfg.segment_len;
        if i == 0 || (n.is_multiple_of(2) && i == n / 2) {
            1.0
        } else {
            2.0
        }
    }

    fn freqs(&self) -> Vec<f64> {
        let n = self.cfg.segment_len;
        (0..n / 2 + 1)
            .map(|i| i as f64 * self.fs / n as f64)
            .collect()
    }

    /// Auto-spectral density of `x`. Errors if `x` is shorter than a segment.
    pub fn psd(&self, x: &[f64]) -> Result<WelchPsd, DspError> {
        let m = self.n_segments(x.len());
        if m == 0 {
            return Err(DspError::Parameter(format!(
                "{} samples < one segment of {}",
                x.len(),
                self.cfg.segment_len
            )));
        }
        let (n, step) = (
            self.cfg.segment_len,
            self.cfg.segment_len - self.cfg.overlap,
        );
        let mut acc = vec![0.0; n / 2 + 1];
        let mut buf = vec![Complex64::new(0.0, 0.0); n];
        for s in 0..m {
            self.spectrum(&x[s * step..s * step + n], &mut buf);
            for (a, b) in acc.iter_mut().zip(&buf) {
                *a += b.norm_sqr();
            }
        }
        let values = acc
            .iter()
            .enumerate()
            .map(|(i, a)| a * self.scale * self.one_sided_factor(i) / m as f64)
            .collect();
        Ok(WelchPsd {
            freqs: self.freqs(),
            values,
            n_segments: m,
        })
    }

    /// Cross-spectral density `Pxy = conj(X) Y` of two equally long signals.
    pub fn csd(&self, x: &[f64], y: &[f64]) -> Result<WelchPsd<Complex64>, DspError> {
        if x.len() != y.len() {
            return Err(DspError::OutputLength {
                got: y.len(),
                expected: x.len(),
            });
        }
        let m = self.n_segments(x.len());
        if m == 0 {
            return Err(DspError::Parameter(format!(
                "{} samples < one segment of {}",
                x.len(),
                self.cfg.segment_len
            )));
        }
        let (n, step) = (
            self.cfg.segment_len,
            self.cfg.segment_len - self.cfg.overlap,
        );
        let mut acc = vec![Complex64::new(0.0, 0.0); n / 2 + 1];
        let mut bx = vec![Complex64::new(0.0, 0.0); n];
        let mut by = bx.clone();
        for s in 0..m {
            self.spectrum(&x[s * step..s * step + n], &mut bx);
            self.spectrum(&y[s * step..s * step + n], &mut by);
            for ((a, p), q) in acc.iter_mut().zip(&bx).zip(&by) {
                *a += p.conj() * q;
            }
        }
        let values = acc
            .iter()
            .enumerate()
            .map(|(i, a)| a * (self.scale * self.one_sided_factor(i) / m as f64))
            .collect();
        Ok(WelchPsd {
            freqs: self.freqs(),
            values,
            n_segments: m,
        })
    }
}

/// One-shot Welch PSD of `x` sampled at `fs`.
pub fn welch(x: &[f64], fs: f64, cfg: &WelchConfig) -> Result<WelchPsd, DspError> {
    Welch::new(cfg, fs)?.psd(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
    }

    #[test]
    fn parseval_integral_equals_variance_of_white_noise() {
        let x: Vec<f64> = noise(80_000, 3).iter().map(|v| 0.3 * v + 1.5).collect();
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
        let p = welch(&x, 80.0, &WelchConfig::new(512)).unwrap();
        assert_eq!(p.n_segments, 311);
        let rel = (p.integral() - var) / var;
        assert!(
            rel.abs() < 0.02,
            "integral {} vs variance {var}",
            p.integral()
        );
        // White: the level is var / (fs / 2) everywhere (away from DC).
        let flat = var / 40.0;
        let mid = p.values[100..200].iter().sum::<f64>() / 100.0;
        assert!(((mid - flat) / flat).abs() < 0.05);
    }

    #[test]
    fn sine_peak_is_at_its_frequency_with_power_a2_over_2() {
        let fs = 80.0;
        let a = 2.0;
        let f = 7.66;
        let n = 48_000;
        let z = noise(n, 5);
        let x: Vec<f64> = (0..n)
            .map(|k| a * (2.0 * PI * f * k as f64 / fs).sin() + 0.01 * z[k])
            .collect();
        let p = welch(&x, fs, &WelchConfig::new(2048)).unwrap();
        assert!(
            (p.peak_freq() - f).abs() <= p.df() / 2.0 + 1e-12,
            "peak at {}",
            p.peak_freq()
        );
        // Power of the tone = sum of its Hann main lobe (+-4 bins).
        let i0 = (f / p.df()).round() as usize;
        let power: f64 = p.values[i0 - 4..=i0 + 4].iter().sum::<f64>() * p.df();
        assert!(
            (power - a * a / 2.0).abs() < 0.01 * a * a / 2.0,
            "tone power {power}"
        );
    }

    #[test]
    fn matches_slow_dft_oracle_and_csd_of_self() {
        let x = noise(100, 9);
        let cfg = WelchConfig::new(16);
        let fs = 10.0;
        let w = Welch::new(&cfg, fs).unwrap();
        let got = w.psd(&x).unwrap();
        // Oracle written from the definition, no FFT.
        let n = 16;
        let step = 8;
        let m = (x.len() - n) / step + 1;
        let win: Vec<f64> = (0..n)
            .map(|i| (PI * i as f64 / n as f64).sin().powi(2))
            .collect();
        let u: f64 = win.iter().map(|v| v * v).sum();
        for (kbin, &g) in got.values.iter().enumerate() {
            let mut acc = 0.0;
            for s in 0..m {
                let seg = &x[s * step..s * step + n];
                let mean = seg.iter().sum::<f64>() / n as f64;
                let (mut re, mut im) = (0.0, 0.0);
                for (i, v) in seg.iter().enumerate() {
                    let ph = -2.0 * PI * (kbin * i) as f64 / n as f64;
                    re += (v - mean) * win[i] * ph.cos();
                    im += (v - mean) * win[i] * ph.sin();
                }
                acc += re * re + im * im;
            }
            let one_sided = if kbin == 0 || kbin == n / 2 { 1.0 } else { 2.0 };
            let want = acc / m as f64 / (fs * u) * one_sided;
            assert!(
                (g - want).abs() < 1e-12 * (1.0 + want),
                "bin {kbin}: {g} vs {want}"
            );
        }
        let c = w.csd(&x, &x).unwrap();
        for (a, b) in c.values.iter().zip(&got.values) {
            assert!((a.re - b).abs() < 1e-12 && a.im.abs() < 1e-12);
        }
        // Delayed copy: cross-phase is -2 pi f d.
        let y: Vec<f64> = std::iter::once(0.0)
            .chain(x[..99].iter().copied())
            .collect();
        let c = w.csd(&x, &y).unwrap();
        assert!(c.values[1].im < 0.0);
    }

    #[test]
    fn bad_requests_are_errors() {
        assert!(welch(&[0.0; 10], 80.0, &WelchConfig::new(16)).is_err());
        assert!(welch(
            &[0.0; 100],
            80.0,
            &WelchConfig {
                segment_len: 16,
                overlap: 16,
                detrend_mean: true
            }
        )
        .is_err());
        assert!(welch(&[0.0; 100], -1.0, &WelchConfig::new(16)).is_err());
    }
}
