//! One evaluation of the FE model against the measured targets: the
//! matched modes' frequencies and MACs and the static sag.

use super::modes::{mac, match_modes, MeasuredMode, DEFAULT_MIN_MAC};
use crate::campaign::Sensor;
use crate::fe::{Analysis, FeError, FeModel, FeParams, Workspace};
use crate::model::ModalModel;
use serde::{Deserialize, Serialize};

/// What the model is compared with: measured modes at the sensor points
/// and the static test's sag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Targets {
    /// Sensor ids, in shape order.
    pub sensors: Vec<String>,
    /// (x from the x = 0 support, y across) of each sensor (m).
    pub points: Vec<(f64, f64)>,
    pub modes: Vec<MeasuredMode>,
    /// Measured midspan sag (mm), compared with the model's sag under self
    /// weight plus the test's pressure (see `fe` module docs).
    pub sag_mm: f64,
    /// Where the targets came from (for the reports).
    pub source: String,
}

impl Targets {
    /// A modal model's modes (frequencies; shapes evaluated at the sensors)
    /// and a sag: the configuration's `[[bridge.modes]]` hold the reference
    /// campaign's table 1 frequencies and the measured shapes (bending and
    /// torsion half-waves) at its sensors.
    pub fn from_modal(
        model: &ModalModel,
        sensors: &[Sensor],
        sag_mm: f64,
        source: &str,
    ) -> Targets {
        let sensors: Vec<&Sensor> = sensors
            .iter()
            .filter(|s| s.axis == "z" && s.x_m.is_finite() && s.y_m.is_finite())
            .collect();
        let points: Vec<(f64, f64)> = sensors.iter().map(|s| (s.x_m, s.y_m)).collect();
        let modes = (0..model.modes.len())
            .map(|j| MeasuredMode {
                frequency_hz: model.modes[j].frequency_hz,
                shape: points.iter().map(|&(x, y)| model.phi(j, x, y)).collect(),
            })
            .collect();
        Targets {
            sensors: sensors.iter().map(|s| s.id.clone()).collect(),
            points,
            modes,
            sag_mm,
            source: source.into(),
        }
    }
}

/// The model's responses for one parameter set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Response {
    /// Per measured mode: the matched FE mode's frequency (NaN unmatched).
    pub frequency_hz: Vec<f64>,
    /// Per measured mode: its MAC (NaN unmatched).
    pub mac: Vec<f64>,
    /// Per measured mode: the index of the matched FE mode.
    pub fe_index: Vec<Option<usize>>,
    pub sag_mm: f64,
}

/// Model, targets and analysis settings, shared by the threads.
#[derive(Debug, Clone)]
pub struct Evaluator {
    pub model: FeModel,
    pub targets: Targets,
    /// FE modes computed (more than measured, so that a mode that moves
    /// down the order is still found).
    pub n_modes: usize,
    pub min_mac: f64,
}

impl Evaluator {
    pub fn new(model: FeModel, targets: Targets) -> Evaluator {
        let n_modes = (targets.modes.len() + 3).max(6);
        Evaluator {
            model,
            targets,
            n_modes,
            min_mac: DEFAULT_MIN_MAC,
        }
    }

    /// Analysis and responses for `p` with the clamp slip times `slip`.
    pub fn evaluate(
        &self,
        p: &FeParams,
        slip: f64,
        ws: &mut Workspace,
    ) -> Result<(Response, Analysis), FeError> {
        let a = self.model.analyse_with_slip(p, slip, self.n_modes, ws)?;
        let r = self.responses(&a);
        Ok((r, a))
    }

    pub fn fe_shapes(&self, a: &Analysis) -> Vec<Vec<f64>> {
        a.modes
            .iter()
            .map(|m| self.model.shape_at(m, &self.targets.points))
            .collect()
    }

    pub fn responses(&self, a: &Analysis) -> Response {
        let freqs: Vec<f64> = a.modes.iter().map(|m| m.frequency_hz).collect();
        let shapes = self.fe_shapes(a);
        let idx = match_modes(&freqs, &shapes, &self.targets.modes, self.min_mac);
        let mut frequency_hz = Vec::with_capacity(idx.len());
        let mut macs = Vec::with_capacity(idx.len());
        for (m, j) in self.targets.modes.iter().zip(&idx) {
            match j {
                Some(j) => {
                    frequency_hz.push(freqs[*j]);
                    macs.push(mac(&m.shape, &shapes[*j]));
                }
                None => {
                    frequency_hz.push(f64::NAN);
                    macs.push(f64::NAN);
                }
            }
        }
        Response {
            frequency_hz,
            mac: macs,
            fe_index: idx,
            sag_mm: a.sag_m * 1e3,
        }
    }
}
