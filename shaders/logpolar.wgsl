// vigil.logpolar — log-polar foveation: per sector, the median (or the sums for a mean) of
// the intensities of its pixels and of its valid quantised disparities.
//
// The sector → pixel table (CSR: `offsets`, `pixels`) is built once per geometry on the CPU
// (src/vista/fovea.rs) and shared verbatim with the CPU twin (src/cpu/logpolar.rs), so both
// sides visit the same pixels. Every sector's list holds at least one pixel (an empty
// sector holds the pixel nearest its centre).
//
// Two entry points, one submit:
//   gather    a few table entries j per invocation: vals[j] = code(pixels[j]) << 8 | intensity,
//             so each sector's values lie contiguous (pixel-parallel, balanced)
//   logpolar  one invocation per sector: pass 0 (sums, ranges, valid count), then a
//             radix-16 select: each pass fixes one hex digit of both lower medians
//             (rank ⌊(n−1)/2⌋) from a 16-bin histogram of that digit (values below the
//             window in bin 0, above it in none); passes start at the highest digit in which the
//             sector's minimum and maximum differ.
//
// Disparity code (constants generated from Rust at `@consts`):
//   0                        invalid: negative, NaN, ±inf, or ≥ 2^16 px
//   round_even(d·16) + 1     otherwise (1/16 px fixed point, computed from the f32 bits
//                            with integer ops; -0.0 and subnormals count as 0 px)
// All selection arithmetic is integer: the CPU twin matches exactly.
//
// Output record per sector, 4 × u32 at out[4·s]:
//   median mode (P.mode = 0): [median intensity, median code (0 if none valid), 0, n_valid]
//   mean mode   (P.mode = 1): [Σ intensity, Σ code (low word), Σ code (high word), n_valid]

// @consts
const DISP_SCALE: f32 = 16.0;
const DISP_LIMIT_BITS: u32 = 0x47800000u;
const WG: u32 = 64u;
const GATHER_PER_INVOCATION: u32 = 32u;
// @end

// Mirrors LogPolarParams in src/gpu/kernels/logpolar.rs (8 × u32 = 32 bytes).
struct LogPolarParams {
    sectors: u32,
    // 0 = median, 1 = mean
    mode: u32,
    // table entries (length of `pixels` and `vals`)
    entries: u32,
    // invocations of the gather dispatch (its stride)
    gather_stride: u32,
    // image width in pixels (used with row_words)
    width: u32,
    // u32 words per image row; 0 = rows not padded (pixel p at byte p of the buffer)
    row_words: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> P: LogPolarParams;
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read> pixels: array<u32>;
// 8-bit intensities, 4 per word: pixel p in byte p % 4 of word p / 4 (no row padding,
// P.row_words = 0), or rows of P.row_words words (the matcher's packed planes, which a
// resident frame binds here directly).
@group(0) @binding(3) var<storage, read> image: array<u32>;
// f32 disparities as raw bits, one per pixel.
@group(0) @binding(4) var<storage, read> disp: array<u32>;
@group(0) @binding(5) var<storage, read_write> out: array<u32>;
// Gathered values, table order: code << 8 | intensity.
@group(0) @binding(6) var<storage, read_write> vals: array<u32>;

fn intensity_at(p: u32) -> u32 {
    if P.row_words == 0u {
        return (image[p >> 2u] >> ((p & 3u) * 8u)) & 255u;
    }
    let y = p / P.width;
    let x = p - y * P.width;
    return (image[y * P.row_words + (x >> 2u)] >> ((x & 3u) * 8u)) & 255u;
}

fn disp_code(p: u32) -> u32 {
    let b = disp[p];
    if b == 0x80000000u {
        return 1u;
    }
    if b >= DISP_LIMIT_BITS {
        return 0u;
    }
    // round_even(d · 16) in integers: d = M · 2^(e − 150) with the 24-bit significand M,
    // so d · 16 = M >> (146 − e); e ≤ 142 below the limit, so the shift is ≥ 4.
    let e = b >> 23u;
    let sh = 146u - e;
    if e == 0u || sh > 24u {
        return 1u;
    }
    let m = (b & 0x7fffffu) | 0x800000u;
    var r = m >> sh;
    let rem = m & ((1u << sh) - 1u);
    let half = 1u << (sh - 1u);
    if rem > half || (rem == half && (r & 1u) == 1u) {
        r += 1u;
    }
    return r + 1u;
}

// Number of significant bits of x (0 for x = 0).
fn bit_len(x: u32) -> u32 {
    return 32u - countLeadingZeros(x);
}

// Values share every bit above `nb`: the radix select starts at lo with those bits kept.
fn common_prefix(lo: u32, nb: u32) -> u32 {
    if nb >= 32u {
        return 0u;
    }
    return lo & ~((1u << nb) - 1u);
}

@compute @workgroup_size(WG, 1, 1)
fn gather(@builtin(global_invocation_id) gid: vec3<u32>) {
    // GATHER_PER_INVOCATION entries each, strided by the number of invocations so that
    // neighbouring invocations touch neighbouring entries.
    for (var i = 0u; i < GATHER_PER_INVOCATION; i++) {
        let j = gid.x + i * P.gather_stride;
        if j >= P.entries {
            return;
        }
        let p = pixels[j];
        vals[j] = (disp_code(p) << 8u) | intensity_at(p);
    }
}

// Hex digits needed for values whose min and max differ in the low `nb` bits.
fn digits(nb: u32) -> u32 {
    return (nb + 3u) / 4u;
}

// Digit of v in the window [pre, pre + 16·2^sh): 0 below it, 16 above it.
fn digit(v: u32, pre: u32, sh: u32) -> u32 {
    if v < pre {
        return 0u;
    }
    return min((v - pre) >> sh, 16u);
}

// Loops over a sector's values run in chunks of CHUNK: llvmpipe stops any loop after 65535
// iterations, and the packed 16-bit bins below must not overflow.
const CHUNK: u32 = 32768u;

// Digit histogram: bins 0..15 as 16-bit halves of two vec4<u32> (bin 2w in the low half of
// word w, bin 2w+1 in the high half; words 0..3 in h[0], 4..7 in h[1]). Digit 16 (above
// the window) lands in no bin.

fn bin_add(h: ptr<function, array<vec4<u32>, 2>>, e: u32) {
    let inc = vec4<u32>(1u << ((e & 1u) * 16u));
    let w = vec4<u32>(e >> 1u);
    (*h)[0] += select(vec4<u32>(0u), inc, w == vec4<u32>(0u, 1u, 2u, 3u));
    (*h)[1] += select(vec4<u32>(0u), inc, w == vec4<u32>(4u, 5u, 6u, 7u));
}

// Adds the packed chunk histogram into the 16 bin totals.
fn bin_flush(h: ptr<function, array<vec4<u32>, 2>>, tot: ptr<function, array<u32, 16>>) {
    for (var w = 0u; w < 8u; w++) {
        let x = (*h)[w / 4u][w % 4u];
        (*tot)[2u * w] += x & 0xffffu;
        (*tot)[2u * w + 1u] += x >> 16u;
    }
    (*h)[0] = vec4<u32>(0u);
    (*h)[1] = vec4<u32>(0u);
}

// The next digit: how many of the candidates j = 1..15 have at most k values below them
// (values below candidate j: bins 0..j−1).
fn next_digit(tot: ptr<function, array<u32, 16>>, k: u32) -> u32 {
    var c = 0u;
    var d = 0u;
    for (var j = 0u; j < 15u; j++) {
        c += (*tot)[j];
        d += select(0u, 1u, c <= k);
    }
    return d;
}

@compute @workgroup_size(WG, 1, 1)
fn logpolar(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = gid.x;
    if s >= P.sectors {
        return;
    }
    let a = offsets[s];
    let b = offsets[s + 1u];
    let o = s * 4u;
    let n = b - a;
    if n == 0u {
        out[o] = 0u;
        out[o + 1u] = 0u;
        out[o + 2u] = 0u;
        out[o + 3u] = 0u;
        return;
    }
    // Pass 0: sums, ranges, valid count.
    var n_valid = 0u;
    var lo_i = 255u;
    var hi_i = 0u;
    var lo_q = 0xffffffffu;
    var hi_q = 0u;
    var sum_i = 0u;
    var sum_q_lo = 0u;
    var sum_q_hi = 0u;
    for (var c = a; c < b; c += CHUNK) {
        let ce = min(b, c + CHUNK);
        for (var j = c; j < ce; j++) {
            let g = vals[j];
            let v = g & 255u;
            let q = g >> 8u;
            sum_i += v;
            lo_i = min(lo_i, v);
            hi_i = max(hi_i, v);
            if q != 0u {
                n_valid += 1u;
                lo_q = min(lo_q, q);
                hi_q = max(hi_q, q);
                let t = sum_q_lo + q;
                if t < q {
                    sum_q_hi += 1u;
                }
                sum_q_lo = t;
            }
        }
    }
    if P.mode == 1u {
        out[o] = sum_i;
        out[o + 1u] = sum_q_lo;
        out[o + 2u] = sum_q_hi;
        out[o + 3u] = n_valid;
        return;
    }
    // Lower medians, both streams in the same passes.
    let k_i = (n - 1u) / 2u;
    let d_i = digits(bit_len(lo_i ^ hi_i));
    var pre_i = common_prefix(lo_i, 4u * d_i);
    var k_q = 0u;
    var d_q = 0u;
    var pre_q = 0u;
    if n_valid > 0u {
        k_q = (n_valid - 1u) / 2u;
        d_q = digits(bit_len(lo_q ^ hi_q));
        pre_q = common_prefix(lo_q, 4u * d_q);
    }
    let passes = max(d_i, d_q);
    for (var t = 0u; t < passes; t++) {
        let do_i = t < d_i;
        let do_q = t < d_q;
        // Shifts of the digit each stream fixes in this pass (unused when inactive).
        let sh_i = 4u * (d_i - 1u - min(t, d_i - 1u));
        let sh_q = 4u * (d_q - 1u - min(t, d_q - 1u));
        var hi: array<vec4<u32>, 2>;
        var hq: array<vec4<u32>, 2>;
        var ti: array<u32, 16>;
        var tq: array<u32, 16>;
        for (var c = a; c < b; c += CHUNK) {
            let ce = min(b, c + CHUNK);
            for (var j = c; j < ce; j++) {
                let g = vals[j];
                if do_i {
                    bin_add(&hi, digit(g & 255u, pre_i, sh_i));
                }
                if do_q {
                    let q = g >> 8u;
                    bin_add(&hq, select(16u, digit(q, pre_q, sh_q), q != 0u));
                }
            }
            bin_flush(&hi, &ti);
            bin_flush(&hq, &tq);
        }
        if do_i {
            pre_i += next_digit(&ti, k_i) << sh_i;
        }
        if do_q {
            pre_q += next_digit(&tq, k_q) << sh_q;
        }
    }
    out[o] = pre_i;
    out[o + 1u] = select(0u, pre_q, n_valid > 0u);
    out[o + 2u] = 0u;
    out[o + 3u] = n_valid;
}
