//! Model updating (sec. 4.3.2): J1 of eqs. 2-4 minimised over a box by the
//! optimiser `identify` uses (several seeded runs, as GA1-GA4), with the
//! tables 4-6 of the result and what the data pin down.
//!
//! J1 = 1/3 sqrt(sum_i w_f r_f,i^2) + 1/3 sqrt(sum_i w_m r_m,i^2) +
//! 1/3 sqrt(sum_i w_d r_d,i^2), r_f = (f_num - f_exp) / f_exp,
//! r_m^2 = (1 - sqrt(MAC))^2 / MAC, r_d = (d_num - d_exp) / d_exp; the
//! paper's weights 0.6 / 0.1 / 0.3. Modes are matched by MAC
//! ([`super::modes`]); an unmatched measured mode counts r_f = 1 and
//! MAC = [`UNMATCHED_MAC`]; a failed analysis is +infinity.
//!
//! Parameters: any of table 3's (within its limits, searched in its units)
//! and, beyond the paper, the deck-to-stringer connection
//! ([`UParam::ClampSlip`]): the clamps' slip stiffness times a factor
//! searched as log10 in [-2, 0] (x0.01..x1), since table 3 has no parameter
//! that can soften the deck diaphragm that stiffens modes 2 and 3
//! (`fe` module docs).
//!
//! The solution is the run with the lowest J1 (the paper chose GA2 by the
//! least change from the initial values; the spread across runs is
//! reported instead). What the data pin down: the linearised Bayesian
//! update at the solution, with the residuals' Jacobian in ln(parameter)
//! (central differences), measurement standard deviations of 1 % on
//! frequencies and 2 % on the sag, and the prior of each parameter (table
//! 3's coefficient of variation; the connection: uniform in ln over its
//! box, std ln(100)/sqrt(12)). A parameter is identified when its posterior
//! standard deviation is below half its prior's.

use super::eval::{Evaluator, Response};
use super::modes::UNMATCHED_MAC;
use super::UpdatingError;
use crate::fe::{FeParams, ParamId, Workspace};
use crate::identify::optim::{run_many, Bounds, OptimConfig, RunResult};
use crate::progress::Progress;
use serde::Serialize;

/// An updatable parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UParam {
    Table(ParamId),
    /// Beyond the paper: the clamp slip stiffness factor (log10 searched).
    ClampSlip,
}

pub const CLAMP_SLIP_KEY: &str = "clamp_slip";
/// log10 of the slip factor's box.
pub const CLAMP_SLIP_LOG10: (f64, f64) = (-2.0, 0.0);

impl UParam {
    pub fn from_key(k: &str) -> Option<UParam> {
        if k == CLAMP_SLIP_KEY {
            return Some(UParam::ClampSlip);
        }
        ParamId::from_key(k).map(UParam::Table)
    }
    pub fn key(&self) -> &'static str {
        match self {
            UParam::Table(p) => p.key(),
            UParam::ClampSlip => CLAMP_SLIP_KEY,
        }
    }
    pub fn symbol(&self) -> &'static str {
        match self {
            UParam::Table(p) => p.symbol(),
            UParam::ClampSlip => "k_slip/k_slip,0",
        }
    }
    pub fn unit(&self) -> &'static str {
        match self {
            UParam::Table(p) => p.unit_scale().0,
            UParam::ClampSlip => "x nominal",
        }
    }
    /// Search box in search coordinates (table units; log10 for the slip).
    pub fn bounds(&self) -> (f64, f64) {
        match self {
            UParam::Table(p) => {
                let pr = super::dist::table3(*p);
                let s = p.unit_scale().1;
                (pr.lo / s, pr.hi / s)
            }
            UParam::ClampSlip => CLAMP_SLIP_LOG10,
        }
    }
    /// Search coordinate -> the value reported (table units; the factor).
    pub fn display(&self, x: f64) -> f64 {
        match self {
            UParam::Table(_) => x,
            UParam::ClampSlip => 10f64.powf(x),
        }
    }
    /// Prior std of ln(value).
    pub fn prior_ln_std(&self) -> f64 {
        match self {
            UParam::Table(p) => {
                let pr = super::dist::table3(*p);
                pr.std / pr.mean
            }
            UParam::ClampSlip => (100f64).ln() / 12f64.sqrt(),
        }
    }
    pub fn beyond_paper(&self) -> bool {
        matches!(self, UParam::ClampSlip)
    }
}

/// Parameters and slip factor of a search point.
pub fn apply(base: &FeParams, params: &[UParam], x: &[f64]) -> (FeParams, f64) {
    let mut p = *base;
    let mut slip = 1.0;
    for (u, &v) in params.iter().zip(x) {
        match u {
            UParam::Table(id) => p.set(*id, v * id.unit_scale().1),
            UParam::ClampSlip => slip = 10f64.powf(v),
        }
    }
    (p, slip)
}

/// The initial point: nominal values, slip factor 1.
pub fn initial(base: &FeParams, params: &[UParam]) -> Vec<f64> {
    params
        .iter()
        .map(|u| match u {
            UParam::Table(id) => base.get(*id) / id.unit_scale().1,
            UParam::ClampSlip => 0.0,
        })
        .collect()
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Weights {
    pub frequency: f64,
    pub mac: f64,
    pub sag: f64,
}

impl Weights {
    pub const PAPER: Weights = Weights {
        frequency: 0.6,
        mac: 0.1,
        sag: 0.3,
    };
}

/// Eq. 2 for one response.
pub fn j1(r: &Response, measured_hz: &[f64], sag_mm: f64, w: &Weights) -> f64 {
    let (mut sf, mut sm) = (0.0, 0.0);
    for (k, &fe) in measured_hz.iter().enumerate() {
        let (rf, mac) = match (r.frequency_hz[k], r.mac[k]) {
            (f, m) if f.is_finite() && m.is_finite() => ((f - fe) / fe, m.max(UNMATCHED_MAC)),
            _ => (1.0, UNMATCHED_MAC),
        };
        sf += w.frequency * rf * rf;
        sm += w.mac * (1.0 - mac.sqrt()).powi(2) / mac;
    }
    let rd = (r.sag_mm - sag_mm) / sag_mm;
    (sf.sqrt() + sm.sqrt() + (w.sag * rd * rd).sqrt()) / 3.0
}

#[derive(Debug, Clone, Serialize)]
pub struct UpdateConfig {
    pub parameters: Vec<UParam>,
    pub weights: Weights,
    pub optim: OptimConfig,
    pub runs: usize,
    pub seed: u64,
    #[serde(skip)]
    pub threads: usize,
    /// A step `run k/n` per finished optimiser run.
    #[serde(skip)]
    pub progress: Progress,
}

#[derive(Debug, Clone, Serialize)]
pub struct ModeRow {
    pub measured_hz: f64,
    pub before_hz: f64,
    pub after_hz: f64,
    pub error_before_pct: f64,
    pub error_after_pct: f64,
    pub mac_before: f64,
    pub mac_after: f64,
    /// The matched FE mode (0-based, ascending frequency), after updating.
    pub fe_mode_after: Option<usize>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SagRow {
    pub measured: f64,
    pub before: f64,
    pub after: f64,
    pub error_before_pct: f64,
    pub error_after_pct: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ParamResult {
    pub name: String,
    pub symbol: String,
    pub unit: String,
    /// Not one of the paper's table 3 parameters.
    pub beyond_paper: bool,
    pub lower: f64,
    pub upper: f64,
    pub initial: f64,
    pub updated: f64,
    pub change_pct: f64,
    /// The best value of every run.
    pub runs: Vec<f64>,
    /// Range of the runs' values over the box width (%).
    pub run_spread_pct_of_box: f64,
    /// Linearised posterior std over prior std (ln scale).
    pub posterior_over_prior: f64,
    /// Posterior std of ln(value) x 100: about the +-% the data leave.
    pub posterior_pct: f64,
    pub identified: bool,
    /// Ends within 1 % of the box width from a limit.
    pub at_limit: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    pub run: usize,
    pub j1: f64,
    pub evaluations: usize,
    pub generations: usize,
    /// Best J1 after each generation.
    pub history: Vec<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct UpdateResult {
    pub config: UpdateConfig,
    pub modes: Vec<ModeRow>,
    pub sag_mm: SagRow,
    pub parameters: Vec<ParamResult>,
    pub j1_before: f64,
    pub j1_after: f64,
    pub chosen_run: usize,
    pub runs: Vec<RunSummary>,
    pub identifiability_rule: String,
    /// The updated parameters (SI) and slip factor, for the modal model.
    #[serde(skip)]
    pub updated_params: FeParams,
    #[serde(skip)]
    pub updated_slip: f64,
}

fn pct(a: f64, b: f64) -> f64 {
    (a - b) / b * 100.0
}

/// Residuals the identifiability uses: frequencies (1 % std) and sag (2 %).
fn scaled_residuals(r: &Response, measured_hz: &[f64], sag_mm: f64) -> Vec<f64> {
    let mut v: Vec<f64> = measured_hz
        .iter()
        .enumerate()
        .map(|(k, &fe)| {
            let f = r.frequency_hz[k];
            if f.is_finite() {
                (f - fe) / fe / 0.01
            } else {
                100.0
            }
        })
        .collect();
    v.push((r.sag_mm - sag_mm) / sag_mm / 0.02);
    v
}

/// Inverse of a small symmetric positive definite matrix (Cholesky).
#[allow(clippy::needless_range_loop)]
fn spd_inverse(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut inv = vec![vec![0.0; n]; n];
    for c in 0..n {
        // Solve L L^T x = e_c.
        let mut y = vec![0.0; n];
        for i in 0..n {
            let b = if i == c { 1.0 } else { 0.0 };
            y[i] = (b - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
        }
        for i in (0..n).rev() {
            y[i] = (y[i] - (i + 1..n).map(|k| l[k][i] * y[k]).sum::<f64>()) / l[i][i];
        }
        for i in 0..n {
            inv[i][c] = y[i];
        }
    }
    Some(inv)
}

pub fn run_update(ev: &Evaluator, cfg: &UpdateConfig) -> Result<UpdateResult, UpdatingError> {
    if cfg.parameters.is_empty() {
        return Err(UpdatingError::Config("no parameter to update".into()));
    }
    if cfg.runs == 0 {
        return Err(UpdatingError::Config("at least one run".into()));
    }
    let base = ev.model.nominal;
    let params = &cfg.parameters;
    let measured_hz: Vec<f64> = ev.targets.modes.iter().map(|m| m.frequency_hz).collect();
    let sag = ev.targets.sag_mm;
    let w = cfg.weights;
    let (lo, hi): (Vec<f64>, Vec<f64>) = params.iter().map(|u| u.bounds()).unzip();
    let bounds = Bounds { lo, hi };
    let eval = |x: &[f64], ws: &mut Workspace| -> Option<Response> {
        let (p, slip) = apply(&base, params, x);
        ev.evaluate(&p, slip, ws).ok().map(|(r, _)| r)
    };
    let make = || {
        let mut ws = ev.model.workspace();
        let (mh, eval) = (&measured_hz, &eval);
        move |x: &[f64]| match eval(x, &mut ws) {
            Some(r) => j1(&r, mh, sag, &w),
            None => f64::INFINITY,
        }
    };
    let runs: Vec<RunResult> = run_many(
        make,
        &bounds,
        &cfg.optim,
        cfg.runs,
        cfg.seed,
        cfg.threads,
        &cfg.progress,
    )
    .map_err(|e| UpdatingError::Config(e.to_string()))?;
    let chosen = (0..runs.len())
        .min_by(|&a, &b| runs[a].f.total_cmp(&runs[b].f).then(a.cmp(&b)))
        .expect("at least one run");
    let x0 = initial(&base, params);
    let xb = runs[chosen].x.clone();
    let mut ws = ev.model.workspace();
    let before = eval(&x0, &mut ws)
        .ok_or_else(|| UpdatingError::Config("the initial model does not solve".into()))?;
    let after = eval(&xb, &mut ws)
        .ok_or_else(|| UpdatingError::Config("the updated model does not solve".into()))?;
    // Jacobian of the scaled residuals in ln(value) at the solution.
    let r0 = scaled_residuals(&after, &measured_hz, sag);
    let mut jac = vec![vec![0.0; params.len()]; r0.len()];
    let h = 0.01;
    for (j, u) in params.iter().enumerate() {
        // d ln(value) = h: table units scale by e^h, log10 moves by h / ln 10.
        let mut step = |s: f64| -> Vec<f64> {
            let mut x = xb.clone();
            x[j] = match u {
                UParam::Table(_) => xb[j] * (s * h).exp(),
                UParam::ClampSlip => xb[j] + s * h / std::f64::consts::LN_10,
            };
            match eval(&x, &mut ws) {
                Some(r) => scaled_residuals(&r, &measured_hz, sag),
                None => r0.clone(),
            }
        };
        let (p, m) = (step(1.0), step(-1.0));
        for i in 0..r0.len() {
            jac[i][j] = (p[i] - m[i]) / (2.0 * h);
        }
    }
    let n = params.len();
    let mut info = vec![vec![0.0; n]; n];
    for a in 0..n {
        for b in 0..n {
            info[a][b] = (0..r0.len()).map(|i| jac[i][a] * jac[i][b]).sum();
        }
        info[a][a] += 1.0 / params[a].prior_ln_std().powi(2);
    }
    let cov = spd_inverse(&info);
    let mut parameters = Vec::new();
    for (j, u) in params.iter().enumerate() {
        let (l, hgh) = u.bounds();
        let vals: Vec<f64> = runs.iter().map(|r| r.x[j]).collect();
        let spread = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - vals.iter().cloned().fold(f64::INFINITY, f64::min);
        let post = cov.as_ref().map_or(f64::NAN, |c| c[j][j].max(0.0).sqrt());
        let ratio = post / u.prior_ln_std();
        let (ini, upd) = (u.display(x0[j]), u.display(xb[j]));
        parameters.push(ParamResult {
            name: u.key().into(),
            symbol: u.symbol().into(),
            unit: u.unit().into(),
            beyond_paper: u.beyond_paper(),
            lower: u.display(l),
            upper: u.display(hgh),
            initial: ini,
            updated: upd,
            change_pct: pct(upd, ini),
            runs: vals.iter().map(|&v| u.display(v)).collect(),
            run_spread_pct_of_box: spread / (hgh - l) * 100.0,
            posterior_over_prior: ratio,
            posterior_pct: post * 100.0,
            identified: ratio < 0.5,
            at_limit: (xb[j] - l).min(hgh - xb[j]) < 0.01 * (hgh - l),
        });
    }
    let modes = measured_hz
        .iter()
        .enumerate()
        .map(|(k, &m)| ModeRow {
            measured_hz: m,
            before_hz: before.frequency_hz[k],
            after_hz: after.frequency_hz[k],
            error_before_pct: pct(before.frequency_hz[k], m),
            error_after_pct: pct(after.frequency_hz[k], m),
            mac_before: before.mac[k],
            mac_after: after.mac[k],
            fe_mode_after: after.fe_index[k],
        })
        .collect();
    let (updated_params, updated_slip) = apply(&base, params, &xb);
    Ok(UpdateResult {
        config: cfg.clone(),
        modes,
        sag_mm: SagRow {
            measured: sag,
            before: before.sag_mm,
            after: after.sag_mm,
            error_before_pct: pct(before.sag_mm, sag),
            error_after_pct: pct(after.sag_mm, sag),
        },
        parameters,
        j1_before: j1(&before, &measured_hz, sag, &w),
        j1_after: runs[chosen].f,
        chosen_run: chosen,
        runs: runs
            .iter()
            .enumerate()
            .map(|(i, r)| RunSummary {
                run: i,
                j1: r.f,
                evaluations: r.evaluations,
                generations: r.generations,
                history: r.history.clone(),
            })
            .collect(),
        identifiability_rule: "identified: linearised posterior std of ln(value) below half the prior's \
             (frequencies 1 %, sag 2 % measurement std; prior: table 3's CV, the connection uniform in ln over x0.01..x1)"
            .into(),
        updated_params,
        updated_slip,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::{FeModel, StructureSpec};
    use crate::updating::{MeasuredMode, Targets};

    #[test]
    fn j1_is_eq_2_by_hand() {
        let r = Response {
            frequency_hz: vec![11.0, 9.0],
            mac: vec![0.81, 1.0],
            fe_index: vec![Some(0), Some(1)],
            sag_mm: 12.0,
        };
        // r_f = 0.1, -0.1; r_m^2 = (1 - 0.9)^2 / 0.81, 0; r_d = 0.2.
        let want =
            ((0.6 * 0.02f64).sqrt() + (0.1 * 0.01 / 0.81f64).sqrt() + (0.3 * 0.04f64).sqrt()) / 3.0;
        let got = j1(&r, &[10.0, 10.0], 10.0, &Weights::PAPER);
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        // Unmatched: r_f = 1, MAC 0.01.
        let mut u = r.clone();
        u.frequency_hz[1] = f64::NAN;
        u.mac[1] = f64::NAN;
        assert!(j1(&u, &[10.0, 10.0], 10.0, &Weights::PAPER) > got + 0.2);
    }

    /// A coarse deck (fast in the dev profile) is the truth with known
    /// parameters; its modes at the reference sensors and its sag are the
    /// targets.
    fn synthetic(truth: &FeParams, slip: f64) -> Evaluator {
        let mut spec = StructureSpec::reference();
        spec.mesh.elements_per_bay = 1;
        spec.mesh.deck_elements_between_stringers = 1;
        let model = FeModel::new(spec, FeParams::nominal()).unwrap();
        let points: Vec<(f64, f64)> = crate::campaign::reference_layout(9.7)
            .iter()
            .map(|s| (s.x_m, s.y_m))
            .collect();
        let mut ws = model.workspace();
        let a = model.analyse_with_slip(truth, slip, 3, &mut ws).unwrap();
        let modes = a
            .modes
            .iter()
            .map(|m| MeasuredMode {
                frequency_hz: m.frequency_hz,
                shape: model.shape_at(m, &points),
            })
            .collect();
        let targets = Targets {
            sensors: (1..=18).map(|i| format!("A{i:02}")).collect(),
            points,
            modes,
            sag_mm: a.sag_m * 1e3,
            source: "synthetic".into(),
        };
        Evaluator::new(model, targets)
    }

    #[test]
    fn synthetic_updating_recovers_the_identifiable_parameters() {
        let mut truth = FeParams::nominal();
        truth.set(ParamId::E1C, 150e9);
        truth.set(ParamId::RhoGfrp, 1750.0);
        let slip = 0.1;
        let ev = synthetic(&truth, slip);
        let cfg = UpdateConfig {
            parameters: vec![
                UParam::Table(ParamId::E1C),
                UParam::Table(ParamId::RhoGfrp),
                UParam::ClampSlip,
            ],
            weights: Weights::PAPER,
            optim: OptimConfig {
                population: 12,
                generations: 25,
                ..OptimConfig::paper_de()
            },
            runs: 2,
            seed: 3,
            threads: 2,
            progress: Default::default(),
        };
        let t = std::time::Instant::now();
        let r = run_update(&ev, &cfg).unwrap();
        eprintln!(
            "synthetic updating: {:?}, J1 {} -> {}",
            t.elapsed(),
            r.j1_before,
            r.j1_after
        );
        for p in &r.parameters {
            eprintln!(
                "{} {} -> {} (runs {:?}) post/prior {:.2} identified {}",
                p.name, p.initial, p.updated, p.runs, p.posterior_over_prior, p.identified
            );
        }
        assert!(
            r.j1_after < 0.1 * r.j1_before,
            "{} vs {}",
            r.j1_after,
            r.j1_before
        );
        let get = |k: &str| r.parameters.iter().find(|p| p.name == k).unwrap();
        // The data pin these down, and the updating finds them.
        assert!(get("e1_c").identified && get("clamp_slip").identified);
        assert!(
            (get("e1_c").updated / 150.0 - 1.0).abs() < 0.03,
            "{}",
            get("e1_c").updated
        );
        assert!(
            (get("clamp_slip").updated / slip - 1.0).abs() < 0.15,
            "{}",
            get("clamp_slip").updated
        );
        for m in &r.modes {
            assert!(m.error_after_pct.abs() < 0.5, "{m:?}");
            assert!(m.mac_after > 0.99, "{m:?}");
        }
        assert!(r.sag_mm.error_after_pct.abs() < 0.5);
        // Same seed, same result (serialised), whatever the thread count.
        let one = run_update(
            &ev,
            &UpdateConfig {
                threads: 1,
                ..cfg.clone()
            },
        )
        .unwrap();
        assert_eq!(
            serde_json::to_string(&one).unwrap(),
            serde_json::to_string(&r).unwrap()
        );
    }
}
