//! The one configuration file: the bridge, its sensors, the processing chain,
//! comfort limits, alert hooks, sources, recording and the daemon's own
//! sections. This module owns every section's type and its validation (one
//! file per section, written in `check`'s vocabulary); the rest of the crate
//! only reads them.
//!
//! Every error names the file, the key (with its line where the file has it)
//! and the reason; unknown keys are errors. The binary maps any
//! [`ConfigError`] to exit code 78 (EX_CONFIG).

mod alerts;
mod baseline;
mod bridge;
pub mod check;
mod comfort;
pub mod deck;
pub mod discover;
mod environment;
mod fit;
mod health;
mod history;
mod http;
mod live;
mod locate;
mod mqtt;
mod oma;
mod processing;
mod recording;
mod source;
mod walker;

pub use alerts::{parse_url, AlertsConfig, HookConfig, ALERT_KINDS};
pub use baseline::BaselineSection;
pub use bridge::{BridgeConfig, SensorEntry, SensorsConfig};
pub use comfort::ComfortConfig;
pub use environment::EnvironmentConfig;
pub use fit::{Fitted, UnknownChannel};
pub use health::HealthConfig;
pub use history::HistoryConfig;
pub use http::HttpConfig;
pub use live::LiveConfig;
pub use mqtt::{parse_broker, MqttConfig};
pub use oma::{OmaSection, MAX_BLOCK_ROWS, MAX_WINDOW_S};
pub use processing::{
    ProcessingConfig, MAX_BANDPASS_ORDER, MAX_CORNER_OVER_FS, MIN_CORNER_OVER_FS,
};
pub use recording::RecordingConfig;
pub use source::{SourceConfig, SPEED_RANGE};
pub use walker::WalkerConfig;

use crate::campaign::Sensor;
use crate::model::{ModalModel, Mode};
use check::Bad;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Exit code for a bad configuration everywhere (sysexits.h EX_CONFIG).
pub const EXIT_CONFIG: i32 = 78;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {reason}")]
    Read { file: PathBuf, reason: String },
    #[error("{file}:{}: key `{key}`: {reason}", line.map(|l| l.to_string()).unwrap_or_else(|| "?".into()))]
    Invalid {
        file: PathBuf,
        key: String,
        line: Option<usize>,
        reason: String,
    },
}

impl ConfigError {
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::Read { .. } => None,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub bridge: BridgeConfig,
    #[serde(default)]
    pub sensors: SensorsConfig,
    #[serde(default)]
    pub processing: ProcessingConfig,
    #[serde(default)]
    pub comfort: ComfortConfig,
    /// The embedded walker (HSI) model predictions use.
    #[serde(default)]
    pub walker: WalkerConfig,
    /// Operational modal analysis: SSI-data settings, stability criteria,
    /// mode selection, the daemon's sliding window and mode tracking.
    #[serde(default)]
    pub oma: OmaSection,
    #[serde(default)]
    pub alerts: AlertsConfig,
    /// Where the daemon reads from; `replay FILE` does not need it.
    #[serde(default)]
    pub source: Option<SourceConfig>,
    #[serde(default)]
    pub recording: RecordingConfig,
    /// The daemon's HTTP endpoint (`spanwatch run`).
    #[serde(default)]
    pub http: HttpConfig,
    /// Channel health checks (dead, stuck, clipped channels): a pipeline
    /// stage, so the daemon and `replay` both apply them.
    #[serde(default)]
    pub health: HealthConfig,
    /// Environmental readings (`/environment`): when a sensor is stale.
    #[serde(default)]
    pub environment: EnvironmentConfig,
    /// Temperature-compensated `modal_shift` (`oma::baseline`).
    #[serde(default)]
    pub baseline: BaselineSection,
    /// The history database: OMA results, environment, crossings, alerts
    /// and the baseline, kept across restarts.
    #[serde(default)]
    pub history: HistoryConfig,
    /// The daemon's live crossing comparison, OMA and modal-shift alerts.
    #[serde(default)]
    pub live: LiveConfig,
    /// Events to an MQTT broker (`service::fleet`).
    #[serde(default)]
    pub mqtt: MqttConfig,
}

impl Config {
    /// Reads, parses and validates a configuration file. Relative paths in it
    /// are resolved against the file's directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = discover::read(path).map_err(|e| ConfigError::Read {
            file: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let mut cfg = Config::parse(&text, path)?;
        let base = discover::base_dir(path);
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if let Some(src) = cfg.source.as_mut() {
            src.path.as_mut().map(resolve);
            src.can_layout.as_mut().map(resolve);
        }
        cfg.http.address_file.as_mut().map(resolve);
        resolve(&mut cfg.recording.dir);
        cfg.bridge.deck.as_mut().map(resolve);
        cfg.bridge.prediction_model.as_mut().map(resolve);
        cfg.bridge.load_prediction_model(path)?;
        cfg.baseline.state_file.as_mut().map(resolve);
        // systemd's StateDirectory= says where state belongs; else beside the file.
        let state_dir = match std::env::var_os("STATE_DIRECTORY") {
            // A colon-separated list when the unit names several; ours is the first.
            Some(d) if !d.is_empty() => PathBuf::from(
                d.to_string_lossy()
                    .split(':')
                    .next()
                    .unwrap_or("")
                    .to_string(),
            ),
            _ => base.to_path_buf(),
        };
        for p in [&mut cfg.history.db, &mut cfg.mqtt.outbox] {
            if p.is_relative() {
                *p = state_dir.join(&*p);
            }
        }
        cfg.mqtt.password_file.as_mut().map(resolve);
        Ok(cfg)
    }

    /// Parses and validates configuration text; `file` is only used in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Config, ConfigError> {
        let cfg: Config = locate::deserialize(text, file)?;
        cfg.validate()
            .map_err(|Bad { key, reason }| ConfigError::Invalid {
                file: file.to_path_buf(),
                line: locate::line_of_key(text, &key),
                key,
                reason,
            })?;
        Ok(cfg)
    }

    /// The checks that need the stream's sample rate, as a [`ConfigError`]
    /// naming `file`. The pipeline runs the same checks on every new stream
    /// (`pipeline::bounds::check_stream`) but reports a failure as a data
    /// fault and skips the stream: one odd block must not stop a recording.
    pub fn check_rate(&self, fs: f64, file: &Path) -> Result<(), ConfigError> {
        self.processing
            .check_rate(fs)
            .map_err(|Bad { key, reason }| ConfigError::Invalid {
                file: file.to_path_buf(),
                line: discover::read(file)
                    .ok()
                    .and_then(|t| locate::line_of_key(&t, &key)),
                key,
                reason,
            })
    }

    /// The structure as measured, as a modal model.
    pub fn structural_model(&self) -> ModalModel {
        ModalModel {
            span_m: self.bridge.span_m,
            modes: self.bridge.modes.clone(),
        }
    }

    /// The `[processing]` band and RMS window as identification takes its
    /// running-RMS curves.
    pub fn curve_band(&self) -> crate::identify::CurveBand {
        crate::identify::CurveBand {
            low_hz: self.processing.bandpass_low_hz,
            high_hz: self.processing.bandpass_high_hz,
            order: self.processing.bandpass_order,
            rms_window_s: self.processing.rms_window_s,
        }
    }

    /// The model walker responses are predicted with.
    pub fn prediction_model(&self) -> ModalModel {
        ModalModel {
            span_m: self.bridge.span_m,
            modes: self.prediction_modes().to_vec(),
        }
    }

    /// The modes used for predictions (sec. 4.6 model by default).
    pub fn prediction_modes(&self) -> &[Mode] {
        self.bridge.prediction_modes()
    }

    /// The rate the decimated signals are brought to at least, `None` with a
    /// fixed `processing.decimation`: `processing.oma_rate_hz` (80 Hz unset),
    /// raised to 4 x `oma.ssi.freq_max_hz` when the OMA band needs more (the
    /// decimated data are flat to a quarter of their rate, `dsp::decimate`).
    pub fn oma_rate_target_hz(&self) -> Option<f64> {
        if self.processing.decimation.is_some() {
            return None;
        }
        let floor = self
            .processing
            .oma_rate_hz
            .unwrap_or(processing::DEFAULT_OMA_RATE_HZ);
        Some(floor.max(4.0 * self.oma.ssi.freq_max_hz))
    }

    /// The `[processing]` the pipeline runs: with the OMA rate target
    /// resolved (`oma_rate_target_hz`).
    pub fn resolved_processing(&self) -> ProcessingConfig {
        let mut p = self.processing.clone();
        if let Some(r) = self.oma_rate_target_hz() {
            p.oma_rate_hz = Some(r);
        }
        p
    }

    /// The decimation factor for a stream at `fs`.
    pub fn decimation_for(&self, fs: f64) -> usize {
        self.resolved_processing().decimation_for(fs)
    }

    /// The sensor layout the configuration describes; `None` means "take it
    /// from the recording".
    pub fn sensor_layout(&self) -> Option<Vec<Sensor>> {
        self.sensors.layout(self.bridge.span_m)
    }

    /// The deck's width: `[bridge] width_m`, else twice the sensors'
    /// outermost transverse position.
    pub fn deck_width_m(&self) -> f64 {
        self.bridge.width_m.unwrap_or_else(|| {
            2.0 * self
                .sensor_layout()
                .unwrap_or_else(|| crate::campaign::reference_layout(self.bridge.span_m))
                .iter()
                .map(|s| s.y_m.abs())
                .fold(0.0, f64::max)
        })
    }

    fn validate(&self) -> check::Check {
        self.bridge.check()?;
        self.sensors.check(&self.bridge)?;
        self.processing.check()?;
        self.comfort.check()?;
        self.walker.check()?;
        self.oma.check()?;
        self.alerts.check()?;
        if let Some(s) = &self.source {
            s.check()?;
        }
        self.recording.check()?;
        self.http.check()?;
        self.health.check()?;
        self.environment.check()?;
        self.baseline.check()?;
        self.history.check()?;
        self.live.check()?;
        self.mqtt.check(&self.bridge.name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
[bridge]
name = "test"
span_m = 9.7

[[bridge.modes]]
frequency_hz = 7.66
damping_ratio = 0.014
modal_mass_kg = 405
shape = { kind = "bending", half_waves = 1 }
"#;

    fn parse(s: &str) -> Result<Config, ConfigError> {
        Config::parse(s, Path::new("site.toml"))
    }

    #[test]
    fn minimal_config_gets_the_documented_defaults() {
        let c = parse(MINIMAL).unwrap();
        assert!(c.source.is_none());
        assert_eq!(c.processing, ProcessingConfig::default());
        assert_eq!(c.comfort.class_limits_mps2, vec![0.5, 1.0, 2.5]);
        assert_eq!(c.comfort.en1990_limit_mps2, 0.7);
        assert_eq!(c.sensor_layout().unwrap().len(), 18);
        assert_eq!(c.prediction_modes().len(), 1);
    }

    #[test]
    fn unknown_key_is_an_error_with_its_line_and_path() {
        let text =
            format!("{MINIMAL}\n[processing]\nbandpass_low_hz = 1.0\nbandpas_high_hz = 10.0\n");
        let e = parse(&text).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("site.toml:"), "{msg}");
        assert!(msg.contains("bandpas_high_hz"), "{msg}");
        let ConfigError::Invalid { line, key, .. } = &e else {
            panic!("{e:?}")
        };
        assert_eq!(
            *line,
            Some(
                text.lines()
                    .position(|l| l.starts_with("bandpas_high"))
                    .unwrap()
                    + 1
            )
        );
        assert!(key.starts_with("processing"), "{key}");
    }

    #[test]
    fn wrong_type_names_the_key() {
        let text = MINIMAL.replace("span_m = 9.7", "span_m = \"long\"");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.key(), Some("bridge.span_m"), "{e}");
        let ConfigError::Invalid { line, .. } = &e else {
            panic!()
        };
        assert_eq!(*line, Some(4));
    }

    #[test]
    fn semantic_error_names_key_line_and_reason() {
        let text = MINIMAL.replace("damping_ratio = 0.014", "damping_ratio = 1.4");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.key(), Some("bridge.modes[0].damping_ratio"));
        let msg = e.to_string();
        assert!(msg.contains("site.toml:8:"), "{msg}");
        assert!(msg.contains("0.014"), "{msg}");
    }

    #[test]
    fn inverted_band_and_bad_limits_are_rejected() {
        let e = parse(&format!("{MINIMAL}\n[processing]\nbandpass_low_hz = 12.0\nbandpass_high_hz = 10.0\nbandpass_order = 4\ndecimation = 64\nrms_window_s = 1.0\nrms_publish_hz = 10\n")).unwrap_err();
        assert_eq!(e.key(), Some("processing.bandpass_low_hz"));
        let e = parse(&format!("{MINIMAL}\n[comfort]\nclass_limits_mps2 = [1.0, 0.5]\nen1990_limit_mps2 = 0.7\nhysteresis = 0.1\nhold_s = 1\ncrossing_metric = \"mtvv\"\n")).unwrap_err();
        assert_eq!(e.key(), Some("comfort.class_limits_mps2"));
    }

    #[test]
    fn hook_without_action_and_missing_source_path_are_rejected() {
        let e = parse(&format!("{MINIMAL}\n[[alerts.hooks]]\nname = \"pager\"\n")).unwrap_err();
        assert_eq!(e.key(), Some("alerts.hooks[0]"));
        let e = parse(&format!("{MINIMAL}\n[source]\nkind = \"mcap\"\n")).unwrap_err();
        assert_eq!(e.key(), Some("source.path"));
        let e = parse(&format!("{MINIMAL}\n[source]\nkind = \"tcp\"\n")).unwrap_err();
        assert_eq!(e.key(), Some("source.kind"));
    }

    #[test]
    fn syntax_error_reports_a_line() {
        let e = parse("[bridge\nname = 1\n").unwrap_err();
        let ConfigError::Invalid { line, .. } = &e else {
            panic!()
        };
        assert_eq!(*line, Some(1));
    }

    #[test]
    fn comfort_channel_must_exist() {
        let text = format!("{MINIMAL}\n[sensors]\ncomfort_channel = \"A99\"\n");
        assert_eq!(
            parse(&text).unwrap_err().key(),
            Some("sensors.comfort_channel")
        );
    }

    #[test]
    fn bundled_configs_are_valid() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        let c = Config::load(&p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.structural_model().modes.len(), 3);
        assert_eq!(c.prediction_model().modes[0].frequency_hz, 7.63);
    }

    #[test]
    fn defaults_and_errors_name_the_key() {
        let cfg = parse(MINIMAL).unwrap();
        assert_eq!(cfg.http.listen, "127.0.0.1:9808");
        assert!(cfg.live.oma && cfg.health.enabled);
        for (extra, key) in [
            ("[http]\nlisten = \"localhost\"\n", "http.listen"),
            ("[health]\nclip_run = 1\n", "health.clip_run"),
            ("[environment]\nstale_s = 0.0\n", "environment.stale_s"),
            ("[baseline]\ntraining_s = 0.0\n", "baseline.training_s"),
            ("[history]\nkeep_days = -1.0\n", "history.keep_days"),
            ("[mqtt]\nbroker = \"tcp://x\"\n", "mqtt.broker"),
            ("[mqtt]\nsite = \"a/b\"\n", "mqtt.site"),
            ("[mqtt]\nenabled = true\nbridge = \"#\"\n", "mqtt.bridge"),
            ("[mqtt]\nkeep_alive_s = 1.0\n", "mqtt.keep_alive_s"),
            ("[mqtt]\noutbox_max_mb = 0.0\n", "mqtt.outbox_max_mb"),
            ("[mqtt]\npassword_file = \"pw\"\n", "mqtt.password_file"),
            ("[history]\nqueue = 1\n", "history.queue"),
            ("[history]\ndb = \"\"\n", "history.db"),
            ("[baseline]\nlag_candidates_h = [-1.0]\n", "baseline.lag_candidates_h[0]"),
            ("[baseline]\nlimit_sigma = 0.5\n", "baseline.limit_sigma"),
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
            let e = parse(&format!("{MINIMAL}{extra}")).unwrap_err();
            assert_eq!(e.key(), Some(key), "{extra}: {e}");
        }
        let e = parse(&format!("{MINIMAL}[live]\nbogus = 1\n")).unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
    }

    /// Values a site cannot mean (typos, unit mistakes) are refused at load,
    /// each naming its key; every row was accepted before and made the
    /// output silently wrong or aborted later.
    #[test]
    fn nonsensical_values_are_refused_with_their_key() {
        let list = "[sensors]\nlayout = \"list\"\ncomfort_channel = \"A\"\nchannels = [{ id = \"A\", x_m = X, y_m = Y }]\n";
        let hook = |extra: &str| {
            format!("[[alerts.hooks]]\nname = \"h\"\ncommand = [\"true\"]\n{extra}\n")
        };
        let cases: Vec<(String, &str)> = vec![
            ("[processing]\nbandpass_low_hz = 1.0\nbandpass_high_hz = inf\nbandpass_order = 4\ndecimation = 64\nrms_window_s = 1.0\nrms_publish_hz = 10\n".into(), "processing.bandpass_high_hz"),
            ("[processing]\nbandpass_low_hz = 1e-9\nbandpass_high_hz = 10\nbandpass_order = 4\ndecimation = 64\nrms_window_s = 1.0\nrms_publish_hz = 10\n".into(), "processing.bandpass_low_hz"),
            ("[processing]\nbandpass_low_hz = 1.0\nbandpass_high_hz = 10\nbandpass_order = 4\noma_rate_hz = 0.0\nrms_window_s = 1.0\nrms_publish_hz = 10\n".into(), "processing.oma_rate_hz"),
            ("[processing]\nbandpass_low_hz = 1.0\nbandpass_high_hz = 10\nbandpass_order = 4\noma_rate_hz = 80.0\ndecimation = 64\nrms_window_s = 1.0\nrms_publish_hz = 10\n".into(), "processing.oma_rate_hz"),
            ("[oma.ssi]\nblock_rows = 100000\n".into(), "oma.ssi.block_rows"),
            ("[oma.ssi]\nmax_order = 100000\n".into(), "oma.ssi.max_order"),
            ("[oma.ssi]\nfreq_min_hz = 30.0\nfreq_max_hz = 20.0\n".into(), "oma.ssi.freq_max_hz"),
            ("[oma.ssi]\nreference_channels = [1, 1]\n".into(), "oma.ssi.reference_channels"),
            ("[oma.window]\nlength_s = 1e9\n".into(), "oma.window.length_s"),
            ("[oma.window]\nupdate_interval_s = 0.0\n".into(), "oma.window.update_interval_s"),
            ("[oma.stability]\ndamping_max = -0.1\n".into(), "oma.stability.damping_max"),
            ("[oma.stability]\nmac_min = 1.5\n".into(), "oma.stability.mac_min"),
            ("[oma.tracker]\nmax_history = 0\n".into(), "oma.tracker.max_history"),
            ("[oma.selection]\nmin_orders_fraction = 0.0\n".into(), "oma.selection.min_orders_fraction"),
            ("[source]\nkind = \"mcap\"\npath = \"x\"\nspeed = 1e-300\n".into(), "source.speed"),
            ("[source]\nkind = \"mcap\"\npath = \"x\"\nspeed = 1e300\n".into(), "source.speed"),
            ("[source]\nkind = \"socketcan\"\ninterface = \"\"\n".into(), "source.interface"),
            ("[source]\nkind = \"candump\"\npath = \"x\"\ncan_scale = -1.0\n".into(), "source.can_scale"),
            (hook("events = [\"comfrot\"]"), "alerts.hooks[0].events[0]"),
            (hook("max_per_minute = 0"), "alerts.hooks[0].max_per_minute"),
            (hook("retries = 1000"), "alerts.hooks[0].retries"),
            (hook("webhook = \"http://\""), "alerts.hooks[0].webhook"),
            (hook("webhook = \"http://host:0/\""), "alerts.hooks[0].webhook"),
            (hook("channels = [\"\"]"), "alerts.hooks[0].channels[0]"),
            ("[[alerts.hooks]]\nname = \"h\"\ncommand = [\"\"]\n".into(), "alerts.hooks[0].command"),
            (format!("{}{}", hook(""), hook("")), "alerts.hooks[1].name"),
            (list.replace('X', "100.0").replace('Y', "0.0"), "sensors.channels[0].x_m"),
            (list.replace('X', "1.0").replace('Y', "-80.0"), "sensors.channels[0].y_m"),
            (list.replace('X', "-1.0").replace('Y', "0.0"), "sensors.channels[0].x_m"),
            ("[recording]\nenabled = false\ndir = \"r\"\nrotate_mb = 0\nrotate_minutes = 1\n".into(), "recording.rotate_mb"),
            ("[health]\ndead_floor_mps2 = -1.0\n".into(), "health.dead_floor_mps2"),
            ("[live]\ndefault_mass_kg = 1e9\n".into(), "live.default_mass_kg"),
            ("[live]\nnominal_step_hz = 0.01\n".into(), "live.nominal_step_hz"),
            ("[http]\nmax_connections = 0\n".into(), "http.max_connections"),
            ("[comfort]\nclass_limits_mps2 = [0.5, 1.0, 2.5]\nen1990_limit_mps2 = 0.7\nhysteresis = 0.1\nhold_s = -1\ncrossing_metric = \"mtvv\"\n".into(), "comfort.hold_s"),
        ];
        for (extra, key) in &cases {
            let e = parse(&format!("{MINIMAL}{extra}")).unwrap_err();
            assert_eq!(e.key(), Some(*key), "{extra}: {e}");
        }
        for (edit, key) in [
            ("span_m = 9.7", "bridge.width_m"),
            ("span_m = 9.7", "bridge.linear_mass_kg_per_m"),
        ] {
            let field = key.rsplit('.').next().unwrap();
            let text = MINIMAL.replace(edit, &format!("{edit}\n{field} = -1.0"));
            assert_eq!(parse(&text).unwrap_err().key(), Some(key));
        }
        let e = parse(&MINIMAL.replace("modal_mass_kg = 405", "modal_mass_kg = -405")).unwrap_err();
        assert_eq!(e.key(), Some("bridge.modes[0].modal_mass_kg"));
    }

    #[test]
    fn the_band_is_checked_against_the_stream_rate() {
        let c = parse(MINIMAL).unwrap();
        assert!(c.check_rate(5120.0, Path::new("site.toml")).is_ok());
        // 10 Hz is above 45 % of 16 Hz: nothing of the band survives.
        let e = c.check_rate(16.0, Path::new("site.toml")).unwrap_err();
        assert_eq!(e.key(), Some("processing.bandpass_high_hz"), "{e}");
        assert!(e.to_string().contains("16 Hz"), "{e}");
        let mut low = c.clone();
        low.processing.bandpass_low_hz = 0.01;
        let e = low.check_rate(5120.0, Path::new("site.toml")).unwrap_err();
        assert_eq!(e.key(), Some("processing.bandpass_low_hz"), "{e}");
    }

    #[test]
    fn the_decimation_follows_the_stream_rate_and_the_oma_band() {
        let c = parse(MINIMAL).unwrap();
        // Unset: 80 Hz; the MINIMAL band tops at 20 Hz, which 80 Hz carries.
        assert_eq!(c.oma_rate_target_hz(), Some(80.0));
        for (fs, m) in [(5120.0, 64), (1651.6, 20), (7314.3, 90), (100.0, 1)] {
            assert_eq!(c.decimation_for(fs), m, "{fs} Hz");
        }
        // A band to 55 Hz needs 220 Hz: 7314.3 Hz / 32 = 228.6 Hz.
        let mut wide = c.clone();
        wide.oma.ssi.freq_max_hz = 55.0;
        assert_eq!(wide.oma_rate_target_hz(), Some(220.0));
        assert_eq!(wide.decimation_for(7314.3), 32);
        // A fixed factor is a fixed factor, band or not.
        let text = format!("{MINIMAL}\n[processing]\nbandpass_low_hz = 1.0\nbandpass_high_hz = 10.0\nbandpass_order = 4\ndecimation = 64\nrms_window_s = 1.0\nrms_publish_hz = 10\n");
        let mut fixed = parse(&text).unwrap();
        fixed.oma.ssi.freq_max_hz = 55.0;
        assert_eq!(fixed.oma_rate_target_hz(), None);
        assert_eq!(fixed.decimation_for(100.0), 64);
    }
}
