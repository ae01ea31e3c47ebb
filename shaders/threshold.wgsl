// vigil.threshold — double threshold with 8-connected hysteresis, resolved through the
// labelling in label.wgsl. Only foreground entries of `labels` and `info` are ever read, and
// threshold_init writes both for every foreground pixel, so neither is cleared.
// `threshold_init` starts the union-find forest on pixels >= low: each horizontal run of a
// row segment points at its first pixel. In the range-normalised mode it first masks every
// pixel below its band's low level to 0 in `filt` (the labelling passes then use low = 1,
// and the kept pixels keep their gray values for the moments). Seeds (pixels >= high) are
// applied per run in `label_compress` (label.wgsl) in the global mode, and per run with the
// band's high level in `threshold_seed` (range mode; label_compress then sees high = 256).
// `threshold_resolve` clears the labels of unseeded components (the hysteresis mask =
// roots != 0).
// CPU twin: src/cpu/threshold.rs. Prepended: frontend_common.wgsl.

// Low level of the band of pixel (x, y) (range mode).
fn band_low(x: u32, y: u32) -> u32 {
    return atomicLoad(&hist[HIST_BAND_LEVELS + 2u * band_of(x, y)]);
}

fn band_high(x: u32, y: u32) -> u32 {
    return atomicLoad(&hist[HIST_BAND_LEVELS + 2u * band_of(x, y) + 1u]);
}

@compute @workgroup_size(64, 1, 1)
fn threshold_init(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    if P.detect_mode == 1u {
        // Segments are whole words (x0 is a multiple of 4·SEG): this invocation owns them.
        for (var wx = s.y / 4u; wx * 4u < s.z; wx++) {
            let at = s.x * P.stride + wx;
            var word = filt[at];
            for (var p = 0u; p < 4u; p++) {
                let x = wx * 4u + p;
                if x < P.width && ((word >> (8u * p)) & 0xffu) < band_low(x, s.x) {
                    word = word & ~(0xffu << (8u * p));
                }
            }
            filt[at] = word;
        }
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    var start = NONE;
    var prev_fg = false;
    var mask = 0u;
    // Word by word; a word with no pixel >= low ends the run and is skipped whole; in the
    // others only the foreground pixels are visited (by bit). The segment's mask of words
    // with foreground is kept for the labelling passes.
    for (var wx = s.y / 4u; wx * 4u < s.z; wx++) {
        let word = filt[s.x * P.stride + wx];
        if !any_ge(word, low) {
            prev_fg = false;
            continue;
        }
        mask |= 1u << (wx - s.y / 4u);
        let f = ge_mask(word, low) & segment_bits(wx, s.z);
        let starts = run_starts(f, prev_fg);
        var todo = f;
        loop {
            if todo == 0u {
                break;
            }
            let p = pop_bit(&todo);
            let i = s.x * P.width + wx * 4u + p;
            if ((starts >> p) & 1u) != 0u {
                start = i;
            }
            atomicStore(&labels[i], start + 1u);
            // Any foreground pixel may become a root: its seed word starts at 0 (the
            // host clears neither `labels` nor `info`; background entries are never read).
            atomicStore(&info[i], 0u);
        }
        prev_fg = (f & 8u) != 0u;
    }
    runs[segmask_at(gid.x)] = mask;
}

// Range mode, after label_merge: a run (of the masked image, pixels >= 1) holding a pixel
// >= its band's high level seeds its component (one find per seeded run).
@compute @workgroup_size(64, 1, 1)
fn threshold_seed(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    var start = NONE;
    var seeded = false;
    for (var x = s.y; x < s.z; x++) {
        let v = filt_at(x, s.x);
        if v >= 1u {
            if start == NONE {
                start = s.x * P.width + x;
                seeded = false;
            }
            seeded = seeded || v >= band_high(x, s.x);
        } else {
            if seeded {
                seed(find_root(start));
            }
            start = NONE;
            seeded = false;
        }
    }
    if seeded {
        seed(find_root(start));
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
    for (var wx = s.y / 4u; wx * 4u < s.z; wx++) {
        let word = filt[s.x * P.stride + wx];
        if !any_ge(word, low) {
            in_run = false;
            continue;
        }
        for (var x = wx * 4u; x < min(wx * 4u + 4u, s.z); x++) {
            if ((word >> ((x & 3u) * 8u)) & 0xffu) >= low {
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
}
