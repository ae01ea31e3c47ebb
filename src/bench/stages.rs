//! The timing bodies of the back-end and VISTA rows of `vigil bench` (moved here from the
//! library modules they time, which no longer carry benchmark code): the whole VISTA
//! pipeline per partition size, BK max-flow and the k-partition, MATRIX re-planning and
//! the CML associators' frame step. Every row is a [`BenchRow`]; medians come from
//! [`time_ms`] except where a stage needs its own warm-up (the CML frame steps).

use super::{cpu_row, device_name, time_ms, BenchConfig, BenchRow};
use crate::app::vista_io::VistaRunError;
use crate::gpu::kernels::logpolar::LogPolarTiming;
use crate::gpu::Exec;
use crate::pipeline::vista::{StageTiming, VistaError, VistaParams, VistaPipeline};
use crate::vista::fovea::{synthetic_scene, Foveator, LogPolarGeometry, LogPolarTables, Stat};
use crate::vista::obstacles::StereoGeometry;
use crate::vista::tracker::Tracker;
use std::time::Instant;

/// One measurement of the whole VISTA pipeline on one frame, for one partition size.
#[derive(Clone, Debug, serde::Serialize)]
pub struct VistaTiming {
    /// Regions k of the partition.
    pub k: usize,
    /// Median stage times over the repetitions (ms).
    pub timing: StageTiming,
    /// Regions actually produced and measurements passed to the tracker.
    pub regions: usize,
    /// Measurements passed to the tracker.
    pub measurements: usize,
}

/// Benchmarks the VISTA pipeline on a simulated `width × height` frame (the sign at 25 m,
/// the paper's geometry, 32 disparities) for each `k`: one warm-up, then the median of
/// `reps` runs per stage. Tracks are reset for every run, so each run is a first sighting.
pub fn vista_timings(
    exec: &Exec,
    width: usize,
    height: usize,
    ks: &[usize],
    reps: usize,
) -> Result<Vec<VistaTiming>, VistaRunError> {
    use crate::vista::sim::{Flight, FlightParams};
    let fp = FlightParams {
        start_range: 25.0,
        frames: Some(1),
        ..FlightParams::default()
    }
    .scaled(width, height);
    let flight = Flight::new(fp)?;
    let (l, r) = flight.render(0);
    let truth = flight.truth(0);
    let geo = StereoGeometry {
        f: flight.calib.f,
        cx: flight.calib.cx,
        cy: flight.calib.cy,
        baseline: flight.calib.baseline,
    };
    let mut pipe = VistaPipeline::new(exec);
    let mut out = Vec::new();
    for &k in ks {
        let mut p = VistaParams::for_width(width);
        p.partition.k = Some(k);
        let mut runs: Vec<StageTiming> = Vec::new();
        let mut last = None;
        for i in 0..=reps.max(1) {
            let mut tracker = Tracker::new(p.tracker).map_err(VistaError::from)?;
            let fo = pipe.process(&l, &r, &geo, &truth.pose, 0.0, &p, &mut tracker)?;
            if i > 0 {
                runs.push(fo.timing);
            }
            last = Some((fo.k, fo.detections.measurements.len()));
        }
        let med = |f: fn(&StageTiming) -> f64| {
            let mut v: Vec<f64> = runs.iter().map(f).collect();
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let timing = StageTiming {
            stereo: med(|t| t.stereo),
            fovea: med(|t| t.fovea),
            graph: med(|t| t.graph),
            partition: med(|t| t.partition),
            obstacles: med(|t| t.obstacles),
            tracking: med(|t| t.tracking),
            ground: med(|t| t.ground),
            extra: med(|t| t.extra),
            total: med(|t| t.total),
        };
        let (regions, measurements) = last.unwrap_or((0, 0));
        out.push(VistaTiming {
            k,
            timing,
            regions,
            measurements,
        });
    }
    Ok(out)
}

/// Segmentation rows (CPU): median-of-`reps` timings of BK on the 64×128 random grid
/// ([`crate::vista::maxflow::random_grid_network`], seed 1), the fast partition of the
/// 64×128 random grid graph ([`crate::vista::graph::random_grid_graph`], seed 1) and of
/// a synthetic 64 × 128 log-polar scene ([`crate::vista::graph::synthetic_sectors`]),
/// both k = 16, min_region = 16.
pub fn segment_rows(reps: usize) -> Vec<BenchRow> {
    use crate::vista::graph::{
        random_grid_graph, synthetic_sectors, AffinityGraph, AffinityParams,
    };
    use crate::vista::maxflow::{random_grid_network, BkSolver};
    use crate::vista::partition::{PartitionMode, PartitionParams, Partitioner};
    let n = 64 * 128;
    let row = |stage: &str, params: &str, ms: f64| {
        let per_s = n as f64 / (ms * 1e-3);
        cpu_row(
            stage.into(),
            "64x128".into(),
            params.into(),
            ms,
            per_s,
            "nodes/s",
        )
    };
    let mut out = Vec::new();
    let net = random_grid_network(1, 64, 128);
    let mut bk = BkSolver::new();
    let ms = time_ms(reps, || {
        std::hint::black_box(bk.maxflow(&net));
    });
    out.push(row("segment.bk", "random grid, 4-conn", ms));
    let params = PartitionParams {
        k: Some(16),
        max_cut: None,
        min_region: 16,
        mode: PartitionMode::Fast,
    };
    let mut p = Partitioner::new();
    let g = random_grid_graph(1, 64, 128);
    let ms = time_ms(reps, || {
        std::hint::black_box(p.run(&g, &params).expect("valid benchmark graph"));
    });
    out.push(row("segment.partition", "fast k=16 random grid", ms));
    let (i, d) = synthetic_sectors(64, 128, 12, 3);
    let ag = AffinityGraph::build(64, 128, &i, &d, &AffinityParams::default())
        .expect("valid synthetic scene");
    let ms = time_ms(reps, || {
        std::hint::black_box(p.run(&ag.graph, &params).expect("valid benchmark graph"));
    });
    out.push(row("segment.partition", "fast k=16 log-polar scene", ms));
    out
}

/// MATRIX rows (CPU): median re-planning latency (APP + ATG, ms) for 10 known obstacles,
/// both planners.
pub fn matrix_rows(reps: usize) -> Vec<BenchRow> {
    use crate::matrix::app::PlannerKind;
    use crate::matrix::sim::ReplanCase;
    let mut out = Vec::new();
    for planner in [PlannerKind::Rrt, PlannerKind::Voronoi] {
        let case = ReplanCase::new(10, planner);
        let ms = time_ms(reps, || {
            std::hint::black_box(&case.replan());
        });
        let len = case.replan().map(|(_, tr)| tr.length()).unwrap_or(0.0);
        out.push(cpu_row(
            format!("matrix.replan.{}", planner.name()),
            "10 obstacles".into(),
            format!("path {len:.0} m, ds {} m", case.atg.ds),
            ms,
            10.0 / (ms * 1e-3),
            "obstacles/s",
        ));
    }
    out
}

/// CML back-end rows (CPU): frame-step timings of the MHT and the GNN (prediction +
/// association + EKF update) on the [`crate::track::scenario::steady_state`] fixture with
/// 20 targets in view, 20 clutter returns, maps of 20 and 200 targets: the median over
/// `frames.max(10)` consecutive frames after 5 warm-up frames. The criterion version is
/// `benches/cml.rs`.
pub fn cml_rows(frames: usize) -> Vec<BenchRow> {
    use crate::track::scenario::steady_state;
    use crate::track::{Associator, Gnn, Mht, TrackerParams};
    let frames = frames.max(10);
    let mut out = Vec::new();
    for n_map in [20usize, 200] {
        let (map, seq, fov) = steady_state(1, n_map, 20, 20, 5 + frames);
        let p = TrackerParams {
            fov: Some(fov),
            ..TrackerParams::default()
        }
        .with_counts(20.0, 0.05, fov.area());
        let assocs: Vec<Box<dyn Associator>> = vec![
            Box::new(Mht::new(map.clone(), p).expect("params")),
            Box::new(Gnn::new(map, p).expect("params")),
        ];
        for mut a in assocs {
            let mut t = Vec::with_capacity(frames);
            for (k, f) in seq.iter().enumerate() {
                let s = Instant::now();
                if a.step(f).is_err() {
                    break;
                }
                if k >= 5 {
                    t.push(s.elapsed().as_secs_f64() * 1e3);
                }
            }
            if t.is_empty() {
                continue;
            }
            t.sort_by(f64::total_cmp);
            let ms = t[t.len() / 2];
            out.push(cpu_row(
                format!("cml.{}", a.name()),
                format!("map{n_map}/view20/ret40"),
                format!(
                    "K={} N={} P_D=0.9 gate=0.99",
                    a.params().max_hypotheses,
                    a.params().n_scan
                ),
                ms,
                40.0 / (ms * 1e-3),
                "returns/s",
            ));
        }
    }
    out
}

/// `vigil bench` rows: foveation of a `cfg.width × cfg.height` synthetic scene to 64 × 128
/// (median and mean; upload + passes + read-back, tables already on the device), the GPU
/// split upload / kernel / read-back (median of profiled frames, each phase submitted and
/// waited for separately), and the once-per-geometry table build.
pub fn logpolar_rows(exec: &Exec, cfg: &BenchConfig) -> Vec<BenchRow> {
    let (w, h) = (cfg.width, cfg.height);
    let (img, disp) = synthetic_scene(w, h, 12, 1);
    let geo = LogPolarGeometry::default();
    let size = format!("{w}x{h}");
    let dev = device_name(exec);
    let px = (w * h) as f64;
    let mut rows = Vec::new();
    let mut row = |stage: &str, device: &str, params: String, ms: f64| {
        rows.push(BenchRow {
            stage: stage.into(),
            device: device.into(),
            size: size.clone(),
            params,
            ms,
            throughput: px / (ms * 1e-3),
            unit: "px/s".into(),
        })
    };
    let mut f = Foveator::new(exec);
    for stat in [Stat::Median, Stat::Mean] {
        if f.foveate(&img, &disp, &geo, stat).is_err() {
            return rows;
        }
        let ms = time_ms(cfg.reps, || {
            let _ = f.foveate(&img, &disp, &geo, stat);
        });
        let name = format!("{stat:?}").to_lowercase();
        row(
            "stereo.logpolar",
            &dev,
            format!("64x128 {name}, upload→records"),
            ms,
        );
    }
    if exec.gpu().is_some() {
        let mut t: Vec<LogPolarTiming> = (0..cfg.reps.max(1))
            .filter_map(|_| f.foveate_profiled(&img, &disp, &geo, Stat::Median).ok()?.1)
            .collect();
        if !t.is_empty() {
            let mid = t.len() / 2;
            let mut med = |g: fn(&LogPolarTiming) -> f64| {
                t.sort_by(|a, b| g(a).total_cmp(&g(b)));
                g(&t[mid])
            };
            let (u, k, r) = (
                med(|t| t.upload_ms),
                med(|t| t.kernel_ms),
                med(|t| t.readback_ms),
            );
            row(
                "stereo.logpolar.upload",
                &dev,
                "64x128 median, image+disparity".into(),
                u,
            );
            row(
                "stereo.logpolar.kernel",
                &dev,
                "64x128 median, gather+select".into(),
                k,
            );
            row(
                "stereo.logpolar.readback",
                &dev,
                "64x128 median, 8192 records".into(),
                r,
            );
        }
    }
    let ms = time_ms(cfg.reps.min(5), || {
        let _ = LogPolarTables::build(w, h, &geo);
    });
    row(
        "stereo.logpolar.tables",
        "CPU",
        "64x128, once per geometry".into(),
        ms,
    );
    // The fovea as `vigil vista run` re-centres it: centre on the 4 px lattice at
    // (5/8 w, 3/8 h), R kept at the centred inscribed radius.
    let lattice = |v: usize| ((v as f64 / 4.0).round() * 4.0).max(1.0);
    let moved = LogPolarGeometry {
        centre: Some((lattice(w * 5 / 8), lattice(h * 3 / 8))),
        max_radius: Some(w.min(h) as f64 / 2.0),
        ..geo
    };
    if LogPolarTables::build(w, h, &moved).is_ok() {
        let ms = time_ms(cfg.reps.min(5), || {
            let _ = LogPolarTables::build(w, h, &moved);
        });
        row(
            "stereo.logpolar.tables",
            "CPU",
            "64x128 re-centred (5/8 w, 3/8 h), R = centred R".into(),
            ms,
        );
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_rows_on_the_cpu() {
        let cfg = BenchConfig {
            reps: 1,
            width: 160,
            height: 120,
        };
        let rows = logpolar_rows(&Exec::Cpu, &cfg);
        let stages: Vec<&str> = rows.iter().map(|r| r.stage.as_str()).collect();
        assert_eq!(
            stages,
            [
                "stereo.logpolar",
                "stereo.logpolar",
                "stereo.logpolar.tables",
                "stereo.logpolar.tables"
            ]
        );
        // Each row is one measurement of this size: a finite time, and a throughput
        // that is the image's pixels per that time (not a default or a copy).
        for r in &rows {
            assert_eq!(r.size, "160x120");
            assert!(r.ms.is_finite() && r.ms > 0.0, "{}: {} ms", r.stage, r.ms);
            let px = r.throughput * r.ms * 1e-3;
            assert!(
                (px - 160.0 * 120.0).abs() < 1e-6 * px,
                "{}: {px} px",
                r.stage
            );
            assert_eq!(r.unit, "px/s");
        }
        // The rows say what they timed: median, then mean, then the two table builds.
        assert!(rows[0].params.contains("median"), "{}", rows[0].params);
        assert!(rows[1].params.contains("mean"), "{}", rows[1].params);
        assert_eq!(rows[2].device, "CPU");
        assert!(rows[3].params.contains("re-centred"), "{}", rows[3].params);
        // Foveating a 160×120 pair on the CPU takes far less than a second; a stuck or
        // mis-scaled timer (seconds reported as ms) would not.
        assert!(rows.iter().all(|r| r.ms < 5_000.0));
    }
}
