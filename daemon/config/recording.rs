//! `[recording]`: the daemon's rotating MCAP recorder and its retention.

use super::check::{count, positive_up_to, within, Check};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RecordingConfig {
    pub enabled: bool,
    /// Directory for recordings, relative to the configuration file.
    pub dir: PathBuf,
    pub rotate_mb: u64,
    pub rotate_minutes: u64,
    /// Chunks are closed at least this often: a killed daemon loses at most
    /// this much of the recording.
    #[serde(default = "default_flush_s")]
    pub flush_s: f64,
    /// Rate of the recorded `/spanwatch/rms` topic (the pipeline's running
    /// RMS, thinned).
    #[serde(default = "default_rms_hz")]
    pub rms_hz: f64,
    /// Retention: the oldest recorder files in `dir` are deleted while they
    /// total more than this (GB, 1e9 bytes); 0 = no size limit. Raw data
    /// are ~32 GB a day, so the default keeps about three days.
    #[serde(default = "default_keep_gb")]
    pub keep_gb: f64,
    /// Retention: recorder files older than this many days are deleted;
    /// 0 = no age limit.
    #[serde(default)]
    pub keep_days: f64,
}

fn default_keep_gb() -> f64 {
    100.0
}
fn default_flush_s() -> f64 {
    1.0
}
fn default_rms_hz() -> f64 {
    1.0
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            enabled: false,
            dir: PathBuf::from("recordings"),
            rotate_mb: 512,
            rotate_minutes: 60,
            flush_s: default_flush_s(),
            keep_gb: default_keep_gb(),
            keep_days: 0.0,
            rms_hz: default_rms_hz(),
        }
    }
}

impl RecordingConfig {
    pub(super) fn check(&self) -> Check {
        count("recording.rotate_mb", self.rotate_mb, 1, 1 << 20)?;
        count(
            "recording.rotate_minutes",
            self.rotate_minutes,
            1,
            7 * 24 * 60,
        )?;
        positive_up_to("recording.flush_s", self.flush_s, 60.0, " s")?;
        within(
            "recording.keep_gb",
            self.keep_gb,
            0.0,
            1e6,
            " GB (0 = no limit)",
        )?;
        within(
            "recording.keep_days",
            self.keep_days,
            0.0,
            36_500.0,
            " days (0 = no limit)",
        )?;
        positive_up_to("recording.rms_hz", self.rms_hz, 100.0, " Hz")
    }
}
