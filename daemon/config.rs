//! The one configuration file: the bridge, its sensors, the processing chain,
//! comfort limits, alert hooks, sources and recording.
//!
//! Every error names the file, the key (with its line where the file has it)
//! and the reason; unknown keys are errors. The binary maps any
//! [`ConfigError`] to exit code 78 (EX_CONFIG).

use crate::campaign::{reference_layout, Sensor};
use crate::model::{ModalModel, Mode, ShapeKind};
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
    pub http: crate::service::settings::HttpConfig,
    /// The daemon's channel health checks (dead, stuck, clipped channels).
    #[serde(default)]
    pub health: crate::service::settings::HealthConfig,
    /// The daemon's live crossing comparison, OMA and modal-shift alerts.
    #[serde(default)]
    pub live: crate::service::settings::LiveConfig,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    pub name: String,
    /// Clear span L (m): mode shapes are defined over 0..L.
    pub span_m: f64,
    #[serde(default)]
    pub width_m: Option<f64>,
    #[serde(default)]
    pub linear_mass_kg_per_m: Option<f64>,
    /// The modal model of the structure as measured (OMA), mode by mode.
    pub modes: Vec<Mode>,
    /// The model used to predict walker responses (sec. 4.6); defaults to
    /// the first entry of `modes`.
    #[serde(default)]
    pub prediction_modes: Option<Vec<Mode>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorsConfig {
    /// `reference` = the 18-sensor layout of the reference bridge; `list` =
    /// the `channels` below; `recording` = whatever the recording says.
    #[serde(default = "default_layout")]
    pub layout: String,
    #[serde(default)]
    pub channels: Vec<SensorEntry>,
    /// The channel whose response the comfort verdict of a crossing uses.
    #[serde(default = "default_comfort_channel")]
    pub comfort_channel: String,
}

fn default_layout() -> String {
    "reference".into()
}
fn default_comfort_channel() -> String {
    "A11".into()
}

impl Default for SensorsConfig {
    fn default() -> Self {
        SensorsConfig {
            layout: default_layout(),
            channels: Vec::new(),
            comfort_channel: default_comfort_channel(),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorEntry {
    pub id: String,
    pub x_m: f64,
    pub y_m: f64,
    #[serde(default = "default_axis")]
    pub axis: String,
}

fn default_axis() -> String {
    "z".into()
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessingConfig {
    /// Band-pass for comfort figures (sec. 3.3: 1-10 Hz).
    pub bandpass_low_hz: f64,
    pub bandpass_high_hz: f64,
    /// Butterworth order per band edge (scipy's meaning: 2N poles in all).
    pub bandpass_order: usize,
    /// Decimation factor for OMA (5120 -> 80 Hz by 64, sec. 3.2).
    pub decimation: usize,
    /// Running-RMS integration time (ISO 2631-1: 1 s).
    pub rms_window_s: f64,
    /// How often the running RMS is published as an event.
    pub rms_publish_hz: f64,
}

impl Default for ProcessingConfig {
    fn default() -> Self {
        ProcessingConfig {
            bandpass_low_hz: 1.0,
            bandpass_high_hz: 10.0,
            bandpass_order: 4,
            decimation: 64,
            rms_window_s: 1.0,
            rms_publish_hz: 10.0,
        }
    }
}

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

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct OmaSection {
    #[serde(default)]
    pub ssi: crate::oma::SsiConfig,
    #[serde(default)]
    pub stability: crate::oma::StabilityCriteria,
    #[serde(default)]
    pub selection: crate::oma::SelectionConfig,
    #[serde(default)]
    pub window: crate::oma::WindowConfig,
    #[serde(default)]
    pub tracker: crate::oma::TrackerConfig,
}

impl OmaSection {
    pub fn analysis(&self) -> crate::oma::OmaConfig {
        crate::oma::OmaConfig {
            ssi: self.ssi.clone(),
            stability: self.stability.clone(),
            selection: self.selection.clone(),
        }
    }
}

/// The MSDA walker of sec. 4.6 as a site's embedded model: its body is
/// `body_mass_factor` times the walker's mass on a spring and damper, and its
/// actuator force has the GLFs of eq. 11.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WalkerConfig {
    pub body_mass_factor: f64,
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub glf: [f64; 4],
    /// W_h of eq. 11: `walker` = the walker's full weight, `body` = the body
    /// mass m_h times g (the paper leaves it open; see README).
    pub actuator_weight: String,
}

impl Default for WalkerConfig {
    fn default() -> Self {
        WalkerConfig {
            body_mass_factor: 0.93,
            frequency_hz: 1.88,
            damping_ratio: 0.234,
            glf: crate::model::walker::IDENTIFIED_GLF,
            actuator_weight: "walker".into(),
        }
    }
}

impl WalkerConfig {
    /// The MSDA walker of total mass `mass_kg`.
    pub fn msda(&self, mass_kg: f64) -> crate::model::WalkerModel {
        let (body, glf, weight) = self.parts(mass_kg);
        crate::model::WalkerModel::Msda { body, glf, weight }
    }

    /// The same walker as an MSD body plus external force (eq. 14).
    pub fn msd_force(&self, mass_kg: f64) -> crate::model::WalkerModel {
        let (body, glf, weight) = self.parts(mass_kg);
        crate::model::WalkerModel::MsdForce { body, glf, weight }
    }

    fn parts(
        &self,
        mass_kg: f64,
    ) -> (
        crate::model::Body,
        crate::model::Harmonics,
        crate::model::ActuatorWeight,
    ) {
        let body = crate::model::Body {
            mass_kg: self.body_mass_factor * mass_kg,
            frequency_hz: self.frequency_hz,
            damping_ratio: self.damping_ratio,
        };
        let weight = if self.actuator_weight == "body" {
            crate::model::ActuatorWeight::BodyMass
        } else {
            crate::model::ActuatorWeight::Walker { mass_kg }
        };
        (body, crate::model::Harmonics::paper(self.glf), weight)
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct AlertsConfig {
    #[serde(default)]
    pub hooks: Vec<HookConfig>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HookConfig {
    pub name: String,
    /// Event kinds this hook receives (e.g. `comfort`, `prediction_exceeded`,
    /// `fault`, `modal_shift`); empty = all.
    #[serde(default)]
    pub events: Vec<String>,
    /// Channels whose alerts this hook receives (e.g. `["A11"]`: the comfort
    /// channel only, not a comfort alert from each of 18 sensors); empty =
    /// all. Alerts about no channel (modal shifts, stream gaps) always pass.
    #[serde(default)]
    pub channels: Vec<String>,
    /// argv of a command to run (never through a shell); the event arrives
    /// as JSON on stdin.
    #[serde(default)]
    pub command: Vec<String>,
    /// A URL to POST the event's JSON to.
    #[serde(default)]
    pub webhook: Option<String>,
    #[serde(default = "default_hook_timeout")]
    pub timeout_s: f64,
    #[serde(default = "default_hook_retries")]
    pub retries: u32,
    /// At most this many deliveries per minute; the rest are counted and dropped.
    #[serde(default = "default_hook_rate")]
    pub max_per_minute: u32,
}

fn default_hook_timeout() -> f64 {
    5.0
}
fn default_hook_retries() -> u32 {
    3
}
fn default_hook_rate() -> u32 {
    12
}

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

impl Config {
    /// Reads, parses and validates a configuration file. Relative paths in it
    /// are resolved against the file's directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            file: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let mut cfg = Config::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        if let Some(src) = cfg.source.as_mut() {
            if let Some(p) = src.path.as_mut() {
                if p.is_relative() {
                    *p = base.join(&*p);
                }
            }
            if let Some(p) = src.can_layout.as_mut() {
                if p.is_relative() {
                    *p = base.join(&*p);
                }
            }
        }
        if let Some(p) = cfg.http.address_file.as_mut() {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        if cfg.recording.dir.is_relative() {
            cfg.recording.dir = base.join(&cfg.recording.dir);
        }
        Ok(cfg)
    }

    /// Parses and validates configuration text; `file` is only used in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| toml_error(file, text, "", &e))?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            toml_error(file, text, &key, e.inner())
        })?;
        cfg.validate()
            .map_err(|(key, reason)| ConfigError::Invalid {
                file: file.to_path_buf(),
                line: line_of_key(text, &key),
                key,
                reason,
            })?;
        Ok(cfg)
    }

    /// The structure as measured, as a modal model.
    pub fn structural_model(&self) -> ModalModel {
        ModalModel {
            span_m: self.bridge.span_m,
            modes: self.bridge.modes.clone(),
        }
    }

    /// The model walker responses are predicted with.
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

    pub fn prediction_model(&self) -> ModalModel {
        ModalModel {
            span_m: self.bridge.span_m,
            modes: self.prediction_modes().to_vec(),
        }
    }

    /// The modes used for predictions (sec. 4.6 model by default).
    pub fn prediction_modes(&self) -> &[Mode] {
        match &self.bridge.prediction_modes {
            Some(m) => m,
            None => &self.bridge.modes[..1],
        }
    }

    /// The sensor layout the configuration describes; `None` means "take it
    /// from the recording".
    pub fn sensor_layout(&self) -> Option<Vec<Sensor>> {
        match self.sensors.layout.as_str() {
            "reference" => Some(reference_layout(self.bridge.span_m)),
            "list" => Some(
                self.sensors
                    .channels
                    .iter()
                    .map(|c| Sensor {
                        id: c.id.clone(),
                        x_m: c.x_m,
                        y_m: c.y_m,
                        axis: c.axis.clone(),
                    })
                    .collect(),
            ),
            _ => None,
        }
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let bad = |k: &str, r: String| Err((k.to_string(), r));
        let b = &self.bridge;
        if !(b.span_m.is_finite() && b.span_m > 0.0) {
            return bad(
                "bridge.span_m",
                format!("must be a positive length, got {}", b.span_m),
            );
        }
        if b.modes.is_empty() {
            return bad("bridge.modes", "at least one mode is needed".into());
        }
        for (list, name) in [
            (Some(&b.modes), "bridge.modes"),
            (b.prediction_modes.as_ref(), "bridge.prediction_modes"),
        ] {
            let Some(list) = list else { continue };
            if list.is_empty() {
                return bad(name, "must not be empty".into());
            }
            for (i, m) in list.iter().enumerate() {
                let k = format!("{name}[{i}]");
                if !(m.frequency_hz.is_finite() && m.frequency_hz > 0.0) {
                    return bad(
                        &format!("{k}.frequency_hz"),
                        format!("must be > 0 Hz, got {}", m.frequency_hz),
                    );
                }
                if !(0.0..1.0).contains(&m.damping_ratio) {
                    return bad(
                        &format!("{k}.damping_ratio"),
                        format!(
                            "is a ratio in [0, 1) (1.4 % is 0.014), got {}",
                            m.damping_ratio
                        ),
                    );
                }
                if !(m.modal_mass_kg.is_finite() && m.modal_mass_kg > 0.0) {
                    return bad(
                        &format!("{k}.modal_mass_kg"),
                        format!("must be > 0 kg, got {}", m.modal_mass_kg),
                    );
                }
                match &m.shape {
                    ShapeKind::Bending { half_waves } | ShapeKind::Torsion { half_waves, .. }
                        if *half_waves == 0 =>
                    {
                        return bad(
                            &format!("{k}.shape.half_waves"),
                            "must be at least 1".into(),
                        );
                    }
                    ShapeKind::Torsion { half_width_m, .. }
                        if !(half_width_m.is_finite() && *half_width_m > 0.0) =>
                    {
                        return bad(
                            &format!("{k}.shape.half_width_m"),
                            format!("must be > 0 m, got {half_width_m}"),
                        );
                    }
                    _ => {}
                }
            }
        }
        match self.sensors.layout.as_str() {
            "reference" | "recording" => {}
            "list" => {
                if self.sensors.channels.is_empty() {
                    return bad(
                        "sensors.channels",
                        "layout = \"list\" needs at least one channel".into(),
                    );
                }
                let mut seen = std::collections::BTreeSet::new();
                for (i, c) in self.sensors.channels.iter().enumerate() {
                    if !seen.insert(c.id.as_str()) {
                        return bad(
                            &format!("sensors.channels[{i}].id"),
                            format!("duplicate channel id {:?}", c.id),
                        );
                    }
                }
            }
            other => {
                return bad(
                    "sensors.layout",
                    format!(
                    "unknown layout {other:?}: expected \"reference\", \"list\" or \"recording\""
                ),
                )
            }
        }
        if let Some(layout) = self.sensor_layout() {
            if !layout.iter().any(|s| s.id == self.sensors.comfort_channel) {
                return bad(
                    "sensors.comfort_channel",
                    format!(
                        "{:?} is not one of the configured sensors",
                        self.sensors.comfort_channel
                    ),
                );
            }
        }
        let p = &self.processing;
        if !(p.bandpass_low_hz > 0.0 && p.bandpass_low_hz < p.bandpass_high_hz) {
            return bad(
                "processing.bandpass_low_hz",
                format!(
                    "must be > 0 and below bandpass_high_hz ({} Hz), got {}",
                    p.bandpass_high_hz, p.bandpass_low_hz
                ),
            );
        }
        if !(1..=12).contains(&p.bandpass_order) {
            return bad(
                "processing.bandpass_order",
                format!("must be 1..=12, got {}", p.bandpass_order),
            );
        }
        if p.decimation == 0 || p.decimation > 1024 {
            return bad(
                "processing.decimation",
                format!("must be 1..=1024, got {}", p.decimation),
            );
        }
        if !(p.rms_window_s > 0.0 && p.rms_window_s <= 60.0) {
            return bad(
                "processing.rms_window_s",
                format!("must be in (0, 60] s, got {}", p.rms_window_s),
            );
        }
        if !(p.rms_publish_hz > 0.0 && p.rms_publish_hz <= 1000.0) {
            return bad(
                "processing.rms_publish_hz",
                format!("must be in (0, 1000] Hz, got {}", p.rms_publish_hz),
            );
        }
        let c = &self.comfort;
        if c.class_limits_mps2.is_empty()
            || c.class_limits_mps2
                .iter()
                .any(|l| !(l.is_finite() && *l > 0.0))
            || c.class_limits_mps2.windows(2).any(|w| w[0] >= w[1])
        {
            return bad(
                "comfort.class_limits_mps2",
                format!(
                    "must be positive and strictly increasing, got {:?}",
                    c.class_limits_mps2
                ),
            );
        }
        if !(c.en1990_limit_mps2.is_finite() && c.en1990_limit_mps2 > 0.0) {
            return bad(
                "comfort.en1990_limit_mps2",
                format!("must be > 0, got {}", c.en1990_limit_mps2),
            );
        }
        if !(0.0..0.5).contains(&c.hysteresis) {
            return bad(
                "comfort.hysteresis",
                format!("is a fraction in [0, 0.5), got {}", c.hysteresis),
            );
        }
        if !(c.hold_s >= 0.0 && c.hold_s.is_finite()) {
            return bad(
                "comfort.hold_s",
                format!("must be >= 0 s, got {}", c.hold_s),
            );
        }
        if !matches!(c.crossing_metric.as_str(), "mtvv" | "peak") {
            return bad(
                "comfort.crossing_metric",
                format!("expected \"mtvv\" or \"peak\", got {:?}", c.crossing_metric),
            );
        }
        if b.modes.len() > crate::model::sim::MAX_MODES
            || self.prediction_modes().len() > crate::model::sim::MAX_MODES
        {
            return bad(
                "bridge.modes",
                format!(
                    "at most {} modes are simulated",
                    crate::model::sim::MAX_MODES
                ),
            );
        }
        let o = &self.oma;
        if o.ssi.block_rows < 2 || o.ssi.max_order < o.ssi.min_order || o.ssi.order_step == 0 {
            return bad(
                "oma.ssi",
                format!(
                    "need block_rows >= 2, max_order >= min_order, order_step >= 1 (got {}, {}..{} step {})",
                    o.ssi.block_rows, o.ssi.min_order, o.ssi.max_order, o.ssi.order_step
                ),
            );
        }
        if !(o.window.length_s > 0.0
            && o.window.min_length_s <= o.window.length_s
            && o.window.update_interval_s > 0.0)
        {
            return bad(
                "oma.window",
                "need length_s > 0, min_length_s <= length_s, update_interval_s > 0".into(),
            );
        }
        let w = &self.walker;
        if !(w.body_mass_factor > 0.0 && w.body_mass_factor <= 1.0) {
            return bad(
                "walker.body_mass_factor",
                format!("must be in (0, 1], got {}", w.body_mass_factor),
            );
        }
        if !(w.frequency_hz > 0.0 && w.frequency_hz.is_finite()) {
            return bad(
                "walker.frequency_hz",
                format!("must be > 0 Hz, got {}", w.frequency_hz),
            );
        }
        if !(w.damping_ratio > 0.0 && w.damping_ratio < 2.0) {
            return bad(
                "walker.damping_ratio",
                format!(
                    "is a ratio in (0, 2) (23.4 % is 0.234), got {}",
                    w.damping_ratio
                ),
            );
        }
        if w.glf
            .iter()
            .any(|g| !(g.is_finite() && *g >= 0.0 && *g < 2.0))
        {
            return bad(
                "walker.glf",
                format!("load factors must be in [0, 2), got {:?}", w.glf),
            );
        }
        if !matches!(w.actuator_weight.as_str(), "walker" | "body") {
            return bad(
                "walker.actuator_weight",
                format!(
                    "expected \"walker\" or \"body\", got {:?}",
                    w.actuator_weight
                ),
            );
        }
        for (i, h) in self.alerts.hooks.iter().enumerate() {
            let k = format!("alerts.hooks[{i}]");
            if h.command.is_empty() && h.webhook.is_none() {
                return bad(
                    &k,
                    format!("hook {:?} has neither `command` nor `webhook`", h.name),
                );
            }
            if let Some(url) = &h.webhook {
                if !url.starts_with("http://") {
                    return bad(
                        &format!("{k}.webhook"),
                        format!("only http:// URLs are supported, got {url:?}"),
                    );
                }
            }
            if !(h.timeout_s > 0.0 && h.timeout_s <= 300.0) {
                return bad(
                    &format!("{k}.timeout_s"),
                    format!("must be in (0, 300] s, got {}", h.timeout_s),
                );
            }
        }
        if let Some(s) = &self.source {
            Self::validate_source(s)?;
        }
        let r = &self.recording;
        if r.enabled && (r.rotate_mb == 0 || r.rotate_minutes == 0) {
            return bad(
                "recording.rotate_mb",
                "rotation size and time must be > 0".into(),
            );
        }
        if !(r.flush_s > 0.0 && r.flush_s <= 60.0) {
            return bad(
                "recording.flush_s",
                format!("must be in (0, 60] s, got {}", r.flush_s),
            );
        }
        for (k, v) in [
            ("recording.keep_gb", r.keep_gb),
            ("recording.keep_days", r.keep_days),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(k, format!("must be >= 0 (0 = no limit), got {v}"));
            }
        }
        if !(r.rms_hz > 0.0 && r.rms_hz <= 100.0) {
            return bad(
                "recording.rms_hz",
                format!("must be in (0, 100] Hz, got {}", r.rms_hz),
            );
        }
        crate::service::settings::validate(self)?;
        Ok(())
    }

    fn validate_source(s: &SourceConfig) -> Result<(), (String, String)> {
        let bad = |k: &str, r: String| Err((k.to_string(), r));
        match s.kind.as_str() {
            "mcap" | "candump" => {
                if s.path.is_none() {
                    return bad(
                        "source.path",
                        format!("source kind {:?} needs a path", s.kind),
                    );
                }
            }
            "socketcan" => {
                if s.interface.is_none() {
                    return bad(
                        "source.interface",
                        "source kind \"socketcan\" needs an interface (e.g. \"can0\")".into(),
                    );
                }
            }
            other => {
                return bad(
                    "source.kind",
                    format!(
                        "unknown source {other:?}: expected \"mcap\", \"socketcan\" or \"candump\""
                    ),
                )
            }
        }
        if !matches!(s.at_end.as_str(), "idle" | "exit") {
            return bad(
                "source.at_end",
                format!("expected \"idle\" or \"exit\", got {:?}", s.at_end),
            );
        }
        if !(s.can_scale.is_finite() && s.can_scale > 0.0) {
            return bad(
                "source.can_scale",
                format!("must be > 0 m/s^2 per LSB, got {}", s.can_scale),
            );
        }
        if !(s.speed >= 0.0 && s.speed.is_finite()) {
            return bad(
                "source.speed",
                format!("must be >= 0 (0 = as fast as possible), got {}", s.speed),
            );
        }
        Ok(())
    }
}

fn toml_error(file: &Path, text: &str, key: &str, e: &toml::de::Error) -> ConfigError {
    let line = e.span().map(|s| line_at(text, s.start));
    // toml's message names the offending field for unknown keys; keep only its
    // first line (the rest is a source excerpt we already locate by line).
    let reason = e.message().lines().next().unwrap_or("invalid").to_string();
    ConfigError::Invalid {
        file: file.to_path_buf(),
        key: if key.is_empty() {
            "(document)".into()
        } else {
            key.to_string()
        },
        line,
        reason,
    }
}

fn line_at(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())]
        .bytes()
        .filter(|&b| b == b'\n')
        .count()
        + 1
}

/// The line on which a dotted key (`a.b[2].c`) is written, if the file writes it.
/// Falls back to the nearest enclosing table that is written.
fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut segments = Vec::new();
    for part in key.split('.') {
        match part.split_once('[') {
            Some((name, rest)) => {
                segments.push((name.to_string(), None));
                for idx in rest.split('[') {
                    let idx = idx.trim_end_matches(']').parse::<usize>().ok()?;
                    segments.push((String::new(), Some(idx)));
                }
            }
            None => segments.push((part.to_string(), None)),
        }
    }
    let mut best = None;
    let mut value: Option<&toml::de::DeValue> = None;
    let mut table: Option<&toml::de::DeTable> = Some(doc.get_ref());
    for (name, idx) in segments {
        if let Some(i) = idx {
            let Some(toml::de::DeValue::Array(a)) = value else {
                break;
            };
            let Some(item) = a.get(i) else { break };
            best = Some(line_at(text, item.span().start));
            value = Some(item.get_ref());
            table = match item.get_ref() {
                toml::de::DeValue::Table(t) => Some(t),
                _ => None,
            };
        } else {
            let Some(t) = table else { break };
            let Some((k, v)) = t.get_key_value(name.as_str()) else {
                break;
            };
            best = Some(line_at(text, k.span().start));
            value = Some(v.get_ref());
            table = match v.get_ref() {
                toml::de::DeValue::Table(t) => Some(t),
                _ => None,
            };
        }
    }
    best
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
}
