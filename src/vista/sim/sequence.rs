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
use crate::vista::obstacles::CameraPose;
use std::path::{Path, PathBuf};

/// Ground truth file contents.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Truth {
    pub params: super::FlightParams,
    pub calib: SimCalib,
    pub objects: Vec<SceneObject>,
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
pub fn write_calib(path: &Path, c: &SimCalib) -> Result<(), SimError> {
    write(path, &crate::stereo::calib::to_toml(&calibration(c)))
}

/// Whether a calibration describes an already rectified, distortion-free pair (then no
/// rectification pass is needed): equal intrinsics, zero distortion, `R = I`, `T ∥ x`.
pub fn is_rectified(c: &Calibration) -> bool {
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
    if is_rectified(&c) {
        let g = SimCalib {
            width: c.width,
            height: c.height,
            f: c.left.fx,
            cx: c.left.cx,
            cy: c.left.cy,
            baseline: -c.T[0],
        };
        Ok((c, g, None))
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
        Ok((c, g, Some(r)))
    }
}

/// Writes `poses.csv`.
pub fn write_poses(path: &Path, poses: &[(f64, CameraPose)]) -> Result<(), SimError> {
    let mut s = String::from("frame,t,x,y,z,heading_deg,pitch_deg,roll_deg\n");
    for (k, (t, p)) in poses.iter().enumerate() {
        s.push_str(&format!(
            "{k},{t},{},{},{},{},{},{}\n",
            p.position[0], p.position[1], p.position[2], p.heading_deg, p.pitch_deg, p.roll_deg
        ));
    }
    write(path, &s)
}

/// Reads `poses.csv`: (t, pose) per frame, in frame order. Errors name the line and column.
pub fn read_poses(path: &Path) -> Result<Vec<(f64, CameraPose)>, SimError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, format!("cannot read: {e}")))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let want = [
        "frame",
        "t",
        "x",
        "y",
        "z",
        "heading_deg",
        "pitch_deg",
        "roll_deg",
    ];
    let mut idx = [0usize; 8];
    for (i, w) in want.iter().enumerate() {
        idx[i] = cols
            .iter()
            .position(|c| c == w)
            .ok_or_else(|| SimError::Parse {
                path: path.into(),
                field: (*w).into(),
                reason: format!("column missing from header '{header}'"),
            })?;
    }
    let mut out = Vec::new();
    for (ln, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut v = [0.0f64; 8];
        for (i, w) in want.iter().enumerate() {
            let s = f.get(idx[i]).copied().unwrap_or("");
            v[i] = s
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| SimError::Parse {
                    path: path.into(),
                    field: format!("line {} column {w}", ln + 2),
                    reason: format!("not a finite number: '{s}'"),
                })?;
        }
        if v[0] as usize != out.len() {
            return Err(SimError::Parse {
                path: path.into(),
                field: format!("line {} column frame", ln + 2),
                reason: format!("expected frame {}, got {}", out.len(), v[0]),
            });
        }
        out.push((
            v[1],
            CameraPose {
                position: [v[2], v[3], v[4]],
                heading_deg: v[5],
                pitch_deg: v[6],
                roll_deg: v[7],
            },
        ));
    }
    if out.is_empty() {
        return Err(SimError::Parse {
            path: path.into(),
            field: "(rows)".into(),
            reason: "no frames".into(),
        });
    }
    Ok(out)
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
    pub frames: usize,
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

/// A sequence folder opened for reading.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub dir: PathBuf,
    /// The calibration as read.
    pub calibration: Calibration,
    /// The rectified geometry the pipeline works in.
    pub calib: SimCalib,
    /// `Some` when the pair still has to be rectified.
    pub rectification: Option<Rectification>,
    pub poses: Vec<(f64, CameraPose)>,
    pub truth: Option<Truth>,
}

impl Sequence {
    /// Opens `dir`: calibration and poses are required, ground truth optional.
    pub fn open(dir: &Path) -> Result<Self, SimError> {
        if !dir.is_dir() {
            return Err(io(dir, "not a sequence folder"));
        }
        let (calibration, calib, rectification) = read_calib(&dir.join("calib.toml"))?;
        let poses = read_poses(&dir.join("poses.csv"))?;
        let tp = dir.join("truth.json");
        let truth = if tp.exists() {
            let t = read_truth(&tp)?;
            if t.frames.len() != poses.len() {
                return Err(SimError::Parse {
                    path: tp,
                    field: "frames".into(),
                    reason: format!("{} frames, poses.csv has {}", t.frames.len(), poses.len()),
                });
            }
            Some(t)
        } else {
            None
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            calibration,
            calib,
            rectification,
            poses,
            truth,
        })
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Loads the stereo pair of frame `k`, checking its size against the calibration.
    pub fn pair(&self, k: usize) -> Result<(Gray8, Gray8), SimError> {
        let l = Gray8::load(image_path(&self.dir, "left", k))?;
        let r = Gray8::load(image_path(&self.dir, "right", k))?;
        for (img, side) in [(&l, "left"), (&r, "right")] {
            if img.width != self.calib.width || img.height != self.calib.height {
                return Err(SimError::Parse {
                    path: image_path(&self.dir, side, k),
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
}
