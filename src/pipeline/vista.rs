//! The VISTA pipeline (SPEC Part 2): rectified stereo pair → SAD disparity (GPU) →
//! log-polar fovea of intensity and disparity (GPU) → affinity graph → k-partition by
//! recursive minimum cut → boundary statistics, edge-consistency check, 3-D ellipsoids →
//! one Kalman filter per obstacle → obstacle hypotheses, collision obstacle hypotheses,
//! nearest collision obstacle.
//!
//! [`VistaPipeline`] holds scratch only (matcher, foveator, partitioner, sector grid);
//! the tracks ([`Tracker`]) are passed in. [`run_sequence`] is the library side of
//! `vigil vista run`: it reads a sequence folder ([`crate::vista::sim::sequence`]),
//! writes per-frame obstacle CSVs and figure-7 panels, and evaluates against the ground
//! truth when there is one ([`evaluate`]).

#![allow(non_snake_case)]

use crate::draw::{Axes, Canvas};
use crate::gpu::Exec;
use crate::image::{Gray8, GrayF32};
use crate::stereo::{Disparity, SadParams, StereoError, StereoMatcher};
use crate::vista::eval::{evaluate_frame, EvalContext};
use crate::vista::fovea::{Fovea, FoveaError, LogPolarGeometry, LogPolarTables, Stat};
use crate::vista::graph::{AffinityParams, GraphError};
use crate::vista::ground::{self, GroundParams, GroundResult};
use crate::vista::obstacles::{
    self, CameraPose, Detections, ObstacleError, ObstacleParams, SectorGrid, SegmentedFrame,
    StereoGeometry,
};
use crate::vista::partition::{PartitionMode, PartitionParams};
use crate::vista::segment::{SegmentError, SegmentParams, Segmenter};
use crate::vista::sim::sequence::{sim_truth_obstacles, Sequence};
use crate::vista::sim::{FrameTruth, SimError};
use crate::vista::tracker::{classify, ObstacleReport, Tracker, TrackerParams};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Errors of the VISTA pipeline. A stage's message is part of this one (`stereo: …`), not
/// a separate cause, so a chain printer says it once.
#[derive(Debug, thiserror::Error)]
pub enum VistaError {
    #[error("stereo: {0}")]
    Stereo(StereoError),
    #[error("foveation: {0}")]
    Fovea(FoveaError),
    #[error("segmentation: {0}")]
    Graph(GraphError),
    #[error("segmentation: {0}")]
    Segment(SegmentError),
    #[error("obstacles: {0}")]
    Obstacle(ObstacleError),
    #[error(transparent)]
    Sequence(#[from] SimError),
    #[error(transparent)]
    Image(#[from] crate::error::ImageError),
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
}

impl From<StereoError> for VistaError {
    fn from(e: StereoError) -> Self {
        VistaError::Stereo(e)
    }
}

impl From<FoveaError> for VistaError {
    fn from(e: FoveaError) -> Self {
        VistaError::Fovea(e)
    }
}

impl From<GraphError> for VistaError {
    fn from(e: GraphError) -> Self {
        VistaError::Graph(e)
    }
}

impl From<SegmentError> for VistaError {
    fn from(e: SegmentError) -> Self {
        VistaError::Segment(e)
    }
}

impl From<ObstacleError> for VistaError {
    fn from(e: ObstacleError) -> Self {
        VistaError::Obstacle(e)
    }
}

/// Every parameter of the pipeline.
#[derive(Clone, Debug, PartialEq)]
pub struct VistaParams {
    pub sad: SadParams,
    pub fovea: LogPolarGeometry,
    pub stat: Stat,
    pub affinity: AffinityParams,
    pub partition: PartitionParams,
    pub obstacles: ObstacleParams,
    pub tracker: TrackerParams,
    /// Ground plane and ground/obstacle separation ([`crate::vista::ground`]).
    pub ground: GroundParams,
    /// Where the fovea is centred ([`FocusParams`]).
    pub focus: FocusParams,
}

/// Where the fovea looks (issue 11, item 2). **[choice]** The paper aligns the fovea
/// with the heading: the centre is the projection of the camera's velocity (from the
/// last two poses) into the left image, which differs from the image centre under
/// pitch, crab or a climb. When the nearest confirmed collision track projects more than
/// `recentre_fraction · R` (R: the outer radius) from that point, the fovea is re-centred
/// on the track, so an obstacle off the flight line is seen at full resolution. The
/// centre is rounded to `quantum_px` so a slowly moving centre reuses cached tables;
/// within `min_shift_px` of the image centre the image centre is kept. The outer radius
/// stays the image centre's inscribed radius; sectors off the image carry no disparity
/// and no area.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FocusParams {
    pub follow_velocity: bool,
    pub recentre_on_tracks: bool,
    pub recentre_fraction: f64,
    pub quantum_px: f64,
    pub min_shift_px: f64,
    /// Slowest speed whose direction is trusted (m/s).
    pub min_speed: f64,
}

impl Default for FocusParams {
    fn default() -> Self {
        Self {
            follow_velocity: true,
            recentre_on_tracks: true,
            recentre_fraction: 0.2,
            quantum_px: 4.0,
            min_shift_px: 2.0,
            min_speed: 0.5,
        }
    }
}

/// Why the fovea is where it is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FocusSource {
    /// Image centre (no velocity yet, or the velocity points there).
    #[default]
    ImageCentre,
    /// The projection of the velocity vector.
    Velocity,
    /// A confirmed collision track off the velocity point.
    Track,
}

impl Default for VistaParams {
    /// The paper's stereo (32 disparities, 9×9 SAD, L/R check) plus sub-pixel; a
    /// 32-ring × 64-wedge fovea with a 2 px fovea disc; k = 12 regions (fast mode).
    fn default() -> Self {
        Self {
            sad: SadParams {
                num_disp: 32,
                block: 9,
                lr_tol: Some(1),
                uniqueness: 10,
                texture: 450,
                subpixel: true,
                ..SadParams::default()
            },
            fovea: LogPolarGeometry {
                fovea_radius: 2.0,
                ..LogPolarGeometry::new(32, 64)
            },
            stat: Stat::Median,
            affinity: AffinityParams::default(),
            partition: PartitionParams {
                k: Some(12),
                max_cut: None,
                min_region: 32,
                mode: PartitionMode::Fast,
            },
            obstacles: ObstacleParams::default(),
            tracker: TrackerParams::default(),
            ground: GroundParams::default(),
            focus: FocusParams::default(),
        }
    }
}

impl VistaParams {
    /// Parameters for an image of `width` pixels: the fovea disc (2 px at 640) and the
    /// SAD block (9 at 640, odd, at least 5) scale with the width, the texture threshold
    /// with the block area; the rest is unchanged.
    pub fn for_width(width: usize) -> Self {
        let mut p = Self::default();
        let s = width as f64 / 640.0;
        p.fovea.fovea_radius = (2.0 * s).max(1.0);
        let b = ((9.0 * s / 2.0).floor() as u32 * 2 + 1).clamp(5, 31);
        p.sad.texture = (p.sad.texture as f64 * (b * b) as f64 / 81.0).round() as u32;
        p.sad.block = b;
        // Issue 11: at 640 px a sign 30–40 m ahead off the flight line covers 10–30
        // sectors, which a 32-sector minimum region cuts only with the background around
        // it; regions of 16 sectors (21 at 480, 32 at 320 and below, where a sector holds
        // too few pixels for a reliable disparity), guarded by the fill test.
        let small = (320.0 / width.max(1) as f64).clamp(0.5, 1.0);
        p.partition.min_region = (32.0 * small).round() as usize;
        if width >= 640 {
            p.obstacles.min_fill = 0.15;
        }
        p
    }
}

/// Wall time of each stage of one frame (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTiming {
    pub stereo: f64,
    pub fovea: f64,
    pub graph: f64,
    pub partition: f64,
    pub obstacles: f64,
    pub tracking: f64,
    /// Ground plane fit and ground/obstacle separation.
    pub ground: f64,
    pub total: f64,
}

impl StageTiming {
    fn add(&mut self, o: &StageTiming) {
        self.stereo += o.stereo;
        self.fovea += o.fovea;
        self.graph += o.graph;
        self.partition += o.partition;
        self.obstacles += o.obstacles;
        self.tracking += o.tracking;
        self.ground += o.ground;
        self.total += o.total;
    }
    fn scale(&mut self, s: f64) {
        self.stereo *= s;
        self.fovea *= s;
        self.graph *= s;
        self.partition *= s;
        self.obstacles *= s;
        self.tracking *= s;
        self.ground *= s;
        self.total *= s;
    }
}

/// Everything one frame produced.
#[derive(Clone, Debug)]
pub struct FrameOutput {
    pub disparity: Disparity,
    pub fovea: Fovea,
    /// Region label per sector (after the ground separation).
    pub labels: Vec<u32>,
    /// The ground plane and what the separation did.
    pub ground: GroundResult,
    /// Fovea centre (continuous image coordinates) and why it is there.
    pub fovea_centre: (f64, f64),
    pub focus: FocusSource,
    /// Number of regions k.
    pub k: usize,
    /// Values of the cuts the partition made, in order.
    pub cuts: Vec<f64>,
    pub detections: Detections,
    /// Obstacle hypotheses after tracking (sorted by range, with the collision and nearest
    /// flags).
    pub obstacles: Vec<ObstacleReport>,
    pub timing: StageTiming,
}

impl FrameOutput {
    /// The nearest collision obstacle.
    pub fn nearest(&self) -> Option<&ObstacleReport> {
        self.obstacles.iter().find(|o| o.nearest)
    }
}

/// The pipeline's scratch: GPU matcher, segmenter (foveator + partitioner), sector grid.
pub struct VistaPipeline {
    matcher: StereoMatcher,
    segmenter: Segmenter,
    tables: Option<Arc<LogPolarTables>>,
    grid: Option<(u64, SectorGrid)>,
}

/// The sector grid of log-polar tables: centres in pixel-index coordinates (tables use
/// pixel centres at `+½`) and the geometric area of each sector (0 for a sector whose
/// centre lies off the image, as with a fovea moved off the image centre).
pub fn sector_grid(t: &LogPolarTables) -> SectorGrid {
    let n = t.sectors();
    let mut centres = Vec::with_capacity(n);
    let mut areas = Vec::with_capacity(n);
    for s in 0..n {
        let (x, y) = t.sector_centre(s);
        centres.push([(x - 0.5) as f32, (y - 0.5) as f32]);
        let (r0, r1) = t.ring_radii(s / t.wedges);
        let inside = x >= 0.0 && y >= 0.0 && x <= t.width as f64 && y <= t.height as f64;
        areas.push(if inside {
            (std::f64::consts::PI * (r1 * r1 - r0 * r0) / t.wedges as f64) as f32
        } else {
            0.0
        });
    }
    SectorGrid {
        rings: t.rings,
        wedges: t.wedges,
        centres,
        areas,
    }
}

/// The fovea geometry of a frame (see [`FocusParams`]): the velocity point, or the
/// nearest confirmed collision track when it lies off it. Returns the geometry, its
/// centre (continuous image coordinates) and why.
pub fn focus_geometry(
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    t: f64,
    tracker: &Tracker,
    params: &VistaParams,
) -> (LogPolarGeometry, (f64, f64), FocusSource) {
    let mut g = params.fovea;
    let (w, h) = (width as f64, height as f64);
    let c0 = g.centre.unwrap_or((w / 2.0, h / 2.0));
    if g.centre.is_some() {
        return (g, c0, FocusSource::ImageCentre);
    }
    let r_out = g
        .max_radius
        .unwrap_or(c0.0.min(w - c0.0).min(c0.1).min(h - c0.1));
    let fp = &params.focus;
    let dist = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
    let (mut c, mut src) = (c0, FocusSource::ImageCentre);
    if fp.follow_velocity {
        if let Some(v) = tracker.velocity(t, pose) {
            let vc = pose.R_wc().transpose() * v;
            if v.norm() >= fp.min_speed && vc.z > 0.2 * v.norm() {
                c = (
                    geo.f * vc.x / vc.z + geo.cx + 0.5,
                    geo.f * vc.y / vc.z + geo.cy + 0.5,
                );
                src = FocusSource::Velocity;
            }
        }
    }
    if fp.recentre_on_tracks {
        let mut best: Option<(f64, (f64, f64))> = None;
        for tr in tracker.hypotheses() {
            let pw = tr.position();
            let (s, l, hh) = pose.flight_frame(&pw);
            let ext = crate::vista::tracker::collision_extent(&tr.axes(), &params.obstacles);
            if !params.obstacles.collision.reaches(s, l, hh, ext) {
                continue;
            }
            if let Some((u, v)) = geo.project(&pose.world_to_cam(&pw)) {
                let r = (pw - pose.centre()).norm();
                if best.map_or(true, |(br, _)| r < br) {
                    best = Some((r, (u + 0.5, v + 0.5)));
                }
            }
        }
        if let Some((_, tc)) = best {
            if dist(tc, c) > fp.recentre_fraction * r_out {
                c = tc;
                src = FocusSource::Track;
            }
        }
    }
    if src == FocusSource::ImageCentre {
        return (g, c0, src);
    }
    let q = fp.quantum_px.max(1.0);
    c = ((c.0 / q).round() * q, (c.1 / q).round() * q);
    c = (c.0.clamp(1.0, w - 1.0), c.1.clamp(1.0, h - 1.0));
    if !(c.0.is_finite() && c.1.is_finite()) || dist(c, c0) <= fp.min_shift_px {
        return (g, c0, FocusSource::ImageCentre);
    }
    g.centre = Some(c);
    g.max_radius = Some(r_out);
    (g, c, src)
}

impl VistaPipeline {
    pub fn new(exec: &Exec) -> Self {
        Self {
            matcher: StereoMatcher::new(exec),
            segmenter: Segmenter::new(exec),
            tables: None,
            grid: None,
        }
    }

    /// Where the GPU stages run.
    pub fn backend(&self) -> String {
        self.matcher.backend()
    }

    /// Sets the rectification the matcher applies before matching (`None`: the pair is
    /// already rectified).
    pub fn set_rectification(&mut self, r: Option<crate::stereo::Rectification>) {
        self.matcher.set_rectification(r);
    }

    /// The log-polar tables of the last frame.
    pub fn tables(&self) -> Option<Arc<LogPolarTables>> {
        self.tables.clone()
    }

    /// Runs every stage on one stereo pair taken at time `t` from `pose`, updating
    /// `tracker`.
    #[allow(clippy::too_many_arguments)]
    pub fn process(
        &mut self,
        left: &Gray8,
        right: &Gray8,
        geo: &StereoGeometry,
        pose: &CameraPose,
        t: f64,
        params: &VistaParams,
        tracker: &mut Tracker,
    ) -> Result<FrameOutput, VistaError> {
        let t_all = Instant::now();
        let mut tm = StageTiming::default();
        let ms = |s: Instant| s.elapsed().as_secs_f64() * 1e3;

        let s = Instant::now();
        let disparity = self.matcher.compute(left, right, &params.sad)?;
        tm.stereo = ms(s);

        let (geometry, fovea_centre, focus) =
            focus_geometry(left.width, left.height, geo, pose, t, tracker, params);
        let dmap = GrayF32::from_vec(disparity.width, disparity.height, disparity.data.clone())?;
        let sp = SegmentParams {
            geometry,
            stat: params.stat,
            affinity: params.affinity,
            partition: params.partition,
        };
        let seg = self.segmenter.segment(left, &dmap, &sp)?;
        tm.fovea = seg.timing.fovea_ms;
        tm.graph = seg.timing.graph_ms;
        tm.partition = seg.timing.partition_ms + seg.timing.stats_ms;
        let part = seg.partition;
        let fovea = seg.fovea;
        let tables = seg.tables;

        let s = Instant::now();
        if self.grid.as_ref().map(|(id, _)| *id) != Some(tables.id) {
            self.grid = Some((tables.id, sector_grid(&tables)));
        }
        self.tables = Some(tables);
        let grid = &self.grid.as_ref().expect("grid set above").1;
        let t_obst = ms(s);

        let s = Instant::now();
        let mut labels = part.labels;
        let mut ground_res = GroundResult::default();
        if let Some(plane) = ground::fit(
            &disparity.data,
            disparity.width,
            disparity.height,
            geo,
            pose,
            &params.ground,
        ) {
            let cls = ground::classify(&plane, grid, &fovea.disparity, &params.ground);
            ground_res = ground::separate(
                &mut labels,
                &cls,
                &fovea.disparity,
                grid,
                &plane,
                &params.ground,
            );
            ground_res.plane = Some(plane);
        }
        tm.ground = ms(s);

        let s = Instant::now();
        let frame = SegmentedFrame {
            grid,
            labels: &labels,
            intensity: &fovea.intensity,
            disparity: &fovea.disparity,
        };
        let mut op = params.obstacles;
        op.min_thickness_px = op.min_thickness_px.max(params.sad.block as f64);
        let detections =
            obstacles::detect_with_ground(&frame, geo, pose, &op, ground_res.ground_label)?;
        tm.obstacles = t_obst + ms(s);

        let s = Instant::now();
        tracker.step(t, pose, &detections.measurements, &params.obstacles)?;
        let obstacles = classify(tracker, pose, &params.obstacles);
        tm.tracking = ms(s);
        tm.total = ms(t_all);
        let k = {
            let mut l = labels.clone();
            l.sort_unstable();
            l.dedup();
            l.len()
        };
        Ok(FrameOutput {
            disparity,
            fovea,
            k,
            cuts: part.cuts.iter().map(|c| c.value).collect(),
            labels,
            ground: ground_res,
            fovea_centre,
            focus,
            detections,
            obstacles,
            timing: tm,
        })
    }
}

pub use crate::vista::eval::{score, EvalRow, FlightScore};

/// Scores the nearest collision obstacle of a frame of vigil's simulator against its
/// truth ([`crate::vista::eval`]): the target panel is the only scored obstacle, the image
/// is `2·c_x + 1` × `2·c_y + 1` pixels (the simulator centres the principal point) and the
/// collision volume is the default one. `None` on an obstacle-free frame.
pub fn evaluate(
    truth: &FrameTruth,
    nearest: Option<&ObstacleReport>,
    geo: &StereoGeometry,
) -> Option<EvalRow> {
    truth.target.as_ref()?;
    let ctx = EvalContext {
        geo: *geo,
        width: (2.0 * geo.cx + 1.0).round().max(1.0) as usize,
        height: (2.0 * geo.cy + 1.0).round().max(1.0) as usize,
        collision: ObstacleParams::default().collision,
    };
    let obs = sim_truth_obstacles(truth, &[]);
    Some(evaluate_frame(
        truth.frame,
        truth.t,
        &truth.pose,
        &obs,
        nearest.map(|o| o.position),
        &ctx,
    ))
}

/// The disparity range for a calibration: `max(32, ⌈b·f / r_min⌉ + margin)`, where
/// `r_min` is the nearest range at which an obstacle must still be measured
/// ([`DEFAULT_MIN_RANGE`] unless given) and the margin ([`DISPARITY_MARGIN`]) leaves room
/// for the sub-pixel fit and the L/R check; never below the paper's 32, at most 256 and
/// below the image width.
///
/// **[choice]** `r_min` is not the collision volume's near end (2 m): with b·f = 252 m·px
/// that gives 130 disparities, whose search leaves the left 130 columns of every frame
/// without disparity and costs 4× the matching time; on vigil's own flights (b·f = 127,
/// 68 disparities) it turned 100 % within 2·Δr into misses and false alarms (README).
pub fn disparities_for(bf: f64, r_min: f64, width: usize) -> u32 {
    let d = ((bf / r_min.max(1e-3)).ceil() + DISPARITY_MARGIN as f64).max(32.0);
    let hi = 256.min(width.saturating_sub(1)).max(1) as f64;
    d.min(hi) as u32
}

/// Default nearest measured range r_min of [`disparities_for`] (m): the end of the
/// approach, where the UAV must already have turned away.
pub const DEFAULT_MIN_RANGE: f64 = 8.0;

/// Disparities added above `⌈b·f / r_min⌉` by [`disparities_for`].
pub const DISPARITY_MARGIN: u32 = 4;

/// Options of [`run_sequence`].
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Write a figure-7 panel every `panel_every` frames (0 = never; the last frame is
    /// always written when > 0).
    pub panel_every: usize,
    /// Stop after this many frames.
    pub max_frames: Option<usize>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            panel_every: 1,
            max_frames: None,
        }
    }
}

/// What [`run_sequence`] did.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub frames: usize,
    pub backend: String,
    /// Mean stage times (ms), the first (warm-up) frame left out when there are more.
    pub timing: StageTiming,
    pub mean_k: f64,
    /// Evaluation rows (empty without ground truth).
    pub rows: Vec<EvalRow>,
    pub score: Option<FlightScore>,
    /// Frames with a nearest collision obstacle.
    pub alarm_frames: usize,
    /// Frames that could not be read (missing, corrupt, resized), in order.
    pub skipped: Vec<SkippedFrame>,
    /// Disparities searched.
    pub disparities: u32,
    /// The ground truth scored against, if any.
    pub truth_path: Option<PathBuf>,
}

/// A frame [`run_opened`] skipped, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SkippedFrame {
    pub frame: usize,
    pub reason: String,
}

fn io(path: &Path, e: impl std::fmt::Display) -> VistaError {
    VistaError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// Geometry of a sequence.
pub fn geometry(seq: &Sequence) -> StereoGeometry {
    StereoGeometry {
        f: seq.calib.f,
        cx: seq.calib.cx,
        cy: seq.calib.cy,
        baseline: seq.calib.baseline,
    }
}

/// Header of the per-frame obstacle CSV.
pub const OBSTACLE_CSV_HEADER: &str = "frame,id,x,y,z,axis_w,axis_h,axis_d,cov_xx,cov_xy,cov_xz,cov_yy,cov_yz,cov_zz,range,confidence,collision,nearest,measured,misses";

/// CSV rows of one frame's obstacle hypotheses.
pub fn obstacle_csv_rows(frame: usize, obs: &[ObstacleReport]) -> String {
    let mut s = String::new();
    for o in obs {
        let c = &o.cov;
        s.push_str(&format!(
            "{frame},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{},{},{},{}\n",
            o.id,
            o.position[0],
            o.position[1],
            o.position[2],
            o.axes[0],
            o.axes[1],
            o.axes[2],
            c[0][0],
            c[0][1],
            c[0][2],
            c[1][1],
            c[1][2],
            c[2][2],
            o.range,
            o.confidence,
            o.collision as u8,
            o.nearest as u8,
            o.measured as u8,
            o.misses_in_a_row
        ));
    }
    s
}

/// Draws the obstacle hypotheses over the left image (figure 7, row 4): tracked
/// obstacles yellow, the nearest collision obstacle green with its distance.
pub fn draw_detections(
    c: &mut Canvas,
    obs: &[ObstacleReport],
    pose: &CameraPose,
    geo: &StereoGeometry,
    scale: f64,
) {
    for o in obs.iter().rev() {
        let pc = pose.world_to_cam(&Vector3::from(o.position));
        let Some((u, v)) = geo.project(&pc) else {
            continue;
        };
        let a = (o.axes[0] * geo.f / pc.z).max(2.0) * scale;
        let b = (o.axes[1] * geo.f / pc.z).max(2.0) * scale;
        let (x, y) = (u * scale, v * scale);
        let col = if o.nearest {
            crate::draw::GREEN
        } else {
            crate::draw::YELLOW
        };
        c.ellipse(x, y, a, b, 0.0, col);
        c.ellipse(x, y, a + 1.0, b + 1.0, 0.0, col);
        if o.nearest {
            let txt = format!("{:.1} M", o.range);
            c.text(
                (x - Canvas::text_width(&txt, 1) as f64 / 2.0) as i64,
                (y + b + 4.0) as i64,
                &txt,
                1,
                crate::draw::GREEN,
            );
        }
    }
}

/// The figure-7 panel of one frame: left image, foveated disparity, segmentation,
/// detection (2×2, each at the image size).
pub fn figure7_panel(
    left: &Gray8,
    out: &FrameOutput,
    tables: &LogPolarTables,
    pose: &CameraPose,
    geo: &StereoGeometry,
    d_max: f32,
) -> Canvas {
    let (w, h) = (left.width, left.height);
    let mut c = Canvas::new(2 * w, 2 * h, crate::draw::WHITE);
    let blit = |img: &Canvas, ox: usize, oy: usize, c: &mut Canvas| {
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) * 3;
                let j = ((oy + y) * 2 * w + ox + x) * 3;
                c.rgb[j..j + 3].copy_from_slice(&img.rgb[i..i + 3]);
            }
        }
    };
    let gray = Canvas::from_gray(w, h, &left.data);
    blit(&gray, 0, 0, &mut c);
    // Foveated disparity: dark = far, light = close, white = undefined.
    let mut disp = Canvas::new(w, h, crate::draw::WHITE);
    let mut seg = Canvas::new(w, h, crate::draw::BLACK);
    for (i, &s) in tables.sector_of_pixel.iter().enumerate() {
        if s == crate::vista::fovea::NO_SECTOR {
            continue;
        }
        let d = out.fovea.disparity[s as usize];
        let col = if d.is_nan() {
            crate::draw::WHITE
        } else {
            let g = (40.0 + 200.0 * (d / d_max).clamp(0.0, 1.0)) as u8;
            [g, g, g]
        };
        disp.rgb[i * 3..i * 3 + 3].copy_from_slice(&col);
        let lc = crate::draw::palette(out.labels[s as usize] as usize);
        seg.rgb[i * 3..i * 3 + 3].copy_from_slice(&lc);
    }
    blit(&disp, w, 0, &mut c);
    blit(&seg, 0, h, &mut c);
    let mut det = gray;
    draw_detections(&mut det, &out.obstacles, pose, geo, 1.0);
    blit(&det, w, h, &mut c);
    c.text(4, 4, "LEFT IMAGE", 1, crate::draw::RED);
    c.text(w as i64 + 4, 4, "FOVEATED DISPARITY", 1, crate::draw::RED);
    c.text(
        4,
        h as i64 + 4,
        &format!("K-PARTITION K={}", out.k),
        1,
        crate::draw::RED,
    );
    c.text(w as i64 + 4, h as i64 + 4, "OBSTACLES", 1, crate::draw::RED);
    c
}

/// The detection-performance plot (figure 7, row 5): e_k (blue) and 2·Δr(r_k) (red)
/// against the frame index, from the first detection on.
pub fn plot_eval(rows: &[EvalRow], title: &str) -> Canvas {
    let mut c = Canvas::new(640, 400, crate::draw::WHITE);
    let first = rows.iter().position(|r| r.is_target).unwrap_or(rows.len());
    let rs: Vec<&EvalRow> = rows[first..]
        .iter()
        .filter(|r| r.bound.is_finite())
        .collect();
    if rs.is_empty() {
        c.text(20, 20, "NO DETECTIONS", 2, crate::draw::RED);
        return c;
    }
    let x0 = rs[0].frame as f64;
    let x1 = rs[rs.len() - 1].frame as f64;
    let ymax = rs
        .iter()
        .flat_map(|r| [r.bound, if r.error.is_finite() { r.error } else { 0.0 }])
        .fold(1.0, f64::max)
        * 1.05;
    let ax = Axes::new(640, 400, x0, x1.max(x0 + 1.0), 0.0, ymax);
    ax.draw_frame(&mut c, "FRAME", "ERROR (M)", title);
    let bound: Vec<(f64, f64)> = rs
        .iter()
        .map(|r| (ax.px(r.frame as f64), ax.py(r.bound)))
        .collect();
    c.polyline(&bound, crate::draw::RED);
    let mut seg: Vec<(f64, f64)> = Vec::new();
    for r in &rs {
        if r.error.is_finite() {
            seg.push((ax.px(r.frame as f64), ax.py(r.error)));
        } else {
            c.polyline(&seg, crate::draw::BLUE);
            seg.clear();
        }
    }
    c.polyline(&seg, crate::draw::BLUE);
    for r in &rs {
        if r.error.is_finite() {
            c.fill_circle(
                ax.px(r.frame as f64),
                ax.py(r.error),
                2.0,
                crate::draw::BLUE,
            );
        }
    }
    c.text(
        ax.left as i64 + 8,
        ax.top as i64 + 6,
        "E_K",
        1,
        crate::draw::BLUE,
    );
    c.text(
        ax.left as i64 + 8,
        ax.top as i64 + 16,
        "2 DR(R_K)",
        1,
        crate::draw::RED,
    );
    c
}

/// Runs the pipeline over a sequence folder, writing into `out`:
/// `obstacles.csv` (all frames, [`OBSTACLE_CSV_HEADER`]), `frames.csv` (per-frame k,
/// counts and stage times), `fig7_NNNNNN.png` panels, and with ground truth `eval.csv`
/// and `eval.png`. `progress` is called after each frame. See [`run_opened`].
pub fn run_sequence(
    exec: &Exec,
    seq_dir: &Path,
    out: &Path,
    params: &VistaParams,
    opts: &RunOptions,
    progress: impl FnMut(usize, usize),
) -> Result<RunResult, VistaError> {
    let seq = Sequence::open(seq_dir)?;
    run_opened(exec, &seq, out, params, opts, progress)
}

/// Header of `eval.csv`.
pub const EVAL_CSV_HEADER: &str =
    "frame,t,range,detected,is_target,error,bound,within,target,target_kind,matched,false_alarm,skipped";

/// [`run_sequence`] on an opened sequence. A frame whose images are missing, unreadable,
/// corrupt or of the wrong size is skipped: the tracker predicts across the gap (it is
/// not stepped, so the next frame's prediction spans it), the frame is listed in
/// [`RunResult::skipped`] and `frames.csv` (`skipped=1`), and it is scored as a frame
/// without a detection. Everything else is written.
pub fn run_opened(
    exec: &Exec,
    seq: &Sequence,
    out: &Path,
    params: &VistaParams,
    opts: &RunOptions,
    progress: impl FnMut(usize, usize),
) -> Result<RunResult, VistaError> {
    run_opened_with(exec, seq, out, params, opts, progress, |_, _| Ok(()))
}

/// [`run_opened`], also handing each processed frame's output to `on_frame` (frame index,
/// output), e.g. to write it into a robot log ([`crate::mcap::foxglove`]); an error from it
/// stops the run.
pub fn run_opened_with(
    exec: &Exec,
    seq: &Sequence,
    out: &Path,
    params: &VistaParams,
    opts: &RunOptions,
    mut progress: impl FnMut(usize, usize),
    mut on_frame: impl FnMut(usize, &FrameOutput) -> Result<(), VistaError>,
) -> Result<RunResult, VistaError> {
    std::fs::create_dir_all(out).map_err(|e| io(out, format!("cannot create: {e}")))?;
    let geo = geometry(seq);
    let ctx = EvalContext {
        geo,
        width: seq.calib.width,
        height: seq.calib.height,
        collision: params.obstacles.collision,
    };
    let mut pipe = VistaPipeline::new(exec);
    pipe.set_rectification(seq.rectification.clone());
    let mut tracker = Tracker::new(params.tracker)?;
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut csv = String::from(OBSTACLE_CSV_HEADER);
    csv.push('\n');
    let mut frames_csv = String::from(
        "frame,k,regions_measured,obstacles,collision,stereo_ms,fovea_ms,graph_ms,partition_ms,obstacles_ms,tracking_ms,total_ms,skipped\n",
    );
    let mut rows = Vec::new();
    let mut timing = StageTiming::default();
    let mut first_timing = StageTiming::default();
    let mut timed = 0usize;
    let mut processed = 0usize;
    let mut k_sum = 0usize;
    let mut alarms = 0usize;
    let mut skipped = Vec::new();
    let d_max = params.sad.num_disp as f32;
    for k in 0..n {
        let (t, pose) = seq.poses[k];
        let (l, r) = match seq.pair(k) {
            Ok(p) => p,
            Err(e) => {
                skipped.push(SkippedFrame {
                    frame: k,
                    reason: e.to_string(),
                });
                frames_csv.push_str(&format!("{k},,,,,,,,,,,,1\n"));
                if let Some(g) = &seq.ground_truth {
                    rows.push(evaluate_frame(k, t, &pose, &g[k], None, &ctx));
                }
                progress(k, n);
                continue;
            }
        };
        let fo = pipe.process(&l, &r, &geo, &pose, t, params, &mut tracker)?;
        on_frame(k, &fo)?;
        csv.push_str(&obstacle_csv_rows(k, &fo.obstacles));
        let tm = fo.timing;
        frames_csv.push_str(&format!(
            "{k},{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},0\n",
            fo.k,
            fo.detections.measurements.len(),
            fo.obstacles.len(),
            fo.obstacles.iter().filter(|o| o.collision).count(),
            tm.stereo,
            tm.fovea,
            tm.graph,
            tm.partition,
            tm.obstacles,
            tm.tracking,
            tm.total
        ));
        // The first processed frame pays for shader compilation and table uploads: the
        // mean stage times leave it out (unless it is the only one).
        if processed > 0 {
            timing.add(&tm);
            timed += 1;
        } else {
            first_timing = tm;
        }
        processed += 1;
        k_sum += fo.k;
        if fo.nearest().is_some() {
            alarms += 1;
        }
        if let Some(g) = &seq.ground_truth {
            rows.push(evaluate_frame(
                k,
                t,
                &pose,
                &g[k],
                fo.nearest().map(|o| o.position),
                &ctx,
            ));
        }
        if opts.panel_every > 0 && (k % opts.panel_every == 0 || k + 1 == n) {
            if let Some(tables) = pipe.tables() {
                let panel = figure7_panel(&l, &fo, &tables, &pose, &geo, d_max);
                panel.save_png(&out.join(format!("fig7_{k:06}.png")))?;
            }
        }
        progress(k, n);
    }
    let write = |name: &str, text: &str| -> Result<(), VistaError> {
        let p = out.join(name);
        crate::output::write_bytes(&p, text.as_bytes())
            .map_err(|e| io(&p, format!("cannot write: {}", e.reason())))
    };
    write("obstacles.csv", &csv)?;
    write("frames.csv", &frames_csv)?;
    let timing = if timed > 0 {
        timing.scale(1.0 / timed as f64);
        timing
    } else {
        first_timing
    };
    let score = if seq.ground_truth.is_some() {
        let mut e = format!("{EVAL_CSV_HEADER}\n");
        let opt = |v: Option<usize>| v.map_or(String::new(), |v| v.to_string());
        for r in &rows {
            let sk = skipped.iter().any(|s: &SkippedFrame| s.frame == r.frame);
            e.push_str(&format!(
                "{},{:.4},{:.4},{},{},{:.4},{:.4},{},{},{},{},{},{}\n",
                r.frame,
                r.t,
                r.range,
                r.detected as u8,
                r.is_target as u8,
                r.error,
                r.bound,
                r.within as u8,
                opt(r.target),
                r.target_kind,
                opt(r.matched),
                r.false_alarm as u8,
                sk as u8
            ));
        }
        write("eval.csv", &e)?;
        let sc = score(&rows, n, 0);
        let kind = rows
            .iter()
            .find(|r| r.target.is_some())
            .map_or("OBSTACLE-FREE".to_string(), |r| {
                r.target_kind.to_uppercase()
            });
        let title = format!(
            "{kind} FLIGHT: {}/{} WITHIN 2DR",
            sc.within_bound, sc.after_first
        );
        plot_eval(&rows, &title).save_png(&out.join("eval.png"))?;
        Some(sc)
    } else {
        None
    };
    Ok(RunResult {
        frames: n,
        backend: pipe.backend(),
        timing,
        mean_k: k_sum as f64 / processed.max(1) as f64,
        rows,
        score,
        alarm_frames: alarms,
        skipped,
        disparities: params.sad.num_disp,
        truth_path: seq.truth_path.clone(),
    })
}
