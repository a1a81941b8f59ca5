//! One analysis of the deck model: the lowest modes (frequencies,
//! mass-normalised shapes, where their kinetic energy is) and the static
//! test's midspan sag, for a set of material parameters; and the deck's
//! vertical displacement anywhere, from the panels' own interpolation.

use super::assemble::{assemble, ElementMaps, Loads};
use super::band::{BandLdlt, BandMatrix};
use super::eigen::{lowest_modes, EigenConfig};
use super::mesh::{Mesh, NodeKind};
use super::params::{FeParams, ParamId};
use super::plate::deflection_at;
use super::spec::StructureSpec;
use super::FeError;
use serde::{Deserialize, Serialize};

/// The model: description, topology and the nominal parameters (the panel
/// weight refers to the nominal GFRP density).
#[derive(Debug, Clone)]
pub struct FeModel {
    pub spec: StructureSpec,
    pub nominal: FeParams,
    pub mesh: Mesh,
    maps: ElementMaps,
    /// Physical DOF of every equation.
    eq_phys: Vec<usize>,
}

/// Matrices and buffers reused between analyses (one per thread).
#[derive(Debug, Clone)]
pub struct Workspace {
    k: BandMatrix,
    m: BandMatrix,
    loads: Loads,
}

/// Where a mode's kinetic energy is: fractions of phi^T M phi carried by
/// the translations along x, y, z and by the rotations (cross terms of the
/// consistent mass between kinds split off, so they sum to about 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnergyShare {
    pub longitudinal: f64,
    pub lateral: f64,
    pub vertical: f64,
    pub rotation: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FeMode {
    pub frequency_hz: f64,
    /// Mass-normalised, physical DOFs (6 per node).
    pub shape: Vec<f64>,
    pub energy: EnergyShare,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// Ascending frequency.
    pub modes: Vec<FeMode>,
    /// Midspan sag of the static test (m, down positive): under the
    /// pressure, plus the self weight when the description says so.
    pub sag_m: f64,
    /// Its two parts: under the test's pressure alone, and under the
    /// self weight alone (m, down positive).
    pub sag_pressure_m: f64,
    pub sag_self_weight_m: f64,
    /// Static displacement, physical DOFs.
    pub static_shape: Vec<f64>,
}

impl FeModel {
    pub fn new(spec: StructureSpec, nominal: FeParams) -> Result<FeModel, FeError> {
        let mesh = Mesh::build(&spec)?;
        let maps = ElementMaps::new(&mesh);
        let mut eq_phys = vec![0; mesh.n_eq];
        for (p, d) in mesh.dofs.iter().enumerate() {
            if let super::mesh::Dof::Free(e) = d {
                eq_phys[*e] = p;
            }
        }
        Ok(FeModel {
            spec,
            nominal,
            mesh,
            maps,
            eq_phys,
        })
    }

    /// The paper's bridge with table 3's values.
    pub fn reference() -> FeModel {
        FeModel::new(StructureSpec::reference(), FeParams::nominal())
            .expect("the reference description builds")
    }

    pub fn workspace(&self) -> Workspace {
        Workspace {
            k: BandMatrix::zeros(self.mesh.n_eq, self.mesh.bandwidth),
            m: BandMatrix::zeros(self.mesh.n_eq, self.mesh.bandwidth),
            loads: Loads::default(),
        }
    }

    pub fn n_equations(&self) -> usize {
        self.mesh.n_eq
    }

    /// Assembles K and M for `p` into `ws` (exposed for tests and benches).
    pub fn assemble(&self, p: &FeParams, ws: &mut Workspace) {
        self.assemble_with_slip(p, 1.0, ws)
    }

    /// [`FeModel::assemble`] with the clamps' slip stiffness (along x and y)
    /// times `slip_factor`, bearing and contact unchanged: the deck-to-stringer
    /// connection as an updating parameter (not one of table 3's).
    pub fn assemble_with_slip(&self, p: &FeParams, slip_factor: f64, ws: &mut Workspace) {
        assemble(
            &self.spec,
            &self.mesh,
            &self.maps,
            p,
            self.nominal.get(ParamId::RhoGfrp),
            slip_factor,
            &mut ws.k,
            &mut ws.m,
            &mut ws.loads,
        );
    }

    pub fn matrices<'a>(&self, ws: &'a Workspace) -> (&'a BandMatrix, &'a BandMatrix) {
        (&ws.k, &ws.m)
    }

    /// The lowest `n_modes` modes and the static sag for `p`.
    pub fn analyse(
        &self,
        p: &FeParams,
        n_modes: usize,
        ws: &mut Workspace,
    ) -> Result<Analysis, FeError> {
        self.analyse_with_slip(p, 1.0, n_modes, ws)
    }

    /// [`FeModel::analyse`] with the clamp slip stiffness times `slip_factor`
    /// (see [`FeModel::assemble_with_slip`]).
    pub fn analyse_with_slip(
        &self,
        p: &FeParams,
        slip_factor: f64,
        n_modes: usize,
        ws: &mut Workspace,
    ) -> Result<Analysis, FeError> {
        self.assemble_with_slip(p, slip_factor, ws);
        let f = BandLdlt::new(&ws.k)?;
        let cfg = EigenConfig {
            n_modes,
            ..EigenConfig::default()
        };
        let eig = lowest_modes(&f, &ws.m, &cfg)?;
        let mut modes = Vec::with_capacity(eig.lambda.len());
        for (lambda, v) in eig.lambda.iter().zip(&eig.vectors) {
            modes.push(FeMode {
                frequency_hz: lambda.max(0.0).sqrt() / (2.0 * std::f64::consts::PI),
                shape: self.mesh.physical(v),
                energy: self.energy_share(v, &ws.m),
            });
        }
        let (x, y) = (0.5 * self.spec.span_m, self.spec.static_test.y_m);
        let sag_of = |load: &[f64]| {
            let mut u = load.to_vec();
            f.solve_in_place(&mut u);
            let phys = self.mesh.physical(&u);
            (-self.deflection(&phys, x, y), phys)
        };
        let (sag_pressure_m, pressure_shape) = sag_of(&ws.loads.pressure);
        let (sag_self_weight_m, weight_shape) = sag_of(&ws.loads.self_weight);
        let with_weight = self.spec.static_test.include_self_weight;
        let (sag_m, phys) = if with_weight {
            let sum = pressure_shape
                .iter()
                .zip(&weight_shape)
                .map(|(a, b)| a + b)
                .collect();
            (sag_pressure_m + sag_self_weight_m, sum)
        } else {
            (sag_pressure_m, pressure_shape)
        };
        Ok(Analysis {
            modes,
            sag_m,
            sag_pressure_m,
            sag_self_weight_m,
            static_shape: phys,
        })
    }

    fn energy_share(&self, v: &[f64], m: &BandMatrix) -> EnergyShare {
        let mut parts = [0.0; 4];
        let mut mask = vec![0.0; v.len()];
        let mut mx = vec![0.0; v.len()];
        for (kind, part) in parts.iter_mut().enumerate() {
            for (e, x) in mask.iter_mut().enumerate() {
                let c = self.eq_phys[e] % 6;
                let k = if c < 3 { c } else { 3 };
                *x = if k == kind { v[e] } else { 0.0 };
            }
            m.mul_vec(&mask, &mut mx);
            *part = mask.iter().zip(&mx).map(|(a, b)| a * b).sum();
        }
        let total: f64 = parts.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        EnergyShare {
            longitudinal: parts[0] / total,
            lateral: parts[1] / total,
            vertical: parts[2] / total,
            rotation: parts[3] / total,
        }
    }

    /// Vertical displacement of the deck at (x, y) (clamped to the deck)
    /// from physical DOF values, by the panel element's interpolation.
    pub fn deflection(&self, phys: &[f64], x: f64, y: f64) -> f64 {
        let (i, s) = self.mesh.locate_x(x);
        let (k, t) = self.mesh.locate_y(y);
        let dn = &self.mesh.deck_node;
        let corners = [dn[i][k], dn[i + 1][k], dn[i + 1][k + 1], dn[i][k + 1]];
        let mut nodal = [0.0; 12];
        for (c, &n) in corners.iter().enumerate() {
            for q in 0..3 {
                nodal[3 * c + q] = phys[6 * n + 2 + q];
            }
        }
        let a = self.mesh.stations[i + 1] - self.mesh.stations[i];
        let b = self.mesh.lines[k + 1] - self.mesh.lines[k];
        deflection_at(a, b, &nodal, s, t)
    }

    /// Vertical components of a mode at deck points.
    pub fn shape_at(&self, mode: &FeMode, points: &[(f64, f64)]) -> Vec<f64> {
        points
            .iter()
            .map(|&(x, y)| self.deflection(&mode.shape, x, y))
            .collect()
    }

    /// Lateral displacement of the deck nodes on line `line` along the
    /// span, (x, u_y) (for describing lateral modes).
    pub fn lateral_along(&self, phys: &[f64], line: usize) -> Vec<(f64, f64)> {
        self.mesh
            .deck_node
            .iter()
            .zip(&self.mesh.stations)
            .map(|(row, &x)| (x, phys[6 * row[line] + 1]))
            .collect()
    }

    /// Total mass of the model as last assembled (kg).
    pub fn total_mass(&self, ws: &Workspace) -> f64 {
        ws.loads.total_mass_kg
    }

    /// Is node `n` a deck node?
    pub fn is_deck_node(&self, n: usize) -> bool {
        matches!(self.mesh.nodes[n].kind, NodeKind::Deck { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::eigen::dense_generalized;
    use crate::model::GRAVITY;
    use faer::Mat;

    /// Midspan vertical displacement of a mode at the three stringer lines.
    fn midspan(m: &FeModel, md: &FeMode) -> [f64; 3] {
        let x = 0.5 * m.spec.span_m;
        let w = m.shape_at(md, &[(x, -0.75), (x, 0.0), (x, 0.75)]);
        [w[0], w[1], w[2]]
    }

    fn to_equations(m: &FeModel, phys: &[f64]) -> Vec<f64> {
        m.eq_phys.iter().map(|&p| phys[p]).collect()
    }

    #[test]
    fn banded_lanczos_matches_the_dense_oracle_on_a_small_deck() {
        let mut spec = StructureSpec::reference();
        spec.mesh.elements_per_bay = 1;
        spec.mesh.deck_elements_between_stringers = 1;
        let model = FeModel::new(spec, FeParams::nominal()).unwrap();
        let mut ws = model.workspace();
        model.assemble(&FeParams::nominal(), &mut ws);
        let (k, m) = model.matrices(&ws);
        let n = k.n();
        let (kd, md) = (k.to_dense(), m.to_dense());
        let kf = Mat::<f64>::from_fn(n, n, |i, j| kd[i][j]);
        let mf = Mat::<f64>::from_fn(n, n, |i, j| md[i][j]);
        let (vals, vecs) = dense_generalized(&kf, &mf);
        let fac = BandLdlt::new(k).unwrap();
        let cfg = EigenConfig {
            n_modes: 6,
            ..EigenConfig::default()
        };
        let r = lowest_modes(&fac, m, &cfg).unwrap();
        let mut mx = vec![0.0; n];
        for (q, (&l, x)) in r.lambda.iter().zip(&r.vectors).enumerate() {
            assert!(
                (l / vals[q] - 1.0).abs() < 1e-8,
                "mode {q}: {l} vs {}",
                vals[q]
            );
            // Same shape: both mass-normalised, so |x^T M y| = 1.
            m.mul_vec(x, &mut mx);
            let c: f64 = (0..n).map(|i| mx[i] * vecs[(i, q)]).sum();
            assert!((c.abs() - 1.0).abs() < 1e-7, "mode {q}: x^T M y = {c}");
        }
        // No mode missed below the sixth: the Sturm count agrees.
        let sigma = 0.5 * (vals[5] + vals[6]);
        assert_eq!(crate::fe::eigen::count_below(k, m, sigma).unwrap(), 6);
        assert!(n > 300, "the small deck still has {n} equations");
    }

    #[test]
    fn reference_shapes_are_mass_normalised_and_mass_orthogonal() {
        let model = FeModel::reference();
        let mut ws = model.workspace();
        let a = model.analyse(&FeParams::nominal(), 4, &mut ws).unwrap();
        let (_, m) = model.matrices(&ws);
        let xs: Vec<Vec<f64>> = a
            .modes
            .iter()
            .map(|md| to_equations(&model, &md.shape))
            .collect();
        let mut mx = vec![0.0; m.n()];
        for (i, x) in xs.iter().enumerate() {
            m.mul_vec(x, &mut mx);
            for (j, y) in xs.iter().enumerate() {
                let v: f64 = mx.iter().zip(y).map(|(p, q)| p * q).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((v - want).abs() < 1e-9, "phi_{i}^T M phi_{j} = {v}");
            }
        }
    }

    #[test]
    fn reference_total_mass_is_the_hand_sum_of_the_description() {
        // Appendix A areas, table 3 densities, sec. 2 and 4.1 geometry.
        let stringers = (1800.0 * (8740.0 + 2.0 * 6850.0)
            + 1550.0 * (2.0 * 150.0 * 4.9 + 2.0 * 2.0 * 90.0 * 4.9))
            * 1e-6
            * 10.0;
        let deck = (17.06 + 2.0) * 1.5 * 10.0; // panels + non-structural mass
        let crossbeams = 1800.0 * 2490e-6 * 1.5 * 7.0;
        let posts = 1800.0 * 1110e-6 * 1.35 * 14.0;
        let blocks = 2.0 * 2400.0 * 1.5 * 0.3 * 0.3;
        let hand = stringers + deck + crossbeams + posts + blocks;
        let model = FeModel::reference();
        let mut ws = model.workspace();
        model.assemble(&FeParams::nominal(), &mut ws);
        let total = model.total_mass(&ws);
        assert!((total / hand - 1.0).abs() < 1e-9, "{total} vs {hand} kg");
        // Without the blocks, 82.5 kg/m over the 10 m deck: the abstract's
        // "80 kg/m" within 5 %.
        let linear = (hand - blocks) / 10.0;
        assert!((linear / 80.0 - 1.0).abs() < 0.05, "{linear} kg/m");
        // Gravity on every element sums to the weight.
        let w: f64 = -ws.loads.self_weight.iter().sum::<f64>();
        assert!(w < total * GRAVITY, "supported DOFs carry part of it");
    }

    #[test]
    fn reference_deck_against_the_papers_initial_fe() {
        // Paper, table 4 and 5 (initial FEM): 7.25 / 10.01 / 14.67 Hz and
        // 13.9 mm. Checked: the first (vertical bending) frequency within
        // 10 % and the sag (self weight + 0.70 kN/m^2, see the module docs)
        // within 20 %; modes 2 and 3 are antisymmetric (torsional-lateral)
        // as in the paper, but their frequencies are not held to the
        // paper's: the model's deck diaphragm makes them 35 % higher (module
        // docs).
        let model = FeModel::reference();
        let mut ws = model.workspace();
        let t = std::time::Instant::now();
        let a = model.analyse(&FeParams::nominal(), 3, &mut ws).unwrap();
        let elapsed = t.elapsed();
        let f: Vec<f64> = a.modes.iter().map(|m| m.frequency_hz).collect();
        eprintln!(
            "reference: {:.2} / {:.2} / {:.2} Hz, sag {:.2} mm ({:.2} load + {:.2} self weight), {} equations, {elapsed:?}",
            f[0],
            f[1],
            f[2],
            a.sag_m * 1e3,
            a.sag_pressure_m * 1e3,
            a.sag_self_weight_m * 1e3,
            model.n_equations()
        );
        assert!((f[0] / 7.25 - 1.0).abs() < 0.10, "f1 = {}", f[0]);
        assert!(
            (a.sag_m / 13.9e-3 - 1.0).abs() < 0.20,
            "sag = {} mm",
            a.sag_m * 1e3
        );
        let w1 = midspan(&model, &a.modes[0]);
        assert!(a.modes[0].energy.vertical > 0.95);
        assert!(
            w1.iter().all(|&w| w * w1[1] > 0.0),
            "mode 1 bends all stringers together: {w1:?}"
        );
        for md in &a.modes[1..3] {
            let w = midspan(&model, md);
            assert!(
                w[1].abs() < 1e-6 * w[0].abs(),
                "centre stringer on the node line: {w:?}"
            );
            assert!(
                (w[0] + w[2]).abs() < 1e-6 * w[0].abs(),
                "outer stringers opposite: {w:?}"
            );
            assert!(
                md.energy.lateral > 0.2,
                "lateral-torsional: {:?}",
                md.energy
            );
        }
        // Static and modal solves agree: a simply supported uniform beam has
        // f_1^2 delta = 5 pi^2 / 1536 (g + q / m) whatever its stiffness
        // (q = 0.70 kN/m^2 x 1.5 m, m the deck's mass per metre without the
        // blocks, which sit on the bearings).
        let blocks = 2.0 * 2400.0 * 1.5 * 0.3 * 0.3;
        let mbar = (model.total_mass(&ws) - blocks) / 10.0;
        let q = 700.0 * 1.5;
        let pi2 = std::f64::consts::PI.powi(2);
        let closed = 5.0 * pi2 / 1536.0 * (GRAVITY + q / mbar);
        let fe = f[0] * f[0] * a.sag_m;
        assert!(
            (fe / closed - 1.0).abs() < 0.04,
            "f^2 delta = {fe} vs {closed} m Hz^2"
        );
        let closed_load = 5.0 * pi2 / 1536.0 * q / mbar;
        let fe_load = f[0] * f[0] * a.sag_pressure_m;
        assert!(
            (fe_load / closed_load - 1.0).abs() < 0.04,
            "{fe_load} vs {closed_load}"
        );
        assert!(elapsed.as_secs_f64() < 2.0, "{elapsed:?}");
    }

    #[test]
    fn without_deck_composite_action_mode_one_is_the_bare_stringers_closed_form() {
        // Clamp slip 1000 x softer (the vertical tie kept as stiff): the deck
        // only loads the stringers, and mode 1 is the simply supported
        // Timoshenko beam of the three stringers (Appendix A with strips)
        // carrying the whole mass per metre.
        let mut spec = StructureSpec::reference();
        spec.connection.clamp_spacing_m *= 1000.0;
        spec.connection.rigid_factor *= 1000.0;
        let model = FeModel::new(spec, FeParams::nominal()).unwrap();
        let mut ws = model.workspace();
        let a = model.analyse(&FeParams::nominal(), 6, &mut ws).unwrap();
        let bending = a
            .modes
            .iter()
            .find(|m| {
                m.energy.vertical > 0.9 && {
                    let w = midspan(&model, m);
                    w[0] * w[1] > 0.0
                }
            })
            .expect("a vertical bending mode");
        let strip = |w: f64| 2.0 * (w * 4.9f64.powi(3) / 12.0 + w * 4.9 * 152.45f64.powi(2));
        let ei =
            (24e9 * (119.0e6 + 2.0 * 81.2e6) + 139e9 * (strip(150.0) + 2.0 * strip(90.0))) * 1e-12;
        let ga = 3e9 * (4280.0 + 2.0 * 4050.0) * 1e-6;
        let blocks = 2.0 * 2400.0 * 1.5 * 0.3 * 0.3;
        let mbar = (model.total_mass(&ws) - blocks) / 10.0;
        let l: f64 = 9.7;
        let pi = std::f64::consts::PI;
        let eb = pi / (2.0 * l * l) * (ei / mbar).sqrt();
        let closed = eb / (1.0 + pi * pi * ei / (l * l * ga)).sqrt();
        eprintln!(
            "no composite action: {:.3} Hz vs closed form {closed:.3} Hz",
            bending.frequency_hz
        );
        assert!(
            (bending.frequency_hz / closed - 1.0).abs() < 0.03,
            "{} vs {closed}",
            bending.frequency_hz
        );
        // And the reference (composite) deck is stiffer than that.
        let r = FeModel::reference();
        let mut ws = r.workspace();
        let f1 = r.analyse(&FeParams::nominal(), 1, &mut ws).unwrap().modes[0].frequency_hz;
        assert!(f1 > 1.03 * bending.frequency_hz);
    }
}

#[cfg(test)]
mod explore {
    use super::*;

    fn run(label: &str, spec: StructureSpec, p: FeParams) {
        let m = FeModel::new(spec, FeParams::nominal()).unwrap();
        let mut ws = m.workspace();
        let a = m.analyse(&p, 6, &mut ws).unwrap();
        let f: Vec<String> = a
            .modes
            .iter()
            .map(|md| {
                let pts: Vec<(f64, f64)> = [-0.75, 0.0, 0.75].iter().map(|&y| (4.85, y)).collect();
                let w = m.shape_at(md, &pts);
                format!(
                    "{:.2}(v{:.2} l{:.2} {})",
                    md.frequency_hz,
                    md.energy.vertical,
                    md.energy.lateral,
                    if (w[0] - w[2]).abs() < 1e-3 * w[0].abs().max(1e-9) {
                        "S"
                    } else {
                        "A"
                    }
                )
            })
            .collect();
        eprintln!("{label:40} sag {:.2} mm | {}", a.sag_m * 1e3, f.join(" "));
    }

    #[test]
    #[ignore = "prints the reference figures and their sensitivity to the deck connection; run with --ignored --nocapture"]
    fn print_reference() {
        let base = StructureSpec::reference();
        let nom = FeParams::nominal();
        run("reference", base.clone(), nom);
        for f in [0.1, 0.01, 0.001] {
            let mut s = base.clone();
            s.connection.clamp_spacing_m /= f;
            s.connection.rigid_factor /= f;
            run(&format!("clamp slip x {f}, bearing as stiff"), s, nom);
        }
        let mut s = base.clone();
        s.connection.clamp_spacing_m *= 1e-3;
        run("clamps 1000 x stiffer", s, nom);
        let mut p = nom;
        p.set(ParamId::ES, 160e9);
        run("E_s at table 3's lower limit", base.clone(), p);
        let mut s = base.clone();
        s.deck.membrane_thickness_m *= 0.01;
        run("deck membrane x 0.01", s, nom);
        let mut s = base.clone();
        s.deck.bending_thickness_m *= 0.3;
        run("deck bending depth x 0.3", s, nom);
        let mut s = base.clone();
        s.mesh.elements_per_bay = 4;
        s.mesh.deck_elements_between_stringers = 4;
        run("mesh twice as fine", s, nom);
    }
}
