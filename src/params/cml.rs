//! Parameters of the CML pipeline (core layer: no wgpu, no file I/O): [`CmlParams`] and the
//! associator choice, the score-based confirmation rule, the `[tracker]` / `[sensor]` /
//! `[health]` tables of a configuration ([`CmlConfig`]) with their TOML decoding and
//! validation (every error names the table, the key and the value), the pipeline's error
//! type [`CmlError`], and the sensor-model helpers ([`fov_of`], [`shrink`]).
//!
//! [`crate::pipeline::cml`] re-exports all of it (the stage order lives there); reading the
//! files (`CmlConfig::load`, [`crate::app::cml_io::load_sequence_config`]) is the app
//! layer's.

use crate::params::frontend::{Detection, FrontEndParams, Level};
use crate::slam::health::HealthParams;
use crate::slam::{FieldOfView, MapParams, MeasurementNoise, SlamError, TargetId};
use crate::sonar::features::BlobOptions;
use crate::sonar::frame::{Geometry, SonarError};
use crate::sonar::settings::SequenceSettings;
use crate::track::mht::ScoreConfirmation;
use crate::track::{TrackError, TrackerParams};
use serde::Serialize;
use std::path::{Path, PathBuf};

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
    /// Factor (> 0) on the 1σ of every sighting of an `--observations` run: a row's stated
    /// covariance is multiplied by its square, and so is the range/bearing noise model of
    /// rows without one (1 = as stated). For logs whose stated covariance is optimistic,
    /// which the health monitor's windowed NIS reports; frames from images do not use it.
    pub sighting_noise_scale: f64,
    /// `[σ_s, σ_g]` added to every frame's odometry covariance in an `--observations` run:
    /// `diag((σ_s d)², (σ_s d)², (σ_g Δt)²)`, `d` the frame's composed step length and `Δt`
    /// the time since the previous frame (`odometry_distance_noise`,
    /// `odometry_yaw_rate_noise` of `[sensor]`; default `[0, 0]`: the odometry's stated
    /// covariance). For wheel odometry whose covariance leaves out the wheel-scale error and
    /// the gyro bias (the landmark suite's `LandmarkRunParams::odometry_inflation`).
    pub odometry_noise: [f64; 2],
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
            sighting_noise_scale: 1.0,
            odometry_noise: [0.0, 0.0],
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
            self.frontend.low = Level::parse(l).map_err(|e| format!("low = {l:?}: {e}"))?;
        }
        if let Some(h) = &s.high {
            self.frontend.high = Level::parse(h).map_err(|e| format!("high = {h:?}: {e}"))?;
        }
        if let Some(d) = &s.detection {
            self.frontend.detection = Detection::parse(d).map_err(|e| format!("detection: {e}"))?;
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

    /// The settings that only `--observations` runs use are at their defaults: a run from
    /// sonar images refuses them (naming the key) instead of ignoring them.
    pub fn check_for_images(&self) -> Result<(), String> {
        if self.sighting_noise_scale != 1.0 {
            return Err(format!(
                "[sensor] sighting_noise_scale = {}: applies to --observations runs only \
                 (frames from images compute each blob's R)",
                self.sighting_noise_scale
            ));
        }
        if self.odometry_noise != [0.0, 0.0] {
            return Err(format!(
                "[sensor] odometry_distance_noise = {}, odometry_yaw_rate_noise = {}: apply to \
                 --observations runs with --odometry only (runs from images use the \
                 constant-velocity model)",
                self.odometry_noise[0], self.odometry_noise[1]
            ));
        }
        if self.map.odometry_bias.is_some() {
            return Err(
                "[tracker] odometry_bias = true: applies to --observations runs with \
                 --odometry only (runs from images use the constant-velocity model, whose \
                 velocity states the bias estimation takes)"
                    .into(),
            );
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
            (self.odometry_noise[0], "odometry_distance_noise"),
            (self.odometry_noise[1], "odometry_yaw_rate_noise"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k} = {v}: must be a finite number ≥ 0"));
            }
        }
        let s = self.sighting_noise_scale;
        if !(s.is_finite() && s > 0.0) {
            return Err(format!(
                "sighting_noise_scale = {s}: must be a finite number > 0"
            ));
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
    /// P_D at the far end of the field of view, (0, 1]: P_D falls linearly in range from
    /// `p_d` at the vehicle to this (the tracker's `p_d_far`). Unset: `p_d` everywhere.
    pub p_d_far: Option<f64>,
    /// Weight P_D in the miss terms by the probability that the target lies inside the
    /// field of view given its predicted covariance (the tracker's `view_probability`).
    /// Default false.
    pub view_probability: Option<bool>,
    /// Revisit corroboration: a return of a confirmed target not updated for this many
    /// frames is fused only with a second consistent return in the N-scan window (the
    /// tracker's `revisit_frames`; 0 = off, the default; needs `n_scan` ≥ 1).
    pub revisit_frames: Option<usize>,
    /// M-of-N confirmation at the track's first detection when the N-scan window already
    /// holds the rest (the tracker's `confirm_early`; default false; needs `n_scan` ≥ 1).
    pub confirm_early: Option<bool>,
    /// Retrodiction of first sightings: when a track becomes a new map target, the
    /// committed false alarms of up to this many frames before its first detection that
    /// gate with it (re-expressed through the odometry) are fused into it and relabelled
    /// (the tracker's `retro_frames`; 0 = off, the default).
    pub retro_frames: Option<usize>,
    /// Density of landmarks not yet detected (per m²; per m²·feature range with features)
    /// where the sensor has not looked: the PMBM undetected-target intensity (the
    /// tracker's `undetected_density`; default 0 = off; ≥ 0, finite).
    pub undetected_density: Option<f64>,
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
    /// Odometry bias estimation ([`crate::slam::ekf::OdometryBias`]; `--observations`
    /// runs with odometry only; default false): the EKF estimates the wheel-scale error
    /// and the gyro bias that the odometry's covariance leaves out.
    pub odometry_bias: Option<bool>,
    /// Prior 1σ of the wheel-scale error (> 0, unitless; default 0.03). Needs
    /// `odometry_bias = true`.
    pub odometry_scale_sigma: Option<f64>,
    /// Prior 1σ of the gyro bias (rad/s, > 0; default 0.005 ≈ 0.29 °/s). Needs
    /// `odometry_bias = true`.
    pub gyro_bias_sigma: Option<f64>,
    /// Random walk of the scale error (1σ per √s, ≥ 0; default 0). Needs
    /// `odometry_bias = true`.
    pub odometry_scale_walk: Option<f64>,
    /// Random walk of the gyro bias (rad/s per √s, ≥ 0; default 0). Needs
    /// `odometry_bias = true`.
    pub gyro_bias_walk: Option<f64>,
}

impl TrackerConfig {
    /// `odometry_bias` and its four settings.
    fn apply_odometry_bias(&self, p: &mut CmlParams) -> Result<(), String> {
        if let Some(v) = self.odometry_bias {
            p.map.odometry_bias = v.then_some(crate::slam::ekf::OdometryBias::DEFAULT);
        }
        let keys = [
            ("odometry_scale_sigma", self.odometry_scale_sigma, true),
            ("gyro_bias_sigma", self.gyro_bias_sigma, true),
            ("odometry_scale_walk", self.odometry_scale_walk, false),
            ("gyro_bias_walk", self.gyro_bias_walk, false),
        ];
        for (k, (name, v, strict)) in keys.into_iter().enumerate() {
            let Some(v) = v else { continue };
            let b = p
                .map
                .odometry_bias
                .as_mut()
                .ok_or_else(|| format!("{name}: needs odometry_bias = true"))?;
            if !(v.is_finite() && (v > 0.0 || (!strict && v == 0.0))) {
                let want = if strict { "> 0" } else { "≥ 0" };
                return Err(format!("{name} = {v}: must be a finite number {want}"));
            }
            match k {
                0 => b.scale_sigma = v,
                1 => b.gyro_sigma = v,
                2 => b.scale_walk = v,
                _ => b.gyro_walk = v,
            }
        }
        Ok(())
    }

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
        self.apply_odometry_bias(p)?;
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
        if let Some(v) = self.p_d_far {
            if !(v > 0.0 && v <= 1.0) {
                return Err(format!("p_d_far = {v}: must be in (0, 1]"));
            }
            p.tracker.p_d_far = Some(v);
        }
        if let Some(v) = self.view_probability {
            p.tracker.view_probability = v;
        }
        if let Some(v) = self.revisit_frames {
            p.tracker.revisit_frames = v;
        }
        if let Some(v) = self.confirm_early {
            p.tracker.confirm_early = v;
        }
        if let Some(v) = self.retro_frames {
            p.tracker.retro_frames = v;
        }
        if let Some(v) = self.undetected_density {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!(
                    "undetected_density = {v}: must be a finite number ≥ 0"
                ));
            }
            p.tracker.undetected_density = v;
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
        // both look at the N-scan window
        if p.tracker.n_scan == 0 && p.tracker.revisit_frames > 0 {
            return Err(format!(
                "revisit_frames = {}: needs n_scan ≥ 1 (the corroborating return is sought in the N-scan window)",
                p.tracker.revisit_frames
            ));
        }
        if p.tracker.n_scan == 0 && p.tracker.confirm_early {
            return Err("confirm_early = true: needs n_scan ≥ 1".into());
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
    /// Factor (> 0) on the 1σ of every sighting of an `--observations` run.
    pub sighting_noise_scale: Option<f64>,
    /// σ_s (≥ 0, a fraction of the distance): `(σ_s d)²` added to each frame's odometry
    /// x and y variances ([`CmlParams::odometry_noise`]).
    pub odometry_distance_noise: Option<f64>,
    /// σ_g (rad/s, ≥ 0): `(σ_g Δt)²` added to each frame's odometry heading variance.
    pub odometry_yaw_rate_noise: Option<f64>,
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
        if let Some(v) = self.sighting_noise_scale {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "sighting_noise_scale = {v}: must be a finite number > 0"
                ));
            }
            p.sighting_noise_scale = v;
        }
        if let Some(v) = self.odometry_distance_noise {
            p.odometry_noise[0] = nonneg(v, "odometry_distance_noise")?;
        }
        if let Some(v) = self.odometry_yaw_rate_noise {
            p.odometry_noise[1] = nonneg(v, "odometry_yaw_rate_noise")?;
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
}

/// Decodes a `sequence.toml` (the text of `path`): the sequence settings and the
/// `[tracker]`, `[sensor]`, `[health]` tables; errors name the file and the key. Reading the
/// file is [`crate::app::cml_io::load_sequence_config`]'s.
pub fn parse_sequence_config(
    text: &str,
    path: &Path,
) -> Result<(SequenceSettings, CmlConfig), CmlError> {
    let bad = |e: String| CmlError::Input {
        path: path.into(),
        reason: e.trim().replace('\n', " "),
    };
    let table: toml::Table = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
    split_sequence_table(table).map_err(|e| bad(e.to_string()))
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

/// Default measurement noise (re-exported for the CLI's flags).
pub fn default_noise() -> MeasurementNoise {
    MeasurementNoise::default()
}
