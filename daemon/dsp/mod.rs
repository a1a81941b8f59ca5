//! The pure, stateful signal chain: Butterworth design, SOS filtering,
//! anti-alias decimation, running RMS / peak / MTVV, Welch PSD.
//!
//! Nothing here does I/O or knows about tokio. Every stateful piece is fed
//! block by block and its results do not depend on how the stream is cut into
//! blocks (each module tests this with blocks of 1, 7, 256 samples and the
//! whole signal at once).
//!
//! Multichannel data is interleaved sample-major (`data[k * n_channels + c]`),
//! exactly as [`crate::block::AccelBlock`] stores it.

pub mod butterworth;
pub mod chain;
pub mod decimate;
pub mod figures;
pub mod psd;
pub mod running_rms;
pub mod sos_filter;
pub mod weighting;

pub use butterworth::{butter, BandKind, Sos};
pub use chain::{ChainConfig, ChainOutput, SignalChain};
pub use decimate::{derived_factor, Decimator, DecimatorDesign};
pub use figures::{
    comfort_figures, weighted_figures, ComfortProcessing, SignalFigures, WeightedFigures,
};
pub use psd::{welch, Welch, WelchConfig, WelchPsd};
pub use running_rms::{Mtvv, Peak, RunningRms, RunningRmsBank};
pub use sos_filter::{FilterBank, SosFilter};
pub use weighting::{vdv, Vdv, Weighting};

/// Everything that can be wrong with a DSP request. All of it is bad
/// configuration or mis-shaped input; nothing here fails at run time otherwise.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DspError {
    #[error("sample rate must be finite and > 0, got {0}")]
    SampleRate(f64),
    #[error("filter order must be in 1..={max}, got {order}")]
    Order { order: usize, max: usize },
    #[error("cut-off {f_hz} Hz must lie strictly between 0 and Nyquist ({nyquist_hz} Hz)")]
    Cutoff { f_hz: f64, nyquist_hz: f64 },
    #[error("band edges must satisfy 0 < low < high < Nyquist, got {low_hz}..{high_hz} Hz")]
    BandEdges { low_hz: f64, high_hz: f64 },
    #[error("channel count must be >= 1")]
    NoChannels,
    #[error("data length {len} is not a multiple of the channel count {n_channels}")]
    Shape { len: usize, n_channels: usize },
    #[error("output buffer has length {got}, expected {expected}")]
    OutputLength { got: usize, expected: usize },
    #[error("decimation factor must be >= 1, got {0}")]
    Factor(usize),
    #[error("invalid parameter: {0}")]
    Parameter(String),
}

pub(crate) fn check_fs(fs: f64) -> Result<(), DspError> {
    if fs.is_finite() && fs > 0.0 {
        Ok(())
    } else {
        Err(DspError::SampleRate(fs))
    }
}

pub(crate) fn check_shape(len: usize, n_channels: usize) -> Result<usize, DspError> {
    if n_channels == 0 {
        return Err(DspError::NoChannels);
    }
    if !len.is_multiple_of(n_channels) {
        return Err(DspError::Shape { len, n_channels });
    }
    Ok(len / n_channels)
}

/// Helpers shared by the tests of several files.
#[cfg(test)]
pub(crate) mod testutil {
    /// Splits `0..n` into consecutive chunks of `block` (last one shorter).
    pub fn chunks(n: usize, block: usize) -> Vec<std::ops::Range<usize>> {
        let mut out = Vec::new();
        let mut i = 0;
        while i < n {
            let j = (i + block).min(n);
            out.push(i..j);
            i = j;
        }
        out
    }

    /// Least-squares amplitude and phase (rad, of a sine reference) of the
    /// component at `f_hz` in `x` sampled at `fs`, times t_k = (k0 + k)/fs.
    pub fn fit_sine(x: &[f64], f_hz: f64, fs: f64, k0: usize) -> (f64, f64) {
        // Normal equations of x ~ a sin + b cos; exact for a pure sinusoid.
        let (mut ss, mut cc, mut sc, mut xs, mut xc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, &v) in x.iter().enumerate() {
            let w = 2.0 * std::f64::consts::PI * f_hz * (k0 + k) as f64 / fs;
            let (s, c) = w.sin_cos();
            ss += s * s;
            cc += c * c;
            sc += s * c;
            xs += v * s;
            xc += v * c;
        }
        let det = ss * cc - sc * sc;
        let a = (xs * cc - xc * sc) / det;
        let b = (xc * ss - xs * sc) / det;
        (a.hypot(b), b.atan2(a))
    }
}
