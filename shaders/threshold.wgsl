// vigil.threshold — double threshold with 8-connected hysteresis, resolved through the
// labelling in label.wgsl: `threshold_init` starts a union-find forest on pixels >= low,
// `threshold_seed` flags the components that hold a pixel >= high, `threshold_resolve`
// clears the labels of unseeded components (the hysteresis mask = labels != NONE).
// CPU twin: src/cpu/threshold.rs. Prepended: frontend_common.wgsl.

@compute @workgroup_size(64, 1, 1)
fn threshold_init(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    let word = filt[y * P.stride + wx];
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x < P.width {
            let i = y * P.width + x;
            let v = (word >> (8u * p)) & 0xffu;
            atomicStore(&labels[i], select(NONE, i, v >= low));
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn threshold_seed(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    let high = atomicLoad(&hist[HIST_HIGH]);
    let word = filt[y * P.stride + wx];
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x < P.width && ((word >> (8u * p)) & 0xffu) >= high {
            let r = atomicLoad(&labels[y * P.width + x]);
            if r != NONE {
                atomicOr(&info[r], 1u);
            }
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn threshold_resolve(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x < P.width {
            let i = y * P.width + x;
            let r = atomicLoad(&labels[i]);
            if r != NONE && (atomicLoad(&info[r]) >> 1u) == 0u {
                atomicStore(&labels[i], NONE);
            }
        }
    }
}
