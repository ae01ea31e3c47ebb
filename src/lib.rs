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
//! # Module map: four layers
//!
//! A module only uses modules of its own layer or a lower one; `tests/layering.rs` reads
//! every `crate::` path under `src/` and fails on an upward one (it lists the edges
//! still allowed, with their reasons).
//!
//! | layer | modules | what |
//! |---|---|---|
//! | **core** (no wgpu) | [`params`], [`geometry`], [`kalman`], [`cpu`], [`image`], [`error`], [`output`], [`draw`], [`slam`], [`track`], [`sonar`] (frames, features), [`stereo`] (calibration, I/O, evaluation), [`vista`] (graph, max-flow, partition, obstacles, tracker, ground), [`matrix`] (ADM, ADP, APP, ATG) | parameter and result types shared by the GPU kernels and their CPU twins; the CPU twins; geometry and the Kalman core; the estimators, each with a `step`-style API |
//! | **gpu** | [`gpu`] | the context ([`gpu::Gpu`], [`gpu::Exec`]) and one host module per WGSL kernel |
//! | **pipeline** | [`pipeline`], [`frontend`], `stereo::disparity`, `vista::fovea`, `vista::segment` | stage order and scratch; each stage runs on the GPU or the CPU twin of an [`Exec`] |
//! | **app** | `cli` (the binary, feature `cli`), [`app`] (the pipelines' file I/O and plots: [`app::cml_io`]), [`bench`](mod@bench), [`mcap`], the simulators (`sonar::sim`, `vista::sim`, `matrix::sim`, `track::scenario`, `track::landmark_sim`, `matrix::vista_source`), the Python binding (feature `python`) | command line, robot-log formats, `vigil bench`, scenario generators |
//!
//! The feature `cli` (default) carries the app layer's dependencies (clap, indicatif,
//! anyhow): `cargo build --no-default-features --lib` builds the library without them.
//! The most used types are re-exported here at the root, and [`wgpu`] itself, so a host
//! application names the same wgpu vigil was built with.
//!
//! # One example per pipeline
//!
//! **Sonar front end** (median → levels → hysteresis → components), headless:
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
//!
//! **CML**, streamed: one frame at a time through [`CmlStream`] (the full program, with the
//! map printed, is `examples/cml_stream.rs`):
//!
//! ```
//! use vigil::frontend::{FrontEnd, Readback};
//! use vigil::load_sequence_config;
//! use vigil::pipeline::cml::CmlParams;
//! use vigil::{CmlStream, Exec};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank");
//! let seq = vigil::sonar::SonarSequence::open(&dir)?;
//! let (settings, cfg) = load_sequence_config(&dir)?;
//! let mut params = CmlParams::default();
//! if let Some(s) = &settings { params.apply_settings(s)?; }
//! params.apply_config(&cfg)?;
//! let mut fe = FrontEnd::new(&Exec::Cpu);
//! let mut stream = CmlStream::new(params.clone(), seq.frames[0].1.clone(), None)?;
//! for i in 0..seq.len() {
//!     let f = seq.frame(i)?;
//!     let out = fe.run(&f.image, &params.frontend, Readback::default())?;
//!     stream.step(&out, None, f.meta.time, None)?;
//! }
//! let result = stream.finish(Vec::new())?;
//! assert!(result.map.n_targets() >= 1);
//! # Ok(()) }
//! ```
//!
//! **VISTA**, one simulated stereo frame through every stage (SAD → fovea → graph →
//! partition → obstacles → tracker):
//!
//! ```
//! use vigil::vista::obstacles::StereoGeometry;
//! use vigil::vista::sim::{Flight, FlightParams};
//! use vigil::vista::tracker::Tracker;
//! use vigil::{Exec, VistaParams, VistaPipeline};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let fp = FlightParams { start_range: 25.0, frames: Some(1), ..FlightParams::default() };
//! let flight = Flight::new(fp.scaled(160, 120))?;
//! let (left, right) = flight.render(0);
//! let truth = flight.truth(0);
//! let c = &flight.calib;
//! let geo = StereoGeometry { f: c.f, cx: c.cx, cy: c.cy, baseline: c.baseline };
//! let params = VistaParams::for_width(160);
//! let mut tracker = Tracker::new(params.tracker)?;
//! let mut pipe = VistaPipeline::new(&Exec::Cpu);
//! let out = pipe.process(&left, &right, &geo, &truth.pose, 0.0, &params, &mut tracker)?;
//! assert!(out.k >= 1);
//! # Ok(()) }
//! ```
//!
//! **MATRIX** planning runs closed-loop through `vigil matrix` (see [`matrix`]); its
//! layers are plain functions of their state.

// Everything public is documented (clippy runs with -D warnings, so a gap fails CI).
#![warn(missing_docs)]

#[doc(hidden)]
pub mod app;
pub mod bench; // `vigil bench`: app layer, public for benches/ and tests/
pub mod chart;
pub mod cpu;
pub mod draw;
pub mod error;
pub mod frontend;
pub mod geometry;
pub mod gpu;
pub mod image;
pub mod kalman;
pub mod matrix;
pub mod mcap;
pub mod output;
pub mod params;
pub mod pipeline;
pub mod slam;
pub mod sonar;
pub mod stereo;
pub mod track;
pub mod vista;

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

/// The glam vigil's geometry types come from (`matrix` points are `glam::DVec2`).
pub use ::glam;
/// The wgpu vigil is built against, for hosts that share their device with vigil
/// (`examples/host_app.rs`).
pub use ::wgpu;

/// Reads a sonar sequence's `sequence.toml` (settings and the `[tracker]`/`[sensor]`
/// tables), for streaming it through [`CmlStream`] (app layer: file I/O).
pub use app::cml_io::load_sequence_config;
pub use error::{GpuError, ImageError};
pub use frontend::{Component, FrontEnd, FrontEndOutput, FrontEndParams};
pub use gpu::{Exec, Gpu, GpuInfo};
pub use image::{Gray8, GrayF32};
pub use kalman::{joseph_update, KalmanError};
pub use pipeline::cml::stream::CmlStream;
pub use pipeline::cml::{CmlParams, CmlResult};
pub use pipeline::vista::{VistaParams, VistaPipeline};
pub use slam::StochasticMap;
pub use stereo::{Calibration, Disparity, SadParams, StereoMatcher};
