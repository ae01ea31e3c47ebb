//! # vigil
//!
//! GPU perception pipelines for autonomous vehicles, on wgpu compute shaders:
//!
//! * **CML** — sonar Concurrent Mapping and Localisation: sonar frame → median → histogram
//!   double threshold (8-connected hysteresis) → blobs → Reid MHT → augmented-state EKF map.
//! * **VISTA** — stereo obstacle detection: rectified pair → SAD block matching with
//!   left/right check → log-polar foveation → min-cut segmentation → obstacle tracking,
//!   feeding the **MATRIX** planning layers.
//!
//! GPU stages run through [`gpu::Exec`]: a [`gpu::Gpu`] opened by vigil, one wrapped around
//! a host application's `wgpu::Device` + `wgpu::Queue` ([`gpu::Gpu::from_device`]), or the
//! CPU reference kernels in [`cpu`] (identical results) when no adapter exists.
//!
//! Headless use of the sonar front end:
//!
//! ```
//! use vigil::frontend::{FrontEnd, FrontEndParams, Level, Readback};
//! use vigil::gpu::Exec;
//! use vigil::image::Gray8;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let (exec, why_cpu) = Exec::auto()?; // GPU if one opens, else the CPU reference
//! if let Some(why) = why_cpu { eprintln!("CPU reference: {why}"); }
//! let mut img = Gray8::new(64, 48)?;
//! for y in 20..26 { for x in 30..36 { img.set(x, y, 250); } }
//! let mut fe = FrontEnd::new(&exec);
//! // Percentile levels (the default) suit sonar frames; this toy frame uses absolute ones.
//! let params = FrontEndParams { low: Level::Absolute(100), high: Level::Absolute(200), ..Default::default() };
//! let out = fe.run(&img, &params, Readback::default())?;
//! assert_eq!(out.components.len(), 1);
//! assert_eq!(out.components[0].area, 36 - 4 * 3); // the 5x5 median rounds each corner
//! # Ok(()) }
//! ```

pub mod bench;
pub mod cpu;
pub mod draw;
pub mod error;
pub mod frontend;
pub mod gpu;
pub mod image;
pub mod matrix;
pub mod mcap;
pub mod output;
pub mod pipeline;
pub mod slam;
pub mod sonar;
pub mod stereo;
pub mod track;
pub mod vista;

/// The wgpu vigil is built against, for hosts that share their device with vigil
/// (`examples/host_app.rs`).
pub use wgpu;

// The Python extension (`pip install .`, feature `python`). It drives the CLI commands
// themselves (so results and messages are the CLI's): the binary's `cli` module is compiled
// into the library under this feature, and refers to the library as `vigil::`.
#[cfg(feature = "python")]
extern crate self as vigil;
#[cfg(feature = "python")]
#[allow(dead_code)]
#[path = "cli/mod.rs"]
mod cli;
#[cfg(feature = "python")]
pub mod python;
