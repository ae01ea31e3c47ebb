//! CPU twin of shaders/threshold.wgsl: start the forest on pixels ≥ low, flag seeded roots,
//! clear unseeded labels. Labels are stored as root index + 1; 0 is background.

/// Background in the label image returned to callers (stored labels use 0).
pub const NONE: u32 = u32::MAX;

/// `threshold_init`: label[i] = i + 1 where v ≥ low; the buffer starts cleared (0).
pub fn threshold_init(filtered: &[u8], low: u8, labels: &mut [u32]) {
    labels.fill(0);
    for (i, (&v, l)) in filtered.iter().zip(labels.iter_mut()).enumerate() {
        if v >= low {
            *l = i as u32 + 1;
        }
    }
}

/// `threshold_seed`: info[root] |= 1 for every component holding a pixel ≥ high.
pub fn threshold_seed(filtered: &[u8], high: u8, roots: &[u32], info: &mut [u32]) {
    for (&v, &l) in filtered.iter().zip(roots) {
        if v >= high {
            info[l as usize - 1] |= 1;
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
