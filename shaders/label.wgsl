// vigil.label — 8-connected component labelling by lock-free union-find (Playne & Hawick
// 2018: unions by atomicMin, so every root is its component's smallest raster index), then
// compaction of the seeded roots and per-component sums with 64-bit atomic adds.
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
            let old = atomicMin(&labels[a], b);
            if old == a {
                break;
            }
            a = old;
        } else {
            let old = atomicMin(&labels[b], a);
            if old == b {
                break;
            }
            b = old;
        }
    }
}

fn is_fg(x: i32, y: i32) -> bool {
    if x < 0 || y < 0 || x >= i32(P.width) || y >= i32(P.height) {
        return false;
    }
    return atomicLoad(&labels[u32(y) * P.width + u32(x)]) != NONE;
}

@compute @workgroup_size(64, 1, 1)
fn label_merge(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x >= P.width {
            break;
        }
        let i = y * P.width + x;
        if atomicLoad(&labels[i]) == NONE {
            continue;
        }
        let xi = i32(x);
        let yi = i32(y);
        // W, NW, N, NE: each 8-neighbour pair is visited once.
        if is_fg(xi - 1, yi) {
            union_sets(i, i - 1u);
        }
        if is_fg(xi - 1, yi - 1) {
            union_sets(i, i - P.width - 1u);
        }
        if is_fg(xi, yi - 1) {
            union_sets(i, i - P.width);
        }
        if is_fg(xi + 1, yi - 1) {
            union_sets(i, i - P.width + 1u);
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn label_compress(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x < P.width {
            let i = y * P.width + x;
            if atomicLoad(&labels[i]) != NONE {
                atomicStore(&labels[i], find_root(i));
            }
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn label_compact(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x < P.width {
            let i = y * P.width + x;
            if atomicLoad(&labels[i]) == i && (atomicLoad(&info[i]) & 1u) == 1u {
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
}

fn add64(at: u32, v: vec2<u32>) {
    let old = atomicAdd(&comps[at], v.x);
    let carry = select(0u, 1u, old + v.x < old);
    let hi = v.y + carry;
    if hi != 0u {
        atomicAdd(&comps[at + 1u], hi);
    }
}

@compute @workgroup_size(64, 1, 1)
fn label_stats(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = gid.y;
    if wx >= P.stride || y >= P.height {
        return;
    }
    let word = filt[y * P.stride + wx];
    for (var p = 0u; p < 4u; p++) {
        let x = wx * 4u + p;
        if x >= P.width {
            break;
        }
        let r = atomicLoad(&labels[y * P.width + x]);
        if r == NONE {
            continue;
        }
        let id1 = atomicLoad(&info[r]) >> 1u;
        if id1 == 0u {
            continue;
        }
        let b = COMP_HEADER + (id1 - 1u) * COMP_WORDS;
        let v = (word >> (8u * p)) & 0xffu;
        atomicAdd(&comps[b + 1u], 1u);
        add64(b + 2u, vec2<u32>(x, 0u));
        add64(b + 4u, vec2<u32>(y, 0u));
        add64(b + 6u, mul_wide(x, x));
        add64(b + 8u, mul_wide(y, y));
        add64(b + 10u, mul_wide(x, y));
        add64(b + 12u, vec2<u32>(v, 0u));
        add64(b + 14u, vec2<u32>(v * x, 0u));
        add64(b + 16u, vec2<u32>(v * y, 0u));
        add64(b + 18u, mul_wide(v * x, x));
        add64(b + 20u, mul_wide(v * y, y));
        add64(b + 22u, mul_wide(v * x, y));
        atomicMin(&comps[b + 24u], x);
        atomicMin(&comps[b + 25u], y);
        atomicMax(&comps[b + 26u], x);
        atomicMax(&comps[b + 27u], y);
        atomicMax(&comps[b + 28u], v);
    }
}
