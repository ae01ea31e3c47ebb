//! CPU reference kernels, one per shader and named like it, written to look like the WGSL
//! (same parameters, indexing, border rule and integer arithmetic). They are the test oracle
//! for the GPU kernels and the fallback when no adapter exists.

pub mod frontend;
pub mod histogram;
pub mod label;
pub mod logpolar;
pub mod median;
pub mod rectify;
pub mod sad;
pub mod threshold;
