//! CPU twin of shaders/sad.wgsl: the same three passes (prefilter, match, check), the same
//! border rule (replicate), integer block costs and tie rule (the smallest disparity index
//! wins), and the same f32 sub-pixel and confidence formulas, so integer disparities equal
//! the GPU's exactly. The match runs the same running sums with its loops ordered for a
//! CPU: tiles of `tw` columns × strip_h rows, vertical column sums slid down the strip, a
//! horizontal running sum, and a two-pass reduction per pixel whose result (best, second
//! best outside best ± 1, neighbours) equals the shader's streaming minimum.

use crate::gpu::kernels::sad::{SadUniform, INVALID_BITS, RMAX};

const INF: u32 = u32::MAX;

/// The prefiltered planes: matched left, matched right, texture (one byte per pixel).
pub struct Planes {
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub tex: Vec<u8>,
}

fn at(img: &[u8], p: &SadUniform, x: i32, y: i32) -> u32 {
    let xc = x.clamp(0, p.width as i32 - 1) as usize;
    let yc = y.clamp(0, p.height as i32 - 1) as usize;
    img[yc * p.width as usize + xc] as u32
}

fn sobel_x(img: &[u8], p: &SadUniform, x: i32, y: i32) -> i32 {
    let a = at(img, p, x + 1, y - 1) as i32 - at(img, p, x - 1, y - 1) as i32;
    let b = at(img, p, x + 1, y) as i32 - at(img, p, x - 1, y) as i32;
    let c = at(img, p, x + 1, y + 1) as i32 - at(img, p, x - 1, y + 1) as i32;
    a + 2 * b + c
}

/// `sad_prefilter`.
pub fn prefilter(left: &[u8], right: &[u8], p: &SadUniform) -> Planes {
    let (w, h) = (p.width as usize, p.height as usize);
    let cap = p.cap as i32;
    let tcap = if p.prefilter == 1 { cap } else { 255 };
    let mut out = Planes {
        left: vec![0; w * h],
        right: vec![0; w * h],
        tex: vec![0; w * h],
    };
    for y in 0..h as i32 {
        for x in 0..w as i32 {
            let i = y as usize * w + x as usize;
            let sl = sobel_x(left, p, x, y);
            out.tex[i] = sl.abs().min(tcap) as u8;
            if p.prefilter == 1 {
                let sr = sobel_x(right, p, x, y);
                out.left[i] = (sl.clamp(-cap, cap) + cap) as u8;
                out.right[i] = (sr.clamp(-cap, cap) + cap) as u8;
            } else {
                out.left[i] = left[i];
                out.right[i] = right[i];
            }
        }
    }
    out
}

/// `lane_ad`: |L(x, y) − R(x − d, y)|, or T(x, y) for the texture lane.
#[inline]
fn lane_ad(pl: &Planes, p: &SadUniform, tex: bool, d: i32, x: i32, y: i32) -> u32 {
    if tex {
        return at(&pl.tex, p, x, y);
    }
    let l = at(&pl.left, p, x, y);
    let r = at(&pl.right, p, x - d, y);
    l.abs_diff(r)
}

/// Per-pixel outputs of the match: f32 bits of the disparity, confidence, integer index.
pub struct MatchOut {
    pub disp: Vec<u32>,
    pub conf: Vec<f32>,
    pub dint: Vec<u32>,
    /// Right view keys `INF − (cost << 8 | index)` (0 = none), as the shader's `rbest`.
    pub rbest: Vec<u32>,
}

/// `sad_match` for every workgroup (tile width `tw`), then `sad_check`.
pub fn sad(left: &[u8], right: &[u8], p: &SadUniform, tw: u32) -> MatchOut {
    let pl = prefilter(left, right, p);
    let mut o = sad_match(&pl, p, tw);
    sad_check(&mut o, p);
    o
}

/// `sad_match`: one tile at a time, lanes (disparity indices) in sequence per phase.
pub fn sad_match(pl: &Planes, p: &SadUniform, tw: u32) -> MatchOut {
    let (w, h) = (p.width as i32, p.height as i32);
    let n = (w * h) as usize;
    let mut out = MatchOut {
        disp: vec![INVALID_BITS; n],
        conf: vec![0.0; n],
        dint: vec![INF; n],
        rbest: vec![0; n],
    };
    let nd = p.num_disp;
    let nd1 = nd + 1;
    let r = p.radius as i32;
    let b = 2 * p.radius + 1;
    let ncols = tw + 2 * p.radius;
    debug_assert!(p.radius <= RMAX);
    let mut cost = vec![0u32; (tw * nd1) as usize];
    // cs[t][c]: the private column sums of every lane.
    let mut cs = vec![vec![0u32; ncols as usize]; nd1 as usize];
    for wgy in 0..(h as u32).div_ceil(p.strip_h) {
        for wgx in 0..(w as u32).div_ceil(tw) {
            let x0 = (wgx * tw) as i32;
            let y0 = (wgy * p.strip_h) as i32;
            let y1 = (y0 + p.strip_h as i32).min(h);
            for t in 0..nd1 {
                let tex = t == nd;
                let d = p.min_disp + t as i32;
                for c in 0..ncols {
                    let x = x0 - r + c as i32;
                    let mut s = 0u32;
                    for dy in -r..=r {
                        s += lane_ad(pl, p, tex, d, x, y0 + dy);
                    }
                    cs[t as usize][c as usize] = s;
                }
            }
            for y in y0..y1 {
                for t in 0..nd1 {
                    let tex = t == nd;
                    let d = p.min_disp + t as i32;
                    let cst = &mut cs[t as usize];
                    if y > y0 {
                        for c in 0..ncols {
                            let x = x0 - r + c as i32;
                            cst[c as usize] = cst[c as usize] + lane_ad(pl, p, tex, d, x, y + r)
                                - lane_ad(pl, p, tex, d, x, y - r - 1);
                        }
                    }
                    let mut bx: u32 = cst[..b as usize].iter().sum();
                    for i in 0..tw {
                        let x = x0 + i as i32;
                        let excluded = !tex && (x >= w || x - d < 0 || x - d >= w);
                        cost[(i * nd1 + t) as usize] = if excluded { INF } else { bx };
                        if i + 1 < tw {
                            bx = bx + cst[(i + b) as usize] - cst[i as usize];
                        }
                    }
                }
                // workgroupBarrier()
                for i in 0..tw {
                    let x = x0 + i as i32;
                    if x >= w {
                        continue;
                    }
                    let base = (i * nd1) as usize;
                    let row = &cost[base..base + nd1 as usize];
                    let o = (y * w + x) as usize;
                    let (c, f, k) = reduce_left(row, p);
                    out.disp[o] = c;
                    out.conf[o] = f;
                    out.dint[o] = k;
                }
                if p.lr_tol >= 0 {
                    let span = tw + nd - 1;
                    for j in 0..span {
                        let xr = x0 - (p.min_disp + nd as i32 - 1) + j as i32;
                        if xr < 0 || xr >= w {
                            continue;
                        }
                        let klo = (nd - 1).saturating_sub(j);
                        let khi = (nd - 1).min(tw + nd - 2 - j);
                        let mut best = INF;
                        for k in klo..=khi {
                            let i = j + k + 1 - nd;
                            let c = cost[(i * nd1 + k) as usize];
                            if c != INF {
                                best = best.min((c << 8) | k);
                            }
                        }
                        if best != INF {
                            let e = &mut out.rbest[(y * w + xr) as usize];
                            *e = (*e).max(INF - best);
                        }
                    }
                }
                // workgroupBarrier()
            }
        }
    }
    out
}

/// The left-view reduction of one column of the cost tile (`row` = num_disp costs, then
/// the texture sum): (f32 bits of the disparity or INVALID_BITS, confidence, index or INF).
pub fn reduce_left(row: &[u32], p: &SadUniform) -> (u32, f32, u32) {
    let nd = p.num_disp;
    let mut c1 = INF;
    let mut k1 = 0u32;
    for k in 0..nd {
        let c = row[k as usize];
        if c < c1 {
            c1 = c;
            k1 = k;
        }
    }
    let mut c2 = INF;
    for k in 0..nd {
        if k + 1 < k1 || k > k1 + 1 {
            c2 = c2.min(row[k as usize]);
        }
    }
    let texsum = row[nd as usize];
    let mut ok = c1 != INF;
    ok = ok && (p.sad_max == 0 || c1 <= p.sad_max);
    ok = ok && texsum >= p.texture;
    ok = ok && (p.uniqueness == 0 || c2 == INF || c2 * 100 > c1 * (100 + p.uniqueness));
    if !ok {
        return (INVALID_BITS, 0.0, INF);
    }
    let mut df = (p.min_disp + k1 as i32) as f32;
    if p.subpixel == 1 && k1 > 0 && k1 + 1 < nd {
        let cp = row[(k1 - 1) as usize];
        let cn = row[(k1 + 1) as usize];
        if cp != INF && cn != INF {
            let den = cp as i32 + cn as i32 - 2 * c1 as i32;
            if den > 0 {
                df += (cp as i32 - cn as i32) as f32 / (2 * den) as f32;
            }
        }
    }
    let mut cf = 1.0f32;
    if c2 != INF {
        cf = if c2 > 0 {
            (c2 - c1) as f32 / c2 as f32
        } else {
            0.0
        };
    }
    (df.to_bits(), cf, k1)
}

/// `sad_check`: left/right consistency within `lr_tol`.
pub fn sad_check(o: &mut MatchOut, p: &SadUniform) {
    if p.lr_tol < 0 {
        return;
    }
    let w = p.width as i32;
    for y in 0..p.height as i32 {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let k = o.dint[i];
            if k == INF {
                continue;
            }
            let xr = x - (p.min_disp + k as i32);
            let mut ok = false;
            if xr >= 0 && xr < w {
                let key = o.rbest[(y * w + xr) as usize];
                if key != 0 {
                    let kr = (INF - key) & 0xff;
                    ok = (kr as i32 - k as i32).abs() <= p.lr_tol;
                }
            }
            if !ok {
                o.disp[i] = INVALID_BITS;
                o.conf[i] = 0.0;
                o.dint[i] = INF;
            }
        }
    }
}

/// Brute force SAD (every block summed directly): the oracle for the running sums.
/// Returns the left-view integer index per pixel (INF = excluded everywhere).
pub fn brute_force_index(pl: &Planes, p: &SadUniform) -> Vec<u32> {
    let (w, h) = (p.width as i32, p.height as i32);
    let r = p.radius as i32;
    let mut out = vec![INF; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let mut best = INF;
            let mut bk = INF;
            for k in 0..p.num_disp {
                let d = p.min_disp + k as i32;
                if x - d < 0 || x - d >= w {
                    continue;
                }
                let mut s = 0u32;
                for dy in -r..=r {
                    for dx in -r..=r {
                        s += lane_ad(pl, p, false, d, x + dx, y + dy);
                    }
                }
                if s < best {
                    best = s;
                    bk = k;
                }
            }
            out[(y * w + x) as usize] = bk;
        }
    }
    out
}
