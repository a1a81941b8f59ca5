//! The deck panel element: a flat rectangular orthotropic plate, membrane
//! plus bending, uncoupled about its mid-plane (the eccentricity to the
//! stringers is carried by the connection, see `mesh`).
//!
//! Membrane: bilinear with Wilson's two incompatible modes per displacement
//! (QM6), condensed out: without them a bilinear rectangle locks in in-plane
//! bending, which is the deck's lateral (diaphragm) action; with them it
//! passes the patch test on rectangles and bends exactly for a linear
//! moment. Bending: the Adini-Clough-Melosh rectangle (Kirchhoff, 12 DOFs:
//! w and the two rotations per node), non-conforming but convergent on
//! rectangles; the 40 mm Plank HD panel between stringers 0.75 m apart is
//! thin (span/depth 19), so transverse shear is left out. Mass: consistent
//! (translations only; the panel's rotary inertia mu h^2/12 is 1e-4 of its
//! translational inertia over an element).
//!
//! Node order (0,0), (a,0), (a,b), (0,b); DOFs per node (u, v, w, rx, ry)
//! with rx = dw/dy and ry = -dw/dx (right-hand rotations).

/// Plane-stress stiffness of the panel material in deck axes (x along the
/// span, y across): [[xx, xy, 0], [xy, yy, 0], [0, 0, ss]] (Pa).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneStress {
    pub xx: f64,
    pub yy: f64,
    pub xy: f64,
    pub ss: f64,
}

impl PlaneStress {
    /// Orthotropic lamina: direction 1 (pultrusion) along deck y when
    /// `strong_transverse`, else along x.
    pub fn orthotropic(e1: f64, e2: f64, nu12: f64, g12: f64, strong_transverse: bool) -> Self {
        let nu21 = nu12 * e2 / e1;
        let den = 1.0 - nu12 * nu21;
        let (q11, q22, q12) = (e1 / den, e2 / den, nu12 * e2 / den);
        if strong_transverse {
            PlaneStress {
                xx: q22,
                yy: q11,
                xy: q12,
                ss: g12,
            }
        } else {
            PlaneStress {
                xx: q11,
                yy: q22,
                xy: q12,
                ss: g12,
            }
        }
    }

    fn scaled(&self, f: f64) -> [[f64; 3]; 3] {
        [
            [self.xx * f, self.xy * f, 0.0],
            [self.xy * f, self.yy * f, 0.0],
            [0.0, 0.0, self.ss * f],
        ]
    }
}

/// Panel properties for one element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlateSection {
    pub material: PlaneStress,
    /// Thickness that carries membrane forces (m).
    pub membrane_t: f64,
    /// Equivalent solid thickness for bending, D = Q h^3 / 12 (m).
    pub bending_h: f64,
    /// Mass per area (kg/m^2).
    pub areal_mass: f64,
}

pub type Mat20 = [[f64; 20]; 20];

const G2: [(f64, f64); 2] = [
    (-0.577_350_269_189_625_8, 1.0),
    (0.577_350_269_189_625_8, 1.0),
];
const G3: [(f64, f64); 3] = [
    (-0.774_596_669_241_483_4, 5.0 / 9.0),
    (0.0, 8.0 / 9.0),
    (0.774_596_669_241_483_4, 5.0 / 9.0),
];
const G4: [(f64, f64); 4] = [
    (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
    (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
];
const CORNERS: [(f64, f64); 4] = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];

/// Inverse of a small dense matrix by Gauss-Jordan with partial pivoting.
pub(crate) fn invert<const N: usize>(a: &[[f64; N]; N]) -> Option<[[f64; N]; N]> {
    let mut m = *a;
    let mut inv = [[0.0; N]; N];
    for (i, row) in inv.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for c in 0..N {
        let p = (c..N).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
        if m[p][c].abs() < 1e-300 {
            return None;
        }
        m.swap(c, p);
        inv.swap(c, p);
        let d = 1.0 / m[c][c];
        for j in 0..N {
            m[c][j] *= d;
            inv[c][j] *= d;
        }
        for r in 0..N {
            if r != c {
                let f = m[r][c];
                if f != 0.0 {
                    for j in 0..N {
                        m[r][j] -= f * m[c][j];
                        inv[r][j] -= f * inv[c][j];
                    }
                }
            }
        }
    }
    Some(inv)
}

/// Membrane stiffness (8 x 8 over (u_i, v_i)) with the incompatible modes
/// condensed, and consistent membrane mass (8 x 8).
fn membrane(s: &PlateSection, a: f64, b: f64) -> ([[f64; 8]; 8], [[f64; 8]; 8]) {
    let d = s.material.scaled(s.membrane_t);
    // Full 12 x 12 over (u0, v0, ..., u3, v3, au1, au2, av1, av2).
    let mut k = [[0.0; 12]; 12];
    let mut m = [[0.0; 8]; 8];
    let jac = a * b / 4.0;
    for &(xi, wx) in &G2 {
        for &(eta, wy) in &G2 {
            let w = wx * wy * jac;
            let mut bm = [[0.0; 12]; 3];
            let mut n = [0.0; 4];
            for (i, &(xi_i, eta_i)) in CORNERS.iter().enumerate() {
                n[i] = 0.25 * (1.0 + xi * xi_i) * (1.0 + eta * eta_i);
                let dx = 0.25 * xi_i * (1.0 + eta * eta_i) * 2.0 / a;
                let dy = 0.25 * eta_i * (1.0 + xi * xi_i) * 2.0 / b;
                bm[0][2 * i] = dx;
                bm[1][2 * i + 1] = dy;
                bm[2][2 * i] = dy;
                bm[2][2 * i + 1] = dx;
            }
            let dp1 = -4.0 * xi / a;
            let dp2 = -4.0 * eta / b;
            bm[0][8] = dp1;
            bm[2][9] = dp2;
            bm[1][11] = dp2;
            bm[2][10] = dp1;
            for i in 0..12 {
                for j in 0..12 {
                    let mut v = 0.0;
                    for p in 0..3 {
                        for q in 0..3 {
                            v += bm[p][i] * d[p][q] * bm[q][j];
                        }
                    }
                    k[i][j] += w * v;
                }
            }
            for i in 0..4 {
                for j in 0..4 {
                    let v = w * s.areal_mass * n[i] * n[j];
                    m[2 * i][2 * j] += v;
                    m[2 * i + 1][2 * j + 1] += v;
                }
            }
        }
    }
    let mut kii = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            kii[i][j] = k[8 + i][8 + j];
        }
    }
    let kinv = invert(&kii).unwrap_or([[0.0; 4]; 4]);
    let mut kc = [[0.0; 8]; 8];
    for i in 0..8 {
        for j in 0..8 {
            let mut corr = 0.0;
            for p in 0..4 {
                for q in 0..4 {
                    corr += k[i][8 + p] * kinv[p][q] * k[8 + q][j];
                }
            }
            kc[i][j] = k[i][j] - corr;
        }
    }
    (kc, m)
}

/// The ACM polynomial terms and their derivatives at (s, t) in [0, 1]^2:
/// (p, dp/ds, dp/dt, d2p/ds2, d2p/dt2, d2p/dsdt).
fn acm_terms(s: f64, t: f64) -> [[f64; 12]; 6] {
    let (s2, t2, s3, t3) = (s * s, t * t, s * s * s, t * t * t);
    [
        [
            1.0,
            s,
            t,
            s2,
            s * t,
            t2,
            s3,
            s2 * t,
            s * t2,
            t3,
            s3 * t,
            s * t3,
        ],
        [
            0.0,
            1.0,
            0.0,
            2.0 * s,
            t,
            0.0,
            3.0 * s2,
            2.0 * s * t,
            t2,
            0.0,
            3.0 * s2 * t,
            t3,
        ],
        [
            0.0,
            0.0,
            1.0,
            0.0,
            s,
            2.0 * t,
            0.0,
            s2,
            2.0 * s * t,
            3.0 * t2,
            s3,
            3.0 * s * t2,
        ],
        [
            0.0,
            0.0,
            0.0,
            2.0,
            0.0,
            0.0,
            6.0 * s,
            2.0 * t,
            0.0,
            0.0,
            6.0 * s * t,
            0.0,
        ],
        [
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            2.0,
            0.0,
            0.0,
            2.0 * s,
            6.0 * t,
            0.0,
            6.0 * s * t,
        ],
        [
            0.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            2.0 * s,
            2.0 * t,
            0.0,
            3.0 * s2,
            3.0 * t2,
        ],
    ]
}

/// C^{-1}: ACM coefficients from the 12 nodal DOFs (w, rx, ry per node).
fn acm_coefficients(a: f64, b: f64) -> [[f64; 12]; 12] {
    let mut c = [[0.0; 12]; 12];
    for (i, &(xi, eta)) in CORNERS.iter().enumerate() {
        let (s, t) = (0.5 * (xi + 1.0), 0.5 * (eta + 1.0));
        let p = acm_terms(s, t);
        for k in 0..12 {
            c[3 * i][k] = p[0][k];
            c[3 * i + 1][k] = p[2][k] / b;
            c[3 * i + 2][k] = -p[1][k] / a;
        }
    }
    invert(&c).unwrap_or([[0.0; 12]; 12])
}

/// ACM shape functions for w at (s, t) (fractions of a and b).
fn acm_shapes(cinv: &[[f64; 12]; 12], s: f64, t: f64) -> ([f64; 12], [[f64; 12]; 3]) {
    let p = acm_terms(s, t);
    let mut n = [0.0; 12];
    let mut d2 = [[0.0; 12]; 3];
    for j in 0..12 {
        for k in 0..12 {
            n[j] += p[0][k] * cinv[k][j];
            d2[0][j] += p[3][k] * cinv[k][j];
            d2[1][j] += p[4][k] * cinv[k][j];
            d2[2][j] += p[5][k] * cinv[k][j];
        }
    }
    (n, d2)
}

/// Bending stiffness, consistent mass (12 x 12 over (w, rx, ry) per node)
/// and the load vector of a unit uniform pressure (downward positive).
fn bending(s: &PlateSection, a: f64, b: f64) -> ([[f64; 12]; 12], [[f64; 12]; 12], [f64; 12]) {
    let d = s.material.scaled(s.bending_h.powi(3) / 12.0);
    let cinv = acm_coefficients(a, b);
    let mut k = [[0.0; 12]; 12];
    let mut m = [[0.0; 12]; 12];
    let mut f = [0.0; 12];
    let jac = a * b / 4.0;
    for &(xi, wx) in &G3 {
        for &(eta, wy) in &G3 {
            let w = wx * wy * jac;
            let (n, d2) = acm_shapes(&cinv, 0.5 * (xi + 1.0), 0.5 * (eta + 1.0));
            // Curvatures (-w_xx, -w_yy, -2 w_xy).
            let bm: [[f64; 12]; 3] = [
                d2[0].map(|v| -v / (a * a)),
                d2[1].map(|v| -v / (b * b)),
                d2[2].map(|v| -2.0 * v / (a * b)),
            ];
            for i in 0..12 {
                for j in 0..12 {
                    let mut v = 0.0;
                    for p in 0..3 {
                        for q in 0..3 {
                            v += bm[p][i] * d[p][q] * bm[q][j];
                        }
                    }
                    k[i][j] += w * v;
                }
                f[i] -= w * n[i];
            }
        }
    }
    for &(xi, wx) in &G4 {
        for &(eta, wy) in &G4 {
            let w = wx * wy * jac * s.areal_mass;
            let (n, _) = acm_shapes(&cinv, 0.5 * (xi + 1.0), 0.5 * (eta + 1.0));
            for i in 0..12 {
                for j in 0..12 {
                    m[i][j] += w * n[i] * n[j];
                }
            }
        }
    }
    (k, m, f)
}

/// Stiffness, mass and unit-pressure load (N per Pa, acting down) of one
/// panel element over its 20 DOFs.
pub fn element_matrices(s: &PlateSection, a: f64, b: f64) -> (Mat20, Mat20, [f64; 20]) {
    let (km, mm) = membrane(s, a, b);
    let (kb, mb, fb) = bending(s, a, b);
    let mut k = [[0.0; 20]; 20];
    let mut m = [[0.0; 20]; 20];
    let mut f = [0.0; 20];
    for i in 0..4 {
        for j in 0..4 {
            for p in 0..2 {
                for q in 0..2 {
                    k[5 * i + p][5 * j + q] = km[2 * i + p][2 * j + q];
                    m[5 * i + p][5 * j + q] = mm[2 * i + p][2 * j + q];
                }
            }
            for p in 0..3 {
                for q in 0..3 {
                    k[5 * i + 2 + p][5 * j + 2 + q] = kb[3 * i + p][3 * j + q];
                    m[5 * i + 2 + p][5 * j + 2 + q] = mb[3 * i + p][3 * j + q];
                }
            }
        }
        for p in 0..3 {
            f[5 * i + 2 + p] = fb[3 * i + p];
        }
    }
    (k, m, f)
}

/// w at fractions (s, t) of an element from its nodal (w, rx, ry) x 4.
pub fn deflection_at(a: f64, b: f64, nodal: &[f64; 12], s: f64, t: f64) -> f64 {
    let cinv = acm_coefficients(a, b);
    let (n, _) = acm_shapes(&cinv, s, t);
    n.iter().zip(nodal).map(|(p, q)| p * q).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iso(e: f64, nu: f64) -> PlaneStress {
        PlaneStress::orthotropic(e, e, nu, e / (2.0 * (1.0 + nu)), false)
    }

    fn section() -> PlateSection {
        PlateSection {
            material: iso(20e9, 0.3),
            membrane_t: 0.01,
            bending_h: 0.03,
            areal_mass: 17.0,
        }
    }

    #[test]
    fn acm_interpolates_its_nodal_values_and_rigid_tilts() {
        let (a, b) = (0.6, 0.375);
        // A tilted plane w = 0.1 + 0.2 x - 0.3 y: rx = -0.3, ry = -0.2.
        let mut nodal = [0.0; 12];
        for (i, &(x, y)) in [(0.0, 0.0), (a, 0.0), (a, b), (0.0, b)].iter().enumerate() {
            nodal[3 * i] = 0.1 + 0.2 * x - 0.3 * y;
            nodal[3 * i + 1] = -0.3;
            nodal[3 * i + 2] = -0.2;
        }
        for &(s, t) in &[(0.3, 0.7), (0.5, 0.5), (1.0, 0.2)] {
            let w = deflection_at(a, b, &nodal, s, t);
            assert!((w - (0.1 + 0.2 * s * a - 0.3 * t * b)).abs() < 1e-12);
        }
        let (k, m, f) = element_matrices(&section(), a, b);
        // The tilt is strain-free.
        let mut q = [0.0; 20];
        for i in 0..4 {
            for p in 0..3 {
                q[5 * i + 2 + p] = nodal[3 * i + p];
            }
        }
        for row in &k {
            let r: f64 = row.iter().zip(&q).map(|(x, y)| x * y).sum();
            assert!(r.abs() < 1e-3, "{r}");
        }
        // Unit pressure: total load = area; unit vertical motion: mass = mu ab.
        let total: f64 = (0..4).map(|i| f[5 * i + 2]).sum();
        assert!((total + a * b).abs() < 1e-12, "{total}");
        let mut t = [0.0; 20];
        for i in 0..4 {
            t[5 * i + 2] = 1.0;
        }
        let mz: f64 = (0..20)
            .map(|i| (0..20).map(|j| t[i] * m[i][j] * t[j]).sum::<f64>())
            .sum();
        assert!((mz - 17.0 * a * b).abs() < 1e-9);
    }

    #[test]
    fn membrane_bends_in_plane_without_locking() {
        // Pure in-plane bending of one element (linear sigma_x across y):
        // u = kappa x (y - b/2), v = -kappa x^2 / 2 is exact for a beam with
        // nu = 0; the incompatible modes let QM6 represent it, so the strain
        // energy equals the exact E I kappa^2 a / 2.
        let (a, b) = (0.6, 0.375);
        let s = PlateSection {
            material: iso(20e9, 0.0),
            ..section()
        };
        let (k, _) = membrane(&s, a, b);
        let kappa = 1e-3;
        let nodes = [(0.0, 0.0), (a, 0.0), (a, b), (0.0, b)];
        let mut q = [0.0; 8];
        for (i, &(x, y)) in nodes.iter().enumerate() {
            q[2 * i] = kappa * x * (y - b / 2.0);
            q[2 * i + 1] = -kappa * x * x / 2.0;
        }
        let e: f64 = 0.5
            * (0..8)
                .map(|i| (0..8).map(|j| q[i] * k[i][j] * q[j]).sum::<f64>())
                .sum::<f64>();
        let exact = 0.5 * 20e9 * s.membrane_t * b.powi(3) / 12.0 * kappa * kappa * a;
        assert!((e / exact - 1.0).abs() < 1e-9, "{e} vs {exact}");
    }

    use crate::fe::band::{BandLdlt, BandMatrix};
    use crate::fe::eigen::{lowest_modes, EigenConfig};

    /// A simply supported a x b plate in nx x ny ACM elements, bending DOFs
    /// (w, rx, ry) per node: w = 0 on every edge, and the rotation along
    /// each edge (rx = dw/dy on x = 0, a; ry = -dw/dx on y = 0, b) zero.
    /// Returns K, M, the unit-pressure load and the centre node's w
    /// equation.
    fn ss_plate(
        sec: &PlateSection,
        a: f64,
        b: f64,
        nx: usize,
        ny: usize,
    ) -> (BandMatrix, BandMatrix, Vec<f64>, usize) {
        let node = |i: usize, j: usize| j * (nx + 1) + i;
        let mut eq = vec![None; 3 * (nx + 1) * (ny + 1)];
        let mut n_eq = 0;
        for j in 0..=ny {
            for i in 0..=nx {
                let x_edge = i == 0 || i == nx;
                let y_edge = j == 0 || j == ny;
                let held = [x_edge || y_edge, x_edge, y_edge];
                for (c, &h) in held.iter().enumerate() {
                    if !h {
                        eq[3 * node(i, j) + c] = Some(n_eq);
                        n_eq += 1;
                    }
                }
            }
        }
        let bw = 3 * (nx + 3);
        let mut k = BandMatrix::zeros(n_eq, bw);
        let mut m = BandMatrix::zeros(n_eq, bw);
        let mut f = vec![0.0; n_eq];
        let (ea, eb) = (a / nx as f64, b / ny as f64);
        let (ke, me, fe) = element_matrices(sec, ea, eb);
        for j in 0..ny {
            for i in 0..nx {
                let corners = [
                    node(i, j),
                    node(i + 1, j),
                    node(i + 1, j + 1),
                    node(i, j + 1),
                ];
                let map: Vec<(usize, Option<usize>)> = corners
                    .iter()
                    .enumerate()
                    .flat_map(|(c, &nd)| (0..3).map(move |q| (5 * c + 2 + q, 3 * nd + q)))
                    .map(|(local, phys)| (local, eq[phys]))
                    .collect();
                for &(la, ga) in &map {
                    let Some(ga) = ga else { continue };
                    f[ga] += fe[la];
                    for &(lb, gb) in &map {
                        if let Some(gb) = gb {
                            if ga >= gb {
                                k.add(ga, gb, ke[la][lb]);
                                m.add(ga, gb, me[la][lb]);
                            }
                        }
                    }
                }
            }
        }
        let centre = eq[3 * node(nx / 2, ny / 2)].expect("centre is free");
        (k, m, f, centre)
    }

    fn d_mn(sec: &PlateSection, a: f64, b: f64, m: f64, n: f64) -> f64 {
        let c = sec.bending_h.powi(3) / 12.0;
        let q = &sec.material;
        let (p, r) = (m / a, n / b);
        c * (q.xx * p.powi(4) + 2.0 * (q.xy + 2.0 * q.ss) * p * p * r * r + q.yy * r.powi(4))
    }

    fn deck_like() -> PlateSection {
        // The reference panel: E_1 = 20.5, E_2 = 8 GPa, strong across.
        PlateSection {
            material: PlaneStress::orthotropic(20.5e9, 8e9, 0.23, 3e9, true),
            membrane_t: 0.0095,
            bending_h: 0.031,
            areal_mass: 19.06,
        }
    }

    #[test]
    fn orthotropic_plate_matches_navier_for_uniform_load_and_frequencies() {
        let sec = deck_like();
        let (a, b, q) = (1.2, 0.75, 700.0);
        // Navier's double series for the centre deflection.
        let mut navier = 0.0;
        for m in (1..200).step_by(2) {
            for n in (1..200).step_by(2) {
                let sign = if ((m - 1) / 2 + (n - 1) / 2) % 2 == 0 {
                    1.0
                } else {
                    -1.0
                };
                let (mf, nf) = (m as f64, n as f64);
                navier += sign / (mf * nf * d_mn(&sec, a, b, mf, nf));
            }
        }
        navier *= 16.0 * q / std::f64::consts::PI.powi(6);
        // Frequencies: w_mn^2 = pi^4 D_mn / (rho h), lowest four.
        let mut exact: Vec<f64> = (1..8)
            .flat_map(|m| (1..8).map(move |n| (m as f64, n as f64)))
            .map(|(m, n)| {
                let w2 = std::f64::consts::PI.powi(4) * d_mn(&sec, a, b, m, n) / sec.areal_mass;
                w2.sqrt() / (2.0 * std::f64::consts::PI)
            })
            .collect();
        exact.sort_by(f64::total_cmp);
        let solve = |nx: usize, ny: usize| {
            let (k, m, f, c) = ss_plate(&sec, a, b, nx, ny);
            let fac = BandLdlt::new(&k).unwrap();
            let mut u: Vec<f64> = f.iter().map(|v| v * q).collect();
            fac.solve_in_place(&mut u);
            let cfg = EigenConfig {
                n_modes: 4,
                ..EigenConfig::default()
            };
            let r = lowest_modes(&fac, &m, &cfg).unwrap();
            let hz: Vec<f64> = r
                .lambda
                .iter()
                .map(|l| l.sqrt() / (2.0 * std::f64::consts::PI))
                .collect();
            (-u[c], hz)
        };
        let (w_fine, f_fine) = solve(16, 10);
        let (w_coarse, f_coarse) = solve(8, 6);
        let err = w_fine / navier - 1.0;
        let err_coarse = w_coarse / navier - 1.0;
        eprintln!(
            "centre {:.4} mm vs Navier {:.4} mm: {err:.2e} ({err_coarse:.2e} coarse)",
            w_fine * 1e3,
            navier * 1e3
        );
        assert!(err.abs() < 1e-2, "{w_fine} vs {navier}");
        assert!(err.abs() < err_coarse.abs(), "no convergence");
        for k in 0..4 {
            let e = f_fine[k] / exact[k] - 1.0;
            let ec = f_coarse[k] / exact[k] - 1.0;
            eprintln!(
                "mode {}: {:.3} vs {:.3} Hz: {e:.2e} ({ec:.2e} coarse)",
                k + 1,
                f_fine[k],
                exact[k]
            );
            assert!(
                e.abs() < 1e-2,
                "mode {}: {} vs {}",
                k + 1,
                f_fine[k],
                exact[k]
            );
            assert!(e.abs() < ec.abs(), "mode {}: no convergence", k + 1);
        }
        // The strong direction matters: the same plate with E_1 along the
        // span deflects differently (the test sees the orientation).
        let along = PlateSection {
            material: PlaneStress::orthotropic(20.5e9, 8e9, 0.23, 3e9, false),
            ..sec
        };
        let (k2, _, f2, c2) = ss_plate(&along, a, b, 16, 10);
        let mut u2: Vec<f64> = f2.iter().map(|v| v * q).collect();
        BandLdlt::new(&k2).unwrap().solve_in_place(&mut u2);
        assert!(
            (-u2[c2] / w_fine - 1.0).abs() > 0.2,
            "{} vs {w_fine}",
            -u2[c2]
        );
    }
}
