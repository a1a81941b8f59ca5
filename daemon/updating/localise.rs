//! Physical candidates for a structural change (issue 14 item 4), pure
//! numerics: what one physical parameter of the FE model does to the modes
//! a modal model carries, tabulated once so that `diagnose` can fit it to
//! each fold of a campaign without an FE solve per fold.
//!
//! Candidates ([`PhysicalParam`]): the stiffness of one stringer (its
//! element stiffness times a factor, [`crate::fe::spec::StringerSpec`]),
//! of all three together (the uniform change a temperature or a material
//! modulus makes), added deck mass (kg per metre of span, on the panels as
//! the non-structural mass `m_add`), and the vertical stiffness of the four
//! bearings (springs instead of rigid supports). Each is one number.
//!
//! For every candidate the FE model is solved on a grid of its value
//! ([`LocaliseConfig::grid_points`], geometric for the bearing stiffness);
//! modes are followed by MAC of their vertical shape on the deck to the
//! unchanged model's. Per grid point the table keeps, relative to the
//! unchanged model: the frequency of each followed mode, the modal mass of
//! mode 1 for a unit shape at midspan on the centre line (1 / phi^2 of the
//! mass-normalised shape), mode 1's vertical shape at the given points (for
//! the sensors) and its transverse profile at midspan (for a modal model's
//! [`ShapeKind::Profile`]), each divided by the unchanged model's. Between
//! grid points everything is linear in the value (log value for the
//! bearings). Ratios, not absolute values, are carried over to a modal
//! model: the FE model before updating is 2 % off in mode 1 (`fe` module
//! docs), the change it predicts is what is used.

use super::modes::{match_modes, MeasuredMode};
use super::UpdatingError;
use crate::fe::{FeModel, FeParams, ParamId};
use crate::model::{ModalModel, ShapeKind};
use serde::{Deserialize, Serialize};

/// One physical parameter of the deck.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhysicalParam {
    /// Stiffness factor of stringer k (the structure description's order).
    Stringer(usize),
    /// The same stiffness factor on every stringer.
    Stringers,
    /// Added deck mass (kg per metre of span).
    DeckMass,
    /// Vertical stiffness of every bearing (kN/mm).
    SupportVertical,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocaliseConfig {
    /// Values per candidate (>= 3).
    pub grid_points: usize,
    /// Stiffness factor range (1 = intact).
    pub stiffness_range: [f64; 2],
    /// Added deck mass range (kg/m).
    pub mass_range_kg_per_m: [f64; 2],
    /// Bearing stiffness range (kN/mm), geometric grid; the upper end is
    /// taken as the unchanged (rigid) bearing.
    pub support_range_kn_per_mm: [f64; 2],
    /// FE modes solved per analysis.
    pub n_fe_modes: usize,
}

impl Default for LocaliseConfig {
    fn default() -> Self {
        LocaliseConfig {
            grid_points: 13,
            stiffness_range: [0.4, 1.2],
            mass_range_kg_per_m: [-20.0, 60.0],
            support_range_kn_per_mm: [2.0, 2000.0],
            n_fe_modes: 6,
        }
    }
}

/// What the FE model gives at one value of a candidate, relative to the
/// unchanged model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// Frequency ratio of each followed mode (NaN: not found).
    pub frequency_ratio: Vec<f64>,
    /// Mode-1 modal mass ratio (unit shape at midspan, centre line).
    pub mass_ratio: f64,
    /// Mode-1 vertical shape at the points, each over the unchanged
    /// model's (both normalised at midspan, centre line).
    pub shape_ratio: Vec<f64>,
    /// Mode-1 transverse profile at midspan on the deck lines, over the
    /// unchanged model's (same normalisation).
    pub profile_ratio: Vec<f64>,
    /// Change of mode 1's end offset a along the centre line (least squares
    /// of (1 - a) sin(pi x / L) + a on the stations over the span) against
    /// the unchanged model's ([`ShapeKind::Profile::end_offset`]).
    pub end_offset: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub param: PhysicalParam,
    /// `stiffness:<stringer>`, `stiffness:stringers`, `mass:deck`,
    /// `support:vertical`.
    pub id: String,
    pub unit: String,
    /// The unchanged model's value in `unit`.
    pub before: f64,
    pub values: Vec<f64>,
    pub responses: Vec<Response>,
}

impl Table {
    fn coord(&self, v: f64) -> f64 {
        match self.param {
            PhysicalParam::SupportVertical => v.ln(),
            _ => v,
        }
    }

    /// Linear interpolation of the responses at `value` (clamped to the
    /// grid).
    pub fn at(&self, value: f64) -> Response {
        let n = self.values.len();
        let x = self.coord(value);
        let mut k = 0;
        while k + 2 < n && self.coord(self.values[k + 1]) < x {
            k += 1;
        }
        let (a, b) = (self.coord(self.values[k]), self.coord(self.values[k + 1]));
        let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
        let (ra, rb) = (&self.responses[k], &self.responses[k + 1]);
        let lerp = |p: f64, q: f64| p + t * (q - p);
        let lv = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(p, q)| lerp(*p, *q)).collect();
        Response {
            frequency_ratio: lv(&ra.frequency_ratio, &rb.frequency_ratio),
            mass_ratio: lerp(ra.mass_ratio, rb.mass_ratio),
            shape_ratio: lv(&ra.shape_ratio, &rb.shape_ratio),
            profile_ratio: lv(&ra.profile_ratio, &rb.profile_ratio),
            end_offset: lerp(ra.end_offset, rb.end_offset),
        }
    }

    /// The value whose mode-1 frequency ratio is `ratio` (linear inverse
    /// interpolation on the grid, in the direction the value moves away
    /// from the unchanged model); `None` when the candidate cannot reach it.
    pub fn solve_frequency(&self, ratio: f64) -> Option<f64> {
        let f: Vec<f64> = self
            .responses
            .iter()
            .map(|r| r.frequency_ratio[0])
            .collect();
        for k in 0..f.len() - 1 {
            let (a, b) = (f[k], f[k + 1]);
            if !(a.is_finite() && b.is_finite()) {
                continue;
            }
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            if ratio >= lo && ratio <= hi && a != b {
                let t = (ratio - a) / (b - a);
                let (x0, x1) = (self.coord(self.values[k]), self.coord(self.values[k + 1]));
                let x = x0 + t * (x1 - x0);
                return Some(match self.param {
                    PhysicalParam::SupportVertical => x.exp(),
                    _ => x,
                });
            }
        }
        None
    }

    /// Relative change of `value` against the unchanged model (none for
    /// the bearing stiffness: rigid has no finite value to compare with).
    pub fn change_pct(&self, value: f64) -> Option<f64> {
        match self.param {
            PhysicalParam::SupportVertical => None,
            PhysicalParam::DeckMass => None,
            _ => Some(100.0 * (value / self.before - 1.0)),
        }
    }
}

/// The tables of every candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Localiser {
    pub tables: Vec<Table>,
    /// Deck lines (y, m) of the profiles.
    pub lines_m: Vec<f64>,
    /// Frequencies of the followed modes of the unchanged FE model (Hz).
    pub base_frequencies_hz: Vec<f64>,
}

/// Mode-1 quantities of one analysis.
struct Solved {
    freq: Vec<f64>,
    peak: f64,
    shape: Vec<f64>,
    profile: Vec<f64>,
    end_offset: f64,
}

impl Localiser {
    /// Solves every candidate on its grid. `params` are the unchanged
    /// model's material values; `points` where mode 1's shape is wanted
    /// (the sensors); `n_modes` modes are followed (mode 1 first).
    pub fn new(
        model: &FeModel,
        params: &FeParams,
        points: &[(f64, f64)],
        n_modes: usize,
        cfg: &LocaliseConfig,
    ) -> Result<Localiser, UpdatingError> {
        Self::new_for(model, params, points, n_modes, cfg, None)
    }

    /// [`Localiser::new`] with the table of `only` alone (every candidate
    /// when `None`).
    pub fn new_for(
        model: &FeModel,
        params: &FeParams,
        points: &[(f64, f64)],
        n_modes: usize,
        cfg: &LocaliseConfig,
        only: Option<PhysicalParam>,
    ) -> Result<Localiser, UpdatingError> {
        let g = cfg.grid_points;
        if g < 3 || cfg.n_fe_modes < n_modes.max(1) {
            return Err(UpdatingError::Config(format!(
                "localise: grid_points {g} (>= 3) and n_fe_modes {} (>= {n_modes})",
                cfg.n_fe_modes
            )));
        }
        let [slo, shi] = cfg.support_range_kn_per_mm;
        if !(slo > 0.0 && shi > slo) {
            return Err(UpdatingError::Config(
                "localise: support range must be 0 < lo < hi".into(),
            ));
        }
        let span = model.spec.span_m;
        let lines = model.mesh.lines.clone();
        let width = lines[lines.len() - 1] - lines[0];
        // Shapes are followed on a deck grid (quarter points x deck lines).
        let track: Vec<(f64, f64)> = [0.25, 0.5, 0.75]
            .iter()
            .flat_map(|f| lines.iter().map(move |&y| (f * span, y)))
            .collect();
        let solve = |m: &FeModel, p: &FeParams, base: Option<(&[Vec<f64>], &[f64])>| {
            let mut ws = m.workspace();
            let a = m.analyse(p, cfg.n_fe_modes, &mut ws)?;
            let shapes: Vec<Vec<f64>> = a.modes.iter().map(|md| m.shape_at(md, &track)).collect();
            let freqs: Vec<f64> = a.modes.iter().map(|md| md.frequency_hz).collect();
            let order: Vec<Option<usize>> = match base {
                None => (0..n_modes.max(1)).map(Some).collect(),
                Some((b, bf)) => {
                    let meas: Vec<MeasuredMode> = b
                        .iter()
                        .zip(bf)
                        .map(|(s, &f)| MeasuredMode {
                            frequency_hz: f,
                            shape: s.clone(),
                        })
                        .collect();
                    match_modes(&freqs, &shapes, &meas, 0.5)
                }
            };
            let m1 = order[0].ok_or_else(|| {
                UpdatingError::Targets("mode 1 not found among the FE modes".into())
            })?;
            let fe1 = &a.modes[m1];
            let p = fe_profile(m, &fe1.shape, 1, 0.0);
            let unit = |v: f64| v / p.unit_value;
            Ok::<_, UpdatingError>((
                Solved {
                    freq: order
                        .iter()
                        .map(|o| o.map_or(f64::NAN, |j| freqs[j]))
                        .collect(),
                    peak: p.unit_value.abs(),
                    shape: m.shape_at(fe1, points).into_iter().map(unit).collect(),
                    profile: p.transverse,
                    end_offset: p.end_offset,
                },
                order
                    .iter()
                    .map(|o| o.map_or(vec![0.0; track.len()], |j| shapes[j].clone()))
                    .collect::<Vec<_>>(),
            ))
        };
        let (base, base_shapes) = solve(model, params, None)?;
        let spring_model = {
            let mut spec = model.spec.clone();
            spec.supports.vertical_stiffness_n_per_m = Some(shi * 1e6);
            FeModel::new(spec, model.nominal)?
        };
        let rel = |s: &Solved| Response {
            frequency_ratio: s.freq.iter().zip(&base.freq).map(|(a, b)| a / b).collect(),
            mass_ratio: (base.peak / s.peak).powi(2),
            shape_ratio: s
                .shape
                .iter()
                .zip(&base.shape)
                .map(|(a, b)| a / b)
                .collect(),
            profile_ratio: s
                .profile
                .iter()
                .zip(&base.profile)
                .map(|(a, b)| a / b)
                .collect(),
            end_offset: s.end_offset - base.end_offset,
        };
        let lin = |lo: f64, hi: f64| -> Vec<f64> {
            (0..g)
                .map(|k| lo + (hi - lo) * k as f64 / (g - 1) as f64)
                .collect()
        };
        let mut params_list: Vec<PhysicalParam> = (0..model.spec.stringers.len())
            .map(PhysicalParam::Stringer)
            .collect();
        params_list.extend([
            PhysicalParam::Stringers,
            PhysicalParam::DeckMass,
            PhysicalParam::SupportVertical,
        ]);
        params_list.retain(|p| only.is_none_or(|o| o == *p));
        let mut tables = Vec::new();
        for param in params_list {
            let (id, unit, before, values) = match param {
                PhysicalParam::Stringer(k) => (
                    format!("stiffness:{}", stringer_key(&model.spec.stringers[k].name)),
                    "factor".to_string(),
                    1.0,
                    lin(cfg.stiffness_range[0], cfg.stiffness_range[1]),
                ),
                PhysicalParam::Stringers => (
                    "stiffness:stringers".into(),
                    "factor".into(),
                    1.0,
                    lin(cfg.stiffness_range[0], cfg.stiffness_range[1]),
                ),
                PhysicalParam::DeckMass => (
                    "mass:deck".into(),
                    "kg/m".into(),
                    0.0,
                    lin(cfg.mass_range_kg_per_m[0], cfg.mass_range_kg_per_m[1]),
                ),
                PhysicalParam::SupportVertical => (
                    "support:vertical".into(),
                    "kN/mm".into(),
                    shi,
                    (0..g)
                        .map(|k| slo * (shi / slo).powf(k as f64 / (g - 1) as f64))
                        .collect(),
                ),
            };
            let mut responses = Vec::with_capacity(values.len());
            for &v in &values {
                let s = match param {
                    PhysicalParam::Stringer(_) | PhysicalParam::Stringers => {
                        let mut m = model.clone();
                        for (k, st) in m.spec.stringers.iter_mut().enumerate() {
                            if param == PhysicalParam::Stringers
                                || param == PhysicalParam::Stringer(k)
                            {
                                st.stiffness_factor *= v;
                            }
                        }
                        solve(&m, params, Some((&base_shapes, &base.freq)))?.0
                    }
                    PhysicalParam::DeckMass => {
                        let mut p = *params;
                        p.set(ParamId::MAdd, p.get(ParamId::MAdd) + v / width);
                        solve(model, &p, Some((&base_shapes, &base.freq)))?.0
                    }
                    PhysicalParam::SupportVertical => {
                        let mut m = spring_model.clone();
                        m.spec.supports.vertical_stiffness_n_per_m = Some(v * 1e6);
                        solve(&m, params, Some((&base_shapes, &base.freq)))?.0
                    }
                };
                responses.push(rel(&s));
            }
            if param == PhysicalParam::SupportVertical {
                // The stiffest grid point stands for the rigid bearing.
                if let Some(last) = responses.last_mut() {
                    *last = rel(&base);
                }
            }
            tables.push(Table {
                param,
                id,
                unit,
                before,
                values,
                responses,
            });
        }
        Ok(Localiser {
            tables,
            lines_m: lines,
            base_frequencies_hz: base.freq,
        })
    }

    /// `base` with the change of `table` at `value`: every mode's
    /// frequency times its ratio (modes the table does not follow keep
    /// theirs), mode 1's modal mass times its ratio, and a mode 1 of
    /// bending or profile shape given its transverse factor times the
    /// change's and its end offset plus the change's ([`ShapeKind::Profile`];
    /// the offset clamped to [0, 0.5]).
    pub fn modal_model(&self, base: &ModalModel, table: usize, value: f64) -> ModalModel {
        let r = self.tables[table].at(value);
        let mut m = base.clone();
        for (j, mode) in m.modes.iter_mut().enumerate() {
            if let Some(f) = r.frequency_ratio.get(j).filter(|f| f.is_finite()) {
                mode.frequency_hz *= f;
            }
        }
        if let Some(m1) = m.modes.first_mut() {
            m1.modal_mass_kg *= r.mass_ratio;
            let base_profile = match &m1.shape {
                ShapeKind::Bending { half_waves } => {
                    Some((*half_waves, Vec::new(), 0.0, Vec::new()))
                }
                ShapeKind::Profile {
                    half_waves,
                    y_m,
                    end_offset,
                    harmonics,
                    ..
                } => Some((*half_waves, y_m.clone(), *end_offset, harmonics.clone())),
                ShapeKind::Torsion { .. } => None,
            };
            if let Some((half_waves, base_y, a0, harmonics)) = base_profile {
                // The base's factor times the change's ratio on both sets
                // of lines (a Profile from `update --output` has its own);
                // the centre is unchanged by either (ratio 1 there), so the
                // mass ratio, which refers to it, still applies.
                let ratio = ShapeKind::Profile {
                    half_waves,
                    y_m: self.lines_m.clone(),
                    transverse: r.profile_ratio.clone(),
                    end_offset: 0.0,
                    harmonics: Vec::new(),
                };
                let mut y_m = self.lines_m.clone();
                for y in base_y {
                    if !y_m.iter().any(|v| (v - y).abs() < 1e-9) {
                        y_m.push(y);
                    }
                }
                y_m.sort_by(f64::total_cmp);
                let transverse = y_m
                    .iter()
                    .map(|&y| {
                        let q = match self.lines_m.iter().position(|&v| v == y) {
                            Some(k) => r.profile_ratio[k],
                            None => ratio.transverse(y),
                        };
                        m1.shape.transverse(y) * q
                    })
                    .collect();
                m1.shape = ShapeKind::Profile {
                    half_waves,
                    y_m,
                    transverse,
                    end_offset: (a0 + r.end_offset).clamp(0.0, 0.5),
                    harmonics,
                };
            }
        }
        m
    }
}

/// `I centre` -> `stringer_centre`, `U left` -> `stringer_left`: the
/// description's name without its profile letter.
pub fn stringer_key(name: &str) -> String {
    let last = name.split_whitespace().last().unwrap_or(name);
    format!("stringer_{}", last.to_lowercase())
}

/// An FE mode as a modal model's [`ShapeKind::Profile`]: its vertical
/// deflection across the deck at the first antinode x = L / 2n (the
/// transverse factor T on the deck lines, unit at the unit point) and along
/// the unit point's line the end offset a of (1 - a) sin(n pi x / L) + a,
/// least squares on the stations inside the span.
#[derive(Debug, Clone, PartialEq)]
pub struct FeProfile {
    pub half_waves: u32,
    /// Deck lines (y, m), ascending.
    pub y_m: Vec<f64>,
    /// T on `y_m`, 1 at the unit point.
    pub transverse: Vec<f64>,
    /// The least-squares end offset, unclamped (negative: the FE shape is
    /// leaner than the sine near the supports).
    pub end_offset: f64,
    /// The along-span shape S of (1 - a) S + a (a clamped as in
    /// [`FeProfile::shape`]) as harmonics sin(h n pi x / L), h = 1..=5,
    /// least squares on the stations inside the span, scaled so that
    /// S = 1 at the unit point.
    pub harmonics: Vec<f64>,
    /// The unit point (x = L / 2n, y).
    pub unit_point: (f64, f64),
    /// The mass-normalised FE deflection there (1/sqrt(kg), signed): the
    /// modal mass of the profile is 1 / unit_value^2.
    pub unit_value: f64,
}

impl FeProfile {
    /// The profile as a shape kind, the end offset clamped to [0, 0.5] (a
    /// modal model's shape does not go through zero between its supports).
    pub fn shape(&self) -> ShapeKind {
        ShapeKind::Profile {
            half_waves: self.half_waves,
            y_m: self.y_m.clone(),
            transverse: self.transverse.clone(),
            end_offset: self.end_offset.clamp(0.0, 0.5),
            harmonics: self.harmonics.clone(),
        }
    }

    /// The modal mass for the unit point (kg).
    pub fn modal_mass_kg(&self) -> f64 {
        1.0 / (self.unit_value * self.unit_value)
    }
}

/// The profile of the mass-normalised mode `phys` with `half_waves` half
/// waves, unit on the deck line at `unit_y` (`diagnose`'s candidates: mode
/// 1 on the centre line).
pub fn fe_profile(model: &FeModel, phys: &[f64], half_waves: u32, unit_y: f64) -> FeProfile {
    let span = model.spec.span_m;
    let n = f64::from(half_waves.max(1));
    let x0 = span / (2.0 * n);
    let c = model.deflection(phys, x0, unit_y);
    let lines = &model.mesh.lines;
    let transverse: Vec<f64> = lines
        .iter()
        .map(|&y| model.deflection(phys, x0, y) / c)
        .collect();
    // X = (1 - a) s + a: X - s = a (1 - s).
    let (mut num, mut den) = (0.0, 0.0);
    for &x in model.mesh.stations.iter().filter(|&&x| x > 0.0 && x < span) {
        let sn = (n * std::f64::consts::PI * x / span).sin();
        let v = model.deflection(phys, x, unit_y) / c;
        num += (v - sn) * (1.0 - sn);
        den += (1.0 - sn) * (1.0 - sn);
    }
    let end_offset = if den > 0.0 { num / den } else { 0.0 };
    // S = (X - a) / (1 - a) on the harmonics, by the normal equations.
    let a = end_offset.clamp(0.0, 0.5);
    let inside = inside_stations(model);
    let nh = (inside.len() / 3).clamp(1, 5);
    let basis = |x: f64| -> Vec<f64> {
        (1..=nh)
            .map(|h| (h as f64 * n * std::f64::consts::PI * x / span).sin())
            .collect()
    };
    let mut ata = vec![vec![0.0; nh]; nh];
    let mut atb = vec![0.0; nh];
    for &x in &inside {
        let b = basis(x);
        let v = (model.deflection(phys, x, unit_y) / c - a) / (1.0 - a);
        for i in 0..nh {
            atb[i] += b[i] * v;
            for j in 0..nh {
                ata[i][j] += b[i] * b[j];
            }
        }
    }
    let mut harmonics = solve_small(ata, atb).unwrap_or_else(|| {
        let mut one = vec![0.0; nh];
        one[0] = 1.0;
        one
    });
    let at_unit: f64 = basis(x0).iter().zip(&harmonics).map(|(b, c)| b * c).sum();
    if at_unit.is_finite() && at_unit.abs() > 1e-6 {
        for h in &mut harmonics {
            *h /= at_unit;
        }
    }
    FeProfile {
        half_waves: half_waves.max(1),
        y_m: lines.clone(),
        transverse,
        end_offset,
        harmonics,
        unit_point: (x0, unit_y),
        unit_value: c,
    }
}

/// `A x = b` for a small dense A by Gaussian elimination with partial
/// pivoting; `None` when A is singular.
fn solve_small(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for k in 0..n {
        let p = (k..n).max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))?;
        if a[p][k].abs() == 0.0 || a[p][k].is_nan() {
            return None;
        }
        a.swap(k, p);
        b.swap(k, p);
        let pivot = a[k].clone();
        for i in k + 1..n {
            let f = a[i][k] / pivot[k];
            for (v, q) in a[i][k..].iter_mut().zip(&pivot[k..]) {
                *v -= f * q;
            }
            b[i] -= f * b[k];
        }
    }
    let mut x = vec![0.0; n];
    for k in (0..n).rev() {
        let s: f64 = (k + 1..n).map(|j| a[k][j] * x[j]).sum();
        x[k] = (b[k] - s) / a[k][k];
    }
    Some(x)
}

/// [`fe_profile`] with what the mode itself says: the half waves are the
/// sign changes + 1 of the deflection along its largest deck line
/// (stations inside the span, values under 1 % of the largest ignored),
/// and the unit point is on the centre line when the mode moves it by at
/// least half its largest deflection across at the antinode (a bending
/// mode: its modal mass then refers to midspan on the centre line, as the
/// paper's 405 kg), else on the deck line of the largest deflection there
/// (a torsional mode: the outer stringer, as [`ShapeKind::Torsion`]; of
/// two lines alike, the one at larger y).
/// The mesh's stations strictly inside the span (the supports excluded).
fn inside_stations(model: &FeModel) -> Vec<f64> {
    let span = model.spec.span_m;
    model
        .mesh
        .stations
        .iter()
        .copied()
        .filter(|&x| x > 0.0 && x < span)
        .collect()
}

pub fn fe_profile_of(model: &FeModel, phys: &[f64]) -> FeProfile {
    let span = model.spec.span_m;
    let lines = &model.mesh.lines;
    let inside = inside_stations(model);
    // The largest line, over every inside station.
    let (mut big, mut big_line) = (0.0f64, 0.0);
    for &y in lines.iter().rev() {
        for &x in &inside {
            let v = model.deflection(phys, x, y).abs();
            if v > big * (1.0 + 1e-9) {
                big = v;
                big_line = y;
            }
        }
    }
    let mut sign = 0.0f64;
    let mut changes = 0u32;
    for &x in &inside {
        let v = model.deflection(phys, x, big_line);
        if v.abs() < 0.01 * big {
            continue;
        }
        if sign != 0.0 && v.signum() != sign {
            changes += 1;
        }
        sign = v.signum();
    }
    let half_waves = changes + 1;
    let x0 = span / (2.0 * f64::from(half_waves));
    let across: Vec<f64> = lines
        .iter()
        .map(|&y| model.deflection(phys, x0, y))
        .collect();
    let (mut unit_y, mut largest) = (0.0, 0.0f64);
    for (&y, v) in lines.iter().zip(&across).rev() {
        if v.abs() > largest * (1.0 + 1e-9) {
            largest = v.abs();
            unit_y = y;
        }
    }
    if model.deflection(phys, x0, 0.0).abs() >= 0.5 * largest {
        unit_y = 0.0;
    }
    fe_profile(model, phys, half_waves, unit_y)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Localiser {
        let m = FeModel::reference();
        let pts = [(4.85, -0.75), (4.85, 0.0), (4.85, 0.75), (2.425, 0.0)];
        let cfg = LocaliseConfig {
            grid_points: 5,
            ..LocaliseConfig::default()
        };
        Localiser::new(&m, &FeParams::nominal(), &pts, 3, &cfg).unwrap()
    }

    /// The FE modes as profiles: the bending mode unit on the centre line
    /// and nearly flat across, the torsional ones unit on the outer line
    /// and zero on the centre, the two-half-wave mode found as such; the
    /// modal mass is 1 / phi^2 at the unit point; a profile base takes a
    /// candidate's change as a bending base does.
    #[test]
    fn fe_modes_become_profiles_with_their_unit_points() {
        let m = FeModel::reference();
        let mut ws = m.workspace();
        let a = m
            .analyse_with_slip(&FeParams::nominal(), 0.1, 6, &mut ws)
            .unwrap();
        let span = m.spec.span_m;
        let p: Vec<FeProfile> = a
            .modes
            .iter()
            .map(|md| fe_profile_of(&m, &md.shape))
            .collect();
        assert_eq!(p[0].half_waves, 1);
        assert_eq!(p[0].unit_point, (span / 2.0, 0.0));
        assert!(
            p[0].transverse.iter().all(|t| (t - 1.0).abs() < 0.01),
            "{:?}",
            p[0]
        );
        let c = m.deflection(&a.modes[0].shape, span / 2.0, 0.0);
        assert!((p[0].modal_mass_kg() - 1.0 / (c * c)).abs() < 1e-9);
        for k in [1, 2] {
            assert_eq!(p[k].half_waves, 1, "{k}");
            assert!((p[k].unit_point.1.abs() - 0.75).abs() < 1e-12, "{:?}", p[k]);
            let mid = p[k].y_m.iter().position(|&y| y == 0.0).unwrap();
            assert!(p[k].transverse[mid].abs() < 1e-6, "{:?}", p[k]);
        }
        // 27 Hz: second vertical bending, antinode at L/4.
        assert_eq!(p[4].half_waves, 2, "{:?}", p[4]);
        assert_eq!(p[4].unit_point, (span / 4.0, 0.0));
        // The profile reproduces the mode where it is tabulated, the
        // mass-normalised value over sqrt(m).
        let shape = p[2].shape();
        let (x, y) = (span / 2.0, -0.375);
        let want = m.deflection(&a.modes[2].shape, x, y) * p[2].unit_value.signum();
        let got = shape.value(span, x, y) / p[2].modal_mass_kg().sqrt();
        assert!((got - want).abs() < 1e-9 * want.abs(), "{got} {want}");

        let l = small();
        let flat = ModalModel {
            span_m: span,
            modes: vec![crate::model::Mode {
                shape: ShapeKind::Profile {
                    half_waves: 1,
                    y_m: vec![-0.75, 0.0, 0.75],
                    transverse: vec![1.0; 3],
                    end_offset: 0.0,
                    harmonics: vec![],
                },
                ..ModalModel::prediction().modes[0].clone()
            }],
        };
        let (a, b) = (
            l.modal_model(&ModalModel::prediction(), 0, 0.7),
            l.modal_model(&flat, 0, 0.7),
        );
        assert_eq!(a.modes[0].modal_mass_kg, b.modes[0].modal_mass_kg);
        for y in [-0.75, -0.5, 0.0, 0.3, 0.75] {
            let (u, v) = (
                a.modes[0].shape.transverse(y),
                b.modes[0].shape.transverse(y),
            );
            assert!((u - v).abs() < 1e-12, "{y}: {u} {v}");
        }
        assert!(
            a.modes[0].shape.transverse(-0.75) > 1.05,
            "{:?}",
            a.modes[0]
        );
    }

    #[test]
    fn candidates_change_mode_one_as_physics_says() {
        let l = small();
        let ids: Vec<&str> = l.tables.iter().map(|t| t.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "stiffness:stringer_left",
                "stiffness:stringer_centre",
                "stiffness:stringer_right",
                "stiffness:stringers",
                "mass:deck",
                "support:vertical"
            ]
        );
        for t in &l.tables {
            let at_before = t.at(t.before);
            assert!(
                (at_before.frequency_ratio[0] - 1.0).abs() < 1e-9,
                "{}: {:?}",
                t.id,
                at_before
            );
            assert!((at_before.mass_ratio - 1.0).abs() < 1e-9, "{}", t.id);
            eprintln!("{}", t.id);
            for (v, r) in t.values.iter().zip(&t.responses) {
                eprintln!(
                    "  {v:9.3} f {:?} m {:.4} shape {:?} profile {:?}",
                    r.frequency_ratio, r.mass_ratio, r.shape_ratio, r.profile_ratio
                );
            }
        }
        // Softer stringers, heavier deck, softer bearings: mode 1 drops.
        let f = |t: usize, v: f64| l.tables[t].at(v).frequency_ratio[0];
        assert!(f(1, 0.8) < 0.99 && f(3, 0.8) < f(1, 0.8));
        assert!(f(4, 20.0) < 0.95);
        assert!(f(5, 10.0) < 0.99);
        // Stiff springs are the rigid bearing (the spring model's own
        // mesh converges to the eliminated DOF).
        let stiff = &l.tables[5].responses[l.tables[5].responses.len() - 2];
        assert!(l.tables[5].values[3] > 300.0);
        assert!((stiff.frequency_ratio[0] - 1.0).abs() < 1e-3, "{stiff:?}");
        // Soft bearings move the deck ends; nothing else does.
        assert!(
            l.tables[5].at(2.0).end_offset > 0.03,
            "{:?}",
            l.tables[5].at(2.0)
        );
        for t in 0..5 {
            assert!(l.tables[t]
                .responses
                .iter()
                .all(|r| r.end_offset.abs() < 0.01));
        }
        // A uniform stiffness change leaves the modal mass; added mass
        // raises it about in proportion.
        let r = l.tables[3].at(0.8);
        assert!((r.mass_ratio - 1.0).abs() < 0.02, "{r:?}");
        let r = l.tables[4].at(20.0);
        assert!(r.mass_ratio > 1.15, "{r:?}");
        // One outer stringer softer: mode 1 twists, its own edge moves more
        // than the other (relative to the unit centre). The centre one: the
        // deck and crossbeams spread the load, the shape hardly changes
        // (under 1 % at a 40 % loss), so mode 1 alone cannot tell it from a
        // uniform change; only the torsional modes 2-3 could (they barely
        // move with the centre stringer, much with all three).
        let r = l.tables[0].at(0.6);
        assert!(r.shape_ratio[0] > r.shape_ratio[2] + 0.1, "{r:?}");
        let r = l.tables[1].at(0.6);
        assert!(
            r.shape_ratio.iter().all(|v| (v - 1.0).abs() < 0.01),
            "{r:?}"
        );
        let (c, u) = (l.tables[1].at(0.6), l.tables[3].at(0.85));
        assert!((c.frequency_ratio[0] - u.frequency_ratio[0]).abs() < 0.02);
        assert!(
            c.frequency_ratio[1] - u.frequency_ratio[1] > 0.05,
            "{c:?} {u:?}"
        );
        // The frequency inverse.
        let v = l.tables[1].solve_frequency(f(1, 0.7)).unwrap();
        assert!((v - 0.7).abs() < 1e-9, "{v}");
        assert!(l.tables[1].solve_frequency(0.2).is_none());
    }
}
