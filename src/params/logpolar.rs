//! Constants of the log-polar record layout, shared by the GPU kernel
//! ([`crate::gpu::kernels::logpolar`], which re-exports them) and its CPU twin
//! ([`crate::cpu::logpolar`]).

#![warn(missing_docs)]

/// Disparity fixed point: codes are `round_even(d · DISP_SCALE) + 1` (1/16 px).
pub const DISP_SCALE: f32 = 16.0;
/// Disparities at or above this (2^16 px) are invalid; its f32 bit pattern is the shader's
/// `DISP_LIMIT_BITS`.
pub const DISP_LIMIT: f32 = 65536.0;
/// Words per output record.
pub const RECORD_WORDS: usize = 4;
/// Statistic mode passed to the kernel.
pub const MODE_MEDIAN: u32 = 0;
/// Sums (for means) instead of medians.
pub const MODE_MEAN: u32 = 1;
