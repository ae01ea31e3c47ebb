//! The `#[repr(C)]` parameter blocks shared with the shaders, and the row packing: defined in
//! the core layer ([`crate::params::shader`]) so the CPU twins use them without the GPU
//! host code; re-exported here for the kernels.

pub use crate::params::shader::*;
