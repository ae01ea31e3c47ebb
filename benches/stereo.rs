//! Stereo benchmarks: GPU SAD (wall time around upload + submit + read-back, median of
//! runs) at 640×480 with 32 / 64 / 128 disparities and 1280×960, and the CPU twin with
//! criterion on a small frame. `cargo bench --bench stereo`.

use criterion::{Criterion, Throughput};
use vigil::gpu::Exec;
use vigil::stereo::{SadParams, StereoMatcher};

fn main() {
    let (exec, why) = Exec::auto().expect("exec");
    if let Some(why) = why {
        eprintln!("no GPU ({why}): GPU rows skipped");
    }
    let reps: usize = std::env::var("VIGIL_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(15);
    if let Ok(list) = std::env::var("VIGIL_SAD_AB") {
        // Same-run comparison of match-kernel shapes, e.g. VIGIL_SAD_AB=v1,pwum.
        let shapes: Vec<String> = list.split(',').map(|s| s.trim().to_string()).collect();
        for r in vigil::bench::sad_ab_rows(&exec, reps, &shapes) {
            println!(
                "{:<30} {:>9.3} ms  {:<10} {}",
                r.stage, r.ms, r.size, r.params
            );
        }
        return;
    }
    if exec.gpu().is_some() {
        for r in vigil::bench::stereo_rows(&exec, reps) {
            println!(
                "{:<14} {:>9.2} ms  {:<10} {:<28} {}",
                r.stage, r.ms, r.size, r.device, r.params
            );
        }
    }
    if std::env::var("VIGIL_BENCH_GPU_ONLY").is_ok() {
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    let (l, r) = vigil::bench::synthetic_stereo(160, 120, 8, 3);
    let mut g = c.benchmark_group("stereo.cpu");
    g.throughput(Throughput::Elements(160 * 120 * 32));
    g.sample_size(10);
    let p = SadParams {
        num_disp: 32,
        ..Default::default()
    };
    let mut m = StereoMatcher::new(&Exec::Cpu);
    g.bench_function("sad 160x120 nd=32 9x9 lr", |b| {
        b.iter(|| m.compute(&l, &r, &p).unwrap())
    });
    g.finish();
    c.final_summary();
}
