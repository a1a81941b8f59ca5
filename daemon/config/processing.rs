//! `[processing]`: the band-pass, running RMS and decimation every figure
//! and every OMA window go through.

use super::check::{bad, count, one_of, positive_up_to, within, Check};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessingConfig {
    /// Band-pass for comfort figures (sec. 3.3: 1-10 Hz).
    pub bandpass_low_hz: f64,
    pub bandpass_high_hz: f64,
    /// Butterworth order per band edge (scipy's meaning: 2N poles in all).
    pub bandpass_order: usize,
    /// Target rate of the decimated signals OMA and the captures take (sec.
    /// 3.2: 5120 -> 80 Hz); the factor follows from each stream's rate
    /// (`dsp::derived_factor`). Unset with `decimation` unset: 80 Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oma_rate_hz: Option<f64>,
    /// A fixed decimation factor instead of `oma_rate_hz` (one or the other).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decimation: Option<usize>,
    /// Running-RMS integration time (ISO 2631-1: 1 s).
    pub rms_window_s: f64,
    /// How often the running RMS is published as an event.
    pub rms_publish_hz: f64,
    /// The frequency-weighted running RMS, MTVV and VDV beside the
    /// band-passed figures: `iso2631` (ISO 2631-1 Wk on vertical channels,
    /// Wd on horizontal ones), `bs6841` (BS 6841 Wb vertical, Wd
    /// horizontal) or `off`. Streams below 1 kHz are not weighted.
    #[serde(default = "default_weighting")]
    pub weighting: String,
}

fn default_weighting() -> String {
    "iso2631".into()
}

/// The weighting schemes `[processing] weighting` names.
pub const WEIGHTINGS: &[&str] = &["iso2631", "bs6841", "off"];

impl ProcessingConfig {
    /// The weighting of a channel on `axis` (`z` vertical; `x`, `y`
    /// horizontal; anything else is taken as vertical), or None when off.
    pub fn weighting_for(&self, axis: &str) -> Option<crate::dsp::Weighting> {
        use crate::dsp::Weighting;
        let horizontal = matches!(axis, "x" | "y");
        match (self.weighting.as_str(), horizontal) {
            ("off", _) => None,
            (_, true) => Some(Weighting::Wd),
            ("bs6841", false) => Some(Weighting::Wb),
            _ => Some(Weighting::Wk),
        }
    }
}

impl Default for ProcessingConfig {
    fn default() -> Self {
        ProcessingConfig {
            bandpass_low_hz: 1.0,
            bandpass_high_hz: 10.0,
            bandpass_order: 4,
            oma_rate_hz: None,
            decimation: None,
            rms_window_s: 1.0,
            rms_publish_hz: 10.0,
            weighting: default_weighting(),
        }
    }
}

/// The OMA rate when neither `oma_rate_hz` nor `decimation` is set.
pub const DEFAULT_OMA_RATE_HZ: f64 = 80.0;

/// Highest band-pass corner as a fraction of the sample rate: above it the
/// bilinear design warps the corner and a sensor's anti-alias filter has
/// already cut the band.
pub const MAX_CORNER_OVER_FS: f64 = 0.45;
/// Lowest corner as a fraction of the sample rate: below it the second-order
/// sections' poles sit so close to z = 1 that f64 loses the passband (a
/// 1e-9 Hz corner at 5120 Hz gives a filter that passes nothing).
pub const MIN_CORNER_OVER_FS: f64 = 1e-5;

/// Highest band-pass order: above 8, the widest accepted band amplifies its
/// start-up transient by orders of magnitude in f64 (see the dsp test).
pub const MAX_BANDPASS_ORDER: usize = 8;

impl ProcessingConfig {
    pub(super) fn check(&self) -> Check {
        within(
            "processing.bandpass_low_hz",
            self.bandpass_low_hz,
            0.01,
            10_000.0,
            " Hz",
        )?;
        within(
            "processing.bandpass_high_hz",
            self.bandpass_high_hz,
            0.01,
            100_000.0,
            " Hz",
        )?;
        if self.bandpass_low_hz >= self.bandpass_high_hz {
            return bad(
                "processing.bandpass_low_hz",
                format!(
                    "must be below bandpass_high_hz ({} Hz), got {}",
                    self.bandpass_high_hz, self.bandpass_low_hz
                ),
            );
        }
        count(
            "processing.bandpass_order",
            self.bandpass_order as u64,
            1,
            MAX_BANDPASS_ORDER as u64,
        )?;
        if let Some(m) = self.decimation {
            count("processing.decimation", m as u64, 1, 1024)?;
        }
        if let Some(r) = self.oma_rate_hz {
            within("processing.oma_rate_hz", r, 1.0, 100_000.0, " Hz")?;
            if self.decimation.is_some() {
                return bad(
                    "processing.oma_rate_hz",
                    "set oma_rate_hz (a target rate) or decimation (a fixed factor), not both",
                );
            }
        }
        one_of("processing.weighting", &self.weighting, WEIGHTINGS)?;
        positive_up_to("processing.rms_window_s", self.rms_window_s, 60.0, " s")?;
        positive_up_to(
            "processing.rms_publish_hz",
            self.rms_publish_hz,
            1000.0,
            " Hz",
        )
    }

    /// The decimation factor for a stream at `fs`: the configured one, or the
    /// one `oma_rate_hz` derives (module doc of `dsp::decimate`).
    pub fn decimation_for(&self, fs: f64) -> usize {
        match self.decimation {
            Some(m) => m,
            None => crate::dsp::derived_factor(
                fs,
                self.oma_rate_hz.unwrap_or(DEFAULT_OMA_RATE_HZ),
                crate::dsp::DecimatorDesign::default().max_stage_factor,
            ),
        }
    }

    /// The checks that need the stream's sample rate (known once a source is
    /// opened or a recording read): the band must lie inside what `fs`
    /// can carry, and the decimated rate must still hold the band.
    pub fn check_rate(&self, fs: f64) -> Check {
        if !(fs.is_finite() && fs > 0.0) {
            return bad("processing", format!("sample rate {fs} Hz is not usable"));
        }
        if self.bandpass_high_hz > MAX_CORNER_OVER_FS * fs {
            return bad(
                "processing.bandpass_high_hz",
                format!(
                    "{} Hz is above {:.0} % of the stream's {fs} Hz sample rate (at most {:.4} Hz)",
                    self.bandpass_high_hz,
                    MAX_CORNER_OVER_FS * 100.0,
                    MAX_CORNER_OVER_FS * fs
                ),
            );
        }
        if self.bandpass_low_hz < MIN_CORNER_OVER_FS * fs {
            return bad(
                "processing.bandpass_low_hz",
                format!(
                    "{} Hz is too low to design at the stream's {fs} Hz sample rate (at least {:.4} Hz)",
                    self.bandpass_low_hz,
                    MIN_CORNER_OVER_FS * fs
                ),
            );
        }
        if self.rms_window_s * fs < 2.0 {
            return bad(
                "processing.rms_window_s",
                format!(
                    "{} s holds fewer than 2 samples at {fs} Hz",
                    self.rms_window_s
                ),
            );
        }
        Ok(())
    }
}
