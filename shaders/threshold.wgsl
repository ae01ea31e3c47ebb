// vigil.threshold — double threshold with 8-connected hysteresis, resolved through the
// labelling in label.wgsl. Labels are cleared to 0 (= background) before the passes.
// `threshold_init` starts the union-find forest on pixels >= low: each horizontal run of a
// row segment points at its first pixel. The seeds (pixels >= high) are applied per run in
// `label_compress` (label.wgsl). `threshold_resolve` clears the labels of unseeded
// components (the hysteresis mask = roots != 0).
// CPU twin: src/cpu/threshold.rs. Prepended: frontend_common.wgsl.

@compute @workgroup_size(64, 1, 1)
fn threshold_init(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    var start = NONE;
    for (var x = s.y; x < s.z; x++) {
        let i = s.x * P.width + x;
        if filt_at(x, s.x) >= low {
            if start == NONE {
                start = i;
            }
            atomicStore(&labels[i], start + 1u);
        } else {
            start = NONE;
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn threshold_resolve(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    var keep = false;
    var in_run = false;
    for (var x = s.y; x < s.z; x++) {
        if filt_at(x, s.x) >= low {
            let i = s.x * P.width + x;
            if !in_run {
                keep = (atomicLoad(&info[roots[i] - 1u]) >> 1u) != 0u;
                in_run = true;
            }
            if !keep {
                roots[i] = 0u;
            }
        } else {
            in_run = false;
        }
    }
}
