//! `[comfort]`: the class limits a running RMS is judged against.

use super::check::{bad, one_of, positive_up_to, within, Check};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ComfortConfig {
    /// Upper bounds of CL1, CL2, CL3 (m/s^2); above the last is CL4.
    /// Default: HIVOSS / Setra vertical 0.5, 1.0, 2.5.
    pub class_limits_mps2: Vec<f64>,
    /// EN 1990 A2 vertical limit (m/s^2), reported as pass/fail.
    pub en1990_limit_mps2: f64,
    /// Leaving a class needs the signal below `limit * (1 - hysteresis)`.
    pub hysteresis: f64,
    /// ...for at least this long.
    pub hold_s: f64,
    /// Which figure classifies a crossing: `mtvv` or `peak`.
    pub crossing_metric: String,
}

impl Default for ComfortConfig {
    fn default() -> Self {
        ComfortConfig {
            class_limits_mps2: vec![0.5, 1.0, 2.5],
            en1990_limit_mps2: 0.7,
            hysteresis: 0.1,
            hold_s: 2.0,
            crossing_metric: "mtvv".into(),
        }
    }
}

impl ComfortConfig {
    pub(super) fn check(&self) -> Check {
        let l = &self.class_limits_mps2;
        if l.is_empty()
            || l.len() > 8
            || l.iter()
                .any(|v| !(v.is_finite() && *v > 0.0 && *v <= 100.0))
            || l.windows(2).any(|w| w[0] >= w[1])
        {
            return bad(
                "comfort.class_limits_mps2",
                format!("must be 1 to 8 limits in (0, 100] m/s^2, strictly increasing, got {l:?}"),
            );
        }
        positive_up_to(
            "comfort.en1990_limit_mps2",
            self.en1990_limit_mps2,
            100.0,
            " m/s^2",
        )?;
        if !(0.0..0.5).contains(&self.hysteresis) {
            return bad(
                "comfort.hysteresis",
                format!("is a fraction in [0, 0.5), got {}", self.hysteresis),
            );
        }
        within("comfort.hold_s", self.hold_s, 0.0, 3600.0, " s")?;
        one_of(
            "comfort.crossing_metric",
            &self.crossing_metric,
            &["mtvv", "peak"],
        )
    }
}
