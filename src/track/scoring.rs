//! Scoring a CML run against its ground truth: association accuracy from the committed
//! labels ([`AssocScore`]), the map-level figures (true targets mapped within 0.5 m,
//! spurious targets, GOSPA, OSPA; [`MapScore`]), the final map NEES, and the NEES of a
//! committed pose. The CML pipeline ([`crate::pipeline::cml`]) only orders its stages and
//! calls [`score_run`] once the associator is flushed.
#![allow(non_snake_case)]

use crate::geometry::wrap_angle as wrap_pi;
use crate::slam::{StochasticMap, TargetId};
use crate::sonar::frame::SonarTruth;
use crate::track::{metrics, Association, CommittedFrame, TrackKey};
use nalgebra::Matrix6;
use serde::Serialize;
use std::collections::HashMap;

/// Map-level scores against the true targets.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MapScore {
    /// True targets with at least 5 true returns, and how many of them have their own map
    /// target within 0.5 m (one-to-one matching).
    pub targets_seen5: usize,
    /// Of those, true targets with their own map target within 0.5 m.
    pub mapped_within_0_5m: usize,
    /// Map targets matched to no true target within 0.5 m.
    pub spurious: usize,
    /// GOSPA (c = 1 m, p = 2, α = 2) of the final map against the true targets with ≥ 2
    /// true returns.
    pub gospa: f64,
}

/// Association accuracy against ground truth (final, committed labels), strict: each true
/// target is stood for by at most one map target (the one-to-one matching of map targets
/// to true targets that maximises the returns they share); a return of a true target is
/// correct iff it went to that map target. Returns that went to a duplicate, to another
/// target, to clutter or to a track that was never confirmed are wrong.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AssocScore {
    /// Returns of true targets, and how many got the map target of that true target.
    pub true_returns: usize,
    /// Of those, returns that went to that true target's map target.
    pub correct: usize,
    /// `correct / true_returns` (0 without true returns).
    pub accuracy: f64,
    /// Clutter returns, and how many were not put on a confirmed target.
    pub clutter_returns: usize,
    /// Of those, clutter returns not put on a confirmed target.
    pub clutter_rejected: usize,
    /// Map target id → the true target it stands for (one-to-one).
    pub id_to_truth: Vec<(TargetId, usize)>,
    /// Returns of true targets that went to a map target standing for another true target
    /// or for none (duplicates).
    pub to_wrong_target: usize,
}

/// What scoring sees of one frame of a run.
#[derive(Clone, Copy, Debug)]
pub struct ScoredFrame<'a> {
    /// Position of the frame in the run (the `frame` of its [`CommittedFrame`]).
    pub index: usize,
    /// Provisional labels (used where no committed labels exist).
    pub labels: &'a [Association],
    /// Ground-truth origin of each observation (true target index), when known.
    pub truth_labels: &'a [Option<usize>],
    /// True pose (x, y, ψ) at the frame time.
    pub truth_pose: Option<[f64; 3]>,
}

/// Every truth-based score of a run ([`score_run`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunScores {
    /// Association accuracy (with per-observation truth labels).
    pub score: Option<AssocScore>,
    /// Map-level scores (with ground truth).
    pub map_score: Option<MapScore>,
    /// Final vehicle-position + mapped-target NEES and its degrees of freedom.
    pub map_nees: Option<(f64, usize)>,
    /// OSPA (c = 1 m, p = 2) of the final map against the true targets with ≥ 2 returns.
    pub ospa: Option<f64>,
}

/// Scores a finished run: the association accuracy from the committed labels (confirmed
/// tracks resolved through `confirmed`) and, with `truth`, the map-level scores of `map`.
pub fn score_run(
    frames: &[ScoredFrame<'_>],
    committed: &[CommittedFrame],
    confirmed: &HashMap<TrackKey, TargetId>,
    map: &StochasticMap,
    truth: Option<&SonarTruth>,
) -> RunScores {
    let score = association_score(frames, committed, confirmed);
    let (map_nees, ospa, map_score) = match (truth, &score) {
        (Some(t), Some(s)) => map_scores(frames, map, t, s),
        _ => (None, None, None),
    };
    RunScores {
        score,
        map_score,
        map_nees,
        ospa,
    }
}

/// NEES (3 dof) of a committed vehicle estimate (x, y, ψ of `vehicle`, covariance from
/// `P_vv`) against the true pose, heading error wrapped; `None` if the pose covariance is
/// not positive definite.
pub fn committed_pose_nees(vehicle: &[f64; 6], P_vv: &Matrix6<f64>, tp: [f64; 3]) -> Option<f64> {
    let e = nalgebra::Vector3::new(
        vehicle[0] - tp[0],
        vehicle[1] - tp[1],
        wrap_pi(vehicle[2] - tp[2]),
    );
    let P = P_vv.fixed_view::<3, 3>(0, 0).into_owned();
    P.cholesky().map(|ch| e.dot(&ch.solve(&e)))
}

/// Map-level scores against the truth: final map NEES, OSPA and [`MapScore`].
#[allow(clippy::type_complexity)]
fn map_scores(
    frames: &[ScoredFrame<'_>],
    map: &StochasticMap,
    t: &SonarTruth,
    s: &AssocScore,
) -> (Option<(f64, usize)>, Option<f64>, Option<MapScore>) {
    let last = frames.last();
    let nees = last.and_then(|f| f.truth_pose).and_then(|tp| {
        let pairs: Vec<(TargetId, [f64; 2])> = s
            .id_to_truth
            .iter()
            .filter_map(|&(id, ti)| t.targets.get(ti).map(|tt| (id, [tt.x, tt.y])))
            .collect();
        metrics::map_nees(map, [tp[0], tp[1]], &pairs)
    });
    let est: Vec<[f64; 2]> = map.targets().map(|e| [e.x[0], e.x[1]]).collect();
    let mut seen = vec![0usize; t.targets.len()];
    for f in frames {
        for ti in f.truth_labels.iter().flatten() {
            if let Some(c) = seen.get_mut(*ti) {
                *c += 1;
            }
        }
    }
    // Truth = targets with at least 2 true returns (the others were never seen).
    let tru: Vec<[f64; 2]> = t
        .targets
        .iter()
        .zip(&seen)
        .filter(|(_, &n)| n >= 2)
        .map(|(tt, _)| [tt.x, tt.y])
        .collect();
    let all: Vec<[f64; 2]> = t.targets.iter().map(|tt| [tt.x, tt.y]).collect();
    let matched = metrics::match_within(&est, &all, 0.5);
    let mut ms = MapScore {
        gospa: metrics::gospa(&est, &tru, 1.0, 2.0),
        spurious: est.len() - matched.iter().filter(|m| m.is_some()).count(),
        ..Default::default()
    };
    for (ti, &k) in seen.iter().enumerate() {
        if k >= 5 {
            ms.targets_seen5 += 1;
            if matched.contains(&Some(ti)) {
                ms.mapped_within_0_5m += 1;
            }
        }
    }
    (nees, Some(metrics::ospa(&est, &tru, 1.0, 2.0).0), Some(ms))
}

/// Committed labels of every frame, with confirmed tracks resolved to their map target.
fn final_labels(
    frames: &[ScoredFrame<'_>],
    committed: &[CommittedFrame],
    confirmed: &HashMap<TrackKey, TargetId>,
) -> Vec<Vec<Association>> {
    let by_frame: HashMap<u64, &CommittedFrame> = committed.iter().map(|c| (c.frame, c)).collect();
    frames
        .iter()
        .map(|f| {
            by_frame
                .get(&(f.index as u64))
                .map(|c| c.labels.clone())
                .unwrap_or_else(|| f.labels.to_vec())
                .into_iter()
                .map(|l| match l {
                    Association::NewTarget(k) | Association::Tentative(k) => confirmed
                        .get(&k)
                        .map(|&id| Association::Target(id))
                        .unwrap_or(l),
                    other => other,
                })
                .collect()
        })
        .collect()
}

/// The one-to-one matching of map targets to true targets that maximises the returns
/// they share (`votes`: (map target, true target) → shared returns).
fn representatives(votes: &HashMap<(TargetId, usize), usize>) -> HashMap<TargetId, usize> {
    let mut ids: Vec<TargetId> = votes.keys().map(|k| k.0).collect();
    ids.sort();
    ids.dedup();
    let mut tis: Vec<usize> = votes.keys().map(|k| k.1).collect();
    tis.sort();
    tis.dedup();
    let mut rep: HashMap<TargetId, usize> = HashMap::new();
    if !ids.is_empty() {
        let (r, c) = (ids.len(), tis.len() + ids.len());
        let mut C = crate::track::murty::CostMatrix::forbidden(r, c);
        for (a, id) in ids.iter().enumerate() {
            for (b, ti) in tis.iter().enumerate() {
                C.set(a, b, -(votes.get(&(*id, *ti)).copied().unwrap_or(0) as f64));
            }
            C.set(a, tis.len() + a, 0.0);
        }
        if let Some((_, cols)) = crate::track::murty::hungarian(&C) {
            for (a, &b) in cols.iter().enumerate() {
                if b < tis.len() && votes.get(&(ids[a], tis[b])).copied().unwrap_or(0) > 0 {
                    rep.insert(ids[a], tis[b]);
                }
            }
        }
    }
    rep
}

/// Strict association accuracy from the committed labels (needs per-observation truth
/// labels); see [`AssocScore`]. `None` when no observation has a truth label.
///
/// A return labelled as the start (or a tentative detection) of a track that was later
/// confirmed counts as a return of the target that track became: "new target" is the right
/// origin for a target's first return.
pub fn association_score(
    frames: &[ScoredFrame<'_>],
    committed: &[CommittedFrame],
    confirmed: &HashMap<TrackKey, TargetId>,
) -> Option<AssocScore> {
    if frames
        .iter()
        .all(|f| f.truth_labels.iter().all(|l| l.is_none()))
    {
        return None;
    }
    let labels = final_labels(frames, committed, confirmed);
    let mut votes: HashMap<(TargetId, usize), usize> = HashMap::new();
    for (f, ls) in frames.iter().zip(&labels) {
        for (l, t) in ls.iter().zip(f.truth_labels) {
            if let (Association::Target(id), Some(ti)) = (l, t) {
                *votes.entry((*id, *ti)).or_default() += 1;
            }
        }
    }
    let rep = representatives(&votes);
    let mut s = AssocScore::default();
    for (f, ls) in frames.iter().zip(&labels) {
        for (l, t) in ls.iter().zip(f.truth_labels) {
            match t {
                Some(ti) => {
                    s.true_returns += 1;
                    if let Association::Target(id) = l {
                        if rep.get(id) == Some(ti) {
                            s.correct += 1;
                        } else {
                            s.to_wrong_target += 1;
                        }
                    }
                }
                None => {
                    s.clutter_returns += 1;
                    if !matches!(l, Association::Target(_)) {
                        s.clutter_rejected += 1;
                    }
                }
            }
        }
    }
    s.accuracy = if s.true_returns > 0 {
        s.correct as f64 / s.true_returns as f64
    } else {
        1.0
    };
    let mut ids: Vec<(TargetId, usize)> = rep.into_iter().collect();
    ids.sort();
    s.id_to_truth = ids;
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame<'a>(
        index: usize,
        labels: &'a [Association],
        truth: &'a [Option<usize>],
    ) -> ScoredFrame<'a> {
        ScoredFrame {
            index,
            labels,
            truth_labels: truth,
            truth_pose: None,
        }
    }

    #[test]
    fn strict_accuracy_counts_duplicates_and_clutter() {
        let (a, b): (TargetId, TargetId) = (1, 2);
        // true target 0 is seen 3 times: twice as map target a, once as b (a duplicate);
        // one clutter return is put on b, one is left unlabelled
        let l0 = [Association::Target(a), Association::Target(b)];
        let t0 = [Some(0), None];
        let l1 = [Association::Target(a), Association::FalseAlarm];
        let t1 = [Some(0), None];
        let l2 = [Association::Target(b)];
        let t2 = [Some(0)];
        let frames = [frame(0, &l0, &t0), frame(1, &l1, &t1), frame(2, &l2, &t2)];
        let s = association_score(&frames, &[], &HashMap::new()).unwrap();
        assert_eq!((s.true_returns, s.correct, s.to_wrong_target), (3, 2, 1));
        assert_eq!((s.clutter_returns, s.clutter_rejected), (2, 1));
        assert_eq!(s.id_to_truth, vec![(a, 0)]);
        assert!((s.accuracy - 2.0 / 3.0).abs() < 1e-12);
        // no truth labels: no score
        let none = [None, None];
        assert!(association_score(&[frame(0, &l0, &none)], &[], &HashMap::new()).is_none());
    }

    #[test]
    fn committed_pose_nees_wraps_heading() {
        let P = Matrix6::from_diagonal_element(0.25);
        let v = [1.0, 0.0, std::f64::consts::PI - 0.1, 0.0, 0.0, 0.0];
        // error (1, 0, -0.2 after wrapping) with variance 0.25 each: (1 + 0.04) / 0.25
        let d = committed_pose_nees(&v, &P, [0.0, 0.0, -std::f64::consts::PI + 0.1]).unwrap();
        assert!((d - 4.16).abs() < 1e-9, "{d}");
        assert!(committed_pose_nees(&v, &Matrix6::zeros(), [0.0; 3]).is_none());
    }
}
