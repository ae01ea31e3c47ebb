//! Stereo calibration files (vigil TOML or OpenCV FileStorage YAML) and Bouguet
//! rectification: rotations R1, R2 that make the image planes coplanar and the rows
//! aligned, a common focal length and principal point, and the fixed-point remap tables
//! (computed once per calibration) that the `vigil.rectify` kernel and its CPU twin run.
//!
//! Conventions (as OpenCV `stereoCalibrate`): a point X_l in the left camera frame is
//! X_r = R · X_l + T in the right camera frame; T in metres; pinhole
//! K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]; distortion (k1, k2, p1, p2, k3).

use super::StereoError;
use glam::{DMat3, DQuat, DVec3};
use std::path::{Path, PathBuf};

/// One camera's intrinsics and distortion.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point column (px).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
}

impl Camera {
    /// Distorted normalised coordinates of an ideal normalised point.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Ideal normalised coordinates of a pixel (iterative inversion of the distortion).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        (x, y)
    }
}

/// A stereo calibration as read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// The left camera.
    pub left: Camera,
    /// The right camera.
    pub right: Camera,
    /// Rotation left → right camera (row-major).
    pub R: [[f64; 3]; 3],
    /// Translation left → right camera, metres.
    pub T: [f64; 3],
}

/// The vigil calibration TOML (README "Stereo"), as serde reads it.
#[derive(serde::Deserialize)]
struct TomlCalibration {
    /// `[width, height]` in pixels (whole numbers).
    image_size: [f64; 2],
    left: TomlCamera,
    right: TomlCamera,
    stereo: TomlStereo,
}

#[derive(serde::Deserialize)]
struct TomlCamera {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    /// k1, k2, p1, p2, k3 (1 to 5 given; the rest are 0).
    #[serde(default = "no_distortion")]
    dist: Vec<f64>,
}

fn no_distortion() -> Vec<f64> {
    vec![0.0; 5]
}

#[derive(serde::Deserialize)]
#[allow(non_snake_case)]
struct TomlStereo {
    R: [[f64; 3]; 3],
    T: [f64; 3],
}

/// The dotted field (`left.fx`, `stereo.R`) a TOML deserialization error is about: the
/// table of the nearest `[table]` header above the error and the key of its line (or the
/// key a "missing field" message names).
fn toml_field(text: &str, e: &toml::de::Error) -> String {
    let missing = e
        .message()
        .strip_prefix("missing field `")
        .and_then(|r| r.split('`').next())
        .map(str::to_string);
    let Some(span) = e.span() else {
        return missing.unwrap_or_else(|| "(file)".into());
    };
    let mut start = span.start.min(text.len());
    while !text.is_char_boundary(start) {
        start -= 1;
    }
    let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
    let line_start = text[..start].rfind('\n').map_or(0, |i| i + 1);
    let header = |l: &str| -> Option<String> {
        let t = l.trim();
        let name = t.strip_prefix('[')?.split(']').next()?.trim();
        let ident = |c: char| c.is_alphanumeric() || "_-.".contains(c);
        (!name.is_empty() && name.chars().all(ident)).then(|| name.to_string())
    };
    let table = text[..line_end].lines().rev().find_map(header);
    let line = &text[line_start..line_end];
    let key = missing.or_else(|| {
        line.split_once('=')
            .map(|(k, _)| k.trim().to_string())
            .filter(|k| !k.is_empty() && !k.starts_with('['))
    });
    match (table, key) {
        (Some(t), Some(k)) => format!("{t}.{k}"),
        (None, Some(k)) => k,
        (Some(t), None) => t,
        (None, None) => "(file)".into(),
    }
}

pub use crate::geometry::{Rectification, MAP_BITS};

fn m3(a: &[[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(a).transpose()
}

fn rows(m: DMat3) -> [[f64; 3]; 3] {
    m.transpose().to_cols_array_2d()
}

/// Rotation vector (axis · angle) of a rotation matrix, and back (Rodrigues).
fn rodrigues_vec(m: DMat3) -> DVec3 {
    let (axis, angle) = DQuat::from_mat3(&m).normalize().to_axis_angle();
    axis * angle
}

fn rodrigues_mat(v: DVec3) -> DMat3 {
    let a = v.length();
    if a < 1e-15 {
        DMat3::IDENTITY
    } else {
        DMat3::from_axis_angle(v / a, a)
    }
}

impl Calibration {
    /// Reads a `.toml` (vigil) or `.yml` / `.yaml` (OpenCV FileStorage) calibration.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, StereoError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| StereoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        if ext == "yml" || ext == "yaml" || text.starts_with("%YAML") {
            Self::from_opencv_yaml(&text, path)
        } else {
            Self::from_toml(&text, path)
        }
    }

    /// Parses the vigil TOML format (see README "Stereo"): serde derive over
    /// [`TomlCalibration`]; a missing key or a value of the wrong type or length is an
    /// error naming the dotted field (`right.cy`, `stereo.R`) and its line.
    pub(crate) fn from_toml(text: &str, path: &Path) -> Result<Self, StereoError> {
        let err = |field: &str, reason: String| StereoError::Calib {
            path: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        let raw: TomlCalibration = toml::from_str(text).map_err(|e: toml::de::Error| {
            err(&toml_field(text, &e), crate::error::toml_error(text, &e))
        })?;
        let [w, h] = raw.image_size;
        if w != w.trunc() || h != h.trunc() {
            return Err(err("image_size", "expected whole numbers of pixels".into()));
        }
        let camera = |name: &str, k: TomlCamera| -> Result<Camera, StereoError> {
            if k.dist.is_empty() || k.dist.len() > 5 {
                return Err(err(
                    &format!("{name}.dist"),
                    format!("expected 1 to 5 numbers, found {}", k.dist.len()),
                ));
            }
            let mut dist = [0.0; 5];
            dist[..k.dist.len()].copy_from_slice(&k.dist);
            Ok(Camera {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
                dist,
            })
        };
        let c = Calibration {
            width: w as usize,
            height: h as usize,
            left: camera("left", raw.left)?,
            right: camera("right", raw.right)?,
            R: raw.stereo.R,
            T: raw.stereo.T,
        };
        c.validate(path)?;
        Ok(c)
    }

    /// Parses OpenCV FileStorage YAML: `M1`/`K1`, `D1`, `M2`/`K2`, `D2`, `R`, `T` as
    /// `!!opencv-matrix` and `image_width` + `image_height` (or `image_size: [w, h]`).
    pub fn from_opencv_yaml(text: &str, path: &Path) -> Result<Self, StereoError> {
        let err = |field: &str, reason: String| StereoError::Calib {
            path: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        let mat = |names: &[&str], n: Option<usize>| -> Result<Vec<f64>, StereoError> {
            for name in names {
                if let Some(v) = yaml_matrix(text, name) {
                    let v = v.map_err(|r| err(name, r))?;
                    if let Some(n) = n {
                        if v.len() != n {
                            return Err(err(
                                name,
                                format!("expected {n} numbers, found {}", v.len()),
                            ));
                        }
                    }
                    return Ok(v);
                }
            }
            Err(err(names[0], "missing".into()))
        };
        let (w, h) = match (
            yaml_scalar(text, "image_width"),
            yaml_scalar(text, "image_height"),
        ) {
            (Some(w), Some(h)) => (w, h),
            _ => match yaml_inline_list(text, "image_size") {
                Some(v) if v.len() == 2 => (v[0], v[1]),
                _ => return Err(err("image_width", "missing (or image_size: [w, h])".into())),
            },
        };
        let cam = |k: &[&str], d: &[&str]| -> Result<Camera, StereoError> {
            let m = mat(k, Some(9))?;
            let name = k
                .iter()
                .find(|n| yaml_matrix(text, n).is_some())
                .unwrap_or(&k[0]);
            if m[1] != 0.0 {
                return Err(err(
                    name,
                    format!(
                        "skew {} is not supported (vigil's camera model has none)",
                        m[1]
                    ),
                ));
            }
            if m[3] != 0.0 || m[6] != 0.0 || m[7] != 0.0 || m[8] != 1.0 {
                return Err(err(
                    name,
                    format!(
                        "not a camera matrix: the bottom two rows must be [0, fy, cy] and [0, 0, 1], found [{}, {}, {}] and [{}, {}, {}]",
                        m[3], m[4], m[5], m[6], m[7], m[8]
                    ),
                ));
            }
            let dv = mat(d, None)?;
            if ![4, 5, 8, 12, 14].contains(&dv.len()) {
                return Err(err(
                    d[0],
                    format!(
                        "expected 4, 5, 8, 12 or 14 coefficients (OpenCV), found {}",
                        dv.len()
                    ),
                ));
            }
            if let Some((i, x)) = dv.iter().enumerate().skip(5).find(|(_, x)| **x != 0.0) {
                return Err(err(
                    d[0],
                    format!(
                        "coefficient {i} is {x}: only k1, k2, p1, p2, k3 are supported (the rational, thin-prism and tilt terms must be 0)"
                    ),
                ));
            }
            let mut dist = [0.0; 5];
            for (i, x) in dv.iter().take(5).enumerate() {
                dist[i] = *x;
            }
            Ok(Camera {
                fx: m[0],
                fy: m[4],
                cx: m[2],
                cy: m[5],
                dist,
            })
        };
        if !(w.is_finite()
            && h.is_finite()
            && w == w.trunc()
            && h == h.trunc()
            && w >= 1.0
            && h >= 1.0)
        {
            return Err(err(
                "image_width",
                format!("{w}x{h} is not a whole, positive image size"),
            ));
        }
        let left = cam(&["M1", "K1", "cameraMatrix1"], &["D1", "distCoeffs1"])?;
        let right = cam(&["M2", "K2", "cameraMatrix2"], &["D2", "distCoeffs2"])?;
        let r = mat(&["R"], Some(9))?;
        let t = mat(&["T"], Some(3))?;
        let c = Calibration {
            width: w as usize,
            height: h as usize,
            left,
            right,
            R: [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
            T: [t[0], t[1], t[2]],
        };
        c.validate(path)?;
        Ok(c)
    }

    /// Checks values: positive focal lengths, finite numbers, a rotation matrix, a
    /// non-zero baseline, a sane image size.
    pub fn validate(&self, path: &Path) -> Result<(), StereoError> {
        let err = |field: &str, reason: String| StereoError::Calib {
            path: path.to_path_buf(),
            field: field.to_string(),
            reason,
        };
        if self.width == 0
            || self.height == 0
            || self.width > crate::image::MAX_SIDE
            || self.height > crate::image::MAX_SIDE
        {
            return Err(err(
                "image_size",
                format!("{}x{} is not a valid image size", self.width, self.height),
            ));
        }
        for (name, c) in [("left", &self.left), ("right", &self.right)] {
            self.validate_camera(name, c)
                .map_err(|(field, reason)| err(&field, reason))?;
        }
        self.validate_extrinsics()
            .map_err(|(field, reason)| err(field, reason))
    }

    /// One camera's intrinsics and distortion: `(field, reason)` of the first problem.
    fn validate_camera(&self, name: &str, c: &Camera) -> Result<(), (String, String)> {
        let err = |field: &str, reason: String| (field.to_string(), reason);
        for (k, v) in [("fx", c.fx), ("fy", c.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(
                    &format!("{name}.{k}"),
                    format!("focal length must be positive, found {v}"),
                ));
            }
        }
        for (k, v) in [("cx", c.cx), ("cy", c.cy)] {
            if !v.is_finite() {
                return Err(err(
                    &format!("{name}.{k}"),
                    format!("must be finite, found {v}"),
                ));
            }
        }
        if c.dist.iter().any(|d| !d.is_finite()) {
            return Err(err(
                &format!("{name}.dist"),
                "coefficients must be finite".into(),
            ));
        }
        // Rectification inverts the distortion at the image corners and edge midpoints:
        // it must converge there (round trip within 0.05 px), else the rectified
        // principal point and every remap entry are NaN or garbage.
        let (w, h) = (self.width as f64 - 1.0, self.height as f64 - 1.0);
        for (u, v) in [
            (0.0, 0.0),
            (w, 0.0),
            (0.0, h),
            (w, h),
            (w / 2.0, 0.0),
            (0.0, h / 2.0),
            (w, h / 2.0),
            (w / 2.0, h),
        ] {
            let (x, y) = c.undistort_pixel(u, v);
            let (xd, yd) = c.distort(x, y);
            let (ub, vb) = (c.fx * xd + c.cx, c.fy * yd + c.cy);
            let ok =
                x.is_finite() && y.is_finite() && (ub - u).abs() < 0.05 && (vb - v).abs() < 0.05;
            if !ok {
                return Err(err(
                    &format!("{name}.dist"),
                    format!(
                        "{:?} cannot be inverted at pixel ({u}, {v}) of the {}x{} image (coefficients out of range)",
                        c.dist, self.width, self.height
                    ),
                ));
            }
        }
        let (nx, ny) = (self.width as f64, self.height as f64);
        let shrink =
            1.0 + c.dist[0].min(0.0) * (nx * nx + ny * ny) / (4.0 * c.fx.min(c.fy).powi(2));
        if shrink < 0.1 {
            return Err(err(
                &format!("{name}.dist"),
                format!(
                    "k1 = {} is so strongly barrel that the rectified focal length would vanish",
                    c.dist[0]
                ),
            ));
        }
        Ok(())
    }

    /// The extrinsics: a rotation, a horizontal baseline with the right camera on the right.
    fn validate_extrinsics(&self) -> Result<(), (&'static str, String)> {
        let err = |field: &'static str, reason: String| (field, reason);
        let R = m3(&self.R);
        if !R.is_finite()
            || (R * R.transpose() - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .any(|e| e.abs() > 1e-3)
            || (R.determinant() - 1.0).abs() > 1e-3
        {
            return Err(err(
                "stereo.R",
                "not a rotation matrix (R·Rᵀ ≠ I or det ≠ 1)".into(),
            ));
        }
        let T = DVec3::from_array(self.T);
        if !T.is_finite() || T.length() <= 0.0 {
            return Err(err(
                "stereo.T",
                "baseline must be non-zero and finite".into(),
            ));
        }
        // The matcher searches along rows with the right camera to the right of the left
        // one (X_right = R·X_left + T, so T.x < 0): a vertical pair or swapped cameras would
        // give rectified images whose disparities are meaningless.
        if T.x.abs() < T.y.abs().max(T.z.abs()) {
            return Err(err(
                "stereo.T",
                format!(
                    "baseline {:?} is not mainly along x: vigil needs a horizontal stereo pair",
                    self.T
                ),
            ));
        }
        if T.x > 0.0 {
            return Err(err(
                "stereo.T",
                format!(
                    "T.x = {} > 0: the right camera is to the left of the left camera (swap the cameras); X_right = R·X_left + T needs T.x < 0",
                    T.x
                ),
            ));
        }
        Ok(())
    }

    /// Bouguet rectification (as OpenCV `stereoRectify` with CALIB_ZERO_DISPARITY and
    /// alpha = −1, horizontal or vertical pairs) and the remap tables.
    pub fn rectify(&self) -> Rectification {
        let R = m3(&self.R);
        let T = DVec3::from_array(self.T);
        // Half rotation each, so both cameras end up with the same orientation.
        let om = rodrigues_vec(R);
        let r_r = rodrigues_mat(om * -0.5);
        let t = r_r * T;
        let idx = if t.x.abs() > t.y.abs() { 0 } else { 1 };
        let c = t[idx];
        let mut uu = DVec3::ZERO;
        uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
        // Rotate the baseline onto the x (or y) axis.
        let ww = t.cross(uu);
        let nw = ww.length();
        let ww = if nw > 0.0 {
            ww * ((c.abs() / t.length()).acos() / nw)
        } else {
            ww
        };
        let wR = rodrigues_mat(ww);
        let R1 = wR * r_r.transpose();
        let R2 = wR * r_r;
        let t2 = R2 * T;
        let (nx, ny) = (self.width as f64, self.height as f64);
        // Common focal length: the smaller one, shrunk for barrel distortion (as OpenCV).
        let mut f = f64::MAX;
        for c in [&self.left, &self.right] {
            let mut fc = if idx == 0 { c.fy } else { c.fx };
            let dk1 = c.dist[0];
            if dk1 < 0.0 {
                fc *= 1.0 + dk1 * (nx * nx + ny * ny) / (4.0 * fc * fc);
            }
            f = f.min(fc);
        }
        // Principal points that keep each image's corner centroid at the image centre.
        let corners = [
            (0.0, 0.0),
            (nx - 1.0, 0.0),
            (0.0, ny - 1.0),
            (nx - 1.0, ny - 1.0),
        ];
        let mut cc = [(0.0, 0.0); 2];
        for (k, (cam, Rk)) in [(&self.left, R1), (&self.right, R2)]
            .into_iter()
            .enumerate()
        {
            let (mut sx, mut sy) = (0.0, 0.0);
            for &(u, v) in &corners {
                let (x, y) = cam.undistort_pixel(u, v);
                let X = Rk * DVec3::new(x, y, 1.0);
                sx += f * X.x / X.z;
                sy += f * X.y / X.z;
            }
            cc[k] = ((nx - 1.0) / 2.0 - sx / 4.0, (ny - 1.0) / 2.0 - sy / 4.0);
        }
        let cx = (cc[0].0 + cc[1].0) * 0.5;
        let cy = (cc[0].1 + cc[1].1) * 0.5;
        let n = self.width * self.height;
        let mut maps = [vec![0i32; n], vec![0i32; n], vec![0i32; n], vec![0i32; n]];
        let scale = (1 << MAP_BITS) as f64;
        for (k, (cam, Rk)) in [(&self.left, R1), (&self.right, R2)]
            .into_iter()
            .enumerate()
        {
            let Rt = Rk.transpose();
            for v in 0..self.height {
                for u in 0..self.width {
                    let ray = DVec3::new((u as f64 - cx) / f, (v as f64 - cy) / f, 1.0);
                    let X = Rt * ray;
                    let (mx, my) = if X.z > 1e-12 {
                        let (xd, yd) = cam.distort(X.x / X.z, X.y / X.z);
                        (cam.fx * xd + cam.cx, cam.fy * yd + cam.cy)
                    } else {
                        (-1e6, -1e6)
                    };
                    let i = v * self.width + u;
                    maps[2 * k][i] = (mx * scale).round().clamp(-1e9, 1e9) as i32;
                    maps[2 * k + 1][i] = (my * scale).round().clamp(-1e9, 1e9) as i32;
                }
            }
        }
        Rectification {
            width: self.width,
            height: self.height,
            R1: rows(R1),
            R2: rows(R2),
            f,
            cx,
            cy,
            baseline: if idx == 0 { t2.x.abs() } else { t2.y.abs() },
            maps,
        }
    }
}

/// `name: !!opencv-matrix … data: [ … ]` → the data numbers (None when absent).
fn yaml_matrix(text: &str, name: &str) -> Option<Result<Vec<f64>, String>> {
    let key = format!("{name}:");
    let start = text
        .lines()
        .scan(0usize, |off, l| {
            let o = *off;
            *off += l.len() + 1;
            Some((o, l))
        })
        .find(|(_, l)| l.trim_start().starts_with(&key))
        .map(|(o, _)| o)?;
    let rest = &text[start..];
    let d = match rest.find("data:") {
        Some(d) => d,
        None => return Some(Err("no `data:` list".into())),
    };
    let header = &rest[..d];
    let rest = &rest[d + 5..];
    let (open, close) = match (rest.find('['), rest.find(']')) {
        (Some(o), Some(c)) if o < c => (o, c),
        _ => return Some(Err("`data:` is not a [ … ] list".into())),
    };
    let data = match parse_numbers(&rest[open + 1..close]) {
        Ok(v) => v,
        Err(e) => return Some(Err(e)),
    };
    // rows × cols (when given) must match the data.
    let dim = |k: &str| -> Option<Result<usize, String>> {
        let v = header.lines().find_map(|l| {
            l.trim()
                .strip_prefix(k)?
                .trim_start()
                .strip_prefix(':')
                .map(|v| v.trim().to_string())
        })?;
        Some(
            v.parse::<usize>()
                .map_err(|_| format!("`{k}: {v}` is not a whole number")),
        )
    };
    match (dim("rows"), dim("cols")) {
        (Some(Err(e)), _) | (_, Some(Err(e))) => return Some(Err(e)),
        (Some(Ok(r)), Some(Ok(c))) if r.checked_mul(c) != Some(data.len()) => {
            return Some(Err(format!(
                "rows: {r} × cols: {c} does not match the {} numbers in `data:`",
                data.len()
            )))
        }
        _ => {}
    }
    Some(Ok(data))
}

fn parse_numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|x| x.trim())
        .filter(|x| !x.is_empty())
        .map(|x| {
            x.parse::<f64>()
                .map_err(|_| format!("`{x}` is not a number"))
        })
        .collect()
}

fn yaml_scalar(text: &str, name: &str) -> Option<f64> {
    text.lines().find_map(|l| {
        let l = l.trim();
        l.strip_prefix(name)?
            .trim_start()
            .strip_prefix(':')?
            .trim()
            .parse()
            .ok()
    })
}

fn yaml_inline_list(text: &str, name: &str) -> Option<Vec<f64>> {
    text.lines().find_map(|l| {
        let l = l.trim();
        let r = l.strip_prefix(name)?.trim_start().strip_prefix(':')?.trim();
        let r = r.strip_prefix('[')?.strip_suffix(']')?;
        parse_numbers(r).ok()
    })
}

/// Writes a calibration in the vigil TOML format.
pub fn to_toml(c: &Calibration) -> String {
    let cam = |name: &str, k: &Camera| {
        format!(
            "[{name}]\nfx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\ndist = [{:?}, {:?}, {:?}, {:?}, {:?}]\n\n",
            k.fx, k.fy, k.cx, k.cy, k.dist[0], k.dist[1], k.dist[2], k.dist[3], k.dist[4]
        )
    };
    let r = &c.R;
    format!(
        "# vigil stereo calibration: X_right = R * X_left + T (metres)\nimage_size = [{}, {}]\n\n{}{}[stereo]\nR = [[{:?}, {:?}, {:?}], [{:?}, {:?}, {:?}], [{:?}, {:?}, {:?}]]\nT = [{:?}, {:?}, {:?}]\n",
        c.width,
        c.height,
        cam("left", &c.left),
        cam("right", &c.right),
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        c.T[0], c.T[1], c.T[2]
    )
}

/// A path for error messages of in-memory calibrations.
pub fn memory_path() -> PathBuf {
    PathBuf::from("(calibration)")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> String {
        let cam = Camera {
            fx: 300.0,
            fy: 300.0,
            cx: 79.5,
            cy: 59.5,
            dist: [0.0; 5],
        };
        to_toml(&Calibration {
            width: 160,
            height: 120,
            left: cam.clone(),
            right: cam,
            R: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            T: [-0.1, 0.0, 0.0],
        })
    }

    /// The field a TOML error names, for `text`.
    fn field_of(text: &str) -> String {
        match Calibration::from_toml(text, Path::new("c.toml")) {
            Err(StereoError::Calib { field, .. }) => field,
            other => panic!("expected a field error, got {other:?}"),
        }
    }

    #[test]
    fn toml_errors_name_the_dotted_field() {
        let g = good();
        assert!(Calibration::from_toml(&g, Path::new("c.toml")).is_ok());
        // missing key inside a table, wrong type, wrong length, missing table
        let right_cy = g.rfind("cy = ").unwrap();
        let mut no_cy = g.clone();
        no_cy.replace_range(right_cy..right_cy + "cy = 59.5\n".len(), "");
        assert_eq!(field_of(&no_cy), "right.cy");
        assert_eq!(
            field_of(&g.replacen("fx = 300.0", "fx = \"a\"", 1)),
            "left.fx"
        );
        assert_eq!(
            field_of(&g.replacen("T = [-0.1, 0.0, 0.0]", "T = [-0.1, 0.0]", 1)),
            "stereo.T"
        );
        assert_eq!(
            field_of(&g.replacen("image_size = [160, 120]", "image_size = [160]", 1)),
            "image_size"
        );
        let no_stereo = &g[..g.find("[stereo]").unwrap()];
        assert_eq!(field_of(no_stereo), "stereo");
        // values: a zero focal length, a distortion list of 6
        assert_eq!(
            field_of(&g.replacen("fx = 300.0", "fx = 0.0", 1)),
            "left.fx"
        );
        assert_eq!(
            field_of(&g.replacen(
                "dist = [0.0, 0.0, 0.0, 0.0, 0.0]",
                "dist = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
                1
            )),
            "left.dist"
        );
    }
}
