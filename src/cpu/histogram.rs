//! CPU twin of shaders/histogram.wgsl: histogram and percentile / absolute levels, per range
//! band in the range-normalised mode.

use crate::image::Gray8;
use crate::params::frontend::{band_layout, range_encoding, Detection, Level, RangeAxis};

/// The 256-bin gray-level histogram of `img`.
pub fn histogram(img: &Gray8) -> Vec<u32> {
    let mut h = vec![0u32; 256];
    for &v in &img.data {
        h[v as usize] += 1;
    }
    h
}

/// Smallest v with count(<= v) · 1e6 >= ppm · N (64-bit integers, as the shader's mul_wide).
pub(crate) fn percentile_level(hist: &[u32], ppm: u32, n: u32) -> u32 {
    let need = ppm as u64 * n as u64;
    let mut cum = 0u32;
    for (v, &c) in hist.iter().enumerate().take(256) {
        cum += c;
        if cum as u64 * 1_000_000 >= need {
            return v as u32;
        }
    }
    255
}

fn resolve(level: Level, hist: &[u32], n: u32) -> u32 {
    let (mode, value) = level.encode();
    if mode == 0 {
        value.min(255)
    } else {
        percentile_level(hist, value, n)
    }
}

/// (low, high) as the `levels` entry point computes them; low is clamped to high.
pub fn levels(hist: &[u32], n: u32, low: Level, high: Level) -> (u8, u8) {
    let hi = resolve(high, hist, n);
    let lo = resolve(low, hist, n).min(hi);
    (lo as u8, hi as u8)
}

/// Band of pixel (x, y) for `bands` bands of `size` pixels along `axis` (`band_of` in
/// frontend_common.wgsl).
pub(crate) fn band_of(axis: RangeAxis, bands: usize, size: usize, x: usize, y: usize) -> usize {
    let r = match axis {
        RangeAxis::Rows => y,
        RangeAxis::Columns => x,
    };
    (r / size).min(bands - 1)
}

/// The range axis the shaders use for `d` (the global mode is one band of rows).
pub(crate) fn axis_of(d: &Detection) -> RangeAxis {
    match d {
        Detection::Global => RangeAxis::Rows,
        Detection::Range(r) => r.axis,
    }
}

/// One 256-bin histogram per band (`histogram` entry point).
pub(crate) fn band_histograms(img: &Gray8, d: &Detection) -> Vec<Vec<u32>> {
    let (nb, size) = band_layout(d, img.width, img.height);
    let axis = axis_of(d);
    let mut h = vec![vec![0u32; 256]; nb];
    for y in 0..img.height {
        for x in 0..img.width {
            h[band_of(axis, nb, size, x, y)][img.data[y * img.width + x] as usize] += 1;
        }
    }
    h
}

/// round(noise · factor / 1000), at least `floor`, at most 255 (`scaled_level`).
fn scaled_level(noise: u32, factor: u32, floor: u32) -> u32 {
    ((noise * factor + 500) / 1000).max(floor).min(255)
}

/// (low, high) of every band (`levels` entry point, one invocation per band).
pub fn band_levels(hists: &[Vec<u32>], d: &Detection, low: Level, high: Level) -> Vec<(u8, u8)> {
    hists
        .iter()
        .map(|h| {
            let n: u32 = h.iter().sum();
            match d {
                Detection::Global => levels(h, n, low, high),
                Detection::Range(r) => {
                    let (ppm, lf, hf, floor) = range_encoding(r);
                    let noise = percentile_level(h, ppm, n);
                    let hi = scaled_level(noise, hf, floor);
                    let lo = scaled_level(noise, lf, floor).min(hi);
                    (lo as u8, hi as u8)
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_on_a_ramp() {
        let img = Gray8::from_vec(100, 1, (0..100).map(|v| v as u8).collect()).unwrap();
        let h = histogram(&img);
        assert_eq!(
            levels(&h, 100, Level::Percentile(97.0), Level::Percentile(99.0)),
            (96, 98)
        );
        assert_eq!(
            levels(&h, 100, Level::Absolute(200), Level::Absolute(50)),
            (50, 50)
        );
        assert_eq!(
            levels(&h, 100, Level::Percentile(100.0), Level::Percentile(100.0)),
            (99, 99)
        );
    }
}
