//! Deliberately plain RK4 of the same equations as `sim` (see there), with
//! every shape and load value evaluated directly by sin/cos at every stage,
//! VDLFs taken from `transfer::vdlf` and the state in a `Vec`. It is the slow,
//! obviously-correct oracle for `sim` and the baseline of the benchmark.

use super::modal::ModalModel;
use super::sim::{Prediction, SensorPoint, SimConfig};
use super::transfer::{vdlf, vdlf_phase};
use super::walker::{Direction, Path, WalkerModel};
use super::ModelError;
use std::f64::consts::PI;

pub fn predict_naive(
    model: &ModalModel,
    walker: &WalkerModel,
    step_hz: f64,
    path: &Path,
    sensors: &[SensorPoint],
    cfg: &SimConfig,
) -> Result<Prediction, ModelError> {
    model.validate()?;
    walker.validate()?;
    let l = model.span_m;
    let (x0, xdot, y, t_exit) = match *path {
        Path::Crossing {
            speed_mps,
            lane_y_m,
            direction,
        } => {
            super::check("speed_mps", speed_mps, 0.0, true)?;
            let x0 = if direction == Direction::Forward {
                0.0
            } else {
                l
            };
            let xd = if direction == Direction::Forward {
                speed_mps
            } else {
                -speed_mps
            };
            (x0, xd, lane_y_m, l / speed_mps)
        }
        Path::Standing {
            x_m,
            y_m,
            duration_s,
        } => (x_m, 0.0, y_m, duration_s),
    };
    let n = model.modes.len();
    // (k_h, c_h, m_h, actuator on body, load factors, phases, weight)
    let (kh, ch, mh, act, factors, phases, weight) = match walker {
        WalkerModel::MovingForce { weight_n, dlf } => {
            (0.0, 0.0, 1.0, 0.0, dlf.factors, dlf.phases_rad, *weight_n)
        }
        WalkerModel::Msda { body, glf, weight } | WalkerModel::MsdForce { body, glf, weight } => {
            let w = 2.0 * PI * body.frequency_hz;
            let is_msda = matches!(walker, WalkerModel::Msda { .. });
            let (f, p) = if is_msda {
                (glf.factors, glf.phases_rad)
            } else {
                let lag = vdlf_phase(body, step_hz);
                (
                    vdlf(body, &glf.factors, step_hz),
                    std::array::from_fn(|r| glf.phases_rad[r] + lag[r] + PI),
                )
            };
            let act = if is_msda { 1.0 } else { 0.0 };
            (
                body.mass_kg * w * w,
                2.0 * body.damping_ratio * w * body.mass_kg,
                body.mass_kg,
                act,
                f,
                p,
                weight.newtons(body),
            )
        }
    };
    let has_body = walker.body().is_some();
    // Returns (state derivative, upward deck force).
    let rhs = |t: f64, s: &[f64]| -> (Vec<f64>, f64) {
        let on = t <= t_exit;
        let x = x0 + xdot * t;
        let load = if on {
            (0..4)
                .map(|r| {
                    weight
                        * factors[r]
                        * ((r as f64 + 1.0) * 2.0 * PI * step_hz * t + phases[r]).sin()
                })
                .sum()
        } else {
            0.0
        };
        let (mut u, mut ud) = (0.0, 0.0);
        for (j, mode) in model.modes.iter().enumerate() {
            if on {
                let phi = mode.shape.value(l, x, y);
                u += phi * s[j];
                ud += phi * s[n + j] + xdot * mode.shape.slope_x(l, x, y) * s[j];
            }
        }
        let spring = if has_body {
            kh * (s[2 * n] - u) + ch * (s[2 * n + 1] - ud)
        } else {
            0.0
        };
        let force = spring - load;
        let mut d = vec![0.0; 2 * n + 2];
        for (j, mode) in model.modes.iter().enumerate() {
            let phi = if on { mode.shape.value(l, x, y) } else { 0.0 };
            let w = mode.omega();
            d[j] = s[n + j];
            d[n + j] = phi * force / mode.modal_mass_kg
                - 2.0 * mode.damping_ratio * w * s[n + j]
                - w * w * s[j];
        }
        if has_body {
            d[2 * n] = s[2 * n + 1];
            d[2 * n + 1] = (act * load - spring) / mh;
        }
        (d, force)
    };
    let ns = ((t_exit + cfg.tail_s) * cfg.output_rate_hz).round() as usize + 1;
    // The oracle integrates every output sample directly (no dense output).
    let m = cfg.substeps.max(1) as usize;
    let h = 1.0 / (cfg.output_rate_hz * m as f64);
    let mut out = Prediction {
        sample_rate_hz: cfg.output_rate_hz,
        accel: vec![Vec::with_capacity(ns); sensors.len()],
        exit_s: t_exit,
        ..Default::default()
    };
    let mut s = vec![0.0; 2 * n + 2];
    for k in 0..ns {
        let t = k as f64 / cfg.output_rate_hz;
        let (d, force) = rhs(t, &s);
        for (c, sp) in sensors.iter().enumerate() {
            out.accel[c].push(
                (0..n)
                    .map(|j| model.phi(j, sp.x_m, sp.y_m) * d[n + j])
                    .sum(),
            );
        }
        out.deck_force_n.push(force);
        out.walker_x_m
            .push((x0 + xdot * t.min(t_exit)).clamp(0.0, l));
        for i in 0..m {
            let t0 = t + i as f64 * h;
            let k1 = rhs(t0, &s).0;
            let s2: Vec<f64> = s.iter().zip(&k1).map(|(a, b)| a + 0.5 * h * b).collect();
            let k2 = rhs(t0 + 0.5 * h, &s2).0;
            let s3: Vec<f64> = s.iter().zip(&k2).map(|(a, b)| a + 0.5 * h * b).collect();
            let k3 = rhs(t0 + 0.5 * h, &s3).0;
            let s4: Vec<f64> = s.iter().zip(&k3).map(|(a, b)| a + h * b).collect();
            let k4 = rhs(t0 + h, &s4).0;
            for e in 0..s.len() {
                s[e] += h / 6.0 * (k1[e] + 2.0 * k2[e] + 2.0 * k3[e] + k4[e]);
            }
        }
    }
    Ok(out)
}
