//! The daemon's own configuration sections (`[http]`, `[health]`, `[live]`),
//! referenced from [`crate::config::Config`]. Unknown keys are errors, as
//! everywhere in the configuration.

use crate::config::Config;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Address of `/health`, `/status`, `/metrics` and the live page. Port 0
    /// binds an ephemeral port (tests); the bound address is printed on
    /// stdout and written to `address_file` when set.
    pub listen: String,
    /// File the bound address (`127.0.0.1:PORT`) is written to once listening,
    /// relative to the configuration file.
    pub address_file: Option<PathBuf>,
}

impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            listen: "127.0.0.1:9808".into(),
            address_file: None,
        }
    }
}

/// Channel health checks on the raw samples (see `service::health`).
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

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// Checks of the three sections, in [`Config::parse`]'s (key, reason) form.
pub fn validate(cfg: &Config) -> Result<(), (String, String)> {
    let bad = |k: &str, r: String| Err((k.to_string(), r));
    if cfg.http.listen.parse::<std::net::SocketAddr>().is_err() {
        return bad(
            "http.listen",
            format!(
                "expected IP:PORT (e.g. \"127.0.0.1:9808\"), got {:?}",
                cfg.http.listen
            ),
        );
    }
    let h = &cfg.health;
    for (k, v) in [
        ("health.stuck_s", h.stuck_s),
        ("health.dead_s", h.dead_s),
        ("health.dead_floor_mps2", h.dead_floor_mps2),
    ] {
        if !positive(v) {
            return bad(k, format!("must be > 0, got {v}"));
        }
    }
    if h.clip_run < 2 {
        return bad(
            "health.clip_run",
            format!("must be at least 2 samples, got {}", h.clip_run),
        );
    }
    let l = &cfg.live;
    for (k, v) in [
        ("live.detect_on_mps2", l.detect_on_mps2),
        ("live.detect_off_mps2", l.detect_off_mps2),
        ("live.detect_hold_s", l.detect_hold_s),
        ("live.detect_min_s", l.detect_min_s),
        ("live.detect_max_s", l.detect_max_s),
        ("live.default_mass_kg", l.default_mass_kg),
        ("live.nominal_step_hz", l.nominal_step_hz),
        ("live.step_length_m", l.step_length_m),
        ("live.modal_shift_rel", l.modal_shift_rel),
        ("live.tracked_mode_rel", l.tracked_mode_rel),
    ] {
        if !positive(v) {
            return bad(k, format!("must be > 0, got {v}"));
        }
    }
    if l.detect_off_mps2 > l.detect_on_mps2 {
        return bad(
            "live.detect_off_mps2",
            format!(
                "must not exceed detect_on_mps2 ({}), got {}",
                l.detect_on_mps2, l.detect_off_mps2
            ),
        );
    }
    if l.detect_max_s < l.detect_min_s {
        return bad("live.detect_max_s", "must be at least detect_min_s".into());
    }
    if !(l.exceed_margin >= 0.0 && l.exceed_margin.is_finite()) {
        return bad(
            "live.exceed_margin",
            format!("must be >= 0, got {}", l.exceed_margin),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    const BASE: &str = r#"
[bridge]
name = "t"
span_m = 9.7
[[bridge.modes]]
frequency_hz = 7.66
damping_ratio = 0.014
modal_mass_kg = 405.0
shape = { kind = "bending", half_waves = 1 }
"#;

    #[test]
    fn defaults_and_errors_name_the_key() {
        let cfg = Config::parse(BASE, Path::new("t.toml")).unwrap();
        assert_eq!(cfg.http.listen, "127.0.0.1:9808");
        assert!(cfg.live.oma && cfg.health.enabled);
        for (extra, key) in [
            ("[http]\nlisten = \"localhost\"\n", "http.listen"),
            ("[health]\nclip_run = 1\n", "health.clip_run"),
            (
                "[live]\ndetect_on_mps2 = 0.1\ndetect_off_mps2 = 0.2\n",
                "live.detect_off_mps2",
            ),
            ("[live]\nexceed_margin = -1.0\n", "live.exceed_margin"),
            ("[source]\nkind = \"mcap\"\npath = \"x\"\nat_end = \"loop\"\n", "source.at_end"),
            ("[recording]\nenabled = true\ndir = \"r\"\nrotate_mb = 1\nrotate_minutes = 1\nflush_s = 0.0\n", "recording.flush_s"),
            ("[recording]\nenabled = true\ndir = \"r\"\nrotate_mb = 1\nrotate_minutes = 1\nkeep_gb = -1.0\n", "recording.keep_gb"),
            ("[recording]\nenabled = true\ndir = \"r\"\nrotate_mb = 1\nrotate_minutes = 1\nkeep_days = nan\n", "recording.keep_days"),
        ] {
            let e = Config::parse(&format!("{BASE}{extra}"), Path::new("t.toml")).unwrap_err();
            assert_eq!(e.key(), Some(key), "{extra}: {e}");
        }
        let e =
            Config::parse(&format!("{BASE}[live]\nbogus = 1\n"), Path::new("t.toml")).unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
    }
}
