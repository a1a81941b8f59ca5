//! Walker models and what drives them: body parameters, harmonic load
//! factors, the actuator weight W_h, the walker's path and step frequency.

use super::{check, ModelError, GRAVITY};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// SDOF body of the MSDA / MSD models (sec. 4.5): m_h, f_h, zeta_h.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub mass_kg: f64,
    pub frequency_hz: f64,
    pub damping_ratio: f64,
}

impl Body {
    /// The identified walker of sec. 4.6: 0.93 x 70.8 kg, 1.88 Hz, 23.4 %.
    pub fn identified() -> Body {
        Body {
            mass_kg: 0.93 * 70.8,
            frequency_hz: 1.88,
            damping_ratio: 0.234,
        }
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        check("body.mass_kg", self.mass_kg, 0.0, true)?;
        check("body.frequency_hz", self.frequency_hz, 0.0, true)?;
        check("body.damping_ratio", self.damping_ratio, 0.0, false)
    }
}

/// Identified GLFs (sec. 4.6).
pub const IDENTIFIED_GLF: [f64; 4] = [0.107, 0.172, 0.101, 0.032];
/// Mean mass of the six test subjects (table 2).
pub const MEAN_SUBJECT_MASS_KG: f64 = 70.8;

/// Four Fourier load factors and their phases: load = W sum_r factor_r
/// sin(r theta + phase_r), theta the step phase (eqs. 5, 11).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Harmonics {
    pub factors: [f64; 4],
    pub phases_rad: [f64; 4],
}

impl Harmonics {
    /// The paper's phases: phi_1 = 0, phi_r = pi/2 for r >= 2 (eq. 5).
    pub fn paper(factors: [f64; 4]) -> Harmonics {
        Harmonics {
            factors,
            phases_rad: [0.0, FRAC_PI_2, FRAC_PI_2, FRAC_PI_2],
        }
    }

    fn validate(&self) -> Result<(), ModelError> {
        for (&f, &p) in self.factors.iter().zip(&self.phases_rad) {
            check("harmonic factor", f.abs(), 0.0, false)?;
            check("harmonic phase", p.abs(), 0.0, false)?;
        }
        Ok(())
    }
}

/// ISO 10137 table 7 (the paper's table 7): vertical DLFs of walking for
/// the first four harmonics. Every harmonic's range in the table is r times
/// 1.2-2.4 Hz, so the table is defined for step frequencies 1.2-2.4 Hz.
pub fn iso10137_dlf(f_a_hz: f64) -> Result<[f64; 4], ModelError> {
    if !(1.2..=2.4).contains(&f_a_hz) {
        return Err(ModelError::IsoRangeExceeded(f_a_hz));
    }
    Ok([0.37 * (f_a_hz - 1.0), 0.10, 0.06, 0.06])
}

/// W_h of eq. (11). The paper does not say which weight multiplies the GLFs
/// (reference-values.md, "Known ambiguities").
///
/// Default used by spanwatch: `Walker`, the walker's full weight. Reasons:
/// eq. (5) defines W_h as "the static weight of a person" and eq. (11) reuses
/// the symbol; load factors (DLF, GLF) are conventionally normalised by body
/// weight; and the 0.93 in m_h = 0.93 x 70.8 kg is the fraction of the body
/// mass that moves as the SDOF mass, not a change of the walker's weight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ActuatorWeight {
    /// W_h = m_h g (body mass of the SDOF model).
    BodyMass,
    /// W_h = total walker mass times g.
    Walker { mass_kg: f64 },
    /// W_h given directly (N).
    Newtons { weight_n: f64 },
}

impl ActuatorWeight {
    pub fn newtons(&self, body: &Body) -> f64 {
        match *self {
            ActuatorWeight::BodyMass => body.mass_kg * GRAVITY,
            ActuatorWeight::Walker { mass_kg } => mass_kg * GRAVITY,
            ActuatorWeight::Newtons { weight_n } => weight_n,
        }
    }

    fn validate(&self) -> Result<(), ModelError> {
        match *self {
            ActuatorWeight::BodyMass => Ok(()),
            ActuatorWeight::Walker { mass_kg } => check("walker mass_kg", mass_kg, 0.0, true),
            ActuatorWeight::Newtons { weight_n } => check("weight_n", weight_n, 0.0, false),
        }
    }
}

/// The three walker models of the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WalkerModel {
    /// Eq. (5): a moving force, W_h sum DLF_r sin(...), no body.
    MovingForce { weight_n: f64, dlf: Harmonics },
    /// Eqs. (10)-(12): body on spring and damper, actuator force F_a (eq. 11)
    /// acting between body and deck.
    Msda {
        body: Body,
        glf: Harmonics,
        weight: ActuatorWeight,
    },
    /// Eq. (14): the same body without actuator, plus a force on the deck
    /// only with VDLF_r = GLF_r |G_H(j r 2 pi f_a)| and phase arg(-G_H) added.
    MsdForce {
        body: Body,
        glf: Harmonics,
        weight: ActuatorWeight,
    },
}

impl WalkerModel {
    /// MF with ISO 10137 DLFs at f_a and W_h = 700 N (sec. 4.4).
    pub fn iso_moving_force(f_a_hz: f64) -> Result<WalkerModel, ModelError> {
        Ok(WalkerModel::MovingForce {
            weight_n: 700.0,
            dlf: Harmonics::paper(iso10137_dlf(f_a_hz)?),
        })
    }

    /// The identified MSDA walker (sec. 4.6), W_h = full weight of a
    /// 70.8 kg walker (the default reading of W_h, see `ActuatorWeight`).
    pub fn identified_msda() -> WalkerModel {
        WalkerModel::Msda {
            body: Body::identified(),
            glf: Harmonics::paper(IDENTIFIED_GLF),
            weight: ActuatorWeight::Walker {
                mass_kg: MEAN_SUBJECT_MASS_KG,
            },
        }
    }

    /// The MSD + external force counterpart of `identified_msda` (sec. 5.1).
    pub fn identified_msd_force() -> WalkerModel {
        WalkerModel::MsdForce {
            body: Body::identified(),
            glf: Harmonics::paper(IDENTIFIED_GLF),
            weight: ActuatorWeight::Walker {
                mass_kg: MEAN_SUBJECT_MASS_KG,
            },
        }
    }

    pub fn body(&self) -> Option<&Body> {
        match self {
            WalkerModel::MovingForce { .. } => None,
            WalkerModel::Msda { body, .. } | WalkerModel::MsdForce { body, .. } => Some(body),
        }
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        match self {
            WalkerModel::MovingForce { weight_n, dlf } => {
                check("weight_n", *weight_n, 0.0, false)?;
                dlf.validate()
            }
            WalkerModel::Msda { body, glf, weight }
            | WalkerModel::MsdForce { body, glf, weight } => {
                body.validate()?;
                glf.validate()?;
                weight.validate()
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Direction {
    /// From x = 0 towards x = L.
    #[serde(rename = "+x")]
    Forward,
    /// From x = L towards x = 0.
    #[serde(rename = "-x")]
    Backward,
}

/// Where the walker is. A crossing starts at t = 0 on the entry support and
/// ends when the walker steps off the far one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Path {
    Crossing {
        speed_mps: f64,
        lane_y_m: f64,
        direction: Direction,
    },
    /// Walking on the spot (speed 0) for `duration_s`, then stepping off.
    Standing { x_m: f64, y_m: f64, duration_s: f64 },
}

/// Step frequency over time; the step phase is 2 pi times its integral.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StepFrequency {
    Constant {
        hz: f64,
    },
    /// Samples at t = i / rate_hz, linearly interpolated, held after the end
    /// (slow wander for `synth`).
    Profile {
        rate_hz: f64,
        hz: Vec<f64>,
    },
}

impl StepFrequency {
    pub fn validate(&self) -> Result<(), ModelError> {
        match self {
            StepFrequency::Constant { hz } => check("step hz", *hz, 0.0, false),
            StepFrequency::Profile { rate_hz, hz } => {
                check("profile rate_hz", *rate_hz, 0.0, true)?;
                if hz.is_empty() {
                    return Err(ModelError::InvalidParameter {
                        name: "profile length",
                        value: 0.0,
                    });
                }
                hz.iter().try_for_each(|&f| check("step hz", f, 0.0, false))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso10137_table7_at_1_9_hz_and_range() {
        let d = iso10137_dlf(1.9).unwrap();
        assert!((d[0] - 0.333).abs() < 1e-12);
        assert_eq!(&d[1..], &[0.10, 0.06, 0.06]);
        assert!(iso10137_dlf(1.1).is_err());
        assert!(iso10137_dlf(2.5).is_err());
        assert!(iso10137_dlf(f64::NAN).is_err());
    }

    #[test]
    fn actuator_weight_readings() {
        let b = Body::identified();
        assert!((ActuatorWeight::BodyMass.newtons(&b) - 645.9).abs() < 0.1);
        assert!((ActuatorWeight::Walker { mass_kg: 70.8 }.newtons(&b) - 694.5).abs() < 0.1);
        let js = serde_json::to_string(&WalkerModel::identified_msda()).unwrap();
        let back: WalkerModel = serde_json::from_str(&js).unwrap();
        assert_eq!(back, WalkerModel::identified_msda());
        let mut bad = WalkerModel::identified_msda();
        if let WalkerModel::Msda { body, .. } = &mut bad {
            body.mass_kg = f64::NAN;
        }
        assert!(bad.validate().is_err());
    }
}
