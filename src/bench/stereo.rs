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

/// Same-run comparison of match-kernel shapes (`VIGIL_SAD_AB=v1,pwmxc,…`, see
/// [`crate::gpu::kernels::sad::MatchVariant::parse`]): 640×480, D = 32 and 64 (or the
/// list in `VIGIL_SAD_AB_ND`), 9×9, L/R check, the bench pair. Repetitions are interleaved (shape 1, shape 2, …, shape 1, …);
/// each row is the median GPU time (timestamp queries) of one pass of one shape. The
/// disparities of every shape must equal the first shape's bit for bit, else the row
/// fails.
pub fn ab_rows(exec: &Exec, reps: usize, shapes: &[String]) -> Vec<BenchRow> {
    use crate::gpu::kernels::sad::{GpuSad, MatchVariant};
    use crate::gpu::{PassTimer, ReadbackRing};
    let dev = device_name(exec);
    let Some(g) = exec.gpu() else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let (w, h) = (640usize, 480usize);
    let (l, r) = synthetic_pair(w, h, 6, 1);
    let nds: Vec<u32> = match std::env::var("VIGIL_SAD_AB_ND") {
        Ok(v) => v.split(',').filter_map(|s| s.parse().ok()).collect(),
        Err(_) => vec![32, 64],
    };
    for nd in nds {
        let p = SadParams {
            num_disp: nd,
            block: 9,
            ..Default::default()
        };
        let u = p.uniform(w, h);
        // (shape name, matcher, GPU times per pass, disparity bits of the last run)
        type Run = (String, GpuSad, Vec<Vec<f64>>, Option<Vec<u32>>);
        let mut runs: Vec<Run> = Vec::new();
        for s in shapes {
            let Some(v) = MatchVariant::parse(s) else {
                eprintln!("VIGIL_SAD_AB: `{s}` is not a shape name");
                continue;
            };
            let mut m = GpuSad::new(g.clone());
            m.set_variant(v);
            runs.push((s.clone(), m, vec![Vec::new(); 3], None));
        }
        let Some(mut timer) = PassTimer::new(g, 4) else {
            return Vec::new();
        };
        let mut ring = ReadbackRing::new(g.clone(), "vigil.bench.sad_ab");
        for rep in 0..reps + 1 {
            for (_, m, times, disp) in runs.iter_mut() {
                let res = (|| -> Result<(), crate::error::GpuError> {
                    m.upload(&l, &r)?;
                    let mut enc = g.encoder("vigil.bench.sad_ab");
                    timer.reset();
                    m.record(&mut enc, w, h, &u, Some(&mut timer))?;
                    let f = m.frame().expect("recorded");
                    let px = (w * h * 4) as u64;
                    let region = timer.resolve(&mut enc);
                    let t = ring.stage(&mut enc, &[region, (f.disp, 0, px)])?;
                    let idx = g.submit(enc.finish());
                    ring.map(&t, idx);
                    let got = ring.read(t)?;
                    if rep > 0 {
                        for (i, pt) in timer.decode(&got[0]).iter().enumerate().take(3) {
                            times[i].push(pt.ms);
                        }
                    }
                    *disp = Some(bytemuck::pod_collect_to_vec(&got[1]));
                    Ok(())
                })();
                if let Err(e) = res {
                    eprintln!("VIGIL_SAD_AB: {e}");
                    // A read-back that failed keeps its staging slot mapped: start afresh.
                    ring = ReadbackRing::new(g.clone(), "vigil.bench.sad_ab");
                    let _ = g.wait();
                }
            }
        }
        let first = runs.first().and_then(|r| r.3.clone());
        for (name, _, times, disp) in runs.iter_mut() {
            let same = disp.is_some() && *disp == first;
            for (i, pass) in ["prefilter", "match", "check"].iter().enumerate() {
                let t = &mut times[i];
                t.sort_by(|a, b| a.total_cmp(b));
                let ms = if !t.is_empty() {
                    t[t.len() / 2]
                } else {
                    f64::NAN
                };
                out.push(BenchRow {
                    stage: format!("stereo.sad.{pass}[{name}]"),
                    device: dev.clone(),
                    size: format!("{w}x{h}"),
                    params: format!(
                        "nd={nd} block=9 lr_tol=1, GPU timestamps, {} shapes interleaved{}",
                        shapes.len(),
                        if same { "" } else { ", OUTPUT DIFFERS" }
                    ),
                    ms,
                    throughput: (w * h) as f64 * nd as f64 / (ms * 1e-3),
                    unit: "px·d/s".into(),
                });
            }
        }
    }
    out
}
