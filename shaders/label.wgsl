// vigil.label — 8-connected component labelling by lock-free union-find (Playne & Hawick
// 2018: unions by atomicMin, so every root is its component's smallest raster index), then
// one pass that compresses labels, seeds (hysteresis) and numbers the seeded components,
// and one that adds per-run sums to them with 64-bit atomic adds.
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
        atomicStore(&comps[base + 24u], NONE);
        atomicStore(&comps[base + 25u], NONE);
    } else {
        atomicStore(&comps[1], 1u);
    }
}

// One find per run: roots[i] = root + 1 for every foreground pixel; a run holding a pixel
// >= high seeds its component (the hysteresis decision) and gives it a compact id.
@compute @workgroup_size(64, 1, 1)
fn label_compress(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    let high = atomicLoad(&hist[HIST_HIGH]);
    var root = NONE;
    var seeded = false;
    for (var x = s.y; x < s.z; x++) {
        let i = s.x * P.width + x;
        let v = filt_at(x, s.x);
        if v >= low {
            if root == NONE {
                root = find_root(i);
                seeded = false;
            }
            roots[i] = root + 1u;
            seeded = seeded || v >= high;
        } else {
            if seeded {
                seed(root);
            }
            root = NONE;
            seeded = false;
        }
    }
    if seeded {
        seed(root);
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

// Adds the sums of one run (row y, columns x0 .. x0+n-1) to component id1 - 1. Per pixel
// the run keeps only small u32 sums relative to its start (d = x - x0 < 4·SEG):
// sv = Σv, svd = Σv·d, svdd = Σv·d²; the 64-bit moments follow exactly from them.
fn flush(id1: u32, y: u32, x0: u32, n: u32, sv: u32, svd: u32, svdd: u32, max_i: u32) {
    if id1 == 0u || n == 0u {
        return;
    }
    let b = COMP_HEADER + (id1 - 1u) * COMP_WORDS;
    let sd = n * (n - 1u) / 2u;
    let sdd = (n - 1u) * n * (2u * n - 1u) / 6u;
    let sx = n * x0 + sd;
    let six = x0 * sv + svd;
    atomicAdd(&comps[b + 1u], n);
    add64(b + 2u, vec2<u32>(sx, 0u));
    add64(b + 4u, vec2<u32>(n * y, 0u));
    add64(b + 6u, acc(acc(mul_wide(x0 * x0, n), mul_wide(2u * x0, sd)), vec2<u32>(sdd, 0u)));
    add64(b + 8u, mul_wide(y * y, n));
    add64(b + 10u, mul_wide(y, sx));
    add64(b + 12u, vec2<u32>(sv, 0u));
    add64(b + 14u, vec2<u32>(six, 0u));
    add64(b + 16u, mul_wide(y, sv));
    add64(b + 18u, acc(acc(mul_wide(x0 * x0, sv), mul_wide(2u * x0, svd)), vec2<u32>(svdd, 0u)));
    add64(b + 20u, mul_wide(y * y, sv));
    add64(b + 22u, mul_wide(y, six));
    atomicMin(&comps[b + 24u], x0);
    atomicMin(&comps[b + 25u], y);
    atomicMax(&comps[b + 26u], x0 + n - 1u);
    atomicMax(&comps[b + 27u], y);
    atomicMax(&comps[b + 28u], max_i);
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
    var x0 = 0u;
    var n = 0u;
    var sv = 0u;
    var svd = 0u;
    var svdd = 0u;
    var max_i = 0u;
    for (var x = s.y; x < s.z; x++) {
        let v = filt_at(x, y);
        if v < low {
            if n != 0u {
                flush(id1, y, x0, n, sv, svd, svdd, max_i);
                n = 0u;
            }
            continue;
        }
        if n == 0u {
            id1 = atomicLoad(&info[roots[y * P.width + x] - 1u]) >> 1u;
            x0 = x;
            sv = 0u;
            svd = 0u;
            svdd = 0u;
            max_i = 0u;
        }
        let d = x - x0;
        n += 1u;
        sv += v;
        svd += v * d;
        svdd += v * d * d;
        max_i = max(max_i, v);
    }
    if n != 0u {
        flush(id1, y, x0, n, sv, svd, svdd, max_i);
    }
}
