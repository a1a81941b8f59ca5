//! `[source]`: where the daemon reads from.

use super::check::{bad, one_of, positive_up_to, Check};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// `mcap` (replay a recording), `socketcan` (live), `candump` (log replay).
    pub kind: String,
    /// Recording or candump log, relative to the configuration file.
    #[serde(default)]
    pub path: Option<PathBuf>,
    /// Replay pacing: 1 = real time, N = N times faster, 0 = as fast as possible.
    #[serde(default = "default_speed")]
    pub speed: f64,
    /// CAN interface for `socketcan`.
    #[serde(default)]
    pub interface: Option<String>,
    /// CAN layout file (TOML, `ingest::can::CanLayout`) for `socketcan` and
    /// `candump`, relative to the configuration file; default: the reference
    /// bridge's six nodes at `can_scale`.
    #[serde(default)]
    pub can_layout: Option<PathBuf>,
    /// m/s^2 per LSB of the default (reference) CAN layout.
    #[serde(default = "default_can_scale")]
    pub can_scale: f64,
    /// What the daemon does when a replay ends: `idle` (keep serving HTTP
    /// until stopped) or `exit` (finish the recording and exit 0).
    #[serde(default = "default_at_end")]
    pub at_end: String,
}

fn default_can_scale() -> f64 {
    1e-6
}
fn default_at_end() -> String {
    "idle".into()
}
fn default_speed() -> f64 {
    1.0
}

impl Default for SourceConfig {
    fn default() -> Self {
        SourceConfig {
            kind: "mcap".into(),
            path: None,
            speed: 1.0,
            interface: None,
            can_layout: None,
            can_scale: default_can_scale(),
            at_end: default_at_end(),
        }
    }
}

/// Replay speeds outside this range (other than 0) are typos: 1e-3 plays an
/// hour in 41 days, 1e6 is faster than any pipeline.
pub const SPEED_RANGE: (f64, f64) = (1e-3, 1e6);

impl SourceConfig {
    pub(super) fn check(&self) -> Check {
        one_of("source.kind", &self.kind, &["mcap", "socketcan", "candump"])?;
        match self.kind.as_str() {
            "mcap" | "candump" if self.path.is_none() => {
                return bad(
                    "source.path",
                    format!("source kind {:?} needs a path", self.kind),
                );
            }
            "socketcan" => match self.interface.as_deref() {
                None => {
                    return bad(
                        "source.interface",
                        "source kind \"socketcan\" needs an interface (e.g. \"can0\")",
                    )
                }
                // IFNAMSIZ is 16 with the terminating NUL.
                Some(i) if i.is_empty() || i.len() > 15 || i.contains(['/', ' ', '\0']) => {
                    return bad(
                        "source.interface",
                        format!("{i:?} is not a network interface name (1-15 characters)"),
                    )
                }
                Some(_) => {}
            },
            _ => {}
        }
        one_of("source.at_end", &self.at_end, &["idle", "exit"])?;
        positive_up_to("source.can_scale", self.can_scale, 1.0, " m/s^2 per LSB")?;
        let (lo, hi) = SPEED_RANGE;
        if !(self.speed == 0.0 || (self.speed >= lo && self.speed <= hi)) {
            return bad(
                "source.speed",
                format!(
                    "must be 0 (as fast as possible) or in [{lo}, {hi}] x real time, got {}",
                    self.speed
                ),
            );
        }
        Ok(())
    }
}
