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
//!
//! Dense output (`SimConfig::samples_per_step` > 1): the step can be coarser
//! than the output interval; inner samples take the second derivative of the
//! quintic Hermite interpolant of each q_j through (q, q', q'') at both step
//! ends (all known: q'' at the new end is the next step's first stage). The
//! default 5120 Hz output uses 4 samples per step (h = 1/1280 s).

use super::modal::{ModalModel, MAX_HARMONICS};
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
    /// Output samples per integration step (>= 1, 1 to 64; > 1 needs
    /// `substeps` = 1): inner samples come from the quintic Hermite
    /// interpolant of each modal coordinate (4th order in its second
    /// derivative), so the output rate can exceed the rate the dynamics need.
    /// `deck_force_n` is linearly interpolated at inner samples.
    pub samples_per_step: u32,
    /// Free-decay time simulated after the walker steps off (s).
    pub tail_s: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            output_rate_hz: 5120.0,
            substeps: 1,
            samples_per_step: 4,
            tail_s: 2.0,
        }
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
    /// The part of the shape that does not vanish at the supports
    /// (`ShapeKind::along`): phi = amp sin + offs.
    offs: [f64; N],
    /// amp x x'(t) n pi / L: turns the rotor's cosine into x' dphi/dx.
    damp: [f64; N],
    /// Harmonics h = 2.. of a `ShapeKind::Profile` along the span
    /// (`ShapeKind::harmonics`): their amp and damp as above, on rot^h;
    /// `nh` = 1 for a sine.
    hamp: [[f64; MAX_HARMONICS]; N],
    hdamp: [[f64; MAX_HARMONICS]; N],
    nh: [usize; N],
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
    Profile {
        rate: f64,
        f: &'a [f64],
        cum: &'a [f64],
        msd: Option<MsdCoef>,
    },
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
    (
        cum[i] + 2.0 * PI * (f[i] * tau + 0.5 * slope * tau * tau),
        f[i] + slope * tau,
    )
}

impl<const N: usize> Driver<'_, N> {
    #[inline(always)]
    fn point(&mut self) -> Point<N> {
        let t = self.i2 as f64 * self.hh;
        let on = if t <= self.t_exit { 1.0 } else { 0.0 };
        let mut p = Point {
            phi: [0.0; N],
            dphi: [0.0; N],
            f: 0.0,
        };
        for j in 0..N {
            let r = self.rot[j];
            let (mut s, mut c) = (self.amp[j] * r.im, self.damp[j] * r.re);
            if self.nh[j] > 1 {
                let mut rh = r;
                for h in 1..self.nh[j] {
                    rh = rh * r;
                    s += self.hamp[j][h] * rh.im;
                    c += self.hdamp[j][h] * rh.re;
                }
            }
            p.phi[j] = on * (s + self.offs[j]);
            p.dphi[j] = on * c;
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
        let load = c[0].re * z.im
            + c[0].im * z.re
            + c[1].re * z2.im
            + c[1].im * z2.re
            + c[2].re * z3.im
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

/// Weights of the quintic Hermite interpolant's second derivative at
/// fraction `f` of a step of length h, for (q0, v0, a0, q1, v1, a1).
fn hermite_acc_weights(f: f64, h: f64) -> [f64; 6] {
    let (s, s2, s3) = (f, f * f, f * f * f);
    let ih2 = 1.0 / (h * h);
    [
        (-60.0 * s + 180.0 * s2 - 120.0 * s3) * ih2,
        (-36.0 * s + 96.0 * s2 - 60.0 * s3) / h,
        1.0 - 9.0 * s + 18.0 * s2 - 10.0 * s3,
        (60.0 * s - 180.0 * s2 + 120.0 * s3) * ih2,
        (-24.0 * s + 84.0 * s2 - 60.0 * s3) / h,
        3.0 * s - 12.0 * s2 + 10.0 * s3,
    ]
}

#[inline(always)]
fn write_sample<const N: usize>(
    sensor_phi: &[f64],
    a: &[f64; N],
    k: usize,
    accel: &mut [Vec<f64>],
) {
    for (srow, out) in sensor_phi.chunks_exact(N.max(1)).zip(accel.iter_mut()) {
        let mut acc = 0.0;
        for j in 0..N {
            acc += srow[j] * a[j];
        }
        out[k] = acc;
    }
}

/// Sampling plan: `m` RK4 steps per output sample, or (`dense` > 1) one
/// RK4 step per `dense` output samples, the inner ones from the quintic
/// Hermite interpolant of q through (q, q', q'') at both step ends.
#[derive(Clone, Copy)]
struct Plan {
    n_samples: usize,
    m: usize,
    dense: usize,
}

#[allow(clippy::too_many_arguments)]
fn integrate<const N: usize, O: Observe<N>>(
    s: &Setup<N>,
    d: &mut Driver<'_, N>,
    init: Init<N>,
    plan: Plan,
    sensor_phi: &[f64],
    accel: &mut [Vec<f64>],
    force_out: &mut [f64],
    obs: &mut O,
) {
    let Plan {
        n_samples,
        m,
        dense,
    } = plan;
    let h = 2.0 * d.hh;
    let (mut q, mut v, mut z, mut w) = init;
    let mut p0 = d.point();
    let total = ((n_samples - 1) * m).div_ceil(dense);
    // At most 64 inner samples per step: weights on the stack.
    let mut wts = [[0.0; 6]; 64];
    for (r, wr) in wts.iter_mut().enumerate().take(dense).skip(1) {
        *wr = hermite_acc_weights(r as f64 / dense as f64, h);
    }
    let (mut pq, mut pv, mut pa, mut pf) = ([0.0; N], [0.0; N], [0.0; N], 0.0);
    let mut sub = 0;
    let (mut a1, mut a2, mut a3, mut a4) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N]);
    let mut i = 0;
    loop {
        let (zdd1, force) = deriv(s, &p0, &q, &v, z, w, &mut a1);
        if dense > 1 && i > 0 {
            let base = (i - 1) * dense;
            for (r, wr) in wts.iter().enumerate().take(dense).skip(1) {
                let k = base + r;
                if k >= n_samples {
                    break;
                }
                let ai: [f64; N] = std::array::from_fn(|j| {
                    wr[0] * pq[j]
                        + wr[1] * pv[j]
                        + wr[2] * pa[j]
                        + wr[3] * q[j]
                        + wr[4] * v[j]
                        + wr[5] * a1[j]
                });
                write_sample(sensor_phi, &ai, k, accel);
                // Diagnostic only: linear between steps.
                let f = r as f64 / dense as f64;
                force_out[k] = pf + f * (force - pf);
            }
        }
        if sub == 0 {
            let k = i / m * dense;
            if k < n_samples {
                write_sample(sensor_phi, &a1, k, accel);
                force_out[k] = force;
                obs.see(k, &q, &v, z, w);
            }
            sub = m;
        }
        sub -= 1;
        if i == total {
            break;
        }
        if dense > 1 {
            (pq, pv, pa, pf) = (q, v, a1, force);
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
    plan: Plan,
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
            a.resize(r.plan.n_samples, 0.0);
        }
        out.deck_force_n.clear();
        out.deck_force_n.resize(r.plan.n_samples, 0.0);
        out.walker_x_m.clear();
        let dt = 1.0 / cfg.output_rate_hz;
        out.walker_x_m.extend((0..r.plan.n_samples).map(|k| {
            let t = (k as f64 * dt).min(r.t_exit);
            (r.x0 + r.xdot * t).clamp(0.0, model.span_m)
        }));
        let ctx = Ctx {
            model,
            walker,
            step,
            r: &r,
            profile_phase: &self.profile_phase,
        };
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
        return Err(ModelError::InvalidParameter {
            name: "substeps",
            value: 0.0,
        });
    }
    let dense = cfg.samples_per_step;
    if dense == 0 || dense > 64 || (dense > 1 && cfg.substeps > 1) {
        return Err(ModelError::InvalidParameter {
            name: "samples_per_step",
            value: dense as f64,
        });
    }
    let l = model.span_m;
    let (x0, xdot, y, t_exit) = match *path {
        Path::Crossing {
            speed_mps,
            lane_y_m,
            direction,
        } => {
            check("speed_mps", speed_mps, 0.0, true)?;
            check("lane_y_m", lane_y_m, f64::NEG_INFINITY, false)?;
            match direction {
                Direction::Forward => (0.0, speed_mps, lane_y_m, l / speed_mps),
                Direction::Backward => (l, -speed_mps, lane_y_m, l / speed_mps),
            }
        }
        Path::Standing {
            x_m,
            y_m,
            duration_s,
        } => {
            check("standing x_m", x_m, 0.0, false)?;
            if x_m > l {
                return Err(ModelError::InvalidParameter {
                    name: "standing x_m",
                    value: x_m,
                });
            }
            check("standing y_m", y_m, f64::NEG_INFINITY, false)?;
            check("duration_s", duration_s, 0.0, false)?;
            (x_m, 0.0, y_m, duration_s)
        }
    };
    let ns = ((t_exit + cfg.tail_s) * cfg.output_rate_hz).round() + 1.0;
    if ns.is_nan() || ns > MAX_SAMPLES {
        return Err(ModelError::TooLong(ns));
    }
    let m = cfg.substeps as usize;
    let plan = Plan {
        n_samples: ns as usize,
        m,
        dense: dense as usize,
    };
    Ok(Resolved {
        x0,
        xdot,
        y,
        t_exit,
        plan,
        h: dense as f64 / (cfg.output_rate_hz * m as f64),
    })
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
    fn go<const N: usize>(
        &self,
        sensor_phi: &[f64],
        out: &mut Prediction,
        hook: Option<&mut TestHook>,
    ) {
        let (model, r) = (self.model, self.r);
        let modes = &model.modes[..N];
        let (kh, ch, inv_mh, act, body, coef_base, weight) = match self.walker {
            WalkerModel::MovingForce { weight_n, dlf } => {
                (0.0, 0.0, 0.0, 0.0, None, dlf, *weight_n)
            }
            WalkerModel::Msda { body, glf, weight }
            | WalkerModel::MsdForce { body, glf, weight } => {
                let wh = 2.0 * PI * body.frequency_hz;
                let act = if matches!(self.walker, WalkerModel::Msda { .. }) {
                    1.0
                } else {
                    0.0
                };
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
        let base: [Complex; 4] = std::array::from_fn(|i| {
            Complex::cis(coef_base.phases_rad[i]).scale(weight * coef_base.factors[i])
        });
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
                (
                    PhaseSrc::Constant,
                    Complex::new(1.0, 0.0),
                    Complex::cis(2.0 * PI * hz * hh),
                    coef,
                )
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
        let conv = if hook.as_ref().is_some_and(|h| h.no_convective) {
            0.0
        } else {
            1.0
        };
        let kx: [f64; N] =
            std::array::from_fn(|j| modes[j].shape.half_waves() as f64 * PI / model.span_m);
        let across: [f64; N] = std::array::from_fn(|j| modes[j].shape.transverse(r.y));
        let amp: [f64; N] = std::array::from_fn(|j| {
            across[j] * modes[j].shape.along().0 * modes[j].shape.harmonics()[0]
        });
        let nh: [usize; N] =
            std::array::from_fn(|j| modes[j].shape.harmonics().len().min(MAX_HARMONICS));
        let hamp: [[f64; MAX_HARMONICS]; N] = std::array::from_fn(|j| {
            let c = modes[j].shape.harmonics();
            std::array::from_fn(|h| {
                if h < nh[j] {
                    across[j] * modes[j].shape.along().0 * c[h]
                } else {
                    0.0
                }
            })
        });
        let mut d = Driver::<N> {
            hh,
            i2: 0,
            t_exit: r.t_exit,
            amp,
            offs: std::array::from_fn(|j| across[j] * modes[j].shape.along().1),
            damp: std::array::from_fn(|j| amp[j] * conv * r.xdot * kx[j]),
            hdamp: std::array::from_fn(|j| {
                std::array::from_fn(|h| hamp[j][h] * conv * r.xdot * kx[j] * (h + 1) as f64)
            }),
            hamp,
            nh,
            rot: std::array::from_fn(|j| Complex::cis(kx[j] * r.x0)),
            drot: std::array::from_fn(|j| Complex::cis(kx[j] * r.xdot * hh)),
            z,
            dz,
            coef,
            phase,
        };
        let mut init: Init<N> = ([0.0; N], [0.0; N], 0.0, 0.0);
        match hook {
            None => integrate(
                &s,
                &mut d,
                init,
                r.plan,
                sensor_phi,
                &mut out.accel,
                &mut out.deck_force_n,
                &mut NoObserver,
            ),
            Some(hk) => {
                for j in 0..N {
                    init.0[j] = hk.init_q.get(j).copied().unwrap_or(0.0);
                    init.1[j] = hk.init_v.get(j).copied().unwrap_or(0.0);
                }
                init.2 = hk.init_z;
                let phi: [f64; N] = std::array::from_fn(|j| model.phi(j, r.x0, r.y));
                let mut o = (&s, &phi, hk);
                integrate(
                    &s,
                    &mut d,
                    init,
                    r.plan,
                    sensor_phi,
                    &mut out.accel,
                    &mut out.deck_force_n,
                    &mut o,
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::modal::{Mode, ShapeKind};
    use crate::model::naive::predict_naive;
    use crate::model::transfer::{g_s, gh_cl};
    use crate::model::walker::{ActuatorWeight, Body, Harmonics};

    const MID: SensorPoint = SensorPoint {
        x_m: 4.85,
        y_m: 0.0,
    };

    /// Phasor X of x(t) = Re(X e^{j w t}) by least squares over samples
    /// from `from_s` on (steady state).
    fn phasor(x: &[f64], fs: f64, f: f64, from_s: f64) -> Complex {
        let (mut cc, mut ss, mut cs, mut xc, mut xs) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (k, &v) in x.iter().enumerate().skip((from_s * fs) as usize) {
            let (s, c) = (2.0 * PI * f * k as f64 / fs).sin_cos();
            cc += c * c;
            ss += s * s;
            cs += c * s;
            xc += v * c;
            xs += v * s;
        }
        let det = cc * ss - cs * cs;
        let a = (xc * ss - xs * cs) / det;
        let b = (xs * cc - xc * cs) / det;
        // x = a cos + b sin = Re((a - j b) e^{jwt})
        Complex::new(a, -b)
    }

    /// 1 s running RMS (rectangular window), sampled at every sample.
    fn running_rms(x: &[f64], fs: f64) -> Vec<f64> {
        let n = fs.round() as usize;
        let mut acc = 0.0;
        let mut out = Vec::with_capacity(x.len());
        for k in 0..x.len() {
            acc += x[k] * x[k];
            if k >= n {
                acc -= x[k - n] * x[k - n];
            }
            out.push((acc.max(0.0) / n.min(k + 1) as f64).sqrt());
        }
        out
    }

    fn peak(x: &[f64]) -> f64 {
        x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// One unit harmonic with zero phase: load = W sin(2 pi f t).
    fn single() -> Harmonics {
        Harmonics {
            factors: [1.0, 0.0, 0.0, 0.0],
            phases_rad: [0.0; 4],
        }
    }

    fn standing(duration_s: f64) -> Path {
        Path::Standing {
            x_m: 4.85,
            y_m: 0.0,
            duration_s,
        }
    }

    fn cross(v: f64) -> Path {
        Path::Crossing {
            speed_mps: v,
            lane_y_m: 0.0,
            direction: Direction::Forward,
        }
    }

    fn cfg(fs: f64, m: u32, tail: f64) -> SimConfig {
        SimConfig {
            output_rate_hz: fs,
            substeps: m,
            samples_per_step: 1,
            tail_s: tail,
        }
    }

    /// Input phasor of W sin(wt) is -j W.
    fn sin_input(w: f64) -> Complex {
        Complex::new(0.0, -w)
    }

    #[test]
    fn standing_msda_midspan_matches_gh_cl_eq7() {
        let model = ModalModel::prediction();
        let body = Body::identified();
        let walker = WalkerModel::Msda {
            body: body.clone(),
            glf: single(),
            weight: ActuatorWeight::Newtons { weight_n: 100.0 },
        };
        for f in [2.0, 5.0, 7.0, 7.63, 9.0] {
            let p = predict(
                &model,
                &walker,
                &StepFrequency::Constant { hz: f },
                &standing(20.0),
                &[MID],
                &cfg(1024.0, 1, 0.0),
            )
            .unwrap();
            let got = phasor(&p.accel[0], 1024.0, f, 15.0) / sin_input(100.0);
            let want = gh_cl(&model.modes[0], &body, f);
            let ratio = got / want;
            assert!(
                (ratio.abs() - 1.0).abs() < 0.01,
                "f={f} gain ratio {}",
                ratio.abs()
            );
            assert!(ratio.arg().abs() < 0.01, "f={f} phase err {}", ratio.arg());
        }
    }

    #[test]
    fn rigid_deck_contact_force_matches_gh_eq10() {
        // No modes = rigid deck.
        let model = ModalModel {
            span_m: 9.7,
            modes: vec![],
        };
        let body = Body::identified();
        let walker = WalkerModel::Msda {
            body: body.clone(),
            glf: single(),
            weight: ActuatorWeight::Newtons { weight_n: 100.0 },
        };
        for f in [1.0, 1.88, 3.8, 7.6] {
            let p = predict(
                &model,
                &walker,
                &StepFrequency::Constant { hz: f },
                &standing(12.0),
                &[],
                &cfg(1024.0, 1, 0.0),
            )
            .unwrap();
            let got = phasor(&p.deck_force_n, 1024.0, f, 8.0) / sin_input(100.0);
            let ratio = got / g_h(&body, f);
            assert!(
                (ratio.abs() - 1.0).abs() < 0.005 && ratio.arg().abs() < 0.005,
                "f={f} {ratio:?}"
            );
        }
    }

    #[test]
    fn bare_deck_receptance_matches_gs_eq8() {
        let model = ModalModel::prediction();
        let walker = WalkerModel::MovingForce {
            weight_n: 100.0,
            dlf: single(),
        };
        for f in [2.0, 7.0, 7.63, 9.0] {
            let p = predict(
                &model,
                &walker,
                &StepFrequency::Constant { hz: f },
                &standing(20.0),
                &[MID],
                &cfg(1024.0, 1, 0.0),
            )
            .unwrap();
            // The walking load is counted positive down, G_S for upward force.
            let got = phasor(&p.accel[0], 1024.0, f, 15.0) / sin_input(-100.0);
            let ratio = got / g_s(&model.modes[0], f);
            assert!(
                (ratio.abs() - 1.0).abs() < 0.005 && ratio.arg().abs() < 0.005,
                "f={f} {ratio:?}"
            );
        }
    }

    #[test]
    fn fast_integrator_matches_naive_oracle() {
        // Three modes, off-centre lane so that the torsion modes are loaded,
        // both directions, all three walker models; again with mode 1 a
        // tabulated profile across whose ends move (ShapeKind::Profile).
        let mut profiled = ModalModel::reference();
        profiled.modes[0].shape = ShapeKind::Profile {
            half_waves: 1,
            y_m: vec![-0.75, 0.0, 0.75],
            transverse: vec![1.1, 1.0, 0.92],
            end_offset: 0.08,
            harmonics: vec![],
        };
        // And with harmonics along the span (`update --output`'s FE
        // shapes): mode 1 fuller, the torsional mode 3 leaner near the
        // ends, as the FE modes are.
        let mut harmonic = profiled.clone();
        if let ShapeKind::Profile { harmonics, .. } = &mut harmonic.modes[0].shape {
            *harmonics = vec![1.0, 0.0, 0.05];
        }
        harmonic.modes[2].shape = ShapeKind::Profile {
            half_waves: 1,
            y_m: vec![-0.75, 0.0, 0.75],
            transverse: vec![-1.0, 0.0, 1.0],
            end_offset: 0.0,
            harmonics: vec![1.1, 0.02, -0.1, 0.0, 0.03],
        };
        for model in [ModalModel::reference(), profiled, harmonic] {
            oracle_case(&model);
        }
    }

    fn oracle_case(model: &ModalModel) {
        let model = model.clone();
        let sensors = [
            MID,
            SensorPoint {
                x_m: 2.4,
                y_m: 0.75,
            },
            SensorPoint {
                x_m: 7.3,
                y_m: -0.75,
            },
        ];
        let walkers = [
            WalkerModel::iso_moving_force(1.9).unwrap(),
            WalkerModel::identified_msda(),
            WalkerModel::identified_msd_force(),
        ];
        for (w, dir) in
            walkers
                .iter()
                .zip([Direction::Forward, Direction::Backward, Direction::Forward])
        {
            let path = Path::Crossing {
                speed_mps: 1.3,
                lane_y_m: 0.5,
                direction: dir,
            };
            let c = cfg(256.0, 2, 0.5);
            let fast = predict(
                &model,
                w,
                &StepFrequency::Constant { hz: 1.9 },
                &path,
                &sensors,
                &c,
            )
            .unwrap();
            let slow = predict_naive(&model, w, 1.9, &path, &sensors, &c).unwrap();
            assert_eq!(fast.accel[0].len(), slow.accel[0].len());
            for s in 0..3 {
                let scale = peak(&slow.accel[s]);
                assert!(scale > 0.01);
                let err = fast.accel[s]
                    .iter()
                    .zip(&slow.accel[s])
                    .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                assert!(err < 1e-9 * scale.max(1.0), "sensor {s}: {err}");
            }
            assert_eq!(fast.walker_x_m, slow.walker_x_m);
        }
    }

    #[test]
    fn rk4_convergence_order_is_four() {
        let model = ModalModel::reference();
        let w = WalkerModel::identified_msda();
        let path = Path::Crossing {
            speed_mps: 1.3,
            lane_y_m: 0.5,
            direction: Direction::Forward,
        };
        let sens = [
            MID,
            SensorPoint {
                x_m: 4.85,
                y_m: 0.75,
            },
        ];
        let run = |m| {
            predict(
                &model,
                &w,
                &StepFrequency::Constant { hz: 1.9 },
                &path,
                &sens,
                &cfg(128.0, m, 0.0),
            )
            .unwrap()
        };
        let reference = run(64);
        // Only samples before the exit: the coupling has a kink there.
        let n_on = (reference.exit_s * 128.0) as usize;
        let errs: Vec<f64> = [1, 2, 4]
            .iter()
            .map(|&m| {
                let p = run(m);
                (0..2)
                    .map(|s| {
                        (0..n_on).fold(0.0f64, |e, k| {
                            e.max((p.accel[s][k] - reference.accel[s][k]).abs())
                        })
                    })
                    .fold(0.0, f64::max)
            })
            .collect();
        let o1 = (errs[0] / errs[1]).log2();
        let o2 = (errs[1] / errs[2]).log2();
        eprintln!("RK4 max errors at h = 1/128, 1/256, 1/512 s: {errs:?}, observed orders {o1:.2} {o2:.2}");
        assert!(
            (3.6..4.4).contains(&o1) && (3.6..4.4).contains(&o2),
            "{o1} {o2}"
        );
    }

    #[test]
    fn coarse_256_hz_running_rms_within_half_percent() {
        let model = ModalModel::reference();
        let w = WalkerModel::identified_msda();
        let st = StepFrequency::Constant { hz: 1.9 };
        let fine = predict(&model, &w, &st, &cross(1.3), &[MID], &cfg(5120.0, 1, 2.0)).unwrap();
        let coarse = predict(&model, &w, &st, &cross(1.3), &[MID], &cfg(256.0, 1, 2.0)).unwrap();
        let rf = running_rms(&fine.accel[0], 5120.0);
        let rc = running_rms(&coarse.accel[0], 256.0);
        let mtvv = rf.iter().cloned().fold(0.0, f64::max);
        let mut worst = 0.0f64;
        for (k, c) in rc.iter().enumerate().skip(256) {
            worst = worst.max((c - rf[k * 20]).abs() / mtvv);
        }
        let mtvv_c = rc.iter().cloned().fold(0.0, f64::max);
        eprintln!("256 Hz vs 5120 Hz: max running-RMS error {:.4} % of MTVV, MTVV {mtvv:.4} vs {mtvv_c:.4}", 100.0 * worst);
        assert!(worst < 0.005);
    }

    #[test]
    fn dense_output_at_5120_hz_matches_direct_rk4() {
        let model = ModalModel::reference();
        let w = WalkerModel::identified_msda();
        let st = StepFrequency::Constant { hz: 1.9 };
        let path = Path::Crossing {
            speed_mps: 1.3,
            lane_y_m: 0.5,
            direction: Direction::Forward,
        };
        let sens = [
            MID,
            SensorPoint {
                x_m: 4.85,
                y_m: 0.75,
            },
        ];
        let direct = predict(&model, &w, &st, &path, &sens, &cfg(5120.0, 1, 1.0)).unwrap();
        for dense in [4u32, 5, 8] {
            let c = SimConfig {
                samples_per_step: dense,
                ..cfg(5120.0, 1, 1.0)
            };
            let p = predict(&model, &w, &st, &path, &sens, &c).unwrap();
            assert_eq!(p.accel[0].len(), direct.accel[0].len());
            for s in 0..2 {
                let scale = peak(&direct.accel[s]);
                let err = p.accel[s]
                    .iter()
                    .zip(&direct.accel[s])
                    .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                eprintln!(
                    "dense x{dense} sensor {s}: max error {:.2e} of peak {scale:.3}",
                    err / scale
                );
                assert!(err < 1e-4 * scale, "dense {dense} sensor {s}: {err}");
            }
        }
    }

    #[test]
    fn msd_force_eq14_close_to_msda_closed_loop() {
        let model = ModalModel::prediction();
        let st = StepFrequency::Constant { hz: 1.9 };
        let c = cfg(1024.0, 1, 2.0);
        let a = predict(
            &model,
            &WalkerModel::identified_msda(),
            &st,
            &cross(1.3),
            &[MID],
            &c,
        )
        .unwrap();
        let b = predict(
            &model,
            &WalkerModel::identified_msd_force(),
            &st,
            &cross(1.3),
            &[MID],
            &c,
        )
        .unwrap();
        let (pa, pb) = (peak(&a.accel[0]), peak(&b.accel[0]));
        let diff = a.accel[0]
            .iter()
            .zip(&b.accel[0])
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        // Differences only come from the body's start-up transient under the
        // actuator (the MSD model's external force is steady from t = 0).
        let late = a.accel[0]
            .iter()
            .zip(&b.accel[0])
            .skip(3 * 1024)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        eprintln!(
            "peak MSDA {pa:.4}, MSD+force {pb:.4}, max diff {diff:.2e}, after 3 s {late:.2e}"
        );
        assert!(((pb - pa) / pa).abs() < 0.01);
        assert!(late < 1e-3 * pa);
    }

    fn paper_peak(weight: ActuatorWeight) -> f64 {
        let w = WalkerModel::Msda {
            body: Body::identified(),
            glf: Harmonics::paper(crate::model::walker::IDENTIFIED_GLF),
            weight,
        };
        let p = predict(
            &ModalModel::prediction(),
            &w,
            &StepFrequency::Constant { hz: 1.9 },
            &cross(1.3),
            &[MID],
            &cfg(1024.0, 1, 1.0),
        )
        .unwrap();
        peak(&p.accel[0])
    }

    #[test]
    fn paper_peak_midspan_identified_walker_sec_4_6() {
        let default = peak(
            &predict(
                &ModalModel::prediction(),
                &WalkerModel::identified_msda(),
                &StepFrequency::Constant { hz: 1.9 },
                &cross(1.3),
                &[MID],
                &cfg(1024.0, 1, 1.0),
            )
            .unwrap()
            .accel[0],
        );
        let body = paper_peak(ActuatorWeight::BodyMass);
        let full = paper_peak(ActuatorWeight::Walker { mass_kg: 70.8 });
        eprintln!("peak midspan: default {default:.4}, W_h = m_h g {body:.4}, W_h = 70.8 kg g {full:.4} (paper 1.30)");
        assert_eq!(default, full);
        assert!((default - 1.30).abs() < 0.05 * 1.30);
        // The independent simulation quoted in reference-values.md.
        assert!((body - 1.25).abs() < 0.03 && (full - 1.35).abs() < 0.03);
    }

    /// RBJ-cookbook Butterworth biquad (Q = 1/sqrt 2), `high` for high-pass.
    fn biquad(x: &[f64], fs: f64, fc: f64, high: bool) -> Vec<f64> {
        let w0 = 2.0 * PI * fc / fs;
        let (sn, cs) = w0.sin_cos();
        let alpha = sn / 2f64.sqrt();
        let (b0, b1) = if high {
            ((1.0 + cs) / 2.0, -(1.0 + cs))
        } else {
            ((1.0 - cs) / 2.0, 1.0 - cs)
        };
        let (a0, a1, a2) = (1.0 + alpha, -2.0 * cs, 1.0 - alpha);
        let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
        x.iter()
            .map(|&v| {
                let y = (b0 * v + b1 * x1 + b0 * x2 - a1 * y1 - a2 * y2) / a0;
                (x2, x1, y2, y1) = (x1, v, y1, y);
                y
            })
            .collect()
    }

    #[test]
    fn convective_term_and_band_pass_change_the_peak_little() {
        let model = ModalModel::prediction();
        let w = WalkerModel::identified_msda();
        let st = StepFrequency::Constant { hz: 1.9 };
        let run = |no_convective: bool| {
            let mut hook = TestHook {
                no_convective,
                ..Default::default()
            };
            let mut out = Prediction::default();
            Simulator::new()
                .run_observed(
                    &model,
                    &w,
                    &st,
                    &cross(1.3),
                    &[MID],
                    &cfg(1024.0, 1, 1.0),
                    &mut out,
                    Some(&mut hook),
                )
                .unwrap();
            out.accel.swap_remove(0)
        };
        let (with, without) = (run(false), run(true));
        let (pw, po) = (peak(&with), peak(&without));
        // 1-10 Hz band-pass of sec. 3.3 as 2nd-order Butterworth high- and
        // low-pass sections (the paper gives no order), causal.
        let bp = biquad(&biquad(&with, 1024.0, 1.0, true), 1024.0, 10.0, false);
        let pb = peak(&bp);
        eprintln!("peak raw {pw:.4}, without convective term {po:.4}, band-passed 1-10 Hz (2+2 order) {pb:.4}");
        assert!(pw != po && ((pw - po) / pw).abs() < 0.02);
        assert!(pb < pw && pb > 0.9 * pw);
    }

    #[test]
    fn iso_moving_force_far_above_msda_sec_4_4() {
        let model = ModalModel::prediction();
        let st = StepFrequency::Constant { hz: 1.9 };
        let c = cfg(1024.0, 1, 1.0);
        let mf = predict(
            &model,
            &WalkerModel::iso_moving_force(1.9).unwrap(),
            &st,
            &cross(1.3),
            &[MID],
            &c,
        )
        .unwrap();
        let hsi = predict(
            &model,
            &WalkerModel::identified_msda(),
            &st,
            &cross(1.3),
            &[MID],
            &c,
        )
        .unwrap();
        let mtvv = |x: &[f64]| running_rms(x, 1024.0).into_iter().fold(0.0, f64::max);
        let (m1, m2) = (mtvv(&mf.accel[0]), mtvv(&hsi.accel[0]));
        eprintln!(
            "MTVV MF {m1:.4}, MSDA {m2:.4}, ratio {:.3}; peaks {:.3} {:.3}",
            m1 / m2,
            peak(&mf.accel[0]),
            peak(&hsi.accel[0])
        );
        assert!((2.3..2.9).contains(&(m1 / m2)));
    }

    #[test]
    fn undamped_coupled_system_conserves_energy() {
        let mut model = ModalModel::reference();
        for m in &mut model.modes {
            m.damping_ratio = 0.0;
        }
        let body = Body {
            damping_ratio: 0.0,
            ..Body::identified()
        };
        let walker = WalkerModel::MsdForce {
            body,
            glf: Harmonics::paper([0.0; 4]),
            weight: ActuatorWeight::BodyMass,
        };
        let drift = |m: u32| {
            let mut hook = TestHook {
                init_q: vec![1e-3, 5e-4, 2e-4],
                init_z: 1e-3,
                ..Default::default()
            };
            let mut out = Prediction::default();
            Simulator::new()
                .run_observed(
                    &model,
                    &walker,
                    &StepFrequency::Constant { hz: 1.9 },
                    &Path::Standing {
                        x_m: 3.0,
                        y_m: 0.6,
                        duration_s: 10.0,
                    },
                    &[MID],
                    &cfg(1024.0, m, 0.0),
                    &mut out,
                    Some(&mut hook),
                )
                .unwrap();
            // The exchange between body and deck is real: the deck moves.
            assert!(peak(&out.accel[0]) > 0.01);
            let e0 = hook.energy[0];
            hook.energy
                .iter()
                .fold(0.0f64, |m, e| m.max((e - e0).abs() / e0))
        };
        let (d2, d4) = (drift(2), drift(4));
        eprintln!(
            "relative energy drift over 10 s: {d2:.2e} at h = 1/2048 s, {d4:.2e} at 1/4096 s"
        );
        // RK4's numerical dissipation shrinks at least like h^4.
        assert!(d4 < 2e-8 && d2 / d4 > 16.0, "{d2} {d4}");
    }

    #[test]
    fn bare_deck_free_decay_at_modal_damping_rate() {
        let model = ModalModel {
            span_m: 9.7,
            modes: vec![ModalModel::prediction().modes[0].clone()],
        };
        let walker = WalkerModel::MovingForce {
            weight_n: 0.0,
            dlf: Harmonics::paper([0.0; 4]),
        };
        let mut hook = TestHook {
            init_q: vec![1e-3],
            ..Default::default()
        };
        let mut out = Prediction::default();
        Simulator::new()
            .run_observed(
                &model,
                &walker,
                &StepFrequency::Constant { hz: 1.9 },
                &standing(0.0),
                &[MID],
                &cfg(1024.0, 4, 10.0),
                &mut out,
                Some(&mut hook),
            )
            .unwrap();
        let m = &model.modes[0];
        let (w, z) = (m.omega(), m.damping_ratio);
        let wd = w * (1.0 - z * z).sqrt();
        for (k, &a) in out.accel[0].iter().enumerate() {
            let t = k as f64 / 1024.0;
            let q = 1e-3 * (-z * w * t).exp() * ((wd * t).cos() + z * w / wd * (wd * t).sin());
            let qd = -1e-3 * (-z * w * t).exp() * (w * w / wd) * (wd * t).sin();
            let acc = -2.0 * z * w * qd - w * w * q;
            assert!((a - acc).abs() < 1e-6 * w * w * 1e-3, "t={t}: {a} vs {acc}");
        }
    }

    #[test]
    fn profile_of_constant_frequency_equals_constant() {
        let model = ModalModel::reference();
        let path = Path::Crossing {
            speed_mps: 1.3,
            lane_y_m: 0.5,
            direction: Direction::Forward,
        };
        for w in [
            WalkerModel::identified_msda(),
            WalkerModel::identified_msd_force(),
        ] {
            let c = cfg(256.0, 1, 0.5);
            let a = predict(
                &model,
                &w,
                &StepFrequency::Constant { hz: 1.9 },
                &path,
                &[MID],
                &c,
            )
            .unwrap();
            let b = predict(
                &model,
                &w,
                &StepFrequency::Profile {
                    rate_hz: 2.0,
                    hz: vec![1.9; 5],
                },
                &path,
                &[MID],
                &c,
            )
            .unwrap();
            let err = a.accel[0]
                .iter()
                .zip(&b.accel[0])
                .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
            assert!(err < 1e-9, "{err}");
        }
        // A wandering profile changes the response and stays finite.
        let w = WalkerModel::identified_msda();
        let wander: Vec<f64> = (0..20)
            .map(|i| 1.9 + 0.05 * (i as f64 * 0.7).sin())
            .collect();
        let p = predict(
            &model,
            &w,
            &StepFrequency::Profile {
                rate_hz: 2.0,
                hz: wander,
            },
            &path,
            &[MID],
            &cfg(256.0, 1, 0.5),
        )
        .unwrap();
        assert!(p.accel[0].iter().all(|v| v.is_finite()) && peak(&p.accel[0]) > 0.05);
    }

    #[test]
    fn profile_phase_integrates_linear_frequency() {
        let f = [1.0, 2.0, 2.0];
        let cum = [0.0, PI * 3.0, PI * 7.0];
        // At t = 0.5 s (rate 1): integral of 1 + t = 0.625 cycles.
        let (th, fi) = profile_phase_at(1.0, &f, &cum, 0.5);
        assert!((th - 2.0 * PI * 0.625).abs() < 1e-12 && (fi - 1.5).abs() < 1e-12);
        let (th, _) = profile_phase_at(1.0, &f, &cum, 3.0);
        // 1.5 + 2 cycles to t = 2 s, then 2 Hz held: 5.5 cycles at t = 3 s.
        assert!((th - 2.0 * PI * 5.5).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let model = ModalModel::prediction();
        let w = WalkerModel::identified_msda();
        let st = StepFrequency::Constant { hz: 1.9 };
        assert!(predict(&model, &w, &st, &cross(0.0), &[MID], &SimConfig::default()).is_err());
        assert!(predict(&model, &w, &st, &cross(1.3), &[MID], &cfg(0.0, 1, 0.0)).is_err());
        assert!(predict(&model, &w, &st, &cross(1.3), &[MID], &cfg(100.0, 0, 0.0)).is_err());
        assert!(predict(
            &model,
            &w,
            &st,
            &cross(1e-12),
            &[MID],
            &SimConfig::default()
        )
        .is_err());
        assert!(predict(
            &model,
            &w,
            &StepFrequency::Constant { hz: f64::NAN },
            &cross(1.3),
            &[MID],
            &SimConfig::default()
        )
        .is_err());
        assert!(predict(
            &model,
            &w,
            &st,
            &Path::Standing {
                x_m: 11.0,
                y_m: 0.0,
                duration_s: 1.0
            },
            &[MID],
            &SimConfig::default()
        )
        .is_err());
        let many = ModalModel {
            span_m: 9.7,
            modes: vec![
                Mode {
                    frequency_hz: 5.0,
                    damping_ratio: 0.01,
                    modal_mass_kg: 1.0,
                    shape: ShapeKind::Bending { half_waves: 1 }
                };
                7
            ],
        };
        assert_eq!(
            predict(&many, &w, &st, &cross(1.3), &[MID], &SimConfig::default()),
            Err(ModelError::TooManyModes(7))
        );
    }
}
