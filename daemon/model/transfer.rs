//! Closed-form transfer functions of the HSI model, eqs. (7)-(12) and (14),
//! evaluated on the imaginary axis s = j 2 pi f. These are the independent
//! oracles the time integrator is tested against.

use super::modal::Mode;
use super::walker::Body;
use std::f64::consts::PI;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Minimal complex number (only what the transfer functions need).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Complex {
    pub re: f64,
    pub im: f64,
}

impl Complex {
    pub const fn new(re: f64, im: f64) -> Self {
        Complex { re, im }
    }
    /// e^{j theta}.
    pub fn cis(theta: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Complex { re: c, im: s }
    }
    pub fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
    pub fn arg(self) -> f64 {
        self.im.atan2(self.re)
    }
    pub fn scale(self, k: f64) -> Self {
        Complex {
            re: self.re * k,
            im: self.im * k,
        }
    }
}

impl Add for Complex {
    type Output = Complex;
    fn add(self, o: Complex) -> Complex {
        Complex::new(self.re + o.re, self.im + o.im)
    }
}
impl Sub for Complex {
    type Output = Complex;
    fn sub(self, o: Complex) -> Complex {
        Complex::new(self.re - o.re, self.im - o.im)
    }
}
impl Mul for Complex {
    type Output = Complex;
    fn mul(self, o: Complex) -> Complex {
        Complex::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}
impl Div for Complex {
    type Output = Complex;
    fn div(self, o: Complex) -> Complex {
        let d = o.re * o.re + o.im * o.im;
        Complex::new(
            (self.re * o.re + self.im * o.im) / d,
            (self.im * o.re - self.re * o.im) / d,
        )
    }
}
impl Neg for Complex {
    type Output = Complex;
    fn neg(self) -> Complex {
        Complex::new(-self.re, -self.im)
    }
}

fn s_of(f_hz: f64) -> Complex {
    Complex::new(0.0, 2.0 * PI * f_hz)
}

/// s^2 + 2 zeta w s + w^2 at s = j 2 pi f.
fn oscillator_den(f_n: f64, zeta: f64, f_hz: f64) -> Complex {
    let s = s_of(f_hz);
    let w = 2.0 * PI * f_n;
    s * s + s.scale(2.0 * zeta * w) + Complex::new(w * w, 0.0)
}

/// Eq. (8): antinode acceleration over the (upward) modal force phi(x) F_h.
pub fn g_s(mode: &Mode, f_hz: f64) -> Complex {
    let s = s_of(f_hz);
    (s * s).scale(1.0 / mode.modal_mass_kg)
        / oscillator_den(mode.frequency_hz, mode.damping_ratio, f_hz)
}

/// Eq. (10): upward contact force on a rigid deck over the actuator force F_a.
pub fn g_h(body: &Body, f_hz: f64) -> Complex {
    let s = s_of(f_hz);
    -(s * s) / oscillator_den(body.frequency_hz, body.damping_ratio, f_hz)
}

/// Eq. (12): downward interaction force over the contact-point acceleration.
pub fn g_hsi(body: &Body, f_hz: f64) -> Complex {
    let s = s_of(f_hz);
    let w = 2.0 * PI * body.frequency_hz;
    (s.scale(2.0 * body.damping_ratio * w) + Complex::new(w * w, 0.0)).scale(body.mass_kg)
        / oscillator_den(body.frequency_hz, body.damping_ratio, f_hz)
}

/// Eq. (7): antinode acceleration over F_a, walker standing at the antinode.
pub fn gh_cl(mode: &Mode, body: &Body, f_hz: f64) -> Complex {
    gh_cl_at(mode, body, 1.0, f_hz)
}

/// Eq. (7) generalised to a walker standing where the mode shape is `phi`:
/// antinode acceleration over F_a = phi G_S G_H / (1 + phi^2 G_S G_HSI).
pub fn gh_cl_at(mode: &Mode, body: &Body, phi: f64, f_hz: f64) -> Complex {
    let gs = g_s(mode, f_hz);
    (gs * g_h(body, f_hz)).scale(phi)
        / (Complex::new(1.0, 0.0) + (gs * g_hsi(body, f_hz)).scale(phi * phi))
}

/// Eq. (14): VDLF_r = GLF_r |G_H(j r 2 pi f_a)|.
pub fn vdlf(body: &Body, glf: &[f64; 4], f_a_hz: f64) -> [f64; 4] {
    std::array::from_fn(|i| glf[i] * g_h(body, (i as f64 + 1.0) * f_a_hz).abs())
}

/// Phase lag (rad, in (-pi, 0)) of G_H at the harmonics, arg G_H(j r 2 pi
/// f_a), added to phi_r in eq. (14). G_H gives the upward contact force,
/// and in this module walking loads count positive down, so the eq. (14)
/// force on the deck is W VDLF_r sin(r theta + phi_r + lag_r + pi); the pi
/// flips the sign of the whole response and nothing else.
pub fn vdlf_phase(body: &Body, f_a_hz: f64) -> [f64; 4] {
    std::array::from_fn(|i| g_h(body, (i as f64 + 1.0) * f_a_hz).arg())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vdlf_eq14_from_rounded_identified_parameters() {
        // Sec. 5.1 / reference-values.md: 0.231, 0.218, 0.112, 0.034 from the
        // rounded parameters (the paper prints 0.229 for r = 1).
        let v = vdlf(&Body::identified(), &[0.107, 0.172, 0.101, 0.032], 1.9);
        let want = [0.231, 0.218, 0.112, 0.034];
        for r in 0..4 {
            assert!((v[r] - want[r]).abs() < 0.0005, "r={} got {}", r + 1, v[r]);
        }
    }

    #[test]
    fn g_h_limits_and_vdlf_phase_is_a_lag() {
        let b = Body::identified();
        // Far above w_h the body is inertial and passes F_a fully: G_H -> -1.
        let hi = g_h(&b, 1000.0);
        assert!((hi.re + 1.0).abs() < 1e-4 && hi.im.abs() < 1e-3);
        assert!(g_h(&b, 1e-4).abs() < 1e-6);
        for p in vdlf_phase(&b, 1.9) {
            assert!(p <= 0.0 && p > -PI);
        }
    }

    #[test]
    fn gh_cl_reduces_to_gs_gh_for_a_massless_body() {
        let m = crate::model::ModalModel::prediction().modes[0].clone();
        let mut b = Body::identified();
        b.mass_kg = 1e-12;
        for f in [2.0, 7.63, 9.0] {
            let d = gh_cl(&m, &b, f) - g_s(&m, f) * g_h(&b, f);
            assert!(d.abs() < 1e-12 * g_s(&m, f).abs());
        }
    }
}
