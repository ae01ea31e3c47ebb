//! Parameter and result types of the sonar front end (median → levels → hysteresis →
//! components), shared by its GPU kernels ([`crate::gpu::kernels::frontend`]), their CPU
//! twins ([`crate::cpu::frontend`]) and the stage that chooses between them
//! ([`crate::frontend::FrontEnd`], which re-exports all of them).

use crate::image::Gray8;

/// A threshold level: a percentile of the (filtered) image histogram or an absolute value.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Level {
    /// Percentile in [0, 100]: the level is the smallest gray value `v` with
    /// `count(pixels ≤ v) ≥ p/100 · N` (computed in integers: p is quantised to 1e-4 %).
    Percentile(f64),
    /// Absolute gray value 0..=255.
    Absolute(u8),
}

impl Level {
    /// Parses "97%" / "97p" as a percentile and "200" as an absolute value.
    pub fn parse(s: &str) -> Result<Self, String> {
        let t = s.trim();
        if let Some(p) = t.strip_suffix('%').or_else(|| t.strip_suffix('p')) {
            let v: f64 = p
                .trim()
                .parse()
                .map_err(|_| format!("'{s}' is not a percentile"))?;
            if !(0.0..=100.0).contains(&v) {
                return Err(format!("percentile {v} is outside 0..100"));
            }
            Ok(Level::Percentile(v))
        } else {
            let v: u32 = t.parse().map_err(|_| {
                format!("'{s}' is not a gray level 0..255 or a percentile like 97%")
            })?;
            if v > 255 {
                return Err(format!("gray level {v} is above 255"));
            }
            Ok(Level::Absolute(v as u8))
        }
    }

    /// Encoding shared with the shader: (mode, value); mode 0 = absolute, 1 = percentile in
    /// parts per million.
    pub fn encode(self) -> (u32, u32) {
        match self {
            Level::Absolute(v) => (0, v as u32),
            Level::Percentile(p) => (1, (p.clamp(0.0, 100.0) * 10_000.0).round() as u32),
        }
    }
}

/// Which image axis holds range: rows for polar frames (near → far), columns for side-scan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RangeAxis {
    /// Range along the rows (polar frames, near → far).
    #[default]
    Rows,
    /// Range along the columns (side-scan).
    Columns,
}

impl RangeAxis {
    /// The range axis of a frame geometry.
    pub fn of(g: &crate::sonar::frame::Geometry) -> Self {
        match g {
            crate::sonar::frame::Geometry::Polar(_) => Self::Rows,
            crate::sonar::frame::Geometry::SideScan(_) => Self::Columns,
        }
    }
}

/// Range-normalised levels (an order-statistic CFAR per range band): the range axis is cut
/// into `bands` equal bands; in band b the noise level n_b is the `noise` percentile of the
/// band's filtered pixels and `low_b = max(floor, round(low_factor · n_b))`,
/// `high_b = max(floor, round(high_factor · n_b))`, both ≤ 255 and low_b ≤ high_b. A
/// range-dependent gain (TVG or spreading loss) scales n_b with the targets, so the levels
/// follow it where a global percentile floods the bright bands and misses the dark ones.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RangeLevels {
    /// Range bands, 1..=64 (at most one per range row/column).
    pub bands: u32,
    /// Noise percentile of each band, in [0, 100].
    pub noise: f64,
    /// Level factors over the band's noise level, 0 < low_factor ≤ high_factor ≤ 50.
    pub low_factor: f64,
    /// High level over the band's noise level (≥ `low_factor`, ≤ 50).
    pub high_factor: f64,
    /// Smallest level, 1..=255 (keeps black bands from turning every pixel into a return).
    pub floor: u8,
    /// Set by the caller from the frame geometry ([`RangeAxis::of`]).
    pub axis: RangeAxis,
}

impl Default for RangeLevels {
    fn default() -> Self {
        Self {
            bands: 16,
            noise: 50.0,
            low_factor: 2.0,
            high_factor: 3.0,
            floor: 16,
            axis: RangeAxis::Rows,
        }
    }
}

/// How the double-threshold levels are found.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Detection {
    /// The paper's: `low` and `high` from the histogram of the whole filtered image.
    #[default]
    Global,
    /// Levels per range band, see [`RangeLevels`] (`low`/`high` are not used).
    Range(RangeLevels),
}

impl Detection {
    /// Parses `global`, `range` (the defaults of [`RangeLevels`]) or
    /// `range:bands=16,noise=50,low=2.0,high=3.0,floor=16` (any subset of the keys).
    pub fn parse(s: &str) -> Result<Self, String> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("global") {
            return Ok(Self::Global);
        }
        let (head, rest) = t.split_once(':').unwrap_or((t, ""));
        if !head.trim().eq_ignore_ascii_case("range") {
            return Err(format!(
                "'{s}' is not a detection mode (expected global, range or range:bands=N,noise=P,low=F,high=F,floor=G)"
            ));
        }
        let mut r = RangeLevels::default();
        for kv in rest.split(',').map(str::trim).filter(|kv| !kv.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| format!("'{kv}' in '{s}' is not key=value"))?;
            let (k, v) = (k.trim(), v.trim());
            let num = |what: &str| -> Result<f64, String> {
                v.trim_end_matches('%')
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("{what} '{v}' is not a finite number"))
            };
            match k {
                "bands" => {
                    r.bands = v
                        .parse()
                        .map_err(|_| format!("bands '{v}' is not a whole number"))?
                }
                "noise" => r.noise = num("noise")?,
                "low" => r.low_factor = num("low")?,
                "high" => r.high_factor = num("high")?,
                "floor" => {
                    r.floor = v
                        .parse()
                        .map_err(|_| format!("floor '{v}' is not a gray level 1..255"))?
                }
                _ => {
                    return Err(format!(
                        "unknown key '{k}' in '{s}' (expected bands, noise, low, high, floor)"
                    ))
                }
            }
        }
        let d = Self::Range(r);
        d.validate().map_err(|e| e.to_string())?;
        Ok(d)
    }

    /// The same detection with the range axis of geometry `g`.
    pub fn for_geometry(self, g: &crate::sonar::frame::Geometry) -> Self {
        match self {
            Self::Range(mut r) => {
                r.axis = RangeAxis::of(g);
                Self::Range(r)
            }
            d => d,
        }
    }

    fn validate(&self) -> Result<(), ParamError> {
        let Self::Range(r) = self else { return Ok(()) };
        let bad = |field: &'static str, value: String| Err(ParamError::Detection { field, value });
        if !(1..=crate::params::shader::MAX_BANDS as u32).contains(&r.bands) {
            return bad("bands", format!("{} (must be 1..=64)", r.bands));
        }
        if !(0.0..=100.0).contains(&r.noise) {
            return bad(
                "noise",
                format!("{} (must be a percentile in 0..100)", r.noise),
            );
        }
        if !(r.low_factor > 0.0 && r.low_factor <= 50.0) {
            return bad("low", format!("{} (must be in (0, 50])", r.low_factor));
        }
        if !(r.high_factor >= r.low_factor && r.high_factor <= 50.0) {
            return bad(
                "high",
                format!(
                    "{} (must be in [low = {}, 50])",
                    r.high_factor, r.low_factor
                ),
            );
        }
        if r.floor == 0 {
            return bad("floor", "0 (must be 1..255)".into());
        }
        Ok(())
    }
}

/// Band layout of a `width` × `height` frame: (bands, pixels of range per band). The global
/// mode is one band of all rows.
pub(crate) fn band_layout(d: &Detection, width: usize, height: usize) -> (usize, usize) {
    match d {
        Detection::Global => (1, height.max(1)),
        Detection::Range(r) => {
            let len = match r.axis {
                RangeAxis::Rows => height,
                RangeAxis::Columns => width,
            }
            .max(1);
            let size = len.div_ceil((r.bands as usize).clamp(1, len));
            (len.div_ceil(size), size)
        }
    }
}

/// Range-mode constants as the shader reads them: (noise ppm, low ‰, high ‰, floor).
pub(crate) fn range_encoding(r: &RangeLevels) -> (u32, u32, u32, u32) {
    (
        (r.noise.clamp(0.0, 100.0) * 10_000.0).round() as u32,
        (r.low_factor * 1000.0).round() as u32,
        (r.high_factor * 1000.0).round() as u32,
        r.floor.max(1) as u32,
    )
}

/// Front-end parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrontEndParams {
    /// Median window side, odd, 1 (off) or 3..=15.
    pub median: u32,
    /// Low hysteresis level: pixels ≥ it join a component touching a high pixel.
    pub low: Level,
    /// High hysteresis level: a component needs a pixel ≥ it.
    pub high: Level,
    /// Most components kept per frame (the largest by root order beyond this are dropped and
    /// `overflow` is set).
    pub max_components: u32,
    /// Global levels (`low`, `high`) or range-normalised levels.
    pub detection: Detection,
}

impl Default for FrontEndParams {
    fn default() -> Self {
        Self {
            median: 5,
            low: Level::Percentile(97.0),
            high: Level::Percentile(99.0),
            max_components: 1024,
            detection: Detection::Global,
        }
    }
}

/// Error for invalid front-end parameters (field named).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ParamError {
    /// The median window is even or above 15.
    #[error("median window {0} is invalid: it must be odd and between 1 and 15")]
    Median(u32),
    /// The low level is above the high level.
    #[error("low threshold {low:?} is above high threshold {high:?}")]
    LowAboveHigh {
        /// The low level.
        low: Level,
        /// The high level.
        high: Level,
    },
    /// A percentile is not in 0..100.
    #[error("percentile {0} is not a number in 0..100")]
    Percentile(f64),
    /// `max_components` is 0.
    #[error("max_components must be at least 1")]
    MaxComponents,
    /// A range-detection setting is out of range.
    #[error("range detection: {field} = {value}")]
    Detection {
        /// The setting.
        field: &'static str,
        /// The value given.
        value: String,
    },
}

impl FrontEndParams {
    /// The same parameters with the range axis of geometry `g` (range-normalised levels).
    pub fn for_geometry(&self, g: &crate::sonar::frame::Geometry) -> Self {
        Self {
            detection: self.detection.for_geometry(g),
            ..*self
        }
    }

    /// Checks the median window, the levels and the detection mode (`ParamError` says which).
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.median.is_multiple_of(2) || self.median > 15 {
            return Err(ParamError::Median(self.median));
        }
        for l in [self.low, self.high] {
            if let Level::Percentile(p) = l {
                if !(0.0..=100.0).contains(&p) {
                    return Err(ParamError::Percentile(p));
                }
            }
        }
        let bad = match (self.low, self.high) {
            (Level::Absolute(a), Level::Absolute(b)) => a > b,
            (Level::Percentile(a), Level::Percentile(b)) => a > b,
            _ => false, // mixed: checked on the resolved levels (low is clamped to high)
        };
        if bad {
            return Err(ParamError::LowAboveHigh {
                low: self.low,
                high: self.high,
            });
        }
        if self.max_components == 0 {
            return Err(ParamError::MaxComponents);
        }
        self.detection.validate()
    }
}

/// Per-component sums, in pixel coordinates (x = column, y = row) and raw intensities.
/// Every sum is exact (64-bit integers), so GPU and CPU agree bit for bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Component {
    /// Raster index (y·width + x) of the component's first pixel; also its label.
    pub root: u32,
    /// Pixel count (binary m00).
    pub area: u64,
    /// Σ x, Σ y, Σ x², Σ y², Σ x·y over the pixels (binary moments).
    pub sx: u64,
    /// Σ y.
    pub sy: u64,
    /// Σ x².
    pub sxx: u64,
    /// Σ y².
    pub syy: u64,
    /// Σ x·y.
    pub sxy: u64,
    /// Σ I, Σ I·x, Σ I·y, Σ I·x², Σ I·y², Σ I·x·y (intensity-weighted moments; I = filtered
    /// gray value).
    pub si: u64,
    /// Σ I·x.
    pub six: u64,
    /// Σ I·y.
    pub siy: u64,
    /// Σ I·x².
    pub sixx: u64,
    /// Σ I·y².
    pub siyy: u64,
    /// Σ I·x·y.
    pub sixy: u64,
    /// Inclusive bounding box.
    pub min_x: u32,
    /// Top row of the bounding box.
    pub min_y: u32,
    /// Right column of the bounding box.
    pub max_x: u32,
    /// Bottom row of the bounding box.
    pub max_y: u32,
    /// Brightest pixel of the component.
    pub max_i: u32,
}

impl Component {
    /// True if the component touches the image border (its centre of mass is unreliable).
    pub fn touches_border(&self, width: usize, height: usize) -> bool {
        self.min_x == 0
            || self.min_y == 0
            || self.max_x as usize + 1 >= width
            || self.max_y as usize + 1 >= height
    }
}

/// Result of one frame through the front end.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontEndOutput {
    /// Frame width (px).
    pub width: usize,
    /// Frame height (px).
    pub height: usize,
    /// Resolved levels (gray values); in the range mode the lowest of the band levels.
    pub low: u8,
    /// Resolved high level (gray); in the range mode the lowest of the band levels.
    pub high: u8,
    /// (low, high) of every range band, near → far (one entry in the global mode).
    pub band_levels: Vec<(u8, u8)>,
    /// Histogram of the filtered image (all bands).
    pub histogram: Vec<u32>,
    /// Components sorted by `root` (canonical order).
    pub components: Vec<Component>,
    /// More components existed than `max_components`.
    pub overflow: bool,
    /// Filtered image, when requested.
    pub filtered: Option<Gray8>,
    /// Per-pixel label (= component root) of kept pixels, `u32::MAX` elsewhere, when requested.
    pub labels: Option<Vec<u32>>,
}

impl FrontEndOutput {
    /// Binary hysteresis mask (255 = kept), when labels were requested.
    pub fn mask(&self) -> Option<Gray8> {
        let l = self.labels.as_ref()?;
        Gray8::from_vec(
            self.width,
            self.height,
            l.iter()
                .map(|&v| if v == u32::MAX { 0 } else { 255 })
                .collect(),
        )
        .ok()
    }
}

/// What to read back besides the component list.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Readback {
    /// Read back the median-filtered image.
    pub filtered: bool,
    /// Read back the per-pixel labels.
    pub labels: bool,
}
