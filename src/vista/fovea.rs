//! Log-polar foveation (SPEC 2.2): an image and its disparity map resampled onto a
//! `rings × wedges` log-polar grid, each sector represented by the median (or mean) of its
//! pixels' intensities and of their valid disparities.
//!
//! # Geometry
//! Image coordinates are continuous, pixel `(x, y)` covering `[x, x+1) × [y, y+1)`, so a
//! pixel's centre is `(x + ½, y + ½)`. Around the centre `c` (default: the image centre
//! `(w/2, h/2)`), with `ρ₀` = [`LogPolarGeometry::fovea_radius`] and
//! `R` = [`LogPolarGeometry::max_radius`] (default: the distance from `c` to the nearest
//! image edge, so every sector lies inside the image), a pixel at distance `r` and angle
//! `θ = atan2(y − c_y, x − c_x)` falls into
//! ```text
//! ring  = 0                                          if r < ρ₀       (the fovea disc)
//!       = 1 + ⌊(rings − 1) · ln(r/ρ₀) / ln(R/ρ₀)⌋      if ρ₀ ≤ r < R   (log-spaced rings)
//!       = none                                       if r ≥ R        (not sampled)
//! wedge = ⌊wedges · θ / 2π⌋,  θ ∈ [0, 2π)
//! sector = ring · wedges + wedge                     (ring-major, as the affinity graph)
//! ```
//! **\[choice\]** Ring 0 is the fovea disc, split into the wedges like every ring (a pie);
//! rings `1 … rings−1` grow geometrically by `q = (R/ρ₀)^(1/(rings−1))`, ring `k ≥ 1`
//! spanning `[ρ₀ q^(k−1), ρ₀ q^k)`. Wedge 0 starts on the +x axis; on screen (y down)
//! wedges run clockwise. Near the centre a sector can be smaller than a pixel and hold no
//! pixel at all: such a sector is **sampled** at the pixel nearest its centre point
//! (`counts = 0` marks it), so the inner rings are read at full image resolution and
//! every sector has a value. The default fovea radius `wedges / 2π` makes the first log
//! ring's arc about one pixel wide. With `R` beyond the nearest edge (up to the farthest
//! corner) sectors outside the image are sampled at the nearest in-image pixel (border
//! replicate).
//!
//! # Tables
//! [`LogPolarTables`] are computed once per (image size, geometry) in `f64` on the CPU:
//! `sector_of_pixel` (the inverse map, for display), and the sector → pixel lists in CSR
//! form (`offsets`, `pixels`, pixels of a sector in raster order) that the GPU kernel and
//! its CPU twin both walk, so they see the same pixels. [`Foveator`] caches them and
//! uploads them to the GPU once. On llvmpipe, whose loop limiter ends a shader
//! invocation's loops after 65535 iterations in total, a geometry with a sector above
//! [`crate::gpu::kernels::logpolar::LLVMPIPE_MAX_SECTOR`] pixels runs on the CPU twin
//! instead ([`Foveator::cpu_fallback`] says so).
//!
//! # Statistics
//! Intensity: lower median (rank ⌊(n−1)/2⌋) of the sector's 8-bit values, or their mean.
//! Disparity: input `f32` pixels; a disparity is **valid** when it is finite, ≥ 0 and
//! < 65536 px (NaN, ±∞ and negative values, e.g. `-1`, mark invalid pixels; 0 is valid).
//! Valid values are quantised to 1/16 px (`round_ties_even(16 d)`), and the sector takes
//! the lower median of the quantised values (or their mean); a sector with no valid
//! disparity gets `NaN`. The medians are exact on both backends (integer arithmetic).
//!
//! ```
//! use vigil::gpu::Exec;
//! use vigil::image::{Gray8, GrayF32};
//! use vigil::vista::fovea::{Foveator, LogPolarGeometry, LogPolarTables, Stat};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut img = Gray8::new(64, 48)?;
//! let mut disp = GrayF32::new(64, 48)?;
//! for y in 0..48 {
//!     for x in 0..64 {
//!         img.set(x, y, if x < 32 { 50 } else { 200 });
//!         disp.set(x, y, if y < 24 { 8.5 } else { f32::INFINITY }); // +inf = invalid
//!     }
//! }
//! let g = LogPolarGeometry::new(8, 16); // fovea radius 16/2π ≈ 2.5 px, R = 24 px
//! let mut f = Foveator::new(&Exec::Cpu); // or the Exec from Exec::auto()
//! let fovea = f.foveate(&img, &disp, &g, Stat::Median)?;
//! let t = LogPolarTables::build(64, 48, &g)?;
//! let s = t.sector_of_pixel[10 * 64 + 50] as usize; // upper right of the centre
//! assert_eq!((fovea.intensity[s], fovea.disparity[s]), (200.0, 8.5));
//! let s = t.sector_of_pixel[40 * 64 + 20] as usize; // lower left: no valid disparity
//! assert_eq!(fovea.intensity[s], 50.0);
//! assert!(fovea.disparity[s].is_nan());
//! # Ok(()) }
//! ```

use crate::cpu::logpolar::code_to_disparity;
use crate::error::{GpuError, ImageError};
use crate::gpu::kernels::logpolar::{
    GpuLogPolar, LogPolarTiming, DISP_SCALE, MODE_MEAN, MODE_MEDIAN, RECORD_WORDS,
};
use crate::gpu::Exec;
use crate::image::{Gray8, GrayF32};
use std::f64::consts::TAU;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Largest grid accepted (sectors).
pub const MAX_SECTORS: usize = 1 << 22;
/// Largest sector accepted (pixels), so that 8-bit sums fit 32 bits.
pub const MAX_SECTOR_PIXELS: usize = 1 << 24;
/// `sector_of_pixel` value of a pixel outside `max_radius`.
pub const NO_SECTOR: u32 = u32::MAX;

/// Errors of the foveation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FoveaError {
    /// A geometry parameter is out of range for the image.
    #[error("log-polar geometry: {field} = {value}: {reason}")]
    Geometry {
        /// The offending [`LogPolarGeometry`] field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Why it was rejected.
        reason: String,
    },
    /// The image or disparity map is invalid (e.g. sizes differ).
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The GPU kernel failed.
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

fn geo_err(field: &'static str, value: f64, reason: impl Into<String>) -> FoveaError {
    FoveaError::Geometry {
        field,
        value,
        reason: reason.into(),
    }
}

/// Parameters of the log-polar grid (see the module docs for the mapping).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogPolarGeometry {
    /// Number of rings (≥ 1), ring 0 being the fovea disc.
    pub rings: usize,
    /// Number of wedges (≥ 1).
    pub wedges: usize,
    /// Radius ρ₀ of the fovea disc in pixels (> 0, < max radius).
    pub fovea_radius: f64,
    /// Centre `(x, y)` in continuous image coordinates; `None` = image centre.
    pub centre: Option<(f64, f64)>,
    /// Outer radius R in pixels; `None` = distance from the centre to the nearest edge.
    pub max_radius: Option<f64>,
}

impl LogPolarGeometry {
    /// `rings × wedges` with the default fovea radius `wedges / 2π` (at least 1 px), the
    /// image centre and the inscribed radius.
    pub fn new(rings: usize, wedges: usize) -> Self {
        Self {
            rings,
            wedges,
            fovea_radius: (wedges as f64 / TAU).max(1.0),
            centre: None,
            max_radius: None,
        }
    }

    /// Number of sectors.
    pub fn sectors(&self) -> usize {
        self.rings.saturating_mul(self.wedges)
    }

    /// Checks the geometry against a `width × height` image and returns
    /// `(centre x, centre y, ρ₀, R)`.
    pub fn resolve(&self, width: usize, height: usize) -> Result<(f64, f64, f64, f64), FoveaError> {
        crate::image::check_size("log-polar image", width, height)?;
        let (w, h) = (width as f64, height as f64);
        if self.rings == 0 {
            return Err(geo_err("rings", 0.0, "must be at least 1"));
        }
        if self.wedges == 0 {
            return Err(geo_err("wedges", 0.0, "must be at least 1"));
        }
        if self
            .rings
            .checked_mul(self.wedges)
            .is_none_or(|s| s > MAX_SECTORS)
        {
            return Err(geo_err(
                "rings * wedges",
                self.rings as f64 * self.wedges as f64,
                format!("at most {MAX_SECTORS} sectors"),
            ));
        }
        let (cx, cy) = self.centre.unwrap_or((w / 2.0, h / 2.0));
        if !(cx.is_finite() && (0.0..=w).contains(&cx)) {
            return Err(geo_err(
                "centre.x",
                cx,
                format!("centre outside the image (x must lie in [0, {w}])"),
            ));
        }
        if !(cy.is_finite() && (0.0..=h).contains(&cy)) {
            return Err(geo_err(
                "centre.y",
                cy,
                format!("centre outside the image (y must lie in [0, {h}])"),
            ));
        }
        let rho0 = self.fovea_radius;
        if !(rho0.is_finite() && rho0 > 0.0) {
            return Err(geo_err("fovea_radius", rho0, "must be finite and > 0"));
        }
        let far = cx.max(w - cx).hypot(cy.max(h - cy));
        let r = match self.max_radius {
            Some(r) => {
                if !(r.is_finite() && r > 0.0) {
                    return Err(geo_err("max_radius", r, "must be finite and > 0"));
                }
                if r > far + 1e-9 {
                    return Err(geo_err(
                        "max_radius",
                        r,
                        format!("beyond the farthest image corner ({far:.2} px from the centre)"),
                    ));
                }
                r
            }
            None => cx.min(w - cx).min(cy).min(h - cy),
        };
        if rho0 >= r {
            return Err(geo_err(
                "fovea_radius",
                rho0,
                format!(
                    "larger than the image: must be below the max radius {r:.2} px{}",
                    if self.max_radius.is_none() {
                        " (distance from the centre to the nearest edge; set max_radius)"
                    } else {
                        ""
                    }
                ),
            ));
        }
        Ok((cx, cy, rho0, r))
    }
}

impl Default for LogPolarGeometry {
    /// 64 rings × 128 wedges, fovea radius 128/2π ≈ 20.4 px.
    fn default() -> Self {
        Self::new(64, 128)
    }
}

/// Sector ↔ pixel tables of one (image size, geometry). See the module docs.
#[derive(Clone, Debug, PartialEq)]
pub struct LogPolarTables {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Number of rings.
    pub rings: usize,
    /// Number of wedges.
    pub wedges: usize,
    /// Resolved centre `(x, y)`.
    pub centre: (f64, f64),
    /// ρ₀ (px).
    pub fovea_radius: f64,
    /// R (px).
    pub max_radius: f64,
    /// Ring growth factor `q` (1 with a single ring).
    pub ring_ratio: f64,
    /// Sector of each pixel (row-major), [`NO_SECTOR`] outside R. The inverse map.
    pub sector_of_pixel: Vec<u32>,
    /// CSR offsets into `pixels`, `sectors + 1` entries.
    pub offsets: Vec<u32>,
    /// Pixel indices (`y · width + x`) of each sector in raster order; an empty sector
    /// holds the one pixel nearest its centre point.
    pub pixels: Vec<u32>,
    /// Pixels that map to each sector (0 = sampled at the nearest pixel).
    pub counts: Vec<u32>,
    /// Unique id of this table (the GPU copy is keyed by it).
    pub id: u64,
}

static NEXT_TABLE_ID: AtomicU64 = AtomicU64::new(1);

impl LogPolarTables {
    /// Builds the tables for a `width × height` image.
    ///
    /// Every pixel gets exactly the sector of the per-pixel formula in the module docs,
    /// evaluated in `f64` as written there (`hypot`, `ln`, `atan2`); these shortcuts avoid
    /// most of those calls without changing a bit of the result (checked against the
    /// direct loop, `build_reference`, in the tests):
    /// * each row is scanned only over the x-range that can lie inside `R` (found with a
    ///   margin of 1e-9·R, far above `hypot`'s rounding error);
    /// * when `2·c_x` (or `2·c_y`) is an integer, `|dx|` (`|dy|`) repeats mirrored about
    ///   the centre and `hypot` is sign-symmetric, so the ring of the mirrored pixel is
    ///   copied (a quadrant's rings for the integer centres of the re-centred fovea);
    /// * runs: along a row the true angle `atan2(dy, dx)` is monotone in `dx`, and the
    ///   true radius on each side of the centre column. When the computed values at both
    ///   ends of a run, widened by 1e-12 (rad, or relative for radii and their `ln`:
    ///   thousands of times libm's error), give one wedge (ring), so does every pixel
    ///   between; otherwise the run is bisected, so no pixel costs more than one call.
    ///   The runs start either side of each boundary ray's (circle's) guessed crossing.
    ///   Wedges are never mirrored: `atan2` is not exactly symmetric after the wrap.
    pub fn build(width: usize, height: usize, g: &LogPolarGeometry) -> Result<Self, FoveaError> {
        let (cx, cy, rho0, rmax) = g.resolve(width, height)?;
        let (rings, wedges) = (g.rings, g.wedges);
        let sectors = rings * wedges;
        let log_span = (rmax / rho0).ln();
        let ring_ratio = if rings > 1 {
            (log_span / (rings - 1) as f64).exp()
        } else {
            1.0
        };
        let grid = Grid {
            width,
            height,
            cx,
            cy,
            rho0,
            rmax,
            rings,
            wedges,
            log_span,
        };
        let mut sector_of_pixel = vec![NO_SECTOR; width * height];
        let spans = grid.ring_pass(&mut sector_of_pixel);
        let counts = grid.sector_pass(&mut sector_of_pixel, &spans);
        check_sector_sizes(&counts, sectors)?;
        let (offsets, pixels) = csr(&sector_of_pixel, &counts, &spans, width);
        let mut t = Self {
            width,
            height,
            rings,
            wedges,
            centre: (cx, cy),
            fovea_radius: rho0,
            max_radius: rmax,
            ring_ratio,
            sector_of_pixel,
            offsets,
            pixels,
            counts,
            id: NEXT_TABLE_ID.fetch_add(1, Ordering::Relaxed),
        };
        t.sample_empty_sectors();
        Ok(t)
    }

    /// Points each empty sector's one pixel at the pixel nearest its centre point.
    fn sample_empty_sectors(&mut self) {
        let (width, height) = (self.width, self.height);
        for s in 0..self.sectors() {
            if self.counts[s] == 0 {
                let (x, y) = self.sector_centre(s);
                let px = (x.floor().max(0.0) as usize).min(width - 1);
                let py = (y.floor().max(0.0) as usize).min(height - 1);
                self.pixels[self.offsets[s] as usize] = (py * width + px) as u32;
            }
        }
    }

    /// Number of sectors.
    pub fn sectors(&self) -> usize {
        self.rings * self.wedges
    }

    /// `[inner, outer)` radius of ring `ring` in pixels.
    pub fn ring_radii(&self, ring: usize) -> (f64, f64) {
        if ring == 0 {
            (0.0, self.fovea_radius)
        } else {
            let q = self.ring_ratio;
            (
                self.fovea_radius * q.powi(ring as i32 - 1),
                self.fovea_radius * q.powi(ring as i32),
            )
        }
    }

    /// Centre point of sector `s` in image coordinates: radius `ρ₀/2` in the fovea disc,
    /// the geometric mean of the ring's radii elsewhere; the wedge's middle angle.
    pub fn sector_centre(&self, s: usize) -> (f64, f64) {
        let (ring, wedge) = (s / self.wedges, s % self.wedges);
        let (r0, r1) = self.ring_radii(ring);
        let r = if ring == 0 {
            r1 / 2.0
        } else {
            (r0 * r1).sqrt()
        };
        let a = (wedge as f64 + 0.5) * TAU / self.wedges as f64;
        (self.centre.0 + r * a.cos(), self.centre.1 + r * a.sin())
    }

    /// The inverse mapping: one value per image pixel, the value of its sector, or
    /// `background` outside R.
    pub fn inverse<T: Copy>(&self, values: &[T], background: T) -> Vec<T> {
        self.sector_of_pixel
            .iter()
            .map(|&s| {
                if s == NO_SECTOR {
                    background
                } else {
                    values[s as usize]
                }
            })
            .collect()
    }
}

/// Resolved geometry of one table build (see [`LogPolarTables::build`]).
struct Grid {
    width: usize,
    height: usize,
    cx: f64,
    cy: f64,
    rho0: f64,
    rmax: f64,
    rings: usize,
    wedges: usize,
    log_span: f64,
}

/// Margin (rad) around two computed angles that covers `atan2`'s error at both ends.
const ANGLE_MARGIN: f64 = 1e-12;

impl Grid {
    /// Ring of a pixel at computed distance `r = hypot(dx, dy)` from the centre,
    /// [`NO_SECTOR`] for none: the module docs' formula, exactly as the tables have always
    /// evaluated it.
    #[inline]
    fn ring_of_radius(&self, r: f64) -> u32 {
        if r < self.rho0 {
            0
        } else if r < self.rmax && self.rings > 1 {
            // `v as usize` is `v.floor() as usize` for every f64 (the cast truncates and
            // saturates negatives and NaN to 0) without a libm `floor` call.
            let k = ((self.rings - 1) as f64 * (r / self.rho0).ln() / self.log_span) as usize;
            (1 + k.min(self.rings - 2)) as u32
        } else {
            NO_SECTOR
        }
    }

    /// The one ring [`Grid::ring_of_radius`] gives every computed radius in `[lo, hi]`,
    /// if it is one: each step is monotone but `ln`, whose values are widened by 1e-12.
    fn ring_of_range(&self, lo: f64, hi: f64) -> Option<u32> {
        if hi < self.rho0 {
            return Some(0);
        }
        if lo >= self.rmax || (self.rings == 1 && lo >= self.rho0) {
            return Some(NO_SECTOR);
        }
        if !(lo >= self.rho0 && hi < self.rmax) {
            return None;
        }
        let ring = |l: f64| {
            let k = ((self.rings - 1) as f64 * l / self.log_span) as usize;
            1 + k.min(self.rings - 2)
        };
        let (l0, l1) = ((lo / self.rho0).ln(), (hi / self.rho0).ln());
        let a = ring(l0 - 1e-12 * l0.abs().max(1.0));
        (a == ring(l1 + 1e-12 * l1.abs().max(1.0))).then_some(a as u32)
    }

    /// `(t < 0 before wrapping, wedge)` of the angle `a = atan2(dy, dx)`; the wedge as the
    /// module docs' formula. Both parts are non-decreasing in `a` within one sign of `t`.
    #[inline]
    fn wedge(&self, a: f64) -> (bool, u32) {
        let t = a / TAU;
        let negative = t < 0.0;
        let t = if negative { t + 1.0 } else { t };
        let w = ((t * self.wedges as f64) as usize).min(self.wedges - 1);
        (negative, w as u32)
    }

    fn dx(&self, x: usize) -> f64 {
        x as f64 + 0.5 - self.cx
    }

    fn dy(&self, y: usize) -> f64 {
        y as f64 + 0.5 - self.cy
    }

    /// `[x0, x1)` of row `y` holding every pixel with `hypot(dx, dy) < R` (and a few
    /// just outside): the chord of radius `R (1 + 1e-9)` widened by a pixel each side.
    fn row_span(&self, y: usize) -> (usize, usize) {
        let dy = self.dy(y);
        let m = self.rmax * (1.0 + 1e-9);
        if dy.abs() >= m {
            return (0, 0);
        }
        let half = (m * m - dy * dy).max(0.0).sqrt();
        let lo = (self.cx - 0.5 - half).floor() - 1.0;
        let hi = (self.cx - 0.5 + half).ceil() + 2.0;
        let x0 = lo.max(0.0) as usize;
        let x1 = (hi.max(0.0) as usize).min(self.width);
        (x0.min(x1), x1)
    }

    /// `2c − 1` when `2c` is an integer: the index whose pixel mirrors `i` is that − `i`.
    fn mirror(c: f64) -> Option<i64> {
        let c2 = 2.0 * c;
        (c2.fract() == 0.0 && c2.abs() < 1e15).then(|| c2 as i64 - 1)
    }

    /// Writes each pixel's ring into `sop` (row spans only, mirrored rows and columns
    /// copied) and returns the row spans.
    fn ring_pass(&self, sop: &mut [u32]) -> Vec<(usize, usize)> {
        let w = self.width;
        let (mx, my) = (Self::mirror(self.cx), Self::mirror(self.cy));
        let mut spans = Vec::with_capacity(self.height);
        // Ring boundary radii, to guess where they cross each row.
        let radii: Vec<f64> = if self.rings > 1 {
            let step = self.log_span / (self.rings - 1) as f64;
            (0..self.rings)
                .map(|k| self.rho0 * (k as f64 * step).exp())
                .collect()
        } else {
            vec![self.rho0]
        };
        let mut probes = Vec::new();
        for y in 0..self.height {
            let (x0, x1) = self.row_span(y);
            spans.push((x0, x1));
            let twin = my
                .map(|m| m - y as i64)
                .filter(|&yp| yp >= 0 && yp < y as i64);
            if let Some(yp) = twin {
                // |dy| equal, so the same spans and rings; outside the span both stay none.
                let yp = yp as usize;
                sop.copy_within(yp * w + x0..yp * w + x1, y * w + x0);
                continue;
            }
            let row = &mut sop[y * w..(y + 1) * w];
            self.ring_row(y, (x0, x1), mx, &radii, &mut probes, row);
        }
        spans
    }

    /// The rings of row `y`'s pixels `x0..x1` into `row`: pixels whose mirror about the
    /// centre column (`mx`, see [`Grid::mirror`]) lies left of them in the span are
    /// copied, the others computed in runs on each side of the centre.
    fn ring_row(
        &self,
        y: usize,
        (x0, x1): (usize, usize),
        mx: Option<i64>,
        radii: &[f64],
        probes: &mut Vec<(usize, f64)>,
        row: &mut [u32],
    ) {
        // x copies x' = m − x when x0 ≤ x' < x, i.e. for x in (m/2, m − x0].
        let (copy0, copy1) = match mx {
            Some(m) => {
                let a = (m.div_euclid(2) + 1).clamp(x0 as i64, x1 as i64) as usize;
                let b = (m - x0 as i64 + 1).clamp(a as i64, x1 as i64) as usize;
                (a, b)
            }
            None => (x1, x1),
        };
        let dy = self.dy(y);
        // |dx| is monotone on each side of the centre column.
        let split = ((self.cx - 0.5).ceil().max(0.0) as usize).clamp(x0, copy0);
        self.ring_range(dy, (x0, split), radii, probes, row);
        self.ring_range(dy, (split, copy0), radii, probes, row);
        let split = ((self.cx - 0.5).ceil().max(0.0) as usize).clamp(copy1, x1);
        self.ring_range(dy, (copy1, split), radii, probes, row);
        self.ring_range(dy, (split, x1), radii, probes, row);
        let m = mx.unwrap_or(0);
        for x in copy0..copy1 {
            row[x] = row[(m - x as i64) as usize];
        }
    }

    /// Rings of pixels `xa..xb` of a row at `dy`, all on one side of the centre column:
    /// `hypot` is monotone there, so a run whose two end radii, widened by 1e-12
    /// relative, give one ring (see [`Grid::ring_of_range`]) is filled without more
    /// calls. The runs start either side of each boundary circle's guessed crossing.
    fn ring_range(
        &self,
        dy: f64,
        (xa, xb): (usize, usize),
        radii: &[f64],
        probes: &mut Vec<(usize, f64)>,
        row: &mut [u32],
    ) {
        if xa >= xb {
            return;
        }
        probes.clear();
        probes.push((xa, 0.0));
        // Crossings in increasing x: outward on the right side, inward on the left.
        let left = self.dx(xa) < 0.0;
        for k in 0..radii.len() {
            let r = radii[if left { radii.len() - 1 - k } else { k }];
            if r > dy.abs() {
                let half = (r * r - dy * dy).sqrt();
                let xc = self.cx - 0.5 + if left { -half } else { half };
                push_probe(probes, xc, xb);
            }
        }
        push_probe(probes, (xb - 1) as f64, xb);
        let radius = |x: usize| self.dx(x).hypot(dy);
        fill_runs(
            probes,
            &radius,
            &|r| self.ring_of_radius(r),
            &|ra, rb| {
                let widen = 1e-12 * ra.max(rb);
                self.ring_of_range(ra.min(rb) - widen, ra.max(rb) + widen)
            },
            row,
        );
    }

    /// Turns the rings in `sop` into sectors (adding each pixel's wedge) and returns the
    /// pixel count of each sector.
    fn sector_pass(&self, sop: &mut [u32], spans: &[(usize, usize)]) -> Vec<u32> {
        let w = self.width;
        let mut counts = vec![0u32; self.rings * self.wedges];
        let mut wedge = vec![0u32; w];
        // Directions of the wedge boundaries, to guess where they cross each row.
        let rays: Vec<(f64, f64)> = (0..self.wedges)
            .map(|k| (k as f64 * TAU / self.wedges as f64).sin_cos())
            .collect();
        let mut probes = Vec::new();
        for (y, &(x0, x1)) in spans.iter().enumerate() {
            if x0 == x1 {
                continue;
            }
            self.wedge_row(y, (x0, x1), &rays, &mut probes, &mut wedge);
            let row = &mut sop[y * w + x0..y * w + x1];
            for (p, &wd) in row.iter_mut().zip(&wedge[x0..x1]) {
                if *p != NO_SECTOR {
                    *p = *p * self.wedges as u32 + wd;
                    counts[*p as usize] += 1;
                }
            }
        }
        counts
    }

    /// The wedge of every pixel `x0..x1` of row `y` into `out[x0..x1]`. The pixels either
    /// side of where each boundary ray `rays[k] = (sin, cos)` crosses the row are
    /// evaluated first (a guess only: each run between them is still checked, and
    /// bisected where the check fails).
    fn wedge_row(
        &self,
        y: usize,
        (x0, x1): (usize, usize),
        rays: &[(f64, f64)],
        probes: &mut Vec<(usize, f64)>,
        out: &mut [u32],
    ) {
        let dy = self.dy(y);
        let angle = |x: usize| dy.atan2(self.dx(x));
        probes.clear();
        probes.push((x0, 0.0));
        // Crossings in increasing x: the rays in decreasing angle below the centre
        // (dy > 0), increasing above.
        let n = rays.len();
        for k in 0..n {
            let (sin, cos) = rays[if dy > 0.0 { n - 1 - k } else { k }];
            if sin * dy > 0.0 {
                push_probe(probes, self.cx - 0.5 + dy * cos / sin, x1);
            }
        }
        push_probe(probes, (x1 - 1) as f64, x1);
        fill_runs(
            probes,
            &angle,
            &|a| self.wedge(a).1,
            &|aa, ab| {
                let lo = self.wedge(aa.min(ab) - ANGLE_MARGIN);
                (lo == self.wedge(aa.max(ab) + ANGLE_MARGIN)).then_some(lo.1)
            },
            out,
        );
    }
}

/// Appends the pixels `⌊x⌋` and `⌊x⌋ + 1` below `end` to `probes`, those beyond the last
/// probe only, so `probes` stays strictly increasing whatever the guess `x`.
fn push_probe(probes: &mut Vec<(usize, f64)>, x: f64, end: usize) {
    if !(x >= 0.0 && x < end as f64) {
        return;
    }
    for p in [x as usize, x as usize + 1] {
        if p < end && probes.last().is_none_or(|q| p > q.0) {
            probes.push((p, 0.0));
        }
    }
}

/// Evaluates `f` at the pixels `probes` (strictly increasing), stores `value` of each,
/// then fills the runs between consecutive probes: with `uniform(f(a), f(b))` when that
/// is `Some`, otherwise by bisection. No pixel is evaluated twice.
fn fill_runs(
    probes: &mut [(usize, f64)],
    f: &impl Fn(usize) -> f64,
    value: &impl Fn(f64) -> u32,
    uniform: &impl Fn(f64, f64) -> Option<u32>,
    out: &mut [u32],
) {
    for p in probes.iter_mut() {
        p.1 = f(p.0);
        out[p.0] = value(p.1);
    }
    for pair in probes.windows(2) {
        fill_run(f, value, uniform, pair[0], pair[1], out);
    }
}

/// [`fill_runs`] strictly between `a` and `b`, whose values are known.
fn fill_run(
    f: &impl Fn(usize) -> f64,
    value: &impl Fn(f64) -> u32,
    uniform: &impl Fn(f64, f64) -> Option<u32>,
    (a, fa): (usize, f64),
    (b, fb): (usize, f64),
    out: &mut [u32],
) {
    if b <= a + 1 {
        return;
    }
    if let Some(v) = uniform(fa, fb) {
        out[a + 1..b].fill(v);
        return;
    }
    let m = a + (b - a) / 2;
    let fm = f(m);
    out[m] = value(fm);
    fill_run(f, value, uniform, (a, fa), (m, fm), out);
    fill_run(f, value, uniform, (m, fm), (b, fb), out);
}

/// Fails when a sector holds more than [`MAX_SECTOR_PIXELS`] pixels.
fn check_sector_sizes(counts: &[u32], sectors: usize) -> Result<(), FoveaError> {
    if let Some(&big) = counts.iter().max() {
        if big as usize > MAX_SECTOR_PIXELS {
            return Err(geo_err(
                "rings * wedges",
                sectors as f64,
                format!(
                    "a sector holds {big} pixels (at most {MAX_SECTOR_PIXELS}); use more sectors"
                ),
            ));
        }
    }
    Ok(())
}

/// CSR `(offsets, pixels)` of the sector map, pixels in raster order, one slot for each
/// empty sector (filled by the caller). Only the row spans hold sectors.
fn csr(sop: &[u32], counts: &[u32], spans: &[(usize, usize)], w: usize) -> (Vec<u32>, Vec<u32>) {
    let sectors = counts.len();
    let mut offsets = Vec::with_capacity(sectors + 1);
    offsets.push(0u32);
    let mut total = 0u32;
    for &c in counts {
        total += c.max(1);
        offsets.push(total);
    }
    let mut pixels = vec![0u32; total as usize];
    let mut fill: Vec<u32> = offsets[..sectors].to_vec();
    for (y, &(x0, x1)) in spans.iter().enumerate() {
        let start = y * w + x0;
        for (p, &s) in (start..).zip(&sop[start..y * w + x1]) {
            if s != NO_SECTOR {
                pixels[fill[s as usize] as usize] = p as u32;
                fill[s as usize] += 1;
            }
        }
    }
    (offsets, pixels)
}

/// Which statistic represents a sector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Stat {
    /// Lower median (exact on both backends).
    #[default]
    Median,
    /// Arithmetic mean.
    Mean,
}

/// The foveated image: one value per sector, ring-major (`ring · wedges + wedge`).
#[derive(Clone, Debug, PartialEq)]
pub struct Fovea {
    /// Number of rings.
    pub rings: usize,
    /// Number of wedges.
    pub wedges: usize,
    /// The statistic each sector value is.
    pub stat: Stat,
    /// Sector intensity (grey levels).
    pub intensity: Vec<f32>,
    /// Sector disparity (px); `NaN` = no valid disparity in the sector.
    pub disparity: Vec<f32>,
    /// Pixels mapped to each sector (0 = sampled at the pixel nearest its centre).
    pub counts: Vec<u32>,
    /// Pixels with a valid disparity among those the sector was computed from.
    pub valid: Vec<u32>,
}

impl Fovea {
    /// Builds the fovea from the kernel's raw records (shared by both backends).
    pub fn from_records(records: &[u32], tables: &LogPolarTables, stat: Stat) -> Self {
        let n = tables.sectors();
        let (mut intensity, mut disparity, mut valid) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for s in 0..n {
            let r = &records[s * RECORD_WORDS..(s + 1) * RECORD_WORDS];
            let len = (tables.offsets[s + 1] - tables.offsets[s]) as f64;
            let nv = r[3];
            valid.push(nv);
            match stat {
                Stat::Median => {
                    intensity.push(r[0] as f32);
                    disparity.push(if nv == 0 {
                        f32::NAN
                    } else {
                        code_to_disparity(r[1])
                    });
                }
                Stat::Mean => {
                    intensity.push((r[0] as f64 / len) as f32);
                    let sum = r[1] as u64 | (r[2] as u64) << 32;
                    disparity.push(if nv == 0 {
                        f32::NAN
                    } else {
                        ((sum - nv as u64) as f64 / (nv as f64 * DISP_SCALE as f64)) as f32
                    });
                }
            }
        }
        Self {
            rings: tables.rings,
            wedges: tables.wedges,
            stat,
            intensity,
            disparity,
            counts: tables.counts.clone(),
            valid,
        }
    }

    /// Intensity mapped back to the image (rounded; 0 outside R).
    pub fn intensity_image(&self, tables: &LogPolarTables) -> Gray8 {
        let v: Vec<u8> = self
            .intensity
            .iter()
            .map(|&i| i.round().clamp(0.0, 255.0) as u8)
            .collect();
        Gray8 {
            width: tables.width,
            height: tables.height,
            data: tables.inverse(&v, 0),
        }
    }

    /// Disparity mapped back to the image, scaled so that `d_max` is 255 (`None`: the
    /// largest sector disparity); no valid disparity and outside R are 0.
    pub fn disparity_image(&self, tables: &LogPolarTables, d_max: Option<f32>) -> Gray8 {
        let top = d_max
            .unwrap_or_else(|| {
                self.disparity
                    .iter()
                    .copied()
                    .filter(|d| !d.is_nan())
                    .fold(0.0, f32::max)
            })
            .max(1e-6);
        let v: Vec<u8> = self
            .disparity
            .iter()
            .map(|&d| {
                if d.is_nan() {
                    0
                } else {
                    (d / top * 255.0).round().clamp(0.0, 255.0) as u8
                }
            })
            .collect();
        Gray8 {
            width: tables.width,
            height: tables.height,
            data: tables.inverse(&v, 0),
        }
    }

    /// The cortical (log-polar) image: one row per ring, one column per wedge.
    pub fn cortical_image(&self) -> Gray8 {
        Gray8 {
            width: self.wedges,
            height: self.rings,
            data: self
                .intensity
                .iter()
                .map(|&i| i.round().clamp(0.0, 255.0) as u8)
                .collect(),
        }
    }
}

/// Tables kept by a [`Foveator`].
pub const TABLE_CACHE: usize = 4;

/// Foveates images on the GPU or with the CPU twin. Holds scratch only: the tables of the
/// last geometry and the GPU buffers.
pub struct Foveator {
    exec: Exec,
    /// The last [`TABLE_CACHE`] geometries' tables, most recent first (a fovea that
    /// follows the heading or a track switches between a few centres).
    tables: Vec<(LogPolarGeometry, Arc<LogPolarTables>)>,
    gpu: Option<GpuLogPolar>,
    fallback: crate::gpu::CpuFallback,
}

impl Foveator {
    /// A foveator running on `exec` (GPU kernel, or the CPU twin without a GPU).
    pub fn new(exec: &Exec) -> Self {
        Self {
            exec: exec.clone(),
            tables: Vec::new(),
            gpu: exec.gpu().map(|g| GpuLogPolar::new(g.clone())),
            fallback: Default::default(),
        }
    }

    /// Frames whose tables or buffers exceeded a device limit and were foveated by the
    /// CPU twin instead.
    pub fn cpu_fallback_frames(&self) -> usize {
        self.fallback.frames()
    }

    /// Where the kernel runs ("adapter (backend, type)" or "CPU reference").
    pub fn describe(&self) -> String {
        self.exec.describe()
    }

    /// The tables for this image size and geometry (built on first use, then cached).
    pub fn tables(
        &mut self,
        width: usize,
        height: usize,
        g: &LogPolarGeometry,
    ) -> Result<Arc<LogPolarTables>, FoveaError> {
        if let Some(i) = self
            .tables
            .iter()
            .position(|(cg, t)| cg == g && t.width == width && t.height == height)
        {
            let e = self.tables.remove(i);
            let t = e.1.clone();
            self.tables.insert(0, e);
            return Ok(t);
        }
        let t = Arc::new(LogPolarTables::build(width, height, g)?);
        self.tables.insert(0, (*g, t.clone()));
        self.tables.truncate(TABLE_CACHE);
        Ok(t)
    }

    /// Why the GPU kernel is not used for this image size and geometry (`None`: it is,
    /// or there is no GPU): on llvmpipe a sector above
    /// [`crate::gpu::kernels::logpolar::LLVMPIPE_MAX_SECTOR`] pixels runs on the CPU twin
    /// (identical results), as the driver cuts long shader loops short.
    pub fn cpu_fallback(
        &mut self,
        width: usize,
        height: usize,
        g: &LogPolarGeometry,
    ) -> Result<Option<String>, FoveaError> {
        let limit = match &self.gpu {
            Some(k) => k.sector_limit(),
            None => return Ok(None),
        };
        let t = self.tables(width, height, g)?;
        let big = t.counts.iter().copied().max().unwrap_or(0) as usize;
        Ok(limit.filter(|&l| big > l).map(|l| {
            format!("a sector holds {big} pixels, above this adapter's loop limit of {l}")
        }))
    }

    /// The tables, uploaded to the GPU unless the CPU twin must run (then `false`).
    fn prepare(
        &mut self,
        image: &Gray8,
        disparity: &GrayF32,
        g: &LogPolarGeometry,
    ) -> Result<(Arc<LogPolarTables>, bool), FoveaError> {
        image.same_size(disparity, "foveation: image vs disparity map")?;
        let t = self.tables(image.width, image.height, g)?;
        let on_gpu = self.gpu.is_some() && self.cpu_fallback(t.width, t.height, g)?.is_none();
        if on_gpu {
            if let Some(k) = &mut self.gpu {
                match k.set_tables(t.id, t.width * t.height, &t.offsets, &t.pixels) {
                    // A frame beyond a device limit runs on the CPU twin (identical
                    // records); said once per foveator, on stderr.
                    Err(e) if self.fallback.take(&e, t.width, t.height, "the foveation") => {
                        return Ok((t, false));
                    }
                    r => r?,
                }
            }
        }
        Ok((t, on_gpu))
    }

    /// The kernel's raw 4-word records per sector (the GPU-vs-CPU comparison point).
    pub fn records(
        &mut self,
        image: &Gray8,
        disparity: &GrayF32,
        g: &LogPolarGeometry,
        stat: Stat,
    ) -> Result<Vec<u32>, FoveaError> {
        let (t, on_gpu) = self.prepare(image, disparity, g)?;
        let mode = mode_of(stat);
        Ok(match &mut self.gpu {
            Some(k) if on_gpu => k.run(&image.data, &disparity.data, mode)?,
            _ => crate::cpu::logpolar::logpolar(
                &t.offsets,
                &t.pixels,
                &image.data,
                &disparity.data,
                mode,
            ),
        })
    }

    /// Foveates `image` and `disparity` (same size) onto the grid `g`.
    pub fn foveate(
        &mut self,
        image: &Gray8,
        disparity: &GrayF32,
        g: &LogPolarGeometry,
        stat: Stat,
    ) -> Result<Fovea, FoveaError> {
        let rec = self.records(image, disparity, g, stat)?;
        let t = self.tables(image.width, image.height, g)?;
        Ok(Fovea::from_records(&rec, &t, stat))
    }

    /// As [`Self::foveate`], with the GPU cost split into upload / kernel / read-back
    /// (`None` on the CPU backend). Slower than `foveate` (three submits and waits).
    pub fn foveate_profiled(
        &mut self,
        image: &Gray8,
        disparity: &GrayF32,
        g: &LogPolarGeometry,
        stat: Stat,
    ) -> Result<(Fovea, Option<LogPolarTiming>), FoveaError> {
        let (t, on_gpu) = self.prepare(image, disparity, g)?;
        let mode = mode_of(stat);
        let (rec, timing) = match &mut self.gpu {
            Some(k) if on_gpu => {
                let (r, tm) = k.run_profiled(&image.data, &disparity.data, mode)?;
                (r, Some(tm))
            }
            _ => (
                crate::cpu::logpolar::logpolar(
                    &t.offsets,
                    &t.pixels,
                    &image.data,
                    &disparity.data,
                    mode,
                ),
                None,
            ),
        };
        Ok((Fovea::from_records(&rec, &t, stat), timing))
    }
}

/// A deterministic synthetic stereo scene for tests, benches and the demo fallback:
/// a textured ground plane whose disparity grows towards the bottom of the image
/// (`2 + 30·y/h` px below the horizon at `h/3`, invalid sky above it), and `obstacles`
/// rectangles of constant disparity (8 … 40 px) and their own brightness; 5 % of the
/// pixels are invalid (`NaN`) as a stereo matcher's rejected matches would be.
#[doc(hidden)] // test and bench fixture
pub fn synthetic_scene(
    width: usize,
    height: usize,
    obstacles: usize,
    seed: u64,
) -> (Gray8, GrayF32) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let (w, h) = (width, height);
    let horizon = h / 3;
    let mut img = vec![0u8; w * h];
    let mut disp = vec![f32::NAN; w * h];
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if y < horizon {
                img[p] = 200u8.saturating_add(rng.gen_range(0..8));
            } else {
                img[p] = 90 + rng.gen_range(0..24);
                disp[p] = 2.0 + 30.0 * y as f32 / h as f32;
            }
        }
    }
    for _ in 0..obstacles {
        let (ow, oh) = (
            rng.gen_range(w / 16..w / 5 + 2),
            rng.gen_range(h / 10..h / 3 + 2),
        );
        let (x0, y0) = (
            rng.gen_range(0..w.saturating_sub(ow).max(1)),
            rng.gen_range(horizon / 2..h.saturating_sub(oh).max(horizon / 2 + 1)),
        );
        let (v, d) = (rng.gen_range(0..80u8), rng.gen_range(8.0..40.0f32));
        for y in y0..(y0 + oh).min(h) {
            for x in x0..(x0 + ow).min(w) {
                img[y * w + x] = v + rng.gen_range(0..16);
                disp[y * w + x] = d;
            }
        }
    }
    for d in disp.iter_mut() {
        if rng.gen_range(0..20) == 0 {
            *d = f32::NAN;
        }
    }
    (
        Gray8 {
            width: w,
            height: h,
            data: img,
        },
        GrayF32 {
            width: w,
            height: h,
            data: disp,
        },
    )
}

fn mode_of(stat: Stat) -> u32 {
    match stat {
        Stat::Median => MODE_MEDIAN,
        Stat::Mean => MODE_MEAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The direct per-pixel loop the tables were first built with (one `hypot`, `ln` and
    /// `atan2` per pixel, one pass over the whole image for the CSR lists): the oracle
    /// of [`LogPolarTables::build`]'s shortcuts.
    fn build_reference(
        width: usize,
        height: usize,
        g: &LogPolarGeometry,
    ) -> Result<LogPolarTables, FoveaError> {
        let (cx, cy, rho0, rmax) = g.resolve(width, height)?;
        let (rings, wedges) = (g.rings, g.wedges);
        let sectors = rings * wedges;
        let log_span = (rmax / rho0).ln();
        let ring_ratio = if rings > 1 {
            (log_span / (rings - 1) as f64).exp()
        } else {
            1.0
        };
        let mut sector_of_pixel = vec![NO_SECTOR; width * height];
        let mut counts = vec![0u32; sectors];
        for y in 0..height {
            let dy = y as f64 + 0.5 - cy;
            for x in 0..width {
                let dx = x as f64 + 0.5 - cx;
                let r = dx.hypot(dy);
                let ring = if r < rho0 {
                    0
                } else if r < rmax && rings > 1 {
                    let k = ((rings - 1) as f64 * (r / rho0).ln() / log_span).floor() as usize;
                    1 + k.min(rings - 2)
                } else {
                    continue;
                };
                let mut t = dy.atan2(dx) / TAU;
                if t < 0.0 {
                    t += 1.0;
                }
                let wedge = ((t * wedges as f64).floor() as usize).min(wedges - 1);
                let s = ring * wedges + wedge;
                sector_of_pixel[y * width + x] = s as u32;
                counts[s] += 1;
            }
        }
        check_sector_sizes(&counts, sectors)?;
        let mut offsets = vec![0u32];
        let mut total = 0u32;
        for &c in &counts {
            total += c.max(1);
            offsets.push(total);
        }
        let mut pixels = vec![0u32; total as usize];
        let mut fill: Vec<u32> = offsets[..sectors].to_vec();
        for (p, &s) in sector_of_pixel.iter().enumerate() {
            if s != NO_SECTOR {
                pixels[fill[s as usize] as usize] = p as u32;
                fill[s as usize] += 1;
            }
        }
        let mut t = LogPolarTables {
            width,
            height,
            rings,
            wedges,
            centre: (cx, cy),
            fovea_radius: rho0,
            max_radius: rmax,
            ring_ratio,
            sector_of_pixel,
            offsets,
            pixels,
            counts,
            id: 0,
        };
        for s in 0..sectors {
            if t.counts[s] == 0 {
                let (x, y) = t.sector_centre(s);
                let px = (x.floor().max(0.0) as usize).min(width - 1);
                let py = (y.floor().max(0.0) as usize).min(height - 1);
                t.pixels[t.offsets[s] as usize] = (py * width + px) as u32;
            }
        }
        Ok(t)
    }

    /// `build` and `build_reference` agree on every field but `id` (or both fail alike);
    /// returns whether the geometry was valid.
    fn assert_same_as_reference(w: usize, h: usize, g: &LogPolarGeometry) -> bool {
        match (LogPolarTables::build(w, h, g), build_reference(w, h, g)) {
            (Ok(fast), Ok(slow)) => {
                let fast = LogPolarTables { id: 0, ..fast };
                if fast != slow {
                    let bad =
                        (0..w * h).find(|&p| fast.sector_of_pixel[p] != slow.sector_of_pixel[p]);
                    panic!("{w}x{h} {g:?}: tables differ (first pixel {bad:?})");
                }
                true
            }
            (Err(a), Err(b)) => {
                assert_eq!(a.to_string(), b.to_string(), "{w}x{h} {g:?}");
                false
            }
            (a, b) => panic!(
                "{w}x{h} {g:?}: build {:?} vs reference {:?}",
                a.is_ok(),
                b.is_ok()
            ),
        }
    }

    #[test]
    fn fast_build_equals_the_direct_loop() {
        use rand::{Rng, SeedableRng};
        let d = LogPolarGeometry::default();
        // The cases the pipeline builds: centred 640x480 and 320x240, and the fovea
        // re-centred on a 4 px lattice with R = 240 (centres near all four edges).
        let mut fixed = vec![(640, 480, d), (320, 240, d), (641, 479, d)];
        for c in [
            (400.0, 180.0),
            (4.0, 240.0),
            (636.0, 8.0),
            (320.0, 476.0),
            (1.0, 1.0),
        ] {
            let g = LogPolarGeometry {
                centre: Some(c),
                max_radius: Some(240.0),
                ..d
            };
            fixed.push((640, 480, g));
        }
        let off = LogPolarGeometry {
            centre: Some((400.3, 180.7)),
            max_radius: Some(240.0),
            ..d
        };
        fixed.push((640, 480, off));
        for (w, h, g) in &fixed {
            assert!(assert_same_as_reference(*w, *h, g), "{w}x{h} {g:?} invalid");
        }
        let mut rng = rand_pcg::Pcg64::seed_from_u64(14);
        let mut valid = 0;
        for i in 0..600 {
            let (w, h) = (rng.gen_range(1..=90usize), rng.gen_range(1..=70usize));
            let (fw, fh) = (w as f64, h as f64);
            let q = |rng: &mut rand_pcg::Pcg64, side: f64| match rng.gen_range(0..4) {
                0 => rng.gen_range(0..=side as usize) as f64,
                1 => rng.gen_range(0..side as usize) as f64 + 0.5,
                2 => rng.gen_range(0.0..=side),
                // near an edge
                _ => [0.0, 1.0, 2.5, side - 2.0, side - 0.5, side][rng.gen_range(0..6)],
            };
            let centre = (i % 5 != 0).then(|| (q(&mut rng, fw), q(&mut rng, fh)));
            let (cx, cy) = centre.unwrap_or((fw / 2.0, fh / 2.0));
            let far = cx.max(fw - cx).hypot(cy.max(fh - cy));
            let g = LogPolarGeometry {
                rings: [1, 2, rng.gen_range(1..40)][rng.gen_range(0..3)],
                wedges: [1, 2, 3, 8, rng.gen_range(1..70)][rng.gen_range(0..5)],
                fovea_radius: rng.gen_range(0.2..0.5 * far.max(0.5)),
                centre: centre.filter(|c| c.0.max(c.1) >= 0.0),
                max_radius: (i % 3 != 0).then(|| rng.gen_range(0.4..=1.0) * far),
            };
            valid += assert_same_as_reference(w, h, &g) as usize;
        }
        assert!(valid > 300, "only {valid} valid random geometries");
    }

    #[test]
    fn every_pixel_inside_r_has_one_sector_and_lists_agree() {
        let g = LogPolarGeometry::new(16, 32);
        let t = LogPolarTables::build(97, 61, &g).unwrap();
        assert_eq!(t.offsets.len(), t.sectors() + 1);
        let mut seen = vec![0u32; 97 * 61];
        for s in 0..t.sectors() {
            let list = &t.pixels[t.offsets[s] as usize..t.offsets[s + 1] as usize];
            assert!(!list.is_empty(), "sector {s} empty");
            if t.counts[s] > 0 {
                assert_eq!(list.len(), t.counts[s] as usize);
                for &p in list {
                    assert_eq!(t.sector_of_pixel[p as usize], s as u32);
                    seen[p as usize] += 1;
                }
            }
        }
        for (p, &s) in t.sector_of_pixel.iter().enumerate() {
            assert_eq!(seen[p], (s != NO_SECTOR) as u32, "pixel {p}");
        }
        // Default R is the inscribed radius: the corners are outside.
        assert_eq!(t.sector_of_pixel[0], NO_SECTOR);
        assert!((t.max_radius - 30.5).abs() < 1e-12);
    }

    #[test]
    fn rings_are_logarithmic() {
        let g = LogPolarGeometry {
            rings: 5,
            wedges: 4,
            fovea_radius: 4.0,
            centre: Some((100.0, 100.0)),
            max_radius: Some(64.0),
        };
        let t = LogPolarTables::build(200, 200, &g).unwrap();
        assert!((t.ring_ratio - 2.0).abs() < 1e-12);
        assert_eq!(t.ring_radii(3), (16.0, 32.0));
        // Pixel centre at distance 20.5 to the right: ring 3 (16..32), wedge 0.
        let p = 100 * 200 + 120;
        assert_eq!(t.sector_of_pixel[p], 3 * 4);
        // Inside the fovea: ring 0. Straight down on screen (+y): wedge 1 (90°..180°).
        assert_eq!(t.sector_of_pixel[102 * 200 + 99], 1);
        // Beyond R: none.
        assert_eq!(t.sector_of_pixel[100 * 200 + 170], NO_SECTOR);
    }

    #[test]
    fn bad_geometries_are_errors() {
        let ok = LogPolarGeometry::new(8, 16);
        let cases = [
            (LogPolarGeometry { rings: 0, ..ok }, "rings"),
            (LogPolarGeometry { wedges: 0, ..ok }, "wedges"),
            (
                LogPolarGeometry {
                    fovea_radius: 500.0,
                    ..ok
                },
                "larger than the image",
            ),
            (
                LogPolarGeometry {
                    fovea_radius: f64::NAN,
                    ..ok
                },
                "fovea_radius",
            ),
            (
                LogPolarGeometry {
                    fovea_radius: -1.0,
                    ..ok
                },
                "fovea_radius",
            ),
            (
                LogPolarGeometry {
                    centre: Some((-1.0, 5.0)),
                    ..ok
                },
                "centre outside",
            ),
            (
                LogPolarGeometry {
                    centre: Some((5.0, 1e9)),
                    ..ok
                },
                "centre.y",
            ),
            (
                LogPolarGeometry {
                    max_radius: Some(1e6),
                    ..ok
                },
                "farthest image corner",
            ),
            (
                LogPolarGeometry {
                    max_radius: Some(2.0),
                    ..ok
                },
                "fovea_radius",
            ),
            (
                LogPolarGeometry {
                    rings: 1 << 12,
                    wedges: 1 << 12,
                    ..ok
                },
                "sectors",
            ),
        ];
        for (g, want) in cases {
            let e = LogPolarTables::build(64, 48, &g).unwrap_err().to_string();
            assert!(e.contains(want), "{g:?}: {e}");
        }
        // The centre on the edge leaves no inscribed radius unless max_radius is given.
        let edge = LogPolarGeometry {
            centre: Some((0.0, 24.0)),
            ..ok
        };
        assert!(LogPolarTables::build(64, 48, &edge).is_err());
        let t = LogPolarTables::build(
            64,
            48,
            &LogPolarGeometry {
                max_radius: Some(60.0),
                ..edge
            },
        )
        .unwrap();
        assert!(t.counts.iter().sum::<u32>() > 0);
    }
}
