//! Comfort figures of one finished signal (a prediction, a capture): the same
//! band-pass and running RMS the live chain applies, in one call.

use super::butterworth::{butter, BandKind};
use super::running_rms::RunningRms;
use super::sos_filter::SosFilter;
use super::DspError;
use serde::Serialize;

/// Band-pass and running-RMS settings (the pipeline's `processing` section).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComfortProcessing {
    pub band_low_hz: f64,
    pub band_high_hz: f64,
    pub band_order: usize,
    pub rms_window_s: f64,
    /// Spacing of the running-RMS curve samples (s).
    pub curve_step_s: f64,
}

impl Default for ComfortProcessing {
    fn default() -> Self {
        ComfortProcessing {
            band_low_hz: 1.0,
            band_high_hz: 10.0,
            band_order: 4,
            rms_window_s: 1.0,
            curve_step_s: 0.1,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SignalFigures {
    /// Max |band-passed a|.
    pub peak_mps2: f64,
    /// Max of the running RMS (ISO 2631-1 MTVV).
    pub mtvv_mps2: f64,
    /// Running RMS at t = (k + 1) * curve_step_s - 1/fs, k = 0.. (the sample
    /// closing each step).
    pub rms_curve: Vec<f64>,
    pub curve_step_s: f64,
}

pub fn comfort_figures(
    x: &[f64],
    fs: f64,
    p: &ComfortProcessing,
) -> Result<SignalFigures, DspError> {
    let sos = butter(
        p.band_order,
        BandKind::BandPass(p.band_low_hz, p.band_high_hz),
        fs,
    )?;
    let mut f = SosFilter::new(&sos);
    let mut rms = RunningRms::new(p.rms_window_s, fs)?;
    let every = (p.curve_step_s * fs).round().max(1.0) as usize;
    let (mut peak, mut mtvv) = (0.0f64, 0.0f64);
    let mut curve = Vec::with_capacity(x.len() / every + 1);
    for (k, v) in x.iter().enumerate() {
        let y = f.process_sample(*v);
        peak = peak.max(y.abs());
        let r = rms.push(y);
        mtvv = mtvv.max(r);
        if (k + 1) % every == 0 {
            curve.push(r);
        }
    }
    Ok(SignalFigures {
        peak_mps2: peak,
        mtvv_mps2: mtvv,
        rms_curve: curve,
        curve_step_s: every as f64 / fs,
    })
}

/// Figures of a frequency-weighted signal (ISO 2631-1: the weighting
/// replaces the band-pass, its band limits are part of it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WeightedFigures {
    pub weighting: super::Weighting,
    /// RMS of the weighted acceleration over the whole signal.
    pub rms_mps2: f64,
    /// Max of its running RMS (MTVV).
    pub mtvv_mps2: f64,
    /// Vibration dose value, m/s^1.75.
    pub vdv: f64,
}

/// [`WeightedFigures`] of raw acceleration `x` at `fs` (at least
/// [`super::weighting::MIN_RATE_HZ`]).
pub fn weighted_figures(
    x: &[f64],
    fs: f64,
    w: super::Weighting,
    rms_window_s: f64,
) -> Result<WeightedFigures, DspError> {
    let mut f = SosFilter::new(&w.sos(fs)?);
    let mut rms = RunningRms::new(rms_window_s, fs)?;
    let (mut sum2, mut mtvv) = (0.0f64, 0.0f64);
    let mut dose = super::Vdv::default();
    for v in x {
        let y = f.process_sample(*v);
        sum2 += y * y;
        mtvv = mtvv.max(rms.push(y));
        dose.push(&[y], fs);
    }
    Ok(WeightedFigures {
        weighting: w,
        rms_mps2: (sum2 / x.len().max(1) as f64).sqrt(),
        mtvv_mps2: mtvv,
        vdv: dose.value(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A 6 Hz sine (whole periods in the 1 s window: a steady running RMS),
    /// faded in over 4 s (no switch-on transient), weighted by Wk: MTVV is
    /// the weighting's gain there (1.05, its table checked in
    /// `dsp::weighting`) over sqrt 2, the RMS and VDV those of the faded
    /// sine times the gain (closed forms of the envelope min(t/4, 1): its
    /// mean square and mean fourth power).
    #[test]
    fn weighted_figures_of_a_sine() {
        let (fs, f, t, fade) = (5120.0, 6.0, 30.0, 4.0);
        let x: Vec<f64> = (0..(t * fs) as usize)
            .map(|k| {
                let s = k as f64 / fs;
                (2.0 * PI * f * s).sin() * (s / fade).min(1.0)
            })
            .collect();
        let w = weighted_figures(&x, fs, crate::dsp::Weighting::Wk, 1.0).unwrap();
        let g = crate::dsp::Weighting::Wk.analog_gain(f);
        assert!((1.04..1.06).contains(&g), "{g}");
        let rms = g / 2f64.sqrt() * ((t - fade + fade / 3.0) / t).sqrt();
        let vdv = g * (3.0 / 8.0 * (t - fade + fade / 5.0)).powf(0.25);
        assert!(
            (w.mtvv_mps2 / (g / 2f64.sqrt()) - 1.0).abs() < 0.01,
            "{w:?}"
        );
        assert!((w.rms_mps2 / rms - 1.0).abs() < 0.01, "{w:?} vs {rms}");
        assert!((w.vdv / vdv - 1.0).abs() < 0.01, "{w:?} vs {vdv}");
        assert!(weighted_figures(&x, 500.0, crate::dsp::Weighting::Wk, 1.0).is_err());
    }

    #[test]
    fn sine_figures_match_closed_form() {
        let fs = 500.0;
        // 20 s at 5 Hz, faded in over 2 s so the band-pass has no switch-on transient.
        let x: Vec<f64> = (0..(20.0 * fs) as usize)
            .map(|k| {
                let t = k as f64 / fs;
                (2.0 * PI * 5.0 * t).sin() * (t / 2.0).min(1.0)
            })
            .collect();
        let p = ComfortProcessing::default();
        let g = butter(4, BandKind::BandPass(1.0, 10.0), fs)
            .unwrap()
            .frequency_response(5.0, fs)
            .0;
        let fig = comfort_figures(&x, fs, &p).unwrap();
        assert!(
            (fig.mtvv_mps2 / (g / 2f64.sqrt()) - 1.0).abs() < 1e-3,
            "{}",
            fig.mtvv_mps2
        );
        // The fade-in leaves a slight transient in the peak.
        assert!(
            (fig.peak_mps2 / g - 1.0).abs() < 1e-2,
            "{}",
            fig.peak_mps2 / g
        );
        assert_eq!(fig.rms_curve.len(), 200);
        assert!((fig.curve_step_s - 0.1).abs() < 1e-12);
        assert!((fig.rms_curve[150] / (g / 2f64.sqrt()) - 1.0).abs() < 1e-3);
    }
}
