// Shared by median.wgsl, histogram.wgsl, threshold.wgsl and label.wgsl: the front end's
// parameter block and bindings. Mirrors `FrameParams` in src/gpu/params.rs (same field
// order, 24 u32 = 96 bytes; keep both in sync, a test checks the size).
struct FrameParams {
    width: u32,
    height: u32,
    stride: u32,          // u32 words per image row (4 pixels per word, rows padded)
    median_k: u32,
    low_mode: u32,        // 0 = absolute gray value, 1 = percentile in parts per million
    low_value: u32,
    high_mode: u32,
    high_value: u32,
    max_components: u32,
    src_stride: u32,      // u32 words per row of the padded median input
    detect_mode: u32,     // 0 = global levels (paper), 1 = range-normalised (per band)
    band_axis: u32,       // 0 = range along rows (polar), 1 = along columns (side-scan)
    bands: u32,           // range bands (1..=MAX_BANDS)
    band_size: u32,       // pixels of range per band
    band_chunks: u32,     // histogram workgroups per band (rows axis)
    noise_ppm: u32,       // range mode: noise percentile, parts per million
    low_factor: u32,      // range mode: low level = noise * low_factor / 1000 (rounded)
    high_factor: u32,     // range mode: high level = noise * high_factor / 1000 (rounded)
    level_floor: u32,     // range mode: smallest level (>= 1)
    pad1: u32,
    pad2: u32,
    pad3: u32,
    pad4: u32,
    pad5: u32,
}

const NONE: u32 = 0xffffffffu;
// `labels` holds (root raster index + 1) for pixels >= low; background entries are never
// read (nor cleared): foreground is decided from the filtered bytes.
// Component record layout in `comps` (u32 words), after a 4-word header
// [count, overflow, run count, reduce incomplete]. Mirrors COMP_* and RUN_WORDS in src/gpu/params.rs.
const COMP_WORDS: u32 = 32u;
const COMP_HEADER: u32 = 4u;
const COMP_HEAD: u32 = 29u;   // word of a record holding (first run index + 1) of its list
const RUN_WORDS: u32 = 7u;
// Levels live after the 256 histogram bins: hist[256] = low, hist[257] = high.
const HIST_LOW: u32 = 256u;
const HIST_HIGH: u32 = 257u;
// Range bands (mirrors MAX_BANDS, HIST_BAND_LEVELS, HIST_BAND_BINS in src/gpu/params.rs):
// band b's (low, high) at HIST_BAND_LEVELS + 2b; its bins at 0 (b = 0) or
// HIST_BAND_BINS + 256 (b - 1).
const MAX_BANDS: u32 = 64u;
const HIST_BAND_LEVELS: u32 = 260u;
const HIST_BAND_BINS: u32 = 388u;

fn band_bins_at(b: u32) -> u32 {
    if b == 0u {
        return 0u;
    }
    return HIST_BAND_BINS + 256u * (b - 1u);
}

// Range band of pixel (x, y).
fn band_of(x: u32, y: u32) -> u32 {
    let r = select(y, x, P.band_axis == 1u);
    return min(r / P.band_size, P.bands - 1u);
}

@group(0) @binding(0) var<uniform> P: FrameParams;
@group(0) @binding(1) var<storage, read> src: array<u32>;
@group(0) @binding(2) var<storage, read_write> filt: array<u32>;
@group(0) @binding(3) var<storage, read_write> hist: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> labels: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read_write> info: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> comps: array<atomic<u32>>;
// Final labels (root + 1, 0 = background) written by label_compress with plain stores, so
// the passes after it read them without atomics.
@group(0) @binding(7) var<storage, read_write> roots: array<u32>;
// Run records appended by label_stats, RUN_WORDS words each (see label.wgsl).
@group(0) @binding(8) var<storage, read_write> runs: array<u32>;

fn src_at(x: u32, y: u32) -> u32 {
    return (src[y * P.stride + (x >> 2u)] >> ((x & 3u) * 8u)) & 0xffu;
}

fn filt_at(x: u32, y: u32) -> u32 {
    return (filt[y * P.stride + (x >> 2u)] >> ((x & 3u) * 8u)) & 0xffu;
}

// Full 32×32 → 64-bit product as (lo, hi).
fn mul_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (p00 & 0xffffu) | (mid << 16u);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(lo, hi);
}

// a >= b for 64-bit (lo, hi) pairs.
fn ge64(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.y > b.y || (a.y == b.y && a.x >= b.x);
}

// Union-find root of foreground pixel i (labels only ever decrease; a root's label is
// its own index + 1).
fn find_root(i: u32) -> u32 {
    var r = i;
    loop {
        let p = atomicLoad(&labels[r]) - 1u;
        if p == r {
            break;
        }
        r = p;
    }
    return r;
}

// Row segments: the labelling passes give each invocation SEG words (4·SEG pixels) of one
// row and walk them left to right, so a horizontal run of foreground pixels is handled once.
// Mirrors SEG_WORDS in src/gpu/params.rs.
const SEG: u32 = 16u;

// Rows of a segment band: invocations g .. g + SEG_ROWS − 1 (one SIMD group on lavapipe)
// take the same columns of SEG_ROWS consecutive rows, so a group skips a background word
// only when all of them do, which is likelier down a blob than along a row. Mirrors
// SEG_ROWS in src/gpu/params.rs.
const SEG_ROWS: u32 = 8u;

// (y, x0, x1) of segment g; y >= P.height when g is past the end.
fn segment(g: u32) -> vec3<u32> {
    let per_row = (P.stride + SEG - 1u) / SEG;
    let band = g / (per_row * SEG_ROWS);
    let r = g % (per_row * SEG_ROWS);
    let y = band * SEG_ROWS + r % SEG_ROWS;
    let x0 = (r / SEG_ROWS) * SEG * 4u;
    return vec3<u32>(y, x0, min(x0 + SEG * 4u, P.width));
}

// Where segment g's word mask lives in `runs`: after the largest run list (ceil(w/2) runs
// per row). Bit k set = word k of the segment holds a pixel >= low (threshold_init writes
// it; label_merge, label_compress and label_stats visit only those words).
fn segmask_at(g: u32) -> u32 {
    return (P.width + 1u) / 2u * P.height * RUN_WORDS + g;
}

// True if any of the 4 packed bytes is >= t.
fn any_ge(word: u32, t: u32) -> bool {
    return ((word & 0xffu) >= t) || (((word >> 8u) & 0xffu) >= t) || (((word >> 16u) & 0xffu) >= t) || ((word >> 24u) >= t);
}

// Bit p set where byte p of `word` is >= t.
fn ge_mask(word: u32, t: u32) -> u32 {
    return select(0u, 1u, (word & 0xffu) >= t) | select(0u, 2u, ((word >> 8u) & 0xffu) >= t)
        | select(0u, 4u, ((word >> 16u) & 0xffu) >= t) | select(0u, 8u, (word >> 24u) >= t);
}

// Bits of the pixels of word wx that lie before x1 (the segment's end, ≤ the width).
fn segment_bits(wx: u32, x1: u32) -> u32 {
    return (1u << min(x1 - wx * 4u, 4u)) - 1u;
}

// Index of the lowest set bit of *bits (not 0), cleared from it.
fn pop_bit(bits: ptr<function, u32>) -> u32 {
    let p = countTrailingZeros(*bits);
    *bits &= *bits - 1u;
    return p;
}

// Pixels of a word's 4-bit foreground mask f that start a run: the pixel before is not
// foreground (`prev_fg`: the previous word's last pixel, when that word directly precedes).
fn run_starts(f: u32, prev_fg: bool) -> u32 {
    return f & ~(((f << 1u) | select(0u, 1u, prev_fg)) & 0xfu);
}

// The next word of a segment's word mask (bit k = word w0 + k; not 0), cleared from
// *words, and 1 in y when it directly follows the word before (*last; NONE at first).
fn next_word(words: ptr<function, u32>, last: ptr<function, u32>, w0: u32) -> vec2<u32> {
    let wx = w0 + pop_bit(words);
    let follows = *last != NONE && *last + 1u == wx;
    *last = wx;
    return vec2<u32>(wx, select(0u, 1u, follows));
}

// Gives component `root` its compact id when it is seeded for the first time: the first
// atomicOr on info[root] sees 0 and appends the component record; later seeds see 1.
fn seed(root: u32) {
    let old = atomicOr(&info[root], 1u);
    if old != 0u {
        return;
    }
    let id = atomicAdd(&comps[0], 1u);
    if id < P.max_components {
        atomicStore(&info[root], ((id + 1u) << 1u) | 1u);
        let base = COMP_HEADER + id * COMP_WORDS;
        atomicStore(&comps[base], root);
        // Empty run list: the host clears only the header of `comps`.
        atomicStore(&comps[base + COMP_HEAD], 0u);
    } else {
        atomicStore(&comps[1], 1u);
    }
}
