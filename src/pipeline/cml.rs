//! The CML pipeline (SPEC Part 1, issue 6): sonar frames → front end → blob features →
//! data association (Reid MHT or GNN, [`crate::track`]) → stochastic map
//! ([`crate::slam`]) → map, trajectory and metrics. Stage order only: the output files,
//! plots, CSV readers and the simulator glue are the app layer's [`crate::app::cml_io`]
//! (with the readers of `sequence.toml` and `--config FILE`); the parameter,
//! configuration and result types are the core layer's [`crate::params::cml`] and
//! [`crate::params::cml_result`], re-exported here.
//!
//! Two entry points feed the same back end:
//! - [`run_sequence`]: a folder of vigil sonar frames; the caller passes its front end (GPU
//!   or CPU) as a closure, so this module holds no GPU state. [`run_sequence_with`] takes a
//!   [`FrameSource`] instead and can overlap the front end of frame n + 1 (on the GPU)
//!   with the CPU stages of frame n.
//! - [`run_observations`]: observation frames from another front end, read from CSV with
//!   [`crate::app::cml_io::read_observations_csv`] /
//!   [`crate::app::cml_io::read_odometry_csv`].
//!
//! Handling of awkward input: frames must be in time order (a sequence whose times go back
//! is an error naming the file); gaps (an interval > 3× the median) are reported and the
//! filter predicts across them; frames with no returns still predict the vehicle and count
//! as misses for targets in view; non-finite numbers are rejected before they reach the
//! filter, naming the file, line and column.
#![allow(non_snake_case)]

use crate::frontend::{FrameSource, FrontEndOutput, Immediate};
use crate::image::Gray8;
use crate::slam::health::{self, HealthFrame, HealthParams};
use crate::slam::{
    FieldOfView, MapParams, Observation, ObservationFrame, Odometry, StochasticMap, TargetId,
};
use crate::sonar::features::blob_features;
use crate::sonar::frame::{to_head, Geometry, SonarSequence, SonarTruth};
use crate::track::scoring::{committed_pose_nees, score_run, ScoredFrame};
use crate::track::{metrics, Association, Associator, CommittedFrame, TrackError, TrackKey};
use nalgebra::{Matrix6, Vector6};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

// The parameter, configuration and result types live in the core layer; re-exported here
// so `vigil::pipeline::cml::CmlParams` and the other old paths keep working.
pub(crate) use crate::params::cml::NN_NEW_LANDMARK_PROBABILITY;
pub use crate::params::cml::{
    default_noise, fov_of, parse_sequence_config, shrink, AssociatorKind, CmlConfig, CmlError,
    CmlParams, ScoreRule, SensorConfig, TrackerConfig,
};
pub use crate::params::cml_result::{
    AssocScore, CmlResult, CmlStageTiming, FrameRecord, InnovationRecord, LabelledFrames, MapScore,
    SkippedFrame,
};

/// One frame handed to the back end.
struct FrameInput {
    /// Observations that are truncated detections (cut by the sector border).
    truncated: usize,
    t: f64,
    obs: Vec<Observation>,
    truth_labels: Vec<Option<usize>>,
    fov: Option<FieldOfView>,
    odometry: Option<Odometry>,
}

/// The association stage (CML's back end): the associator and the per-frame records.
struct AssociationStage {
    assoc: Box<dyn Associator>,
    frames: Vec<FrameRecord>,
    committed: Vec<CommittedFrame>,
    innovations: Vec<InnovationRecord>,
    truth: Option<SonarTruth>,
    track_s: f64,
    empty: usize,
    /// Tentative track → map target it became.
    confirmed: HashMap<TrackKey, TargetId>,
    truncated: usize,
    health: HealthParams,
    map_params: MapParams,
    p_d: f64,
    lateral_velocity_sigma: Option<f64>,
    /// Loop-closure merges `removed → kept` (committed labels are resolved through them).
    aliases: HashMap<TargetId, TargetId>,
    /// Frames whose pose a re-localisation moved.
    relocalised: Vec<usize>,
    /// Frames whose pose a loop closure or a re-localisation corrected (the step's own
    /// and the frames it committed).
    merge_frames: std::collections::HashSet<usize>,
    /// Committed returns relabelled by retrodiction (see [`CmlResult::retrodicted`]).
    retrodicted: usize,
}

/// Forward-velocity variance ((m/s)²) of the lateral-velocity pseudo-measurement: no
/// information on the speed (σ 10 m/s against vehicles of a few m/s at most).
const NO_SPEED_INFORMATION: f64 = 100.0;

/// The non-holonomic pseudo-measurement: vehicle-frame velocity (·, 0) with the lateral
/// component known to `sigma` and the forward one unknown.
fn lateral_constraint(sigma: f64) -> crate::slam::DeadReckoning {
    crate::slam::DeadReckoning {
        velocity: Some((
            nalgebra::Vector2::zeros(),
            nalgebra::Matrix2::new(NO_SPEED_INFORMATION, 0.0, 0.0, sigma * sigma),
        )),
        heading: None,
    }
}

impl AssociationStage {
    fn new(
        p: &CmlParams,
        truth: Option<SonarTruth>,
        fov: Option<&FieldOfView>,
        dt0: f64,
    ) -> Result<Self, CmlError> {
        p.validate().map_err(CmlError::Param)?;
        let x0 = Vector6::from_column_slice(&p.v0);
        let P0 = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| p.v0_sigma[i].powi(2)));
        let mut map = StochasticMap::new(p.map, x0, P0)?;
        if dt0 < 0.0 {
            return Err(CmlError::Param(format!(
                "start_time is {} s after the first frame",
                -dt0
            )));
        }
        // the prior holds at the start time: predict it to the first frame
        map.predict(dt0)?;
        let mut tp = p.resolved_tracker(fov);
        tp.use_features = p.use_features && tp.use_features;
        tp.validate().map_err(|e| CmlError::Param(e.to_string()))?;
        let score = p
            .score_confirmation
            .map(|r| r.confirmation())
            .transpose()
            .map_err(CmlError::Param)?;
        let opts = crate::track::AssociatorOptions {
            jcbb: p.jcbb,
            new_track_exclusion: p.new_track_exclusion,
            // the MHT merges a track confirmed inside the exclusion region into its target
            duplicate_merge: match p.associator {
                AssociatorKind::Mht => p.new_track_exclusion,
                _ => None,
            },
            score_confirmation: score,
            loop_closure: p.loop_closure,
        };
        let param = |e: TrackError| CmlError::Param(e.to_string());
        let assoc: Box<dyn Associator> = match p.associator {
            AssociatorKind::Mht => Box::new(opts.mht(map, tp).map_err(param)?),
            AssociatorKind::Gnn => Box::new(opts.gnn(map, tp).map_err(param)?),
            AssociatorKind::Nn => Box::new(
                crate::track::NearestNeighbour::new(map, tp, NN_NEW_LANDMARK_PROBABILITY)
                    .map_err(param)?,
            ),
        };
        Ok(Self {
            assoc,
            frames: Vec::new(),
            committed: Vec::new(),
            innovations: Vec::new(),
            truth,
            track_s: 0.0,
            empty: 0,
            confirmed: HashMap::new(),
            truncated: 0,
            health: p.health,
            map_params: p.map,
            p_d: p.tracker.p_d,
            lateral_velocity_sigma: p.lateral_velocity_sigma,
            aliases: HashMap::new(),
            relocalised: Vec::new(),
            merge_frames: Default::default(),
            retrodicted: 0,
        })
    }

    fn vehicle(&self) -> [f64; 6] {
        let v = self.assoc.map().vehicle();
        [v[0], v[1], v[2], v[3], v[4], v[5]]
    }

    /// Relabels the committed returns a newly confirmed target took as its earlier
    /// sightings ([`crate::track::FrameOutcome::retro`]).
    fn apply_retro(&mut self, retro: &[(u64, usize, crate::slam::TargetId)]) {
        for &(f, j, id) in retro {
            if let Some(l) = self
                .committed
                .iter_mut()
                .rev()
                .find(|c| c.frame == f)
                .and_then(|c| c.labels.get_mut(j))
            {
                *l = crate::track::Association::Target(id);
                self.retrodicted += 1;
            }
        }
    }

    fn step(&mut self, f: FrameInput, gap: bool) -> Result<(), CmlError> {
        let index = self.frames.len();
        let mut of = ObservationFrame::new(f.t, f.obs.clone());
        of.fov = f.fov;
        of.odometry = f.odometry;
        of.dead_reckoning = self.lateral_velocity_sigma.map(lateral_constraint);
        if f.obs.is_empty() {
            self.empty += 1;
        }
        self.truncated += f.truncated;
        let t0 = Instant::now();
        let out = self.assoc.step(&of).map_err(|error| CmlError::Track {
            frame: index,
            t: f.t,
            error,
        })?;
        self.track_s += t0.elapsed().as_secs_f64();
        self.committed.extend(out.committed.iter().cloned());
        self.apply_retro(&out.retro);
        self.confirmed.extend(out.confirmed.iter().copied());
        self.aliases.extend(out.merged.iter().copied());
        // A loop closure or re-localisation corrects the pose at this frame and at the
        // frames this step commits (the committed map takes the correction as it commits
        // them, n-scan frames behind).
        if !out.merged.is_empty() || out.diagnostics.relocalised {
            self.merge_frames.insert(index);
            self.merge_frames
                .extend(out.committed.iter().map(|c| c.frame as usize));
        }
        if out.diagnostics.relocalised {
            self.relocalised.push(index);
        }
        for (_, id, inn) in &out.innovations {
            if let Some(nis) = inn.d2() {
                self.innovations.push(InnovationRecord {
                    frame: index,
                    t: f.t,
                    target: *id,
                    nu: [inn.nu_xy[0], inn.nu_xy[1]],
                    sigma: [inn.S_xy[(0, 0)].sqrt(), inn.S_xy[(1, 1)].sqrt()],
                    nis,
                    dof: inn.dim(),
                });
            }
        }
        let map = self.assoc.map();
        let (pose, Pp) = map.pose();
        let v = map.vehicle();
        let truth_pose = self
            .truth
            .as_ref()
            .and_then(|t| t.pose_at(f.t))
            .map(|p| [p.x, p.y, p.psi]);
        let pose_nees = truth_pose
            .and_then(|tp| metrics::pose_nees(map, &nalgebra::Vector3::new(tp[0], tp[1], tp[2])));
        let mut pose_cov = [[0.0; 3]; 3];
        for (r, row) in pose_cov.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = Pp[(r, c)];
            }
        }
        self.frames.push(FrameRecord {
            index,
            t: f.t,
            obs: f.obs,
            truth_labels: f.truth_labels,
            labels: out.labels,
            state: [pose[0], pose[1], pose[2], v[3], v[4], v[5]],
            pose_cov,
            truth_pose,
            pose_nees,
            gap,
            hypotheses: out.diagnostics.hypotheses,
            targets: map.n_targets(),
            odometry: f.odometry,
            P_vv: map.P_vv(),
            rejected: 0,
            in_view: out.diagnostics.targets_in_view,
        });
        Ok(())
    }

    fn finish(mut self, p: &CmlParams) -> Result<CmlResult, CmlError> {
        let t0 = Instant::now();
        let n = self.frames.len();
        let out = self.assoc.flush().map_err(|error| CmlError::Track {
            frame: n,
            t: self.frames.last().map(|f| f.t).unwrap_or(0.0),
            error,
        })?;
        self.track_s += t0.elapsed().as_secs_f64();
        self.committed.extend(out.committed);
        self.apply_retro(&out.retro);
        self.confirmed.extend(out.confirmed.iter().copied());
        self.aliases.extend(out.merged.iter().copied());
        self.committed.sort_by_key(|c| c.frame);
        self.committed.dedup_by_key(|c| c.frame);
        self.resolve_merges();
        let map = self.assoc.map().clone();
        let rejected = self.apply_committed();
        let health = health::assess(&self.health_frames(), &self.map_params, &self.health);
        let scored: Vec<ScoredFrame<'_>> = self
            .frames
            .iter()
            .map(|f| ScoredFrame {
                index: f.index,
                labels: &f.labels,
                truth_labels: &f.truth_labels,
                truth_pose: f.truth_pose,
            })
            .collect();
        let scores = score_run(
            &scored,
            &self.committed,
            &self.confirmed,
            &map,
            self.truth.as_ref(),
        );
        drop(scored);
        Ok(CmlResult {
            associator: self.assoc.name(),
            frames: self.frames,
            committed: self.committed,
            innovations: self.innovations,
            map,
            timing: CmlStageTiming {
                track: self.track_s,
                ..Default::default()
            },
            gaps: Vec::new(),
            empty_frames: self.empty,
            truth: self.truth,
            score: scores.score,
            map_score: scores.map_score,
            health,
            skipped: Vec::new(),
            rejected,
            truncated: self.truncated,
            confirmed_keys: self.confirmed,
            map_nees: scores.map_nees,
            ospa: scores.ospa,
            images: Vec::new(),
            loop_closure_merges: self.aliases.len(),
            relocalised: self.relocalised,
            odometry_outliers: Vec::new(),
            sighting_noise_scale: p.sighting_noise_scale,
            odometry_noise: p.odometry_noise,
            retrodicted: self.retrodicted,
        })
    }

    /// Committed labels and confirmed keys naming a target that loop closure fused into
    /// another are resolved to the kept target.
    fn resolve_merges(&mut self) {
        use crate::track::resolve_merged;
        if self.aliases.is_empty() {
            return;
        }
        for c in &mut self.committed {
            for a in &mut c.labels {
                if let Association::Target(id) = a {
                    *id = resolve_merged(&self.aliases, *id);
                }
            }
        }
        for v in self.confirmed.values_mut() {
            *v = resolve_merged(&self.aliases, *v);
        }
    }

    /// The trajectory reports the committed estimate of each frame (final decisions), so
    /// its last row, the summary and map.json agree whatever the N-scan window. Returns the
    /// labelled updates the gate refused: (frame, observation, target, NIS).
    fn apply_committed(&mut self) -> Vec<(usize, usize, TargetId, f64)> {
        let mut rejected = Vec::new();
        for c in &self.committed {
            let Some(f) = self.frames.get_mut(c.frame as usize) else {
                continue;
            };
            f.state = c.vehicle;
            f.P_vv = c.P_vv;
            for (r, row) in f.pose_cov.iter_mut().enumerate() {
                for (k, v) in row.iter_mut().enumerate() {
                    *v = c.P_vv[(r, k)];
                }
            }
            f.targets = c.targets;
            f.rejected = c.rejected.len();
            f.pose_nees = f
                .truth_pose
                .and_then(|tp| committed_pose_nees(&c.vehicle, &c.P_vv, tp));
            for r in &c.rejected {
                rejected.push((c.frame as usize, r.obs, r.target, r.nis));
            }
        }
        rejected
    }

    /// What the health monitor sees of each frame.
    fn health_frames(&self) -> Vec<HealthFrame> {
        let mut per_frame: Vec<Vec<(f64, usize)>> = vec![Vec::new(); self.frames.len()];
        for i in &self.innovations {
            if let Some(v) = per_frame.get_mut(i.frame) {
                v.push((i.nis, i.dof));
            }
        }
        self.frames
            .iter()
            .zip(per_frame)
            .map(|(f, nis)| HealthFrame {
                index: f.index,
                t: f.t,
                vehicle: f.state,
                P_vv: f.P_vv,
                odometry: f.odometry,
                updates: nis.len(),
                nis,
                rejected: f.rejected,
                returns: f.obs.len(),
                in_view: f.in_view,
                miss_all_prob: (1.0 - self.p_d).max(0.0).powi(f.in_view as i32),
                map_corrected: self.merge_frames.contains(&f.index),
            })
            .collect()
    }
}

/// One frame's blobs as map observations: each position is skew-compensated from its column
/// time to the mid-sweep time with the vehicle state `v`, blobs cut by the sector border become
/// position-only returns with inflated noise (near-field ones are dropped), and each return
/// gets its true target when the truth is known. `run_sequence` and the streaming
/// [`stream::CmlStream`] both call it, so the two forms cannot drift apart.
/// Returns (observations, true-target labels, number of truncated returns).
pub(super) fn frame_observations(
    blobs: &[crate::sonar::Blob],
    m: &crate::sonar::frame::FrameMeta,
    v: &[f64; 6],
    truth: Option<&SonarTruth>,
    params: &CmlParams,
) -> (Vec<Observation>, Vec<Option<usize>>, usize) {
    let g = m.geometry;
    let t_ref = m.time + 0.5 * m.scan_duration;
    let mut obs = Vec::with_capacity(blobs.len());
    let mut truth_labels = Vec::with_capacity(blobs.len());
    let mut truncated = 0;
    for b in blobs {
        if b.truncated && (!params.keep_truncated || near_field(b, &g)) {
            continue;
        }
        let t_col = m.column_time(b.centroid_px[0]);
        let [mut x, mut y] = b.pos;
        if params.skew && m.scan_duration > 0.0 {
            // Head at t_col relative to the head at t_ref: z_ref = R(Δψ) z + R(ψ)ᵀ v Δt.
            let dt = t_col - t_ref;
            let (s, c) = (v[5] * dt).sin_cos();
            let (xr, yr) = (c * x - s * y, s * x + c * y);
            let (sp, cp) = v[2].sin_cos();
            let (dx, dy) = (v[3] * dt, v[4] * dt);
            x = xr + cp * dx + sp * dy;
            y = yr - sp * dx + cp * dy;
        }
        if b.truncated {
            // Cut by the sector border: the centroid is biased towards the inside by up
            // to the blob's extent, and size / φ1 describe only the visible part.
            truncated += 1;
            let mut R = params.map.noise.R(x, y);
            for (r, row) in b.cov_m.iter().enumerate() {
                for (c, v) in row.iter().enumerate() {
                    R[(r, c)] += params.truncated_noise * v;
                }
            }
            obs.push(Observation::xy(x, y).with_R(R));
        } else if params.extent_noise > 0.0 {
            let mut R = params.map.noise.R(x, y);
            for (r, row) in b.cov_m.iter().enumerate() {
                for (c, v) in row.iter().enumerate() {
                    R[(r, c)] += params.extent_noise * v;
                }
            }
            obs.push(observation(x, y, b.area_m2, b.phi1, params.use_features).with_R(R));
        } else {
            obs.push(observation(x, y, b.area_m2, b.phi1, params.use_features));
        }
        truth_labels.push(truth.and_then(|t| {
            let pose = t.pose_at(t_col)?;
            let mut best: Option<(usize, f64)> = None;
            for (ti, tt) in t.targets.iter().enumerate() {
                let [hx, hy] = to_head([pose.x, pose.y, pose.psi], [tt.x, tt.y]);
                let d = (hx - b.pos[0]).hypot(hy - b.pos[1]) - tt.radius;
                if d < params.truth_gate && !matches!(best, Some((_, bd)) if d >= bd) {
                    best = Some((ti, d));
                }
            }
            best.map(|b| b.0)
        }));
    }
    (obs, truth_labels, truncated)
}

/// A truncated blob touching the minimum-range rows of a polar frame, or in the first tenth
/// of its range span: the transducer's near field (ringing, which moves with the head), not
/// a target cut by the sector. Dropped.
fn near_field(b: &crate::sonar::Blob, g: &Geometry) -> bool {
    match g {
        Geometry::Polar(p) => {
            let r0 = p
                .range_of_row(b.bbox[1] as f64)
                .min(p.range_of_row(b.bbox[3] as f64));
            // also the first tenth of the range span, where the sector is so narrow that
            // near-field speckle touches the side borders
            r0 <= p.range_min + 1.5 * p.dr()
                || b.range < p.range_min + 0.1 * (p.range_max - p.range_min)
        }
        Geometry::SideScan(_) => false,
    }
}

/// Observation of a blob: position, optional features, `R` from the map's noise model.
pub(crate) fn observation(x: f64, y: f64, size: f64, phi1: f64, use_features: bool) -> Observation {
    let o = Observation::xy(x, y);
    if use_features {
        o.with_features(Some(size), Some(phi1))
    } else {
        o
    }
}

/// Runs the pipeline over a sequence folder. `fe` is the front end (e.g.
/// `|img| front_end.run(img, &params.frontend, Readback::default())`), `progress` is called
/// after each frame with the frame index. Each frame's front end runs before its CPU stages
/// and after those of the frame before; [`run_sequence_with`] overlaps them.
pub fn run_sequence<E: std::fmt::Display>(
    seq: &SonarSequence,
    params: &CmlParams,
    fe: impl FnMut(&Gray8) -> Result<FrontEndOutput, E>,
    progress: impl FnMut(usize),
) -> Result<CmlResult, CmlError> {
    run_sequence_with(seq, params, &mut Immediate(fe), false, progress)
}

/// A frame read and handed to the front end, or why it cannot be used.
enum Prepared<P> {
    Skipped(SkippedFrame),
    Submitted(crate::sonar::frame::Frame, P),
}

/// Reads frame `i` and submits it to the front end (load and submit times into `timing`).
fn prepare<F: FrameSource>(
    seq: &SonarSequence,
    i: usize,
    fe: &mut F,
    timing: &mut CmlStageTiming,
) -> Prepared<F::Pending> {
    let t0 = Instant::now();
    let frame = match seq.frame(i) {
        Ok(f) => f,
        Err(e) => {
            return Prepared::Skipped(SkippedFrame {
                index: i,
                path: seq.frames[i].0.clone(),
                reason: e.to_string(),
            })
        }
    };
    timing.load += t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let r = fe.submit(&frame.image, &frame.meta.geometry);
    timing.frontend += t1.elapsed().as_secs_f64();
    match r {
        Ok(p) => Prepared::Submitted(frame, p),
        Err(e) => Prepared::Skipped(front_end_failed(i, &frame, e)),
    }
}

fn front_end_failed(
    i: usize,
    frame: &crate::sonar::frame::Frame,
    e: impl std::fmt::Display,
) -> SkippedFrame {
    SkippedFrame {
        index: i,
        path: frame.path.clone(),
        reason: format!("front end failed: {e}"),
    }
}

/// Sidecars `SonarSequence::open` could not parse: reported as skipped (their index is the
/// position they would have had); the frame after each counts as a gap.
fn unreadable_of(seq: &SonarSequence) -> (Vec<SkippedFrame>, std::collections::HashSet<usize>) {
    let mut after_unreadable = std::collections::HashSet::new();
    let mut unreadable = Vec::new();
    for (i, path, reason) in &seq.unreadable {
        unreadable.push(SkippedFrame {
            index: *i,
            path: path.clone(),
            reason: format!("unreadable sidecar: {reason}"),
        });
        after_unreadable.insert(*i);
    }
    (unreadable, after_unreadable)
}

/// [`run_sequence`] on a [`FrameSource`]. With `overlap`, frame i + 1 is read and submitted
/// before frame i is collected, so its GPU work runs while the CPU stages of frame i
/// (features, association, map update) do; the result is identical either way.
pub fn run_sequence_with<F: FrameSource>(
    seq: &SonarSequence,
    params: &CmlParams,
    fe: &mut F,
    overlap: bool,
    mut progress: impl FnMut(usize),
) -> Result<CmlResult, CmlError> {
    let t_all = Instant::now();
    params
        .frontend
        .validate()
        .map_err(|e| CmlError::Param(e.to_string()))?;
    params.check_for_images().map_err(CmlError::Param)?;
    let fov0 = seq.frames.first().map(|(_, m)| fov_of(&m.geometry));
    let dt0 = seq.frames.first().map_or(0.0, |(_, m)| {
        m.time + 0.5 * m.scan_duration - params.start_time.unwrap_or(m.time)
    });
    let mut stage = AssociationStage::new(params, seq.truth.clone(), fov0.as_ref(), dt0)?;
    let gaps = seq.gaps();
    let mut timing = CmlStageTiming::default();
    let mut images = Vec::new();
    let mut skipped: Vec<SkippedFrame> = Vec::new();
    let (unreadable, after_unreadable) = unreadable_of(seq);
    let stride = seq.len().div_ceil(200).max(1);
    let mut ahead = None;
    for i in 0..seq.len() {
        // A frame that cannot be read, or whose front end fails, is skipped: the next frame
        // predicts across it as a gap, and the run reports it (exit 1 in the CLI).
        let cur = match ahead.take() {
            Some(p) => p,
            None => prepare(seq, i, fe, &mut timing),
        };
        if overlap && i + 1 < seq.len() {
            ahead = Some(prepare(seq, i + 1, fe, &mut timing));
        }
        let (frame, pending) = match cur {
            Prepared::Submitted(f, p) => (f, p),
            Prepared::Skipped(s) => {
                skipped.push(s);
                progress(i);
                continue;
            }
        };
        let t1 = Instant::now();
        let out = match fe.collect(pending) {
            Ok(o) => o,
            Err(e) => {
                skipped.push(front_end_failed(i, &frame, e));
                progress(i);
                continue;
            }
        };
        timing.frontend += t1.elapsed().as_secs_f64();
        let t2 = Instant::now();
        let m = &frame.meta;
        let g = m.geometry;
        let blobs = blob_features(&out.components, &g, params.blobs);
        let t_ref = m.time + 0.5 * m.scan_duration;
        let (obs, truth_labels, truncated) =
            frame_observations(&blobs, m, &stage.vehicle(), seq.truth.as_ref(), params);
        timing.features += t2.elapsed().as_secs_f64();
        let after_skip =
            skipped.last().is_some_and(|s| s.index + 1 == i) || after_unreadable.contains(&i);
        let stepped = stage.step(
            FrameInput {
                truncated,
                t: t_ref,
                obs,
                truth_labels,
                fov: Some(shrink(fov_of(&g), params.fov_margin)),
                odometry: None,
            },
            gaps.contains(&i) || after_skip,
        );
        if let Err(e) = stepped {
            // the frame read ahead is collected, so the front end keeps no slot for it
            if let Some(Prepared::Submitted(_, p)) = ahead.take() {
                let _ = fe.collect(p);
            }
            return Err(e);
        }
        if i % stride == 0 || i + 1 == seq.len() {
            let k = stage.frames.len() - 1;
            let s = stage.frames[k].state;
            images.push((k, g, frame.image, [s[0], s[1], s[2]]));
        }
        progress(i);
    }
    let mut r = stage.finish(params)?;
    // plot poses: the committed estimates of the kept frames
    for (k, _, _, pose) in &mut images {
        if let Some(f) = r.frames.get(*k) {
            *pose = [f.state[0], f.state[1], f.state[2]];
        }
    }
    timing.track = r.timing.track;
    timing.total = t_all.elapsed().as_secs_f64();
    r.timing = timing;
    r.gaps = gaps;
    r.images = images;
    skipped.extend(unreadable);
    skipped.sort_by_key(|s| s.index);
    r.skipped = skipped;
    Ok(r)
}

/// `frames` with `diag((σ_s d)², (σ_s d)², (σ_g Δt)²)` added to each frame's odometry
/// covariance ([`CmlParams::odometry_noise`] = `[σ_s, σ_g]`; `d` the frame's step length,
/// `Δt` the time since the previous frame, `dt0` for the first).
pub fn inflate_odometry(
    frames: &[ObservationFrame],
    noise: [f64; 2],
    dt0: f64,
) -> Vec<ObservationFrame> {
    let [ss, sg] = noise;
    let mut out = frames.to_vec();
    let mut prev_t: Option<f64> = None;
    for f in &mut out {
        let dt = prev_t.map_or(dt0, |t| f.t - t).max(0.0);
        prev_t = Some(f.t);
        if let Some(o) = &mut f.odometry {
            let d2 = o.dx * o.dx + o.dy * o.dy;
            o.Q[(0, 0)] += ss * ss * d2;
            o.Q[(1, 1)] += ss * ss * d2;
            o.Q[(2, 2)] += (sg * dt).powi(2);
        }
    }
    out
}

/// Runs the back end on observation frames (from CSV or another front end). `truth`
/// enables the error plots and metrics; per-observation truth labels go in `truth_labels`
/// (same shape as the frames, or empty).
pub fn run_observations(
    frames: &[ObservationFrame],
    truth_labels: &[Vec<Option<usize>>],
    truth: Option<SonarTruth>,
    params: &CmlParams,
    mut progress: impl FnMut(usize),
) -> Result<CmlResult, CmlError> {
    let t_all = Instant::now();
    let scaled;
    let params = match params.sighting_noise_scale {
        s if s != 1.0 => {
            let mut p = params.clone();
            let n = &mut p.map.noise;
            n.sigma_range *= s;
            n.sigma_bearing *= s;
            n.sigma_floor *= s;
            n.sigma_size *= s;
            n.sigma_phi1 *= s;
            scaled = p;
            &scaled
        }
        _ => params,
    };
    let s2 = params.sighting_noise_scale.powi(2);
    if params.map.odometry_bias.is_some() {
        // the bias states take the constant-velocity model's velocity slots: a frame
        // without odometry would not move the vehicle
        if let Some(i) = frames.iter().skip(1).position(|f| f.odometry.is_none()) {
            return Err(CmlError::Param(format!(
                "[tracker] odometry_bias = true needs odometry for every frame; frame {} has \
                 none (give --odometry)",
                i + 1
            )));
        }
    }
    let fov0 = frames.first().and_then(|f| f.fov).or(params.fov);
    let dt0 = frames
        .first()
        .map_or(0.0, |f| f.t - params.start_time.unwrap_or(f.t));
    let mut stage = AssociationStage::new(params, truth, fov0.as_ref(), dt0)?;
    let inflated;
    let frames = if params.odometry_noise != [0.0, 0.0] {
        inflated = inflate_odometry(frames, params.odometry_noise, dt0);
        &inflated[..]
    } else {
        frames
    };
    let mut screened;
    let (frames, odometry_outliers) = match &params.odometry_screen {
        Some(sc) if frames.iter().any(|f| f.odometry.is_some()) => {
            screened = frames.to_vec();
            let out = sc.apply(&mut screened);
            (&screened[..], out)
        }
        _ => (frames, Vec::new()),
    };
    let mut prev_t: Option<f64> = None;
    let mut dts = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        if let Some(p) = prev_t {
            if f.t <= p {
                return Err(CmlError::Input {
                    path: PathBuf::from("observations"),
                    reason: format!(
                        "frame {i}: time {} s is not after {} s (frames must be in time order)",
                        f.t, p
                    ),
                });
            }
            dts.push(f.t - p);
        }
        prev_t = Some(f.t);
    }
    let gaps = gaps_of(&dts);
    for (i, f) in frames.iter().enumerate() {
        f.validate().map_err(|e| CmlError::Input {
            path: PathBuf::from("observations"),
            reason: format!("frame {i}: {e}"),
        })?;
        let labels = truth_labels
            .get(i)
            .cloned()
            .unwrap_or_else(|| vec![None; f.observations.len()]);
        stage.step(
            FrameInput {
                truncated: 0,
                t: f.t,
                obs: f
                    .observations
                    .iter()
                    .map(|o| Observation {
                        R: o.R.map(|r| r * s2),
                        ..*o
                    })
                    .collect(),
                truth_labels: labels,
                fov: f.fov.or(params.fov).map(|v| shrink(v, params.fov_margin)),
                odometry: f.odometry,
            },
            gaps.contains(&i),
        )?;
        progress(i);
    }
    let mut r = stage.finish(params)?;
    r.timing.total = t_all.elapsed().as_secs_f64();
    r.gaps = gaps;
    r.odometry_outliers = odometry_outliers;
    if let Some(sc) = &params.odometry_screen {
        screen_health(&mut r, sc, frames.len());
    }
    if let Some(b) = &params.map.odometry_bias {
        bias_health(&mut r, b);
    }
    Ok(r)
}

/// Odometry bias estimates beyond 5× their prior 1σ (by default a 15 % scale error or
/// 1.4 °/s of gyro bias) are not a bias the prior allows: wrong units, a broken wheel
/// encoder, or a model the states do not fit. A health event, and the run is reported
/// `degraded` from the first frame past the bound.
fn bias_health(r: &mut CmlResult, b: &crate::slam::ekf::OdometryBias) {
    use crate::slam::ekf::{GYRO_STATE, SCALE_STATE};
    let checks = [
        (
            SCALE_STATE,
            b.scale_sigma,
            "odometry_scale_sigma",
            "scale error",
        ),
        (GYRO_STATE, b.gyro_sigma, "gyro_bias_sigma", "gyro bias"),
    ];
    for (state, sigma, key, what) in checks {
        let bound = 5.0 * sigma;
        if let Some(f) = r.frames.iter().find(|f| f.state[state].abs() > bound) {
            let reason = format!(
                "odometry {what} estimate {:.4} beyond 5× its prior 1σ ({key} = {sigma}) at \
                 frame {}: wrong odometry units, a broken encoder or gyro, or a bias the \
                 model does not fit",
                f.state[state], f.index
            );
            let frame = f.index;
            degrade(r, frame, reason);
        }
    }
}

/// Adds a `degraded` health event at `frame`; the report names the first event of its
/// final state (a `diverged` run stays so).
fn degrade(r: &mut CmlResult, frame: usize, reason: String) {
    use crate::slam::health::{HealthEvent, HealthState};
    r.health.events.push(HealthEvent {
        frame,
        state: HealthState::Degraded,
        reason: reason.clone(),
    });
    let h = &mut r.health;
    let earlier = h.state == HealthState::Degraded && h.frame.is_none_or(|f| frame < f);
    if h.state == HealthState::Ok || earlier {
        h.state = HealthState::Degraded;
        h.frame = Some(frame);
        h.reason = Some(reason);
    }
}

/// The odometry screen replaces a rare glitch; replacing more than 1 % of the turns (and
/// more than 3) says the vehicle turns harder than `max_yaw_accel` or the odometry is
/// broken: a health event, and the run is reported `degraded` from the first replaced
/// turn (a `diverged` run stays so; the stderr line of the replaced turns is printed
/// either way).
fn screen_health(r: &mut CmlResult, sc: &crate::track::odometry::OdometryScreen, n_frames: usize) {
    let n = r.odometry_outliers.len();
    let Some(&first) = r.odometry_outliers.first() else {
        return;
    };
    if n <= 3 || 100 * n <= n_frames {
        return;
    }
    let reason = format!(
        "the odometry screen replaced the turn on {n} of {n_frames} frames (> 1 %): the \
         vehicle turns harder than max_yaw_accel = {} rad/s², or the odometry is broken",
        sc.max_yaw_accel
    );
    degrade(r, first, reason);
}

fn gaps_of(dts: &[f64]) -> Vec<usize> {
    if dts.len() < 2 {
        return Vec::new();
    }
    let mut s = dts.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let med = s[s.len() / 2];
    dts.iter()
        .enumerate()
        .filter(|(_, &d)| d > 3.0 * med)
        .map(|(i, _)| i + 1)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_order_frames_are_an_error() {
        let f = vec![
            ObservationFrame::new(1.0, vec![]),
            ObservationFrame::new(0.5, vec![]),
        ];
        let e = run_observations(&f, &[], None, &CmlParams::default(), |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("time order"), "{e}");
    }
}

/// The streaming form (one frame per call): [`stream::CmlStream`].
#[path = "cml_stream.rs"]
pub mod stream;
