//! The sonar frame format: an 8-bit image plus a TOML sidecar with time, geometry and
//! sensor kind; sequences (a folder of frames plus optional ground truth); pixel ↔ metre
//! conversion including the per-pixel cell area.
//!
//! # Sidecar (`<stem>.toml`, next to the image `<stem>.png`)
//!
//! ```toml
//! time = 12.0                 # seconds, finite; strictly increasing within a sequence
//! sensor = "mechanical"       # "mechanical" | "multibeam" | "sidescan"
//! image = "frame_0006.png"    # optional; default: the sidecar's stem + .png/.pgm/.jpg
//! scan_duration = 2.0         # optional, s, ≥ 0: time to sweep the sector (mechanical heads)
//! sweep = "left_to_right"     # optional: "left_to_right" (column 0 first, default) |
//!                             # "right_to_left" (last column first; alternating heads)
//!
//! [geometry]                  # polar sector (mechanical, multibeam)
//! kind = "polar"
//! range_min = 0.1             # m, ≥ 0: near edge of row 0
//! range_max = 5.0             # m, > range_min: far edge of the last row
//! bearing_start = 0.7854      # rad, left edge of column 0 (bearings CCW, + = port/left)
//! bearing_end = -0.7854       # rad, right edge of the last column; |span| ≤ 2π, ≠ 0
//! beams = 90                  # columns, must equal the image width
//! range_bins = 100            # rows, must equal the image height
//! ```
//!
//! A side-scan frame (rows = pings, columns = slant-range samples, near range at column 0):
//!
//! ```toml
//! time = 0.0
//! sensor = "sidescan"
//! [geometry]
//! kind = "sidescan"
//! samples = 480               # columns = image width
//! pings = 320                 # rows = image height
//! sample_spacing = 0.05       # m of slant range per column, > 0
//! ping_spacing = 0.05         # m of along-track travel per row, > 0
//! range_offset = 0.0          # optional, m: slant range at the near edge of column 0
//! altitude = 0.0              # optional, m: height above a flat bottom (slant → ground)
//! side = "port"               # optional: "port" (y > 0, default) | "starboard" (y < 0)
//! ```
//!
//! Pixel coordinates are *index coordinates*: pixel (column i, row j) has its centre at
//! (i, j), so a component's centroid Σx/n, Σy/n is used as is. Positions are in metres
//! relative to the sonar head: x forward, y to the left. Polar: pixel (i, j) lies at range
//! r = range_min + (j + ½)·Δr and bearing θ = bearing_start + (i + ½)·Δθ with
//! Δr = (range_max − range_min)/rows, Δθ = (bearing_end − bearing_start)/columns, so
//! (x, y) = (r cos θ, r sin θ); its cell area is r·Δr·|Δθ|. Side-scan: x = j·ping_spacing
//! (positions relative to the head at ping 0, the frame's time), slant range
//! s = range_offset + (i + ½)·sample_spacing, ground range g = √(s² − altitude²) and
//! y = +g (port) or −g (starboard).
//!
//! # Sequence
//!
//! A folder holding frames (every `*.toml` file in it except `sequence.toml` is a sidecar;
//! frames are taken in file name order and their times must strictly increase), optionally
//! `truth.json` (see [`SonarTruth`]) and `sequence.toml` (recommended pipeline settings, see
//! [`crate::sonar::settings::SequenceSettings`]).

use crate::error::ImageError;
use crate::image::Gray8;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};

/// Errors reading or validating sonar frames and sequences. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SonarError {
    /// A file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A sidecar is not valid TOML or has a field of the wrong type.
    #[error("{path}: not valid TOML or a field of the wrong type: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// A required sidecar field is missing.
    #[error("{path}: field `{field}` is missing")]
    Missing {
        /// The file.
        path: PathBuf,
        /// The missing field.
        field: &'static str,
    },
    /// A sidecar field has an invalid value.
    #[error("{path}: field `{field}`: {reason}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field.
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// The `sensor` field names no known sensor kind.
    #[error("{path}: field `sensor`: unknown sensor kind '{value}' (expected mechanical, multibeam or sidescan)")]
    UnknownSensor {
        /// The file.
        path: PathBuf,
        /// The value given.
        value: String,
    },
    #[error(
        "{path}: field `geometry.kind`: unknown geometry '{value}' (expected polar or sidescan)"
    )]
    /// The `geometry.kind` field names no known geometry.
    UnknownGeometry {
        /// The file.
        path: PathBuf,
        /// The value given.
        value: String,
    },
    /// The image size disagrees with the sidecar's geometry.
    #[error("{path}: image {image} is {width}x{height} but the sidecar says {field} = {expected}")]
    SizeMismatch {
        /// The sidecar.
        path: PathBuf,
        /// The image.
        image: PathBuf,
        /// The sidecar field the size contradicts.
        field: &'static str,
        /// Its value.
        expected: usize,
        /// The image's width (px).
        width: usize,
        /// The image's height (px).
        height: usize,
    },
    /// An image has no sidecar.
    #[error("{path}: no sidecar found (looked for {sidecar})")]
    NoSidecar {
        /// The image.
        path: PathBuf,
        /// The sidecar path looked for.
        sidecar: PathBuf,
    },
    /// A sidecar has no image.
    #[error("{path}: no image found for this sidecar (field `image` unset; tried {tried})")]
    NoImage {
        /// The sidecar.
        path: PathBuf,
        /// The image paths tried.
        tried: String,
    },
    /// An image could not be decoded.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// A sequence folder holds no frames.
    #[error("{path}: sequence holds no frames (no *.toml sidecars)")]
    EmptySequence {
        /// The folder.
        path: PathBuf,
    },
    /// A frame's time is not after the previous frame's.
    #[error("{path}: field `time`: {time} is not after {prev} of the previous frame {prev_path} (frames must be in time order)")]
    TimeOrder {
        /// The sidecar.
        path: PathBuf,
        /// Its time (s).
        time: f64,
        /// The previous frame's time (s).
        prev: f64,
        /// The previous frame's sidecar.
        prev_path: PathBuf,
    },
    /// The ground-truth file is invalid.
    #[error("{path}: ground truth: {reason}")]
    Truth {
        /// The ground-truth file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// The front end failed on a frame.
    #[error("{path}: front end failed: {reason}")]
    FrontEnd {
        /// The frame.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// Writing an output file failed.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
}

/// Largest magnitude of a sidecar geometry number (metres or radians): 100 km.
pub(crate) const MAX_GEOMETRY_VALUE: f64 = 1e5;

/// Sensor kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sensor {
    /// Mechanically scanned sector sonar (e.g. Tritech, 5 m, one sector every 2 s).
    Mechanical,
    /// Electronically scanned multibeam (e.g. SeaBat 6012, 60 beams over 90°).
    Multibeam,
    /// Side-scan: rows are pings, columns slant-range samples.
    #[serde(rename = "sidescan")]
    SideScan,
}

impl Sensor {
    /// Parses "mechanical", "multibeam" or "sidescan" (any case; also "side-scan"); else `None`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "mechanical" => Some(Self::Mechanical),
            "multibeam" => Some(Self::Multibeam),
            "sidescan" | "side-scan" | "side_scan" => Some(Self::SideScan),
            _ => None,
        }
    }
    /// The sidecar name ("mechanical", "multibeam", "sidescan").
    pub fn name(self) -> &'static str {
        match self {
            Self::Mechanical => "mechanical",
            Self::Multibeam => "multibeam",
            Self::SideScan => "sidescan",
        }
    }
}

/// Which side a side-scan channel looks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// Looks to port (left).
    Port,
    /// Looks to starboard (right).
    Starboard,
}

/// Polar sector geometry: rows = range bins near → far, columns = beams across the span.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Polar {
    /// Range of the near edge of row 0 (m, ≥ 0).
    pub range_min: f64,
    /// Range of the far edge of the last row (m, > `range_min`).
    pub range_max: f64,
    /// Bearing of the left edge of column 0 (rad, CCW from forward, + = left).
    pub bearing_start: f64,
    /// Bearing of the right edge of the last column.
    pub bearing_end: f64,
    /// Number of columns (beams).
    pub beams: usize,
    /// Number of rows (range bins).
    pub range_bins: usize,
}

/// Rectangular side-scan geometry: rows = pings, columns = slant-range samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SideScan {
    /// Number of columns (slant-range samples).
    pub samples: usize,
    /// Number of rows (pings).
    pub pings: usize,
    /// Slant range per sample (m).
    pub sample_spacing: f64,
    /// Along-track distance between pings (m).
    pub ping_spacing: f64,
    /// Slant range of sample 0 (m).
    pub range_offset: f64,
    /// Height of the transducer above the bottom (m).
    pub altitude: f64,
    /// Which side the channel looks to.
    pub side: Side,
}

/// Frame geometry.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Geometry {
    /// A polar sector (mechanical and multibeam heads).
    Polar(Polar),
    /// A side-scan channel.
    #[serde(rename = "sidescan")]
    SideScan(SideScan),
}

impl Polar {
    /// A sector of `span` radians centred on the heading.
    pub fn sector(
        range_min: f64,
        range_max: f64,
        span: f64,
        beams: usize,
        range_bins: usize,
    ) -> Self {
        Self {
            range_min,
            range_max,
            bearing_start: span / 2.0,
            bearing_end: -span / 2.0,
            beams,
            range_bins,
        }
    }
    /// Range step per row (m).
    pub fn dr(&self) -> f64 {
        (self.range_max - self.range_min) / self.range_bins as f64
    }
    /// Signed bearing step per column.
    pub(crate) fn dtheta(&self) -> f64 {
        (self.bearing_end - self.bearing_start) / self.beams as f64
    }
    /// Range (m) of the centre of row `py` (fractional rows allowed).
    pub fn range_of_row(&self, py: f64) -> f64 {
        self.range_min + (py + 0.5) * self.dr()
    }
    /// Bearing (rad) of the centre of column `px` (fractional columns allowed).
    pub fn bearing_of_col(&self, px: f64) -> f64 {
        self.bearing_start + (px + 0.5) * self.dtheta()
    }
}

impl Geometry {
    /// Image width the geometry expects (beams or samples).
    pub fn width(&self) -> usize {
        match self {
            Geometry::Polar(p) => p.beams,
            Geometry::SideScan(s) => s.samples,
        }
    }
    /// Image height the geometry expects (range bins or pings).
    pub fn height(&self) -> usize {
        match self {
            Geometry::Polar(p) => p.range_bins,
            Geometry::SideScan(s) => s.pings,
        }
    }

    /// A pixel-unit geometry for bare images: side-scan with 1 m per pixel, so positions are
    /// in pixels (x = row, y = column + ½).
    pub fn pixels(width: usize, height: usize) -> Self {
        Geometry::SideScan(SideScan {
            samples: width,
            pings: height,
            sample_spacing: 1.0,
            ping_spacing: 1.0,
            range_offset: 0.0,
            altitude: 0.0,
            side: Side::Port,
        })
    }

    /// (range, bearing) of index coordinates (px = column, py = row). For side-scan the
    /// range is the ground range and the bearing ±90°.
    pub fn range_bearing(&self, px: f64, py: f64) -> (f64, f64) {
        match self {
            Geometry::Polar(p) => (p.range_of_row(py), p.bearing_of_col(px)),
            Geometry::SideScan(_) => {
                let [x, y] = self.pixel_to_head(px, py);
                (x.hypot(y), y.atan2(x))
            }
        }
    }

    /// Head-frame position (m; x forward, y left) of index coordinates (px, py).
    pub fn pixel_to_head(&self, px: f64, py: f64) -> [f64; 2] {
        match self {
            Geometry::Polar(p) => {
                let r = p.range_of_row(py);
                let th = p.bearing_of_col(px);
                [r * th.cos(), r * th.sin()]
            }
            Geometry::SideScan(s) => {
                let slant = s.range_offset + (px + 0.5) * s.sample_spacing;
                let g = ground(slant, s.altitude);
                let y = match s.side {
                    Side::Port => g,
                    Side::Starboard => -g,
                };
                [py * s.ping_spacing, y]
            }
        }
    }

    /// Inverse of [`pixel_to_head`](Self::pixel_to_head): index coordinates of a head-frame
    /// point, `None` when it lies outside the frame's footprint.
    pub(crate) fn head_to_pixel(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let (w, h) = (self.width() as f64, self.height() as f64);
        let (px, py) = match self {
            Geometry::Polar(p) => {
                let r = x.hypot(y);
                let th = y.atan2(x);
                // Bring θ into the span's branch: choose the representative closest to the
                // span's middle.
                let mid = 0.5 * (p.bearing_start + p.bearing_end);
                let th = mid + wrap_pi(th - mid);
                let py = (r - p.range_min) / p.dr() - 0.5;
                let px = (th - p.bearing_start) / p.dtheta() - 0.5;
                (px, py)
            }
            Geometry::SideScan(s) => {
                let g = match s.side {
                    Side::Port => y,
                    Side::Starboard => -y,
                };
                if g < 0.0 {
                    return None;
                }
                let slant = (g * g + s.altitude * s.altitude).sqrt();
                let px = (slant - s.range_offset) / s.sample_spacing - 0.5;
                (px, x / s.ping_spacing)
            }
        };
        if px >= -0.5 && px < w - 0.5 && py >= -0.5 && py < h - 0.5 {
            Some([px, py])
        } else {
            None
        }
    }

    /// Jacobian ∂(x, y)/∂(px, py) of [`pixel_to_head`](Self::pixel_to_head) (m per pixel).
    pub(crate) fn jacobian(&self, px: f64, py: f64) -> [[f64; 2]; 2] {
        match self {
            Geometry::Polar(p) => {
                let r = p.range_of_row(py);
                let th = p.bearing_of_col(px);
                let (s, c) = th.sin_cos();
                let (dt, dr) = (p.dtheta(), p.dr());
                [[-r * s * dt, c * dr], [r * c * dt, s * dr]]
            }
            Geometry::SideScan(s) => {
                let slant = s.range_offset + (px + 0.5) * s.sample_spacing;
                let g = ground(slant, s.altitude);
                let dg = if g > 0.0 {
                    slant / g * s.sample_spacing
                } else {
                    0.0
                };
                let dy = match s.side {
                    Side::Port => dg,
                    Side::Starboard => -dg,
                };
                [[0.0, s.ping_spacing], [dy, 0.0]]
            }
        }
    }

    /// Area in m² of the cell of pixel (column `px`, row `py`): r·Δr·|Δθ| for polar
    /// (exactly the annular sector), ping spacing × ground-range width for side-scan.
    pub(crate) fn cell_area(&self, px: f64, py: f64) -> f64 {
        match self {
            Geometry::Polar(p) => p.range_of_row(py) * p.dr() * p.dtheta().abs(),
            Geometry::SideScan(s) => {
                let near = s.range_offset + px * s.sample_spacing;
                let far = near + s.sample_spacing;
                s.ping_spacing * (ground(far, s.altitude) - ground(near.max(0.0), s.altitude))
            }
        }
    }

    /// Largest range seen by the frame (m).
    pub(crate) fn max_range(&self) -> f64 {
        match self {
            Geometry::Polar(p) => p.range_max,
            Geometry::SideScan(s) => ground(
                s.range_offset + s.samples as f64 * s.sample_spacing,
                s.altitude,
            ),
        }
    }
}

fn ground(slant: f64, altitude: f64) -> f64 {
    (slant * slant - altitude * altitude).max(0.0).sqrt()
}

pub use crate::geometry::wrap_angle as wrap_pi;

/// World point → head frame of pose (x, y, ψ).
pub fn to_head(pose: [f64; 3], p: [f64; 2]) -> [f64; 2] {
    let (s, c) = pose[2].sin_cos();
    let (dx, dy) = (p[0] - pose[0], p[1] - pose[1]);
    [c * dx + s * dy, -s * dx + c * dy]
}

/// Head frame → world.
pub fn to_world(pose: [f64; 3], z: [f64; 2]) -> [f64; 2] {
    let (s, c) = pose[2].sin_cos();
    [pose[0] + c * z[0] - s * z[1], pose[1] + s * z[0] + c * z[1]]
}

/// The parsed, validated sidecar.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameMeta {
    /// Acquisition time of the frame (s; the sweep start for mechanical heads).
    pub time: f64,
    /// Sensor kind.
    pub sensor: Sensor,
    /// Image geometry.
    pub geometry: Geometry,
    /// Image file name, relative to the sidecar's folder.
    pub image: Option<String>,
    /// Sweep time across the columns (mechanical heads; 0 = instantaneous).
    pub scan_duration: f64,
    /// Which column the sweep acquires first.
    pub sweep: Sweep,
}

/// Sweep direction of a mechanical head within one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sweep {
    /// Column 0 (bearing_start) first.
    #[default]
    LeftToRight,
    /// The last column (bearing_end) first.
    RightToLeft,
}

impl Sweep {
    /// `left_to_right` / `right_to_left` (also with hyphens); anything else is `None`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().replace('-', "_").as_str() {
            "left_to_right" => Some(Self::LeftToRight),
            "right_to_left" => Some(Self::RightToLeft),
            _ => None,
        }
    }
    /// The sidecar name ("left_to_right" or "right_to_left").
    pub fn name(self) -> &'static str {
        match self {
            Self::LeftToRight => "left_to_right",
            Self::RightToLeft => "right_to_left",
        }
    }
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSidecar {
    #[serde(skip_serializing_if = "Option::is_none")]
    version: Option<u32>,
    time: Option<f64>,
    sensor: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    image: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    scan_duration: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sweep: Option<toml::Value>,
    geometry: Option<RawGeometry>,
}

#[derive(Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
struct RawGeometry {
    kind: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    range_min: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    range_max: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bearing_start: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bearing_end: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    beams: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    range_bins: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    samples: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pings: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    sample_spacing: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ping_spacing: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    range_offset: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    altitude: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    side: Option<String>,
}

/// The field checks of one sidecar: every error names the file and the field.
struct Fields<'a> {
    path: &'a Path,
}

impl Fields<'_> {
    fn field(&self, field: &'static str, reason: String) -> SonarError {
        SonarError::Field {
            path: self.path.into(),
            field,
            reason,
        }
    }

    fn missing(&self, field: &'static str) -> SonarError {
        SonarError::Missing {
            path: self.path.into(),
            field,
        }
    }

    /// A required geometry number. Every geometry number is a distance (m) or an angle
    /// (rad): a magnitude above [`MAX_GEOMETRY_VALUE`] is a unit or typing error and would
    /// overflow later (1e300² = inf).
    fn req_f(&self, v: Option<f64>, name: &'static str) -> Result<f64, SonarError> {
        let v = v.ok_or_else(|| self.missing(name))?;
        if !v.is_finite() {
            return Err(self.field(name, format!("{v} is not a finite number")));
        }
        if v.abs() > MAX_GEOMETRY_VALUE {
            return Err(self.field(
                name,
                format!("{v} is out of range (|value| ≤ {MAX_GEOMETRY_VALUE})"),
            ));
        }
        Ok(v)
    }

    /// An optional geometry number that is not negative (`default` when absent).
    fn opt_nonneg(
        &self,
        v: Option<f64>,
        name: &'static str,
        default: f64,
    ) -> Result<f64, SonarError> {
        let v = match v {
            None => default,
            Some(v) => self.req_f(Some(v), name)?,
        };
        if v < 0.0 {
            return Err(self.field(name, format!("{v} m is negative")));
        }
        Ok(v)
    }

    /// A required positive geometry number.
    fn positive(&self, v: Option<f64>, name: &'static str) -> Result<f64, SonarError> {
        let v = self.req_f(v, name)?;
        if v <= 0.0 {
            return Err(self.field(name, format!("{v} m must be > 0")));
        }
        Ok(v)
    }

    /// A required count between 1 and [`crate::image::MAX_SIDE`].
    fn req_n(&self, v: Option<i64>, name: &'static str) -> Result<usize, SonarError> {
        let v = v.ok_or_else(|| self.missing(name))?;
        if v < 1 || v as usize > crate::image::MAX_SIDE {
            return Err(self.field(
                name,
                format!("{v} must be between 1 and {}", crate::image::MAX_SIDE),
            ));
        }
        Ok(v as usize)
    }

    fn polar(&self, g: &RawGeometry) -> Result<Geometry, SonarError> {
        let range_min = self.req_f(g.range_min, "geometry.range_min")?;
        let range_max = self.req_f(g.range_max, "geometry.range_max")?;
        if range_min < 0.0 {
            return Err(self.field("geometry.range_min", format!("{range_min} m is negative")));
        }
        if range_max <= range_min {
            return Err(self.field(
                "geometry.range_max",
                format!("{range_max} m is not above range_min = {range_min} m"),
            ));
        }
        let bearing_start = self.req_f(g.bearing_start, "geometry.bearing_start")?;
        let bearing_end = self.req_f(g.bearing_end, "geometry.bearing_end")?;
        let span = (bearing_end - bearing_start).abs();
        if span == 0.0 || span > TAU + 1e-9 {
            return Err(self.field(
                "geometry.bearing_end",
                format!("bearing span {span} rad must be in (0, 2π]"),
            ));
        }
        Ok(Geometry::Polar(Polar {
            range_min,
            range_max,
            bearing_start,
            bearing_end,
            beams: self.req_n(g.beams, "geometry.beams")?,
            range_bins: self.req_n(g.range_bins, "geometry.range_bins")?,
        }))
    }

    fn sidescan(&self, g: &RawGeometry) -> Result<Geometry, SonarError> {
        let sample_spacing = self.positive(g.sample_spacing, "geometry.sample_spacing")?;
        let ping_spacing = self.positive(g.ping_spacing, "geometry.ping_spacing")?;
        let range_offset = self.opt_nonneg(g.range_offset, "geometry.range_offset", 0.0)?;
        let altitude = self.opt_nonneg(g.altitude, "geometry.altitude", 0.0)?;
        let side = match g.side.as_deref().map(|s| s.trim().to_ascii_lowercase()) {
            None => Side::Port,
            Some(s) if s == "port" => Side::Port,
            Some(s) if s == "starboard" => Side::Starboard,
            Some(s) => {
                return Err(self.field(
                    "geometry.side",
                    format!("'{s}' is neither port nor starboard"),
                ))
            }
        };
        let samples = self.req_n(g.samples, "geometry.samples")?;
        let far = range_offset + samples as f64 * sample_spacing;
        if altitude >= far {
            return Err(self.field(
                "geometry.altitude",
                format!(
                    "{altitude} m is not below the farthest slant range {far} m (range_offset + samples × sample_spacing): every return would collapse to ground range 0"
                ),
            ));
        }
        Ok(Geometry::SideScan(SideScan {
            samples,
            pings: self.req_n(g.pings, "geometry.pings")?,
            sample_spacing,
            ping_spacing,
            range_offset,
            altitude,
            side,
        }))
    }

    fn scan_duration(&self, v: Option<f64>) -> Result<f64, SonarError> {
        let d = v.unwrap_or(0.0);
        if d.is_finite() && d >= 0.0 {
            return Ok(d);
        }
        Err(self.field(
            "scan_duration",
            if d < 0.0 {
                format!(
                    "{d} must be a finite number ≥ 0 (a negative duration is not \
                     a direction: state right-to-left sweeps with sweep = \"right_to_left\")"
                )
            } else {
                format!("{d} must be a finite number ≥ 0")
            },
        ))
    }

    fn sweep(&self, v: Option<&toml::Value>) -> Result<Sweep, SonarError> {
        match v {
            None => Ok(Sweep::LeftToRight),
            Some(v) => v.as_str().and_then(Sweep::parse).ok_or_else(|| {
                self.field(
                    "sweep",
                    format!("{v} is not a sweep direction (expected \"left_to_right\" or \"right_to_left\")"),
                )
            }),
        }
    }
}

impl FrameMeta {
    /// Parses and validates sidecar text; `path` is used in error messages.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SonarError> {
        let raw: RawSidecar = toml::from_str(text).map_err(|e| SonarError::Parse {
            path: path.into(),
            reason: crate::error::toml_error(text, &e),
        })?;
        let f = Fields { path };
        if let Some(v) = raw.version.filter(|v| *v != 1) {
            return Err(f.field(
                "version",
                format!("version {v} is not supported (expected 1)"),
            ));
        }
        let time = raw.time.ok_or_else(|| f.missing("time"))?;
        if !time.is_finite() {
            return Err(f.field("time", format!("{time} is not a finite number")));
        }
        let sensor_s = raw.sensor.ok_or_else(|| f.missing("sensor"))?;
        let sensor = Sensor::parse(&sensor_s).ok_or(SonarError::UnknownSensor {
            path: path.into(),
            value: sensor_s.clone(),
        })?;
        let scan_duration = f.scan_duration(raw.scan_duration)?;
        let sweep = f.sweep(raw.sweep.as_ref())?;
        let g = raw.geometry.ok_or_else(|| f.missing("geometry"))?;
        let kind = g.kind.clone().ok_or_else(|| f.missing("geometry.kind"))?;
        let geometry = match kind.trim().to_ascii_lowercase().as_str() {
            "polar" => f.polar(&g)?,
            "sidescan" | "side-scan" | "side_scan" => f.sidescan(&g)?,
            _ => {
                return Err(SonarError::UnknownGeometry {
                    path: path.into(),
                    value: kind,
                })
            }
        };
        let needs_polar = sensor != Sensor::SideScan;
        if needs_polar != matches!(geometry, Geometry::Polar(_)) {
            return Err(f.field(
                "geometry.kind",
                format!(
                    "a {} sensor needs a {} geometry",
                    sensor.name(),
                    if needs_polar { "polar" } else { "sidescan" }
                ),
            ));
        }
        Ok(Self {
            time,
            sensor,
            geometry,
            image: raw.image,
            scan_duration,
            sweep,
        })
    }

    /// Reads and validates a sidecar file.
    pub fn load(path: &Path) -> Result<Self, SonarError> {
        let text = std::fs::read_to_string(path).map_err(|source| SonarError::Io {
            path: path.into(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Sidecar text (TOML) for this frame.
    pub fn to_toml(&self) -> String {
        let g = match self.geometry {
            Geometry::Polar(p) => RawGeometry {
                kind: Some("polar".into()),
                range_min: Some(p.range_min),
                range_max: Some(p.range_max),
                bearing_start: Some(p.bearing_start),
                bearing_end: Some(p.bearing_end),
                beams: Some(p.beams as i64),
                range_bins: Some(p.range_bins as i64),
                ..Default::default()
            },
            Geometry::SideScan(s) => RawGeometry {
                kind: Some("sidescan".into()),
                samples: Some(s.samples as i64),
                pings: Some(s.pings as i64),
                sample_spacing: Some(s.sample_spacing),
                ping_spacing: Some(s.ping_spacing),
                range_offset: Some(s.range_offset),
                altitude: Some(s.altitude),
                side: Some(match s.side {
                    Side::Port => "port".into(),
                    Side::Starboard => "starboard".into(),
                }),
                ..Default::default()
            },
        };
        let raw = RawSidecar {
            version: Some(1),
            time: Some(self.time),
            sensor: Some(self.sensor.name().into()),
            image: self.image.clone(),
            scan_duration: (self.scan_duration > 0.0).then_some(self.scan_duration),
            sweep: (self.sweep != Sweep::LeftToRight)
                .then(|| toml::Value::String(self.sweep.name().to_string())),
            geometry: Some(g),
        };
        toml::to_string(&raw).unwrap_or_default()
    }

    /// Time at which column `px` was acquired (mechanical heads sweep the columns, from
    /// column 0 or from the last one as `sweep` says).
    pub fn column_time(&self, px: f64) -> f64 {
        let w = self.geometry.width() as f64;
        let f = ((px + 0.5) / w).clamp(0.0, 1.0);
        let f = match self.sweep {
            Sweep::LeftToRight => f,
            Sweep::RightToLeft => 1.0 - f,
        };
        self.time + self.scan_duration * f
    }
}

/// A loaded frame: sidecar + image, sizes checked.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The parsed sidecar.
    pub meta: FrameMeta,
    /// The sonar image, sized as the geometry says.
    pub image: Gray8,
    /// Sidecar path (or the image path for bare images).
    pub path: PathBuf,
    /// Image path.
    pub image_path: PathBuf,
}

/// True for `*.toml` files other than the sequence settings `sequence.toml`.
pub(crate) fn is_sidecar_path(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()) == Some("toml")
        && p.file_name().and_then(|n| n.to_str()) != Some("sequence.toml")
}

const IMAGE_EXTS: [&str; 4] = ["png", "pgm", "jpg", "jpeg"];

fn is_image_path(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .map(|e| IMAGE_EXTS.contains(&e.to_ascii_lowercase().as_str()))
        .unwrap_or(false)
}

impl Frame {
    /// Loads a frame from its sidecar (`*.toml`) or from its image (the sidecar is then
    /// `<stem>.toml` beside it).
    pub fn load(path: &Path) -> Result<Self, SonarError> {
        let sidecar = if is_image_path(path) {
            let s = path.with_extension("toml");
            if !s.exists() {
                return Err(SonarError::NoSidecar {
                    path: path.into(),
                    sidecar: s,
                });
            }
            s
        } else {
            path.to_path_buf()
        };
        let meta = FrameMeta::load(&sidecar)?;
        let dir = sidecar.parent().unwrap_or(Path::new("."));
        let image_path = if is_image_path(path) {
            path.to_path_buf()
        } else if let Some(name) = &meta.image {
            dir.join(name)
        } else {
            let found = IMAGE_EXTS
                .iter()
                .map(|e| sidecar.with_extension(e))
                .find(|p| p.exists());
            found.ok_or_else(|| SonarError::NoImage {
                path: sidecar.clone(),
                tried: IMAGE_EXTS.map(|e| format!("*.{e}")).join(", "),
            })?
        };
        let image = Gray8::load(&image_path)?;
        Self::check_size(&meta, &image, &sidecar, &image_path)?;
        Ok(Self {
            meta,
            image,
            path: sidecar,
            image_path,
        })
    }

    /// Loads a frame, or — for an image with no sidecar — wraps it with a pixel-unit
    /// side-scan geometry ([`Geometry::pixels`]) at time 0. The flag says which happened.
    pub fn load_or_bare(path: &Path) -> Result<(Self, bool), SonarError> {
        if is_image_path(path) && !path.with_extension("toml").exists() {
            let image = Gray8::load(path)?;
            let meta = FrameMeta {
                time: 0.0,
                sensor: Sensor::SideScan,
                geometry: Geometry::pixels(image.width, image.height),
                image: None,
                scan_duration: 0.0,
                sweep: Sweep::LeftToRight,
            };
            return Ok((
                Self {
                    meta,
                    image,
                    path: path.into(),
                    image_path: path.into(),
                },
                true,
            ));
        }
        Ok((Self::load(path)?, false))
    }

    fn check_size(
        meta: &FrameMeta,
        image: &Gray8,
        sidecar: &Path,
        image_path: &Path,
    ) -> Result<(), SonarError> {
        let (fw, fh) = match meta.geometry {
            Geometry::Polar(_) => ("geometry.beams", "geometry.range_bins"),
            Geometry::SideScan(_) => ("geometry.samples", "geometry.pings"),
        };
        let err = |field, expected| SonarError::SizeMismatch {
            path: sidecar.into(),
            image: image_path.into(),
            field,
            expected,
            width: image.width,
            height: image.height,
        };
        if image.width != meta.geometry.width() {
            return Err(err(fw, meta.geometry.width()));
        }
        if image.height != meta.geometry.height() {
            return Err(err(fh, meta.geometry.height()));
        }
        Ok(())
    }

    /// Writes `<dir>/<stem>.png` and `<dir>/<stem>.toml` (the sidecar's `image` field is set).
    pub fn save(
        meta: &FrameMeta,
        image: &Gray8,
        dir: &Path,
        stem: &str,
    ) -> Result<PathBuf, SonarError> {
        let png = format!("{stem}.png");
        image.save(dir.join(&png))?;
        let mut m = meta.clone();
        m.image = Some(png);
        let sidecar = dir.join(format!("{stem}.toml"));
        crate::output::write_bytes(&sidecar, m.to_toml().as_bytes())?;
        Ok(sidecar)
    }
}

/// Ground truth of a simulated (or surveyed) sequence: `truth.json` in the sequence folder.
///
/// ```json
/// { "poses":   [ { "time": 0.0, "x": 0.0, "y": 0.0, "psi": 0.0 }, … ],
///   "targets": [ { "id": 0, "x": 3.0, "y": 1.0, "size": 0.05, "phi1": 0.16, "radius": 0.12 }, … ] }
/// ```
/// Poses are the sonar head in the world frame (m, rad), one per frame time; targets are
/// static, `size` is the footprint area in m² and `radius` the physical radius (m).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
// serde keeps the old type name, so parse errors of truth.json read as before the rename.
#[serde(rename = "Truth")]
pub struct SonarTruth {
    /// Sonar head poses, one per frame time (increasing).
    pub poses: Vec<TruthPose>,
    /// Static targets in the world frame.
    pub targets: Vec<TruthTarget>,
}

/// A true sonar head pose at a frame time (world frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthPose {
    /// Frame time (s).
    pub time: f64,
    /// East (m).
    pub x: f64,
    /// North (m).
    pub y: f64,
    /// Heading (rad, CCW from +x).
    pub psi: f64,
}

/// A static true target (world frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthTarget {
    /// Target index.
    pub id: usize,
    /// East (m).
    pub x: f64,
    /// North (m).
    pub y: f64,
    /// Footprint area (m²; 0 when unknown).
    #[serde(default)]
    pub size: f64,
    /// First invariant moment φ1 of its echo (0 when unknown).
    #[serde(default)]
    pub phi1: f64,
    /// Physical radius (m; 0 when unknown).
    #[serde(default)]
    pub radius: f64,
}

impl SonarTruth {
    /// Reads and validates a `truth.json` (times increasing, numbers finite); errors name the file.
    pub fn load(path: &Path) -> Result<Self, SonarError> {
        let text = std::fs::read_to_string(path).map_err(|source| SonarError::Io {
            path: path.into(),
            source,
        })?;
        let t: SonarTruth = serde_json::from_str(&text).map_err(|e| SonarError::Truth {
            path: path.into(),
            reason: e.to_string(),
        })?;
        for (i, p) in t.poses.iter().enumerate() {
            if ![p.time, p.x, p.y, p.psi].iter().all(|v| v.is_finite()) {
                return Err(SonarError::Truth {
                    path: path.into(),
                    reason: format!("poses[{i}] has a non-finite value"),
                });
            }
        }
        for (i, p) in t.targets.iter().enumerate() {
            if ![p.x, p.y, p.size, p.phi1, p.radius]
                .iter()
                .all(|v| v.is_finite())
            {
                return Err(SonarError::Truth {
                    path: path.into(),
                    reason: format!("targets[{i}] has a non-finite value"),
                });
            }
        }
        Ok(t)
    }

    /// Writes the ground truth as pretty JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<(), SonarError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| SonarError::Truth {
            path: path.into(),
            reason: e.to_string(),
        })?;
        Ok(crate::output::write_bytes(path, text.as_bytes())?)
    }

    /// Pose at `time` (linear interpolation; heading along the shorter arc), `None` outside.
    pub fn pose_at(&self, time: f64) -> Option<TruthPose> {
        let ps = &self.poses;
        if ps.is_empty() || time < ps[0].time - 1e-9 || time > ps[ps.len() - 1].time + 1e-9 {
            return None;
        }
        let k = ps
            .partition_point(|p| p.time <= time)
            .clamp(1, ps.len().max(1));
        if ps.len() == 1 || k >= ps.len() {
            return Some(ps[ps.len() - 1]);
        }
        let (a, b) = (ps[k - 1], ps[k]);
        let u = if b.time > a.time {
            (time - a.time) / (b.time - a.time)
        } else {
            0.0
        };
        Some(TruthPose {
            time,
            x: a.x + u * (b.x - a.x),
            y: a.y + u * (b.y - a.y),
            psi: wrap_pi(a.psi + u * wrap_pi(b.psi - a.psi)),
        })
    }
}

/// A sequence: frames of one folder in file-name order (times strictly increasing) plus
/// optional ground truth. Images are loaded on demand with [`SonarSequence::frame`].
#[derive(Clone, Debug)]
pub struct SonarSequence {
    /// The sequence folder.
    pub dir: PathBuf,
    /// Sidecar paths and their parsed metadata, in time order.
    pub frames: Vec<(PathBuf, FrameMeta)>,
    /// Ground truth (`truth.json`), if present.
    pub truth: Option<SonarTruth>,
    /// Sidecars that could not be read or parsed, skipped: (number of readable frames before
    /// it in file-name order, path, error naming the file and the key). A run reports them as
    /// skipped frames; nothing is dropped silently.
    pub unreadable: Vec<(usize, PathBuf, String)>,
    /// Images held in memory (robot logs: [`crate::mcap`]), one per frame: when set,
    /// [`SonarSequence::frame`] takes the image from here (the frame's path then only names it);
    /// `Err` says why that image could not be decoded.
    pub memory: Option<std::sync::Arc<Vec<Result<Gray8, String>>>>,
}

impl SonarSequence {
    /// Opens a sequence folder: parses every sidecar, checks time order, reads `truth.json`
    /// if present. A sidecar that cannot be read or parsed (corrupt TOML, a bad key) is kept
    /// in `unreadable` with its error (file and key) and skipped, so one bad file does not
    /// abort a long sequence; a folder in which no sidecar can be read is an error (the
    /// first one's).
    pub fn open(dir: &Path) -> Result<Self, SonarError> {
        let rd = std::fs::read_dir(dir).map_err(|source| SonarError::Io {
            path: dir.into(),
            source,
        })?;
        let mut paths: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_sidecar_path(p))
            .collect();
        paths.sort();
        if paths.is_empty() {
            return Err(SonarError::EmptySequence { path: dir.into() });
        }
        let mut frames: Vec<(PathBuf, FrameMeta)> = Vec::with_capacity(paths.len());
        let mut unreadable = Vec::new();
        let mut first_error = None;
        for p in paths {
            let m = match FrameMeta::load(&p) {
                Ok(m) => m,
                Err(e) => {
                    unreadable.push((frames.len(), p.clone(), e.to_string()));
                    first_error.get_or_insert(e);
                    continue;
                }
            };
            if let Some((pp, pm)) = frames.last() {
                if m.time <= pm.time {
                    return Err(SonarError::TimeOrder {
                        path: p.clone(),
                        time: m.time,
                        prev: pm.time,
                        prev_path: pp.clone(),
                    });
                }
            }
            frames.push((p, m));
        }
        if frames.is_empty() {
            if let Some(e) = first_error {
                return Err(e);
            }
        }
        let tp = dir.join("truth.json");
        let truth = if tp.exists() {
            Some(SonarTruth::load(&tp)?)
        } else {
            None
        };
        Ok(Self {
            dir: dir.into(),
            frames,
            truth,
            unreadable,
            memory: None,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the sequence has no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Loads frame `i` (image included).
    pub fn frame(&self, i: usize) -> Result<Frame, SonarError> {
        if let Some(m) = &self.memory {
            let (path, meta) = &self.frames[i];
            let image = match m.get(i) {
                Some(Ok(g)) => g.clone(),
                Some(Err(why)) => {
                    return Err(SonarError::Image(ImageError::Decode {
                        path: path.clone(),
                        reason: why.clone(),
                    }))
                }
                None => {
                    return Err(SonarError::Image(ImageError::Decode {
                        path: path.clone(),
                        reason: format!("frame {i}: no image"),
                    }))
                }
            };
            Frame::check_size(meta, &image, path, path)?;
            return Ok(Frame {
                meta: meta.clone(),
                image,
                path: path.clone(),
                image_path: path.clone(),
            });
        }
        Frame::load(&self.frames[i].0)
    }

    /// Indices `i` where the interval before frame `i` is more than 3× the median interval
    /// (dropped frames). The pipeline predicts across them; they are reported.
    pub fn gaps(&self) -> Vec<usize> {
        if self.frames.len() < 3 {
            return Vec::new();
        }
        let mut dts: Vec<f64> = self
            .frames
            .windows(2)
            .map(|w| w[1].1.time - w[0].1.time)
            .collect();
        let orig = dts.clone();
        dts.sort_by(|a, b| a.total_cmp(b));
        let med = dts[dts.len() / 2];
        orig.iter()
            .enumerate()
            .filter(|(_, &d)| d > 3.0 * med)
            .map(|(i, _)| i + 1)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vigil-sonar-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const POLAR: &str = r#"
time = 2.0
sensor = "multibeam"
[geometry]
kind = "polar"
range_min = 0.0
range_max = 10.0
bearing_start = 0.7853981633974483
bearing_end = -0.7853981633974483
beams = 60
range_bins = 100
"#;

    #[test]
    fn polar_geometry_round_trip_and_cell_area() {
        let m = FrameMeta::parse(POLAR, Path::new("a.toml")).unwrap();
        let g = m.geometry;
        // Column 29.5 (between the two middle beams) is straight ahead.
        let [x, y] = g.pixel_to_head(29.5, 49.5);
        assert!((x - 5.0).abs() < 1e-12 && y.abs() < 1e-12, "{x} {y}");
        // Column 0 is the leftmost beam: positive y.
        let [_, y0] = g.pixel_to_head(0.0, 10.0);
        assert!(y0 > 0.0);
        for &(px, py) in &[(0.0, 0.0), (12.3, 45.6), (59.0, 99.0)] {
            let [x, y] = g.pixel_to_head(px, py);
            let q = g.head_to_pixel(x, y).unwrap();
            assert!(
                (q[0] - px).abs() < 1e-9 && (q[1] - py).abs() < 1e-9,
                "{q:?}"
            );
        }
        assert!(g.head_to_pixel(-1.0, 0.0).is_none()); // behind
        assert!(g.head_to_pixel(11.0, 0.0).is_none()); // beyond range
                                                       // Cell area r·Δr·Δθ, and the cells tile the sector: Σ = ½ Δθ_total (R² − r²).
        let a = g.cell_area(0.0, 49.0);
        assert!((a - 4.95 * 0.1 * (std::f64::consts::FRAC_PI_2 / 60.0)).abs() < 1e-12);
        let mut total = 0.0;
        for j in 0..100 {
            total += 60.0 * g.cell_area(0.0, j as f64);
        }
        assert!(
            (total - 0.5 * std::f64::consts::FRAC_PI_2 * 100.0).abs() < 1e-9,
            "{total}"
        );
        // Jacobian against finite differences.
        let jac = g.jacobian(20.0, 30.0);
        let h = 1e-6;
        let a0 = g.pixel_to_head(20.0, 30.0);
        let ax = g.pixel_to_head(20.0 + h, 30.0);
        let ay = g.pixel_to_head(20.0, 30.0 + h);
        for r in 0..2 {
            assert!(((ax[r] - a0[r]) / h - jac[r][0]).abs() < 1e-5);
            assert!(((ay[r] - a0[r]) / h - jac[r][1]).abs() < 1e-5);
        }
    }

    #[test]
    fn sidescan_geometry() {
        let t = r#"
time = 0.0
sensor = "sidescan"
[geometry]
kind = "sidescan"
samples = 100
pings = 50
sample_spacing = 0.1
ping_spacing = 0.2
side = "starboard"
"#;
        let m = FrameMeta::parse(t, Path::new("s.toml")).unwrap();
        let g = m.geometry;
        let [x, y] = g.pixel_to_head(9.0, 10.0);
        assert!(
            (x - 2.0).abs() < 1e-12 && (y + 0.95).abs() < 1e-12,
            "{x} {y}"
        );
        assert!((g.cell_area(3.0, 7.0) - 0.02).abs() < 1e-12);
        let q = g.head_to_pixel(x, y).unwrap();
        assert!((q[0] - 9.0).abs() < 1e-9 && (q[1] - 10.0).abs() < 1e-9);
        assert!(g.head_to_pixel(2.0, 0.5).is_none()); // port side of a starboard channel
                                                      // Round trip through the writer.
        let back = FrameMeta::parse(&m.to_toml(), Path::new("s2.toml")).unwrap();
        assert_eq!(back, m);
    }

    fn expect_err(text: &str, needle: &str) {
        let e = FrameMeta::parse(text, Path::new("bad/frame_7.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("frame_7.toml"), "{e}");
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
    }

    #[test]
    fn bad_sidecars_name_file_and_field() {
        expect_err(
            &POLAR.replace("range_min = 0.0", "range_min = -1.0"),
            "geometry.range_min",
        );
        expect_err(
            &POLAR.replace("range_max = 10.0", "range_max = nan"),
            "geometry.range_max",
        );
        expect_err(&POLAR.replace("time = 2.0", "time = nan"), "`time`");
        expect_err(&POLAR.replace("time = 2.0\n", ""), "`time` is missing");
        expect_err(
            &POLAR.replace("\"multibeam\"", "\"laser\""),
            "unknown sensor kind 'laser'",
        );
        expect_err(
            &POLAR.replace("\"multibeam\"", "\"sidescan\""),
            "geometry.kind",
        );
        expect_err(&POLAR.replace("beams = 60", "beams = 0"), "geometry.beams");
        expect_err(
            &POLAR.replace("beams = 60", "beams = \"many\""),
            "frame_7.toml",
        );
        expect_err(
            &POLAR.replace(
                "bearing_end = -0.7853981633974483",
                "bearing_end = 0.7853981633974483",
            ),
            "bearing span",
        );
        expect_err(
            &POLAR.replace("kind = \"polar\"", "kind = \"conic\""),
            "geometry.kind",
        );
        expect_err(&format!("{POLAR}\ncolour = 3\n"), "frame_7.toml");
        expect_err("this is = = not toml", "frame_7.toml");
    }

    #[test]
    fn frame_files_sizes_and_sequences() {
        let d = tmpdir("seq");
        let meta = FrameMeta::parse(POLAR, Path::new("x")).unwrap();
        let img = Gray8::new(60, 100).unwrap();
        for (i, t) in [0.0, 0.2, 0.4, 2.0].iter().enumerate() {
            let m = FrameMeta {
                time: *t,
                ..meta.clone()
            };
            Frame::save(&m, &img, &d, &format!("f{i:03}")).unwrap();
        }
        let s = SonarSequence::open(&d).unwrap();
        assert_eq!(s.len(), 4);
        assert_eq!(s.gaps(), vec![3]);
        let f = s.frame(2).unwrap();
        assert_eq!(f.meta.time, 0.4);
        assert_eq!(Frame::load(&d.join("f002.png")).unwrap().meta.time, 0.4);
        // Image that does not match the sidecar.
        Gray8::new(61, 100)
            .unwrap()
            .save(d.join("f001.png"))
            .unwrap();
        let e = Frame::load(&d.join("f001.toml")).unwrap_err().to_string();
        assert!(
            e.contains("f001.toml") && e.contains("geometry.beams") && e.contains("61x100"),
            "{e}"
        );
        // Truncated image.
        std::fs::write(d.join("f000.png"), b"\x89PNG\r\n").unwrap();
        let e = Frame::load(&d.join("f000.toml")).unwrap_err().to_string();
        assert!(e.contains("f000.png"), "{e}");
        // Out of time order.
        let m = FrameMeta {
            time: 0.1,
            ..meta.clone()
        };
        Frame::save(&m, &img, &d, "f004").unwrap();
        let e = SonarSequence::open(&d).unwrap_err().to_string();
        assert!(e.contains("f004.toml") && e.contains("time order"), "{e}");
        // Empty folder.
        let e = SonarSequence::open(&tmpdir("empty"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no frames"), "{e}");
    }

    #[test]
    fn truth_interpolates_poses() {
        let t = SonarTruth {
            poses: vec![
                TruthPose {
                    time: 0.0,
                    x: 0.0,
                    y: 0.0,
                    psi: 3.0,
                },
                TruthPose {
                    time: 1.0,
                    x: 1.0,
                    y: 2.0,
                    psi: -3.0,
                },
            ],
            targets: vec![],
        };
        let p = t.pose_at(0.5).unwrap();
        assert!((p.x - 0.5).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12);
        // Heading interpolates across ±π, not through 0.
        assert!(p.psi.abs() > 3.0, "{}", p.psi);
        assert!(t.pose_at(2.0).is_none());
    }
}
