// vigil.logpolar — log-polar foveation: per sector, the median (or the sums for a mean) of
// the intensities of its pixels and of its valid quantised disparities.
//
// One invocation per sector. The sector → pixel table (CSR: `offsets`, `pixels`) is built
// once per geometry on the CPU (src/vista/fovea.rs) and shared verbatim with the CPU twin
// (src/cpu/logpolar.rs), so both sides visit the same pixels. Every sector's list holds at
// least one pixel (an empty sector holds the pixel nearest its centre).
//
// Disparity code (shared with the CPU twin; constants generated from Rust at `@consts`):
//   0                        invalid: negative, NaN, ±inf, or ≥ 2^16 px
//   round_even(d·16) + 1     otherwise (1/16 px fixed point; -0.0 counts as 0 px)
// Medians are lower medians (rank ⌊(n−1)/2⌋), selected by a bitwise radix select that
// counts values below a candidate, starting at the highest bit in which the sector's
// minimum and maximum differ. All integer arithmetic: the CPU twin matches exactly.
//
// Output record per sector, 4 × u32 at out[4·s]:
//   median mode (P.mode = 0): [median intensity, median code (0 if none valid), 0, n_valid]
//   mean mode   (P.mode = 1): [Σ intensity, Σ code (low word), Σ code (high word), n_valid]

// @consts
const DISP_SCALE: f32 = 16.0;
const DISP_LIMIT_BITS: u32 = 0x47800000u;
const WG: u32 = 64u;
// @end

// Mirrors LogPolarParams in src/gpu/kernels/logpolar.rs (4 × u32 = 16 bytes).
struct LogPolarParams {
    sectors: u32,
    // 0 = median, 1 = mean
    mode: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> P: LogPolarParams;
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
@group(0) @binding(2) var<storage, read> pixels: array<u32>;
// 8-bit intensities, 4 per word, pixel p in byte p % 4 of word p / 4 (no row padding).
@group(0) @binding(3) var<storage, read> image: array<u32>;
// f32 disparities as raw bits, one per pixel.
@group(0) @binding(4) var<storage, read> disp: array<u32>;
@group(0) @binding(5) var<storage, read_write> out: array<u32>;

fn intensity_at(p: u32) -> u32 {
    return (image[p >> 2u] >> ((p & 3u) * 8u)) & 255u;
}

fn disp_code(p: u32) -> u32 {
    let b = disp[p];
    if b == 0x80000000u {
        return 1u;
    }
    if b >= DISP_LIMIT_BITS {
        return 0u;
    }
    return u32(round(bitcast<f32>(b) * DISP_SCALE)) + 1u;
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
    for (var j = a; j < b; j++) {
        let p = pixels[j];
        let v = intensity_at(p);
        sum_i += v;
        lo_i = min(lo_i, v);
        hi_i = max(hi_i, v);
        let q = disp_code(p);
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
    if P.mode == 1u {
        out[o] = sum_i;
        out[o + 1u] = sum_q_lo;
        out[o + 2u] = sum_q_hi;
        out[o + 3u] = n_valid;
        return;
    }
    // Lower medians by bitwise radix select, both streams in the same passes.
    let k_i = (n - 1u) / 2u;
    let nb_i = bit_len(lo_i ^ hi_i);
    var pre_i = common_prefix(lo_i, nb_i);
    var k_q = 0u;
    var nb_q = 0u;
    var pre_q = 0u;
    if n_valid > 0u {
        k_q = (n_valid - 1u) / 2u;
        nb_q = bit_len(lo_q ^ hi_q);
        pre_q = common_prefix(lo_q, nb_q);
    }
    let nb = max(nb_i, nb_q);
    for (var bit = nb; bit > 0u; bit--) {
        let m = 1u << (bit - 1u);
        let do_i = bit <= nb_i;
        let do_q = bit <= nb_q;
        let cand_i = pre_i | m;
        let cand_q = pre_q | m;
        var c_i = 0u;
        var c_q = 0u;
        for (var j = a; j < b; j++) {
            let p = pixels[j];
            if do_i {
                c_i += select(0u, 1u, intensity_at(p) < cand_i);
            }
            if do_q {
                let q = disp_code(p);
                c_q += select(0u, 1u, q != 0u && q < cand_q);
            }
        }
        if do_i && c_i <= k_i {
            pre_i = cand_i;
        }
        if do_q && c_q <= k_q {
            pre_q = cand_q;
        }
    }
    out[o] = pre_i;
    out[o + 1u] = select(0u, pre_q, n_valid > 0u);
    out[o + 2u] = 0u;
    out[o + 3u] = n_valid;
}
