//! Stage 2b of `diagnose`: the physical cause of a structural frequency
//! change (issue 14 item 4).
//!
//! Runs when stage 2 finds the decay frequency off the model's (the
//! `structural_frequency` candidate, adopted or not: the decay is a direct
//! measurement of the structure, and its held-out gain may be hidden by a
//! build-up misfit stage 3 deals with), or the mode-1 shape off: the held-
//! out shape deviation of the base model (below) above
//! `shape_trigger_pp` [1.0], evidence `mode_shape.pattern` (a pattern
//! over many channels, each well within stage 1's `gain_tol`, as one
//! outer stringer's loss makes before its frequency change shows). Every
//! candidate of
//! [`crate::updating::localise`] (one stringer's stiffness, all stringers',
//! added deck mass, the bearings' vertical stiffness) is fitted per fold to
//! what the training trials show: its value is the one whose FE mode 1
//! moves by the median measured / model decay-frequency ratio of those
//! trials (the ratio `structural_frequency` scales by). The fitted change
//! then predicts two things the frequency did not fix, each scored on the
//! held-out subject:
//!
//! * the response: the base model with mode 1's frequency, modal mass and
//!   transverse profile changed as the FE model says, comfort-channel J2
//!   of the held-out trials (a mass change raises the modal mass with the
//!   frequency drop, a stiffness change does not);
//! * the mode-1 shape at the sensors: per mode-1-dominated channel not set
//!   aside by stage 1, the gain of stage 1 (channel amplitude over the
//!   base shape, against the modal amplitude of the other channels) of the
//!   held-out trials against the gain the changed shape predicts, mean
//!   |ln ratio| x 100 (one outer stringer softer twists mode 1).
//!
//! A candidate is consistent when its shape score is within
//! `shape_margin_pp` of the best one's and, among those, its J2 within the
//! adoption margin (`margin_pp` / `margin_rel`) of the best one's, or its
//! predicted mode-1 modal mass within `load_factor_tol` of the best one's:
//! the response amplitude goes as GLF / modal mass, so a modal-mass
//! difference smaller than the walkers' own load scatter is not evidence,
//! whatever the J2 says (the same reason `load_factor` needs a scale off 1
//! by more than that). One consistent
//! candidate that also beats the model before stage 2 on held-out J2, or
//! the base shape's held-out deviation by more than max(`shape_margin_pp`,
//! `margin_rel` x it), is named; several are reported as `ambiguous` with the others as
//! alternatives (with mode 1 alone a softer centre stringer and a uniform
//! change look the same); none as `unexplained`. The size is the value
//! fitted on all trials, its interval +- 2 sqrt(SE^2 + sd_FE^2): SE the
//! jackknife over the folds, sqrt((n-1)/n sum (v_i - mean v)^2), sd_FE
//! the value's spread over FE models with table 3's properties drawn
//! (`PhysicalConfig::fe_draws`): the decay scatter and the FE model's own
//! uncertainty.

use super::{median, Candidate, DiagnoseError, Engine, Pred};
use crate::fe::{FeModel, FeParams};
use crate::updating::localise::{LocaliseConfig, Localiser};
use serde::{Deserialize, Serialize};

/// Seed of the FE draws of [`PhysicalConfig::fe_draws`].
const FE_DRAW_SEED: u64 = 14;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicalConfig {
    /// Run the step at all.
    pub enabled: bool,
    /// Held-out shape score (mean |ln gain ratio| x 100) a candidate may
    /// exceed the best one's by and stay consistent.
    pub shape_margin_pp: f64,
    /// The step also runs, with the decay frequency agreeing, when the
    /// base model's held-out shape deviation exceeds this.
    pub shape_trigger_pp: f64,
    pub localise: LocaliseConfig,
    /// The named candidate is solved again on this many FE models whose
    /// table 3 properties are drawn from their distributions (a seeded
    /// Latin hypercube, `updating::sensitivity::design`): the spread of its
    /// value is the FE model's own uncertainty, added to the interval. 0:
    /// the interval holds the decay scatter only.
    pub fe_draws: usize,
    /// The deck's FE description (`None`: the reference deck); the CLI
    /// passes the configuration's (`[bridge] structure`). Table 3's nominal
    /// properties.
    #[serde(skip)]
    pub structure: Option<crate::fe::StructureSpec>,
}

impl Default for PhysicalConfig {
    fn default() -> Self {
        PhysicalConfig {
            enabled: true,
            shape_margin_pp: 0.5,
            shape_trigger_pp: 1.0,
            localise: LocaliseConfig::default(),
            fe_draws: 8,
            structure: None,
        }
    }
}

/// One physical candidate as fitted and scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicalCandidate {
    /// `stiffness:stringer_centre`, `mass:deck`, ...
    pub parameter: String,
    pub unit: String,
    /// The unchanged value (stiffness factor 1, added mass 0, bearing
    /// stiffness the upper end of its range, standing for rigid).
    pub before: f64,
    /// Fitted on all trials; `None` when the measured frequency is out of
    /// the candidate's reach.
    pub value: Option<f64>,
    /// Relative change (stiffness only).
    pub change_pct: Option<f64>,
    /// Jackknife interval over the folds, in `unit` (for the named
    /// candidate widened by the FE model's spread, `PhysicalCause::fe_sd`).
    pub ci: Option<[f64; 2]>,
    pub ci_pct: Option<[f64; 2]>,
    /// The value's standard deviation over FE models drawn from table 3
    /// (named and ambiguous-consistent candidates; `None` otherwise).
    pub fe_sd: Option<f64>,
    /// Mode-1 modal mass over the unchanged model's at `value`.
    pub modal_mass_ratio: f64,
    /// Held-out comfort J2 (%) and shape score.
    pub held_out_j2: f64,
    pub held_out_shape: f64,
    pub consistent: bool,
}

/// The physical cause of a structural change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicalCause {
    /// `named`, `ambiguous` or `unexplained`.
    pub verdict: String,
    /// The named candidate (`None` unless named).
    pub parameter: Option<String>,
    pub unit: Option<String>,
    pub value: Option<f64>,
    pub change_pct: Option<f64>,
    /// +- 2 sqrt(jackknife SE^2 + fe_sd^2): the decay scatter and the FE
    /// model's uncertainty.
    pub ci: Option<[f64; 2]>,
    pub ci_pct: Option<[f64; 2]>,
    /// The named value's standard deviation over FE models drawn from table
    /// 3 (`PhysicalConfig::fe_draws`), in `unit`; `None` when not drawn.
    pub fe_sd: Option<f64>,
    /// Held-out J2 (%) of the model before stage 2, and of the named (or
    /// best) candidate.
    pub held_out_before: f64,
    pub held_out_after: f64,
    /// Held-out shape score of the base shape.
    pub shape_before: f64,
    /// The consistent ones other than the named one (for `ambiguous`,
    /// all consistent ones).
    pub alternatives: Vec<String>,
    pub candidates: Vec<PhysicalCandidate>,
    /// One line for the human output.
    pub summary: String,
}

/// Mean |ln(g_c / p_k)| x 100 over the channels `used` (c = used[k]) with
/// a finite positive gain; 0 when there is none (no evidence either way).
fn ln_deviation(used: &[usize], g: &[f64], p: &[f64]) -> f64 {
    let v: Vec<f64> = used
        .iter()
        .enumerate()
        .filter(|(_, &c)| g[c].is_finite() && g[c] > 0.0)
        .map(|(k, &c)| 100.0 * (g[c] / p[k]).ln().abs())
        .collect();
    if v.is_empty() {
        0.0
    } else {
        super::mean(v.into_iter())
    }
}

fn jackknife(v: &[f64]) -> Option<f64> {
    let n = v.len();
    if n < 2 {
        return None;
    }
    let m = v.iter().sum::<f64>() / n as f64;
    let ss: f64 = v.iter().map(|x| (x - m).powi(2)).sum();
    Some(((n - 1) as f64 / n as f64 * ss).sqrt())
}

impl Engine<'_> {
    /// Median measured / model decay-frequency ratio of `train`.
    fn frequency_ratio(&self, train: &[usize]) -> Option<f64> {
        let mut r: Vec<f64> = train
            .iter()
            .filter_map(|&i| match (self.preps[i].decay, self.base_decay[i]) {
                (Some(m), Some(p)) if p.0 > 0.0 => Some(m.0 / p.0),
                _ => None,
            })
            .collect();
        median(&mut r)
    }

    /// Held-out shape deviation of the base model: per fold, stage 1's
    /// gains of the held-out trials against 1, mean |ln| x 100 over the
    /// shape channels; the mean over the folds.
    pub(super) fn shape_deviation(&self, folds: &[Vec<usize>]) -> f64 {
        let used = self.shape_channels();
        let ones = vec![1.0; used.len()];
        super::mean(
            folds
                .iter()
                .map(|test| ln_deviation(&used, &self.shape_gains(test, &self.flagged), &ones)),
        )
    }

    /// The channels the shape score uses.
    fn shape_channels(&self) -> Vec<usize> {
        (0..self.input.channels.len())
            .filter(|c| self.reliable[*c] && !self.flagged.contains(c))
            .collect()
    }

    /// Stage 1's gains a shape `ratio` (changed / base, per channel)
    /// predicts: g_c = r_c sum phi^2 / sum phi^2 r over the other channels.
    fn predicted_gains(&self, ratio: &[f64], used: &[usize]) -> Vec<f64> {
        let ch = &self.input.channels;
        let phi: Vec<f64> = ch
            .iter()
            .map(|c| self.base.structure.phi(0, c.sensor.x_m, c.sensor.y_m))
            .collect();
        used.iter()
            .map(|&c| {
                let (mut a, mut b) = (0.0, 0.0);
                for &k in used.iter().filter(|&&k| k != c) {
                    a += phi[k] * phi[k];
                    b += phi[k] * phi[k] * ratio[k];
                }
                ratio[c] * a / b
            })
            .collect()
    }

    /// The standard deviation of `param`'s value that moves mode 1 by
    /// `ratio`, over `fe_draws` FE models with table 3's properties drawn
    /// (seeded: the same campaign gives the same interval); `None` when
    /// fewer than two draws reach the ratio.
    fn fe_spread(
        fe: &FeModel,
        param: crate::updating::localise::PhysicalParam,
        ratio: f64,
        points: &[(f64, f64)],
        pc: &PhysicalConfig,
    ) -> Option<f64> {
        let values: Vec<f64> = crate::updating::sensitivity::design(pc.fe_draws, FE_DRAW_SEED)
            .into_iter()
            .filter_map(|(p, _slip)| {
                let loc = Localiser::new_for(fe, &p, points, 1, &pc.localise, Some(param)).ok()?;
                loc.tables.first()?.solve_frequency(ratio)
            })
            .collect();
        if values.len() < 2 {
            return None;
        }
        let m = super::mean(values.iter().copied());
        let var = values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (values.len() - 1) as f64;
        Some(var.sqrt())
    }

    /// Stage 2b (see the module docs). `adopted` are the candidates adopted
    /// so far (`Frequency` among them or not); `before` is the held-out J2
    /// of the model stage 2 started from.
    pub(super) fn physical(
        &self,
        adopted: &[Candidate],
        folds: &[Vec<usize>],
        before: f64,
    ) -> Result<PhysicalCause, DiagnoseError> {
        let pc = &self.cfg.physical;
        let points: Vec<(f64, f64)> = self
            .input
            .channels
            .iter()
            .map(|c| (c.sensor.x_m, c.sensor.y_m))
            .collect();
        let fe = match &pc.structure {
            None => Ok(FeModel::reference()),
            Some(spec) => FeModel::new(spec.clone(), FeParams::nominal()),
        };
        let fe_loc = fe
            .map_err(crate::updating::UpdatingError::from)
            .and_then(|fe| {
                let loc = Localiser::new(&fe, &FeParams::nominal(), &points, 1, &pc.localise)?;
                Ok((fe, loc))
            });
        let (fe, loc) = match fe_loc {
            Ok(l) => l,
            // The FE model failing is no reason to lose the diagnosis.
            Err(e) => {
                return Ok(PhysicalCause {
                    verdict: "unexplained".into(),
                    parameter: None,
                    unit: None,
                    value: None,
                    change_pct: None,
                    ci: None,
                    ci_pct: None,
                    fe_sd: None,
                    held_out_before: before,
                    held_out_after: f64::NAN,
                    shape_before: f64::NAN,
                    alternatives: Vec::new(),
                    candidates: Vec::new(),
                    summary: format!("unexplained: the FE candidates could not be solved ({e})"),
                })
            }
        };
        let rest: Vec<Candidate> = adopted
            .iter()
            .copied()
            .filter(|c| *c != Candidate::Frequency)
            .collect();
        let n = self.input.trials.len();
        let all: Vec<usize> = (0..n).collect();
        let used = self.shape_channels();
        let ln_dev = |g: &[f64], p: &[f64]| ln_deviation(&used, g, p);
        let test_gains: Vec<Vec<f64>> = folds
            .iter()
            .map(|test| self.shape_gains(test, &self.flagged))
            .collect();
        let shape_before = self.shape_deviation(folds);
        let fold_ratio: Vec<Option<f64>> = folds
            .iter()
            .map(|test| {
                let train: Vec<usize> = (0..n).filter(|i| !test.contains(i)).collect();
                self.frequency_ratio(&train)
            })
            .collect();
        let all_ratio = self.frequency_ratio(&all);
        let mut cands = Vec::new();
        for (t, table) in loc.tables.iter().enumerate() {
            let mut preds: Vec<Option<Pred>> = vec![None; n];
            let mut fold_values = Vec::new();
            let mut shape = Vec::new();
            let mut reach = true;
            for (f, test) in folds.iter().enumerate() {
                let train: Vec<usize> = (0..n).filter(|i| !test.contains(i)).collect();
                let Some(v) = fold_ratio[f].and_then(|r| table.solve_frequency(r)) else {
                    reach = false;
                    break;
                };
                fold_values.push(v);
                let mut spec = self.fit(&rest, &train)?;
                spec.structure = loc.modal_model(&spec.structure, t, v);
                for (p, &i) in self.predict(&spec, test, false)?.into_iter().zip(test) {
                    preds[i] = Some(p);
                }
                let r = table.at(v);
                let ratio: Vec<f64> = (0..points.len()).map(|c| r.shape_ratio[c]).collect();
                shape.push(ln_dev(&test_gains[f], &self.predicted_gains(&ratio, &used)));
            }
            let value = all_ratio.and_then(|r| table.solve_frequency(r));
            let (j2, sh) = if reach {
                let p: Vec<Pred> = preds.into_iter().flatten().collect();
                (
                    self.misfit(&p, &all).rmse_pct,
                    super::mean(shape.into_iter()),
                )
            } else {
                (f64::INFINITY, f64::INFINITY)
            };
            let se = if reach { jackknife(&fold_values) } else { None };
            let ci = value.zip(se).map(|(v, s)| [v - 2.0 * s, v + 2.0 * s]);
            cands.push(PhysicalCandidate {
                parameter: table.id.clone(),
                unit: table.unit.clone(),
                before: table.before,
                value,
                change_pct: value.and_then(|v| table.change_pct(v)),
                ci,
                ci_pct: ci.and_then(|[a, b]| Some([table.change_pct(a)?, table.change_pct(b)?])),
                fe_sd: None,
                modal_mass_ratio: value.map_or(f64::NAN, |v| table.at(v).mass_ratio),
                held_out_j2: j2,
                held_out_shape: sh,
                consistent: false,
            });
        }
        // Shape first: a candidate the sensors contradict sets no bar.
        let best_sh = cands
            .iter()
            .map(|c| c.held_out_shape)
            .fold(f64::INFINITY, f64::min);
        let fits_shape = |c: &PhysicalCandidate| {
            c.value.is_some() && c.held_out_shape <= best_sh + pc.shape_margin_pp
        };
        let best = cands
            .iter()
            .filter(|c| fits_shape(c) && c.held_out_j2.is_finite())
            .min_by(|a, b| a.held_out_j2.total_cmp(&b.held_out_j2))
            .cloned();
        if let Some(b) = &best {
            let j2_margin = self.cfg.margin_pp.max(self.cfg.margin_rel * b.held_out_j2);
            let mass_tol = (1.0 + self.cfg.load_factor_tol).ln();
            for c in &mut cands {
                let same_mass = (c.modal_mass_ratio / b.modal_mass_ratio).ln().abs() <= mass_tol;
                c.consistent = fits_shape(c)
                    && c.held_out_j2.is_finite()
                    && (c.held_out_j2 <= b.held_out_j2 + j2_margin || same_mass);
            }
        }
        let best = best.as_ref();
        let shape_gain = |b: &PhysicalCandidate| {
            shape_before - b.held_out_shape
                > pc.shape_margin_pp.max(self.cfg.margin_rel * shape_before)
        };
        let n_consistent = cands.iter().filter(|c| c.consistent).count();
        let (verdict, named_k) = match (n_consistent, best) {
            (1, Some(b)) if self.improves(before, b.held_out_j2) || shape_gain(b) => (
                "named",
                cands.iter().position(|c| c.parameter == b.parameter),
            ),
            (k, Some(_)) if k >= 2 => ("ambiguous", None),
            _ => ("unexplained", None),
        };
        // The named value, or each consistent one of an ambiguous verdict,
        // again on FE models drawn from table 3: how much its size depends
        // on properties the data do not pin down.
        let spread = pc.fe_draws >= 2 && verdict != "unexplained";
        if let Some(r) = all_ratio.filter(|_| spread) {
            for (k, c) in cands.iter_mut().enumerate() {
                if !c.consistent || named_k.is_some_and(|n| n != k) {
                    continue;
                }
                let table = &loc.tables[k];
                c.fe_sd = Self::fe_spread(&fe, table.param, r, &points, pc);
                let se = c.ci.zip(c.value).map(|([a, _], v)| (v - a) / 2.0);
                if let (Some(v), Some(se), Some(sd)) = (c.value, se, c.fe_sd) {
                    let h = 2.0 * (se * se + sd * sd).sqrt();
                    c.ci = Some([v - h, v + h]);
                    c.ci_pct = table
                        .change_pct(v - h)
                        .zip(table.change_pct(v + h))
                        .map(|(a, b)| [a, b]);
                }
            }
        }
        let fe_sd = named_k.and_then(|k| cands[k].fe_sd);
        let consistent: Vec<&PhysicalCandidate> = cands.iter().filter(|c| c.consistent).collect();
        let named = named_k.map(|k| &cands[k]);
        let alternatives: Vec<String> = consistent
            .iter()
            .filter(|c| named.is_none_or(|n| n.parameter != c.parameter))
            .map(|c| c.parameter.clone())
            .collect();
        let fmt = |c: &PhysicalCandidate| match (c.change_pct, c.ci_pct, c.value, c.ci) {
            (Some(p), Some([a, b]), _, _) => {
                format!("{} {p:+.1} % ({a:+.1} to {b:+.1} %)", c.parameter)
            }
            (Some(p), None, _, _) => format!("{} {p:+.1} %", c.parameter),
            // A mass is a change (+ / -), a bearing stiffness a value.
            (None, _, Some(v), Some([a, b])) if c.unit == "kg/m" => {
                format!("{} {v:+.1} {} ({a:+.1} to {b:+.1})", c.parameter, c.unit)
            }
            (None, _, Some(v), Some([a, b])) => {
                format!("{} {v:.2} {} ({a:.2} to {b:.2})", c.parameter, c.unit)
            }
            (None, _, Some(v), None) => format!("{} {v:.2} {}", c.parameter, c.unit),
            _ => c.parameter.clone(),
        };
        let summary = match (verdict, named) {
            ("named", Some(c)) => format!(
                "{}; held-out J2 {before:.1} % -> {:.1} %",
                fmt(c),
                c.held_out_j2
            ),
            ("ambiguous", _) => format!(
                "ambiguous: the data fit {} equally",
                consistent
                    .iter()
                    .map(|c| fmt(c))
                    .collect::<Vec<_>>()
                    .join(" or ")
            ),
            _ => "unexplained: no physical candidate fits both the response and the shape".into(),
        };
        let shown = named.or(best);
        Ok(PhysicalCause {
            verdict: verdict.into(),
            parameter: named.map(|c| c.parameter.clone()),
            unit: named.map(|c| c.unit.clone()),
            value: named.and_then(|c| c.value),
            change_pct: named.and_then(|c| c.change_pct),
            ci: named.and_then(|c| c.ci),
            ci_pct: named.and_then(|c| c.ci_pct),
            fe_sd,
            held_out_before: before,
            held_out_after: shown.map_or(f64::NAN, |c| c.held_out_j2),
            shape_before,
            alternatives,
            candidates: cands,
            summary,
        })
    }
}
