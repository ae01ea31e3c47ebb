//! The library API of the matcher: [`SadParams`], [`Disparity`] and [`StereoMatcher`],
//! which runs the GPU kernels (`vigil.rectify`, `vigil.sad`) or their CPU twins.

use super::calib::Rectification;
use super::StereoError;
use crate::gpu::kernels::rectify::GpuRectify;
use crate::gpu::kernels::sad::{plan, GpuSad, SadFrame, SadUniform, INVALID_BITS};
use crate::gpu::params::stride_words;
use crate::gpu::Exec;
use crate::image::Gray8;

/// Block-matching parameters (defaults tuned on the Middlebury Aloe pair, see README).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SadParams {
    /// Smallest disparity searched (may be negative).
    pub min_disp: i32,
    /// Number of disparities searched, 1..=256: `min_disp ..= min_disp + num_disp − 1`.
    pub num_disp: u32,
    /// Odd block side, 3..=31.
    pub block: u32,
    /// Left/right check tolerance in pixels; `None` = no check.
    pub lr_tol: Option<u32>,
    /// Largest accepted block SAD (sum over the block); `None` = no threshold.
    pub sad_max: Option<u32>,
    /// Uniqueness ratio in percent: the best cost must beat every cost outside best ± 1 by
    /// this margin; 0 = off.
    pub uniqueness: u32,
    /// Smallest accepted block sum of min(|x-Sobel(left)|, cap); 0 = off.
    pub texture: u32,
    /// x-Sobel prefilter clamped to ± cap (as StereoBM); `None` = match raw intensities.
    pub prefilter_cap: Option<u32>,
    /// Parabola sub-pixel fit.
    pub subpixel: bool,
    /// Scanline fill of textureless runs between agreeing supports; `None` = off.
    pub fill: Option<FillParams>,
}

/// Scanline fill after the checks (`sad_fill` in shaders/sad.wgsl, CPU twin
/// `crate::cpu::sad::sad_fill`). A run of invalid pixels in a row whose two ends are valid
/// (after the left/right check, so L/R-consistent) with integer disparities within `tol`
/// of each other takes the smaller (farther) of the two disparities, when the run is at
/// most `max_gap` pixels and at most `rel` × that disparity long (a bound on its metric
/// width: `gap · b / d ≤ rel · b`). Filled pixels keep confidence 0. This is what a
/// textureless surface seen between its own two textured edges needs (a plain sign
/// panel: only its vertical edges carry x-gradient); a run between two surfaces at
/// different ranges, or reaching the image border, stays invalid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FillParams {
    /// Longest run filled (px), ≥ 1.
    pub max_gap: u32,
    /// Largest index difference of the two ends (px).
    pub tol: u32,
    /// Longest run as a multiple of the ends' disparity.
    pub rel: u32,
}

impl Default for SadParams {
    fn default() -> Self {
        Self {
            min_disp: 0,
            num_disp: 64,
            block: 9,
            lr_tol: Some(1),
            sad_max: None,
            uniqueness: 15,
            texture: 0,
            prefilter_cap: Some(31),
            subpixel: true,
            fill: None,
        }
    }
}

impl SadParams {
    /// Checks the parameters against an image of `width` columns.
    pub fn validate(&self, width: usize) -> Result<(), StereoError> {
        let bad = |field: &'static str, reason: String| Err(StereoError::Param { field, reason });
        if self.block.is_multiple_of(2) || !(3..=31).contains(&self.block) {
            return bad(
                "block",
                format!("{} must be odd and between 3 and 31", self.block),
            );
        }
        if !(1..=256).contains(&self.num_disp) {
            return bad(
                "max_disp",
                format!("{} disparities: must be between 1 and 256", self.num_disp),
            );
        }
        let hi = self.min_disp as i64 + self.num_disp as i64 - 1;
        if hi >= width as i64 || (self.min_disp as i64) <= -(width as i64) {
            // Blame the option that is out of range on its own.
            let field = if (self.min_disp as i64) <= -(width as i64)
                || self.min_disp as i64 >= width as i64
            {
                "min_disp"
            } else {
                "max_disp"
            };
            return bad(
                field,
                format!(
                    "disparity range {}..={hi} is wider than the image ({width} columns)",
                    self.min_disp
                ),
            );
        }
        if let Some(c) = self.prefilter_cap {
            if !(1..=63).contains(&c) {
                return bad("prefilter_cap", format!("{c} must be between 1 and 63"));
            }
        }
        if self.uniqueness > 1000 {
            return bad("uniqueness", format!("{}% is above 1000%", self.uniqueness));
        }
        if let Some(f) = self.fill {
            if f.max_gap == 0 || f.max_gap as usize >= width || f.rel == 0 {
                return bad(
                    "fill",
                    format!(
                        "max_gap {} must be between 1 and the width ({width}) and rel {} at least 1",
                        f.max_gap, f.rel
                    ),
                );
            }
        }
        if let Some(t) = self.lr_tol {
            if t > 255 {
                return bad("lr_tol", format!("{t} is above 255"));
            }
        }
        Ok(())
    }

    /// The kernel parameter block for a `width`×`height` frame.
    pub fn uniform(&self, width: usize, height: usize) -> SadUniform {
        let stride = stride_words(width) as u32;
        SadUniform {
            width: width as u32,
            height: height as u32,
            stride,
            plane: stride * height as u32,
            num_disp: self.num_disp,
            min_disp: self.min_disp,
            radius: self.block / 2,
            strip_h: STRIP_H,
            lr_tol: self.lr_tol.map(|t| t as i32).unwrap_or(-1),
            sad_max: self.sad_max.unwrap_or(0),
            uniqueness: self.uniqueness,
            texture: self.texture,
            subpixel: self.subpixel as u32,
            prefilter: self.prefilter_cap.is_some() as u32,
            cap: self.prefilter_cap.unwrap_or(31),
            fill_gap: self.fill.map_or(0, |f| f.max_gap),
            fill_tol: self.fill.map_or(0, |f| f.tol),
            fill_rel: self.fill.map_or(0, |f| f.rel),
            pad: [0; 2],
        }
    }
}

/// Rows per workgroup strip of the match kernel (results do not depend on it).
pub(crate) const STRIP_H: u32 = 48;

/// A disparity map of the left view: f32 pixels, `f32::INFINITY` = invalid (the PFM
/// convention), and a confidence in [0, 1] per pixel (0 where invalid).
#[derive(Clone, Debug, PartialEq)]
pub struct Disparity {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Disparity per pixel (px, row-major), `f32::INFINITY` where invalid.
    pub data: Vec<f32>,
    /// Confidence per pixel, in [0, 1] (0 where invalid).
    pub confidence: Vec<f32>,
}

impl Disparity {
    /// Disparity at column `x`, row `y` (panics outside the map).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// A valid disparity is finite.
    #[inline]
    pub fn is_valid(v: f32) -> bool {
        v.is_finite()
    }

    /// Fraction of pixels with a valid disparity.
    pub fn density(&self) -> f64 {
        let n = self.data.iter().filter(|v| v.is_finite()).count();
        n as f64 / self.data.len().max(1) as f64
    }
}

/// Runs rectification (when a calibration is set) and SAD matching on the GPU, or on the CPU
/// twins when the [`Exec`] is the CPU reference. Holds scratch only.
pub struct StereoMatcher {
    exec: Exec,
    gpu: Option<GpuSad>,
    rect: Option<Rectification>,
    gpu_rect: Option<GpuRectify>,
    fallback: crate::gpu::CpuFallback,
}

impl StereoMatcher {
    /// A matcher on `exec` (GPU kernels built on first use; no rectification).
    pub fn new(exec: &Exec) -> Self {
        let gpu = exec.gpu().map(|g| GpuSad::new(g.clone()));
        Self {
            exec: exec.clone(),
            gpu,
            rect: None,
            gpu_rect: None,
            fallback: Default::default(),
        }
    }

    /// For a single pair: the match kernel whose disparity loop is not unrolled
    /// ([`crate::gpu::kernels::sad::MatchVariant::ONE_PAIR`]; same output, ~0.95 s less
    /// LLVM compile on lavapipe at D ≤ 32), unless `VIGIL_SAD_KERNEL` names a shape.
    pub fn for_one_pair(mut self) -> Self {
        if std::env::var_os("VIGIL_SAD_KERNEL").is_none() {
            if let Some(g) = self.gpu.as_mut() {
                g.set_variant(crate::gpu::kernels::sad::MatchVariant::ONE_PAIR);
            }
        }
        self
    }

    /// The GPU match kernel's shape name (`None` on the CPU reference).
    pub fn kernel_shape(&self) -> Option<String> {
        self.gpu.as_ref().map(|g| g.variant().name())
    }

    /// Pairs that exceeded a device limit and were matched by the CPU twin instead.
    pub fn cpu_fallback_frames(&self) -> usize {
        self.fallback.frames()
    }

    /// Undistort + rectify every pair with `rect` before matching (maps uploaded once).
    pub fn set_rectification(&mut self, rect: Option<Rectification>) {
        self.gpu_rect = None;
        self.rect = rect;
    }

    /// The rectification applied before matching, if any.
    pub fn rectification(&self) -> Option<&Rectification> {
        self.rect.as_ref()
    }

    /// "adapter (backend, type)" or "CPU reference".
    pub fn backend(&self) -> String {
        self.exec.describe()
    }

    /// Disparity of the left view of a pair (raw when a rectification is set, else already
    /// rectified).
    pub fn compute(
        &mut self,
        left: &Gray8,
        right: &Gray8,
        p: &SadParams,
    ) -> Result<Disparity, StereoError> {
        Ok(self.compute_with_left(left, right, p, false)?.0)
    }

    /// As [`Self::compute`], also returning the left image the disparity belongs to when a
    /// rectification is set and `want_left` (the rectified left view; read back with the
    /// disparity in the same read-back on the GPU). `None` without a rectification: then
    /// it is `left` itself.
    pub(crate) fn compute_with_left(
        &mut self,
        left: &Gray8,
        right: &Gray8,
        p: &SadParams,
        want_left: bool,
    ) -> Result<(Disparity, Option<Gray8>), StereoError> {
        self.check(left, right, p)?;
        let (w, h) = (left.width, left.height);
        let u = p.uniform(w, h);
        let want_left = want_left && self.rect.is_some();
        let cpu = |rect: &Option<Rectification>| -> Result<_, StereoError> {
            let (l, r) = match rect {
                None => (left.clone(), right.clone()),
                Some(rc) => crate::cpu::rectify::rectify_pair(rc, left, right)?,
            };
            let o = crate::cpu::sad::sad(&l.data, &r.data, &u);
            let disp = o.disp.iter().map(|&b| f32::from_bits(b)).collect();
            Ok((disp, o.conf, want_left.then_some(l)))
        };
        let (disp, conf, rect_left) = match self.gpu.as_mut() {
            Some(g) => {
                let run = |g: &mut GpuSad, gpu_rect: &mut Option<GpuRectify>| {
                    let out = match &self.rect {
                        None => g.run(left, right, &u)?,
                        Some(r) => {
                            let gr = ensure_rect(gpu_rect, g, r)?;
                            gr.upload(left, right)?;
                            let dst = g.src_buffer(w, h)?.clone();
                            g.run_with_left(w, h, &u, want_left, |enc| gr.record(enc, &dst, None))?
                        }
                    };
                    let l = out.left.map(|words| Gray8 {
                        width: w,
                        height: h,
                        data: crate::gpu::params::unpack_rows(w, h, &words),
                    });
                    Ok::<_, StereoError>((out.disp, out.conf, l))
                };
                match run(g, &mut self.gpu_rect) {
                    // A pair beyond a device limit is matched by the CPU twin (identical
                    // result); said once per matcher, on stderr.
                    Err(StereoError::Gpu(e)) if self.fallback.take(&e, w, h, "the SAD matcher") => {
                        cpu(&self.rect)?
                    }
                    r => r?,
                }
            }
            None => cpu(&self.rect)?,
        };
        debug_assert_eq!(INVALID_BITS, f32::INFINITY.to_bits());
        let d = Disparity {
            width: w,
            height: h,
            data: disp,
            confidence: conf,
        };
        Ok((d, rect_left))
    }

    /// Sizes and parameters of a pair.
    fn check(&self, left: &Gray8, right: &Gray8, p: &SadParams) -> Result<(), StereoError> {
        if left.width != right.width || left.height != right.height {
            return Err(StereoError::SizeMismatch {
                lw: left.width,
                lh: left.height,
                rw: right.width,
                rh: right.height,
            });
        }
        if let Some(r) = &self.rect {
            if (left.width, left.height) != (r.width, r.height) {
                return Err(StereoError::Param {
                    field: "image_size",
                    reason: format!(
                        "images are {}x{} but the calibration is for {}x{}",
                        left.width, left.height, r.width, r.height
                    ),
                });
            }
        }
        p.validate(left.width)
    }

    /// Records this pair's GPU work into a caller's encoder, without submitting: the upload
    /// of the pair (queued on the queue, it lands with the next submit), the rectification
    /// when one is set, and the matcher's passes (each timed with `timer`). Returns the
    /// matcher's frame buffers, whose `src` left plane then holds the (rectified) left view
    /// and `disp` / `conf` the result once the caller's submit is done.
    ///
    /// `Ok(None)`: the pair runs on the CPU (the CPU reference [`Exec`], or a pair beyond a
    /// device limit, said once on stderr); use [`Self::compute`] for it.
    pub fn record(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        left: &Gray8,
        right: &Gray8,
        p: &SadParams,
        mut timer: Option<&mut crate::gpu::PassTimer>,
    ) -> Result<Option<SadFrame<'_>>, StereoError> {
        self.check(left, right, p)?;
        let (w, h) = (left.width, left.height);
        let u = p.uniform(w, h);
        let Some(g) = self.gpu.as_mut() else {
            return Ok(None);
        };
        if let Err(e) = plan(&g.gpu().info, w, h, u.num_disp) {
            return match self.fallback.take(&e, w, h, "the SAD matcher") {
                true => Ok(None),
                false => Err(e.into()),
            };
        }
        let res = (|| -> Result<(), crate::error::GpuError> {
            match &self.rect {
                None => g.upload(left, right)?,
                Some(r) => {
                    let gr = ensure_rect(&mut self.gpu_rect, g, r)?;
                    gr.upload(left, right)?;
                    let dst = g.src_buffer(w, h)?.clone();
                    gr.record(enc, &dst, timer.as_deref_mut());
                }
            }
            g.record(enc, w, h, &u, timer)
        })();
        match res {
            Ok(()) => Ok(self.gpu.as_ref().and_then(|g| g.frame())),
            Err(e) if self.fallback.take(&e, w, h, "the SAD matcher") => Ok(None),
            Err(e) => Err(e.into()),
        }
    }
}

/// The GPU rectifier of `r`, made (tables uploaded) on first use.
fn ensure_rect<'a>(
    slot: &'a mut Option<GpuRectify>,
    g: &GpuSad,
    r: &Rectification,
) -> Result<&'a mut GpuRectify, crate::error::GpuError> {
    if slot.is_none() {
        *slot = Some(GpuRectify::new(g.gpu().clone(), r)?);
    }
    Ok(slot.as_mut().expect("set"))
}
