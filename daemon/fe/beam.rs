//! The 3D Timoshenko beam element, rigid offsets and point masses.
//!
//! Bending uses the interdependent-interpolation element (Reddy 1997,
//! Friedman & Kosmatka 1993): deflection cubic, section rotation quadratic,
//! both depending on Phi = 12 EI / (kGA L^2), so that the shear strain is
//! constant along the element as the homogeneous Timoshenko equations
//! demand. Its stiffness is exact for end loads (one element reproduces a
//! shear-flexible cantilever) and it does not lock as Phi -> 0, where it is
//! the Hermite Euler-Bernoulli element. The mass matrix is the consistent
//! one of the same shape functions, translational and rotary inertia,
//! integrated by 4-point Gauss (exact: the integrands are of degree 6).
//! Axial and torsion are linear. Local axes: x along the beam, z the
//! section's major-axis direction (up for the deck members), y = z x x.

/// Section stiffness and inertia per unit length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamSection {
    /// Axial stiffness EA (N).
    pub ea: f64,
    /// Torsional stiffness GJ (N m^2).
    pub gj: f64,
    /// Bending stiffness for deflection along local z (N m^2).
    pub ei_z_defl: f64,
    /// Bending stiffness for deflection along local y (N m^2).
    pub ei_y_defl: f64,
    /// Shear stiffness kGA for deflection along local z (N); infinite for
    /// Euler-Bernoulli.
    pub gas_z_defl: f64,
    /// Shear stiffness kGA for deflection along local y (N).
    pub gas_y_defl: f64,
    /// Mass per length rho A (kg/m).
    pub mass: f64,
    /// Rotary inertia rho I for the section rotation of z deflection (kg m).
    pub rot_z_defl: f64,
    /// Rotary inertia rho I for the rotation of y deflection (kg m).
    pub rot_y_defl: f64,
    /// Polar mass moment rho (I_y + I_z) (kg m).
    pub polar: f64,
}

pub type Mat12 = [[f64; 12]; 12];
type Mat4 = [[f64; 4]; 4];

const GAUSS4: [(f64, f64); 4] = [
    (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
    (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
];

/// Interdependent shape functions on xi in [0, 1] for (w1, theta1, w2,
/// theta2), theta = dw/dx - gamma: (N_w, dN_w/dx, N_theta, dN_theta/dx).
fn iie_shapes(phi: f64, l: f64, xi: f64) -> ([f64; 4], [f64; 4], [f64; 4], [f64; 4]) {
    let c = 1.0 / (1.0 + phi);
    let (x2, x3) = (xi * xi, xi * xi * xi);
    let nw = [
        c * (2.0 * x3 - 3.0 * x2 - phi * xi + 1.0 + phi),
        c * l * (x3 - (2.0 + phi / 2.0) * x2 + (1.0 + phi / 2.0) * xi),
        -c * (2.0 * x3 - 3.0 * x2 - phi * xi),
        c * l * (x3 - (1.0 - phi / 2.0) * x2 - (phi / 2.0) * xi),
    ];
    let dnw = [
        c * (6.0 * x2 - 6.0 * xi - phi) / l,
        c * (3.0 * x2 - (4.0 + phi) * xi + 1.0 + phi / 2.0),
        -c * (6.0 * x2 - 6.0 * xi - phi) / l,
        c * (3.0 * x2 - (2.0 - phi) * xi - phi / 2.0),
    ];
    let nt = [
        c * 6.0 * (x2 - xi) / l,
        c * (3.0 * x2 - (4.0 + phi) * xi + 1.0 + phi),
        -c * 6.0 * (x2 - xi) / l,
        c * (3.0 * x2 - (2.0 - phi) * xi),
    ];
    let dnt = [
        c * 6.0 * (2.0 * xi - 1.0) / (l * l),
        c * (6.0 * xi - 4.0 - phi) / l,
        -c * 6.0 * (2.0 * xi - 1.0) / (l * l),
        c * (6.0 * xi - 2.0 + phi) / l,
    ];
    (nw, dnw, nt, dnt)
}

/// Stiffness and consistent mass of one bending plane, DOFs (w1, theta1,
/// w2, theta2) with theta the slope-like section rotation.
fn iie_plane(ei: f64, gas: f64, mass: f64, rot: f64, l: f64) -> (Mat4, Mat4) {
    let phi = if gas.is_finite() {
        12.0 * ei / (gas * l * l)
    } else {
        0.0
    };
    let mut k = [[0.0; 4]; 4];
    let mut m = [[0.0; 4]; 4];
    for &(g, wg) in &GAUSS4 {
        let xi = 0.5 * (g + 1.0);
        let w = 0.5 * wg * l;
        let (nw, dnw, nt, dnt) = iie_shapes(phi, l, xi);
        let gamma: [f64; 4] = std::array::from_fn(|a| dnw[a] - nt[a]);
        for a in 0..4 {
            for b in 0..4 {
                let shear = if gas.is_finite() {
                    gas * gamma[a] * gamma[b]
                } else {
                    0.0
                };
                k[a][b] += w * (ei * dnt[a] * dnt[b] + shear);
                m[a][b] += w * (mass * nw[a] * nw[b] + rot * nt[a] * nt[b]);
            }
        }
    }
    (k, m)
}

/// Local 12 x 12 stiffness and mass, DOFs (u, v, w, rx, ry, rz) at node 1
/// then node 2.
pub fn local_matrices(s: &BeamSection, l: f64) -> (Mat12, Mat12) {
    let mut k = [[0.0; 12]; 12];
    let mut m = [[0.0; 12]; 12];
    let lin = |stiff: f64, inertia: f64, a: usize, k: &mut Mat12, m: &mut Mat12| {
        let b = a + 6;
        let kv = stiff / l;
        k[a][a] += kv;
        k[b][b] += kv;
        k[a][b] -= kv;
        k[b][a] -= kv;
        let mv = inertia * l / 6.0;
        m[a][a] += 2.0 * mv;
        m[b][b] += 2.0 * mv;
        m[a][b] += mv;
        m[b][a] += mv;
    };
    lin(s.ea, s.mass, 0, &mut k, &mut m);
    lin(s.gj, s.polar, 3, &mut k, &mut m);
    // w along z with ry = -dw/dx (right-hand rule): theta = -ry.
    let (kp, mp) = iie_plane(s.ei_z_defl, s.gas_z_defl, s.mass, s.rot_z_defl, l);
    let map = [(2usize, 1.0), (4, -1.0), (8, 1.0), (10, -1.0)];
    scatter_plane(&kp, &mp, &map, &mut k, &mut m);
    // v along y with rz = dv/dx.
    let (kp, mp) = iie_plane(s.ei_y_defl, s.gas_y_defl, s.mass, s.rot_y_defl, l);
    let map = [(1usize, 1.0), (5, 1.0), (7, 1.0), (11, 1.0)];
    scatter_plane(&kp, &mp, &map, &mut k, &mut m);
    (k, m)
}

fn scatter_plane(kp: &Mat4, mp: &Mat4, map: &[(usize, f64); 4], k: &mut Mat12, m: &mut Mat12) {
    for (a, &(i, si)) in map.iter().enumerate() {
        for (b, &(j, sj)) in map.iter().enumerate() {
            k[i][j] += si * sj * kp[a][b];
            m[i][j] += si * sj * mp[a][b];
        }
    }
}

/// Rows: the local axes (x along `dir`, z the component of `up` normal to
/// it, y = z x x) in global coordinates.
pub fn local_axes(dir: [f64; 3], up: [f64; 3]) -> [[f64; 3]; 3] {
    let n = norm(dir);
    let ex = [dir[0] / n, dir[1] / n, dir[2] / n];
    let d = dot(up, ex);
    let zr = [up[0] - d * ex[0], up[1] - d * ex[1], up[2] - d * ex[2]];
    let nz = norm(zr);
    let ez = [zr[0] / nz, zr[1] / nz, zr[2] / nz];
    let ey = cross(ez, ex);
    [ex, ey, ez]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The 6 x 6 map from a node's (u, theta) to those of a point rigidly
/// attached at offset `e`: u_p = u + theta x e, theta_p = theta.
pub fn offset_map(e: [f64; 3]) -> [[f64; 6]; 6] {
    let mut t = [[0.0; 6]; 6];
    for (i, row) in t.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    // theta x e = -e x theta = -skew(e) theta.
    t[0][4] = e[2];
    t[0][5] = -e[1];
    t[1][3] = -e[2];
    t[1][5] = e[0];
    t[2][3] = e[1];
    t[2][4] = -e[0];
    t
}

/// Global 12 x 12 matrices of a beam between two nodes, each end rigidly
/// offset from its node by `offsets` (global), local axes `axes`.
pub fn to_global(local: &Mat12, axes: &[[f64; 3]; 3], offsets: [[f64; 3]; 2]) -> Mat12 {
    // T = blockdiag(R) * offset maps: local dofs = T * node dofs.
    let mut t = [[0.0; 12]; 12];
    for node in 0..2 {
        let om = offset_map(offsets[node]);
        for blk in 0..2 {
            for r in 0..3 {
                for c in 0..6 {
                    let mut s = 0.0;
                    for q in 0..3 {
                        s += axes[r][q] * om[blk * 3 + q][c];
                    }
                    t[node * 6 + blk * 3 + r][node * 6 + c] = s;
                }
            }
        }
    }
    congruence(local, &t)
}

/// T^T A T.
pub fn congruence(a: &Mat12, t: &Mat12) -> Mat12 {
    let mut at = [[0.0; 12]; 12];
    for i in 0..12 {
        for j in 0..12 {
            let mut s = 0.0;
            for k in 0..12 {
                s += a[i][k] * t[k][j];
            }
            at[i][j] = s;
        }
    }
    let mut out = [[0.0; 12]; 12];
    for i in 0..12 {
        for j in 0..12 {
            let mut s = 0.0;
            for k in 0..12 {
                s += t[k][i] * at[k][j];
            }
            out[i][j] = s;
        }
    }
    out
}

/// Mass matrix (6 x 6, node DOFs) of a rigid body of mass `m` whose centre
/// is at offset `e` from the node, with its own principal moments `j`
/// (about axes through its centre parallel to x, y, z).
pub fn point_mass(m: f64, j: [f64; 3], e: [f64; 3]) -> [[f64; 6]; 6] {
    let t = offset_map(e);
    let d = [m, m, m, j[0], j[1], j[2]];
    let mut out = [[0.0; 6]; 6];
    for a in 0..6 {
        for b in 0..6 {
            out[a][b] = (0..6).map(|k| t[k][a] * d[k] * t[k][b]).sum();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed_form_k(ei: f64, gas: f64, l: f64) -> Mat4 {
        let phi = 12.0 * ei / (gas * l * l);
        let c = ei / ((1.0 + phi) * l.powi(3));
        [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, (4.0 + phi) * l * l, -6.0 * l, (2.0 - phi) * l * l],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, (2.0 - phi) * l * l, -6.0 * l, (4.0 + phi) * l * l],
        ]
        .map(|r| r.map(|v| v * c))
    }

    #[test]
    fn interdependent_stiffness_is_the_exact_timoshenko_stiffness() {
        // Przemieniecki's closed form, independent of the shape functions.
        for &(ei, gas, l) in &[(2.0e6, 3.7e7, 0.6), (1.0, 1.0, 1.0), (5.0, 1e9, 2.0)] {
            let (k, _) = iie_plane(ei, gas, 1.0, 0.0, l);
            let kc = closed_form_k(ei, gas, l);
            for a in 0..4 {
                for b in 0..4 {
                    assert!(
                        (k[a][b] - kc[a][b]).abs() < 1e-9 * kc[0][0].abs().max(kc[1][1].abs()),
                        "{a}{b}: {} vs {}",
                        k[a][b],
                        kc[a][b]
                    );
                }
            }
        }
    }

    #[test]
    fn euler_bernoulli_limit_has_the_hermite_consistent_mass() {
        let (l, m) = (0.8, 3.0);
        let (_, mm) = iie_plane(1.0, f64::INFINITY, m, 0.0, l);
        let c = m * l / 420.0;
        let hermite = [
            [156.0, 22.0 * l, 54.0, -13.0 * l],
            [22.0 * l, 4.0 * l * l, 13.0 * l, -3.0 * l * l],
            [54.0, 13.0 * l, 156.0, -22.0 * l],
            [-13.0 * l, -3.0 * l * l, -22.0 * l, 4.0 * l * l],
        ];
        for a in 0..4 {
            for b in 0..4 {
                assert!((mm[a][b] - c * hermite[a][b]).abs() < 1e-12, "{a}{b}");
            }
        }
    }

    #[test]
    fn rigid_motions_cost_no_energy_and_carry_the_whole_mass() {
        let s = BeamSection {
            ea: 1e8,
            gj: 2e3,
            ei_z_defl: 3e6,
            ei_y_defl: 4e5,
            gas_z_defl: 3e7,
            gas_y_defl: 2e7,
            mass: 20.0,
            rot_z_defl: 0.002,
            rot_y_defl: 0.0003,
            polar: 0.0023,
        };
        let l = 0.7;
        let (kl, ml) = local_matrices(&s, l);
        // A beam along global y, offset ends: a rigid rotation of the pair of
        // nodes about global x must be strain-free.
        let axes = local_axes([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let e = [[0.0, 0.0, -0.1], [0.0, 0.0, -0.1]];
        let kg = to_global(&kl, &axes, e);
        let mg = to_global(&ml, &axes, e);
        // Nodes at y = 0 and y = l, rotation a about x at the origin.
        let a = 1e-3;
        let mut q = [0.0; 12];
        q[3] = a;
        q[9] = a;
        q[8] = a * l; // w of node 2 = a * y
        let f: Vec<f64> = (0..12)
            .map(|i| (0..12).map(|j| kg[i][j] * q[j]).sum())
            .collect();
        assert!(f.iter().all(|v| v.abs() < 1e-6), "{f:?}");
        // Translation along z: kinetic mass = rho A l.
        let mut t = [0.0; 12];
        t[2] = 1.0;
        t[8] = 1.0;
        let mz: f64 = (0..12)
            .map(|i| (0..12).map(|j| t[i] * mg[i][j] * t[j]).sum::<f64>())
            .sum();
        assert!((mz - s.mass * l).abs() < 1e-9 * s.mass * l, "{mz}");
    }

    #[test]
    fn point_mass_parallel_axis() {
        let m = point_mass(2.0, [0.1, 0.2, 0.3], [0.0, 0.5, 1.0]);
        // Rotation about x at the node: the mass moves on a lever of
        // sqrt(0.5^2 + 1^2): J = 0.1 + 2 * 1.25.
        assert!((m[3][3] - 2.6).abs() < 1e-12);
        assert!((m[4][4] - (0.2 + 2.0 * 1.0)).abs() < 1e-12);
        assert!((m[5][5] - (0.3 + 2.0 * 0.25)).abs() < 1e-12);
        assert!((m[0][0] - 2.0).abs() < 1e-12);
    }

    use crate::fe::band::{BandLdlt, BandMatrix};
    use crate::fe::eigen::{lowest_modes, EigenConfig};

    /// A straight beam along x in n equal elements, bending in the x-z
    /// plane only: per node (w, r_y) taken from the element's 12 x 12
    /// matrices (so the sign convention r_y = -dw/dx is exercised).
    /// `fixed` lists the physical planar DOFs (2 node + 0 for w, + 1 for
    /// r_y) held at zero. Returns banded K, M over the free DOFs and the
    /// equation of every planar DOF.
    fn planar_chain(
        s: &BeamSection,
        length: f64,
        n: usize,
        fixed: &[usize],
    ) -> (BandMatrix, BandMatrix, Vec<Option<usize>>) {
        let (kl, ml) = local_matrices(s, length / n as f64);
        let pick = [2usize, 4, 8, 10];
        let mut eq = vec![None; 2 * (n + 1)];
        let mut next = 0;
        for (p, e) in eq.iter_mut().enumerate() {
            if !fixed.contains(&p) {
                *e = Some(next);
                next += 1;
            }
        }
        let mut k = BandMatrix::zeros(next, 3);
        let mut m = BandMatrix::zeros(next, 3);
        for el in 0..n {
            for (a, &ia) in pick.iter().enumerate() {
                for (b, &ib) in pick.iter().enumerate() {
                    if let (Some(ea), Some(eb)) = (eq[2 * el + a], eq[2 * el + b]) {
                        if ea >= eb {
                            k.add(ea, eb, kl[ia][ib]);
                            m.add(ea, eb, ml[ia][ib]);
                        }
                    }
                }
            }
        }
        (k, m, eq)
    }

    fn section(e: f64, g: f64, rho: f64, b: f64, h: f64, shear: bool, rotary: bool) -> BeamSection {
        let (a, i) = (b * h, b * h.powi(3) / 12.0);
        BeamSection {
            ea: e * a,
            gj: 1.0,
            ei_z_defl: e * i,
            ei_y_defl: e * i,
            gas_z_defl: if shear {
                5.0 / 6.0 * g * a
            } else {
                f64::INFINITY
            },
            gas_y_defl: f64::INFINITY,
            mass: rho * a,
            rot_z_defl: if rotary { rho * i } else { 0.0 },
            rot_y_defl: 0.0,
            polar: 1.0,
        }
    }

    fn simply_supported_hz(s: &BeamSection, length: f64, n: usize, modes: usize) -> Vec<f64> {
        let (k, m, _) = planar_chain(s, length, n, &[0, 2 * n]);
        let f = BandLdlt::new(&k).unwrap();
        let cfg = EigenConfig {
            n_modes: modes,
            ..EigenConfig::default()
        };
        let r = lowest_modes(&f, &m, &cfg).unwrap();
        r.lambda
            .iter()
            .map(|l| l.sqrt() / (2.0 * std::f64::consts::PI))
            .collect()
    }

    /// The simply supported Timoshenko beam (Timoshenko 1921): with
    /// w = W sin(kx), psi = Psi cos(kx), k = n pi / L, the two equations
    /// give (kGA k^2 - rho A w^2)(EI k^2 + kGA - rho I w^2) = (kGA k)^2, a
    /// quadratic in w^2 whose lower root is the bending frequency.
    fn timoshenko_closed_form_hz(s: &BeamSection, length: f64, n: usize) -> f64 {
        let k = n as f64 * std::f64::consts::PI / length;
        let (ka, ei, ra, ri) = (s.gas_z_defl, s.ei_z_defl, s.mass, s.rot_z_defl);
        // a w^4 - b w^2 + c = 0
        let a = ra * ri;
        let b = ra * (ei * k * k + ka) + ri * ka * k * k;
        let c = ka * k * k * ei * k * k;
        let w2 = (b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
        w2.sqrt() / (2.0 * std::f64::consts::PI)
    }

    #[test]
    fn simply_supported_slender_beam_has_the_euler_bernoulli_frequencies() {
        // f_n = n^2 pi / (2 L^2) sqrt(EI / m).
        let (l, n) = (9.7, 24);
        let s = section(24e9, 3e9, 1800.0, 0.15, 0.3, false, false);
        let f = simply_supported_hz(&s, l, n, 4);
        for (i, &fi) in f.iter().enumerate() {
            let r = (i + 1) as f64;
            let exact =
                r * r * std::f64::consts::PI / (2.0 * l * l) * (s.ei_z_defl / s.mass).sqrt();
            eprintln!(
                "mode {}: {fi:.4} vs {exact:.4} Hz, error {:.2e}",
                i + 1,
                fi / exact - 1.0
            );
            assert!(
                (fi / exact - 1.0).abs() < 2e-4,
                "mode {}: {fi} vs {exact}",
                i + 1
            );
        }
    }

    #[test]
    fn simply_supported_stocky_beam_matches_timoshenko_with_shear_and_rotary_inertia() {
        // L / h = 5 and the GFRP ratio G / E = 1/8: shear and rotary
        // inertia take 7 % off the first frequency and 35 % off the third.
        // The error is the discretisation's: it falls as 1 / n^2.
        let (l, n) = (1.5, 60);
        let s = section(24e9, 3e9, 1800.0, 0.1, 0.3, true, true);
        let f = simply_supported_hz(&s, l, n, 3);
        let coarse = simply_supported_hz(&s, l, n / 2, 3);
        for (i, &fi) in f.iter().enumerate() {
            let exact = timoshenko_closed_form_hz(&s, l, i + 1);
            let err = (fi / exact - 1.0).abs();
            let err_coarse = (coarse[i] / exact - 1.0).abs();
            eprintln!(
                "mode {}: {fi:.4} vs {exact:.4} Hz, error {err:.2e} ({err_coarse:.2e} at n/2)",
                i + 1
            );
            assert!(err < 1e-3, "mode {}: {fi} vs {exact}", i + 1);
            assert!(err < 0.3 * err_coarse, "mode {}: no convergence", i + 1);
            let r = (i + 1) as f64;
            let eb = r * r * std::f64::consts::PI / (2.0 * l * l) * (s.ei_z_defl / s.mass).sqrt();
            // The test can tell: Euler-Bernoulli is far off already.
            assert!(exact < 0.95 * eb, "mode {}: {exact} vs EB {eb}", i + 1);
        }
        // Shear alone (no rotary inertia) is its own closed form too.
        let s2 = section(24e9, 3e9, 1800.0, 0.1, 0.3, true, false);
        let mut s2r = s2;
        s2r.rot_z_defl = 1e-12 * s2.mass;
        let f2 = simply_supported_hz(&s2, l, n, 1)[0];
        let exact2 = timoshenko_closed_form_hz(&s2r, l, 1);
        assert!((f2 / exact2 - 1.0).abs() < 1e-4, "{f2} vs {exact2}");
        assert!(f2 > f[0], "rotary inertia lowers the frequency");
    }

    #[test]
    fn cantilever_tip_load_deflection_is_bending_plus_shear() {
        // delta = P L^3 / (3 EI) + P L / kGA: the interdependent element is
        // exact for end loads, so three elements give it to rounding.
        let (l, n, p) = (2.0, 3, 1.0e4);
        let s = section(24e9, 3e9, 1800.0, 0.1, 0.3, true, true);
        let (k, _, eq) = planar_chain(&s, l, n, &[0, 1]);
        let f = BandLdlt::new(&k).unwrap();
        let mut u = vec![0.0; k.n()];
        // Downward tip force: -P on w of the last node.
        u[eq[2 * n].unwrap()] = -p;
        f.solve_in_place(&mut u);
        let tip = -u[eq[2 * n].unwrap()];
        let exact = p * l.powi(3) / (3.0 * s.ei_z_defl) + p * l / s.gas_z_defl;
        assert!((tip / exact - 1.0).abs() < 1e-9, "{tip} vs {exact}");
        let bending_only = p * l.powi(3) / (3.0 * s.ei_z_defl);
        assert!(exact > 1.05 * bending_only);
        // Tip slope P L^2 / (2 EI), as r_y = -dw/dx = +P L^2 / 2EI for a
        // downward tip.
        let slope = u[eq[2 * n + 1].unwrap()];
        let exact_slope = p * l * l / (2.0 * s.ei_z_defl);
        assert!(
            (slope / exact_slope - 1.0).abs() < 1e-9,
            "{slope} vs {exact_slope}"
        );
    }
}
