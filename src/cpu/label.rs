//! CPU twin of shaders/label.wgsl: union-find with "smaller index wins", compression,
//! compaction of seeded roots and per-component sums. Labels are root + 1 (0 = background)
//! and foreground is read from the filtered bytes, as in the shader.

use super::threshold::for_each_segment;
use crate::params::frontend::Component;

fn find_root(labels: &[u32], i: u32) -> u32 {
    let mut r = i;
    while labels[r as usize] - 1 != r {
        r = labels[r as usize] - 1;
    }
    r
}

fn union_sets(labels: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find_root(labels, a), find_root(labels, b));
    if ra != rb {
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        labels[hi as usize] = lo + 1;
    }
}

/// `label_merge`: per row segment, a run's first pixel joins W (previous segment), NW, N,
/// NE; a later pixel joins NE only where N is background. (The shader finds the same
/// edges from per-word foreground masks and visits only the pixels that have one; union
/// order does not change the roots, each component's smallest index.)
pub fn label_merge(width: usize, height: usize, filtered: &[u8], low: u8, labels: &mut [u32]) {
    let fg = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && (x as usize) < width
            && (y as usize) < height
            && filtered[y as usize * width + x as usize] >= low
    };
    let w = width as u32;
    for_each_segment(width, height, |y, x0, x1| {
        let y = y as i64;
        let mut prev_fg = false;
        for x in x0 as i64..x1 as i64 {
            if !fg(x, y) {
                prev_fg = false;
                continue;
            }
            let i = (y as usize * width + x as usize) as u32;
            if !prev_fg {
                if fg(x - 1, y) {
                    union_sets(labels, i, i - 1);
                }
                if fg(x - 1, y - 1) {
                    union_sets(labels, i, i - w - 1);
                }
                if fg(x, y - 1) {
                    union_sets(labels, i, i - w);
                }
                if fg(x + 1, y - 1) {
                    union_sets(labels, i, i - w + 1);
                }
            } else if fg(x + 1, y - 1) && !fg(x, y - 1) {
                union_sets(labels, i, i - w + 1);
            }
            prev_fg = true;
        }
    });
}

/// Result of `label_compress`: the component records (root set, sums zero) and overflow.
pub struct Compressed {
    /// One record per component (root set, sums zero), in root order.
    pub comps: Vec<Component>,
    /// More components existed than the limit.
    pub overflow: bool,
}

/// `seed` (frontend_common.wgsl): the first seed of a component gives it the next compact
/// id; used by `label_compress` and, in range mode, `threshold::threshold_seed`.
pub(crate) fn seed(root: u32, info: &mut [u32], c: &mut Compressed, max: usize) {
    if info[root as usize] != 0 {
        return;
    }
    info[root as usize] = 1;
    if c.comps.len() < max {
        info[root as usize] = (((c.comps.len() + 1) as u32) << 1) | 1;
        c.comps.push(Component {
            root,
            min_x: u32::MAX,
            min_y: u32::MAX,
            ..Default::default()
        });
    } else {
        c.overflow = true;
    }
}

/// `label_compress`: one find per run, roots\[i\] = root + 1; a run holding a pixel ≥ high
/// seeds its component, whose first seed gives it the next compact id.
#[allow(clippy::too_many_arguments)]
pub fn label_compress(
    width: usize,
    filtered: &[u8],
    low: u8,
    high: u8,
    labels: &[u32],
    roots: &mut [u32],
    info: &mut [u32],
    max: usize,
) -> Compressed {
    let mut c = Compressed {
        comps: Vec::new(),
        overflow: false,
    };
    let height = filtered.len() / width.max(1);
    for_each_segment(width, height, |y, x0, x1| {
        let mut root: Option<u32> = None;
        let mut seeded = false;
        for x in x0..x1 {
            let i = y * width + x;
            let v = filtered[i];
            if v >= low {
                let r = *root.get_or_insert_with(|| {
                    seeded = false;
                    find_root(labels, i as u32)
                });
                roots[i] = r + 1;
                seeded |= v >= high;
            } else {
                if let (true, Some(r)) = (seeded, root) {
                    seed(r, info, &mut c, max);
                }
                root = None;
                seeded = false;
            }
        }
        if let (true, Some(r)) = (seeded, root) {
            seed(r, info, &mut c, max);
        }
    });
    c
}

/// The component cap, applied the same way after the GPU and the CPU front ends: keeps the
/// `max` components with the smallest roots (raster order of their first pixel), clears
/// the labels of the others to background, and returns whether any was dropped. `comps`
/// must hold every seeded component, sorted by root.
pub(crate) fn keep_smallest_roots(
    comps: &mut Vec<Component>,
    labels: Option<&mut Vec<u32>>,
    max: usize,
) -> bool {
    if comps.len() <= max {
        return false;
    }
    let dropped: Vec<u32> = comps[max..].iter().map(|c| c.root).collect();
    comps.truncate(max);
    if let Some(l) = labels {
        // `dropped` is sorted (comps were); labels hold roots, NONE = background.
        for v in l.iter_mut() {
            if *v != super::threshold::NONE && dropped.binary_search(v).is_ok() {
                *v = super::threshold::NONE;
            }
        }
    }
    true
}

/// One run record of `label_stats`: row `y`, columns `x0 .. x0+n`, sums relative to `x0`.
#[derive(Clone, Copy, Debug)]
pub struct Run {
    /// Row.
    pub y: u32,
    /// First column.
    pub x0: u32,
    /// Pixels in the run.
    pub n: u32,
    /// Brightest pixel value in the run.
    pub max_i: u32,
    /// Σ I over the run.
    pub sv: u32,
    /// Σ I·d, d = x − x0.
    pub svd: u32,
    /// Σ I·d².
    pub svdd: u32,
    /// Index + 1 of the next run of the same component (0 = end).
    pub next: u32,
}

/// `label_stats`: appends every run of a kept component to that component's list
/// (`heads[id]` = first run index + 1).
pub fn label_stats(
    width: usize,
    filtered: &[u8],
    low: u8,
    roots: &[u32],
    info: &[u32],
    heads: &mut [u32],
) -> Vec<Run> {
    let mut runs = Vec::new();
    let height = filtered.len() / width.max(1);
    for_each_segment(width, height, |y, x0s, x1s| {
        let mut cur: Option<(u32, Run)> = None;
        let mut push = |c: Option<(u32, Run)>, runs: &mut Vec<Run>| {
            if let Some((id1, mut r)) = c {
                if id1 != 0 {
                    r.next = heads[id1 as usize - 1];
                    runs.push(r);
                    heads[id1 as usize - 1] = runs.len() as u32;
                }
            }
        };
        for x in x0s..x1s {
            let i = y * width + x;
            let v = filtered[i] as u32;
            if v < low as u32 {
                push(cur.take(), &mut runs);
                continue;
            }
            let (_, r) = cur.get_or_insert_with(|| {
                let id1 = info[roots[i] as usize - 1] >> 1;
                (
                    id1,
                    Run {
                        y: y as u32,
                        x0: x as u32,
                        n: 0,
                        max_i: 0,
                        sv: 0,
                        svd: 0,
                        svdd: 0,
                        next: 0,
                    },
                )
            });
            let d = x as u32 - r.x0;
            r.n += 1;
            r.sv += v;
            r.svd += v * d;
            r.svdd += v * d * d;
            r.max_i = r.max_i.max(v);
        }
        push(cur.take(), &mut runs);
    });
    runs
}

/// `label_reduce`: walks each component's run list and writes its exact 64-bit moments.
pub fn label_reduce(runs: &[Run], heads: &[u32], comps: &mut [Component]) {
    for (c, &head) in comps.iter_mut().zip(heads) {
        let mut r = head;
        while r != 0 {
            let run = runs[r as usize - 1];
            let (y, x0, n) = (run.y as u64, run.x0 as u64, run.n as u64);
            let (sv, svd, svdd) = (run.sv as u64, run.svd as u64, run.svdd as u64);
            let sd = n * (n - 1) / 2;
            let sdd = (n - 1) * n * (2 * n - 1) / 6;
            let rsx = n * x0 + sd;
            let rsix = x0 * sv + svd;
            c.area += n;
            c.sx += rsx;
            c.sy += n * y;
            c.sxx += x0 * x0 * n + 2 * x0 * sd + sdd;
            c.syy += y * y * n;
            c.sxy += y * rsx;
            c.si += sv;
            c.six += rsix;
            c.siy += y * sv;
            c.sixx += x0 * x0 * sv + 2 * x0 * svd + svdd;
            c.siyy += y * y * sv;
            c.sixy += y * rsix;
            c.min_x = c.min_x.min(run.x0);
            c.min_y = c.min_y.min(run.y);
            c.max_x = c.max_x.max(run.x0 + run.n - 1);
            c.max_y = c.max_y.max(run.y);
            c.max_i = c.max_i.max(run.max_i);
            r = run.next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels_of(w: usize, h: usize, m: &[u8]) -> Vec<u32> {
        let mut labels = vec![0; w * h];
        super::super::threshold::threshold_init(w, m, 1, &mut labels);
        label_merge(w, h, m, 1, &mut labels);
        let mut roots = vec![0; w * h];
        let mut info = vec![0; w * h];
        label_compress(w, m, 1, 1, &labels, &mut roots, &mut info, 16);
        roots.iter().map(|&l| l.wrapping_sub(1)).collect()
    }

    #[test]
    fn eight_connected_diagonals_join_and_roots_are_minimal() {
        // 1 0 0 1
        // 0 1 0 1
        // 0 0 0 1      two components: the diagonal (root 0) and the right column (root 3)
        let m = [1, 0, 0, 1, 0, 1, 0, 1, 0, 0, 0, 1];
        let n = u32::MAX;
        assert_eq!(
            labels_of(4, 3, &m),
            vec![0, n, n, 3, n, 0, n, 3, n, n, n, 3]
        );
    }

    #[test]
    fn u_shape_merges_late() {
        // A U whose arms meet only at the bottom row: the right arm's root must become 0.
        let (w, h) = (5, 4);
        let mut m = vec![0u8; w * h];
        for y in 0..h {
            m[y * w] = 1;
            m[y * w + 4] = 1;
        }
        for x in 0..w {
            m[(h - 1) * w + x] = 1;
        }
        assert!(labels_of(w, h, &m).iter().all(|&l| l == u32::MAX || l == 0));
    }

    #[test]
    fn runs_across_segments_join() {
        // One 100-pixel row crosses several 32-pixel segments: a single component, root 0.
        let m = vec![1u8; 100];
        assert!(labels_of(100, 1, &m).iter().all(|&l| l == 0));
    }
}
