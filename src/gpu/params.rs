//! `#[repr(C)]` parameter blocks shared with the shaders. Each struct names the WGSL struct
//! it mirrors; `tests/shader_validation.rs` checks that naga sees the same size.

use bytemuck::{Pod, Zeroable};

/// Mirrors `FrameParams` in shaders/frontend_common.wgsl (16 × u32 = 64 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct FrameParams {
    pub width: u32,
    pub height: u32,
    /// u32 words per row (4 pixels per word; rows padded).
    pub stride: u32,
    pub median_k: u32,
    pub low_mode: u32,
    pub low_value: u32,
    pub high_mode: u32,
    pub high_value: u32,
    pub max_components: u32,
    pub pad: [u32; 7],
}

/// Words in one component record of the `comps` buffer (see label.wgsl).
pub const COMP_WORDS: usize = 32;
/// Header words before the first record: `[count, overflow, 0, 0]`.
pub const COMP_HEADER: usize = 4;
/// Histogram buffer: 256 bins, then low and high levels, padded to 260 words.
pub const HIST_WORDS: usize = 260;

/// Words per padded row of packed 8-bit pixels.
pub fn stride_words(width: usize) -> usize {
    width.div_ceil(4)
}

/// Packs an 8-bit image into u32 words, 4 pixels per word, rows padded to `stride_words`.
/// Pad bytes are zero. Reuses `out`.
pub fn pack_rows(width: usize, height: usize, data: &[u8], out: &mut Vec<u32>) {
    let s = stride_words(width);
    out.clear();
    out.resize(s * height, 0);
    for y in 0..height {
        let row = &data[y * width..(y + 1) * width];
        let dst = &mut out[y * s..(y + 1) * s];
        for (w, chunk) in dst.iter_mut().zip(row.chunks(4)) {
            let mut b = [0u8; 4];
            b[..chunk.len()].copy_from_slice(chunk);
            *w = u32::from_le_bytes(b);
        }
    }
}

/// Inverse of [`pack_rows`].
pub fn unpack_rows(width: usize, height: usize, words: &[u32]) -> Vec<u8> {
    let s = stride_words(width);
    let mut out = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            out.push((words[y * s + x / 4] >> ((x % 4) * 8)) as u8);
        }
    }
    out
}
