//! Time integration of the deck + walker system.
//!
//! Unknowns: modal coordinates q_j (n modes) and the body displacement z,
//! with their velocities (2n + 2 first-order states). Equations (up positive,
//! see the module root for the sign convention):
//!
//! ```text
//! u   = sum_j phi_j(x(t), y) q_j                 contact-point displacement
//! u'  = sum_j phi_j q_j' + x'(t) d phi_j/dx q_j  (total derivative: the foot moves)
//! S   = k_h (z - u) + c_h (z' - u')              spring + damper tension
//! m_h z'' = a F(t) - S                           a = 1 MSDA (actuator), 0 MSD
//! P   = S - F(t)                                 upward force on the deck
//! M_j (q_j'' + 2 zeta_j w_j q_j' + w_j^2 q_j) = phi_j P
//! ```
//!
//! The moving force model is the same with k_h = c_h = 1/m_h = 0. After the
//! walker steps off, phi = 0 and F = 0: the body decouples and the deck decays
//! freely. Standing, rigid deck: P / F_a = G_H (eq. 10); at midspan the
//! acceleration over F_a is GH_CL (eq. 7) - this is what the tests check.
//!
//! Scheme: classical RK4 on the full state, step h = 1 / (output rate x
//! substeps). The time-varying coupling phi_j(x(t)) and the load are
//! evaluated exactly at t, t + h/2 and t + h by complex rotation recurrences
//! (sin(n pi x/L) and the step phase e^{j theta}; harmonics by powers), so a
//! constant-step-frequency run makes no transcendental call per step. A
//! step-frequency profile costs one sin_cos per half step. RK4 is 4th order
//! (measured in `rk4_convergence_order_is_four`); the output sample's
//! acceleration is the RK4 first stage, i.e. the exact right-hand side at the
//! sampled state, so it needs no differentiation of the output.

use super::modal::ModalModel;
use super::transfer::{g_h, Complex};
use super::walker::{Direction, Path, StepFrequency, WalkerModel};
use super::ModelError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Largest number of modes the integrator is instantiated for.
pub const MAX_MODES: usize = 6;
const MAX_SAMPLES: f64 = 1e8;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorPoint {
    pub x_m: f64,
    pub y_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    pub output_rate_hz: f64,
    /// Integration steps per output sample (>= 1).
    pub substeps: u32,
    /// Free-decay time simulated after the walker steps off (s).
    pub tail_s: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { output_rate_hz: 5120.0, substeps: 1, tail_s: 2.0 }
    }
}

/// Output of a run: sample k is at t = k / sample_rate_hz, t = 0 at entry.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Prediction {
    pub sample_rate_hz: f64,
    /// Vertical acceleration (m/s^2, up), `accel[sensor][sample]`.
    pub accel: Vec<Vec<f64>>,
    /// Walker position along the span, held at the exit support after exit.
    pub walker_x_m: Vec<f64>,
    /// Upward force of the walker on the deck at the contact point (N).
    pub deck_force_n: Vec<f64>,
    /// Time the walker steps off (s).
    pub exit_s: f64,
}

/// Pure prediction of the deck response to one walker.
pub fn predict(
    model: &ModalModel,
    walker: &WalkerModel,
    step: &StepFrequency,
    path: &Path,
    sensors: &[SensorPoint],
    cfg: &SimConfig,
) -> Result<Prediction, ModelError> {
    let mut out = Prediction::default();
    Simulator::new().run(model, walker, step, path, sensors, cfg, &mut out)?;
    Ok(out)
}

/// Reusable workspace: keep one per thread and call `run` repeatedly; with
/// unchanged sizes a run allocates nothing.
#[derive(Debug, Default, Clone)]
pub struct Simulator {
    sensor_phi: Vec<f64>,
    profile_phase: Vec<f64>,
}

/// Everything the inner loop needs, precomputed.
struct Setup<const N: usize> {
    om2: [f64; N],
    c2: [f64; N],
    inv_m: [f64; N],
    kh: f64,
    ch: f64,
    inv_mh: f64,
    act: f64,
}

type Init<const N: usize> = ([f64; N], [f64; N], f64, f64);

/// Produces phi, x' dphi/dx and the load at successive half steps.
struct Driver<'a, const N: usize> {
    hh: f64,
    i2: u64,
    t_exit: f64,
    amp: [f64; N],
    /// amp x x'(t) n pi / L: turns the rotor's cosine into x' dphi/dx.
    damp: [f64; N],
    rot: [Complex; N],
    drot: [Complex; N],
    /// Base rotor e^{j theta} and its half-step increment (constant f_a).
    z: Complex,
    dz: Complex,
    coef: [Complex; 4],
    phase: PhaseSrc<'a>,
}

enum PhaseSrc<'a> {
    Constant,
    Profile { rate: f64, f: &'a [f64], cum: &'a [f64], msd: Option<MsdCoef> },
}

/// What is needed to recompute the eq. (14) coefficients at the
/// instantaneous step frequency.
struct MsdCoef {
    body: super::walker::Body,
    base: [Complex; 4],
}

struct Point<const N: usize> {
    phi: [f64; N],
    dphi: [f64; N],
    f: f64,
}

fn msd_coefs(body: &super::walker::Body, base: &[Complex; 4], f_hz: f64) -> [Complex; 4] {
    std::array::from_fn(|r| base[r] * (-g_h(body, (r as f64 + 1.0) * f_hz)))
}

fn profile_phase_at(rate: f64, f: &[f64], cum: &[f64], t: f64) -> (f64, f64) {
    let pos = t * rate;
    let last = f.len() - 1;
    let i = (pos.floor() as usize).min(last);
    let tau = t - i as f64 / rate;
    if i == last {
        return (cum[last] + 2.0 * PI * f[last] * tau, f[last]);
    }
    let slope = (f[i + 1] - f[i]) * rate;
    (cum[i] + 2.0 * PI * (f[i] * tau + 0.5 * slope * tau * tau), f[i] + slope * tau)
}

impl<const N: usize> Driver<'_, N> {
    #[inline(always)]
    fn point(&mut self) -> Point<N> {
        let t = self.i2 as f64 * self.hh;
        let on = if t <= self.t_exit { 1.0 } else { 0.0 };
        let mut p = Point { phi: [0.0; N], dphi: [0.0; N], f: 0.0 };
        for j in 0..N {
            p.phi[j] = on * self.amp[j] * self.rot[j].im;
            p.dphi[j] = on * self.damp[j] * self.rot[j].re;
        }
        let z = match &self.phase {
            PhaseSrc::Constant => self.z,
            PhaseSrc::Profile { rate, f, cum, msd } => {
                let (th, fi) = profile_phase_at(*rate, f, cum, t);
                if let Some(m) = msd {
                    self.coef = msd_coefs(&m.body, &m.base, fi);
                }
                Complex::cis(th)
            }
        };
        let z2 = z * z;
        let z3 = z2 * z;
        let z4 = z2 * z2;
        let c = &self.coef;
        let load = c[0].re * z.im + c[0].im * z.re + c[1].re * z2.im + c[1].im * z2.re + c[2].re * z3.im
            + c[2].im * z3.re
            + c[3].re * z4.im
            + c[3].im * z4.re;
        p.f = on * load;
        p
    }

    #[inline(always)]
    fn advance(&mut self) -> Point<N> {
        self.i2 += 1;
        for j in 0..N {
            self.rot[j] = self.rot[j] * self.drot[j];
        }
        self.z = self.z * self.dz;
        self.point()
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn deriv<const N: usize>(
    s: &Setup<N>,
    p: &Point<N>,
    q: &[f64; N],
    v: &[f64; N],
    z: f64,
    w: f64,
    a: &mut [f64; N],
) -> (f64, f64) {
    let mut u = 0.0;
    let mut ud = 0.0;
    for j in 0..N {
        u += p.phi[j] * q[j];
        ud += p.phi[j] * v[j] + p.dphi[j] * q[j];
    }
    let spring = s.kh * (z - u) + s.ch * (w - ud);
    let zdd = (s.act * p.f - spring) * s.inv_mh;
    let force = spring - p.f;
    for j in 0..N {
        a[j] = p.phi[j] * force * s.inv_m[j] - s.c2[j] * v[j] - s.om2[j] * q[j];
    }
    (zdd, force)
}

/// Observer of the state at output samples (tests use it for energy).
trait Observe<const N: usize> {
    fn see(&mut self, k: usize, q: &[f64; N], v: &[f64; N], z: f64, w: f64);
}
struct NoObserver;
impl<const N: usize> Observe<N> for NoObserver {
    #[inline(always)]
    fn see(&mut self, _: usize, _: &[f64; N], _: &[f64; N], _: f64, _: f64) {}
}

#[allow(clippy::too_many_arguments)]
fn integrate<const N: usize, O: Observe<N>>(
    s: &Setup<N>,
    d: &mut Driver<'_, N>,
    init: Init<N>,
    n_samples: usize,
    m: usize,
    sensor_phi: &[f64],
    accel: &mut [Vec<f64>],
    force_out: &mut [f64],
    obs: &mut O,
) {
    let h = 2.0 * d.hh;
    let (mut q, mut v, mut z, mut w) = init;
    let mut p0 = d.point();
    let total = (n_samples - 1) * m;
    let mut sub = 0;
    let mut k = 0;
    let (mut a1, mut a2, mut a3, mut a4) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N]);
    let mut i = 0;
    loop {
        let (zdd1, force) = deriv(s, &p0, &q, &v, z, w, &mut a1);
        if sub == 0 {
            for (srow, out) in sensor_phi.chunks_exact(N.max(1)).zip(accel.iter_mut()) {
                let mut acc = 0.0;
                for j in 0..N {
                    acc += srow[j] * a1[j];
                }
                out[k] = acc;
            }
            force_out[k] = force;
            obs.see(k, &q, &v, z, w);
            k += 1;
            sub = m;
        }
        sub -= 1;
        if i == total {
            break;
        }
        i += 1;
        let pm = d.advance();
        let pe = d.advance();
        let hh = 0.5 * h;
        let q2: [f64; N] = std::array::from_fn(|j| q[j] + hh * v[j]);
        let v2: [f64; N] = std::array::from_fn(|j| v[j] + hh * a1[j]);
        let (z2, w2) = (z + hh * w, w + hh * zdd1);
        let (zdd2, _) = deriv(s, &pm, &q2, &v2, z2, w2, &mut a2);
        let q3: [f64; N] = std::array::from_fn(|j| q[j] + hh * v2[j]);
        let v3: [f64; N] = std::array::from_fn(|j| v[j] + hh * a2[j]);
        let (z3, w3) = (z + hh * w2, w + hh * zdd2);
        let (zdd3, _) = deriv(s, &pm, &q3, &v3, z3, w3, &mut a3);
        let q4: [f64; N] = std::array::from_fn(|j| q[j] + h * v3[j]);
        let v4: [f64; N] = std::array::from_fn(|j| v[j] + h * a3[j]);
        let (z4, w4) = (z + h * w3, w + h * zdd3);
        let (zdd4, _) = deriv(s, &pe, &q4, &v4, z4, w4, &mut a4);
        let h6 = h / 6.0;
        for j in 0..N {
            q[j] += h6 * (v[j] + 2.0 * (v2[j] + v3[j]) + v4[j]);
            v[j] += h6 * (a1[j] + 2.0 * (a2[j] + a3[j]) + a4[j]);
        }
        z += h6 * (w + 2.0 * (w2 + w3) + w4);
        w += h6 * (zdd1 + 2.0 * (zdd2 + zdd3) + zdd4);
        p0 = pe;
    }
}

/// Inputs resolved to plain numbers, shared by all mode counts.
struct Resolved {
    x0: f64,
    xdot: f64,
    y: f64,
    t_exit: f64,
    n_samples: usize,
    m: usize,
    h: f64,
}

impl Simulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Runs one prediction into `out`, reusing its buffers.
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &mut self,
        model: &ModalModel,
        walker: &WalkerModel,
        step: &StepFrequency,
        path: &Path,
        sensors: &[SensorPoint],
        cfg: &SimConfig,
        out: &mut Prediction,
    ) -> Result<(), ModelError> {
        self.run_observed(model, walker, step, path, sensors, cfg, out, None)
    }

    #[allow(clippy::too_many_arguments)]
    fn run_observed(
        &mut self,
        model: &ModalModel,
        walker: &WalkerModel,
        step: &StepFrequency,
        path: &Path,
        sensors: &[SensorPoint],
        cfg: &SimConfig,
        out: &mut Prediction,
        test_hook: Option<&mut TestHook>,
    ) -> Result<(), ModelError> {
        model.validate()?;
        walker.validate()?;
        step.validate()?;
        let r = resolve(model, path, cfg)?;
        for sp in sensors {
            super::check("sensor x_m", sp.x_m, f64::NEG_INFINITY, false)?;
            super::check("sensor y_m", sp.y_m, f64::NEG_INFINITY, false)?;
        }
        let n = model.modes.len();
        if n > MAX_MODES {
            return Err(ModelError::TooManyModes(n));
        }
        self.sensor_phi.clear();
        for sp in sensors {
            for j in 0..n.max(1) {
                self.sensor_phi.push(model.phi(j, sp.x_m, sp.y_m));
            }
        }
        if let StepFrequency::Profile { rate_hz, hz } = step {
            self.profile_phase.clear();
            let mut acc = 0.0;
            self.profile_phase.push(0.0);
            for pair in hz.windows(2) {
                acc += PI * (pair[0] + pair[1]) / rate_hz;
                self.profile_phase.push(acc);
            }
        }
        out.sample_rate_hz = cfg.output_rate_hz;
        out.exit_s = r.t_exit;
        out.accel.resize_with(sensors.len(), Vec::new);
        for a in &mut out.accel {
            a.clear();
            a.resize(r.n_samples, 0.0);
        }
        out.deck_force_n.clear();
        out.deck_force_n.resize(r.n_samples, 0.0);
        out.walker_x_m.clear();
        let dt = 1.0 / cfg.output_rate_hz;
        out.walker_x_m.extend((0..r.n_samples).map(|k| {
            let t = (k as f64 * dt).min(r.t_exit);
            (r.x0 + r.xdot * t).clamp(0.0, model.span_m)
        }));
        let ctx = Ctx { model, walker, step, r: &r, profile_phase: &self.profile_phase };
        macro_rules! go {
            ($($n:literal),*) => {
                match n {
                    $($n => ctx.go::<$n>(&self.sensor_phi, out, test_hook),)*
                    _ => unreachable!("n <= MAX_MODES checked above"),
                }
            };
        }
        go!(0, 1, 2, 3, 4, 5, 6);
        Ok(())
    }
}

fn resolve(model: &ModalModel, path: &Path, cfg: &SimConfig) -> Result<Resolved, ModelError> {
    use super::check;
    check("output_rate_hz", cfg.output_rate_hz, 0.0, true)?;
    check("tail_s", cfg.tail_s, 0.0, false)?;
    if cfg.substeps == 0 {
        return Err(ModelError::InvalidParameter { name: "substeps", value: 0.0 });
    }
    let l = model.span_m;
    let (x0, xdot, y, t_exit) = match *path {
        Path::Crossing { speed_mps, lane_y_m, direction } => {
            check("speed_mps", speed_mps, 0.0, true)?;
            check("lane_y_m", lane_y_m, f64::NEG_INFINITY, false)?;
            match direction {
                Direction::Forward => (0.0, speed_mps, lane_y_m, l / speed_mps),
                Direction::Backward => (l, -speed_mps, lane_y_m, l / speed_mps),
            }
        }
        Path::Standing { x_m, y_m, duration_s } => {
            check("standing x_m", x_m, 0.0, false)?;
            if x_m > l {
                return Err(ModelError::InvalidParameter { name: "standing x_m", value: x_m });
            }
            check("standing y_m", y_m, f64::NEG_INFINITY, false)?;
            check("duration_s", duration_s, 0.0, false)?;
            (x_m, 0.0, y_m, duration_s)
        }
    };
    let ns = ((t_exit + cfg.tail_s) * cfg.output_rate_hz).round() + 1.0;
    if !(ns <= MAX_SAMPLES) {
        return Err(ModelError::TooLong(ns));
    }
    let m = cfg.substeps as usize;
    Ok(Resolved { x0, xdot, y, t_exit, n_samples: ns as usize, m, h: 1.0 / (cfg.output_rate_hz * m as f64) })
}

struct Ctx<'a> {
    model: &'a ModalModel,
    walker: &'a WalkerModel,
    step: &'a StepFrequency,
    r: &'a Resolved,
    profile_phase: &'a [f64],
}

/// Test-only switches and observation.
#[derive(Default)]
struct TestHook {
    init_q: Vec<f64>,
    init_v: Vec<f64>,
    init_z: f64,
    no_convective: bool,
    energy: Vec<f64>,
}

impl<const N: usize> Observe<N> for (&Setup<N>, &[f64; N], &mut TestHook) {
    fn see(&mut self, _: usize, q: &[f64; N], v: &[f64; N], z: f64, w: f64) {
        let (s, phi, hook) = self;
        let mut e = 0.0;
        let mut u = 0.0;
        for j in 0..N {
            let m = 1.0 / s.inv_m[j];
            e += 0.5 * m * (v[j] * v[j] + s.om2[j] * q[j] * q[j]);
            u += phi[j] * q[j];
        }
        if s.inv_mh > 0.0 {
            e += 0.5 * w * w / s.inv_mh + 0.5 * s.kh * (z - u) * (z - u);
        }
        hook.energy.push(e);
    }
}

impl Ctx<'_> {
    fn go<const N: usize>(&self, sensor_phi: &[f64], out: &mut Prediction, hook: Option<&mut TestHook>) {
        let (model, r) = (self.model, self.r);
        let modes = &model.modes[..N];
        let (kh, ch, inv_mh, act, body, coef_base, weight) = match self.walker {
            WalkerModel::MovingForce { weight_n, dlf } => (0.0, 0.0, 0.0, 0.0, None, dlf, *weight_n),
            WalkerModel::Msda { body, glf, weight } | WalkerModel::MsdForce { body, glf, weight } => {
                let wh = 2.0 * PI * body.frequency_hz;
                let act = if matches!(self.walker, WalkerModel::Msda { .. }) { 1.0 } else { 0.0 };
                (
                    body.mass_kg * wh * wh,
                    2.0 * body.damping_ratio * wh * body.mass_kg,
                    1.0 / body.mass_kg,
                    act,
                    Some(body),
                    glf,
                    weight.newtons(body),
                )
            }
        };
        let s = Setup::<N> {
            om2: std::array::from_fn(|j| modes[j].omega().powi(2)),
            c2: std::array::from_fn(|j| 2.0 * modes[j].damping_ratio * modes[j].omega()),
            inv_m: std::array::from_fn(|j| 1.0 / modes[j].modal_mass_kg),
            kh,
            ch,
            inv_mh,
            act,
        };
        let base: [Complex; 4] =
            std::array::from_fn(|i| Complex::cis(coef_base.phases_rad[i]).scale(weight * coef_base.factors[i]));
        let msd_body = match self.walker {
            WalkerModel::MsdForce { .. } => body.cloned(),
            _ => None,
        };
        let hh = 0.5 * r.h;
        let (phase, z, dz, coef) = match self.step {
            StepFrequency::Constant { hz } => {
                let coef = match &msd_body {
                    Some(b) => msd_coefs(b, &base, *hz),
                    None => base,
                };
                (PhaseSrc::Constant, Complex::new(1.0, 0.0), Complex::cis(2.0 * PI * hz * hh), coef)
            }
            StepFrequency::Profile { rate_hz, hz } => (
                PhaseSrc::Profile {
                    rate: *rate_hz,
                    f: hz,
                    cum: self.profile_phase,
                    msd: msd_body.map(|b| MsdCoef { body: b, base }),
                },
                Complex::new(1.0, 0.0),
                Complex::new(1.0, 0.0),
                base,
            ),
        };
        let conv = if hook.as_ref().is_some_and(|h| h.no_convective) { 0.0 } else { 1.0 };
        let kx: [f64; N] = std::array::from_fn(|j| modes[j].shape.half_waves() as f64 * PI / model.span_m);
        let amp: [f64; N] = std::array::from_fn(|j| modes[j].shape.transverse(r.y));
        let mut d = Driver::<N> {
            hh,
            i2: 0,
            t_exit: r.t_exit,
            amp,
            damp: std::array::from_fn(|j| amp[j] * conv * r.xdot * kx[j]),
            rot: std::array::from_fn(|j| Complex::cis(kx[j] * r.x0)),
            drot: std::array::from_fn(|j| Complex::cis(kx[j] * r.xdot * hh)),
            z,
            dz,
            coef,
            phase,
        };
        let mut init: Init<N> = ([0.0; N], [0.0; N], 0.0, 0.0);
        match hook {
            None => integrate(&s, &mut d, init, r.n_samples, r.m, sensor_phi, &mut out.accel, &mut out.deck_force_n, &mut NoObserver),
            Some(hk) => {
                for j in 0..N {
                    init.0[j] = hk.init_q.get(j).copied().unwrap_or(0.0);
                    init.1[j] = hk.init_v.get(j).copied().unwrap_or(0.0);
                }
                init.2 = hk.init_z;
                let phi: [f64; N] = std::array::from_fn(|j| model.phi(j, r.x0, r.y));
                let mut o = (&s, &phi, hk);
                integrate(&s, &mut d, init, r.n_samples, r.m, sensor_phi, &mut out.accel, &mut out.deck_force_n, &mut o);
            }
        }
    }
}

