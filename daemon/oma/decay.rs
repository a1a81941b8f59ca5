//! Free-decay damping (sec. 3.2's hammer test): an independent estimate of a
//! mode's damping from the decay after an impact or after a walker leaves.
//!
//! Two estimates on the same stretch of signal: the logarithmic decrement of
//! the peak envelope (a line through ln(peak) against peak time, peaks
//! refined by parabolic interpolation), then a least-squares fit of
//! A exp(-sigma t) cos(wd t + phi) to the samples themselves, started from
//! the first. The second does not suffer from the few samples per cycle
//! left after decimation, so it is the one reported.

use super::OmaError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FreeDecayConfig {
    /// Optional band-pass (low, high) Hz around the mode, applied forward and
    /// backward (zero phase) before the fit; `None` = data already filtered.
    pub band_hz: Option<(f64, f64)>,
    /// First sample of the decay; `None` = the largest |x| after filtering.
    pub start: Option<usize>,
    /// The fit stops at the first positive peak below this fraction of the
    /// first one (the rest is mostly noise).
    pub min_peak_fraction: f64,
}

impl Default for FreeDecayConfig {
    fn default() -> Self {
        FreeDecayConfig {
            band_hz: None,
            start: None,
            min_peak_fraction: 0.1,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FreeDecayFit {
    /// Undamped natural frequency.
    pub frequency_hz: f64,
    pub damped_frequency_hz: f64,
    /// Fraction of critical, from the waveform fit.
    pub damping_ratio: f64,
    /// Logarithmic decrement per cycle, from the waveform fit.
    pub log_decrement: f64,
    /// Damping ratio from the peak envelope alone.
    pub envelope_damping_ratio: f64,
    /// Coefficient of determination of the waveform fit (1 = perfect).
    pub r_squared: f64,
    /// Coefficient of determination of the ln(peak) line.
    pub envelope_r_squared: f64,
    pub n_cycles: usize,
    /// Samples [start, end) used.
    pub start: usize,
    pub end: usize,
}

/// Frequency and damping of a free decay sampled at `fs`.
pub fn free_decay(x: &[f64], fs: f64, cfg: &FreeDecayConfig) -> Result<FreeDecayFit, OmaError> {
    if !(fs.is_finite() && fs > 0.0) {
        return Err(OmaError::BadSampleRate(fs));
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(OmaError::NonFinite { channel: 0 });
    }
    if x.len() < 8 {
        return Err(OmaError::NotEnoughData {
            columns: x.len(),
            needed: 8,
        });
    }
    let filtered;
    let y: &[f64] = match cfg.band_hz {
        Some((lo, hi)) => {
            if !(lo > 0.0 && hi > lo && hi < fs / 2.0) {
                return Err(OmaError::BadConfig(format!(
                    "band ({lo}, {hi}) Hz at fs {fs}"
                )));
            }
            filtered = bandpass_zero_phase(x, fs, lo, hi);
            &filtered
        }
        None => x,
    };
    let start = match cfg.start {
        Some(s) if s < y.len() => s,
        Some(s) => {
            return Err(OmaError::BadConfig(format!(
                "start {s} beyond {} samples",
                y.len()
            )))
        }
        None => (0..y.len())
            .max_by(|&a, &b| y[a].abs().total_cmp(&y[b].abs()))
            .unwrap_or(0),
    };
    // Positive peaks: the largest sample of each positive lobe, lobes split
    // with hysteresis so that noise near a crest cannot make extra peaks;
    // parabolic refinement through the crest's neighbours.
    let h = 0.5 * cfg.min_peak_fraction * y[start].abs();
    let mut peaks: Vec<(f64, f64)> = Vec::new();
    let mut end = y.len();
    let mut lobe: Option<usize> = None;
    for k in start..y.len() {
        if y[k] > h {
            lobe = Some(match lobe {
                Some(m) if y[m] >= y[k] => m,
                _ => k,
            });
        } else if y[k] < -h {
            let Some(m) = lobe.take() else { continue };
            if m == 0 || m + 1 >= y.len() {
                continue;
            }
            let (a, b, c) = (y[m - 1], y[m], y[m + 1]);
            let den = a - 2.0 * b + c;
            let dk = if den < 0.0 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let amp = b - 0.25 * (a - c) * dk;
            if let Some(&(_, first)) = peaks.first() {
                if amp < cfg.min_peak_fraction * first {
                    end = m;
                    break;
                }
            }
            peaks.push(((m - start) as f64 + dk, amp));
        }
    }
    if peaks.len() < 4 {
        return Err(OmaError::NotEnoughData {
            columns: peaks.len(),
            needed: 4,
        });
    }
    let t: Vec<f64> = peaks.iter().map(|p| p.0 / fs).collect();
    let lnp: Vec<f64> = peaks.iter().map(|p| p.1.ln()).collect();
    let (slope, _, env_r2) = line_fit(&t, &lnp);
    let idx: Vec<f64> = (0..peaks.len()).map(|k| k as f64).collect();
    let (period, _, _) = line_fit(&idx, &t);
    let wd0 = 2.0 * PI / period;
    let sigma0 = -slope;
    let env_zeta = sigma0 / (wd0 * wd0 + sigma0 * sigma0).sqrt();

    let seg = &y[start..end];
    let (sigma, wd, r2) = fit_damped_cosine(seg, fs, sigma0, wd0);
    let wn = (wd * wd + sigma * sigma).sqrt();
    Ok(FreeDecayFit {
        frequency_hz: wn / (2.0 * PI),
        damped_frequency_hz: wd / (2.0 * PI),
        damping_ratio: sigma / wn,
        log_decrement: 2.0 * PI * sigma / wd,
        envelope_damping_ratio: env_zeta,
        r_squared: r2,
        envelope_r_squared: env_r2,
        n_cycles: peaks.len(),
        start,
        end,
    })
}

/// Least-squares line y = a x + b; returns (a, b, R^2).
fn line_fit(x: &[f64], y: &[f64]) -> (f64, f64, f64) {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    let a = sxy / sxx;
    let r2 = if syy > 0.0 {
        sxy * sxy / (sxx * syy)
    } else {
        1.0
    };
    (a, my - a * mx, r2)
}

/// Residual sum of squares of the best (a, b) for fixed (sigma, wd) in
/// exp(-sigma t) (a cos wd t + b sin wd t) (variable projection).
fn projected_rss(y: &[f64], fs: f64, sigma: f64, wd: f64) -> f64 {
    let (mut cc, mut cs, mut ss, mut yc, mut ys) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, &v) in y.iter().enumerate() {
        let t = k as f64 / fs;
        let e = (-sigma * t).exp();
        let (c, s) = ((wd * t).cos() * e, (wd * t).sin() * e);
        cc += c * c;
        cs += c * s;
        ss += s * s;
        yc += v * c;
        ys += v * s;
    }
    let det = cc * ss - cs * cs;
    let yy: f64 = y.iter().map(|v| v * v).sum();
    if det.abs() < 1e-300 {
        return yy;
    }
    let a = (yc * ss - ys * cs) / det;
    let b = (ys * cc - yc * cs) / det;
    (yy - a * yc - b * ys).max(0.0)
}

/// Levenberg-Marquardt on (sigma, wd) of the projected residual, with
/// central-difference derivatives of the RSS (a 2-parameter problem).
fn fit_damped_cosine(y: &[f64], fs: f64, sigma0: f64, wd0: f64) -> (f64, f64, f64) {
    let f = |s: f64, w: f64| projected_rss(y, fs, s, w);
    let (mut s, mut w) = (sigma0.max(1e-6), wd0);
    let mut cur = f(s, w);
    let mut lambda = 1e-3;
    for _ in 0..100 {
        let (hs, hw) = (1e-4 * w.max(1.0) * 1e-2, 1e-6 * w);
        let g = [
            (f(s + hs, w) - f(s - hs, w)) / (2.0 * hs),
            (f(s, w + hw) - f(s, w - hw)) / (2.0 * hw),
        ];
        let hss = (f(s + hs, w) - 2.0 * cur + f(s - hs, w)) / (hs * hs);
        let hww = (f(s, w + hw) - 2.0 * cur + f(s, w - hw)) / (hw * hw);
        let hsw = (f(s + hs, w + hw) - f(s + hs, w - hw) - f(s - hs, w + hw) + f(s - hs, w - hw))
            / (4.0 * hs * hw);
        let mut improved = false;
        for _ in 0..20 {
            let (a11, a22) = (
                hss.abs() * (1.0 + lambda) + 1e-30,
                hww.abs() * (1.0 + lambda) + 1e-30,
            );
            let det = a11 * a22 - hsw * hsw;
            if det <= 0.0 {
                lambda *= 10.0;
                continue;
            }
            let ds = -(a22 * g[0] - hsw * g[1]) / det;
            let dw = -(a11 * g[1] - hsw * g[0]) / det;
            let (ns, nw) = (s + ds, w + dw);
            let val = f(ns, nw);
            // The envelope estimate is never off by more than this; a step
            // outside has wandered to a degenerate (growing) fit.
            let plausible = ns >= 0.0 && (nw - wd0).abs() < 0.2 * wd0;
            if val < cur && ns.is_finite() && plausible {
                let rel = (cur - val) / cur.max(1e-300);
                s = ns;
                w = nw;
                cur = val;
                lambda = (lambda * 0.3).max(1e-9);
                improved = rel > 1e-14;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let tss: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    let r2 = if tss > 0.0 { 1.0 - cur / tss } else { 0.0 };
    (s, w, r2)
}

/// RBJ constant-peak band-pass biquad, run forward then backward.
fn bandpass_zero_phase(x: &[f64], fs: f64, lo: f64, hi: f64) -> Vec<f64> {
    let fc = (lo * hi).sqrt();
    let q = fc / (hi - lo);
    let w0 = 2.0 * PI * fc / fs;
    let alpha = w0.sin() / (2.0 * q);
    let a0 = 1.0 + alpha;
    let (b0, b2) = (alpha / a0, -alpha / a0);
    let (a1, a2) = (-2.0 * w0.cos() / a0, (1.0 - alpha) / a0);
    let run = |input: &mut Vec<f64>| {
        let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
        for v in input.iter_mut() {
            let out = b0 * *v + b2 * x2 - a1 * y1 - a2 * y2;
            x2 = x1;
            x1 = *v;
            y2 = y1;
            y1 = out;
            *v = out;
        }
    };
    let mut y = x.to_vec();
    run(&mut y);
    y.reverse();
    run(&mut y);
    y.reverse();
    y
}

#[cfg(test)]
mod tests {
    use super::super::synthetic::free_decay_signal;
    use super::*;

    #[test]
    fn clean_decay_at_80hz_recovers_damping_within_005_pp() {
        // Sec. 3.2: mode 1 free-decay damping 1.55 % at about 7.6 Hz.
        for (seed, fs) in [(1u64, 80.0), (2, 80.0), (3, 512.0)] {
            let x = free_decay_signal(7.63, 0.0155, fs, (30.0 * fs) as usize, 40, 0.005, seed);
            let fit = free_decay(&x, fs, &FreeDecayConfig::default()).unwrap();
            assert!((fit.damping_ratio - 0.0155).abs() < 0.0005, "{fit:?}");
            assert!((fit.frequency_hz - 7.63).abs() < 0.005, "{fit:?}");
            assert!(fit.r_squared > 0.99, "{fit:?}");
            assert!(fit.start >= 40);
        }
    }

    #[test]
    fn envelope_estimate_alone_is_close_on_a_finely_sampled_decay() {
        let x = free_decay_signal(2.0, 0.03, 1000.0, 10000, 0, 0.0, 0);
        let fit = free_decay(&x, 1000.0, &FreeDecayConfig::default()).unwrap();
        assert!((fit.envelope_damping_ratio - 0.03).abs() < 2e-4, "{fit:?}");
        assert!(fit.envelope_r_squared > 0.9999);
        assert!((fit.log_decrement - 2.0 * PI * 0.03 / (1.0f64 - 0.0009).sqrt()).abs() < 1e-4);
    }

    #[test]
    fn band_pass_isolates_one_mode_of_two() {
        let fs = 400.0;
        let a = free_decay_signal(7.66, 0.014, fs, 12000, 0, 0.0, 0);
        let b = free_decay_signal(15.01, 0.01, fs, 12000, 0, 0.002, 9);
        let x: Vec<f64> = a.iter().zip(&b).map(|(u, v)| u + 0.8 * v).collect();
        let cfg = FreeDecayConfig {
            band_hz: Some((6.0, 9.5)),
            ..Default::default()
        };
        let fit = free_decay(&x, fs, &cfg).unwrap();
        assert!((fit.frequency_hz - 7.66).abs() < 0.02, "{fit:?}");
        assert!((fit.damping_ratio - 0.014).abs() < 0.001, "{fit:?}");
        // Unfiltered, the two-mode signal is not one damped cosine.
        let raw = free_decay(&x, fs, &FreeDecayConfig::default());
        assert!(raw.map_or(true, |f| f.r_squared < 0.95));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(free_decay(&[], 80.0, &FreeDecayConfig::default()).is_err());
        assert!(free_decay(&[0.0; 10], 80.0, &FreeDecayConfig::default()).is_err());
        assert!(free_decay(&[f64::NAN; 10], 80.0, &FreeDecayConfig::default()).is_err());
        let cfg = FreeDecayConfig {
            band_hz: Some((5.0, 50.0)),
            ..Default::default()
        };
        assert!(free_decay(&[1.0; 100], 80.0, &cfg).is_err());
    }
}
