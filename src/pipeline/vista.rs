//! The VISTA pipeline (SPEC Part 2): rectified stereo pair → SAD disparity (GPU) →
//! log-polar fovea of intensity and disparity (GPU) → affinity graph → k-partition by
//! recursive minimum cut → boundary statistics, edge-consistency check, 3-D ellipsoids →
//! one Kalman filter per obstacle → obstacle hypotheses, collision obstacle hypotheses,
//! nearest collision obstacle.
//!
//! On a GPU a frame is *resident*: upload → rectify (when the pipeline rectifies) → SAD →
//! fovea are recorded into one command encoder over buffers that stay on the device, with
//! one submit and one read-back (disparity, confidence, fovea records, and the rectified
//! left view when there is one); [`Gpu::counters`] counts both, and tests/resident.rs holds
//! the path to one of each per frame.
//!
//! [`VistaPipeline`] holds scratch only (matcher, foveator, partitioner, sector grid);
//! the tracks ([`Tracker`]) are passed in. The batch runner over a sequence folder (the
//! library side of `vigil vista run`: obstacle CSVs, figure-7 panels, scoring against the
//! simulator's truth) is the app layer's `crate::app::vista_io`.

#![allow(non_snake_case)]

use crate::gpu::kernels::logpolar::{GpuLogPolar, MODE_MEAN, MODE_MEDIAN};
use crate::gpu::params::unpack_rows;
use crate::gpu::readback::to_vec_of;
use crate::gpu::{CpuFallback, Exec, Gpu, PassTime, PassTimer, ReadbackRing};
use crate::image::{Gray8, GrayF32};
use crate::stereo::{Disparity, FillParams, SadParams, StereoError, StereoMatcher};
use crate::vista::attention::{self, AttentionParams};
use crate::vista::fovea::{Fovea, FoveaError, LogPolarGeometry, LogPolarTables, Stat};
use crate::vista::graph::{AffinityParams, GraphError};
use crate::vista::ground::{self, GroundParams, GroundResult};
use crate::vista::obstacles::{
    self, CameraPose, Detections, ObstacleError, ObstacleParams, SectorGrid, SegmentedFrame,
    StereoGeometry,
};
use crate::vista::partition::{PartitionMode, PartitionParams};
use crate::vista::segment::{SegmentError, SegmentParams, Segmentation, Segmenter};
use crate::vista::tracker::{
    classify_frame, collision_by_extent, visible_centres, ObstacleReport, Tracker, TrackerParams,
};
use nalgebra::Vector3;
use std::sync::Arc;
use std::time::Instant;

/// Errors of the VISTA pipeline. A stage's message is part of this one (`stereo: …`), not
/// a separate cause, so a chain printer says it once.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VistaError {
    /// Stereo matching failed.
    #[error("stereo: {0}")]
    Stereo(StereoError),
    /// Foveation (log-polar resampling) failed.
    #[error("foveation: {0}")]
    Fovea(FoveaError),
    /// Building the affinity graph failed.
    #[error("segmentation: {0}")]
    Graph(GraphError),
    /// Partitioning the graph failed.
    #[error("segmentation: {0}")]
    Segment(SegmentError),
    /// The obstacle stage or the tracker failed.
    #[error("obstacles: {0}")]
    Obstacle(ObstacleError),
    /// An image could not be built (a size that does not match its data).
    #[error(transparent)]
    Image(#[from] crate::error::ImageError),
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
    /// SAD stereo matcher (disparity range, block, checks).
    pub sad: SadParams,
    /// Log-polar fovea layout (rings, wedges, radii, centre).
    pub fovea: LogPolarGeometry,
    /// Per-sector statistic of intensity and disparity.
    pub stat: Stat,
    /// Affinity graph over the sectors.
    pub affinity: AffinityParams,
    /// Graph partition into regions (k, minimum region, mode).
    pub partition: PartitionParams,
    /// Obstacle stage: boundary tests, reconstruction, volumes.
    pub obstacles: ObstacleParams,
    /// Obstacle tracker.
    pub tracker: TrackerParams,
    /// Ground plane and ground/obstacle separation ([`crate::vista::ground`]).
    pub ground: GroundParams,
    /// Where the fovea is centred ([`FocusParams`]).
    pub focus: FocusParams,
    /// Candidate obstacles for the extra fovea ([`FocusParams::attend`]).
    pub attention: AttentionParams,
}

/// Where the fovea looks (issue 11, item 2). **\[choice\]** The paper aligns the fovea
/// with the heading: the centre is the projection of the camera's velocity (from the
/// last two poses) into the left image, which differs from the image centre under
/// pitch, crab or a climb. When the nearest confirmed collision track projects more than
/// `recentre_fraction · R` (R: the outer radius) from that point, the fovea is re-centred
/// on the track, so an obstacle off the flight line is seen at full resolution. The
/// centre is rounded to `quantum_px` so a slowly moving centre reuses cached tables;
/// within `min_shift_px` of the image centre the image centre is kept. The outer radius
/// stays the image centre's inscribed radius; sectors off the image carry no disparity
/// and no area.
///
/// With `extra_fovea` the main fovea stays on the velocity point and a second fovea of
/// the same geometry is centred on that track instead (issue 11, item 2): the obstacle
/// off the flight line keeps full resolution *and* the flight line keeps its own, so an
/// unconfirmed obstacle ahead is not lost to the re-centring. Its regions are segmented
/// and measured on their own; a measurement whose image centre lies within
/// `extra_keep_fraction · R` of the extra centre comes from the extra fovea, and main
/// measurements there, or overlapping a kept one, are dropped (no duplicate measurement
/// of one obstacle: [`ExtraFovea`] counts what was kept and replaced).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FocusParams {
    /// Centre the fovea on the projection of the camera velocity.
    pub follow_velocity: bool,
    /// Re-centre on the nearest confirmed collision track when it is far off.
    pub recentre_on_tracks: bool,
    /// Distance, as a fraction of the outer radius, beyond which the track wins.
    pub recentre_fraction: f64,
    /// Rounding step of the centre (pixels; values below 1 count as 1).
    pub quantum_px: f64,
    /// Shifts from the image centre up to this distance keep the image centre (pixels).
    pub min_shift_px: f64,
    /// Slowest speed whose direction is trusted (m/s).
    pub min_speed: f64,
    /// A second fovea at the track instead of re-centring the main one.
    pub extra_fovea: bool,
    /// Radius, as a fraction of the outer radius, inside which the extra fovea's
    /// measurements replace the main fovea's.
    pub extra_keep_fraction: f64,
    /// With no extra fovea at a track, one at the nearest candidate obstacle of the
    /// previous frame's disparity ([`crate::vista::attention`]) that projects more than
    /// `recentre_fraction · R` from the main centre.
    #[serde(default)]
    pub attend: bool,
    /// Attend also while the main fovea is re-centred on a confirmed collision track
    /// (otherwise only until one exists).
    #[serde(default)]
    pub attend_while_tracking: bool,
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
            extra_fovea: false,
            extra_keep_fraction: 0.5,
            attend: false,
            attend_while_tracking: false,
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
    /// A candidate obstacle of the previous frame's disparity (extra fovea only).
    Candidate,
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
            attention: AttentionParams::default(),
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
            // Issue 11: where the segmentation measures nothing, the disparity's candidate
            // obstacles are measurements (README, "Candidate measurements").
            p.attention.measure = true;
            // Issue 11: a track not measured this frame whose image window the disparity
            // sees through is destroyed (`vista::tracker`, "Free space"). Not below 640
            // px: there a thin pole 2–3 px wide has its disparity on under 3 % of its
            // track's window, as little as the ghosts the test removes at 640 (README).
            p.tracker.seen_through = 0.05;
            // Issue 11: a report within 20 m is placed at the centre of what the disparity
            // shows of it (`vista::tracker`, "Visible extent"). Not below 640 px, where
            // vigil's own flights and the golden outputs were measured without it.
            p.tracker.extent_support = 0.25;
            // Round 16: textureless faces between their edges, and depth from the side
            // edges (same section).
            p.tracker.extent_transparent = true;
            p.tracker.extent_depth = true;
            // Round 17: reports on parts of one vertical structure take the centre of
            // their rectangles' union (same section).
            p.tracker.extent_union = true;
            // Round 18: the column scan bridges a quiet face (no disparity of its own, no
            // other surface) up to 12 m wide to its far edge (same section).
            p.tracker.extent_bridge_m = 12.0;
            // Round 18: a confirmed report nearer than the nearest collision obstacle whose
            // visible extent reaches into the volume is the nearest (same module, "Nearest
            // by visible extent").
            p.tracker.extent_collision = true;
            // Round 16: regions from 30 m on that pass the boundary tests are split by
            // disparity too (a tree against the tree line is one region with it; README).
            p.obstacles.split_far = true;
            p.obstacles.split_far_range = 30.0;
        }
        p
    }

    /// The scanline fill measured for plain sign panels (issue 11; README "SAD stage"):
    /// runs up to a quarter of the width and up to 8 × the disparity (8 baselines wide)
    /// between supports within 1 px. **Not on by default**: on the tuning sign flights it
    /// raised the panel pixels near the truth but made other obstacles collision tracks
    /// first (wrong nearest 15 → 35 of 70 frames).
    pub fn panel_fill(width: usize) -> FillParams {
        FillParams {
            max_gap: (width / 4).max(1) as u32,
            tol: 1,
            rel: 8,
        }
    }
}

/// Wall time of each stage of one frame (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageTiming {
    /// Stereo matching. On the resident GPU path this is the frame's one submit and
    /// read-back: upload, rectification, SAD *and* the fovea kernels
    /// ([`VistaPipeline::gpu_pass_times`] splits it per pass).
    pub stereo: f64,
    /// Foveation; on the resident GPU path only turning the read-back records into the
    /// fovea (the kernels are in `stereo`).
    pub fovea: f64,
    /// Building the affinity graph.
    pub graph: f64,
    /// Graph partition and region statistics.
    pub partition: f64,
    /// Obstacle stage (boundary tests, reconstruction).
    pub obstacles: f64,
    /// Tracker step and classification.
    pub tracking: f64,
    /// Ground plane fit and ground/obstacle separation.
    pub ground: f64,
    /// The extra fovea's CPU stages (graph, partition, ground separation, obstacles,
    /// merge; its GPU kernels are in `stereo` on the resident path).
    pub extra: f64,
    /// The whole frame.
    pub total: f64,
}

impl StageTiming {
    /// Adds another frame's times, stage by stage.
    pub fn add(&mut self, o: &StageTiming) {
        self.stereo += o.stereo;
        self.fovea += o.fovea;
        self.graph += o.graph;
        self.partition += o.partition;
        self.obstacles += o.obstacles;
        self.tracking += o.tracking;
        self.ground += o.ground;
        self.extra += o.extra;
        self.total += o.total;
    }
    /// Multiplies every stage time by `s` (a sum into a mean).
    pub fn scale(&mut self, s: f64) {
        self.stereo *= s;
        self.fovea *= s;
        self.graph *= s;
        self.partition *= s;
        self.obstacles *= s;
        self.tracking *= s;
        self.ground *= s;
        self.extra *= s;
        self.total *= s;
    }
}

/// Everything one frame produced.
#[derive(Clone, Debug)]
pub struct FrameOutput {
    /// Disparity map of the left image (pixels).
    pub disparity: Disparity,
    /// The rectified left view when the pipeline rectifies ([`VistaPipeline::set_rectification`]):
    /// the image the disparity, the fovea and the panels belong to. `None` when the input
    /// pair is already rectified (then the input left image is that image).
    pub rectified_left: Option<Gray8>,
    /// Foveated intensity and disparity per sector.
    pub fovea: Fovea,
    /// Region label per sector (after the ground separation).
    pub labels: Vec<u32>,
    /// The ground plane and what the separation did.
    pub ground: GroundResult,
    /// Fovea centre (continuous image coordinates) and why it is there.
    pub fovea_centre: (f64, f64),
    /// Why the fovea centre is where it is.
    pub focus: FocusSource,
    /// The extra fovea at a collision track ([`FocusParams::extra_fovea`]).
    pub extra: Option<ExtraFovea>,
    /// Measurements from the disparity's candidate obstacles
    /// ([`crate::vista::attention::AttentionParams::measure`]); they are the last ones of
    /// `detections.measurements`.
    pub candidate_measurements: usize,
    /// Ids of the tracks destroyed by the free-space test this frame
    /// ([`crate::vista::tracker::TrackerParams::seen_through`]).
    pub seen_through: Vec<u64>,
    /// The unconfirmed track that withheld this frame's nearest flag
    /// ([`crate::vista::tracker::TrackerParams::withhold_nearer`]); `None` when it was
    /// not withheld.
    pub nearest_withheld: Option<ObstacleReport>,
    /// Reports made collision obstacles this frame by their visible extent
    /// ([`crate::vista::tracker::TrackerParams::extent_collision`]; the nearest of them
    /// took the nearest flag unless it was withheld).
    pub nearest_by_extent: usize,
    /// Number of regions k.
    pub k: usize,
    /// Values of the cuts the partition made, in order.
    pub cuts: Vec<f64>,
    /// The obstacle stage's result: region statistics and measurements.
    pub detections: Detections,
    /// Obstacle hypotheses after tracking (sorted by range, with the collision and nearest
    /// flags).
    pub obstacles: Vec<ObstacleReport>,
    /// Wall time of each stage (ms).
    pub timing: StageTiming,
}

impl FrameOutput {
    /// The left image this frame's disparity and fovea belong to: the rectified view, or
    /// `input` (the left image given to [`VistaPipeline::process`]) when there is none.
    pub fn left<'a>(&'a self, input: &'a Gray8) -> &'a Gray8 {
        self.rectified_left.as_ref().unwrap_or(input)
    }

    /// The nearest collision obstacle.
    pub fn nearest(&self) -> Option<&ObstacleReport> {
        self.obstacles.iter().find(|o| o.nearest)
    }
}

/// The pipeline's scratch: GPU matcher, segmenter (foveator + partitioner), the resident
/// GPU frame path, sector grid.
pub struct VistaPipeline {
    matcher: StereoMatcher,
    segmenter: Segmenter,
    resident: Option<Resident>,
    resident_on: bool,
    tables: Option<Arc<LogPolarTables>>,
    grid: Option<(u64, SectorGrid)>,
    grid_extra: Option<(u64, SectorGrid)>,
    /// The last frame's candidate obstacles (world points, nearest first).
    attention: Vec<[f64; 3]>,
}

/// The resident GPU frame path: the fovea kernel bound to the matcher's buffers, the
/// read-back ring and the optional pass timer.
struct Resident {
    gpu: Arc<Gpu>,
    logpolar: GpuLogPolar,
    /// The extra fovea's kernel (its own tables and output).
    logpolar_extra: GpuLogPolar,
    ring: ReadbackRing,
    timer: Option<PassTimer>,
    times: Vec<PassTime>,
    fallback: CpuFallback,
}

/// What the front end (stereo + fovea) of one frame produced.
struct FrontEnd {
    disparity: Disparity,
    rectified_left: Option<Gray8>,
    seg: Segmentation,
    /// The extra fovea's segmentation.
    extra: Option<Segmentation>,
    stereo_ms: f64,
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

/// Where a frame's foveas go ([`focus_plan`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FocusPlan {
    /// The main fovea's geometry.
    pub geometry: LogPolarGeometry,
    /// Its centre (continuous image coordinates).
    pub centre: (f64, f64),
    /// Why it is there.
    pub source: FocusSource,
    /// The extra fovea at a collision track off the main centre (geometry and centre),
    /// with [`FocusParams::extra_fovea`], or at a candidate ([`FocusParams::attend`]).
    pub extra: Option<(LogPolarGeometry, (f64, f64))>,
    /// What the extra fovea is on ([`FocusSource::Track`] or [`FocusSource::Candidate`]).
    pub extra_source: FocusSource,
}

/// The fovea geometry of a frame (see [`FocusParams`]): the velocity point, or the
/// nearest confirmed collision track when it lies off it. Returns the geometry, its
/// centre (continuous image coordinates) and why. The main fovea of [`focus_plan`].
pub fn focus_geometry(
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    t: f64,
    tracker: &Tracker,
    params: &VistaParams,
) -> (LogPolarGeometry, (f64, f64), FocusSource) {
    let p = focus_plan(width, height, geo, pose, t, tracker, params, &[]);
    (p.geometry, p.centre, p.source)
}

/// The projection of the camera velocity (continuous image coordinates), when it is
/// trusted ([`FocusParams::min_speed`], pointing ahead).
fn velocity_point(
    geo: &StereoGeometry,
    pose: &CameraPose,
    t: f64,
    tracker: &Tracker,
    fp: &FocusParams,
) -> Option<(f64, f64)> {
    let v = tracker.velocity(t, pose)?;
    let vc = pose.R_wc().transpose() * v;
    (v.norm() >= fp.min_speed && vc.z > 0.2 * v.norm()).then(|| {
        (
            geo.f * vc.x / vc.z + geo.cx + 0.5,
            geo.f * vc.y / vc.z + geo.cy + 0.5,
        )
    })
}

/// The projection of the nearest confirmed collision track (continuous image
/// coordinates).
fn nearest_track_point(
    geo: &StereoGeometry,
    pose: &CameraPose,
    tracker: &Tracker,
    params: &VistaParams,
) -> Option<(f64, f64)> {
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
            if best.is_none_or(|(br, _)| r < br) {
                best = Some((r, (u + 0.5, v + 0.5)));
            }
        }
    }
    best.map(|(_, c)| c)
}

/// Both foveas of a frame (see [`FocusParams`]): the main one as [`focus_geometry`]
/// places it and, with [`FocusParams::extra_fovea`], an extra one at the nearest
/// confirmed collision track when that lies off the main centre (the main fovea then
/// stays on the velocity point); otherwise, with [`FocusParams::attend`], at the first of
/// `candidates` (world points, nearest first) that projects off the main centre.
#[allow(clippy::too_many_arguments)]
pub fn focus_plan(
    width: usize,
    height: usize,
    geo: &StereoGeometry,
    pose: &CameraPose,
    t: f64,
    tracker: &Tracker,
    params: &VistaParams,
    candidates: &[[f64; 3]],
) -> FocusPlan {
    let g = params.fovea;
    let (w, h) = (width as f64, height as f64);
    let c0 = g.centre.unwrap_or((w / 2.0, h / 2.0));
    let centred = FocusPlan {
        geometry: g,
        centre: c0,
        source: FocusSource::ImageCentre,
        extra: None,
        extra_source: FocusSource::ImageCentre,
    };
    if g.centre.is_some() {
        return centred;
    }
    let r_out = g
        .max_radius
        .unwrap_or(c0.0.min(w - c0.0).min(c0.1).min(h - c0.1));
    let fp = &params.focus;
    let dist = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).hypot(a.1 - b.1);
    let (mut c, mut src) = (c0, FocusSource::ImageCentre);
    if fp.follow_velocity {
        if let Some(vc) = velocity_point(geo, pose, t, tracker, fp) {
            (c, src) = (vc, FocusSource::Velocity);
        }
    }
    let mut extra = None;
    if fp.recentre_on_tracks {
        if let Some(tc) = nearest_track_point(geo, pose, tracker, params) {
            if dist(tc, c) > fp.recentre_fraction * r_out {
                if fp.extra_fovea {
                    extra = place_extra(g, tc, r_out, w, h, fp).map(|e| (e, FocusSource::Track));
                } else {
                    (c, src) = (tc, FocusSource::Track);
                }
            }
        }
    }
    let main = match src {
        FocusSource::ImageCentre => None,
        _ => place(g, c, c0, r_out, w, h, fp),
    };
    let main_centre = main.map_or(c0, |(_, mc)| mc);
    if extra.is_none() && fp.attend && (fp.attend_while_tracking || src != FocusSource::Track) {
        extra = candidates
            .iter()
            .filter_map(|pw| geo.project(&pose.world_to_cam(&Vector3::from(*pw))))
            .map(|(u, v)| (u + 0.5, v + 0.5))
            .filter(|&(u, v)| u >= 0.0 && v >= 0.0 && u <= w && v <= h)
            .find(|&cc| dist(cc, main_centre) > fp.recentre_fraction * r_out)
            .and_then(|cc| place_extra(g, cc, r_out, w, h, fp))
            .map(|e| (e, FocusSource::Candidate));
    }
    let (extra, extra_source) = match extra {
        Some((e, why)) => (Some(e), why),
        None => (None, FocusSource::ImageCentre),
    };
    match main {
        Some((geometry, centre)) => FocusPlan {
            geometry,
            centre,
            source: src,
            extra,
            extra_source,
        },
        None => FocusPlan {
            extra,
            extra_source,
            ..centred
        },
    }
}

/// The geometry `g` moved to `c` (rounded to [`FocusParams::quantum_px`], inside the
/// image, outer radius `r_out`); `None` when that is the image centre `c0` (within
/// [`FocusParams::min_shift_px`]) or not finite.
fn place(
    g: LogPolarGeometry,
    c: (f64, f64),
    c0: (f64, f64),
    r_out: f64,
    w: f64,
    h: f64,
    fp: &FocusParams,
) -> Option<(LogPolarGeometry, (f64, f64))> {
    place_extra(g, c, r_out, w, h, fp)
        .filter(|&(_, c)| (c.0 - c0.0).hypot(c.1 - c0.1) > fp.min_shift_px)
}

/// [`place`] for an extra fovea: the image centre is a centre like any other (the main
/// fovea is elsewhere).
fn place_extra(
    mut g: LogPolarGeometry,
    c: (f64, f64),
    r_out: f64,
    w: f64,
    h: f64,
    fp: &FocusParams,
) -> Option<(LogPolarGeometry, (f64, f64))> {
    let q = fp.quantum_px.max(1.0);
    let c = ((c.0 / q).round() * q, (c.1 / q).round() * q);
    let c = (c.0.clamp(1.0, w - 1.0), c.1.clamp(1.0, h - 1.0));
    if !(c.0.is_finite() && c.1.is_finite()) {
        return None;
    }
    g.centre = Some(c);
    g.max_radius = Some(r_out);
    Some((g, c))
}

impl VistaPipeline {
    /// A pipeline on `exec`'s backend (GPU, with the resident path unless
    /// `VIGIL_RESIDENT=0`, or CPU).
    pub fn new(exec: &Exec) -> Self {
        let resident = exec.gpu().map(|g| Resident {
            gpu: g.clone(),
            logpolar: GpuLogPolar::new(g.clone()),
            logpolar_extra: GpuLogPolar::new(g.clone()),
            ring: ReadbackRing::new(g.clone(), "vigil.vista.frame"),
            timer: None,
            times: Vec::new(),
            fallback: CpuFallback::default(),
        });
        Self {
            matcher: StereoMatcher::new(exec),
            segmenter: Segmenter::new(exec),
            resident,
            // `VIGIL_RESIDENT=0` starts on the two-stage path (for comparisons, e.g. `vigil bench`).
            resident_on: std::env::var("VIGIL_RESIDENT").map_or(true, |v| v != "0"),
            tables: None,
            grid: None,
            grid_extra: None,
            attention: Vec::new(),
        }
    }

    /// Runs GPU frames on the resident path (the default: one submit, one read-back) or,
    /// with `false`, as the matcher and the foveator one after the other (two submits and
    /// read-backs, the disparity uploaded again), e.g. to compare the two. Same results.
    pub fn set_resident(&mut self, on: bool) {
        self.resident_on = on;
    }

    /// Times every GPU pass of each frame with timestamp queries (read back with the
    /// frame's results: no extra submit). Returns false when the device cannot (no
    /// `TIMESTAMP_QUERY`) or runs on the CPU.
    pub fn time_gpu_passes(&mut self, on: bool) -> bool {
        let Some(r) = self.resident.as_mut() else {
            return false;
        };
        r.timer = if on { PassTimer::new(&r.gpu, 12) } else { None };
        r.times.clear();
        r.timer.is_some()
    }

    /// The GPU pass times of the last frame (empty unless [`Self::time_gpu_passes`]).
    pub fn gpu_pass_times(&self) -> &[PassTime] {
        self.resident.as_ref().map_or(&[], |r| &r.times)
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

        let plan = focus_plan(
            left.width,
            left.height,
            geo,
            pose,
            t,
            tracker,
            params,
            &self.attention,
        );
        let seg_params = |geometry| SegmentParams {
            geometry,
            stat: params.stat,
            affinity: params.affinity,
            partition: params.partition,
        };
        let sp = seg_params(plan.geometry);
        let sp_extra = plan.extra.map(|(g, _)| seg_params(g));
        let front = self.front_end(left, right, &params.sad, &sp, sp_extra.as_ref())?;
        let (disparity, rectified_left, seg) = (front.disparity, front.rectified_left, front.seg);
        tm.stereo = front.stereo_ms;
        tm.fovea = seg.timing.fovea_ms;
        tm.graph = seg.timing.graph_ms;
        tm.partition = seg.timing.partition_ms + seg.timing.stats_ms;

        let s = Instant::now();
        let plane = ground::fit(
            &disparity.data,
            disparity.width,
            disparity.height,
            geo,
            pose,
            &params.ground,
        );
        tm.ground = ms(s);
        let cuts: Vec<f64> = seg.partition.cuts.iter().map(|c| c.value).collect();
        let main = self.measure(seg, false, plane.as_ref(), geo, pose, params)?;
        tm.ground += main.ground_ms;
        tm.obstacles = main.obstacles_ms;
        self.tables = Some(main.tables.clone());
        let mut detections = main.detections;

        let s = Instant::now();
        let mut seg_ms = 0.0;
        let extra = match (front.extra, plan.extra) {
            (Some(xs), Some((xg, centre))) => {
                let t = &xs.timing;
                seg_ms = t.fovea_ms + t.graph_ms + t.partition_ms + t.stats_ms;
                let x = self.measure(xs, true, plane.as_ref(), geo, pose, params)?;
                // `place` gives the extra fovea the main one's outer radius R.
                let r_out = xg.max_radius.unwrap_or(0.0);
                let r_keep = params.focus.extra_keep_fraction * r_out;
                // At a candidate the main fovea may hold the obstacles there at its own
                // resolution: only those a kept measurement overlaps are replaced.
                let (measurements, kept, replaced) = merge_extra_with(
                    &detections.measurements,
                    &x.detections.measurements,
                    centre,
                    r_keep,
                    plan.extra_source != FocusSource::Candidate,
                );
                detections.measurements = measurements;
                Some(ExtraFovea {
                    centre,
                    source: plan.extra_source,
                    fovea: x.fovea,
                    labels: x.labels,
                    detections: x.detections,
                    kept,
                    replaced,
                })
            }
            _ => None,
        };
        tm.extra = ms(s) + seg_ms;

        let s = Instant::now();
        let cands = if params.focus.attend || params.attention.measure {
            let left_img = rectified_left.as_ref().unwrap_or(left);
            attention::candidates(
                &disparity,
                Some(left_img),
                plane.as_ref(),
                geo,
                pose,
                &params.obstacles.collision,
                &params.attention,
            )
        } else {
            Vec::new()
        };
        let mut n_candidates = 0;
        if params.attention.measure {
            let added = candidate_measurements(&detections.measurements, &cands, geo, pose, params);
            n_candidates = added.len();
            detections.measurements.extend(added);
        }
        self.attention = if params.focus.attend {
            cands.iter().map(|c| c.world).collect()
        } else {
            Vec::new()
        };
        tm.extra += ms(s);

        let s = Instant::now();
        tracker.step(t, pose, &detections.measurements, &params.obstacles)?;
        let seen_through = tracker.drop_seen_through(
            &disparity.data,
            disparity.width,
            disparity.height,
            geo,
            pose,
        )?;
        let mut classified = classify_frame(tracker, pose, &params.obstacles);
        let tp = &tracker.params;
        let mut by_extent = 0;
        if tp.extent_support > 0.0 {
            if tp.extent_collision {
                by_extent = collision_by_extent(
                    &mut classified.reports,
                    classified.withheld_by.is_some(),
                    &disparity.data,
                    disparity.width,
                    disparity.height,
                    geo,
                    pose,
                    plane.as_ref(),
                    tp,
                    &params.obstacles,
                );
            }
            // reports beyond `extent_range` get none and keep their track's centre
            let centres = visible_centres(
                &classified.reports,
                &disparity.data,
                disparity.width,
                disparity.height,
                geo,
                pose,
                plane.as_ref(),
                tp,
            );
            for (o, c) in classified.reports.iter_mut().zip(centres) {
                if let Some(p) = c {
                    o.position = p;
                }
            }
        }
        tm.tracking = ms(s);
        tm.total = ms(t_all);
        let k = {
            let mut l = main.labels.clone();
            l.sort_unstable();
            l.dedup();
            l.len()
        };
        let mut ground_res = main.ground;
        ground_res.plane = plane;
        Ok(FrameOutput {
            disparity,
            rectified_left,
            fovea: main.fovea,
            k,
            cuts,
            labels: main.labels,
            ground: ground_res,
            fovea_centre: plan.centre,
            focus: plan.source,
            extra,
            candidate_measurements: n_candidates,
            seen_through,
            nearest_withheld: classified.withheld_by,
            nearest_by_extent: by_extent,
            detections,
            obstacles: classified.reports,
            timing: tm,
        })
    }

    /// The ground separation and the obstacle stage on one fovea's segmentation (`extra`:
    /// the extra fovea, whose sector grid is cached apart from the main one's).
    fn measure(
        &mut self,
        seg: Segmentation,
        extra: bool,
        plane: Option<&ground::GroundPlane>,
        geo: &StereoGeometry,
        pose: &CameraPose,
        params: &VistaParams,
    ) -> Result<Measured, VistaError> {
        let ms = |s: Instant| s.elapsed().as_secs_f64() * 1e3;
        let s = Instant::now();
        let tables = seg.tables;
        let slot = if extra {
            &mut self.grid_extra
        } else {
            &mut self.grid
        };
        if slot.as_ref().map(|(id, _)| *id) != Some(tables.id) {
            *slot = Some((tables.id, sector_grid(&tables)));
        }
        let grid = &slot.as_ref().expect("grid set above").1;
        let t_grid = ms(s);

        let s = Instant::now();
        let mut labels = seg.partition.labels;
        let fovea = seg.fovea;
        let mut ground_res = GroundResult::default();
        if let Some(plane) = plane {
            let cls = ground::classify(plane, grid, &fovea.disparity, &params.ground);
            ground_res = ground::separate(
                &mut labels,
                &cls,
                &fovea.disparity,
                grid,
                plane,
                &params.ground,
            );
        }
        let ground_ms = ms(s);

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
        Ok(Measured {
            tables,
            fovea,
            labels,
            ground: ground_res,
            detections,
            ground_ms,
            obstacles_ms: t_grid + ms(s),
        })
    }
}

/// What [`VistaPipeline::measure`] made of one fovea.
struct Measured {
    tables: Arc<LogPolarTables>,
    fovea: Fovea,
    labels: Vec<u32>,
    ground: GroundResult,
    detections: Detections,
    ground_ms: f64,
    obstacles_ms: f64,
}

/// The extra fovea of a frame ([`FocusParams::extra_fovea`]): where it was, its fovea and
/// labels, what it measured, and how its measurements entered the tracker's.
#[derive(Clone, Debug)]
pub struct ExtraFovea {
    /// Centre (continuous image coordinates): the nearest confirmed collision track, or a
    /// candidate of the previous frame.
    pub centre: (f64, f64),
    /// What it is on ([`FocusSource::Track`] or [`FocusSource::Candidate`]).
    pub source: FocusSource,
    /// Foveated intensity and disparity per sector.
    pub fovea: Fovea,
    /// Region label per sector (after the ground separation).
    pub labels: Vec<u32>,
    /// Its own obstacle stage (regions and measurements, in its labels).
    pub detections: Detections,
    /// Its measurements passed to the tracker.
    pub kept: usize,
    /// Main-fovea measurements dropped for them.
    pub replaced: usize,
}

/// The tracker's measurements with an extra fovea at `centre`: the extra fovea's
/// measurements whose image centre lies within `r_keep` of it, and the main fovea's
/// others, less those whose image ellipse holds a kept one's centre or whose centre a
/// kept one's ellipse holds (the same obstacle seen twice). Returns the list, how many
/// came from the extra fovea and how many main ones were dropped.
pub fn merge_extra(
    main: &[obstacles::Ellipsoid],
    extra: &[obstacles::Ellipsoid],
    centre: (f64, f64),
    r_keep: f64,
) -> (Vec<obstacles::Ellipsoid>, usize, usize) {
    merge_extra_with(main, extra, centre, r_keep, true)
}

/// Two measurements of one obstacle: either image centre lies within the other's larger
/// image semi-axis.
fn overlaps(a: &obstacles::Ellipsoid, b: &obstacles::Ellipsoid) -> bool {
    let d = (a.image[0] - b.image[0]).hypot(a.image[1] - b.image[1]);
    d <= a.image[2].max(a.image[3]) || d <= b.image[2].max(b.image[3])
}

/// [`crate::vista::attention::AttentionParams::measure`]: the candidates as measurements,
/// except those that a measurement at their disparity (within the candidates' own
/// joining tolerance, max(`tol_px`, `tol_rel`·d)) overlaps — its ellipse holds the
/// candidate's image centre or the candidate's ellipse holds its centre: what the
/// segmentation measured keeps its measurement. Labels count down from `u32::MAX` (no
/// region has them).
pub fn candidate_measurements(
    measured: &[obstacles::Ellipsoid],
    cands: &[attention::Candidate],
    geo: &StereoGeometry,
    pose: &CameraPose,
    params: &VistaParams,
) -> Vec<obstacles::Ellipsoid> {
    let mut out: Vec<obstacles::Ellipsoid> = Vec::new();
    for (i, c) in cands.iter().enumerate() {
        let Some(e) = attention::measurement(c, u32::MAX - i as u32, geo, pose, &params.obstacles)
        else {
            continue;
        };
        // Overlapping in the image *and* at its disparity: a candidate that a farther (or
        // nearer) measured region's ellipse covers is another obstacle — a pole 34 m
        // ahead in front of a tree line measured at 57 m.
        let a = &params.attention;
        let same = |m: &obstacles::Ellipsoid| {
            overlaps(m, &e)
                && (m.disparity - e.disparity).abs() <= (a.tol_rel * e.disparity).max(a.tol_px)
        };
        if measured.iter().chain(out.iter()).any(same) {
            continue;
        }
        out.push(e);
    }
    out
}

/// [`merge_extra`]; with `drop_near` false (the extra fovea at a candidate) the main
/// fovea's measurements all stay and the extra one only adds those within `r_keep`
/// that overlap none of them: what the main fovea resolved keeps its measurement.
pub fn merge_extra_with(
    main: &[obstacles::Ellipsoid],
    extra: &[obstacles::Ellipsoid],
    centre: (f64, f64),
    r_keep: f64,
    drop_near: bool,
) -> (Vec<obstacles::Ellipsoid>, usize, usize) {
    let near =
        |m: &obstacles::Ellipsoid| (m.image[0] - centre.0).hypot(m.image[1] - centre.1) <= r_keep;
    if !drop_near {
        let added: Vec<obstacles::Ellipsoid> = extra
            .iter()
            .filter(|m| near(m) && !main.iter().any(|k| overlaps(m, k)))
            .cloned()
            .collect();
        let n = added.len();
        let mut out = main.to_vec();
        out.extend(added);
        return (out, n, 0);
    }
    let kept: Vec<&obstacles::Ellipsoid> = extra.iter().filter(|m| near(m)).collect();
    let mut out: Vec<obstacles::Ellipsoid> = Vec::with_capacity(main.len() + kept.len());
    let mut replaced = 0;
    for m in main {
        if near(m) || kept.iter().any(|k| overlaps(m, k)) {
            replaced += 1;
        } else {
            out.push(m.clone());
        }
    }
    let n_kept = kept.len();
    out.extend(kept.into_iter().cloned());
    (out, n_kept, replaced)
}

impl VistaPipeline {
    /// Stereo and fovea of one frame, then the segmentation: on a GPU one submit and one
    /// read-back ([`Self::resident_frame`]); on the CPU reference, or for a frame beyond a
    /// device limit, the matcher and the foveator one after the other. Either way the fovea
    /// is taken of the left image the disparity belongs to (the rectified one when the
    /// pipeline rectifies).
    fn front_end(
        &mut self,
        left: &Gray8,
        right: &Gray8,
        sad: &SadParams,
        sp: &SegmentParams,
        extra: Option<&SegmentParams>,
    ) -> Result<FrontEnd, VistaError> {
        let t0 = Instant::now();
        if let Some(f) = self.resident_frame(left, right, sad, sp, extra)? {
            return Ok(f);
        }
        let (disparity, rectified_left) = self.matcher.compute_with_left(left, right, sad, true)?;
        let stereo_ms = t0.elapsed().as_secs_f64() * 1e3;
        let dmap = GrayF32::from_vec(disparity.width, disparity.height, disparity.data.clone())?;
        let image = rectified_left.as_ref().unwrap_or(left);
        let seg = self.segmenter.segment(image, &dmap, sp)?;
        let extra = match extra {
            Some(x) => Some(self.segmenter.segment(image, &dmap, x)?),
            None => None,
        };
        Ok(FrontEnd {
            disparity,
            rectified_left,
            seg,
            extra,
            stereo_ms,
        })
    }

    /// The resident GPU frame: upload → rectify (when set) → SAD → fovea (and the extra
    /// fovea) recorded into one encoder, one submit, one read-back of disparity,
    /// confidence, fovea records (and the rectified left view, and the pass timestamps).
    /// The frame buffers never leave the GPU in between. `None`: this frame runs on the
    /// CPU (no GPU, or a device limit).
    fn resident_frame(
        &mut self,
        left: &Gray8,
        right: &Gray8,
        sad: &SadParams,
        sp: &SegmentParams,
        extra: Option<&SegmentParams>,
    ) -> Result<Option<FrontEnd>, VistaError> {
        let Some(res) = self.resident.as_mut().filter(|_| self.resident_on) else {
            return Ok(None);
        };
        let t0 = Instant::now();
        let (w, h) = (left.width, left.height);
        let rect = self.matcher.rectification().is_some();
        let mut enc = res.gpu.encoder("vigil.vista.frame");
        if let Some(t) = res.timer.as_mut() {
            t.reset();
        }
        let Some(f) = self
            .matcher
            .record(&mut enc, left, right, sad, res.timer.as_mut())?
        else {
            return Ok(None);
        };
        let fov = self.segmenter.foveator_mut();
        let main = record_fovea(
            &mut res.logpolar,
            fov,
            &mut enc,
            &f,
            (w, h),
            sp,
            res.timer.as_mut(),
            &mut res.fallback,
        )?;
        let extra_rec = match extra {
            Some(x) => Some(record_fovea(
                &mut res.logpolar_extra,
                fov,
                &mut enc,
                &f,
                (w, h),
                x,
                res.timer.as_mut(),
                &mut res.fallback,
            )?),
            None => None,
        };
        let gpu_err = |e: crate::error::GpuError| VistaError::Stereo(e.into());
        let px = (w * h * 4) as u64;
        let plane = if rect { (f.stride * h * 4) as u64 } else { 0 };
        fn records<'a>(
            lp: &'a GpuLogPolar,
            on: bool,
            none: &'a wgpu::Buffer,
        ) -> (&'a wgpu::Buffer, u64, u64) {
            match lp.output() {
                Some((b, len)) if on => (b, 0, len),
                _ => (none, 0, 0),
            }
        }
        let stamps = match res.timer.as_ref() {
            Some(t) => t.resolve(&mut enc),
            None => (f.disp, 0, 0),
        };
        let regions = [
            (f.disp, 0, px),
            (f.conf, 0, px),
            (f.src, 0, plane),
            records(&res.logpolar, main.1, f.disp),
            stamps,
            records(
                &res.logpolar_extra,
                extra_rec.as_ref().is_some_and(|r| r.1),
                f.disp,
            ),
        ];
        let ticket = res.ring.stage(&mut enc, &regions).map_err(gpu_err)?;
        let index = res.gpu.submit(enc.finish());
        res.ring.map(&ticket, index);
        // The disparity planes and the rectified left view are decoded straight from the
        // mapped staging buffer (one copy); the small regions are copied out.
        let (data, confidence, rect_words, out) = res
            .ring
            .read_with(ticket, |out| {
                (
                    to_vec_of::<f32>(out[0]),
                    to_vec_of::<f32>(out[1]),
                    rect.then(|| to_vec_of::<u32>(out[2])),
                    // (indices kept: the first three stay empty here)
                    out.iter()
                        .enumerate()
                        .map(|(i, r)| if i < 3 { Vec::new() } else { r.to_vec() })
                        .collect::<Vec<_>>(),
                )
            })
            .map_err(gpu_err)?;
        if let Some(t) = res.timer.as_ref() {
            res.times = t.decode(&out[4]);
        }
        let disparity = Disparity {
            width: w,
            height: h,
            data,
            confidence,
        };
        let rectified_left = rect_words.map(|words| Gray8 {
            width: w,
            height: h,
            data: unpack_rows(w, h, &words),
        });
        let stereo_ms = t0.elapsed().as_secs_f64() * 1e3;
        let image = rectified_left.as_ref().unwrap_or(left);
        let seg = self.decode_fovea(main, &out[3], image, &disparity, sp)?;
        let extra = match (extra_rec, extra) {
            (Some(r), Some(x)) => Some(self.decode_fovea(r, &out[5], image, &disparity, x)?),
            _ => None,
        };
        Ok(Some(FrontEnd {
            disparity,
            rectified_left,
            seg,
            extra,
            stereo_ms,
        }))
    }

    /// A resident fovea's segmentation from its read-back records (`on_gpu`), or from the
    /// CPU twin on the read-back disparity (a sector beyond the adapter's loop limit).
    fn decode_fovea(
        &mut self,
        (tables, on_gpu): (Arc<LogPolarTables>, bool),
        records: &[u8],
        image: &Gray8,
        disparity: &Disparity,
        sp: &SegmentParams,
    ) -> Result<Segmentation, VistaError> {
        let t1 = Instant::now();
        let fovea = if on_gpu {
            let words: Vec<u32> = bytemuck::pod_collect_to_vec(records);
            Fovea::from_records(&words, &tables, sp.stat)
        } else {
            let dmap =
                GrayF32::from_vec(disparity.width, disparity.height, disparity.data.clone())?;
            let fov = self.segmenter.foveator_mut();
            fov.foveate(image, &dmap, &sp.geometry, sp.stat)?
        };
        let fovea_ms = t1.elapsed().as_secs_f64() * 1e3;
        Ok(self.segmenter.segment_fovea(tables, fovea, sp, fovea_ms)?)
    }
}

/// Records one resident fovea (its tables uploaded to `lp` when new) after the matcher's
/// passes; returns its tables and whether it runs on the GPU (false: a sector beyond the
/// adapter's loop limit, foveated by the CPU twin after the read-back).
#[allow(clippy::too_many_arguments)]
fn record_fovea(
    lp: &mut GpuLogPolar,
    fov: &mut crate::vista::fovea::Foveator,
    enc: &mut wgpu::CommandEncoder,
    f: &crate::gpu::kernels::sad::SadFrame<'_>,
    (w, h): (usize, usize),
    sp: &SegmentParams,
    timer: Option<&mut PassTimer>,
    fallback: &mut CpuFallback,
) -> Result<(Arc<LogPolarTables>, bool), VistaError> {
    let tables = fov.tables(w, h, &sp.geometry)?;
    let mut on_gpu = fov.cpu_fallback(w, h, &sp.geometry)?.is_none();
    if on_gpu {
        match lp.set_tables(tables.id, w * h, &tables.offsets, &tables.pixels) {
            Err(e) if fallback.take(&e, w, h, "the foveation") => on_gpu = false,
            r => r.map_err(FoveaError::from)?,
        }
    }
    if on_gpu {
        let mode = match sp.stat {
            Stat::Median => MODE_MEDIAN,
            Stat::Mean => MODE_MEAN,
        };
        lp.record_resident(enc, f.src, w, f.stride, f.disp, mode, timer)
            .map_err(FoveaError::from)?;
    }
    Ok((tables, on_gpu))
}

/// The disparity range for a calibration: `max(32, ⌈b·f / r_min⌉ + margin)`, where
/// `r_min` is the nearest range at which an obstacle must still be measured
/// ([`DEFAULT_MIN_RANGE`] unless given) and the margin ([`DISPARITY_MARGIN`]) leaves room
/// for the sub-pixel fit and the L/R check; never below the paper's 32, at most 256 and
/// below the image width.
///
/// **\[choice\]** `r_min` is not the collision volume's near end (2 m): with b·f = 252 m·px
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vista::obstacles::Ellipsoid;

    fn m(label: u32, u: f64, v: f64, a: f64) -> Ellipsoid {
        Ellipsoid {
            label,
            centre: [0.0; 3],
            cov: [[0.0; 3]; 3],
            axes: [1.0; 3],
            range: 20.0,
            disparity: 6.0,
            intensity: 100.0,
            image: [u, v, a, a, 0.0],
        }
    }

    /// Inside the keep radius the extra fovea's measurements replace the main ones; a main
    /// measurement outside it is dropped only when it is the same obstacle (its ellipse
    /// holds a kept centre); everything else is kept once.
    #[test]
    fn merge_extra_keeps_one_measurement_per_obstacle() {
        let c = (400.0, 100.0);
        let main = [
            m(1, 402.0, 103.0, 10.0), // the track's obstacle, coarse: replaced
            m(2, 460.0, 100.0, 70.0), // outside the radius, but holds the kept centre
            m(3, 200.0, 300.0, 20.0), // elsewhere: kept
        ];
        let extra = [
            m(7, 401.0, 101.0, 12.0), // kept
            m(8, 400.0, 200.0, 5.0),  // beyond the keep radius: left to the main fovea
        ];
        let (out, kept, replaced) = merge_extra(&main, &extra, c, 50.0);
        let labels: Vec<u32> = out.iter().map(|e| e.label).collect();
        assert_eq!(labels, [3, 7]);
        assert_eq!((kept, replaced), (1, 2));
        // Without extra measurements near the track nothing of the main list is lost.
        let (out, kept, replaced) = merge_extra(&main, &extra[1..], (100.0, 400.0), 50.0);
        assert_eq!(out.len(), 3);
        assert_eq!((kept, replaced), (0, 0));
    }

    /// At a candidate the main fovea's measurements all stay; the extra fovea only adds
    /// what lies within the keep radius and overlaps none of them.
    #[test]
    fn merge_at_a_candidate_only_adds_what_the_main_fovea_missed() {
        let c = (400.0, 100.0);
        let main = [m(1, 402.0, 103.0, 10.0), m(3, 200.0, 300.0, 20.0)];
        let extra = [
            m(7, 401.0, 101.0, 12.0), // the same obstacle as main 1: not added
            m(8, 430.0, 110.0, 5.0),  // new, inside the radius: added
            m(9, 400.0, 200.0, 5.0),  // beyond the radius: not added
        ];
        let (out, kept, replaced) = merge_extra_with(&main, &extra, c, 50.0, false);
        let labels: Vec<u32> = out.iter().map(|e| e.label).collect();
        assert_eq!(labels, [1, 3, 8]);
        assert_eq!((kept, replaced), (1, 0));
    }

    /// Candidate measurements go only where the segmentation measured nothing: one that
    /// overlaps a region's measurement, or an earlier candidate's, is left out.
    #[test]
    fn candidate_measurements_fill_in_where_the_segmentation_measured_nothing() {
        let geo = StereoGeometry {
            f: 800.0,
            cx: 319.5,
            cy: 239.5,
            baseline: 0.3,
        };
        let params = VistaParams::for_width(640);
        assert!(params.attention.measure, "on at 640 px");
        assert!(
            !VistaParams::for_width(320).attention.measure,
            "off at 320 px"
        );
        assert_eq!(params.tracker.seen_through, 0.05);
        assert_eq!(VistaParams::for_width(320).tracker.seen_through, 0.0);
        assert_eq!(params.tracker.extent_support, 0.25);
        assert_eq!(VistaParams::for_width(320).tracker.extent_support, 0.0);
        assert!(
            params.tracker.extent_transparent
                && params.tracker.extent_depth
                && params.tracker.extent_union
                && params.tracker.extent_bridge_m == 12.0
                && params.tracker.extent_collision
        );
        let small = VistaParams::for_width(320).tracker;
        assert!(!small.extent_transparent && !small.extent_depth && !small.extent_union);
        assert_eq!(small.extent_bridge_m, 0.0);
        assert!(!small.extent_collision);
        assert!(params.obstacles.split_far && params.obstacles.split_far_range == 30.0);
        assert!(!VistaParams::for_width(320).obstacles.split_far);
        let pose = level_pose(0.0);
        let cand = |u: f64, v: f64, d: f64| attention::Candidate {
            pixel: (u, v),
            disparity: d,
            world: [0.0; 3],
            cells: 4,
            samples: 64,
            cov_uv: [[30.0, 0.0], [0.0, 30.0]],
            d_var: 0.01,
            intensity: 100.0,
        };
        let region = m(1, 400.0, 240.0, 20.0);
        let cands = [
            cand(405.0, 242.0, 6.5), // on the region's measurement (6 px): left out
            cand(200.0, 300.0, 10.0),
            cand(203.0, 301.0, 9.0), // on the previous candidate: left out
            // Inside the region's ellipse but at twice its disparity: an obstacle in
            // front of what the region measured, kept.
            cand(398.0, 238.0, 12.0),
        ];
        let out =
            candidate_measurements(std::slice::from_ref(&region), &cands, &geo, &pose, &params);
        assert_eq!(out.len(), 2, "{out:?}");
        assert_eq!(out[0].label, u32::MAX - 1);
        assert!(
            (out[0].range - 0.3 * 800.0 / 10.0).abs() < 0.5,
            "{}",
            out[0].range
        );
        assert_eq!(out[1].label, u32::MAX - 3);
        assert!((out[1].range - 0.3 * 800.0 / 12.0).abs() < 0.5);
    }

    fn level_pose(y: f64) -> CameraPose {
        CameraPose {
            position: [0.0, y, 5.0],
            heading_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    /// The extra fovea at a candidate: placed on the first candidate that projects off
    /// the main centre (nearer ones on the centre are skipped), only with `attend`, and
    /// not while the main fovea is re-centred on a confirmed collision track unless
    /// `attend_while_tracking`.
    #[test]
    fn attention_places_the_extra_fovea_on_a_candidate_off_the_main_centre() {
        let geo = StereoGeometry {
            f: 800.0,
            cx: 319.5,
            cy: 239.5,
            baseline: 0.3,
        };
        let mut params = VistaParams::for_width(640);
        let mut tracker = Tracker::new(params.tracker).unwrap();
        // Level flight north at 4 m/s: the velocity point is the image centre.
        let pose = level_pose(4.0);
        // On the centre (20 m ahead), then 2.5 m right of it 30 m ahead: 67 px off.
        let cands = [[0.0, 24.0, 5.0], [2.5, 34.0, 5.0]];
        let plan = focus_plan(640, 480, &geo, &pose, 1.0, &tracker, &params, &cands);
        assert!(plan.extra.is_none(), "attend is off by default");
        params.focus.attend = true;
        let plan = focus_plan(640, 480, &geo, &pose, 1.0, &tracker, &params, &cands);
        let (g, c) = plan
            .extra
            .expect("an extra fovea at the off-centre candidate");
        assert_eq!(plan.extra_source, FocusSource::Candidate);
        let u = 800.0 * 2.5 / 30.0 + 319.5 + 0.5;
        assert!(
            (c.0 - u).abs() <= 2.0 && (c.1 - 240.0).abs() <= 2.0,
            "{c:?} vs {u}"
        );
        assert_eq!(g.centre, Some(c));
        assert_eq!(
            plan.geometry.centre.map(|_| ()),
            None,
            "main fovea stays centred"
        );
        // Only the centred candidate: nothing to add.
        let plan = focus_plan(640, 480, &geo, &pose, 1.0, &tracker, &params, &cands[..1]);
        assert!(plan.extra.is_none());
        // A confirmed collision track off the centre: the main fovea is re-centred on
        // it and the candidate waits, unless attend_while_tracking.
        let m = crate::vista::obstacles::Ellipsoid {
            label: 1,
            centre: [-2.0, 24.0, 5.0],
            cov: [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]],
            axes: [0.5; 3],
            range: 20.0,
            disparity: 12.0,
            intensity: 100.0,
            image: [240.0, 240.0, 10.0, 10.0, 0.0],
        };
        for k in 0..3 {
            tracker
                .step(
                    1.0 + k as f64,
                    &level_pose(4.0),
                    std::slice::from_ref(&m),
                    &params.obstacles,
                )
                .unwrap();
        }
        assert!(tracker.hypotheses().count() == 1);
        let plan = focus_plan(640, 480, &geo, &pose, 4.0, &tracker, &params, &cands);
        assert_eq!(plan.source, FocusSource::Track);
        assert!(plan.extra.is_none(), "{plan:?}");
        params.focus.attend_while_tracking = true;
        let plan = focus_plan(640, 480, &geo, &pose, 4.0, &tracker, &params, &cands);
        assert_eq!(plan.source, FocusSource::Track);
        assert_eq!(plan.extra_source, FocusSource::Candidate);
    }
}
