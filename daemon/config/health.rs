//! `[health]`: channel health checks on the raw samples (dead, stuck,
//! clipped channels; see `pipeline::health`).

use super::check::{count, positive_up_to, Check};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HealthConfig {
    pub enabled: bool,
    /// A channel whose samples are all identical for longer than this is stuck.
    pub stuck_s: f64,
    /// A channel whose RMS about its mean stays below `dead_floor_mps2` for
    /// longer than this is dead (an ambient footbridge never is that still).
    pub dead_s: f64,
    pub dead_floor_mps2: f64,
    /// This many consecutive samples at the largest |a| the channel has
    /// shown mean the sensor or its converter clips there.
    pub clip_run: usize,
}

impl Default for HealthConfig {
    fn default() -> Self {
        HealthConfig {
            enabled: true,
            stuck_s: 2.0,
            dead_s: 10.0,
            dead_floor_mps2: 1e-6,
            clip_run: 4,
        }
    }
}

impl HealthConfig {
    pub(super) fn check(&self) -> Check {
        positive_up_to("health.stuck_s", self.stuck_s, 3600.0, " s")?;
        positive_up_to("health.dead_s", self.dead_s, 86_400.0, " s")?;
        positive_up_to(
            "health.dead_floor_mps2",
            self.dead_floor_mps2,
            1.0,
            " m/s^2",
        )?;
        count("health.clip_run", self.clip_run as u64, 2, 1_000_000)
    }
}
