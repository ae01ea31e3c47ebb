//! CPU twin of shaders/median.wgsl, and the selection table both run.

use crate::image::Gray8;

/// One compare-exchange of a selection network: afterwards `v[a] = min`, `v[b] = max`;
/// `keep_min` / `keep_max` say which result is still read later (pruned network).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Cmp {
    /// Index receiving the minimum.
    pub a: usize,
    /// Index receiving the maximum.
    pub b: usize,
    /// Whether the minimum is read later.
    pub keep_min: bool,
    /// Whether the maximum is read later.
    pub keep_max: bool,
}

/// How the median of a K×K window is selected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Selection {
    /// Batcher odd–even merge network pruned to the comparators the median depends on.
    Network(Vec<Cmp>),
    /// Bitwise radix select: 8 counting passes over the window.
    Radix,
}

/// Largest window that uses a network (beyond it the radix select is cheaper and the
/// generated shader stays small).
pub(crate) const NETWORK_MAX_K: u32 = 9;

/// The selection for window `k`.
pub(crate) fn selection(k: u32) -> Selection {
    if k <= NETWORK_MAX_K {
        Selection::Network(median_network((k * k) as usize))
    } else {
        Selection::Radix
    }
}

/// Pruned Batcher odd–even merge network whose output at index `n/2` is the median of `n`
/// values. Comparators touching the (virtual, +∞) padding up to the next power of two are
/// dropped; then only comparators on which the median's position depends are kept.
pub(crate) fn median_network(n: usize) -> Vec<Cmp> {
    if n <= 1 {
        return Vec::new();
    }
    let size = n.next_power_of_two();
    let mut full = Vec::new();
    let mut p = 1;
    while p < size {
        let mut k = p;
        while k >= 1 {
            let mut j = k % p;
            while j + k < size {
                for i in 0..k.min(size - j - k) {
                    if (i + j) / (2 * p) == (i + j + k) / (2 * p) {
                        let (a, b) = (i + j, i + j + k);
                        if b < n {
                            full.push((a, b));
                        }
                    }
                }
                j += 2 * k;
            }
            k /= 2;
        }
        p *= 2;
    }
    let mut needed = vec![false; n];
    needed[n / 2] = true;
    let mut out = Vec::new();
    for &(a, b) in full.iter().rev() {
        let (na, nb) = (needed[a], needed[b]);
        if na || nb {
            out.push(Cmp {
                a,
                b,
                keep_min: na,
                keep_max: nb,
            });
            needed[a] = true;
            needed[b] = true;
        }
    }
    out.reverse();
    out
}

/// Runs the selection on `v` (length K², modified in place) and returns the median.
#[inline]
pub(crate) fn select_median(sel: &Selection, v: &mut [u32]) -> u32 {
    let mid = v.len() / 2;
    match sel {
        Selection::Network(net) => {
            for c in net {
                let (x, y) = (v[c.a], v[c.b]);
                if c.keep_min {
                    v[c.a] = x.min(y);
                }
                if c.keep_max {
                    v[c.b] = x.max(y);
                }
            }
            v[mid]
        }
        Selection::Radix => {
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
    }
}

/// Median filter with an odd `k`×`k` window (1 = copy), border replicate — the loop of
/// shaders/median.wgsl: one "word" of 4 output pixels shares a K×(K+3) window.
pub fn median(img: &Gray8, k: u32) -> Gray8 {
    let (w, h) = (img.width, img.height);
    let k = k as usize;
    let r = k / 2;
    let wc = k + 3;
    let sel = selection(k as u32);
    let mut out = Gray8::new(w, h).expect("same size as a valid image");
    let mut win = vec![0u32; k * wc];
    let mut v = vec![0u32; k * k];
    for y in 0..h {
        for wx in 0..w.div_ceil(4) {
            let x0 = (wx * 4) as i64 - r as i64;
            for dy in 0..k {
                let yy = (y as i64 + dy as i64 - r as i64).clamp(0, h as i64 - 1) as usize;
                for dx in 0..wc {
                    let xx = (x0 + dx as i64).clamp(0, w as i64 - 1) as usize;
                    win[dy * wc + dx] = img.data[yy * w + xx] as u32;
                }
            }
            for p in 0..4 {
                let x = wx * 4 + p;
                if x >= w {
                    break;
                }
                for dy in 0..k {
                    for dx in 0..k {
                        v[dy * k + dx] = win[dy * wc + dx + p];
                    }
                }
                out.data[y * w + x] = select_median(&sel, &mut v) as u8;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn selection_matches_sorting_for_every_window() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for k in (1..=15u32).step_by(2) {
            let sel = selection(k);
            for trial in 0..200 {
                let n = (k * k) as usize;
                // Few distinct values in some trials to exercise ties.
                let range = if trial % 2 == 0 { 256 } else { 4 };
                let vals: Vec<u32> = (0..n).map(|_| rng.gen_range(0..range)).collect();
                let mut sorted = vals.clone();
                sorted.sort_unstable();
                let mut v = vals.clone();
                assert_eq!(select_median(&sel, &mut v), sorted[n / 2], "k={k} {vals:?}");
            }
        }
    }

    #[test]
    fn network_is_pruned() {
        // A full Batcher sort of 32 has 191 comparators; the 25-input median needs far fewer.
        let n = median_network(25).len();
        assert!(n < 191 && n > 20, "{n} comparators");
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
