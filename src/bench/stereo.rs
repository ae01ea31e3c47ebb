//! Stereo rows of `vigil bench` (and benches/stereo.rs): SAD matching wall time around
//! upload + submit + read-back on synthetic textured pairs.

use super::{device_name, time_ms, BenchRow};
use crate::gpu::Exec;
use crate::image::Gray8;
use crate::stereo::{SadParams, StereoMatcher};

/// A deterministic textured pair: the left view is seeded noise smoothed over 2×2, the
/// right view is the left shifted by `disp` px, with a central box shifted by 2·disp
/// (a nearer object). Ground truth: `disp` or `2·disp` at left pixel x.
pub fn synthetic_pair(width: usize, height: usize, disp: usize, seed: u64) -> (Gray8, Gray8) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let tw = width + 4 * disp + 2;
    let noise: Vec<u8> = (0..tw * (height + 1)).map(|_| rng.gen()).collect();
    let tex = |u: usize, y: usize| -> u8 {
        let a = noise[y * tw + u] as u32 + noise[y * tw + u + 1] as u32;
        let b = noise[(y + 1) * tw + u] as u32 + noise[(y + 1) * tw + u + 1] as u32;
        ((a + b) / 4) as u8
    };
    let mut left = Gray8::new(width, height).expect("bench size");
    let mut right = Gray8::new(width, height).expect("bench size");
    let inside = |x: usize, y: usize| {
        x >= width / 3 && x < 2 * width / 3 && y >= height / 3 && y < 2 * height / 3
    };
    for y in 0..height {
        for x in 0..width {
            left.set(x, y, tex(x + 2 * disp, y));
        }
        for xr in 0..width {
            // The right pixel sees the left pixel x = xr + d.
            let d = if inside(xr + 2 * disp, y) {
                2 * disp
            } else {
                disp
            };
            right.set(xr, y, tex(xr + 2 * disp + d, y));
        }
    }
    (left, right)
}

/// SAD rows: 640×480 with 32, 64, 128 disparities and 1280×960 with 32 (9×9, L/R check).
pub fn rows(exec: &Exec, reps: usize) -> Vec<BenchRow> {
    let dev = device_name(exec);
    let mut out = Vec::new();
    let cases: &[(usize, usize, u32)] = match exec {
        Exec::Gpu(_) => &[
            (640, 480, 32),
            (640, 480, 64),
            (640, 480, 128),
            (1280, 960, 32),
        ],
        Exec::Cpu => &[(320, 240, 32)],
    };
    for &(w, h, nd) in cases {
        let (l, r) = synthetic_pair(w, h, 6, 1);
        let p = SadParams {
            num_disp: nd,
            block: 9,
            ..Default::default()
        };
        let mut m = StereoMatcher::new(exec);
        let ms = time_ms(reps, || {
            let _ = m.compute(&l, &r, &p);
        });
        out.push(BenchRow {
            stage: "stereo.sad".into(),
            device: dev.clone(),
            size: format!("{w}x{h}"),
            params: format!(
                "nd={nd} block=9 lr_tol=1 xsobel cap=31 uniq=15% subpixel, upload+read-back"
            ),
            ms,
            throughput: (w * h) as f64 * nd as f64 / (ms * 1e-3),
            unit: "px·d/s".into(),
        });
    }
    out
}
