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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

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
