//! `[walker]`: the embedded walker (HSI) model predictions use.

use super::check::{bad, one_of, positive_up_to, Check};
use crate::model::{ActuatorWeight, Body, Harmonics, WalkerModel};
use serde::{Deserialize, Serialize};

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
    pub fn msda(&self, mass_kg: f64) -> WalkerModel {
        let (body, glf, weight) = self.parts(mass_kg);
        WalkerModel::Msda { body, glf, weight }
    }

    /// The same walker as an MSD body plus external force (eq. 14).
    pub fn msd_force(&self, mass_kg: f64) -> WalkerModel {
        let (body, glf, weight) = self.parts(mass_kg);
        WalkerModel::MsdForce { body, glf, weight }
    }

    fn parts(&self, mass_kg: f64) -> (Body, Harmonics, ActuatorWeight) {
        let body = Body {
            mass_kg: self.body_mass_factor * mass_kg,
            frequency_hz: self.frequency_hz,
            damping_ratio: self.damping_ratio,
        };
        let weight = if self.actuator_weight == "body" {
            ActuatorWeight::BodyMass
        } else {
            ActuatorWeight::Walker { mass_kg }
        };
        (body, Harmonics::paper(self.glf), weight)
    }

    pub(super) fn check(&self) -> Check {
        if !(self.body_mass_factor > 0.0 && self.body_mass_factor <= 1.0) {
            return bad(
                "walker.body_mass_factor",
                format!("must be in (0, 1], got {}", self.body_mass_factor),
            );
        }
        positive_up_to("walker.frequency_hz", self.frequency_hz, 20.0, " Hz")?;
        if !(self.damping_ratio > 0.0 && self.damping_ratio < 2.0) {
            return bad(
                "walker.damping_ratio",
                format!(
                    "is a ratio in (0, 2) (23.4 % is 0.234), got {}",
                    self.damping_ratio
                ),
            );
        }
        if self
            .glf
            .iter()
            .any(|g| !(g.is_finite() && *g >= 0.0 && *g < 2.0))
        {
            return bad(
                "walker.glf",
                format!("load factors must be in [0, 2), got {:?}", self.glf),
            );
        }
        one_of(
            "walker.actuator_weight",
            &self.actuator_weight,
            &["walker", "body"],
        )
    }
}
