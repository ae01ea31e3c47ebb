//! Everything that talks to wgpu: the [`Gpu`] context, the execution choice [`Exec`], and one
//! module per WGSL kernel under [`kernels`].

pub mod context;
pub mod kernels;
pub mod params;

pub use context::{Exec, Gpu, GpuInfo};
