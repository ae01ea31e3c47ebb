// vigil.histogram — 256-bin histogram of the filtered image (pad pixels excluded), then the
// low/high levels from it (percentile or absolute), written to hist[256], hist[257].
// CPU twin: src/cpu/histogram.rs. Prepended: frontend_common.wgsl.

// Rows per workgroup; mirrors HIST_ROWS in src/gpu/kernels/frontend.rs.
const HIST_ROWS: u32 = 16u;

var<workgroup> local_hist: array<atomic<u32>, 256>;

@compute @workgroup_size(64, 1, 1)
fn histogram(@builtin(global_invocation_id) gid: vec3<u32>,
             @builtin(local_invocation_index) li: u32) {
    for (var b = li; b < 256u; b += 64u) {
        atomicStore(&local_hist[b], 0u);
    }
    workgroupBarrier();
    // Each workgroup covers HIST_ROWS rows, so few local histograms are flushed.
    let wx = gid.x;
    if wx < P.stride {
        let y0 = gid.y * HIST_ROWS;
        let y1 = min(y0 + HIST_ROWS, P.height);
        let valid = min(P.width - wx * 4u, 4u);
        for (var y = y0; y < y1; y++) {
            let word = filt[y * P.stride + wx];
            for (var p = 0u; p < valid; p++) {
                atomicAdd(&local_hist[(word >> (8u * p)) & 0xffu], 1u);
            }
        }
    }
    workgroupBarrier();
    for (var b = li; b < 256u; b += 64u) {
        let c = atomicLoad(&local_hist[b]);
        if c != 0u {
            atomicAdd(&hist[b], c);
        }
    }
}

// Smallest v with count(<= v) * 1e6 >= ppm * N.
fn percentile_level(ppm: u32, n: u32) -> u32 {
    let need = mul_wide(ppm, n);
    var cum = 0u;
    for (var v = 0u; v < 256u; v++) {
        cum += atomicLoad(&hist[v]);
        if ge64(mul_wide(cum, 1000000u), need) {
            return v;
        }
    }
    return 255u;
}

fn resolve_level(mode: u32, value: u32, n: u32) -> u32 {
    if mode == 0u {
        return min(value, 255u);
    }
    return percentile_level(value, n);
}

@compute @workgroup_size(1, 1, 1)
fn levels() {
    let n = P.width * P.height;
    let high = resolve_level(P.high_mode, P.high_value, n);
    let low = min(resolve_level(P.low_mode, P.low_value, n), high);
    atomicStore(&hist[HIST_LOW], low);
    atomicStore(&hist[HIST_HIGH], high);
}
