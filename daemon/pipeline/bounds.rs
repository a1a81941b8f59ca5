//! Bounds on what a block declares, checked before anything is sized from
//! it. A block's sample rate, channel count and length come from a file or
//! a bus, and each sizes a buffer: the running-RMS ring holds rate x window
//! x channels values, filter and decimator states are per channel, the
//! chain's outputs per value. One corrupt field must cost a fault and the
//! block, never the process (a declared 1e9 Hz once asked for 144 GB).
//!
//! Two kinds of failure, reported differently:
//! - a block that is malformed in itself (no channels, too many, too long,
//!   ragged, a rate that is not a positive number) is dropped as
//!   `Fault::BadBlock`, one fault per block ([`check_block`]);
//! - a well-formed block whose layout this configuration cannot process (a
//!   rate out of range, a band-pass that does not fit the rate, buffers
//!   beyond [`MAX_STREAM_VALUES`]) is skipped with its whole stream,
//!   `Fault::UnusableStream` once per run of such blocks ([`check_stream`]).

use crate::config::ProcessingConfig;
use crate::dsp::DspError;

/// Lowest accepted sample rate. No accelerometer stream is sampled slower,
/// and a 1 s RMS window needs 2 samples anyway; it also keeps the sample
/// times of the longest block (k x 1e9 / rate ns) within days of its start.
pub const MIN_RATE_HZ: f64 = 1.0;
/// Highest accepted sample rate: about 20 x the reference bridge's 5120 Hz
/// and above the rates of structural-monitoring acquisition (IEPE cards stop
/// at 51.2 kHz), while the 1-10 Hz comfort band needs only 22 Hz.
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// Channels per block: the reference bridge has 18, a large monitoring
/// system a few hundred.
pub const MAX_CHANNELS: usize = 1024;
/// Values (rows x channels) per block: 4 Mi, 16 MiB of f32, against 4608
/// (256 rows x 18) for a reference block. The chain's per-block buffers
/// are at most this many f64.
pub const MAX_BLOCK_VALUES: usize = 1 << 22;
/// Values held by one stream's largest derived buffers, the running-RMS ring
/// (rate x `rms_window_s` x channels) and the trial-capture history
/// (decimated rate x capture lead x channels): 16 Mi f64, 128 MiB each. The
/// reference bridge needs 92 160 for the ring.
pub const MAX_STREAM_VALUES: f64 = (1u64 << 24) as f64;

/// Why a block is dropped on its own.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BlockError {
    #[error("no channels")]
    NoChannels,
    #[error("{0} channels, more than the {MAX_CHANNELS} accepted")]
    TooManyChannels(usize),
    #[error("{0} values, more than the {MAX_BLOCK_VALUES} accepted in one block")]
    TooManyValues(usize),
    #[error("{len} samples is not a multiple of {channels} channels")]
    Ragged { len: usize, channels: usize },
    #[error("sample rate {0} Hz")]
    SampleRate(f64),
}

/// Why a stream (a sample rate and channel list) is not processed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StreamError {
    #[error("sample rate {0} Hz is outside the {MIN_RATE_HZ}..={MAX_RATE_HZ} Hz accepted")]
    RateOutOfRange(f64),
    /// The configuration does not fit the rate (`Config::check_rate`).
    #[error("{reason}")]
    Config { key: String, reason: String },
    #[error(
        "the {what} would hold {values:.0} values, more than the {MAX_STREAM_VALUES} accepted"
    )]
    Buffer {
        what: &'static str,
        key: Option<&'static str>,
        values: f64,
    },
    #[error("signal chain: {0}")]
    Dsp(#[from] DspError),
}

impl StreamError {
    /// The configuration key to change, where one would help.
    pub fn key(&self) -> Option<&str> {
        match self {
            StreamError::Config { key, .. } => Some(key),
            StreamError::Buffer { key, .. } => *key,
            StreamError::RateOutOfRange(_) | StreamError::Dsp(_) => None,
        }
    }
}

/// Whether a block is well formed and within the per-block bounds.
pub fn check_block(b: &crate::block::AccelBlock) -> Result<(), BlockError> {
    let n = b.n_channels();
    if n == 0 {
        return Err(BlockError::NoChannels);
    }
    if n > MAX_CHANNELS {
        return Err(BlockError::TooManyChannels(n));
    }
    if b.data.len() > MAX_BLOCK_VALUES {
        return Err(BlockError::TooManyValues(b.data.len()));
    }
    if !b.data.len().is_multiple_of(n) {
        return Err(BlockError::Ragged {
            len: b.data.len(),
            channels: n,
        });
    }
    if !(b.sample_rate_hz.is_finite() && b.sample_rate_hz > 0.0) {
        return Err(BlockError::SampleRate(b.sample_rate_hz));
    }
    Ok(())
}

/// Whether a stream of `channels` at `fs` can be processed with `p`, its
/// trial captures reaching `capture_before_s` back. Run before any of its
/// buffers is built.
pub fn check_stream(
    p: &ProcessingConfig,
    fs: f64,
    channels: usize,
    capture_before_s: f64,
) -> Result<(), StreamError> {
    if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&fs) {
        return Err(StreamError::RateOutOfRange(fs));
    }
    p.check_rate(fs).map_err(|b| StreamError::Config {
        key: b.key,
        reason: b.reason,
    })?;
    let n = channels as f64;
    let ring = (p.rms_window_s * fs).round() * n;
    if ring > MAX_STREAM_VALUES {
        return Err(StreamError::Buffer {
            what: "running-RMS window (rate x processing.rms_window_s x channels)",
            key: Some("processing.rms_window_s"),
            values: ring,
        });
    }
    let history = capture_before_s.max(0.0) * fs / p.decimation_for(fs).max(1) as f64 * n;
    if history > MAX_STREAM_VALUES {
        return Err(StreamError::Buffer {
            what: "trial-capture history",
            key: None,
            values: history,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::block::AccelBlock;

    fn block(rate: f64, channels: usize, rows: usize) -> AccelBlock {
        AccelBlock {
            first_sample_ns: 0,
            seq: 0,
            sample_rate_hz: rate,
            channels: (0..channels)
                .map(|c| format!("C{c}"))
                .collect::<Vec<_>>()
                .into(),
            data: vec![0.0; rows * channels],
        }
    }

    #[test]
    fn blocks_outside_the_bounds_are_refused_with_the_reason() {
        assert_eq!(check_block(&block(5120.0, 18, 256)), Ok(()));
        assert_eq!(
            check_block(&block(5120.0, 0, 0)),
            Err(BlockError::NoChannels)
        );
        assert_eq!(
            check_block(&block(5120.0, MAX_CHANNELS + 1, 1)),
            Err(BlockError::TooManyChannels(MAX_CHANNELS + 1))
        );
        assert_eq!(check_block(&block(5120.0, MAX_CHANNELS, 1)), Ok(()));
        let rows = MAX_BLOCK_VALUES / 16;
        assert_eq!(check_block(&block(5120.0, 16, rows)), Ok(()));
        assert_eq!(
            check_block(&block(5120.0, 16, rows + 1)),
            Err(BlockError::TooManyValues(16 * (rows + 1)))
        );
        let mut ragged = block(5120.0, 3, 4);
        ragged.data.pop();
        assert_eq!(
            check_block(&ragged),
            Err(BlockError::Ragged {
                len: 11,
                channels: 3
            })
        );
        for r in [0.0, -5.0, f64::INFINITY] {
            assert_eq!(check_block(&block(r, 2, 2)), Err(BlockError::SampleRate(r)));
        }
        assert!(check_block(&block(f64::NAN, 2, 2)).is_err());
        // A huge declared rate is well formed: the stream check refuses it.
        assert_eq!(check_block(&block(1e9, 18, 256)), Ok(()));
    }

    #[test]
    fn streams_outside_the_bounds_are_refused_before_any_buffer_is_sized() {
        let p = ProcessingConfig::default();
        assert_eq!(check_stream(&p, 5120.0, 18, 1.0), Ok(()));
        assert_eq!(check_stream(&p, MAX_RATE_HZ, 18, 1.0), Ok(()));
        for fs in [1e9, 1e7, MAX_RATE_HZ * 1.01, 0.5] {
            assert_eq!(
                check_stream(&p, fs, 18, 1.0),
                Err(StreamError::RateOutOfRange(fs)),
                "{fs}"
            );
        }
        // 16 Hz cannot carry the 10 Hz corner: the key says what to change.
        let e = check_stream(&p, 16.0, 18, 1.0).unwrap_err();
        assert_eq!(e.key(), Some("processing.bandpass_high_hz"), "{e}");
        // 100 kHz x 1 s x 1024 channels: beyond the ring bound.
        let e = check_stream(&p, MAX_RATE_HZ, MAX_CHANNELS, 1.0).unwrap_err();
        assert!(
            matches!(e, StreamError::Buffer { values, .. } if values == 1.024e8),
            "{e}"
        );
        assert_eq!(e.key(), Some("processing.rms_window_s"));
        // The reference bridge's ring is far inside it.
        assert_eq!(check_stream(&p, 5120.0, MAX_CHANNELS, 1.0), Ok(()));
        let e = check_stream(&p, 5120.0, 18, 1e9).unwrap_err();
        assert!(matches!(e, StreamError::Buffer { key: None, .. }), "{e}");
    }
}
