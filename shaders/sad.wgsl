// vigil.sad — SAD block matching along scanlines with running sums in workgroup memory,
// left/right check, SAD / uniqueness / texture thresholds, x-Sobel prefilter, parabola
// sub-pixel fit and a per-pixel confidence. CPU twin: src/cpu/sad.rs (same loops, same
// integer arithmetic, same tie rule: the smallest disparity index wins).
//
// Passes (one command buffer):
//   sad_prefilter  one invocation per packed word (4 pixels): writes the matched planes
//                  (x-Sobel clamped to ±cap, offset by cap — or the raw pixels) and the
//                  texture plane T = min(|x-Sobel of left|, cap or 255).
//   sad_match      one workgroup per tile of TW columns × strip_h rows; invocation t owns
//                  disparity index t (t == num_disp is the texture lane). It keeps the
//                  vertical column sums of |L − R| of its disparity for the TW + 2r columns
//                  of the tile in private memory and slides them down the strip (+ new row,
//                  − old row); a horizontal running sum over the column sums gives the
//                  block cost of every pixel of the row, written to `cost` in workgroup
//                  memory. After a barrier the same invocations reduce `cost` per column
//                  (left view: best, second best outside best ± 1, neighbours for the
//                  parabola, texture) and along diagonals (right view: best right-to-left
//                  disparity of every right pixel the tile sees, merged across tiles with
//                  an atomic max on an inverted key). The cost volume never leaves the tile.
//   sad_check      one invocation per pixel: left/right consistency within lr_tol.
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
    pad0: u32,
    pad1: u32,
    pad2: u32,
    pad3: u32,
    pad4: u32,
}

const ND1: u32 = 33u; // @ND1 invocations per workgroup = num_disp + 1 (texture lane)
const TW: u32 = 64u; // @TW tile width in columns
const RMAX: u32 = 15u; // largest radius (block 31)
const CS: u32 = TW + 2u * RMAX;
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

var<workgroup> cost: array<u32, TW * ND1>;

fn src_at(p: u32, x: i32, y: i32) -> u32 {
    let xc = u32(clamp(x, 0, i32(P.width) - 1));
    let yc = u32(clamp(y, 0, i32(P.height) - 1));
    return (src[p * P.plane + yc * P.stride + (xc >> 2u)] >> ((xc & 3u) * 8u)) & 0xffu;
}

fn pre_at(p: u32, x: i32, y: i32) -> u32 {
    let xc = u32(clamp(x, 0, i32(P.width) - 1));
    let yc = u32(clamp(y, 0, i32(P.height) - 1));
    return (pre[p * P.plane + yc * P.stride + (xc >> 2u)] >> ((xc & 3u) * 8u)) & 0xffu;
}

fn sobel_x(p: u32, x: i32, y: i32) -> i32 {
    let a = i32(src_at(p, x + 1, y - 1)) - i32(src_at(p, x - 1, y - 1));
    let b = i32(src_at(p, x + 1, y)) - i32(src_at(p, x - 1, y));
    let c = i32(src_at(p, x + 1, y + 1)) - i32(src_at(p, x - 1, y + 1));
    return a + 2 * b + c;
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
    var out0 = 0u;
    var out1 = 0u;
    var outt = 0u;
    for (var k = 0u; k < 4u; k++) {
        let x = i32(wx * 4u + k);
        if x >= i32(P.width) {
            break;
        }
        let sl = sobel_x(0u, x, y);
        outt |= u32(min(abs(sl), tcap)) << (8u * k);
        if P.prefilter == 1u {
            let sr = sobel_x(1u, x, y);
            out0 |= u32(clamp(sl, -cap, cap) + cap) << (8u * k);
            out1 |= u32(clamp(sr, -cap, cap) + cap) << (8u * k);
        } else {
            out0 |= src_at(0u, x, y) << (8u * k);
            out1 |= src_at(1u, x, y) << (8u * k);
        }
    }
    let i = gid.y * P.stride + wx;
    pre[i] = out0;
    pre[P.plane + i] = out1;
    pre[2u * P.plane + i] = outt;
}

// |L(x, y) − R(x − d, y)| of lane t; the texture lane (t == num_disp) returns T(x, y).
fn lane_ad(tex: bool, d: i32, x: i32, y: i32) -> u32 {
    let l = pre_at(select(0u, 2u, tex), x, y);
    let r = select(pre_at(1u, x - d, y), 0u, tex);
    return select(r - l, l - r, l > r);
}

@compute @workgroup_size(ND1, 1, 1)
fn sad_match(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    let nd = P.num_disp;
    let tex = t == nd;
    let d = P.min_disp + i32(t);
    let r = i32(P.radius);
    let b = 2u * P.radius + 1u;
    let x0 = i32(wg.x * TW);
    let y0 = i32(wg.y * P.strip_h);
    let y1 = min(y0 + i32(P.strip_h), i32(P.height));
    let w = i32(P.width);
    let ncols = TW + 2u * P.radius;
    // Lanes beyond the texture lane (none with this workgroup size) would idle.
    var cs: array<u32, CS>;
    for (var c = 0u; c < ncols; c++) {
        let x = x0 - r + i32(c);
        var s = 0u;
        for (var dy = -r; dy <= r; dy++) {
            s += lane_ad(tex, d, x, y0 + dy);
        }
        cs[c] = s;
    }
    for (var y = y0; y < y1; y++) {
        if y > y0 {
            for (var c = 0u; c < ncols; c++) {
                let x = x0 - r + i32(c);
                cs[c] = cs[c] + lane_ad(tex, d, x, y + r) - lane_ad(tex, d, x, y - r - 1);
            }
        }
        var bx = 0u;
        for (var c = 0u; c < b; c++) {
            bx += cs[c];
        }
        for (var i = 0u; i < TW; i++) {
            let x = x0 + i32(i);
            let excluded = !tex && (x >= w || x - d < 0 || x - d >= w);
            cost[i * ND1 + t] = select(bx, INF, excluded);
            if i + 1u < TW {
                bx = bx + cs[i + b] - cs[i];
            }
        }
        workgroupBarrier();
        // Left view: one column per invocation (strided).
        for (var i = t; i < TW; i += ND1) {
            let x = x0 + i32(i);
            if x >= w {
                continue;
            }
            let base = i * ND1;
            var c1 = INF;
            var k1 = 0u;
            for (var k = 0u; k < nd; k++) {
                let c = cost[base + k];
                if c < c1 {
                    c1 = c;
                    k1 = k;
                }
            }
            var c2 = INF;
            for (var k = 0u; k < nd; k++) {
                if k + 1u < k1 || k > k1 + 1u {
                    c2 = min(c2, cost[base + k]);
                }
            }
            let texsum = cost[base + nd];
            var ok = c1 != INF;
            ok = ok && (P.sad_max == 0u || c1 <= P.sad_max);
            ok = ok && texsum >= P.texture;
            ok = ok && (P.uniqueness == 0u || c2 == INF || c2 * 100u > c1 * (100u + P.uniqueness));
            let o = u32(y) * P.width + u32(x);
            if ok {
                var df = f32(P.min_disp + i32(k1));
                if P.subpixel == 1u && k1 > 0u && k1 + 1u < nd {
                    let cp = cost[base + k1 - 1u];
                    let cn = cost[base + k1 + 1u];
                    if cp != INF && cn != INF {
                        let den = i32(cp) + i32(cn) - 2 * i32(c1);
                        if den > 0 {
                            df += f32(i32(cp) - i32(cn)) / f32(2 * den);
                        }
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
        // Right view: right pixel xr = x0 - max_disp + j sees left pixels xr + d in the tile.
        if P.lr_tol >= 0 {
            let span = TW + nd - 1u;
            for (var j = t; j < span; j += ND1) {
                let xr = x0 - (P.min_disp + i32(nd) - 1) + i32(j);
                if xr < 0 || xr >= w {
                    continue;
                }
                let klo = select(0u, nd - 1u - j, j < nd - 1u);
                let khi = min(nd - 1u, TW + nd - 2u - j);
                var best = INF;
                for (var k = klo; k <= khi; k++) {
                    let i = j + k + 1u - nd;
                    let c = cost[i * ND1 + k];
                    if c != INF {
                        best = min(best, (c << 8u) | k);
                    }
                }
                if best != INF {
                    atomicMax(&rbest[u32(y) * P.width + u32(xr)], INF - best);
                }
            }
        }
        workgroupBarrier();
    }
}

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
