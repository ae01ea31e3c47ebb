//! What a CML run produces (core layer: no wgpu, no I/O): the per-frame records, the
//! innovations, the skipped frames, the stage timing and the whole [`CmlResult`].
//! [`crate::pipeline::cml`] fills them and re-exports them; [`crate::app::cml_io`] writes
//! them out.

#![allow(non_snake_case)]

use crate::image::Gray8;
use crate::slam::health::HealthReport;
use crate::slam::{Observation, ObservationFrame, Odometry, StochasticMap, TargetId};
use crate::sonar::frame::{Geometry, SonarTruth};
use crate::track::{Association, CommittedFrame, TrackKey};
use nalgebra::Matrix6;
use serde::Serialize;
use std::collections::HashMap;
use std::path::PathBuf;

/// Observation frames and, per observation, its true target (when known).
pub type LabelledFrames = (Vec<ObservationFrame>, Vec<Vec<Option<usize>>>);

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
    /// [`CmlParams::sighting_noise_scale`](crate::params::cml::CmlParams) the run used
    /// (1 = the sightings' covariances as stated): its NIS and health are judged on the
    /// scaled noise, so the summary says so.
    pub sighting_noise_scale: f64,
    /// [`CmlParams::odometry_noise`](crate::params::cml::CmlParams) the run added to its
    /// odometry covariances (`[0, 0]`: none).
    pub odometry_noise: [f64; 2],
    /// Returns first committed as clutter that a target confirmed later took as its
    /// earlier sightings and fused ([`crate::track::TrackerParams::retro_frames`]); their
    /// committed labels name that target.
    pub retrodicted: usize,
}

impl CmlResult {
    /// Returns of long-unseen targets held back from the map for lack of a second
    /// consistent return ([`crate::track::TrackerParams::revisit_frames`],
    /// [`crate::track::CommittedFrame::held`]).
    pub fn held_revisits(&self) -> usize {
        self.committed.iter().map(|c| c.held.len()).sum()
    }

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
