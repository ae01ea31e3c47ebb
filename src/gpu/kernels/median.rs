//! `vigil.median`: generates shaders/median.wgsl for a window size from the selection
//! ([`crate::cpu::median`]: a shared min/max word program, or the radix select), so the
//! GPU and CPU run the same comparisons.

use crate::cpu::median::{selection, Selection, MEDIAN_ROWS};
use std::fmt::Write;

// median.wgsl returns the MEDIAN_ROWS words of an invocation as a vec2.
const _: () = assert!(MEDIAN_ROWS == 2);

/// u32 words per padded window row for window `k` (4 outputs share K+3 columns).
pub(crate) fn window_words(k: u32) -> u32 {
    (k + 3).div_ceil(4)
}

/// WGSL source of the median kernel for window `k` (odd, 1..=15), common part included.
pub fn source(k: u32) -> String {
    super::with_common(&median_part(k))
}

/// The fused median + histogram pass for window `k`: histogram.wgsl's `histogram` entry
/// (same dispatch, same bins) with each word computed by `median_word`, stored to `filt`
/// and counted, so the filtered image is not read back from memory. Entry points:
/// `histogram` (the fused pass), `levels`, `median`.
pub(crate) fn fused_source(k: u32) -> String {
    let hist = super::template::fill(
        "histogram.wgsl",
        super::HISTOGRAM_WGSL,
        &[
            ("step", "const ROWS_PER_STEP: u32 = 2u;"),
            (
                "words",
                "            let words = median_words(y * P.src_stride + wx);\n            filt[y * P.stride + wx] = words.x;\n            if y + 1u < y1 {\n                filt[(y + 1u) * P.stride + wx] = words.y;\n            }",
            ),
        ],
    );
    super::with_common(&format!("{}\n{hist}", median_part(k)))
}

/// median.wgsl with its holes filled for window `k` (common part not included).
fn median_part(k: u32) -> String {
    let ku = k as usize;
    let wc = ku + 3;
    let nw = window_words(k) as usize;
    let mut c = String::new();
    let rows = MEDIAN_ROWS;
    // Loads: words of each padded row of the K+rows−1, then the K+3 bytes of the row.
    for r in 0..ku + rows - 1 {
        for j in 0..nw {
            let _ = writeln!(
                c,
                "    let w{r}_{j} = src[base + {}u * P.src_stride + {j}u];",
                r
            );
        }
        for x in 0..wc {
            let _ = writeln!(
                c,
                "    let b{r}_{x} = (w{r}_{} >> {}u) & 0xffu;",
                x / 4,
                (x % 4) * 8
            );
        }
    }
    match selection(k) {
        Selection::Program(prog) => {
            // One `let` per step; register i < (K+rows−1)·(K+3) is byte b{row}_{column}.
            let n_in = prog.inputs();
            let name = |r: u32| {
                let r = r as usize;
                if r < n_in {
                    format!("b{}_{}", r / wc, r % wc)
                } else {
                    format!("s{}", r - n_in)
                }
            };
            for (i, op) in prog.ops.iter().enumerate() {
                let f = if op.max { "max" } else { "min" };
                let _ = writeln!(c, "    let s{i} = {f}({}, {});", name(op.a), name(op.b));
            }
            for (o, &reg) in prog.out.iter().enumerate() {
                let _ = writeln!(
                    c,
                    "    out.{} |= {} << {}u;",
                    ["x", "y"][o / 4],
                    name(reg),
                    (o % 4) * 8
                );
            }
        }
        Selection::Radix => {
            let mid = ku * ku / 2;
            for o in 0..4 * rows {
                let (row, p) = (o / 4, o % 4);
                // v[i] for output row `row`, pixel p = byte (row + i / K, column i % K + p).
                let cur: Vec<String> = (0..ku * ku)
                    .map(|i| format!("b{}_{}", row + i / ku, i % ku + p))
                    .collect();
                let p = o;
                let _ = writeln!(c, "    var pre{p} = 0u;");
                for bit in (0..8).rev() {
                    let _ = writeln!(c, "    {{\n        let cand = pre{p} | {}u;", 1u32 << bit);
                    let terms: Vec<String> =
                        cur.iter().map(|v| format!("u32({v} < cand)")).collect();
                    for (ci, chunk) in terms.chunks(16).enumerate() {
                        let _ = writeln!(c, "        let c{ci} = {};", chunk.join(" + "));
                    }
                    let sum: Vec<String> = (0..terms.len().div_ceil(16))
                        .map(|ci| format!("c{ci}"))
                        .collect();
                    let _ = writeln!(
                        c,
                        "        if {} <= {mid}u {{ pre{p} = cand; }}\n    }}",
                        sum.join(" + ")
                    );
                }
                let _ = writeln!(
                    c,
                    "    out.{} |= pre{p} << {}u;",
                    ["x", "y"][row],
                    (o % 4) * 8
                );
            }
        }
    }
    super::template::fill(
        "median.wgsl",
        super::MEDIAN_WGSL,
        &[("k", &format!("const K: u32 = {k}u;")), ("body", &c)],
    )
}
