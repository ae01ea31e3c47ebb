//! CPU twin of shaders/sad.wgsl: the same three passes (prefilter, match, check), the same
//! border rule (replicate), integer block costs and tie rule (the smallest disparity index
//! wins), and the same f32 sub-pixel and confidence formulas, so integer disparities equal
//! the GPU's exactly. [`sad_match`] follows the generated kernel (`match_kernel` in
//! src/gpu/kernels/sad.rs) loop for loop: runs of S columns × strips, entering/leaving rows,
//! per-disparity window sums (two disparities per u32 where [`swar_fits`], as the kernel's
//! SWAR shape), `bx`, the streaming minimum and the right-view window.
//! [`sad_match_tiled`] (another loop order, two-pass reduction) and
//! [`brute_force_index`] (direct block sums) are the oracles it is tested against.

use crate::params::sad::{run_width, SadUniform, INVALID_BITS, RMAX};

const INF: u32 = u32::MAX;

/// The prefiltered planes: matched left, matched right, texture (one byte per pixel).
pub struct Planes {
    /// Left plane, row-major: x-Sobel clamped to ± `cap` and offset by `cap` (0..=2·cap)
    /// with the prefilter on; the raw left intensities with it off.
    pub left: Vec<u8>,
    /// Right plane, row-major, as `left`.
    pub right: Vec<u8>,
    /// Texture plane, row-major: |x-Sobel| of the left image, clamped to `cap` with the
    /// prefilter on, to 255 with it off.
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
    /// Row-major f32 bits of the disparity (px, `min_disp + index`, plus the sub-pixel
    /// offset); [`INVALID_BITS`] (+inf) where rejected.
    pub disp: Vec<u32>,
    /// Confidence `(c₂ − c₁) / c₂` of the best cost c₁ against the best one not adjacent
    /// to it, c₂ (0..=1; 1 without a second cost, 0 where rejected).
    pub conf: Vec<f32>,
    /// Integer disparity index `0..num_disp` of the best cost (`u32::MAX` where rejected).
    pub dint: Vec<u32>,
    /// Right view keys `INF − (cost << 8 | index)` (0 = none), as the shader's `rbest`.
    pub rbest: Vec<u32>,
}

/// The passes as the GPU runs them: `sad_prefilter`, `sad_match` (runs of
/// [`run_width`] columns), `sad_check`, `sad_fill`.
pub fn sad(left: &[u8], right: &[u8], p: &SadUniform) -> MatchOut {
    let pl = prefilter(left, right, p);
    let mut o = sad_match(&pl, p, run_width(p.num_disp));
    sad_check(&mut o, p);
    sad_fill(&mut o, p);
    o
}

/// True when a block sum of 8-bit differences plus one more row sum fits in 16 bits, so
/// two disparities' sums share a u32 (SWAR) without a carry between the halves:
/// (b² + b) · 255 ≤ 65535 for the block side b = 2r + 1, i.e. r ≤ 7. The match kernel and
/// [`sad_match`] pack disparity pairs exactly then.
pub fn swar_fits(radius: u32) -> bool {
    let b = 2 * radius + 1;
    (b * b + b) * 255 <= 65535
}

/// Streaming minimum of one pixel over the disparities in increasing order (the shader's
/// registers `c1_i k1_i c2_i cm_i cp_i lag_i p1_i p2_i`).
#[derive(Clone, Copy)]
struct Stream {
    c1: u32,
    k1: u32,
    c2: u32,
    cm: u32,
    cp: u32,
    lag: u32,
    p1: u32,
    p2: u32,
}

impl Stream {
    const NEW: Stream = Stream {
        c1: INF,
        k1: 0,
        c2: INF,
        cm: INF,
        cp: INF,
        lag: INF,
        p1: INF,
        p2: INF,
    };

    #[inline]
    fn push(&mut self, c: u32, k: u32) {
        self.lag = self.lag.min(self.p2);
        let nb = c < self.c1;
        let adj = k == self.k1.wrapping_add(1);
        if nb {
            self.c2 = self.lag;
            self.cp = INF;
            self.cm = self.p1;
            self.k1 = k;
            self.c1 = c;
        } else if adj {
            self.cp = c;
        } else {
            self.c2 = self.c2.min(c);
        }
        self.p2 = self.p1;
        self.p1 = c;
    }
}

/// `sad_match` as generated by `match_kernel`: one "invocation" per run of `s` columns and
/// strip of rows; rows enter (e) and leave (e − block) the vertical window, the first 2r
/// only fill it; per disparity the window columns of the entering and leaving rows give
/// horizontal running sums, `bx` slides the vertical box sums, the streaming minimum and
/// the right view's sliding window of minima are updated in disparity order.
pub fn sad_match(pl: &Planes, p: &SadUniform, s: u32) -> MatchOut {
    let (w, h) = (p.width as i32, p.height as i32);
    let n = (w * h) as usize;
    let mut out = MatchOut {
        disp: vec![INVALID_BITS; n],
        conf: vec![0.0; n],
        dint: vec![INF; n],
        rbest: vec![0; n],
    };
    let (nd, r, s) = (p.num_disp, p.radius as i32, s as i32);
    let (b, nc) = (2 * r + 1, s + 2 * r);
    let tex = p.texture > 0;
    let lr = p.lr_tol >= 0;
    let swar = swar_fits(p.radius);
    let (step, nw) = if swar { (2, nd.div_ceil(2)) } else { (1, nd) };
    let at_l = |x: i32, y: i32| at(&pl.left, p, x, y);
    let at_r = |x: i32, y: i32| at(&pl.right, p, x, y);
    let at_t = |x: i32, y: i32| at(&pl.tex, p, x, y);
    // Horizontal running sums over the window columns of one row: s values.
    let hsum = |a: &[u32]| -> Vec<u32> {
        let mut hs = Vec::with_capacity(s as usize);
        let mut v: u32 = a[..b as usize].iter().sum();
        for i in 0..s as usize {
            if i > 0 {
                v = v + a[i + b as usize - 1] - a[i - 1];
            }
            hs.push(v);
        }
        hs
    };
    let emit = |rbest: &mut Vec<u32>, xr: i32, y: i32, rb: u32| emit_right(rbest, p, xr, y, rb);
    for gy in 0..(h as u32).div_ceil(p.strip_h) as i32 {
        for gx in 0..(w as u32).div_ceil(s as u32) as i32 {
            let xs = gx * s;
            let y0 = gy * p.strip_h as i32;
            let y1 = (y0 + p.strip_h as i32).min(h);
            let mut bx = vec![0u32; (s as u32 * nw) as usize];
            let mut tb = vec![0u32; s as usize];
            for e in y0 - r..y1 + r {
                let streaming = e >= y0 + r;
                let eo = e - b;
                let has_old = streaming && eo >= y0 - r;
                let y = e - r;
                let col = |c: i32| xs - r + c;
                if tex {
                    let tn: Vec<u32> = (0..nc).map(|c| at_t(col(c), e)).collect();
                    let to: Vec<u32> = (0..nc).map(|c| at_t(col(c), eo)).collect();
                    let (th, tho) = (hsum(&tn), hsum(&to));
                    for i in 0..s as usize {
                        tb[i] = tb[i] + th[i] - if has_old { tho[i] } else { 0 };
                    }
                }
                let ln: Vec<u32> = (0..nc).map(|c| at_l(col(c), e)).collect();
                let lo: Vec<u32> = (0..nc).map(|c| at_l(col(c), eo)).collect();
                let mut st = vec![Stream::NEW; s as usize];
                let mut rb = vec![INF; s as usize];
                // SWAR: the pair of disparities k, k + 1 in the two 16-bit halves of a word.
                for k in (0..nd).step_by(step as usize) {
                    let d = p.min_disp + k as i32;
                    // The right window at this disparity: R(x_c − d) (and R(x_c − d − 1)).
                    let pack = |lw: &[u32], y: i32| -> Vec<u32> {
                        (0..nc)
                            .map(|c| {
                                let l = lw[c as usize];
                                let a = l.abs_diff(at_r(col(c) - d, y));
                                match swar {
                                    true => a | l.abs_diff(at_r(col(c) - d - 1, y)) << 16,
                                    false => a,
                                }
                            })
                            .collect()
                    };
                    let hn = hsum(&pack(&ln, e));
                    let ho = match streaming {
                        true => hsum(&pack(&lo, eo)),
                        false => vec![0; s as usize],
                    };
                    let mut vs = vec![0u32; s as usize];
                    for i in 0..s as usize {
                        let q = i * nw as usize + (k / step) as usize;
                        vs[i] = bx[q] + hn[i] - if has_old { ho[i] } else { 0 };
                        bx[q] = vs[i];
                    }
                    if !streaming {
                        continue;
                    }
                    step_minima(&mut out.rbest, &mut st, &mut rb, &vs, k, xs, y, p);
                }
                if streaming {
                    let dend = p.min_disp + nd as i32;
                    for i in 0..s as usize {
                        let x = xs + i as i32;
                        if x < w {
                            let t = &st[i];
                            let (df, cf, k) = finish(t.c1, t.k1, t.c2, t.cm, t.cp, tb[i], p);
                            let o = (y * w + x) as usize;
                            out.disp[o] = df;
                            out.conf[o] = cf;
                            out.dint[o] = k;
                        }
                        if lr && i > 0 {
                            emit(&mut out.rbest, xs + i as i32 - dend, y, rb[i]);
                        }
                    }
                }
            }
        }
    }
    out
}

/// The shader's `emit_right`: merges a right-view key into `rbest` (inverted, max).
fn emit_right(rbest: &mut [u32], p: &SadUniform, xr: i32, y: i32, rb: u32) {
    let w = p.width as i32;
    if rb != INF && xr >= 0 && xr < w {
        let e = &mut rbest[(y * w + xr) as usize];
        *e = (*e).max(INF - rb);
    }
}

/// The streaming-minimum updates of one step of [`sad_match`] at disparity index `k` — with
/// SWAR the pair k, k + 1 from the two halves of the box sums `vs` of the run's columns
/// xs … — and the right view's window (`rb`) with its emits, in the kernel's order.
#[allow(clippy::too_many_arguments)]
fn step_minima(
    rbest: &mut [u32],
    st: &mut [Stream],
    rb: &mut [u32],
    vs: &[u32],
    k0: u32,
    xs: i32,
    y: i32,
    p: &SadUniform,
) {
    let w = p.width as i32;
    let swar = swar_fits(p.radius);
    let step = if swar { 2 } else { 1 };
    let s = vs.len();
    for j in 0..step.min(p.num_disp - k0) {
        let k = k0 + j;
        let d = p.min_disp + k as i32;
        for i in 0..s {
            let v = if swar {
                (vs[i] >> (16 * j)) & 0xffff
            } else {
                vs[i]
            };
            let x = xs + i as i32;
            let xd = x - d;
            let c = if xd < 0 || xd >= w || x >= w { INF } else { v };
            st[i].push(c, k);
            if p.lr_tol >= 0 && c != INF {
                rb[i] = rb[i].min((c << 8) | k);
            }
        }
        if p.lr_tol >= 0 {
            // rb[i] <-> right pixel xs + i − d; the last one is finished.
            emit_right(rbest, p, xs + s as i32 - 1 - d, y, rb[s - 1]);
            rb.rotate_right(1);
            rb[0] = INF;
        }
    }
}

/// The shader's `finish`: validity, parabola, confidence from the streaming minimum.
pub fn finish(
    c1: u32,
    k1: u32,
    c2: u32,
    cm: u32,
    cp: u32,
    texsum: u32,
    p: &SadUniform,
) -> (u32, f32, u32) {
    let nd = p.num_disp;
    let mut ok = c1 != INF;
    ok = ok && (p.sad_max == 0 || c1 <= p.sad_max);
    ok = ok && texsum >= p.texture;
    ok = ok && (p.uniqueness == 0 || c2 == INF || c2 * 100 > c1 * (100 + p.uniqueness));
    if !ok {
        return (INVALID_BITS, 0.0, INF);
    }
    let mut df = (p.min_disp + k1 as i32) as f32;
    if p.subpixel == 1 && k1 > 0 && k1 + 1 < nd && cm != INF && cp != INF {
        let den = cm as i32 + cp as i32 - 2 * c1 as i32;
        if den > 0 {
            df += (cm as i32 - cp as i32) as f32 / (2 * den) as f32;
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

/// A second oracle with another loop order (disparity lanes over tiles of `tw` columns, a
/// cost tile per row, two-pass reduction per pixel): same results as [`sad_match`].
pub fn sad_match_tiled(pl: &Planes, p: &SadUniform, tw: u32) -> MatchOut {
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

/// `sad_fill` (off when `fill_gap` is 0): per row, a run of invalid pixels between two
/// valid ones whose integer indices differ by at most `fill_tol`, at most `fill_gap` long
/// and at most `fill_rel` × the smaller support's disparity, takes the smaller of the two
/// supports' disparities. `dint` and `conf` are left as they are (invalid, 0), so the
/// supports are always the matcher's own pixels.
pub fn sad_fill(o: &mut MatchOut, p: &SadUniform) {
    if p.fill_gap == 0 {
        return;
    }
    let w = p.width as usize;
    for y in 0..p.height as usize {
        let row = y * w;
        let mut last: Option<usize> = None;
        for x in 0..w {
            let k = o.dint[row + x];
            if k == INF {
                continue;
            }
            if let Some(l) = last {
                let gap = (x - l - 1) as u32;
                let kl = o.dint[row + l];
                let d = p.min_disp + kl.min(k) as i32;
                if gap > 0
                    && gap <= p.fill_gap
                    && kl.abs_diff(k) <= p.fill_tol
                    && d > 0
                    && gap <= p.fill_rel * d as u32
                {
                    let v = f32::from_bits(o.disp[row + l]).min(f32::from_bits(o.disp[row + x]));
                    for j in l + 1..x {
                        o.disp[row + j] = v.to_bits();
                    }
                }
            }
            last = Some(x);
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
