//! The sonar image front end: median → histogram levels → double threshold with 8-connected
//! hysteresis → connected components with per-component sums.
//!
//! One call = one frame: on the GPU it is one submit and one read-back (the component list);
//! on the CPU reference path the same stages run in the same order with the same integer
//! arithmetic, so both give identical [`FrontEndOutput`]s.
//!
//! Hysteresis is computed through labelling: the 8-connected components of the "≥ low" mask
//! are found first; a component is kept iff it contains a seed pixel (≥ high). That is
//! exactly the set of pixels ≥ low connected to a seed, without an iteration count.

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

/// Front-end parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrontEndParams {
    /// Median window side, odd, 1 (off) or 3..=15.
    pub median: u32,
    pub low: Level,
    pub high: Level,
    /// Most components kept per frame (the largest by root order beyond this are dropped and
    /// `overflow` is set).
    pub max_components: u32,
}

impl Default for FrontEndParams {
    fn default() -> Self {
        Self {
            median: 5,
            low: Level::Percentile(97.0),
            high: Level::Percentile(99.0),
            max_components: 1024,
        }
    }
}

/// Error for invalid front-end parameters (field named).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("median window {0} is invalid: it must be odd and between 1 and 15")]
    Median(u32),
    #[error("low threshold {low:?} is above high threshold {high:?}")]
    LowAboveHigh { low: Level, high: Level },
    #[error("percentile {0} is not a number in 0..100")]
    Percentile(f64),
    #[error("max_components must be at least 1")]
    MaxComponents,
}

impl FrontEndParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.median % 2 == 0 || self.median > 15 {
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
        Ok(())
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
    pub sy: u64,
    pub sxx: u64,
    pub syy: u64,
    pub sxy: u64,
    /// Σ I, Σ I·x, Σ I·y, Σ I·x², Σ I·y², Σ I·x·y (intensity-weighted moments; I = filtered
    /// gray value).
    pub si: u64,
    pub six: u64,
    pub siy: u64,
    pub sixx: u64,
    pub siyy: u64,
    pub sixy: u64,
    /// Inclusive bounding box.
    pub min_x: u32,
    pub min_y: u32,
    pub max_x: u32,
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
    pub width: usize,
    pub height: usize,
    /// Resolved levels (gray values).
    pub low: u8,
    pub high: u8,
    /// Histogram of the filtered image.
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
    pub filtered: bool,
    pub labels: bool,
}

/// Errors of one front-end frame.
#[derive(Debug, thiserror::Error)]
pub enum FrontEndError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error(transparent)]
    Gpu(#[from] crate::error::GpuError),
}

/// The front end on whichever [`Exec`](crate::gpu::Exec) was chosen. Reuse one per stream
/// of frames: GPU buffers are allocated once per frame size.
pub struct FrontEnd {
    gpu: Option<crate::gpu::kernels::frontend::GpuFrontEnd>,
    said_fallback: bool,
    cpu_frames: usize,
}

impl FrontEnd {
    pub fn new(exec: &crate::gpu::Exec) -> Self {
        Self {
            gpu: exec
                .gpu()
                .map(|g| crate::gpu::kernels::frontend::GpuFrontEnd::new(g.clone())),
            said_fallback: false,
            cpu_frames: 0,
        }
    }

    /// True when frames run on the GPU.
    pub fn on_gpu(&self) -> bool {
        self.gpu.is_some()
    }

    /// One frame: validated parameters, one submit + one read-back on the GPU.
    pub fn run(
        &mut self,
        img: &Gray8,
        params: &FrontEndParams,
        rb: Readback,
    ) -> Result<FrontEndOutput, FrontEndError> {
        params.validate()?;
        match &mut self.gpu {
            Some(g) => match g.run(img, params, rb, crate::gpu::kernels::frontend::Stages::All) {
                // A frame beyond a device limit runs on the CPU twin (identical result);
                // said once per front end, on stderr.
                Err(crate::error::GpuError::Limit {
                    what,
                    needed,
                    limit_name,
                    limit,
                }) => {
                    if !self.said_fallback {
                        self.said_fallback = true;
                        eprintln!(
                            "vigil: {}x{} frame: {what} needs {needed} bytes > {limit_name} = {limit}; running the front end on the CPU for such frames",
                            img.width, img.height
                        );
                    }
                    self.cpu_frames += 1;
                    Ok(crate::cpu::frontend::run(img, params, rb)?)
                }
                r => Ok(r?),
            },
            None => Ok(crate::cpu::frontend::run(img, params, rb)?),
        }
    }

    /// Frames that exceeded a device limit and ran on the CPU twin instead.
    pub fn cpu_fallback_frames(&self) -> usize {
        self.cpu_frames
    }
}
