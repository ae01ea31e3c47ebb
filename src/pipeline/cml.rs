//! The CML pipeline (SPEC Part 1, issue 6): sonar frames → front end → blob features →
//! data association (Reid MHT or GNN, [`crate::track`]) → stochastic map
//! ([`crate::slam`]) → map, trajectory and metrics. Stage order only: the output files,
//! plots, CSV readers and the simulator glue are the app layer's [`crate::app::cml_io`].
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

use crate::frontend::{FrameSource, FrontEndOutput, FrontEndParams, Immediate};
use crate::image::Gray8;
use crate::slam::health::{self, HealthFrame, HealthParams, HealthReport};
use crate::slam::{
    FieldOfView, MapParams, MeasurementNoise, Observation, ObservationFrame, Odometry, SlamError,
    StochasticMap, TargetId,
};
use crate::sonar::features::{blob_features, BlobOptions};
use crate::sonar::frame::{to_head, Geometry, SonarError, SonarSequence, SonarTruth};
use crate::sonar::settings::SequenceSettings;
use crate::track::mht::ScoreConfirmation;
use crate::track::scoring::{committed_pose_nees, score_run, ScoredFrame};
use crate::track::{
    metrics, Association, Associator, CommittedFrame, TrackError, TrackKey, TrackerParams,
};
use nalgebra::{Matrix6, Vector6};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Observation frames and, per observation, its true target (when known).
pub type LabelledFrames = (Vec<ObservationFrame>, Vec<Vec<Option<usize>>>);

/// Errors of the CML pipeline; each names the file (and line / field) at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CmlError {
    /// Reading a frame or the sequence failed.
    #[error(transparent)]
    Sonar(#[from] SonarError),
    /// The front end failed on a frame.
    #[error("{path}: front end failed: {reason}")]
    FrontEnd {
        /// The frame.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// An observation CSV cell is invalid.
    #[error("{path}:{line}: column `{column}`: {reason}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// The column.
        column: String,
        /// What was wrong.
        reason: String,
    },
    /// An observation CSV lacks a required column.
    #[error("{path}: missing column `{column}` (header: {header})")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The missing column.
        column: &'static str,
        /// The header line found.
        header: String,
    },
    /// An input file is invalid.
    #[error("{path}: {reason}")]
    Input {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// The tracker's message is part of this one and not a separate cause, so a chain
    /// printer (`{:#}`) says it once.
    #[error("frame {frame} (t = {t} s): {error}")]
    Track {
        /// Frame index.
        frame: usize,
        /// Frame time (s).
        t: f64,
        /// The associator's error.
        error: TrackError,
    },
    /// A parameter is invalid (the message names it).
    #[error("invalid parameter: {0}")]
    Param(String),
    /// The map failed (a covariance lost positive definiteness).
    #[error(transparent)]
    Map(#[from] SlamError),
    /// An output could not be written.
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
}

/// χ² probability beyond which the nearest-neighbour baseline starts a new landmark.
pub(crate) const NN_NEW_LANDMARK_PROBABILITY: f64 = 0.9999;

/// Which associator drives the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum AssociatorKind {
    /// Reid's multiple hypothesis tracker with N-scan pruning.
    Mht,
    /// Global nearest neighbour (the best single assignment per frame).
    Gnn,
    /// Plain nearest-neighbour EKF baseline ([`crate::track::NearestNeighbour`]).
    Nn,
}

impl AssociatorKind {
    /// Parses "mht", "gnn" or "nn" (any case).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "mht" => Ok(Self::Mht),
            "gnn" => Ok(Self::Gnn),
            "nn" => Ok(Self::Nn),
            _ => Err(format!(
                "unknown associator '{s}' (expected mht, gnn or nn)"
            )),
        }
    }
    /// The lower-case name ("mht", "gnn" or "nn").
    pub fn name(self) -> &'static str {
        match self {
            Self::Mht => "mht",
            Self::Gnn => "gnn",
            Self::Nn => "nn",
        }
    }
}

/// Pipeline parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct CmlParams {
    /// Sonar front end: median, levels, hysteresis and components.
    pub frontend: FrontEndParams,
    /// Blob extraction from the front end's components.
    pub blobs: BlobOptions,
    /// Association and track management settings.
    pub tracker: TrackerParams,
    /// EKF map settings.
    pub map: MapParams,
    /// Which associator drives the map.
    pub associator: AssociatorKind,
    /// Compensate the sweep skew of mechanically scanned heads with the filter's velocity.
    pub skew: bool,
    /// Pass blob size and φ1 to the map (else position-only observations).
    pub use_features: bool,
    /// Initial vehicle state [x, y, ψ, ẋ, ẏ, ψ̇] and its 1σ.
    pub v0: [f64; 6],
    /// 1σ of `v0`, per component (m, rad, m/s, rad/s).
    pub v0_sigma: [f64; 6],
    /// Time (s) at which `v0` holds. Frames from images: default the first frame's
    /// acquisition time (its reference time is half a sweep later for a mechanical head,
    /// and the filter predicts across that half sweep); observation runs: default the first
    /// frame's time.
    pub start_time: Option<f64>,
    /// Largest head-frame distance (m) beyond a true target's radius at which a blob counts
    /// as that target's return (association scoring against ground truth).
    pub truth_gate: f64,
    /// Target whose innovation is plotted (default: the first confirmed).
    pub innovation_target: Option<TargetId>,
    /// Field of view for observation-CSV runs (frames from images use their geometry).
    pub fov: Option<FieldOfView>,
    /// Margins (bearing rad, range m) by which a frame's sector is shrunk for the
    /// associator's "expected to be detected" test (the sensor model): a target at the
    /// sector edge is not counted as missed (and not deleted). The field of view does not
    /// limit which targets a return may be associated with.
    pub fov_margin: [f64; 2],
    /// Blobs cut by the sector border are kept as *truncated* detections: position-only,
    /// with `R` inflated by `truncated_noise ×` the blob's spatial covariance.
    pub keep_truncated: bool,
    /// Factor on a truncated blob's spatial covariance added to its `R` (≥ 0).
    pub truncated_noise: f64,
    /// Every blob's `R` is inflated by `extent_noise ×` its spatial covariance: the echo of
    /// an extended target (a cylinder's near face) moves over the target with aspect, by
    /// about the blob's extent.
    pub extent_noise: f64,
    /// Expected clutter and new-target returns per frame; when set they give `β_FT`, `β_NT`
    /// over the area of the field of view (`β = λ / V`), else the densities of `tracker`.
    pub clutter_per_frame: Option<f64>,
    /// Expected new-target returns per frame (see `clutter_per_frame`).
    pub new_targets_per_frame: Option<f64>,
    /// Thresholds of the health monitor.
    pub health: HealthParams,
    /// Joint-compatibility (JCBB) check of each frame's landmark pairs in the MHT / GNN:
    /// node budget per frame (`None`: off).
    pub jcbb: Option<usize>,
    /// An observation inside the χ² (2 dof) quantile of this probability around a confirmed
    /// map target never starts a new track (it is that target's return or clutter), and (MHT)
    /// a track confirmed inside it is merged into that target: no duplicate targets from
    /// echoes whose position moves with aspect (`None`: off).
    pub new_track_exclusion: Option<f64>,
    /// 1σ (m/s) of the vehicle's sideways velocity (`lateral_velocity_sigma` of
    /// sequence.toml): each frame then carries the non-holonomic pseudo-measurement "lateral
    /// velocity 0 ± σ" (`None`: off, the constant-velocity model alone).
    pub lateral_velocity_sigma: Option<f64>,
    /// Score-based (log-likelihood-ratio) track confirmation in the MHT / GNN
    /// (`confirmation = "score"` of `[tracker]`; `None`: M-of-N with `tracker.confirm_m`
    /// of `tracker.confirm_n`).
    pub score_confirmation: Option<ScoreRule>,
    /// Loop closure by map matching and re-localisation after an odometry outlier in the
    /// MHT / GNN (`loop_closure = true` of `[tracker]`, `--loop-closure`; `None`: off).
    /// See [`crate::track::loop_closure`].
    pub loop_closure: Option<crate::track::loop_closure::LoopClosureParams>,
    /// Screening of the odometry's turn against the vehicle's yaw dynamics before the
    /// associator (`odometry_screen`, `max_yaw_accel` of `[tracker]`; default on: it
    /// acts only on frames with odometry). See [`crate::track::odometry::OdometryScreen`].
    pub odometry_screen: Option<crate::track::odometry::OdometryScreen>,
}

/// Score-based track confirmation of a CML run ([`ScoreConfirmation::wald`]): Wald's
/// thresholds for the false-confirmation probability `alpha` and the false-deletion
/// probability `beta`; a track still tentative after `max_age` committed frames is dropped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ScoreRule {
    /// False-confirmation probability, in (0, 0.5).
    pub alpha: f64,
    /// False-deletion probability, in (0, 0.5).
    pub beta: f64,
    /// Committed frames after which a still tentative track is dropped.
    pub max_age: usize,
}

impl Default for ScoreRule {
    fn default() -> Self {
        ScoreRule {
            alpha: 1e-3,
            beta: 0.1,
            max_age: 10,
        }
    }
}

impl ScoreRule {
    /// The tracker's thresholds; `Err` names the key (`score_alpha`, `score_beta`,
    /// `score_max_age`) and the value.
    pub fn confirmation(&self) -> Result<ScoreConfirmation, String> {
        for (v, k) in [(self.alpha, "score_alpha"), (self.beta, "score_beta")] {
            if !(v > 0.0 && v < 0.5) {
                return Err(format!("{k} = {v}: must be in (0, 0.5)"));
            }
        }
        if self.max_age == 0 {
            return Err("score_max_age = 0: must be ≥ 1".into());
        }
        ScoreConfirmation::wald(self.alpha, self.beta, self.max_age).map_err(|e| e.to_string())
    }

    /// `score` or `score:alpha=A,beta=B,max_age=N` (any subset of the three, the rest at
    /// their defaults): the `--confirm` flag's score form.
    pub fn parse(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let rest = match s.strip_prefix("score") {
            Some("") => return Ok(Self::default()),
            Some(r) => r.strip_prefix(':').ok_or_else(|| {
                format!("'{s}': expected score or score:alpha=A,beta=B,max_age=N")
            })?,
            None => return Err(format!("'{s}': expected score[:alpha=A,beta=B,max_age=N]")),
        };
        let mut r = Self::default();
        for kv in rest.split(',') {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("'{kv}': expected key=value"))?;
            let (k, v) = (k.trim(), v.trim());
            let num = |v: &str| {
                v.parse::<f64>()
                    .map_err(|_| format!("{k} = '{v}': not a number"))
            };
            match k {
                "alpha" => r.alpha = num(v)?,
                "beta" => r.beta = num(v)?,
                "max_age" => {
                    r.max_age = v
                        .parse()
                        .map_err(|_| format!("max_age = '{v}': not a whole number"))?
                }
                _ => return Err(format!("unknown key '{k}' (alpha, beta, max_age)")),
            }
        }
        r.confirmation()?;
        Ok(r)
    }
}

impl CmlParams {
    /// Defaults for runs on sonar *images* (`vigil cml run DIR`; the default for
    /// `--observations` runs is [`CmlParams::default`]):
    ///
    /// * σ_φ1 = 0.1 (not 0.02): the blob φ1 (a moment invariant) of echoes on Rician
    ///   speckle varies far more, and with 0.02 returns of mapped targets fall outside the
    ///   4-dof gate (independent multibeam suite: strict association 0.73 → 0.94);
    /// * 15 consecutive in-view misses before deletion (not 5): a pier leg passing at the
    ///   side of a multibeam is missed for many frames in a row (shadows, the near-face
    ///   echo leaving the gate), and a deleted leg is re-created as a second map target
    ///   whose returns all count as wrong (independent multibeam suite, tuning seeds 0–19,
    ///   strict association on committed labels: 10 misses 0.939, 15 0.956, 20–30 and
    ///   never the same 0.956 with more spurious targets);
    /// * `new_track_exclusion = 0.9999` (with duplicate merge in the MHT): no second map
    ///   target from an echo whose position moves over the target with aspect.
    pub fn for_images() -> Self {
        let mut p = Self::default();
        p.map.noise.sigma_phi1 = 0.1;
        p.tracker.delete_misses = 15;
        p.new_track_exclusion = Some(0.9999);
        p
    }
}

impl Default for CmlParams {
    fn default() -> Self {
        Self {
            frontend: FrontEndParams::default(),
            blobs: BlobOptions {
                drop_border: false,
                min_area: 3,
            },
            tracker: TrackerParams::default(),
            map: MapParams::default(),
            associator: AssociatorKind::Mht,
            skew: true,
            use_features: true,
            v0: [0.0; 6],
            v0_sigma: [1e-3, 1e-3, 1e-4, 0.3, 0.3, 0.05],
            start_time: None,
            truth_gate: 0.3,
            innovation_target: None,
            fov: None,
            fov_margin: [2f64.to_radians(), 0.2],
            keep_truncated: true,
            truncated_noise: 4.0,
            extent_noise: 0.0,
            clutter_per_frame: None,
            new_targets_per_frame: None,
            health: HealthParams::default(),
            jcbb: None,
            new_track_exclusion: None,
            lateral_velocity_sigma: None,
            score_confirmation: None,
            loop_closure: None,
            odometry_screen: Some(crate::track::odometry::OdometryScreen::default()),
        }
    }
}

impl CmlParams {
    /// Applies a sequence's recommended settings (front-end levels, noise, initial state);
    /// every value is checked, and `Err` names the key and the value.
    pub fn apply_settings(&mut self, s: &SequenceSettings) -> Result<(), String> {
        fn pos(v: f64, k: &str) -> Result<f64, String> {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(format!("{k} = {v}: must be a finite number > 0"))
            }
        }
        fn nonneg(v: f64, k: &str) -> Result<f64, String> {
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(format!("{k} = {v}: must be a finite number ≥ 0"))
            }
        }
        if let Some(m) = s.median {
            self.frontend.median = m;
        }
        if let Some(l) = &s.low {
            self.frontend.low =
                crate::frontend::Level::parse(l).map_err(|e| format!("low = {l:?}: {e}"))?;
        }
        if let Some(h) = &s.high {
            self.frontend.high =
                crate::frontend::Level::parse(h).map_err(|e| format!("high = {h:?}: {e}"))?;
        }
        if let Some(d) = &s.detection {
            self.frontend.detection =
                crate::frontend::Detection::parse(d).map_err(|e| format!("detection: {e}"))?;
        }
        if let Some(a) = s.min_area {
            self.blobs.min_area = a;
        }
        let n = &mut self.map.noise;
        if let Some(v) = s.sigma_range {
            n.sigma_range = pos(v, "sigma_range")?;
        }
        if let Some(v) = s.sigma_bearing {
            n.sigma_bearing = pos(v, "sigma_bearing")?;
        }
        if let Some(v) = s.sigma_floor {
            n.sigma_floor = nonneg(v, "sigma_floor")?;
        }
        if let Some(v) = s.sigma_size {
            n.sigma_size = pos(v, "sigma_size")?;
        }
        if let Some(v) = s.sigma_phi1 {
            n.sigma_phi1 = pos(v, "sigma_phi1")?;
        }
        if let Some(v) = s.sigma_acc {
            for (k, a) in v.iter().enumerate() {
                nonneg(*a, &format!("sigma_acc[{k}]"))?;
            }
            self.map.sigma_acc = v;
        }
        if let Some(v) = s.p_d {
            if !(v > 0.0 && v <= 1.0) {
                return Err(format!("p_d = {v}: must be in (0, 1]"));
            }
            self.tracker.p_d = v;
        }
        if let Some(v) = s.clutter_per_frame {
            // the stated clutter rate of the sensor; 0 is kept as a small positive rate
            self.clutter_per_frame = Some(nonneg(v, "clutter_per_frame")?.max(0.05));
        }
        if let Some(v) = s.v0 {
            for (k, a) in v.iter().enumerate() {
                if !a.is_finite() {
                    return Err(format!("v0[{k}] = {a}: must be finite"));
                }
            }
            // Pose defines the map frame; the velocity is left to the filter (prior 0 ± σ).
            self.v0[..3].copy_from_slice(&v[..3]);
        }
        if let Some(v) = s.lateral_velocity_sigma {
            self.lateral_velocity_sigma = Some(pos(v, "lateral_velocity_sigma")?);
        }
        if let Some(v) = s.v0_sigma {
            if v.iter().all(|x| x.is_finite() && *x > 0.0) {
                self.v0_sigma = v;
            } else {
                return Err(format!("v0_sigma = {v:?}: must be finite and > 0"));
            }
        }
        Ok(())
    }

    /// Applies a `[tracker]` / `[sensor]` / `[health]` configuration; `Err` names the
    /// table, the key and the value.
    pub fn apply_config(&mut self, c: &CmlConfig) -> Result<(), String> {
        if let Some(t) = &c.tracker {
            t.apply(self).map_err(|e| format!("[tracker] {e}"))?;
        }
        if let Some(f) = &c.sensor {
            f.apply(self).map_err(|e| format!("[sensor] {e}"))?;
        }
        if let Some(h) = &c.health {
            h.validate().map_err(|e| format!("[health] {e}"))?;
            self.health = *h;
        }
        Ok(())
    }

    /// Checks the whole parameter set (after every source was applied); `Err` names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.tracker
            .validate()
            .map_err(|e| format!("tracker: {e}"))?;
        if self.loop_closure.is_some() && self.associator == AssociatorKind::Nn {
            return Err("loop_closure: needs the mht or gnn associator (not nn)".into());
        }
        if let Some(l) = &self.loop_closure {
            l.validate()?;
        }
        if let Some(o) = &self.odometry_screen {
            o.validate()?;
        }
        let n = &self.map.noise;
        for (v, k) in [
            (n.sigma_range, "sigma_range"),
            (n.sigma_bearing, "sigma_bearing"),
            (n.sigma_size, "sigma_size"),
            (n.sigma_phi1, "sigma_phi1"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{k} = {v}: must be a finite number > 0"));
            }
        }
        for (v, k) in [
            (self.fov_margin[0], "margin_deg"),
            (self.fov_margin[1], "margin_range"),
            (self.truncated_noise, "truncated_noise"),
            (self.extent_noise, "extent_noise"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k} = {v}: must be a finite number ≥ 0"));
            }
        }
        for (v, k) in [
            (self.clutter_per_frame, "clutter_per_frame"),
            (self.new_targets_per_frame, "new_targets_per_frame"),
            (self.lateral_velocity_sigma, "lateral_velocity_sigma"),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("{k} = {v}: must be a finite number > 0"));
                }
            }
        }
        if let Some(f) = &self.fov {
            check_fov(f)?;
        }
        if let Some(v) = self.new_track_exclusion {
            if !(v > 0.0 && v < 1.0) {
                return Err(format!("new_track_exclusion = {v}: must be in (0, 1)"));
            }
        }
        if let Some(r) = &self.score_confirmation {
            r.confirmation()?;
            if self.associator == AssociatorKind::Nn {
                return Err(
                    "confirmation = \"score\": not available with the nn associator (mht, gnn)"
                        .into(),
                );
            }
        }
        self.health.validate()
    }

    /// `tracker` with the densities resolved from the per-frame counts over the area of
    /// `fov` (when counts were given).
    pub(crate) fn resolved_tracker(&self, fov: Option<&FieldOfView>) -> TrackerParams {
        let mut t = self.tracker;
        if let Some(v) = fov.map(|f| f.area()).filter(|a| *a > 0.0 && a.is_finite()) {
            if let Some(c) = self.clutter_per_frame {
                t.beta_ft = c / v;
            }
            if let Some(c) = self.new_targets_per_frame {
                t.beta_nt = c / v;
            }
        }
        t
    }
}

fn check_fov(f: &FieldOfView) -> Result<(), String> {
    if !(f.range_min.is_finite() && f.range_min >= 0.0) {
        return Err(format!("range_min = {}: must be ≥ 0", f.range_min));
    }
    if !(f.range_max.is_finite() && f.range_max > f.range_min) {
        return Err(format!(
            "range_max = {}: must be finite and > range_min = {}",
            f.range_max, f.range_min
        ));
    }
    if !(f.half_span > 0.0 && f.half_span <= std::f64::consts::PI) {
        return Err(format!(
            "span_deg = {}: must be in (0, 360]",
            2.0 * f.half_span.to_degrees()
        ));
    }
    Ok(())
}

/// The `[tracker]` table of a CML configuration (`sequence.toml` or `--config FILE`);
/// every key optional (README, "Track management").
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerConfig {
    /// Probability of detection of a target in the field of view, (0, 1].
    pub p_d: Option<f64>,
    /// Clutter: expected false returns per frame (over the field of view) or a density per
    /// m² (per m²·feature range with features); give one of the two.
    pub clutter_per_frame: Option<f64>,
    /// Clutter density (per m², or per m²·feature range with features).
    pub clutter_density: Option<f64>,
    /// New targets: expected per frame, or a density (same units as the clutter density).
    pub new_targets_per_frame: Option<f64>,
    /// New-target density (same units as `clutter_density`).
    pub new_target_density: Option<f64>,
    /// Gate probability (0, 1).
    pub gate_probability: Option<f64>,
    /// M-of-N confirmation: `confirm_m` detections within the first `confirm_n` frames.
    pub confirm_m: Option<usize>,
    /// The N of M-of-N confirmation (frames, ≥ 1).
    pub confirm_n: Option<usize>,
    /// Deletion: consecutive in-view misses of a confirmed target (0 = never).
    pub delete_misses: Option<usize>,
    /// N-scan window (0 = decide at once) and K hypotheses per cluster.
    pub n_scan: Option<usize>,
    /// K: hypotheses kept per cluster (≥ 1).
    pub max_hypotheses: Option<usize>,
    /// Use blob size and φ1 in gating and likelihoods.
    pub use_features: Option<bool>,
    /// χ² probability (0, 1) of the region around a confirmed target in which a return
    /// never starts a new track; `0` turns it off.
    pub new_track_exclusion: Option<f64>,
    /// Track confirmation rule: `"m-of-n"` (`confirm_m` of `confirm_n`, the default) or
    /// `"score"` (Reid's log-likelihood ratio against Wald's thresholds, MHT and GNN).
    pub confirmation: Option<String>,
    /// Score rule: false-confirmation and false-deletion probabilities, both in (0, 0.5)
    /// (defaults 0.001 and 0.1), and the committed frames after which a still tentative
    /// track is dropped (default 10). Only with `confirmation = "score"`.
    pub score_alpha: Option<f64>,
    /// See `score_alpha`.
    pub score_beta: Option<f64>,
    /// See `score_alpha`.
    pub score_max_age: Option<usize>,
    /// Loop closure by map matching and re-localisation after an odometry outlier (MHT
    /// and GNN; default false).
    pub loop_closure: Option<bool>,
    /// What a loop closure moves by its matched rigid motion before fusing the pairs:
    /// `"interpolate"` (the default), `"young"` or `"off"`
    /// ([`crate::track::loop_closure::PreAlign`]). Needs `loop_closure = true`.
    pub loop_closure_pre_align: Option<String>,
    /// σ (m, > 0; default 0.3) of a loop closure's fusion `x_old − x_young = 0 ± σ`
    /// ([`crate::track::loop_closure::LoopClosureParams::merge_sigma`]). Needs
    /// `loop_closure = true`.
    pub loop_closure_merge_sigma: Option<f64>,
    /// Screening of implausible odometry turns (default true; acts only on odometry).
    pub odometry_screen: Option<bool>,
    /// The screen's largest plausible yaw acceleration (rad/s², > 0; default 6).
    pub max_yaw_accel: Option<f64>,
    /// Local-submap EKF (exact; [`crate::slam::ekf::LocalSubmap`]): updates touch the
    /// vehicle and the targets that may be within this distance (m; the sensor range
    /// + 5 m suits landmark logs), 15 m hysteresis; 0 = off (the default, dense).
    pub local_submap_reach: Option<f64>,
}

impl TrackerConfig {
    /// `loop_closure`, `loop_closure_pre_align`, `loop_closure_merge_sigma`,
    /// `odometry_screen`, `max_yaw_accel` and `local_submap_reach`.
    fn apply_odometry(&self, p: &mut CmlParams) -> Result<(), String> {
        if let Some(v) = self.loop_closure {
            p.loop_closure = v.then(crate::track::loop_closure::LoopClosureParams::default);
        }
        if let Some(v) = &self.loop_closure_pre_align {
            use crate::track::loop_closure::PreAlign;
            let l = p
                .loop_closure
                .as_mut()
                .ok_or_else(|| "loop_closure_pre_align: needs loop_closure = true".to_string())?;
            l.pre_align = match v.as_str() {
                "off" => PreAlign::Off,
                "young" => PreAlign::Young,
                "interpolate" => PreAlign::Interpolate,
                _ => {
                    return Err(format!(
                        "loop_closure_pre_align = \"{v}\": expected \"off\", \"young\" or \"interpolate\""
                    ))
                }
            };
        }
        if let Some(v) = self.loop_closure_merge_sigma {
            let l = p
                .loop_closure
                .as_mut()
                .ok_or_else(|| "loop_closure_merge_sigma: needs loop_closure = true".to_string())?;
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "loop_closure_merge_sigma = {v}: must be a finite number > 0 (m)"
                ));
            }
            l.merge_sigma = v;
        }
        if let Some(v) = self.odometry_screen {
            p.odometry_screen = v.then(crate::track::odometry::OdometryScreen::default);
        }
        if let Some(v) = self.local_submap_reach {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "local_submap_reach = {v}: must be a finite number ≥ 0 (0 = off)"
                ));
            }
            p.map.local_submap = (v > 0.0).then_some(crate::slam::ekf::LocalSubmap {
                reach: v,
                margin: 15.0,
            });
        }
        if let Some(v) = self.max_yaw_accel {
            let s = p
                .odometry_screen
                .as_mut()
                .ok_or_else(|| "max_yaw_accel: needs odometry_screen = true".to_string())?;
            s.max_yaw_accel = v;
            s.validate()
                .map_err(|_| format!("max_yaw_accel = {v}: must be a finite number > 0"))?;
        }
        Ok(())
    }

    /// `confirmation` and the `score_*` keys.
    fn apply_confirmation(&self, p: &mut CmlParams) -> Result<(), String> {
        match self.confirmation.as_deref() {
            None => {}
            Some("m-of-n") => p.score_confirmation = None,
            Some("score") => p.score_confirmation = Some(p.score_confirmation.unwrap_or_default()),
            Some(o) => {
                return Err(format!(
                    "confirmation = {o:?}: must be \"m-of-n\" or \"score\""
                ))
            }
        }
        let given = [
            (self.score_alpha.is_some(), "score_alpha"),
            (self.score_beta.is_some(), "score_beta"),
            (self.score_max_age.is_some(), "score_max_age"),
        ];
        let Some(r) = p.score_confirmation.as_mut() else {
            if let Some((_, k)) = given.iter().find(|g| g.0) {
                return Err(format!("{k}: needs confirmation = \"score\""));
            }
            return Ok(());
        };
        if let Some(v) = self.score_alpha {
            r.alpha = v;
        }
        if let Some(v) = self.score_beta {
            r.beta = v;
        }
        if let Some(v) = self.score_max_age {
            r.max_age = v;
        }
        r.confirmation().map(|_| ())
    }

    fn apply(&self, p: &mut CmlParams) -> Result<(), String> {
        let fin = |v: f64, k: &str| -> Result<f64, String> {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(format!("{k} = {v}: must be a finite number > 0"))
            }
        };
        if let Some(v) = self.p_d {
            if !(v > 0.0 && v <= 1.0) {
                return Err(format!("p_d = {v}: must be in (0, 1]"));
            }
            p.tracker.p_d = v;
        }
        if self.clutter_per_frame.is_some() && self.clutter_density.is_some() {
            return Err("clutter_per_frame and clutter_density: give one of the two".into());
        }
        if self.new_targets_per_frame.is_some() && self.new_target_density.is_some() {
            return Err("new_targets_per_frame and new_target_density: give one of the two".into());
        }
        if let Some(v) = self.clutter_per_frame {
            p.clutter_per_frame = Some(fin(v, "clutter_per_frame")?);
        }
        if let Some(v) = self.clutter_density {
            p.tracker.beta_ft = fin(v, "clutter_density")?;
            p.clutter_per_frame = None;
        }
        if let Some(v) = self.new_targets_per_frame {
            p.new_targets_per_frame = Some(fin(v, "new_targets_per_frame")?);
        }
        if let Some(v) = self.new_target_density {
            p.tracker.beta_nt = fin(v, "new_target_density")?;
            p.new_targets_per_frame = None;
        }
        if let Some(v) = self.gate_probability {
            if !(v > 0.0 && v < 1.0) {
                return Err(format!("gate_probability = {v}: must be in (0, 1)"));
            }
            p.tracker.gate_probability = v;
        }
        if let Some(v) = self.confirm_m {
            if v == 0 {
                return Err("confirm_m = 0: must be ≥ 1".into());
            }
            p.tracker.confirm_m = v;
        }
        if let Some(v) = self.confirm_n {
            if v == 0 {
                return Err("confirm_n = 0: must be ≥ 1".into());
            }
            p.tracker.confirm_n = v;
        }
        if p.tracker.confirm_m > p.tracker.confirm_n {
            return Err(format!(
                "confirm_m = {} > confirm_n = {}: need M ≤ N",
                p.tracker.confirm_m, p.tracker.confirm_n
            ));
        }
        if let Some(v) = self.delete_misses {
            p.tracker.delete_misses = v;
        }
        if let Some(v) = self.n_scan {
            p.tracker.n_scan = v;
        }
        if let Some(v) = self.max_hypotheses {
            if v == 0 {
                return Err("max_hypotheses = 0: must be ≥ 1".into());
            }
            p.tracker.max_hypotheses = v;
        }
        if let Some(v) = self.use_features {
            p.use_features = v;
        }
        self.apply_confirmation(p)?;
        self.apply_odometry(p)?;
        if let Some(v) = self.new_track_exclusion {
            if v == 0.0 {
                p.new_track_exclusion = None;
            } else if v > 0.0 && v < 1.0 {
                p.new_track_exclusion = Some(v);
            } else {
                return Err(format!(
                    "new_track_exclusion = {v}: must be in (0, 1), or 0 for off"
                ));
            }
        }
        Ok(())
    }
}

/// The `[sensor]` table: the sensor model (field of view for the "expected to be detected"
/// test, and border handling), apart from the association gate.
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Field of view of `--observations` runs (frames use their own geometry).
    pub range_min: Option<f64>,
    /// Far range of the field of view (m, > `range_min`).
    pub range_max: Option<f64>,
    /// Angular span of the field of view (degrees, (0, 360]).
    pub span_deg: Option<f64>,
    /// Margins by which the sector is shrunk for the in-view test.
    pub margin_deg: Option<f64>,
    /// Range margin (m, ≥ 0); `margin_deg` is the bearing one (degrees).
    pub margin_range: Option<f64>,
    /// Keep blobs cut by the sector border as truncated detections, and the factor on the
    /// blob's spatial covariance added to their `R`.
    pub keep_truncated: Option<bool>,
    /// Factor (≥ 0) on a truncated blob's spatial covariance added to its `R`.
    pub truncated_noise: Option<f64>,
    /// Factor on every blob's spatial covariance added to its `R` (extended targets).
    pub extent_noise: Option<f64>,
}

impl SensorConfig {
    fn apply(&self, p: &mut CmlParams) -> Result<(), String> {
        let nonneg = |v: f64, k: &str| -> Result<f64, String> {
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(format!("{k} = {v}: must be a finite number ≥ 0"))
            }
        };
        if self.range_min.is_some() || self.range_max.is_some() || self.span_deg.is_some() {
            let mut f = p
                .fov
                .unwrap_or(FieldOfView::sector(0.0, 10.0, 90f64.to_radians()));
            if let Some(v) = self.range_min {
                f.range_min = nonneg(v, "range_min")?;
            }
            if let Some(v) = self.range_max {
                f.range_max = v;
            }
            if let Some(v) = self.span_deg {
                if !(v > 0.0 && v <= 360.0) {
                    return Err(format!("span_deg = {v}: must be in (0, 360]"));
                }
                f.half_span = 0.5 * v.to_radians();
            }
            check_fov(&f)?;
            p.fov = Some(f);
        }
        if let Some(v) = self.margin_deg {
            p.fov_margin[0] = nonneg(v, "margin_deg")?.to_radians();
        }
        if let Some(v) = self.margin_range {
            p.fov_margin[1] = nonneg(v, "margin_range")?;
        }
        if let Some(v) = self.keep_truncated {
            p.keep_truncated = v;
        }
        if let Some(v) = self.truncated_noise {
            p.truncated_noise = nonneg(v, "truncated_noise")?;
        }
        if let Some(v) = self.extent_noise {
            p.extent_noise = nonneg(v, "extent_noise")?;
        }
        Ok(())
    }
}

/// A CML configuration file: `[tracker]`, `[sensor]` and `[health]` tables (the same tables
/// may sit in a sequence's `sequence.toml`).
#[derive(Clone, Debug, Default, PartialEq, serde::Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CmlConfig {
    /// The `[tracker]` table.
    pub tracker: Option<TrackerConfig>,
    /// The `[sensor]` table.
    pub sensor: Option<SensorConfig>,
    /// The `[health]` table.
    pub health: Option<HealthParams>,
}

impl CmlConfig {
    /// Parses a configuration; errors name the file, the line and the key.
    pub fn parse(text: &str, path: &Path) -> Result<Self, CmlError> {
        toml::from_str(text).map_err(|e| CmlError::Input {
            path: path.into(),
            reason: e.to_string().trim().replace('\n', " "),
        })
    }

    /// Reads `--config FILE`.
    pub fn load(path: &Path) -> Result<Self, CmlError> {
        let text = std::fs::read_to_string(path).map_err(|e| CmlError::Input {
            path: path.into(),
            reason: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, path)
    }
}

/// Reads `dir/sequence.toml` when present: the sequence settings and the `[tracker]`,
/// `[sensor]`, `[health]` tables; errors name the file and the key.
pub fn load_sequence_config(dir: &Path) -> Result<(Option<SequenceSettings>, CmlConfig), CmlError> {
    let p = dir.join(crate::sonar::settings::SEQUENCE_SETTINGS);
    if !p.exists() {
        return Ok((None, CmlConfig::default()));
    }
    let text = std::fs::read_to_string(&p).map_err(|e| CmlError::Input {
        path: p.clone(),
        reason: format!("cannot read: {e}"),
    })?;
    let bad = |e: String| CmlError::Input {
        path: p.clone(),
        reason: e.trim().replace('\n', " "),
    };
    let table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let (settings, config) = split_sequence_table(table).map_err(|e| bad(e.to_string()))?;
    Ok((Some(settings), config))
}

/// A `sequence.toml` table (or an MCAP sidecar's) as the sequence settings and the
/// `[tracker]`, `[sensor]`, `[health]` tables.
pub(crate) fn split_sequence_table(
    mut table: toml::Table,
) -> Result<(SequenceSettings, CmlConfig), toml::de::Error> {
    let mut cfg = toml::Table::new();
    for k in ["tracker", "sensor", "health"] {
        if let Some(v) = table.remove(k) {
            cfg.insert(k.into(), v);
        }
    }
    let settings: SequenceSettings = toml::Value::Table(table).try_into()?;
    let config: CmlConfig = toml::Value::Table(cfg).try_into()?;
    Ok((settings, config))
}

/// Per-stage wall time (s).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CmlStageTiming {
    /// Loading and decoding the frames.
    pub load: f64,
    /// The sonar front end (median to components).
    pub frontend: f64,
    /// Blob features and observations.
    pub features: f64,
    /// Association and the map update.
    pub track: f64,
    /// The whole run.
    pub total: f64,
}

/// One frame's record.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRecord {
    /// Position of the frame in the sequence.
    pub index: usize,
    /// Frame reference time (s).
    pub t: f64,
    /// Observations fed to the associator (head frame, after skew compensation).
    pub obs: Vec<Observation>,
    /// Ground-truth origin of each observation (true target index), when known.
    pub truth_labels: Vec<Option<usize>>,
    /// Provisional labels of the most probable hypothesis at this frame.
    pub labels: Vec<Association>,
    /// Vehicle estimate after the frame: [x, y, ψ, ẋ, ẏ, ψ̇] and pose covariance.
    pub state: [f64; 6],
    /// Covariance of (x, y, ψ) after the frame.
    pub pose_cov: [[f64; 3]; 3],
    /// True pose (x, y, ψ) at the frame time, with ground truth.
    pub truth_pose: Option<[f64; 3]>,
    /// NEES of the pose estimate against `truth_pose` (3 dof).
    pub pose_nees: Option<f64>,
    /// Frame follows a gap (or a skipped frame).
    pub gap: bool,
    /// Hypotheses alive after the frame.
    pub hypotheses: usize,
    /// Map targets after the frame.
    pub targets: usize,
    /// Odometry that predicted this frame (observation runs).
    pub odometry: Option<Odometry>,
    /// Full vehicle covariance (6×6) after the frame.
    pub P_vv: Matrix6<f64>,
    /// Labelled map updates of this frame refused by the gate on replay.
    pub rejected: usize,
    /// Map targets predicted in the field of view.
    pub in_view: usize,
}

/// A frame that could not be used (corrupt, missing or resized image, front-end failure):
/// the filter predicts across it as a gap.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SkippedFrame {
    /// Position in the sequence.
    pub index: usize,
    /// The frame's file.
    pub path: PathBuf,
    /// Why it was skipped.
    pub reason: String,
}

pub use crate::track::scoring::{AssocScore, MapScore};

/// Innovation of one observation against a map target.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InnovationRecord {
    /// Frame index.
    pub frame: usize,
    /// Frame time (s).
    pub t: f64,
    /// The map target.
    pub target: TargetId,
    /// Innovation (x, y) in m, world frame.
    pub nu: [f64; 2],
    /// 1σ of the innovation (√ of S's diagonal).
    pub sigma: [f64; 2],
    /// Normalised innovation squared.
    pub nis: f64,
    /// Degrees of freedom of the NIS (2 + features present).
    pub dof: usize,
}

/// Everything a run produced.
#[derive(Clone, Debug)]
pub struct CmlResult {
    /// Name of the associator that ran ("mht", "gnn", "nn").
    pub associator: &'static str,
    /// One record per frame used, in order.
    pub frames: Vec<FrameRecord>,
    /// Final (committed) associations per frame.
    pub committed: Vec<CommittedFrame>,
    /// Innovations of every labelled observation.
    pub innovations: Vec<InnovationRecord>,
    /// The final map.
    pub map: StochasticMap,
    /// Wall time per stage.
    pub timing: CmlStageTiming,
    /// Frames that follow a gap in time.
    pub gaps: Vec<usize>,
    /// Frames without observations.
    pub empty_frames: usize,
    /// The ground truth, if the run had one.
    pub truth: Option<SonarTruth>,
    /// Association accuracy against the ground truth.
    pub score: Option<AssocScore>,
    /// Map-level scores (with ground truth).
    pub map_score: Option<MapScore>,
    /// Health of the run.
    pub health: HealthReport,
    /// Frames skipped (corrupt, missing, resized): predicted across as gaps.
    pub skipped: Vec<SkippedFrame>,
    /// Labelled map updates refused by the gate: (frame, observation, target, NIS).
    pub rejected: Vec<(usize, usize, TargetId, f64)>,
    /// Final vehicle-position + mapped-target NEES and its degrees of freedom.
    pub map_nees: Option<(f64, usize)>,
    /// OSPA (c = 1 m, p = 2) of the final map positions against the true targets that had at
    /// least two returns.
    pub ospa: Option<f64>,
    /// Truncated detections (blobs cut by the sector border) fed to the associator.
    pub truncated: usize,
    /// Tentative track → the map target it became.
    pub confirmed_keys: HashMap<TrackKey, TargetId>,
    /// Targets removed by loop closure (fused into an older target).
    pub loop_closure_merges: usize,
    /// Frames whose vehicle pose a re-localisation moved (a pose jump the motion model
    /// did not make, after an odometry outlier).
    pub relocalised: Vec<usize>,
    /// Frames whose odometry turn the screen replaced (an implausible yaw acceleration).
    pub odometry_outliers: Vec<usize>,
    /// Frames kept for plots (index, geometry, image, pose used to place it).
    pub images: Vec<(usize, Geometry, Gray8, [f64; 3])>,
}

impl CmlResult {
    /// Final position error (m) and the filter's 1σ of x and y.
    pub fn final_position_error(&self) -> Option<([f64; 2], [f64; 2])> {
        let f = self.frames.last()?;
        let t = f.truth_pose?;
        Some((
            [f.state[0] - t[0], f.state[1] - t[1]],
            [f.pose_cov[0][0].sqrt(), f.pose_cov[1][1].sqrt()],
        ))
    }

    /// Mean NIS of all recorded innovations, and their count.
    pub fn mean_nis(&self) -> Option<(f64, usize)> {
        if self.innovations.is_empty() {
            return None;
        }
        let n = self.innovations.len();
        Some((
            self.innovations.iter().map(|i| i.nis).sum::<f64>() / n as f64,
            n,
        ))
    }
}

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
        })
    }

    fn vehicle(&self) -> [f64; 6] {
        let v = self.assoc.map().vehicle();
        [v[0], v[1], v[2], v[3], v[4], v[5]]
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
        let _ = p;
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

/// Field of view of a frame geometry (a polar sector; side-scan: a box approximated by its
/// bearing range ±90° and ground range).
pub fn fov_of(g: &Geometry) -> FieldOfView {
    match g {
        Geometry::Polar(p) => FieldOfView {
            range_min: p.range_min,
            range_max: p.range_max,
            bearing_centre: 0.5 * (p.bearing_start + p.bearing_end),
            half_span: 0.5 * (p.bearing_end - p.bearing_start).abs(),
        },
        Geometry::SideScan(_) => FieldOfView {
            range_min: 0.0,
            range_max: g.max_range(),
            bearing_centre: 0.0,
            half_span: std::f64::consts::PI,
        },
    }
}

/// The sector shrunk by `[bearing, range]` margins (never below a 1° half span / 0.1 m depth).
pub fn shrink(f: FieldOfView, m: [f64; 2]) -> FieldOfView {
    let half_span = (f.half_span - m[0]).max(1f64.to_radians().min(f.half_span));
    let range_min = f.range_min + m[1];
    let range_max = (f.range_max - m[1]).max(range_min + 0.1);
    FieldOfView {
        range_min,
        range_max,
        bearing_centre: f.bearing_centre,
        half_span,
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
    let fov0 = frames.first().and_then(|f| f.fov).or(params.fov);
    let dt0 = frames
        .first()
        .map_or(0.0, |f| f.t - params.start_time.unwrap_or(f.t));
    let mut stage = AssociationStage::new(params, truth, fov0.as_ref(), dt0)?;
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
                obs: f.observations.clone(),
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
    Ok(r)
}

/// The odometry screen replaces a rare glitch; replacing more than 1 % of the turns (and
/// more than 3) says the vehicle turns harder than `max_yaw_accel` or the odometry is
/// broken: a health event, and the run is reported `degraded` from the first replaced
/// turn (a `diverged` run stays so; the stderr line of the replaced turns is printed
/// either way).
fn screen_health(r: &mut CmlResult, sc: &crate::track::odometry::OdometryScreen, n_frames: usize) {
    use crate::slam::health::{HealthEvent, HealthState};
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
    r.health.events.push(HealthEvent {
        frame: first,
        state: HealthState::Degraded,
        reason: reason.clone(),
    });
    // the report names the first event of its final state
    let h = &mut r.health;
    let earlier = h.state == HealthState::Degraded && h.frame.is_none_or(|f| first < f);
    if h.state == HealthState::Ok || earlier {
        h.state = HealthState::Degraded;
        h.frame = Some(first);
        h.reason = Some(reason);
    }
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

/// Default measurement noise (re-exported for the CLI's flags).
pub fn default_noise() -> MeasurementNoise {
    MeasurementNoise::default()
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
