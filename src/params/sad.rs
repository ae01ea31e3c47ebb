//! Parameters of SAD block matching, shared by the GPU kernel
//! ([`crate::gpu::kernels::sad`], which re-exports them) and its CPU twin
//! ([`crate::cpu::sad`]).

#![warn(missing_docs)]

use bytemuck::{Pod, Zeroable};

/// Mirrors `SadUniform` in shaders/sad.wgsl (20 × u32 = 80 bytes). The CPU twin
/// (`crate::cpu::sad`) runs on the same struct.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct SadUniform {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// u32 words per packed row.
    pub stride: u32,
    /// Words per packed plane (`stride * height`).
    pub plane: u32,
    /// Disparities searched.
    pub num_disp: u32,
    /// Smallest disparity searched.
    pub min_disp: i32,
    /// Block = 2 · radius + 1.
    pub radius: u32,
    /// Rows per workgroup strip.
    pub strip_h: u32,
    /// Left/right tolerance in pixels; negative = no check.
    pub lr_tol: i32,
    /// Largest accepted block SAD; 0 = off.
    pub sad_max: u32,
    /// Uniqueness ratio in percent; 0 = off.
    pub uniqueness: u32,
    /// Smallest accepted block sum of the texture plane; 0 = off.
    pub texture: u32,
    /// 1: parabolic sub-pixel refinement.
    pub subpixel: u32,
    /// 1: x-Sobel prefilter (clamped to ± `cap`); 0: raw intensities.
    pub prefilter: u32,
    /// Prefilter clamp.
    pub cap: u32,
    /// Scanline fill (`sad_fill`): largest run of invalid pixels filled between two
    /// supporting valid pixels (px); 0 = off.
    pub fill_gap: u32,
    /// Largest difference of the two supports' integer disparity indices.
    pub fill_tol: u32,
    /// The run may also be at most `fill_rel` × the supports' (smaller) disparity (px):
    /// a bound on its metric width, `gap · b / d ≤ fill_rel · b`.
    pub fill_rel: u32,
    /// Padding to the WGSL struct size.
    pub pad: [u32; 2],
}

/// f32 bits of +inf: the invalid disparity every output keeps.
pub const INVALID_BITS: u32 = 0x7f80_0000;
/// Largest block radius the shader's private column-sum array holds (block 31).
pub const RMAX: u32 = 15;
/// Workgroup memory budget of the CPU twin's cost tile (bytes), as lavapipe's 32 KiB.
pub const WG_BUDGET: u32 = 32 * 1024;

/// Columns per invocation of the generated match kernel for `num_disp` disparities: the
/// private box-sum array (run × disparities) is kept at 512 words or less.
pub fn run_width(num_disp: u32) -> u32 {
    (512 / num_disp.max(1)).clamp(2, 8)
}
