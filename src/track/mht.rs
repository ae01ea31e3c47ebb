//! Reid's Multiple Hypothesis Tracking in the stochastic map (SPEC 1.3, paper §3.2, §4.3).
//!
//! # Hypotheses, clusters, superclusters
//! Every observation is a return of a confirmed map target, of a tentative track, a new
//! target or a false alarm. Observations and targets linked by χ² gates form a cluster;
//! an observation (or a tentative track) in the gates of two earlier clusters merges them
//! into a supercluster, whose hypothesis set is the product of theirs (truncated to the
//! `max_hypotheses` best). Hypotheses are formed per cluster, independently.
//!
//! Each cluster hypothesis carries its cumulative log-probability, its tentative tracks
//! (world position and features with covariance, detections, age) and its labels for the
//! frames of the N-scan window. A new frame extends each parent hypothesis by the
//! `max_hypotheses` best assignments of the cluster's observations (Murty's k-best on the
//! cost matrix below), and the children are ranked and truncated. The score is eq. 13 in
//! log space, Reid's Poisson form:
//!
//! ```text
//! ln P(Θᵏ) = ln P(Θᵏ⁻¹) + Σ_FA ln β_FT + Σ_new ln β_NT
//!          + Σ_assigned [ln P_D + ln N(ν; 0, S)] + Σ_missed-in-view ln(1 − P_D)   (+ const)
//! ```
//! Cost matrix of a cluster with `m` observations, `T` targets (confirmed + the parent's
//! tentative tracks): `m × (T + 2m)`; column `t`: `−ln P_D − ln N(ν;0,S) + ln(1 − P_D)`
//! for in-view targets inside the gate (`+∞` outside); columns `T + j` (new) and
//! `T + m + j` (false alarm) only on the diagonal, `−ln β_NT`, `−ln β_FT`. Densities are
//! divided by `feature_range` for every feature the observation carries.
//!
//! # Pruning and bounded cost
//! * k-best: at most `max_hypotheses` children per parent and per cluster;
//! * ratio pruning: hypotheses less probable than `min_ratio ×` the best are dropped;
//! * N-scan: when a frame leaves the window (`n_scan` frames later), every hypothesis
//!   that disagrees with the best one on that frame is dropped and its labels become final;
//! * a cluster left with one hypothesis is dissolved (its tracks become singleton
//!   clusters), so clusters stay local.
//!
//! Per frame the work is `O(G · K · k · c³)` for `G` clusters of at most `c` observations +
//! targets, plus the EKF update `O(n² m)` — polynomial in the number of targets.
//!
//! # Delayed decisions and the map
//! See [the module docs of `track`](super): committed map + window replay. The likelihoods
//! of a new frame are computed against the current map (the best hypothesis's map) for
//! every hypothesis, the usual single-map approximation of MHT-SLAM; tentative tracks use
//! their own hypothesis-specific estimates.
#![allow(non_snake_case)]

use super::gate::Gate;
use super::loop_closure::{
    LoopCloser, LoopClosureParams, RelocStep, RelocalisationParams, Relocaliser, RigidMotion,
};
use super::murty::{murty, CostMatrix};
use super::{
    Association, Associator, CommittedFrame, Diagnostics, FrameOutcome, Rejection, TrackError,
    TrackKey, TrackerParams,
};
use crate::slam::{
    FieldOfView, Innovation, Observation, ObservationFrame, StochasticMap, TargetId,
};
use nalgebra::{Matrix2, Matrix3, Matrix4, Vector2};
use std::collections::{HashMap, VecDeque};

/// A tentative track: a possible new target not yet in the map.
#[derive(Debug, Clone, PartialEq)]
struct Track {
    key: TrackKey,
    p: Vector2<f64>,
    Pp: Matrix2<f64>,
    f: Vector2<f64>,
    Pf: Matrix2<f64>,
    /// Detections and age (frames since birth, birth included) along this hypothesis.
    hits: usize,
    age: usize,
    /// The same counted over committed frames only.
    c_hits: usize,
    c_age: usize,
    /// Track score (log-likelihood ratio, Reid) along this hypothesis, over committed
    /// frames, and the increments of the frames not yet committed (oldest first); only
    /// kept with [`ScoreConfirmation`].
    llr: f64,
    c_llr: f64,
    /// Highest score so far (along this hypothesis / over committed frames).
    peak: f64,
    c_peak: f64,
    pending: VecDeque<f64>,
}

/// Score-based (sequential log-likelihood-ratio) track confirmation, the rule of modern
/// MHT (Reid 1979; Blackman & Popoli 1999, §6.2) in place of M-of-N: a tentative track's
/// score starts at `ln(β_NT / β_FT)`, gains `ln(P_D N(ν; 0, S) / β_FT)` per detection and
/// `ln(1 − P_D)` per in-view miss; over committed frames it is confirmed (on a detection)
/// once the score reaches `confirm_llr`, and dropped when it falls `|delete_llr|` below
/// its highest value so far (the score-drop rule: the birth score is negative in clutter,
/// so an absolute lower threshold would drop every track at birth) or when the track is
/// `max_age` committed frames old unconfirmed. Wald's thresholds for false-confirmation
/// probability α and false-deletion probability β are `ln((1 − β)/α)` and `ln(β/(1 − α))`
/// ([`ScoreConfirmation::wald`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreConfirmation {
    /// Confirmation threshold on the track score (log-likelihood ratio, nats).
    pub confirm_llr: f64,
    /// Deletion threshold: a track is dropped once its score falls `|delete_llr|` nats
    /// below its highest value so far (negative, as Wald's `ln(β/(1 − α))`).
    pub delete_llr: f64,
    /// Unconfirmed tracks are dropped at this age (committed frames).
    pub max_age: usize,
}

impl ScoreConfirmation {
    /// Wald's SPRT thresholds for false-confirmation probability `alpha` and
    /// false-deletion probability `beta`, with `max_age` committed frames.
    pub fn wald(alpha: f64, beta: f64, max_age: usize) -> Result<Self, TrackError> {
        for (name, v) in [("score.alpha", alpha), ("score.beta", beta)] {
            if !(v > 0.0 && v < 0.5) {
                return Err(TrackError::InvalidParameter {
                    name: name.into(),
                    value: v,
                });
            }
        }
        if max_age == 0 {
            return Err(TrackError::InvalidParameter {
                name: "score.max_age".into(),
                value: 0.0,
            });
        }
        Ok(ScoreConfirmation {
            confirm_llr: ((1.0 - beta) / alpha).ln(),
            delete_llr: (beta / (1.0 - alpha)).ln(),
            max_age,
        })
    }

    /// Score increment of a detection with gate log-likelihood `ll` (`None` cannot occur
    /// for an assigned pair; treated as 0).
    fn hit_increment(&self, e: &Engine, ll: Option<f64>, z: &Observation, p_d: f64) -> f64 {
        p_d.ln() + ll.unwrap_or(0.0) - e.log_beta(e.params.beta_ft, z)
    }

    /// Score increment of a miss of a track whose P_D is `p_d` (in view: `ln(1 − P_D)`,
    /// else 0).
    fn miss_increment(&self, in_view: bool, p_d: f64) -> f64 {
        if in_view {
            (1.0 - p_d).max(1e-9).ln()
        } else {
            0.0
        }
    }
}

impl Track {
    fn with_birth_score(mut self, s: Option<f64>) -> Self {
        if let Some(s) = s {
            self.llr = s;
            self.peak = s;
            self.pending.push_back(s);
        }
        self
    }
}

/// One hypothesis of a cluster.
#[derive(Debug, Clone, PartialEq)]
struct Hyp {
    log_p: f64,
    tracks: Vec<Track>,
    /// Labels `(observation index, label)` of this cluster's observations, one entry per
    /// window frame (oldest first).
    hist: VecDeque<Vec<(u32, Association)>>,
}

#[derive(Debug, Clone, PartialEq)]
struct Cluster {
    /// Sorted by `log_p`, best first; the best has `log_p = 0` (normalised).
    hyps: Vec<Hyp>,
}

#[derive(Debug, Clone, PartialEq)]
struct WindowFrame {
    index: u64,
    frame: ObservationFrame,
    dt: f64,
    /// Final labels of observations whose cluster was dissolved.
    settled: Vec<Option<Association>>,
    /// Confirmed targets predicted in the field of view at this frame.
    in_view: Vec<TargetId>,
    /// World position of every observation and its isotropic variance (`tr R / 2`), from
    /// the current map when the frame was stepped: the corroboration test of revisits
    /// ([`TrackerParams::revisit_frames`]).
    world: Vec<([f64; 2], f64)>,
}

/// Which behaviour the shared engine has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Mode {
    Mht,
    Gnn,
}

/// Shared association engine of [`Mht`] and [`Gnn`](super::Gnn).
#[derive(Debug, Clone)]
pub(crate) struct Engine {
    mode: Mode,
    params: TrackerParams,
    /// Hypotheses whose probability relative to the best is below this are dropped.
    min_ratio: f64,
    gate: Gate,
    /// `snaps[w]`: the map after every frame before window frame `w` (so `snaps[0]` is the
    /// committed map); empty when `n_scan = 0`.
    snaps: VecDeque<StochasticMap>,
    /// Retired snapshots, reused to avoid allocating one per frame.
    spare: Vec<StochasticMap>,
    current: StochasticMap,
    window: VecDeque<WindowFrame>,
    clusters: Vec<Cluster>,
    frame_count: u64,
    last_t: Option<f64>,
    key_to_target: HashMap<TrackKey, TargetId>,
    miss_counts: HashMap<TargetId, usize>,
    /// Labels applied to `current` for each window frame.
    applied: Vec<Vec<Association>>,
    /// Pairs the gate refused when each window frame was (last) applied.
    applied_rej: Vec<Vec<Rejection>>,
    /// Observations held back from the map (uncorroborated revisits) when each window
    /// frame was (last) applied.
    applied_held: Vec<Vec<usize>>,
    /// Committed frame of each target's latest fused return (revisit test).
    last_fused: HashMap<TargetId, u64>,
    /// Joint-compatibility (JCBB) check of the confirmed-target pairs: node budget per
    /// frame (`None`: off). See [`super::jcbb`].
    jcbb_nodes: Option<usize>,
    /// χ² quantile (2 dof) inside which an observation of a confirmed target cannot start
    /// a new track (`None`: off). See [`Mht::with_new_track_exclusion`].
    new_exclusion_gamma: Option<f64>,
    /// χ² quantile (2 dof) inside which a track being confirmed is taken for a duplicate of
    /// a confirmed target and merged into it (`None`: off). See [`Mht::with_duplicate_merge`].
    merge_gamma: Option<f64>,
    /// Score-based confirmation (`None`: M-of-N). See [`Mht::with_score_confirmation`].
    score: Option<ScoreConfirmation>,
    /// Loop closure by map matching (`None`: off). See [`Mht::with_loop_closure`].
    closer: Option<LoopCloser>,
    /// Re-localisation after odometry outliers (on with loop closure). See
    /// [`Relocaliser`].
    reloc: Option<Relocaliser>,
    /// Vehicle pose before the latest frame's prediction.
    pre_pose: [f64; 3],
    /// A commit merged targets (the window must be replayed).
    changed_by_merge: bool,
    /// Merges `(removed, kept)` since the last frame outcome.
    merged: Vec<(TargetId, TargetId)>,
    /// Vehicle pose and field of view of the latest frames, newest last
    /// ([`TrackerParams::undetected_density`]).
    looked: VecDeque<([f64; 3], Option<FieldOfView>)>,
    /// Frames older than `looked` holds, per world cell (see [`super::coverage`]).
    coverage: super::coverage::Coverage,
    /// The latest committed frames' false-alarm returns, newest last
    /// ([`TrackerParams::retro_frames`]).
    retro_buf: VecDeque<RetroFrame>,
    /// Retrodicted returns since the last frame outcome.
    retro_out: Vec<(u64, usize, TargetId)>,
}

/// A committed frame as retrodiction needs it: the committed vehicle pose after it, its
/// odometry step (from the frame before), and its returns labelled false alarm.
#[derive(Debug, Clone)]
struct RetroFrame {
    index: u64,
    pose: [f64; 3],
    odo: Option<crate::slam::Odometry>,
    returns: Vec<(usize, Observation)>,
}

/// Reid's MHT (see the module docs).
#[derive(Debug, Clone)]
pub struct Mht {
    engine: Engine,
}

impl Mht {
    /// An MHT driving `map` (usually holding only the vehicle at start).
    pub fn new(map: StochasticMap, params: TrackerParams) -> Result<Self, TrackError> {
        Ok(Mht {
            engine: Engine::new(map, params, Mode::Mht)?,
        })
    }

    /// Set the ratio-pruning threshold (default `1e-3`; 0 disables it).
    pub fn with_min_ratio(mut self, r: f64) -> Self {
        self.engine.min_ratio = r;
        self
    }

    /// Cut each frame's observation–landmark candidates to the jointly compatible
    /// hypothesis found by JCBB (at most `max_nodes` search nodes per frame).
    pub fn with_jcbb(mut self, max_nodes: usize) -> Self {
        self.engine.jcbb_nodes = Some(max_nodes.max(1));
        self
    }

    /// An observation whose Mahalanobis distance to a confirmed target is inside the χ²
    /// quantile of `probability` (position, 2 dof) may be that target's return or clutter,
    /// but never starts a new track (the new-landmark gap of landmark SLAM: a return just
    /// outside a landmark's gate is a heavy-tailed return of it, not a second landmark).
    pub fn with_new_track_exclusion(mut self, probability: f64) -> Self {
        self.engine.set_new_track_exclusion(Some(probability));
        self
    }

    /// A tentative track whose confirming detection lies inside the χ² quantile of
    /// `probability` (position, 2 dof) of a confirmed target is a second track on that
    /// target (two tracks born before either was confirmed): it is merged into the target
    /// (its detections become that target's returns) instead of becoming a duplicate.
    pub fn with_duplicate_merge(mut self, probability: f64) -> Self {
        self.engine.set_duplicate_merge(Some(probability));
        self
    }

    /// Confirm and drop tentative tracks by their score (log-likelihood ratio) instead of
    /// M-of-N (see [`ScoreConfirmation`]).
    pub fn with_score_confirmation(mut self, s: ScoreConfirmation) -> Self {
        self.engine.set_score_confirmation(Some(s));
        self
    }

    /// Close loops by matching the recently confirmed landmarks against the old map (see
    /// [`super::loop_closure`]); matched duplicates are fused into the old landmarks.
    pub fn with_loop_closure(mut self, p: LoopClosureParams) -> Self {
        self.engine.set_loop_closure(Some(p));
        self
    }
}

impl Associator for Mht {
    fn name(&self) -> &'static str {
        "mht"
    }
    fn step(&mut self, frame: &ObservationFrame) -> Result<FrameOutcome, TrackError> {
        self.engine.step(frame)
    }
    fn flush(&mut self) -> Result<FrameOutcome, TrackError> {
        self.engine.flush()
    }
    fn map(&self) -> &StochasticMap {
        &self.engine.current
    }
    fn committed_map(&self) -> &StochasticMap {
        self.engine.committed_map()
    }
    fn params(&self) -> &TrackerParams {
        &self.engine.params
    }
}

/// A candidate target column of a cluster's cost matrix.
#[derive(Debug, Clone, Copy)]
enum Col {
    Confirmed(usize), // index into `cands`
    Tentative(usize), // index into the parent's tracks
}

/// Predicted observation of a confirmed target.
#[derive(Debug, Clone, Copy)]
struct Cand {
    id: TargetId,
    h: Vector2<f64>,
    A: Matrix2<f64>,
    f: Vector2<f64>,
    Pf: Matrix2<f64>,
    in_view: bool,
}

/// A cluster of this frame: observation indices, confirmed candidates, earlier clusters.
type Group = (Vec<usize>, Vec<usize>, Vec<usize>);

/// Gates of one frame, shared by its clusters.
struct FrameGates {
    /// Position and feature noise per observation.
    obs_R: Vec<(Matrix2<f64>, Vector2<f64>)>,
    /// Confirmed targets near the frame.
    cands: Vec<Cand>,
    /// Per observation: `(candidate, log-likelihood, innovation)` inside the gate.
    conf_gate: Vec<Vec<(usize, f64, Innovation)>>,
    /// Per observation: live clusters with a track inside its gate.
    clus_links: Vec<Vec<usize>>,
    /// Per observation: may not start a track (new-track exclusion).
    no_new: Vec<bool>,
    /// Per observation: the new-target density `β_NT` (with the undetected-landmark
    /// intensity where the sensor has not looked, [`TrackerParams::undetected_density`]).
    beta_new: Vec<f64>,
}

/// What the children of a cluster's parents are formed from.
struct ChildContext<'a> {
    k: u64,
    obs: &'a [Observation],
    fov: &'a Option<FieldOfView>,
    g: &'a FrameGates,
    g_obs: &'a [usize],
    g_cands: &'a [usize],
}

/// The cost matrix of one parent and what its children need of it.
struct ParentCosts {
    C: CostMatrix,
    cols: Vec<Col>,
    /// Log-score of the all-missed assignment (in-view miss terms).
    baseline: f64,
    /// Per tentative track of the parent: predicted in view.
    track_view: Vec<bool>,
    /// Per tentative track of the parent: P_D at its predicted position.
    track_pd: Vec<f64>,
    /// Per tentative track of the parent: P_D of its miss term
    /// ([`TrackerParams::p_d_miss`]).
    track_pd_miss: Vec<f64>,
    /// `[row][track]`: gate log-likelihood of the pair (`None` outside the gate).
    track_ll: Vec<Vec<Option<f64>>>,
}

/// Union–find.
struct Dsu(Vec<usize>);
impl Dsu {
    fn new(n: usize) -> Self {
        Dsu((0..n).collect())
    }
    fn find(&mut self, a: usize) -> usize {
        let mut r = a;
        while self.0[r] != r {
            r = self.0[r];
        }
        let mut a = a;
        while self.0[a] != r {
            let n = self.0[a];
            self.0[a] = r;
            a = n;
        }
        r
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

fn strip_features(frame: &ObservationFrame) -> ObservationFrame {
    let mut f = frame.clone();
    for o in &mut f.observations {
        o.size = None;
        o.phi1 = None;
    }
    f
}

/// The map target a label stands for: its target, or the target its track became
/// (`resolve`: confirmed track keys); `None` for a false alarm or an unconfirmed track.
fn target_of(l: &Association, resolve: &HashMap<TrackKey, TargetId>) -> Option<TargetId> {
    match l {
        Association::Target(id) => Some(*id),
        Association::Tentative(k) | Association::NewTarget(k) => resolve.get(k).copied(),
        Association::FalseAlarm => None,
    }
}

/// Whether a label is a detection of tentative track `key`.
fn is_track(l: &Association, key: TrackKey) -> bool {
    matches!(l, Association::Tentative(q) | Association::NewTarget(q) if *q == key)
}

/// World positions of vehicle-frame observations seen from pose `v` (`[x, y, ψ, …]`).
fn world_xy(v: &[f64], obs: &[Observation]) -> Vec<[f64; 2]> {
    let (s, c) = v[2].sin_cos();
    obs.iter()
        .map(|z| [v[0] + c * z.x - s * z.y, v[1] + s * z.x + c * z.y])
        .collect()
}

fn in_fov(fov: &Option<FieldOfView>, z: &Vector2<f64>) -> bool {
    fov.as_ref().is_none_or(|f| f.contains(z[0], z[1]))
}

impl Engine {
    pub(crate) fn new(
        map: StochasticMap,
        mut params: TrackerParams,
        mode: Mode,
    ) -> Result<Self, TrackError> {
        params.validate()?;
        if mode == Mode::Gnn {
            params.max_hypotheses = 1;
            params.n_scan = 0;
        }
        Ok(Engine {
            mode,
            gate: Gate::new(params.gate_probability),
            params,
            min_ratio: 1e-3,
            current: map,
            snaps: VecDeque::new(),
            spare: Vec::new(),
            window: VecDeque::new(),
            clusters: Vec::new(),
            frame_count: 0,
            last_t: None,
            key_to_target: HashMap::new(),
            miss_counts: HashMap::new(),
            applied: Vec::new(),
            applied_rej: Vec::new(),
            applied_held: Vec::new(),
            last_fused: HashMap::new(),
            jcbb_nodes: None,
            new_exclusion_gamma: None,
            merge_gamma: None,
            score: None,
            closer: None,
            reloc: None,
            pre_pose: [0.0; 3],
            changed_by_merge: false,
            merged: Vec::new(),
            looked: VecDeque::new(),
            coverage: Default::default(),
            retro_buf: VecDeque::new(),
            retro_out: Vec::new(),
        })
    }

    pub(crate) fn set_score_confirmation(&mut self, s: Option<ScoreConfirmation>) {
        self.score = s;
    }

    pub(crate) fn set_loop_closure(&mut self, p: Option<LoopClosureParams>) {
        self.closer = p.map(LoopCloser::new);
        self.reloc = p.map(|p| Relocaliser::new(RelocalisationParams::default(), p));
    }

    /// Whether a tentative track leaves this hypothesis (it can no longer be confirmed).
    fn drop_in_hypothesis(&self, t: &Track) -> bool {
        match &self.score {
            None => t.age >= self.params.confirm_n && t.hits < self.params.confirm_m,
            Some(s) => t.llr < t.peak + s.delete_llr,
        }
    }

    pub(crate) fn set_jcbb(&mut self, max_nodes: Option<usize>) {
        self.jcbb_nodes = max_nodes.map(|n| n.max(1));
    }

    pub(crate) fn set_duplicate_merge(&mut self, probability: Option<f64>) {
        self.merge_gamma = probability
            .filter(|p| *p > 0.0 && *p < 1.0)
            .map(|p| Gate::new(p).gamma(2));
    }

    pub(crate) fn set_new_track_exclusion(&mut self, probability: Option<f64>) {
        self.new_exclusion_gamma = probability
            .filter(|p| *p > 0.0 && *p < 1.0)
            .map(|p| Gate::new(p).gamma(2));
    }

    /// JCBB over the confirmed-target gate pairs of a frame: keep, per observation, only
    /// the pair of the jointly compatible hypothesis (none if JCBB leaves it unpaired).
    fn jcbb_filter(
        &self,
        obs: &[Observation],
        cands: &[Cand],
        conf_gate: &mut [Vec<(usize, f64, Innovation)>],
        max_nodes: usize,
    ) {
        if conf_gate.iter().all(|g| g.is_empty()) {
            return;
        }
        let idx: Vec<Vec<usize>> = conf_gate
            .iter()
            .map(|g| {
                g.iter()
                    .filter_map(|e| self.current.index_of(cands[e.0].id))
                    .collect()
            })
            .collect();
        let r = super::jcbb::jcbb(&self.current, obs, &idx, &self.gate, max_nodes);
        for (j, g) in conf_gate.iter_mut().enumerate() {
            let keep = r.pairs[j].map(|q| self.current.ids()[q]);
            g.retain(|e| Some(cands[e.0].id) == keep);
        }
    }

    pub(crate) fn map(&self) -> &StochasticMap {
        &self.current
    }
    pub(crate) fn committed_map(&self) -> &StochasticMap {
        self.snaps.front().unwrap_or(&self.current)
    }
    pub(crate) fn params(&self) -> &TrackerParams {
        &self.params
    }

    fn log_beta(&self, beta: f64, z: &Observation) -> f64 {
        let mut b = beta.ln();
        if z.size.is_some() {
            b -= self.params.feature_range[0].ln();
        }
        if z.phi1.is_some() {
            b -= self.params.feature_range[1].ln();
        }
        b
    }

    fn pair_innovation(
        &self,
        h: &Vector2<f64>,
        A: &Matrix2<f64>,
        f: &Vector2<f64>,
        Pf: &Matrix2<f64>,
        z: &Observation,
        R: &(Matrix2<f64>, Vector2<f64>),
    ) -> Innovation {
        let (Rxy, Rf) = *R;
        let mask = z.feature_mask();
        let zf = [z.size.unwrap_or(0.0), z.phi1.unwrap_or(0.0)];
        let mut nu_f = Vector2::zeros();
        let mut S_f = Vector2::new(1.0, 1.0);
        for a in 0..2 {
            if mask[a] {
                nu_f[a] = zf[a] - f[a];
                S_f[a] = Pf[(a, a)] + Rf[a];
            }
        }
        Innovation {
            nu_xy: Vector2::new(z.x, z.y) - h,
            S_xy: A + Rxy,
            nu_f,
            S_f,
            mask,
            z_pred: *h,
        }
    }

    /// Track prediction in the vehicle frame: `h` and `A = Hv Pvv Hvᵀ + Ht Pp Htᵀ`.
    fn track_pred(&self, t: &Track) -> (Vector2<f64>, Matrix2<f64>) {
        let zero = Observation {
            x: 0.0,
            y: 0.0,
            size: None,
            phi1: None,
            R: Some(nalgebra::Matrix4::zeros()),
        };
        let (inn, _) = self
            .current
            .innovation_point(&t.p, &t.Pp, &t.f, &t.Pf, &zero);
        (inn.z_pred, inn.S_xy)
    }

    /// Gate test with a cheap rejection first; returns `(log-likelihood, innovation)`.
    fn gated(&self, inn: &Innovation) -> Option<(f64, Innovation)> {
        let tr = inn.S_xy.trace();
        if inn.nu_xy.norm_squared() > self.gate.gamma(4) * tr {
            return None;
        }
        let d2 = inn.d2()?;
        if !self.gate.accepts(d2, inn.dim()) {
            return None;
        }
        Some((inn.log_likelihood()?, *inn))
    }

    fn new_track(&self, key: TrackKey, z: &Observation) -> Track {
        let (p, mut Pp) = self.current.to_world(z);
        let (Rxy, Rf) = self.current.obs_R(z);
        if self.mode == Mode::Gnn {
            // GNN: the track's own error is the return's noise, rotated into the world
            // frame. `to_world` adds the vehicle's pose covariance, which `track_pred`
            // adds again at every prediction: counted twice, it grows the track's gate
            // with the drift, and the GNN, whose unexplained returns always feed or start
            // tracks (no clutter alternative), confirms clutter in proportion.
            let (s, c) = self.current.vehicle()[2].sin_cos();
            let G = Matrix2::new(c, -s, s, c);
            let P = G * Rxy * G.transpose();
            Pp = 0.5 * (P + P.transpose());
        }
        let mask = z.feature_mask();
        let prior = self.current.params().feature_prior_var;
        let zf = [z.size.unwrap_or(0.0), z.phi1.unwrap_or(0.0)];
        let mut f = Vector2::zeros();
        let mut Pf = Matrix2::zeros();
        for a in 0..2 {
            if mask[a] {
                f[a] = zf[a];
                Pf[(a, a)] = Rf[a];
            } else {
                Pf[(a, a)] = prior[a];
            }
        }
        Track {
            key,
            p,
            Pp,
            f,
            Pf,
            hits: 1,
            age: 1,
            c_hits: 0,
            c_age: 0,
            llr: 0.0,
            c_llr: 0.0,
            peak: 0.0,
            c_peak: f64::NEG_INFINITY,
            pending: VecDeque::new(),
        }
        .with_birth_score(
            self.score.map(|_| {
                self.log_beta(self.params.beta_nt, z) - self.log_beta(self.params.beta_ft, z)
            }),
        )
    }

    /// KF update of a tentative track with observation `z` (vehicle uncertainty treated as
    /// extra noise; the track is uncorrelated with the map).
    fn update_track(&self, t: &mut Track, z: &Observation) {
        let (inn, Ht) = self.current.innovation_point(&t.p, &t.Pp, &t.f, &t.Pf, z);
        if let Some(c) = inn.S_xy.cholesky() {
            // K = Pp Htᵀ S⁻¹
            let PHt = t.Pp * Ht.transpose();
            let K = c.solve(&PHt.transpose()).transpose();
            t.p += K * inn.nu_xy;
            let Pn = t.Pp - K * inn.S_xy * K.transpose();
            let Pn = 0.5 * (Pn + Pn.transpose());
            if Pn.determinant() > 0.0 && Pn[(0, 0)] > 0.0 {
                t.Pp = Pn;
            }
        }
        for a in 0..2 {
            if inn.mask[a] {
                let S = inn.S_f[a];
                let k = t.Pf[(a, a)] / S;
                t.f[a] += k * inn.nu_f[a];
                t.Pf[(a, a)] *= 1.0 - k;
            }
        }
    }

    /// Predict `map` over window frame `wf` and update it with the labelled observations.
    /// **Every** update is gated against `map` as it is now (eq. 14), so a replay after a
    /// confirmation, deletion or branch switch cannot fuse an observation that was gated
    /// against a different estimate (a tentative track, an older map): such pairs are
    /// skipped and returned as rejections `(observation index, target, NIS)`.
    #[allow(clippy::type_complexity)]
    fn apply_frame(
        map: &mut StochasticMap,
        wf: &WindowFrame,
        labels: &[Association],
        resolve: &HashMap<TrackKey, TargetId>,
        gate: &Gate,
    ) -> Result<(Vec<(usize, TargetId, Innovation)>, Vec<Rejection>), TrackError> {
        if let Some(odo) = &wf.frame.odometry {
            map.predict_odometry_over(odo, wf.dt)?;
        } else {
            map.predict(wf.dt)?;
        }
        if let Some(dr) = &wf.frame.dead_reckoning {
            map.update_dead_reckoning(dr)?;
        }
        let mut pairs = Vec::new();
        let mut idx = Vec::new();
        let mut rejected = Vec::new();
        for (j, l) in labels.iter().enumerate() {
            if let Some(id) = target_of(l, resolve) {
                if map.index_of(id).is_some() && !pairs.iter().any(|(i, _)| *i == id) {
                    let z = wf.frame.observations[j];
                    let inn = map.innovation(id, &z)?;
                    match inn.d2() {
                        Some(d2) if gate.accepts(d2, inn.dim()) => {
                            pairs.push((id, z));
                            idx.push(j);
                        }
                        d2 => rejected.push(Rejection {
                            obs: j,
                            target: id,
                            nis: d2.unwrap_or(f64::INFINITY),
                        }),
                    }
                }
            }
        }
        let inns = map.update_batch(&pairs)?;
        Ok((
            idx.into_iter()
                .zip(pairs.iter().map(|p| p.0))
                .zip(inns)
                .map(|((j, id), inn)| (j, id, inn))
                .collect(),
            rejected,
        ))
    }

    /// Labels of window frame `w` along the best hypothesis.
    fn best_labels(&self, w: usize) -> Vec<Association> {
        let wf = &self.window[w];
        let mut l: Vec<Association> = wf
            .settled
            .iter()
            .map(|s| s.unwrap_or(Association::FalseAlarm))
            .collect();
        for c in &self.clusters {
            for &(j, a) in &c.hyps[0].hist[w] {
                l[j as usize] = a;
            }
        }
        l
    }

    pub(crate) fn step(&mut self, frame_in: &ObservationFrame) -> Result<FrameOutcome, TrackError> {
        let (mut frame, dt) = self.begin_frame(frame_in)?;
        let k = self.frame_count - 1;
        let fov = frame.fov.or(self.params.fov);
        let mut diag = Diagnostics::default();

        // 2. gates of this frame's observations against the map and the live clusters
        // (again after a re-localisation)
        let mut g = self.gate_frame(&frame.observations, &fov, &mut diag);
        if self.relocalise(k, &mut frame, &g)? {
            g = self.gate_frame(&frame.observations, &fov, &mut diag);
            diag.relocalised = true;
        }
        let obs = &frame.observations;
        let m = obs.len();
        // 3. clusters of this frame
        let groups = self.form_groups(m, &g);
        diag.clusters = groups.len();
        // 4.–5. hypotheses of each cluster
        let mut old: Vec<Option<Cluster>> = std::mem::take(&mut self.clusters)
            .into_iter()
            .map(Some)
            .collect();
        let mut new_clusters: Vec<Cluster> = Vec::with_capacity(groups.len());
        let mut labels = vec![Association::FalseAlarm; m];
        for group in &groups {
            let cl = self.extend_group(k, obs, &fov, &g, group, &mut old, &mut diag);
            for &(j, a) in cl.hyps[0].hist.back().expect("frame labels") {
                labels[j as usize] = a;
            }
            new_clusters.push(cl);
        }
        self.clusters = new_clusters;

        // 6. record the frame in the window
        let in_view: Vec<TargetId> = g.cands.iter().filter(|c| c.in_view).map(|c| c.id).collect();
        let world = if self.params.revisit_frames > 0 {
            world_xy(self.current.vehicle().as_slice(), &frame.observations)
                .into_iter()
                .zip(&g.obs_R)
                .map(|(p, R)| (p, 0.5 * R.0.trace()))
                .collect()
        } else {
            Vec::new()
        };
        self.window.push_back(WindowFrame {
            index: k,
            frame,
            dt,
            settled: vec![None; m],
            in_view,
            world,
        });

        // 7. current map, 8. commit frames that leave the window
        let mut innovations = self.advance_current(&mut diag)?;
        let (committed, confirmed, deleted) = self.commit_window(&mut diag, &mut innovations)?;
        self.dissolve();

        if self.params.undetected_density > 0.0 {
            let v = self.current.vehicle();
            self.looked.push_back(([v[0], v[1], v[2]], fov));
            if self.looked.len() > super::UNDETECTED_FRAMES {
                if let Some((pose, Some(f))) = self.looked.pop_front() {
                    let params = &self.params;
                    self.coverage
                        .add(pose, &f, |r| params.p_d_at(&Vector2::new(r, 0.0), Some(&f)));
                }
            }
        }
        diag.hypotheses = self.clusters.iter().map(|c| c.hyps.len()).sum();
        diag.tentative_tracks = self
            .clusters
            .iter()
            .flat_map(|c| &c.hyps)
            .map(|h| h.tracks.len())
            .sum();
        Ok(FrameOutcome {
            frame: k,
            labels,
            committed,
            confirmed,
            deleted,
            innovations,
            merged: std::mem::take(&mut self.merged),
            retro: std::mem::take(&mut self.retro_out),
            diagnostics: diag,
        })
    }

    /// Step 0–1 of a frame: checks, feature stripping, the snapshot of the map before the
    /// frame (for replays and the committed map), the prediction of the current map.
    /// Returns the (stripped) frame and its `dt`.
    fn begin_frame(
        &mut self,
        frame_in: &ObservationFrame,
    ) -> Result<(ObservationFrame, f64), TrackError> {
        frame_in.validate()?;
        let k = self.frame_count;
        if let Some(prev) = self.last_t {
            if frame_in.t < prev {
                return Err(TrackError::TimeOrder {
                    frame: k,
                    t: frame_in.t,
                    previous: prev,
                });
            }
        }
        let frame = if self.params.use_features {
            frame_in.clone()
        } else {
            strip_features(frame_in)
        };
        let dt = self.last_t.map_or(0.0, |p| frame.t - p);
        let v = self.current.vehicle();
        self.pre_pose = [v[0], v[1], v[2]];
        if self.params.n_scan > 0 {
            let snap = match self.spare.pop() {
                Some(mut m) => {
                    m.clone_from(&self.current);
                    m
                }
                None => self.current.clone(),
            };
            self.snaps.push_back(snap);
        }
        if let Some(odo) = &frame.odometry {
            self.current.predict_odometry_over(odo, dt)?;
        } else {
            self.current.predict(dt)?;
        }
        if let Some(dr) = &frame.dead_reckoning {
            self.current.update_dead_reckoning(dr)?;
        }
        self.last_t = Some(frame.t);
        self.frame_count += 1;
        Ok((frame, dt))
    }

    /// Re-localisation of frame `k` after its gating `g` (see [`Relocaliser`]): when a fix
    /// is accepted the current map's vehicle pose is moved and its covariance inflated, and
    /// the frame's odometry is replaced by the corrected one (so replays agree). Returns
    /// whether the pose was fixed (the frame must be gated again).
    fn relocalise(
        &mut self,
        k: u64,
        frame: &mut ObservationFrame,
        g: &FrameGates,
    ) -> Result<bool, TrackError> {
        let (Some(rl), Some(odo)) = (self.reloc.as_mut(), frame.odometry) else {
            return Ok(false);
        };
        let gated = g.conf_gate.iter().filter(|v| !v.is_empty()).count();
        let in_view = g.cands.iter().filter(|c| c.in_view).count();
        if rl.note(k, frame.observations.len(), gated, in_view) == RelocStep::Fine {
            return Ok(false);
        }
        let v = self.current.vehicle();
        let returns = world_xy(v.as_slice(), &frame.observations);
        let r2 = rl.params.reach.powi(2);
        let x = self.current.state();
        let map_pts: Vec<[f64; 2]> = (0..self.current.n_targets())
            .filter(|&q| self.current.is_active(q))
            .map(|q| {
                let col = crate::slam::VEHICLE_DIM + crate::slam::TARGET_JOINT_DIM * q;
                [x[col], x[col + 1]]
            })
            .filter(|p| (p[0] - v[0]).powi(2) + (p[1] - v[1]).powi(2) <= r2)
            .collect();
        let Some((theta, t)) = rl.search_fix(&returns, &map_pts, [v[0], v[1]]) else {
            return Ok(false);
        };
        let [sp, sh] = rl.params.fix_sigma;
        let (st, ct) = theta.sin_cos();
        let fixed = [
            ct * v[0] - st * v[1] + t[0],
            st * v[0] + ct * v[1] + t[1],
            v[2] + theta,
        ];
        self.current.set_vehicle_pose(fixed)?;
        let fix = crate::slam::Odometry {
            dx: 0.0,
            dy: 0.0,
            dpsi: 0.0,
            Q: nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(sp * sp, sp * sp, sh * sh)),
        };
        self.current.predict_odometry(&fix)?;
        // the frame's odometry: from the pose before the frame to the fixed pose
        let p0 = self.pre_pose;
        let (s0, c0) = p0[2].sin_cos();
        let (ddx, ddy) = (fixed[0] - p0[0], fixed[1] - p0[1]);
        let corrected = crate::slam::Odometry {
            dx: c0 * ddx + s0 * ddy,
            dy: -s0 * ddx + c0 * ddy,
            dpsi: odo.dpsi + theta,
            Q: odo.Q,
        };
        frame.odometry = Some(super::odometry::compose(&corrected, &fix));
        Ok(true)
    }

    /// Confirmed-target predictions near the frame. The field of view only says which
    /// targets were expected to be detected (miss terms, deletion); any target that gates
    /// with a return is a candidate, in view or not (a sighting beyond the nominal range
    /// still matches its target).
    fn candidates(
        &self,
        obs: &[Observation],
        obs_R: &[(Matrix2<f64>, Vector2<f64>)],
        fov: &Option<FieldOfView>,
    ) -> Vec<Cand> {
        let g4 = self.gate.gamma(4);
        let mut cands: Vec<Cand> = Vec::new();
        for q in 0..self.current.n_targets() {
            if !self.current.is_active(q) {
                continue; // outside the local submap: out of reach (slam::LocalSubmap)
            }
            let (h, A) = self.current.predict_obs(q);
            let in_view = in_fov(fov, &h);
            let trA = A.trace();
            let near = in_view
                || obs.iter().zip(obs_R).any(|(z, R)| {
                    (z.x - h[0]).powi(2) + (z.y - h[1]).powi(2) <= g4 * (trA + R.0.trace())
                });
            if near {
                let (f, Pf) = self.current.features_at(q);
                cands.push(Cand {
                    id: self.current.ids()[q],
                    h,
                    A,
                    f,
                    Pf,
                    in_view,
                });
            }
        }
        cands
    }

    /// Step 2: gate pairs observation × confirmed target and observation × live cluster,
    /// the new-track exclusion, and the JCBB cut.
    fn gate_frame(
        &self,
        obs: &[Observation],
        fov: &Option<FieldOfView>,
        diag: &mut Diagnostics,
    ) -> FrameGates {
        let m = obs.len();
        let obs_R: Vec<(Matrix2<f64>, Vector2<f64>)> =
            obs.iter().map(|z| self.current.obs_R(z)).collect();
        let cands = self.candidates(obs, &obs_R, fov);
        diag.targets_in_view = cands.iter().filter(|c| c.in_view).count();
        // gate pairs obs × confirmed: (ll, innovation)
        let mut conf_gate: Vec<Vec<(usize, f64, Innovation)>> = vec![Vec::new(); m];
        for (j, z) in obs.iter().enumerate() {
            for (ci, c) in cands.iter().enumerate() {
                let inn = self.pair_innovation(&c.h, &c.A, &c.f, &c.Pf, z, &obs_R[j]);
                if let Some((ll, inn)) = self.gated(&inn) {
                    conf_gate[j].push((ci, ll, inn));
                }
            }
        }
        // obs × live clusters (any track of any hypothesis)
        let mut clus_links: Vec<Vec<usize>> = vec![Vec::new(); m];
        for (ci, c) in self.clusters.iter().enumerate() {
            for h in &c.hyps {
                for t in &h.tracks {
                    let (hp, A) = self.track_pred(t);
                    for (j, z) in obs.iter().enumerate() {
                        if clus_links[j].last() == Some(&ci) {
                            continue;
                        }
                        let inn = self.pair_innovation(&hp, &A, &t.f, &t.Pf, z, &obs_R[j]);
                        if self.gated(&inn).is_some() {
                            clus_links[j].push(ci);
                        }
                    }
                }
            }
        }
        let no_new = self.excluded_from_birth(obs, &obs_R, &cands);
        let beta_new = self.birth_densities(obs, fov);
        if let Some(nodes) = self.jcbb_nodes {
            self.jcbb_filter(obs, &cands, &mut conf_gate, nodes);
        }
        diag.gate_pairs = conf_gate.iter().map(|v| v.len()).sum();
        FrameGates {
            obs_R,
            cands,
            conf_gate,
            clus_links,
            no_new,
            beta_new,
        }
    }

    /// Per observation, the new-target density: `β_NT`, plus with
    /// [`TrackerParams::undetected_density`] `P_D ρ Π (1 − P_D,i)` over the remembered
    /// frames `i` whose field of view held the return's world position (mean pose).
    fn birth_densities(&self, obs: &[Observation], fov: &Option<FieldOfView>) -> Vec<f64> {
        let rho = self.params.undetected_density;
        let base = self.params.beta_nt;
        if rho <= 0.0 {
            return vec![base; obs.len()];
        }
        let v = self.current.vehicle();
        let world = world_xy(v.as_slice(), obs);
        obs.iter()
            .zip(&world)
            .map(|(z, w)| {
                let mut u = rho
                    * self.params.p_d_at(&Vector2::new(z.x, z.y), fov.as_ref())
                    * self.coverage.log_miss(w[0], w[1]).exp();
                for (pose, f) in &self.looked {
                    let (s, c) = pose[2].sin_cos();
                    let (dx, dy) = (w[0] - pose[0], w[1] - pose[1]);
                    let x = Vector2::new(c * dx + s * dy, -s * dx + c * dy);
                    if in_fov(f, &x) {
                        u *= 1.0 - self.params.p_d_at(&x, f.as_ref());
                    }
                }
                base + u
            })
            .collect()
    }

    /// Observations too close to a confirmed target to start a track.
    fn excluded_from_birth(
        &self,
        obs: &[Observation],
        obs_R: &[(Matrix2<f64>, Vector2<f64>)],
        cands: &[Cand],
    ) -> Vec<bool> {
        match self.new_exclusion_gamma {
            Some(g) => obs
                .iter()
                .enumerate()
                .map(|(j, z)| {
                    let zp = Observation {
                        size: None,
                        phi1: None,
                        ..*z
                    };
                    cands.iter().any(|c| {
                        let inn = self.pair_innovation(&c.h, &c.A, &c.f, &c.Pf, &zp, &obs_R[j]);
                        inn.nu_xy.norm_squared() <= g * 4.0 * inn.S_xy.trace()
                            && inn.d2().is_some_and(|d2| d2 < g)
                    })
                })
                .collect(),
            None => vec![false; obs.len()],
        }
    }

    /// Step 3: clusters of this frame, by union–find over the observations (`0..m`), the
    /// confirmed candidates (`m..m+nq`) and the live clusters.
    fn form_groups(&self, m: usize, g: &FrameGates) -> Vec<Group> {
        let nq = g.cands.len();
        let nc = self.clusters.len();
        let mut dsu = Dsu::new(m + nq + nc);
        for j in 0..m {
            for &(ci, _, _) in &g.conf_gate[j] {
                dsu.union(j, m + ci);
            }
            for &c in &g.clus_links[j] {
                dsu.union(j, m + nq + c);
            }
        }
        let mut groups: HashMap<usize, Group> = HashMap::new();
        for j in 0..m {
            groups.entry(dsu.find(j)).or_default().0.push(j);
        }
        for ci in 0..nq {
            let r = dsu.find(m + ci);
            if let Some(gr) = groups.get_mut(&r) {
                gr.1.push(ci);
            }
        }
        for c in 0..nc {
            groups.entry(dsu.find(m + nq + c)).or_default().2.push(c);
        }
        let mut groups: Vec<Group> = groups.into_values().collect();
        groups.sort_by_key(|g| {
            (
                g.0.first().copied().unwrap_or(usize::MAX),
                g.2.first().copied().unwrap_or(usize::MAX),
            )
        });
        groups
    }

    /// Step 4: the parents of a cluster, the product of the merged clusters' hypotheses
    /// (supercluster), truncated to `max_hypotheses`.
    fn parents_of(&self, g_clus: &[usize], old: &mut [Option<Cluster>]) -> Vec<Hyp> {
        let K = self.params.max_hypotheses;
        let mut parents: Vec<Hyp> = vec![Hyp {
            log_p: 0.0,
            tracks: Vec::new(),
            hist: (0..self.window.len()).map(|_| Vec::new()).collect(),
        }];
        for &c in g_clus {
            let cl = old[c].take().expect("cluster used once");
            let mut prod = Vec::with_capacity(parents.len() * cl.hyps.len());
            for a in &parents {
                for b in &cl.hyps {
                    let mut h = a.clone();
                    h.log_p += b.log_p;
                    h.tracks.extend(b.tracks.iter().cloned());
                    for (w, v) in b.hist.iter().enumerate() {
                        h.hist[w].extend_from_slice(v);
                    }
                    prod.push(h);
                }
            }
            prod.sort_by(|x, y| y.log_p.total_cmp(&x.log_p));
            prod.truncate(K);
            parents = prod;
        }
        parents
    }

    /// Steps 4–5 for one cluster of this frame: parents, children by k-best assignment
    /// per parent, ranking, truncation and ratio pruning.
    #[allow(clippy::too_many_arguments)]
    fn extend_group(
        &self,
        k: u64,
        obs: &[Observation],
        fov: &Option<FieldOfView>,
        g: &FrameGates,
        group: &Group,
        old: &mut [Option<Cluster>],
        diag: &mut Diagnostics,
    ) -> Cluster {
        let (g_obs, g_cands, g_clus) = group;
        if g_clus.len() + g_cands.len() >= 2 {
            diag.superclusters += 1;
        }
        let K = self.params.max_hypotheses;
        let mut parents = self.parents_of(g_clus, old);
        let mut children: Vec<(Hyp, f64)> = Vec::new();
        for parent in &parents {
            let ctx = ChildContext {
                k,
                obs,
                fov,
                g,
                g_obs,
                g_cands,
            };
            self.children_of(&ctx, parent, &mut children);
        }
        diag.max_cluster_candidates = diag.max_cluster_candidates.max(children.len());
        children.sort_by(|x, y| y.0.log_p.total_cmp(&x.0.log_p));
        children.truncate(K);
        if children.is_empty() {
            // cannot happen (the all-false-alarm assignment is always feasible), but keep
            // the cluster alive with its best parent rather than panic
            let mut p = parents.swap_remove(0);
            p.hist.push_back(
                g_obs
                    .iter()
                    .map(|&j| (j as u32, Association::FalseAlarm))
                    .collect(),
            );
            children.push((p, 0.0));
        }
        let best = children[0].0.log_p;
        let thr = if self.min_ratio > 0.0 {
            self.min_ratio.ln()
        } else {
            f64::NEG_INFINITY
        };
        let mut hyps: Vec<Hyp> = Vec::with_capacity(children.len());
        for (mut h, _) in children {
            h.log_p -= best;
            if h.log_p >= thr || hyps.is_empty() {
                hyps.push(h);
            }
        }
        diag.best_log_score += best - parents.first().map_or(0.0, |p| p.log_p);
        Cluster { hyps }
    }

    /// The cost matrix of one parent of a cluster (see the module docs): columns `cols`
    /// (confirmed candidates, then the parent's tentative tracks), then new and false
    /// alarm. Returns it with the columns, the all-missed baseline log-score and the
    /// in-view flags and gate log-likelihoods `ll[row][track]` of the tentative tracks.
    fn cost_matrix(&self, ctx: &ChildContext<'_>, parent: &Hyp) -> ParentCosts {
        // ln P_D and ln(1 − P_D) of a target predicted at h (P_D may fall with range);
        // P_D = 1 is allowed: a miss is then (nearly) impossible rather than −∞
        let pd = |h: &Vector2<f64>| self.params.p_d_at(h, ctx.fov.as_ref());
        let ln_pd = |h: &Vector2<f64>| pd(h).ln();
        // the miss term's P_D: times P(inside the field of view) with view_probability,
        // and then every target near the frame has one (its weight is 0 far outside)
        let soft = self.params.view_probability;
        let pd_miss =
            |h: &Vector2<f64>, A: &Matrix2<f64>| self.params.p_d_miss(h, A, ctx.fov.as_ref());
        let ln_miss = |h: &Vector2<f64>, A: &Matrix2<f64>| (1.0 - pd_miss(h, A)).max(1e-9).ln();
        let (obs, g, g_obs) = (ctx.obs, ctx.g, ctx.g_obs);
        let mg = g_obs.len();
        // Sums of the in-view miss terms; with a constant P_D as count × ln(1 − P_D), the
        // arithmetic of the constant-P_D tracker (bit-identical results).
        let flat = self.params.p_d_far.is_none() && !soft;
        let miss_sum = |hs: &mut dyn Iterator<Item = (Vector2<f64>, Matrix2<f64>)>| -> f64 {
            if flat {
                hs.count() as f64 * (1.0 - self.params.p_d).max(1e-9).ln()
            } else {
                hs.map(|(h, A)| ln_miss(&h, &A)).sum()
            }
        };
        let base_conf = miss_sum(
            &mut ctx
                .g_cands
                .iter()
                .filter(|&&c| soft || g.cands[c].in_view)
                .map(|&c| (g.cands[c].h, g.cands[c].A)),
        );
        let mut cols: Vec<Col> = ctx.g_cands.iter().map(|&c| Col::Confirmed(c)).collect();
        cols.extend((0..parent.tracks.len()).map(Col::Tentative));
        let T = cols.len();
        let track_pred: Vec<(Vector2<f64>, Matrix2<f64>)> =
            parent.tracks.iter().map(|t| self.track_pred(t)).collect();
        let track_view: Vec<bool> = track_pred
            .iter()
            .map(|(h, _)| soft || in_fov(ctx.fov, h))
            .collect();
        let baseline = base_conf
            + miss_sum(
                &mut track_pred
                    .iter()
                    .zip(&track_view)
                    .filter(|(_, &v)| v)
                    .map(|(hA, _)| *hA),
            );
        let mut track_ll = vec![vec![None; parent.tracks.len()]; mg];
        let mut C = CostMatrix::forbidden(mg, T + 2 * mg);
        for (r, &j) in g_obs.iter().enumerate() {
            let z = &obs[j];
            for (ci, col) in cols.iter().enumerate() {
                let (h, A) = match *col {
                    Col::Confirmed(c) => (g.cands[c].h, g.cands[c].A),
                    Col::Tentative(ti) => track_pred[ti],
                };
                let (ll, view) = match *col {
                    Col::Confirmed(c) => match g.conf_gate[j].iter().find(|e| e.0 == c) {
                        Some(e) => (Some(e.1), soft || g.cands[c].in_view),
                        None => (None, false),
                    },
                    // GNN: a return inside a confirmed target's new-track exclusion
                    // region is that target's or clutter, so it does not feed a tentative
                    // track either (as it may not start one); else a track born just
                    // outside the region takes the landmark's next returns and is
                    // confirmed as its duplicate
                    Col::Tentative(_) if self.mode == Mode::Gnn && g.no_new[j] => (None, false),
                    Col::Tentative(ti) => {
                        let t = &parent.tracks[ti];
                        let (hp, A) = &track_pred[ti];
                        let inn = self.pair_innovation(hp, A, &t.f, &t.Pf, z, &g.obs_R[j]);
                        let ll = self.gated(&inn).map(|g| g.0);
                        track_ll[r][ti] = ll;
                        (ll, track_view[ti])
                    }
                };
                if let Some(ll) = ll {
                    let score = ln_pd(&h) + ll - if view { ln_miss(&h, &A) } else { 0.0 };
                    C.set(r, ci, -score);
                }
            }
            self.set_birth_costs(&mut C, r, T, mg, g, j, z);
        }
        ParentCosts {
            C,
            cols,
            baseline,
            track_view,
            track_pd: track_pred.iter().map(|(h, _)| pd(h)).collect(),
            track_pd_miss: track_pred.iter().map(|(h, A)| pd_miss(h, A)).collect(),
            track_ll,
        }
    }

    /// The new-target and false-alarm entries of row `r` (columns `T + r`, `T + mg + r`)
    /// for observation `j` of the frame (`g`: its new-track exclusion and new-target
    /// density).
    #[allow(clippy::too_many_arguments)]
    fn set_birth_costs(
        &self,
        C: &mut CostMatrix,
        r: usize,
        T: usize,
        mg: usize,
        g: &FrameGates,
        j: usize,
        z: &Observation,
    ) {
        let (no_new, beta_nt) = (g.no_new[j], g.beta_new[j]);
        if no_new {
            C.set(r, T + mg + r, -self.log_beta(self.params.beta_ft, z));
        } else if self.mode == Mode::Gnn || self.params.n_scan == 0 {
            // GNN track initiation: every unassigned return starts a tentative track
            // (M-of-N confirmation removes clutter). Also the MHT with N = 0: without a
            // window the "new target" branch of a lone return would be pruned at once
            // whenever β_FT > β_NT, and no target could ever be born.
            C.set(r, T + r, -self.log_beta(beta_nt + self.params.beta_ft, z));
        } else {
            C.set(r, T + r, -self.log_beta(beta_nt, z));
            C.set(r, T + mg + r, -self.log_beta(self.params.beta_ft, z));
        }
    }

    /// Step 5 for one parent: its `max_hypotheses` best children (Murty), appended to
    /// `children` with their assignment costs.
    fn children_of(&self, ctx: &ChildContext<'_>, parent: &Hyp, children: &mut Vec<(Hyp, f64)>) {
        let pc = self.cost_matrix(ctx, parent);
        for (cost, a) in murty(&pc.C, self.params.max_hypotheses) {
            let child = self.child_from(ctx, parent, &pc, cost, &a);
            children.push((child, cost));
        }
    }

    /// The child of `parent` under assignment `a` (one column per row of the cluster).
    fn child_from(
        &self,
        ctx: &ChildContext<'_>,
        parent: &Hyp,
        pc: &ParentCosts,
        cost: f64,
        a: &[usize],
    ) -> Hyp {
        let (obs, g_obs) = (ctx.obs, ctx.g_obs);
        let T = pc.cols.len();
        let mg = g_obs.len();
        let mut child = parent.clone();
        child.log_p = parent.log_p + pc.baseline - cost;
        let mut hit: Vec<Option<usize>> = vec![None; parent.tracks.len()];
        let mut hl = Vec::with_capacity(mg);
        let mut born = Vec::new();
        for (r, &col) in a.iter().enumerate() {
            let j = g_obs[r];
            let lab = if col < T {
                match pc.cols[col] {
                    Col::Confirmed(c) => Association::Target(ctx.g.cands[c].id),
                    Col::Tentative(ti) => {
                        hit[ti] = Some(r);
                        self.update_track(&mut child.tracks[ti], &obs[j]);
                        Association::Tentative(parent.tracks[ti].key)
                    }
                }
            } else if col < T + mg {
                let key = TrackKey {
                    frame: ctx.k,
                    obs: j as u32,
                };
                born.push(self.new_track(key, &obs[j]));
                Association::NewTarget(key)
            } else {
                Association::FalseAlarm
            };
            hl.push((j as u32, lab));
        }
        for (ti, t) in child.tracks.iter_mut().enumerate() {
            t.age += 1;
            if hit[ti].is_some() {
                t.hits += 1;
            }
            if let Some(s) = &self.score {
                let inc = match hit[ti] {
                    Some(r) => {
                        s.hit_increment(self, pc.track_ll[r][ti], &obs[g_obs[r]], pc.track_pd[ti])
                    }
                    None => s.miss_increment(pc.track_view[ti], pc.track_pd_miss[ti]),
                };
                t.llr += inc;
                t.peak = t.peak.max(t.llr);
                t.pending.push_back(inc);
            }
        }
        child.tracks.retain(|t| !self.drop_in_hypothesis(t));
        child.tracks.extend(born);
        child.hist.push_back(hl);
        child
    }

    /// `labels` with the observations `held` made false alarms (not fused).
    fn without(labels: &[Association], held: &[usize]) -> Vec<Association> {
        let mut l = labels.to_vec();
        for &j in held {
            l[j] = Association::FalseAlarm;
        }
        l
    }

    /// Per window frame (`labels`: its best-path labels), the observations whose pairing with a confirmed target is held
    /// back from the map ([`TrackerParams::revisit_frames`]): the target's latest fused
    /// return (committed, or earlier in the window along the best path) is at least
    /// `revisit_frames` frames old, and no return of the same target in another window
    /// frame lies within the 99 % χ² (2 dof) of their noise of it in the world frame.
    /// A single clutter return in a stale target's wide gate is then not fused (on tuning
    /// seed 15 one moved the vehicle 2.7 m and made the true returns a duplicate), while
    /// two consistent returns re-acquire the target.
    fn held_revisits(&self, labels: &[Vec<Association>]) -> Vec<Vec<usize>> {
        let n = self.window.len();
        let s = self.params.revisit_frames as u64;
        let mut out = vec![Vec::new(); n];
        if s == 0 || self.params.n_scan == 0 {
            return out;
        }
        let id_of = |a: &Association| target_of(a, &self.key_to_target);
        const CHI2_2_99: f64 = 9.21;
        let close = |(a, va): ([f64; 2], f64), (b, vb): ([f64; 2], f64)| {
            let d2 = (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
            d2 <= CHI2_2_99 * (va + vb)
        };
        let consistent = |v: usize, j: usize, u: usize, i: usize| {
            close(self.window[v].world[j], self.window[u].world[i])
        };
        let mut last: HashMap<TargetId, u64> = HashMap::new();
        for v in 0..n {
            let index = self.window[v].index;
            for (j, a) in labels[v].iter().enumerate() {
                let Some(id) = id_of(a) else { continue };
                let prev = last.get(&id).or(self.last_fused.get(&id)).copied();
                if prev.is_some_and(|p| index.saturating_sub(p) >= s) {
                    let corroborated = (0..n).filter(|&u| u != v).any(|u| {
                        labels[u]
                            .iter()
                            .enumerate()
                            .any(|(i, b)| id_of(b) == Some(id) && consistent(v, j, u, i))
                    });
                    if !corroborated {
                        out[v].push(j);
                        continue;
                    }
                }
                last.insert(id, index);
            }
        }
        out
    }

    /// Step 7: the current map, incremental while the best path agrees with what was
    /// applied, else replayed from the snapshot before the first frame that differs.
    fn advance_current(
        &mut self,
        diag: &mut Diagnostics,
    ) -> Result<Vec<(usize, TargetId, Innovation)>, TrackError> {
        let mut labels = self.window_labels();
        let held = self.held_revisits(&labels);
        let first_diff = (0..self.applied.len())
            .find(|&w| labels[w] != self.applied[w] || held[w] != self.applied_held[w]);
        if let Some(w) = first_diff {
            diag.replayed = true;
            return self.replay_with(w, labels, held);
        }
        let w = self.window.len() - 1;
        let l = labels.swap_remove(w);
        // the prediction was already applied in step 1: only the target updates here
        let mut wf = self.window[w].clone();
        wf.dt = 0.0;
        wf.frame.odometry = None;
        wf.frame.dead_reckoning = None;
        let lm = Self::without(&l, &held[w]);
        let (inn, rej) =
            Self::apply_frame(&mut self.current, &wf, &lm, &self.key_to_target, &self.gate)?;
        self.applied.push(l);
        self.applied_rej.push(rej);
        self.applied_held.push(held[w].clone());
        Ok(inn)
    }

    /// Step 8: commit the frames that leave the window (replaying the window when a commit
    /// confirmed, merged or deleted a target).
    #[allow(clippy::type_complexity)]
    fn commit_window(
        &mut self,
        diag: &mut Diagnostics,
        innovations: &mut Vec<(usize, TargetId, Innovation)>,
    ) -> Result<
        (
            Vec<CommittedFrame>,
            Vec<(TrackKey, TargetId)>,
            Vec<TargetId>,
        ),
        TrackError,
    > {
        let mut committed = Vec::new();
        let mut confirmed = Vec::new();
        let mut deleted = Vec::new();
        while self.window.len() > self.params.n_scan {
            let (cf, conf, del) = self.commit_oldest()?;
            let changed = !conf.is_empty() || !del.is_empty() || self.changed_by_merge;
            self.changed_by_merge = false;
            committed.push(cf);
            confirmed.extend(conf);
            deleted.extend(del);
            if changed && !self.window.is_empty() {
                diag.replayed = true;
                *innovations = self.replay_from(0)?;
            }
        }
        Ok((committed, confirmed, deleted))
    }

    /// Rebuild the current map from the snapshot before window frame `w`, re-applying
    /// frames `w..` with the best path's labels (and refreshing the later snapshots).
    /// Returns the innovations of the last frame.
    fn replay_from(&mut self, w: usize) -> Result<Vec<(usize, TargetId, Innovation)>, TrackError> {
        let labels = self.window_labels();
        let held = self.held_revisits(&labels);
        self.replay_with(w, labels, held)
    }

    /// The best path's labels of every window frame.
    fn window_labels(&self) -> Vec<Vec<Association>> {
        (0..self.window.len())
            .map(|w| self.best_labels(w))
            .collect()
    }

    /// [`replay_from`](Self::replay_from) with the window's labels and held revisits
    /// already computed.
    fn replay_with(
        &mut self,
        w: usize,
        labels: Vec<Vec<Association>>,
        held: Vec<Vec<usize>>,
    ) -> Result<Vec<(usize, TargetId, Innovation)>, TrackError> {
        self.current.clone_from(&self.snaps[w]);
        self.applied.truncate(w);
        self.applied_rej.truncate(w);
        self.applied_held.truncate(w);
        let mut last = Vec::new();
        for (v, (l, hv)) in labels.into_iter().zip(held).enumerate().skip(w) {
            if v > w {
                self.snaps[v].clone_from(&self.current);
            }
            let (inn, rej) = Self::apply_frame(
                &mut self.current,
                &self.window[v],
                &Self::without(&l, &hv),
                &self.key_to_target,
                &self.gate,
            )?;
            last = inn;
            self.applied.push(l);
            self.applied_rej.push(rej);
            self.applied_held.push(hv);
        }
        Ok(last)
    }

    /// N-scan commitment of the oldest window frame. Confirmations, merges and deletions
    /// are applied to the map state right after that frame (the next snapshot, or the
    /// current map when it was the last window frame); the caller replays if anything
    /// changed.
    #[allow(clippy::type_complexity)]
    fn commit_oldest(
        &mut self,
    ) -> Result<(CommittedFrame, Vec<(TrackKey, TargetId)>, Vec<TargetId>), TrackError> {
        let (labels, wf, rejected, held) = self.pop_oldest();
        let (confirmed, mut final_labels) = self.confirm_tracks(&wf, &labels)?;
        for l in &mut final_labels {
            if let Association::Tentative(q) | Association::NewTarget(q) = l {
                if let Some(id) = self.key_to_target.get(q) {
                    *l = Association::Target(*id);
                }
            }
        }
        // a pair the gate refused did not update the map: it is not a return of that target
        for r in &rejected {
            if let Some(l) = final_labels.get_mut(r.obs) {
                *l = Association::FalseAlarm;
            }
        }
        // an uncorroborated revisit was not fused either
        let held: Vec<(usize, TargetId)> = held
            .iter()
            .filter_map(|&j| match final_labels.get(j) {
                Some(Association::Target(id)) => Some((j, *id)),
                _ => None,
            })
            .collect();
        for &(j, _) in &held {
            final_labels[j] = Association::FalseAlarm;
        }
        if self.params.revisit_frames > 0 {
            for l in &final_labels {
                if let Association::Target(id) = l {
                    self.last_fused.insert(*id, wf.index);
                }
            }
        }
        if self.closer.is_some() {
            self.close_loops(wf.index, &mut final_labels)?;
        }
        let deleted = self.delete_missed(&wf, &final_labels, &held)?;
        if self.params.retro_frames > 0 {
            self.remember_false_alarms(&wf, &final_labels, &held, &rejected);
        }
        let post = self.post_map();
        let v = post.vehicle();
        Ok((
            CommittedFrame {
                frame: wf.index,
                t: wf.frame.t,
                labels: final_labels,
                rejected,
                held,
                vehicle: [v[0], v[1], v[2], v[3], v[4], v[5]],
                P_vv: post.P_vv(),
                targets: post.n_targets(),
            },
            confirmed,
            deleted,
        ))
    }

    /// Keeps committed frame `wf`'s plain false alarms (not held revisits, not refused
    /// pairs) for [`Self::retrodict`], with the committed pose after it.
    fn remember_false_alarms(
        &mut self,
        wf: &WindowFrame,
        labels: &[Association],
        held: &[(usize, TargetId)],
        rejected: &[Rejection],
    ) {
        let returns = labels
            .iter()
            .enumerate()
            .filter(|(j, l)| {
                **l == Association::FalseAlarm
                    && !held.iter().any(|h| h.0 == *j)
                    && !rejected.iter().any(|r| r.obs == *j)
            })
            .filter_map(|(j, _)| wf.frame.observations.get(j).map(|z| (j, *z)))
            .collect();
        let v = self.post_map().vehicle();
        self.retro_buf.push_back(RetroFrame {
            index: wf.index,
            pose: [v[0], v[1], v[2]],
            odo: wf.frame.odometry,
            returns,
        });
        // a track is confirmed at most `confirm_n` frames after its first detection
        let keep = self.params.retro_frames + self.params.confirm_n + 1;
        while self.retro_buf.len() > keep {
            self.retro_buf.pop_front();
        }
    }

    /// Fuses into the new target `id` (confirmed at window frame `wf`, first detected in
    /// frame `first`) the remembered false alarms of the `retro_frames` frames before
    /// `first` that gate with it, the nearest per frame (see
    /// [`TrackerParams::retro_frames`]).
    fn retrodict(&mut self, id: TargetId, first: u64, wf: &WindowFrame) -> Result<(), TrackError> {
        let w = self.params.retro_frames as u64;
        let gamma = self.gate.gamma(2);
        let post = self.post_map_ref();
        let v = post.vehicle();
        // Pose of `wf`'s vehicle frame in the remembered frame's, composed from the
        // odometry steps in between (newest first), and the sum of their covariances;
        // `None` without odometry: then the committed poses' difference.
        let step = |o: &Option<crate::slam::Odometry>| o.as_ref().map(|o| [o.dx, o.dy, o.dpsi]);
        let compose = |a: [f64; 3], b: [f64; 3]| {
            let (c, s) = (a[2].cos(), a[2].sin());
            [
                a[0] + c * b[0] - s * b[1],
                a[1] + s * b[0] + c * b[1],
                a[2] + b[2],
            ]
        };
        let mut rel = step(&wf.frame.odometry);
        let mut qsum = wf
            .frame
            .odometry
            .as_ref()
            .map_or_else(Matrix3::zeros, |o| o.Q);
        let mut picks: Vec<(usize, usize, Observation)> = Vec::new();
        for (bi, rf) in self.retro_buf.iter().enumerate().rev() {
            if rf.index >= wf.index {
                continue;
            }
            if rf.index < first && rf.index + w >= first {
                let t = rel.unwrap_or_else(|| {
                    // the committed poses' difference, in the remembered frame
                    let (c, s) = (rf.pose[2].cos(), rf.pose[2].sin());
                    let (dx, dy) = (v[0] - rf.pose[0], v[1] - rf.pose[1]);
                    [c * dx + s * dy, -s * dx + c * dy, v[2] - rf.pose[2]]
                });
                let (c, s) = (t[2].cos(), t[2].sin());
                let rot = Matrix2::new(c, s, -s, c);
                let mut best: Option<(f64, usize, Observation)> = None;
                for (ri, (_, z)) in rf.returns.iter().enumerate() {
                    // into `wf`'s vehicle frame
                    let (dx, dy) = (z.x - t[0], z.y - t[1]);
                    let (x, y) = (c * dx + s * dy, -s * dx + c * dy);
                    let (rxy, rf2) = post.obs_R(z);
                    let infl = 0.5 * (qsum[(0, 0)] + qsum[(1, 1)]) + (x * x + y * y) * qsum[(2, 2)];
                    let r2 = rot * rxy * rot.transpose() + Matrix2::identity() * infl;
                    let mut R = Matrix4::zeros();
                    R.fixed_view_mut::<2, 2>(0, 0).copy_from(&r2);
                    R[(2, 2)] = rf2[0];
                    R[(3, 3)] = rf2[1];
                    let zr = Observation {
                        x,
                        y,
                        size: z.size,
                        phi1: z.phi1,
                        R: Some(R),
                    };
                    let Some(d2) = post.innovation(id, &zr).ok().and_then(|i| i.d2()) else {
                        continue;
                    };
                    if d2 <= gamma && best.as_ref().is_none_or(|b| d2 < b.0) {
                        best = Some((d2, ri, zr));
                    }
                }
                if let Some((_, ri, zr)) = best {
                    picks.push((bi, ri, zr));
                }
            }
            rel = match (step(&rf.odo), rel) {
                (Some(o), Some(r)) => Some(compose(o, r)),
                _ => None,
            };
            if let Some(o) = &rf.odo {
                qsum += o.Q;
            }
        }
        for (bi, ri, zr) in picks {
            let post = self.post_map();
            if post.update(id, &zr).is_ok() {
                let rf = &mut self.retro_buf[bi];
                let (j, _) = rf.returns.remove(ri);
                self.retro_out.push((rf.index, j, id));
            }
        }
        Ok(())
    }

    /// [`Self::post_map`], read-only.
    fn post_map_ref(&self) -> &StochasticMap {
        if self.window.is_empty() {
            &self.current
        } else {
            &self.snaps[0]
        }
    }

    /// The map right after the oldest window frame (after it was popped: the next
    /// snapshot, or the current map when the window is empty).
    fn post_map(&mut self) -> &mut StochasticMap {
        if self.window.is_empty() {
            &mut self.current
        } else {
            &mut self.snaps[0]
        }
    }

    /// Prunes the hypotheses that disagree with the best on the oldest frame and pops that
    /// frame (its best labels, the frame, and the gate's rejections when it was applied).
    fn pop_oldest(&mut self) -> (Vec<Association>, WindowFrame, Vec<Rejection>, Vec<usize>) {
        for c in &mut self.clusters {
            let best = c.hyps[0].hist[0].clone();
            c.hyps.retain(|h| h.hist[0] == best);
        }
        let labels = self.best_labels(0);
        let wf = self.window.pop_front().expect("window not empty");
        if !self.snaps.is_empty() {
            if let Some(m) = self.snaps.pop_front() {
                self.spare.push(m);
            }
        }
        for c in &mut self.clusters {
            for h in &mut c.hyps {
                h.hist.pop_front();
            }
        }
        if !self.applied.is_empty() {
            self.applied.remove(0);
        }
        let rejected = if self.applied_rej.is_empty() {
            Vec::new()
        } else {
            self.applied_rej.remove(0)
        };
        let held = if self.applied_held.is_empty() {
            Vec::new()
        } else {
            self.applied_held.remove(0)
        };
        (labels, wf, rejected, held)
    }

    /// Committed detections and ages of the tentative tracks over frame `wf_index`: per
    /// cluster, the tracks to confirm (with the observation that confirms them) and the
    /// tracks to drop.
    #[allow(clippy::type_complexity)]
    fn count_committed(
        &mut self,
        wf_index: u64,
        labels: &[Association],
    ) -> Vec<(Vec<(TrackKey, usize)>, Vec<TrackKey>)> {
        let (cm, cn) = (self.params.confirm_m, self.params.confirm_n);
        let score = self.score;
        let early = self.params.confirm_early && score.is_none();
        let idx: Vec<u64> = self.window.iter().map(|w| w.index).collect();
        let mut plan = Vec::with_capacity(self.clusters.len());
        for cl in self.clusters.iter_mut() {
            let mut to_confirm: Vec<(TrackKey, usize)> = Vec::new();
            let mut to_drop: Vec<TrackKey> = Vec::new();
            for (hi, h) in cl.hyps.iter_mut().enumerate() {
                let hist = &h.hist;
                for t in &mut h.tracks {
                    if t.key.frame > wf_index {
                        continue;
                    }
                    t.c_age += 1;
                    let det = labels.iter().position(|l| is_track(l, t.key));
                    if det.is_some() {
                        t.c_hits += 1;
                    }
                    // early: the best hypothesis's later window frames already hold the
                    // detections the rule needs
                    let ahead = if early && hi == 0 && det.is_some() {
                        let key = t.key;
                        (0..hist.len().min(idx.len()))
                            .filter(|&w| idx[w] < key.frame + cn as u64)
                            .filter(|&w| hist[w].iter().any(|(_, a)| is_track(a, key)))
                            .count()
                    } else {
                        0
                    };
                    let (confirm, drop) = match &score {
                        None => (
                            t.c_hits + ahead >= cm && t.c_age <= cn,
                            t.c_age >= cn && t.c_hits < cm,
                        ),
                        Some(s) => {
                            t.c_llr += t.pending.pop_front().unwrap_or(0.0);
                            t.c_peak = t.c_peak.max(t.c_llr);
                            (
                                t.c_llr >= s.confirm_llr,
                                t.c_llr < t.c_peak + s.delete_llr || t.c_age >= s.max_age,
                            )
                        }
                    };
                    if let Some(j) = det {
                        if confirm && !to_confirm.iter().any(|e| e.0 == t.key) {
                            to_confirm.push((t.key, j));
                        }
                    }
                    if drop && !to_drop.contains(&t.key) {
                        to_drop.push(t.key);
                    }
                }
            }
            plan.push((to_confirm, to_drop));
        }
        plan
    }

    /// Confirms the tentative tracks whose committed detections reached the rule in frame
    /// `wf` (augmenting the map after that frame, or merging into a confirmed target it
    /// duplicates) and drops the tracks that cannot. Returns the confirmations and the
    /// frame's labels with the confirming detections relabelled.
    #[allow(clippy::type_complexity)]
    fn confirm_tracks(
        &mut self,
        wf: &WindowFrame,
        labels: &[Association],
    ) -> Result<(Vec<(TrackKey, TargetId)>, Vec<Association>), TrackError> {
        let plan = self.count_committed(wf.index, labels);
        let mut confirmed = Vec::new();
        let mut final_labels = labels.to_vec();
        for (ci, (to_confirm, mut to_drop)) in plan.into_iter().enumerate() {
            for (key, j) in to_confirm {
                let n_before = self.post_map().n_targets();
                let id = self.confirm_one(&wf.frame.observations[j])?;
                if self.params.retro_frames > 0 && self.post_map().n_targets() > n_before {
                    self.retrodict(id, key.frame, wf)?;
                }
                self.key_to_target.insert(key, id);
                self.miss_counts.insert(id, 0);
                if let Some(c) = &mut self.closer {
                    c.born(id, wf.index);
                }
                confirmed.push((key, id));
                final_labels[j] = Association::Target(id);
                to_drop.push(key);
            }
            for h in &mut self.clusters[ci].hyps {
                h.tracks.retain(|t| !to_drop.contains(&t.key));
            }
        }
        Ok((confirmed, final_labels))
    }

    /// The map target a track confirmed by observation `z` becomes: a confirmed target it
    /// duplicates (see [`Mht::with_duplicate_merge`]) or a new one.
    fn confirm_one(&mut self, z: &Observation) -> Result<TargetId, TrackError> {
        let merge_gamma = self.merge_gamma;
        let post = self.post_map();
        let dup = merge_gamma.and_then(|g| {
            let zp = Observation {
                size: None,
                phi1: None,
                ..*z
            };
            post.ids()
                .iter()
                .filter_map(|&id| {
                    let d2 = post.innovation(id, &zp).ok()?.d2()?;
                    (d2 < g).then_some((d2, id))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, id)| id)
        });
        Ok(match dup {
            Some(id) => id,
            None => post.augment(z)?,
        })
    }

    /// Confirmed-target deletion after `delete_misses` consecutive in-view misses (a
    /// held revisit is a detection, not a miss).
    fn delete_missed(
        &mut self,
        wf: &WindowFrame,
        final_labels: &[Association],
        held: &[(usize, TargetId)],
    ) -> Result<Vec<TargetId>, TrackError> {
        let mut deleted = Vec::new();
        if self.params.delete_misses == 0 {
            return Ok(deleted);
        }
        let dm = self.params.delete_misses;
        for id in &wf.in_view {
            if self.post_map().index_of(*id).is_none() {
                continue;
            }
            let seen =
                final_labels.contains(&Association::Target(*id)) || held.iter().any(|h| h.1 == *id);
            let c = self.miss_counts.entry(*id).or_insert(0);
            if seen {
                *c = 0;
            } else {
                *c += 1;
                if *c >= dm {
                    self.miss_counts.remove(id);
                    self.post_map().remove(*id)?;
                    deleted.push(*id);
                }
            }
        }
        Ok(deleted)
    }

    /// Loop closure after committing frame `frame` (labels `final_labels`): when the closer finds the recently confirmed landmarks to be
    /// duplicates of old ones, fuses them in the map after that frame and relabels every
    /// reference to a removed target (the caller replays the window).
    fn close_loops(
        &mut self,
        frame: u64,
        final_labels: &mut [Association],
    ) -> Result<(), TrackError> {
        let Some(mut closer) = self.closer.take() else {
            return Ok(());
        };
        for a in final_labels.iter() {
            if let Association::Target(id) = a {
                closer.observed(*id, frame);
            }
        }
        let found = closer.find(self.post_map(), frame);
        let res = match found {
            Some(pairs) => {
                if let Some((m, moves)) = closer.pre_align(self.post_map(), frame, &pairs) {
                    self.pre_align(&m, &moves)?;
                }
                self.apply_merges(&mut closer, &pairs, final_labels)
            }
            None => Ok(()),
        };
        self.closer = Some(closer);
        res
    }

    /// Moves the vehicle and the targets `moves` (with the fraction of the motion each
    /// gets) by the loop closure's rigid motion `m` (means only).
    fn pre_align(&mut self, m: &RigidMotion, moves: &[(TargetId, f64)]) -> Result<(), TrackError> {
        let map = self.post_map();
        for &(id, a) in moves {
            let Some(e) = map.target(id) else { continue };
            map.set_target_position(id, m.apply([e.x[0], e.x[1]], a))?;
        }
        let (v, _) = map.pose();
        let p = m.apply([v[0], v[1]], 1.0);
        map.set_vehicle_pose([p[0], p[1], v[2] + m.theta])?;
        Ok(())
    }

    /// Fuses `(kept, removed)` pairs in the map after the committed frame and relabels.
    fn apply_merges(
        &mut self,
        closer: &mut LoopCloser,
        pairs: &[(TargetId, TargetId)],
        final_labels: &mut [Association],
    ) -> Result<(), TrackError> {
        let var = closer.params().merge_sigma.powi(2);
        self.post_map().merge_targets(pairs, var)?;
        let alias: HashMap<TargetId, TargetId> = pairs.iter().map(|&(k, d)| (d, k)).collect();
        let map_id = |id: &mut TargetId| {
            if let Some(k) = alias.get(id) {
                *id = *k;
            }
        };
        let relabel = |a: &mut Association| {
            if let Association::Target(id) = a {
                if let Some(k) = alias.get(id) {
                    *id = *k;
                }
            }
        };
        final_labels.iter_mut().for_each(relabel);
        for v in self.key_to_target.values_mut() {
            map_id(v);
        }
        for c in &mut self.clusters {
            for h in &mut c.hyps {
                for fr in &mut h.hist {
                    fr.iter_mut().for_each(|(_, a)| relabel(a));
                }
            }
        }
        for wf in &mut self.window {
            wf.settled.iter_mut().flatten().for_each(relabel);
            wf.in_view.iter_mut().for_each(map_id);
            wf.in_view.dedup();
        }
        for &(k, d) in pairs {
            let m = self.miss_counts.remove(&d);
            if let Some(m) = m {
                let e = self.miss_counts.entry(k).or_insert(m);
                *e = (*e).min(m);
            }
            closer.merged(k, d);
            self.merged.push((d, k));
        }
        self.changed_by_merge = true;
        Ok(())
    }

    /// Clusters left with one hypothesis: labels become settled, tracks become singleton
    /// clusters (exact: a single hypothesis factors).
    fn dissolve(&mut self) {
        let clusters = std::mem::take(&mut self.clusters);
        for c in clusters {
            if c.hyps.len() > 1 {
                self.clusters.push(c);
                continue;
            }
            let h = c.hyps.into_iter().next().expect("one hypothesis");
            for (w, v) in h.hist.iter().enumerate() {
                for &(j, a) in v {
                    self.window[w].settled[j as usize] = Some(a);
                }
            }
            for t in h.tracks {
                self.clusters.push(Cluster {
                    hyps: vec![Hyp {
                        log_p: 0.0,
                        tracks: vec![t],
                        hist: (0..self.window.len()).map(|_| Vec::new()).collect(),
                    }],
                });
            }
        }
    }

    pub(crate) fn flush(&mut self) -> Result<FrameOutcome, TrackError> {
        let mut out = FrameOutcome {
            frame: self.frame_count.saturating_sub(1),
            labels: Vec::new(),
            committed: Vec::new(),
            confirmed: Vec::new(),
            deleted: Vec::new(),
            innovations: Vec::new(),
            merged: Vec::new(),
            retro: Vec::new(),
            diagnostics: Diagnostics::default(),
        };
        while !self.window.is_empty() {
            let (cf, conf, del) = self.commit_oldest()?;
            let changed = !conf.is_empty() || !del.is_empty() || self.changed_by_merge;
            self.changed_by_merge = false;
            out.committed.push(cf);
            out.confirmed.extend(conf);
            out.deleted.extend(del);
            if changed && !self.window.is_empty() {
                out.diagnostics.replayed = true;
                out.innovations = self.replay_from(0)?;
            }
            self.dissolve();
        }
        self.applied.clear();
        self.applied_rej.clear();
        self.applied_held.clear();
        out.merged = std::mem::take(&mut self.merged);
        out.retro = std::mem::take(&mut self.retro_out);
        Ok(out)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::slam::{MapParams, Observation, ObservationFrame};
    use crate::track::scenario::Sim;
    use crate::track::Gnn;
    use nalgebra::{Matrix6, Vector6};

    /// Association statistics of one run.
    #[derive(Debug, Default)]
    pub struct Stats {
        pub true_returns: usize,
        pub correct: usize,
        pub clutter: usize,
        pub clutter_ok: usize,
        pub map_targets: usize,
        pub false_targets: usize,
        pub found: usize,
    }

    /// Run an associator over `frames` frames of `sim`, committing at the end; label
    /// decisions are scored against the truth after resolving track keys.
    pub fn run<A: Associator>(a: &mut A, sim: &mut Sim, frames: usize, dt: f64) -> Stats {
        let mut truths = Vec::new();
        let mut committed = Vec::new();
        let mut key_map: HashMap<TrackKey, TargetId> = HashMap::new();
        for k in 0..frames {
            if k > 0 {
                sim.advance(dt);
            }
            let (f, truth) = sim.frame();
            truths.push(truth);
            let out = a.step(&f).unwrap();
            key_map.extend(out.confirmed.iter().copied());
            committed.extend(out.committed);
        }
        let out = a.flush().unwrap();
        key_map.extend(out.confirmed.iter().copied());
        committed.extend(out.committed);
        assert_eq!(committed.len(), frames);
        // map target → truth index (nearest within 0.5 m)
        let map = a.map();
        let mut owner: HashMap<TargetId, Option<usize>> = HashMap::new();
        let mut st = Stats::default();
        let mut found = vec![false; sim.targets.len()];
        for t in map.targets() {
            let best = sim
                .targets
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p[0] - t.x[0]).hypot(p[1] - t.x[1])))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let o = best.filter(|b| b.1 < 0.5).map(|b| b.0);
            if let Some(i) = o {
                found[i] = true;
            } else {
                st.false_targets += 1;
            }
            owner.insert(t.id, o);
        }
        st.map_targets = map.n_targets();
        st.found = found.iter().filter(|&&f| f).count();
        for cf in &committed {
            let truth = &truths[cf.frame as usize];
            for (l, tr) in cf.labels.iter().zip(truth) {
                let id = match l {
                    Association::Target(id) => Some(*id),
                    Association::Tentative(q) | Association::NewTarget(q) => {
                        key_map.get(q).copied()
                    }
                    Association::FalseAlarm => None,
                };
                match tr {
                    Some(i) => {
                        st.true_returns += 1;
                        if id.and_then(|id| owner.get(&id).copied().flatten()) == Some(*i) {
                            st.correct += 1;
                        }
                    }
                    None => {
                        st.clutter += 1;
                        if id.is_none() {
                            st.clutter_ok += 1;
                        }
                    }
                }
            }
        }
        st
    }

    fn v0() -> Vector6<f64> {
        Vector6::new(0.0, 0.0, 0.0, 0.15, 0.02, 0.005)
    }

    #[test]
    fn clean_two_targets_build_the_map() {
        let mut sim = Sim::new(1, vec![[4.0, 1.0], [5.0, -1.5]], v0());
        let mut mht = Mht::new(sim.map(), TrackerParams::default()).unwrap();
        let st = run(&mut mht, &mut sim, 15, 1.0);
        assert_eq!(st.map_targets, 2, "{st:?}");
        assert_eq!(st.found, 2);
        assert_eq!(st.correct, st.true_returns, "{st:?}");
        // estimates within 3σ of the truth
        for t in mht.map().targets() {
            let e = sim
                .targets
                .iter()
                .map(|p| (p[0] - t.x[0]).hypot(p[1] - t.x[1]))
                .fold(f64::MAX, f64::min);
            assert!(
                e < 3.0 * (t.P[(0, 0)] + t.P[(1, 1)]).sqrt() + 1e-3,
                "error {e}"
            );
        }
    }

    #[test]
    fn near_targets_with_clutter_and_misses() {
        // two targets 0.4 m apart, four others; P_D = 0.9, 3 clutter returns per frame
        let targets = vec![
            [4.0, 1.0],
            [4.4, 1.0],
            [5.0, -1.5],
            [6.0, 0.5],
            [7.0, -2.0],
            [3.0, -0.5],
        ];
        let mut sim = Sim::new(5, targets, v0());
        sim.p_d = 0.9;
        sim.clutter = 3;
        let params = TrackerParams {
            fov: Some(sim.fov),
            ..TrackerParams::default()
        }
        .with_counts(3.0, 0.05, sim.fov.area());
        let mut mht = Mht::new(sim.map(), params).unwrap();
        let st = run(&mut mht, &mut sim, 40, 0.5);
        let acc = st.correct as f64 / st.true_returns as f64;
        // the same run with GNN, for comparison
        let mut sim2 = Sim::new(5, sim.targets.clone(), v0());
        sim2.p_d = 0.9;
        sim2.clutter = 3;
        let mut gnn = Gnn::new(sim2.map(), params).unwrap();
        let sg = run(&mut gnn, &mut sim2, 40, 0.5);
        eprintln!("near_targets: MHT {st:?}\nnear_targets: GNN {sg:?}");
        assert!(st.correct >= sg.correct, "MHT {st:?} vs GNN {sg:?}");
        assert!(acc >= 0.97, "association accuracy {acc}: {st:?}");
        assert_eq!(st.found, 6, "{st:?}");
        assert!(st.false_targets <= 1, "{st:?}");
        assert!(st.clutter_ok as f64 >= 0.9 * st.clutter as f64, "{st:?}");
    }

    #[test]
    fn clusters_and_superclusters() {
        let mut map = Sim::new(0, vec![], Vector6::zeros()).map();
        let a = map.augment(&Observation::xy(4.0, 1.0)).unwrap();
        let b = map.augment(&Observation::xy(4.0, 1.12)).unwrap();
        let c = map.augment(&Observation::xy(6.0, -2.0)).unwrap();
        let mut mht = Mht::new(map, TrackerParams::default()).unwrap();
        // obs 0 lies between a and b (in both gates), obs 1 on c, obs 2 far from everything
        let f = ObservationFrame::new(
            0.0,
            vec![
                Observation::xy(4.0, 1.06),
                Observation::xy(6.01, -2.0),
                Observation::xy(1.0, 3.0),
            ],
        );
        let out = mht.step(&f).unwrap();
        assert_eq!(out.diagnostics.clusters, 3);
        assert_eq!(out.diagnostics.superclusters, 1);
        assert!(out.diagnostics.gate_pairs >= 3);
        assert!(matches!(out.labels[0], Association::Target(id) if id == a || id == b));
        assert_eq!(out.labels[1], Association::Target(c));
        assert!(matches!(
            out.labels[2],
            Association::NewTarget(_) | Association::FalseAlarm
        ));
        // the ambiguous cluster keeps both alternatives (a and b) alive
        let amb = mht
            .engine
            .clusters
            .iter()
            .find(|cl| {
                cl.hyps
                    .iter()
                    .any(|h| h.hist.back().unwrap().iter().any(|e| e.0 == 0))
            })
            .unwrap();
        let alts: Vec<_> = amb
            .hyps
            .iter()
            .map(|h| h.hist.back().unwrap()[0].1)
            .collect();
        assert!(
            alts.contains(&Association::Target(a)) && alts.contains(&Association::Target(b)),
            "{alts:?}"
        );
    }

    #[test]
    fn pruning_bounds_hypotheses_under_heavy_clutter() {
        let mut sim = Sim::new(9, vec![[4.0, 1.0], [4.3, 1.2], [5.0, -1.5]], v0());
        sim.p_d = 0.8;
        sim.clutter = 15;
        let K = 4;
        let params = TrackerParams {
            max_hypotheses: K,
            fov: Some(sim.fov),
            ..TrackerParams::default()
        }
        .with_counts(15.0, 0.05, sim.fov.area());
        let mut mht = Mht::new(sim.map(), params).unwrap();
        for k in 0..25 {
            if k > 0 {
                sim.advance(0.5);
            }
            let (f, _) = sim.frame();
            let out = mht.step(&f).unwrap();
            for c in &mht.engine.clusters {
                assert!(c.hyps.len() <= K);
                assert!(c.hyps[0].log_p == 0.0);
                assert!(c
                    .hyps
                    .iter()
                    .all(|h| h.log_p <= 0.0 && h.log_p >= 1e-3f64.ln() - 1e-9));
                assert!(c
                    .hyps
                    .iter()
                    .all(|h| h.hist.len() == mht.engine.window.len()));
            }
            assert!(out.diagnostics.hypotheses <= K * mht.engine.clusters.len());
            // window never longer than n_scan after a step
            assert!(mht.engine.window.len() <= mht.params().n_scan);
        }
    }

    #[test]
    fn decisions_commit_n_scan_frames_later_and_flush_commits_the_rest() {
        let mut sim = Sim::new(2, vec![[4.0, 1.0], [5.0, -1.0]], v0());
        let params = TrackerParams {
            n_scan: 2,
            ..TrackerParams::default()
        };
        let mut mht = Mht::new(sim.map(), params).unwrap();
        for k in 0..6u64 {
            if k > 0 {
                sim.advance(1.0);
            }
            let (f, _) = sim.frame();
            let out = mht.step(&f).unwrap();
            let idx: Vec<u64> = out.committed.iter().map(|c| c.frame).collect();
            if k < 2 {
                assert!(idx.is_empty());
            } else {
                assert_eq!(idx, vec![k - 2]);
            }
        }
        let out = mht.flush().unwrap();
        assert_eq!(
            out.committed.iter().map(|c| c.frame).collect::<Vec<_>>(),
            vec![4, 5]
        );
        assert_eq!(mht.map().dim(), mht.committed_map().dim());
        assert_eq!(mht.map().state(), mht.committed_map().state());
    }

    #[test]
    fn bad_frames_are_errors_and_empty_frames_are_fine() {
        let sim = Sim::new(3, vec![], Vector6::zeros());
        let mut mht = Mht::new(sim.map(), TrackerParams::default()).unwrap();
        mht.step(&ObservationFrame::new(1.0, vec![Observation::xy(3.0, 0.0)]))
            .unwrap();
        let e = mht.step(&ObservationFrame::new(0.5, vec![])).unwrap_err();
        assert!(matches!(e, TrackError::TimeOrder { frame: 1, .. }), "{e}");
        let e = mht
            .step(&ObservationFrame::new(
                2.0,
                vec![Observation::xy(f64::NAN, 0.0)],
            ))
            .unwrap_err();
        assert!(e.to_string().contains("observation[0].x"), "{e}");
        assert!(mht.map().state().iter().all(|v| v.is_finite()));
        let out = mht.step(&ObservationFrame::new(2.0, vec![])).unwrap();
        assert!(out.labels.is_empty());
        let bad = TrackerParams {
            p_d: 1.5,
            ..TrackerParams::default()
        };
        assert!(matches!(
            Mht::new(sim.map(), bad),
            Err(TrackError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn false_confirmed_target_is_deleted_after_misses() {
        let mut map = Sim::new(0, vec![], Vector6::zeros()).map();
        let ghost = map.augment(&Observation::xy(4.0, 0.0)).unwrap();
        let params = TrackerParams {
            delete_misses: 3,
            n_scan: 1,
            fov: Some(crate::slam::FieldOfView::sector(0.3, 10.0, 1.5)),
            ..TrackerParams::default()
        };
        let mut mht = Mht::new(map, params).unwrap();
        let mut deleted = Vec::new();
        for k in 0..6 {
            let out = mht.step(&ObservationFrame::new(k as f64, vec![])).unwrap();
            deleted.extend(out.deleted);
        }
        assert_eq!(deleted, vec![ghost]);
        assert_eq!(mht.map().n_targets(), 0);
    }

    /// Monte-Carlo consistency: 2 targets, 20 frames, 20 seeds; the average NEES of the
    /// final vehicle pose lies in the 95 % χ² interval.
    #[test]
    fn monte_carlo_pose_nees_is_consistent() {
        use crate::track::metrics::{chi2_interval, pose_nees};
        use crate::track::metrics::{map_nees, nis};
        let runs = 20;
        let mut sum = 0.0;
        let (mut map_sum, mut map_dof) = (0.0, 0);
        let (mut nis_sum, mut nis_n) = (0.0, 0usize);
        for seed in 0..runs {
            let mut sim = Sim::new(100 + seed, vec![[4.0, 1.0], [5.0, -1.5]], v0());
            sim.params = MapParams {
                sigma_acc: [0.02, 0.02, 0.005],
                ..MapParams::default()
            };
            let mut mht = Mht::new(sim.map(), TrackerParams::default()).unwrap();
            for k in 0..20 {
                if k > 0 {
                    sim.advance(1.0);
                }
                let (f, _) = sim.frame();
                let out = mht.step(&f).unwrap();
                for (_, _, inn) in &out.innovations {
                    nis_sum += nis(inn).unwrap();
                    nis_n += 1;
                }
            }
            mht.flush().unwrap();
            let truth = nalgebra::Vector3::new(sim.v[0], sim.v[1], sim.v[2]);
            sum += pose_nees(mht.map(), &truth).unwrap();
            // map NEES: vehicle position + both targets (matched to the nearest truth)
            let pairs: Vec<(TargetId, [f64; 2])> = mht
                .map()
                .targets()
                .map(|t| {
                    let d = |p: &[f64; 2]| (p[0] - t.x[0]).hypot(p[1] - t.x[1]);
                    let p = sim.targets.iter().min_by(|a, b| d(a).total_cmp(&d(b)));
                    (t.id, *p.unwrap())
                })
                .collect();
            assert_eq!(pairs.len(), 2);
            let (v, d) = map_nees(mht.map(), [sim.v[0], sim.v[1]], &pairs).unwrap();
            map_sum += v;
            map_dof = d;
        }
        let avg = sum / runs as f64;
        let (lo, hi) = chi2_interval(3, runs as usize, 0.05);
        eprintln!("MC: pose NEES {avg} in [{lo}, {hi}]");
        assert!(
            avg >= lo && avg <= hi,
            "average pose NEES {avg} outside [{lo}, {hi}]"
        );
        let avg = map_sum / runs as f64;
        let (lo, hi) = chi2_interval(map_dof, runs as usize, 0.05);
        eprintln!("MC: map NEES {avg} in [{lo}, {hi}] dof {map_dof}");
        assert!(
            avg >= lo && avg <= hi,
            "average map NEES {avg} outside [{lo}, {hi}] (dof {map_dof})"
        );
        // NIS of the position part (2 dof) over all map updates of all runs
        let avg = nis_sum / nis_n as f64;
        let (lo, hi) = chi2_interval(2, nis_n, 0.05);
        eprintln!("MC: NIS {avg} in [{lo}, {hi}] n {nis_n}");
        assert!(
            avg >= lo && avg <= hi,
            "average NIS {avg} outside [{lo}, {hi}] ({nis_n} updates)"
        );
    }

    /// Every map update is gated, replays included: a labelled pair far outside the map
    /// target's gate is refused (returned, not fused); a consistent one is applied.
    #[test]
    fn apply_frame_refuses_updates_outside_the_gate() {
        let mut map = Sim::new(0, vec![], Vector6::zeros()).map();
        let id = map.augment(&Observation::xy(4.0, 1.0)).unwrap();
        let wf = WindowFrame {
            index: 7,
            frame: ObservationFrame::new(
                0.0,
                vec![Observation::xy(6.0, -1.0), Observation::xy(4.01, 1.0)],
            ),
            dt: 0.0,
            settled: vec![None, None],
            in_view: vec![id],
            world: Vec::new(),
        };
        let gate = Gate::new(0.99);
        let before = map.clone();
        // the far return labelled with the target: refused, the map untouched
        let labels = [Association::Target(id), Association::FalseAlarm];
        let (inn, rej) =
            Engine::apply_frame(&mut map, &wf, &labels, &HashMap::new(), &gate).unwrap();
        assert!(inn.is_empty());
        assert_eq!(rej.len(), 1);
        assert_eq!((rej[0].obs, rej[0].target), (0, id));
        assert!(rej[0].nis > gate.gamma(2), "{:?}", rej[0]);
        assert_eq!(map.state(), before.state());
        // the consistent return: applied
        let labels = [Association::FalseAlarm, Association::Target(id)];
        let (inn, rej) =
            Engine::apply_frame(&mut map, &wf, &labels, &HashMap::new(), &gate).unwrap();
        assert_eq!(inn.len(), 1);
        assert!(rej.is_empty());
        assert_ne!(map.state(), before.state());
    }

    /// With N = 0 the MHT still builds the map (every unassigned return starts a tentative
    /// track, as in GNN): the `--n-scan 0` empty-map bug.
    #[test]
    fn mht_with_n_scan_zero_builds_the_map() {
        let mut sim = Sim::new(1, vec![[4.0, 1.0], [5.0, -1.5]], v0());
        let params = TrackerParams {
            n_scan: 0,
            ..TrackerParams::default()
        };
        let mut mht = Mht::new(sim.map(), params).unwrap();
        let st = run(&mut mht, &mut sim, 15, 1.0);
        assert_eq!(st.map_targets, 2, "{st:?}");
        assert_eq!(st.found, 2, "{st:?}");
    }

    /// Score-based (LLR) confirmation: on the clutter scenario of
    /// `near_targets_with_clutter_and_misses` it builds the same map; a higher confirmation
    /// threshold confirms later, and an unreachable one never.
    #[test]
    fn score_confirmation_builds_the_map_and_its_threshold_acts() {
        let targets = vec![
            [4.0, 1.0],
            [4.4, 1.0],
            [5.0, -1.5],
            [6.0, 0.5],
            [7.0, -2.0],
            [3.0, -0.5],
        ];
        let make = || {
            let mut sim = Sim::new(5, targets.clone(), v0());
            sim.p_d = 0.9;
            sim.clutter = 3;
            sim
        };
        let sim0 = make();
        let params = TrackerParams {
            fov: Some(sim0.fov),
            ..TrackerParams::default()
        }
        .with_counts(3.0, 0.05, sim0.fov.area());
        let wald = ScoreConfirmation::wald(1e-3, 0.05, 8).unwrap();
        assert!((wald.confirm_llr - (0.95f64 / 1e-3).ln()).abs() < 1e-12);
        assert!((wald.delete_llr - (0.05f64 / 0.999).ln()).abs() < 1e-12);
        assert!(ScoreConfirmation::wald(0.0, 0.1, 8).is_err());
        assert!(ScoreConfirmation::wald(1e-3, 0.1, 0).is_err());
        // first frame at which a target is confirmed, and the run's statistics
        let first_confirmation = |s: ScoreConfirmation| {
            let mut sim = make();
            let mut mht = Mht::new(sim.map(), params)
                .unwrap()
                .with_score_confirmation(s);
            let mut first = None;
            for k in 0..40 {
                if k > 0 {
                    sim.advance(0.5);
                }
                let (f, _) = sim.frame();
                let out = mht.step(&f).unwrap();
                if first.is_none() && !out.confirmed.is_empty() {
                    first = Some(k);
                }
            }
            first
        };
        let mut sim = make();
        let mut mht = Mht::new(sim.map(), params)
            .unwrap()
            .with_score_confirmation(wald);
        let st = run(&mut mht, &mut sim, 40, 0.5);
        eprintln!("score confirmation: {st:?}");
        let acc = st.correct as f64 / st.true_returns as f64;
        assert!(acc >= 0.95, "association {acc}: {st:?}");
        assert_eq!(st.found, 6, "{st:?}");
        assert!(st.false_targets <= 1, "{st:?}");
        let low = first_confirmation(ScoreConfirmation {
            confirm_llr: 2.0,
            ..wald
        })
        .expect("confirms");
        let high = first_confirmation(ScoreConfirmation {
            confirm_llr: 25.0,
            ..wald
        })
        .expect("confirms");
        assert!(high > low, "threshold 25 confirms at {high}, 2 at {low}");
        let never = first_confirmation(ScoreConfirmation {
            confirm_llr: 1e9,
            ..wald
        });
        assert_eq!(never, None);
    }

    /// The GNN's tentative track carries the return's own noise only (the pose covariance
    /// is added at every prediction, so counting it at birth too grew its gate with the
    /// drift); the MHT's keeps `to_world`'s (pose + return), as measured best for it.
    #[test]
    fn gnn_tentative_track_covariance_leaves_out_the_pose() {
        let mut P0 = Matrix6::from_diagonal(&Vector6::new(1e-6, 1e-6, 1e-8, 1e-4, 1e-4, 1e-6));
        // a drifted vehicle: 1 m in position, 5° in heading
        P0[(0, 0)] = 1.0;
        P0[(1, 1)] = 1.0;
        P0[(2, 2)] = 5f64.to_radians().powi(2);
        let v = Vector6::new(0.0, 0.0, 0.3, 0.0, 0.0, 0.0);
        let map = StochasticMap::new(MapParams::default(), v, P0).unwrap();
        let z = Observation::xy(6.0, 1.0);
        let key = TrackKey { frame: 0, obs: 0 };
        let g = Engine::new(map.clone(), TrackerParams::default(), Mode::Gnn).unwrap();
        let m = Engine::new(map, TrackerParams::default(), Mode::Mht).unwrap();
        let (tg, tm) = (g.new_track(key, &z), m.new_track(key, &z));
        assert!((tg.p - tm.p).norm() < 1e-12, "same position");
        // GNN: R rotated by the heading, nothing more
        let (Rxy, _) = g.current.obs_R(&z);
        let (sn, c) = 0.3f64.sin_cos();
        let G = Matrix2::new(c, -sn, sn, c);
        let want = G * Rxy * G.transpose();
        assert!((tg.Pp - want).norm() < 1e-12, "{} vs {want}", tg.Pp);
        // MHT: the pose's share is in (metres here, against the return's decimetres)
        assert!(
            tm.Pp.trace() > tg.Pp.trace() + 1.0,
            "{} vs {}",
            tm.Pp,
            tg.Pp
        );
    }

    /// GNN: a return inside a confirmed target's new-track exclusion region neither starts
    /// nor feeds a tentative track (it is the target's or clutter); without the rule a
    /// tentative track born just outside the region took it.
    #[test]
    fn gnn_excluded_return_does_not_feed_a_tentative_track() {
        let sim = Sim::new(1, vec![[5.0, 0.0]], v0());
        let frame = |t: f64, obs: Vec<Observation>| ObservationFrame::new(t, obs);
        let params = TrackerParams {
            confirm_m: 3,
            confirm_n: 3,
            gate_probability: 0.9999,
            ..TrackerParams::default()
        };
        let mut gnn = Gnn::new(sim.map(), params)
            .unwrap()
            .with_new_track_exclusion(0.999999);
        let mut keys: HashMap<TrackKey, TargetId> = HashMap::new();
        let mut committed = Vec::new();
        // the landmark at (5, 0) is confirmed over 4 frames (the vehicle stands still)
        for k in 0..4 {
            let out = gnn
                .step(&frame(k as f64 * 0.1, vec![Observation::xy(5.0, 0.0)]))
                .unwrap();
            keys.extend(out.confirmed.iter().copied());
            committed.extend(out.committed);
        }
        assert_eq!(gnn.map().n_targets(), 1);
        let lm = gnn.map().targets().next().unwrap().id;
        // a return 0.4 m off (outside the region, ≈ 0.3 m) starts a tentative track; the
        // next one, 0.25 m from the landmark and 0.15 m from that track, lies in both the
        // region and the track's gate
        let t = 0.4;
        let out = gnn
            .step(&frame(
                t,
                vec![Observation::xy(5.0, 0.0), Observation::xy(5.0, 0.4)],
            ))
            .unwrap();
        committed.extend(out.committed);
        let out = gnn
            .step(&frame(t + 0.1, vec![Observation::xy(5.0, 0.25)]))
            .unwrap();
        committed.extend(out.committed);
        committed.extend(gnn.flush().unwrap().committed);
        let last = committed
            .iter()
            .find(|c| c.frame == 5)
            .expect("frame 5 committed");
        match last.labels[0] {
            Association::Target(id) => assert_eq!(id, lm),
            Association::FalseAlarm => {}
            ref other => panic!("excluded return fed {other:?}"),
        }
    }

    #[test]
    fn gnn_builds_the_same_clean_map() {
        let mut sim = Sim::new(1, vec![[4.0, 1.0], [5.0, -1.5]], v0());
        let mut gnn = Gnn::new(sim.map(), TrackerParams::default()).unwrap();
        let st = run(&mut gnn, &mut sim, 15, 1.0);
        assert_eq!(st.map_targets, 2);
        assert_eq!(st.correct, st.true_returns, "{st:?}");
        assert_eq!(gnn.params().n_scan, 0);
        assert_eq!(gnn.params().max_hypotheses, 1);
        let _ = Matrix6::<f64>::identity();
    }

    /// A static vehicle (pose σ 1 mm) with an MHT of `params` over `frames` frames 0.1 s
    /// apart, frame `k` holding the returns `returns(k)`; returns the committed frames and
    /// the MHT after the flush.
    fn static_run(
        params: TrackerParams,
        frames: usize,
        returns: impl Fn(usize) -> Vec<Observation>,
    ) -> (Vec<CommittedFrame>, Mht) {
        let map = StochasticMap::new(
            MapParams::default(),
            Vector6::zeros(),
            Matrix6::identity() * 1e-6,
        )
        .unwrap();
        let mut mht = Mht::new(map, params).unwrap();
        let mut committed = Vec::new();
        for k in 0..frames {
            let f = ObservationFrame::new(0.1 * k as f64, returns(k));
            committed.extend(mht.step(&f).unwrap().committed);
        }
        committed.extend(mht.flush().unwrap().committed);
        (committed, mht)
    }

    /// One landmark at (5, 0) seen on frames 0–2 (so it is confirmed), then nothing until
    /// `returns` (frame, x, y), over 80 frames.
    fn revisit_run(
        revisit_frames: usize,
        returns: &[(usize, f64, f64)],
    ) -> (Vec<CommittedFrame>, Mht) {
        let params = TrackerParams {
            delete_misses: 0,
            revisit_frames,
            ..TrackerParams::default()
        };
        static_run(params, 80, |k| {
            let mut obs = Vec::new();
            if k < 3 {
                obs.push(Observation::xy(5.0, 0.0));
            }
            for &(f, x, y) in returns {
                if f == k {
                    obs.push(Observation::xy(x, y));
                }
            }
            obs
        })
    }

    /// `revisit_frames`: after 57 frames unseen, a single return in the landmark's gate is
    /// held back (reported in `held`, a false alarm, the map untouched); two consistent
    /// returns in the window re-acquire it; with the rule off the single return is fused.
    #[test]
    fn a_lone_return_of_a_stale_target_is_held_two_consistent_ones_are_fused() {
        let x_of = |m: &Mht| m.map().targets().next().unwrap().x[0];
        let (base, m0) = revisit_run(20, &[]);
        assert_eq!(m0.map().n_targets(), 1);
        let x0 = x_of(&m0);
        assert!(base.iter().all(|c| c.held.is_empty()));
        // off: fused
        let (c, m) = revisit_run(0, &[(60, 5.15, 0.0)]);
        assert!(
            matches!(c[60].labels[0], Association::Target(_)),
            "{:?}",
            c[60].labels
        );
        assert!(c[60].held.is_empty());
        assert!(x_of(&m) > x0 + 1e-3, "{} vs {x0}", x_of(&m));
        // on: one return is held
        let (c, m) = revisit_run(20, &[(60, 5.15, 0.0)]);
        assert_eq!(c[60].labels[0], Association::FalseAlarm);
        assert_eq!(c[60].held.len(), 1, "{:?}", c[60]);
        assert_eq!(c[60].held[0].0, 0);
        assert_eq!(x_of(&m), x0);
        // on, and a second consistent return two frames later: both fused
        let (c, m) = revisit_run(20, &[(60, 5.15, 0.0), (62, 5.16, 0.01)]);
        for f in [60, 62] {
            assert!(
                matches!(c[f].labels[0], Association::Target(_)),
                "{f}: {:?}",
                c[f]
            );
            assert!(c[f].held.is_empty());
        }
        assert!(x_of(&m) > x0 + 1e-3);
        // a second return in the gate but inconsistent with the first: neither is fused
        let (c, m) = revisit_run(20, &[(60, 5.15, 0.0), (62, 4.85, 0.0)]);
        let held: usize = c.iter().map(|c| c.held.len()).sum();
        assert_eq!(held, 2, "{:?} {:?}", c[60], c[62]);
        assert_eq!(x_of(&m), x0);
        // a recent target is not stale: a single return is fused
        let (c, _) = revisit_run(20, &[(10, 5.15, 0.0)]);
        assert!(matches!(c[10].labels[0], Association::Target(_)));
    }

    /// `undetected_density`: `looks` empty frames see out to 10 m, then `blind` frames out
    /// to 3 m, then the field of view reaches 20 m and a return at 5 m (looked at `looks`
    /// times) and one at 15 m (never looked at) arrive; returns the best hypothesis's
    /// labels of that frame.
    fn undetected_run(density: f64, looks: usize, blind: usize) -> Vec<Association> {
        let map = StochasticMap::new(
            MapParams::default(),
            Vector6::zeros(),
            Matrix6::identity() * 1e-6,
        )
        .unwrap();
        let params = TrackerParams {
            undetected_density: density,
            ..TrackerParams::default()
        };
        let mut mht = Mht::new(map, params).unwrap();
        let half = FieldOfView::sector(0.0, 1.0, std::f64::consts::PI);
        for k in 0..looks + blind {
            let mut f = ObservationFrame::new(0.1 * k as f64, Vec::new());
            f.fov = Some(FieldOfView {
                range_max: if k < looks { 10.0 } else { 3.0 },
                ..half
            });
            mht.step(&f).unwrap();
        }
        let mut f = ObservationFrame::new(
            0.1 * (looks + blind) as f64,
            vec![Observation::xy(5.0, 0.0), Observation::xy(15.0, 0.0)],
        );
        f.fov = Some(FieldOfView {
            range_max: 20.0,
            ..half
        });
        mht.step(&f).unwrap().labels
    }

    /// With the undetected-landmark intensity a lone return where the sensor has not
    /// looked starts a track in the best hypothesis and one where it has looked is
    /// clutter: after 1 look at P_D 0.9 a tenth of the intensity is left, still above the
    /// clutter density; after 3, not — also when those looks are more than
    /// `UNDETECTED_FRAMES` old and live in the coverage grid. Off, both are clutter
    /// (β_FT 0.05 > β_NT 0.01).
    #[test]
    fn undetected_intensity_births_where_the_sensor_has_not_looked() {
        let new = |l: &Association| matches!(l, Association::NewTarget(_));
        let off = undetected_run(0.0, 30, 0);
        assert!(off.iter().all(|l| *l == Association::FalseAlarm), "{off:?}");
        for (looks, blind) in [(3, 0), (30, 0), (3, 40)] {
            let on = undetected_run(0.5, looks, blind);
            assert_eq!(on[0], Association::FalseAlarm, "{looks} {blind}: {on:?}");
            assert!(new(&on[1]), "{looks} {blind}: {on:?}");
        }
        for (looks, blind) in [(1, 0), (0, 0), (1, 40)] {
            let on = undetected_run(0.5, looks, blind);
            assert!(new(&on[0]) && new(&on[1]), "{looks} {blind}: {on:?}");
        }
    }

    /// `confirm_early`: the landmark starts from its first return and every return reaches
    /// the map; without it the map starts from the second and the first is lost.
    #[test]
    fn early_confirmation_fuses_the_first_detection() {
        let run = |early: bool| {
            let params = TrackerParams {
                delete_misses: 0,
                confirm_early: early,
                ..TrackerParams::default()
            };
            let (committed, mht) = static_run(params, 8, |k| match k {
                0 => vec![Observation::xy(5.0, 0.0)],
                1 | 2 => vec![Observation::xy(5.1, 0.0)],
                _ => Vec::new(),
            });
            let x = mht.map().targets().next().unwrap().x[0];
            (committed, x)
        };
        // three returns (5.0, 5.1, 5.1) from one place: early, their fusion (≈ 5.067);
        // late, the two at 5.1
        let (c, x) = run(true);
        assert!(
            matches!(c[0].labels[0], Association::Target(_)),
            "{:?}",
            c[0]
        );
        assert!((x - 5.0667).abs() < 0.01, "{x}");
        let (c, x) = run(false);
        assert!(
            !matches!(c[0].labels[0], Association::Target(_)),
            "{:?}",
            c[0]
        );
        assert!((x - 5.1).abs() < 0.005, "{x}");
    }

    /// `retro_frames`: a landmark's lone first return (frame 0), committed as clutter
    /// before its next returns (frames 5 and 6) confirm it, is fused into the new target
    /// and relabelled when it lies within the window before the first detection; a
    /// clutter return elsewhere is left alone, and so is everything with the rule off or
    /// a window too short.
    #[test]
    fn retrodiction_takes_the_first_sighting_committed_as_clutter() {
        // the vehicle drives forward `step` m per frame on odometry; the landmark stands
        // at x = 5 (world) and the returns are in the vehicle frame
        // (with early confirmation, as landmark runs have it, the later returns are fused
        // too)
        let new_mht = |retro: usize| {
            let params = TrackerParams {
                delete_misses: 0,
                confirm_early: true,
                retro_frames: retro,
                ..TrackerParams::default()
            };
            let map = StochasticMap::new(
                MapParams::default(),
                Vector6::zeros(),
                Matrix6::identity() * 1e-6,
            )
            .unwrap();
            Mht::new(map, params).unwrap()
        };
        let run_moving = |retro: usize, step: f64| {
            let mut mht = new_mht(retro);
            let mut retro = Vec::new();
            for k in 0..12 {
                let ahead = 5.0 + if k >= 5 { 0.2 } else { 0.0 } - step * k as f64;
                let obs = match k {
                    0 | 5 | 6 => vec![Observation::xy(ahead, 0.0)],
                    _ => Vec::new(),
                };
                let mut f = ObservationFrame::new(0.1 * k as f64, obs);
                if k > 0 {
                    f.odometry = Some(crate::slam::Odometry {
                        dx: step,
                        dy: 0.0,
                        dpsi: 0.0,
                        Q: nalgebra::Matrix3::identity() * 1e-8,
                    });
                }
                retro.extend(mht.step(&f).unwrap().retro);
            }
            retro.extend(mht.flush().unwrap().retro);
            let x = mht.map().targets().next().unwrap().x[0];
            (retro, x)
        };
        let run = |retro: usize| {
            let mut mht = new_mht(retro);
            let (mut committed, mut retro) = (Vec::new(), Vec::new());
            for k in 0..12 {
                let obs = match k {
                    0 => vec![Observation::xy(5.0, 0.0), Observation::xy(12.0, 8.0)],
                    5 | 6 => vec![Observation::xy(5.2, 0.0)],
                    _ => Vec::new(),
                };
                let out = mht
                    .step(&ObservationFrame::new(0.1 * k as f64, obs))
                    .unwrap();
                committed.extend(out.committed);
                retro.extend(out.retro);
            }
            let out = mht.flush().unwrap();
            committed.extend(out.committed);
            retro.extend(out.retro);
            let x = mht.map().targets().next().unwrap().x[0];
            (committed, retro, x, mht.map().n_targets())
        };
        // off: frame 0 committed as clutter and never relabelled; the target from 5.2
        let (c, r, x, n) = run(0);
        assert_eq!(c[0].labels[0], Association::FalseAlarm, "{:?}", c[0]);
        assert!(r.is_empty());
        assert!((x - 5.2).abs() < 0.005, "{x}");
        assert_eq!(n, 1);
        // on: the first sighting (frame 0, return 0) joins the target; the clutter return
        // at (12, 8) does not
        let (_, r, x, n) = run(10);
        assert_eq!(n, 1);
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!((r[0].0, r[0].1), (0, 0));
        assert!((x - 5.1333).abs() < 0.01, "{x}");
        // a window of 4 frames before the first detection (frame 5) does not reach frame 0
        let (_, r, x, _) = run(4);
        assert!(r.is_empty(), "{r:?}");
        assert!((x - 5.2).abs() < 0.005, "{x}");
        // moving 0.3 m per frame, the first return is carried to the confirming frame
        // through the odometry: the same world positions are fused
        let (r, x) = run_moving(10, 0.3);
        assert_eq!(r.len(), 1, "{r:?}");
        assert!((x - 5.1333).abs() < 0.01, "{x}");
        let (r, x) = run_moving(0, 0.3);
        assert!(r.is_empty());
        assert!((x - 5.2).abs() < 0.005, "{x}");
    }
}
