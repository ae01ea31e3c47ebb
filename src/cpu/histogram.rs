//! CPU twin of shaders/histogram.wgsl: histogram and percentile / absolute levels.

use crate::frontend::Level;
use crate::image::Gray8;

pub fn histogram(img: &Gray8) -> Vec<u32> {
    let mut h = vec![0u32; 256];
    for &v in &img.data {
        h[v as usize] += 1;
    }
    h
}

/// Smallest v with count(<= v) · 1e6 >= ppm · N (64-bit integers, as the shader's mul_wide).
pub fn percentile_level(hist: &[u32], ppm: u32, n: u32) -> u32 {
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
