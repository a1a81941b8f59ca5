//! `[live]`: the daemon's live crossing comparison, OMA and modal-shift
//! alerts.

use super::check::{bad, positive_up_to, within, Check};
use serde::{Deserialize, Serialize};

/// Live crossing comparison, OMA and modal-shift alerts.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LiveConfig {
    /// Run OMA on the sliding window (`[oma.window]`) on a worker thread.
    pub oma: bool,
    /// Response-based crossing detection (when the stream has no
    /// `/campaign/trial` messages): a crossing starts when the comfort
    /// channel's running RMS rises above `detect_on_mps2`...
    pub detect_on_mps2: f64,
    /// ...and ends once it has stayed below `detect_off_mps2` for `detect_hold_s`.
    pub detect_off_mps2: f64,
    pub detect_hold_s: f64,
    /// Shorter events are not crossings (a knock); longer ones are cut here.
    pub detect_min_s: f64,
    pub detect_max_s: f64,
    /// Mass used when no trial message gives one.
    pub default_mass_kg: f64,
    /// Typical step frequency: the dominant response frequency is divided by
    /// the harmonic number nearest to (dominant / nominal_step_hz).
    pub nominal_step_hz: f64,
    /// Walking speed of a detected crossing = step frequency x step length.
    pub step_length_m: f64,
    /// `prediction_exceeded` when the measured figure (comfort.crossing_metric)
    /// exceeds the predicted one by more than this fraction.
    pub exceed_margin: f64,
    /// `modal_shift` when a tracked mode's frequency moves more than this
    /// fraction from its first tracked value.
    pub modal_shift_rel: f64,
    /// A tracked OMA mode within this fraction of the configured bridge mode
    /// nearest to prediction mode 1 moves the prediction's frequency by the
    /// same ratio (see `service::compare`).
    pub tracked_mode_rel: f64,
    /// Also scale the prediction's damping by OMA's (off: OMA damping is
    /// scattered, and biased low in windows dominated by walking).
    pub tracked_damping: bool,
    /// Keep forced (walking) response out of the OMA window: from 5 s
    /// before the comfort channel's running RMS rises above
    /// `detect_on_mps2` until it has stayed below `detect_off_mps2` for
    /// `detect_hold_s`. SSI-data assumes broadband excitation; a walker's
    /// step harmonics are sinusoids it would report as lightly damped modes
    /// (the 4th at 7.6 Hz beside mode 1), giving false `modal_shift` alerts.
    pub oma_ambient_only: bool,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            oma: true,
            detect_on_mps2: 0.05,
            detect_off_mps2: 0.025,
            detect_hold_s: 2.0,
            detect_min_s: 3.0,
            detect_max_s: 60.0,
            default_mass_kg: 75.0,
            nominal_step_hz: 1.9,
            step_length_m: 0.70,
            exceed_margin: 0.25,
            modal_shift_rel: 0.05,
            tracked_mode_rel: 0.15,
            tracked_damping: false,
            oma_ambient_only: true,
        }
    }
}

impl LiveConfig {
    pub(super) fn check(&self) -> Check {
        positive_up_to("live.detect_on_mps2", self.detect_on_mps2, 100.0, " m/s^2")?;
        positive_up_to(
            "live.detect_off_mps2",
            self.detect_off_mps2,
            100.0,
            " m/s^2",
        )?;
        positive_up_to("live.detect_hold_s", self.detect_hold_s, 600.0, " s")?;
        positive_up_to("live.detect_min_s", self.detect_min_s, 3600.0, " s")?;
        positive_up_to("live.detect_max_s", self.detect_max_s, 3600.0, " s")?;
        positive_up_to("live.default_mass_kg", self.default_mass_kg, 500.0, " kg")?;
        within(
            "live.nominal_step_hz",
            self.nominal_step_hz,
            0.5,
            5.0,
            " Hz",
        )?;
        within("live.step_length_m", self.step_length_m, 0.2, 3.0, " m")?;
        positive_up_to("live.modal_shift_rel", self.modal_shift_rel, 0.5, "")?;
        positive_up_to("live.tracked_mode_rel", self.tracked_mode_rel, 0.5, "")?;
        within("live.exceed_margin", self.exceed_margin, 0.0, 100.0, "")?;
        if self.detect_off_mps2 > self.detect_on_mps2 {
            return bad(
                "live.detect_off_mps2",
                format!(
                    "must not exceed detect_on_mps2 ({}), got {}",
                    self.detect_on_mps2, self.detect_off_mps2
                ),
            );
        }
        if self.detect_max_s < self.detect_min_s {
            return bad("live.detect_max_s", "must be at least detect_min_s");
        }
        Ok(())
    }
}
