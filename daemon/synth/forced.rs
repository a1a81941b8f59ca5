//! Forced campaigns of short records: hammer hits ([`Impulse`]) and moving
//! loads ([`Traffic`]: vehicles, a roller), on any modal model (any span,
//! frequencies, damping, shapes), with an optional ambient background.
//!
//! Each mode is the exact zero-order-hold SDOF of `ambient::Sdof`, driven by
//! its modal force sum_k phi_j(x_k(t), y_k) F_k(t), the force of each load
//! taken at the middle of every sample interval and held over it. The
//! discretisation is exact for that held force, so the recording's poles are
//! exactly exp(lambda_j dt) of the true modes: the truth an identification
//! must find, at any sample rate.
//!
//! Loads are moving forces: no vehicle mass on the deck, so the modes of the
//! loaded bridge are those of the empty one (vehicle-bridge interaction is
//! neglected; for a footbridge under a 1.5 kN roller or a road bridge under
//! cars the frequency change is well below the 2 % matching tolerance).
//!
//! Randomness: the arrivals of random traffic from `stream::TRAFFIC`, the
//! dynamic force of vehicle v from `stream::VEHICLE` index v, the background
//! of mode j from `stream::AMBIENT_MODE` index j (as ambient campaigns).

use super::ambient::{AmbientGen, Sdof};
use super::emit::Emitter;
use super::scenario::{Ambient, Hit, Impulse, Traffic, Vehicle};
use super::{rng, stream, Sink, SynthError};
use crate::campaign::Sensor;
use crate::dsp::{butter, BandKind, SosFilter};
use crate::model::ModalModel;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp, StandardNormal};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// One load as simulated, for the truth file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoadTruth {
    /// `hit` or `vehicle`.
    pub kind: String,
    /// Start of the pulse, or entry onto the span (s).
    pub t_s: f64,
    /// End of the pulse, or exit from the span (s).
    pub end_s: f64,
    /// Hit position, or entry point.
    pub x_m: f64,
    pub y_m: f64,
    /// Peak force of a hit, static weight of a vehicle (N).
    pub force_n: f64,
    /// 0 for hits.
    pub speed_mps: f64,
    /// RMS of the dynamic force / weight (0 for hits).
    pub dynamic_rel: f64,
    pub backward: bool,
}

fn hit_truth(h: &Hit) -> LoadTruth {
    LoadTruth {
        kind: "hit".into(),
        t_s: h.t_s,
        end_s: h.t_s + h.pulse_s,
        x_m: h.x_m,
        y_m: h.y_m,
        force_n: h.peak_n,
        speed_mps: 0.0,
        dynamic_rel: 0.0,
        backward: false,
    }
}

fn vehicle_truth(v: &Vehicle, span_m: f64) -> LoadTruth {
    LoadTruth {
        kind: "vehicle".into(),
        t_s: v.t_s,
        end_s: v.t_s + span_m / v.speed_mps,
        x_m: if v.backward { span_m } else { 0.0 },
        y_m: v.lane_y_m,
        force_n: v.weight_n,
        speed_mps: v.speed_mps,
        dynamic_rel: v.dynamic_rel,
        backward: v.backward,
    }
}

/// The vehicles of a traffic campaign: the listed ones, then the random
/// arrivals, ordered by entry time.
pub fn vehicles(t: &Traffic, seed: u64) -> Vec<Vehicle> {
    let mut out = t.vehicles.clone();
    if let Some(r) = &t.random {
        let mut g = rng(seed, stream::TRAFFIC, 0);
        let gap = Exp::new(r.per_minute / 60.0).expect("positive rate");
        let mut time = 0.0;
        let mut k = 0usize;
        loop {
            time += gap.sample(&mut g);
            if time >= t.duration_s {
                break;
            }
            let u = |g: &mut ChaCha8Rng, [lo, hi]: [f64; 2]| lo + (hi - lo) * g.random::<f64>();
            let speed = u(&mut g, r.speed_mps);
            let weight = u(&mut g, r.weight_n);
            let backward = k % 2 == 1;
            out.push(Vehicle {
                t_s: time,
                speed_mps: speed,
                weight_n: weight,
                dynamic_rel: r.dynamic_rel,
                lane_y_m: if backward { -r.lane_y_m } else { r.lane_y_m },
                backward,
            });
            k += 1;
        }
    }
    out.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    out
}

/// RMS of a unit-variance white sequence after `lp` (sum of the squared
/// impulse response, run until it has decayed).
fn noise_gain(lp: &SosFilter, fs: f64, corner_hz: f64) -> f64 {
    let mut f = lp.clone();
    f.reset();
    let n = ((20.0 / corner_hz) * fs).ceil().max(64.0) as usize;
    let mut acc = 0.0;
    for k in 0..n {
        let y = f.process_sample(if k == 0 { 1.0 } else { 0.0 });
        acc += y * y;
    }
    acc.sqrt()
}

/// A moving load's dynamic force: white noise through the roughness
/// low-pass, scaled to unit RMS; drawn only while the load is on the span.
struct Roughness {
    lp: SosFilter,
    scale: f64,
    rng: ChaCha8Rng,
}

enum Load {
    Hit(Hit),
    Vehicle(Vehicle, Option<Box<Roughness>>),
}

/// Streams an impulse or traffic campaign into `em`; returns the loads and
/// the number of blocks.
#[allow(clippy::too_many_arguments)]
pub(crate) fn generate(
    duration_s: f64,
    loads: Vec<LoadTruth>,
    hits: &[Hit],
    vehicles: &[Vehicle],
    roughness_lowpass_hz: f64,
    background: Option<Ambient>,
    fs: f64,
    seed: u64,
    nominal: &ModalModel,
    model: &ModalModel,
    layout: &[Sensor],
    em: &mut Emitter<'_>,
    sink: &mut dyn Sink,
) -> Result<(Vec<LoadTruth>, u64), SynthError> {
    let dt = 1.0 / fs;
    let span = model.span_m;
    let mut sdofs: Vec<Sdof> = model.modes.iter().map(|m| Sdof::new(m, dt)).collect();
    let mut bg = match &background {
        Some(a) if !a.mode_rms_mps2.is_empty() => {
            Some(AmbientGen::new(a, nominal, model, fs, |j| {
                rng(seed, stream::AMBIENT_MODE, j as u64)
            })?)
        }
        _ => None,
    };
    let lp_template = if vehicles.iter().any(|v| v.dynamic_rel > 0.0) {
        Some(SosFilter::new(&butter(
            4,
            BandKind::LowPass(roughness_lowpass_hz),
            fs,
        )?))
    } else {
        None
    };
    let mut active: Vec<Load> = hits.iter().cloned().map(Load::Hit).collect();
    for (v, veh) in vehicles.iter().enumerate() {
        let rough = match (&lp_template, veh.dynamic_rel > 0.0) {
            (Some(lp), true) => Some(Roughness {
                scale: 1.0 / noise_gain(lp, fs, roughness_lowpass_hz),
                lp: lp.clone(),
                rng: rng(seed, stream::VEHICLE, v as u64),
            }),
            _ => None,
        };
        active.push(Load::Vehicle(veh.clone(), rough.map(Box::new)));
    }
    let bs = em.block_samples;
    let n_blocks = ((duration_s * fs).round() as u64).div_ceil(bs as u64);
    let nch = layout.len();
    let nm = model.modes.len();
    let phis: Vec<Vec<f64>> = layout
        .iter()
        .map(|s| {
            (0..nm)
                .map(|j| {
                    if s.has_geometry() && s.axis == "z" {
                        model.phi(j, s.x_m, s.y_m)
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let mut rows = vec![0.0; bs * nch];
    let mut modal_bg = Vec::new();
    let mut force = vec![0.0; nm];
    let mut acc = vec![0.0; nm];
    for b in 0..n_blocks {
        if let Some(g) = bg.as_mut() {
            g.fill(bs, &mut modal_bg);
        }
        for k in 0..bs {
            let n = b * bs as u64 + k as u64;
            // Middle of the interval the force is held over.
            let t = (n as f64 + 0.5) * dt;
            force.iter_mut().for_each(|f| *f = 0.0);
            for load in active.iter_mut() {
                match load {
                    Load::Hit(h) => {
                        let tau = t - h.t_s;
                        if (0.0..h.pulse_s).contains(&tau) {
                            let p = h.peak_n * (PI * tau / h.pulse_s).sin();
                            for (j, f) in force.iter_mut().enumerate() {
                                *f += model.phi(j, h.x_m, h.y_m) * p;
                            }
                        }
                    }
                    Load::Vehicle(v, rough) => {
                        let tau = t - v.t_s;
                        let x = v.speed_mps * tau;
                        if !(tau >= 0.0 && x <= span) {
                            continue;
                        }
                        let x = if v.backward { span - x } else { x };
                        let dynamic = match rough.as_mut() {
                            Some(r) => {
                                let w: f64 = StandardNormal.sample(&mut r.rng);
                                r.lp.process_sample(w) * r.scale * v.dynamic_rel
                            }
                            None => 0.0,
                        };
                        // Downward load: negative along the upward z axis.
                        let p = -v.weight_n * (1.0 + dynamic);
                        for (j, f) in force.iter_mut().enumerate() {
                            *f += model.phi(j, x, v.lane_y_m) * p;
                        }
                    }
                }
            }
            for j in 0..nm {
                acc[j] = sdofs[j].step(force[j]);
                if bg.is_some() {
                    acc[j] += modal_bg[j * bs + k];
                }
            }
            for (c, phi) in phis.iter().enumerate() {
                rows[k * nch + c] = phi.iter().zip(&acc).map(|(p, a)| p * a).sum();
            }
        }
        em.emit(&rows, sink)?;
    }
    Ok((loads, n_blocks))
}

/// Impulse campaign: the hits as listed.
#[allow(clippy::too_many_arguments)]
pub(crate) fn impulse(
    a: &Impulse,
    fs: f64,
    seed: u64,
    nominal: &ModalModel,
    model: &ModalModel,
    layout: &[Sensor],
    em: &mut Emitter<'_>,
    sink: &mut dyn Sink,
) -> Result<(Vec<LoadTruth>, u64), SynthError> {
    let loads = a.hits.iter().map(hit_truth).collect();
    let bg = Ambient {
        duration_s: a.duration_s,
        mode_rms_mps2: a.background_mode_rms_mps2.clone(),
        force_lowpass_hz: a.background_lowpass_hz,
    };
    generate(
        a.duration_s,
        loads,
        &a.hits,
        &[],
        1.0,
        Some(bg),
        fs,
        seed,
        nominal,
        model,
        layout,
        em,
        sink,
    )
}

/// Traffic campaign: the listed vehicles and the random arrivals.
#[allow(clippy::too_many_arguments)]
pub(crate) fn traffic(
    t: &Traffic,
    fs: f64,
    seed: u64,
    nominal: &ModalModel,
    model: &ModalModel,
    layout: &[Sensor],
    em: &mut Emitter<'_>,
    sink: &mut dyn Sink,
) -> Result<(Vec<LoadTruth>, u64), SynthError> {
    let vs = vehicles(t, seed);
    let loads = vs.iter().map(|v| vehicle_truth(v, model.span_m)).collect();
    let bg = Ambient {
        duration_s: t.duration_s,
        mode_rms_mps2: t.background_mode_rms_mps2.clone(),
        force_lowpass_hz: t.background_lowpass_hz,
    };
    generate(
        t.duration_s,
        loads,
        &[],
        &vs,
        t.roughness_lowpass_hz,
        Some(bg),
        fs,
        seed,
        nominal,
        model,
        layout,
        em,
        sink,
    )
}
