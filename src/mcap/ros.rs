//! The ROS 2 messages vigil reads from robot logs, decoded from CDR (`cdr.rs`):
//! `sensor_msgs/msg/Image`, `sensor_msgs/msg/CompressedImage`, `sensor_msgs/msg/CameraInfo`
//! and `nav_msgs/msg/Odometry`, plus the conversions to vigil's types (gray images, stereo
//! calibration, camera poses). Errors name the field.

use super::cdr::{CdrError, CdrReader, CdrWriter};
use crate::image::Gray8;
use crate::stereo::{Calibration, Camera};
use crate::vista::obstacles::CameraPose;

// ROS 2 schema names vigil decodes.
/// `sensor_msgs/msg/Image`.
pub(crate) const IMAGE: &str = "sensor_msgs/msg/Image";
/// `sensor_msgs/msg/CompressedImage`.
pub(crate) const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// `sensor_msgs/msg/CameraInfo`.
pub(crate) const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// `nav_msgs/msg/Odometry`.
pub(crate) const ODOMETRY: &str = "nav_msgs/msg/Odometry";

/// What a schema name is, accepting both `pkg/msg/Type` and the ROS 1 style `pkg/Type`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// `sensor_msgs/msg/Image`: raw pixels.
    Image,
    /// `sensor_msgs/msg/CompressedImage`: a PNG or JPEG.
    CompressedImage,
    /// `sensor_msgs/msg/CameraInfo`: a camera's calibration.
    CameraInfo,
    /// `nav_msgs/msg/Odometry`: a pose and twist.
    Odometry,
}

impl Kind {
    /// The kind a schema name stands for (`pkg/msg/Type` or `pkg/Type`), or `None`.
    pub fn of_schema(name: &str) -> Option<Self> {
        let n = name.replace("/msg/", "/");
        match n.as_str() {
            "sensor_msgs/Image" => Some(Self::Image),
            "sensor_msgs/CompressedImage" => Some(Self::CompressedImage),
            "sensor_msgs/CameraInfo" => Some(Self::CameraInfo),
            "nav_msgs/Odometry" => Some(Self::Odometry),
            _ => None,
        }
    }

    /// The ROS 2 schema name (`pkg/msg/Type`).
    pub fn schema(self) -> &'static str {
        match self {
            Self::Image => IMAGE,
            Self::CompressedImage => COMPRESSED_IMAGE,
            Self::CameraInfo => CAMERA_INFO,
            Self::Odometry => ODOMETRY,
        }
    }

    /// What vigil uses it for (for `vigil mcap info`).
    pub fn usage(self) -> &'static str {
        match self {
            Self::Image | Self::CompressedImage => {
                "image: vista --left-topic/--right-topic, cml --sonar-topic"
            }
            Self::CameraInfo => "calibration: vista --left-info-topic/--right-info-topic",
            Self::Odometry => "poses: vista --odom-topic",
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    /// `stamp` in nanoseconds since the epoch (`sec · 10⁹ + nanosec`).
    pub stamp_ns: i64,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

fn header(r: &mut CdrReader) -> Result<Header, CdrError> {
    let sec = r.i32("header.stamp.sec")?;
    let at = r.offset();
    let nsec = r.u32("header.stamp.nanosec")?;
    if nsec >= 1_000_000_000 {
        return Err(CdrError {
            field: "header.stamp.nanosec".into(),
            offset: at,
            reason: format!("{nsec} is not below 10⁹"),
        });
    }
    Ok(Header {
        stamp_ns: sec as i64 * 1_000_000_000 + nsec as i64,
        frame_id: r.string("header.frame_id")?,
    })
}

fn write_header(w: &mut CdrWriter, h: &Header) {
    let sec = h.stamp_ns.div_euclid(1_000_000_000);
    let nsec = h.stamp_ns.rem_euclid(1_000_000_000);
    w.i32(sec as i32).u32(nsec as u32).string(&h.frame_id);
}

/// `sensor_msgs/msg/Image` (the pixel bytes borrowed from the message).
#[derive(Clone, Debug, PartialEq)]
pub struct Image<'a> {
    /// Stamp and frame.
    pub header: Header,
    /// Rows (px).
    pub height: u32,
    /// Columns (px).
    pub width: u32,
    /// Pixel encoding (`mono8`, `rgb8`, … see `IMAGE_ENCODINGS`).
    pub encoding: String,
    /// Non-zero when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row (≥ width × bytes per pixel).
    pub step: u32,
    /// The pixel bytes, `height × step`.
    pub data: &'a [u8],
}

/// Pixel encodings [`Image::to_gray`] converts, with their bytes per pixel.
pub(crate) const IMAGE_ENCODINGS: [(&str, usize); 6] = [
    ("mono8", 1),
    ("8UC1", 1),
    ("rgb8", 3),
    ("bgr8", 3),
    ("rgba8", 4),
    ("bgra8", 4),
];

impl<'a> Image<'a> {
    /// Decodes a CDR-encoded message (errors name the field).
    pub(crate) fn decode(b: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(b)?;
        Ok(Self {
            header: header(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }

    /// Serialises (plain little-endian CDR).
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::le();
        write_header(&mut w, &self.header);
        w.u32(self.height)
            .u32(self.width)
            .string(&self.encoding)
            .u8(self.is_bigendian)
            .u32(self.step)
            .bytes(self.data);
        w.finish()
    }

    /// The image as 8-bit gray: `mono8` / `8UC1` as they are, colour through the same luma
    /// conversion as a colour file in a sequence folder ([`Gray8::decode`]). Row padding
    /// (`step` beyond `width · bytes per pixel`) is skipped.
    pub(crate) fn to_gray(&self) -> Result<Gray8, CdrError> {
        let err = |field: &str, reason: String| CdrError {
            field: field.into(),
            offset: 0,
            reason,
        };
        let Some(&(_, bpp)) = IMAGE_ENCODINGS.iter().find(|(e, _)| *e == self.encoding) else {
            return Err(err(
                "encoding",
                format!(
                    "'{}' is not supported (vigil reads {})",
                    self.encoding,
                    IMAGE_ENCODINGS.map(|(e, _)| e).join(", ")
                ),
            ));
        };
        let (w, h) = (self.width as usize, self.height as usize);
        crate::image::check_size("image", w, h).map_err(|e| err("width/height", e.to_string()))?;
        let row = w * bpp;
        let step = self.step as usize;
        if step < row {
            return Err(err(
                "step",
                format!(
                    "{step} bytes per row is less than width {w} × {bpp} bytes ({})",
                    self.encoding
                ),
            ));
        }
        let need = step * h;
        if self.data.len() != need {
            return Err(err(
                "data",
                format!(
                    "{} bytes, but step {step} × height {h} = {need}",
                    self.data.len()
                ),
            ));
        }
        let mut packed = Vec::with_capacity(row * h);
        for y in 0..h {
            packed.extend_from_slice(&self.data[y * step..y * step + row]);
        }
        let bad = |e: String| err("data", e);
        let gray = match self.encoding.as_str() {
            "mono8" | "8UC1" => packed,
            "rgb8" | "bgr8" => {
                if self.encoding == "bgr8" {
                    packed.chunks_exact_mut(3).for_each(|p| p.swap(0, 2));
                }
                let img = image::RgbImage::from_raw(w as u32, h as u32, packed)
                    .ok_or_else(|| bad("RGB buffer size".into()))?;
                image::DynamicImage::ImageRgb8(img).into_luma8().into_raw()
            }
            _ => {
                if self.encoding == "bgra8" {
                    packed.chunks_exact_mut(4).for_each(|p| p.swap(0, 2));
                }
                let img = image::RgbaImage::from_raw(w as u32, h as u32, packed)
                    .ok_or_else(|| bad("RGBA buffer size".into()))?;
                image::DynamicImage::ImageRgba8(img).into_luma8().into_raw()
            }
        };
        Gray8::from_vec(w, h, gray).map_err(|e| bad(e.to_string()))
    }
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Clone, Debug, PartialEq)]
pub struct CompressedImage<'a> {
    /// Stamp and frame.
    pub header: Header,
    /// Compression format (`png`, `jpeg`, possibly with an encoding prefix).
    pub format: String,
    /// The compressed bytes.
    pub data: &'a [u8],
}

impl<'a> CompressedImage<'a> {
    /// Decodes a CDR-encoded message (errors name the field).
    pub(crate) fn decode(b: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(b)?;
        Ok(Self {
            header: header(&mut r)?,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }

    /// Encodes the message as little-endian CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::le();
        write_header(&mut w, &self.header);
        w.string(&self.format).bytes(self.data);
        w.finish()
    }

    /// Decodes a PNG or JPEG payload to gray, as a file of that format in a sequence folder
    /// would be. `format` may be `png` / `jpeg` / `jpg` or the ROS transport form
    /// (`rgb8; jpeg compressed bgr8`); the payload must be of the format named.
    pub(crate) fn to_gray(&self) -> Result<Gray8, CdrError> {
        let err = |field: &str, reason: String| CdrError {
            field: field.into(),
            offset: 0,
            reason,
        };
        let f = self.format.to_ascii_lowercase();
        let want = if f.contains("png") {
            image::ImageFormat::Png
        } else if f.contains("jpeg") || f.contains("jpg") {
            image::ImageFormat::Jpeg
        } else {
            return Err(err(
                "format",
                format!(
                    "'{}' is not supported (vigil reads png and jpeg)",
                    self.format
                ),
            ));
        };
        let got = image::guess_format(self.data).ok();
        if got != Some(want) {
            return Err(err(
                "data",
                format!(
                    "format says {want:?} but the payload is {}",
                    got.map_or("not a recognised image".to_string(), |g| format!("{g:?}"))
                ),
            ));
        }
        Gray8::decode(self.data, std::path::Path::new("(message data)"))
            .map_err(|e| err("data", e.to_string()))
    }
}

/// `sensor_msgs/msg/CameraInfo` (binning and region of interest included, to refuse them).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    /// Stamp and frame.
    pub header: Header,
    /// Calibrated image rows (px).
    pub height: u32,
    /// Calibrated image columns (px).
    pub width: u32,
    /// Distortion model (`plumb_bob`, `rational_polynomial`, …).
    pub distortion_model: String,
    /// Distortion coefficients of `distortion_model`.
    pub d: Vec<f64>,
    /// Intrinsic matrix K (row-major, px).
    pub k: [f64; 9],
    /// Rectification rotation R (row-major).
    pub r: [f64; 9],
    /// Projection matrix P (3×4 row-major, px); `P[0][3]` carries −f·baseline on the right camera.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning (0 or 1: none).
    pub binning_y: u32,
    /// x_offset, y_offset, height, width.
    pub roi: [u32; 4],
    /// Whether `roi` selects a rectified region.
    pub do_rectify: bool,
}

impl CameraInfo {
    /// Decodes a CDR-encoded message (errors name the field).
    pub(crate) fn decode(b: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(b)?;
        Ok(Self {
            header: header(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: [
                r.u32("roi.x_offset")?,
                r.u32("roi.y_offset")?,
                r.u32("roi.height")?,
                r.u32("roi.width")?,
            ],
            do_rectify: r.bool("roi.do_rectify")?,
        })
    }

    /// Encodes the message as little-endian CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::le();
        write_header(&mut w, &self.header);
        w.u32(self.height)
            .u32(self.width)
            .string(&self.distortion_model)
            .f64_seq(&self.d)
            .f64_array(&self.k)
            .f64_array(&self.r)
            .f64_array(&self.p)
            .u32(self.binning_x)
            .u32(self.binning_y);
        for v in self.roi {
            w.u32(v);
        }
        w.bool(self.do_rectify);
        w.finish()
    }

    /// The camera info of a rectified pinhole camera: `K` = `P`'s left block, `R = I`,
    /// no distortion, `P[3] = tx` (`−f·B` for the right camera of a stereo pair).
    pub fn pinhole(width: u32, height: u32, f: f64, cx: f64, cy: f64, tx: f64) -> Self {
        Self {
            header: Header {
                stamp_ns: 0,
                frame_id: String::new(),
            },
            height,
            width,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [f, 0.0, cx, tx, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: [0; 4],
            do_rectify: false,
        }
    }

    /// Checks what vigil cannot use: binning, a region of interest, an unknown distortion
    /// model. The error names the field.
    fn check(&self) -> Result<(), (String, String)> {
        for (f, v) in [("binning_x", self.binning_x), ("binning_y", self.binning_y)] {
            if v > 1 {
                return Err((f.into(), format!("binning {v} is not supported")));
            }
        }
        let [x0, y0, h, w] = self.roi;
        let full =
            (x0, y0) == (0, 0) && (h == 0 || h == self.height) && (w == 0 || w == self.width);
        if !full {
            return Err((
                "roi".into(),
                format!("a region of interest ({w}x{h} at {x0},{y0}) is not supported"),
            ));
        }
        Ok(())
    }

    /// The five distortion coefficients (k1, k2, p1, p2, k3) of `plumb_bob` or of
    /// `rational_polynomial` without its rational terms.
    fn dist5(&self) -> Result<[f64; 5], (String, String)> {
        let m = self.distortion_model.as_str();
        let n_ok = match m {
            "plumb_bob" | "" => self.d.len() <= 5,
            "rational_polynomial" => self.d.len() <= 8 && self.d.iter().skip(5).all(|&v| v == 0.0),
            _ => {
                return if self.d.iter().all(|&v| v == 0.0) {
                    Ok([0.0; 5])
                } else {
                    Err((
                        "distortion_model".into(),
                        format!("'{m}' is not supported (vigil reads plumb_bob, and rational_polynomial without k4–k6)"),
                    ))
                }
            }
        };
        if !n_ok {
            return Err((
                "d".into(),
                format!(
                    "{} coefficients do not fit the {m} model vigil reads (k1, k2, p1, p2, k3)",
                    self.d.len()
                ),
            ));
        }
        let mut d = [0.0; 5];
        for (o, v) in d.iter_mut().zip(&self.d) {
            *o = *v;
        }
        Ok(d)
    }

    /// Whether this camera is already rectified: no distortion, `R = I`, `K` equal to `P`'s
    /// left 3×3 block.
    pub(crate) fn is_rectified(&self) -> bool {
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let pk = [
            self.p[0], self.p[1], self.p[2], self.p[4], self.p[5], self.p[6], self.p[8], self.p[9],
            self.p[10],
        ];
        self.d.iter().all(|&v| v == 0.0) && self.r == eye && self.k == pk
    }
}

/// Whether a stereo calibration is read from the rectified projection matrices (`P`) or
/// from the raw cameras (`K`, `D`, `R` and the baseline in `P`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CalibSource {
    /// `P` when both cameras are already rectified (`CameraInfo::is_rectified`), else raw.
    #[default]
    Auto,
    /// The images are rectified (ROS `image_rect`): only `P` counts.
    Rectified,
    /// The images are raw: `K`, `D`, `R`, `P`; vigil rectifies them.
    Raw,
}

/// vigil's stereo calibration (`X_right = R·X_left + T`) from the two camera infos of a
/// stereo pair. ROS: `R` of each camera rotates it into the common rectified frame, the
/// right `P[3] = Tx = −f'·B` (and `P[7] = Ty`) place the right camera in the left
/// rectified frame: `X_rect,right = X_rect,left + (Tx/f'x, Ty/f'y, 0)`. Hence
/// `R = R_rᵀ·R_l`, `T = R_rᵀ·(Tx/f'x, Ty/f'y, 0)`. With [`CalibSource::Rectified`] both
/// cameras are pinhole `P` cameras with `R = I`. Errors: (field, reason), the field
/// prefixed `left.` / `right.`.
pub(crate) fn stereo_calibration(
    left: &CameraInfo,
    right: &CameraInfo,
    source: CalibSource,
) -> Result<Calibration, (String, String)> {
    for (side, c) in [("left", left), ("right", right)] {
        c.check().map_err(|(f, r)| (format!("{side}.{f}"), r))?;
    }
    if (left.width, left.height) != (right.width, right.height) {
        return Err((
            "right.width/height".into(),
            format!(
                "{}x{}, the left camera is {}x{}",
                right.width, right.height, left.width, left.height
            ),
        ));
    }
    let (fx, fy) = (right.p[0], right.p[5]);
    if !(fx.is_finite() && fx > 0.0 && fy.is_finite() && fy > 0.0) {
        return Err((
            "right.p".into(),
            format!("focal lengths P[0] = {fx}, P[5] = {fy} must be positive"),
        ));
    }
    let (tx, ty) = (right.p[3], right.p[7]);
    if tx == 0.0 {
        return Err((
            "right.p[3]".into(),
            "Tx = 0: no baseline (is this the left camera's info, or a mono camera?)".into(),
        ));
    }
    let t_rect = [tx / fx, ty / fy, 0.0];
    let rectified = match source {
        CalibSource::Rectified => true,
        CalibSource::Raw => false,
        CalibSource::Auto => left.is_rectified() && right.is_rectified(),
    };
    let pin = |c: &CameraInfo| Camera {
        fx: c.p[0],
        fy: c.p[5],
        cx: c.p[2],
        cy: c.p[6],
        dist: [0.0; 5],
    };
    let eye = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let (lc, rc, r, t) = if rectified {
        (pin(left), pin(right), eye, t_rect)
    } else {
        let cam = |side: &str, c: &CameraInfo| -> Result<Camera, (String, String)> {
            Ok(Camera {
                fx: c.k[0],
                fy: c.k[4],
                cx: c.k[2],
                cy: c.k[5],
                dist: c.dist5().map_err(|(f, r)| (format!("{side}.{f}"), r))?,
            })
        };
        let m = |a: &[f64; 9]| nalgebra::Matrix3::from_row_slice(a);
        let (rl, rr) = (m(&left.r), m(&right.r));
        let rt = rr.transpose();
        let rot = rt * rl;
        let tv = rt * nalgebra::Vector3::from(t_rect);
        let mut r = eye;
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = rot[(i, j)];
            }
        }
        (
            cam("left", left)?,
            cam("right", right)?,
            r,
            [tv.x, tv.y, tv.z],
        )
    };
    Ok(Calibration {
        width: left.width as usize,
        height: left.height as usize,
        left: lc,
        right: rc,
        R: r,
        T: t,
    })
}

/// `nav_msgs/msg/Odometry` (pose and twist with their covariances).
#[derive(Clone, Debug, PartialEq)]
pub struct Odometry {
    /// Stamp and the frame of the pose.
    pub header: Header,
    /// Frame of the twist.
    pub child_frame_id: String,
    /// Position (x, y, z) in m.
    pub position: [f64; 3],
    /// x, y, z, w.
    pub orientation: [f64; 4],
    /// 6×6 row-major covariance of (x, y, z, roll, pitch, yaw).
    pub pose_covariance: [f64; 36],
    /// Linear velocity (m/s) in `child_frame_id`.
    pub linear: [f64; 3],
    /// Angular velocity (rad/s) in `child_frame_id`.
    pub angular: [f64; 3],
    /// 6×6 row-major covariance of the twist.
    pub twist_covariance: [f64; 36],
}

impl Odometry {
    /// Decodes a CDR-encoded message (errors name the field).
    pub(crate) fn decode(b: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(b)?;
        Ok(Self {
            header: header(&mut r)?,
            child_frame_id: r.string("child_frame_id")?,
            position: r.f64_array("pose.pose.position")?,
            orientation: r.f64_array("pose.pose.orientation")?,
            pose_covariance: r.f64_array("pose.covariance")?,
            linear: r.f64_array("twist.twist.linear")?,
            angular: r.f64_array("twist.twist.angular")?,
            twist_covariance: r.f64_array("twist.covariance")?,
        })
    }

    /// Encodes the message as little-endian CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::le();
        write_header(&mut w, &self.header);
        w.string(&self.child_frame_id)
            .f64_array(&self.position)
            .f64_array(&self.orientation)
            .f64_array(&self.pose_covariance)
            .f64_array(&self.linear)
            .f64_array(&self.angular)
            .f64_array(&self.twist_covariance);
        w.finish()
    }

    /// An odometry message with the given pose and zero twist / covariances.
    pub fn at(stamp_ns: i64, frame_id: &str, position: [f64; 3], orientation: [f64; 4]) -> Self {
        Self {
            header: Header {
                stamp_ns,
                frame_id: frame_id.into(),
            },
            child_frame_id: String::new(),
            position,
            orientation,
            pose_covariance: [0.0; 36],
            linear: [0.0; 3],
            angular: [0.0; 3],
            twist_covariance: [0.0; 36],
        }
    }
}

/// How the orientation of an odometry pose relates to the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OdomFrame {
    /// REP 103 body axes (x forward, y left, z up): the camera looks along body x.
    #[default]
    Body,
    /// REP 103 optical axes (x right, y down, z forward): the camera frame itself.
    Optical,
}

impl OdomFrame {
    /// Parses "body" or "optical".
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "body" => Ok(Self::Body),
            "optical" => Ok(Self::Optical),
            _ => Err(format!("'{s}': expected body or optical")),
        }
    }

    /// The world-from-camera rotation (columns right, down, forward) of a world-from-pose
    /// rotation `m` (rows of a 3×3 matrix).
    pub(crate) fn camera_rotation(self, m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
        match self {
            Self::Optical => *m,
            // right = −y_body, down = −z_body, forward = x_body.
            Self::Body => {
                let mut r = [[0.0; 3]; 3];
                for i in 0..3 {
                    r[i] = [-m[i][1], -m[i][2], m[i][0]];
                }
                r
            }
        }
    }

    /// The inverse of [`Self::camera_rotation`].
    pub(crate) fn pose_rotation(self, r: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
        match self {
            Self::Optical => *r,
            Self::Body => {
                let mut m = [[0.0; 3]; 3];
                for i in 0..3 {
                    m[i] = [r[i][2], -r[i][0], -r[i][1]];
                }
                m
            }
        }
    }
}

/// The camera pose of an odometry pose (position, orientation x, y, z, w; the world frame
/// x east, y north, z up as REP 103 ENU). The quaternion is normalised; a zero or
/// non-finite one is an error.
pub fn camera_pose(
    position: [f64; 3],
    q: [f64; 4],
    frame: OdomFrame,
) -> Result<CameraPose, (String, String)> {
    if !position.iter().all(|v| v.is_finite()) {
        return Err((
            "pose.pose.position".into(),
            format!("{position:?} is not finite"),
        ));
    }
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(n.is_finite() && n > 1e-9) {
        return Err((
            "pose.pose.orientation".into(),
            format!("{q:?} is not a rotation (norm {n})"),
        ));
    }
    let [x, y, z, w] = q.map(|v| v / n);
    let m = crate::vista::sim::sequence::matrix_from_quaternion([w, x, y, z]);
    let r = frame.camera_rotation(&m);
    let (heading_deg, pitch_deg, roll_deg) = crate::vista::sim::sequence::hpr_from_matrix(&r)
        .map_err(|why| ("pose.pose.orientation".to_string(), why))?;
    Ok(CameraPose {
        position,
        heading_deg,
        pitch_deg,
        roll_deg,
    })
}

/// The odometry orientation (x, y, z, w) of a camera pose: the inverse of [`camera_pose`].
pub(crate) fn pose_quaternion(p: &CameraPose, frame: OdomFrame) -> [f64; 4] {
    let rwc = p.R_wc();
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = rwc[(i, j)];
        }
    }
    let m = frame.pose_rotation(&r);
    let q = nalgebra::UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_fn(|i, j| m[i][j]));
    [q.i, q.j, q.k, q.w]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hdr(ns: i64) -> Header {
        Header {
            stamp_ns: ns,
            frame_id: "cam".into(),
        }
    }

    #[test]
    fn image_encodings_and_padding() {
        // 3×2 RGB with 2 padding bytes per row.
        let px = [[10u8, 20, 30], [200, 100, 50], [0, 0, 255]];
        let mut rgb = Vec::new();
        let mut bgr = Vec::new();
        for _ in 0..2 {
            for p in px {
                rgb.extend_from_slice(&p);
                bgr.extend_from_slice(&[p[2], p[1], p[0]]);
            }
            rgb.extend_from_slice(&[0xee, 0xee]);
            bgr.extend_from_slice(&[0xee, 0xee]);
        }
        let im = |enc: &str, data: &'static [u8]| Image {
            header: hdr(5),
            height: 2,
            width: 3,
            encoding: enc.into(),
            is_bigendian: 0,
            step: 11,
            data,
        };
        let rgb: &'static [u8] = Box::leak(rgb.into_boxed_slice());
        let bgr: &'static [u8] = Box::leak(bgr.into_boxed_slice());
        let enc = im("rgb8", rgb).encode();
        let a = Image::decode(&enc).unwrap();
        assert_eq!(a.header, hdr(5));
        let ga = a.to_gray().unwrap();
        let gb = Image::decode(&im("bgr8", bgr).encode())
            .unwrap()
            .to_gray()
            .unwrap();
        assert_eq!(ga, gb);
        // Same luma as the image crate's, i.e. as a colour PNG in a folder.
        let mut packed = Vec::new();
        for p in px {
            packed.extend_from_slice(&p);
        }
        let want = image::DynamicImage::ImageRgb8(image::RgbImage::from_raw(3, 1, packed).unwrap())
            .into_luma8()
            .into_raw();
        assert_eq!(&ga.data[..3], &want[..]);
        assert_eq!(&ga.data[3..], &want[..]);
        // mono8 with padding.
        let mono: &'static [u8] = &[1, 2, 3, 99, 4, 5, 6, 99];
        let m = Image {
            step: 4,
            ..im("mono8", mono)
        };
        let g = m.to_gray().unwrap();
        assert_eq!(g.data, vec![1, 2, 3, 4, 5, 6]);
        // Errors name the field.
        let e = Image {
            step: 2,
            ..m.clone()
        }
        .to_gray()
        .unwrap_err();
        assert_eq!(e.field, "step");
        let e = Image {
            height: 3,
            ..m.clone()
        }
        .to_gray()
        .unwrap_err();
        assert_eq!(e.field, "data");
        let e = Image {
            encoding: "mono16".into(),
            ..m.clone()
        }
        .to_gray()
        .unwrap_err();
        assert!(e.field == "encoding" && e.reason.contains("mono16"), "{e}");
    }

    #[test]
    fn camera_info_round_trip_and_stereo_cases() {
        let l = CameraInfo::pinhole(320, 240, 317.5, 159.5, 119.5, 0.0);
        let r = CameraInfo::pinhole(320, 240, 317.5, 159.5, 119.5, -317.5 * 0.4);
        assert_eq!(CameraInfo::decode(&r.encode()).unwrap(), r);
        let c = stereo_calibration(&l, &r, CalibSource::Auto).unwrap();
        assert_eq!(c.T, [-0.4, 0.0, 0.0]);
        assert_eq!(c.left, c.right);
        assert!(crate::vista::sim::sequence::is_rectified(&c));
        // Raw cameras: a right camera rotated by 2° about y and distortion.
        let a = 2f64.to_radians();
        let (s, co) = a.sin_cos();
        let mut l2 = l.clone();
        l2.d = vec![0.01, -0.002, 0.0, 0.0, 0.0];
        l2.r = [co, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, co];
        let mut r2 = r.clone();
        r2.d = vec![0.02, 0.0, 0.0, 0.0, 0.0];
        let c2 = stereo_calibration(&l2, &r2, CalibSource::Auto).unwrap();
        assert_eq!(c2.left.dist[0], 0.01);
        // R = R_rᵀ R_l = R_l here; T = R_rᵀ (−B, 0, 0) = (−B, 0, 0).
        assert!((c2.R[0][2] - s).abs() < 1e-12 && (c2.R[2][0] + s).abs() < 1e-12);
        assert!((c2.T[0] + 0.4).abs() < 1e-12);
        c2.validate(std::path::Path::new("x")).unwrap();
        // Forced rectified: distortion ignored, R = I.
        let c3 = stereo_calibration(&l2, &r2, CalibSource::Rectified).unwrap();
        assert_eq!(c3.left.dist, [0.0; 5]);
        // Errors.
        let e = stereo_calibration(&l, &l, CalibSource::Auto).unwrap_err();
        assert_eq!(e.0, "right.p[3]");
        let mut b = r.clone();
        b.binning_x = 2;
        assert_eq!(
            stereo_calibration(&l, &b, CalibSource::Auto).unwrap_err().0,
            "right.binning_x"
        );
        let mut f = l2.clone();
        f.distortion_model = "equidistant".into();
        assert_eq!(
            stereo_calibration(&f, &r2, CalibSource::Raw).unwrap_err().0,
            "left.distortion_model"
        );
        let mut t = CameraInfo::decode(&r.encode()).unwrap();
        t.width = 640;
        assert!(stereo_calibration(&l, &t, CalibSource::Auto)
            .unwrap_err()
            .0
            .contains("width"));
    }

    #[test]
    fn odometry_round_trip_and_camera_pose_conventions() {
        let p = CameraPose {
            position: [1.0, -2.0, 6.0],
            heading_deg: 37.0,
            pitch_deg: -4.0,
            roll_deg: 3.0,
        };
        for frame in [OdomFrame::Body, OdomFrame::Optical] {
            let q = pose_quaternion(&p, frame);
            let o = Odometry::at(123, "odom", p.position, q);
            let d = Odometry::decode(&o.encode()).unwrap();
            assert_eq!(d, o);
            let back = camera_pose(d.position, d.orientation, frame).unwrap();
            assert!((back.R_wc() - p.R_wc()).abs().max() < 1e-12, "{frame:?}");
        }
        // Body convention: the identity quaternion looks east (heading 90°), level.
        let e = camera_pose([0.0; 3], [0.0, 0.0, 0.0, 1.0], OdomFrame::Body).unwrap();
        assert!((e.heading_deg - 90.0).abs() < 1e-9 && e.pitch_deg.abs() < 1e-9);
        assert!(e.roll_deg.abs() < 1e-9, "{e:?}");
        let z = camera_pose([0.0; 3], [0.0; 4], OdomFrame::Body).unwrap_err();
        assert_eq!(z.0, "pose.pose.orientation");
        // Nanoseconds ≥ 10⁹ are refused.
        let mut w = CdrWriter::le();
        w.i32(1).u32(1_000_000_000).string("odom");
        let e = Odometry::decode(&w.finish()).unwrap_err();
        assert_eq!(e.field, "header.stamp.nanosec");
        // Truncated odometry names the field it stopped in.
        let full = Odometry::at(0, "odom", [0.0; 3], [0.0, 0.0, 0.0, 1.0]).encode();
        let e = Odometry::decode(&full[..60]).unwrap_err();
        assert!(e.field.starts_with("pose."), "{e}");
    }

    #[test]
    fn compressed_png_and_jpeg() {
        let mut g = Gray8::new(16, 8).unwrap();
        for (i, v) in g.data.iter_mut().enumerate() {
            *v = (i * 7 % 251) as u8;
        }
        let mut png = std::io::Cursor::new(Vec::new());
        image::GrayImage::from_raw(16, 8, g.data.clone())
            .unwrap()
            .write_to(&mut png, image::ImageFormat::Png)
            .unwrap();
        let png = png.into_inner();
        let c = CompressedImage {
            header: hdr(1),
            format: "mono8; png compressed".into(),
            data: &png,
        };
        let enc = c.encode();
        let d = CompressedImage::decode(&enc).unwrap();
        assert_eq!(d.to_gray().unwrap(), g);
        let mut jpg = std::io::Cursor::new(Vec::new());
        image::GrayImage::from_raw(16, 8, g.data.clone())
            .unwrap()
            .write_to(&mut jpg, image::ImageFormat::Jpeg)
            .unwrap();
        let jpg = jpg.into_inner();
        let j = CompressedImage {
            header: hdr(1),
            format: "jpeg".into(),
            data: &jpg,
        };
        let want = Gray8::decode(&jpg, std::path::Path::new("x")).unwrap();
        assert_eq!(j.to_gray().unwrap(), want);
        // Declared jpeg, payload png: refused.
        let e = CompressedImage {
            data: &png,
            ..j.clone()
        }
        .to_gray()
        .unwrap_err();
        assert!(e.field == "data" && e.reason.contains("Png"), "{e}");
        let e = CompressedImage {
            format: "tiff".into(),
            ..j
        }
        .to_gray()
        .unwrap_err();
        assert_eq!(e.field, "format");
    }
}
