//! CPU twin of shaders/label.wgsl: union-find with "smaller index wins", compression,
//! compaction of seeded roots and per-component sums.

use super::threshold::NONE;
use crate::frontend::Component;

fn find_root(labels: &[u32], i: u32) -> u32 {
    let mut r = i;
    while labels[r as usize] != r {
        r = labels[r as usize];
    }
    r
}

fn union_sets(labels: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find_root(labels, a), find_root(labels, b));
    if ra != rb {
        let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
        labels[hi as usize] = lo;
    }
}

/// `label_merge` over W, NW, N, NE neighbours.
pub fn label_merge(width: usize, height: usize, labels: &mut [u32]) {
    let fg = |l: &[u32], x: i64, y: i64| {
        x >= 0
            && y >= 0
            && (x as usize) < width
            && (y as usize) < height
            && l[y as usize * width + x as usize] != NONE
    };
    for y in 0..height as i64 {
        for x in 0..width as i64 {
            let i = (y as usize * width + x as usize) as u32;
            if labels[i as usize] == NONE {
                continue;
            }
            let w = width as u32;
            if fg(labels, x - 1, y) {
                union_sets(labels, i, i - 1);
            }
            if fg(labels, x - 1, y - 1) {
                union_sets(labels, i, i - w - 1);
            }
            if fg(labels, x, y - 1) {
                union_sets(labels, i, i - w);
            }
            if fg(labels, x + 1, y - 1) {
                union_sets(labels, i, i - w + 1);
            }
        }
    }
}

/// `label_compress`: every foreground label becomes its root.
pub fn label_compress(labels: &mut [u32]) {
    for i in 0..labels.len() {
        if labels[i] != NONE {
            labels[i] = find_root(labels, i as u32);
        }
    }
}

/// `label_compact`: seeded roots get ids in raster order (the GPU's order differs; both are
/// sorted by root afterwards). Returns (component records, overflow).
pub fn label_compact(labels: &[u32], info: &mut [u32], max: usize) -> (Vec<Component>, bool) {
    let mut comps = Vec::new();
    let mut overflow = false;
    for i in 0..labels.len() {
        if labels[i] == i as u32 && info[i] & 1 == 1 {
            if comps.len() < max {
                info[i] = (((comps.len() + 1) as u32) << 1) | 1;
                comps.push(Component {
                    root: i as u32,
                    min_x: u32::MAX,
                    min_y: u32::MAX,
                    ..Default::default()
                });
            } else {
                overflow = true;
            }
        }
    }
    (comps, overflow)
}

/// `label_stats`: exact 64-bit sums per component.
pub fn label_stats(
    width: usize,
    filtered: &[u8],
    labels: &[u32],
    info: &[u32],
    comps: &mut [Component],
) {
    for (i, &r) in labels.iter().enumerate() {
        if r == NONE {
            continue;
        }
        let id1 = info[r as usize] >> 1;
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

    #[test]
    fn eight_connected_diagonals_join_and_roots_are_minimal() {
        // 1 0 0 1
        // 0 1 0 1
        // 0 0 0 1      two components: the diagonal (root 0) and the right column (root 3)
        let m = [1, 0, 0, 1, 0, 1, 0, 1, 0, 0, 0, 1];
        let mut labels: Vec<u32> = m
            .iter()
            .enumerate()
            .map(|(i, &v)| if v == 1 { i as u32 } else { NONE })
            .collect();
        label_merge(4, 3, &mut labels);
        label_compress(&mut labels);
        assert_eq!(
            labels,
            vec![0, NONE, NONE, 3, NONE, 0, NONE, 3, NONE, NONE, NONE, 3]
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
        let mut labels: Vec<u32> = m
            .iter()
            .enumerate()
            .map(|(i, &v)| if v == 1 { i as u32 } else { NONE })
            .collect();
        label_merge(w, h, &mut labels);
        label_compress(&mut labels);
        assert!(labels.iter().all(|&l| l == NONE || l == 0));
    }
}
