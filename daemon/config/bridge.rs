//! `[bridge]` (the structure and its modal model) and `[sensors]` (where the
//! accelerometers are).

use super::check::{bad, one_of, positive_up_to, within, Check};
use crate::campaign::{reference_layout, Sensor};
use crate::model::{Mode, ShapeKind};
use serde::{Deserialize, Serialize};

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
    /// The deck's finite-element description (a TOML file, relative to
    /// the configuration): what `sensitivity` and `update` build the FE
    /// model from. Absent: the seed paper's deck (`config::deck`).
    #[serde(default)]
    pub deck: Option<std::path::PathBuf>,
    /// A modal model file (JSON, as `spanwatch update --output` writes it:
    /// `{span_m, modes}`; relative to the configuration) whose modes are the
    /// prediction model instead of `prediction_modes`: the daemon's crossing
    /// predictions, `predict`, `identify` and `diagnose` then use the updated
    /// structure.
    #[serde(default)]
    pub prediction_model: Option<std::path::PathBuf>,
}

impl BridgeConfig {
    /// Reads `prediction_model` into `prediction_modes`, checked as they are:
    /// errors name the model file and its key (`modes[i]...`), or the
    /// configuration's key when the file cannot be read or is not a model.
    pub(super) fn load_prediction_model(
        &mut self,
        config_file: &std::path::Path,
    ) -> Result<(), super::ConfigError> {
        let Some(path) = self.prediction_model.clone() else {
            return Ok(());
        };
        let at_config = |reason: String| super::ConfigError::Invalid {
            file: config_file.to_path_buf(),
            key: "bridge.prediction_model".into(),
            line: super::discover::read(config_file)
                .ok()
                .and_then(|t| super::locate::line_of_key(&t, "bridge.prediction_model")),
            reason,
        };
        let text = std::fs::read_to_string(&path)
            .map_err(|e| at_config(format!("cannot read {}: {e}", path.display())))?;
        let m: crate::model::ModalModel = serde_json::from_str(&text).map_err(|e| {
            at_config(format!(
                "{} is not a modal model file ({{span_m, modes}} as `update --output` writes): {e}",
                path.display()
            ))
        })?;
        let rel = (m.span_m / self.span_m - 1.0).abs();
        if rel.is_nan() || rel > 0.01 {
            return Err(at_config(format!(
                "{} is a model of a {} m span, the bridge's is {} m",
                path.display(),
                m.span_m,
                self.span_m
            )));
        }
        self.prediction_modes = Some(m.modes);
        self.check().map_err(|b| super::ConfigError::Invalid {
            file: path.clone(),
            key: b.key.replacen("bridge.prediction_modes", "modes", 1),
            line: None,
            reason: b.reason,
        })
    }

    /// The modes used for predictions (sec. 4.6 model by default).
    pub fn prediction_modes(&self) -> &[Mode] {
        match &self.prediction_modes {
            Some(m) => m,
            None => &self.modes[..self.modes.len().min(1)],
        }
    }

    pub(super) fn check(&self) -> Check {
        positive_up_to("bridge.span_m", self.span_m, 1000.0, " m")?;
        if let Some(w) = self.width_m {
            positive_up_to("bridge.width_m", w, 100.0, " m")?;
        }
        if let Some(m) = self.linear_mass_kg_per_m {
            positive_up_to("bridge.linear_mass_kg_per_m", m, 1e5, " kg/m")?;
        }
        if self.modes.is_empty() {
            return bad("bridge.modes", "at least one mode is needed");
        }
        for (list, name) in [
            (Some(&self.modes), "bridge.modes"),
            (self.prediction_modes.as_ref(), "bridge.prediction_modes"),
        ] {
            let Some(list) = list else { continue };
            if list.is_empty() {
                return bad(name, "must not be empty");
            }
            if list.len() > crate::model::sim::MAX_MODES {
                return bad(
                    name,
                    format!(
                        "at most {} modes are simulated, got {}",
                        crate::model::sim::MAX_MODES,
                        list.len()
                    ),
                );
            }
            for (i, m) in list.iter().enumerate() {
                check_mode(&format!("{name}[{i}]"), m)?;
            }
        }
        Ok(())
    }
}

fn check_mode(k: &str, m: &Mode) -> Check {
    positive_up_to(&format!("{k}.frequency_hz"), m.frequency_hz, 1000.0, " Hz")?;
    if !(0.0..0.5).contains(&m.damping_ratio) {
        return bad(
            format!("{k}.damping_ratio"),
            format!(
                "is a ratio in [0, 0.5) (1.4 % is 0.014), got {}",
                m.damping_ratio
            ),
        );
    }
    positive_up_to(&format!("{k}.modal_mass_kg"), m.modal_mass_kg, 1e9, " kg")?;
    match &m.shape {
        ShapeKind::Bending { half_waves }
        | ShapeKind::Torsion { half_waves, .. }
        | ShapeKind::Profile { half_waves, .. }
            if *half_waves == 0 || *half_waves > 50 =>
        {
            bad(
                format!("{k}.shape.half_waves"),
                format!("must be in 1..=50, got {half_waves}"),
            )
        }
        ShapeKind::Torsion { half_width_m, .. } => positive_up_to(
            &format!("{k}.shape.half_width_m"),
            *half_width_m,
            50.0,
            " m",
        ),
        ShapeKind::Profile { .. } => match m.shape.validate() {
            Ok(()) => Ok(()),
            Err(e) => bad(format!("{k}.shape"), e.to_string()),
        },
        _ => Ok(()),
    }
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

impl SensorsConfig {
    /// The sensor layout the configuration describes; `None` means "take it
    /// from the recording".
    pub fn layout(&self, span_m: f64) -> Option<Vec<Sensor>> {
        match self.layout.as_str() {
            "reference" => Some(reference_layout(span_m)),
            "list" => Some(
                self.channels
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

    /// Sensors lie on the deck: x within the span, y within the half width
    /// (when the width is configured).
    pub(super) fn check(&self, bridge: &BridgeConfig) -> Check {
        one_of(
            "sensors.layout",
            &self.layout,
            &["reference", "list", "recording"],
        )?;
        if self.layout == "list" && self.channels.is_empty() {
            return bad(
                "sensors.channels",
                "layout = \"list\" needs at least one channel",
            );
        }
        let mut seen = std::collections::BTreeSet::new();
        let half_width = bridge.width_m.map_or(50.0, |w| w / 2.0);
        for (i, c) in self.channels.iter().enumerate() {
            let k = format!("sensors.channels[{i}]");
            if c.id.is_empty() || c.id.contains(',') {
                return bad(
                    format!("{k}.id"),
                    format!("must be a non-empty id without commas, got {:?}", c.id),
                );
            }
            if !seen.insert(c.id.as_str()) {
                return bad(
                    format!("{k}.id"),
                    format!("duplicate channel id {:?}", c.id),
                );
            }
            // NaN is the contract's "position not known".
            if !c.x_m.is_nan() {
                within(
                    &format!("{k}.x_m"),
                    c.x_m,
                    0.0,
                    bridge.span_m,
                    " m (the span)",
                )?;
            }
            if !c.y_m.is_nan() {
                within(
                    &format!("{k}.y_m"),
                    c.y_m,
                    -half_width,
                    half_width,
                    " m (the deck's half width)",
                )?;
            }
            one_of(&format!("{k}.axis"), &c.axis, &["x", "y", "z"])?;
        }
        if let Some(layout) = self.layout(bridge.span_m) {
            if !layout.iter().any(|s| s.id == self.comfort_channel) {
                return bad(
                    "sensors.comfort_channel",
                    format!(
                        "{:?} is not one of the configured sensors",
                        self.comfort_channel
                    ),
                );
            }
        }
        Ok(())
    }
}
