//! `#[repr(C)]` parameter blocks shared with the shaders. Each struct names the WGSL struct
//! it mirrors; `tests/shader_validation.rs` checks that naga sees the same size.

use bytemuck::{Pod, Zeroable};

/// Mirrors `FrameParams` in shaders/frontend_common.wgsl (24 × u32 = 96 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct FrameParams {
    /// Frame width (px).
    pub width: u32,
    /// Frame height (px).
    pub height: u32,
    /// u32 words per row (4 pixels per word; rows padded).
    pub stride: u32,
    /// Median window side (odd; 1 = off).
    pub median_k: u32,
    /// Low level: 0 = absolute gray value, 1 = percentile.
    pub low_mode: u32,
    /// Low level: gray value, or percentile in parts per million.
    pub low_value: u32,
    /// High level: 0 = absolute gray value, 1 = percentile.
    pub high_mode: u32,
    /// High level: gray value, or percentile in parts per million.
    pub high_value: u32,
    /// Most components kept.
    pub max_components: u32,
    /// u32 words per row of the padded median input (see `pack_padded`).
    pub src_stride: u32,
    /// Detection levels: 0 = global histogram double threshold (the paper's), 1 = range
    /// normalised (per range band: noise percentile × factors, see [`crate::frontend::Detection`]).
    pub detect_mode: u32,
    /// Range axis of the bands: 0 = rows (polar frames), 1 = columns (side-scan).
    pub band_axis: u32,
    /// Number of range bands (1..=MAX_BANDS) and pixels of range per band.
    pub bands: u32,
    /// Pixels of range per band.
    pub band_size: u32,
    /// Histogram workgroups per band along the rows (rows axis: ceil(band_size / HIST_ROWS)).
    pub band_chunks: u32,
    /// Range mode: noise percentile (parts per million), low/high factors (1/1000), floor.
    pub noise_ppm: u32,
    /// Range mode: low factor (1/1000).
    pub low_factor: u32,
    /// Range mode: high factor (1/1000).
    pub high_factor: u32,
    /// Range mode: smallest level (gray).
    pub level_floor: u32,
    /// Padding to the WGSL struct's size (zero).
    pub pad: [u32; 5],
}

/// Words in one component record of the `comps` buffer (see label.wgsl).
pub(crate) const COMP_WORDS: usize = 32;
/// Words of one run record appended by `label_stats` (see label.wgsl).
pub(crate) const RUN_WORDS: usize = 7;
/// Header words before the first record: `[count, overflow, run count, reduce incomplete]`.
pub(crate) const COMP_HEADER: usize = 4;
/// Most range bands of the range-normalised detection (mirrors MAX_BANDS in
/// frontend_common.wgsl).
pub(crate) const MAX_BANDS: usize = 64;
/// Histogram buffer: band 0's 256 bins, the low and high levels the labelling passes use
/// (words 256, 257), 2 pad words, per-band (low, high) at `HIST_BAND_LEVELS + 2·b`, then the
/// 256 bins of bands 1.. at `HIST_BAND_BINS + 256·(b − 1)` (mirrors frontend_common.wgsl).
pub(crate) const HIST_BAND_LEVELS: usize = 260;
/// Word of bin 0 of band 1's histogram.
pub(crate) const HIST_BAND_BINS: usize = HIST_BAND_LEVELS + 2 * MAX_BANDS;
/// Words of the whole histogram buffer.
pub(crate) const HIST_WORDS: usize = HIST_BAND_BINS + 256 * (MAX_BANDS - 1);

/// Word of bin 0 of band `b`'s histogram in the histogram buffer.
pub(crate) fn band_bins_at(b: usize) -> usize {
    if b == 0 {
        0
    } else {
        HIST_BAND_BINS + 256 * (b - 1)
    }
}

/// Words per row segment of the labelling passes (mirrors SEG in frontend_common.wgsl).
pub(crate) const SEG_WORDS: usize = 16;
// threshold_init keeps one bit per segment word in a u32 (`segmask_at`).
const _: () = assert!(SEG_WORDS <= 32);
/// Rows of a segment band (consecutive labelling invocations take the same columns of this
/// many rows); mirrors SEG_ROWS in shaders/frontend_common.wgsl.
pub(crate) const SEG_ROWS: usize = 8;

/// Words per padded row of packed 8-bit pixels.
pub(crate) fn stride_words(width: usize) -> usize {
    width.div_ceil(4)
}

/// Packs an 8-bit image into u32 words, 4 pixels per word, rows padded to `stride_words`.
/// Pad bytes are zero. Reuses `out`.
pub(crate) fn pack_rows(width: usize, height: usize, data: &[u8], out: &mut Vec<u32>) {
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

/// Inverse of [`pack_rows`]: each row's first `width` bytes of its words (pixel x at bits
/// 8·(x % 4) is byte x of the row on little-endian hosts, the only ones vigil builds for),
/// one slice copy per row.
pub(crate) fn unpack_rows(width: usize, height: usize, words: &[u32]) -> Vec<u8> {
    let s = stride_words(width) * 4;
    let bytes: &[u8] = bytemuck::cast_slice(words);
    let mut out = Vec::with_capacity(width * height);
    for y in 0..height {
        out.extend_from_slice(&bytes[y * s..y * s + width]);
    }
    out
}

/// Packs an 8-bit image with `pad` replicated pixels on every side for the median kernel:
/// `height + 2·pad` rows of `src_stride` words, where `src_stride` covers every window read
/// by the output words (`stride_words(width) + window_words - 1`). Returns `src_stride`.
pub(crate) fn pack_padded(
    width: usize,
    height: usize,
    data: &[u8],
    pad: usize,
    window_words: usize,
    out: &mut Vec<u32>,
) -> usize {
    let src_stride = stride_words(width) + window_words - 1;
    let pw = src_stride * 4;
    out.clear();
    out.resize(src_stride * (height + 2 * pad), 0);
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(out.as_mut_slice());
    for (py, dst) in bytes.chunks_exact_mut(pw).enumerate() {
        let y = py.saturating_sub(pad).min(height - 1);
        let row = &data[y * width..(y + 1) * width];
        let (left, rest) = dst.split_at_mut(pad);
        left.fill(row[0]);
        let (mid, right) = rest.split_at_mut(width);
        mid.copy_from_slice(row);
        right.fill(row[width - 1]);
    }
    // The byte view above puts pixel x at bits 8·(x % 4) only on little-endian hosts, the
    // order the shaders read; see the compile-time check below.
    src_stride
}

#[cfg(not(target_endian = "little"))]
compile_error!("vigil packs 8-bit pixels through a byte view of u32 words: little-endian only");

#[cfg(test)]
mod tests {
    use super::*;

    /// Unpacking by row slices gives the pixels the shaders' bit layout holds (pixel x at
    /// bits 8·(x % 4) of word x / 4), and undoes `pack_rows`, at every width's padding.
    #[test]
    fn unpack_rows_reads_the_shader_layout_and_inverts_pack_rows() {
        for width in 1..=11usize {
            let height = 3;
            let data: Vec<u8> = (0..width * height).map(|i| (i * 37 + 11) as u8).collect();
            let mut words = Vec::new();
            pack_rows(width, height, &data, &mut words);
            // Padding bytes set, as a shader writing whole words leaves them.
            let s = stride_words(width);
            for y in 0..height {
                for x in width..s * 4 {
                    words[y * s + x / 4] |= 0xa5 << ((x % 4) * 8);
                }
            }
            let by_bits: Vec<u8> = (0..height)
                .flat_map(|y| (0..width).map(move |x| (y, x)))
                .map(|(y, x)| (words[y * s + x / 4] >> ((x % 4) * 8)) as u8)
                .collect();
            let out = unpack_rows(width, height, &words);
            assert_eq!(out, by_bits, "width {width}");
            assert_eq!(out, data, "width {width}");
        }
    }
}
