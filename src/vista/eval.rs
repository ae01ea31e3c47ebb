//! Scoring VISTA's nearest collision obstacle against ground truth (SPEC 2.5), strictly.
//!
//! Ground truth is a list of obstacles per frame ([`TruthObstacle`]: centre, size, yaw
//! and kind, in the inertial frame), from vigil's simulator (`truth.json`, the target
//! panel) or from a generic truth file (`crate::vista::sim::sequence::read_truth_csv`).
//!
//! # Rules (each has a unit test below)
//! * **Visible centre.** An obstacle's reference point `p` is the centre of the part of
//!   its box that lies in the camera's field of view (the whole box when it is fully in
//!   view: then `p` is the paper's obstacle centre). An obstacle with no part in view is
//!   *not visible*. Its range is `r_k = |p − p_k|`, its bound `2·Δr(r_k)`.
//! * **Obstacles of several boxes.** Truth rows with the same id are the boxes of one
//!   obstacle (a sign's panel and the post that holds it). Each box is seen, matched and
//!   tested against the volume on its own; a report matched to any of them is that
//!   obstacle, and its error is measured to the nearest of the obstacle's visible boxes
//!   (`p`, `r_k` and the bound are that box's).
//! * **True nearest collision obstacle** (`target`): of the visible obstacles whose box
//!   reaches into the collision volume (any part), the one with the smallest range.
//! * **Match.** A reported obstacle is matched to the truth obstacle whose image box
//!   (the projection of its visible part, grown on each side by half its own extent
//!   along that image axis, at least 3 px)
//!   contains the projection of the reported centre; when several do, the one whose range
//!   is closest to the reported range.
//! * **Correct** (`is_target`): the reported nearest collision obstacle is matched to the
//!   true nearest collision obstacle.
//! * **Within**: correct *and* `e_k = |p − p̂_k| ≤ 2·Δr(r_k)`. A wrong obstacle is never
//!   within, however close its centre happens to be.
//! * **False alarm**: a frame with a reported nearest collision obstacle that is not the
//!   correct one (another obstacle, the background, anything on an obstacle-free frame).
//!   Frames before the first correct detection count too.
//! * **First detection**: the first frame whose nearest collision obstacle is correct.
//! * **Within fraction**: frames within / frames with a visible target from the first
//!   detection on (a frame whose target left the view is not counted either way; a frame
//!   whose target is visible but undetected counts as not within).

use crate::vista::obstacles::{CameraPose, StereoGeometry, Volume};
use nalgebra::Vector3;

/// One ground-truth obstacle in the inertial frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TruthObstacle {
    /// Obstacle id (as in [`EvalRow::target`] and [`FirstDetection::id`]).
    pub id: usize,
    /// Free text: `sign`, `pole`, `mast`, `tower`, `tree`, `wall`, `building`, …
    pub kind: String,
    /// Box centre (m).
    pub centre: [f64; 3],
    /// Box extent along its own x, y, z (m); z is vertical.
    pub size: [f64; 3],
    /// Rotation of the box about the vertical (degrees, counter-clockwise from east).
    pub yaw_deg: f64,
}

impl TruthObstacle {
    /// Points of the box on a grid of at most [`GRID_STEP`] spacing (corners included;
    /// at most 121 points per axis, about 40,000 in all).
    fn grid(&self) -> Vec<Vector3<f64>> {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        let mut n = [0usize; 3];
        for (i, ni) in n.iter_mut().enumerate() {
            *ni = ((self.size[i] / GRID_STEP).ceil() as usize + 1).clamp(2, 121);
        }
        while n[0] * n[1] * n[2] > 40_000 {
            for ni in n.iter_mut() {
                *ni = (*ni * 3 / 4).max(2);
            }
        }
        let mut out = Vec::with_capacity(n[0] * n[1] * n[2]);
        let step = |i: usize, n: usize| i as f64 / (n - 1) as f64 - 0.5;
        for i in 0..n[0] {
            for j in 0..n[1] {
                for k in 0..n[2] {
                    let lx = step(i, n[0]) * self.size[0];
                    let ly = step(j, n[1]) * self.size[1];
                    let lz = step(k, n[2]) * self.size[2];
                    out.push(Vector3::new(
                        self.centre[0] + c * lx - s * ly,
                        self.centre[1] + s * lx + c * ly,
                        self.centre[2] + lz,
                    ));
                }
            }
        }
        out
    }
}

/// What the scorer needs to know about the camera and the volume.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalContext {
    /// Stereo camera geometry (intrinsics and baseline) used to project the truth.
    pub geo: StereoGeometry,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// The collision volume, in the flight frame.
    pub collision: Volume,
}

/// An obstacle as seen in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SeenObstacle {
    /// Id of the truth obstacle.
    pub id: usize,
    /// Kind of the truth obstacle (free text).
    pub kind: String,
    /// Visible centre (world, m).
    pub centre: [f64; 3],
    /// Distance from the camera centre to the visible centre (m).
    pub range: f64,
    /// Image box of the visible part (u0, v0, u1, v1), pixels.
    pub bbox: [f64; 4],
    /// Some part of the box is inside the collision volume.
    pub collision: bool,
}

/// Grid spacing of the visible-centre and volume tests (m).
const GRID_STEP: f64 = 0.1;

/// The obstacles of a frame that are (at least partly) in view.
pub fn seen(
    obstacles: &[TruthObstacle],
    pose: &CameraPose,
    ctx: &EvalContext,
) -> Vec<SeenObstacle> {
    let (w, h) = (ctx.width as f64, ctx.height as f64);
    let mut out = Vec::new();
    for o in obstacles {
        let pts = o.grid();
        let collision = pts.iter().any(|p| {
            let (s, l, hh) = pose.flight_frame(p);
            ctx.collision.contains(s, l, hh)
        });
        let mut sum = Vector3::zeros();
        let mut n = 0usize;
        let mut bb = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in &pts {
            let pc = pose.world_to_cam(p);
            if let Some((u, v)) = ctx.geo.project(&pc) {
                if u >= -0.5 && u <= w - 0.5 && v >= -0.5 && v <= h - 0.5 {
                    sum += p;
                    n += 1;
                    bb[0] = bb[0].min(u);
                    bb[1] = bb[1].min(v);
                    bb[2] = bb[2].max(u);
                    bb[3] = bb[3].max(v);
                }
            }
        }
        if n == 0 {
            continue;
        }
        let c = sum / n as f64;
        out.push(SeenObstacle {
            id: o.id,
            kind: o.kind.clone(),
            centre: [c.x, c.y, c.z],
            range: (c - pose.centre()).norm(),
            bbox: bb,
            collision,
        });
    }
    out
}

/// How far (px, along u and v) beyond a seen box a reported centre still matches it:
/// `GROWTH` of the box's own extent along that axis, at least 3 px — a tall pole's or
/// post's box is not widened by its height.
fn match_margins(bbox: &[f64; 4]) -> (f64, f64) {
    let [u0, v0, u1, v1] = *bbox;
    ((GROWTH * (u1 - u0)).max(3.0), (GROWTH * (v1 - v0)).max(3.0))
}

/// Growth of a seen box for matching, as a fraction of its extent along each axis.
const GROWTH: f64 = 0.5;

/// The seen obstacle a reported centre belongs to (see the module docs), if any.
pub fn match_obstacle<'a>(
    seen: &'a [SeenObstacle],
    position: &[f64; 3],
    pose: &CameraPose,
    geo: &StereoGeometry,
) -> Option<&'a SeenObstacle> {
    let ph = Vector3::from(*position);
    let (u, v) = geo.project(&pose.world_to_cam(&ph))?;
    let r = (ph - pose.centre()).norm();
    seen.iter()
        .filter(|o| {
            let [u0, v0, u1, v1] = o.bbox;
            let (mu, mv) = match_margins(&o.bbox);
            u >= u0 - mu && u <= u1 + mu && v >= v0 - mv && v <= v1 + mv
        })
        .min_by(|a, b| (a.range - r).abs().total_cmp(&(b.range - r).abs()))
}

/// Evaluation of one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EvalRow {
    /// Frame index.
    pub frame: usize,
    /// Frame time (s).
    pub t: f64,
    /// Id of the true nearest collision obstacle (`None`: none visible this frame).
    pub target: Option<usize>,
    /// Its kind (empty without one).
    pub target_kind: String,
    /// r_k = |p − p_k| (m); NaN without a target.
    pub range: f64,
    /// A nearest collision obstacle was reported this frame.
    pub detected: bool,
    /// The truth obstacle the report was matched to.
    pub matched: Option<usize>,
    /// The report is the true nearest collision obstacle.
    pub is_target: bool,
    /// e_k = |p − p̂_k| (m); NaN unless `is_target`.
    pub error: f64,
    /// 2·Δr(r_k) (m); NaN without a target.
    pub bound: f64,
    /// `is_target` and `error ≤ bound`.
    pub within: bool,
    /// A report that is not the true nearest collision obstacle.
    pub false_alarm: bool,
}

/// Scores the nearest collision obstacle of one frame (its centre, world frame; `None`:
/// none reported) against the frame's truth.
pub fn evaluate_frame(
    frame: usize,
    t: f64,
    pose: &CameraPose,
    obstacles: &[TruthObstacle],
    nearest: Option<[f64; 3]>,
    ctx: &EvalContext,
) -> EvalRow {
    let seen = seen(obstacles, pose, ctx);
    let target = seen
        .iter()
        .filter(|o| o.collision)
        .min_by(|a, b| a.range.total_cmp(&b.range));
    let matched = nearest.and_then(|p| match_obstacle(&seen, &p, pose, &ctx.geo));
    let is_target = match (target, matched) {
        (Some(a), Some(b)) => a.id == b.id,
        _ => false,
    };
    let (mut range, mut bound) = match target {
        Some(o) => (o.range, 2.0 * ctx.geo.delta_r(o.range)),
        None => (f64::NAN, f64::NAN),
    };
    let mut error = f64::NAN;
    if let (Some(t), Some(n), true) = (target, nearest, is_target) {
        // The nearest of the target's visible boxes (one, unless the obstacle has parts).
        let d = |o: &SeenObstacle| (Vector3::from(o.centre) - Vector3::from(n)).norm();
        if let Some(o) = seen
            .iter()
            .filter(|o| o.id == t.id)
            .min_by(|a, b| d(a).total_cmp(&d(b)))
        {
            error = d(o);
            range = o.range;
            bound = 2.0 * ctx.geo.delta_r(o.range);
        }
    }
    EvalRow {
        frame,
        t,
        target: target.map(|o| o.id),
        target_kind: target.map(|o| o.kind.clone()).unwrap_or_default(),
        range,
        detected: nearest.is_some(),
        matched: matched.map(|o| o.id),
        is_target,
        error,
        bound,
        within: is_target && error <= bound,
        false_alarm: nearest.is_some() && !is_target,
    }
}

/// First correct detection of one truth obstacle.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FirstDetection {
    /// Id of the truth obstacle.
    pub id: usize,
    /// Kind of the truth obstacle (free text).
    pub kind: String,
    /// Frame of the first correct detection (`None`: never).
    pub frame: Option<usize>,
    /// Its range then (m); 0 when never detected.
    pub range: f64,
    /// Range when the obstacle first became the true nearest collision obstacle (m).
    pub first_target_range: f64,
}

/// Summary of an evaluated flight.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct FlightScore {
    /// Frames run.
    pub frames: usize,
    /// Frames with a true nearest collision obstacle in view.
    pub target_frames: usize,
    /// First frame whose nearest collision obstacle is the correct one.
    pub first_detection: Option<usize>,
    /// Range at the first detection (m); NaN when never.
    pub first_detection_range: f64,
    /// Frames with a visible target from the first detection on.
    pub after_first: usize,
    /// Of those, frames whose nearest collision obstacle is the true one.
    pub nearest_correct: usize,
    /// Of those, frames with e_k ≤ 2·Δr(r_k) (and the right obstacle).
    pub within_bound: usize,
    /// Frames with a reported nearest collision obstacle that is not the true one (all
    /// frames, obstacle-free ones included).
    pub false_alarms: usize,
    /// Of the false alarms, those on frames that had a true target (a wrong nearest
    /// obstacle rather than an alarm on empty space).
    pub wrong_nearest: usize,
    /// Per truth obstacle: the first correct detection.
    pub detections: Vec<FirstDetection>,
    /// Range of the frame closest to 50 ft (15.24 m), from the first detection on (m;
    /// NaN when none).
    pub range_50ft: f64,
    /// Error e_k at that frame (m; NaN when none).
    pub error_50ft: f64,
    /// Bound 2·Δr(r_k) at that frame (m; NaN when none).
    pub bound_50ft: f64,
    /// Mean error over the last quarter of the correct frames after first detection (m).
    pub mean_error_late: f64,
}

impl FlightScore {
    /// within_bound / after_first (0 when never detected but a target was in view; 1 on a
    /// flight that never had a target).
    pub fn within_fraction(&self) -> f64 {
        if self.target_frames == 0 {
            return 1.0;
        }
        if self.first_detection.is_none() {
            return 0.0;
        }
        self.within_bound as f64 / self.after_first.max(1) as f64
    }
}

/// Scores a flight from its per-frame rows ([`evaluate_frame`]); `frames` is the number
/// of frames run, `extra_alarms` alarms on frames that have no row.
pub fn score(rows: &[EvalRow], frames: usize, extra_alarms: usize) -> FlightScore {
    let mut s = FlightScore {
        frames,
        false_alarms: extra_alarms,
        first_detection_range: f64::NAN,
        range_50ft: f64::NAN,
        error_50ft: f64::NAN,
        bound_50ft: f64::NAN,
        mean_error_late: f64::NAN,
        ..FlightScore::default()
    };
    s.target_frames = rows.iter().filter(|r| r.target.is_some()).count();
    s.false_alarms += rows.iter().filter(|r| r.false_alarm).count();
    s.wrong_nearest = rows
        .iter()
        .filter(|r| r.false_alarm && r.target.is_some())
        .count();
    // Per obstacle first detections, in order of first appearance as a target.
    for r in rows {
        let Some(id) = r.target else { continue };
        if s.detections.iter().any(|d| d.id == id) {
            continue;
        }
        let first = rows.iter().find(|q| q.target == Some(id) && q.is_target);
        s.detections.push(FirstDetection {
            id,
            kind: r.target_kind.clone(),
            frame: first.map(|q| q.frame),
            range: first.map_or(0.0, |q| q.range),
            first_target_range: r.range,
        });
    }
    let first = rows.iter().position(|r| r.is_target);
    if let Some(f) = first {
        s.first_detection = Some(rows[f].frame);
        s.first_detection_range = rows[f].range;
        let after: Vec<&EvalRow> = rows[f..].iter().filter(|r| r.target.is_some()).collect();
        s.after_first = after.len();
        s.nearest_correct = after.iter().filter(|r| r.is_target).count();
        s.within_bound = after.iter().filter(|r| r.within).count();
        if let Some(r) = after
            .iter()
            .min_by(|a, b| (a.range - 15.24).abs().total_cmp(&(b.range - 15.24).abs()))
        {
            s.range_50ft = r.range;
            s.error_50ft = r.error;
            s.bound_50ft = r.bound;
        }
        let q = (after.len() / 4).max(1);
        let late: Vec<f64> = after[after.len() - q..]
            .iter()
            .filter(|r| r.error.is_finite())
            .map(|r| r.error)
            .collect();
        if !late.is_empty() {
            s.mean_error_late = late.iter().sum::<f64>() / late.len() as f64;
        }
    }
    s
}

/// Median and worst-10 % (the 10th percentile from below) of a sample; NaN when empty.
/// The worst 10 % value is the largest value such that at least 10 % of the sample is at
/// or below it (nearest rank).
pub fn median_and_p10(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let med = if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    };
    let rank = ((0.1 * n as f64).ceil() as usize).clamp(1, n);
    (med, s[rank - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(y: f64) -> CameraPose {
        CameraPose {
            position: [0.0, y, 5.0],
            heading_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    fn ctx() -> EvalContext {
        EvalContext {
            geo: StereoGeometry {
                f: 840.0,
                cx: 319.5,
                cy: 239.5,
                baseline: 0.3,
            },
            width: 640,
            height: 480,
            collision: crate::vista::obstacles::ObstacleParams::default().collision,
        }
    }

    fn obst(id: usize, kind: &str, c: [f64; 3], s: [f64; 3]) -> TruthObstacle {
        TruthObstacle {
            id,
            kind: kind.into(),
            centre: c,
            size: s,
            yaw_deg: 0.0,
        }
    }

    fn row(frame: usize, target: bool, detected: bool, ok: bool, e: f64, b: f64) -> EvalRow {
        EvalRow {
            frame,
            t: frame as f64,
            target: target.then_some(7),
            target_kind: if target { "sign".into() } else { String::new() },
            range: if target {
                40.0 - 6.2 * frame as f64
            } else {
                f64::NAN
            },
            detected,
            matched: ok.then_some(7),
            is_target: ok,
            error: if ok { e } else { f64::NAN },
            bound: b,
            within: ok && e <= b,
            false_alarm: detected && !ok,
        }
    }

    #[test]
    fn within_requires_the_correct_obstacle() {
        // The sign at 20 m straight ahead, a mast 2 m to its right and 1 m behind.
        let obs = [
            obst(1, "sign", [0.0, 20.0, 5.5], [1.0, 0.02, 0.75]),
            obst(2, "mast", [2.0, 21.0, 6.0], [0.3, 0.3, 12.0]),
        ];
        let c = ctx();
        // Reported on the mast, 2.06 m from the sign's centre, under 2Δr(20 m) = 3.17 m:
        // close, but the wrong obstacle: not within, a false alarm.
        let r = evaluate_frame(0, 0.0, &pose(0.0), &obs, Some([2.0, 20.5, 5.5]), &c);
        assert_eq!(r.target, Some(1));
        assert_eq!(r.matched, Some(2));
        assert!(!r.is_target && !r.within && r.false_alarm, "{r:?}");
        // On the sign, 0.5 m short: correct and within.
        let r = evaluate_frame(0, 0.0, &pose(0.0), &obs, Some([0.0, 19.5, 5.5]), &c);
        assert!(r.is_target && r.within && !r.false_alarm, "{r:?}");
        assert!((r.error - 0.5).abs() < 1e-9);
        // On the sign but 4 m off in range: correct, not within.
        let r = evaluate_frame(0, 0.0, &pose(0.0), &obs, Some([0.0, 16.0, 5.5]), &c);
        assert!(r.is_target && !r.within && !r.false_alarm, "{r:?}");
        // On empty sky: a false alarm.
        let r = evaluate_frame(0, 0.0, &pose(0.0), &obs, Some([-5.0, 20.0, 8.0]), &c);
        assert!(r.matched.is_none() && r.false_alarm);
        // Nothing reported: no alarm, not within.
        let r = evaluate_frame(0, 0.0, &pose(0.0), &obs, None, &c);
        assert!(!r.detected && !r.within && !r.false_alarm && r.error.is_nan());
    }

    #[test]
    fn an_obstacle_of_two_boxes_is_one_obstacle() {
        // A sign at 20 m: its panel 1.5 m above the flight line and the 10 cm post under
        // it, one obstacle (id 1); a wall 6 m behind it (id 2).
        let obs = [
            obst(1, "sign", [0.0, 20.0, 6.5], [1.2, 0.04, 0.8]),
            obst(1, "sign", [0.0, 20.06, 3.45], [0.1, 0.1, 6.9]),
            obst(2, "wall", [0.0, 26.0, 2.0], [8.0, 0.3, 4.0]),
        ];
        let c = ctx();
        let p = pose(0.0);
        // The post's visible centre: the part of it in view.
        let post = seen(&obs, &p, &c)
            .into_iter()
            .find(|o| o.id == 1 && o.bbox[3] - o.bbox[1] > 100.0)
            .unwrap();
        // A report on the post, 2.7 m below the panel: the sign, measured to the post.
        let on_post = [post.centre[0], post.centre[1] - 0.3, post.centre[2]];
        let r = evaluate_frame(0, 0.0, &p, &obs, Some(on_post), &c);
        assert_eq!((r.target, r.matched), (Some(1), Some(1)));
        assert!(r.is_target && r.within && !r.false_alarm, "{r:?}");
        assert!((r.error - 0.3).abs() < 1e-9, "{r:?}");
        assert!((r.range - post.range).abs() < 1e-9);
        // A report on the panel: the sign, measured to the panel.
        let r = evaluate_frame(0, 0.0, &p, &obs, Some([0.0, 19.6, 6.5]), &c);
        assert!(r.is_target && r.within, "{r:?}");
        assert!((r.error - 0.4).abs() < 1e-9, "{r:?}");
        // The wall behind is still another obstacle.
        let r = evaluate_frame(0, 0.0, &p, &obs, Some([3.0, 26.0, 2.0]), &c);
        assert_eq!(r.matched, Some(2));
        assert!(!r.is_target && r.false_alarm);
        // On the post's line of sight but 5 m short of it: the sign, not within.
        let short = [post.centre[0], post.centre[1] - 5.0, post.centre[2]];
        let r = evaluate_frame(0, 0.0, &p, &obs, Some(short), &c);
        assert!(r.is_target && !r.within, "{r:?}");
    }

    #[test]
    fn target_is_the_nearest_visible_obstacle_in_the_volume() {
        let c = ctx();
        let obs = [
            // 10 m to the side: outside the 3 m half-width.
            obst(1, "tree", [10.0, 15.0, 4.0], [3.0, 3.0, 8.0]),
            obst(2, "sign", [0.0, 30.0, 5.0], [1.0, 0.02, 0.75]),
            obst(3, "wall", [0.5, 25.0, 2.0], [6.0, 0.3, 4.0]),
        ];
        let r = evaluate_frame(0, 0.0, &pose(0.0), &obs, None, &c);
        assert_eq!(r.target, Some(3));
        assert_eq!(r.target_kind, "wall");
        // A mast standing on the ground 2.5 m to the side, 20 m tall: its centre (10 m)
        // is 5 m above the camera, outside the ±3 m volume, but the mast crosses the
        // flight altitude, so it is a collision obstacle.
        let mast = [obst(4, "mast", [2.5, 20.0, 10.0], [0.3, 0.3, 20.0])];
        let r = evaluate_frame(0, 0.0, &pose(0.0), &mast, None, &c);
        assert_eq!(r.target, Some(4));
        // Behind the camera: not visible, no target.
        let r = evaluate_frame(0, 0.0, &pose(30.0), &mast, None, &c);
        assert_eq!(r.target, None);
        assert!(r.range.is_nan());
    }

    #[test]
    fn visible_centre_of_a_partly_visible_obstacle() {
        let c = ctx();
        // A 12 m mast straight ahead at 8 m: the view covers z ≈ 5 ± 2.3 m.
        let mast = [obst(1, "mast", [0.0, 8.0, 6.0], [0.3, 0.3, 12.0])];
        let s = seen(&mast, &pose(0.0), &c);
        assert_eq!(s.len(), 1);
        let z = s[0].centre[2];
        assert!((z - 5.0).abs() < 0.1, "visible centre at {z}");
        // Fully in view at 60 m: the box centre itself.
        let s = seen(&mast, &pose(-52.0), &c);
        assert!((s[0].centre[2] - 6.0).abs() < 1e-9);
        assert!((s[0].range - (60f64.powi(2) + 1.0).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn first_detection_is_the_first_correct_nearest_obstacle() {
        let rows = vec![
            row(0, true, false, false, 0.0, 20.0),
            // A wrong obstacle first: not the first detection, a false alarm.
            row(1, true, true, false, 0.0, 15.0),
            row(2, true, true, true, 9.0, 10.0),
            row(3, true, true, true, 6.0, 5.0),
            row(4, true, true, true, 1.0, 3.6),
            row(5, true, false, false, 0.0, 3.0),
        ];
        let s = score(&rows, 6, 0);
        assert_eq!(s.first_detection, Some(2));
        assert!((s.first_detection_range - (40.0 - 12.4)).abs() < 1e-9);
        assert_eq!(s.after_first, 4);
        assert_eq!(s.nearest_correct, 3);
        assert_eq!(s.within_bound, 2);
        assert_eq!(s.false_alarms, 1);
        assert_eq!(s.wrong_nearest, 1);
        assert!((s.within_fraction() - 0.5).abs() < 1e-12);
        assert_eq!(s.detections.len(), 1);
        assert_eq!(s.detections[0].frame, Some(2));
        // Frame 4 (15.2 m) is the closest to 50 ft.
        assert_eq!(s.error_50ft, 1.0);
    }

    #[test]
    fn wrong_nearest_counts_as_false_alarm() {
        // Every frame has a target; the report is always another obstacle.
        let rows: Vec<EvalRow> = (0..4)
            .map(|k| row(k, true, true, false, 0.0, 5.0))
            .collect();
        let s = score(&rows, 4, 0);
        assert_eq!(s.first_detection, None);
        assert_eq!(s.false_alarms, 4);
        assert_eq!(s.wrong_nearest, 4);
        assert_eq!(s.within_fraction(), 0.0);
        assert_eq!(s.detections[0].range, 0.0);
        // Obstacle-free frames: every report is an alarm, not a wrong nearest obstacle.
        let rows: Vec<EvalRow> = (0..3)
            .map(|k| row(k, false, k == 1, false, 0.0, 5.0))
            .collect();
        let s = score(&rows, 3, 0);
        assert_eq!(
            (s.false_alarms, s.wrong_nearest, s.target_frames),
            (1, 0, 0)
        );
        assert_eq!(s.within_fraction(), 1.0);
    }

    #[test]
    fn frames_without_a_visible_target_are_not_counted() {
        let rows = vec![
            row(0, true, true, true, 0.1, 1.0),
            row(1, false, false, false, 0.0, 1.0),
            row(2, true, true, true, 0.1, 1.0),
        ];
        let s = score(&rows, 3, 0);
        assert_eq!((s.after_first, s.within_bound), (2, 2));
    }

    #[test]
    fn percentiles() {
        let v: Vec<f64> = (1..=20).map(|i| i as f64).collect();
        assert_eq!(median_and_p10(&v), (10.5, 2.0));
        assert_eq!(median_and_p10(&[3.0]), (3.0, 3.0));
        assert!(median_and_p10(&[]).0.is_nan());
    }
}
