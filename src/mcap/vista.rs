//! A stereo log as a VISTA [`Sequence`]: the left and right image topics paired by stamp,
//! the poses from an odometry topic (or a pose file), the calibration from the camera info
//! topics (or a calibration file). The result is the same in-memory sequence the folder
//! form opens, so `vigil vista run --mcap` runs the one pipeline.

use super::read::{seconds, McapError, McapFile, Msg, StampSource, TopicInfo};
use super::ros::{self, CalibSource, CameraInfo, CompressedImage, Image, Kind, OdomFrame};
use crate::image::Gray8;
use crate::stereo::Calibration;
use crate::vista::obstacles::CameraPose;
use crate::vista::sim::sequence::{
    read_calib, read_poses_with, read_truth, read_truth_csv, rectified_geometry,
    sim_truth_obstacles, PoseConvention, Sequence,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Default `--stamp-tolerance`: 5 ms (a fifth of a frame at 40 Hz).
pub(crate) const DEFAULT_TOLERANCE_NS: i64 = 5_000_000;

/// What to read from the log.
#[derive(Clone, Debug)]
pub struct VistaSource {
    /// The MCAP file.
    pub mcap: PathBuf,
    /// The left image topic.
    pub left_topic: String,
    /// The right image topic.
    pub right_topic: String,
    /// `nav_msgs/msg/Odometry` of the left camera; else `poses`.
    pub odom_topic: Option<String>,
    /// A `poses.csv` (one row per stereo pair, in stamp order) instead of odometry.
    pub poses: Option<PathBuf>,
    /// Camera info topics; default the `camera_info` topic beside each image topic.
    pub left_info_topic: Option<String>,
    /// The right camera info topic (see `left_info_topic`).
    pub right_info_topic: Option<String>,
    /// A calibration file instead of the camera info topics.
    pub calib: Option<PathBuf>,
    /// How to read the camera infos: rectified (`P` only), raw (`K`, `D`, `R`, `P`) or auto.
    pub calib_source: CalibSource,
    /// Ground truth: a generic `truth_obstacles.csv` or the simulator's `truth.json`.
    pub truth: Option<PathBuf>,
    /// Largest left/right stamp difference of a pair, and largest distance from a frame to
    /// the odometry when it is outside the odometry's span (ns).
    pub tolerance_ns: i64,
    /// How the odometry orientation relates to the camera.
    pub odom_frame: OdomFrame,
    /// Which timestamp orders and pairs the images.
    pub stamps: StampSource,
    /// Frame times in seconds since the epoch (default: since the first pair).
    pub absolute_time: bool,
}

impl VistaSource {
    /// Reads the pair `left`/`right` of `mcap` with the defaults: header stamps, a 5 ms tolerance,
    /// calibration from the camera info topics.
    pub fn new(mcap: &Path, left: &str, right: &str) -> Self {
        Self {
            mcap: mcap.to_path_buf(),
            left_topic: left.into(),
            right_topic: right.into(),
            odom_topic: None,
            poses: None,
            left_info_topic: None,
            right_info_topic: None,
            calib: None,
            calib_source: CalibSource::Auto,
            truth: None,
            tolerance_ns: DEFAULT_TOLERANCE_NS,
            odom_frame: OdomFrame::Body,
            stamps: StampSource::Header,
            absolute_time: false,
        }
    }
}

/// How the log turned into frames.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PairReport {
    /// Messages on the left topic.
    pub left_messages: usize,
    /// Messages on the right topic.
    pub right_messages: usize,
    /// Stereo pairs that became frames.
    pub frames: usize,
    /// Stamps (ns) of left / right images without a partner within the tolerance.
    pub unmatched_left: Vec<i64>,
    /// Right stamps (ns) without a partner within the tolerance.
    pub unmatched_right: Vec<i64>,
    /// Left stamps (ns) of pairs dropped because no pose covers them.
    pub no_pose: Vec<i64>,
    /// Largest |left − right| stamp difference of a frame (ns).
    pub max_pair_dt_ns: i64,
    /// Messages on the odometry topic.
    pub odometry_messages: usize,
    /// Frames whose pose was interpolated between two odometry messages (the others fell
    /// on an odometry stamp, or within the tolerance outside the span).
    pub interpolated_poses: usize,
    /// Where the calibration came from (file, or the camera info topics).
    pub calib_from: String,
    /// Image pixels that could not be decoded (the frame is skipped by the run).
    pub undecodable_images: usize,
}

/// A log opened as a sequence.
#[derive(Clone, Debug)]
pub struct VistaLog {
    /// The frames, with their image pairs held in memory.
    pub sequence: Sequence,
    /// How the log turned into frames.
    pub report: PairReport,
    /// Left stamp of each frame (ns).
    pub stamps_ns: Vec<i64>,
    /// The odometry's `header.frame_id` (the world frame), `world` without odometry.
    pub world_frame: String,
    /// The left image's `header.frame_id`.
    pub camera_frame: String,
}

/// One decoded image message.
struct ImageMsg {
    stamp: i64,
    index: usize,
    frame_id: String,
    image: Result<Gray8, String>,
}

/// Decodes an image message (Image or CompressedImage). A CDR error, or an encoding /
/// format vigil does not read, is an error of the run; bad pixel data only fails the frame.
pub(crate) fn decode_image(
    f: &McapFile,
    topic: &str,
    kind: Kind,
    m: &Msg,
    stamps: StampSource,
) -> Result<(i64, String, Result<Gray8, String>), McapError> {
    let (h, img) = match kind {
        Kind::Image => {
            let im = Image::decode(m.data).map_err(|e| f.msg_error(topic, m, e))?;
            (im.header.clone(), im.to_gray())
        }
        _ => {
            let im = CompressedImage::decode(m.data).map_err(|e| f.msg_error(topic, m, e))?;
            (im.header.clone(), im.to_gray())
        }
    };
    let img = match img {
        Ok(g) => Ok(g),
        Err(e) if e.field == "encoding" || e.field == "format" => {
            return Err(f.msg_error(topic, m, format!("field {}: {}", e.field, e.reason)))
        }
        Err(e) => Err(f
            .msg_error(topic, m, format!("field {}: {}", e.field, e.reason))
            .to_string()),
    };
    Ok((stamps.pick(h.stamp_ns, m.log_time), h.frame_id, img))
}

/// The `camera_info` topic beside an image topic (`/cam/left/image_raw` →
/// `/cam/left/camera_info`), when the file has it as a CameraInfo topic.
fn sibling_info(topics: &[TopicInfo], image_topic: &str) -> Option<String> {
    let parent = image_topic.rsplit_once('/').map_or("", |(p, _)| p);
    let cand = format!("{parent}/camera_info");
    topics
        .iter()
        .find(|t| t.topic == cand && t.kind() == Some(Kind::CameraInfo))
        .map(|t| t.topic.clone())
}

/// Pairs left and right stamps: every pair within `tol`, closest first, each image used
/// once. Returns (left index, right index) sorted by left stamp.
pub(crate) fn pair_stamps(left: &[i64], right: &[i64], tol: i64) -> Vec<(usize, usize)> {
    let mut rs: Vec<(i64, usize)> = right.iter().copied().zip(0..).collect();
    rs.sort();
    let mut cand: Vec<(i64, usize, usize)> = Vec::new();
    for (i, &s) in left.iter().enumerate() {
        let lo = rs.partition_point(|&(r, _)| r < s.saturating_sub(tol));
        for &(r, j) in rs[lo..]
            .iter()
            .take_while(|&&(r, _)| r <= s.saturating_add(tol))
        {
            cand.push(((r - s).abs(), i, j));
        }
    }
    cand.sort();
    let mut used_l = vec![false; left.len()];
    let mut used_r = vec![false; right.len()];
    let mut pairs = Vec::new();
    for (_, i, j) in cand {
        if !used_l[i] && !used_r[j] {
            used_l[i] = true;
            used_r[j] = true;
            pairs.push((i, j));
        }
    }
    pairs.sort_by_key(|&(i, j)| (left[i], i, j));
    pairs
}

/// The pose at stamp `s` from odometry `(stamp, position, quaternion xyzw)` sorted by
/// stamp: the message itself on its stamp, linear / spherical interpolation between two,
/// the end message within `tol` outside the span, else `None`. The flag says whether it
/// interpolated.
pub fn pose_at(
    odom: &[(i64, [f64; 3], [f64; 4])],
    s: i64,
    tol: i64,
) -> Option<([f64; 3], [f64; 4], bool)> {
    let first = odom.first()?;
    let last = odom.last()?;
    if s < first.0 {
        return (first.0 - s <= tol).then_some((first.1, first.2, false));
    }
    if s > last.0 {
        return (s - last.0 <= tol).then_some((last.1, last.2, false));
    }
    let k = odom.partition_point(|o| o.0 < s);
    let b = &odom[k];
    if b.0 == s {
        return Some((b.1, b.2, false));
    }
    let a = &odom[k - 1];
    let u = (s - a.0) as f64 / (b.0 - a.0) as f64;
    let p = [0, 1, 2].map(|i| a.1[i] + u * (b.1[i] - a.1[i]));
    let q = |v: [f64; 4]| {
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[3], v[0], v[1], v[2]))
    };
    let (qa, qb) = (q(a.2), q(b.2));
    let qi = qa.try_slerp(&qb, u, 1e-9).unwrap_or(qa);
    Some((p, [qi.i, qi.j, qi.k, qi.w], true))
}

/// Reads the log into a VISTA sequence. Errors name the file, the topic, the message and
/// the field.
#[allow(clippy::type_complexity)]
/// The image, odometry and camera-info topics of a VISTA log, checked: the left and right
/// image kinds and the (left, right) camera-info topics (`None` with a calibration file).
fn check_topics(
    f: &McapFile,
    topics: &[TopicInfo],
    src: &VistaSource,
) -> Result<(Kind, Kind, Option<(String, String)>), McapError> {
    let input = |what: &str, reason: String| McapError::Input {
        path: f.path.clone(),
        what: what.into(),
        reason,
    };
    let img_kinds = [Kind::Image, Kind::CompressedImage];
    let lk = f.require(topics, &src.left_topic, "--left-topic", &img_kinds)?;
    let rk = f.require(topics, &src.right_topic, "--right-topic", &img_kinds)?;
    if src.left_topic == src.right_topic {
        return Err(McapError::Topic {
            path: f.path.clone(),
            topic: src.left_topic.clone(),
            reason: "--left-topic and --right-topic name the same topic".into(),
        });
    }
    if let Some(t) = &src.odom_topic {
        f.require(topics, t, "--odom-topic", &[Kind::Odometry])?;
        if src.poses.is_some() {
            return Err(input(
                "--poses",
                "give --odom-topic or --poses, not both".into(),
            ));
        }
    } else if src.poses.is_none() {
        let odo: Vec<&str> = topics
            .iter()
            .filter(|t| t.kind() == Some(Kind::Odometry))
            .map(|t| t.topic.as_str())
            .collect();
        return Err(input(
            "poses",
            format!(
                "VISTA needs the camera pose of every frame: give --odom-topic T (odometry topics in the file: {}) or --poses FILE",
                if odo.is_empty() { "none".into() } else { odo.join(", ") }
            ),
        ));
    }
    // Calibration topics: explicit, else beside the image topics (unless a file is given).
    let info_topics = if src.calib.is_some() {
        if src.left_info_topic.is_some() || src.right_info_topic.is_some() {
            return Err(input(
                "--calib",
                "give --calib or the camera info topics, not both".into(),
            ));
        }
        None
    } else {
        let l = src
            .left_info_topic
            .clone()
            .or_else(|| sibling_info(topics, &src.left_topic));
        let r = src
            .right_info_topic
            .clone()
            .or_else(|| sibling_info(topics, &src.right_topic));
        match (l, r) {
            (Some(l), Some(r)) => {
                if l == r {
                    return Err(input(
                        "--left-info-topic/--right-info-topic",
                        format!("both name {l}: each camera needs its own camera info"),
                    ));
                }
                f.require(topics, &l, "--left-info-topic", &[Kind::CameraInfo])?;
                f.require(topics, &r, "--right-info-topic", &[Kind::CameraInfo])?;
                Some((l, r))
            }
            _ => {
                let infos: Vec<&str> = topics
                    .iter()
                    .filter(|t| t.kind() == Some(Kind::CameraInfo))
                    .map(|t| t.topic.as_str())
                    .collect();
                return Err(input(
                    "calibration",
                    format!(
                        "no calibration: give --left-info-topic and --right-info-topic (CameraInfo topics in the file: {}) or --calib FILE",
                        if infos.is_empty() { "none".into() } else { infos.join(", ") }
                    ),
                ));
            }
        }
    };
    Ok((lk, rk, info_topics))
}

/// What one pass over a VISTA log's messages collects.
struct Messages {
    sides: [Vec<ImageMsg>; 2],
    odom: Vec<(i64, [f64; 3], [f64; 4])>,
    world_frame: Option<String>,
    infos: [Option<CameraInfo>; 2],
}

/// One pass over the messages: both image topics (sorted by stamp), odometry and the first
/// camera info of each side.
fn read_messages(
    f: &McapFile,
    src: &VistaSource,
    (lk, rk): (Kind, Kind),
    info_topics: &Option<(String, String)>,
) -> Result<Messages, McapError> {
    // One pass over the messages.
    let mut want: Vec<&str> = vec![&src.left_topic, &src.right_topic];
    if let Some(t) = &src.odom_topic {
        want.push(t);
    }
    if let Some((l, r)) = &info_topics {
        want.push(l);
        want.push(r);
    }
    let mut sides: [Vec<ImageMsg>; 2] = [Vec::new(), Vec::new()];
    let mut odom: Vec<(i64, [f64; 3], [f64; 4])> = Vec::new();
    let mut world_frame = None;
    let mut infos: [Option<CameraInfo>; 2] = [None, None];
    f.for_each(&want, |m| {
        let topic = want[m.topic];
        match m.topic {
            0 | 1 => {
                let kind = if m.topic == 0 { lk } else { rk };
                let (stamp, frame_id, image) = decode_image(f, topic, kind, m, src.stamps)?;
                sides[m.topic].push(ImageMsg {
                    stamp,
                    index: m.index,
                    frame_id,
                    image,
                });
            }
            2 if src.odom_topic.is_some() => {
                let o = ros::Odometry::decode(m.data).map_err(|e| f.msg_error(topic, m, e))?;
                // Checks the pose once here, so that a bad message is named.
                ros::camera_pose(o.position, o.orientation, src.odom_frame).map_err(
                    |(field, why)| f.msg_error(topic, m, format!("field {field}: {why}")),
                )?;
                world_frame.get_or_insert_with(|| o.header.frame_id.clone());
                odom.push((
                    src.stamps.pick(o.header.stamp_ns, m.log_time),
                    o.position,
                    o.orientation,
                ));
            }
            _ => {
                let side = if Some(topic) == info_topics.as_ref().map(|t| t.0.as_str()) {
                    0
                } else {
                    1
                };
                if infos[side].is_none() {
                    let c = CameraInfo::decode(m.data).map_err(|e| f.msg_error(topic, m, e))?;
                    infos[side] = Some(c);
                }
            }
        }
        Ok(())
    })?;
    odom.sort_by_key(|o| o.0);
    for s in sides.iter_mut() {
        s.sort_by_key(|m| (m.stamp, m.index));
    }
    Ok(Messages {
        sides,
        odom,
        world_frame,
        infos,
    })
}

/// Stereo pairs (left/right stamps within the tolerance) and the camera pose of each,
/// from odometry or a pose file: `(left stamps, right stamps, frames, report, convention)`.
#[allow(clippy::type_complexity)]
fn pair_frames(
    f: &McapFile,
    src: &VistaSource,
    sides: &[Vec<ImageMsg>; 2],
    odom: &[(i64, [f64; 3], [f64; 4])],
) -> Result<
    (
        Vec<i64>,
        Vec<i64>,
        Vec<(usize, usize, CameraPose)>,
        PairReport,
        PoseConvention,
    ),
    McapError,
> {
    let input = |what: &str, reason: String| McapError::Input {
        path: f.path.clone(),
        what: what.into(),
        reason,
    };
    // Pairs.
    let ls: Vec<i64> = sides[0].iter().map(|m| m.stamp).collect();
    let rs: Vec<i64> = sides[1].iter().map(|m| m.stamp).collect();
    let pairs = pair_stamps(&ls, &rs, src.tolerance_ns);
    let mut report = PairReport {
        left_messages: ls.len(),
        right_messages: rs.len(),
        odometry_messages: odom.len(),
        ..Default::default()
    };
    let mut used = [vec![false; ls.len()], vec![false; rs.len()]];
    for &(i, j) in &pairs {
        used[0][i] = true;
        used[1][j] = true;
    }
    report.unmatched_left = (0..ls.len())
        .filter(|&i| !used[0][i])
        .map(|i| ls[i])
        .collect();
    report.unmatched_right = (0..rs.len())
        .filter(|&j| !used[1][j])
        .map(|j| rs[j])
        .collect();

    // Poses.
    let mut frames: Vec<(usize, usize, CameraPose)> = Vec::new();
    let mut pose_convention = PoseConvention::Quaternion;
    if src.odom_topic.is_some() {
        for &(i, j) in &pairs {
            match pose_at(odom, ls[i], src.tolerance_ns) {
                Some((p, q, interp)) => {
                    let pose = ros::camera_pose(p, q, src.odom_frame).map_err(|(field, why)| {
                        input(
                            "odometry",
                            format!("pose interpolated at stamp {} ns: {field}: {why}", ls[i]),
                        )
                    })?;
                    report.interpolated_poses += interp as usize;
                    frames.push((i, j, pose));
                }
                None => report.no_pose.push(ls[i]),
            }
        }
    } else if let Some(pp) = &src.poses {
        let (poses, conv) = read_poses_with(pp).map_err(|e| input("--poses", e.to_string()))?;
        if poses.len() != pairs.len() {
            return Err(input(
                "--poses",
                format!(
                    "{} has {} pose rows but the log gives {} stereo pairs (one row per pair, in stamp order)",
                    pp.display(),
                    poses.len(),
                    pairs.len()
                ),
            ));
        }
        pose_convention = conv;
        for (&(i, j), (_, p)) in pairs.iter().zip(poses) {
            frames.push((i, j, p));
        }
    }
    if frames.is_empty() {
        return Err(input(
            "frames",
            format!(
                "no stereo frame: {} left and {} right images, {} pairs within {} ns, {} without a pose",
                ls.len(),
                rs.len(),
                pairs.len(),
                src.tolerance_ns,
                report.no_pose.len()
            ),
        ));
    }
    report.frames = frames.len();
    report.max_pair_dt_ns = frames
        .iter()
        .map(|&(i, j, _)| (ls[i] - rs[j]).abs())
        .max()
        .unwrap_or(0);
    Ok((ls, rs, frames, report, pose_convention))
}

/// The calibration: the file given, else the two camera infos. Returns it with the path
/// it is named by, and says where it came from in `report`.
fn calibration_of(
    f: &McapFile,
    src: &VistaSource,
    info_topics: &Option<(String, String)>,
    infos: &[Option<CameraInfo>; 2],
    report: &mut PairReport,
) -> Result<(Calibration, PathBuf), McapError> {
    let input = |what: &str, reason: String| McapError::Input {
        path: f.path.clone(),
        what: what.into(),
        reason,
    };
    // Calibration.
    Ok(if let Some(c) = &src.calib {
        let (cal, _, _) = read_calib(c).map_err(|e| input("--calib", e.to_string()))?;
        report.calib_from = c.display().to_string();
        (cal, c.clone())
    } else {
        let (lt, rt) = info_topics.clone().unwrap_or_default();
        let (Some(li), Some(ri)) = (&infos[0], &infos[1]) else {
            return Err(input("calibration", "no camera info message".into()));
        };
        let cal: Calibration =
            ros::stereo_calibration(li, ri, src.calib_source).map_err(|(field, why)| {
                McapError::Topic {
                    path: f.path.clone(),
                    topic: if field.starts_with("left") {
                        lt.clone()
                    } else {
                        rt.clone()
                    },
                    reason: format!("camera info field {field}: {why}"),
                }
            })?;
        let p = PathBuf::from(format!("{}#{lt},{rt}", f.path.display()));
        cal.validate(&p)
            .map_err(|e| input("camera info", e.to_string()))?;
        report.calib_from = format!("{lt}, {rt}");
        (cal, p)
    })
}

/// Opens `src` as a VISTA sequence: pairs the images, takes the calibration and poses, reads the
/// ground truth (errors name the topic or file).
pub fn open(src: &VistaSource) -> Result<VistaLog, McapError> {
    let f = McapFile::open(&src.mcap)?;
    let topics = f.topics()?;
    let (lk, rk, info_topics) = check_topics(&f, &topics, src)?;
    let Messages {
        sides,
        odom,
        world_frame,
        infos,
    } = read_messages(&f, src, (lk, rk), &info_topics)?;
    let (ls, _rs, frames, mut report, pose_convention) = pair_frames(&f, src, &sides, &odom)?;
    let (calibration, calib_path) = calibration_of(&f, src, &info_topics, &infos, &mut report)?;
    let input = |what: &str, reason: String| McapError::Input {
        path: f.path.clone(),
        what: what.into(),
        reason,
    };
    let (calib, rectification) = rectified_geometry(&calibration);

    // Frames.
    let t0 = ls[frames[0].0];
    let name =
        |topic: &str, idx: usize| PathBuf::from(format!("{}#{topic}[{idx}]", f.path.display()));
    let mut poses = Vec::with_capacity(frames.len());
    let mut images = Vec::with_capacity(frames.len());
    let mut memory = Vec::with_capacity(frames.len());
    let mut stamps_ns = Vec::with_capacity(frames.len());
    let camera_frame = sides[0]
        .first()
        .map_or(String::new(), |m| m.frame_id.clone());
    let mut sides = sides.map(|v| v.into_iter().map(Some).collect::<Vec<_>>());
    for &(i, j, pose) in &frames {
        let (Some(l), Some(r)) = (sides[0][i].take(), sides[1][j].take()) else {
            continue;
        };
        let s = ls[i];
        let t = if src.absolute_time {
            s as f64 / 1e9
        } else {
            seconds(s, t0)
        };
        poses.push((t, pose));
        images.push(Some((
            name(&src.left_topic, l.index),
            name(&src.right_topic, r.index),
        )));
        let pair = match (l.image, r.image) {
            (Ok(a), Ok(b)) => Ok((a, b)),
            (Err(e), _) | (_, Err(e)) => {
                report.undecodable_images += 1;
                Err(e)
            }
        };
        memory.push(pair);
        stamps_ns.push(s);
    }
    let n = poses.len();
    let (truth, ground_truth, truth_path) = match &src.truth {
        None => (None, None, None),
        Some(p) if p.extension().and_then(|e| e.to_str()) == Some("json") => {
            let t = read_truth(p).map_err(|e| input("--truth", e.to_string()))?;
            if t.frames.len() != n {
                return Err(input(
                    "--truth",
                    format!(
                        "{} has {} frames, the log gives {n}",
                        p.display(),
                        t.frames.len()
                    ),
                ));
            }
            let g = t
                .frames
                .iter()
                .map(|fr| sim_truth_obstacles(fr, &t.objects))
                .collect();
            (Some(t), Some(g), Some(p.clone()))
        }
        Some(p) => {
            let g = read_truth_csv(p, n).map_err(|e| input("--truth", e.to_string()))?;
            (None, Some(g), Some(p.clone()))
        }
    };
    Ok(VistaLog {
        sequence: Sequence {
            dir: f.path.clone(),
            calibration,
            calib_path,
            calib,
            rectification,
            poses,
            pose_convention,
            images,
            truth,
            ground_truth,
            truth_path,
            memory: Some(Arc::new(memory)),
        },
        report,
        stamps_ns,
        world_frame: world_frame.unwrap_or_else(|| "world".into()),
        camera_frame,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_pair_closest_first_within_tolerance() {
        // Right images lag by 1 ms; one right image is missing, one extra right is early.
        let l = [0, 100, 200, 300];
        let r = [-95, 1, 101, 301];
        let p = pair_stamps(&l, &r, 5);
        assert_eq!(p, vec![(0, 1), (1, 2), (3, 3)]);
        // A right image between two lefts goes to the closer one only.
        let p = pair_stamps(&[0, 10], &[6], 5);
        assert_eq!(p, vec![(1, 0)]);
        assert!(pair_stamps(&[0], &[6], 5).is_empty());
    }

    #[test]
    fn poses_on_stamps_between_and_outside() {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let odom = [
            (0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
            (100, [10.0, 0.0, 2.0], [0.0, 0.0, s, s]),
        ];
        let (p, q, i) = pose_at(&odom, 100, 0).unwrap();
        assert_eq!((p, q, i), (odom[1].1, odom[1].2, false));
        let (p, q, i) = pose_at(&odom, 50, 0).unwrap();
        assert!(i);
        assert_eq!(p, [5.0, 0.0, 1.0]);
        // Half of a 90° yaw: 45°.
        let a = 22.5f64.to_radians();
        assert!((q[2] - a.sin()).abs() < 1e-12 && (q[3] - a.cos()).abs() < 1e-12);
        assert!(pose_at(&odom, 104, 3).is_none());
        assert_eq!(pose_at(&odom, 103, 3).unwrap().0, odom[1].1);
        assert!(pose_at(&[], 0, 3).is_none());
    }
}
