//! A small, deterministic RGB raster canvas for overlays on images (detections on the left
//! image, blobs on sonar frames): lines, circles, ellipses, filled rectangles and a built-in
//! 5×7 bitmap font; PNG out. Charts with axes are drawn with plotters ([`crate::chart`]);
//! this canvas stays because overlays must be pixel-exact and dependency-free, and it is
//! also the raster that [`crate::chart::Figure::to_canvas`] renders into.

use crate::error::ImageError;
use std::path::Path;

/// An RGB colour, 8 bits per channel.
pub type Rgb = [u8; 3];
/// Black.
pub(crate) const BLACK: Rgb = [0, 0, 0];
/// White.
pub(crate) const WHITE: Rgb = [255, 255, 255];
/// Red.
pub(crate) const RED: Rgb = [230, 40, 40];
/// Green.
pub(crate) const GREEN: Rgb = [40, 220, 60];
/// Blue.
pub(crate) const BLUE: Rgb = [50, 90, 230];
/// Yellow.
pub(crate) const YELLOW: Rgb = [250, 220, 30];
/// Cyan.
pub const CYAN: Rgb = [30, 210, 230];
/// Magenta.
pub(crate) const MAGENTA: Rgb = [220, 50, 220];
/// Mid gray.
pub(crate) const GRAY: Rgb = [128, 128, 128];
/// Orange.
pub(crate) const ORANGE: Rgb = [250, 140, 20];

/// A distinct colour for index `i` (labels, tracks).
pub(crate) fn palette(i: usize) -> Rgb {
    const P: [Rgb; 12] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [170, 110, 40],
    ];
    P[i % P.len()]
}

/// RGB canvas, row-major, origin top-left.
#[derive(Clone, Debug)]
pub struct Canvas {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// Pixels, row-major, 3 bytes (R, G, B) each.
    pub rgb: Vec<u8>,
}

impl Canvas {
    /// A `width × height` canvas filled with `bg`.
    pub fn new(width: usize, height: usize, bg: Rgb) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend_from_slice(&bg);
        }
        Self { width, height, rgb }
    }

    /// A canvas showing an 8-bit gray image.
    pub(crate) fn from_gray(width: usize, height: usize, gray: &[u8]) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for &g in gray.iter().take(width * height) {
            rgb.extend_from_slice(&[g, g, g]);
        }
        Self { width, height, rgb }
    }

    /// Sets pixel (`x`, `y`) to `c`; points outside the canvas are ignored.
    #[inline]
    pub(crate) fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Colour of pixel (`x`, `y`) (panics outside the canvas).
    pub fn get(&self, x: usize, y: usize) -> Rgb {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Bresenham line.
    pub fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Rgb) {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return;
        }
        let lim = 4.0 * (self.width + self.height) as f64;
        let (mut x0, mut y0) = (x0.clamp(-lim, lim) as i64, y0.clamp(-lim, lim) as i64);
        let (x1, y1) = (x1.clamp(-lim, lim) as i64, y1.clamp(-lim, lim) as i64);
        let dx = (x1 - x0).abs();
        let dy = -(y1 - y0).abs();
        let sx = if x0 < x1 { 1 } else { -1 };
        let sy = if y0 < y1 { 1 } else { -1 };
        let mut err = dx + dy;
        loop {
            self.put(x0, y0, c);
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }

    /// Polyline through the points.
    pub(crate) fn polyline(&mut self, pts: &[(f64, f64)], c: Rgb) {
        for w in pts.windows(2) {
            self.line(w[0].0, w[0].1, w[1].0, w[1].1, c);
        }
    }

    /// Axis-aligned rectangle outline.
    pub fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Rgb) {
        self.line(x0, y0, x1, y0, c);
        self.line(x1, y0, x1, y1, c);
        self.line(x1, y1, x0, y1, c);
        self.line(x0, y1, x0, y0, c);
    }

    /// Fills the rectangle with corners (`x0`, `y0`), (`x1`, `y1`), edges included.
    pub(crate) fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.put(x, y, c);
            }
        }
    }

    /// Outlines the circle of radius `r` (px) centred at (`cx`, `cy`).
    pub fn circle(&mut self, cx: f64, cy: f64, r: f64, c: Rgb) {
        self.ellipse(cx, cy, r, r, 0.0, c);
    }

    /// Fills the disc of radius `r` (px) centred at (`cx`, `cy`).
    pub fn fill_circle(&mut self, cx: f64, cy: f64, r: f64, c: Rgb) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f64 <= r * r {
                    self.put(cx.round() as i64 + dx, cy.round() as i64 + dy, c);
                }
            }
        }
    }

    /// Ellipse outline with semi-axes `a`, `b` rotated by `angle` (radians, image axes).
    pub fn ellipse(&mut self, cx: f64, cy: f64, a: f64, b: f64, angle: f64, c: Rgb) {
        if !(a.is_finite() && b.is_finite()) {
            return;
        }
        let n = ((a.abs() + b.abs()) * 4.0).clamp(16.0, 2000.0) as usize;
        let (s, co) = angle.sin_cos();
        let mut pts = Vec::with_capacity(n + 1);
        for i in 0..=n {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            let (x, y) = (a * t.cos(), b * t.sin());
            pts.push((cx + co * x - s * y, cy + s * x + co * y));
        }
        self.polyline(&pts, c);
    }

    /// Covariance ellipse of a 2×2 covariance `[[sxx, sxy], [sxy, syy]]` scaled by `k` sigma,
    /// in pixel units (`scale` pixels per unit).
    pub fn cov_ellipse(
        &mut self,
        cx: f64,
        cy: f64,
        cov: [[f64; 2]; 2],
        k: f64,
        scale: f64,
        c: Rgb,
    ) {
        let (a, b, ang) = cov_axes(cov);
        self.ellipse(cx, cy, k * a * scale, k * b * scale, ang, c);
    }

    /// Text in the 5×7 font, `size` = pixel scale (1 → 6 px per glyph advance).
    pub fn text(&mut self, x: i64, y: i64, s: &str, size: i64, c: Rgb) {
        let size = size.max(1);
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for sy in 0..size {
                            for sx in 0..size {
                                self.put(cx + col * size + sx, y + row as i64 * size + sy, c);
                            }
                        }
                    }
                }
            }
            cx += 6 * size;
        }
    }

    /// Width in pixels of `s` rendered at `size`.
    pub(crate) fn text_width(s: &str, size: i64) -> i64 {
        s.chars().count() as i64 * 6 * size.max(1)
    }

    /// Writes the canvas as an RGB PNG, atomically.
    pub fn save_png(&self, path: &Path) -> Result<(), ImageError> {
        crate::image::save_rgb(path, self.width, self.height, &self.rgb)
    }
}

pub use crate::geometry::cov_axes;

fn glyph(ch: char) -> [u8; 7] {
    let ch = ch.to_ascii_uppercase();
    match ch {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '/' => [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '[' => [0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E],
        ']' => [0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '*' => [0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00],
        '\'' => [0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00],
        '"' => [0x0A, 0x0A, 0x00, 0x00, 0x00, 0x00, 0x00],
        '!' => [0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04],
        '?' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04],
        ' ' => [0; 7],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_inside_and_clips_outside() {
        let mut c = Canvas::new(20, 10, WHITE);
        c.line(-5.0, 5.0, 30.0, 5.0, RED);
        assert_eq!(c.get(0, 5), RED);
        assert_eq!(c.get(19, 5), RED);
        assert_eq!(c.get(0, 0), WHITE);
        c.text(0, 0, "1", 1, BLACK);
        assert_eq!(c.get(2, 0), BLACK); // top of the '1' stem
    }

    #[test]
    fn covariance_axes() {
        let (a, b, ang) = cov_axes([[4.0, 0.0], [0.0, 1.0]]);
        assert!((a - 2.0).abs() < 1e-12 && (b - 1.0).abs() < 1e-12 && ang.abs() < 1e-12);
    }
}
