//! CPU twin of shaders/threshold.wgsl: start the forest on pixels ≥ low, flag seeded roots,
//! clear unseeded labels. `NONE` marks background.

pub const NONE: u32 = u32::MAX;

/// `threshold_init`: label[i] = i where v ≥ low, else NONE.
pub fn threshold_init(filtered: &[u8], low: u8, labels: &mut [u32]) {
    for (i, (&v, l)) in filtered.iter().zip(labels.iter_mut()).enumerate() {
        *l = if v >= low { i as u32 } else { NONE };
    }
}

/// `threshold_seed`: info[root] |= 1 for every pixel ≥ high.
pub fn threshold_seed(filtered: &[u8], high: u8, labels: &[u32], info: &mut [u32]) {
    for (&v, &r) in filtered.iter().zip(labels) {
        if v >= high && r != NONE {
            info[r as usize] |= 1;
        }
    }
}

/// `threshold_resolve`: labels of components without a compact id become NONE.
pub fn threshold_resolve(labels: &mut [u32], info: &[u32]) {
    for l in labels.iter_mut() {
        if *l != NONE && info[*l as usize] >> 1 == 0 {
            *l = NONE;
        }
    }
}
