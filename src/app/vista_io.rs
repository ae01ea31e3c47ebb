//! Batch I/O of the VISTA pipeline (app layer): the sequence-folder runner behind
//! `vigil vista run` ([`run_sequence`], [`run_opened`]: reads the folder of
//! [`crate::vista::sim::sequence`], writes the per-frame obstacle CSV, `frames.csv` and the
//! figure-7 panels), the panels and the evaluation plot, and the scoring against the
//! simulator's truth ([`evaluate`], `eval.csv`). [`crate::pipeline::vista`] holds the
//! per-frame stage order and scratch only.

use crate::draw::Canvas;
use crate::gpu::Exec;
use crate::image::Gray8;
use crate::pipeline::vista::{FrameOutput, StageTiming, VistaError, VistaParams, VistaPipeline};
use crate::vista::eval::{evaluate_frame, EvalContext};
use crate::vista::fovea::LogPolarTables;
use crate::vista::obstacles::{CameraPose, ObstacleParams, StereoGeometry};
use crate::vista::sim::sequence::{sim_truth_obstacles, Sequence};
use crate::vista::sim::{FrameTruth, SimError};
use crate::vista::tracker::{ObstacleReport, Tracker};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

pub use crate::vista::eval::{score, EvalRow, FlightScore};

/// Errors of a batch run: the pipeline's, the sequence's, and those of the output files.
/// Each message is the underlying one, unchanged.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VistaRunError {
    /// A stage of the pipeline failed.
    #[error(transparent)]
    Pipeline(#[from] VistaError),
    /// Reading the sequence (calibration, poses, ground truth) failed.
    #[error(transparent)]
    Sequence(#[from] SimError),
    /// Reading or writing an image failed.
    #[error(transparent)]
    Image(#[from] crate::error::ImageError),
    /// Writing an output file failed.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error's message.
        reason: String,
    },
}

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
    /// Frames in the run (the sequence, capped by `max_frames`).
    pub frames: usize,
    /// The stereo matcher's backend, as named by it.
    pub backend: String,
    /// Mean stage times (ms), the first (warm-up) frame left out when there are more.
    pub timing: StageTiming,
    /// Mean number of regions k per processed frame.
    pub mean_k: f64,
    /// Evaluation rows (empty without ground truth).
    pub rows: Vec<EvalRow>,
    /// The flight's score (`None` without ground truth).
    pub score: Option<FlightScore>,
    /// Frames with a nearest collision obstacle.
    pub alarm_frames: usize,
    /// Frames with an extra fovea (`--focus extra`).
    pub extra_fovea_frames: usize,
    /// Measurements from the disparity's candidate obstacles, over the run (at 640 px and
    /// wider; `frames.csv` column `candidates`).
    pub candidate_measurements: usize,
    /// Tracks destroyed by the free-space test over the run (at 640 px and wider;
    /// `frames.csv` column `seen_through`; `vista::tracker`, "Free space").
    pub seen_through_tracks: usize,
    /// Frames whose nearest collision obstacle was withheld because a nearer unconfirmed
    /// track was measured (`frames.csv` column `nearest_withheld`; `vista::tracker`,
    /// "Nearest withheld").
    pub nearest_withheld_frames: usize,
    /// Frames on which a nearer report became a collision obstacle by its visible extent
    /// (`frames.csv` column `nearest_by_extent`, the count per frame; `vista::tracker`,
    /// "Nearest by visible extent").
    pub nearest_by_extent_frames: usize,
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
    /// Frame index in the sequence.
    pub frame: usize,
    /// Why it could not be read.
    pub reason: String,
}

fn io(path: &Path, e: impl std::fmt::Display) -> VistaRunError {
    VistaRunError::Io {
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
pub fn plot_eval(rows: &[EvalRow], title: &str) -> Result<Canvas, crate::error::ImageError> {
    let first = rows.iter().position(|r| r.is_target).unwrap_or(rows.len());
    let rs: Vec<&EvalRow> = rows[first..]
        .iter()
        .filter(|r| r.bound.is_finite())
        .collect();
    let (x0, x1) = match (rs.first(), rs.last()) {
        (Some(a), Some(b)) => (a.frame as f64, (b.frame as f64).max(a.frame as f64 + 1.0)),
        _ => (0.0, 1.0),
    };
    let ymax = rs
        .iter()
        .flat_map(|r| [r.bound, if r.error.is_finite() { r.error } else { 0.0 }])
        .fold(1.0, f64::max)
        * 1.05;
    let title = if rs.is_empty() {
        format!("{title} (no detections)")
    } else {
        title.to_string()
    };
    let mut p = crate::chart::Panel::new(&title, "frame", "range error (m)", (x0, x1), (0.0, ymax));
    let bound = rs.iter().map(|r| (r.frame as f64, r.bound)).collect();
    p.marks.push(crate::chart::Mark::line(
        bound,
        crate::draw::RED,
        "2·Δr(r_k)",
    ));
    // NaN breaks the error line on frames without a detection
    let err: Vec<(f64, f64)> = rs.iter().map(|r| (r.frame as f64, r.error)).collect();
    p.marks.push(crate::chart::Mark::Dots {
        points: err.clone(),
        color: crate::draw::BLUE,
        radius: 2,
        label: None,
    });
    p.marks
        .push(crate::chart::Mark::line(err, crate::draw::BLUE, "e_k"));
    p.legend = crate::chart::LegendPosition::UpperLeft;
    crate::chart::Figure {
        width: 640,
        height: 400,
        panels: vec![p],
    }
    .to_canvas()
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
) -> Result<RunResult, VistaRunError> {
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
) -> Result<RunResult, VistaRunError> {
    run_opened_with(exec, seq, out, params, opts, progress, |_, _| Ok(()))
}

/// [`run_opened`], also handing each processed frame's output to `on_frame` (frame index,
/// output), e.g. to write it into a robot log ([`crate::mcap::foxglove`]); an error from it
/// stops the run.
///
/// Frames are pipelined: a reader thread decodes frame `k + 1` (and `k + 2`) while frame
/// `k` runs; the frames are processed, written and handed on in order.
pub fn run_opened_with(
    exec: &Exec,
    seq: &Sequence,
    out: &Path,
    params: &VistaParams,
    opts: &RunOptions,
    mut progress: impl FnMut(usize, usize),
    mut on_frame: impl FnMut(usize, &FrameOutput) -> Result<(), VistaRunError>,
) -> Result<RunResult, VistaRunError> {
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
    let mut tracker = Tracker::new(params.tracker).map_err(VistaError::from)?;
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    let mut st = RunState::new();
    let d_max = params.sad.num_disp as f32;
    for_each_pair(seq, n, |k, pair| {
        let (t, pose) = seq.poses[k];
        let truth = seq.ground_truth.as_ref().map(|g| &g[k]);
        let (l, r) = match pair {
            Ok(p) => p,
            Err(e) => {
                st.skip(k, e.to_string());
                if let Some(g) = truth {
                    st.rows.push(evaluate_frame(k, t, &pose, g, None, &ctx));
                }
                progress(k, n);
                return Ok(());
            }
        };
        let fo = pipe.process(&l, &r, &geo, &pose, t, params, &mut tracker)?;
        on_frame(k, &fo)?;
        st.frame(k, &fo);
        if let Some(g) = truth {
            let near = fo.nearest().map(|o| o.position);
            st.rows.push(evaluate_frame(k, t, &pose, g, near, &ctx));
        }
        if opts.panel_every > 0 && (k % opts.panel_every == 0 || k + 1 == n) {
            if let Some(tables) = pipe.tables() {
                let panel = figure7_panel(fo.left(&l), &fo, &tables, &pose, &geo, d_max);
                panel.save_png(&out.join(format!("fig7_{k:06}.png")))?;
            }
        }
        progress(k, n);
        Ok(())
    })?;
    st.finish(seq, out, n, pipe.backend(), params.sad.num_disp)
}

/// Calls `f` on the pairs of frames `0..n` in order, while a reader thread decodes the
/// next two ahead (`VIGIL_PREFETCH=0`: no reader thread, each pair decoded in turn, for
/// comparison). Stops at the first error from `f`.
fn for_each_pair(
    seq: &Sequence,
    n: usize,
    mut f: impl FnMut(usize, Result<(Gray8, Gray8), SimError>) -> Result<(), VistaRunError>,
) -> Result<(), VistaRunError> {
    if std::env::var("VIGIL_PREFETCH").is_ok_and(|v| v == "0") {
        return (0..n).try_for_each(|k| f(k, seq.pair(k)));
    }
    std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel(2);
        scope.spawn(move || {
            for k in 0..n {
                if tx.send((k, seq.pair(k))).is_err() {
                    return; // the consumer stopped
                }
            }
        });
        for (k, pair) in rx {
            f(k, pair)?;
        }
        Ok(())
    })
}

/// What [`run_opened_with`] accumulates over a run.
struct RunState {
    csv: String,
    frames_csv: String,
    rows: Vec<EvalRow>,
    timing: StageTiming,
    first_timing: StageTiming,
    timed: usize,
    processed: usize,
    k_sum: usize,
    alarms: usize,
    /// Frames with an extra fovea.
    extra_frames: usize,
    /// Candidate measurements.
    candidates: usize,
    /// Tracks the free-space test destroyed.
    seen_through: usize,
    /// Frames whose nearest was withheld.
    withheld: usize,
    by_extent: usize,
    skipped: Vec<SkippedFrame>,
}

/// Header of `frames.csv`.
const FRAMES_CSV_HEADER: &str = "frame,k,regions_measured,obstacles,collision,stereo_ms,fovea_ms,graph_ms,partition_ms,obstacles_ms,tracking_ms,total_ms,extra_fovea,extra_ms,candidates,seen_through,nearest_withheld,nearest_by_extent,skipped";

impl RunState {
    fn new() -> Self {
        Self {
            csv: format!("{OBSTACLE_CSV_HEADER}\n"),
            frames_csv: format!("{FRAMES_CSV_HEADER}\n"),
            rows: Vec::new(),
            timing: StageTiming::default(),
            first_timing: StageTiming::default(),
            timed: 0,
            processed: 0,
            k_sum: 0,
            alarms: 0,
            extra_frames: 0,
            candidates: 0,
            seen_through: 0,
            withheld: 0,
            by_extent: 0,
            skipped: Vec::new(),
        }
    }

    /// Frame `k` could not be read.
    fn skip(&mut self, k: usize, reason: String) {
        self.skipped.push(SkippedFrame { frame: k, reason });
        // every column but the frame's empty, `skipped` = 1 (the header is the one list)
        let empty = ",".repeat(FRAMES_CSV_HEADER.matches(',').count());
        self.frames_csv.push_str(&format!("{k}{empty}1\n"));
    }

    /// Frame `k` was processed.
    fn frame(&mut self, k: usize, fo: &FrameOutput) {
        self.csv.push_str(&obstacle_csv_rows(k, &fo.obstacles));
        let tm = fo.timing;
        self.frames_csv.push_str(&format!(
            "{k},{},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{:.3},{},{},{},{},0\n",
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
            tm.total,
            fo.extra.is_some() as u8,
            tm.extra,
            fo.candidate_measurements,
            fo.seen_through.len(),
            fo.nearest_withheld.is_some() as u8,
            fo.nearest_by_extent
        ));
        self.extra_frames += fo.extra.is_some() as usize;
        self.candidates += fo.candidate_measurements;
        self.seen_through += fo.seen_through.len();
        self.withheld += fo.nearest_withheld.is_some() as usize;
        self.by_extent += (fo.nearest_by_extent > 0) as usize;
        // The first processed frame pays for shader compilation and table uploads: the
        // mean stage times leave it out (unless it is the only one).
        if self.processed > 0 {
            self.timing.add(&tm);
            self.timed += 1;
        } else {
            self.first_timing = tm;
        }
        self.processed += 1;
        self.k_sum += fo.k;
        if fo.nearest().is_some() {
            self.alarms += 1;
        }
    }

    /// Writes `obstacles.csv`, `frames.csv` and, with ground truth, `eval.csv` and
    /// `eval.png`; returns the run's result.
    fn finish(
        mut self,
        seq: &Sequence,
        out: &Path,
        n: usize,
        backend: String,
        disparities: u32,
    ) -> Result<RunResult, VistaRunError> {
        write_text(out, "obstacles.csv", &self.csv)?;
        write_text(out, "frames.csv", &self.frames_csv)?;
        let timing = if self.timed > 0 {
            self.timing.scale(1.0 / self.timed as f64);
            self.timing
        } else {
            self.first_timing
        };
        let score = match seq.ground_truth {
            Some(_) => Some(write_eval(out, &self.rows, &self.skipped, n)?),
            None => None,
        };
        Ok(RunResult {
            frames: n,
            backend,
            timing,
            mean_k: self.k_sum as f64 / self.processed.max(1) as f64,
            rows: self.rows,
            score,
            alarm_frames: self.alarms,
            extra_fovea_frames: self.extra_frames,
            candidate_measurements: self.candidates,
            seen_through_tracks: self.seen_through,
            nearest_withheld_frames: self.withheld,
            nearest_by_extent_frames: self.by_extent,
            skipped: self.skipped,
            disparities,
            truth_path: seq.truth_path.clone(),
        })
    }
}

fn write_text(out: &Path, name: &str, text: &str) -> Result<(), VistaRunError> {
    let p = out.join(name);
    crate::output::write_bytes(&p, text.as_bytes())
        .map_err(|e| io(&p, format!("cannot write: {}", e.reason())))
}

/// Writes `eval.csv` and `eval.png` for the evaluation rows of a run of `n` frames.
fn write_eval(
    out: &Path,
    rows: &[EvalRow],
    skipped: &[SkippedFrame],
    n: usize,
) -> Result<FlightScore, VistaRunError> {
    let mut e = format!("{EVAL_CSV_HEADER}\n");
    let opt = |v: Option<usize>| v.map_or(String::new(), |v| v.to_string());
    for r in rows {
        let sk = skipped.iter().any(|s| s.frame == r.frame);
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
    write_text(out, "eval.csv", &e)?;
    let sc = score(rows, n, 0);
    let kind = rows
        .iter()
        .find(|r| r.target.is_some())
        .map_or("obstacle-free".to_string(), |r| r.target_kind.clone());
    let title = format!(
        "{kind} flight: {}/{} frames within 2·Δr",
        sc.within_bound, sc.after_first
    );
    plot_eval(rows, &title)?.save_png(&out.join("eval.png"))?;
    Ok(sc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A skipped frame's `frames.csv` row has every column of the header, all empty but
    /// the frame and `skipped` = 1.
    #[test]
    fn a_skipped_frame_row_has_every_column() {
        let mut st = RunState::new();
        st.skip(3, "missing".into());
        let header: Vec<&str> = FRAMES_CSV_HEADER.split(',').collect();
        let row: Vec<&str> = st.frames_csv.lines().last().unwrap().split(',').collect();
        assert_eq!(row.len(), header.len(), "{row:?}");
        assert_eq!(row[0], "3");
        assert_eq!(*row.last().unwrap(), "1");
        assert_eq!(*header.last().unwrap(), "skipped");
        assert!(row[1..row.len() - 1].iter().all(|c| c.is_empty()));
        assert_eq!(st.skipped.len(), 1);
    }
}
