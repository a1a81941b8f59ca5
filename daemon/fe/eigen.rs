//! The lowest eigenpairs of K phi = lambda M phi (K, M symmetric, K
//! positive definite, M positive semi-definite) by shift-invert Lanczos.
//!
//! Lanczos on the operator K^{-1} M in the M inner product, with full
//! re-orthogonalisation (twice, classical Gram-Schmidt) against every
//! previous vector: for the few tens of steps needed this costs less than
//! the solves and keeps the basis M-orthonormal to rounding, so no spurious
//! copies of converged modes appear. Its eigenvalues theta of the
//! tridiagonal matrix are 1/lambda; the lowest lambda converge first. A
//! pair counts as converged when its residual bound beta_m |s_mk| is below
//! `tol` x theta_k; the shapes come back mass-normalised (phi^T M phi = 1).
//! The start vector is a fixed pseudo-random one, so symmetric structures
//! do not hide their antisymmetric modes and results are reproducible.

use super::band::{BandLdlt, BandMatrix};
use super::FeError;
use faer::{Mat, Side};

#[derive(Debug, Clone, PartialEq)]
pub struct EigenConfig {
    /// Eigenpairs wanted (lowest first).
    pub n_modes: usize,
    /// Relative residual bound on theta = 1 / lambda.
    pub tol: f64,
    pub max_steps: usize,
}

impl Default for EigenConfig {
    fn default() -> Self {
        EigenConfig {
            n_modes: 6,
            tol: 1e-10,
            max_steps: 120,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct EigenResult {
    /// Ascending.
    pub lambda: Vec<f64>,
    /// Mass-normalised, one per lambda.
    pub vectors: Vec<Vec<f64>>,
    /// Lanczos steps taken.
    pub steps: usize,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The fixed start vector: a SplitMix64 sequence in (-1, 1).
fn start_vector(n: usize) -> Vec<f64> {
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        })
        .collect()
}

/// Lowest `cfg.n_modes` eigenpairs of (K, M); `k_factor` is K's LDL^T.
pub fn lowest_modes(
    k_factor: &BandLdlt,
    m: &BandMatrix,
    cfg: &EigenConfig,
) -> Result<EigenResult, FeError> {
    let n = m.n();
    let want = cfg.n_modes.min(n);
    if want == 0 {
        return Ok(EigenResult {
            lambda: Vec::new(),
            vectors: Vec::new(),
            steps: 0,
        });
    }
    let max_steps = cfg.max_steps.min(n).max(want);
    let mut v: Vec<Vec<f64>> = Vec::with_capacity(max_steps + 1);
    let mut mv: Vec<Vec<f64>> = Vec::with_capacity(max_steps + 1);
    let mut alpha = Vec::with_capacity(max_steps);
    let mut beta: Vec<f64> = Vec::with_capacity(max_steps);
    // v1 = K^{-1} M r: in the range of the operator, free of M's null space.
    let mut w = vec![0.0; n];
    let r = start_vector(n);
    m.mul_vec(&r, &mut w);
    k_factor.solve_in_place(&mut w);
    let mut mw = vec![0.0; n];
    m.mul_vec(&w, &mut mw);
    let nrm = dot(&w, &mw).sqrt();
    if !(nrm.is_finite() && nrm > 0.0) {
        return Err(FeError::Eigen(
            "the mass matrix is zero on the start vector".into(),
        ));
    }
    v.push(w.iter().map(|x| x / nrm).collect());
    mv.push(mw.iter().map(|x| x / nrm).collect());
    let check_every = 4;
    for j in 0..max_steps {
        // w = K^{-1} M v_j
        w.copy_from_slice(&mv[j]);
        k_factor.solve_in_place(&mut w);
        let a = dot(&mv[j], &w);
        alpha.push(a);
        for _ in 0..2 {
            for i in 0..=j {
                let c = dot(&mv[i], &w);
                for (x, y) in w.iter_mut().zip(&v[i]) {
                    *x -= c * y;
                }
            }
        }
        m.mul_vec(&w, &mut mw);
        let b = dot(&w, &mw).max(0.0).sqrt();
        let steps = j + 1;
        let done = steps == max_steps || b <= 1e-14 * a.abs();
        if steps >= want && (steps % check_every == 0 || done) {
            let (theta, s) = tridiagonal_eigen(&alpha, &beta)?;
            // theta descending = lambda ascending.
            let converged = (0..want).all(|k| {
                let last = s[(steps - 1, k)].abs();
                b * last <= cfg.tol * theta[k].abs()
            });
            if converged || done {
                if !converged {
                    return Err(FeError::Eigen(format!(
                        "Lanczos did not converge in {steps} steps"
                    )));
                }
                let mut lambda = Vec::with_capacity(want);
                let mut vectors = Vec::with_capacity(want);
                for k in 0..want {
                    let mut x = vec![0.0; n];
                    for (i, vi) in v.iter().enumerate().take(steps) {
                        let c = s[(i, k)];
                        for (xa, vb) in x.iter_mut().zip(vi) {
                            *xa += c * vb;
                        }
                    }
                    let mut mx = vec![0.0; n];
                    m.mul_vec(&x, &mut mx);
                    let nx = dot(&x, &mx).sqrt();
                    x.iter_mut().for_each(|t| *t /= nx);
                    lambda.push(1.0 / theta[k]);
                    vectors.push(x);
                }
                return Ok(EigenResult {
                    lambda,
                    vectors,
                    steps,
                });
            }
        }
        if b <= 1e-14 * a.abs() {
            return Err(FeError::Eigen(
                "Lanczos broke down (invariant subspace)".into(),
            ));
        }
        beta.push(b);
        v.push(w.iter().map(|x| x / b).collect());
        mv.push(mw.iter().map(|x| x / b).collect());
    }
    Err(FeError::Eigen("Lanczos did not converge".into()))
}

/// Eigenvalues (descending) and eigenvectors of the symmetric tridiagonal
/// matrix with diagonal `alpha` and off-diagonal `beta`.
fn tridiagonal_eigen(alpha: &[f64], beta: &[f64]) -> Result<(Vec<f64>, Mat<f64>), FeError> {
    let m = alpha.len();
    let t = Mat::<f64>::from_fn(m, m, |i, j| {
        if i == j {
            alpha[i]
        } else if i == j + 1 {
            beta[j]
        } else if j == i + 1 {
            beta[i]
        } else {
            0.0
        }
    });
    let e = t
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| FeError::Eigen(format!("tridiagonal eigenproblem: {e:?}")))?;
    // Ascending from faer: reverse to descending theta.
    let theta: Vec<f64> = (0..m).rev().map(|k| e.S()[k]).collect();
    let u = e.U();
    let s = Mat::<f64>::from_fn(m, m, |i, k| u[(i, m - 1 - k)]);
    Ok((theta, s))
}

/// The slow dense oracle for the tests: every eigenpair of K x = lambda M x
/// by Cholesky M = L L^T, the standard problem C y = lambda y with
/// C = L^{-1} K L^{-T} (faer's dense self-adjoint solver), x = L^{-T} y.
/// Eigenvalues ascending; vectors (columns) mass-normalised.
#[cfg(test)]
pub(crate) fn dense_generalized(k: &Mat<f64>, m: &Mat<f64>) -> (Vec<f64>, Mat<f64>) {
    let l = m.llt(Side::Lower).expect("M positive definite");
    let mut c = k.clone();
    l.L().solve_lower_triangular_in_place(c.as_mut());
    let mut ct = c.transpose().to_owned();
    l.L().solve_lower_triangular_in_place(ct.as_mut());
    // Symmetrise away the rounding before the self-adjoint solver.
    let n = k.nrows();
    let sym = Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (ct[(i, j)] + ct[(j, i)]));
    let e = sym.self_adjoint_eigen(Side::Lower).expect("dense eigen");
    let vals: Vec<f64> = (0..n).map(|i| e.S()[i]).collect();
    let mut x = e.U().to_owned();
    l.L()
        .transpose()
        .solve_upper_triangular_in_place(x.as_mut());
    (vals, x)
}

/// Number of eigenvalues of (K, M) below `sigma` (Sturm sequence count).
pub fn count_below(k: &BandMatrix, m: &BandMatrix, sigma: f64) -> Result<usize, FeError> {
    Ok(BandLdlt::new(&k.shifted(sigma, m))?.negative_pivots())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn dense_oracle(k: &[Vec<f64>], m: &[Vec<f64>]) -> Vec<f64> {
        let n = k.len();
        let kb = Mat::<f64>::from_fn(n, n, |i, j| k[i][j]);
        let mb = Mat::<f64>::from_fn(n, n, |i, j| m[i][j]);
        dense_generalized(&kb, &mb).0
    }

    /// A random banded SPD pair (seeded): K = B B^T + n I style diagonal
    /// dominance, M = diag + small band.
    fn random_pair(n: usize, bw: usize, seed: u64) -> (BandMatrix, BandMatrix) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut k = BandMatrix::zeros(n, bw);
        let mut m = BandMatrix::zeros(n, bw);
        for i in 0..n {
            let mut rowsum = 0.0;
            for j in i.saturating_sub(bw)..i {
                let v = rng.random::<f64>() - 0.5;
                k.add(i, j, v);
                rowsum += v.abs();
                let w = 0.05 * (rng.random::<f64>() - 0.5);
                m.add(i, j, w);
            }
            k.add(i, i, 2.0 * bw as f64 + rowsum + rng.random::<f64>() * 10.0);
            m.add(i, i, 0.5 + rng.random::<f64>());
        }
        (k, m)
    }

    #[test]
    fn lanczos_matches_the_dense_oracle_on_a_random_spd_pair() {
        let (k, m) = random_pair(60, 4, 7);
        let oracle = dense_oracle(&k.to_dense(), &m.to_dense());
        // faer's QZ on the same pair, as a second opinion on the oracle.
        let n = 60;
        let kd = k.to_dense();
        let md = m.to_dense();
        let a = Mat::<f64>::from_fn(n, n, |i, j| kd[i][j]);
        let b = Mat::<f64>::from_fn(n, n, |i, j| md[i][j]);
        let ge = a.generalized_eigen(&b).unwrap();
        let mut qz: Vec<f64> = (0..n).map(|i| (ge.S_a()[i] / ge.S_b()[i]).re).collect();
        qz.sort_by(f64::total_cmp);
        for (x, y) in oracle.iter().zip(&qz) {
            assert!((x - y).abs() < 1e-8 * x.abs(), "{x} vs {y}");
        }
        let f = BandLdlt::new(&k).unwrap();
        let cfg = EigenConfig {
            n_modes: 8,
            ..EigenConfig::default()
        };
        let r = lowest_modes(&f, &m, &cfg).unwrap();
        for (kk, (&l, vec)) in r.lambda.iter().zip(&r.vectors).enumerate() {
            assert!(
                (l - oracle[kk]).abs() < 1e-9 * oracle[kk],
                "{kk}: {l} vs {}",
                oracle[kk]
            );
            // Mass-normalised and an eigenvector: |K x - lambda M x| small.
            let mut kx = vec![0.0; n];
            let mut mx = vec![0.0; n];
            k.mul_vec(vec, &mut kx);
            m.mul_vec(vec, &mut mx);
            assert!((dot(vec, &mx) - 1.0).abs() < 1e-10);
            let res = kx
                .iter()
                .zip(&mx)
                .map(|(a, b)| (a - l * b).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(res < 1e-7 * l, "{kk}: residual {res}");
        }
        // M-orthogonal to each other.
        let mut mx = vec![0.0; n];
        m.mul_vec(&r.vectors[0], &mut mx);
        assert!(dot(&r.vectors[3], &mx).abs() < 1e-10);
        // Sturm count between the 8th and 9th eigenvalues.
        let sigma = 0.5 * (oracle[7] + oracle[8]);
        assert_eq!(count_below(&k, &m, sigma).unwrap(), 8);
    }
}
