//! Disparity → depth and 3-D points (SPEC 2.1): Z = f·b / d, X = (u − cx)·Z / f,
//! Y = (v − cy)·Z / f, in the rectified left camera frame (x right, y down, z forward,
//! metres); range resolution Δr(r) = r² / (b·f); PLY point-cloud output.

use super::{Disparity, Rectification, StereoError};
use std::io::Write;
use std::path::Path;

/// The rectified camera: focal length f (pixels), principal point, baseline b (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoGeometry {
    /// Focal length (px).
    pub f: f64,
    /// Principal point column (px).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
    /// Baseline (m).
    pub baseline: f64,
}

impl StereoGeometry {
    /// Checks f > 0 and b > 0.
    pub fn new(f: f64, cx: f64, cy: f64, baseline: f64) -> Result<Self, StereoError> {
        if !(f.is_finite() && f > 0.0) {
            return Err(StereoError::Param {
                field: "focal",
                reason: format!("focal length must be positive, found {f}"),
            });
        }
        if !(baseline.is_finite() && baseline > 0.0) {
            return Err(StereoError::Param {
                field: "baseline",
                reason: format!("baseline must be positive, found {baseline}"),
            });
        }
        Ok(Self {
            f,
            cx,
            cy,
            baseline,
        })
    }

    /// The geometry of a rectification's output camera.
    pub fn from_rectification(r: &Rectification) -> Self {
        Self {
            f: r.f,
            cx: r.cx,
            cy: r.cy,
            baseline: r.baseline,
        }
    }

    /// Depth Z = f·b / d (None for invalid or non-positive disparities).
    pub fn depth(&self, d: f32) -> Option<f64> {
        (d.is_finite() && d > 0.0).then(|| self.f * self.baseline / d as f64)
    }

    /// The 3-D point of pixel (u, v) with disparity d.
    pub fn point(&self, u: f64, v: f64, d: f32) -> Option<[f64; 3]> {
        let z = self.depth(d)?;
        Some([(u - self.cx) * z / self.f, (v - self.cy) * z / self.f, z])
    }

    /// Range resolution at range r for a one-pixel disparity step: Δr = r² / (b·f).
    pub fn range_resolution(&self, r: f64) -> f64 {
        range_resolution(r, self.baseline, self.f)
    }
}

/// Δr(r) = r² / (b·f), b in metres, f in pixels (SPEC eq. 3).
pub fn range_resolution(r: f64, b: f64, f: f64) -> f64 {
    r * r / (b * f)
}

/// A 3-D point with the gray value of its pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// Position in the left camera frame (m; x right, y down, z forward).
    pub p: [f64; 3],
    /// Gray value of the pixel.
    pub gray: u8,
}

/// Every valid pixel as a point (`gray` from `image` when given, else 255).
pub fn points(
    disp: &Disparity,
    g: &StereoGeometry,
    image: Option<&crate::image::Gray8>,
) -> Vec<Point> {
    let mut out = Vec::new();
    for v in 0..disp.height {
        for u in 0..disp.width {
            if let Some(p) = g.point(u as f64, v as f64, disp.get(u, v)) {
                let gray = image.map(|i| i.get(u, v)).unwrap_or(255);
                out.push(Point { p, gray });
            }
        }
    }
    out
}

/// Writes an ASCII PLY (x y z as float, red green blue as uchar).
pub fn write_ply(path: &Path, pts: &[Point]) -> Result<(), StereoError> {
    Ok(crate::output::write_with(path, |w| {
        write!(
            w,
            "ply\nformat ascii 1.0\ncomment vigil stereo: rectified left camera frame, metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
            pts.len()
        )?;
        for q in pts {
            writeln!(
                w,
                "{} {} {} {g} {g} {g}",
                q.p[0] as f32,
                q.p[1] as f32,
                q.p[2] as f32,
                g = q.gray
            )?;
        }
        Ok(())
    })?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_point_and_resolution() {
        let g = StereoGeometry::new(500.0, 320.0, 240.0, 0.2).unwrap();
        assert_eq!(g.depth(10.0), Some(10.0));
        assert_eq!(g.depth(0.0), None);
        assert_eq!(g.depth(f32::INFINITY), None);
        let p = g.point(420.0, 240.0, 10.0).unwrap();
        assert!((p[0] - 2.0).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 10.0).abs() < 1e-12);
        // One pixel of disparity at 10 m: Z(10) − Z(11) ≈ Δr.
        let dr = g.range_resolution(10.0);
        assert!((dr - 1.0).abs() < 1e-12);
        assert!(StereoGeometry::new(0.0, 0.0, 0.0, 1.0).is_err());
        assert!(StereoGeometry::new(1.0, 0.0, 0.0, 0.0).is_err());
    }
}
