//! The prior distributions of table 3, truncated to its limits, and the
//! special functions they need (normal CDF and quantile, log-gamma).
//!
//! Two-parameter Weibull from the table's mean m and standard deviation s:
//! the coefficient of variation fixes the shape k alone,
//! (s / m)^2 = Gamma(1 + 2/k) / Gamma(1 + 1/k)^2 - 1 (solved by bisection:
//! the right side falls monotonically with k), then the scale is
//! lambda = m / Gamma(1 + 1/k). For the table's CV of 10 % that is k = 12.15;
//! for nu_12 (0.23 / 0.02, CV 8.7 %) k = 14.1. Log-normal from m and s:
//! sigma_ln^2 = ln(1 + (s/m)^2), mu_ln = ln m - sigma_ln^2 / 2 (the moments
//! of the untruncated law are the table's exactly).
//!
//! Truncation: a sample u in (0, 1) maps to
//! F^-1(F(lo) + u (F(hi) - F(lo))), so a Latin-hypercube stratum of u is a
//! stratum of the truncated law's probability.

use crate::fe::ParamId;
use serde::Serialize;

/// An untruncated law, in SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Law {
    Normal {
        mean: f64,
        std: f64,
    },
    Weibull {
        shape: f64,
        scale: f64,
    },
    LogNormal {
        mu: f64,
        sigma: f64,
    },
    /// ln x uniform on [ln lo, ln hi] (the deck connection's clamp slip,
    /// beyond table 3).
    LogUniform {
        lo: f64,
        hi: f64,
    },
}

/// A table 3 row: its law (from the table's mean/std) and its limits (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Prior {
    pub law: Law,
    pub mean: f64,
    pub std: f64,
    pub lo: f64,
    pub hi: f64,
}

impl Law {
    pub fn weibull_from_moments(mean: f64, std: f64) -> Law {
        let cv2 = (std / mean).powi(2);
        let g = |k: f64| (ln_gamma(1.0 + 2.0 / k) - 2.0 * ln_gamma(1.0 + 1.0 / k)).exp() - 1.0;
        let (mut a, mut b) = (0.2f64, 500.0f64);
        for _ in 0..200 {
            let mid = (a * b).sqrt();
            if g(mid) > cv2 {
                a = mid;
            } else {
                b = mid;
            }
        }
        let shape = (a * b).sqrt();
        Law::Weibull {
            shape,
            scale: mean / ln_gamma(1.0 + 1.0 / shape).exp(),
        }
    }

    pub fn lognormal_from_moments(mean: f64, std: f64) -> Law {
        let s2 = (1.0 + (std / mean).powi(2)).ln();
        Law::LogNormal {
            mu: mean.ln() - 0.5 * s2,
            sigma: s2.sqrt(),
        }
    }

    pub fn cdf(&self, x: f64) -> f64 {
        match *self {
            Law::Normal { mean, std } => normal_cdf((x - mean) / std),
            Law::Weibull { shape, scale } => {
                if x <= 0.0 {
                    0.0
                } else {
                    1.0 - (-(x / scale).powf(shape)).exp()
                }
            }
            Law::LogNormal { mu, sigma } => {
                if x <= 0.0 {
                    0.0
                } else {
                    normal_cdf((x.ln() - mu) / sigma)
                }
            }
            Law::LogUniform { lo, hi } => {
                if x <= lo {
                    0.0
                } else {
                    ((x / lo).ln() / (hi / lo).ln()).min(1.0)
                }
            }
        }
    }

    pub fn quantile(&self, p: f64) -> f64 {
        let p = p.clamp(1e-300, 1.0 - 1e-16);
        match *self {
            Law::Normal { mean, std } => mean + std * normal_quantile(p),
            Law::Weibull { shape, scale } => scale * (-(-p).ln_1p()).powf(1.0 / shape),
            Law::LogNormal { mu, sigma } => (mu + sigma * normal_quantile(p)).exp(),
            Law::LogUniform { lo, hi } => lo * (hi / lo).powf(p),
        }
    }

    /// Mean and standard deviation of the untruncated law.
    pub fn moments(&self) -> (f64, f64) {
        match *self {
            Law::Normal { mean, std } => (mean, std),
            Law::Weibull { shape, scale } => {
                let g1 = ln_gamma(1.0 + 1.0 / shape).exp();
                let g2 = ln_gamma(1.0 + 2.0 / shape).exp();
                (scale * g1, scale * (g2 - g1 * g1).sqrt())
            }
            Law::LogNormal { mu, sigma } => {
                let m = (mu + 0.5 * sigma * sigma).exp();
                (m, m * ((sigma * sigma).exp() - 1.0).sqrt())
            }
            Law::LogUniform { lo, hi } => {
                let l = (hi / lo).ln();
                let m = (hi - lo) / l;
                let m2 = (hi * hi - lo * lo) / (2.0 * l);
                (m, (m2 - m * m).max(0.0).sqrt())
            }
        }
    }
}

/// The deck connection's clamp slip factor (`UParam::ClampSlip`, beyond
/// table 3) as `sensitivity` samples it: log-uniform over the box `update`
/// searches, x0.01..x1 of the nominal dowel stiffness (the drawings give no
/// value to centre a law on; uniform in ln, as `update`'s prior).
pub fn clamp_slip_prior() -> Prior {
    let (lo, hi) = (
        10f64.powf(super::update::CLAMP_SLIP_LOG10.0),
        10f64.powf(super::update::CLAMP_SLIP_LOG10.1),
    );
    let law = Law::LogUniform { lo, hi };
    let (mean, std) = law.moments();
    Prior {
        law,
        mean,
        std,
        lo,
        hi,
    }
}

impl Prior {
    /// The value of probability `u` in (0, 1) of the law truncated to [lo, hi].
    pub fn sample(&self, u: f64) -> f64 {
        let (a, b) = (self.law.cdf(self.lo), self.law.cdf(self.hi));
        self.law.quantile(a + u * (b - a)).clamp(self.lo, self.hi)
    }
}

/// Table 3: distribution, mean / std and limits of every parameter (the
/// stringer and crossbeam profiles share the table's "P" rows).
pub fn table3(p: ParamId) -> Prior {
    use ParamId::*;
    #[derive(Clone, Copy)]
    enum K {
        N,
        W,
        L,
    }
    let (k, mean, std, lo, hi) = match p {
        RhoGfrp => (K::N, 1800.0, 90.0, 1710.0, 1890.0),
        E1St | E1Cr => (K::W, 24.0, 2.4, 20.4, 27.6),
        E2St | E2Cr => (K::W, 7.0, 0.7, 5.95, 8.05),
        Nu12St | Nu12Cr | Nu12D => (K::W, 0.23, 0.02, 0.20, 0.26),
        G12St | G12Cr | G12D => (K::W, 3.0, 0.3, 2.55, 3.45),
        E1D => (K::W, 20.5, 2.05, 17.43, 23.58),
        E2D => (K::W, 8.0, 0.8, 6.8, 9.2),
        RhoCfrp => (K::N, 1550.0, 77.5, 1473.0, 1628.0),
        E1C => (K::W, 139.0, 13.9, 118.2, 159.9),
        RhoC => (K::N, 2400.0, 120.0, 2280.0, 2520.0),
        EC => (K::L, 34.5, 5.2, 27.6, 41.4),
        ES => (K::L, 200.0, 20.0, 160.0, 240.0),
        MAdd => (K::N, 2.0, 0.1, 1.8, 2.2),
    };
    let s = p.unit_scale().1;
    let (mean, std, lo, hi) = (mean * s, std * s, lo * s, hi * s);
    let law = match k {
        K::N => Law::Normal { mean, std },
        K::W => Law::weibull_from_moments(mean, std),
        K::L => Law::lognormal_from_moments(mean, std),
    };
    Prior {
        law,
        mean,
        std,
        lo,
        hi,
    }
}

/// ln Gamma(x), x > 0 (Lanczos, g = 7, 9 terms; relative error ~1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// erfc(x) (Numerical Recipes' Chebyshev fit, relative error < 1.2e-7),
/// refined where the quantile needs it by Newton steps on the exact
/// derivative.
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87
                                        + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

pub fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

/// The standard normal quantile (Acklam's rational approximation, one
/// Newton step against [`normal_cdf`]).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let pl = 0.02425;
    let x = if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let pdf = (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
    if pdf > 1e-300 {
        x - (normal_cdf(x) - p) / pdf
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_at_known_points() {
        assert!(ln_gamma(1.0).abs() < 1e-13);
        assert!(ln_gamma(2.0).abs() < 1e-13);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
        // Gamma(1/2) = sqrt(pi).
        assert!((ln_gamma(0.5) - 0.5 * std::f64::consts::PI.ln()).abs() < 1e-12);
        assert!((ln_gamma(1.5) - (0.5 * std::f64::consts::PI.sqrt()).ln()).abs() < 1e-12);
    }

    #[test]
    fn normal_quantile_inverts_the_cdf() {
        assert!(normal_quantile(0.5).abs() < 1e-7);
        assert!((normal_quantile(0.975) - 1.959_964).abs() < 1e-5);
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 2e-7);
        for p in [1e-6, 0.01, 0.2, 0.7, 0.99, 1.0 - 1e-6] {
            assert!(
                (normal_cdf(normal_quantile(p)) / p - 1.0).abs() < 1e-6,
                "{p}"
            );
        }
    }

    #[test]
    fn weibull_and_lognormal_moments_are_the_tables_mean_and_std() {
        for p in ParamId::ALL {
            let pr = table3(p);
            let (m, s) = pr.law.moments();
            assert!(
                (m / pr.mean - 1.0).abs() < 1e-9,
                "{p:?} mean {m} vs {}",
                pr.mean
            );
            assert!(
                (s / pr.std - 1.0).abs() < 1e-7,
                "{p:?} std {s} vs {}",
                pr.std
            );
            assert!(pr.lo < pr.mean && pr.mean < pr.hi, "{p:?}");
        }
        // The CV of 10 % gives the Weibull shape 12.15 (hand: Gamma ratio).
        match table3(ParamId::E1St).law {
            Law::Weibull { shape, .. } => assert!((shape - 12.15).abs() < 0.01, "{shape}"),
            l => panic!("{l:?}"),
        }
        assert!(matches!(table3(ParamId::EC).law, Law::LogNormal { .. }));
        assert!(matches!(table3(ParamId::RhoC).law, Law::Normal { .. }));
    }

    #[test]
    fn truncated_samples_stay_in_the_limits_and_follow_the_law() {
        for p in ParamId::ALL {
            let pr = table3(p);
            assert!((pr.sample(0.0) - pr.lo).abs() < 1e-9 * pr.hi, "{p:?}");
            assert!((pr.sample(1.0) - pr.hi).abs() < 1e-9 * pr.hi, "{p:?}");
            let mut last = pr.lo;
            for i in 1..100 {
                let x = pr.sample(i as f64 / 100.0);
                assert!(x > last, "monotone");
                last = x;
                // Same probability inside the truncation as the formula says.
                let (a, b) = (pr.law.cdf(pr.lo), pr.law.cdf(pr.hi));
                let u = (pr.law.cdf(x) - a) / (b - a);
                assert!((u - i as f64 / 100.0).abs() < 1e-6, "{p:?} {u}");
            }
        }
    }
}
