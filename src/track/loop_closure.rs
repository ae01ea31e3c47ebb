//! Loop closure by map matching for landmark SLAM (issue 10, item 8).
//!
//! After a long drift the vehicle returns to a mapped area with a pose error larger than
//! the landmark gates (and, when the filter is over-confident, larger than the gates say),
//! so every landmark is mapped a second time. Individual gates cannot fix this; the
//! geometry of the map can: the landmarks confirmed *recently* ("young") were mapped from
//! nearly the same pose, so their relative layout is accurate even when their absolute
//! position has drifted, and if they are duplicates of landmarks mapped long ago ("old")
//! one rigid motion maps the young layout onto the old one.
//!
//! The closer searches that motion RANSAC-style with pair-distance invariance: for the
//! longest young pairs, every old pair of the same length (within `tolerance`) gives two
//! candidate motions (both orientations); each is scored by the young landmarks that land
//! within `tolerance` of a distinct old one (greedy one-to-one, a grid over the old
//! landmarks). The best motion is accepted when it has at least `min_inliers` inliers and
//! `min_inlier_fraction` of the young set, the second-best *different* motion has at most
//! `max_second_ratio` of its inliers (no ambiguity), and its rotation is at most
//! `max_rotation`. The inlier pairs `(old, young)` are then fused in the EKF with the
//! linear constraint `x_old − x_young = 0`, after moving the young part of the map by the
//! matched motion ([`PreAlign`]; one stacked update over the whole correlated
//! map, [`StochasticMap::merge_targets`]) and the young duplicates are removed: the
//! correction reaches the vehicle and every landmark through the cross-covariances.
//!
//! A joint-compatibility test with the filter's covariance ([`super::jcbb`]) cannot make
//! this decision when the covariance is itself the problem (unmodelled odometry bias):
//! the geometric test does not use it.
#![allow(non_snake_case)]

use crate::slam::{StochasticMap, TargetId};
use std::collections::HashMap;

/// Settings of the loop closer (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LoopClosureParams {
    /// Landmarks confirmed within this many committed frames are young.
    pub young_frames: u64,
    /// Landmarks confirmed at least this many frames before the oldest young one are old.
    pub old_gap_frames: u64,
    /// Least young landmarks for a search.
    pub min_young: usize,
    /// Least inliers, and least fraction of the young set, of an accepted motion.
    pub min_inliers: usize,
    /// Least fraction (0–1) of the young landmarks that must be inliers.
    pub min_inlier_fraction: f64,
    /// Inlier distance (m) and pair-length tolerance.
    pub tolerance: f64,
    /// Old landmarks farther than this (m) from every young one are not candidates.
    pub search_radius: f64,
    /// Largest rotation (rad) of an accepted motion.
    pub max_rotation: f64,
    /// The second-best distinct motion may have at most this fraction of the best's
    /// inliers.
    pub max_second_ratio: f64,
    /// Young pairs tried (the longest first).
    pub seed_pairs: usize,
    /// Search at most every this many committed frames (and only after a confirmation).
    pub check_every: u64,
    /// 1σ (m) of the fusion constraint. The pair is one landmark, but its two estimates
    /// carry the drift the covariance leaves out (unmodelled odometry bias): a near-hard
    /// constraint (0.05 m) turned a correct 5° closure into a 27° heading jump on a tuning
    /// world, so the default is 0.3 m.
    pub merge_sigma: f64,
    /// How the young part of the map is moved onto the old before the fusion (see
    /// [`PreAlign`]).
    pub pre_align: PreAlign,
}

/// What a closure moves by the matched rigid motion before fusing its pairs.
///
/// The pairs differ by the drift the covariance leaves out (metres, while the filter's
/// pose σ says decimetres), so the fusion `x_old − x_young = 0 ± merge_sigma` moves the
/// map by a fraction of the residual and the duplicate's removal discards the rest: the
/// vehicle stays metres off, the part of the loop mapped late keeps its drift, and the
/// next visits close the same loop again (tuning seed 11: four closures in a row at one
/// place, 4–4.5 m each, the vehicle moved 0.1–0.3 m by each). Moving the young part by
/// the matched motion (least squares over the pairs) first leaves the fusion a residual of
/// decimetres. Only the means move (the covariance is kept; the rotation is at most
/// `max_rotation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum PreAlign {
    /// Nothing: the pairs are fused as they are.
    Off,
    /// The vehicle and the landmarks born since the first young partner.
    Young,
    /// The vehicle and the landmarks born since the first young partner fully, those born
    /// since the vehicle last saw the old partners (the median of their last sightings) by
    /// the fraction of that interval their birth lies in: a drift that grows in time (as a
    /// gyro bias's heading error does) from the last time the vehicle was anchored to the
    /// old map. The default. On tuning seeds 3, 6, 7, 11, 15, 17 the RMSE ratio to the
    /// known-association EKF went from ≤ 1.2 / 1.58 / 2.78 / 9.16 / 4.92 / 2.05 (off) to
    /// 0.72 / 1.03 / 1.24 / 3.47 / 8.31 / 1.00; [`Young`](Self::Young) gave 0.72 / 1.16 /
    /// 1.78 / 8.73 / 4.08 / 3.28, and interpolating from the old partners' *birth* 4.53
    /// (seed 3: a 3° heading glitch just before the closure spread over 3,500 frames of
    /// well-localised map) / 0.42 / 1.23 / 3.09 / 8.70 / 0.99. Seed 15 is worse than off:
    /// its drift came mostly in the last 300 frames, so the interpolation moved an
    /// outbound leg that was right by metres, and the next lap followed it.
    Interpolate,
}

impl Default for LoopClosureParams {
    fn default() -> Self {
        LoopClosureParams {
            young_frames: 300,
            old_gap_frames: 600,
            min_young: 6,
            min_inliers: 5,
            min_inlier_fraction: 0.4,
            tolerance: 0.8,
            search_radius: 60.0,
            max_rotation: 0.5,
            max_second_ratio: 0.6,
            seed_pairs: 30,
            check_every: 20,
            merge_sigma: 0.3,
            pre_align: PreAlign::Interpolate,
        }
    }
}

impl LoopClosureParams {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            ("tolerance", self.tolerance),
            ("search_radius", self.search_radius),
            ("max_rotation", self.max_rotation),
            ("merge_sigma", self.merge_sigma),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("loop_closure.{name} = {v} (expected > 0)"));
            }
        }
        for (name, v) in [
            ("min_inlier_fraction", self.min_inlier_fraction),
            ("max_second_ratio", self.max_second_ratio),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("loop_closure.{name} = {v} (expected 0..=1)"));
            }
        }
        if self.min_inliers < 3 || self.min_young < self.min_inliers {
            return Err(format!(
                "loop_closure.min_inliers = {} (expected 3 ≤ min_inliers ≤ min_young = {})",
                self.min_inliers, self.min_young
            ));
        }
        if self.young_frames == 0 || self.check_every == 0 || self.seed_pairs == 0 {
            return Err(
                "loop_closure: young_frames, check_every and seed_pairs must be ≥ 1".into(),
            );
        }
        Ok(())
    }
}

/// A rigid motion `p ↦ R(θ) (p − from) + to` (a rotation about `from`, then `from` moved
/// to `to`), applied in part: the fraction `α` of it is `p ↦ R(αθ) (p − from) + from +
/// α (to − from)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidMotion {
    /// Rotation (rad).
    pub theta: f64,
    /// Pivot (the centroid of the moved points).
    pub from: [f64; 2],
    /// Where the pivot goes (the centroid of their partners).
    pub to: [f64; 2],
}

impl RigidMotion {
    /// The least-squares motion taking `from[i]` onto `to[i]` (2-D Procrustes).
    pub fn fit(from: &[[f64; 2]], to: &[[f64; 2]]) -> Self {
        let n = from.len().max(1) as f64;
        let (mut cf, mut ct) = ([0.0; 2], [0.0; 2]);
        for (f, t) in from.iter().zip(to) {
            for a in 0..2 {
                cf[a] += f[a] / n;
                ct[a] += t[a] / n;
            }
        }
        let (mut sc, mut ss) = (0.0, 0.0);
        for (f, t) in from.iter().zip(to) {
            let (a, b) = ([f[0] - cf[0], f[1] - cf[1]], [t[0] - ct[0], t[1] - ct[1]]);
            sc += a[0] * b[0] + a[1] * b[1];
            ss += a[0] * b[1] - a[1] * b[0];
        }
        RigidMotion {
            theta: ss.atan2(sc),
            from: cf,
            to: ct,
        }
    }

    /// `p` moved by the fraction `alpha` of the motion.
    pub fn apply(&self, p: [f64; 2], alpha: f64) -> [f64; 2] {
        let r = rot(
            alpha * self.theta,
            [p[0] - self.from[0], p[1] - self.from[1]],
        );
        [
            r[0] + self.from[0] + alpha * (self.to[0] - self.from[0]),
            r[1] + self.from[1] + alpha * (self.to[1] - self.from[1]),
        ]
    }
}

/// A rigid motion `p ↦ R(θ) p + t` and its inliers `(old index, young index)`.
#[derive(Debug, Clone)]
struct Motion {
    theta: f64,
    t: [f64; 2],
    inliers: Vec<(usize, usize)>,
    sse: f64,
}

/// Bookkeeping and search of the loop closer (see the module docs).
#[derive(Debug, Clone)]
pub struct LoopCloser {
    params: LoopClosureParams,
    born: HashMap<TargetId, u64>,
    /// The last committed frame that associated a return with each target.
    seen: HashMap<TargetId, u64>,
    last_check: Option<u64>,
    births_since_check: usize,
    /// Searches run and closures accepted.
    pub searches: usize,
    /// Closures accepted.
    pub closures: usize,
}

fn rot(theta: f64, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = theta.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

impl LoopCloser {
    /// A loop closer with no landmarks recorded yet.
    pub fn new(params: LoopClosureParams) -> Self {
        LoopCloser {
            params,
            born: HashMap::new(),
            seen: HashMap::new(),
            last_check: None,
            births_since_check: 0,
            searches: 0,
            closures: 0,
        }
    }

    /// The settings it was made with.
    pub fn params(&self) -> &LoopClosureParams {
        &self.params
    }

    /// Target `id` was confirmed in committed frame `frame` (a track merged into an
    /// existing target keeps that target's birth).
    pub fn born(&mut self, id: TargetId, frame: u64) {
        self.born.entry(id).or_insert(frame);
        self.births_since_check += 1;
    }

    /// The pre-alignment of a closure at committed frame `frame` with the fusion pairs
    /// `(old, young)`: the rigid motion fitted (least squares) from the young positions onto
    /// their old partners' and, per target to move, the fraction (0–1] of it to apply
    /// (the vehicle always moves fully). Empty when [`PreAlign::Off`].
    pub fn pre_align(
        &self,
        map: &StochasticMap,
        frame: u64,
        pairs: &[(TargetId, TargetId)],
    ) -> Option<(RigidMotion, Vec<(TargetId, f64)>)> {
        let mode = self.params.pre_align;
        if mode == PreAlign::Off || pairs.is_empty() {
            return None;
        }
        let x = map.state();
        let xy = |id: TargetId| {
            map.index_of(id).map(|k| {
                let c = crate::slam::VEHICLE_DIM + crate::slam::TARGET_JOINT_DIM * k;
                [x[c], x[c + 1]]
            })
        };
        let mut os = Vec::with_capacity(pairs.len());
        let mut ys = Vec::with_capacity(pairs.len());
        for &(o, y) in pairs {
            os.push(xy(o)?);
            ys.push(xy(y)?);
        }
        let motion = RigidMotion::fit(&ys, &os);
        let young_from = frame.saturating_sub(self.params.young_frames);
        // the drift began when the vehicle last saw the old partners (the median of their
        // last sightings) and is whole in the first young partner
        let t_young = pairs
            .iter()
            .filter_map(|(_, y)| self.born.get(y).copied())
            .min()
            .unwrap_or(young_from)
            .max(young_from);
        let mut last: Vec<u64> = pairs
            .iter()
            .filter_map(|(o, _)| self.seen.get(o).or(self.born.get(o)).copied())
            .collect();
        last.sort_unstable();
        let t_old = last.get(last.len() / 2).copied().unwrap_or(0).min(t_young);
        let mut moves = Vec::new();
        for &id in map.ids() {
            let Some(&b) = self.born.get(&id) else {
                continue;
            };
            let a = if mode == PreAlign::Young {
                if b >= t_young {
                    1.0
                } else {
                    0.0
                }
            } else if b >= t_young {
                1.0
            } else if b > t_old {
                (b - t_old) as f64 / (t_young - t_old) as f64
            } else {
                0.0
            };
            if a > 0.0 {
                moves.push((id, a));
            }
        }
        Some((motion, moves))
    }

    /// Committed frame `frame` associated a return with target `id`.
    pub fn observed(&mut self, id: TargetId, frame: u64) {
        let e = self.seen.entry(id).or_insert(frame);
        *e = (*e).max(frame);
    }

    /// `removed` was fused into `kept`.
    pub fn merged(&mut self, kept: TargetId, removed: TargetId) {
        self.born.remove(&removed);
        if let Some(s) = self.seen.remove(&removed) {
            self.observed(kept, s);
        }
    }

    /// Young and old landmark positions `(id, [x, y])` of `map` at committed frame `frame`.
    #[allow(clippy::type_complexity)]
    fn split(
        &self,
        map: &StochasticMap,
        frame: u64,
    ) -> (Vec<(TargetId, [f64; 2])>, Vec<(TargetId, [f64; 2])>) {
        let p = &self.params;
        let young_from = frame.saturating_sub(p.young_frames);
        let old_before = young_from.saturating_sub(p.old_gap_frames);
        let (mut young, mut old) = (Vec::new(), Vec::new());
        // positions straight from the state (the estimate's covariance is not needed, and
        // in local-submap mode it costs O(|A₀|²) per inactive target)
        let x = map.state();
        for (k, &id) in map.ids().iter().enumerate() {
            let c = crate::slam::VEHICLE_DIM + crate::slam::TARGET_JOINT_DIM * k;
            let xy = [x[c], x[c + 1]];
            match self.born.get(&id) {
                Some(&b) if b >= young_from => young.push((id, xy)),
                Some(&b) if b < old_before => old.push((id, xy)),
                None => old.push((id, xy)),
                _ => {}
            }
        }
        (young, old)
    }

    /// The fusion pairs `(kept old, removed young)` of a loop closure at committed frame
    /// `frame`, or `None` (not due, too few landmarks, no unambiguous motion).
    pub fn find(&mut self, map: &StochasticMap, frame: u64) -> Option<Vec<(TargetId, TargetId)>> {
        let p = self.params;
        if self.births_since_check == 0
            || self.last_check.is_some_and(|c| frame < c + p.check_every)
        {
            return None;
        }
        let (young, old) = self.split(map, frame);
        if young.len() < p.min_young {
            return None;
        }
        self.last_check = Some(frame);
        self.births_since_check = 0;
        let r2 = p.search_radius * p.search_radius;
        let old: Vec<(TargetId, [f64; 2])> = old
            .into_iter()
            .filter(|(_, o)| {
                young
                    .iter()
                    .any(|(_, y)| (o[0] - y[0]).powi(2) + (o[1] - y[1]).powi(2) <= r2)
            })
            .collect();
        if old.len() < p.min_inliers {
            return None;
        }
        self.searches += 1;
        let ys: Vec<[f64; 2]> = young.iter().map(|y| y.1).collect();
        let os: Vec<[f64; 2]> = old.iter().map(|o| o.1).collect();
        let (best, second) = search(&p, &ys, &os)?;
        let second = second.map_or(0, |m| m.inliers.len());
        let need = p
            .min_inliers
            .max((p.min_inlier_fraction * ys.len() as f64).ceil() as usize);
        if best.inliers.len() < need
            || second as f64 > p.max_second_ratio * best.inliers.len() as f64
            || best.theta.abs() > p.max_rotation
        {
            return None;
        }
        self.closures += 1;
        Some(
            best.inliers
                .iter()
                .map(|&(o, y)| (old[o].0, young[y].0))
                .collect(),
        )
    }
}

/// Re-localisation after an odometry outlier (issue 10, item 8).
///
/// Odometry has heavy tails (a wheel slip, a gyro glitch): one step can turn the heading
/// estimate by tens of degrees while its covariance says a fraction of one. The map is then
/// seen rotated, no return gates with its landmark, and the tracker maps the area anew (or
/// a clutter return that happens to gate locks the wrong pose in). The relocaliser watches
/// the share of returns that gate with a confirmed landmark: when it collapses (at most
/// `lost_fraction` of at least 3 returns, with at least `min_in_view` landmarks expected in
/// view) right after a well-localised frame (at least `good_fraction`), the vehicle is
/// *lost*. For up to `max_frames` frames the returns are stacked in the world frame at the
/// predicted poses (the odometry between them is good, so they share one rigid error) and
/// matched against the confirmed landmarks near the vehicle with the loop closer's search
/// (pair-distance RANSAC, no covariance used). A motion is accepted when it matches at
/// least `min_inliers` distinct landmarks and at least `min_returns` and
/// `min_return_fraction` of the stacked returns (many to one), the identity (no
/// correction) matches at most `max_identity_fraction` of them, the best different motion
/// at most the loop closer's `max_second_ratio` of the best's, and its rotation and vehicle
/// shift are within `max_rotation` and `max_shift`. The vehicle pose is then moved
/// by the motion and its covariance inflated by `fix_sigma` (the odometry of the frame is
/// corrected so that replays agree).
#[derive(Debug, Clone)]
pub struct Relocaliser {
    /// Its settings.
    pub params: RelocalisationParams,
    search: LoopClosureParams,
    was_good: bool,
    lost: Option<(u64, Vec<[f64; 2]>)>,
    /// Lost episodes and accepted corrections.
    pub episodes: usize,
    /// Accepted corrections.
    pub corrections: usize,
}

/// Settings of the [`Relocaliser`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RelocalisationParams {
    /// Least confirmed landmarks expected in view for a frame to count as lost or good.
    pub min_in_view: usize,
    /// A frame is lost when at most this fraction (0–1) of its returns (≥ 3) gate with a confirmed landmark.
    pub lost_fraction: f64,
    /// A frame is well localised when at least this fraction (0–1) of its returns (≥ 2) gate.
    pub good_fraction: f64,
    /// A lost episode ends after this many frames (or at the next good frame).
    pub max_frames: u64,
    /// Least distinct landmarks matched, least stacked returns matched (count and
    /// fraction), largest fraction matched without correction.
    pub min_inliers: usize,
    /// Least stacked returns matched.
    pub min_returns: usize,
    /// Least fraction (0–1) of the stacked returns matched.
    pub min_return_fraction: f64,
    /// Largest fraction (0–1) of the stacked returns the identity (no correction) may match.
    pub max_identity_fraction: f64,
    /// Largest vehicle shift (m) and rotation (rad) of an accepted fix.
    pub max_shift: f64,
    /// Largest rotation (rad) of an accepted fix.
    pub max_rotation: f64,
    /// 1σ of the fix: position (m), heading (rad).
    pub fix_sigma: [f64; 2],
    /// Landmarks within this distance (m) of the vehicle are matched.
    pub reach: f64,
}

impl Default for RelocalisationParams {
    fn default() -> Self {
        RelocalisationParams {
            min_in_view: 5,
            lost_fraction: 0.34,
            good_fraction: 0.5,
            max_frames: 15,
            min_inliers: 4,
            min_returns: 10,
            min_return_fraction: 0.4,
            max_identity_fraction: 0.3,
            max_shift: 5.0,
            max_rotation: 0.6,
            fix_sigma: [0.3, 0.01],
            reach: 45.0,
        }
    }
}

/// What the relocaliser makes of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RelocStep {
    /// Nothing to do.
    Fine,
    /// Lost: stack this frame's returns and search.
    Search,
}

impl Relocaliser {
    /// A relocaliser using the loop closer's search settings `search` (tolerance, seed
    /// pairs, ambiguity ratio).
    pub fn new(params: RelocalisationParams, search: LoopClosureParams) -> Self {
        Relocaliser {
            params,
            // the stacked returns hold clutter and repeats: try many seed pairs (searches
            // run only while lost)
            search: LoopClosureParams {
                max_rotation: params.max_rotation,
                seed_pairs: search.seed_pairs.max(300),
                ..search
            },
            was_good: false,
            lost: None,
            episodes: 0,
            corrections: 0,
        }
    }

    /// Frame `frame` gated `gated` of its `n_obs` returns with a confirmed landmark, with
    /// `in_view` landmarks expected in view.
    pub fn note(&mut self, frame: u64, n_obs: usize, gated: usize, in_view: usize) -> RelocStep {
        let p = self.params;
        let frac = if n_obs > 0 {
            gated as f64 / n_obs as f64
        } else {
            1.0
        };
        // a frame with too few returns or landmarks in view says nothing either way: it
        // neither ends a good run nor starts a lost episode (an odometry outlier often
        // falls on such a frame, and the next frame must still be seen as lost)
        let evidence = in_view >= p.min_in_view && n_obs >= 2;
        let good = evidence && frac >= p.good_fraction;
        if let Some((since, _)) = &self.lost {
            if good || frame >= since + p.max_frames {
                self.lost = None;
            }
        } else if self.was_good && evidence && n_obs >= 3 && frac <= p.lost_fraction {
            self.lost = Some((frame, Vec::new()));
            self.episodes += 1;
        }
        if evidence {
            self.was_good = good;
        }
        if self.lost.is_some() {
            RelocStep::Search
        } else {
            RelocStep::Fine
        }
    }

    /// Adds the frame's returns (world frame, at the predicted pose) and searches a fix
    /// against the confirmed landmarks `map_pts` near `vehicle` (`[x, y]`). Returns the
    /// motion `(θ, t)` (world frame: `p ↦ R(θ) p + t`) when accepted.
    pub fn search_fix(
        &mut self,
        returns: &[[f64; 2]],
        map_pts: &[[f64; 2]],
        vehicle: [f64; 2],
    ) -> Option<(f64, [f64; 2])> {
        let p = self.params;
        let (_, pts) = self.lost.as_mut()?;
        pts.extend_from_slice(returns);
        if pts.len() < p.min_inliers || map_pts.len() < p.min_inliers {
            return None;
        }
        let (best, second) = search(&self.search, pts, map_pts)?;
        let grid = Grid::new(map_pts, self.search.tolerance.max(0.1));
        let hits = |theta: f64, t: [f64; 2]| {
            returns_near(theta, t, pts, map_pts, &grid, self.search.tolerance)
        };
        let (h_best, h_ident) = (hits(best.theta, best.t), hits(0.0, [0.0, 0.0]));
        let h_second = second.map_or(0, |m| hits(m.theta, m.t));
        let n = pts.len() as f64;
        let moved = rot(best.theta, vehicle);
        let shift = (moved[0] + best.t[0] - vehicle[0]).hypot(moved[1] + best.t[1] - vehicle[1]);
        if best.inliers.len() < p.min_inliers
            || h_best < p.min_returns
            || (h_best as f64) < p.min_return_fraction * n
            || h_ident as f64 > p.max_identity_fraction * n
            || h_second as f64 > self.search.max_second_ratio * h_best as f64
            || best.theta.abs() > p.max_rotation
            || shift > p.max_shift
        {
            return None;
        }
        self.lost = None;
        self.was_good = true;
        self.corrections += 1;
        Some((best.theta, best.t))
    }
}

/// Returns `pts` that land within `tol` of some map point under `(theta, t)` (many to
/// one: the stacked returns repeat their landmarks).
fn returns_near(
    theta: f64,
    t: [f64; 2],
    pts: &[[f64; 2]],
    map_pts: &[[f64; 2]],
    grid: &Grid,
    tol: f64,
) -> usize {
    let mut near = Vec::new();
    pts.iter()
        .filter(|y| {
            let q = rot(theta, **y);
            near.clear();
            grid.near(map_pts, [q[0] + t[0], q[1] + t[1]], tol, &mut near);
            !near.is_empty()
        })
        .count()
}

/// Grid over points (cells of `cell` m).
struct Grid {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl Grid {
    fn new(pts: &[[f64; 2]], cell: f64) -> Self {
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in pts.iter().enumerate() {
            cells
                .entry(((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64))
                .or_default()
                .push(i);
        }
        Grid { cell, cells }
    }

    /// Points within `r ≤ cell` of `q`, with squared distances.
    fn near(&self, pts: &[[f64; 2]], q: [f64; 2], r: f64, out: &mut Vec<(f64, usize)>) {
        let (cx, cy) = (
            (q[0] / self.cell).floor() as i64,
            (q[1] / self.cell).floor() as i64,
        );
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(v) = self.cells.get(&(cx + dx, cy + dy)) {
                    for &i in v {
                        let d2 = (pts[i][0] - q[0]).powi(2) + (pts[i][1] - q[1]).powi(2);
                        if d2 <= r * r {
                            out.push((d2, i));
                        }
                    }
                }
            }
        }
    }
}

/// Inliers of motion `(theta, t)`: young points within `tol` of a distinct old point,
/// greedy by distance.
fn score(
    theta: f64,
    t: [f64; 2],
    ys: &[[f64; 2]],
    os: &[[f64; 2]],
    grid: &Grid,
    tol: f64,
) -> Motion {
    let mut cand: Vec<(f64, usize, usize)> = Vec::new();
    let mut near = Vec::new();
    for (yi, y) in ys.iter().enumerate() {
        let q = rot(theta, *y);
        near.clear();
        grid.near(os, [q[0] + t[0], q[1] + t[1]], tol, &mut near);
        cand.extend(near.iter().map(|&(d2, oi)| (d2, oi, yi)));
    }
    cand.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut uo, mut uy) = (vec![false; os.len()], vec![false; ys.len()]);
    let mut inliers = Vec::new();
    let mut sse = 0.0;
    for (d2, oi, yi) in cand {
        if !uo[oi] && !uy[yi] {
            uo[oi] = true;
            uy[yi] = true;
            inliers.push((oi, yi));
            sse += d2;
        }
    }
    Motion {
        theta,
        t,
        inliers,
        sse,
    }
}

/// Least-squares rigid motion (2-D Procrustes) of young onto old over `pairs`.
fn refit(pairs: &[(usize, usize)], ys: &[[f64; 2]], os: &[[f64; 2]]) -> (f64, [f64; 2]) {
    let n = pairs.len() as f64;
    let (mut my, mut mo) = ([0.0; 2], [0.0; 2]);
    for &(o, y) in pairs {
        for a in 0..2 {
            my[a] += ys[y][a] / n;
            mo[a] += os[o][a] / n;
        }
    }
    let (mut sc, mut ss) = (0.0, 0.0);
    for &(o, y) in pairs {
        let (a, b) = (
            [ys[y][0] - my[0], ys[y][1] - my[1]],
            [os[o][0] - mo[0], os[o][1] - mo[1]],
        );
        sc += a[0] * b[0] + a[1] * b[1];
        ss += a[0] * b[1] - a[1] * b[0];
    }
    let theta = ss.atan2(sc);
    let r = rot(theta, my);
    (theta, [mo[0] - r[0], mo[1] - r[1]])
}

/// The best motion and the best motion that differs from it (its translation at the young
/// centroid more than `2 tol` away).
fn search(
    p: &LoopClosureParams,
    ys: &[[f64; 2]],
    os: &[[f64; 2]],
) -> Option<(Motion, Option<Motion>)> {
    let tol = p.tolerance;
    let grid = Grid::new(os, tol.max(0.1));
    let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    // young pairs, longest first
    let mut ypairs: Vec<(f64, usize, usize)> = Vec::new();
    for a in 0..ys.len() {
        for b in a + 1..ys.len() {
            let d = dist(ys[a], ys[b]);
            if d > 4.0 * tol {
                ypairs.push((d, a, b));
            }
        }
    }
    ypairs.sort_by(|x, y| y.0.total_cmp(&x.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    ypairs.truncate(p.seed_pairs);
    let mut opairs: Vec<(f64, usize, usize)> = Vec::new();
    for a in 0..os.len() {
        for b in a + 1..os.len() {
            opairs.push((dist(os[a], os[b]), a, b));
        }
    }
    opairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let n = ys.len() as f64;
    let cy = [
        ys.iter().map(|y| y[0]).sum::<f64>() / n,
        ys.iter().map(|y| y[1]).sum::<f64>() / n,
    ];
    let apply = |m: &Motion| {
        let r = rot(m.theta, cy);
        [r[0] + m.t[0], r[1] + m.t[1]]
    };
    let mut motions: Vec<Motion> = Vec::new();
    for &(d, ya, yb) in &ypairs {
        let lo = opairs.partition_point(|e| e.0 < d - tol);
        for &(_, oa, ob) in opairs[lo..].iter().take_while(|e| e.0 <= d + tol) {
            for (o1, o2) in [(oa, ob), (ob, oa)] {
                let vy = [ys[yb][0] - ys[ya][0], ys[yb][1] - ys[ya][1]];
                let vo = [os[o2][0] - os[o1][0], os[o2][1] - os[o1][1]];
                let theta = vo[1].atan2(vo[0]) - vy[1].atan2(vy[0]);
                let theta = crate::slam::wrap_angle(theta);
                if theta.abs() > p.max_rotation {
                    continue;
                }
                let r = rot(theta, ys[ya]);
                let t = [os[o1][0] - r[0], os[o1][1] - r[1]];
                let m = score(theta, t, ys, os, &grid, tol);
                if m.inliers.len() >= 3 {
                    motions.push(m);
                }
            }
        }
    }
    // refine each distinct candidate once (the best first)
    motions.sort_by(|a, b| {
        b.inliers
            .len()
            .cmp(&a.inliers.len())
            .then(a.sse.total_cmp(&b.sse))
    });
    let first = motions.first()?.clone();
    let (theta, t) = refit(&first.inliers, ys, os);
    let mut best = score(theta, t, ys, os, &grid, tol);
    if best.inliers.len() < first.inliers.len() {
        best = first;
    }
    let c0 = apply(&best);
    let second = motions
        .iter()
        .filter(|m| dist(apply(m), c0) > 2.0 * tol)
        .max_by_key(|m| m.inliers.len())
        .cloned();
    Some((best, second))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Vec<[f64; 2]> {
        // a deterministic scatter, ≥ 2 m apart
        let mut v: Vec<[f64; 2]> = Vec::new();
        let mut s = 12345u64;
        while v.len() < 40 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let x = (s >> 11) as f64 / (1u64 << 53) as f64 * 80.0;
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let y = (s >> 11) as f64 / (1u64 << 53) as f64 * 60.0;
            if v.iter().all(|p| (p[0] - x).hypot(p[1] - y) >= 2.0) {
                v.push([x, y]);
            }
        }
        v
    }

    #[test]
    fn search_recovers_a_drifted_copy_and_refuses_an_unrelated_layout() {
        let os = layout();
        let p = LoopClosureParams::default();
        // young: 12 of the old landmarks, rotated 8° and moved 17 m (drift), with 0.2 m noise
        let (th, t) = (8f64.to_radians(), [17.0, -9.0]);
        let ys: Vec<[f64; 2]> = (0..12)
            .map(|i| {
                let o = os[3 * i];
                let q = rot(-th, [o[0] - t[0], o[1] - t[1]]);
                [
                    q[0] + 0.2 * ((i % 3) as f64 - 1.0),
                    q[1] + 0.15 * ((i % 2) as f64 - 0.5),
                ]
            })
            .collect();
        let (m, second) = search(&p, &ys, &os).expect("a motion");
        assert_eq!(m.inliers.len(), 12, "{m:?}");
        for &(o, y) in &m.inliers {
            assert_eq!(o, 3 * y, "pair {o} ↔ {y}");
        }
        assert!((m.theta - th).abs() < 0.02, "θ {}", m.theta);
        let second = second.map_or(0, |m| m.inliers.len());
        assert!(second < 6, "ambiguity {second}");
        // an unrelated layout: no motion with enough inliers
        let other: Vec<[f64; 2]> = layout()
            .iter()
            .take(12)
            .map(|p| [p[1] * 1.3 + 200.0, -p[0] * 0.7])
            .collect();
        let r = search(&p, &other, &os);
        assert!(
            r.as_ref()
                .is_none_or(|(m, _)| m.inliers.len() < p.min_inliers),
            "{r:?}"
        );
    }

    #[test]
    fn rigid_motion_fits_and_applies_in_part() {
        let (th, t) = (0.07, [3.0, -2.0]);
        let from = layout()[..8].to_vec();
        let to: Vec<[f64; 2]> = from
            .iter()
            .map(|&p| {
                let r = rot(th, p);
                [r[0] + t[0], r[1] + t[1]]
            })
            .collect();
        let m = RigidMotion::fit(&from, &to);
        assert!((m.theta - th).abs() < 1e-12, "θ {}", m.theta);
        for (f, g) in from.iter().zip(&to) {
            let q = m.apply(*f, 1.0);
            assert!((q[0] - g[0]).hypot(q[1] - g[1]) < 1e-9, "{q:?} vs {g:?}");
            let z = m.apply(*f, 0.0);
            assert!((z[0] - f[0]).hypot(z[1] - f[1]) < 1e-12, "{z:?} vs {f:?}");
        }
        // half the motion: half the rotation about the pivot, half the pivot's shift
        let h = m.apply(m.from, 0.5);
        let mid = [0.5 * (m.from[0] + m.to[0]), 0.5 * (m.from[1] + m.to[1])];
        assert!((h[0] - mid[0]).hypot(h[1] - mid[1]) < 1e-12);
    }

    #[test]
    fn pre_align_moves_young_fully_and_the_middle_by_birth() {
        use nalgebra::{Matrix6, Vector6};
        let p = crate::slam::MapParams::default();
        let mut map = StochasticMap::new(p, Vector6::zeros(), Matrix6::identity() * 1e-4).unwrap();
        let mut ids = Vec::new();
        for i in 0..3 {
            let z = crate::slam::Observation::xy(5.0 + i as f64, 1.0);
            ids.push(map.augment(&z).unwrap());
        }
        let params = LoopClosureParams::default();
        let mut c = LoopCloser::new(params);
        let frame = 2000;
        let young_from = frame - params.young_frames;
        // the old partner born at 100 and last seen at 300, the young one born after
        // young_from: the drift runs from 300 to the young birth
        let t_young = young_from + 10;
        c.born(ids[0], 100);
        c.observed(ids[0], 300);
        c.born(ids[1], 300 + (t_young - 300) / 4);
        c.born(ids[2], t_young);
        let pairs = [(ids[0], ids[2])];
        let (_, moves) = c.pre_align(&map, frame, &pairs).expect("a plan");
        let a = |id| moves.iter().find(|m| m.0 == id).map(|m| m.1);
        assert_eq!(a(ids[0]), None);
        assert!((a(ids[1]).unwrap() - 0.25).abs() < 1e-3, "{moves:?}");
        assert_eq!(a(ids[2]), Some(1.0));
        // seen again just before the young birth: nothing between moves
        c.observed(ids[0], t_young - 1);
        let (_, moves) = c.pre_align(&map, frame, &pairs).expect("a plan");
        assert_eq!(moves, vec![(ids[2], 1.0)]);
        let mut c = LoopCloser::new(LoopClosureParams {
            pre_align: PreAlign::Young,
            ..params
        });
        c.born(ids[0], 100);
        c.born(ids[1], 1000);
        c.born(ids[2], young_from + 10);
        assert_eq!(
            c.pre_align(&map, frame, &pairs).unwrap().1,
            vec![(ids[2], 1.0)]
        );
        let mut c = LoopCloser::new(LoopClosureParams {
            pre_align: PreAlign::Off,
            ..params
        });
        c.born(ids[2], young_from + 10);
        assert!(c.pre_align(&map, frame, &pairs).is_none());
    }

    #[test]
    fn params_are_validated() {
        assert!(LoopClosureParams::default().validate().is_ok());
        let bad = LoopClosureParams {
            tolerance: f64::NAN,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("tolerance"));
        let bad = LoopClosureParams {
            min_inliers: 2,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("min_inliers"));
    }
}
