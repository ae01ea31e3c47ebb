//! The stereo sequence folder that `vigil sim stereo` writes and `vigil vista run` reads.
//!
//! ```text
//! <dir>/calib.toml            stereo calibration, the stereo subsystem's TOML format
//! <dir>/left/000000.png …     left images, 8-bit gray
//! <dir>/right/000000.png …    right images
//! <dir>/poses.csv             frame,t,x,y,z,heading_deg,pitch_deg,roll_deg   (left camera)
//! <dir>/truth.json            ground truth (optional): params, calib, objects, frames
//! <dir>/truth.csv             frame,t,range,x,y,z,width,height,depth,u0,v0,u1,v1,bound
//! ```
//! Poses are the left camera's in the inertial frame (x east, y north, z up, metres;
//! heading compass degrees). `truth.csv` has one row per frame for the target obstacle
//! (empty on an obstacle-free flight).

use super::{Flight, FrameTruth, SceneObject, SimCalib, SimError};
use crate::image::Gray8;
use crate::stereo::{Calibration, Camera, Rectification};
use crate::vista::eval::TruthObstacle;
use crate::vista::obstacles::CameraPose;
use std::path::{Path, PathBuf};

/// Ground truth file contents.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Truth {
    /// The simulator parameters of the flight.
    pub params: super::FlightParams,
    /// The rendered pair's calibration.
    pub calib: SimCalib,
    /// Every object of the scene.
    pub objects: Vec<SceneObject>,
    /// Per-frame truth (pose and target).
    pub frames: Vec<FrameTruth>,
}

/// Image file of frame `k` of camera `side` (`left` / `right`).
pub fn image_path(dir: &Path, side: &str, k: usize) -> PathBuf {
    dir.join(side).join(format!("{k:06}.png"))
}

fn io(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn write(path: &Path, text: &str) -> Result<(), SimError> {
    crate::output::write_bytes(path, text.as_bytes())
        .map_err(|e| io(path, format!("cannot write: {}", e.reason())))
}

/// The stereo calibration of a simulated pair in the stereo subsystem's format
/// ([`crate::stereo::calib`]): identical pinhole cameras without distortion, `R = I`,
/// `T = [−b, 0, 0]` (the right camera sits `b` along the left camera's x axis).
pub fn calibration(c: &SimCalib) -> Calibration {
    let cam = Camera {
        fx: c.f,
        fy: c.f,
        cx: c.cx,
        cy: c.cy,
        dist: [0.0; 5],
    };
    Calibration {
        width: c.width,
        height: c.height,
        left: cam.clone(),
        right: cam,
        R: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        T: [-c.baseline, 0.0, 0.0],
    }
}

/// Writes `calib.toml` in the stereo subsystem's TOML format.
pub(crate) fn write_calib(path: &Path, c: &SimCalib) -> Result<(), SimError> {
    write(path, &crate::stereo::calib::to_toml(&calibration(c)))
}

/// Whether a calibration describes an already rectified, distortion-free pair (then no
/// rectification pass is needed): equal intrinsics, zero distortion, `R = I`, `T ∥ x`.
pub(crate) fn is_rectified(c: &Calibration) -> bool {
    let eye = c.R.iter().enumerate().all(|(i, row)| {
        row.iter()
            .enumerate()
            .all(|(j, &v)| (v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-9)
    });
    eye && c.left == c.right
        && c.left.dist.iter().all(|&d| d == 0.0)
        && (c.left.fx - c.left.fy).abs() < 1e-9
        && c.T[1].abs() < 1e-9
        && c.T[2].abs() < 1e-9
        && c.T[0] < 0.0
}

/// Reads a calibration file (stereo TOML or OpenCV YAML) and returns it with the
/// rectified geometry: for a rectified pair the left camera itself, otherwise the
/// Bouguet rectification (then returned too, for the matcher to apply).
pub fn read_calib(path: &Path) -> Result<(Calibration, SimCalib, Option<Rectification>), SimError> {
    let c = Calibration::load(path).map_err(|e| SimError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let (g, r) = rectified_geometry(&c);
    Ok((c, g, r))
}

/// The rectified geometry of a calibration ([`read_calib`] without the file): for a
/// rectified pair the left camera itself, otherwise the Bouguet rectification.
pub(crate) fn rectified_geometry(c: &Calibration) -> (SimCalib, Option<Rectification>) {
    if is_rectified(c) {
        let g = SimCalib {
            width: c.width,
            height: c.height,
            f: c.left.fx,
            cx: c.left.cx,
            cy: c.left.cy,
            baseline: -c.T[0],
        };
        (g, None)
    } else {
        let r = c.rectify();
        let g = SimCalib {
            width: r.width,
            height: r.height,
            f: r.f,
            cx: r.cx,
            cy: r.cy,
            baseline: r.baseline,
        };
        (g, Some(r))
    }
}

/// Writes `poses.csv`.
pub(crate) fn write_poses(path: &Path, poses: &[(f64, CameraPose)]) -> Result<(), SimError> {
    let mut s = String::from("frame,t,x,y,z,heading_deg,pitch_deg,roll_deg\n");
    for (k, (t, p)) in poses.iter().enumerate() {
        s.push_str(&format!(
            "{k},{t},{},{},{},{},{},{}\n",
            p.position[0], p.position[1], p.position[2], p.heading_deg, p.pitch_deg, p.roll_deg
        ));
    }
    write(path, &s)
}

/// The rotation conventions a pose file may use (see [`read_poses`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseConvention {
    /// `heading_deg,pitch_deg,roll_deg`.
    HeadingPitchRoll,
    /// `r11 … r33`, the world-from-camera rotation matrix.
    Matrix,
    /// `qw,qx,qy,qz`, the world-from-camera rotation as a unit quaternion.
    Quaternion,
}

const HPR_COLS: [&str; 3] = ["heading_deg", "pitch_deg", "roll_deg"];
const MAT_COLS: [&str; 9] = [
    "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33",
];
const QUAT_COLS: [&str; 4] = ["qw", "qx", "qy", "qz"];

/// Heading/pitch/roll of a world-from-camera rotation `R` (columns: camera right, down,
/// forward in the world frame), the inverse of [`CameraPose::R_wc`]. Errors when the
/// forward axis is within 0.5° of vertical (the heading is undefined there).
pub(crate) fn hpr_from_matrix(r: &[[f64; 3]; 3]) -> Result<(f64, f64, f64), String> {
    let fwd = [r[0][2], r[1][2], r[2][2]];
    let right = [r[0][0], r[1][0], r[2][0]];
    if fwd[2].abs() > (89.5f64).to_radians().sin() {
        return Err(format!(
            "the camera looks within 0.5° of vertical (forward axis z = {:.5}): heading undefined",
            fwd[2]
        ));
    }
    let pitch = fwd[2].clamp(-1.0, 1.0).asin();
    let heading = fwd[0].atan2(fwd[1]);
    let (sp, cp) = heading.sin_cos();
    let right0 = [cp, -sp, 0.0];
    // down0 = fwd × right0
    let down0 = [
        fwd[1] * right0[2] - fwd[2] * right0[1],
        fwd[2] * right0[0] - fwd[0] * right0[2],
        fwd[0] * right0[1] - fwd[1] * right0[0],
    ];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let roll = dot(right, down0).atan2(dot(right, right0));
    let mut h = heading.to_degrees();
    if h < 0.0 {
        h += 360.0;
    }
    Ok((h, pitch.to_degrees(), roll.to_degrees()))
}

/// The world-from-camera rotation of a unit quaternion `(w, x, y, z)`.
pub(crate) fn matrix_from_quaternion(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Checks that `r` is a rotation (orthonormal within 1e-3, determinant +1); the error
/// names the offending column(s) of the pose file.
fn check_rotation(r: &[[f64; 3]; 3]) -> Result<(), (String, String)> {
    let col = |j: usize| [r[0][j], r[1][j], r[2][j]];
    let names = |j: usize| format!("r1{0},r2{0},r3{0}", j + 1);
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    for j in 0..3 {
        let n = dot(col(j), col(j)).sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err((
                names(j),
                format!("not orthonormal: column {} has length {n:.6}", j + 1),
            ));
        }
    }
    for (a, b) in [(0, 1), (0, 2), (1, 2)] {
        let d = dot(col(a), col(b));
        if d.abs() > 1e-3 {
            return Err((
                format!("{} and {}", names(a), names(b)),
                format!(
                    "not orthonormal: columns {} and {} have dot product {d:.6}",
                    a + 1,
                    b + 1
                ),
            ));
        }
    }
    let c0 = col(0);
    let c1 = col(1);
    let cr = [
        c0[1] * c1[2] - c0[2] * c1[1],
        c0[2] * c1[0] - c0[0] * c1[2],
        c0[0] * c1[1] - c0[1] * c1[0],
    ];
    let det = dot(cr, col(2));
    if det < 0.0 {
        return Err((
            "r11…r33".into(),
            format!("determinant {det:.6}: a reflection, not a rotation"),
        ));
    }
    Ok(())
}

/// Reads a pose file: `(t, pose)` per frame, in frame order. Errors name the file, the
/// line and the column.
///
/// Columns (any order, header required): `t`, `x`, `y`, `z` (the left camera centre in
/// the world frame: x east, y north, z up, metres), an optional `frame` (then 0, 1, 2, …)
/// and exactly one rotation convention:
/// * `heading_deg,pitch_deg,roll_deg` — see [`CameraPose::axes`];
/// * `r11 … r33` — the world-from-camera rotation matrix `R` (row i, column j), whose
///   columns are the camera's right, down and forward axes in the world frame:
///   `p_world = R·p_cam + [x, y, z]`; it must be orthonormal (1e-3) with det +1;
/// * `qw,qx,qy,qz` — the same rotation as a quaternion (normalised here; zero rejected).
///
/// A header naming columns of two conventions is an error.
pub fn read_poses(path: &Path) -> Result<Vec<(f64, CameraPose)>, SimError> {
    read_poses_with(path).map(|(p, _)| p)
}

/// [`read_poses`], also returning the convention the file uses.
pub(crate) fn read_poses_with(
    path: &Path,
) -> Result<(Vec<(f64, CameraPose)>, PoseConvention), SimError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, format!("cannot read: {e}")))?;
    let perr = |field: String, reason: String| SimError::Parse {
        path: path.into(),
        field,
        reason,
    };
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |w: &str| cols.iter().position(|c| *c == w);
    let (conv, rot_cols) = pose_convention(path, header, &cols)?;
    let mut want: Vec<&str> = vec!["t", "x", "y", "z"];
    want.extend_from_slice(rot_cols);
    let mut idx = Vec::with_capacity(want.len());
    for w in &want {
        idx.push(find(w).ok_or_else(|| {
            perr(
                format!("column {w}"),
                format!("missing from header '{header}'"),
            )
        })?);
    }
    let frame_col = find("frame");
    let mut out = Vec::new();
    for (ln, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let lno = ln + 2;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize, w: &str| -> Result<f64, SimError> {
            let s = f.get(i).copied().unwrap_or("");
            s.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    perr(
                        format!("line {lno} column {w}"),
                        format!("not a finite number: '{s}'"),
                    )
                })
        };
        if let Some(fc) = frame_col {
            let v = num(fc, "frame")?;
            if v != out.len() as f64 {
                return Err(perr(
                    format!("line {lno} column frame"),
                    format!("expected frame {}, got {v}", out.len()),
                ));
            }
        }
        let mut v = Vec::with_capacity(want.len());
        for (i, w) in want.iter().enumerate() {
            v.push(num(idx[i], w)?);
        }
        let (heading_deg, pitch_deg, roll_deg) = pose_angles(path, conv, &v[4..], lno)?;
        out.push((
            v[0],
            CameraPose {
                position: [v[1], v[2], v[3]],
                heading_deg,
                pitch_deg,
                roll_deg,
            },
        ));
    }
    if out.is_empty() {
        return Err(perr("(rows)".into(), "no frames".into()));
    }
    Ok((out, conv))
}

/// The rotation convention of a pose file's header `cols` and its columns; an error
/// when the header names none or columns of two.
fn pose_convention(
    path: &Path,
    header: &str,
    cols: &[&str],
) -> Result<(PoseConvention, &'static [&'static str]), SimError> {
    let perr = |field: String, reason: String| SimError::Parse {
        path: path.into(),
        field,
        reason,
    };
    let find = |w: &str| cols.iter().position(|c| *c == w);
    let present = |set: &[&str]| set.iter().filter(|c| find(c).is_some()).count();
    let (nh, nm, nq) = (present(&HPR_COLS), present(&MAT_COLS), present(&QUAT_COLS));
    let used: Vec<(&str, &'static [&'static str])> = [
        ("heading/pitch/roll", &HPR_COLS[..], nh),
        ("rotation matrix r11…r33", &MAT_COLS[..], nm),
        ("quaternion qw,qx,qy,qz", &QUAT_COLS[..], nq),
    ]
    .into_iter()
    .filter(|(_, _, n)| *n > 0)
    .map(|(name, set, _)| (name, set))
    .collect();
    if used.len() > 1 {
        let col = used[1]
            .1
            .iter()
            .find(|c| find(c).is_some())
            .copied()
            .unwrap_or("");
        return Err(perr(
            format!("column {col}"),
            format!(
                "the header mixes rotation conventions ({} and {}); use exactly one",
                used[0].0, used[1].0
            ),
        ));
    }
    match used.first() {
        None => Err(perr(
            "(header)".into(),
            format!(
                "no rotation columns in '{header}': give heading_deg,pitch_deg,roll_deg or r11…r33 or qw,qx,qy,qz"
            ),
        )),
        Some((_, set)) if set.len() == 3 => Ok((PoseConvention::HeadingPitchRoll, *set)),
        Some((_, set)) if set.len() == 9 => Ok((PoseConvention::Matrix, *set)),
        Some((_, set)) => Ok((PoseConvention::Quaternion, *set)),
    }
}

/// Heading, pitch and roll (degrees) from the rotation columns `r` of line `lno` in
/// convention `conv` (a matrix or quaternion is checked to be a rotation).
fn pose_angles(
    path: &Path,
    conv: PoseConvention,
    r: &[f64],
    lno: usize,
) -> Result<(f64, f64, f64), SimError> {
    let perr = |field: String, reason: String| SimError::Parse {
        path: path.into(),
        field,
        reason,
    };
    let m = match conv {
        PoseConvention::HeadingPitchRoll => return Ok((r[0], r[1], r[2])),
        PoseConvention::Matrix => [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
        PoseConvention::Quaternion => {
            let q = [r[0], r[1], r[2], r[3]];
            let n = q.iter().map(|a| a * a).sum::<f64>().sqrt();
            if n < 1e-9 {
                return Err(perr(
                    format!("line {lno} columns qw,qx,qy,qz"),
                    "zero quaternion".into(),
                ));
            }
            matrix_from_quaternion([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
        }
    };
    check_rotation(&m).map_err(|(c, why)| perr(format!("line {lno} columns {c}"), why))?;
    hpr_from_matrix(&m).map_err(|why| perr(format!("line {lno} columns r13,r23,r33"), why))
}

/// Writes a pose file in the given convention (the rotation of [`CameraPose::R_wc`]).
pub fn write_poses_as(
    path: &Path,
    poses: &[(f64, CameraPose)],
    conv: PoseConvention,
) -> Result<(), SimError> {
    let mut s = String::from("frame,t,x,y,z,");
    s.push_str(&match conv {
        PoseConvention::HeadingPitchRoll => HPR_COLS.join(","),
        PoseConvention::Matrix => MAT_COLS.join(","),
        PoseConvention::Quaternion => QUAT_COLS.join(","),
    });
    s.push('\n');
    for (k, (t, p)) in poses.iter().enumerate() {
        s.push_str(&format!(
            "{k},{t},{},{},{}",
            p.position[0], p.position[1], p.position[2]
        ));
        let r = p.R_wc();
        let vals: Vec<f64> = match conv {
            PoseConvention::HeadingPitchRoll => vec![p.heading_deg, p.pitch_deg, p.roll_deg],
            PoseConvention::Matrix => (0..9).map(|i| r[(i / 3, i % 3)]).collect(),
            PoseConvention::Quaternion => {
                let q = nalgebra::UnitQuaternion::from_matrix(&r);
                vec![q.w, q.i, q.j, q.k]
            }
        };
        for v in vals {
            s.push_str(&format!(",{v}"));
        }
        s.push('\n');
    }
    write(path, &s)
}

/// Reads `truth.json`.
pub fn read_truth(path: &Path) -> Result<Truth, SimError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| SimError::Parse {
        path: path.into(),
        field: format!("line {} column {}", e.line(), e.column()),
        reason: e.to_string(),
    })
}

/// What [`write_flight`] wrote.
#[derive(Clone, Debug)]
pub struct WriteSummary {
    /// Stereo pairs written.
    pub frames: usize,
    /// Bytes written (images and text).
    pub bytes: u64,
    /// Mean render time per stereo pair (ms).
    pub render_ms: f64,
}

/// Renders and writes the whole flight into `dir` (created). `progress` is called after
/// each frame.
pub fn write_flight(
    flight: &Flight,
    dir: &Path,
    mut progress: impl FnMut(usize),
) -> Result<WriteSummary, SimError> {
    for sub in ["left", "right"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).map_err(|e| io(&p, format!("cannot create: {e}")))?;
    }
    let n = flight.len();
    let mut render_s = 0.0;
    let mut poses = Vec::with_capacity(n);
    let mut frames = Vec::with_capacity(n);
    for k in 0..n {
        let t0 = std::time::Instant::now();
        let (l, r) = flight.render(k);
        render_s += t0.elapsed().as_secs_f64();
        l.save(image_path(dir, "left", k))?;
        r.save(image_path(dir, "right", k))?;
        let tr = flight.truth(k);
        poses.push((tr.t, tr.pose));
        frames.push(tr);
        progress(k);
    }
    write_calib(&dir.join("calib.toml"), &flight.calib)?;
    write_poses(&dir.join("poses.csv"), &poses)?;
    let truth = Truth {
        params: flight.params.clone(),
        calib: flight.calib,
        objects: flight.objects.clone(),
        frames,
    };
    let json = serde_json::to_string_pretty(&truth).map_err(|e| io(dir, e))?;
    write(&dir.join("truth.json"), &(json + "\n"))?;
    let mut csv = String::from("frame,t,range,x,y,z,width,height,depth,u0,v0,u1,v1,bound\n");
    for f in &truth.frames {
        if let Some(t) = &f.target {
            csv.push_str(&format!(
                "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.2},{:.2},{:.2},{:.2},{:.4}\n",
                f.frame,
                f.t,
                t.range,
                t.centre[0],
                t.centre[1],
                t.centre[2],
                t.size[0],
                t.size[1],
                t.size[2],
                t.bbox[0],
                t.bbox[1],
                t.bbox[2],
                t.bbox[3],
                t.bound
            ));
        }
    }
    write(&dir.join("truth.csv"), &csv)?;
    let mut bytes = 0;
    for k in 0..n {
        for side in ["left", "right"] {
            bytes += std::fs::metadata(image_path(dir, side, k))
                .map(|m| m.len())
                .unwrap_or(0);
        }
    }
    Ok(WriteSummary {
        frames: n,
        bytes,
        render_ms: render_s * 1e3 / n.max(1) as f64,
    })
}

/// Name of the generic truth file a sequence folder may hold (see [`read_truth_csv`]).
pub(crate) const GENERIC_TRUTH: &str = "truth_obstacles.csv";

/// Header of the generic truth file.
pub(crate) const GENERIC_TRUTH_HEADER: &str = "frame,id,kind,x,y,z,size_x,size_y,size_z,yaw_deg";

/// Reads a generic truth file for a sequence of `frames` frames: the obstacles of every
/// frame, in the world frame of the poses.
///
/// CSV with a header; columns `id,kind,x,y,z,size_x,size_y,size_z` required, `frame` and
/// `yaw_deg` optional; lines starting with `#` are comments. One row per obstacle: `x,y,z`
/// is the centre of its box (m), `size_*` the box extent along its own axes (m; z is
/// vertical), `yaw_deg` the box's rotation about the vertical (counter-clockwise from
/// east, default 0), `kind` free text (`sign`, `pole`, …). A row whose `frame` is empty or
/// `*` (or a file without the column) is a static obstacle present in every frame;
/// otherwise the row gives the obstacle in that frame only (moving obstacles: one row per
/// frame). Several rows with one id (all static, or all in one frame) are the boxes of
/// one obstacle — a sign's panel and its post — and must share its kind; the evaluation
/// counts a report on any of them as that obstacle (`vigil::vista::eval`). An id may not
/// be both static and per frame.
pub(crate) fn read_truth_csv(
    path: &Path,
    frames: usize,
) -> Result<Vec<Vec<TruthObstacle>>, SimError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, format!("cannot read: {e}")))?;
    let perr = |field: String, reason: String| SimError::Parse {
        path: path.into(),
        field,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (_, header) = lines
        .next()
        .ok_or_else(|| perr("(header)".into(), "empty file".into()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |w: &str| cols.iter().position(|c| *c == w);
    let req = ["id", "kind", "x", "y", "z", "size_x", "size_y", "size_z"];
    let mut idx = [0usize; 8];
    for (i, w) in req.iter().enumerate() {
        idx[i] = find(w).ok_or_else(|| {
            perr(
                format!("column {w}"),
                format!("missing from header '{header}' (expected {GENERIC_TRUTH_HEADER})"),
            )
        })?;
    }
    let (fcol, ycol) = (find("frame"), find("yaw_deg"));
    let mut out: Vec<Vec<TruthObstacle>> = vec![Vec::new(); frames];
    let mut statics: Vec<usize> = Vec::new();
    let mut moving: Vec<usize> = Vec::new();
    for (ln, line) in lines {
        let lno = ln + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |i: usize| f.get(i).copied().unwrap_or("");
        let num = |i: usize, w: &str| -> Result<f64, SimError> {
            let s = get(i);
            s.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    perr(
                        format!("line {lno} column {w}"),
                        format!("not a finite number: '{s}'"),
                    )
                })
        };
        let id_s = get(idx[0]);
        let id: usize = id_s.parse().map_err(|_| {
            perr(
                format!("line {lno} column id"),
                format!("not a non-negative integer: '{id_s}'"),
            )
        })?;
        let kind = get(idx[1]).to_string();
        if kind.is_empty() {
            return Err(perr(format!("line {lno} column kind"), "empty".into()));
        }
        let mut v = [0.0; 6];
        for (j, w) in req[2..].iter().enumerate() {
            v[j] = num(idx[j + 2], w)?;
        }
        for (j, w) in ["size_x", "size_y", "size_z"].iter().enumerate() {
            if v[3 + j] <= 0.0 {
                return Err(perr(
                    format!("line {lno} column {w}"),
                    format!("must be > 0, got {}", v[3 + j]),
                ));
            }
        }
        let yaw_deg = match ycol {
            Some(c) if !get(c).is_empty() => num(c, "yaw_deg")?,
            _ => 0.0,
        };
        let ob = TruthObstacle {
            id,
            kind,
            centre: [v[0], v[1], v[2]],
            size: [v[3], v[4], v[5]],
            yaw_deg,
        };
        let fr = fcol.map(get).unwrap_or("");
        // A box of an obstacle already given must carry its kind.
        let kind_of = |v: &[TruthObstacle]| v.iter().find(|o| o.id == id).map(|o| o.kind.clone());
        let same_kind = |k: Option<String>| -> Result<(), SimError> {
            match k {
                Some(k) if k != ob.kind => Err(perr(
                    format!("line {lno} column kind"),
                    format!(
                        "obstacle {id} is a {k} (rows with one id are boxes of one obstacle), got '{}'",
                        ob.kind
                    ),
                )),
                _ => Ok(()),
            }
        };
        if fr.is_empty() || fr == "*" {
            if moving.contains(&id) {
                return Err(perr(
                    format!("line {lno} column id"),
                    format!("obstacle {id} is given per frame above; here it is static"),
                ));
            }
            same_kind(out.first().and_then(|f| kind_of(f)))?;
            statics.push(id);
            for fo in out.iter_mut() {
                fo.push(ob.clone());
            }
        } else {
            let k: usize = fr.parse().map_err(|_| {
                perr(
                    format!("line {lno} column frame"),
                    format!("not a frame number or '*': '{fr}'"),
                )
            })?;
            if k >= frames {
                return Err(perr(
                    format!("line {lno} column frame"),
                    format!("frame {k} but the sequence has {frames} frames"),
                ));
            }
            if statics.contains(&id) {
                return Err(perr(
                    format!("line {lno} column id"),
                    format!("obstacle {id} is static above; here it is given for frame {k}"),
                ));
            }
            same_kind(kind_of(&out[k]))?;
            moving.push(id);
            out[k].push(ob);
        }
    }
    Ok(out)
}

/// Writes a generic truth file: `statics` in every frame, `per_frame` as `(frame, obstacle)`.
pub fn write_truth_csv(
    path: &Path,
    statics: &[TruthObstacle],
    per_frame: &[(usize, TruthObstacle)],
) -> Result<(), SimError> {
    let mut s = format!("{GENERIC_TRUTH_HEADER}\n");
    let row = |fr: String, o: &TruthObstacle| {
        format!(
            "{fr},{},{},{},{},{},{},{},{},{}\n",
            o.id,
            o.kind,
            o.centre[0],
            o.centre[1],
            o.centre[2],
            o.size[0],
            o.size[1],
            o.size[2],
            o.yaw_deg
        )
    };
    for o in statics {
        s.push_str(&row("*".into(), o));
    }
    for (k, o) in per_frame {
        s.push_str(&row(k.to_string(), o));
    }
    write(path, &s)
}

/// The scored obstacles of a frame of vigil's simulator: the target panel as a box
/// (width along the camera's right axis, thickness along the flight, height vertical).
pub fn sim_truth_obstacles(ft: &FrameTruth, objects: &[SceneObject]) -> Vec<TruthObstacle> {
    ft.target
        .iter()
        .map(|t| TruthObstacle {
            id: t.id,
            kind: objects
                .iter()
                .find(|o| o.id == t.id)
                .map_or_else(|| "target".to_string(), |o| o.kind.clone()),
            centre: t.centre,
            size: [t.size[0], t.size[2], t.size[1]],
            yaw_deg: -ft.pose.heading_deg,
        })
        .collect()
}

/// Image files of a folder (png, pgm, ppm, pnm, jpg, jpeg, bmp, tif, tiff), in natural
/// order (digit runs compared by value, so `img_9` < `img_10`).
pub(crate) fn list_images(dir: &Path) -> Result<Vec<PathBuf>, SimError> {
    let rd = std::fs::read_dir(dir).map_err(|e| io(dir, format!("cannot list images: {e}")))?;
    let mut v = Vec::new();
    for e in rd {
        let p = e
            .map_err(|e| io(dir, format!("cannot list images: {e}")))?
            .path();
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .unwrap_or_default();
        if p.is_file()
            && [
                "png", "pgm", "ppm", "pnm", "jpg", "jpeg", "bmp", "tif", "tiff",
            ]
            .contains(&ext.as_str())
        {
            v.push(p);
        }
    }
    v.sort_by(|a, b| natural_cmp(&file_name(a), &file_name(b)));
    Ok(v)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Compares names with digit runs by value (then by length, so `01` < `1` is stable).
pub(crate) fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn runs(s: &str) -> Vec<(bool, String)> {
        let mut v: Vec<(bool, String)> = Vec::new();
        for c in s.chars() {
            let d = c.is_ascii_digit();
            match v.last_mut() {
                Some((ld, run)) if *ld == d => run.push(c),
                _ => v.push((d, c.to_string())),
            }
        }
        v
    }
    let (ra, rb) = (runs(a), runs(b));
    for (x, y) in ra.iter().zip(rb.iter()) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len()
                    .cmp(&ty.len())
                    .then_with(|| tx.cmp(ty))
                    .then_with(|| x.1.len().cmp(&y.1.len()))
            }
            _ => x.1.cmp(&y.1),
        };
        if o != std::cmp::Ordering::Equal {
            return o;
        }
    }
    ra.len().cmp(&rb.len())
}

/// The value of the last digit run of a file stem (`None`: no digits, or too many).
fn name_number(p: &Path) -> Option<u64> {
    let stem = p.file_stem()?.to_string_lossy().into_owned();
    let digits: String = stem
        .chars()
        .rev()
        .skip_while(|c| !c.is_ascii_digit())
        .take_while(|c| c.is_ascii_digit())
        .collect::<Vec<char>>()
        .into_iter()
        .rev()
        .collect();
    if digits.is_empty() || digits.len() > 18 {
        None
    } else {
        digits.parse().ok()
    }
}

/// Pairs the images of `left/` and `right/` with the `n` pose rows.
///
/// Both folders must hold the same number of images (else an error naming both folders
/// and the counts). Images are paired by natural order of their file names. When every
/// name carries a number, left and right numbers agree pair by pair and all are pose frame
/// indices (`0 … n−1`, as vigil writes them), frame `k` is the pair numbered `k` and a
/// pose row without a pair is a *missing frame* (`None`, skipped by `vista run`);
/// otherwise there must be exactly one pair per pose row.
pub(crate) fn pair_images(
    left_dir: &Path,
    right_dir: &Path,
    n: usize,
    poses_path: &Path,
) -> Result<Vec<Option<(PathBuf, PathBuf)>>, SimError> {
    let l = list_images(left_dir)?;
    let r = list_images(right_dir)?;
    if l.len() != r.len() {
        return Err(io(
            left_dir,
            format!(
                "{} images in {} but {} in {}: left and right images are paired by sorted file name, so the counts must agree",
                l.len(),
                left_dir.display(),
                r.len(),
                right_dir.display()
            ),
        ));
    }
    let nl: Vec<Option<u64>> = l.iter().map(|p| name_number(p)).collect();
    let nr: Vec<Option<u64>> = r.iter().map(|p| name_number(p)).collect();
    let keyed = !l.is_empty()
        && nl.iter().zip(&nr).all(|(a, b)| a.is_some() && a == b)
        && nl.iter().all(|a| a.is_some_and(|v| (v as usize) < n))
        && nl.windows(2).all(|w| w[0] != w[1]);
    if keyed {
        let mut out = vec![None; n];
        for ((a, b), k) in l.into_iter().zip(r).zip(nl) {
            out[k.unwrap_or(0) as usize] = Some((a, b));
        }
        return Ok(out);
    }
    if l.len() != n {
        return Err(io(
            left_dir,
            format!(
                "{} image pairs in {} and {}, but {} has {n} pose rows",
                l.len(),
                left_dir.display(),
                right_dir.display(),
                poses_path.display()
            ),
        ));
    }
    Ok(l.into_iter().zip(r).map(Some).collect())
}

/// Where [`Sequence::open_with`] reads from; `None` fields take the folder's defaults.
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    /// Calibration file (default `<dir>/calib.toml`).
    pub calib: Option<PathBuf>,
    /// Generic truth file (default `<dir>/truth_obstacles.csv` when present, else the
    /// simulator's `<dir>/truth.json` when present).
    pub truth: Option<PathBuf>,
}

/// A sequence folder opened for reading.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// The sequence folder.
    pub dir: PathBuf,
    /// The calibration as read, and the file it came from.
    pub calibration: Calibration,
    /// The calibration file it was read from.
    pub calib_path: PathBuf,
    /// The rectified geometry the pipeline works in.
    pub calib: SimCalib,
    /// `Some` when the pair still has to be rectified.
    pub rectification: Option<Rectification>,
    /// Per frame: time (s) and left camera pose.
    pub poses: Vec<(f64, CameraPose)>,
    /// How `poses.csv` gives the poses.
    pub pose_convention: PoseConvention,
    /// Image pair per frame; `None`: missing (see `pair_images`).
    pub images: Vec<Option<(PathBuf, PathBuf)>>,
    /// The simulator's ground truth (`truth.json`), when read.
    pub truth: Option<Truth>,
    /// The obstacles to score against, per frame, and the file they came from.
    pub ground_truth: Option<Vec<Vec<TruthObstacle>>>,
    /// The file `ground_truth` came from.
    pub truth_path: Option<PathBuf>,
    /// Image pairs held in memory (robot logs: [`crate::mcap`]): when set, [`Sequence::pair`]
    /// takes frame `k` from here instead of reading `images` (which then only name the
    /// frames); `Err` says why that pair could not be decoded.
    pub memory: Option<MemoryPairs>,
}

/// In-memory image pairs of a [`Sequence`], one per frame.
pub type MemoryPairs = std::sync::Arc<Vec<Result<(Gray8, Gray8), String>>>;

impl Sequence {
    /// Opens `dir`: calibration and poses are required, ground truth optional.
    pub fn open(dir: &Path) -> Result<Self, SimError> {
        Self::open_with(dir, &OpenOptions::default())
    }

    /// Opens `dir` with the files `opts` names.
    pub fn open_with(dir: &Path, opts: &OpenOptions) -> Result<Self, SimError> {
        if !dir.is_dir() {
            return Err(io(dir, "not a sequence folder"));
        }
        let calib_path = opts.calib.clone().unwrap_or_else(|| dir.join("calib.toml"));
        let (calibration, calib, rectification) = read_calib(&calib_path)?;
        let pp = dir.join("poses.csv");
        let (poses, pose_convention) = read_poses_with(&pp)?;
        let images = pair_images(&dir.join("left"), &dir.join("right"), poses.len(), &pp)?;
        let tp = dir.join("truth.json");
        let mut truth = None;
        let generic = opts
            .truth
            .clone()
            .or_else(|| Some(dir.join(GENERIC_TRUTH)).filter(|p| p.exists()));
        let (ground_truth, truth_path) = if let Some(g) = generic {
            (Some(read_truth_csv(&g, poses.len())?), Some(g))
        } else if tp.exists() {
            let t = read_truth(&tp)?;
            if t.frames.len() != poses.len() {
                return Err(SimError::Parse {
                    path: tp,
                    field: "frames".into(),
                    reason: format!("{} frames, poses.csv has {}", t.frames.len(), poses.len()),
                });
            }
            let g = t
                .frames
                .iter()
                .map(|f| sim_truth_obstacles(f, &t.objects))
                .collect();
            truth = Some(t);
            (Some(g), Some(tp))
        } else {
            (None, None)
        };
        Ok(Self {
            dir: dir.to_path_buf(),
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
            memory: None,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the sequence has no frames.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Loads the stereo pair of frame `k`, checking its size against the calibration.
    pub fn pair(&self, k: usize) -> Result<(Gray8, Gray8), SimError> {
        if let Some(m) = &self.memory {
            return self.memory_pair(m, k);
        }
        let Some((lp, rp)) = self.images.get(k).cloned().flatten() else {
            return Err(io(
                &self.dir,
                format!("frame {k}: no image pair in left/ and right/ (missing frame)"),
            ));
        };
        let l = Gray8::load(&lp)?;
        let r = Gray8::load(&rp)?;
        for (img, p) in [(&l, &lp), (&r, &rp)] {
            if img.width != self.calib.width || img.height != self.calib.height {
                return Err(SimError::Parse {
                    path: p.clone(),
                    field: "size".into(),
                    reason: format!(
                        "{}x{}, calibration says {}x{}",
                        img.width, img.height, self.calib.width, self.calib.height
                    ),
                });
            }
        }
        Ok((l, r))
    }
}

impl Sequence {
    /// [`Sequence::pair`] for in-memory pairs: the same size check, the errors naming the
    /// frame's entry in `images`.
    fn memory_pair(&self, m: &MemoryPairs, k: usize) -> Result<(Gray8, Gray8), SimError> {
        let names = self.images.get(k).cloned().flatten();
        let (l, r) = match m.get(k) {
            Some(Ok(p)) => p.clone(),
            Some(Err(why)) => return Err(io(&self.dir, format!("frame {k}: {why}"))),
            None => return Err(io(&self.dir, format!("frame {k}: no image pair"))),
        };
        let (lp, rp) = names.unwrap_or_else(|| (self.dir.clone(), self.dir.clone()));
        for (img, p) in [(&l, &lp), (&r, &rp)] {
            if img.width != self.calib.width || img.height != self.calib.height {
                return Err(SimError::Parse {
                    path: p.clone(),
                    field: "size".into(),
                    reason: format!(
                        "{}x{}, calibration says {}x{}",
                        img.width, img.height, self.calib.width, self.calib.height
                    ),
                });
            }
        }
        Ok((l, r))
    }
}

#[cfg(test)]
mod tests {
    use super::super::FlightParams;
    use super::*;

    #[test]
    fn write_and_read_back() {
        let dir = std::env::temp_dir().join(format!("vigil_seq_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let f = Flight::new(
            FlightParams {
                frames: Some(2),
                ..FlightParams::default()
            }
            .scaled(96, 72),
        )
        .unwrap();
        let s = write_flight(&f, &dir, |_| {}).unwrap();
        assert_eq!(s.frames, 2);
        let seq = Sequence::open(&dir).unwrap();
        assert_eq!(seq.len(), 2);
        assert_eq!(seq.calib, f.calib);
        assert!(seq.rectification.is_none());
        assert_eq!(seq.poses[1].1, f.pose(1));
        let (l, _) = seq.pair(1).unwrap();
        assert_eq!(l, f.render(1).0);
        let t = seq.truth.unwrap();
        assert_eq!(t.frames[1], f.truth(1));
        // A corrupted pose file names the line and column.
        let p = dir.join("poses.csv");
        let text = std::fs::read_to_string(&p).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let mut cols: Vec<&str> = lines[1].split(',').collect();
        cols[3] = "abc";
        lines[1] = cols.join(",");
        std::fs::write(&p, lines.join("\n")).unwrap();
        let e = Sequence::open(&dir).unwrap_err().to_string();
        assert!(e.contains("line 2 column y"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vigil_seq_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn poses() -> Vec<(f64, CameraPose)> {
        [
            (0.0, 30.0, -4.0, 7.0),
            (0.2, 200.0, 3.5, -12.0),
            (0.4, 359.0, -60.0, 170.0),
        ]
        .iter()
        .map(|&(t, h, p, r)| {
            (
                t,
                CameraPose {
                    position: [1.0, 2.0 + t, 5.0],
                    heading_deg: h,
                    pitch_deg: p,
                    roll_deg: r,
                },
            )
        })
        .collect()
    }

    #[test]
    fn pose_conventions_round_trip() {
        let d = tmp("conv");
        let want = poses();
        for conv in [
            PoseConvention::HeadingPitchRoll,
            PoseConvention::Matrix,
            PoseConvention::Quaternion,
        ] {
            let p = d.join("poses.csv");
            write_poses_as(&p, &want, conv).unwrap();
            let (got, c) = read_poses_with(&p).unwrap();
            assert_eq!(c, conv);
            for ((t0, a), (t1, b)) in want.iter().zip(&got) {
                assert_eq!(t0, t1);
                let (ra, rb) = (a.R_wc(), b.R_wc());
                assert!((ra - rb).abs().max() < 1e-9, "{conv:?}: {a:?} vs {b:?}");
                assert_eq!(a.position, b.position);
            }
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn pose_errors_name_file_line_and_column() {
        let d = tmp("poserr");
        let p = d.join("poses.csv");
        let err = |text: &str| {
            std::fs::write(&p, text).unwrap();
            read_poses(&p).unwrap_err().to_string()
        };
        // Mixed conventions.
        let e = err("t,x,y,z,heading_deg,pitch_deg,roll_deg,qw,qx,qy,qz\n0,0,0,0,0,0,0,1,0,0,0\n");
        assert!(
            e.contains("poses.csv") && e.contains("column qw") && e.contains("mixes"),
            "{e}"
        );
        // A matrix that is not orthonormal: the third column is scaled.
        let e = err("t,x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33\n0,0,0,0,1,0,0,0,0,1.2,0,-1,0\n");
        assert!(
            e.contains("line 2 columns r13,r23,r33") && e.contains("orthonormal"),
            "{e}"
        );
        // A reflection.
        let e = err("t,x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33\n0,0,0,0,-1,0,0,0,0,1,0,-1,0\n");
        assert!(e.contains("determinant"), "{e}");
        // Zero quaternion; a non-unit one is normalised.
        let e = err("t,x,y,z,qw,qx,qy,qz\n0,0,0,0,0,0,0,0\n");
        assert!(
            e.contains("line 2 columns qw,qx,qy,qz") && e.contains("zero"),
            "{e}"
        );
        // Camera looking north, level: R = [right=(1,0,0), down=(0,0,-1), fwd=(0,1,0)];
        // as a quaternion scaled by 3.
        std::fs::write(
            &p,
            "t,x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33\n0,0,0,0,1,0,0,0,0,1,0,-1,0\n",
        )
        .unwrap();
        let m = read_poses(&p).unwrap()[0].1;
        assert!(
            m.heading_deg.abs() < 1e-9 && m.pitch_deg.abs() < 1e-9 && m.roll_deg.abs() < 1e-9,
            "{m:?}"
        );
        let s = 3.0 / 2f64.sqrt();
        std::fs::write(&p, format!("t,x,y,z,qw,qx,qy,qz\n0,0,0,0,{s},{},0,0\n", -s)).unwrap();
        let q = read_poses(&p).unwrap()[0].1;
        assert!((q.R_wc() - m.R_wc()).abs().max() < 1e-9, "{q:?}");
        // No rotation columns at all.
        let e = err("t,x,y,z\n0,0,0,0\n");
        assert!(e.contains("no rotation columns"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn images_pair_by_natural_name_order() {
        let d = tmp("pairs");
        let (l, r) = (d.join("left"), d.join("right"));
        std::fs::create_dir_all(&l).unwrap();
        std::fs::create_dir_all(&r).unwrap();
        let img = Gray8::new(4, 4).unwrap();
        for k in [1, 2, 10] {
            img.save(l.join(format!("L{k}.png"))).unwrap();
            img.save(r.join(format!("R_{k}.pgm"))).unwrap();
        }
        std::fs::write(l.join("notes.txt"), "not an image").unwrap();
        let pp = d.join("poses.csv");
        // Numbers 1, 2, 10 are not all frame indices of 3 poses: paired by order.
        let p = pair_images(&l, &r, 3, &pp).unwrap();
        let names: Vec<String> = p
            .iter()
            .map(|x| file_name(&x.as_ref().unwrap().0))
            .collect();
        assert_eq!(names, ["L1.png", "L2.png", "L10.png"]);
        // Four poses for three pairs: an error naming the counts.
        let e = pair_images(&l, &r, 4, &pp).unwrap_err().to_string();
        assert!(
            e.contains("3 image pairs") && e.contains("4 pose rows"),
            "{e}"
        );
        // With 11 poses the numbers are frame indices: frames 0 and 3–9 are missing.
        let p = pair_images(&l, &r, 11, &pp).unwrap();
        assert_eq!(p.iter().filter(|x| x.is_some()).count(), 3);
        assert!(p[10].is_some() && p[0].is_none());
        // Unequal counts: an error naming both folders and both counts.
        img.save(r.join("R_11.pgm")).unwrap();
        let e = pair_images(&l, &r, 3, &pp).unwrap_err().to_string();
        assert!(
            e.contains("3 images in") && e.contains("but 4 in") && e.contains("right"),
            "{e}"
        );
        assert_eq!(natural_cmp("a9", "a10"), std::cmp::Ordering::Less);
        assert_eq!(
            natural_cmp("frame-010", "frame-9"),
            std::cmp::Ordering::Greater
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn generic_truth_file() {
        let d = tmp("truth");
        let p = d.join(GENERIC_TRUTH);
        let st = TruthObstacle {
            id: 1,
            kind: "mast".into(),
            centre: [1.0, 2.0, 6.0],
            size: [0.2, 0.2, 12.0],
            yaw_deg: 0.0,
        };
        let mv = TruthObstacle {
            id: 2,
            kind: "sign".into(),
            centre: [0.0, 30.0, 5.0],
            size: [1.0, 0.05, 0.8],
            yaw_deg: 15.0,
        };
        write_truth_csv(&p, std::slice::from_ref(&st), &[(1, mv.clone())]).unwrap();
        let g = read_truth_csv(&p, 3).unwrap();
        assert_eq!(g[0], vec![st.clone()]);
        assert_eq!(g[1], vec![st.clone(), mv]);
        assert_eq!(g[2].len(), 1);
        let err = |text: &str, frames: usize| {
            std::fs::write(&p, text).unwrap();
            read_truth_csv(&p, frames).unwrap_err().to_string()
        };
        let h = "id,kind,x,y,z,size_x,size_y,size_z,frame\n";
        let e = err(&format!("{h}1,pole,0,0,5,0.3,0.3,-10,*\n"), 2);
        assert!(
            e.contains("line 2 column size_z") && e.contains("> 0"),
            "{e}"
        );
        let e = err(&format!("{h}1,pole,0,0,5,0.3,0.3,10,7\n"), 2);
        assert!(e.contains("column frame") && e.contains("2 frames"), "{e}");
        let e = err(
            &format!("{h}1,pole,0,0,5,0.3,0.3,10,*\n1,pole,0,0,5,0.3,0.3,10,1\n"),
            2,
        );
        assert!(e.contains("line 3 column id"), "{e}");
        // Boxes of one obstacle: rows with one id, static or in one frame, of one kind.
        std::fs::write(
            &p,
            format!("{h}1,sign,0,30,6,1.2,0.04,0.8,*\n1,sign,0,30.06,3,0.1,0.1,6,*\n2,tree,5,20,3,2,2,6,1\n2,tree,5,20,8,4,4,4,1\n"),
        )
        .unwrap();
        let g = read_truth_csv(&p, 2).unwrap();
        assert_eq!(g[0].iter().filter(|o| o.id == 1).count(), 2);
        assert_eq!(g[1].iter().filter(|o| o.id == 2).count(), 2);
        let e = err(
            &format!("{h}1,sign,0,30,6,1.2,0.04,0.8,*\n1,pole,0,30,3,0.1,0.1,6,*\n"),
            2,
        );
        assert!(
            e.contains("line 3 column kind") && e.contains("is a sign"),
            "{e}"
        );
        let e = err(
            &format!("{h}2,tree,5,20,3,2,2,6,1\n2,pole,5,20,8,4,4,4,1\n"),
            2,
        );
        assert!(e.contains("line 3 column kind"), "{e}");
        let e = err("id,kind,x,y,z\n", 2);
        assert!(e.contains("column size_x"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
