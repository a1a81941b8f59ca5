//! Stiffness, mass and static load of the deck model for one set of
//! material parameters, into banded matrices over the mesh's equations.
//!
//! Element matrices depend on the parameters (the Timoshenko ratio Phi and
//! the orthotropic membrane's condensation are not linear in the moduli),
//! so they are recomputed at every assembly, once per distinct element
//! geometry: the reference mesh has a handful of distinct beam lengths and
//! panel sizes, so assembly is a small part of a modal solve.

use super::band::BandMatrix;
use super::beam::{local_matrices, point_mass, to_global, BeamSection, Mat12};
use super::mesh::{EqMap, Member, Mesh};
use super::params::{FeParams, ParamId};
use super::plate::{element_matrices, Mat20, PlaneStress, PlateSection};
use super::section::{block_section, crossbeam_section, post_body, stringer_section};
use super::spec::StructureSpec;
use crate::model::GRAVITY;

/// What [`assemble`] produces besides K and M.
#[derive(Debug, Clone, Default)]
pub struct Loads {
    /// Gravity on every mass (N, equations).
    pub self_weight: Vec<f64>,
    /// The static test's uniform pressure on the deck (N, equations).
    pub pressure: Vec<f64>,
    /// Every element's mass, supported DOFs included (kg).
    pub total_mass_kg: f64,
}

/// The deck panel section for the parameters: the description's panel
/// weight scales with the GFRP density (same geometry), plus the
/// non-structural mass.
pub fn deck_section(spec: &StructureSpec, p: &FeParams, nominal_rho_gfrp: f64) -> PlateSection {
    PlateSection {
        material: PlaneStress::orthotropic(
            p.get(ParamId::E1D),
            p.get(ParamId::E2D),
            p.get(ParamId::Nu12D),
            p.get(ParamId::G12D),
            spec.deck.strong_direction_transverse,
        ),
        membrane_t: spec.deck.membrane_thickness_m,
        bending_h: spec.deck.bending_thickness_m,
        areal_mass: spec.deck.areal_mass_kg_per_m2 * p.get(ParamId::RhoGfrp) / nominal_rho_gfrp
            + p.get(ParamId::MAdd),
    }
}

fn scatter<const N: usize>(maps: &[EqMap], ke: &[[f64; N]; N], band: &mut BandMatrix) {
    for i in 0..N {
        for j in 0..N {
            let v = ke[i][j];
            if v == 0.0 {
                continue;
            }
            for &(ea, ca) in &maps[i] {
                for &(eb, cb) in &maps[j] {
                    if ea >= eb {
                        band.add(ea, eb, ca * cb * v);
                    }
                }
            }
        }
    }
}

fn scatter_vec(maps: &[EqMap], fe: &[f64], f: &mut [f64]) {
    for (m, &v) in maps.iter().zip(fe) {
        for &(e, c) in m {
            f[e] += c * v;
        }
    }
}

/// Downward gravity on an element, -g M r with r the unit vertical
/// translation, and the element's mass r^T M r.
fn gravity<const N: usize>(me: &[[f64; N]; N], z_dofs: &[usize]) -> ([f64; N], f64) {
    let mut f = [0.0; N];
    for (i, fi) in f.iter_mut().enumerate() {
        *fi = -GRAVITY * z_dofs.iter().map(|&j| me[i][j]).sum::<f64>();
    }
    let mass = -z_dofs.iter().map(|&i| f[i]).sum::<f64>() / GRAVITY;
    (f, mass)
}

/// A cache of element matrices keyed by an exact geometry key.
struct Cache<K: PartialEq, V> {
    entries: Vec<(K, V)>,
}

impl<K: PartialEq, V: Clone> Cache<K, V> {
    fn new() -> Self {
        Cache {
            entries: Vec::new(),
        }
    }
    fn get(&mut self, key: K, make: impl FnOnce() -> V) -> V {
        if let Some((_, v)) = self.entries.iter().find(|(k, _)| *k == key) {
            return v.clone();
        }
        let v = make();
        self.entries.push((key, v.clone()));
        v
    }
}

/// Precomputed equation maps of every element (the order of
/// [`Mesh::element_dofs`]).
#[derive(Debug, Clone)]
pub struct ElementMaps {
    maps: Vec<Vec<EqMap>>,
}

impl ElementMaps {
    pub fn new(mesh: &Mesh) -> ElementMaps {
        ElementMaps {
            maps: mesh
                .element_dofs()
                .into_iter()
                .map(|d| d.into_iter().map(|p| mesh.eq_map(p)).collect())
                .collect(),
        }
    }
}

/// Assembles K and M (cleared first) and the two static load vectors.
#[allow(clippy::too_many_arguments)]
pub fn assemble(
    spec: &StructureSpec,
    mesh: &Mesh,
    maps: &ElementMaps,
    p: &FeParams,
    nominal_rho_gfrp: f64,
    slip_factor: f64,
    k: &mut BandMatrix,
    m: &mut BandMatrix,
    loads: &mut Loads,
) {
    k.clear();
    m.clear();
    loads.self_weight.clear();
    loads.self_weight.resize(mesh.n_eq, 0.0);
    loads.pressure.clear();
    loads.pressure.resize(mesh.n_eq, 0.0);
    loads.total_mass_kg = 0.0;
    let stringers: Vec<BeamSection> = spec
        .stringers
        .iter()
        .map(|s| stringer_section(s, p))
        .collect();
    let crossbeam = crossbeam_section(&spec.crossbeams.profile, p);
    let block = block_section(&spec.end_blocks, mesh.block_mass_factor, p);
    let mut beam_cache: Cache<(Member, u64), (Mat12, Mat12)> = Cache::new();
    let mut e = 0;
    let z12 = [2usize, 8];
    for b in &mesh.beams {
        let sec = match b.member {
            Member::Stringer(s) => &stringers[s],
            Member::Crossbeam => &crossbeam,
            Member::Block => &block,
        };
        let (kl, ml) = beam_cache.get((b.member, b.length.to_bits()), || {
            local_matrices(sec, b.length)
        });
        let mut kg = to_global(&kl, &b.axes, b.offsets);
        if let Member::Stringer(s) = b.member {
            let f = spec.stringers[s].stiffness_factor;
            if f != 1.0 {
                kg.iter_mut().flatten().for_each(|v| *v *= f);
            }
        }
        let mg = to_global(&ml, &b.axes, b.offsets);
        scatter(&maps.maps[e], &kg, k);
        scatter(&maps.maps[e], &mg, m);
        let (g, mass) = gravity(&mg, &z12);
        scatter_vec(&maps.maps[e], &g, &mut loads.self_weight);
        loads.total_mass_kg += mass;
        e += 1;
    }
    let deck = deck_section(spec, p, nominal_rho_gfrp);
    let pressure = spec.static_test.pressure_kn_per_m2 * 1e3;
    let mut plate_cache: Cache<(u64, u64), (Mat20, Mat20, [f64; 20])> = Cache::new();
    let z20 = [2usize, 7, 12, 17];
    for pl in &mesh.plates {
        let (kp, mp, fp) = plate_cache.get((pl.a.to_bits(), pl.b.to_bits()), || {
            element_matrices(&deck, pl.a, pl.b)
        });
        scatter(&maps.maps[e], &kp, k);
        scatter(&maps.maps[e], &mp, m);
        let (g, mass) = gravity(&mp, &z20);
        scatter_vec(&maps.maps[e], &g, &mut loads.self_weight);
        loads.total_mass_kg += mass;
        let fq: Vec<f64> = fp.iter().map(|v| v * pressure).collect();
        scatter_vec(&maps.maps[e], &fq, &mut loads.pressure);
        e += 1;
    }
    let slip = clamp_slip_per_m(spec, p);
    for c in &mesh.connectors {
        let kc = connector_matrix(spec, c, slip, slip_factor);
        scatter(&maps.maps[e], &kc, k);
        e += 1;
    }
    if let Some(kb) = spec.supports.vertical_stiffness_n_per_m {
        for &d in &mesh.bearings {
            for (eq, c) in mesh.eq_map(d) {
                k.add(eq, eq, kb * c * c);
            }
        }
    }
    let (pm, pj) = post_body(&spec.posts, p);
    for post in &mesh.posts {
        let mp = point_mass(pm, pj, post.offset);
        scatter(&maps.maps[e], &mp, m);
        let (g, mass) = gravity(&mp, &[2]);
        scatter_vec(&maps.maps[e], &g, &mut loads.self_weight);
        loads.total_mass_kg += mass;
        e += 1;
    }
}

/// Slip stiffness of the clamps per metre of stringer (N/m per m): each a
/// steel dowel fixed in panel and flange, 12 E_s I / l^3.
pub fn clamp_slip_per_m(spec: &StructureSpec, p: &FeParams) -> f64 {
    let c = &spec.connection;
    let d = c.clamp_diameter_mm * 1e-3;
    let l = c.clamp_length_mm * 1e-3;
    let i = std::f64::consts::PI * d.powi(4) / 64.0;
    c.clamps_per_position * 12.0 * p.get(ParamId::ES) * i / l.powi(3) / c.clamp_spacing_m
}

/// Spring between the stringer's deck-level point (rigid link from its
/// axis) and the deck node: slip along x and y, stiff bearing along z and
/// stiff contact against relative rotation about the stringer axis over
/// the flange width. `slip_factor` scales the slip (x, y) only: the bearing
/// and contact stay `rigid_factor` times the unscaled slip stiffness.
fn connector_matrix(
    spec: &StructureSpec,
    c: &super::mesh::Connector,
    slip: f64,
    slip_factor: f64,
) -> Mat12 {
    let kx = slip * slip_factor * c.length;
    let kz = spec.connection.rigid_factor * slip * c.length;
    let bf = spec.stringers[c.stringer].profile.b_mm * 1e-3;
    let kd = [kx, kx, kz, kz * bf * bf / 12.0, 0.0, 0.0];
    // Relative motion d = u_deck - T u_stringer.
    let t = super::beam::offset_map(c.offset);
    let mut g = [[0.0; 12]; 12];
    for a in 0..6 {
        for b in 0..6 {
            let mut ss = 0.0;
            for q in 0..6 {
                ss += t[q][a] * kd[q] * t[q][b];
            }
            g[a][b] = ss;
        }
        for b in 0..6 {
            g[a][6 + b] = -t[b][a] * kd[b];
            g[6 + b][a] = g[a][6 + b];
        }
        g[6 + a][6 + a] = kd[a];
    }
    g
}
