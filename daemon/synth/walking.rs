//! Walking campaigns: subjects drawn once, crossings simulated one at a time
//! with `crate::model` and streamed out as soon as their samples are final.
//!
//! Each crossing is simulated from rest with a free-decay tail long enough
//! for the slowest mode to fall to 1e-5 of its amplitude; the tail's part that
//! reaches into the next crossing is added to it (superposition). That is
//! exact for the deck on its own; while the next walker is on the span the
//! effect of its body on the small residual (~1e-3 of a peak after the
//! default 10 s of quiet) is neglected.

use super::damage::ou_wander;
use super::scenario::{DirectionPlan, Scenario, Walking};
use super::{rng, stream, CrossingTruth, Sink, SubjectTruth, SynthError};
use crate::campaign::{Sensor, Trial};
use crate::model::transfer::{vdlf, vdlf_phase};
use crate::model::{
    ActuatorWeight, Body, Direction, Harmonics, ModalModel, Path, Prediction, SensorPoint,
    SimConfig, Simulator, StepFrequency, WalkerModel, GRAVITY,
};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

use super::emit::Emitter;

/// Rate of the step-frequency profile handed to the simulator (Hz); the
/// wander is far slower, linear interpolation between samples is smooth.
const PROFILE_RATE_HZ: f64 = 50.0;
/// The paper's search box (sec. 4.6) bounds the drawn GLFs.
const GLF_BOX: [(f64, f64); 4] = [(0.01, 0.30), (0.01, 0.30), (0.01, 0.20), (0.01, 0.20)];

fn normal(r: &mut impl Rng) -> f64 {
    StandardNormal.sample(r)
}

/// Draws one value: exactly the mean when the spread is zero, else normal
/// and clamped to `[lo, hi]`.
fn draw(r: &mut impl Rng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    let z = normal(r);
    if sd > 0.0 {
        (mean + sd * z).clamp(lo, hi)
    } else {
        mean
    }
}

pub(crate) fn draw_subjects(sc: &Scenario, w: &Walking, seed: u64) -> Vec<SubjectTruth> {
    let h = &sc.hsi;
    let v = &w.variation;
    w.subjects
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut r = rng(seed, stream::SUBJECTS, i as u64);
            let ratio = draw(&mut r, h.mass_ratio, v.mass_ratio_sd, 0.9, 1.0);
            let f_h = draw(&mut r, h.frequency_hz, v.frequency_sd_hz, 1.5, 3.0);
            let z_h = draw(&mut r, h.damping_ratio, v.damping_sd, 0.1, 0.6);
            let glf = std::array::from_fn(|k| {
                let (lo, hi) = GLF_BOX[k];
                draw(&mut r, h.glf[k], v.glf_rel_sd * h.glf[k], lo, hi)
            });
            SubjectTruth {
                id: s.id.clone(),
                mass_kg: s.mass_kg,
                body: Body {
                    mass_kg: ratio * s.mass_kg,
                    frequency_hz: f_h,
                    damping_ratio: z_h,
                },
                glf,
            }
        })
        .collect()
}

/// Solver settings for output rate `fs`: integration steps of at most
/// 1/1280 s (RK4 error far below sensor noise for modes up to ~20 Hz, see
/// the model's convergence test), dense output in between.
pub(crate) fn sim_config(fs: f64, tail_s: f64) -> SimConfig {
    let (substeps, dense) = if fs >= 1280.0 {
        (1, ((fs / 1280.0).floor() as u32).clamp(1, 64))
    } else {
        ((1280.0 / fs).ceil() as u32, 1)
    };
    SimConfig {
        output_rate_hz: fs,
        substeps,
        samples_per_step: dense,
        tail_s,
    }
}

/// Free-decay time for the slowest mode to fall to 1e-5, capped at 60 s.
fn decay_tail_s(m: &ModalModel) -> f64 {
    let slowest = m
        .modes
        .iter()
        .map(|md| md.damping_ratio * md.omega())
        .fold(f64::INFINITY, f64::min);
    if slowest > 0.0 {
        (11.5 / slowest).min(60.0)
    } else {
        60.0
    }
}

/// The sensor nearest midspan on the centre line: the comfort channel.
pub(crate) fn comfort_sensor(layout: &[Sensor], span: f64) -> Option<usize> {
    layout
        .iter()
        .enumerate()
        .filter(|(_, s)| s.has_geometry())
        .min_by(|(_, a), (_, b)| {
            let da = (a.x_m - span / 2.0).hypot(a.y_m);
            let db = (b.x_m - span / 2.0).hypot(b.y_m);
            da.total_cmp(&db)
        })
        .map(|(i, _)| i)
}

struct Plan {
    truth: CrossingTruth,
    walker: WalkerModel,
    step: StepFrequency,
    path: Path,
    enter_n: u64,
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn generate(
    sc: &Scenario,
    w: &Walking,
    seed: u64,
    model: &ModalModel,
    layout: &[Sensor],
    em: &mut Emitter,
    sink: &mut dyn Sink,
    subjects: &[SubjectTruth],
) -> Result<(Vec<CrossingTruth>, u64), SynthError> {
    let fs = sc.sample_rate_hz;
    let span = model.span_m;
    let nch = layout.len();
    let geo: Vec<usize> = (0..nch)
        .filter(|&i| layout[i].has_geometry() && layout[i].axis == "z")
        .collect();
    let points: Vec<SensorPoint> = geo
        .iter()
        .map(|&i| SensorPoint {
            x_m: layout[i].x_m,
            y_m: layout[i].y_m,
        })
        .collect();
    let comfort = comfort_sensor(layout, span).and_then(|c| geo.iter().position(|&g| g == c));

    // The crossing plan, with its random draws, before anything is simulated.
    let mut plans: Vec<Plan> = Vec::new();
    let mut next_enter = (w.lead_in_s * fs).round() as u64;
    let mut per_subject = vec![0u32; subjects.len()];
    for series in &w.series {
        for sid in &series.subjects {
            let si =
                subjects
                    .iter()
                    .position(|s| &s.id == sid)
                    .ok_or_else(|| SynthError::Invalid {
                        field: "campaign.series.subjects",
                        reason: format!("unknown subject {sid}"),
                    })?;
            let subj = &subjects[si];
            for _ in 0..series.crossings {
                let k = plans.len();
                let mut r = rng(seed, stream::CROSSINGS, k as u64);
                per_subject[si] += 1;
                let z_speed = normal(&mut r);
                let speed =
                    (series.speed_mps + w.speed_sd_mps * z_speed).max(0.3 * series.speed_mps);
                let u: f64 = r.random();
                let entry_phase = if w.random_entry_phase {
                    2.0 * PI * u
                } else {
                    0.0
                };
                let dir = match (w.direction, k % 2) {
                    (DirectionPlan::Alternate, 1) => Direction::Backward,
                    _ => Direction::Forward,
                };
                let exit_s = span / speed;
                let n_prof = ((exit_s + 1.0) * PROFILE_RATE_HZ).ceil() as usize + 1;
                let wander = ou_wander(
                    n_prof,
                    1.0 / PROFILE_RATE_HZ,
                    w.step_wander.sigma_hz,
                    w.step_wander.tau_s,
                    &mut r,
                );
                let hz: Vec<f64> = wander
                    .iter()
                    .map(|d| (series.step_hz + d).max(0.05))
                    .collect();
                let on = ((exit_s * PROFILE_RATE_HZ).ceil() as usize + 1).min(hz.len());
                let step_mean = hz[..on].iter().sum::<f64>() / on as f64;
                let glf: [f64; 4] = std::array::from_fn(|i| subj.glf[i] * sc.load_factor_scale);
                // Step phase theta0 at entry: harmonic r shifts by r theta0.
                let base = Harmonics::paper(glf);
                let phases: [f64; 4] =
                    std::array::from_fn(|i| base.phases_rad[i] + (i as f64 + 1.0) * entry_phase);
                let walker = if sc.hsi.enabled {
                    WalkerModel::Msda {
                        body: subj.body.clone(),
                        glf: Harmonics {
                            factors: glf,
                            phases_rad: phases,
                        },
                        weight: ActuatorWeight::Walker {
                            mass_kg: subj.mass_kg,
                        },
                    }
                } else {
                    // Eq. (14) without the body: the force the MSD + external
                    // force model puts on the deck, at the metronome frequency.
                    let v = vdlf(&subj.body, &glf, series.step_hz);
                    let lag = vdlf_phase(&subj.body, series.step_hz);
                    WalkerModel::MovingForce {
                        weight_n: subj.mass_kg * GRAVITY,
                        dlf: Harmonics {
                            factors: v,
                            phases_rad: std::array::from_fn(|i| phases[i] + lag[i] + PI),
                        },
                    }
                };
                let enter_n = next_enter;
                let exit_ns_rel = (exit_s * 1e9).round() as u64;
                let trial = Trial {
                    trial: format!("{}-T{}", subj.id, per_subject[si]),
                    subject: subj.id.clone(),
                    mass_kg: subj.mass_kg,
                    step_hz: series.step_hz,
                    speed_mps: speed,
                    direction: match dir {
                        Direction::Forward => "+x".into(),
                        Direction::Backward => "-x".into(),
                    },
                    lane_y_m: sc.lane_y_m,
                    enter_ns: em.sample_ns(enter_n),
                    exit_ns: em.sample_ns(enter_n) + exit_ns_rel,
                };
                next_enter = enter_n + ((exit_s + w.quiet_s) * fs).ceil() as u64;
                plans.push(Plan {
                    truth: CrossingTruth {
                        trial,
                        walker: walker.clone(),
                        step_hz_mean: step_mean,
                        entry_phase_rad: entry_phase,
                        exit_s,
                        peak_comfort_mps2: 0.0,
                    },
                    walker,
                    step: StepFrequency::Profile {
                        rate_hz: PROFILE_RATE_HZ,
                        hz,
                    },
                    path: Path::Crossing {
                        speed_mps: speed,
                        lane_y_m: sc.lane_y_m,
                        direction: dir,
                    },
                    enter_n,
                });
            }
        }
    }
    let end_n = next_enter;
    let bs = em.block_samples as u64;
    let n_blocks = end_n.div_ceil(bs);

    let tail = decay_tail_s(model);
    let mut sim = Simulator::new();
    let mut pred = Prediction::default();
    // Physical response from sample `acc_start` on, sample-major.
    let mut acc: Vec<f64> = Vec::new();
    let mut acc_start: u64 = 0;
    let mut pending: std::collections::VecDeque<Trial> = Default::default();
    let mut out = Vec::with_capacity(plans.len());
    let mut zeros = Vec::new();
    for k in 0..plans.len() {
        let p = &plans[k];
        let remaining = (end_n - p.enter_n) as f64 / fs;
        let cfg = sim_config(fs, tail.min((remaining - p.truth.exit_s).max(0.0)));
        sim.run(model, &p.walker, &p.step, &p.path, &points, &cfg, &mut pred)?;
        let len = pred.accel.first().map_or(0, Vec::len);
        let off = (p.enter_n - acc_start) as usize;
        if acc.len() < (off + len) * nch {
            acc.resize((off + len) * nch, 0.0);
        }
        for (gi, &c) in geo.iter().enumerate() {
            for (i, &a) in pred.accel[gi].iter().enumerate() {
                acc[(off + i) * nch + c] += a;
            }
        }
        let mut t = p.truth.clone();
        t.peak_comfort_mps2 = comfort.map_or(0.0, |c| {
            pred.accel[c].iter().fold(0.0f64, |m, &a| m.max(a.abs()))
        });
        pending.push_back(t.trial.clone());
        out.push(t);
        // Everything before the next walker steps on is final.
        let limit = plans.get(k + 1).map_or(end_n, |q| q.enter_n);
        let mut consumed = 0usize;
        while em.next_block < n_blocks {
            let b0 = em.block_start(em.next_block);
            let b1 = b0 + bs;
            if b1 > limit && k + 1 < plans.len() {
                break;
            }
            let r0 = (b0 - acc_start) as usize * nch;
            let r1 = (b1 - acc_start) as usize * nch;
            if acc.len() < r1 {
                acc.resize(r1, 0.0);
            }
            zeros.clear();
            zeros.extend_from_slice(&acc[r0..r1]);
            em.emit(&zeros, sink)?;
            consumed = r1;
            let end_ns = em.sample_ns(b1);
            while pending.front().is_some_and(|t| t.enter_ns < end_ns) {
                if let Some(t) = pending.pop_front() {
                    sink.trial(&t)?;
                }
            }
        }
        acc.drain(..consumed);
        acc_start += (consumed / nch) as u64;
    }
    Ok((out, n_blocks))
}
