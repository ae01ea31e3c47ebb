//! Stereo (VISTA stage 1, SPEC Part 2.1): calibration file → Bouguet rectification maps →
//! GPU undistort + rectify → SAD block matching with left/right check → disparity (f32,
//! +inf = invalid, with a per-pixel confidence) → depth, 3-D points, PLY; PFM / 16-bit PNG
//! / preview output and Middlebury-style evaluation.
//!
//! ```
//! use vigil::gpu::Exec;
//! use vigil::image::Gray8;
//! use vigil::stereo::{SadParams, StereoMatcher};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // A textured pair: background at disparity 5, a nearer box (disparity 10) in the middle.
//! let (left, right): (Gray8, Gray8) = vigil::bench::synthetic_stereo(64, 24, 5, 1);
//! let mut m = StereoMatcher::new(&Exec::Cpu);
//! let p = SadParams { num_disp: 16, block: 5, ..Default::default() };
//! let d = m.compute(&left, &right, &p)?;
//! assert_eq!(d.get(50, 3).round(), 5.0);
//! assert_eq!(d.get(32, 12).round(), 10.0);
//! # Ok(()) }
//! ```
#![allow(non_snake_case)]

pub mod calib;
pub mod disparity;
pub mod eval;
pub mod io;
pub mod reconstruct;

pub use calib::{Calibration, Camera, Rectification};
pub use disparity::{Disparity, FillParams, SadParams, StereoMatcher};

use std::path::PathBuf;

/// Errors of the stereo subsystem.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StereoError {
    /// A file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A calibration field is missing or invalid.
    #[error("{path}: field `{field}`: {reason}")]
    Calib {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What was wrong.
        reason: String,
    },
    /// A file is not in the expected format.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// A stereo parameter is out of range.
    #[error("stereo parameter {field}: {reason}")]
    Param {
        /// The field (key) at fault.
        field: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// The left and right images differ in size.
    #[error("left and right images differ in size: left {lw}x{lh}, right {rw}x{rh}")]
    SizeMismatch {
        /// Left width (px).
        lw: usize,
        /// Left height (px).
        lh: usize,
        /// Right width (px).
        rw: usize,
        /// Right height (px).
        rh: usize,
    },
    /// A GPU stage failed.
    #[error(transparent)]
    Gpu(#[from] crate::error::GpuError),
    /// An image could not be read or is invalid.
    #[error(transparent)]
    Image(#[from] crate::error::ImageError),
    /// Writing an output file failed.
    #[error(transparent)]
    Output(#[from] crate::output::OutputError),
}
