//! The design check for crowds of the HIVOSS guideline ("Design of
//! footbridges", RFS2-CT-2007-00033, 2008, sec. 4 and appendix; Setra 2006
//! has the same load model): a traffic class sets a pedestrian density, the
//! crowd is replaced by `n'` synchronised pedestrians per square metre, each
//! applying `P cos(2 pi f t)` at the mode's frequency, weighted by the
//! reduction factor `psi(f)` that says how likely a step frequency (or its
//! second harmonic) meets `f`. The steady resonant acceleration of each
//! mode, at its shape's peak, is
//!
//! ```text
//! a = P n' psi * integral(|phi| dA) / (2 zeta M)
//! ```
//!
//! with the load's sign following the mode shape over the deck (the guide's
//! "in the direction of the mode shape"), `phi` normalised to unit peak and
//! `M` the modal mass for that normalisation. Vertical only: spanwatch's
//! modes and sensors are vertical.
//!
//! The guide's load has no harmonic above the second (psi = 0 above
//! 4.6 Hz): a deck whose modes are all above that passes it whatever the
//! crowd, which is exactly the seed paper's bridge, set swinging by the
//! 4th harmonic of one walker.

use super::modal::ModalModel;
use serde::Serialize;

/// Amplitude of one pedestrian's vertical force in the guide's load model (N).
pub const P_VERTICAL_N: f64 = 280.0;

/// The guide's traffic classes and their densities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, PartialOrd, Ord)]
pub enum TrafficClass {
    /// Very weak: a group of 15 pedestrians on the deck.
    TC1,
    /// Weak: 0.2 P/m².
    TC2,
    /// Dense: 0.5 P/m².
    TC3,
    /// Very dense: 1.0 P/m².
    TC4,
    /// Exceptionally dense: 1.5 P/m².
    TC5,
}

impl TrafficClass {
    pub const ALL: [TrafficClass; 5] = [
        TrafficClass::TC1,
        TrafficClass::TC2,
        TrafficClass::TC3,
        TrafficClass::TC4,
        TrafficClass::TC5,
    ];

    /// Pedestrians per square metre on a deck of `area_m2`.
    pub fn density(self, area_m2: f64) -> f64 {
        match self {
            TrafficClass::TC1 => 15.0 / area_m2,
            TrafficClass::TC2 => 0.2,
            TrafficClass::TC3 => 0.5,
            TrafficClass::TC4 => 1.0,
            TrafficClass::TC5 => 1.5,
        }
    }

    /// The class of `walkers` on a deck of `area_m2`: up to the guide's
    /// group of 15 it is TC1; above, the least dense class at or above their
    /// density (TC5 beyond 1.5 P/m²).
    pub fn of_walkers(walkers: usize, area_m2: f64) -> TrafficClass {
        if walkers <= 15 {
            return TrafficClass::TC1;
        }
        let d = walkers as f64 / area_m2;
        Self::ALL[1..]
            .iter()
            .copied()
            .find(|c| c.density(area_m2) >= d)
            .unwrap_or(TrafficClass::TC5)
    }

    pub fn name(self) -> &'static str {
        match self {
            TrafficClass::TC1 => "TC1",
            TrafficClass::TC2 => "TC2",
            TrafficClass::TC3 => "TC3",
            TrafficClass::TC4 => "TC4",
            TrafficClass::TC5 => "TC5",
        }
    }

    pub fn parse(s: &str) -> Option<TrafficClass> {
        Self::ALL
            .into_iter()
            .find(|c| format!("{c:?}").eq_ignore_ascii_case(s))
    }
}

/// The reduction factor for vertical loads: the step frequencies 1.25 to
/// 2.3 Hz, and their second harmonic 2.5 to 4.6 Hz at a quarter, linear
/// ramps between the plateaus.
pub fn psi_vertical(f_hz: f64) -> f64 {
    let ramp = |x: f64, x0: f64, x1: f64| ((x - x0) / (x1 - x0)).clamp(0.0, 1.0);
    if f_hz < 2.4 {
        ramp(f_hz, 1.25, 1.7).min(1.0 - ramp(f_hz, 2.1, 2.3))
    } else {
        0.25 * ramp(f_hz, 2.5, 3.4).min(1.0 - ramp(f_hz, 4.2, 4.6))
    }
}

/// Pedestrians `n` on the deck and the equivalent number of synchronised
/// pedestrians per square metre `n'`: `10.8 sqrt(zeta n) / S` below
/// 1 P/m², `1.85 sqrt(n) / S` from 1 P/m².
pub fn equivalent_pedestrians(density: f64, area_m2: f64, zeta: f64) -> (f64, f64) {
    let n = density * area_m2;
    let n_eq = if density < 1.0 {
        10.8 * (zeta * n).sqrt() / area_m2
    } else {
        1.85 * n.sqrt() / area_m2
    };
    (n, n_eq)
}

/// One mode under one crowd.
#[derive(Debug, Clone, Serialize)]
pub struct CrowdMode {
    pub mode: usize,
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub psi: f64,
    /// Synchronised pedestrians per m².
    pub n_eq_per_m2: f64,
    /// `P n' psi`, N/m².
    pub load_n_per_m2: f64,
    /// The steady resonant acceleration at the shape's peak, m/s².
    pub accel_mps2: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct CrowdCheck {
    pub density_per_m2: f64,
    pub pedestrians: f64,
    pub modes: Vec<CrowdMode>,
    /// The largest of the modes' accelerations.
    pub accel_mps2: f64,
}

/// `integral(|phi_j| dA)` over the deck `[0, L] x [-w/2, w/2]` (midpoint
/// rule; exact to 1e-5 relative for a sine on 400 x 40 cells).
pub fn abs_shape_integral(m: &ModalModel, j: usize, width_m: f64) -> f64 {
    let (nx, ny) = (400, 40);
    let (dx, dy) = (m.span_m / nx as f64, width_m / ny as f64);
    let mut s = 0.0;
    for ix in 0..nx {
        let x = (ix as f64 + 0.5) * dx;
        for iy in 0..ny {
            let y = -width_m / 2.0 + (iy as f64 + 0.5) * dy;
            s += m.phi(j, x, y).abs();
        }
    }
    s * dx * dy
}

/// The guide's check of every mode of `m` for a crowd of `density` P/m² on
/// a deck `width_m` wide.
pub fn crowd_check(m: &ModalModel, width_m: f64, density: f64) -> CrowdCheck {
    let area = m.span_m * width_m;
    let mut modes = Vec::with_capacity(m.modes.len());
    let mut n = 0.0;
    for (j, md) in m.modes.iter().enumerate() {
        let (pedestrians, n_eq) = equivalent_pedestrians(density, area, md.damping_ratio);
        n = pedestrians;
        let psi = psi_vertical(md.frequency_hz);
        let load = P_VERTICAL_N * n_eq * psi;
        let accel = if load > 0.0 {
            load * abs_shape_integral(m, j, width_m) / (2.0 * md.damping_ratio * md.modal_mass_kg)
        } else {
            0.0
        };
        modes.push(CrowdMode {
            mode: j + 1,
            frequency_hz: md.frequency_hz,
            damping_ratio: md.damping_ratio,
            psi,
            n_eq_per_m2: n_eq,
            load_n_per_m2: load,
            accel_mps2: accel,
        });
    }
    let accel = modes.iter().map(|c| c.accel_mps2).fold(0.0, f64::max);
    CrowdCheck {
        density_per_m2: density,
        pedestrians: n,
        modes,
        accel_mps2: accel,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::modal::{Mode, ShapeKind};

    fn beam(f: f64, zeta: f64, span: f64, mass_per_m: f64) -> ModalModel {
        ModalModel {
            span_m: span,
            modes: vec![Mode {
                frequency_hz: f,
                damping_ratio: zeta,
                modal_mass_kg: mass_per_m * span / 2.0,
                shape: ShapeKind::Bending { half_waves: 1 },
            }],
        }
    }

    #[test]
    fn the_reduction_factor_follows_the_guides_plateaus_and_ramps() {
        for (f, want) in [
            (1.0, 0.0),
            (1.25, 0.0),
            (1.475, 0.5),
            (1.7, 1.0),
            (1.9, 1.0),
            (2.1, 1.0),
            (2.2, 0.5),
            (2.3, 0.0),
            (2.45, 0.0),
            (2.95, 0.125),
            (3.8, 0.25),
            (4.4, 0.125),
            (4.6, 0.0),
            (7.66, 0.0),
        ] {
            assert!(
                (psi_vertical(f) - want).abs() < 1e-12,
                "psi({f}) = {}",
                psi_vertical(f)
            );
        }
    }

    #[test]
    fn equivalent_pedestrians_switch_formula_at_one_per_square_metre() {
        // 50 m x 3 m deck, 1 % damping.
        let s = 150.0;
        let (n, ne) = equivalent_pedestrians(0.5, s, 0.01);
        assert!((n - 75.0).abs() < 1e-12);
        assert!((ne - 10.8 * (0.75f64).sqrt() / 150.0).abs() < 1e-15);
        let (n, ne) = equivalent_pedestrians(1.5, s, 0.01);
        assert!((n - 225.0).abs() < 1e-12);
        assert!((ne - 1.85 * 15.0 / 150.0).abs() < 1e-15);
        assert!((TrafficClass::TC1.density(s) - 0.1).abs() < 1e-15);
        assert_eq!(TrafficClass::parse("tc3"), Some(TrafficClass::TC3));
        assert_eq!(TrafficClass::parse("TC6"), None);
    }

    #[test]
    fn the_shape_integral_of_a_sine_is_2_l_w_over_pi() {
        let m = beam(2.0, 0.01, 50.0, 2000.0);
        let want = 2.0 * 50.0 * 3.0 / std::f64::consts::PI;
        let got = abs_shape_integral(&m, 0, 3.0);
        assert!((got / want - 1.0).abs() < 1e-5, "{got} vs {want}");
    }

    /// The closed form against the steady state of the modal equation
    /// integrated in time: the generalized force `P n' psi integral(|phi|)`
    /// at resonance on the SDOF of mass M and damping zeta.
    #[test]
    fn the_crowd_acceleration_is_the_modal_sdofs_steady_resonance() {
        let m = beam(1.9, 0.01, 50.0, 2000.0);
        let c = crowd_check(&m, 3.0, 0.5);
        let md = &m.modes[0];
        let f0 = c.modes[0].load_n_per_m2 * abs_shape_integral(&m, 0, 3.0);
        let w = md.omega();
        let (mut q, mut v) = (0.0f64, 0.0f64);
        let dt = 1.0 / (200.0 * md.frequency_hz);
        let mut peak = 0.0f64;
        let acc = |t: f64, q: f64, v: f64| {
            f0 / md.modal_mass_kg * (w * t).cos() - 2.0 * md.damping_ratio * w * v - w * w * q
        };
        let steps = (300.0 / dt) as usize; // 300 s: 36 time constants
        for k in 0..steps {
            let t = k as f64 * dt;
            // RK4
            let (k1q, k1v) = (v, acc(t, q, v));
            let (k2q, k2v) = (
                v + 0.5 * dt * k1v,
                acc(t + 0.5 * dt, q + 0.5 * dt * k1q, v + 0.5 * dt * k1v),
            );
            let (k3q, k3v) = (
                v + 0.5 * dt * k2v,
                acc(t + 0.5 * dt, q + 0.5 * dt * k2q, v + 0.5 * dt * k2v),
            );
            let (k4q, k4v) = (v + dt * k3v, acc(t + dt, q + dt * k3q, v + dt * k3v));
            q += dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
            v += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            if t > 250.0 {
                peak = peak.max(acc(t + dt, q, v).abs());
            }
        }
        assert!(
            (peak / c.accel_mps2 - 1.0).abs() < 0.01,
            "time integration {peak} vs closed form {}",
            c.accel_mps2
        );
        // A hand figure: 280 N x 0.06235 /m² = 17.46 N/m² on 95.49 m² of
        // |sine|, over 2 x 0.01 x 50 000 kg: 1.667 m/s².
        assert!((c.accel_mps2 - 1.667).abs() < 0.002, "{}", c.accel_mps2);
    }

    #[test]
    fn walkers_on_the_deck_take_the_class_of_their_density() {
        use TrafficClass::*;
        // The reference deck, 9.7 m x 1.5 m: up to the guide's group of 15
        // it is TC1; 16 walkers are 1.10 P/m², past TC4's 1.0.
        let a = 9.7 * 1.5;
        assert_eq!(TrafficClass::of_walkers(1, a), TC1);
        assert_eq!(TrafficClass::of_walkers(15, a), TC1);
        assert_eq!(TrafficClass::of_walkers(16, a), TC5);
        // A 100 m x 4 m deck: 60 walkers 0.15 P/m² (TC2), 200 0.5 (TC3),
        // 201 just above (TC4), 1000 2.5 (beyond TC5's 1.5: TC5).
        let a = 400.0;
        assert_eq!(TrafficClass::of_walkers(60, a), TC2);
        assert_eq!(TrafficClass::of_walkers(200, a), TC3);
        assert_eq!(TrafficClass::of_walkers(201, a), TC4);
        assert_eq!(TrafficClass::of_walkers(1000, a), TC5);
        for c in TrafficClass::ALL {
            assert_eq!(TrafficClass::parse(c.name()), Some(c));
        }
    }

    #[test]
    fn the_reference_bridge_passes_the_guide_at_every_density() {
        let m = ModalModel::reference();
        for tc in TrafficClass::ALL {
            let c = crowd_check(&m, 1.5, tc.density(m.span_m * 1.5));
            assert_eq!(c.accel_mps2, 0.0, "{tc:?}");
            assert!(c.modes.iter().all(|x| x.psi == 0.0));
        }
        // Lowered to a step frequency, the same deck is far beyond CL4.
        let mut m2 = m.clone();
        m2.modes[0].frequency_hz = 1.9;
        let c = crowd_check(&m2, 1.5, TrafficClass::TC3.density(14.55));
        assert!(c.accel_mps2 > 2.5, "{}", c.accel_mps2);
    }
}
