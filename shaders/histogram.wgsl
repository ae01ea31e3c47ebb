// vigil.histogram — 256-bin histograms of the filtered image (pad pixels excluded), one per
// range band (one band covering the image in the global mode), then the levels from them:
//   global mode (the paper's): low/high = percentile or absolute level of the whole image;
//   range mode: per band b, noise n_b = the `noise_ppm` percentile of the band,
//     low_b = max(floor, round(n_b * low_factor / 1000)), high_b likewise, both <= 255,
//     low_b <= high_b; the labelling passes then see low = 1 (threshold_init masks pixels
//     below their band's low to 0) and high = 256 (seeds come from threshold_seed).
// Levels: band b at hist[HIST_BAND_LEVELS + 2b ..]; the labelling levels at hist[256], hist[257].
// Named holes `step` and `words` (src/gpu/kernels/template.rs): as written, the pass reads
// one filtered word per step; the fused median + histogram pass (src/gpu/kernels/median.rs,
// `fused_source`) computes two rows' words per step with median.wgsl's `median_words`,
// stores them, and counts them (same dispatch).
// CPU twin: src/cpu/histogram.rs. Prepended: frontend_common.wgsl.

// Rows per workgroup; mirrors HIST_ROWS in src/gpu/kernels/frontend.rs. Large, so that each
// invocation's flush of its 256 counts is paid over many pixels.
const HIST_ROWS: u32 = 256u;
// Rows per loop step: 1 as written (the `words` line reads one filtered word); the fused
// median + histogram pass computes 2 rows' words per step (median.wgsl's `median_words`).
const ROWS_PER_STEP: u32 = 1u; // @step

var<workgroup> local_hist: array<atomic<u32>, 256>;

// One pixel of value v into an invocation's packed counts (see `histogram`).
fn count_pixel(ph: ptr<function, array<u32, 128>>, v: u32) {
    (*ph)[v >> 1u] += 1u << ((v & 1u) * 16u);
}

// The 4 pixels of word wx of row y (`valid` of them inside the image): rows axis into the
// invocation's packed counts, columns axis straight into their band's global bins.
fn count_word(ph: ptr<function, array<u32, 128>>, word: u32, wx: u32, y: u32, rows: bool,
              band: u32, valid: u32) {
    if rows && valid == 4u {
        count_pixel(ph, word & 0xffu);
        count_pixel(ph, (word >> 8u) & 0xffu);
        count_pixel(ph, (word >> 16u) & 0xffu);
        count_pixel(ph, word >> 24u);
    } else {
        for (var p = 0u; p < valid; p++) {
            let v = (word >> (8u * p)) & 0xffu;
            if rows {
                count_pixel(ph, v);
            } else {
                atomicAdd(&hist[band_bins_at(band_of(wx * 4u + p, y)) + v], 1u);
            }
        }
    }
}

// Rows axis (and the global mode, one band): workgroup (x, y) covers 64 words of HIST_ROWS
// rows inside band y / band_chunks, so it flushes one local histogram. Columns axis: the
// band changes along the row, so pixels go straight to their band's global bins.
@compute @workgroup_size(64, 1, 1)
fn histogram(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(local_invocation_index) li: u32,
             @builtin(workgroup_id) wid: vec3<u32>) {
    for (var b = li; b < 256u; b += 64u) {
        atomicStore(&local_hist[b], 0u);
    }
    workgroupBarrier();
    let wx = gid.x;
    let rows = P.band_axis == 0u;
    let band = select(0u, wid.y / P.band_chunks, rows);
    if wx < P.stride {
        var y0 = wid.y * HIST_ROWS;
        var y1 = min(y0 + HIST_ROWS, P.height);
        if rows {
            let start = band * P.band_size;
            y0 = start + (wid.y % P.band_chunks) * HIST_ROWS;
            y1 = min(min(y0 + HIST_ROWS, start + P.band_size), P.height);
        }
        let valid = min(P.width - wx * 4u, 4u);
        // Rows axis: this invocation's own counts (no atomics per pixel), two 16-bit counts
        // per word (bin v in word v / 2, half v % 2; at most 4 * HIST_ROWS < 65536 each),
        // flushed into the workgroup's bins once at the end.
        var ph: array<u32, 128>;
        for (var y = y0; y < y1; y += ROWS_PER_STEP) {
            let words = vec2<u32>(filt[y * P.stride + wx], 0u); // @words
            count_word(&ph, words.x, wx, y, rows, band, valid);
            if ROWS_PER_STEP == 2u && y + 1u < y1 {
                count_word(&ph, words.y, wx, y + 1u, rows, band, valid);
            }
        }
        if rows {
            for (var b = 0u; b < 128u; b++) {
                let c = ph[b];
                if (c & 0xffffu) != 0u {
                    atomicAdd(&local_hist[2u * b], c & 0xffffu);
                }
                if (c >> 16u) != 0u {
                    atomicAdd(&local_hist[2u * b + 1u], c >> 16u);
                }
            }
        }
    }
    workgroupBarrier();
    let base = band_bins_at(band);
    for (var b = li; b < 256u; b += 64u) {
        let c = atomicLoad(&local_hist[b]);
        if c != 0u {
            atomicAdd(&hist[base + b], c);
        }
    }
}

// Smallest v with count(<= v) * 1e6 >= ppm * N over the bins at `base`.
fn percentile_level(base: u32, ppm: u32, n: u32) -> u32 {
    let need = mul_wide(ppm, n);
    var cum = 0u;
    for (var v = 0u; v < 256u; v++) {
        cum += atomicLoad(&hist[base + v]);
        if ge64(mul_wide(cum, 1000000u), need) {
            return v;
        }
    }
    return 255u;
}

fn resolve_level(base: u32, mode: u32, value: u32, n: u32) -> u32 {
    if mode == 0u {
        return min(value, 255u);
    }
    return percentile_level(base, value, n);
}

// round(noise * factor / 1000), at least the floor, at most 255.
fn scaled_level(noise: u32, factor: u32) -> u32 {
    return min(max((noise * factor + 500u) / 1000u, P.level_floor), 255u);
}

// One invocation per band.
@compute @workgroup_size(64, 1, 1)
fn levels(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if b >= P.bands {
        return;
    }
    let base = band_bins_at(b);
    var n = 0u;
    for (var v = 0u; v < 256u; v++) {
        n += atomicLoad(&hist[base + v]);
    }
    var low = 0u;
    var high = 0u;
    if P.detect_mode == 0u {
        high = resolve_level(base, P.high_mode, P.high_value, n);
        low = min(resolve_level(base, P.low_mode, P.low_value, n), high);
    } else {
        let noise = percentile_level(base, P.noise_ppm, n);
        high = scaled_level(noise, P.high_factor);
        low = min(scaled_level(noise, P.low_factor), high);
    }
    atomicStore(&hist[HIST_BAND_LEVELS + 2u * b], low);
    atomicStore(&hist[HIST_BAND_LEVELS + 2u * b + 1u], high);
    if b == 0u {
        if P.detect_mode == 0u {
            atomicStore(&hist[HIST_LOW], low);
            atomicStore(&hist[HIST_HIGH], high);
        } else {
            atomicStore(&hist[HIST_LOW], 1u);
            atomicStore(&hist[HIST_HIGH], 256u);
        }
    }
}
