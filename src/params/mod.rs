//! Parameter and result types shared by the GPU kernels and their CPU twins (core layer: no
//! wgpu). Each GPU host module and each stage re-exports the ones it takes, so
//! `vigil::frontend::FrontEndParams` and `vigil::gpu::kernels::sad::SadUniform` keep working.
//!
//! * [`shader`] — `#[repr(C)]` uniform blocks mirrored by WGSL structs, buffer layouts, row
//!   packing;
//! * [`frontend`] — the sonar front end: levels, detection, parameters, components, output;
//! * [`sad`] — SAD block matching's uniform and limits;
//! * [`logpolar`] — the log-polar record layout;
//! * [`cml`] — the CML pipeline's parameters, configuration tables (TOML decoding and
//!   validation) and error type;
//! * [`cml_result`] — what a CML run produces (per-frame records, innovations, the result).

pub mod cml;
pub mod cml_result;
pub mod frontend;
pub mod logpolar;
pub mod sad;
pub mod shader;
