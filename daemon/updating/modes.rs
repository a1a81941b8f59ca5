//! Measured modes at the sensors, MAC (eq. 4) and the matching of an FE
//! analysis's modes to the measured ones.
//!
//! Matching rule: a measured mode can take an FE mode whose MAC with it is
//! at least `min_mac`; among the one-to-one assignments (an FE mode serves
//! one measured mode at most; a measured mode may stay unmatched at the cost
//! [`UNMATCHED_COST`]) the one with the least total cost
//! sum (1 - MAC) + |ln(f_FE / f_measured)| wins. MAC decides first; the
//! frequency term decides where MAC cannot: the reference's vertical sensors
//! see modes 2 and 3 with the same antisymmetric pattern (sec. 3.2), so two
//! FE torsional-lateral modes match both equally and go in frequency order.
//! Modes that swap order as the parameters change are followed by shape.
//! A measured mode left unmatched (no FE mode within `min_mac`) has no
//! frequency or MAC in that analysis: the sensitivity leaves the sample out
//! of that response's correlations and counts it, the updating objective
//! charges it a residual of 100 % in frequency and the MAC of
//! [`UNMATCHED_MAC`].

use serde::{Deserialize, Serialize};

/// A measured mode: frequency and vertical shape at the sensor points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredMode {
    pub frequency_hz: f64,
    /// Shape components, one per sensor point (same order).
    pub shape: Vec<f64>,
}

/// Cost of leaving a measured mode unmatched.
pub const UNMATCHED_COST: f64 = 5.0;
/// The MAC charged for an unmatched mode in the objective.
pub const UNMATCHED_MAC: f64 = 0.01;
/// Default lowest MAC a match may have.
pub const DEFAULT_MIN_MAC: f64 = 0.5;

/// Eq. 4. Zero when either shape is zero.
pub fn mac(a: &[f64], b: &[f64]) -> f64 {
    let ab: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let aa: f64 = a.iter().map(|x| x * x).sum();
    let bb: f64 = b.iter().map(|x| x * x).sum();
    if aa == 0.0 || bb == 0.0 {
        0.0
    } else {
        ab * ab / (aa * bb)
    }
}

/// For each measured mode the index of its FE mode (see the module docs).
pub fn match_modes(
    fe_freq: &[f64],
    fe_shapes: &[Vec<f64>],
    measured: &[MeasuredMode],
    min_mac: f64,
) -> Vec<Option<usize>> {
    let macs: Vec<Vec<f64>> = measured
        .iter()
        .map(|m| fe_shapes.iter().map(|s| mac(&m.shape, s)).collect())
        .collect();
    let mut best = (f64::INFINITY, vec![None; measured.len()]);
    let mut cur = vec![None; measured.len()];
    let mut used = vec![false; fe_freq.len()];
    #[allow(clippy::too_many_arguments)]
    fn go(
        i: usize,
        cost: f64,
        fe_freq: &[f64],
        measured: &[MeasuredMode],
        macs: &[Vec<f64>],
        min_mac: f64,
        cur: &mut Vec<Option<usize>>,
        used: &mut Vec<bool>,
        best: &mut (f64, Vec<Option<usize>>),
    ) {
        if cost >= best.0 {
            return;
        }
        if i == measured.len() {
            *best = (cost, cur.clone());
            return;
        }
        for j in 0..fe_freq.len() {
            let m = macs[i][j];
            if used[j] || m < min_mac || fe_freq[j].is_nan() || fe_freq[j] <= 0.0 {
                continue;
            }
            let c = (1.0 - m) + (fe_freq[j] / measured[i].frequency_hz).ln().abs();
            used[j] = true;
            cur[i] = Some(j);
            go(
                i + 1,
                cost + c,
                fe_freq,
                measured,
                macs,
                min_mac,
                cur,
                used,
                best,
            );
            used[j] = false;
        }
        cur[i] = None;
        go(
            i + 1,
            cost + UNMATCHED_COST,
            fe_freq,
            measured,
            macs,
            min_mac,
            cur,
            used,
            best,
        );
    }
    go(
        0, 0.0, fe_freq, measured, &macs, min_mac, &mut cur, &mut used, &mut best,
    );
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mac_is_scale_free_and_zero_for_orthogonal_shapes() {
        let a = [1.0, 2.0, 3.0];
        assert!((mac(&a, &[-2.0, -4.0, -6.0]) - 1.0).abs() < 1e-12);
        assert_eq!(mac(&[1.0, 0.0], &[0.0, 1.0]), 0.0);
        assert_eq!(mac(&a, &[0.0; 3]), 0.0);
        // (1*1 + 2*0 + 3*1)^2 / (14 * 2) = 16 / 28.
        assert!((mac(&a, &[1.0, 0.0, 1.0]) - 16.0 / 28.0).abs() < 1e-12);
    }

    #[test]
    fn matching_follows_shapes_not_order_and_says_when_nothing_matches() {
        let bend = vec![1.0, 1.0, 1.0, 1.0];
        let twist = vec![1.0, -1.0, 1.0, -1.0];
        let other = vec![1.0, 1.0, -1.0, -1.0];
        let measured = vec![
            MeasuredMode {
                frequency_hz: 7.7,
                shape: bend.clone(),
            },
            MeasuredMode {
                frequency_hz: 11.0,
                shape: twist.clone(),
            },
            MeasuredMode {
                frequency_hz: 15.0,
                shape: twist.clone(),
            },
        ];
        // FE order: twist, an unrelated mode, bending, twist: bending is
        // found by shape at index 2, the twists go in frequency order.
        let f = [10.5, 12.0, 7.5, 16.0];
        let s = vec![twist.clone(), other.clone(), bend.clone(), twist.clone()];
        assert_eq!(
            match_modes(&f, &s, &measured, 0.5),
            vec![Some(2), Some(0), Some(3)]
        );
        // Without a second twist mode the third measured mode is unmatched,
        // not given the unrelated shape.
        let f = [10.5, 12.0, 7.5];
        let s = vec![twist, other, bend];
        assert_eq!(
            match_modes(&f, &s, &measured, 0.5),
            vec![Some(2), Some(0), None]
        );
    }
}
