//! CPU twin of shaders/threshold.wgsl: start the forest on pixels ≥ low (runs point at their
//! first pixel), clear unseeded labels; seeding happens per run in `label_compress`. Labels are stored as root index + 1; 0 is background.

/// Background in the label image returned to callers (stored labels use 0).
pub const NONE: u32 = u32::MAX;

/// `threshold_init`: every pixel ≥ low gets (first pixel of its run in the row segment) + 1;
/// the buffer starts cleared (0).
pub fn threshold_init(width: usize, filtered: &[u8], low: u8, labels: &mut [u32]) {
    labels.fill(0);
    for_each_segment(width, filtered.len() / width.max(1), |y, x0, x1| {
        let mut start = None;
        for x in x0..x1 {
            let i = y * width + x;
            if filtered[i] >= low {
                let s = *start.get_or_insert(i);
                labels[i] = s as u32 + 1;
            } else {
                start = None;
            }
        }
    });
}

/// Calls `f(y, x0, x1)` for every row segment of `SEG_WORDS` words, as the shaders'
/// `segment()` splits the image.
pub fn for_each_segment(width: usize, height: usize, mut f: impl FnMut(usize, usize, usize)) {
    let seg_px = crate::gpu::params::SEG_WORDS * 4;
    for y in 0..height {
        let mut x0 = 0;
        while x0 < width {
            f(y, x0, (x0 + seg_px).min(width));
            x0 += seg_px;
        }
    }
}

/// `threshold_resolve`: roots of components without a compact id become 0.
pub fn threshold_resolve(filtered: &[u8], low: u8, roots: &mut [u32], info: &[u32]) {
    for (&v, l) in filtered.iter().zip(roots.iter_mut()) {
        if v >= low && *l != 0 && info[*l as usize - 1] >> 1 == 0 {
            *l = 0;
        }
    }
}
