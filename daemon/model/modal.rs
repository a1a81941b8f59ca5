//! Modal model of the deck: a few modes with shapes defined over the deck
//! plane (x along the span from the x = 0 support, y across, centre line
//! y = 0), mass-normalised through explicit modal masses.

use super::{check, ModelError};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Clear span of the reference bridge (sec. 2).
pub const REFERENCE_SPAN_M: f64 = 9.7;
/// Distance from the centre stringer to an outer stringer (sec. 2).
pub const REFERENCE_HALF_WIDTH_M: f64 = 0.75;

/// Mode shape over the deck, unit amplitude at its largest point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeKind {
    /// phi = sin(n pi x / L), the same across the width.
    Bending { half_waves: u32 },
    /// phi = (y / b) sin(n pi x / L): rigid rotation of the cross-section,
    /// zero on the centre line, unit at y = +b (the outer stringer).
    Torsion { half_waves: u32, half_width_m: f64 },
    /// phi = T(y) sin(n pi x / L) (or its own harmonics along, below)
    /// with the across-the-width factor T
    /// tabulated at `y_m` (ascending; linear between the points, held at
    /// the end values beyond them): a bending mode whose cross-section
    /// does not move as one, e.g. an FE mode where one stringer is softer
    /// (`crate::updating::localise`). Unit where T = 1 (the modal mass
    /// refers to that normalisation).
    Profile {
        half_waves: u32,
        y_m: Vec<f64>,
        transverse: Vec<f64>,
        /// Along the span (1 - a) sin(n pi x / L) + a instead of the sine:
        /// a part that does not vanish at the supports (the deck ends move,
        /// as on soft bearings). 0 = the sine.
        #[serde(default, skip_serializing_if = "is_zero")]
        end_offset: f64,
        /// Along the span sum_h c_h sin(h n pi x / L) (h = 1, 2, ...)
        /// instead of the sine, in that (1 - a) S + a: the FE mode's own
        /// shape along (`update --output`; a torsional FE mode's vertical
        /// part is far leaner than a sine near the supports). Empty = [1],
        /// the sine; at most [`MAX_HARMONICS`].
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        harmonics: Vec<f64>,
    },
}

/// Most harmonics a [`ShapeKind::Profile`] carries along the span.
pub const MAX_HARMONICS: usize = 8;

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl ShapeKind {
    pub fn half_waves(&self) -> u32 {
        match *self {
            ShapeKind::Bending { half_waves }
            | ShapeKind::Torsion { half_waves, .. }
            | ShapeKind::Profile { half_waves, .. } => half_waves,
        }
    }

    /// The across-the-width factor at lane y.
    pub fn transverse(&self, y_m: f64) -> f64 {
        match self {
            ShapeKind::Bending { .. } => 1.0,
            ShapeKind::Torsion { half_width_m, .. } => y_m / half_width_m,
            ShapeKind::Profile {
                y_m: ys,
                transverse,
                ..
            } => {
                let n = ys.len().min(transverse.len());
                if n == 0 {
                    return 0.0;
                }
                if y_m <= ys[0] {
                    return transverse[0];
                }
                for k in 1..n {
                    if y_m <= ys[k] {
                        let t = (y_m - ys[k - 1]) / (ys[k] - ys[k - 1]);
                        return transverse[k - 1] + t * (transverse[k] - transverse[k - 1]);
                    }
                }
                transverse[n - 1]
            }
        }
    }

    /// The along-span shape as (sine weight, constant): (1, 0) but for a
    /// [`ShapeKind::Profile`] with an end offset a, (1 - a, a).
    pub fn along(&self) -> (f64, f64) {
        match self {
            ShapeKind::Profile { end_offset, .. } => (1.0 - end_offset, *end_offset),
            _ => (1.0, 0.0),
        }
    }

    /// The along-span harmonics' coefficients c_h of sin(h n pi x / L),
    /// h = 1, 2, ...: [1] (the sine) but for a [`ShapeKind::Profile`] that
    /// carries its own.
    pub fn harmonics(&self) -> &[f64] {
        match self {
            ShapeKind::Profile { harmonics, .. } if !harmonics.is_empty() => harmonics,
            _ => &[1.0],
        }
    }

    /// phi(x, y); zero off the span because the deck ends on its supports.
    pub fn value(&self, span_m: f64, x_m: f64, y_m: f64) -> f64 {
        if !(0.0..=span_m).contains(&x_m) {
            return 0.0;
        }
        let (w, a) = self.along();
        let arg = self.half_waves() as f64 * PI * x_m / span_m;
        let c = self.harmonics();
        let s = c[1..]
            .iter()
            .enumerate()
            .fold(c[0] * arg.sin(), |acc, (h, ch)| {
                acc + ch * ((h + 2) as f64 * arg).sin()
            });
        self.transverse(y_m) * (w * s + a)
    }

    /// d phi / dx, needed for the convective part of the contact velocity.
    pub fn slope_x(&self, span_m: f64, x_m: f64, y_m: f64) -> f64 {
        if !(0.0..=span_m).contains(&x_m) {
            return 0.0;
        }
        let k = self.half_waves() as f64 * PI / span_m;
        let c = self.harmonics();
        let d = c[1..]
            .iter()
            .enumerate()
            .fold(c[0] * k * (k * x_m).cos(), |acc, (h, ch)| {
                let kh = (h + 2) as f64 * k;
                acc + ch * kh * (kh * x_m).cos()
            });
        self.transverse(y_m) * self.along().0 * d
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        let n = self.half_waves();
        if n == 0 {
            return Err(ModelError::InvalidParameter {
                name: "half_waves",
                value: 0.0,
            });
        }
        match self {
            ShapeKind::Torsion { half_width_m, .. } => {
                check("half_width_m", *half_width_m, 0.0, true)?;
            }
            ShapeKind::Profile {
                y_m,
                transverse,
                end_offset,
                harmonics,
                ..
            } => {
                let bad = !(0.0..1.0).contains(end_offset)
                    || harmonics.len() > MAX_HARMONICS
                    || harmonics.iter().any(|v| !v.is_finite())
                    || y_m.is_empty()
                    || y_m.len() != transverse.len()
                    || y_m
                        .windows(2)
                        .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
                    || y_m.iter().chain(transverse).any(|v| !v.is_finite());
                if bad {
                    return Err(ModelError::InvalidParameter {
                        name: "transverse profile",
                        value: y_m.len() as f64,
                    });
                }
            }
            ShapeKind::Bending { .. } => {}
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mode {
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    /// Modal mass for the shape as normalised by `shape` (unit peak).
    pub modal_mass_kg: f64,
    pub shape: ShapeKind,
}

impl Mode {
    pub fn omega(&self) -> f64 {
        2.0 * PI * self.frequency_hz
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModalModel {
    pub span_m: f64,
    pub modes: Vec<Mode>,
}

impl ModalModel {
    /// The reference bridge with the OMA frequencies and damping (table 1).
    ///
    /// Modal masses: mode 1 is the paper's 405 kg (sec. 4.6). The paper gives
    /// none for modes 2-3, so they are estimated for the torsional shape
    /// (y/b) sin(pi x/L) from the cross-section: GFRP (1760 kg/m^3, table 6)
    /// I 300x150x15 centre stringer 15.0 kg/m on the axis, two U 300x90x15
    /// outer stringers 11.9 kg/m each at y = +-b, and the remaining
    /// 80 - 38.8 = 41.2 kg/m spread uniformly over the 1.5 m width
    /// (mean (y/b)^2 = 1/3). Polar term I_p/b^2 = 2*11.9 + 41.2/3 = 37.5 kg/m,
    /// times the integral of sin^2 over the span, L/2: 182 kg.
    /// Mode 3 ("high torsional - low lateral", table 1) is taken as that pure
    /// first torsion mode (one half-wave: a simply supported deck's first
    /// torsion mode has the same x-shape as its first bending mode), 182 kg.
    /// Mode 2 ("low torsional - high lateral") carries lateral kinetic energy
    /// that vertical sensors do not see; assuming a deck lateral amplitude
    /// equal to the outer-stringer vertical amplitude adds 80 kg/m * L/2 =
    /// 388 kg: 570 kg. Both are estimates (documented guesses); they only
    /// matter for walkers off the centre line and off-axis sensors.
    pub fn reference() -> ModalModel {
        let torsion = ShapeKind::Torsion {
            half_waves: 1,
            half_width_m: REFERENCE_HALF_WIDTH_M,
        };
        ModalModel {
            span_m: REFERENCE_SPAN_M,
            modes: vec![
                Mode {
                    frequency_hz: 7.66,
                    damping_ratio: 0.014,
                    modal_mass_kg: 405.0,
                    shape: ShapeKind::Bending { half_waves: 1 },
                },
                Mode {
                    frequency_hz: 10.96,
                    damping_ratio: 0.013,
                    modal_mass_kg: 570.0,
                    shape: torsion.clone(),
                },
                Mode {
                    frequency_hz: 15.01,
                    damping_ratio: 0.010,
                    modal_mass_kg: 182.0,
                    shape: torsion,
                },
            ],
        }
    }

    /// The single-mode model used for identification and prediction
    /// (sec. 4.6): 405 kg, 7.63 Hz (updated FEM), 1.55 % (free decay).
    pub fn prediction() -> ModalModel {
        ModalModel {
            span_m: REFERENCE_SPAN_M,
            modes: vec![Mode {
                frequency_hz: 7.63,
                damping_ratio: 0.0155,
                modal_mass_kg: 405.0,
                shape: ShapeKind::Bending { half_waves: 1 },
            }],
        }
    }

    /// phi_j(x, y).
    pub fn phi(&self, j: usize, x_m: f64, y_m: f64) -> f64 {
        self.modes
            .get(j)
            .map_or(0.0, |m| m.shape.value(self.span_m, x_m, y_m))
    }

    pub fn validate(&self) -> Result<(), ModelError> {
        check("span_m", self.span_m, 0.0, true)?;
        for m in &self.modes {
            check("frequency_hz", m.frequency_hz, 0.0, true)?;
            check("damping_ratio", m.damping_ratio, 0.0, false)?;
            check("modal_mass_kg", m.modal_mass_kg, 0.0, true)?;
            m.shape.validate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_shape_interpolates_across_and_refuses_bad_tables() {
        let s = ShapeKind::Profile {
            half_waves: 1,
            y_m: vec![-0.75, 0.0, 0.75],
            transverse: vec![1.2, 1.0, 0.9],
            end_offset: 0.0,
            harmonics: vec![],
        };
        assert!(s.validate().is_ok());
        assert!((s.transverse(-0.375) - 1.1).abs() < 1e-12);
        assert!((s.transverse(0.75) - 0.9).abs() < 1e-12);
        assert_eq!(s.transverse(-2.0), 1.2);
        assert_eq!(s.transverse(2.0), 0.9);
        let v = s.value(9.7, 4.85, 0.375);
        assert!((v - 0.95).abs() < 1e-12, "{v}");
        // An end offset: the ends move, midspan stays unit, the slope
        // shrinks with the sine's weight.
        let e = ShapeKind::Profile {
            half_waves: 1,
            y_m: vec![0.0],
            transverse: vec![1.0],
            end_offset: 0.1,
            harmonics: vec![],
        };
        assert!(e.validate().is_ok());
        assert!((e.value(9.7, 0.0, 0.0) - 0.1).abs() < 1e-12);
        assert!((e.value(9.7, 4.85, 0.0) - 1.0).abs() < 1e-12);
        let k = PI / 9.7;
        assert!((e.slope_x(9.7, 0.0, 0.0) - 0.9 * k).abs() < 1e-12);
        let mut bad = e.clone();
        if let ShapeKind::Profile { end_offset, .. } = &mut bad {
            *end_offset = 1.0;
        }
        assert!(bad.validate().is_err());
        // Harmonics along: sin + 0.2 sin 3: unit at midspan is 1 - 0.2,
        // the slope against a central difference; [1] is the sine.
        let h = ShapeKind::Profile {
            half_waves: 1,
            y_m: vec![0.0],
            transverse: vec![1.0],
            end_offset: 0.0,
            harmonics: vec![1.0, 0.0, 0.2],
        };
        assert!(h.validate().is_ok());
        assert!((h.value(9.7, 4.85, 0.0) - 0.8).abs() < 1e-12);
        let x = 2.0;
        let want = (PI * x / 9.7).sin() + 0.2 * (3.0 * PI * x / 9.7).sin();
        assert!((h.value(9.7, x, 0.0) - want).abs() < 1e-12);
        let d = (h.value(9.7, x + 1e-6, 0.0) - h.value(9.7, x - 1e-6, 0.0)) / 2e-6;
        assert!((h.slope_x(9.7, x, 0.0) - d).abs() < 1e-6);
        let sine = ShapeKind::Bending { half_waves: 1 };
        let mut one = h.clone();
        if let ShapeKind::Profile { harmonics, .. } = &mut one {
            *harmonics = vec![1.0];
        }
        assert_eq!(one.value(9.7, x, 0.0), sine.value(9.7, x, 0.0));
        let mut many = h.clone();
        if let ShapeKind::Profile { harmonics, .. } = &mut many {
            *harmonics = vec![1.0; MAX_HARMONICS + 1];
        }
        assert!(many.validate().is_err());
        for (y, t) in [
            (vec![0.0, 0.0], vec![1.0, 1.0]),
            (vec![0.0], vec![1.0, 1.0]),
            (vec![], vec![]),
            (vec![0.0, 1.0], vec![1.0, f64::NAN]),
        ] {
            let bad = ShapeKind::Profile {
                half_waves: 1,
                y_m: y,
                transverse: t,
                end_offset: 0.0,
                harmonics: vec![],
            };
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn shapes_unit_at_antinode_torsion_zero_on_centre_line() {
        let m = ModalModel::reference();
        let l = m.span_m;
        assert!((m.phi(0, l / 2.0, 0.3) - 1.0).abs() < 1e-12);
        assert!((m.phi(1, l / 2.0, 0.75) - 1.0).abs() < 1e-12);
        assert!((m.phi(2, l / 2.0, -0.75) + 1.0).abs() < 1e-12);
        for x in [1.0, 4.85, 8.0] {
            assert_eq!(m.phi(1, x, 0.0), 0.0);
            assert_eq!(m.phi(2, x, 0.0), 0.0);
        }
        assert_eq!(m.phi(0, -0.1, 0.0), 0.0);
        assert_eq!(m.phi(0, l + 0.1, 0.0), 0.0);
        // Slope against a central difference.
        let s = ShapeKind::Bending { half_waves: 2 };
        let d = (s.value(l, 3.0 + 1e-6, 0.0) - s.value(l, 3.0 - 1e-6, 0.0)) / 2e-6;
        assert!((s.slope_x(l, 3.0, 0.0) - d).abs() < 1e-6);
    }

    #[test]
    fn modal_model_serde_round_trip_and_validation() {
        let m = ModalModel::reference();
        let js = serde_json::to_string(&m).unwrap();
        assert!(js.contains("\"kind\":\"torsion\""));
        let back: ModalModel = serde_json::from_str(&js).unwrap();
        assert_eq!(back, m);
        assert!(m.validate().is_ok());
        let mut bad = m.clone();
        bad.modes[0].modal_mass_kg = -1.0;
        assert!(bad.validate().is_err());
        bad = m;
        bad.modes[1].shape = ShapeKind::Bending { half_waves: 0 };
        assert!(bad.validate().is_err());
    }
}
