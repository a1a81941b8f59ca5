//! `[history]`: the daemon's history database (`crate::history`).

use super::check::{bad, count, within, Check};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HistoryConfig {
    /// Off: nothing is kept beyond the recordings, and the baseline only in
    /// `[baseline] state_file` if that is set.
    pub enabled: bool,
    /// The SQLite file. Relative: to `$STATE_DIRECTORY` when systemd sets it
    /// (`StateDirectory=spanwatch`), else to the configuration file's directory.
    pub db: PathBuf,
    /// Rows older than this many days (data time) are deleted; 0 = kept forever.
    pub keep_days: f64,
    /// Entries waiting for the writer; beyond this they are dropped and
    /// counted (the pipeline never waits for the database).
    pub queue: usize,
}

impl Default for HistoryConfig {
    fn default() -> Self {
        HistoryConfig {
            enabled: true,
            db: PathBuf::from("history.sqlite"),
            keep_days: 0.0,
            queue: 4096,
        }
    }
}

impl HistoryConfig {
    pub(super) fn check(&self) -> Check {
        if self.enabled && self.db.as_os_str().is_empty() {
            return bad("history.db", "must name a file when the history is enabled");
        }
        within(
            "history.keep_days",
            self.keep_days,
            0.0,
            36_500.0,
            " days (0 = no limit)",
        )?;
        count("history.queue", self.queue as u64, 16, 1 << 20)
    }
}
