// vigil.label — 8-connected component labelling by lock-free union-find (Playne & Hawick
// 2018: unions by atomicMin, so every root is its component's smallest raster index), then
// one pass that compresses labels, seeds (hysteresis) and numbers the seeded components,
// one that appends every run of a kept component to that component's linked list (two
// atomics per run), and one invocation per component that sums its list in registers.
// Labels are stored as index + 1 (0 = background, see frontend_common.wgsl); foreground is
// read from the filtered bytes, so background pixels never touch an atomic. The per-segment
// passes walk their segment a word (4 pixels) at a time and skip a word with no pixel >= low
// whole (one load and compare instead of four); in the other words they visit, by bit, only
// the pixels that have work (a 4-bit mask and countTrailingZeros: the foreground pixels, or
// in label_merge the pixels with a union to make, found from 6-pixel masks of the row and
// the row above), because lavapipe runs every iteration of a per-pixel loop that any lane
// of its SIMD group needs: the same results, pixel for pixel.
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

// Foreground of pixels x0 − 1 … x0 + 4 of row y (x0 = 4·wx): bit j for pixel x0 − 1 + j;
// pixels outside the image are background. Three word loads (clamped inside the row and
// masked, no branch) instead of a clamped byte load per neighbour and pixel.
fn fg_bits6(wx: u32, y: u32, low: u32) -> u32 {
    let at = y * P.stride + wx;
    let has_l = wx > 0u;
    let has_r = wx + 1u < P.stride;
    let l = (ge_mask(filt[at - select(0u, 1u, has_l)], low) >> 3u) & select(0u, 1u, has_l);
    let r = ge_mask(filt[at + select(0u, 1u, has_r)], low) & select(0u, 1u, has_r);
    let m = l | (ge_mask(filt[at], low) << 1u) | (r << 5u);
    // Bit j is inside the image iff x0 − 1 + j < width (x0 < width for every word).
    let inside = (1u << min(P.width + 1u - wx * 4u, 6u)) - 1u;
    return m & inside;
}

// Unions along the 8-neighbour edges that runs need: a run's first pixel joins its W
// neighbour (previous segment) and N, or NW and NE when N is background; a later pixel
// joins NE only where N is background (otherwise NE is in the run above that an earlier
// pixel already joined). Pixels of a run above that are adjacent are always connected,
// within a segment by threshold_init and across segments by that row's own W union.
// The neighbours' foreground comes from one 6-pixel mask per word of this row and of the
// row above (`fg_bits6`).
@compute @workgroup_size(64, 1, 1)
fn label_merge(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = segment(gid.x);
    if s.x >= P.height {
        return;
    }
    let low = atomicLoad(&hist[HIST_LOW]);
    let y = s.x;
    var prev_fg = false;
    // Only the words with a pixel >= low (the segment's mask); a gap ends the run.
    var words = runs[segmask_at(gid.x)];
    var last = NONE;
    loop {
        if words == 0u {
            break;
        }
        let next = next_word(&words, &last, s.y / 4u);
        let wx = next.x;
        prev_fg = prev_fg && next.y == 1u;
        let cur = fg_bits6(wx, y, low);
        let up = select(0u, fg_bits6(wx, max(y, 1u) - 1u, low), y > 0u);
        // Per pixel p of the word (bit p): foreground, and its W, N, NW, NE neighbours.
        let f = (cur >> 1u) & 0xfu;
        let w = cur & 0xfu;
        let n = (up >> 1u) & 0xfu;
        let nw = up & 0xfu;
        let ne = (up >> 2u) & 0xfu;
        // A run starts where the previous pixel of the segment is not foreground.
        let start = run_starts(f, prev_fg);
        // Pixels with a union to make: only those are visited (usually 0–2 of 4).
        var todo = (start & (w | n | nw)) | (f & ~n & ne);
        let x0 = wx * 4u;
        loop {
            if todo == 0u {
                break;
            }
            let p = pop_bit(&todo);
            let bit = 1u << p;
            let i = y * P.width + x0 + p;
            // Up to three neighbours to join, collected first so union_sets is inlined once.
            var t = vec3<u32>(NONE, NONE, NONE);
            if (start & bit) != 0u {
                if (w & bit) != 0u {
                    t.x = i - 1u;
                }
                if (n & bit) != 0u {
                    // NW and NE, when foreground, touch N: same run above (or joined to it).
                    t.y = i - P.width;
                } else if (nw & bit) != 0u {
                    t.y = i - P.width - 1u;
                }
            }
            if (n & bit) == 0u && (ne & bit) != 0u {
                t.z = i - P.width + 1u;
            }
            for (var k = 0u; k < 3u; k++) {
                if t[k] != NONE {
                    union_sets(i, t[k]);
                }
            }
        }
        prev_fg = (f & 8u) != 0u;
    }
}

// The next word of a segment row's word mask (`next_word`) as label_compress and
// label_stats walk it: its index, its filtered pixels, its foreground bits inside the
// segment (pixels >= low) and those that start a run. *prev_fg (whether the pixel before
// the word is foreground) is read and then set to the word's last pixel.
struct FgWord {
    wx: u32,
    word: u32,
    f: u32,
    starts: u32,
}

fn next_fg_word(
    words: ptr<function, u32>,
    last: ptr<function, u32>,
    prev_fg: ptr<function, bool>,
    s: vec3<u32>,
    low: u32,
) -> FgWord {
    let next = next_word(words, last, s.y / 4u);
    let wx = next.x;
    let word = filt[s.x * P.stride + wx];
    let f = ge_mask(word, low) & segment_bits(wx, s.z);
    let starts = run_starts(f, *prev_fg && next.y == 1u);
    *prev_fg = (f & 8u) != 0u;
    return FgWord(wx, word, f, starts);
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
    var prev_fg = false;
    // Only the words with a pixel >= low (the segment's mask); a gap ends the run.
    var words = runs[segmask_at(gid.x)];
    var last = NONE;
    loop {
        if words == 0u {
            break;
        }
        let fw = next_fg_word(&words, &last, &prev_fg, s, low);
        let wx = fw.wx;
        let starts = fw.starts;
        let hi = ge_mask(fw.word, high);
        var todo = fw.f;
        loop {
            if todo == 0u {
                break;
            }
            let p = pop_bit(&todo);
            let i = s.x * P.width + wx * 4u + p;
            if ((starts >> p) & 1u) != 0u {
                // A new run: the previous one (if any) ended at a background pixel.
                if seeded {
                    seed(root);
                }
                root = find_root(i);
                seeded = false;
            }
            roots[i] = root + 1u;
            seeded = seeded || ((hi >> p) & 1u) != 0u;
        }
    }
    if seeded {
        seed(root);
    }
}

// 64-bit add in registers.
fn acc(a: vec2<u32>, v: vec2<u32>) -> vec2<u32> {
    let lo = a.x + v.x;
    return vec2<u32>(lo, a.y + v.y + select(0u, 1u, lo < a.x));
}

// Appends one run (row y, columns x0 .. x0+n-1) of component id1 - 1 to that component's
// list: two atomics per run. Per pixel the run keeps only small u32 sums relative to its
// start (d = x - x0 < 4·SEG): sv = Σv, svd = Σv·d, svdd = Σv·d².
// Record: [id1, y << 16 | x0, n << 8 | max_i, sv, svd, svdd, next + 1].
fn push_run(id1: u32, y: u32, x0: u32, n: u32, sv: u32, svd: u32, svdd: u32, max_i: u32) {
    if id1 == 0u || n == 0u {
        return;
    }
    let r = atomicAdd(&comps[2], 1u);
    let at = r * RUN_WORDS;
    runs[at] = id1;
    runs[at + 1u] = (y << 16u) | x0;
    runs[at + 2u] = (n << 8u) | max_i;
    runs[at + 3u] = sv;
    runs[at + 4u] = svd;
    runs[at + 5u] = svdd;
    let b = COMP_HEADER + (id1 - 1u) * COMP_WORDS;
    runs[at + 6u] = atomicExchange(&comps[b + COMP_HEAD], r + 1u);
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
    var prev_fg = false;
    // Only the words with a pixel >= low (the segment's mask); a gap ends the run.
    var words = runs[segmask_at(gid.x)];
    var last = NONE;
    loop {
        if words == 0u {
            break;
        }
        let fw = next_fg_word(&words, &last, &prev_fg, s, low);
        let wx = fw.wx;
        let word = fw.word;
        let starts = fw.starts;
        var todo = fw.f;
        loop {
            if todo == 0u {
                break;
            }
            let p = pop_bit(&todo);
            let x = wx * 4u + p;
            let v = (word >> (p * 8u)) & 0xffu;
            if ((starts >> p) & 1u) != 0u {
                // A new run: the previous one (if any) ended at a background pixel.
                if n != 0u {
                    push_run(id1, y, x0, n, sv, svd, svdd, max_i);
                }
                id1 = atomicLoad(&info[roots[y * P.width + x] - 1u]) >> 1u;
                x0 = x;
                n = 0u;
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
    }
    if n != 0u {
        push_run(id1, y, x0, n, sv, svd, svdd, max_i);
    }
}

fn store64(at: u32, v: vec2<u32>) {
    atomicStore(&comps[at], v.x);
    atomicStore(&comps[at + 1u], v.y);
}

const REDUCE_MAX_STEPS: u32 = 60000u;

// One invocation per component: walks its run list and writes the exact 64-bit moments.
@compute @workgroup_size(64, 1, 1)
fn label_reduce(@builtin(global_invocation_id) gid: vec3<u32>) {
    let id = gid.x;
    if id >= min(atomicLoad(&comps[0]), P.max_components) {
        return;
    }
    let b = COMP_HEADER + id * COMP_WORDS;
    let z = vec2<u32>(0u, 0u);
    var area = 0u;
    var sx = z;
    var sy = z;
    var sxx = z;
    var syy = z;
    var sxy = z;
    var si = z;
    var six = z;
    var siy = z;
    var sixx = z;
    var siyy = z;
    var sixy = z;
    var min_x = NONE;
    var min_y = NONE;
    var max_x = 0u;
    var max_y = 0u;
    var max_i = 0u;
    var r = atomicLoad(&comps[b + COMP_HEAD]);
    // llvmpipe silently ends an invocation's loops after 65535 iterations in all; a longer
    // list raises header word 3 and the host recomputes the frame on the CPU.
    var steps = 0u;
    while r != 0u && steps < REDUCE_MAX_STEPS {
        steps += 1u;
        let at = (r - 1u) * RUN_WORDS;
        let y = runs[at + 1u] >> 16u;
        let x0 = runs[at + 1u] & 0xffffu;
        let n = runs[at + 2u] >> 8u;
        let sv = runs[at + 3u];
        let svd = runs[at + 4u];
        let svdd = runs[at + 5u];
        let sd = n * (n - 1u) / 2u;
        let sdd = (n - 1u) * n * (2u * n - 1u) / 6u;
        let rsx = n * x0 + sd;
        let rsix = x0 * sv + svd;
        area += n;
        sx = acc(sx, vec2<u32>(rsx, 0u));
        sy = acc(sy, vec2<u32>(n * y, 0u));
        sxx = acc(sxx, acc(acc(mul_wide(x0 * x0, n), mul_wide(2u * x0, sd)), vec2<u32>(sdd, 0u)));
        syy = acc(syy, mul_wide(y * y, n));
        sxy = acc(sxy, mul_wide(y, rsx));
        si = acc(si, vec2<u32>(sv, 0u));
        six = acc(six, vec2<u32>(rsix, 0u));
        siy = acc(siy, mul_wide(y, sv));
        sixx = acc(sixx, acc(acc(mul_wide(x0 * x0, sv), mul_wide(2u * x0, svd)), vec2<u32>(svdd, 0u)));
        siyy = acc(siyy, mul_wide(y * y, sv));
        sixy = acc(sixy, mul_wide(y, rsix));
        min_x = min(min_x, x0);
        min_y = min(min_y, y);
        max_x = max(max_x, x0 + n - 1u);
        max_y = max(max_y, y);
        max_i = max(max_i, runs[at + 2u] & 0xffu);
        r = runs[at + 6u];
    }
    if r != 0u {
        atomicStore(&comps[3], 1u);
    }
    atomicStore(&comps[b + 1u], area);
    store64(b + 2u, sx);
    store64(b + 4u, sy);
    store64(b + 6u, sxx);
    store64(b + 8u, syy);
    store64(b + 10u, sxy);
    store64(b + 12u, si);
    store64(b + 14u, six);
    store64(b + 16u, siy);
    store64(b + 18u, sixx);
    store64(b + 20u, siyy);
    store64(b + 22u, sixy);
    atomicStore(&comps[b + 24u], min_x);
    atomicStore(&comps[b + 25u], min_y);
    atomicStore(&comps[b + 26u], max_x);
    atomicStore(&comps[b + 27u], max_y);
    atomicStore(&comps[b + 28u], max_i);
}
