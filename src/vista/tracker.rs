//! Obstacle tracking (SPEC 2.4): one Kalman filter per obstacle in the inertial frame.
//!
//! # Filter **\[choice\]**
//! Obstacles are static in the inertial frame, so each track is a random walk over its
//! bounding ellipsoid: state `x = [p_x, p_y, p_z, a_w, a_h, a_d]` (centre in metres,
//! semi-axes width / height / depth in metres), `F = I₆`,
//! `Q = diag(q_pos·Δt ×3, q_axes·Δt ×3)`. The measurement is a reconstructed region
//! ([`Ellipsoid`]): `z = [centre, axes]`, `H = I₆`,
//! `R = blockdiag(Σ_centre, diag(σ_a²))` with `σ_a = axes_rel·a + axes_abs`. Updates use
//! the Joseph form and are symmetrised; a covariance that stops being positive definite
//! is an error, never a NaN downstream.
//!
//! # Association
//! Gating: a measurement is a candidate for a track when the Mahalanobis distance of the
//! centre innovation `ν_pᵀ S_pp⁻¹ ν_p` is below `gate` (χ²₃, default 99.9 %) and the mean
//! intensities differ by at most `max_intensity_diff`. Among the candidates, pairs are
//! assigned greedily by ascending cost `νᵀ S⁻¹ ν + w_I·((I_z − I_track)/σ_I)²`: the minimum
//! error in ellipse parameters and the closest mean intensity.
//!
//! # Life cycle
//! Confidence `c` is an exponentially weighted hit rate: `c ← λ·c + (1 − λ)` on a hit,
//! `c ← λ·c` on a miss, `c = 1 − λ` at spawn. A measurement left unassigned spawns a
//! track (it is inside the tracking volume by construction). A track is *confirmed* (an
//! obstacle hypothesis) once `c ≥ promote` and stays so; it is destroyed when its centre
//! leaves the tracking volume, or when `c` drops below `delete` — for a confirmed track
//! only after more than `coast_frames` consecutive misses, so a confirmed obstacle
//! survives `coast_frames` missed frames on its prediction whatever its confidence.
//!
//! # Coasting **\[choice\]**
//! Obstacles are static, so the prediction of a missed track is its last state; what a
//! miss loses is the evidence that the state is still right (pose drift, a region that
//! comes back with a different extent). Each miss therefore adds
//! `(coast_sigma_rel · r)²` (r: the track's range) to the variance of each centre
//! coordinate, which widens the gate the track is re-acquired in. `misses_in_a_row`
//! is reported per frame with the confidence ([`ObstacleReport`]).
//!
//! # Free space **\[choice\]** (issue 11)
//! A missed track is a prediction that something is still there; the frame's disparity
//! map can say it is not. [`Tracker::drop_seen_through`] (the pipeline calls it after each
//! [`Tracker::step`] when [`TrackerParams::seen_through`] > 0) looks at the image window of
//! every track not measured this frame: its centre's projection ± its width and height
//! semi-axes (at least ±2 px), every 2nd pixel. When the window holds at least 12 samples
//! inside the image and fewer than `seen_through` of them carry a disparity at or in front
//! of the track (`d ≥ d_track − max(1 px, 0.15·d_track)`), the camera sees through the
//! place — a farther surface, or no texture at all — and the track is destroyed. A nearer
//! surface (an occluder) supports it; so do an obstacle's own edges, which hold valid
//! disparity even when its face has no texture. Measured tracks are never judged.
//!
//! # Nearest withheld **\[choice\]** (issue 11)
//! A track is confirmed only after a few frames, and an obstacle seen late (a sign in
//! front of a tower, a tower cut into several short-lived regions) stays unconfirmed
//! while a farther obstacle behind or beside it already is. Reporting that farther one as
//! *the nearest* collision obstacle would then be wrong. [`classify_frame`] therefore
//! withholds the nearest flag while an unconfirmed track, measured this frame and on at
//! least `withhold_hits` frames in all, lies inside the collision volume at less than
//! `withhold_nearer` times the range of the nearest confirmed collision obstacle (0.85:
//! nearer by more than the 15 % disparity tolerance used throughout VISTA). The confirmed
//! obstacles are still reported, collision flags included; only *which one is nearest*
//! waits. The withholding track is returned ([`Classified::withheld_by`]) and the run
//! counts those frames (`frames.csv` column `nearest_withheld`). A candidate with a
//! single hit does not withhold: one-frame regions are too often speckle.
//!
//! # Nearest by visible extent **\[choice\]** (issue 11, round 18)
//! A track can sit on the part of an obstacle that lies outside the collision volume —
//! the foot of a sign's post 3 m below its panel, the end of a wall beside the flight
//! line — while a farther obstacle already is a collision obstacle; that one was then
//! reported as the nearest. With `extent_collision` ([`collision_by_extent`]) a confirmed
//! report nearer than the nearest collision obstacle whose visible rectangle (see
//! *Visible extent*; at any range) *stands* — its top quarter's support not farther than
//! its bottom quarter's by more than a quarter of the disparity tolerance, which the
//! ground at that depth fails, as it recedes up the image — and reaches into the volume
//! becomes a collision obstacle, and the nearest unless the flag is withheld; beyond
//! `extent_range` it is placed at its rectangle's centre. Without a farther collision
//! obstacle nothing changes, so the rule never raises an alarm by itself.
//!
//! # Visible extent **\[choice\]** (issue 11)
//! A track's centre is the centre of what its measurements covered, and a measurement is
//! one region: at close range a pole, mast, tower or wall fills the image and the region
//! is a part of it (the lower pole, a tower's top), while the obstacle's visible centre —
//! what the evaluation scores, and what a planner wants — is the middle of everything of
//! it in view. [`visible_centre`] grows the report's projected box (its centre ± its
//! width and height semi-axes, at least ±2 px) over the frame's full-resolution
//! disparity: rows above and below while at least `extent_support` of the box's columns
//! hold the report's disparity (within max(1 px, 15 %)), stepping over runs of up to
//! `extent_gap` of the box's height without support (a lattice, a textureless band);
//! then columns left and right over the rows found, the same way. Samples the ground
//! plane explains (within the same tolerance) are no support, and the scan down stops at
//! the row where the ground is at the report's disparity (the obstacle's foot). The
//! report's position becomes the point at the track's depth behind the rectangle's
//! centre; its range, collision and nearest flags are the track's. Only reports within
//! `extent_range` are moved: farther out 2·Δr is metres, the region is the whole obstacle,
//! and a sign's post or the ground at its range would pull the centre off it.
//!
//! With `extent_transparent` (round 16) a line without enough support is stepped over
//! whatever its length when it is *framed* — it holds support in its first and its last
//! quarter — and fewer than `extent_support` of its samples carry another disparity: the
//! textureless face of a wall between its textured edges. Sky (no support at all) and a
//! post below a panel (support in the middle only) are not framed; only a line with
//! support moves an edge of the rectangle.
//!
//! A wall's top and bottom are horizontal edges, which carry no disparity, so its face's
//! columns are not framed and the column scan stopped at the edge a track sat on. With
//! `extent_bridge_m` (round 18) the column scan, past its gap, goes on over *quiet*
//! columns (fewer than `extent_support` of their samples at the report's disparity or at
//! another one: a face with scattered mismatches, or sky) for up to that width at the
//! report's depth, and moves the edge when it reaches a column with support — the face's
//! far edge. A column holding another surface (a post in front, a farther face seen
//! through) ends the bridge, and so does its width; rows are never bridged.
//!
//! # Visible depth **\[choice\]** (issue 11, round 16)
//! The track's depth is the depth of what its regions covered, the front of a tree's
//! crown or of a tower, while the visible centre lies behind it. With `extent_depth`, the
//! report's depth becomes the mean of the 90th-percentile depths of its rectangle's two side
//! bands (an eighth of its width each), over samples from its disparity back to a depth
//! as deep as the rectangle is wide: at the silhouette of a round body (sphere, cylinder)
//! the surface is at the body's centre depth, and for a plane at an angle the mean of its
//! two ends is its middle. A flat face keeps its depth. The result is kept between the
//! track's depth and that plus half the rectangle's width.
//!
//! # Parts of one structure **\[choice\]** (issue 11, round 17)
//! Close up, a mast or tower is cut into several tracks (its foot, its top), and under
//! camera roll its image is slanted, so each part's rectangle covers only its own end:
//! the report on the foot sat 1–2.5 m too low, the one on the top as much too high. With
//! `extent_union` ([`visible_centres`]), reports whose rectangles overlap or touch
//! (2 px), whose disparities agree (max(1 px, 15 %) of the larger) and whose centres lie
//! within the narrower one's lateral semi-axis of each other across the flight line (a
//! vertical structure stands at one place there, whatever the roll) are parts of one
//! structure, joined transitively; each takes the centre of their rectangles' union, at
//! its own depth (or the union's side depth). Obstacles side by side at one range are
//! apart across the flight line and stay separate.

#![allow(non_snake_case)]

use crate::vista::obstacles::{
    CameraPose, Ellipsoid, ObstacleError, ObstacleParams, StereoGeometry,
};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

type V6 = SVector<f64, 6>;
type M6 = SMatrix<f64, 6, 6>;

/// Tracker parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackerParams {
    /// Position random-walk intensity (m²/s).
    pub q_pos: f64,
    /// Semi-axis random-walk intensity (m²/s).
    pub q_axes: f64,
    /// Measurement σ of a semi-axis `a` is `axes_rel·a + axes_abs` (m); this is the
    /// relative part (dimensionless, ≥ 0).
    pub axes_rel: f64,
    /// Absolute part of the semi-axis measurement σ (m, > 0).
    pub axes_abs: f64,
    /// χ² gate on the centre innovation (3 degrees of freedom).
    pub gate: f64,
    /// Intensity σ in the assignment cost (gray levels, > 0).
    pub sigma_intensity: f64,
    /// Weight of the intensity term in the assignment cost (≥ 0).
    pub w_intensity: f64,
    /// Largest intensity difference for a candidate pair (gray levels).
    pub max_intensity_diff: f64,
    /// Confidence memory λ.
    pub lambda: f64,
    /// Confidence for promotion to an obstacle hypothesis.
    pub promote: f64,
    /// Confidence below which a track is destroyed.
    pub delete: f64,
    /// Consecutive misses a confirmed track survives whatever its confidence.
    pub coast_frames: usize,
    /// Centre σ added per missed frame, relative to the track's range.
    pub coast_sigma_rel: f64,
    /// Nearer-candidate rule of [`classify`] (0 = off): while a confirmed collision
    /// obstacle is reported, an unconfirmed track measured this frame inside the collision
    /// volume at less than this fraction of its range is reported as the nearest instead.
    #[serde(default)]
    pub nearer_tentative: f64,
    /// Extended obstacles (issue 11): a measurement left over after the assignment that
    /// falls in the gate of a track already assigned this frame is another part of that
    /// obstacle (a tower or wall cut into several regions), not a new one. With this on
    /// it is merged into the track's measurement (the union of their camera-frame boxes)
    /// instead of spawning a track of its own. Off by default.
    #[serde(default)]
    pub absorb_gated: bool,
    /// Free-space test of the tracks not measured this frame (module docs, *Free space*):
    /// the largest fraction of a track's image window at or in front of its range for
    /// which the disparity map is taken to see through it; 0 = off (the default, and
    /// what a parameter file without the key gets). `VistaParams::for_width` sets 0.05
    /// at 640 px and wider.
    #[serde(default)]
    pub seen_through: f64,
    /// Withheld nearest (module docs, *Nearest withheld*): no confirmed obstacle is
    /// reported as the nearest while an unconfirmed track measured this frame inside the
    /// collision volume, with at least [`Self::withhold_hits`] hits, is nearer than this
    /// fraction of its range; 0 = off. Default 0.85 (also for a parameter file without
    /// the key).
    #[serde(default = "default_withhold_nearer")]
    pub withhold_nearer: f64,
    /// Hits an unconfirmed track needs before it withholds the nearest (≥ 1; default 2).
    #[serde(default = "default_withhold_hits")]
    pub withhold_hits: usize,
    /// Visible extent (module docs, *Visible extent*): the least fraction of a row's
    /// (column's) samples at the report's disparity for the row (column) to belong to the
    /// obstacle; 0 = off (the default, and what a parameter file without the key gets).
    /// `VistaParams::for_width` sets 0.25 at 640 px and wider.
    #[serde(default)]
    pub extent_support: f64,
    /// Visible extent: the longest run of rows (columns) without support that the scan
    /// steps over, as a fraction of the report's box along that axis (≥ 0; at least
    /// 2 px). Default 0.3.
    #[serde(default = "default_extent_gap")]
    pub extent_gap: f64,
    /// Visible extent: reports farther than this (m) keep their track's centre. Default
    /// 20 m.
    #[serde(default = "default_extent_range")]
    pub extent_range: f64,
    /// Visible extent, depth (module docs, *Visible depth*): the report's depth becomes
    /// the mean of the far (90th-percentile) depths at the two side edges of its
    /// rectangle. Off by default and
    /// for a parameter file without the key; `VistaParams::for_width` turns it on at
    /// 640 px and wider.
    #[serde(default)]
    pub extent_depth: bool,
    /// Visible extent: a row (column) with too little support, framed by support in its
    /// first and last quarter and with fewer samples of another disparity than
    /// `extent_support` of it (a textureless face between its edges), is stepped over
    /// whatever its length (module docs). Off by default and for a parameter file without
    /// the key.
    #[serde(default)]
    pub extent_transparent: bool,
    /// Visible extent: reports at one disparity whose rectangles overlap or touch are
    /// parts of one obstacle (a mast or tower cut into several tracks close up) and each
    /// takes the centre of their union (module docs, *Visible extent*). Off by default
    /// and for a parameter file without the key.
    #[serde(default)]
    pub extent_union: bool,
    /// Visible extent: the widest run of quiet columns (too few samples at the report's
    /// disparity and too few of another) the column scan steps over to a column with
    /// support, as a width at the report's depth (m; module docs, *Visible extent*: a
    /// wall's face between its two edges). 0 = off, the default and for a parameter file
    /// without the key.
    #[serde(default)]
    pub extent_bridge_m: f64,
    /// Nearest by visible extent: a confirmed report nearer than the nearest collision
    /// obstacle whose visible rectangle reaches into the collision volume becomes the
    /// nearest collision obstacle ([`collision_by_extent`]; module docs). Needs
    /// `extent_support` > 0 (the rectangle's scan). Off by default and for a parameter
    /// file without the key.
    #[serde(default)]
    pub extent_collision: bool,
}

fn default_extent_gap() -> f64 {
    0.3
}

fn default_extent_range() -> f64 {
    20.0
}

fn default_withhold_nearer() -> f64 {
    0.85
}

fn default_withhold_hits() -> usize {
    2
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            q_pos: 0.05,
            q_axes: 0.05,
            axes_rel: 0.3,
            axes_abs: 0.1,
            gate: 16.27,
            sigma_intensity: 20.0,
            w_intensity: 1.0,
            max_intensity_diff: 60.0,
            lambda: 0.6,
            promote: 0.6,
            delete: 0.1,
            coast_frames: 3,
            coast_sigma_rel: 0.02,
            nearer_tentative: 0.0,
            absorb_gated: false,
            seen_through: 0.0,
            withhold_nearer: default_withhold_nearer(),
            withhold_hits: default_withhold_hits(),
            extent_support: 0.0,
            extent_gap: default_extent_gap(),
            extent_range: default_extent_range(),
            extent_depth: false,
            extent_transparent: false,
            extent_union: false,
            extent_bridge_m: 0.0,
            extent_collision: false,
        }
    }
}

impl TrackerParams {
    /// Checks every field is finite and in range (`lambda` in (0, 1), `promote` in
    /// (0, 1], `delete` in [0, promote), σ's positive, …); the error names the field.
    pub fn validate(&self) -> Result<(), ObstacleError> {
        let checks: [(&'static str, f64, bool); 20] = [
            ("q_pos", self.q_pos, self.q_pos >= 0.0),
            ("q_axes", self.q_axes, self.q_axes >= 0.0),
            ("axes_rel", self.axes_rel, self.axes_rel >= 0.0),
            ("axes_abs", self.axes_abs, self.axes_abs > 0.0),
            ("gate", self.gate, self.gate > 0.0),
            (
                "sigma_intensity",
                self.sigma_intensity,
                self.sigma_intensity > 0.0,
            ),
            ("w_intensity", self.w_intensity, self.w_intensity >= 0.0),
            (
                "max_intensity_diff",
                self.max_intensity_diff,
                self.max_intensity_diff > 0.0,
            ),
            (
                "lambda",
                self.lambda,
                self.lambda > 0.0 && self.lambda < 1.0,
            ),
            (
                "promote",
                self.promote,
                self.promote > 0.0 && self.promote <= 1.0,
            ),
            (
                "delete",
                self.delete,
                self.delete >= 0.0 && self.delete < self.promote,
            ),
            (
                "coast_sigma_rel",
                self.coast_sigma_rel,
                (0.0..1.0).contains(&self.coast_sigma_rel),
            ),
            (
                "nearer_tentative",
                self.nearer_tentative,
                (0.0..=1.0).contains(&self.nearer_tentative),
            ),
            (
                "seen_through",
                self.seen_through,
                (0.0..=1.0).contains(&self.seen_through),
            ),
            (
                "withhold_nearer",
                self.withhold_nearer,
                (0.0..=1.0).contains(&self.withhold_nearer),
            ),
            (
                "withhold_hits",
                self.withhold_hits as f64,
                self.withhold_hits >= 1,
            ),
            (
                "extent_support",
                self.extent_support,
                (0.0..=1.0).contains(&self.extent_support),
            ),
            ("extent_gap", self.extent_gap, self.extent_gap >= 0.0),
            ("extent_range", self.extent_range, self.extent_range >= 0.0),
            (
                "extent_bridge_m",
                self.extent_bridge_m,
                self.extent_bridge_m >= 0.0,
            ),
        ];
        for (field, v, ok) in checks {
            if !(ok && v.is_finite()) {
                return Err(ObstacleError::Param {
                    field,
                    reason: format!("out of range: {v}"),
                });
            }
        }
        Ok(())
    }
}

/// One tracked obstacle.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Unique id, assigned in spawn order from 0.
    pub id: u64,
    /// `[p_x, p_y, p_z, a_w, a_h, a_d]` (inertial frame, m).
    pub x: V6,
    /// State covariance of `x` (m²).
    pub P: M6,
    /// Mean intensity, smoothed over the hits (`0.7·old + 0.3·new`, gray levels).
    pub intensity: f64,
    /// Exponentially weighted hit rate in [0, 1] (see the module's life cycle).
    pub confidence: f64,
    /// An obstacle hypothesis: confidence reached `promote` once (never reset).
    pub confirmed: bool,
    /// Frames with an assigned measurement, spawn included.
    pub hits: usize,
    /// Frames without an assigned measurement.
    pub misses: usize,
    /// Consecutive misses up to this frame (0 when measured).
    pub misses_in_a_row: usize,
    /// Frames since spawn.
    pub age: usize,
    /// Index of the measurement assigned in the last step.
    pub assigned: Option<usize>,
}

impl Track {
    /// Centre (inertial frame, m).
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.x[0], self.x[1], self.x[2])
    }
    /// Semi-axes `[w, h, d]` (m).
    pub fn axes(&self) -> [f64; 3] {
        [self.x[3], self.x[4], self.x[5]]
    }
    /// Covariance of the centre.
    pub fn cov_position(&self) -> Matrix3<f64> {
        self.P.fixed_view::<3, 3>(0, 0).into_owned()
    }
}

/// What one step did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepReport {
    /// Tracks updated with a measurement.
    pub assigned: usize,
    /// Tracks spawned from unassigned measurements.
    pub spawned: usize,
    /// Tracks destroyed (low confidence or out of the tracking volume).
    pub destroyed: usize,
    /// Track id per measurement (`None`: none — cannot happen after spawning, kept for
    /// measurements rejected as invalid).
    pub measurement_track: Vec<Option<u64>>,
}

/// The tracks: persistent state passed into the pipeline each frame.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    /// The parameters (validated by [`Tracker::new`]).
    pub params: TrackerParams,
    /// Live tracks, confirmed or not, in spawn order.
    pub tracks: Vec<Track>,
    next_id: u64,
    last_t: Option<f64>,
    last_position: Option<[f64; 3]>,
}

fn meas_vec(e: &Ellipsoid) -> V6 {
    V6::from_column_slice(&[
        e.centre[0],
        e.centre[1],
        e.centre[2],
        e.axes[0],
        e.axes[1],
        e.axes[2],
    ])
}

fn meas_cov(e: &Ellipsoid, p: &TrackerParams) -> M6 {
    let mut R = M6::zeros();
    for i in 0..3 {
        for j in 0..3 {
            R[(i, j)] = e.cov[i][j];
        }
        let s = p.axes_rel * e.axes[i].abs() + p.axes_abs;
        R[(3 + i, 3 + i)] = s * s;
    }
    R
}

/// One measurement of an obstacle seen as several parts (`parts[0]` the assigned one):
/// the union of their boxes in the camera frame of `pose` (semi-axes along camera x, y,
/// z, as [`Ellipsoid::axes`]), the centre covariance, intensity and disparity averaged
/// with weights = image ellipse areas (1 each where an area is not positive); label and
/// image ellipse stay those of `parts[0]` (the tracker reads neither).
fn union_of(parts: &[&Ellipsoid], pose: &CameraPose) -> Ellipsoid {
    let (c0, R) = (pose.centre(), pose.R_wc());
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    let (mut wsum, mut cov, mut inten, mut disp) = (0.0, [[0.0; 3]; 3], 0.0, 0.0);
    for m in parts {
        let pc = R.transpose() * (Vector3::from(m.centre) - c0);
        for i in 0..3 {
            lo[i] = lo[i].min(pc[i] - m.axes[i]);
            hi[i] = hi[i].max(pc[i] + m.axes[i]);
        }
        let a = m.image[2] * m.image[3];
        let w = if a.is_finite() && a > 0.0 { a } else { 1.0 };
        wsum += w;
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c += w * m.cov[i][j];
            }
        }
        inten += w * m.intensity;
        disp += w * m.disparity;
    }
    let pw = c0 + R * ((lo + hi) / 2.0);
    let half = (hi - lo) / 2.0;
    let mut out = parts[0].clone();
    out.centre = [pw.x, pw.y, pw.z];
    out.axes = [half.x, half.y, half.z];
    out.range = (pw - c0).norm();
    out.cov = cov.map(|row| row.map(|c| c / wsum));
    out.intensity = inten / wsum;
    out.disparity = disp / wsum;
    out
}

fn valid(e: &Ellipsoid) -> bool {
    e.centre.iter().all(|v| v.is_finite())
        && e.axes.iter().all(|v| v.is_finite() && *v >= 0.0)
        && e.cov.iter().flatten().all(|v| v.is_finite())
        && e.intensity.is_finite()
}

impl Tracker {
    /// An empty tracker; fails when `params` do not validate.
    pub fn new(params: TrackerParams) -> Result<Self, ObstacleError> {
        params.validate()?;
        Ok(Self {
            params,
            ..Self::default()
        })
    }

    /// The camera velocity (inertial frame, m/s) between the last step and a frame at
    /// time `t` from `pose`; `None` before the first step or when no time passed.
    pub fn velocity(&self, t: f64, pose: &CameraPose) -> Option<Vector3<f64>> {
        let (t0, p0) = (self.last_t?, self.last_position?);
        let dt = t - t0;
        if !(dt.is_finite() && dt > 1e-6) {
            return None;
        }
        let v = (pose.centre() - Vector3::from(p0)) / dt;
        v.iter().all(|x| x.is_finite()).then_some(v)
    }

    /// Confirmed tracks (obstacle hypotheses).
    pub fn hypotheses(&self) -> impl Iterator<Item = &Track> {
        self.tracks.iter().filter(|t| t.confirmed)
    }

    /// One frame at time `t` (s) from the camera `pose`: predict, gate, assign, update,
    /// destroy, spawn, promote. `measurements` are the frame's reconstructed regions
    /// inside the tracking volume; `volumes` supplies the tracking volume for exits.
    pub fn step(
        &mut self,
        t: f64,
        pose: &CameraPose,
        measurements: &[Ellipsoid],
        volumes: &ObstacleParams,
    ) -> Result<StepReport, ObstacleError> {
        if !t.is_finite() {
            return Err(ObstacleError::Param {
                field: "t",
                reason: "time is not finite".into(),
            });
        }
        pose.validate()?;
        let p = self.params;
        let dt = match self.last_t {
            Some(t0) => (t - t0).max(0.0),
            None => 0.0,
        };
        self.last_t = Some(t);
        self.last_position = Some(pose.position);
        self.predict(dt);
        let ok: Vec<bool> = measurements.iter().map(valid).collect();
        let pairs = self.candidate_pairs(measurements, &ok);
        let mut meas_used = self.assign(&pairs, measurements.len());
        let mut report = StepReport {
            measurement_track: vec![None; measurements.len()],
            ..StepReport::default()
        };
        let parts = p.absorb_gated.then(|| self.absorb(&pairs, &mut meas_used));
        // Update (an absorbed part joins its track's measurement).
        for (ti, tr) in self.tracks.iter_mut().enumerate() {
            let extra: &[usize] = parts.as_ref().map_or(&[], |v| &v[ti]);
            match tr.assigned {
                Some(mi) => {
                    let mine = || std::iter::once(mi).chain(extra.iter().copied());
                    let merged;
                    let m = if extra.is_empty() {
                        &measurements[mi]
                    } else {
                        let all: Vec<&Ellipsoid> = mine().map(|j| &measurements[j]).collect();
                        merged = union_of(&all, pose);
                        &merged
                    };
                    tr.update(m, &p)?;
                    report.assigned += 1;
                    for j in mine() {
                        report.measurement_track[j] = Some(tr.id);
                    }
                }
                None => tr.coast(pose, &p),
            }
            if tr.confidence >= p.promote {
                tr.confirmed = true;
            }
        }
        // Destroy: low confidence, or left the tracking volume.
        let before = self.tracks.len();
        self.tracks.retain(|tr| {
            let (s, l, h) = pose.flight_frame(&tr.position());
            let coasting = tr.confirmed && tr.misses_in_a_row <= p.coast_frames;
            (coasting || tr.confidence >= p.delete) && volumes.tracking.contains(s, l, h)
        });
        report.destroyed = before - self.tracks.len();
        self.spawn(measurements, &ok, &meas_used, &mut report);
        Ok(report)
    }

    /// The free-space test ([`TrackerParams::seen_through`], module docs): destroys every
    /// track not measured in the last [`Tracker::step`] whose image window the disparity
    /// map (`disparity`, row-major `width × height`, non-finite or ≤ 0 where invalid) sees
    /// through, and returns their ids. Nothing happens when `seen_through` is 0; a map
    /// whose length is not `width × height` is an error naming `disparity`.
    pub fn drop_seen_through(
        &mut self,
        disparity: &[f32],
        width: usize,
        height: usize,
        geo: &StereoGeometry,
        pose: &CameraPose,
    ) -> Result<Vec<u64>, ObstacleError> {
        if disparity.len() != width * height {
            return Err(ObstacleError::Param {
                field: "disparity",
                reason: format!("{} values for a {width} × {height} map", disparity.len()),
            });
        }
        let support = self.params.seen_through;
        let mut gone = Vec::new();
        if support > 0.0 {
            self.tracks.retain(|tr| {
                let drop = tr.assigned.is_none()
                    && seen_through(tr, disparity, width, height, geo, pose, support);
                if drop {
                    gone.push(tr.id);
                }
                !drop
            });
        }
        Ok(gone)
    }

    /// Prediction over `dt` seconds (static obstacles: the state stays, the covariance
    /// grows by `Q·dt`); clears last frame's assignments.
    fn predict(&mut self, dt: f64) {
        let p = self.params;
        let mut Q = M6::zeros();
        for i in 0..3 {
            Q[(i, i)] = p.q_pos * dt;
            Q[(3 + i, 3 + i)] = p.q_axes * dt;
        }
        for tr in self.tracks.iter_mut() {
            tr.P += Q;
            tr.assigned = None;
            tr.age += 1;
        }
    }

    /// Gated (track, measurement) pairs with their assignment cost `(cost, ti, mi)`,
    /// sorted by ascending cost (`ok`: which measurements are valid).
    fn candidate_pairs(&self, measurements: &[Ellipsoid], ok: &[bool]) -> Vec<(f64, usize, usize)> {
        let p = self.params;
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ti, tr) in self.tracks.iter().enumerate() {
            for (mi, m) in measurements.iter().enumerate() {
                if !ok[mi] {
                    continue;
                }
                if let Some(cost) = pair_cost(tr, m, &p) {
                    pairs.push((cost, ti, mi));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        pairs
    }

    /// Greedy assignment by ascending cost; returns which measurements were used.
    fn assign(&mut self, pairs: &[(f64, usize, usize)], n_meas: usize) -> Vec<bool> {
        let mut meas_used = vec![false; n_meas];
        for &(_, ti, mi) in pairs {
            if meas_used[mi] || self.tracks[ti].assigned.is_some() {
                continue;
            }
            meas_used[mi] = true;
            self.tracks[ti].assigned = Some(mi);
        }
        meas_used
    }

    /// [`TrackerParams::absorb_gated`]: per track (in track order), the measurements left
    /// unassigned that lie in its gate while it holds one of its own (each goes to the
    /// track of its lowest-cost pair); they are marked used.
    fn absorb(&self, pairs: &[(f64, usize, usize)], meas_used: &mut [bool]) -> Vec<Vec<usize>> {
        let mut parts = vec![Vec::new(); self.tracks.len()];
        for &(_, ti, mi) in pairs {
            if meas_used[mi] || self.tracks[ti].assigned.is_none() {
                continue;
            }
            meas_used[mi] = true;
            parts[ti].push(mi);
        }
        parts
    }

    /// A new track for every valid measurement left unassigned.
    fn spawn(
        &mut self,
        measurements: &[Ellipsoid],
        ok: &[bool],
        meas_used: &[bool],
        report: &mut StepReport,
    ) {
        let p = self.params;
        for (mi, m) in measurements.iter().enumerate() {
            if meas_used[mi] || !ok[mi] {
                continue;
            }
            let R = meas_cov(m, &p);
            if R.cholesky().is_none() {
                continue;
            }
            let id = self.next_id;
            self.next_id += 1;
            let confidence = 1.0 - p.lambda;
            self.tracks.push(Track {
                id,
                x: meas_vec(m),
                P: R,
                intensity: m.intensity,
                confidence,
                confirmed: confidence >= p.promote,
                hits: 1,
                misses: 0,
                misses_in_a_row: 0,
                age: 0,
                assigned: Some(mi),
            });
            report.spawned += 1;
            report.measurement_track[mi] = Some(id);
        }
    }
}

/// A disparity is "at" a track's disparity `d` within max([`DISPARITY_TOL_PX`],
/// [`DISPARITY_TOL_REL`]·d): the candidates' joining tolerance (`AttentionParams`
/// defaults), used by the free-space test and the visible extent.
const DISPARITY_TOL_PX: f64 = 1.0;
/// See [`DISPARITY_TOL_PX`].
const DISPARITY_TOL_REL: f64 = 0.15;

/// The disparity tolerance at disparity `d`: max(1 px, 15 %).
fn disparity_tol(d: f64) -> f64 {
    (DISPARITY_TOL_REL * d).max(DISPARITY_TOL_PX)
}

/// The image window of a box centred at `centre` (inertial frame) with width and height
/// semi-axes `axes[0..2]`: its centre's projection `(u, v)`, its disparity and its
/// half-extents in pixels (at least 2). `None` when the centre does not project into the
/// `width × height` image.
fn image_window(
    centre: &Vector3<f64>,
    axes: &[f64; 3],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
) -> Option<Window> {
    let pc = pose.world_to_cam(centre);
    let (u, v) = geo.project(&pc)?;
    if !(u >= 0.0 && v >= 0.0 && u < width as f64 && v < height as f64) {
        return None;
    }
    Some(Window {
        u,
        v,
        z: pc.z,
        d: geo.bf() / pc.z,
        ru: (axes[0] * geo.f / pc.z).max(2.0),
        rv: (axes[1] * geo.f / pc.z).max(2.0),
    })
}

/// See [`image_window`].
struct Window {
    u: f64,
    v: f64,
    /// Camera-frame depth of the centre (m).
    z: f64,
    d: f64,
    ru: f64,
    rv: f64,
}

/// Whether the disparity map sees through track `tr` (module docs, *Free space*).
fn seen_through(
    tr: &Track,
    disparity: &[f32],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    support: f64,
) -> bool {
    const STEP: usize = 2;
    const MIN_SAMPLES: usize = 12;
    let Some(Window {
        u, v, d, ru, rv, ..
    }) = image_window(&tr.position(), &tr.axes(), width, height, geo, pose)
    else {
        return false;
    };
    let (w, h) = (width as f64, height as f64);
    // "at or in front of the track": within the disparity tolerance of its disparity
    let floor = d - disparity_tol(d);
    let (u0, u1) = ((u - ru).max(0.0) as usize, (u + ru).min(w - 1.0) as usize);
    let (v0, v1) = ((v - rv).max(0.0) as usize, (v + rv).min(h - 1.0) as usize);
    let (mut samples, mut front) = (0usize, 0usize);
    for y in (v0..=v1).step_by(STEP) {
        for &d in disparity[y * width + u0..=y * width + u1]
            .iter()
            .step_by(STEP)
        {
            samples += 1;
            let d = d as f64;
            if d.is_finite() && d > 0.0 && d >= floor {
                front += 1;
            }
        }
    }
    samples >= MIN_SAMPLES && (front as f64) < support * samples as f64
}

/// Visible centre of a reported obstacle (module docs, *Visible extent*): the point at
/// the report's depth behind the centre of the image rectangle that the disparity map
/// fills at the report's disparity, grown from the report's projected box. `None` when
/// the report's centre does not project into the image or the map has the wrong size.
#[allow(clippy::too_many_arguments)]
pub fn visible_centre(
    o: &ObstacleReport,
    disparity: &[f32],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    ground: Option<&crate::vista::ground::GroundPlane>,
    p: &TrackerParams,
) -> Option<[f64; 3]> {
    let r = visible_rect(o, disparity, width, height, geo, pose, ground, p)?;
    Some(rect_centre(&r, disparity, width, geo, pose, ground, p))
}

/// Whether the ground plane explains disparity `d` at pixel `(x, y)` (within `tol`); never
/// without a plane.
fn ground_explains(
    ground: Option<&crate::vista::ground::GroundPlane>,
    tol: f64,
) -> impl Fn(usize, usize, f64) -> bool + '_ {
    move |x, y, d| ground.is_some_and(|g| (d - g.disparity_at(x as f64, y as f64)).abs() <= tol)
}

/// The image rectangle of a report's visible extent (`visible_rect`), inclusive pixel
/// ranges, with the report's depth and disparity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibleRect {
    /// Columns `u0..=u1`.
    pub u: (usize, usize),
    /// Rows `v0..=v1`.
    pub v: (usize, usize),
    /// The report's depth (camera z, m).
    pub z: f64,
    /// The report's disparity (px).
    pub d: f64,
}

/// The rectangle of [`visible_centre`]: the report's projected box grown over the
/// disparity map (module docs, *Visible extent*). `None` as for [`visible_centre`].
#[allow(clippy::too_many_arguments)]
fn visible_rect(
    o: &ObstacleReport,
    disparity: &[f32],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    ground: Option<&crate::vista::ground::GroundPlane>,
    p: &TrackerParams,
) -> Option<VisibleRect> {
    let (support, gap) = (p.extent_support, p.extent_gap);
    if disparity.len() != width * height {
        return None;
    }
    let Window {
        u,
        v,
        z,
        d: d0,
        ru,
        rv,
    } = image_window(
        &Vector3::from(o.position),
        &o.axes,
        width,
        height,
        geo,
        pose,
    )?;
    let (w, h) = (width as f64, height as f64);
    let tol = disparity_tol(d0);
    let hit_ground = ground_explains(ground, tol);
    // (at the report's disparity, at another one); a sample without a disparity, or one
    // the ground plane explains, is neither
    let sample = |x: usize, y: usize| {
        let d = disparity[y * width + x] as f64;
        if !(d.is_finite() && d > 0.0) || hit_ground(x, y, d) {
            return (false, false);
        }
        let near = (d - d0).abs() <= tol;
        (near, !near)
    };
    // enough of a line's samples (at least one) at the report's disparity
    let enough = |k: usize, n: usize| k > 0 && k as f64 >= support * n as f64;
    // A line's state from its samples in order: support, or transparent when it holds
    // too few samples of another disparity and is framed (samples at the report's
    // disparity in its first and its last quarter: a face between its edges, not a post
    // below a panel).
    let state = |line: &mut dyn Iterator<Item = (bool, bool)>| {
        let (mut n, mut hits, mut others) = (0usize, 0usize, 0usize);
        let (mut first, mut last) = (usize::MAX, 0usize);
        for (i, (hit, oth)) in line.enumerate() {
            n += 1;
            if hit {
                hits += 1;
                first = first.min(i);
                last = i;
            }
            others += usize::from(oth);
        }
        let framed = hits > 0 && 4 * first < n && 4 * last >= 3 * n;
        let quiet = (others as f64) < support * n as f64;
        if enough(hits, n) {
            Line::Support
        } else if p.extent_transparent && framed && quiet {
            Line::Transparent
        } else if quiet {
            Line::Quiet
        } else {
            Line::Miss
        }
    };
    let clamp_u = |x: f64| x.clamp(0.0, w - 1.0) as usize;
    let clamp_v = |y: f64| y.clamp(0.0, h - 1.0) as usize;
    // the pixels whose centres lie in the box (pixel-index coordinates)
    let (mut u0, mut u1) = (clamp_u((u - ru).ceil()), clamp_u((u + ru).floor()));
    let (mut v0, mut v1) = (clamp_v((v - rv).ceil()), clamp_v((v + rv).floor()));
    // Rows, up then down (not below the foot: nothing standing at this range shows
    // below the row where the ground is at its disparity), stepping over gaps of up to
    // `gap` of the box's height.
    let row_ok = |y: usize| state(&mut (u0..=u1).map(|x| sample(x, y)));
    let gv = ((gap * 2.0 * rv).round() as usize).max(2);
    let foot = ground
        .filter(|g| g.beta > 1e-9)
        .map(|g| g.cy + (d0 - g.c - g.a * (u - g.cx)) / g.beta)
        .map_or(height - 1, |f| f.clamp(v1 as f64, h - 1.0) as usize);
    v0 = grow(v0, 0, gv, 0, row_ok);
    v1 = grow(v1, foot, gv, 0, row_ok);
    // Columns over the rows found, the same way.
    let col_ok = |x: usize| state(&mut (v0..=v1).map(|y| sample(x, y)));
    let gu = ((gap * 2.0 * ru).round() as usize).max(2);
    let bridge = (p.extent_bridge_m.max(0.0) * geo.f / z).round() as usize;
    u0 = grow(u0, 0, gu, bridge, col_ok);
    u1 = grow(u1, width - 1, gu, bridge, col_ok);
    Some(VisibleRect {
        u: (u0, u1),
        v: (v0, v1),
        z,
        d: d0,
    })
}

/// The point [`visible_centre`] reports for rectangle `r`: at the report's depth (or,
/// with [`TrackerParams::extent_depth`], the depth of the rectangle's side edges) behind
/// its centre.
fn rect_centre(
    r: &VisibleRect,
    disparity: &[f32],
    width: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    ground: Option<&crate::vista::ground::GroundPlane>,
    p: &TrackerParams,
) -> [f64; 3] {
    let hit_ground = ground_explains(ground, disparity_tol(r.d));
    let z = if p.extent_depth {
        side_depth(disparity, width, r.u, r.v, r.z, r.d, geo, &hit_ground).unwrap_or(r.z)
    } else {
        r.z
    };
    let uc = 0.5 * (r.u.0 + r.u.1) as f64;
    let vc = 0.5 * (r.v.0 + r.v.1) as f64;
    let pw = pose.cam_to_world(&geo.back_project(uc, vc, z));
    [pw.x, pw.y, pw.z]
}

/// The visible centres of a frame's reports ([`visible_centre`]; `None` where it gives
/// none and for reports farther than [`TrackerParams::extent_range`], which keep their
/// track's centre). With [`TrackerParams::extent_union`] reports whose rectangles
/// overlap or touch (2 px), whose disparities agree (max(1 px, 15 %) of the larger) and
/// whose centres lie within the narrower one's lateral semi-axis across the flight line
/// are parts of one structure: each of them gets the centre of their rectangles' union
/// (module docs, *Parts of one structure*).
#[allow(clippy::too_many_arguments)]
pub fn visible_centres(
    reports: &[ObstacleReport],
    disparity: &[f32],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    ground: Option<&crate::vista::ground::GroundPlane>,
    p: &TrackerParams,
) -> Vec<Option<[f64; 3]>> {
    let rects: Vec<Option<VisibleRect>> = reports
        .iter()
        .map(|o| {
            (o.range <= p.extent_range)
                .then(|| visible_rect(o, disparity, width, height, geo, pose, ground, p))
                .flatten()
        })
        .collect();
    // connected parts: rectangles at one disparity that overlap or touch
    const TOUCH: usize = 2;
    let joins = |a: &VisibleRect, b: &VisibleRect| {
        let near = |(a0, a1): (usize, usize), (b0, b1): (usize, usize)| {
            a0 <= b1 + TOUCH && b0 <= a1 + TOUCH
        };
        (a.d - b.d).abs() <= disparity_tol(a.d.max(b.d)) && near(a.u, b.u) && near(a.v, b.v)
    };
    // parts of one vertical structure stand at one place across the flight line, however
    // the camera rolls: their centres lie within the narrower one's width of each other
    let lateral: Vec<f64> = reports
        .iter()
        .map(|o| pose.flight_frame(&Vector3::from(o.position)).1)
        .collect();
    let stacked = |i: usize, j: usize| {
        (lateral[i] - lateral[j]).abs() <= reports[i].axes[0].min(reports[j].axes[0])
    };
    let mut part: Vec<usize> = (0..rects.len()).collect();
    if p.extent_union {
        // grow each part until no rectangle outside it joins one inside (n ≤ a few tens)
        let mut changed = true;
        while changed {
            changed = false;
            for i in 0..rects.len() {
                for j in 0..rects.len() {
                    if let (Some(a), Some(b)) = (&rects[i], &rects[j]) {
                        if part[i] != part[j] && joins(a, b) && stacked(i, j) {
                            let (lo, hi) = (part[i].min(part[j]), part[i].max(part[j]));
                            part.iter_mut().filter(|q| **q == hi).for_each(|q| *q = lo);
                            changed = true;
                        }
                    }
                }
            }
        }
    }
    rects
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let r = r.as_ref()?;
            let mut u = r.u;
            let mut v = r.v;
            for b in (0..rects.len())
                .filter(|&j| part[j] == part[i])
                .filter_map(|j| rects[j].as_ref())
            {
                u = (u.0.min(b.u.0), u.1.max(b.u.1));
                v = (v.0.min(b.v.0), v.1.max(b.v.1));
            }
            let joined = VisibleRect { u, v, ..*r };
            Some(rect_centre(&joined, disparity, width, geo, pose, ground, p))
        })
        .collect()
}

/// How much farther (in disparity tolerances) the top quarter of a rectangle's support
/// may lie than its bottom quarter for [`collision_by_extent`] to count it as standing.
const STANDING_TOL: f64 = 0.25;

/// Nearest by visible extent (module docs, *Nearest by visible extent*): a confirmed
/// report outside the collision volume, nearer than the nearest collision obstacle,
/// whose visible rectangle (as [`visible_centre`] grows it, at the report's depth)
/// stands (its top quarter's support not farther than its bottom quarter's by more than
/// a quarter of the disparity tolerance) and reaches into the volume becomes a collision
/// obstacle; the nearest of them takes the nearest flag, unless the flag is withheld.
/// Beyond [`TrackerParams::extent_range`] its position becomes its rectangle's centre
/// (nearer, [`visible_centres`] places it). Reports must be sorted by range
/// ([`classify_frame`]). Returns how many reports became collision obstacles.
#[allow(clippy::too_many_arguments)]
pub fn collision_by_extent(
    reports: &mut [ObstacleReport],
    withheld: bool,
    disparity: &[f32],
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    ground: Option<&crate::vista::ground::GroundPlane>,
    p: &TrackerParams,
    vol: &ObstacleParams,
) -> usize {
    // only a farther collision obstacle is ever displaced: no alarm is raised by this
    let Some(nearest) = reports.iter().find(|o| o.collision).map(|o| o.range) else {
        return 0;
    };
    let mut changed = 0;
    for o in reports
        .iter_mut()
        .filter(|o| !o.collision && o.range < nearest)
    {
        let Some(r) = visible_rect(o, disparity, width, height, geo, pose, ground, p) else {
            continue;
        };
        if !standing(&r, disparity, width) {
            continue;
        }
        // the rectangle's corners at the report's depth, in the flight frame
        let corner = |u: usize, v: usize| {
            pose.flight_frame(&pose.cam_to_world(&geo.back_project(u as f64, v as f64, r.z)))
        };
        let cs = [
            corner(r.u.0, r.v.0),
            corner(r.u.1, r.v.0),
            corner(r.u.0, r.v.1),
            corner(r.u.1, r.v.1),
        ];
        let lo = |f: fn(&(f64, f64, f64)) -> f64| cs.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi =
            |f: fn(&(f64, f64, f64)) -> f64| cs.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let (l0, l1) = (lo(|c| c.1), hi(|c| c.1));
        let (h0, h1) = (lo(|c| c.2), hi(|c| c.2));
        let s = cs.iter().map(|c| c.0).sum::<f64>() / 4.0;
        let (lc, hc) = (0.5 * (l0 + l1), 0.5 * (h0 + h1));
        if vol
            .collision
            .reaches(s, lc, hc, [0.0, 0.5 * (l1 - l0), 0.5 * (h1 - h0)])
        {
            o.collision = true;
            changed += 1;
            if o.range > p.extent_range {
                o.position = rect_centre(&r, disparity, width, geo, pose, ground, p);
            }
        }
    }
    if changed > 0 && !withheld {
        // the reports are sorted by range: the first collision one is now the nearest
        let first = reports.iter().position(|o| o.collision);
        for (i, o) in reports.iter_mut().enumerate() {
            o.nearest = Some(i) == first;
        }
    }
    changed
}

/// Whether a visible rectangle stands (see [`collision_by_extent`]): the median support
/// disparity of its top quarter is not below its bottom quarter's by more than
/// [`STANDING_TOL`] tolerances. The ground at the report's depth rises in the image as it
/// recedes, so a rectangle grown over it is farther at its top.
fn standing(r: &VisibleRect, disparity: &[f32], width: usize) -> bool {
    let tol = disparity_tol(r.d);
    let q = ((r.v.1 - r.v.0 + 1) / 4).max(1);
    let median = |ys: std::ops::RangeInclusive<usize>| -> Option<f64> {
        let mut v: Vec<f64> = ys
            .flat_map(|y| (r.u.0..=r.u.1).map(move |x| disparity[y * width + x] as f64))
            .filter(|d| d.is_finite() && (d - r.d).abs() <= tol)
            .collect();
        if v.len() < 8 {
            return None;
        }
        let m = v.len() / 2;
        Some(*v.select_nth_unstable_by(m, f64::total_cmp).1)
    };
    match (median(r.v.0..=r.v.0 + q - 1), median(r.v.1 + 1 - q..=r.v.1)) {
        (Some(top), Some(bottom)) => top >= bottom - STANDING_TOL * tol,
        _ => false,
    }
}

/// The quantile of a side band's depths that [`side_depth`] takes (round 16: 0.5 and 0.75
/// were measured too, README).
const SIDE_DEPTH_QUANTILE: f64 = 0.9;

/// The depth of a report's centre from the side edges of its rectangle (module docs,
/// *Visible depth*): the mean of the 90th-percentile depths of the two edge bands (an eighth of
/// the rectangle's width each, at least 2 columns), over the samples from the report's
/// disparity (within the tolerance) back to a depth as deep as the rectangle is wide,
/// the ground plane's samples left out. Kept between `z` and `z` plus half the
/// rectangle's width. `None` when the rectangle is under 5 columns wide or an edge has
/// too few samples (8, and a tenth of its band).
#[allow(clippy::too_many_arguments)]
fn side_depth(
    disparity: &[f32],
    width: usize,
    (u0, u1): (usize, usize),
    (v0, v1): (usize, usize),
    z: f64,
    d0: f64,
    geo: &StereoGeometry,
    on_ground: &impl Fn(usize, usize, f64) -> bool,
) -> Option<f64> {
    let cols = u1 - u0 + 1;
    if cols < 5 || z <= 0.0 {
        return None;
    }
    let bf = geo.bf();
    let metric_width = cols as f64 * z / geo.f;
    let d_hi = d0 + disparity_tol(d0);
    let d_lo = (bf / (z + metric_width)).min(d0 - disparity_tol(d0));
    let band = (cols / 8).max(2);
    let edge = |xs: std::ops::RangeInclusive<usize>| -> Option<f64> {
        let n = (xs.end() - xs.start() + 1) * (v1 - v0 + 1);
        let mut depths: Vec<f64> = Vec::new();
        for y in v0..=v1 {
            for x in xs.clone() {
                let d = disparity[y * width + x] as f64;
                if d.is_finite() && d > 0.0 && d >= d_lo && d <= d_hi && !on_ground(x, y, d) {
                    depths.push(bf / d);
                }
            }
        }
        if depths.len() < 8 || (depths.len() as f64) < 0.1 * n as f64 {
            return None;
        }
        // the band's far samples: the silhouette, not the surface turning towards the camera
        let m = ((SIDE_DEPTH_QUANTILE * depths.len() as f64) as usize).min(depths.len() - 1);
        Some(*depths.select_nth_unstable_by(m, f64::total_cmp).1)
    };
    let left = edge(u0..=u0 + band - 1)?;
    let right = edge(u1 + 1 - band..=u1)?;
    Some((0.5 * (left + right)).clamp(z, z + 0.5 * metric_width))
}

/// What one row (column) of [`visible_centre`]'s scan holds.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Line {
    /// Enough samples at the report's disparity.
    Support,
    /// Too few, and too few of another disparity to say it is not the obstacle.
    Transparent,
    /// Too few of either, not framed: stepped over only as part of a bridge.
    Quiet,
    /// Too few at the report's disparity, enough of another.
    Miss,
}

/// Grows an edge of [`visible_centre`]'s rectangle from line `from` one line at a time
/// towards `limit` (either side) while lines hold support, stepping over runs of at most
/// `gap` missed lines (transparent ones do not count); returns the last line with
/// support (`from` if none). Past the gap the scan goes on only over quiet or transparent
/// lines, up to `bridge` lines from the last support in all (a bridge over a textureless
/// face to its far edge; 0 = none): a line with another disparity, or the bridge's end,
/// stops it at the last support.
fn grow(
    from: usize,
    limit: usize,
    gap: usize,
    bridge: usize,
    state: impl Fn(usize) -> Line,
) -> usize {
    let (mut edge, mut line, mut miss) = (from, from, 0);
    while line != limit {
        line = if limit > from { line + 1 } else { line - 1 };
        let s = state(line);
        if s == Line::Support {
            edge = line;
            miss = 0;
            continue;
        }
        if s != Line::Transparent || miss > gap {
            miss += 1;
        }
        if miss > gap && (miss > bridge || s == Line::Miss) {
            break;
        }
    }
    edge
}

/// The assignment cost of measurement `m` for track `tr` (`νᵀS⁻¹ν` plus the intensity
/// term), or `None` outside the gate (centre χ² or intensity difference).
fn pair_cost(tr: &Track, m: &Ellipsoid, p: &TrackerParams) -> Option<f64> {
    let dI = m.intensity - tr.intensity;
    if dI.abs() > p.max_intensity_diff {
        return None;
    }
    let S = tr.P + meas_cov(m, p);
    let nu = meas_vec(m) - tr.x;
    let Spp: Matrix3<f64> = S.fixed_view::<3, 3>(0, 0).into_owned();
    let Spp_inv = Spp.try_inverse()?;
    let nup = Vector3::new(nu[0], nu[1], nu[2]);
    let d2 = crate::kalman::nis(&nup, &Spp_inv);
    if !(d2.is_finite() && d2 <= p.gate) {
        return None;
    }
    let S_inv = S.try_inverse()?;
    let cost = crate::kalman::nis(&nu, &S_inv) + p.w_intensity * (dI / p.sigma_intensity).powi(2);
    cost.is_finite().then_some(cost)
}

impl Track {
    /// The Kalman update with measurement `m` (Joseph form, symmetrised) and the hit
    /// bookkeeping.
    fn update(&mut self, m: &Ellipsoid, p: &TrackerParams) -> Result<(), ObstacleError> {
        let R = meas_cov(m, p);
        let nu = meas_vec(m) - self.x;
        // Joseph form with H = I₆ (crate::kalman)
        let post = crate::kalman::joseph_update(&self.x, &self.P, &nu, &M6::identity(), &R)
            .map_err(|_| ObstacleError::NotPositiveDefinite {
                id: self.id,
                what: "innovation covariance".into(),
            })?;
        let P = post.p;
        if P.cholesky().is_none() {
            return Err(ObstacleError::NotPositiveDefinite {
                id: self.id,
                what: "updated state covariance".into(),
            });
        }
        self.x = post.x;
        for i in 3..6 {
            self.x[i] = self.x[i].max(0.0);
        }
        self.P = P;
        self.intensity = 0.7 * self.intensity + 0.3 * m.intensity;
        self.confidence = p.lambda * self.confidence + (1.0 - p.lambda);
        self.hits += 1;
        self.misses_in_a_row = 0;
        Ok(())
    }

    /// A missed frame: confidence decays and the centre variance grows by
    /// `(coast_sigma_rel · range)²` per coordinate.
    fn coast(&mut self, pose: &CameraPose, p: &TrackerParams) {
        self.confidence *= p.lambda;
        self.misses += 1;
        self.misses_in_a_row += 1;
        let r = (self.position() - pose.centre()).norm();
        let g = (p.coast_sigma_rel * r).powi(2);
        for i in 0..3 {
            self.P[(i, i)] += g;
        }
    }
}

/// One obstacle hypothesis as reported per frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ObstacleReport {
    /// The track's id ([`Track::id`]).
    pub id: u64,
    /// Centre (inertial frame, m): the track's, or within
    /// [`TrackerParams::extent_range`] the visible centre the pipeline puts there (module
    /// docs, *Visible extent*).
    pub position: [f64; 3],
    /// Semi-axes `[w, h, d]` (m).
    pub axes: [f64; 3],
    /// Centre covariance (inertial frame, m²).
    pub cov: [[f64; 3]; 3],
    /// Range from the camera (m).
    pub range: f64,
    /// The track's confidence in [0, 1].
    pub confidence: f64,
    /// Inside the collision volume.
    pub collision: bool,
    /// The nearest collision obstacle.
    pub nearest: bool,
    /// Measured this frame.
    pub measured: bool,
    /// Consecutive frames without a measurement (coasting on the prediction).
    pub misses_in_a_row: usize,
}

/// The half extents `(along, lateral, vertical)` of a track's semi-axes `[w, h, d]`
/// (camera x, y, z) that count for the collision test ([`ObstacleParams::collision_extent`]).
pub fn collision_extent(axes: &[f64; 3], params: &ObstacleParams) -> [f64; 3] {
    let f = params.collision_extent;
    let fv = f.max(params.collision_extent_vertical);
    [f * axes[2], f * axes[0], fv * axes[1]]
}

/// The report of track `tr` from `pose` (nearest flag unset).
fn report(tr: &Track, pose: &CameraPose, params: &ObstacleParams) -> ObstacleReport {
    let pw = tr.position();
    let (s, l, h) = pose.flight_frame(&pw);
    let C = tr.cov_position();
    let mut cov = [[0.0; 3]; 3];
    for (i, row) in cov.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = C[(i, j)];
        }
    }
    ObstacleReport {
        id: tr.id,
        position: [pw.x, pw.y, pw.z],
        axes: tr.axes(),
        cov,
        range: (pw - pose.centre()).norm(),
        confidence: tr.confidence,
        collision: params
            .collision
            .reaches(s, l, h, collision_extent(&tr.axes(), params)),
        nearest: false,
        measured: tr.assigned.is_some(),
        misses_in_a_row: tr.misses_in_a_row,
    }
}

/// Obstacle hypotheses (confirmed tracks) of the current frame, with the collision and
/// nearest flags; sorted by range. The reports of [`classify_frame`].
pub fn classify(
    tracker: &Tracker,
    pose: &CameraPose,
    params: &ObstacleParams,
) -> Vec<ObstacleReport> {
    classify_frame(tracker, pose, params).reports
}

/// What [`classify_frame`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct Classified {
    /// Obstacle hypotheses (confirmed tracks), sorted by range, with the collision and
    /// nearest flags.
    pub reports: Vec<ObstacleReport>,
    /// The unconfirmed track that withheld the nearest flag this frame (module docs,
    /// *Nearest withheld*); `None` when the nearest was not withheld.
    pub withheld_by: Option<ObstacleReport>,
}

/// Obstacle hypotheses (confirmed tracks) of the current frame, with the collision and
/// nearest flags; sorted by range. The nearest flag may be withheld (module docs,
/// *Nearest withheld*).
///
/// **Nearer candidate \[choice\]** (issue 11; [`TrackerParams::nearer_tentative`] > 0):
/// once a confirmed collision obstacle is reported, an unconfirmed track measured this
/// frame inside the collision volume and nearer than `nearer_tentative` times its range
/// is a nearer threat seen but not yet confirmed (a small obstacle off the flight line
/// in front of a large one behind it). The nearest such track is then added to the
/// reports as the nearest collision obstacle. Without a confirmed collision obstacle
/// nothing changes, so an unconfirmed track never raises an alarm by itself.
pub fn classify_frame(tracker: &Tracker, pose: &CameraPose, params: &ObstacleParams) -> Classified {
    let mut out: Vec<ObstacleReport> = tracker
        .hypotheses()
        .map(|tr| report(tr, pose, params))
        .collect();
    out.sort_by(|a, b| a.range.total_cmp(&b.range));
    let Some(ni) = out.iter().position(|o| o.collision) else {
        return Classified {
            reports: out,
            withheld_by: None,
        };
    };
    // The nearest unconfirmed track measured this frame, with at least `min_hits` hits,
    // inside the collision volume at less than `ratio` of the nearest confirmed one's
    // range (0 = the rule is off).
    let nearer_unconfirmed = |ratio: f64, min_hits: usize| {
        tracker
            .tracks
            .iter()
            .filter(|tr| ratio > 0.0 && !tr.confirmed && tr.assigned.is_some())
            .filter(|tr| tr.hits >= min_hits)
            .map(|tr| report(tr, pose, params))
            .filter(|o| o.collision && o.range < ratio * out[ni].range)
            .min_by(|a, b| a.range.total_cmp(&b.range))
    };
    let p = &tracker.params;
    let nearer = nearer_unconfirmed(p.nearer_tentative, 1);
    let withheld_by = nearer
        .is_none()
        .then(|| nearer_unconfirmed(p.withhold_nearer, p.withhold_hits))
        .flatten();
    match nearer {
        Some(mut o) => {
            o.nearest = true;
            let at = out.partition_point(|q| q.range < o.range);
            out.insert(at, o);
        }
        None if withheld_by.is_some() => {}
        None => out[ni].nearest = true,
    }
    Classified {
        reports: out,
        withheld_by,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn pose(y: f64) -> CameraPose {
        CameraPose {
            position: [0.0, y, 6.0],
            heading_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    /// A tracker with `params` after three frames measuring one obstacle at (0, 0, 6)
    /// from 30, 29 and 28 m (σ `sig`): its track is confirmed and was measured last.
    fn three_hits(params: TrackerParams, sig: [f64; 3]) -> Tracker {
        let vol = ObstacleParams::default();
        let mut tr = Tracker::new(params).unwrap();
        for k in 0..3 {
            let m = meas([0.0, 0.0, 6.0], sig, 120.0);
            tr.step(k as f64 * 0.2, &pose(-30.0 + k as f64), &[m], &vol)
                .unwrap();
        }
        tr
    }

    fn meas(c: [f64; 3], sigma: [f64; 3], intensity: f64) -> Ellipsoid {
        let mut cov = [[0.0; 3]; 3];
        for i in 0..3 {
            cov[i][i] = sigma[i] * sigma[i];
        }
        Ellipsoid {
            label: 0,
            centre: c,
            cov,
            axes: [0.5, 0.4, 0.25],
            range: 0.0,
            disparity: 0.0,
            intensity,
            image: [0.0; 5],
        }
    }

    /// A wall seen whole for three frames, then cut into two parts side by side: with
    /// `absorb_gated` the second part joins the track (one track, its box widened to the
    /// union, its centre held); without, it spawns a duplicate track.
    #[test]
    fn a_second_part_in_the_gate_is_absorbed_not_spawned() {
        let vol = ObstacleParams::default();
        let sig = [0.4, 1.0, 0.4];
        let run = |absorb: bool| {
            let params = TrackerParams {
                absorb_gated: absorb,
                ..TrackerParams::default()
            };
            let mut tr = three_hits(params, sig);
            let parts = [
                meas([-0.6, 0.0, 6.0], sig, 120.0),
                meas([0.6, 0.0, 6.0], sig, 120.0),
            ];
            let rep = tr.step(0.6, &pose(-27.0), &parts, &vol).unwrap();
            (tr, rep)
        };
        let (tr, rep) = run(false);
        let w_plain = tr.tracks[0].x[3];
        assert_eq!(
            tr.tracks.len(),
            2,
            "without absorbing, the second part spawns"
        );
        assert_eq!(rep.spawned, 1);
        let (tr, rep) = run(true);
        assert_eq!(tr.tracks.len(), 1, "the second part joins the track");
        assert_eq!(rep.spawned, 0);
        let id = tr.tracks[0].id;
        assert_eq!(rep.measurement_track, vec![Some(id), Some(id)]);
        let t = &tr.tracks[0];
        // union of the two boxes: x ∈ [−1.1, 1.1], so the width semi-axis grows (the part
        // alone keeps it at its 0.5)
        assert!(t.x[0].abs() < 0.05, "centre x {}", t.x[0]);
        assert!(
            t.x[3] > w_plain + 0.05 && w_plain < 0.55,
            "width semi-axis {} vs {w_plain}",
            t.x[3]
        );
        // the union helper itself
        let parts = [
            meas([-0.6, 0.0, 6.0], sig, 120.0),
            meas([0.6, 0.0, 6.0], sig, 120.0),
        ];
        let u = union_of(&[&parts[0], &parts[1]], &pose(-27.0));
        assert!((u.centre[0]).abs() < 1e-12 && (u.axes[0] - 1.1).abs() < 1e-12);
        assert!((u.axes[1] - 0.4).abs() < 1e-12 && (u.range - 27.0).abs() < 1e-9);
    }

    /// The free-space test: a coasting track whose window the disparity map sees through
    /// (a farther surface, or no valid disparity at all) is destroyed; its own disparity,
    /// a nearer occluder or its textured edges keep it; a measured track, a track outside
    /// the image and `seen_through = 0` are never judged.
    #[test]
    fn a_coasting_track_the_disparity_sees_through_is_dropped() {
        let vol = ObstacleParams::default();
        let geo = StereoGeometry {
            f: 500.0,
            cx: 320.0,
            cy: 240.0,
            baseline: 0.5,
        };
        let (w, h) = (640usize, 480usize);
        let sig = [0.3, 0.3, 0.5];
        let params = TrackerParams {
            seen_through: 0.05,
            ..TrackerParams::default()
        };
        let mut tr = three_hits(params, sig);
        assert!(tr.tracks[0].confirmed);
        let measured = tr.clone();
        // Frame 4: nothing measured, the track coasts 27 m ahead (disparity 250/27 = 9.26).
        let p4 = pose(-27.0);
        tr.step(0.6, &p4, &[], &vol).unwrap();
        assert!(tr.tracks[0].assigned.is_none());
        let d_track = geo.bf() / 27.0;
        let fill = |d: f32| vec![d; w * h];
        let gone =
            |map: &[f32], t: &Tracker| t.clone().drop_seen_through(map, w, h, &geo, &p4).unwrap();
        // A farther surface, or no texture: seen through.
        let id = tr.tracks[0].id;
        assert_eq!(gone(&fill((geo.bf() / 60.0) as f32), &tr), vec![id]);
        assert_eq!(gone(&fill(f32::INFINITY), &tr), vec![id]);
        // Its own disparity, a little short of it (within max(1 px, 15 %)), or a nearer
        // occluder: kept.
        assert!(gone(&fill(d_track as f32), &tr).is_empty());
        assert!(gone(&fill((0.9 * d_track) as f32), &tr).is_empty());
        assert!(gone(&fill((geo.bf() / 10.0) as f32), &tr).is_empty());
        // A plain face with textured edges: its columns at the window's border carry its
        // disparity, the rest is invalid; well over 5 % of the samples: kept.
        let mut edges = fill(f32::INFINITY);
        let ru = (tr.tracks[0].axes()[0] * geo.f / 27.0).max(2.0);
        for y in 0..h {
            for x in [320.0 - ru, 320.0 + ru] {
                for dx in 0..3 {
                    edges[y * w + (x as usize + dx).min(w - 1)] = d_track as f32;
                }
            }
        }
        assert!(gone(&edges, &tr).is_empty());
        // The track removed from the tracker itself.
        let mut t2 = tr.clone();
        t2.drop_seen_through(&fill(f32::INFINITY), w, h, &geo, &p4)
            .unwrap();
        assert!(t2.tracks.is_empty());
        // A map of the wrong size is an error, and nothing is dropped.
        let mut t3 = tr.clone();
        match t3.drop_seen_through(&fill(f32::INFINITY)[1..], w, h, &geo, &p4) {
            Err(ObstacleError::Param { field, .. }) => assert_eq!(field, "disparity"),
            other => panic!("{other:?}"),
        }
        assert_eq!(t3.tracks.len(), 1);
        // Measured in the last step: not judged.
        assert!(measured.tracks[0].assigned.is_some());
        assert!(gone(&fill(f32::INFINITY), &measured).is_empty());
        // Off, or behind the camera / outside the image: not judged.
        let mut off = tr.clone();
        off.params.seen_through = 0.0;
        assert!(gone(&fill(f32::INFINITY), &off).is_empty());
        let side = CameraPose {
            heading_deg: 90.0,
            ..p4
        };
        assert!(tr
            .clone()
            .drop_seen_through(&fill(f32::INFINITY), w, h, &geo, &side)
            .unwrap()
            .is_empty());
        // Invalid settings are refused, the field named.
        let bad = TrackerParams {
            seen_through: 1.5,
            ..TrackerParams::default()
        };
        match Tracker::new(bad) {
            Err(ObstacleError::Param { field, .. }) => assert_eq!(field, "seen_through"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn static_obstacle_converges_and_is_promoted() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let truth = [0.5, 0.0, 6.0];
        let vol = ObstacleParams::default();
        let mut tr = Tracker::new(TrackerParams::default()).unwrap();
        let mut errs = Vec::new();
        for k in 0..30 {
            let y = -50.0 + k as f64;
            let r = -y;
            // Range σ grows with r² like stereo; lateral/vertical small.
            let sr = r * r / 127.0 * 0.35;
            let n = |s: f64, rng: &mut rand_pcg::Pcg64| Normal::new(0.0, s).unwrap().sample(rng);
            let m = meas(
                [
                    truth[0] + n(0.05, &mut rng),
                    truth[1] + n(sr, &mut rng),
                    truth[2] + n(0.05, &mut rng),
                ],
                [0.05, sr, 0.05],
                200.0,
            );
            // A clutter measurement far to the side.
            let c = meas([12.0, 10.0, 1.0], [0.1, 2.0, 0.1], 90.0);
            let rep = tr.step(k as f64 * 0.2, &pose(y), &[m, c], &vol).unwrap();
            assert_eq!(rep.measurement_track.len(), 2);
            let obs = classify(&tr, &pose(y), &vol);
            if k >= 1 {
                assert_eq!(obs.len(), 2, "frame {k}");
                let near: Vec<_> = obs.iter().filter(|o| o.nearest).collect();
                assert_eq!(near.len(), 1);
                let e = ((near[0].position[0] - truth[0]).powi(2)
                    + (near[0].position[1] - truth[1]).powi(2)
                    + (near[0].position[2] - truth[2]).powi(2))
                .sqrt();
                errs.push((e, sr));
                // The side clutter is tracked but is no collision obstacle.
                assert!(obs.iter().any(|o| !o.collision));
            }
        }
        assert_eq!(tr.tracks.len(), 2, "one track per obstacle");
        // Filtered error beats a single measurement's σ at the end.
        let (e, sr) = *errs.last().unwrap();
        assert!(e < sr, "final error {e} vs measurement σ {sr}");
    }

    #[test]
    fn spawn_on_entry_destroy_on_exit_and_misses() {
        let vol = ObstacleParams::default();
        let mut tr = Tracker::new(TrackerParams::default()).unwrap();
        let m = meas([0.0, 0.0, 6.0], [0.1, 1.0, 0.1], 200.0);
        tr.step(0.0, &pose(-20.0), std::slice::from_ref(&m), &vol)
            .unwrap();
        assert_eq!(tr.tracks.len(), 1);
        assert!(!tr.tracks[0].confirmed);
        tr.step(0.2, &pose(-19.0), std::slice::from_ref(&m), &vol)
            .unwrap();
        assert!(tr.tracks[0].confirmed);
        // Misses: coasts, then is destroyed when its confidence decays.
        let mut k = 2;
        while !tr.tracks.is_empty() {
            tr.step(0.2 * k as f64, &pose(-19.0), &[], &vol).unwrap();
            k += 1;
            assert!(k < 20);
        }
        assert!(k > 4, "coasted only {} frames", k - 2);
        // Exit: the camera passes the obstacle.
        tr.step(10.0, &pose(-20.0), std::slice::from_ref(&m), &vol)
            .unwrap();
        assert_eq!(tr.tracks.len(), 1);
        let rep = tr.step(10.2, &pose(1.0), &[], &vol).unwrap();
        assert_eq!(rep.destroyed, 1);
        assert!(tr.tracks.is_empty());
    }

    #[test]
    fn confirmed_track_coasts_three_misses_and_is_reacquired_in_its_gate() {
        let vol = ObstacleParams::default();
        // λ = 0.5: three misses take a just-confirmed track (0.75) to 0.094, below
        // `delete`.
        let p = TrackerParams {
            lambda: 0.5,
            ..TrackerParams::default()
        };
        let mut tr = Tracker::new(p).unwrap();
        // Range σ 1 m along y at 20 m.
        let m = meas([0.0, 0.0, 6.0], [0.1, 1.0, 0.1], 200.0);
        let mut t = 0.0;
        let mut y = -20.0;
        for _ in 0..2 {
            tr.step(t, &pose(y), std::slice::from_ref(&m), &vol)
                .unwrap();
            t += 0.2;
            y += 0.8;
        }
        assert!(tr.tracks[0].confirmed);
        let id = tr.tracks[0].id;
        let c_before = tr.tracks[0].confidence;
        // Three missed frames: still reported, coasting, confidence decaying.
        let mut last_c = c_before;
        let mut last_var = tr.tracks[0].P[(0, 0)];
        for miss in 1..=p.coast_frames {
            tr.step(t, &pose(y), &[], &vol).unwrap();
            t += 0.2;
            y += 0.8;
            let obs = classify(&tr, &pose(y), &vol);
            assert_eq!(obs.len(), 1, "miss {miss}: track dropped");
            let o = &obs[0];
            assert_eq!(o.id, id);
            assert!(!o.measured && o.misses_in_a_row == miss);
            assert!(o.collision, "miss {miss}: collision status lost");
            assert!(o.confidence < last_c);
            last_c = o.confidence;
            // The gate widens while coasting.
            assert!(tr.tracks[0].P[(0, 0)] > last_var);
            last_var = tr.tracks[0].P[(0, 0)];
        }
        // Without the coasting rule the confidence alone would have dropped it.
        assert!(last_c < p.delete, "confidence {last_c}");
        // Re-acquired: a measurement 0.8 m to the side (outside the gate of the fresh
        // track's covariance, inside the widened one) goes to the same track.
        let m2 = meas([0.8, 0.3, 6.0], [0.1, 1.0, 0.1], 205.0);
        let fresh = {
            let mut f = Tracker::new(p).unwrap();
            f.step(0.0, &pose(-20.0), std::slice::from_ref(&m), &vol)
                .unwrap();
            let rep = f
                .step(0.2, &pose(-19.2), std::slice::from_ref(&m2), &vol)
                .unwrap();
            rep.spawned
        };
        assert_eq!(fresh, 1, "0.8 m is outside a fresh track's gate");
        let rep = tr
            .step(t, &pose(y), std::slice::from_ref(&m2), &vol)
            .unwrap();
        assert_eq!(rep.measurement_track[0], Some(id));
        assert_eq!(rep.spawned, 0);
        assert_eq!(tr.tracks[0].misses_in_a_row, 0);
        // An unconfirmed track is not coasted: spawned at 0.5, then 0.25, 0.125,
        // 0.0625 < delete.
        let mut u = Tracker::new(p).unwrap();
        u.step(0.0, &pose(-20.0), std::slice::from_ref(&m), &vol)
            .unwrap();
        let mut k = 0;
        while !u.tracks.is_empty() {
            k += 1;
            u.step(0.2 * k as f64, &pose(-20.0), &[], &vol).unwrap();
        }
        assert_eq!(k, 3);
        // A confirmed track dies after more than coast_frames misses.
        let mut n = 0;
        while !tr.tracks.is_empty() {
            n += 1;
            tr.step(t + 0.2 * n as f64, &pose(y), &[], &vol).unwrap();
            assert!(n < 20);
        }
        assert!(n > p.coast_frames, "dropped after {n} misses");
    }

    #[test]
    fn nearer_unconfirmed_track_is_reported_only_beside_a_confirmed_alarm() {
        let vol = ObstacleParams::default();
        let p = TrackerParams {
            nearer_tentative: 0.85,
            ..TrackerParams::default()
        };
        let far = meas([1.0, 0.0, 6.0], [0.2, 2.0, 0.2], 120.0);
        let near = meas([-1.0, -20.0, 6.0], [0.2, 1.0, 0.2], 200.0);
        let beside = meas([12.0, -20.0, 6.0], [0.2, 1.0, 0.2], 200.0);
        // Alone, an unconfirmed track raises nothing.
        let mut tr = Tracker::new(p).unwrap();
        tr.step(0.0, &pose(-45.0), std::slice::from_ref(&near), &vol)
            .unwrap();
        assert!(classify(&tr, &pose(-45.0), &vol).is_empty());
        // A confirmed obstacle 45 m ahead, then a nearer one appears at 25 m.
        let mut tr = Tracker::new(p).unwrap();
        for k in 0..2 {
            tr.step(
                0.2 * k as f64,
                &pose(-45.0),
                std::slice::from_ref(&far),
                &vol,
            )
            .unwrap();
        }
        let obs = classify(&tr, &pose(-45.0), &vol);
        assert_eq!(obs.iter().filter(|o| o.nearest).count(), 1);
        tr.step(
            0.4,
            &pose(-45.0),
            &[far.clone(), near.clone(), beside],
            &vol,
        )
        .unwrap();
        let obs = classify(&tr, &pose(-45.0), &vol);
        let n: Vec<_> = obs.iter().filter(|o| o.nearest).collect();
        assert_eq!(n.len(), 1);
        assert!((n[0].range - 25.0).abs() < 0.5, "{:?}", n[0]);
        assert!(n[0].measured && n[0].collision);
        // Sorted by range; the confirmed far one is still reported, not nearest.
        assert!(obs.windows(2).all(|w| w[0].range <= w[1].range));
        assert!(obs
            .iter()
            .any(|o| !o.nearest && (o.range - 45.0).abs() < 1.0));
        // Off: the confirmed obstacle stays the nearest.
        tr.params.nearer_tentative = 0.0;
        let obs = classify(&tr, &pose(-45.0), &vol);
        assert_eq!(obs.len(), 1);
        assert!(obs[0].nearest && (obs[0].range - 45.0).abs() < 1.0);
        // Not measured this frame: not reported either.
        tr.params.nearer_tentative = 0.85;
        tr.step(0.6, &pose(-45.0), &[far], &vol).unwrap();
        let obs = classify(&tr, &pose(-45.0), &vol);
        assert!(obs.iter().find(|o| o.nearest).unwrap().range > 40.0);
    }

    #[test]
    fn the_nearest_is_withheld_while_a_nearer_candidate_is_unconfirmed() {
        let vol = ObstacleParams::default();
        let p = TrackerParams::default();
        assert_eq!((p.withhold_nearer, p.withhold_hits), (0.85, 2));
        let far = meas([1.0, 0.0, 6.0], [0.2, 2.0, 0.2], 120.0);
        let near = meas([-1.0, -20.0, 6.0], [0.2, 1.0, 0.2], 200.0);
        let beside = meas([12.0, -20.0, 6.0], [0.2, 1.0, 0.2], 200.0);
        let at = pose(-45.0);
        // The far obstacle is confirmed on its second hit (0.4, then 0.64 ≥ promote); a
        // candidate `c` is spawned on the third frame, missed, then measured again: two
        // hits, confidence 0.4·0.6·0.6 + 0.4 = 0.544, still unconfirmed.
        let run = |p: TrackerParams, c: &Ellipsoid| {
            let mut tr = Tracker::new(p).unwrap();
            let frames = [
                vec![far.clone()],
                vec![far.clone()],
                vec![far.clone(), c.clone()],
                vec![far.clone()],
                vec![far.clone(), c.clone()],
            ];
            let mut out = Vec::new();
            for (k, f) in frames.iter().enumerate() {
                tr.step(0.2 * k as f64, &at, f, &vol).unwrap();
                out.push(classify_frame(&tr, &at, &vol));
            }
            (tr, out)
        };
        let nearest = |c: &Classified| c.reports.iter().find(|o| o.nearest).map(|o| o.range);
        let (tr, out) = run(p, &near);
        let cand = tr.tracks.iter().find(|t| t.id != 0).unwrap();
        assert_eq!((cand.hits, cand.confirmed), (2, false));
        // One hit: the far obstacle is the nearest.
        assert!(nearest(&out[2]).is_some_and(|r| (r - 46.0).abs() < 1.0));
        assert_eq!(out[2].withheld_by, None);
        // Two hits, measured this frame, 25 m against 46 m: the nearest is withheld. The
        // far obstacle is still reported as a collision obstacle, and the withholding
        // track is named.
        let last = &out[4];
        assert_eq!(nearest(last), None);
        assert_eq!(last.reports.len(), 1);
        assert!(last.reports[0].collision && !last.reports[0].nearest);
        let w = last.withheld_by.as_ref().unwrap();
        assert_eq!(w.id, cand.id);
        assert!(
            (w.range - 25.0).abs() < 0.5 && w.collision && w.measured,
            "{w:?}"
        );
        assert_eq!(classify(&tr, &at, &vol), last.reports);
        // Off, a candidate nearer than 0.5 × 46 m demanded, or three hits demanded: the
        // far obstacle is the nearest again.
        for q in [
            TrackerParams {
                withhold_nearer: 0.0,
                ..p
            },
            TrackerParams {
                withhold_nearer: 0.5,
                ..p
            },
            TrackerParams {
                withhold_hits: 3,
                ..p
            },
        ] {
            let (_, out) = run(q, &near);
            assert!(nearest(&out[4]).is_some_and(|r| r > 45.0), "{q:?}");
            assert_eq!(out[4].withheld_by, None);
        }
        // A candidate outside the collision volume withholds nothing.
        let (_, out) = run(p, &beside);
        assert!(nearest(&out[4]).is_some_and(|r| r > 45.0));
        // Not measured this frame: withholds nothing.
        let mut tr = tr;
        tr.step(1.0, &at, std::slice::from_ref(&far), &vol).unwrap();
        assert!(nearest(&classify_frame(&tr, &at, &vol)).is_some_and(|r| r > 45.0));
        // Bad values are refused with the field named; a file without the keys gets the
        // defaults.
        for (q, field) in [
            (
                TrackerParams {
                    withhold_nearer: 1.5,
                    ..p
                },
                "withhold_nearer",
            ),
            (
                TrackerParams {
                    withhold_nearer: f64::NAN,
                    ..p
                },
                "withhold_nearer",
            ),
            (
                TrackerParams {
                    withhold_hits: 0,
                    ..p
                },
                "withhold_hits",
            ),
        ] {
            match Tracker::new(q) {
                Err(ObstacleError::Param { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let mut v = serde_json::to_value(p).unwrap();
        let m = v.as_object_mut().unwrap();
        m.remove("withhold_nearer");
        m.remove("withhold_hits");
        let back: TrackerParams = serde_json::from_value(v).unwrap();
        assert_eq!(back, p);
    }

    /// The camera of the visible-extent tests: 320×240, f = 400 px, b = 0.5 m.
    /// The default parameters read back from a parameter file without `key`.
    fn default_without(key: &str) -> TrackerParams {
        let mut m = serde_json::to_value(TrackerParams::default()).unwrap();
        assert!(m.as_object_mut().unwrap().remove(key).is_some(), "{key}");
        serde_json::from_value(m).unwrap()
    }

    fn extent_geo() -> StereoGeometry {
        StereoGeometry {
            f: 400.0,
            cx: 159.5,
            cy: 119.5,
            baseline: 0.5,
        }
    }

    /// A confirmed collision report whose centre projects to `(u, v)` at depth `z`.
    fn report_in_image(
        geo: &StereoGeometry,
        at: &CameraPose,
        u: f64,
        v: f64,
        z: f64,
    ) -> ObstacleReport {
        let pw = at.cam_to_world(&geo.back_project(u, v, z));
        ObstacleReport {
            id: 0,
            position: [pw.x, pw.y, pw.z],
            axes: [0.25, 0.5, 0.3],
            cov: [[0.0; 3]; 3],
            range: z,
            confidence: 1.0,
            collision: true,
            nearest: true,
            measured: true,
            misses_in_a_row: 0,
        }
    }

    #[test]
    fn a_textureless_face_is_spanned_between_its_edges_and_a_round_body_is_placed_behind_its_front()
    {
        let (w, h) = (320usize, 240usize);
        let geo = extent_geo();
        let at = pose(0.0);
        let report_at = |u: f64, v: f64, z: f64| report_in_image(&geo, &at, u, v, z);
        let off = TrackerParams {
            extent_support: 0.25,
            ..TrackerParams::default()
        };
        let on = TrackerParams {
            extent_transparent: true,
            extent_depth: true,
            ..off
        };
        let centre = |disp: &[f32], o: &ObstacleReport, p: &TrackerParams| {
            let q = visible_centre(o, disp, w, h, &geo, &at, None, p).unwrap();
            let pc = at.world_to_cam(&Vector3::from(q));
            let (u, v) = geo.project(&pc).unwrap();
            (u, v, pc.z)
        };
        // A wall at 10 m (disparity 20), columns 60–259 and rows 40–199, textured only
        // along its border (20 columns at the sides, 8 rows at the top and bottom); no disparity inside; background at 40 m (disparity 5).
        let wall = |inside: f32| -> Vec<f32> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    if !((60..=259).contains(&x) && (40..=199).contains(&y)) {
                        5.0
                    } else if x <= 79 || x >= 240 || y <= 47 || y >= 192 {
                        20.0
                    } else {
                        inside
                    }
                })
                .collect()
        };
        let disp = wall(f32::NAN);
        // The report sits on the wall's left edge (±10 columns, ±20 rows).
        let o = report_at(70.0, 120.0, 10.0);
        // Without transparency the rectangle ends where the edge's support does.
        let (u, v, z) = centre(&disp, &o, &off);
        assert!(
            (u - 70.0).abs() < 1e-9 && (v - 119.5).abs() < 1e-9,
            "({u}, {v})"
        );
        assert!((z - 10.0).abs() < 1e-9);
        // With it the interior columns (support only at the top and bottom edges, nothing
        // else) are stepped over up to the right edge: the wall's middle, depth kept
        // (a flat face: both side edges at 10 m).
        let (u, v, z) = centre(&disp, &o, &on);
        assert!(
            (u - 159.5).abs() < 1e-9 && (v - 119.5).abs() < 1e-9,
            "({u}, {v})"
        );
        assert!((z - 10.0).abs() < 1e-9, "{z}");
        // A farther surface seen through the middle is not the wall: no stepping.
        let (u, _, _) = centre(&wall(12.0), &o, &on);
        assert!((u - 70.0).abs() < 1e-9, "{u}");
        // Without the right edge no line past the left one has support: the rectangle
        // ends there.
        let mut open_right = disp.clone();
        for y in 40..=199 {
            for x in 240..=259 {
                open_right[y * w + x] = 5.0;
            }
        }
        let (u, _, _) = centre(&open_right, &o, &on);
        assert!((u - 70.0).abs() < 1e-9, "{u}");
        // Support in the middle of a line only (a post below a panel) does not frame it.
        let mut post = vec![5.0f32; w * h];
        for y in 0..h {
            for x in 150..=169 {
                post[y * w + x] = 20.0;
            }
        }
        for y in 20..=60 {
            for x in 100..=219 {
                post[y * w + x] = 20.0;
            }
        }
        for y in 61..h {
            for x in (100..=219).filter(|x| !(150..=169).contains(x)) {
                post[y * w + x] = f32::NAN;
            }
        }
        let panel = TrackerParams {
            extent_depth: false,
            ..on
        };
        let mut o_panel = report_at(159.5, 40.0, 10.0);
        o_panel.axes = [1.5, 0.5, 0.1];
        let (_, v, _) = centre(&post, &o_panel, &panel);
        assert!((v - 40.0).abs() < 1e-9, "{v}");
        // A round body: a cylinder of radius 1.5 m whose axis is 11.5 m away, columns
        // 100–219 (edges at 11.5 m, front at 10 m); the track's depth is 10.5 m. The side
        // edges put the centre behind that, at most half the width (1.6 m) further.
        let bf = geo.f * geo.baseline;
        let mut round = vec![5.0f32; w * h];
        for y in 0..h {
            for x in 100..=219 {
                let xm = (x as f64 - geo.cx) * 10.5 / geo.f;
                let zc = 11.5 - (1.5f64 * 1.5 - xm * xm).max(0.0).sqrt();
                round[y * w + x] = (bf / zc) as f32;
            }
        }
        let o_round = report_at(159.5, 119.5, 10.5);
        let (u, _, z) = centre(&round, &o_round, &on);
        assert!((u - 159.5).abs() < 1e-9, "{u}");
        assert!(z > 10.7 && z < 11.6, "{z}");
        let (_, _, z_off) = centre(&round, &o_round, &off);
        assert!((z_off - 10.5).abs() < 1e-9);
        // A plane at an angle (9 m at its left edge, 11 m at its right): the mean of the
        // side edges is its middle, the track's depth.
        let mut slant = vec![5.0f32; w * h];
        for y in 0..h {
            for x in 100..=219 {
                let zc = 9.0 + 2.0 * (x - 100) as f64 / 119.0;
                slant[y * w + x] = (bf / zc) as f32;
            }
        }
        let (_, _, z) = centre(&slant, &report_at(159.5, 119.5, 10.0), &on);
        assert!((z - 10.0).abs() < 0.15, "{z}");
        // A parameter file without the keys gets them off.
        let mut v = serde_json::to_value(on).unwrap();
        let m = v.as_object_mut().unwrap();
        assert!(m.remove("extent_transparent").is_some() && m.remove("extent_depth").is_some());
        let back: TrackerParams = serde_json::from_value(v).unwrap();
        assert_eq!(back, off);
    }

    #[test]
    fn a_bridge_spans_a_quiet_face_to_its_far_edge_and_no_farther() {
        let (w, h) = (320usize, 240usize);
        let geo = extent_geo();
        let at = pose(0.0);
        // A wall 5 m wide at 10 m (disparity 20), columns 60–259, rows 40–199: disparity
        // on its two side edges only (20 columns each; its top and bottom are horizontal
        // edges, which carry none), scattered mismatches on its face (every 11th pixel, at
        // disparity 3: under `extent_support` of any line), sky (no disparity) around it.
        let wall = |x: usize, y: usize| -> f32 {
            if !((60..=259).contains(&x) && (40..=199).contains(&y)) {
                f32::NAN
            } else if x <= 79 || x >= 240 {
                20.0
            } else if (x + y * w).is_multiple_of(11) {
                3.0
            } else {
                f32::NAN
            }
        };
        let disp: Vec<f32> = (0..w * h).map(|i| wall(i % w, i / w)).collect();
        let o = report_in_image(&geo, &at, 70.0, 120.0, 10.0);
        let u_of = |disp: &[f32], bridge_m: f64| {
            let p = TrackerParams {
                extent_support: 0.25,
                extent_transparent: true,
                extent_bridge_m: bridge_m,
                ..TrackerParams::default()
            };
            let q = visible_centre(&o, disp, w, h, &geo, &at, None, &p).unwrap();
            geo.project(&at.world_to_cam(&Vector3::from(q))).unwrap().0
        };
        // Without a bridge the rectangle ends with the left edge's support (its rows
        // span the wall, so the face's columns are not framed: no top or bottom edge).
        assert!(
            (u_of(&disp, 0.0) - 69.5).abs() < 1.0,
            "{}",
            u_of(&disp, 0.0)
        );
        // A 12 m bridge (480 px at 10 m) reaches the right edge: the wall's middle.
        assert!(
            (u_of(&disp, 12.0) - 159.5).abs() < 1e-9,
            "{}",
            u_of(&disp, 12.0)
        );
        // A bridge narrower than the face (3 m: 120 px of the 160 between the edges)
        // does not.
        assert!((u_of(&disp, 3.0) - 69.5).abs() < 1.0);
        // A band of another disparity across the face (a post in front, 6 columns over
        // every row) is not quiet: the bridge stops at it.
        let mut post = disp.clone();
        for y in 0..h {
            for x in 150..156 {
                post[y * w + x] = 30.0;
            }
        }
        assert!((u_of(&post, 12.0) - 69.5).abs() < 1.0);
        // Without the right edge there is nothing to bridge to: sky is quiet, but the
        // rectangle only moves to a line with support.
        let mut open_right = disp.clone();
        for y in 0..h {
            for x in 240..=259 {
                open_right[y * w + x] = f32::NAN;
            }
        }
        assert!((u_of(&open_right, 12.0) - 69.5).abs() < 1.0);
        // A parameter file without the key has no bridge; a negative width is refused.
        let back = default_without("extent_bridge_m");
        assert_eq!(back.extent_bridge_m, 0.0);
        let bad = TrackerParams {
            extent_bridge_m: -1.0,
            ..TrackerParams::default()
        };
        assert!(Tracker::new(bad).is_err());
    }

    #[test]
    fn a_nearer_structure_reaching_into_the_volume_becomes_the_nearest() {
        let (w, h) = (320usize, 240usize);
        let geo = extent_geo();
        let at = pose(0.0);
        let vol = ObstacleParams::default(); // the band: ±3 m around the flight line
        let p = TrackerParams {
            extent_support: 0.25,
            extent_collision: true,
            ..TrackerParams::default()
        };
        // The nearest collision obstacle so far, 30 m ahead on the flight line; and a
        // confirmed report 15 m ahead on the foot of a post (4 m below the camera: out of
        // the band), at disparity 400 · 0.5 / 15 = 13.3.
        let far = report_in_image(&geo, &at, 159.5, 119.5, 30.0);
        let mut foot = report_in_image(&geo, &at, 159.5, 119.5 + 400.0 * 4.0 / 15.0, 15.0);
        (foot.id, foot.collision, foot.nearest) = (2, false, false);
        let d_post = (400.0 * 0.5 / 15.0) as f32;
        // The post: columns 150–169 from row `top` down to the image's last row, at
        // disparity `d(row)`; nothing elsewhere.
        let post = |top: usize, d: &dyn Fn(usize) -> f32| -> Vec<f32> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    if (150..=169).contains(&x) && y >= top {
                        d(y)
                    } else {
                        f32::NAN
                    }
                })
                .collect()
        };
        let run = |disp: &[f32], withheld: bool, reports: &[ObstacleReport]| {
            let mut r = reports.to_vec();
            let n = collision_by_extent(&mut r, withheld, disp, w, h, &geo, &at, None, &p, &vol);
            (n, r)
        };
        let reports = [foot.clone(), far.clone()];
        // The post rises into the band (to row 80, 1 m above the flight line): the foot's
        // report is a collision obstacle and the nearest; the far one keeps its collision
        // flag but not the nearest. Within `extent_range` (20 m) its position stays.
        let tall = post(80, &|_| d_post);
        let (n, r) = run(&tall, false, &reports);
        assert_eq!(n, 1);
        assert!(r[0].collision && r[0].nearest && r[1].collision && !r[1].nearest);
        assert_eq!(r[0].position, foot.position);
        // While the nearest flag is withheld the flags stay where they were.
        let (n, r) = run(&tall, true, &reports);
        assert!(n == 1 && r[0].collision && !r[0].nearest && r[1].nearest);
        // Only the foot at that disparity (rows 213 on: below the band): nothing changes.
        let (n, r) = run(&post(213, &|_| d_post), false, &reports);
        assert!(n == 0 && !r[0].collision && r[1].nearest);
        // The same rows receding upwards as the ground does (13.3 px at the bottom, 12
        // at row 80: all within the 2 px tolerance, the top 1.3 px farther): it does not
        // stand, so nothing changes.
        let ramp = post(80, &|y| d_post * (1.0 - 0.1 * (239 - y) as f32 / 159.0));
        let (n, _) = run(&ramp, false, &reports);
        assert_eq!(n, 0);
        // Without a collision obstacle farther away nothing is raised: no alarm comes
        // from this rule alone.
        let (n, r) = run(&tall, false, std::slice::from_ref(&foot));
        assert!(n == 0 && !r[0].collision && !r[0].nearest);
        // A parameter file without the key has it off.
        let back = default_without("extent_collision");
        assert!(!back.extent_collision);
    }

    #[test]
    fn parts_of_one_obstacle_take_the_centre_of_their_union() {
        let (w, h) = (320usize, 240usize);
        let geo = extent_geo();
        // The camera rolled by 10°: a vertical mast 10 m ahead (disparity 20) images as a
        // slanted band 20 px wide, so a track on its top and one on its foot each cover
        // only their end of it; a surface at 20 m (disparity 10) lies left of the band,
        // and the background is at 40 m (disparity 5).
        let at = CameraPose {
            roll_deg: 10.0,
            ..pose(0.0)
        };
        let axis = at.cam_to_world(&Vector3::new(0.0, 0.0, 10.0));
        let image_of = |t: f64| {
            geo.project(&at.world_to_cam(&(axis + Vector3::new(0.0, 0.0, t))))
                .unwrap()
        };
        // the band's centre column on each row
        let centre_col: Vec<f64> = (0..h)
            .map(|y| {
                let (mut lo, mut hi) = (-20.0, 20.0);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    // image rows grow downwards as the height grows upwards
                    if image_of(mid).1 > y as f64 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                image_of(0.5 * (lo + hi)).0
            })
            .collect();
        let disp: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, i / w);
                if (x - centre_col[y]).abs() < 10.0 {
                    20.0
                } else if x < centre_col[y] - 10.0 && x >= centre_col[y] - 30.0 {
                    10.0
                } else {
                    5.0
                }
            })
            .collect();
        let mut p = TrackerParams {
            extent_support: 0.25,
            ..TrackerParams::default()
        };
        let on_mast = |v: f64| report_in_image(&geo, &at, centre_col[v as usize], v, 10.0);
        let (mut upper, mut lower) = (on_mast(60.0), on_mast(180.0));
        (upper.id, lower.id) = (1, 2);
        let beside = report_in_image(&geo, &at, centre_col[120] - 20.0, 120.0, 20.0);
        let reports = [upper.clone(), lower.clone(), beside];
        let rows = |p: &TrackerParams| -> Vec<f64> {
            visible_centres(&reports, &disp, w, h, &geo, &at, None, p)
                .into_iter()
                .map(|q| {
                    let pc = at.world_to_cam(&Vector3::from(q.unwrap()));
                    geo.project(&pc).unwrap().1
                })
                .collect()
        };
        // Alone, each end's rectangle stops where the band leaves its columns.
        let own = rows(&p);
        assert!(own[0] < 100.0 && own[1] > 140.0, "{own:?}");
        for (o, v) in reports.iter().zip(&own) {
            let q = visible_centre(o, &disp, w, h, &geo, &at, None, &p).unwrap();
            let pc = at.world_to_cam(&Vector3::from(q));
            assert!(
                (geo.project(&pc).unwrap().1 - v).abs() < 1e-9,
                "the same as alone"
            );
        }
        // With the union the two ends (one disparity, touching rectangles, one place
        // across the flight line) both take the middle of the whole band; the surface
        // beside them, at another disparity, keeps its own centre.
        p.extent_union = true;
        let joined = rows(&p);
        assert!((joined[0] - joined[1]).abs() < 1e-9, "{joined:?}");
        assert!((joined[0] - 119.5).abs() < 4.0, "{joined:?}");
        assert!((joined[2] - own[2]).abs() < 1e-9, "{joined:?} {own:?}");
        // Reports beyond `extent_range` keep their track's centre (none given).
        let near_only = TrackerParams {
            extent_range: 15.0,
            ..p
        };
        let q = visible_centres(&reports, &disp, w, h, &geo, &at, None, &near_only);
        assert!(q[0].is_some() && q[1].is_some() && q[2].is_none());
        // Tracks farther apart across the flight line than the narrower one's lateral
        // semi-axis are not one structure, however their rectangles lie: the top moved
        // 0.3 m sideways (semi-axes 0.25 m) stays apart, and joins again when both are
        // 0.35 m wide.
        upper.position[0] += 0.3;
        let alone = |o: &ObstacleReport| visible_centre(o, &disp, w, h, &geo, &at, None, &p);
        let q = visible_centres(
            &[upper.clone(), lower.clone()],
            &disp,
            w,
            h,
            &geo,
            &at,
            None,
            &p,
        );
        assert_eq!(q[1], alone(&lower));
        upper.axes[0] = 0.35;
        lower.axes[0] = 0.35;
        let q = visible_centres(&[upper, lower.clone()], &disp, w, h, &geo, &at, None, &p);
        assert_ne!(q[1], alone(&lower));
        // A report that does not project gives no centre.
        lower.position = [f64::NAN; 3];
        assert!(visible_centres(&[lower], &disp, w, h, &geo, &at, None, &p)[0].is_none());
        // A parameter file without the key keeps the union off.
        let back = default_without("extent_union");
        assert!(!back.extent_union);
    }

    #[test]
    fn a_report_on_part_of_a_tall_obstacle_moves_to_its_visible_centre() {
        use crate::vista::ground::GroundPlane;
        let (w, h) = (320usize, 240usize);
        let geo = extent_geo();
        let at = pose(0.0);
        // A pole 20 px wide (columns 150–169) at 10 m (disparity 20) over every row, in
        // front of a background at 40 m (disparity 5).
        let pole = |x: usize| (150..=169).contains(&x);
        let mut disp: Vec<f32> = (0..w * h)
            .map(|i| if pole(i % w) { 20.0 } else { 5.0 })
            .collect();
        let p = TrackerParams {
            extent_support: 0.25,
            ..TrackerParams::default()
        };
        // The track covers the pole's top: centre at row 60, ±20 rows, ±10 columns.
        let report_at = |u: f64, v: f64| report_in_image(&geo, &at, u, v, 10.0);
        let o = report_at(159.5, 60.0);
        let centre = |disp: &[f32], g: Option<&GroundPlane>, o: &ObstacleReport| {
            let q = visible_centre(o, disp, w, h, &geo, &at, g, &p).unwrap();
            let pc = at.world_to_cam(&Vector3::from(q));
            let (u, v) = geo.project(&pc).unwrap();
            assert!((pc.z - 10.0).abs() < 1e-9, "depth kept: {}", pc.z);
            (u, v)
        };
        // Every row of the pole is in view: the visible centre is the image's middle row.
        let (u, v) = centre(&disp, None, &o);
        assert!(
            (u - 159.5).abs() < 1e-9 && (v - 119.5).abs() < 1e-9,
            "({u}, {v})"
        );
        // A 4-row band without disparity (12 rows allowed: 0.3 of the 40-row box) is
        // stepped over; a 30-row band is not, so the pole ends above it (rows 0–129).
        for y in 100..104 {
            for x in 150..170 {
                disp[y * w + x] = f32::NAN;
            }
        }
        assert!((centre(&disp, None, &o).1 - 119.5).abs() < 1e-9);
        for y in 130..160 {
            for x in 150..170 {
                disp[y * w + x] = f32::NAN;
            }
        }
        assert!((centre(&disp, None, &o).1 - 64.5).abs() < 1e-9);
        for y in 130..160 {
            for x in 150..170 {
                disp[y * w + x] = 20.0;
            }
        }
        // A ground plane at the pole's disparity at row 219.5: its samples are no support
        // and the scan down stops at the pole's foot, so the centre rises.
        let g = GroundPlane {
            a: 0.0,
            beta: 0.2,
            c: 0.0,
            cx: geo.cx,
            cy: geo.cy,
            normal_cam: [0.0, 1.0, 0.0],
            height: 2.0,
            tilt_deg: 0.0,
            inliers: 0,
            samples: 0,
        };
        let (_, vg) = centre(&disp, Some(&g), &o);
        assert!(vg > 95.0 && vg < 111.0, "{vg}");
        // Beside the pole (only background at its disparity) a report keeps its centre.
        let o2 = report_at(60.0, 60.0);
        let (u2, v2) = centre(&disp, None, &o2);
        assert!(
            (u2 - 60.0).abs() < 1.0 && (v2 - 60.0).abs() < 1.0,
            "({u2}, {v2})"
        );
        // Outside the image or a map of the wrong size: nothing.
        assert!(
            visible_centre(&report_at(-50.0, 60.0), &disp, w, h, &geo, &at, None, &p).is_none()
        );
        assert!(visible_centre(&o, &disp[1..], w, h, &geo, &at, None, &p).is_none());
        // Bad values are refused with the field named.
        for (q, field) in [
            (
                TrackerParams {
                    extent_support: 1.5,
                    ..p
                },
                "extent_support",
            ),
            (
                TrackerParams {
                    extent_gap: -1.0,
                    ..p
                },
                "extent_gap",
            ),
            (
                TrackerParams {
                    extent_range: f64::NAN,
                    ..p
                },
                "extent_range",
            ),
        ] {
            match Tracker::new(q) {
                Err(ObstacleError::Param { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }

    #[test]
    fn velocity_from_the_last_step() {
        let vol = ObstacleParams::default();
        let mut tr = Tracker::new(TrackerParams::default()).unwrap();
        assert!(tr.velocity(0.0, &pose(-20.0)).is_none());
        tr.step(0.0, &pose(-20.0), &[], &vol).unwrap();
        let v = tr.velocity(0.5, &pose(-18.0)).unwrap();
        assert!((v - Vector3::new(0.0, 4.0, 0.0)).norm() < 1e-12);
        assert!(tr.velocity(0.0, &pose(-18.0)).is_none());
    }

    #[test]
    fn assignment_prefers_closest_intensity_and_gates() {
        let vol = ObstacleParams::default();
        let mut tr = Tracker::new(TrackerParams::default()).unwrap();
        let a = meas([0.0, 0.0, 6.0], [0.2, 1.0, 0.2], 200.0);
        tr.step(0.0, &pose(-20.0), std::slice::from_ref(&a), &vol)
            .unwrap();
        let id = tr.tracks[0].id;
        // Two candidates at the same place: the one with the track's intensity wins.
        let b = meas([0.1, 0.0, 6.0], [0.2, 1.0, 0.2], 120.0);
        let c = meas([0.1, 0.0, 6.0], [0.2, 1.0, 0.2], 195.0);
        let rep = tr.step(0.2, &pose(-20.0), &[b, c], &vol).unwrap();
        assert_eq!(rep.measurement_track[1], Some(id));
        assert_ne!(rep.measurement_track[0], Some(id));
        // Far outside the gate: spawns a new track instead.
        let far = meas([2.0, 0.0, 6.0], [0.05, 0.05, 0.05], 200.0);
        let n0 = tr.tracks.len();
        let rep = tr.step(0.4, &pose(-20.0), &[far], &vol).unwrap();
        assert_eq!(rep.spawned, 1);
        assert_eq!(tr.tracks.len(), n0 + 1);
    }

    #[test]
    fn rejects_nan_and_bad_params() {
        let vol = ObstacleParams::default();
        let mut tr = Tracker::new(TrackerParams::default()).unwrap();
        let mut m = meas([0.0, 0.0, 6.0], [0.1, 1.0, 0.1], 200.0);
        m.centre[1] = f64::NAN;
        let rep = tr.step(0.0, &pose(-20.0), &[m], &vol).unwrap();
        assert_eq!(rep.spawned, 0);
        assert!(tr.tracks.is_empty());
        assert!(tr.step(f64::NAN, &pose(-20.0), &[], &vol).is_err());
        let bad = TrackerParams {
            lambda: 1.5,
            ..TrackerParams::default()
        };
        assert!(Tracker::new(bad)
            .unwrap_err()
            .to_string()
            .contains("lambda"));
    }
}
