//! Consistency and accuracy metrics: NEES, NIS, OSPA, and χ² acceptance intervals.
#![allow(non_snake_case)]

use crate::slam::{wrap_angle, Innovation, StochasticMap, TargetId};
use crate::track::murty::{hungarian, CostMatrix};
use nalgebra::{DMatrix, DVector, Vector3};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// Normalised estimation error squared `eᵀ P⁻¹ e` (`None` if `P` is not PD).
pub fn nees(error: &DVector<f64>, P: &DMatrix<f64>) -> Option<f64> {
    let c = P.clone().cholesky()?;
    Some(error.dot(&c.solve(error)))
}

/// NEES of the vehicle pose `[x, y, ψ]` against the true pose (heading error wrapped).
pub fn pose_nees(map: &StochasticMap, truth: &Vector3<f64>) -> Option<f64> {
    let (x, P) = map.pose();
    let mut e = x - truth;
    e[2] = wrap_angle(e[2]);
    let e = DVector::from_column_slice(e.as_slice());
    let P = DMatrix::from_column_slice(3, 3, P.as_slice());
    nees(&e, &P)
}

/// Joint NEES of the vehicle position (x, y) and the positions of the given map targets,
/// `truth = [(target id, true world position)]` (targets not in the map are skipped).
/// Returns `(nees, degrees of freedom)`.
pub fn map_nees(
    map: &StochasticMap,
    truth_vehicle_xy: [f64; 2],
    truth: &[(TargetId, [f64; 2])],
) -> Option<(f64, usize)> {
    let mut idx = vec![0usize, 1];
    let mut tv = vec![truth_vehicle_xy[0], truth_vehicle_xy[1]];
    for (id, p) in truth {
        if let Some(k) = map.index_of(*id) {
            let c = 6 + 2 * k;
            idx.extend([c, c + 1]);
            tv.extend([p[0], p[1]]);
        }
    }
    let x = map.state();
    let Pf = map.covariance();
    let d = idx.len();
    let e = DVector::from_fn(d, |i, _| x[idx[i]] - tv[i]);
    let P = DMatrix::from_fn(d, d, |i, j| Pf[(idx[i], idx[j])]);
    nees(&e, &P).map(|v| (v, d))
}

/// Normalised innovation squared.
pub fn nis(inn: &Innovation) -> Option<f64> {
    inn.d2()
}

/// Two-sided `1 − alpha` acceptance interval of the **average** of `runs` independent
/// χ²(`dof`) statistics: `[χ²_{R·dof}(α/2), χ²_{R·dof}(1 − α/2)] / R`.
pub fn chi2_interval(dof: usize, runs: usize, alpha: f64) -> (f64, f64) {
    let k = (dof * runs) as f64;
    let c = ChiSquared::new(k).expect("dof·runs > 0");
    (
        c.inverse_cdf(alpha / 2.0) / runs as f64,
        c.inverse_cdf(1.0 - alpha / 2.0) / runs as f64,
    )
}

/// OSPA distance (Schuhmacher, Vo & Vo 2008) of order `p` with cut-off `c` between two
/// planar point sets. Components: `(ospa, localisation part, cardinality part)`, with
/// `ospa^p = loc^p + card^p`. Empty vs empty is 0; one empty set gives `c`.
pub fn ospa(estimate: &[[f64; 2]], truth: &[[f64; 2]], c: f64, p: f64) -> (f64, f64, f64) {
    let (m, n) = (estimate.len(), truth.len());
    if m == 0 && n == 0 {
        return (0.0, 0.0, 0.0);
    }
    if m == 0 || n == 0 {
        return (c, 0.0, c);
    }
    let (small, large) = if m <= n {
        (estimate, truth)
    } else {
        (truth, estimate)
    };
    let (ms, nl) = (small.len(), large.len());
    let mut C = CostMatrix::forbidden(ms, nl);
    for (i, a) in small.iter().enumerate() {
        for (j, b) in large.iter().enumerate() {
            let d = (a[0] - b[0]).hypot(a[1] - b[1]);
            C.set(i, j, d.min(c).powf(p));
        }
    }
    let (loc_sum, _) = hungarian(&C).expect("finite costs");
    let card_sum = c.powf(p) * (nl - ms) as f64;
    let nlf = nl as f64;
    let total = ((loc_sum + card_sum) / nlf).powf(1.0 / p);
    (
        total,
        (loc_sum / nlf).powf(1.0 / p),
        (card_sum / nlf).powf(1.0 / p),
    )
}

/// One-to-one matching of `estimate` to `truth` points minimising the summed distance
/// among pairs closer than `d_max`; per estimate, the truth index it matched (or `None`).
pub fn match_within(estimate: &[[f64; 2]], truth: &[[f64; 2]], d_max: f64) -> Vec<Option<usize>> {
    let (m, n) = (estimate.len(), truth.len());
    if m == 0 {
        return Vec::new();
    }
    // columns: the truths, then one "unmatched" column per estimate (cost d_max)
    let mut C = CostMatrix::forbidden(m, n + m);
    for (i, a) in estimate.iter().enumerate() {
        for (j, b) in truth.iter().enumerate() {
            let d = (a[0] - b[0]).hypot(a[1] - b[1]);
            if d < d_max {
                C.set(i, j, d);
            }
        }
        C.set(i, n + i, d_max);
    }
    match hungarian(&C) {
        Some((_, cols)) => cols
            .into_iter()
            .map(|j| if j < n { Some(j) } else { None })
            .collect(),
        None => vec![None; m],
    }
}

/// GOSPA (Rahmathullah, García-Fernández & Svensson 2017) with `α = 2`, cut-off `c` and
/// order `p`: `(min over assignments Σ d^p + c^p/2 · (#unassigned))^(1/p)`, not normalised
/// by the set sizes (so each missed or false target costs `c^p / 2`).
pub fn gospa(estimate: &[[f64; 2]], truth: &[[f64; 2]], c: f64, p: f64) -> f64 {
    let (m, n) = (estimate.len(), truth.len());
    if m == 0 || n == 0 {
        return (0.5 * c.powf(p) * (m + n) as f64).powf(1.0 / p);
    }
    let (small, large) = if m <= n {
        (estimate, truth)
    } else {
        (truth, estimate)
    };
    let mut C = CostMatrix::forbidden(small.len(), large.len());
    for (i, a) in small.iter().enumerate() {
        for (j, b) in large.iter().enumerate() {
            let d = (a[0] - b[0]).hypot(a[1] - b[1]);
            // a pair at ≥ c is worth as much as leaving both unassigned (2 · c^p / 2)
            C.set(i, j, d.min(c).powf(p));
        }
    }
    let (sum, _) = hungarian(&C).expect("finite costs");
    let extra = 0.5 * c.powf(p) * (large.len() - small.len()) as f64;
    (sum + extra).powf(1.0 / p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gospa_and_matching_known_values() {
        let t = [[0.0, 0.0], [5.0, 0.0]];
        // exact map: 0; one missing target: sqrt(c²/2)
        assert!(gospa(&t, &t, 1.0, 2.0).abs() < 1e-12);
        assert!((gospa(&t[..1], &t, 1.0, 2.0) - 0.5f64.sqrt()).abs() < 1e-12);
        // one estimate 0.3 m off and a far false one: sqrt(0.09 + 1/2 + 1/2·0)… with the
        // false one far from the second truth: both cut at c → 0.09 + 1
        let e = [[0.3, 0.0], [50.0, 0.0]];
        assert!((gospa(&e, &t, 1.0, 2.0) - 1.09f64.sqrt()).abs() < 1e-12);
        // matching within 0.5 m: a duplicate gets nothing
        let e = [[0.1, 0.0], [0.2, 0.0], [5.4, 0.0], [9.0, 9.0]];
        let m = match_within(&e, &t, 0.5);
        assert_eq!(m, vec![Some(0), None, Some(1), None]);
    }

    #[test]
    fn ospa_known_values() {
        // identical sets
        let a = [[0.0, 0.0], [1.0, 1.0]];
        assert!(ospa(&a, &a, 2.0, 1.0).0.abs() < 1e-12);
        // one point off by 0.5, order 1: (0.5 + 0) / 2
        let b = [[0.5, 0.0], [1.0, 1.0]];
        assert!((ospa(&a, &b, 2.0, 1.0).0 - 0.25).abs() < 1e-12);
        // order 2: sqrt(0.25 / 2)
        assert!((ospa(&a, &b, 2.0, 2.0).0 - (0.125f64).sqrt()).abs() < 1e-12);
        // a missing point costs c: sets {a0} vs {a0, a1}, c = 3, p = 1 → 3/2
        let (d, loc, card) = ospa(&a[..1], &a, 3.0, 1.0);
        assert!((d - 1.5).abs() < 1e-12 && loc.abs() < 1e-12 && (card - 1.5).abs() < 1e-12);
        // far point is cut off at c: {(10,0)} vs {(0,0)}, c = 1 → 1
        assert!((ospa(&[[10.0, 0.0]], &[[0.0, 0.0]], 1.0, 2.0).0 - 1.0).abs() < 1e-12);
        // symmetric, and optimal matching (swapped order does not matter)
        let s = [[1.0, 1.0], [0.0, 0.1]];
        assert!((ospa(&a, &s, 2.0, 1.0).0 - 0.05).abs() < 1e-12);
        assert_eq!(ospa(&a, &s, 2.0, 1.0).0, ospa(&s, &a, 2.0, 1.0).0);
        assert_eq!(ospa(&[], &a, 2.0, 1.0).0, 2.0);
        assert_eq!(ospa(&[], &[], 2.0, 1.0).0, 0.0);
    }

    #[test]
    fn chi2_interval_values() {
        // single run, 2 dof, 95 %: [0.0506, 7.378]
        let (lo, hi) = chi2_interval(2, 1, 0.05);
        assert!((lo - 0.0506).abs() < 1e-3 && (hi - 7.378).abs() < 1e-3);
        // averaging narrows the interval around the dof
        let (lo, hi) = chi2_interval(3, 50, 0.05);
        assert!(lo > 2.3 && hi < 3.8 && lo < 3.0 && hi > 3.0);
    }

    #[test]
    fn nees_of_known_error() {
        let e = DVector::from_vec(vec![1.0, 2.0]);
        let P = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 4.0]));
        assert!((nees(&e, &P).unwrap() - 2.0).abs() < 1e-12);
        let bad = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, -4.0]));
        assert!(nees(&e, &bad).is_none());
    }
}
