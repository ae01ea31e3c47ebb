// vigil.sad — SAD block matching along scanlines with running sums (no cost volume),
// left/right check, SAD / uniqueness / texture thresholds, x-Sobel prefilter, parabola
// sub-pixel fit and a per-pixel confidence. CPU twin: src/cpu/sad.rs (same integer costs,
// border rule — replicate — and tie rule: the smallest disparity index wins).
//
// Passes (one command buffer):
//   sad_prefilter  one invocation per packed word (4 pixels; 4 word loads per row and
//                  plane, `row6`): writes the matched planes
//                  (x-Sobel clamped to ±cap, offset by cap — or the raw pixels) and the
//                  texture plane T = min(|x-Sobel of left|, cap or 255).
//   sad_match      shaders/sad_match.wgsl, filled by src/gpu/kernels/sad.rs: one invocation per
//                  run of S columns × strip_h rows. Rows enter and leave the vertical
//                  window one at a time; per disparity the S + 2r window columns of |L − R|
//                  live in registers (the right-image window slides by one pixel per
//                  disparity), a horizontal running sum gives the row sums, the vertical box
//                  sums slide in workgroup memory (S × num_disp words per invocation), and a
//                  streaming minimum per pixel (best, second best outside best ± 1, parabola
//                  neighbours) plus a sliding window of right-view minima run in registers.
//                  Right-view minima are merged across runs with an atomic max on an
//                  inverted key.
//   sad_check      one invocation per pixel: left/right consistency within lr_tol.
//   sad_fill       (fill_gap > 0) one invocation per row: a run of invalid pixels between
//                  two valid (L/R-consistent) pixels whose integer disparities agree within
//                  fill_tol, at most fill_gap long and at most fill_rel × their disparity,
//                  takes the smaller of the two disparities (confidence stays 0). A
//                  textureless surface seen between its two textured edges (a plain sign
//                  panel) gets the edges' disparity instead of none.
//
// Mirrors `SadUniform` in src/gpu/kernels/sad.rs (20 × u32 = 80 bytes; a test checks).
struct SadUniform {
    width: u32,
    height: u32,
    stride: u32,        // u32 words per packed row (4 pixels per word)
    plane: u32,         // words per packed plane (stride * height)
    num_disp: u32,      // disparities searched: min_disp .. min_disp + num_disp - 1
    min_disp: i32,
    radius: u32,        // block = 2 * radius + 1
    strip_h: u32,       // rows per workgroup strip
    lr_tol: i32,        // < 0: no left/right check
    sad_max: u32,       // 0: no SAD threshold (block sum of |L − R|)
    uniqueness: u32,    // percent; 0: off
    texture: u32,       // block sum of T below which a pixel is invalid; 0: off
    subpixel: u32,      // 1: parabola fit
    prefilter: u32,     // 1: x-Sobel with cap
    cap: u32,           // prefilter cap (1..63)
    fill_gap: u32,      // sad_fill: longest invalid run filled (px); 0: off
    fill_tol: u32,      // largest index difference of the two supports
    fill_rel: u32,      // run ≤ fill_rel · (smaller support disparity)
    pad0: u32,
    pad1: u32,
}

const INF: u32 = 0xffffffffu;
const INVALID_BITS: u32 = 0x7f800000u; // +inf as f32

@group(0) @binding(0) var<uniform> P: SadUniform;
// Plane 0: left, plane 1: right (packed 8-bit).
@group(0) @binding(1) var<storage, read> src: array<u32>;
// Plane 0: matched left, plane 1: matched right, plane 2: texture (packed 8-bit).
@group(0) @binding(2) var<storage, read_write> pre: array<u32>;
// f32 bits of the disparity (INVALID_BITS = invalid), per pixel.
@group(0) @binding(3) var<storage, read_write> disp: array<u32>;
// f32 confidence in [0, 1], per pixel (0 where invalid).
@group(0) @binding(4) var<storage, read_write> conf: array<f32>;
// Integer disparity index of the left view (INF = invalid), per pixel.
@group(0) @binding(5) var<storage, read_write> dint: array<u32>;
// Right view: INF - (cost << 8 | index), merged with atomicMax (0 = nothing yet).
@group(0) @binding(6) var<storage, read_write> rbest: array<atomic<u32>>;

fn pre_at(p: u32, x: i32, y: i32) -> u32 {
    let xc = u32(clamp(x, 0, i32(P.width) - 1));
    let yc = u32(clamp(y, 0, i32(P.height) - 1));
    return (pre[p * P.plane + yc * P.stride + (xc >> 2u)] >> ((xc & 3u) * 8u)) & 0xffu;
}

// The 6 pixels x0 − 1 … x0 + 4 (x0 = 4 · word) of row y of source plane p, clamped to the
// image (the border replicated): from the 3 packed words that hold them and the row's last
// pixel, with selects at the borders and no branch (lavapipe runs both sides of a branch
// whose lanes disagree, so a per-pixel border path cost every invocation 6 more loads).
struct Six {
    a: u32, b: u32, c: u32, d: u32, e: u32, f: u32,
}

fn row6(p: u32, x0: i32, y: i32) -> Six {
    let wx = u32(x0) >> 2u;
    let row = p * P.plane + u32(clamp(y, 0, i32(P.height) - 1)) * P.stride;
    let wl = src[row + max(wx, 1u) - 1u];
    let wm = src[row + wx];
    let wr = src[row + min(wx + 1u, P.stride - 1u)];
    let last = P.width - 1u;
    let vl = (src[row + (last >> 2u)] >> ((last & 3u) * 8u)) & 0xffu;
    let xl = u32(x0);
    return Six(
        select(wl >> 24u, wm & 0xffu, wx == 0u),
        wm & 0xffu,
        select((wm >> 8u) & 0xffu, vl, xl + 1u > last),
        select((wm >> 16u) & 0xffu, vl, xl + 2u > last),
        select(wm >> 24u, vl, xl + 3u > last),
        select(wr & 0xffu, vl, xl + 4u > last));
}

// x-Sobel of the 4 pixels x0 … x0 + 3 from rows y − 1 (u), y (m), y + 1 (l).
fn sobel4(u: Six, m: Six, l: Six) -> vec4<i32> {
    return vec4<i32>(
        (i32(u.c) - i32(u.a)) + 2 * (i32(m.c) - i32(m.a)) + (i32(l.c) - i32(l.a)),
        (i32(u.d) - i32(u.b)) + 2 * (i32(m.d) - i32(m.b)) + (i32(l.d) - i32(l.b)),
        (i32(u.e) - i32(u.c)) + 2 * (i32(m.e) - i32(m.c)) + (i32(l.e) - i32(l.c)),
        (i32(u.f) - i32(u.d)) + 2 * (i32(m.f) - i32(m.d)) + (i32(l.f) - i32(l.d)));
}

@compute @workgroup_size(64, 1, 1)
fn sad_prefilter(@builtin(global_invocation_id) gid: vec3<u32>) {
    let wx = gid.x;
    let y = i32(gid.y);
    if wx >= P.stride || gid.y >= P.height {
        return;
    }
    let cap = i32(P.cap);
    let tcap = select(255, cap, P.prefilter == 1u);
    let x0 = i32(wx * 4u);
    let lm = row6(0u, x0, y);
    let sl = sobel4(row6(0u, x0, y - 1), lm, row6(0u, x0, y + 1));
    // pixels at or beyond the width stay 0 (as the per-pixel loop that stopped there)
    let n = clamp(i32(P.width) - x0, 0, 4);
    let keep = vec4<bool>(n > 0, n > 1, n > 2, n > 3);
    let sh = vec4<u32>(0u, 8u, 16u, 24u);
    let tv = select(vec4<u32>(0u), vec4<u32>(min(abs(sl), vec4<i32>(tcap))), keep) << sh;
    var out0 = 0u;
    var out1 = 0u;
    if P.prefilter == 1u {
        let sr = sobel4(row6(1u, x0, y - 1), row6(1u, x0, y), row6(1u, x0, y + 1));
        let c0 = vec4<u32>(clamp(sl, vec4<i32>(-cap), vec4<i32>(cap)) + cap);
        let c1 = vec4<u32>(clamp(sr, vec4<i32>(-cap), vec4<i32>(cap)) + cap);
        let v0 = select(vec4<u32>(0u), c0, keep) << sh;
        let v1 = select(vec4<u32>(0u), c1, keep) << sh;
        out0 = v0.x | v0.y | v0.z | v0.w;
        out1 = v1.x | v1.y | v1.z | v1.w;
    } else {
        let rm = row6(1u, x0, y);
        let v0 = select(vec4<u32>(0u), vec4<u32>(lm.b, lm.c, lm.d, lm.e), keep) << sh;
        let v1 = select(vec4<u32>(0u), vec4<u32>(rm.b, rm.c, rm.d, rm.e), keep) << sh;
        out0 = v0.x | v0.y | v0.z | v0.w;
        out1 = v1.x | v1.y | v1.z | v1.w;
    }
    let i = gid.y * P.stride + wx;
    pre[i] = out0;
    pre[P.plane + i] = out1;
    pre[2u * P.plane + i] = tv.x | tv.y | tv.z | tv.w;
}

// Right-view keys (cost << 8 | index) are below KEY_LIMIT (cost ≤ 31² · 255 < 2^18); a
// larger one (INF, or an excluded cost's key) is not emitted.
const KEY_LIMIT: u32 = 0x04000000u;

fn emit_right(xr: i32, y: i32, rb: u32) {
    if rb < KEY_LIMIT && xr >= 0 && xr < i32(P.width) {
        atomicMax(&rbest[u32(y) * P.width + u32(xr)], INF - rb);
    }
}

// As emit_right, but the atomic only where the key beats what is there (a plain load
// first). Same result; on lavapipe an atomic max is a compare-exchange loop per lane and a
// lane whose key loses skips it. Used by the kernels whose disparity loop is not unrolled
// (many disparities, most keys losing): 640×480 D = 128 35.6 → 29.4 ms, D = 64 about the
// same; with D = 32 (unrolled) it was 1 ms slower.
fn emit_right_guarded(xr: i32, y: i32, rb: u32) {
    if rb < KEY_LIMIT && xr >= 0 && xr < i32(P.width) {
        let i = u32(y) * P.width + u32(xr);
        if INF - rb > atomicLoad(&rbest[i]) {
            atomicMax(&rbest[i], INF - rb);
        }
    }
}

// The left view of pixel (x, y) from its streaming minimum: best cost c1 at index k1,
// second best c2 outside k1 ± 1, the parabola neighbours cm = C(k1 − 1), cp = C(k1 + 1),
// and the texture sum.
fn finish(x: i32, y: i32, c1: u32, k1: u32, c2: u32, cm: u32, cp: u32, texsum: u32) {
    if x >= i32(P.width) {
        return;
    }
    let nd = P.num_disp;
    var ok = c1 != INF;
    ok = ok && (P.sad_max == 0u || c1 <= P.sad_max);
    ok = ok && texsum >= P.texture;
    ok = ok && (P.uniqueness == 0u || c2 == INF || c2 * 100u > c1 * (100u + P.uniqueness));
    let o = u32(y) * P.width + u32(x);
    if ok {
        var df = f32(P.min_disp + i32(k1));
        if P.subpixel == 1u && k1 > 0u && k1 + 1u < nd && cm != INF && cp != INF {
            let den = i32(cm) + i32(cp) - 2 * i32(c1);
            if den > 0 {
                df += f32(i32(cm) - i32(cp)) / f32(2 * den);
            }
        }
        var cf = 1.0;
        if c2 != INF {
            cf = select(0.0, f32(c2 - c1) / f32(c2), c2 > 0u);
        }
        disp[o] = bitcast<u32>(df);
        conf[o] = cf;
        dint[o] = k1;
    } else {
        disp[o] = INVALID_BITS;
        conf[o] = 0.0;
        dint[o] = INF;
    }
}

// The match kernel: the template shaders/sad_match.wgsl, filled by src/gpu/kernels/sad.rs
// (`match_kernel`) for the run width S, the block radius and the disparity count (its
// column loops unrolled). Named hole (src/gpu/kernels/template.rs):
// @match

@compute @workgroup_size(64, 1, 1)
fn sad_check(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = gid.y;
    if x >= P.width || y >= P.height || P.lr_tol < 0 {
        return;
    }
    let o = y * P.width + x;
    let k = dint[o];
    if k == INF {
        return;
    }
    let xr = i32(x) - (P.min_disp + i32(k));
    var ok = false;
    if xr >= 0 && xr < i32(P.width) {
        let key = atomicLoad(&rbest[y * P.width + u32(xr)]);
        if key != 0u {
            let kr = (INF - key) & 0xffu;
            ok = abs(i32(kr) - i32(k)) <= P.lr_tol;
        }
    }
    if !ok {
        disp[o] = INVALID_BITS;
        conf[o] = 0.0;
        dint[o] = INF;
    }
}

// Scanline fill of one row (see the header). Reads `dint` (never written here) to find the
// supports, so the runs are those of the matcher's output, not of earlier fills.
@compute @workgroup_size(64, 1, 1)
fn sad_fill(@builtin(global_invocation_id) gid: vec3<u32>) {
    let y = gid.x;
    if y >= P.height || P.fill_gap == 0u {
        return;
    }
    let row = y * P.width;
    var last = -1;
    for (var x = 0; x < i32(P.width); x++) {
        let k = dint[row + u32(x)];
        if k == INF {
            continue;
        }
        let gap = x - last - 1;
        if last >= 0 && gap > 0 && u32(gap) <= P.fill_gap {
            let kl = dint[row + u32(last)];
            let d = P.min_disp + i32(min(kl, k));
            if u32(abs(i32(kl) - i32(k))) <= P.fill_tol && d > 0
                && u32(gap) <= P.fill_rel * u32(d) {
                let v = min(bitcast<f32>(disp[row + u32(last)]), bitcast<f32>(disp[row + u32(x)]));
                for (var j = last + 1; j < x; j++) {
                    disp[row + u32(j)] = bitcast<u32>(v);
                }
            }
        }
        last = x;
    }
}
