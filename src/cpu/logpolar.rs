//! CPU twin of shaders/logpolar.wgsl: the same gather pass, then one loop iteration per
//! sector with the same disparity code and radix-16 (digit histogram) select, returning the same 4-word records
//! (see [`crate::gpu::kernels::logpolar`] for the layout).

use crate::params::logpolar::{DISP_LIMIT, DISP_SCALE, MODE_MEAN, RECORD_WORDS};

/// The shader's `disp_code`: 0 = invalid (negative, NaN, ±inf, ≥ [`DISP_LIMIT`]), else
/// `round_ties_even(d · 16) + 1` computed from the f32 bits with integer operations
/// (`-0.0` and subnormals are 0 px).
#[inline]
pub(crate) fn disp_code(d: f32) -> u32 {
    let b = d.to_bits();
    if b == 0x8000_0000 {
        return 1;
    }
    if b >= DISP_LIMIT.to_bits() {
        return 0;
    }
    // d = M · 2^(e − 150) with the 24-bit significand M, so d · 16 = M >> (146 − e).
    let e = b >> 23;
    let sh = 146 - e;
    if e == 0 || sh > 24 {
        return 1;
    }
    let m = (b & 0x7f_ffff) | 0x80_0000;
    let mut r = m >> sh;
    let rem = m & ((1u32 << sh) - 1);
    let half = 1u32 << (sh - 1);
    if rem > half || (rem == half && r & 1 == 1) {
        r += 1;
    }
    r + 1
}

/// Disparity (pixels) of a code > 0.
#[inline]
pub(crate) fn code_to_disparity(q: u32) -> f32 {
    (q - 1) as f32 / DISP_SCALE
}

#[inline]
fn intensity_at(image: &[u8], p: u32) -> u32 {
    image[p as usize] as u32
}

#[inline]
fn bit_len(x: u32) -> u32 {
    32 - x.leading_zeros()
}

#[inline]
fn common_prefix(lo: u32, nb: u32) -> u32 {
    if nb >= 32 {
        0
    } else {
        lo & !((1u32 << nb) - 1)
    }
}

/// Hex digits needed for values whose min and max differ in the low `nb` bits.
#[inline]
fn digits(nb: u32) -> u32 {
    nb.div_ceil(4)
}

/// Digit of `v` in the window `[pre, pre + 16·2^sh)`: 0 below it, 16 above it.
#[inline]
fn digit(v: u32, pre: u32, sh: u32) -> u32 {
    if v < pre {
        0
    } else {
        ((v - pre) >> sh).min(16)
    }
}

/// How many of the candidates `j = 1..15` have at most `k` values below them (values
/// below candidate `j`: bins `0..j`).
#[inline]
fn next_digit(bins: &[u32; 16], k: u32) -> u32 {
    let mut c = 0;
    let mut d = 0;
    for &b in &bins[..15] {
        c += b;
        d += (c <= k) as u32;
    }
    d
}

/// Adds digit `e` to the histogram (digit 16, above the window, lands in no bin). The
/// shader packs the bins into 16-bit halves and flushes every `CHUNK` values; counting
/// them directly gives the same totals.
#[inline]
fn bin_add(bins: &mut [u32; 16], e: u32) {
    if e < 16 {
        bins[e as usize] += 1;
    }
}

/// The shader's `gather` pass: `vals[j] = code(pixels[j]) << 8 | intensity`.
pub fn gather(pixels: &[u32], image: &[u8], disparity: &[f32], vals: &mut Vec<u32>) {
    vals.clear();
    vals.extend(
        pixels
            .iter()
            .map(|&p| disp_code(disparity[p as usize]) << 8 | intensity_at(image, p)),
    );
}

/// Runs the kernel over every sector of the CSR table (`offsets`: sectors + 1 entries).
/// `image` and `disparity` hold one value per pixel. Returns `RECORD_WORDS` per sector.
pub fn logpolar(
    offsets: &[u32],
    pixels: &[u32],
    image: &[u8],
    disparity: &[f32],
    mode: u32,
) -> Vec<u32> {
    let mut vals = Vec::new();
    gather(pixels, image, disparity, &mut vals);
    select(offsets, &vals, mode)
}

/// The shader's `logpolar` pass over gathered values.
pub fn select(offsets: &[u32], vals: &[u32], mode: u32) -> Vec<u32> {
    let sectors = offsets.len().saturating_sub(1);
    let mut out = vec![0u32; sectors * RECORD_WORDS];
    for s in 0..sectors {
        let (a, b) = (offsets[s] as usize, offsets[s + 1] as usize);
        let o = s * RECORD_WORDS;
        let n = (b - a) as u32;
        if n == 0 {
            continue;
        }
        let list = &vals[a..b];
        // Pass 0: sums, ranges, valid count.
        let (mut n_valid, mut lo_i, mut hi_i, mut lo_q, mut hi_q) =
            (0u32, 255u32, 0u32, u32::MAX, 0u32);
        let (mut sum_i, mut sum_q_lo, mut sum_q_hi) = (0u32, 0u32, 0u32);
        for &g in list {
            let (v, q) = (g & 255, g >> 8);
            sum_i = sum_i.wrapping_add(v);
            lo_i = lo_i.min(v);
            hi_i = hi_i.max(v);
            if q != 0 {
                n_valid += 1;
                lo_q = lo_q.min(q);
                hi_q = hi_q.max(q);
                let t = sum_q_lo.wrapping_add(q);
                if t < q {
                    sum_q_hi += 1;
                }
                sum_q_lo = t;
            }
        }
        if mode == MODE_MEAN {
            out[o..o + 4].copy_from_slice(&[sum_i, sum_q_lo, sum_q_hi, n_valid]);
            continue;
        }
        // Lower medians, both streams in the same passes.
        let k_i = (n - 1) / 2;
        let d_i = digits(bit_len(lo_i ^ hi_i));
        let mut pre_i = common_prefix(lo_i, 4 * d_i);
        let (mut k_q, mut d_q, mut pre_q) = (0, 0, 0);
        if n_valid > 0 {
            k_q = (n_valid - 1) / 2;
            d_q = digits(bit_len(lo_q ^ hi_q));
            pre_q = common_prefix(lo_q, 4 * d_q);
        }
        for t in 0..d_i.max(d_q) {
            let (do_i, do_q) = (t < d_i, t < d_q);
            let sh_i = 4 * (d_i.saturating_sub(1) - t.min(d_i.saturating_sub(1)));
            let sh_q = 4 * (d_q.saturating_sub(1) - t.min(d_q.saturating_sub(1)));
            let (mut bi, mut bq) = ([0u32; 16], [0u32; 16]);
            for &g in list {
                if do_i {
                    bin_add(&mut bi, digit(g & 255, pre_i, sh_i));
                }
                if do_q {
                    let q = g >> 8;
                    bin_add(&mut bq, if q != 0 { digit(q, pre_q, sh_q) } else { 16 });
                }
            }
            if do_i {
                pre_i += next_digit(&bi, k_i) << sh_i;
            }
            if do_q {
                pre_q += next_digit(&bq, k_q) << sh_q;
            }
        }
        let med_q = if n_valid > 0 { pre_q } else { 0 };
        out[o..o + 4].copy_from_slice(&[pre_i, med_q, 0, n_valid]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::kernels::logpolar::MODE_MEDIAN;

    #[test]
    fn disparity_codes() {
        assert_eq!(disp_code(f32::NAN), 0);
        assert_eq!(disp_code(f32::INFINITY), 0);
        assert_eq!(disp_code(f32::NEG_INFINITY), 0);
        assert_eq!(disp_code(-1.0), 0);
        assert_eq!(disp_code(-1e-30), 0);
        assert_eq!(disp_code(65536.0), 0);
        assert_eq!(disp_code(0.0), 1);
        assert_eq!(disp_code(-0.0), 1);
        assert_eq!(disp_code(1.0), 17);
        // Ties go to even: 0.03125 · 16 = 0.5 → 0, 0.09375 · 16 = 1.5 → 2.
        assert_eq!(disp_code(0.03125), 1);
        assert_eq!(disp_code(0.09375), 3);
        assert_eq!(code_to_disparity(disp_code(12.25)), 12.25);
        assert_eq!(disp_code(f32::from_bits(1)), 1); // subnormal
        assert_eq!(disp_code(65535.99), 65535 * 16 + 16 + 1);
    }

    /// The integer code equals the float formula `round_ties_even(16 d) + 1` for every
    /// valid f32 of a dense sample (all exponents, random significands, exact ties).
    #[test]
    fn integer_code_equals_float_rounding() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let limit = DISP_LIMIT.to_bits();
        let check = |b: u32| {
            let d = f32::from_bits(b);
            let want = (d as f64 * DISP_SCALE as f64).round_ties_even() as u32 + 1;
            assert_eq!(disp_code(d), want, "d = {d:e} (bits {b:#x})");
        };
        for _ in 0..200_000 {
            check(rng.gen_range(0x0080_0000..limit));
        }
        for k in 0..(1u32 << 16) {
            check((k as f32 / 32.0).to_bits()); // ties at x.5 / 16
            check((k as f32 / 32.0 + 1.0 / 4096.0).to_bits());
        }
    }

    /// The radix select equals sorting for random lists with ties and invalid entries.
    #[test]
    fn medians_equal_sorting() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for case in 0..200 {
            let n = rng.gen_range(1..60usize);
            let image: Vec<u8> = (0..n)
                .map(|_| {
                    if case % 3 == 0 {
                        rng.gen_range(100..104)
                    } else {
                        rng.gen()
                    }
                })
                .collect();
            let disparity: Vec<f32> = (0..n)
                .map(|_| match rng.gen_range(0..5) {
                    0 => f32::NAN,
                    1 => -1.0,
                    _ => rng.gen_range(0.0..70.0f32),
                })
                .collect();
            let pixels: Vec<u32> = (0..n as u32).collect();
            let offsets = [0, n as u32];
            let r = logpolar(&offsets, &pixels, &image, &disparity, MODE_MEDIAN);
            let mut iv: Vec<u32> = image.iter().map(|&v| v as u32).collect();
            iv.sort();
            assert_eq!(r[0], iv[(n - 1) / 2], "case {case}");
            let mut qv: Vec<u32> = disparity
                .iter()
                .map(|&d| disp_code(d))
                .filter(|&q| q > 0)
                .collect();
            qv.sort();
            assert_eq!(r[3] as usize, qv.len());
            let want = if qv.is_empty() {
                0
            } else {
                qv[(qv.len() - 1) / 2]
            };
            assert_eq!(r[1], want, "case {case}");
            let m = logpolar(&offsets, &pixels, &image, &disparity, MODE_MEAN);
            assert_eq!(m[0], iv.iter().sum::<u32>());
            let sq: u64 = qv.iter().map(|&q| q as u64).sum();
            assert_eq!(m[1] as u64 | (m[2] as u64) << 32, sq);
        }
    }

    #[test]
    fn code_sum_carries_into_the_high_word() {
        let n = 5000usize;
        let image = vec![0u8; n];
        let disparity = vec![60000.0f32; n];
        let pixels: Vec<u32> = (0..n as u32).collect();
        let m = logpolar(&[0, n as u32], &pixels, &image, &disparity, MODE_MEAN);
        let q = disp_code(60000.0) as u64;
        assert_eq!(m[1] as u64 | (m[2] as u64) << 32, q * n as u64);
        assert!(m[2] > 0);
    }
}
