//! VISTA benchmarks: the whole pipeline (SAD stereo 32 disparities → fovea → affinity graph
//! → k-partition → obstacles → tracker) on a simulated 640×480 frame, per stage and for
//! k = 4 … 24 (wall time, median of runs; GPU stages on the adapter `Exec::auto` opens),
//! and the CPU stages (obstacles + tracker) with criterion. `cargo bench --bench vista`.

use criterion::{Criterion, Throughput};
use vigil::bench::vista_timings;
use vigil::gpu::Exec;

fn main() {
    let (exec, why) = Exec::auto().expect("exec");
    if let Some(why) = why {
        eprintln!("no GPU ({why}): running the CPU reference kernels");
    }
    let reps: usize = std::env::var("VIGIL_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(9);
    println!("device: {}", exec.describe());
    let ts = vista_timings(&exec, 640, 480, &[4, 8, 12, 16, 24], reps).expect("bench");
    for t in &ts {
        let s = &t.timing;
        println!(
            "vista 640x480 nd=32 k={:<2} total {:>7.2} ms ({:>5.1} Hz) | stereo {:.2} fovea {:.2} graph {:.2} partition {:.2} obstacles {:.3} tracking {:.3} ms | regions {} measurements {}",
            t.k, s.total, 1e3 / s.total, s.stereo, s.fovea, s.graph, s.partition, s.obstacles, s.tracking, t.regions, t.measurements
        );
    }
    if let Some(t) = ts.iter().find(|t| t.k == 12) {
        let s = &t.timing;
        let pct = |x: f64| 100.0 * x / s.total;
        println!(
            "share at k=12: stereo {:.0}% fovea {:.0}% graph {:.0}% partition {:.0}% obstacles {:.1}% tracking {:.2}%",
            pct(s.stereo), pct(s.fovea), pct(s.graph), pct(s.partition), pct(s.obstacles), pct(s.tracking)
        );
    }
    if std::env::var("VIGIL_BENCH_GPU_ONLY").is_ok() {
        return;
    }
    // CPU stages with criterion: obstacle detection + tracking on a segmented frame.
    use vigil::vista::obstacles::{
        detect, CameraPose, ObstacleParams, SectorGrid, SegmentedFrame, StereoGeometry,
    };
    use vigil::vista::tracker::{Tracker, TrackerParams};
    let (rings, wedges) = (32usize, 64usize);
    let n = rings * wedges;
    let grid = SectorGrid {
        rings,
        wedges,
        centres: (0..n)
            .map(|p| [(p % wedges) as f32 * 5.0, (p / wedges) as f32 * 7.0])
            .collect(),
        areas: vec![4.0; n],
    };
    let labels: Vec<u32> = (0..n)
        .map(|p| ((p / wedges) / 4 * 2 + (p % wedges) / 32) as u32)
        .collect();
    let intensity: Vec<f32> = labels.iter().map(|&l| 40.0 + 10.0 * l as f32).collect();
    let disparity: Vec<f32> = labels.iter().map(|&l| 2.0 + l as f32 * 0.5).collect();
    let frame = SegmentedFrame {
        grid: &grid,
        labels: &labels,
        intensity: &intensity,
        disparity: &disparity,
    };
    let geo = StereoGeometry {
        f: 635.0,
        cx: 160.0,
        cy: 112.0,
        baseline: 0.2,
    };
    let pose = CameraPose {
        position: [0.0, -30.0, 6.0],
        heading_deg: 0.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
    };
    let op = ObstacleParams::default();
    let mut c = Criterion::default().configure_from_args();
    let mut g = c.benchmark_group("vista.cpu");
    g.throughput(Throughput::Elements(n as u64));
    g.sample_size(20);
    g.bench_function("obstacles 32x64 sectors 16 regions", |b| {
        b.iter(|| detect(&frame, &geo, &pose, &op).unwrap())
    });
    let det = detect(&frame, &geo, &pose, &op).unwrap();
    g.bench_function("tracker step", |b| {
        let mut tr = Tracker::new(TrackerParams::default()).unwrap();
        let mut t = 0.0;
        b.iter(|| {
            t += 0.2;
            tr.step(t, &pose, &det.measurements, &op).unwrap()
        })
    });
    g.finish();
    c.final_summary();
}
