//! Baselines for landmark logs: a plain nearest-neighbour EKF ([`NearestNeighbour`], the
//! classic individual-compatibility associator) and the same EKF given the true
//! associations ([`run_known_associations`], the yardstick of the landmark acceptance
//! suite).
//!
//! Nearest neighbour, per frame: predict; every observation is gated (χ², position only)
//! against every map landmark with the prior map; it goes to the landmark of smallest
//! Mahalanobis distance inside the gate (several observations may pick the same landmark:
//! the closest keeps it, the others are dropped as clutter); an observation whose smallest
//! distance exceeds the new-landmark threshold (`new_landmark_probability`'s χ² quantile)
//! starts a landmark at once (no tentative stage, no deletion); observations in between are
//! dropped. One stacked EKF update per frame, then the new landmarks are added.
#![allow(non_snake_case)]

use super::gate::Gate;
use super::{
    Association, Associator, CommittedFrame, Diagnostics, FrameOutcome, TrackError, TrackKey,
    TrackerParams,
};
use crate::slam::{Observation, ObservationFrame, StochasticMap, TargetId};
use std::collections::HashMap;

/// Plain nearest-neighbour EKF (see the module docs).
#[derive(Debug, Clone)]
pub struct NearestNeighbour {
    map: StochasticMap,
    params: TrackerParams,
    gate: Gate,
    /// χ² quantile (2 dof) beyond which an observation starts a new landmark.
    new_gamma: f64,
    frame: u64,
    last_t: Option<f64>,
    /// M-of-N confirmation of new landmarks (`None`: a landmark per unmatched return).
    confirm: Option<(usize, usize)>,
    /// Tentative landmarks (outside the map): world point, covariance, hits, age.
    tentative: Vec<Tentative>,
}

#[derive(Debug, Clone)]
struct Tentative {
    key: TrackKey,
    p: nalgebra::Vector2<f64>,
    P: nalgebra::Matrix2<f64>,
    hits: usize,
    age: usize,
}

impl NearestNeighbour {
    /// `params.gate_probability` sets the association gate; new landmarks start beyond the
    /// χ² quantile of `new_landmark_probability` (e.g. 0.9999), raised to leave at least 100×
    /// less tail mass than the gate.
    pub fn new(
        map: StochasticMap,
        params: TrackerParams,
        new_landmark_probability: f64,
    ) -> Result<Self, TrackError> {
        params.validate()?;
        // the new-landmark threshold lies beyond the gate (at least 100× less tail mass)
        let new_landmark_probability =
            new_landmark_probability.max(1.0 - (1.0 - params.gate_probability) / 100.0);
        if !(new_landmark_probability > params.gate_probability && new_landmark_probability < 1.0) {
            return Err(TrackError::InvalidParameter {
                name: "new_landmark_probability".into(),
                value: new_landmark_probability,
            });
        }
        let g = Gate::new(new_landmark_probability);
        Ok(NearestNeighbour {
            map,
            gate: Gate::new(params.gate_probability),
            new_gamma: g.gamma(2),
            params,
            frame: 0,
            last_t: None,
            confirm: None,
            tentative: Vec::new(),
        })
    }

    /// M-of-N birth: a return beyond every landmark's gate starts (or extends, inside its
    /// gate) a *tentative* landmark held outside the map, which enters the map on its
    /// `m`-th return within `n` frames and is forgotten otherwise (so clutter does not grow
    /// the EKF). The returns of a tentative landmark are labelled `Tentative(key)` and the
    /// key is reported in `confirmed` when it enters the map. `m ≤ 1`: off.
    pub fn with_confirmation(mut self, m: usize, n: usize) -> Self {
        self.confirm = (m > 1).then_some((m, n.max(m)));
        self
    }

    /// Checks the frame time and predicts the map to it; returns the frame's index.
    fn begin_frame(&mut self, frame: &ObservationFrame) -> Result<u64, TrackError> {
        frame.validate()?;
        let k = self.frame;
        if let Some(prev) = self.last_t {
            if frame.t < prev {
                return Err(TrackError::TimeOrder {
                    frame: k,
                    t: frame.t,
                    previous: prev,
                });
            }
        }
        let dt = self.last_t.map_or(0.0, |p| frame.t - p);
        if let Some(odo) = &frame.odometry {
            self.map.predict_odometry_over(odo, dt)?;
        } else {
            self.map.predict(dt)?;
        }
        if let Some(dr) = &frame.dead_reckoning {
            self.map.update_dead_reckoning(dr)?;
        }
        self.last_t = Some(frame.t);
        self.frame += 1;
        Ok(k)
    }

    /// The nearest landmark (index, Mahalanobis d²) per observation against the prior
    /// map, and the number of pairs inside the gate.
    #[allow(clippy::type_complexity)]
    fn nearest(&self, obs: &[Observation]) -> (Vec<Option<(usize, f64)>>, usize) {
        let gamma = self.gate.gamma(2);
        let n = self.map.n_targets();
        let mut best: Vec<Option<(usize, f64)>> = vec![None; obs.len()];
        let mut pairs_gated = 0;
        for (j, z) in obs.iter().enumerate() {
            for q in 0..n {
                if !self.map.is_active(q) {
                    continue; // outside the local submap: out of reach (slam::LocalSubmap)
                }
                let inn = self.map.innovation_at(q, z);
                if inn.nu_xy.norm_squared() > 4.0 * self.new_gamma * inn.S_xy.trace() {
                    continue;
                }
                if let Some(d2) = inn.d2() {
                    if d2 < gamma {
                        pairs_gated += 1;
                    }
                    if best[j].is_none_or(|b| d2 < b.1) {
                        best[j] = Some((q, d2));
                    }
                }
            }
        }
        (best, pairs_gated)
    }

    /// The stacked update with every gated nearest pair (the closest observation keeps a
    /// landmark picked twice); labels them and returns the innovations.
    #[allow(clippy::type_complexity)]
    fn update_nearest(
        &mut self,
        obs: &[Observation],
        best: &[Option<(usize, f64)>],
        labels: &mut [Association],
    ) -> Result<Vec<(usize, TargetId, crate::slam::Innovation)>, TrackError> {
        let gamma = self.gate.gamma(2);
        let mut owner: HashMap<usize, usize> = HashMap::new();
        for (j, b) in best.iter().enumerate() {
            if let Some((q, d2)) = *b {
                if d2 < gamma {
                    match owner.get(&q) {
                        Some(&o) if best[o].map_or(0.0, |b| b.1) <= d2 => {}
                        _ => {
                            owner.insert(q, j);
                        }
                    }
                }
            }
        }
        let mut pairs: Vec<(usize, TargetId, Observation)> = owner
            .iter()
            .map(|(&q, &j)| (j, self.map.ids()[q], obs[j]))
            .collect();
        pairs.sort_by_key(|p| p.0);
        let batch: Vec<(TargetId, Observation)> = pairs.iter().map(|p| (p.1, p.2)).collect();
        let inns = self.map.update_batch(&batch)?;
        let mut innovations = Vec::with_capacity(pairs.len());
        for ((j, id, _), inn) in pairs.iter().zip(inns) {
            labels[*j] = Association::Target(*id);
            innovations.push((*j, *id, inn));
        }
        Ok(innovations)
    }

    /// M-of-N birth: observations beyond every landmark's new-landmark threshold extend
    /// the nearest tentative landmark inside its gate (entering the map on its `m`-th
    /// return) or start one; tentative landmarks that cannot reach `m` returns in `n`
    /// frames are forgotten.
    #[allow(clippy::too_many_arguments)]
    fn extend_tentative(
        &mut self,
        k: u64,
        obs: &[Observation],
        best: &[Option<(usize, f64)>],
        (cm, cn): (usize, usize),
        labels: &mut [Association],
        confirmed: &mut Vec<(TrackKey, TargetId)>,
    ) -> Result<(), TrackError> {
        let gamma = self.gate.gamma(2);
        let mut hit = vec![false; self.tentative.len()];
        let mut born = Vec::new();
        let mut done = Vec::new();
        for (j, b) in best.iter().enumerate() {
            if !b.is_none_or(|b| b.1 > self.new_gamma) {
                continue;
            }
            let (g, Pg) = self.map.to_world(&obs[j]);
            let near = self
                .tentative
                .iter()
                .enumerate()
                .filter(|(t, _)| !hit[*t])
                .filter_map(|(t, tr)| {
                    let e = g - tr.p;
                    let S = Pg + tr.P;
                    let d2 = e.dot(&S.cholesky()?.solve(&e));
                    (d2 < gamma).then_some((t, d2))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match near {
                Some((t, _)) => {
                    hit[t] = true;
                    let tr = &mut self.tentative[t];
                    let S = Pg + tr.P;
                    if let Some(Si) = S.try_inverse() {
                        let K = tr.P * Si;
                        tr.p += K * (g - tr.p);
                        tr.P = (nalgebra::Matrix2::identity() - K) * tr.P;
                        tr.P = 0.5 * (tr.P + tr.P.transpose());
                    }
                    tr.hits += 1;
                    if tr.hits >= cm {
                        let key = tr.key;
                        let id = self.map.augment(&obs[j])?;
                        confirmed.push((key, id));
                        labels[j] = Association::Target(id);
                        done.push(t);
                    } else {
                        labels[j] = Association::Tentative(tr.key);
                    }
                }
                None => {
                    let key = TrackKey {
                        frame: k,
                        obs: j as u32,
                    };
                    born.push(Tentative {
                        key,
                        p: g,
                        P: Pg,
                        hits: 1,
                        age: 0,
                    });
                    labels[j] = Association::NewTarget(key);
                }
            }
        }
        let mut t = 0;
        self.tentative.retain(|_| {
            let keep = !done.contains(&t);
            t += 1;
            keep
        });
        for tr in &mut self.tentative {
            tr.age += 1;
        }
        self.tentative.retain(|tr| !(tr.age >= cn && tr.hits < cm));
        self.tentative.extend(born);
        Ok(())
    }
}

impl Associator for NearestNeighbour {
    fn name(&self) -> &'static str {
        "nn"
    }

    fn step(&mut self, frame: &ObservationFrame) -> Result<FrameOutcome, TrackError> {
        let k = self.begin_frame(frame)?;
        let obs: Vec<Observation> = frame
            .observations
            .iter()
            .map(|o| Observation {
                size: None,
                phi1: None,
                ..*o
            })
            .collect();
        let (best, pairs_gated) = self.nearest(&obs);
        let mut labels = vec![Association::FalseAlarm; obs.len()];
        let innovations = self.update_nearest(&obs, &best, &mut labels)?;
        let mut confirmed = Vec::new();
        if let Some((cm, cn)) = self.confirm {
            self.extend_tentative(k, &obs, &best, (cm, cn), &mut labels, &mut confirmed)?;
        }
        for (j, b) in best.iter().enumerate() {
            if self.confirm.is_none() && b.is_none_or(|b| b.1 > self.new_gamma) {
                let id = self.map.augment(&obs[j])?;
                let key = TrackKey {
                    frame: k,
                    obs: j as u32,
                };
                confirmed.push((key, id));
                labels[j] = Association::Target(id);
            }
        }
        let v = self.map.vehicle();
        let diagnostics = Diagnostics {
            hypotheses: 1,
            gate_pairs: pairs_gated,
            ..Default::default()
        };
        Ok(FrameOutcome {
            frame: k,
            labels: labels.clone(),
            committed: vec![CommittedFrame {
                frame: k,
                t: frame.t,
                labels,
                rejected: Vec::new(),
                held: Vec::new(),
                vehicle: [v[0], v[1], v[2], v[3], v[4], v[5]],
                P_vv: self.map.P_vv(),
                targets: self.map.n_targets(),
            }],
            confirmed,
            deleted: Vec::new(),
            innovations,
            merged: Vec::new(),
            retro: Vec::new(),
            diagnostics,
        })
    }

    fn flush(&mut self) -> Result<FrameOutcome, TrackError> {
        Ok(FrameOutcome {
            frame: self.frame.saturating_sub(1),
            labels: Vec::new(),
            committed: Vec::new(),
            confirmed: Vec::new(),
            deleted: Vec::new(),
            innovations: Vec::new(),
            merged: Vec::new(),
            retro: Vec::new(),
            diagnostics: Diagnostics::default(),
        })
    }

    fn map(&self) -> &StochasticMap {
        &self.map
    }
    fn committed_map(&self) -> &StochasticMap {
        &self.map
    }
    fn params(&self) -> &TrackerParams {
        &self.params
    }
}

/// Result of [`run_known_associations`].
#[derive(Debug, Clone)]
pub struct KnownRun {
    /// The stochastic map after the last frame.
    pub map: StochasticMap,
    /// True landmark index → map target.
    pub id_of: HashMap<usize, TargetId>,
    /// Pose `[x, y, ψ]` after each frame.
    pub poses: Vec<[f64; 3]>,
}

/// The same EKF given the true associations: per frame, predict (odometry or constant
/// velocity), update with every observation whose true landmark is mapped (one stacked
/// update; a landmark seen twice in a frame uses its first observation), then add the
/// landmarks seen for the first time. Clutter (`None` labels) is ignored.
pub fn run_known_associations(
    mut map: StochasticMap,
    frames: &[ObservationFrame],
    labels: &[Vec<Option<usize>>],
) -> Result<KnownRun, TrackError> {
    let mut id_of: HashMap<usize, TargetId> = HashMap::new();
    let mut poses = Vec::with_capacity(frames.len());
    let mut last_t: Option<f64> = None;
    for (k, f) in frames.iter().enumerate() {
        f.validate()?;
        let dt = last_t.map_or(0.0, |p| f.t - p);
        if dt < 0.0 {
            return Err(TrackError::TimeOrder {
                frame: k as u64,
                t: f.t,
                previous: last_t.unwrap_or(0.0),
            });
        }
        last_t = Some(f.t);
        if let Some(o) = &f.odometry {
            map.predict_odometry_over(o, dt)?;
        } else {
            map.predict(dt)?;
        }
        let lab = labels.get(k).map(|v| v.as_slice()).unwrap_or(&[]);
        let mut batch = Vec::new();
        let mut fresh = Vec::new();
        for (j, z) in f.observations.iter().enumerate() {
            let Some(Some(t)) = lab.get(j) else { continue };
            let z = Observation {
                size: None,
                phi1: None,
                ..*z
            };
            match id_of.get(t) {
                Some(&id) => {
                    if !batch.iter().any(|(i, _)| *i == id) {
                        batch.push((id, z));
                    }
                }
                None => {
                    if !fresh.iter().any(|(i, _)| i == t) {
                        fresh.push((*t, z));
                    }
                }
            }
        }
        map.update_batch(&batch)?;
        for (t, z) in fresh {
            let id = map.augment(&z)?;
            id_of.insert(t, id);
        }
        let (p, _) = map.pose();
        poses.push([p[0], p[1], p[2]]);
    }
    Ok(KnownRun { map, id_of, poses })
}
