//! `[baseline]`: temperature-compensated modal tracking (`oma::baseline`).

use super::check::{bad, count, positive_up_to, within, Check};
use crate::oma::baseline::BaselineConfig as Numerics;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSection {
    /// Off: `modal_shift` stays the absolute rule of `[live] modal_shift_rel`.
    pub enabled: bool,
    /// Training period, data time (7 days: every daily cycle and a week's weather).
    pub training_s: f64,
    /// The `/environment` sensor whose temperature is the air's; empty =
    /// the first sensor that reports.
    pub temperature_sensor: String,
    /// Candidate lags of the structure behind the air (h).
    pub lag_candidates_h: Vec<f64>,
    pub min_training_points: usize,
    pub freeze_c: f64,
    pub ewma_lambda: f64,
    /// Limit = this x the training scatter of the smoothed residual.
    pub limit_sigma: f64,
    pub min_limit_rel: f64,
    /// Consecutive analyses beyond the limit before an alert.
    pub persistence: usize,
    /// A JSON file (replaced atomically, relative to the configuration file)
    /// to keep the learned baseline in instead of the history database;
    /// unset = in the history database (not kept if `[history]` is off).
    pub state_file: Option<std::path::PathBuf>,
    /// Change it (a reload or a restart) to discard the learned baseline and
    /// train anew, e.g. after a repair that changed the structure.
    pub epoch: u64,
}

impl Default for BaselineSection {
    fn default() -> Self {
        let n = Numerics::default();
        BaselineSection {
            enabled: true,
            training_s: n.training_s,
            temperature_sensor: String::new(),
            lag_candidates_h: n.lag_candidates_s.iter().map(|s| s / 3600.0).collect(),
            min_training_points: n.min_training_points,
            freeze_c: n.freeze_c,
            ewma_lambda: n.ewma_lambda,
            limit_sigma: n.limit_sigma,
            min_limit_rel: n.min_limit_rel,
            persistence: n.persistence,
            state_file: None,
            epoch: 0,
        }
    }
}

impl BaselineSection {
    pub(super) fn check(&self) -> Check {
        positive_up_to(
            "baseline.training_s",
            self.training_s,
            366.0 * 86_400.0,
            " s",
        )?;
        if self.lag_candidates_h.is_empty() || self.lag_candidates_h.len() > 64 {
            return bad(
                "baseline.lag_candidates_h",
                "1 to 64 candidate lags (h) are needed",
            );
        }
        for (i, h) in self.lag_candidates_h.iter().enumerate() {
            within(
                &format!("baseline.lag_candidates_h[{i}]"),
                *h,
                0.0,
                240.0,
                " h",
            )?;
        }
        count(
            "baseline.min_training_points",
            self.min_training_points as u64,
            4,
            10_000_000,
        )?;
        within("baseline.freeze_c", self.freeze_c, -40.0, 20.0, " degC")?;
        within("baseline.ewma_lambda", self.ewma_lambda, 0.01, 1.0, "")?;
        within("baseline.limit_sigma", self.limit_sigma, 1.0, 20.0, "")?;
        within("baseline.min_limit_rel", self.min_limit_rel, 0.0, 0.2, "")?;
        count("baseline.persistence", self.persistence as u64, 1, 1000)
    }

    /// The settings as `oma::baseline` takes them.
    pub fn numerics(&self) -> Numerics {
        Numerics {
            training_s: self.training_s,
            min_training_points: self.min_training_points,
            lag_candidates_s: self.lag_candidates_h.iter().map(|h| h * 3600.0).collect(),
            freeze_c: self.freeze_c,
            ewma_lambda: self.ewma_lambda,
            limit_sigma: self.limit_sigma,
            min_limit_rel: self.min_limit_rel,
            persistence: self.persistence,
            ..Numerics::default()
        }
    }
}
