//! Data association for the stochastic map: Reid's Multiple Hypothesis Tracking
//! ([`Mht`]) and a global-nearest-neighbour associator ([`Gnn`]) behind one trait,
//! [`Associator`]; χ² gates ([`gate`]), k-best assignment ([`murty`]) and the evaluation
//! metrics NEES, NIS and OSPA ([`metrics`]).
//!
//! # How an associator is used
//! ```
//! use vigil::slam::{MapParams, Observation, ObservationFrame, StochasticMap};
//! use vigil::track::{Associator, Mht, TrackerParams};
//! use nalgebra::{Matrix6, Vector6};
//!
//! let map = StochasticMap::new(MapParams::default(), Vector6::zeros(),
//!                              Matrix6::identity() * 1e-4).unwrap();
//! let mut mht = Mht::new(map, TrackerParams::default()).unwrap();
//! for k in 0..6 {
//!     let frame = ObservationFrame::new(2.0 * k as f64,
//!         vec![Observation::xy(3.0, 1.0), Observation::xy(2.5, -1.0)]);
//!     let out = mht.step(&frame).unwrap();   // predict, associate, update, augment
//!     assert_eq!(out.labels.len(), 2);      // one Association per observation
//! }
//! mht.flush().unwrap();                     // commit the frames still pending
//! assert_eq!(mht.map().n_targets(), 2);     // both returns became map targets
//! ```
//!
//! # Why the associator drives the map
//! Reid's point is to defer decisions: the assignment of frame `k` is final only after
//! `N` further frames (N-scan pruning). The map is a single EKF, so an associator owns two
//! copies of it: the **committed map** (all decisions final up to frame `k − N`) and the
//! **current map** (committed map + the frames of the window replayed with the labels of the
//! currently most probable hypothesis). A frame step therefore predicts, associates,
//! updates, augments and deletes; the caller only feeds frames. The current map is
//! advanced incrementally while the best hypothesis extends the previous one, and replayed
//! from the committed map (at most `N` frame updates) when the best hypothesis switches
//! branch, or when a commit confirmed or deleted a target.
//!
//! New targets: an observation labelled [`Association::NewTarget`] starts a *tentative
//! track* (held by the hypotheses, not in the map). When the frame in which such a track
//! has its `M`-th detection within its first `N_c` frames is committed, the track is
//! confirmed: the committed map is augmented with that frame's observation (the vehicle
//! state of the committed map is exactly the one of that frame, so `G_v`, `G_z` are
//! evaluated at the right point) and the window is replayed so its later detections update
//! it. Tracks that cannot reach `M` detections are dropped. With
//! [`TrackerParams::confirm_early`] a track is confirmed already when its first detection is
//! committed, if the best hypothesis's later window frames hold the rest of the `M`, so its
//! first return reaches the map too. A confirmed target that is in the field of view but
//! undetected in `delete_misses` consecutive committed frames is removed from the map.
//!
//! Revisits: with [`TrackerParams::revisit_frames`] a return labelled with a target that no
//! fused return has updated for that many frames is kept out of the map (replays included)
//! until another return of the target in the window corroborates it; uncorroborated, it is
//! committed as a false alarm and listed in [`CommittedFrame::held`].
#![allow(non_snake_case)]

pub mod coverage;
pub mod gate;
pub mod gnn;
pub mod jcbb;
pub mod landmark_sim;
pub mod loop_closure;
pub mod metrics;
pub mod mht;
pub mod murty;
pub mod nn;
pub mod odometry;
pub mod scenario;
pub mod scoring;

pub use gate::Gate;
pub use gnn::Gnn;
pub use mht::Mht;
pub use nn::NearestNeighbour;

use crate::slam::{FieldOfView, Innovation, ObservationFrame, SlamError, StochasticMap, TargetId};

/// Errors of the trackers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// The map rejected a step (non-finite input, covariance not PD, …). The map's message
    /// is part of this one, not a separate cause (no `source`), so it is printed once.
    #[error("stochastic map: {0}")]
    Map(SlamError),
    /// Frame times must not decrease.
    #[error("frame {frame}: time {t} s is before the previous frame's {previous} s")]
    TimeOrder {
        /// Index of the offending frame.
        frame: u64,
        /// Its time (s).
        t: f64,
        /// The previous frame's time (s).
        previous: f64,
    },
    /// A parameter is out of range.
    #[error("invalid tracker parameter {name} = {value}")]
    InvalidParameter {
        /// Name of the parameter.
        name: String,
        /// The rejected value.
        value: f64,
    },
}

impl From<SlamError> for TrackError {
    fn from(e: SlamError) -> Self {
        TrackError::Map(e)
    }
}

/// Key of a tentative track: the frame and observation index that started it. Stable
/// across hypotheses (every hypothesis that labels that observation a new target refers
/// to the same track).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TrackKey {
    /// Frame index (0-based) of the observation that started the track.
    pub frame: u64,
    /// Observation index within that frame.
    pub obs: u32,
}

/// Origin of one observation under the most probable hypothesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Association {
    /// Return of confirmed map target `id` (the map is updated with it).
    Target(TargetId),
    /// Return of a tentative track not yet in the map.
    Tentative(TrackKey),
    /// A new target: starts the tentative track with this key.
    NewTarget(TrackKey),
    /// Clutter.
    FalseAlarm,
}

/// The final labels of one frame (after N-scan commitment).
#[derive(Debug, Clone, PartialEq)]
pub struct CommittedFrame {
    /// Frame index (0-based, in the order frames were fed).
    pub frame: u64,
    /// Frame time (s).
    pub t: f64,
    /// One label per observation of that frame. A `Tentative`/`NewTarget` whose track was
    /// confirmed later is reported as `Target(id)`; a pair refused by the gate when the
    /// frame was last applied to the map is reported as `FalseAlarm` (and in `rejected`).
    pub labels: Vec<Association>,
    /// Map updates of this frame that the gate refused when the frame was applied to the
    /// map for the last time (replay after a confirmation, deletion or branch switch).
    pub rejected: Vec<Rejection>,
    /// Revisits held back from the map `(observation, target)`: returns labelled with a
    /// target not updated for [`TrackerParams::revisit_frames`] frames that no second
    /// consistent return corroborated within the N-scan window (reported as `FalseAlarm`).
    pub held: Vec<(usize, TargetId)>,
    /// Vehicle state `[x, y, ψ, ẋ, ẏ, ψ̇]` and covariance right after this frame, with the
    /// final decisions through this frame (the committed map), and its target count.
    pub vehicle: [f64; 6],
    /// Vehicle covariance (6×6, same order as `vehicle`).
    pub P_vv: nalgebra::Matrix6<f64>,
    /// Number of targets in the committed map.
    pub targets: usize,
}

/// A labelled map update that the χ² gate refused (it was not fused).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejection {
    /// Observation index in its frame.
    pub obs: usize,
    /// The map target it was labelled with.
    pub target: TargetId,
    /// Its NIS against the map at the time it was applied (∞ if `S` was not PD).
    pub nis: f64,
}

/// Per-frame counters.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Diagnostics {
    /// Live hypotheses summed over all clusters after pruning.
    pub hypotheses: usize,
    /// Clusters formed this frame (connected components of the gate graph that contain at
    /// least one observation or tentative track).
    pub clusters: usize,
    /// Clusters of this frame that hold two or more targets — confirmed targets plus
    /// earlier clusters (which carry tentative tracks) — joined by shared observations:
    /// Reid's superclusters.
    pub superclusters: usize,
    /// Largest hypothesis count of one cluster before truncation to `max_hypotheses`.
    pub max_cluster_candidates: usize,
    /// Observation–target pairs inside the gate.
    pub gate_pairs: usize,
    /// Confirmed targets predicted inside the field of view.
    pub targets_in_view: usize,
    /// Tentative tracks over all hypotheses.
    pub tentative_tracks: usize,
    /// Whether the current map was replayed from the committed map this frame.
    pub replayed: bool,
    /// Whether the vehicle pose was moved by a re-localisation this frame (a jump the
    /// motion model did not make; see `track::loop_closure::Relocaliser`).
    pub relocalised: bool,
    /// Sum over clusters of the best hypothesis's log-probability relative to the
    /// cluster's all-clutter hypothesis (eq. 13 in log space, normalised).
    pub best_log_score: f64,
}

/// Result of one frame step.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameOutcome {
    /// Index of this frame.
    pub frame: u64,
    /// One label per observation, from the most probable hypothesis (provisional while
    /// `n_scan > 0`: see `committed`).
    pub labels: Vec<Association>,
    /// Frames whose decisions became final in this step (oldest first; at most one per
    /// step except after `flush`).
    pub committed: Vec<CommittedFrame>,
    /// Tracks that entered the map in this step.
    pub confirmed: Vec<(TrackKey, TargetId)>,
    /// Map targets deleted in this step.
    pub deleted: Vec<TargetId>,
    /// Prior innovations of this frame's observations against map targets, as used in the
    /// current-map update: `(observation index, target, innovation)`. NIS = `ν S⁻¹ ν`.
    pub innovations: Vec<(usize, TargetId, Innovation)>,
    /// Map targets fused into others in this step (loop closure), `(removed, kept)`:
    /// labels of earlier frames that name `removed` now stand for `kept`.
    pub merged: Vec<(TargetId, TargetId)>,
    /// Returns of earlier committed frames, reported there as false alarms, that a target
    /// confirmed in this step took as its earlier sightings and fused
    /// ([`TrackerParams::retro_frames`]): `(frame, observation, target)`. Their committed
    /// label is now `Target(target)`.
    pub retro: Vec<(u64, usize, TargetId)>,
    /// Per-frame counters of this step.
    pub diagnostics: Diagnostics,
}

/// Parameters shared by [`Mht`] and [`Gnn`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackerParams {
    /// Probability of detection `P_D` of a target in the field of view.
    pub p_d: f64,
    /// False-target density `β_FT` (expected false returns per unit measurement volume:
    /// per m² for position-only observations, per m²·(feature range) with features).
    pub beta_ft: f64,
    /// New-target density `β_NT`, same units.
    pub beta_nt: f64,
    /// Gate probability: `γ` is the χ² quantile of this probability with the
    /// observation's dimension (eq. 14).
    pub gate_probability: f64,
    /// Hypotheses kept per (super)cluster, and the `k` of Murty's k-best per parent.
    pub max_hypotheses: usize,
    /// N-scan window: decisions become final `n_scan` frames later (0 = immediately).
    pub n_scan: usize,
    /// Confirmation: `confirm_m` detections within the first `confirm_n` frames of a
    /// tentative track.
    pub confirm_m: usize,
    /// Window (frames) of the M-of-N confirmation, see `confirm_m`.
    pub confirm_n: usize,
    /// Delete a confirmed target after this many consecutive in-view misses (0 = never).
    pub delete_misses: usize,
    /// Default field of view (frames may carry their own). `None`: everything in view.
    pub fov: Option<FieldOfView>,
    /// Ranges of size (m²) and φ1 over which false and new targets are spread uniformly;
    /// the densities are divided by these for each feature an observation carries.
    pub feature_range: [f64; 2],
    /// Use size and φ1 (when present) in gating and likelihoods.
    pub use_features: bool,
    /// P_D at the far end of the field of view (`fov.range_max`): the probability of
    /// detection falls linearly in range from `p_d` at the vehicle to this value (as a
    /// real sensor's does); `None`: `p_d` everywhere. Needs a field of view (the frame's or
    /// `fov`).
    #[serde(default)]
    pub p_d_far: Option<f64>,
    /// Weight P_D by the probability that the target lies inside the field of view, given
    /// the covariance of its predicted position ([`FieldOfView::probability_inside`]): a
    /// target predicted near the sector's edge may truly be outside it when the pose is
    /// uncertain, so its miss is weaker evidence. Acts on the miss terms only (a return
    /// that matched the target shows it was in view), for confirmed targets and tentative
    /// tracks alike; every target near the frame then carries a miss term, its weight
    /// falling to 0 outside the sector. Off: a target is in view iff its predicted
    /// position is.
    #[serde(default)]
    pub view_probability: bool,
    /// Revisit corroboration (MHT, `n_scan` ≥ 1; 0 = off): a return labelled with a
    /// confirmed target whose latest fused return is at least this many frames old is
    /// fused only when another return of that target in the N-scan window lies within the
    /// 99 % χ² of their noise of it (world frame). After a long absence the target's gate
    /// is wide and the filter may be over-confident, so a single clutter return inside it
    /// can pull the vehicle by metres; two consistent returns re-acquire it. An
    /// uncorroborated pairing is reported in [`CommittedFrame::held`] and as a false alarm.
    #[serde(default)]
    pub revisit_frames: usize,
    /// M-of-N confirmation at the track's first committed detection when the best
    /// hypothesis's later window frames already hold the rest (MHT with `n_scan` ≥ 1):
    /// the map target then starts from its first return, with the vehicle pose of that
    /// frame, and every detection is fused. Off: it starts from the `M`-th detection and
    /// the earlier ones never reach the map.
    #[serde(default)]
    pub confirm_early: bool,
    /// Density of landmarks not yet detected (per m², per m²·feature range with features)
    /// where the sensor has not looked lately; 0 = off. A return's new-target density is
    /// then `β_NT + P_D ρ Π (1 − P_D,i)` over the last [`UNDETECTED_FRAMES`] frames whose
    /// field of view held its position: the Poisson intensity of undetected targets of
    /// PMBM filters. Where the field of view has just swept in (the far edge, as the
    /// vehicle advances) a lone first return is then more likely a new landmark than
    /// clutter; where the sensor has looked for a few frames it falls back to `β_NT`.
    /// Without a field of view every frame looks everywhere, so the intensity is spent
    /// after the first few frames.
    #[serde(default)]
    pub undetected_density: f64,
    /// Retrodiction of first sightings (frames; 0 = off): when a track is confirmed as a
    /// new map target, the false-alarm returns of the committed frames up to this many
    /// frames before its first detection are re-expressed in the confirming frame's
    /// vehicle frame by composing the odometry steps in between (the committed poses'
    /// difference where a frame has no odometry), the steps' summed covariance added to
    /// their `R` isotropically; the nearest one per frame inside the target's gate
    /// is fused into it and relabelled ([`FrameOutcome::retro`]). A landmark's lone
    /// first return is likelier clutter than a birth, and when its next return comes
    /// after that frame is committed the track starts without it.
    #[serde(default)]
    pub retro_frames: usize,
}

/// Frames of pose history behind [`TrackerParams::undetected_density`]: at P_D 0.5 a
/// position looked at for all of them keeps 2⁻²⁰ of the density.
pub const UNDETECTED_FRAMES: usize = 20;

impl Default for TrackerParams {
    fn default() -> Self {
        TrackerParams {
            p_d: 0.9,
            beta_ft: 0.05,
            beta_nt: 0.01,
            gate_probability: 0.99,
            max_hypotheses: 10,
            n_scan: 3,
            confirm_m: 2,
            confirm_n: 3,
            delete_misses: 5,
            fov: None,
            feature_range: [2.0, 1.0],
            use_features: true,
            p_d_far: None,
            view_probability: false,
            revisit_frames: 0,
            confirm_early: false,
            undetected_density: 0.0,
            retro_frames: 0,
        }
    }
}

impl TrackerParams {
    /// Densities from expected counts per frame over a surveillance volume `V`
    /// (m² of the sonar sector): `β = λ / V` (Poisson counts, the Reid form of eq. 13).
    pub fn with_counts(mut self, false_per_frame: f64, new_per_frame: f64, V: f64) -> Self {
        self.beta_ft = false_per_frame / V;
        self.beta_nt = new_per_frame / V;
        self
    }

    /// P_D of a target predicted at `z` (sensor frame, m) in the field of view `fov` (the
    /// frame's, else `self.fov`): `p_d`, or with `p_d_far`, linear in range from `p_d` at 0
    /// to `p_d_far` at `range_max`.
    pub fn p_d_at(&self, z: &nalgebra::Vector2<f64>, fov: Option<&FieldOfView>) -> f64 {
        match (self.p_d_far, fov.or(self.fov.as_ref())) {
            (Some(far), Some(f)) if f.range_max > 0.0 => {
                let t = (z.norm() / f.range_max).clamp(0.0, 1.0);
                self.p_d + (far - self.p_d) * t
            }
            _ => self.p_d,
        }
    }

    /// P_D for the miss term of a target predicted at `z` with position covariance `A`:
    /// [`p_d_at`](Self::p_d_at), times the probability of lying inside the field of view
    /// with [`view_probability`](Self::view_probability) (1 without a field of view).
    pub fn p_d_miss(
        &self,
        z: &nalgebra::Vector2<f64>,
        A: &nalgebra::Matrix2<f64>,
        fov: Option<&FieldOfView>,
    ) -> f64 {
        let fov = fov.or(self.fov.as_ref());
        let p = self.p_d_at(z, fov);
        match (self.view_probability, fov) {
            (true, Some(f)) => p * f.probability_inside(z, A),
            _ => p,
        }
    }

    /// Check ranges; names the offending field.
    pub fn validate(&self) -> Result<(), TrackError> {
        let bad = |name: &str, value: f64| {
            Err(TrackError::InvalidParameter {
                name: name.into(),
                value,
            })
        };
        if !(self.p_d > 0.0 && self.p_d <= 1.0) {
            return bad("p_d", self.p_d);
        }
        if let Some(v) = self.p_d_far {
            if !(v > 0.0 && v <= 1.0) {
                return bad("p_d_far", v);
            }
        }
        if self.n_scan == 0 && self.revisit_frames > 0 {
            // corroboration looks for the second return in the N-scan window
            return bad("revisit_frames", self.revisit_frames as f64);
        }
        if self.n_scan == 0 && self.confirm_early {
            return bad("confirm_early", 1.0);
        }
        if !(self.beta_ft > 0.0 && self.beta_ft.is_finite()) {
            return bad("beta_ft", self.beta_ft);
        }
        if !(self.beta_nt > 0.0 && self.beta_nt.is_finite()) {
            return bad("beta_nt", self.beta_nt);
        }
        if !(self.undetected_density >= 0.0 && self.undetected_density.is_finite()) {
            return bad("undetected_density", self.undetected_density);
        }
        if !(self.gate_probability > 0.0 && self.gate_probability < 1.0) {
            return bad("gate_probability", self.gate_probability);
        }
        if self.max_hypotheses == 0 {
            return bad("max_hypotheses", 0.0);
        }
        if self.confirm_m == 0 || self.confirm_m > self.confirm_n {
            return bad("confirm_m", self.confirm_m as f64);
        }
        for (k, r) in self.feature_range.iter().enumerate() {
            if !(*r > 0.0 && r.is_finite()) {
                return bad(&format!("feature_range[{k}]"), *r);
            }
        }
        Ok(())
    }
}

/// A data-association back end that drives a [`StochasticMap`] frame by frame.
pub trait Associator {
    /// Short name ("mht", "gnn").
    fn name(&self) -> &'static str;
    /// Process one frame: predict the map to `frame.t` (constant velocity, or the frame's
    /// odometry), apply its dead reckoning, associate its observations, update and augment
    /// the map, prune. Errors leave the associator usable only if they are input errors
    /// (`TimeOrder`, non-finite numbers); a covariance failure is fatal for the run.
    fn step(&mut self, frame: &ObservationFrame) -> Result<FrameOutcome, TrackError>;
    /// Commit every pending frame (end of a run). Returns the frames committed.
    fn flush(&mut self) -> Result<FrameOutcome, TrackError>;
    /// Current estimate: decisions of the most probable hypothesis through the last frame.
    fn map(&self) -> &StochasticMap;
    /// Map with only final decisions (up to `n_scan` frames behind).
    fn committed_map(&self) -> &StochasticMap;
    /// Parameters in use.
    fn params(&self) -> &TrackerParams;
}

/// The optional behaviours of the MHT and GNN, set in one place for every caller (the CML
/// pipeline and the landmark runs): each `None` leaves the associator's default (off).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AssociatorOptions {
    /// JCBB node budget per frame ([`Mht::with_jcbb`]).
    pub jcbb: Option<usize>,
    /// New-track exclusion probability ([`Mht::with_new_track_exclusion`]).
    pub new_track_exclusion: Option<f64>,
    /// Duplicate-merge probability ([`Mht::with_duplicate_merge`]).
    pub duplicate_merge: Option<f64>,
    /// Score-based confirmation ([`Mht::with_score_confirmation`]).
    pub score_confirmation: Option<mht::ScoreConfirmation>,
    /// Loop closure and re-localisation ([`Mht::with_loop_closure`]).
    pub loop_closure: Option<loop_closure::LoopClosureParams>,
}

impl AssociatorOptions {
    /// An MHT on `map` with `params` and these options.
    pub fn mht(&self, map: StochasticMap, params: TrackerParams) -> Result<Mht, TrackError> {
        let mut m = Mht::new(map, params)?;
        if let Some(e) = self.new_track_exclusion {
            m = m.with_new_track_exclusion(e);
        }
        if let Some(e) = self.duplicate_merge {
            m = m.with_duplicate_merge(e);
        }
        if let Some(s) = self.score_confirmation {
            m = m.with_score_confirmation(s);
        }
        if let Some(l) = self.loop_closure {
            m = m.with_loop_closure(l);
        }
        if let Some(n) = self.jcbb {
            m = m.with_jcbb(n);
        }
        Ok(m)
    }

    /// A GNN on `map` with `params` and these options.
    pub fn gnn(&self, map: StochasticMap, params: TrackerParams) -> Result<Gnn, TrackError> {
        let mut g = Gnn::new(map, params)?;
        if let Some(e) = self.new_track_exclusion {
            g = g.with_new_track_exclusion(e);
        }
        if let Some(e) = self.duplicate_merge {
            g = g.with_duplicate_merge(e);
        }
        if let Some(s) = self.score_confirmation {
            g = g.with_score_confirmation(s);
        }
        if let Some(l) = self.loop_closure {
            g = g.with_loop_closure(l);
        }
        if let Some(n) = self.jcbb {
            g = g.with_jcbb(n);
        }
        Ok(g)
    }
}

/// The target `id` stands for after loop-closure merges `removed → kept` (merges chain: a
/// kept target may be merged later; bounded by the number of merges).
pub fn resolve_merged(
    aliases: &std::collections::HashMap<TargetId, TargetId>,
    mut id: TargetId,
) -> TargetId {
    for _ in 0..=aliases.len() {
        match aliases.get(&id) {
            Some(&k) => id = k,
            None => break,
        }
    }
    id
}

#[cfg(test)]
mod p_d_tests {
    use super::TrackerParams;
    use crate::slam::FieldOfView;
    use nalgebra::Vector2;

    /// `p_d_far` makes P_D fall linearly in range to the far end of the field of view
    /// (clamped beyond it); without it, or without a field of view, P_D is `p_d`.
    #[test]
    fn p_d_falls_linearly_with_range_to_p_d_far() {
        let fov = FieldOfView::sector(0.0, 30.0, 180.0);
        let p = TrackerParams {
            p_d: 0.9,
            p_d_far: Some(0.6),
            fov: Some(fov),
            ..Default::default()
        };
        let at = |x: f64, y: f64| p.p_d_at(&Vector2::new(x, y), None);
        assert!((at(0.0, 0.0) - 0.9).abs() < 1e-12);
        assert!((at(15.0, 0.0) - 0.75).abs() < 1e-12);
        assert!((at(0.0, -30.0) - 0.6).abs() < 1e-12);
        assert!((at(40.0, 0.0) - 0.6).abs() < 1e-12);
        let flat = TrackerParams { p_d_far: None, ..p };
        assert_eq!(flat.p_d_at(&Vector2::new(20.0, 0.0), None), 0.9);
        let no_fov = TrackerParams { fov: None, ..p };
        assert_eq!(no_fov.p_d_at(&Vector2::new(20.0, 0.0), None), 0.9);
        // the frame's field of view wins over the parameters'
        let near = FieldOfView::sector(0.0, 20.0, 180.0);
        assert!((no_fov.p_d_at(&Vector2::new(10.0, 0.0), Some(&near)) - 0.75).abs() < 1e-12);
        assert!((p.p_d_at(&Vector2::new(10.0, 0.0), Some(&near)) - 0.75).abs() < 1e-12);
        assert!(p.validate().is_ok());
        for bad in [0.0, 1.5, f64::NAN] {
            let e = TrackerParams {
                p_d_far: Some(bad),
                ..p
            }
            .validate();
            assert!(format!("{e:?}").contains("p_d_far"), "{bad}: {e:?}");
        }
    }

    /// `FieldOfView::probability_inside` against the closed forms, and `p_d_miss`: P_D
    /// times that probability with `view_probability`, P_D alone without.
    #[test]
    fn view_probability_weights_the_miss_p_d_by_the_chance_of_being_in_view() {
        use nalgebra::Matrix2;
        let half = std::f64::consts::FRAC_PI_4;
        let fov = FieldOfView::sector(2.0, 30.0, 2.0 * half);
        let tiny = Matrix2::identity() * 1e-12;
        // deep inside, and outside, with a negligible covariance: the indicator
        assert!((fov.probability_inside(&Vector2::new(15.0, 0.0), &tiny) - 1.0).abs() < 1e-9);
        assert!(fov.probability_inside(&Vector2::new(31.0, 0.0), &tiny) < 1e-9);
        assert!(fov.probability_inside(&Vector2::new(0.5, 0.0), &tiny) < 1e-9);
        assert_eq!(
            fov.probability_inside(&Vector2::new(15.0, 0.0), &Matrix2::zeros()),
            1.0
        );
        assert_eq!(
            fov.probability_inside(&Vector2::new(40.0, 0.0), &Matrix2::zeros()),
            0.0
        );
        // on the far edge: one half; 1σ inside: Φ(1); the range σ is the radial one only
        let A = Matrix2::new(4.0, 0.0, 0.0, 100.0); // σ_x = 2 (radial here), σ_y = 10
        let phi1 = 0.841_344_746_068_542_9;
        // bearing factor at range r: σ_θ = 10 / r rad against ±π/4
        let pb = |r: f64| {
            let sb = 10.0 / r;
            1.0 - statrs::function::erf::erfc(half / sb / std::f64::consts::SQRT_2)
        };
        let p = fov.probability_inside(&Vector2::new(30.0, 0.0), &A);
        assert!((p - 0.5 * pb(30.0)).abs() < 1e-6, "{p}");
        let p = fov.probability_inside(&Vector2::new(28.0, 0.0), &A);
        assert!(
            (p - phi1 * pb(28.0)).abs() < 1e-6,
            "{p} vs {}",
            phi1 * pb(28.0)
        );
        // on the bearing edge with a small covariance: one half
        let on_edge = Vector2::new(15.0 * half.cos(), 15.0 * half.sin());
        let small = Matrix2::identity() * 1e-4;
        assert!((fov.probability_inside(&on_edge, &small) - 0.5).abs() < 1e-3);
        // a full circle has no bearing factor
        let all = FieldOfView::sector(0.0, 30.0, 2.0 * std::f64::consts::PI);
        let behind = Vector2::new(-15.0, 0.0);
        assert!((all.probability_inside(&behind, &A) - 1.0).abs() < 1e-9);
        // p_d_miss
        let mut tp = TrackerParams {
            p_d: 0.8,
            fov: Some(fov),
            ..Default::default()
        };
        let z = Vector2::new(30.0, 0.0);
        assert_eq!(tp.p_d_miss(&z, &A, None), 0.8);
        tp.view_probability = true;
        assert!((tp.p_d_miss(&z, &A, None) - 0.8 * 0.5 * pb(30.0)).abs() < 1e-6);
        // the frame's field of view first; none at all: P_D
        let wide = FieldOfView::sector(0.0, 100.0, 2.0 * half);
        assert!((tp.p_d_miss(&z, &A, Some(&wide)) - 0.8 * pb(30.0)).abs() < 1e-6);
        tp.fov = None;
        assert_eq!(tp.p_d_miss(&z, &A, None), 0.8);
    }
}
