//! Sonar front-end kernels on 640×480: GPU (current adapter, wall time around submit +
//! read-back) and the CPU reference. `cargo bench --bench kernels`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use vigil::frontend::{FrontEnd, FrontEndParams, Readback};
use vigil::gpu::kernels::frontend::{GpuFrontEnd, Stages};
use vigil::gpu::Exec;

fn bench(c: &mut Criterion) {
    let (w, h) = (640, 480);
    let img = vigil::bench::synthetic_sonar(w, h, 1);
    let (exec, why) = Exec::auto().expect("exec");
    let adapter = exec.describe();
    if let Some(why) = why {
        eprintln!("no GPU ({why}): GPU benches skipped");
    }
    let mut g = c.benchmark_group(format!("frontend 640x480 [{adapter}]"));
    g.throughput(Throughput::Elements((w * h) as u64));
    g.sample_size(30);
    if let Exec::Gpu(gpu) = &exec {
        let mut fe = GpuFrontEnd::new(gpu.clone());
        for k in [3u32, 5, 7, 9] {
            let p = FrontEndParams {
                median: k,
                ..Default::default()
            };
            g.bench_function(format!("gpu median k={k}"), |b| {
                b.iter(|| {
                    fe.run(&img, &p, Readback::default(), Stages::MedianOnly)
                        .unwrap()
                })
            });
        }
        // The fused median + histogram pass against the two separate passes.
        let p = FrontEndParams::default();
        for fuse in [true, false] {
            fe.fuse_median_histogram = fuse;
            g.bench_function(
                format!("gpu front end passes, fused median+histogram={fuse}"),
                |b| b.iter(|| fe.run(&img, &p, Readback::default(), Stages::All).unwrap()),
            );
        }
        let mut fe = FrontEnd::new(&exec);
        g.bench_function("gpu front end (median 5, 97%/99%)", |b| {
            b.iter(|| fe.run(&img, &p, Readback::default()).unwrap())
        });
    }
    let p = FrontEndParams::default();
    g.bench_function("cpu median k=5", |b| {
        b.iter(|| vigil::cpu::median::median(&img, 5))
    });
    g.bench_function("cpu front end (median 5, 97%/99%)", |b| {
        b.iter(|| vigil::cpu::frontend::run(&img, &p, Readback::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
