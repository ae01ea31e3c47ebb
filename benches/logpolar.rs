//! Log-polar foveation benchmarks.
//!
//! * `logpolar_gpu/<stat>/WxH/RxW`: `Foveator::foveate` on the GPU adapter (upload of
//!   image + disparity, one pass, one read-back; tables already on the GPU), on
//!   `synthetic_scene(W, H, 12, 1)`. Skipped (with a note) when no adapter opens.
//! * `logpolar_cpu/<stat>/WxH/RxW`: the CPU twin on the same input.
//! * `logpolar_tables/WxH/RxW`: building the sector ↔ pixel tables (once per geometry).
//!
//! Throughput is in pixels. The upload / kernel / read-back split is printed once per
//! GPU case (median and minimum of 31 profiled frames).

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::time::Duration;
use vigil::gpu::{Exec, Gpu};
use vigil::vista::fovea::{synthetic_scene, Foveator, LogPolarGeometry, LogPolarTables, Stat};

const CASES: [(usize, usize, usize, usize); 3] =
    [(640, 480, 64, 128), (640, 480, 32, 64), (320, 240, 64, 128)];

/// "median (min)" of a sample of times in ms.
fn median(mut v: Vec<f64>) -> String {
    v.sort_by(|a, b| a.total_cmp(b));
    format!("{:.3} ({:.3})", v[v.len() / 2], v[0])
}

fn bench(c: &mut Criterion) {
    let gpu = match Gpu::new() {
        Ok(g) => Some(std::sync::Arc::new(g)),
        Err(e) => {
            eprintln!("logpolar_gpu skipped: {e}");
            None
        }
    };
    for (exec, group) in [
        (gpu.clone().map(Exec::Gpu), "logpolar_gpu"),
        (Some(Exec::Cpu), "logpolar_cpu"),
    ] {
        let Some(exec) = exec else { continue };
        let mut g = c.benchmark_group(group);
        for stat in [Stat::Median, Stat::Mean] {
            for (w, h, rings, wedges) in CASES {
                let (img, disp) = synthetic_scene(w, h, 12, 1);
                let geo = LogPolarGeometry::new(rings, wedges);
                let mut f = Foveator::new(&exec);
                f.foveate(&img, &disp, &geo, stat).expect("foveate");
                if matches!(exec, Exec::Gpu(_)) {
                    let (mut u, mut k, mut r, mut ga, mut se) =
                        (vec![], vec![], vec![], vec![], vec![]);
                    for _ in 0..31 {
                        let (_, t) = f
                            .foveate_profiled(&img, &disp, &geo, stat)
                            .expect("profiled");
                        let t = t.expect("GPU timing");
                        u.push(t.upload_ms);
                        k.push(t.kernel_ms);
                        r.push(t.readback_ms);
                        ga.push(t.gather_ms);
                        se.push(t.select_ms);
                    }
                    eprintln!(
                        "{group}/{stat:?}/{w}x{h}/{rings}x{wedges} on {}: upload {} ms, kernel {} ms (gather {} + select {}), read-back {} ms",
                        exec.describe(),
                        median(u),
                        median(k),
                        median(ga),
                        median(se),
                        median(r)
                    );
                }
                g.throughput(Throughput::Elements((w * h) as u64));
                g.bench_function(
                    BenchmarkId::from_parameter(format!("{stat:?}/{w}x{h}/{rings}x{wedges}")),
                    |b| b.iter(|| black_box(f.foveate(&img, &disp, &geo, stat).expect("foveate"))),
                );
            }
        }
        g.finish();
    }
    let mut g = c.benchmark_group("logpolar_tables");
    for (w, h, rings, wedges) in CASES {
        let geo = LogPolarGeometry::new(rings, wedges);
        g.throughput(Throughput::Elements((w * h) as u64));
        g.bench_function(
            BenchmarkId::from_parameter(format!("{w}x{h}/{rings}x{wedges}")),
            |b| b.iter(|| black_box(LogPolarTables::build(w, h, &geo).expect("tables"))),
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    targets = bench
}
criterion_main!(benches);
