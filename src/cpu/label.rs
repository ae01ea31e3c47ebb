//! CPU twin of shaders/label.wgsl: union-find with "smaller index wins", compression,
//! compaction of seeded roots and per-component sums. Labels are root + 1 (0 = background)
//! and foreground is read from the filtered bytes, as in the shader.

use super::threshold::for_each_segment;
use crate::frontend::Component;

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
/// NE; a later pixel joins NE only where N is background.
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
    pub comps: Vec<Component>,
    pub overflow: bool,
}

fn seed(root: u32, info: &mut [u32], c: &mut Compressed, max: usize) {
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

/// `label_compress`: one find per run, roots[i] = root + 1; a run holding a pixel ≥ high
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

/// `label_stats`: exact 64-bit sums per component (the shader sums each run relative to
/// its first pixel; the totals are the same integers).
pub fn label_stats(
    width: usize,
    filtered: &[u8],
    low: u8,
    roots: &[u32],
    info: &[u32],
    comps: &mut [Component],
) {
    for (i, &l) in roots.iter().enumerate() {
        if filtered[i] < low {
            continue;
        }
        let id1 = info[l as usize - 1] >> 1;
        if id1 == 0 {
            continue;
        }
        let c = &mut comps[id1 as usize - 1];
        let (x, y) = ((i % width) as u64, (i / width) as u64);
        let v = filtered[i] as u64;
        c.area += 1;
        c.sx += x;
        c.sy += y;
        c.sxx += x * x;
        c.syy += y * y;
        c.sxy += x * y;
        c.si += v;
        c.six += v * x;
        c.siy += v * y;
        c.sixx += v * x * x;
        c.siyy += v * y * y;
        c.sixy += v * x * y;
        c.min_x = c.min_x.min(x as u32);
        c.min_y = c.min_y.min(y as u32);
        c.max_x = c.max_x.max(x as u32);
        c.max_y = c.max_y.max(y as u32);
        c.max_i = c.max_i.max(v as u32);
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
