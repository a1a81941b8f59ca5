//! `[environment]`: the `/environment` readings (temperature, humidity,
//! wind; see `pipeline::environment`).

use super::check::{positive_up_to, Check};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EnvironmentConfig {
    /// A sensor silent for longer than this (data time) is stale: a fault,
    /// and its reading no longer holds. Readings come every 10-60 s.
    pub stale_s: f64,
}

impl Default for EnvironmentConfig {
    fn default() -> Self {
        EnvironmentConfig { stale_s: 600.0 }
    }
}

impl EnvironmentConfig {
    pub(super) fn check(&self) -> Check {
        positive_up_to("environment.stale_s", self.stale_s, 7.0 * 86_400.0, " s")
    }
}
