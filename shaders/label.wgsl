// vigil.label — 8-connected component labelling by lock-free union-find (Playne & Hawick
// 2018: unions by atomicMin, so every root is its component's smallest raster index), then
// compaction of the seeded roots and per-component sums with 64-bit atomic adds.
// Labels are stored as index + 1 (0 = background, see frontend_common.wgsl); foreground is
// read from the filtered bytes, so background pixels never touch an atomic.
// CPU twin: src/cpu/label.rs. Prepended: frontend_common.wgsl.

fn union_sets(a0: u32, b0: u32) {
    var a = a0;
    var b = b0;
    loop {
        a = find_root(a);
        b = find_root(b);
        if a == b {
            break;
        }
        if b < a {
            let old = atomicMin(&labels[a], b + 1u) - 1u;
            if old == a {
                break;
            }
            a = old;
        } else {
            let old = atomicMin(&labels[b], a + 1u) - 1u;
            if old == b {
                break;
            }
            b = old;
        }
    }
}

fn is_fg(x: i32, y: i32, low: u32) -> bool {
    if x < 0 || y < 0 || x >= i32(P.width) || y >= i32(P.height) {
        return false;
    }
    return filt_at(u32(x), u32(y)) >= low;
}

// Unions along the 8-neighbour edges that runs need: a run's first pixel joins its W
// neighbour (previous segment) and NW, N, NE; a later pixel joins NE only where N is
// background (otherwise NE is in the run above that an earlier pixel already joined).
@compute @workgroup_size(64, 1, 1)
fn label_merge(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    let y = i32(s.x);
    var prev_fg = false;
    for (var x = s.y; x < s.z; x++) {
        let xi = i32(x);
        if !is_fg(xi, y, low) {
            prev_fg = false;
            continue;
        }
        let i = s.x * P.width + x;
        if !prev_fg {
            if is_fg(xi - 1, y, low) {
                union_sets(i, i - 1u);
            }
            if is_fg(xi - 1, y - 1, low) {
                union_sets(i, i - P.width - 1u);
            }
            if is_fg(xi, y - 1, low) {
                union_sets(i, i - P.width);
            }
            if is_fg(xi + 1, y - 1, low) {
                union_sets(i, i - P.width + 1u);
            }
        } else if is_fg(xi + 1, y - 1, low) && !is_fg(xi, y - 1, low) {
            union_sets(i, i - P.width + 1u);
        }
        prev_fg = true;
    }
}

// roots[i] = root + 1 for every foreground pixel, one find per run.
@compute @workgroup_size(64, 1, 1)
fn label_compress(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    var root = NONE;
    for (var x = s.y; x < s.z; x++) {
        let i = s.x * P.width + x;
        if filt_at(x, s.x) >= low {
            if root == NONE {
                root = find_root(i);
            }
            roots[i] = root + 1u;
        } else {
            root = NONE;
        }
    }
}

// Seeded roots get a compact id (roots are always the first pixel of a run).
@compute @workgroup_size(64, 1, 1)
fn label_compact(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    for (var x = s.y; x < s.z; x++) {
        if filt_at(x, s.x) < low {
            continue;
        }
        let i = s.x * P.width + x;
        if roots[i] == i + 1u && (atomicLoad(&info[i]) & 1u) == 1u {
            let id = atomicAdd(&comps[0], 1u);
            if id < P.max_components {
                atomicStore(&info[i], ((id + 1u) << 1u) | 1u);
                let base = COMP_HEADER + id * COMP_WORDS;
                atomicStore(&comps[base], i);
                atomicStore(&comps[base + 24u], NONE);
                atomicStore(&comps[base + 25u], NONE);
            } else {
                atomicStore(&comps[1], 1u);
            }
        }
    }
}

fn add64(at: u32, v: vec2<u32>) {
    let old = atomicAdd(&comps[at], v.x);
    let carry = select(0u, 1u, old + v.x < old);
    let hi = v.y + carry;
    if hi != 0u {
        atomicAdd(&comps[at + 1u], hi);
    }
}

// 64-bit add in registers.
fn acc(a: vec2<u32>, v: vec2<u32>) -> vec2<u32> {
    let lo = a.x + v.x;
    return vec2<u32>(lo, a.y + v.y + select(0u, 1u, lo < a.x));
}

// Per-run sums in registers, flushed with one set of atomics per run.
struct RunSums {
    n: u32,
    sx: vec2<u32>,
    sy: vec2<u32>,
    sxx: vec2<u32>,
    syy: vec2<u32>,
    sxy: vec2<u32>,
    si: vec2<u32>,
    six: vec2<u32>,
    siy: vec2<u32>,
    sixx: vec2<u32>,
    siyy: vec2<u32>,
    sixy: vec2<u32>,
    min_x: u32,
    max_x: u32,
    max_i: u32,
}

fn empty_run() -> RunSums {
    let z = vec2<u32>(0u, 0u);
    return RunSums(0u, z, z, z, z, z, z, z, z, z, z, z, NONE, 0u, 0u);
}

fn flush(id1: u32, y: u32, r: RunSums) {
    if id1 == 0u || r.n == 0u {
        return;
    }
    let b = COMP_HEADER + (id1 - 1u) * COMP_WORDS;
    atomicAdd(&comps[b + 1u], r.n);
    add64(b + 2u, r.sx);
    add64(b + 4u, r.sy);
    add64(b + 6u, r.sxx);
    add64(b + 8u, r.syy);
    add64(b + 10u, r.sxy);
    add64(b + 12u, r.si);
    add64(b + 14u, r.six);
    add64(b + 16u, r.siy);
    add64(b + 18u, r.sixx);
    add64(b + 20u, r.siyy);
    add64(b + 22u, r.sixy);
    atomicMin(&comps[b + 24u], r.min_x);
    atomicMin(&comps[b + 25u], y);
    atomicMax(&comps[b + 26u], r.max_x);
    atomicMax(&comps[b + 27u], y);
    atomicMax(&comps[b + 28u], r.max_i);
}

@compute @workgroup_size(64, 1, 1)
fn label_stats(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    let y = s.x;
    var id1 = 0u;
    var r = empty_run();
    for (var x = s.y; x < s.z; x++) {
        let v = filt_at(x, y);
        if v < low {
            flush(id1, y, r);
            r = empty_run();
            id1 = 0u;
            continue;
        }
        if r.n == 0u {
            let root = roots[y * P.width + x] - 1u;
            id1 = atomicLoad(&info[root]) >> 1u;
        }
        r.n += 1u;
        r.sx = acc(r.sx, vec2<u32>(x, 0u));
        r.sy = acc(r.sy, vec2<u32>(y, 0u));
        r.sxx = acc(r.sxx, mul_wide(x, x));
        r.syy = acc(r.syy, mul_wide(y, y));
        r.sxy = acc(r.sxy, mul_wide(x, y));
        r.si = acc(r.si, vec2<u32>(v, 0u));
        r.six = acc(r.six, vec2<u32>(v * x, 0u));
        r.siy = acc(r.siy, vec2<u32>(v * y, 0u));
        r.sixx = acc(r.sixx, mul_wide(v * x, x));
        r.siyy = acc(r.siyy, mul_wide(v * y, y));
        r.sixy = acc(r.sixy, mul_wide(v * x, y));
        r.min_x = min(r.min_x, x);
        r.max_x = max(r.max_x, x);
        r.max_i = max(r.max_i, v);
    }
    flush(id1, y, r);
}
