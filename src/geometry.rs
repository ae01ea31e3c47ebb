//! Geometry shared by the estimators, the stages and the drawing code (core layer): angle
//! wrapping, the axes of a 2×2 covariance, and a stereo pair's rectification (rotations,
//! rectified camera, remap tables) as the CPU twin and the GPU kernel both take it.
//!
//! Vector types: glam for f32 image and GPU work (and the calibration's f64 `DMat3`, and
//! MATRIX's planar `DVec2` points), nalgebra for estimation ([`crate::kalman`],
//! [`crate::slam`]).

#![warn(missing_docs)]

/// Wraps an angle to `(−π, π]`: the one angle wrap of the crate (`slam::wrap_angle`,
/// `sonar::frame::wrap_pi` and `matrix::wrap_angle` re-export it). Angles already in range
/// are returned unchanged, bit for bit.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    if a > -PI && a <= PI {
        return a;
    }
    let mut r = (a + PI).rem_euclid(2.0 * PI) - PI;
    if r <= -PI {
        r += 2.0 * PI;
    }
    r
}

/// Semi-axes (1σ) and orientation of a 2×2 covariance.
pub fn cov_axes(cov: [[f64; 2]; 2]) -> (f64, f64, f64) {
    let (a, b, d) = (cov[0][0], cov[0][1], cov[1][1]);
    let tr = a + d;
    let det = a * d - b * b;
    let disc = ((tr * tr / 4.0) - det).max(0.0).sqrt();
    let l1 = (tr / 2.0 + disc).max(0.0);
    let l2 = (tr / 2.0 - disc).max(0.0);
    let ang = 0.5 * (2.0 * b).atan2(a - d);
    (l1.sqrt(), l2.sqrt(), ang)
}

/// Fixed-point fraction bits of the remap tables (1/32 px, as OpenCV's INTER_BITS).
pub const MAP_BITS: u32 = 5;

/// The rectification of a calibration: rotations, the common rectified camera and the remap
/// tables (per output pixel, source x and y in 1/32 px, left then right).
#[derive(Clone, Debug)]
#[allow(non_snake_case)]
pub struct Rectification {
    /// Image width (pixels), both views.
    pub width: usize,
    /// Image height (pixels), both views.
    pub height: usize,
    /// Rotation of the left camera into the rectified frame (rows).
    pub R1: [[f64; 3]; 3],
    /// Rotation of the right camera into the rectified frame (rows).
    pub R2: [[f64; 3]; 3],
    /// Rectified focal length (pixels) and principal point, shared by both views.
    pub f: f64,
    /// Rectified principal point x (pixels).
    pub cx: f64,
    /// Rectified principal point y (pixels).
    pub cy: f64,
    /// Baseline |Tx| of the rectified pair, metres.
    pub baseline: f64,
    /// `[left x, left y, right x, right y]` tables of `width * height` i32 each.
    pub maps: [Vec<i32>; 4],
}
