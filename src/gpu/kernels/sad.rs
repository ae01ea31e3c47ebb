//! `vigil.sad`: SAD block matching on the GPU (shaders/sad.wgsl). Three passes — prefilter,
//! match (generated, see [`match_kernel`]: running sums in registers and workgroup memory,
//! no cost volume anywhere), left/right check — in one command buffer with one read-back. Buffers are allocated once per frame
//! size and reused; pipelines are cached per (disparity count, tile width) variant.

use crate::error::GpuError;
use crate::gpu::params::{pack_rows, stride_words};
use crate::gpu::readback::{pass_writes, to_vec_of, PassTimer, ReadbackRing};
use crate::gpu::{Gpu, GpuInfo};
use std::sync::Arc;

pub use crate::params::sad::{run_width, SadUniform, INVALID_BITS, RMAX, WG_BUDGET};

/// shaders/sad_match.wgsl: the match kernel's template (named holes, see
/// [`super::template`]), appended to shaders/sad.wgsl at its `match` hole.
pub const SAD_MATCH_WGSL: &str = include_str!("../../../shaders/sad_match.wgsl");

/// The code shape of the generated match kernel. Every shape computes the same integers in
/// the same order (the outputs are byte-identical); they differ in speed only.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MatchVariant {
    /// The vertical box sums in a private array of each invocation (registers and stack),
    /// not in workgroup memory.
    pub private_bx: bool,
    /// SWAR: two disparities' 16-bit sums per u32 (window sums, box sums), where a block
    /// sum fits in 16 bits ([`swar_fits`]); the minimum updates unpack them.
    pub swar: bool,
    /// The disparity loop unrolled (num_disp ≤ [`UNROLL_MAX`], SWAR pairs only: the code
    /// grows with steps × window columns, and so does the driver's compile time), so every
    /// box sum has a constant index.
    pub unroll: bool,
    /// |a − b| as max − min (else as a select of the two differences).
    pub maxmin: bool,
    /// Runs of twice [`run_width`] columns (at most 16): fewer overlapping window columns
    /// and right-view merges per pixel, more box sums per invocation.
    pub wide: bool,
    /// The cost mask as one unsigned compare against a per-column bound, right-view keys
    /// without a select (an excluded cost's key is ≥ `KEY_LIMIT`, never emitted).
    pub cheap: bool,
}

/// Most disparities whose loop [`MatchVariant::unroll`] unrolls (code size).
pub const UNROLL_MAX: u32 = 32;

pub use crate::cpu::sad::swar_fits;

impl MatchVariant {
    /// The shape of the first generated kernel (workgroup box sums, one disparity a step).
    pub const V1: MatchVariant = MatchVariant {
        private_bx: false,
        swar: false,
        unroll: false,
        maxmin: false,
        wide: false,
        cheap: false,
    };
    /// The shape vigil uses (measured fastest on lavapipe: private box sums, SWAR pairs,
    /// unrolled up to [`UNROLL_MAX`] disparities, max − min, wide runs, the cheap mask; same-run comparisons: `VIGIL_SAD_AB` in
    /// benches/stereo.rs).
    pub const DEFAULT: MatchVariant = MatchVariant {
        private_bx: true,
        swar: true,
        unroll: true,
        maxmin: true,
        wide: true,
        cheap: true,
    };

    /// Parses a shape name: `v1`, or letters `p` (private box sums), `w` (SWAR), `u`
    /// (unrolled), `m` (max − min).
    pub fn parse(s: &str) -> Option<MatchVariant> {
        if s == "v1" {
            return Some(Self::V1);
        }
        let mut v = Self::V1;
        for ch in s.chars() {
            match ch {
                'p' => v.private_bx = true,
                'w' => v.swar = true,
                'u' => v.unroll = true,
                'm' => v.maxmin = true,
                'x' => v.wide = true,
                'c' => v.cheap = true,
                _ => return None,
            }
        }
        Some(v)
    }

    /// The shape name ([`Self::parse`] reads it back).
    pub fn name(&self) -> String {
        let mut s = String::new();
        for (on, ch) in [
            (self.private_bx, 'p'),
            (self.swar, 'w'),
            (self.unroll, 'u'),
            (self.maxmin, 'm'),
            (self.wide, 'x'),
            (self.cheap, 'c'),
        ] {
            if on {
                s.push(ch);
            }
        }
        if s.is_empty() {
            s.push_str("v1");
        }
        s
    }

    /// The shape for one pair matched once ([`crate::stereo::StereoMatcher::for_one_pair`]):
    /// [`Self::DEFAULT`] with the disparity loop kept a loop. The unrolled kernel (D ≤ 32)
    /// is about 0.45 ms faster per 640×480 frame on lavapipe but costs about 0.95 s of
    /// LLVM compile in every process (Mesa's shader cache did not keep it: `vigil stereo
    /// disparity` on the Aloe pair, D = 32, 1.05 s against 0.11 s); same output.
    pub const ONE_PAIR: MatchVariant = MatchVariant {
        unroll: false,
        ..Self::DEFAULT
    };

    /// `VIGIL_SAD_KERNEL` (a shape name, for same-binary comparisons), else [`Self::DEFAULT`].
    /// A name that is not a shape is said on stderr (the default is used), never silently.
    pub fn from_env() -> MatchVariant {
        let Ok(v) = std::env::var("VIGIL_SAD_KERNEL") else {
            return Self::DEFAULT;
        };
        Self::parse(v.trim()).unwrap_or_else(|| {
            eprintln!("vigil: VIGIL_SAD_KERNEL='{v}' is not a SAD kernel shape; using the default");
            Self::DEFAULT
        })
    }

    /// Columns per run (invocation) for `num_disp` disparities.
    pub fn run(&self, num_disp: u32) -> u32 {
        let s = run_width(num_disp);
        if self.wide {
            (2 * s).clamp(s, 16)
        } else {
            s
        }
    }

    /// What this shape becomes for a block radius and disparity count: SWAR only where the
    /// sums fit in 16 bits, unrolling only up to [`UNROLL_MAX`] disparities.
    pub fn effective(self, radius: u32, num_disp: u32) -> MatchVariant {
        MatchVariant {
            swar: self.swar && swar_fits(radius),
            // Unrolled only with SWAR pairs (r ≤ 7): ≤ 16 steps of ≤ 30 window columns.
            unroll: self.unroll && num_disp <= UNROLL_MAX && self.swar && swar_fits(radius),
            ..self
        }
    }
}

/// Shader source: shaders/sad.wgsl with the match kernel generated for `radius`,
/// `num_disp`, texture sums and right view on or off (see [`match_kernel`]), in the default
/// shape.
pub fn source(radius: u32, num_disp: u32, tex: bool, lr: bool) -> String {
    source_variant(radius, num_disp, tex, lr, MatchVariant::DEFAULT)
}

/// As [`source`], in the shape `v`.
pub fn source_variant(radius: u32, num_disp: u32, tex: bool, lr: bool, v: MatchVariant) -> String {
    let m = match_kernel(v.run(num_disp), radius, num_disp, tex, lr, v);
    super::template::fill("sad.wgsl", super::SAD_WGSL, &[("match", &m)])
}

/// One unrolled line per item, at the indentation of the template's loop bodies.
fn lines(items: impl IntoIterator<Item = String>, indent: usize) -> String {
    let pad = " ".repeat(indent);
    items.into_iter().map(|l| format!("{pad}{l}\n")).collect()
}

/// `p0 + p1 + … + p{b-1}`: the first horizontal block sum.
fn block_sum(p: &str, b: u32) -> String {
    (0..b)
        .map(|c| format!("{p}{c}"))
        .collect::<Vec<_>>()
        .join(" + ")
}

/// Loads of the `nc` window columns of the entering row (and the leaving row).
fn window_loads(nc: u32, tex: bool, streaming: bool) -> String {
    let mut v = Vec::new();
    for c in 0..nc {
        v.push(format!("let ln{c} = pre_at(0u, xs - R + {c}, e);"));
        v.push(format!(
            "var rn{c} = pre_at(1u, xs - R + {c} - P.min_disp, e);"
        ));
        if streaming {
            v.push(format!("let lo{c} = pre_at(0u, xs - R + {c}, eo);"));
            v.push(format!(
                "var ro{c} = pre_at(1u, xs - R + {c} - P.min_disp, eo);"
            ));
        }
        if tex {
            v.push(format!("let tn{c} = pre_at(2u, xs - R + {c}, e);"));
            if streaming {
                v.push(format!("let to{c} = pre_at(2u, xs - R + {c}, eo);"));
            }
        }
    }
    lines(v, 8)
}

/// Texture box sums `tb{i}`: a horizontal running sum over the window columns.
fn texture_sums(s: u32, b: u32, tex: bool, streaming: bool) -> String {
    if !tex {
        return String::new();
    }
    let mut v = vec![format!("var th = {};", block_sum("tn", b))];
    if streaming {
        v.push(format!("var tho = {};", block_sum("to", b)));
    }
    for i in 0..s {
        if i > 0 {
            v.push(format!("th = th + tn{} - tn{};", i + b - 1, i - 1));
            if streaming {
                v.push(format!("tho = tho + to{} - to{};", i + b - 1, i - 1));
            }
        }
        v.push(if streaming {
            format!("tb{i} = tb{i} + th - select(0u, tho, has_old);")
        } else {
            format!("tb{i} = tb{i} + th;")
        });
    }
    lines(v, 8)
}

/// The per-column state of the streaming minimum (and the right view's window).
fn min_vars(s: u32, lr: bool) -> String {
    let mut v = Vec::new();
    for i in 0..s {
        if lr {
            v.push(format!("var rb{i} = INF;"));
        }
        v.push(format!(
            "var c1_{i} = INF; var k1_{i} = 0u; var c2_{i} = INF; var cm{i} = INF; \
             var cp{i} = INF; var lag{i} = INF; var p1_{i} = INF; var p2_{i} = INF;"
        ));
    }
    lines(v, 8)
}

/// The streaming-minimum update of output column `i` for the box sum `val` at disparity
/// index `k` (an expression), disparity `d` (exact: c2 = min over k ∉ [k1 − 1, k1 + 1]),
/// and the right view's minimum of column `i`. `sf` keeps the names of a second disparity
/// in the same block apart.
fn min_update(i: u32, lr: bool, cheap: bool, sf: &str, k: &str, d: &str, val: &str) -> Vec<String> {
    let (c, nb, adj, xd) = (
        format!("c{i}{sf}"),
        format!("nb{i}{sf}"),
        format!("adj{i}{sf}"),
        format!("xd{i}{sf}"),
    );
    let mut v = vec![
        format!("let {xd} = xs + {i} - {d};"),
        if cheap {
            // bw{i} = w, or 0 past the image's last column: one unsigned compare.
            format!("let {c} = select({val}, INF, u32({xd}) >= bw{i});")
        } else {
            format!("let {c} = select({val}, INF, {xd} < 0 || {xd} >= w || xs + {i} >= w);")
        },
        format!("lag{i} = min(lag{i}, p2_{i});"),
        format!("let {nb} = {c} < c1_{i};"),
        format!("let {adj} = {k} == k1_{i} + 1u;"),
        format!("c2_{i} = select(select(min(c2_{i}, {c}), c2_{i}, {adj}), lag{i}, {nb});"),
        format!("cp{i} = select(select(cp{i}, {c}, {adj}), INF, {nb});"),
        format!("cm{i} = select(cm{i}, p1_{i}, {nb});"),
        format!("k1_{i} = select(k1_{i}, {k}, {nb});"),
        format!("c1_{i} = select(c1_{i}, {c}, {nb});"),
        format!("p2_{i} = p1_{i}; p1_{i} = {c};"),
    ];
    if lr {
        // rb_i <-> right pixel xs + i - d.
        v.push(if cheap {
            // An excluded cost gives a key ≥ KEY_LIMIT, which emit_right skips.
            format!("rb{i} = min(rb{i}, ({c} << 8u) | {k});")
        } else {
            format!("rb{i} = min(rb{i}, select(({c} << 8u) | {k}, INF, {c} == INF));")
        });
    }
    v
}

/// Right view after disparity `d`: the last column's window minimum is complete for right
/// pixel xs + S − 1 − d; the others shift.
fn right_emit(s: u32, lr: bool, d: &str, emit: &str) -> Vec<String> {
    if !lr {
        return Vec::new();
    }
    let mut v = vec![format!("{emit}(xs + {} - {d}, y, rb{});", s - 1, s - 1)];
    v.extend((1..s).rev().map(|i| format!("rb{i} = rb{};", i - 1)));
    v.push("rb0 = INF;".into());
    v
}

/// The generator of one match kernel (see [`match_kernel`]).
struct Gen {
    s: u32,
    nd: u32,
    nc: u32,
    b: u32,
    lr: bool,
    v: MatchVariant,
}

impl Gen {
    /// The right view's merge: `emit_right_guarded` (a load before the atomic) where the
    /// disparity loop is not unrolled, else `emit_right` (see shaders/sad.wgsl).
    fn emit(&self) -> &'static str {
        if self.v.unroll {
            "emit_right"
        } else {
            "emit_right_guarded"
        }
    }

    /// Words of `bx` per output column.
    fn nw(&self) -> u32 {
        if self.v.swar {
            self.nd.div_ceil(2)
        } else {
            self.nd
        }
    }

    /// `bx` index of output column `i` at the current disparity (`k` constant when
    /// unrolled).
    fn bx_at(&self, i: u32, k: Option<u32>) -> String {
        match (k, self.v.swar) {
            (Some(k), true) => format!("bo + {}u", i * self.nw() + k / 2),
            (Some(k), false) => format!("bo + {}u", i * self.nw() + k),
            (None, true) => format!("bo + {i}u * NW + (k >> 1u)"),
            (None, false) => format!("bo + {i}u * NW + k"),
        }
    }

    /// The window differences of one row (`l`/`r`: left and right window names, `x`: the
    /// right pixel one step beyond the window for SWAR's second disparity) into `a{c}`,
    /// and their running horizontal sums, pushed as `h` (one per output column, named
    /// `{h}{i}`).
    fn row_sums(&self, v: &mut Vec<String>, l: &str, r: &str, a: &str, h: &str) {
        for c in 0..self.nc {
            let lo = format!("absd({l}{c}, {r}{c})");
            if self.v.swar {
                let prev = if c == 0 {
                    format!("{r}x")
                } else {
                    format!("{r}{}", c - 1)
                };
                v.push(format!(
                    "let {a}{c} = {lo} | (absd({l}{c}, {prev}) << 16u);"
                ));
            } else {
                v.push(format!("let {a}{c} = {lo};"));
            }
        }
        v.push(format!("var {h} = {};", block_sum(a, self.b)));
        for i in 0..self.s {
            if i > 0 {
                v.push(format!("{h} = {h} + {a}{} - {a}{};", i + self.b - 1, i - 1));
            }
            v.push(format!("let {h}{i} = {h};"));
        }
    }

    /// The body for one disparity (or, SWAR, one pair) of the fill (`streaming` false) or
    /// streaming phase; `k` is constant when unrolled.
    fn step(&self, streaming: bool, k: Option<u32>) -> Vec<String> {
        let mut v = Vec::new();
        let sw = self.v.swar;
        if sw {
            v.push("let rnx = pre_at(1u, xs - R - d - 1, e);".into());
            if streaming {
                v.push("let rox = pre_at(1u, xs - R - d - 1, eo);".into());
            }
        }
        self.row_sums(&mut v, "ln", "rn", "an", "hn");
        if streaming {
            self.row_sums(&mut v, "lo", "ro", "ao", "ho");
        }
        for i in 0..self.s {
            let at = self.bx_at(i, k);
            if !streaming {
                v.push(format!("bx[{at}] += hn{i};"));
                continue;
            }
            v.push(format!(
                "let v{i} = bx[{at}] + hn{i} - select(0u, ho{i}, has_old);"
            ));
            v.push(format!("bx[{at}] = v{i};"));
        }
        if streaming {
            let lo_mask = if sw { " & 0xffffu" } else { "" };
            for i in 0..self.s {
                v.push(format!("let u{i} = v{i}{lo_mask};"));
                v.extend(min_update(
                    i,
                    self.lr,
                    self.v.cheap,
                    "",
                    "k",
                    "d",
                    &format!("u{i}"),
                ));
            }
            v.extend(right_emit(self.s, self.lr, "d", self.emit()));
            // SWAR: the second disparity of the pair, when it is searched.
            let second = match k {
                Some(k) => (k + 1 < self.nd).then(|| (String::new(), String::new())),
                None => Some(("if k + 1u < nd {".to_string(), "}".to_string())),
            };
            if let (true, Some((open, close))) = (sw, second) {
                if !open.is_empty() {
                    v.push(open);
                }
                for i in 0..self.s {
                    v.push(format!("let u{i}h = v{i} >> 16u;"));
                    v.extend(min_update(
                        i,
                        self.lr,
                        self.v.cheap,
                        "h",
                        "(k + 1u)",
                        "(d + 1)",
                        &format!("u{i}h"),
                    ));
                }
                v.extend(right_emit(self.s, self.lr, "(d + 1)", self.emit()));
                if !close.is_empty() {
                    v.push(close);
                }
            }
        }
        // The right windows slide for the next step (not after the last unrolled one).
        let last = k.is_some_and(|k| k + if sw { 2 } else { 1 } >= self.nd);
        if !last {
            let step = if sw { 2 } else { 1 };
            for c in (step..self.nc).rev() {
                v.push(format!("rn{c} = rn{};", c - step));
                if streaming {
                    v.push(format!("ro{c} = ro{};", c - step));
                }
            }
            if sw {
                v.push("rn1 = rnx;".into());
                if streaming {
                    v.push("ro1 = rox;".into());
                }
            }
            v.push(format!("rn0 = pre_at(1u, xs - R - d - {step}, e);"));
            if streaming {
                v.push(format!("ro0 = pre_at(1u, xs - R - d - {step}, eo);"));
            }
        }
        v
    }

    /// The disparity loop of the fill or streaming phase: a loop, or unrolled.
    fn kloop(&self, streaming: bool) -> String {
        let ks = if self.v.swar { 2 } else { 1 };
        let mut out = String::new();
        if self.v.unroll {
            for k in (0..self.nd).step_by(ks as usize) {
                out.push_str(&lines(
                    [format!("{{ let k = {k}u; let d = P.min_disp + {k};")],
                    8,
                ));
                out.push_str(&lines(self.step(streaming, Some(k)), 12));
                out.push_str(&lines(["}".to_string()], 8));
            }
        } else {
            out.push_str(&lines(
                [
                    format!("for (var k = 0u; k < nd; k += {ks}u) {{"),
                    "    let d = P.min_disp + i32(k);".into(),
                ],
                8,
            ));
            out.push_str(&lines(self.step(streaming, None), 12));
            out.push_str(&lines(["}".to_string()], 8));
        }
        out
    }
}

/// The left view of every output column of row y; the right view's remaining minima.
fn finish_row(s: u32, tex: bool, lr: bool, emit: &str) -> String {
    let mut v = Vec::new();
    for i in 0..s {
        let t = if tex { format!("tb{i}") } else { "0u".into() };
        v.push(format!(
            "finish(xs + {i}, y, c1_{i}, k1_{i}, c2_{i}, cm{i}, cp{i}, {t});"
        ));
        if lr && i > 0 {
            v.push(format!("{emit}(xs + {i} - dend, y, rb{i});"));
        }
    }
    lines(v, 8)
}

/// Generates the `sad_match` kernel for runs of `s` columns, block radius `r`, `nd`
/// disparities, with or without the texture sums (`tex`) and the right view (`lr`), in
/// the shape `v` (made [`MatchVariant::effective`] here): fills the holes of
/// shaders/sad_match.wgsl (the loop structure and the algorithm are described there) with
/// the unrolled column lists and the disparity loops.
pub fn match_kernel(s: u32, r: u32, nd: u32, tex: bool, lr: bool, v: MatchVariant) -> String {
    let v = v.effective(r, nd);
    let nc = s + 2 * r;
    let b = 2 * r + 1;
    let g = Gen {
        s,
        nd,
        nc,
        b,
        lr,
        v,
    };
    let nw = g.nw();
    let absd = if v.maxmin {
        "fn absd(a: u32, b: u32) -> u32 { return max(a, b) - min(a, b); }"
    } else {
        "fn absd(a: u32, b: u32) -> u32 { return select(b - a, a - b, a > b); }"
    };
    let (shared, private, base, clear) = if v.private_bx {
        (
            String::new(),
            "    var bx: array<u32, S * NW>;".to_string(),
            "    let bo = 0u;".to_string(),
            String::new(),
        )
    } else {
        (
            "var<workgroup> bx: array<u32, 8u * S * NW>;".to_string(),
            String::new(),
            "    let bo = lane * S * NW;".to_string(),
            "    for (var q = 0u; q < S * NW; q++) { bx[bo + q] = 0u; }".to_string(),
        )
    };
    let fills = [
        (
            "variant",
            format!(
                "// generated: S = {s} columns per run, R = {r}, ND = {nd}, texture = {tex}, \
                 lr = {lr}, shape = {}",
                v.name()
            ),
        ),
        ("s", format!("const S: u32 = {s}u;")),
        ("nd", format!("const ND: u32 = {nd}u;")),
        ("nw", format!("const NW: u32 = {nw}u;")),
        ("r", format!("const R: i32 = {r};")),
        ("b", format!("const B: i32 = {b};")),
        ("absd", absd.to_string()),
        ("bx_shared", shared),
        ("bx_private", private),
        ("bx_base", base),
        ("bx_clear", clear),
        ("tb_vars", {
            let mut t = lines((0..s).map(|i| format!("var tb{i} = 0u;")), 4);
            if v.cheap {
                t += &lines(
                    (0..s).map(|i| format!("let bw{i} = select(u32(w), 0u, xs + {i} >= w);")),
                    4,
                );
            }
            t
        }),
        ("fill_loads", window_loads(nc, tex, false)),
        ("fill_texture", texture_sums(s, b, tex, false)),
        ("fill_kloop", g.kloop(false)),
        ("loads", window_loads(nc, tex, true)),
        ("texture", texture_sums(s, b, tex, true)),
        ("min_vars", min_vars(s, lr)),
        ("kloop", g.kloop(true)),
        ("finish", finish_row(s, tex, lr, g.emit())),
    ];
    let refs: Vec<(&str, &str)> = fills.iter().map(|(n, t)| (*n, t.as_str())).collect();
    super::template::fill("sad_match.wgsl", SAD_MATCH_WGSL, &refs)
}

/// Tile width of the CPU twin's cost tile for `num_disp` disparities within `wg_bytes`
/// (tw × (num_disp + 1) u32). Results do not depend on it.
pub fn tile_width(num_disp: u32, wg_bytes: u32) -> Result<u32, GpuError> {
    let nd1 = num_disp + 1;
    let fit = (wg_bytes.min(WG_BUDGET) / 4) / nd1;
    let tw = (fit / 8 * 8).min(64);
    if tw < 8 {
        return Err(GpuError::Limit {
            what: format!("SAD cost tile for {num_disp} disparities (8 columns)"),
            needed: 8 * nd1 as u64 * 4,
            limit_name: "max_compute_workgroup_storage_size",
            limit: wg_bytes as u64,
        });
    }
    Ok(tw)
}

/// Workgroup memory of the match kernel for `num_disp` disparities in the default shape
/// (bytes): see [`workgroup_bytes_variant`].
pub fn workgroup_bytes(num_disp: u32) -> u32 {
    workgroup_bytes_variant(num_disp, MatchVariant::DEFAULT)
}

/// Workgroup memory of the match kernel in the shape `v` (bytes): the vertical box sums of
/// 8 invocations × run width × words per column when they live there, else none.
pub fn workgroup_bytes_variant(num_disp: u32, v: MatchVariant) -> u32 {
    if v.private_bx {
        return 0;
    }
    let words = if v.swar {
        num_disp.div_ceil(2)
    } else {
        num_disp
    };
    8 * v.run(num_disp) * words * 4
}

/// Checks a frame against the device limits (storage binding size, workgroup memory,
/// dispatch size) for the default shape and returns the run width.
pub fn plan(info: &GpuInfo, width: usize, height: usize, num_disp: u32) -> Result<u32, GpuError> {
    plan_variant(info, width, height, num_disp, MatchVariant::DEFAULT)
}

/// As [`plan`], for the shape `v` (its run width). SWAR's word count is the worst case
/// (no SWAR): the block size is not known here.
pub fn plan_variant(
    info: &GpuInfo,
    width: usize,
    height: usize,
    num_disp: u32,
    v: MatchVariant,
) -> Result<u32, GpuError> {
    let wg = workgroup_bytes_variant(num_disp, MatchVariant { swar: false, ..v });
    if wg > info.max_compute_workgroup_storage_size {
        return Err(GpuError::Limit {
            what: format!("SAD box sums for {num_disp} disparities"),
            needed: wg as u64,
            limit_name: "max_compute_workgroup_storage_size",
            limit: info.max_compute_workgroup_storage_size as u64,
        });
    }
    let px = (width * height) as u64 * 4;
    let planes = (stride_words(width) * height) as u64 * 4 * 3;
    for (what, bytes) in [("SAD per-pixel buffer", px), ("SAD image planes", planes)] {
        if bytes > info.max_storage_buffer_binding_size {
            return Err(GpuError::Limit {
                what: format!("{what} for a {width}x{height} frame"),
                needed: bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: info.max_storage_buffer_binding_size,
            });
        }
    }
    let s = v.run(num_disp) as u64;
    let gx = (width as u64).div_ceil(s).div_ceil(8);
    let gy = (height as u64).div_ceil(16);
    let lim = info.max_compute_workgroups_per_dimension as u64;
    if gx > lim || gy > lim || (width as u64).div_ceil(256) > lim {
        return Err(GpuError::Limit {
            what: format!("SAD dispatch for a {width}x{height} frame"),
            needed: gx.max(gy),
            limit_name: "max_compute_workgroups_per_dimension",
            limit: lim,
        });
    }
    Ok(s as u32)
}

#[allow(dead_code)] // `pre`, `dint`: device-only scratch kept alive by the bind group
struct Buffers {
    width: usize,
    height: usize,
    params: wgpu::Buffer,
    src: wgpu::Buffer,
    pre: wgpu::Buffer,
    disp: wgpu::Buffer,
    conf: wgpu::Buffer,
    dint: wgpu::Buffer,
    rbest: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// The GPU SAD matcher: scratch only (buffers, pipelines through the [`Gpu`] cache, a
/// read-back ring).
///
/// Blocking use: [`GpuSad::run`]. Recording into a caller's encoder: [`GpuSad::upload`]
/// (or write the source planes yourself, e.g. by rectification), [`GpuSad::record`], then
/// read [`GpuSad::frame`]'s `disp` / `conf` buffers after your submit.
pub struct GpuSad {
    gpu: Arc<Gpu>,
    layout: Arc<crate::gpu::context::KernelLayout>,
    bufs: Option<Buffers>,
    packed: Vec<u32>,
    ring: ReadbackRing,
    variant: MatchVariant,
}

/// What the matcher reads back: disparities (f32, +inf = invalid) and confidences.
pub struct SadOutput {
    /// Disparity per pixel, row-major (px; `f32::INFINITY` = invalid).
    pub disp: Vec<f32>,
    /// Confidence per pixel, row-major (0..=1; 0 where invalid), as the CPU twin's
    /// `MatchOut::conf`.
    pub conf: Vec<f32>,
    /// The packed left source plane (rows of `stride_words(width)` words), when asked for
    /// ([`GpuSad::run_with_left`]): after a rectification pass, the rectified left view.
    pub left: Option<Vec<u32>>,
}

/// The matcher's frame buffers on the device (valid after [`GpuSad::record`] has run).
#[derive(Clone, Copy, Debug)]
pub struct SadFrame<'a> {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// u32 words per packed row of `src`.
    pub stride: usize,
    /// Packed 8-bit input planes: left at word 0, right at word `stride · height`.
    pub src: &'a wgpu::Buffer,
    /// f32 disparity per pixel, row-major (`f32::INFINITY` bits = invalid).
    pub disp: &'a wgpu::Buffer,
    /// f32 confidence per pixel.
    pub conf: &'a wgpu::Buffer,
    /// The prefilter's packed 8-bit planes (rows of `stride` words, planes of
    /// `stride · height` words): matched left, matched right, texture
    /// ([`crate::cpu::sad::prefilter`] is its CPU twin).
    pub pre: &'a wgpu::Buffer,
}

impl GpuSad {
    /// A matcher on `gpu`; buffers are allocated on the first frame, the match kernel's
    /// shape comes from [`MatchVariant::from_env`].
    pub fn new(gpu: Arc<Gpu>) -> Self {
        use wgpu::BufferBindingType as B;
        let rw = B::Storage { read_only: false };
        let layout = gpu.buffer_layout(
            "vigil.sad.layout",
            &[
                B::Uniform,
                B::Storage { read_only: true },
                rw,
                rw,
                rw,
                rw,
                rw,
            ],
        );
        Self {
            ring: ReadbackRing::new(gpu.clone(), "vigil.sad"),
            gpu,
            layout,
            bufs: None,
            packed: Vec::new(),
            variant: MatchVariant::from_env(),
        }
    }

    /// The shape of the match kernel ([`MatchVariant::from_env`] at first; outputs do not
    /// depend on it).
    pub fn variant(&self) -> MatchVariant {
        self.variant
    }

    /// Uses the shape `v` for the next frames (same-binary speed comparisons).
    pub fn set_variant(&mut self, v: MatchVariant) {
        self.variant = v;
    }

    /// The GPU this matcher runs on.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The packed left/right input planes (rectification writes here).
    pub fn src_buffer(&mut self, width: usize, height: usize) -> Result<&wgpu::Buffer, GpuError> {
        self.ensure_buffers(width, height)?;
        Ok(&self.bufs.as_ref().expect("ensured").src)
    }

    /// The frame buffers of the last size used, if any.
    pub fn frame(&self) -> Option<SadFrame<'_>> {
        self.bufs.as_ref().map(|b| SadFrame {
            width: b.width,
            height: b.height,
            stride: stride_words(b.width),
            src: &b.src,
            disp: &b.disp,
            conf: &b.conf,
            pre: &b.pre,
        })
    }

    fn ensure_buffers(&mut self, width: usize, height: usize) -> Result<(), GpuError> {
        if let Some(b) = &self.bufs {
            if b.width == width && b.height == height {
                return Ok(());
            }
        }
        let plane = (stride_words(width) * height) as u64 * 4;
        let px = (width * height) as u64 * 4;
        self.gpu.check_binding("SAD image planes", plane * 3)?;
        self.gpu.check_binding("SAD per-pixel buffer", px)?;
        let g = &self.gpu;
        let mk = |label: &str, size: u64, usage: wgpu::BufferUsages| g.buffer(label, size, usage);
        use wgpu::BufferUsages as U;
        let st = U::STORAGE | U::COPY_DST | U::COPY_SRC;
        let params = mk("vigil.sad.params", 80, U::UNIFORM | U::COPY_DST);
        let src = mk("vigil.sad.src", plane * 2, st);
        let pre = mk("vigil.sad.pre", plane * 3, st);
        let disp = mk("vigil.sad.disp", px, st);
        let conf = mk("vigil.sad.conf", px, st);
        let dint = mk("vigil.sad.dint", px, st);
        let rbest = mk("vigil.sad.rbest", px, st);
        let bind = g.bind_buffers(
            "vigil.sad.bind",
            &self.layout,
            &[&params, &src, &pre, &disp, &conf, &dint, &rbest],
        );
        self.bufs = Some(Buffers {
            width,
            height,
            params,
            src,
            pre,
            disp,
            conf,
            dint,
            rbest,
            bind,
        });
        Ok(())
    }

    /// Queues the pair (same size) for upload into the source planes; it lands with the
    /// next submit on this queue.
    pub fn upload(
        &mut self,
        left: &crate::image::Gray8,
        right: &crate::image::Gray8,
    ) -> Result<(), GpuError> {
        let (w, h) = (left.width, left.height);
        if (right.width, right.height) != (w, h) {
            return Err(GpuError::Param {
                field: "right",
                reason: format!(
                    "{}x{} right image for a {w}x{h} left image",
                    right.width, right.height
                ),
            });
        }
        self.ensure_buffers(w, h)?;
        let plane = (stride_words(w) * h * 4) as u64;
        let b = self.bufs.as_ref().expect("ensured");
        pack_rows(w, h, &left.data, &mut self.packed);
        self.gpu
            .queue
            .write_buffer(&b.src, 0, bytemuck::cast_slice(&self.packed));
        pack_rows(w, h, &right.data, &mut self.packed);
        self.gpu
            .queue
            .write_buffer(&b.src, plane, bytemuck::cast_slice(&self.packed));
        Ok(())
    }

    /// Uploads the pair (already checked: same size, valid parameters) and matches: one
    /// submit, one read-back.
    pub fn run(
        &mut self,
        left: &crate::image::Gray8,
        right: &crate::image::Gray8,
        u: &SadUniform,
    ) -> Result<SadOutput, GpuError> {
        self.upload(left, right)?;
        self.run_with(left.width, left.height, u, |_enc| {})
    }

    /// Matches what is in the source planes after `record` has added its passes (e.g. the
    /// rectification) to the command encoder: one submit, one read-back.
    pub fn run_with(
        &mut self,
        w: usize,
        h: usize,
        u: &SadUniform,
        record: impl FnOnce(&mut wgpu::CommandEncoder),
    ) -> Result<SadOutput, GpuError> {
        self.run_with_left(w, h, u, false, record)
    }

    /// As [`Self::run_with`], also reading back the left source plane when `left` (in the
    /// same read-back).
    pub fn run_with_left(
        &mut self,
        w: usize,
        h: usize,
        u: &SadUniform,
        left: bool,
        record: impl FnOnce(&mut wgpu::CommandEncoder),
    ) -> Result<SadOutput, GpuError> {
        let mut enc = self.gpu.encoder("vigil.sad");
        record(&mut enc);
        self.record(&mut enc, w, h, u, None)?;
        let b = self.bufs.as_ref().expect("recorded");
        let px = (w * h * 4) as u64;
        let plane = if left {
            (stride_words(w) * h * 4) as u64
        } else {
            0
        };
        let regions = [(&b.disp, 0, px), (&b.conf, 0, px), (&b.src, 0, plane)];
        let t = self.ring.stage(&mut enc, &regions)?;
        let idx = self.gpu.submit(enc.finish());
        self.ring.map(&t, idx);
        // Decoded straight from the mapped staging buffer: each byte is copied once.
        self.ring.read_with(t, |out| SadOutput {
            disp: to_vec_of(out[0]),
            conf: to_vec_of(out[1]),
            left: left.then(|| to_vec_of(out[2])),
        })
    }

    /// Records the matcher's passes (prefilter, match, left/right check) for a `w × h`
    /// frame into `enc`, reading the source planes ([`Self::upload`], or written by an
    /// earlier pass in `enc`) and writing [`Self::frame`]'s `disp` and `conf`. The
    /// parameter block is queued with `queue.write_buffer` (it lands with the next submit).
    /// With a `timer`, each pass is timed.
    pub fn record(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        w: usize,
        h: usize,
        u: &SadUniform,
        mut timer: Option<&mut PassTimer>,
    ) -> Result<(), GpuError> {
        let v = self.variant.effective(u.radius, u.num_disp);
        let tw = plan_variant(&self.gpu.info, w, h, u.num_disp, v)?; // run width
        if (u.width as usize, u.height as usize) != (w, h) {
            return Err(GpuError::Param {
                field: "SadUniform",
                reason: format!("made for {}x{}, used for {w}x{h}", u.width, u.height),
            });
        }
        self.ensure_buffers(w, h)?;
        let (r, nd) = (u.radius, u.num_disp);
        debug_assert_eq!(tw, v.run(nd));
        let (tex, lr) = (u.texture > 0, u.lr_tol >= 0);
        let key = format!(
            "vigil.sad.r{r}.nd{nd}.t{}.lr{}.{}",
            tex as u8,
            lr as u8,
            v.name()
        );
        let lay = Some(&self.layout.pipeline);
        let pre_p = self
            .gpu
            .pipeline_with_layout("vigil.sad", "sad_prefilter", lay, || {
                source(1, 1, false, false)
            });
        let chk_p = self
            .gpu
            .pipeline_with_layout("vigil.sad", "sad_check", lay, || source(1, 1, false, false));
        let mat_p = self
            .gpu
            .pipeline_with_layout(&key, "sad_match", lay, || source_variant(r, nd, tex, lr, v));
        let fill_p = (u.fill_gap > 0).then(|| {
            self.gpu
                .pipeline_with_layout("vigil.sad", "sad_fill", lay, || source(1, 1, false, false))
        });
        let b = self.bufs.as_ref().expect("ensured");
        self.gpu
            .queue
            .write_buffer(&b.params, 0, bytemuck::bytes_of(u));
        if lr {
            enc.clear_buffer(&b.rbest, 0, None);
        }
        let mut dispatch = |enc: &mut wgpu::CommandEncoder,
                            name: &'static str,
                            p: &wgpu::ComputePipeline,
                            gx: u32,
                            gy: u32| {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(name),
                timestamp_writes: pass_writes(&mut timer, name),
            });
            pass.set_pipeline(p);
            pass.set_bind_group(0, &b.bind, &[]);
            pass.dispatch_workgroups(gx, gy, 1);
        };
        let gx = (stride_words(w) as u32).div_ceil(64);
        dispatch(enc, "vigil.sad.prefilter", &pre_p, gx, h as u32);
        dispatch(
            enc,
            "vigil.sad.match",
            &mat_p,
            (w as u32).div_ceil(v.run(nd)).div_ceil(8),
            (h as u32).div_ceil(u.strip_h),
        );
        if lr {
            dispatch(
                enc,
                "vigil.sad.check",
                &chk_p,
                (w as u32).div_ceil(64),
                h as u32,
            );
        }
        if let Some(p) = &fill_p {
            dispatch(enc, "vigil.sad.fill", p, (h as u32).div_ceil(64), 1);
        }
        Ok(())
    }
}
