//! Joint compatibility branch and bound (Neira & Tardós 2001) for the stochastic map.
//!
//! Individual χ² gates test each observation–landmark pair on its own. After a long drift
//! the pose covariance is large, every gate is wide, and a set of individually compatible
//! pairs can be jointly impossible: the errors of all pairs share the same pose error, so
//! they must agree with one rigid correction. JCBB tests a whole hypothesis
//! `H = {(observation i, landmark q_i)}` with the joint innovation
//! `ν_H`, `S_H = H P Hᵀ + R` (cross terms through the shared pose and the correlated map
//! included) against `χ²(2|H|)`, and searches (depth first, observations in order,
//! landmark candidates before "unpaired") for the jointly compatible hypothesis with the
//! most pairs, ties broken by the smaller joint NIS. A node budget bounds the search; when
//! it runs out the best hypothesis found so far is returned and `exhausted` says so.
//!
//! [`Mht::with_jcbb`](super::Mht::with_jcbb) / [`Gnn::with_jcbb`](super::Gnn::with_jcbb)
//! hook it into the associators: each frame, the candidate pairs of observations with
//! confirmed landmarks are cut to the jointly compatible hypothesis before the
//! hypotheses are formed (tentative tracks, new targets and clutter are left to the MHT).
#![allow(non_snake_case)]

use super::gate::Gate;
use crate::slam::{Observation, StochasticMap, VEHICLE_DIM};
use nalgebra::{DMatrix, DVector, Matrix2, Matrix2x3, Vector2};

/// Result of [`jcbb`].
#[derive(Debug, Clone, PartialEq)]
pub struct JcbbResult {
    /// Per observation: the chosen landmark (state index), or `None`.
    pub pairs: Vec<Option<usize>>,
    /// Joint NIS of the chosen hypothesis (0 when it is empty).
    pub joint_nis: f64,
    /// Search nodes visited.
    pub nodes: usize,
    /// The node budget ran out (the result is the best found, not proven best).
    pub exhausted: bool,
}

struct PairModel {
    nu: Vector2<f64>,
    Hv: Matrix2x3<f64>,
    Ht: Matrix2<f64>,
    col: usize,
    R: Matrix2<f64>,
}

fn pair_model(map: &StochasticMap, q: usize, z: &Observation) -> PairModel {
    let x = map.state();
    let col = VEHICLE_DIM + 2 * q;
    let (s, c) = x[2].sin_cos();
    let dx = x[col] - x[0];
    let dy = x[col + 1] - x[1];
    let hx = c * dx + s * dy;
    let hy = -s * dx + c * dy;
    let (R, _) = map.obs_R(z);
    PairModel {
        nu: Vector2::new(z.x - hx, z.y - hy),
        Hv: Matrix2x3::new(-c, -s, hy, s, -c, -hx),
        Ht: Matrix2::new(c, s, -s, c),
        col,
        R,
    }
}

/// Joint NIS of a set of pair models (`None` if `S` is not PD).
fn joint_nis(P: &DMatrix<f64>, ms: &[&PairModel]) -> Option<f64> {
    let m = ms.len();
    if m == 0 {
        return Some(0.0);
    }
    let Pvv = P.fixed_view::<3, 3>(0, 0);
    let mut S = DMatrix::zeros(2 * m, 2 * m);
    let mut nu = DVector::zeros(2 * m);
    for (a, pa) in ms.iter().enumerate() {
        nu.fixed_rows_mut::<2>(2 * a).copy_from(&pa.nu);
        for (b, pb) in ms.iter().enumerate().skip(a) {
            let Pvb = P.fixed_view::<3, 2>(0, pb.col);
            let Pav = P.fixed_view::<2, 3>(pa.col, 0);
            let Pab = P.fixed_view::<2, 2>(pa.col, pb.col);
            let mut blk = pa.Hv * Pvv * pb.Hv.transpose()
                + pa.Hv * Pvb * pb.Ht.transpose()
                + pa.Ht * Pav * pb.Hv.transpose()
                + pa.Ht * Pab * pb.Ht.transpose();
            if a == b {
                blk += pa.R;
                blk = 0.5 * (blk + blk.transpose());
            }
            S.fixed_view_mut::<2, 2>(2 * a, 2 * b).copy_from(&blk);
            if a != b {
                S.fixed_view_mut::<2, 2>(2 * b, 2 * a)
                    .copy_from(&blk.transpose());
            }
        }
    }
    let c = S.cholesky()?;
    Some(nu.dot(&c.solve(&nu)))
}

/// JCBB over `obs` with individually compatible candidates `cands[i]` (landmark state
/// indices) — see the module docs. `max_nodes` bounds the search.
pub fn jcbb(
    map: &StochasticMap,
    obs: &[Observation],
    cands: &[Vec<usize>],
    gate: &Gate,
    max_nodes: usize,
) -> JcbbResult {
    let mut models: Vec<Vec<(usize, PairModel)>> = obs
        .iter()
        .zip(cands)
        .map(|(z, cs)| cs.iter().map(|&q| (q, pair_model(map, q, z))).collect())
        .collect();
    // the covariance over the pose and the candidate landmarks only (the models' `col`
    // re-indexed into it): O(c²) instead of the whole map's
    let mut idx: Vec<usize> = vec![0, 1, 2];
    let mut at: std::collections::HashMap<usize, usize> = Default::default();
    for m in models.iter_mut().flatten() {
        let c = m.1.col;
        m.1.col = *at.entry(c).or_insert_with(|| {
            idx.extend([c, c + 1]);
            idx.len() - 2
        });
    }
    let P = map.cov_sub(&idx);
    let mut s = Search {
        models: &models,
        P: &P,
        gate,
        best: (0, 0.0, vec![None; obs.len()]),
        nodes: 0,
        max_nodes,
    };
    let mut cur = vec![None; obs.len()];
    let mut chosen = Vec::new();
    s.rec(0, &mut cur, &mut chosen, 0.0);
    JcbbResult {
        exhausted: s.nodes >= max_nodes,
        pairs: s.best.2,
        joint_nis: s.best.1,
        nodes: s.nodes,
    }
}

type Models = [Vec<(usize, PairModel)>];

struct Search<'a> {
    models: &'a Models,
    P: &'a DMatrix<f64>,
    gate: &'a Gate,
    /// (pairs, joint NIS, assignment) of the best hypothesis so far
    best: (usize, f64, Vec<Option<usize>>),
    nodes: usize,
    max_nodes: usize,
}

impl Search<'_> {
    /// `chosen`: (observation, candidate slot, landmark) of the current hypothesis.
    fn rec(
        &mut self,
        i: usize,
        cur: &mut Vec<Option<usize>>,
        chosen: &mut Vec<(usize, usize, usize)>,
        nis: f64,
    ) {
        self.nodes += 1;
        let k = chosen.len();
        if i == self.models.len() {
            if k > self.best.0 || (k == self.best.0 && nis < self.best.1) {
                self.best = (k, nis, cur.clone());
            }
            return;
        }
        // bound: pairing every remaining observation cannot beat the best
        let remaining = self.models[i..].iter().filter(|m| !m.is_empty()).count();
        if k + remaining < self.best.0 || self.nodes >= self.max_nodes {
            return;
        }
        for ci in 0..self.models[i].len() {
            let q = self.models[i][ci].0;
            if chosen.iter().any(|c| c.2 == q) {
                continue;
            }
            chosen.push((i, ci, q));
            let ms: Vec<&PairModel> = chosen.iter().map(|c| &self.models[c.0][c.1].1).collect();
            let d2 = joint_nis(self.P, &ms).filter(|d2| self.gate.accepts(*d2, 2 * ms.len()));
            if let Some(d2) = d2 {
                cur[i] = Some(q);
                self.rec(i + 1, cur, chosen, d2);
                cur[i] = None;
            }
            chosen.pop();
        }
        // observation i unpaired (only if that can still tie the best)
        let rest = remaining - usize::from(!self.models[i].is_empty());
        if k + rest >= self.best.0 {
            self.rec(i + 1, cur, chosen, nis);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::{MapParams, Odometry};
    use nalgebra::{Matrix3, Matrix6, Vector6};

    /// Three landmarks 1 m apart, the pose uncertain by ~1 m after a drift: every
    /// observation is individually compatible with its neighbours too, but only one
    /// rigid correction explains them all.
    fn drifted_map() -> StochasticMap {
        let mut m = StochasticMap::new(
            MapParams::default(),
            Vector6::zeros(),
            Matrix6::identity() * 1e-6,
        )
        .unwrap();
        for y in [-1.0, 0.0, 1.0] {
            m.augment(&Observation::xy(5.0, y)).unwrap();
        }
        m.predict_odometry(&Odometry {
            dx: 0.0,
            dy: 0.0,
            dpsi: 0.0,
            Q: Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, 1e-6)),
        })
        .unwrap();
        m
    }

    #[test]
    fn picks_the_jointly_compatible_hypothesis() {
        let m = drifted_map();
        let gate = Gate::new(0.99);
        // the vehicle is 0.5 m to the left of its estimate: every landmark appears 0.5 m right
        let obs = [
            Observation::xy(5.0, -1.5),
            Observation::xy(5.0, -0.5),
            Observation::xy(5.0, 0.5),
        ];
        let all = vec![vec![0, 1, 2]; 3];
        let r = jcbb(&m, &obs, &all, &gate, 10_000);
        assert_eq!(r.pairs, vec![Some(0), Some(1), Some(2)], "{r:?}");
        assert!(!r.exhausted && r.joint_nis < gate.gamma(6));
        // a mixed hypothesis: individually compatible, jointly not (2 m relative error)
        let mixed = vec![vec![1], vec![0], vec![]];
        for (j, q) in [(0usize, 1usize), (1, 0)] {
            let d2 = m.innovation_at(q, &obs[j]).d2().unwrap();
            assert!(
                gate.accepts(d2, 2),
                "pair ({j}, {q}) individually gated: {d2}"
            );
        }
        let r = jcbb(&m, &obs, &mixed, &gate, 10_000);
        assert_eq!(r.pairs.iter().filter(|p| p.is_some()).count(), 1, "{r:?}");
        // the node budget is honoured
        let full = jcbb(&m, &obs, &all, &gate, 10_000).nodes;
        let r = jcbb(&m, &obs, &all, &gate, 2);
        assert!(r.exhausted && r.nodes < full, "{r:?} vs {full} nodes");
    }
}
