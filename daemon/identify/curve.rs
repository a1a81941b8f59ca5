//! The 1 s running RMS curve shared by measured and predicted signals, and
//! the J2 misfit between two such curves.

use super::IdentifyError;
use crate::dsp::{butter, BandKind, RunningRms, Sos, SosFilter};

/// The comfort processing a curve is taken with: the configuration's
/// `[processing]` band and RMS window (`ProcessingConfig::curve_band`), so
/// that identified and diagnosed curves are the figures the pipeline reports.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveBand {
    pub low_hz: f64,
    pub high_hz: f64,
    /// Butterworth order per band edge (`butter` convention: 2N poles in all).
    pub order: usize,
    /// Running RMS window (ISO 2631-1 MTVV: 1 s).
    pub rms_window_s: f64,
}

impl Default for CurveBand {
    /// Sec. 3.3: 1-10 Hz, order 4 per edge, 1 s.
    fn default() -> Self {
        CurveBand {
            low_hz: 1.0,
            high_hz: 10.0,
            order: 4,
            rms_window_s: 1.0,
        }
    }
}

/// Where a curve is sampled: t_j = j * step_s after entry, j = 0..n with
/// t_n <= exit + after_exit_s; and the processing it is taken with.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveWindow {
    pub step_s: f64,
    /// The curve continues this long after the walker steps off, so that the
    /// free decay (which carries the structural damping) is part of the fit.
    pub after_exit_s: f64,
    #[serde(default)]
    pub band: CurveBand,
}

impl Default for CurveWindow {
    fn default() -> Self {
        CurveWindow {
            step_s: 0.1,
            after_exit_s: 1.0,
            band: CurveBand::default(),
        }
    }
}

impl CurveWindow {
    /// Number of curve points for a walker on the span for `exit_s`.
    pub fn n_points(&self, exit_s: f64) -> usize {
        // The epsilon keeps 8.4999999 from losing the point at 8.5 s.
        ((exit_s + self.after_exit_s) / self.step_s + 1e-9).floor() as usize + 1
    }

    pub fn validate(&self) -> Result<(), IdentifyError> {
        let ok = self.step_s.is_finite()
            && self.step_s > 0.0
            && self.after_exit_s.is_finite()
            && self.after_exit_s >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(IdentifyError::Config(format!("bad curve window {self:?}")))
        }
    }
}

/// Reusable band-pass + running RMS for one sample rate: the optimiser's hot
/// loop calls [`CurveProcessor::curve_into`] once per trial per evaluation
/// and nothing allocates after the first call.
#[derive(Debug, Clone)]
pub struct CurveProcessor {
    fs: f64,
    sos: Sos,
    filter: SosFilter,
    rms: RunningRms,
}

impl CurveProcessor {
    pub fn new(fs: f64, band: &CurveBand) -> Result<CurveProcessor, IdentifyError> {
        let sos = butter(
            band.order,
            BandKind::BandPass(band.low_hz, band.high_hz),
            fs,
        )?;
        Ok(CurveProcessor {
            fs,
            filter: SosFilter::new(&sos),
            sos,
            rms: RunningRms::new(band.rms_window_s, fs)?,
        })
    }

    pub fn sample_rate_hz(&self) -> f64 {
        self.fs
    }

    pub fn sos(&self) -> &Sos {
        &self.sos
    }

    /// The curve of `signal` (sample k at `t0_s + k / fs`, t = 0 at entry)
    /// at t_j = j * step_s, j = 0..n_points, written into `out` (cleared).
    ///
    /// Processing: subtract the mean of the samples before entry (if any:
    /// a sensor offset would otherwise ring through the high-pass edge at
    /// the start), band-pass, running RMS from the first sample on (its
    /// zero-padded start means a signal that starts at entry, like a
    /// simulation, is treated exactly as if preceded by zeros), then the
    /// running RMS at the sample nearest each t_j.
    pub fn curve_into(
        &mut self,
        signal: &[f64],
        t0_s: f64,
        step_s: f64,
        n_points: usize,
        out: &mut Vec<f64>,
        label: &str,
    ) -> Result<(), IdentifyError> {
        out.clear();
        let fs = self.fs;
        if !(t0_s.is_finite() && t0_s * fs <= 0.5) {
            return Err(IdentifyError::BadTrial {
                trial: label.to_string(),
                what: format!("signal starts at {t0_s} s, after the walker's entry"),
            });
        }
        if !(step_s.is_finite() && step_s > 0.0) {
            return Err(IdentifyError::Config(format!("curve step {step_s}")));
        }
        if n_points == 0 {
            return Ok(());
        }
        let index = |j: usize| ((j as f64 * step_s - t0_s) * fs).round() as usize;
        let last = index(n_points - 1);
        if last >= signal.len() {
            return Err(IdentifyError::SignalTooShort {
                trial: label.to_string(),
                covers_s: t0_s + signal.len() as f64 / fs,
                needs_s: (n_points - 1) as f64 * step_s,
            });
        }
        if signal.iter().any(|v| !v.is_finite()) {
            return Err(IdentifyError::BadTrial {
                trial: label.to_string(),
                what: "non-finite samples".to_string(),
            });
        }
        let n_pre = ((-t0_s * fs).ceil().max(0.0) as usize).min(signal.len());
        let offset = if n_pre > 0 {
            signal[..n_pre].iter().sum::<f64>() / n_pre as f64
        } else {
            0.0
        };
        self.filter.reset();
        self.rms.reset();
        out.reserve(n_points);
        let mut j = 0;
        let mut next = index(0);
        for (k, &x) in signal[..=last].iter().enumerate() {
            let y = self.filter.process_sample(x - offset);
            let r = self.rms.push(y);
            // Several t_j can round to one sample when step_s < 1/fs.
            while k == next {
                out.push(r);
                j += 1;
                if j == n_points {
                    return Ok(());
                }
                next = index(j);
            }
        }
        Ok(())
    }
}

/// One-shot [`CurveProcessor::curve_into`] for a signal starting at
/// `t0_s` after entry, with the walker stepping off at `exit_s`.
pub fn rms_curve(
    signal: &[f64],
    fs: f64,
    t0_s: f64,
    exit_s: f64,
    window: &CurveWindow,
) -> Result<Vec<f64>, IdentifyError> {
    window.validate()?;
    let mut p = CurveProcessor::new(fs, &window.band)?;
    let mut out = Vec::new();
    p.curve_into(
        signal,
        t0_s,
        window.step_s,
        window.n_points(exit_s),
        &mut out,
        "signal",
    )?;
    Ok(out)
}

/// J2 in percent: the RMSE between two curves sampled at the same times,
/// divided by the measured curve's maximum (its MTVV, in the 1 s running
/// RMS sense), times 100.
///
/// Why the MTVV: it is the comfort figure the curves exist to predict, so
/// J2 = 5 % reads "the curve is off by 5 % of the comfort value on
/// average", the same for a light and a heavy walker; normalising by the
/// curve's mean would weigh the quiet entry and decay phases more the
/// longer the window runs. The same definition is used by identification,
/// the 5 % validity cut, the parametric and diagnostic reports.
///
/// `None` when the lengths differ, the curves are empty or the measured
/// curve is zero.
pub fn j2_pct(predicted: &[f64], measured: &[f64]) -> Option<f64> {
    if predicted.len() != measured.len() || measured.is_empty() {
        return None;
    }
    let mtvv = measured.iter().copied().fold(0.0, f64::max);
    if mtvv.is_nan() || mtvv <= 0.0 {
        return None;
    }
    let ss: f64 = predicted
        .iter()
        .zip(measured)
        .map(|(p, m)| (p - m) * (p - m))
        .sum();
    Some(100.0 * (ss / measured.len() as f64).sqrt() / mtvv)
}

/// Point-wise mean of curves of possibly different lengths: point j averages
/// the curves that reach j (the window ends at each trial's own exit + 1 s).
pub fn mean_curve(curves: &[&[f64]]) -> Vec<f64> {
    let mut out = Vec::new();
    mean_curve_into(curves.iter().copied(), &mut out);
    out
}

pub(crate) fn mean_curve_into<'a>(curves: impl Iterator<Item = &'a [f64]>, out: &mut Vec<f64>) {
    out.clear();
    let mut count: Vec<u32> = Vec::new();
    for c in curves {
        if c.len() > out.len() {
            out.resize(c.len(), 0.0);
            count.resize(c.len(), 0);
        }
        for (j, v) in c.iter().enumerate() {
            out[j] += v;
            count[j] += 1;
        }
    }
    for (o, n) in out.iter_mut().zip(&count) {
        *o /= *n as f64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_curve_follows_the_configured_band_and_window() {
        // 7.6 Hz at amplitude 2: in the 1-10 Hz band its RMS is 2/sqrt(2)
        // less the Butterworth's roll-off 2.4 Hz below its upper edge (~2 %);
        // a 1-4 Hz band (4 poles on the upper edge, 24 dB per octave: about
        // 30 dB down at 7.6 Hz) removes nearly all of it. A 2 s window averages the same steady sine to the same RMS.
        let fs = 80.0;
        let sig: Vec<f64> = (0..1200)
            .map(|k| 2.0 * (2.0 * PI * 7.6 * k as f64 / fs).sin())
            .collect();
        let w = CurveWindow::default();
        let narrow = CurveWindow {
            band: CurveBand {
                high_hz: 4.0,
                ..CurveBand::default()
            },
            ..w
        };
        let long = CurveWindow {
            band: CurveBand {
                rms_window_s: 2.0,
                ..CurveBand::default()
            },
            ..w
        };
        let at = |w: &CurveWindow, k: usize| rms_curve(&sig, fs, -1.0, 10.0, w).unwrap()[k];
        assert!(
            (at(&w, 60) / 2f64.sqrt() - 1.0).abs() < 0.03,
            "{}",
            at(&w, 60)
        );
        assert!(at(&narrow, 60) < 0.05 * at(&w, 60), "{}", at(&narrow, 60));
        assert!((at(&long, 60) / at(&w, 60) - 1.0).abs() < 0.01);
        // At entry, 1 s after the signal starts, the 1 s window is full and
        // the 2 s one half: RMS 1/sqrt(2) of it.
        assert!(
            at(&long, 0) < 0.8 * at(&w, 0),
            "{} {}",
            at(&long, 0),
            at(&w, 0)
        );
    }

    #[test]
    fn sine_in_band_gives_amplitude_over_sqrt2() {
        // Closed form: a steady sine of amplitude A in the pass band has a
        // 1 s RMS of A / sqrt(2) (the window holds whole periods at 5 Hz).
        let fs = 80.0;
        let sig: Vec<f64> = (0..1200)
            .map(|k| 2.0 * (2.0 * PI * 5.0 * k as f64 / fs).sin() + 0.3)
            .collect();
        let w = CurveWindow::default();
        let c = rms_curve(&sig, fs, -1.0, 10.0, &w).unwrap();
        assert_eq!(c.len(), 111);
        let late = c[60];
        assert!((late - 2.0 / 2f64.sqrt()).abs() < 0.01, "{late}");
        // Zero-padded start: the curve ramps up, it never overshoots.
        assert!(c.iter().all(|&v| v < 1.45));
    }

    #[test]
    fn out_of_band_is_rejected_and_offset_removed() {
        let fs = 80.0;
        // 0.2 Hz and 25 Hz (both outside 1-10 Hz) plus a constant offset.
        let sig: Vec<f64> = (0..1200)
            .map(|k| {
                let t = k as f64 / fs;
                5.0 + (2.0 * PI * 0.2 * t).sin() + (2.0 * PI * 25.0 * t).sin()
            })
            .collect();
        let c = rms_curve(&sig, fs, -1.0, 10.0, &CurveWindow::default()).unwrap();
        let late = c[60..].iter().copied().fold(0.0, f64::max);
        assert!(late < 0.05, "{late}");
    }

    #[test]
    fn predicted_start_equals_zero_padded_measured() {
        // The same response given from entry on (t0 = 0) or preceded by one
        // second of zeros (t0 = -1) must give the same curve.
        let fs = 80.0;
        let resp: Vec<f64> = (0..800)
            .map(|k| (2.0 * PI * 7.6 * k as f64 / fs).sin() * (k as f64 / 400.0))
            .collect();
        let mut padded = vec![0.0; 80];
        padded.extend_from_slice(&resp);
        let w = CurveWindow::default();
        let a = rms_curve(&resp, fs, 0.0, 8.0, &w).unwrap();
        let b = rms_curve(&padded, fs, -1.0, 8.0, &w).unwrap();
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-12);
        }
    }

    #[test]
    fn short_or_bad_signals_are_typed_errors() {
        let w = CurveWindow::default();
        let sig = vec![0.0; 100];
        assert!(matches!(
            rms_curve(&sig, 80.0, -1.0, 8.0, &w),
            Err(IdentifyError::SignalTooShort { .. })
        ));
        assert!(rms_curve(&sig, 80.0, 0.5, 0.1, &w).is_err());
        let mut nan = vec![0.0; 1000];
        nan[3] = f64::NAN;
        assert!(rms_curve(&nan, 80.0, -1.0, 1.0, &w).is_err());
        assert!(rms_curve(&sig, -1.0, 0.0, 0.1, &w).is_err());
    }

    #[test]
    fn j2_definition() {
        let m = [0.0, 1.0, 2.0, 1.0];
        // Constant error 0.1 on an MTVV of 2: 5 %.
        let p: Vec<f64> = m.iter().map(|v| v + 0.1).collect();
        assert!((j2_pct(&p, &m).unwrap() - 5.0).abs() < 1e-12);
        assert_eq!(j2_pct(&m, &m), Some(0.0));
        assert_eq!(j2_pct(&p[..3], &m), None);
        assert_eq!(j2_pct(&[0.0], &[0.0]), None);
    }

    #[test]
    fn mean_curve_of_ragged_curves() {
        let a = [1.0, 2.0, 3.0];
        let b = [3.0, 4.0];
        assert_eq!(mean_curve(&[&a, &b]), vec![2.0, 3.0, 3.0]);
    }
}
