//! CPU twin of shaders/median.wgsl, and the selection table both run.

use crate::image::Gray8;

/// One step of a [`WordProgram`]: register `inputs + i` (step `i`) is the minimum (`max`
/// false) or the maximum of the two earlier registers `a` and `b`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Op {
    /// Whether the step keeps the maximum (else the minimum).
    pub max: bool,
    /// First operand register.
    pub a: u32,
    /// Second operand register.
    pub b: u32,
}

/// The straight-line min/max program of [`MEDIAN_ROWS`] output words, one above the other:
/// from their (K+rows−1)×(K+3) window (register `row · (K+3) + column`), the medians of
/// the 4 pixels of each (output row `r`, pixel `p` reads window rows `r … r+K−1`, columns
/// `p … p+K−1`; output `4r + p`). Both the GPU kernel (one `let` per step) and the CPU
/// twin run it.
///
/// How it is built (`word_program`): the K−rows+1 window rows every output row reads are
/// sorted once per column and shared, each output row's column is that list merged with
/// its own rows; every column is shared by the 4 pixels; columns are merged (Batcher's
/// odd–even merge) in pairs starting at odd columns, pairs into the blocks the pixels
/// share, and each pixel's block with its last column; every merged list is cut to the ranks that can still be the median (forgetful
/// selection: an element of a sorted list of `m` window values at index `i` has window
/// rank in `[i, i + N − m]`, so ranks wholly below or above the median are dropped and the
/// target rank moves down by the number dropped below); equal steps are computed once
/// and steps no output reads are removed. 5×5, one row: 334 steps per word, against 808
/// for four pruned 25-input Batcher networks (3×3: 80 vs 160; 7×7: 788 vs 2,360; 9×9:
/// 1,524 vs 5,296); two rows: 588 steps per two words.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct WordProgram {
    /// Window side K.
    pub k: usize,
    /// Output words (rows) per program.
    pub rows: usize,
    /// The steps, in order.
    pub ops: Vec<Op>,
    /// The registers holding the medians, output `4 · row + pixel`.
    pub out: Vec<u32>,
}

impl WordProgram {
    /// Number of input registers (the (K+rows−1)×(K+3) window).
    pub fn inputs(&self) -> usize {
        (self.k + self.rows - 1) * (self.k + 3)
    }

    /// Runs the program on `regs` (the window in its first `inputs()` entries; resized to
    /// hold every step) and writes the `4 · rows` medians into `out`.
    #[inline]
    pub fn run(&self, regs: &mut Vec<u32>, out: &mut [u32]) {
        let n = self.inputs();
        regs.truncate(n);
        for op in &self.ops {
            let (x, y) = (regs[op.a as usize], regs[op.b as usize]);
            regs.push(if op.max { x.max(y) } else { x.min(y) });
        }
        for (o, &r) in out.iter_mut().zip(&self.out) {
            *o = regs[r as usize];
        }
    }
}

/// Output words (rows) per median invocation, GPU and CPU twin alike.
pub(crate) const MEDIAN_ROWS: usize = 2;

/// How the medians of a word's K×K windows are selected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Selection {
    /// A shared min/max program (see [`WordProgram`]).
    Program(WordProgram),
    /// Bitwise radix select per pixel: 8 counting passes over the window.
    Radix,
}

/// Largest window that uses a program (beyond it the radix select is cheaper and the
/// generated shader stays small).
pub(crate) const NETWORK_MAX_K: u32 = 9;

/// The selection for window `k` (odd), built once per window and process.
pub(crate) fn selection(k: u32) -> &'static Selection {
    static PROGRAMS: [std::sync::OnceLock<Selection>; NETWORK_MAX_K as usize / 2 + 1] =
        [const { std::sync::OnceLock::new() }; NETWORK_MAX_K as usize / 2 + 1];
    static RADIX: Selection = Selection::Radix;
    debug_assert!(k % 2 == 1, "median window {k}");
    if k <= NETWORK_MAX_K {
        PROGRAMS[k as usize / 2]
            .get_or_init(|| Selection::Program(word_program(k as usize, MEDIAN_ROWS)))
    } else {
        &RADIX
    }
}

impl Selection {
    /// The `4 · MEDIAN_ROWS` medians (output `4 · row + pixel`) of the (K+rows−1)×(K+3)
    /// window `win` of window side `k`, into `out`; `regs` and `v` are scratch.
    pub(crate) fn medians(
        &self,
        k: usize,
        win: &[u32],
        regs: &mut Vec<u32>,
        v: &mut Vec<u32>,
        out: &mut [u32],
    ) {
        match self {
            Selection::Program(prog) => {
                regs.clear();
                regs.extend_from_slice(win);
                prog.run(regs, out);
            }
            Selection::Radix => {
                let wc = k + 3;
                for (o, m) in out.iter_mut().enumerate() {
                    let (row, p) = (o / 4, o % 4);
                    v.clear();
                    for dy in 0..k {
                        v.extend_from_slice(&win[(row + dy) * wc + p..(row + dy) * wc + p + k]);
                    }
                    *m = radix_median(v);
                }
            }
        }
    }
}

/// Builds a [`WordProgram`] with hash-consed steps.
struct Builder {
    inputs: u32,
    ops: Vec<Op>,
    memo: std::collections::HashMap<(bool, u32, u32), u32>,
}

impl Builder {
    fn op(&mut self, max: bool, a: u32, b: u32) -> u32 {
        let (a, b) = (a.min(b), a.max(b));
        let next = self.inputs + self.ops.len() as u32;
        *self.memo.entry((max, a, b)).or_insert_with(|| {
            self.ops.push(Op { max, a, b });
            next
        })
    }

    fn exchange(&mut self, a: u32, b: u32) -> (u32, u32) {
        (self.op(false, a, b), self.op(true, a, b))
    }

    /// Batcher's odd–even merge of two sorted lists of any lengths.
    fn merge(&mut self, a: &[u32], b: &[u32]) -> Vec<u32> {
        if a.is_empty() {
            return b.to_vec();
        }
        if b.is_empty() {
            return a.to_vec();
        }
        if a.len() == 1 && b.len() == 1 {
            let (lo, hi) = self.exchange(a[0], b[0]);
            return vec![lo, hi];
        }
        let even = |s: &[u32]| s.iter().copied().step_by(2).collect::<Vec<_>>();
        let odd = |s: &[u32]| s.iter().copied().skip(1).step_by(2).collect::<Vec<_>>();
        let e = self.merge(&even(a), &even(b));
        let o = self.merge(&odd(a), &odd(b));
        let mut out = Vec::with_capacity(a.len() + b.len());
        out.push(e[0]);
        let mut i = 0;
        while i < o.len() && i + 1 < e.len() {
            let (lo, hi) = self.exchange(o[i], e[i + 1]);
            out.push(lo);
            out.push(hi);
            i += 1;
        }
        out.extend_from_slice(&o[i..]);
        out.extend_from_slice(&e[(i + 1).min(e.len())..]);
        out
    }

    /// Odd–even merge sort.
    fn sort(&mut self, v: &[u32]) -> Vec<u32> {
        if v.len() <= 1 {
            return v.to_vec();
        }
        let (l, r) = v.split_at(v.len() / 2);
        let (l, r) = (self.sort(l), self.sort(r));
        self.merge(&l, &r)
    }
}

/// Where the columns `a..b` of a word's window are split for merging: an odd-length run
/// loses the column at its even end (so each pixel's window is a shared even block plus
/// one column), an even-length run loses the pair farther from the word's centre (so the
/// blocks of neighbouring pixels share their middle), a pair splits in two.
fn split(a: usize, b: usize, wc: usize) -> usize {
    let len = b - a;
    if len % 2 == 1 {
        return if a.is_multiple_of(2) { a + 1 } else { b - 1 };
    }
    if len == 2 {
        return a + 1;
    }
    let c = (wc as f64 - 1.0) / 2.0;
    if (a as f64 - c).abs() > ((b - 1) as f64 - c).abs() {
        a + 2
    } else {
        b - 2
    }
}

/// The word program for window `k` (odd, ≥ 1) over `rows` output rows: see
/// [`WordProgram`].
pub(crate) fn word_program(k: usize, rows: usize) -> WordProgram {
    let wc = k + 3;
    let n = k * k;
    let mid = n / 2;
    let mut bld = Builder {
        inputs: ((k + rows - 1) * wc) as u32,
        ops: Vec::new(),
        memo: std::collections::HashMap::new(),
    };
    // The window rows every output row reads (rows−1 … K−1), sorted once per column.
    let shared: Vec<Vec<u32>> = (0..wc)
        .map(|c| {
            let col: Vec<u32> = (rows - 1..k).map(|r| (r * wc + c) as u32).collect();
            bld.sort(&col)
        })
        .collect();
    let mut out = Vec::with_capacity(4 * rows);
    for y in 0..rows {
        // Memo over this output row's column runs: (the run's candidate list, sorted; how
        // many of the run's values below it were dropped).
        let mut runs: std::collections::HashMap<(usize, usize), (Vec<u32>, usize)> =
            std::collections::HashMap::new();
        let ctx = RunCtx {
            k,
            wc,
            mid,
            y,
            rows,
            shared: &shared,
        };
        for p in 0..4 {
            let (list, _) = ctx.run(p, p + k, &mut bld, &mut runs);
            debug_assert_eq!(list.len(), 1);
            out.push(list[0]);
        }
    }
    // Drop the steps no output reads, and renumber.
    let inputs = bld.inputs;
    let mut needed = vec![false; inputs as usize + bld.ops.len()];
    for &o in &out {
        needed[o as usize] = true;
    }
    for (i, op) in bld.ops.iter().enumerate().rev() {
        if needed[inputs as usize + i] {
            needed[op.a as usize] = true;
            needed[op.b as usize] = true;
        }
    }
    let mut map: Vec<u32> = (0..inputs).collect();
    let mut ops = Vec::new();
    for (i, op) in bld.ops.iter().enumerate() {
        if needed[inputs as usize + i] {
            map.push(inputs + ops.len() as u32);
            ops.push(Op {
                max: op.max,
                a: map[op.a as usize],
                b: map[op.b as usize],
            });
        } else {
            map.push(u32::MAX);
        }
    }
    WordProgram {
        k,
        rows,
        ops,
        out: out.iter().map(|&o| map[o as usize]).collect(),
    }
}

/// What one output row's column runs are built from (see [`word_program`]).
struct RunCtx<'a> {
    k: usize,
    wc: usize,
    mid: usize,
    /// Output row.
    y: usize,
    rows: usize,
    /// Per column, the sorted window rows every output row reads.
    shared: &'a [Vec<u32>],
}

impl RunCtx<'_> {
    /// The candidate list of columns `a..b` for this output row, and how many of the run's
    /// values below it were dropped.
    fn run(
        &self,
        a: usize,
        b: usize,
        bld: &mut Builder,
        runs: &mut std::collections::HashMap<(usize, usize), (Vec<u32>, usize)>,
    ) -> (Vec<u32>, usize) {
        let (k, wc) = (self.k, self.wc);
        if let Some(r) = runs.get(&(a, b)) {
            return r.clone();
        }
        let (list, below) = if b - a == 1 {
            // The shared rows merged with this output row's own (rows y … y+K−1 outside
            // rows−1 … K−1).
            let mut col = self.shared[a].clone();
            for r in (self.y..self.y + k).filter(|&r| r + 1 < self.rows || r >= k) {
                col = bld.merge(&col, &[(r * wc + a) as u32]);
            }
            (col, 0)
        } else {
            let s = split(a, b, wc);
            let (l, dl) = self.run(a, s, bld, runs);
            let (r, dr) = self.run(s, b, bld, runs);
            (bld.merge(&l, &r), dl + dr)
        };
        // Window values outside this run, and the median's rank among what is left.
        let rest = k * k - k * (b - a);
        let rank = self.mid - below;
        let lo = rank.saturating_sub(rest);
        let hi = rank.min(list.len() - 1);
        let out = (list[lo..=hi].to_vec(), below + lo);
        runs.insert((a, b), out.clone());
        out
    }
}

/// Radix select of the median of `v` (the bitwise search both twins run beyond
/// [`NETWORK_MAX_K`]).
#[inline]
pub(crate) fn radix_median(v: &[u32]) -> u32 {
    let mid = v.len() / 2;
    let mut prefix = 0u32;
    for bit in (0..8).rev() {
        let cand = prefix | (1 << bit);
        let c = v.iter().filter(|&&x| x < cand).count() as u32;
        if c <= mid as u32 {
            prefix = cand;
        }
    }
    prefix
}

/// Median filter with an odd `k`×`k` window (1 = copy), border replicate — the loop of
/// shaders/median.wgsl: one invocation makes `MEDIAN_ROWS` (2) words of 4 output pixels, one
/// above the other, from their shared (K+rows−1)×(K+3) window.
pub fn median(img: &Gray8, k: u32) -> Gray8 {
    let (w, h) = (img.width, img.height);
    let k = k as usize;
    let r = k / 2;
    let wc = k + 3;
    let rows = MEDIAN_ROWS;
    let wr = k + rows - 1;
    let sel = selection(k as u32);
    let mut out = Gray8::new(w, h).expect("same size as a valid image");
    let mut win = vec![0u32; wr * wc];
    let mut v = Vec::with_capacity(k * k);
    let mut regs = Vec::new();
    let mut meds = vec![0u32; 4 * rows];
    for y in (0..h).step_by(rows) {
        for wx in 0..w.div_ceil(4) {
            let x0 = (wx * 4) as i64 - r as i64;
            for dy in 0..wr {
                let yy = (y as i64 + dy as i64 - r as i64).clamp(0, h as i64 - 1) as usize;
                for dx in 0..wc {
                    let xx = (x0 + dx as i64).clamp(0, w as i64 - 1) as usize;
                    win[dy * wc + dx] = img.data[yy * w + xx] as u32;
                }
            }
            sel.medians(k, &win, &mut regs, &mut v, &mut meds);
            for (o, &m) in meds.iter().enumerate() {
                let (yy, x) = (y + o / 4, wx * 4 + o % 4);
                if x < w && yy < h {
                    out.data[yy * w + x] = m as u8;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The medians of a (K+rows−1)×(K+3) window, output `4 · row + pixel`, by sorting.
    fn sorted_medians(win: &[u32], k: usize, rows: usize) -> Vec<u32> {
        let wc = k + 3;
        (0..4 * rows)
            .map(|o| {
                let (row, p) = (o / 4, o % 4);
                let mut v: Vec<u32> = (0..k * k)
                    .map(|i| win[(row + i / k) * wc + i % k + p])
                    .collect();
                v.sort_unstable();
                v[k * k / 2]
            })
            .collect()
    }

    #[test]
    fn selection_matches_sorting_for_every_window() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let (mut regs, mut v) = (Vec::new(), Vec::new());
        for k in (1..=15usize).step_by(2) {
            let sel = selection(k as u32);
            let trials = if k <= NETWORK_MAX_K as usize {
                4000
            } else {
                200
            };
            for trial in 0..trials {
                let n = (k + MEDIAN_ROWS - 1) * (k + 3);
                // Few distinct values, or 0/1 only, in some trials to exercise ties.
                let range = [256, 4, 2][trial % 3];
                let win: Vec<u32> = (0..n).map(|_| rng.gen_range(0..range)).collect();
                let mut got = vec![0u32; 4 * MEDIAN_ROWS];
                sel.medians(k, &win, &mut regs, &mut v, &mut got);
                assert_eq!(got, sorted_medians(&win, k, MEDIAN_ROWS), "k={k} {win:?}");
            }
        }
        // One-row programs too (the shared-row sort then covers whole columns).
        for k in [1usize, 3, 5, 7, 9] {
            let prog = word_program(k, 1);
            for trial in 0..2000 {
                let range = [256, 4, 2][trial % 3];
                let win: Vec<u32> = (0..k * (k + 3)).map(|_| rng.gen_range(0..range)).collect();
                let mut got = vec![0u32; 4];
                regs.clear();
                regs.extend_from_slice(&win);
                prog.run(&mut regs, &mut got);
                assert_eq!(got, sorted_medians(&win, k, 1), "k={k} {win:?}");
            }
        }
    }

    #[test]
    fn word_program_shares_and_prunes() {
        // Four pruned 25-input Batcher networks take 808 min/max steps per word (3×3: 160,
        // 7×7: 2,360, 9×9: 5,296); the shared program needs at most half, and two rows
        // share their columns' common rows.
        for (k, four_networks, one_row, two_rows) in [
            (3, 160, 80, 148),
            (5, 808, 334, 588),
            (7, 2360, 788, 1416),
            (9, 5296, 1524, 2640),
        ] {
            let p1 = word_program(k, 1);
            let p2 = word_program(k, 2);
            assert!(p1.ops.len() <= one_row, "k={k}: {} steps", p1.ops.len());
            assert!(p1.ops.len() * 2 <= four_networks, "k={k}");
            assert!(p2.ops.len() <= two_rows, "k={k}: {} steps", p2.ops.len());
            assert!(p2.ops.len() < 2 * p1.ops.len(), "k={k}");
            for prog in [p1, p2] {
                // Every step is read (by a later step or as an output).
                let n = prog.inputs() as u32;
                let mut read = vec![false; prog.ops.len()];
                for op in &prog.ops {
                    for r in [op.a, op.b] {
                        if r >= n {
                            read[(r - n) as usize] = true;
                        }
                    }
                }
                for &o in &prog.out {
                    if o >= n {
                        read[(o - n) as usize] = true;
                    }
                }
                assert!(read.iter().all(|&r| r), "k={k}: dead steps");
            }
        }
        assert_eq!(word_program(1, 1).ops.len(), 0);
        assert_eq!(word_program(1, 1).out, [0, 1, 2, 3]);
        assert_eq!(word_program(1, 2).out, [0, 1, 2, 3, 4, 5, 6, 7]);
    }

    #[test]
    fn median_removes_impulse_and_replicates_border() {
        let mut img = Gray8::new(9, 7).unwrap();
        img.set(4, 3, 255);
        img.set(0, 0, 200);
        let out = median(&img, 3);
        assert!(out.data.iter().all(|&v| v == 0));
        let flat = Gray8::from_vec(5, 5, vec![9; 25]).unwrap();
        assert_eq!(median(&flat, 5), flat);
        assert_eq!(median(&img, 1), img);
    }
}
