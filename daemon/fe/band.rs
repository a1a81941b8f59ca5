//! Symmetric banded matrices and their LDL^T factorisation.
//!
//! The deck model numbers its equations station by station along the span,
//! so every element couples equations at most two stations apart and the
//! stiffness and mass matrices are banded with a half-bandwidth of about
//! two stations' worth of degrees of freedom. A banded LDL^T costs
//! n b^2 / 2 multiply-adds (n equations, half-bandwidth b) against n^3 / 3
//! for a dense one, which is what makes a modal solve cheap enough for
//! thousands of updating evaluations. No pivoting: the matrices factorised
//! are K - sigma M with sigma below the first eigenvalue (positive
//! definite) or, for Sturm counts, near an eigenvalue, where the count of
//! negative pivots is what matters.

use super::FeError;

/// Lower band of a symmetric n x n matrix, row-major: row i holds columns
/// i - bw ..= i (entries left of column 0 are zero padding).
#[derive(Debug, Clone, PartialEq)]
pub struct BandMatrix {
    n: usize,
    bw: usize,
    data: Vec<f64>,
}

impl BandMatrix {
    pub fn zeros(n: usize, bw: usize) -> BandMatrix {
        BandMatrix {
            n,
            bw,
            data: vec![0.0; n * (bw + 1)],
        }
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn bandwidth(&self) -> usize {
        self.bw
    }

    pub fn clear(&mut self) {
        self.data.iter_mut().for_each(|v| *v = 0.0);
    }

    #[inline]
    fn idx(&self, i: usize, j: usize) -> usize {
        debug_assert!(j <= i && i - j <= self.bw);
        i * (self.bw + 1) + (j + self.bw - i)
    }

    /// A(i, j) (either triangle); zero outside the band.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i - j > self.bw {
            0.0
        } else {
            self.data[self.idx(i, j)]
        }
    }

    /// A(i, j) += v (and so A(j, i)); i and j within the band.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let k = self.idx(i, j);
        self.data[k] += v;
    }

    /// y = A x.
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        let (n, bw) = (self.n, self.bw);
        y[..n].iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let lo = i.saturating_sub(bw);
            let row = &self.data[i * (bw + 1) + (lo + bw - i)..(i + 1) * (bw + 1)];
            // Diagonal last in the row slice.
            let (off, diag) = row.split_at(row.len() - 1);
            let mut s = diag[0] * x[i];
            for (k, &a) in off.iter().enumerate() {
                let j = lo + k;
                s += a * x[j];
                y[j] += a * x[i];
            }
            y[i] += s;
        }
    }

    /// A - sigma B for two matrices of the same shape.
    pub fn shifted(&self, sigma: f64, b: &BandMatrix) -> BandMatrix {
        let mut out = self.clone();
        if sigma != 0.0 {
            for (o, v) in out.data.iter_mut().zip(&b.data) {
                *o -= sigma * v;
            }
        }
        out
    }

    /// Dense copy (tests and the dense oracle).
    pub fn to_dense(&self) -> Vec<Vec<f64>> {
        (0..self.n)
            .map(|i| (0..self.n).map(|j| self.get(i, j)).collect())
            .collect()
    }
}

/// A = L D L^T of a banded matrix: unit lower L in the band, D diagonal.
#[derive(Debug, Clone)]
pub struct BandLdlt {
    n: usize,
    bw: usize,
    /// L's strictly lower band in the same layout as [`BandMatrix`], D on
    /// the diagonal slots.
    data: Vec<f64>,
}

impl BandLdlt {
    /// Factorises `a`. A zero or non-finite pivot is an error; negative
    /// pivots are allowed (see [`BandLdlt::negative_pivots`]).
    pub fn new(a: &BandMatrix) -> Result<BandLdlt, FeError> {
        let (n, bw) = (a.n, a.bw);
        let w1 = bw + 1;
        let mut d = a.data.clone();
        let mut tmp = vec![0.0; w1];
        let scale = (0..n)
            .map(|i| d[i * w1 + bw].abs())
            .fold(0.0f64, f64::max)
            .max(f64::MIN_POSITIVE);
        for i in 0..n {
            let lo = i.saturating_sub(bw);
            // tmp[k] = L(i, lo + k) D(lo + k) as L(i, .) is finished.
            for j in lo..i {
                let jlo = j.saturating_sub(bw).max(lo);
                let mut s = d[i * w1 + (j + bw - i)];
                let ri = i * w1 + bw - i;
                let rj = j * w1 + bw - j;
                for k in jlo..j {
                    s -= tmp[k - lo] * d[rj + k];
                }
                let djj = d[j * w1 + bw];
                tmp[j - lo] = s;
                d[ri + j] = s / djj;
            }
            let ri = i * w1 + bw - i;
            let mut diag = d[i * w1 + bw];
            for j in lo..i {
                diag -= tmp[j - lo] * d[ri + j];
            }
            if !diag.is_finite() || diag.abs() <= 1e-14 * scale {
                return Err(FeError::Singular {
                    equation: i,
                    pivot: diag,
                });
            }
            d[i * w1 + bw] = diag;
        }
        Ok(BandLdlt { n, bw, data: d })
    }

    /// Number of negative pivots: by Sylvester's law of inertia, the number
    /// of eigenvalues of (K, M) below sigma when this factorises K - sigma M
    /// (the Sturm sequence check).
    pub fn negative_pivots(&self) -> usize {
        let w1 = self.bw + 1;
        (0..self.n)
            .filter(|&i| self.data[i * w1 + self.bw] < 0.0)
            .count()
    }

    /// Solves A x = b in place.
    pub fn solve_in_place(&self, x: &mut [f64]) {
        let (n, bw) = (self.n, self.bw);
        let w1 = bw + 1;
        // Row i of L: columns lo..i at data[i w1 + bw - i + lo ..].
        let row = |i: usize| {
            let lo = i.saturating_sub(bw);
            (lo, &self.data[i * w1 + bw - i + lo..i * w1 + bw])
        };
        for i in 0..n {
            let (lo, l) = row(i);
            let s: f64 = l.iter().zip(&x[lo..i]).map(|(a, b)| a * b).sum();
            x[i] -= s;
        }
        for (i, xi) in x.iter_mut().enumerate().take(n) {
            *xi /= self.data[i * w1 + bw];
        }
        for i in (0..n).rev() {
            let (lo, l) = row(i);
            let xi = x[i];
            for (xj, a) in x[lo..i].iter_mut().zip(l) {
                *xj -= a * xi;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_band(n: usize, bw: usize, shift: f64, seed: u64) -> BandMatrix {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut a = BandMatrix::zeros(n, bw);
        for i in 0..n {
            for j in i.saturating_sub(bw)..i {
                a.add(i, j, rng.random::<f64>() - 0.5);
            }
            a.add(i, i, shift + rng.random::<f64>());
        }
        a
    }

    #[test]
    fn solve_matches_the_matrix_product_and_inertia_counts_negative_eigenvalues() {
        // Diagonally dominant: positive definite, no negative pivot.
        let a = random_band(40, 5, 6.0, 1);
        let f = BandLdlt::new(&a).unwrap();
        assert_eq!(f.negative_pivots(), 0);
        let x: Vec<f64> = (0..40).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut b = vec![0.0; 40];
        a.mul_vec(&x, &mut b);
        f.solve_in_place(&mut b);
        let err = x
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "{err}");
        // Dense symmetric product agrees with the band product.
        let d = a.to_dense();
        let mut y = vec![0.0; 40];
        a.mul_vec(&x, &mut y);
        for i in 0..40 {
            let s: f64 = (0..40).map(|j| d[i][j] * x[j]).sum();
            assert!((s - y[i]).abs() < 1e-12);
        }
        // A diagonal matrix with 3 negative entries has 3 negative pivots.
        let mut g = BandMatrix::zeros(6, 2);
        for (i, v) in [1.0, -2.0, 3.0, -4.0, 5.0, -0.5].into_iter().enumerate() {
            g.add(i, i, v);
        }
        assert_eq!(BandLdlt::new(&g).unwrap().negative_pivots(), 3);
    }

    #[test]
    fn singular_matrix_is_an_error_naming_the_equation() {
        let mut a = BandMatrix::zeros(3, 1);
        a.add(0, 0, 1.0);
        a.add(1, 0, 1.0);
        a.add(1, 1, 1.0);
        a.add(2, 2, 1.0);
        assert!(matches!(
            BandLdlt::new(&a),
            Err(FeError::Singular { equation: 1, .. })
        ));
    }
}
