//! CPU twin of shaders/threshold.wgsl: start the forest on pixels ≥ low (runs point at their
//! first pixel), clear unseeded labels; seeding happens per run in `label_compress` (global
//! levels) or in `threshold_seed` (range-normalised levels, after `threshold_mask` set every
//! pixel below its band's low level to 0). Labels are stored as root index + 1; 0 is
//! background.

use super::histogram::band_of;
use super::label::Compressed;
use crate::params::frontend::RangeAxis;

/// Background in the label image returned to callers (stored labels use 0).
pub(crate) const NONE: u32 = u32::MAX;

/// `threshold_init`: every pixel ≥ low gets (first pixel of its run in the row segment) + 1.
/// Background entries are set to 0 here; the shader leaves them as they are (no pass reads
/// them, see threshold.wgsl), which changes no output. The shader also walks the segment a
/// word of 4 pixels at a time, skipping words with no pixel ≥ low: the same runs.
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
pub(crate) fn for_each_segment(
    width: usize,
    height: usize,
    mut f: impl FnMut(usize, usize, usize),
) {
    let seg_px = crate::params::shader::SEG_WORDS * 4;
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

/// Band levels of a range-mode frame as the shaders index them.
#[derive(Clone, Copy, Debug)]
pub struct Bands<'a> {
    /// Which image axis holds range.
    pub axis: RangeAxis,
    /// Pixels of range per band.
    pub size: usize,
    /// (low, high) per band, near → far.
    pub levels: &'a [(u8, u8)],
}

impl Bands<'_> {
    fn at(&self, x: usize, y: usize) -> (u8, u8) {
        self.levels[band_of(self.axis, self.levels.len(), self.size, x, y)]
    }
}

/// Range mode, first half of `threshold_init`: pixels below their band's low level become 0.
pub(crate) fn threshold_mask(width: usize, filtered: &mut [u8], bands: Bands) {
    for (i, v) in filtered.iter_mut().enumerate() {
        if *v < bands.at(i % width, i / width).0 {
            *v = 0;
        }
    }
}

fn find_root(labels: &[u32], i: u32) -> u32 {
    let mut r = i;
    while labels[r as usize] - 1 != r {
        r = labels[r as usize] - 1;
    }
    r
}

/// `threshold_seed` (range mode, after `label_merge` on the masked image): a run of pixels
/// ≥ 1 holding a pixel ≥ its band's high level seeds its component.
pub fn threshold_seed(
    width: usize,
    masked: &[u8],
    bands: Bands,
    labels: &[u32],
    info: &mut [u32],
    max: usize,
) -> Compressed {
    let mut c = Compressed {
        comps: Vec::new(),
        overflow: false,
    };
    let height = masked.len() / width.max(1);
    for_each_segment(width, height, |y, x0, x1| {
        let mut start: Option<u32> = None;
        let mut seeded = false;
        for x in x0..x1 {
            let i = y * width + x;
            let v = masked[i];
            if v >= 1 {
                if start.is_none() {
                    start = Some(i as u32);
                    seeded = false;
                }
                seeded |= v >= bands.at(x, y).1;
            } else {
                if let (true, Some(s)) = (seeded, start) {
                    super::label::seed(find_root(labels, s), info, &mut c, max);
                }
                start = None;
                seeded = false;
            }
        }
        if let (true, Some(s)) = (seeded, start) {
            super::label::seed(find_root(labels, s), info, &mut c, max);
        }
    });
    c
}
