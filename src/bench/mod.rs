//! Stage timings for `vigil bench`: each stage's time and throughput on the current adapter.
//!
//! Every pipeline stage adds a function here returning [`BenchRow`]s; [`run_all`] calls them
//! all. Times are wall time around submit + read-back (GPU) or the call (CPU), the median of
//! `reps` runs after one warm-up, so they include upload and read-back where a stage has them.

mod stages;
mod stereo;

pub use stages::{cml_rows, logpolar_rows, matrix_rows, segment_rows, vista_timings, VistaTiming};
pub use stereo::ab_rows as sad_ab_rows;
pub use stereo::synthetic_pair as synthetic_stereo;

use crate::gpu::Exec;
use std::time::Instant;

/// One line of the bench table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchRow {
    /// Stage name, e.g. `sonar.median` or `stereo.sad`.
    pub stage: String,
    /// Where it ran: adapter name or `CPU`.
    pub device: String,
    /// Frame or problem size, e.g. `640x480`.
    pub size: String,
    /// Parameters, e.g. `k=5`.
    pub params: String,
    /// Median time per call in milliseconds.
    pub ms: f64,
    /// Items per second (pixels, nodes, targets…) with its unit.
    pub throughput: f64,
    /// Unit of `throughput` (e.g. "Mpx/s").
    pub unit: String,
}

/// Benchmark settings.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Timed repetitions per row (the median is reported).
    pub reps: usize,
    /// Frame width (px).
    pub width: usize,
    /// Frame height (px).
    pub height: usize,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            reps: 15,
            width: 640,
            height: 480,
        }
    }
}

/// A row for a stage timed on the CPU.
pub(crate) fn cpu_row(
    stage: String,
    size: String,
    params: String,
    ms: f64,
    throughput: f64,
    unit: &str,
) -> BenchRow {
    BenchRow {
        stage,
        device: "CPU".into(),
        size,
        params,
        ms,
        throughput,
        unit: unit.into(),
    }
}

/// Median wall time of `f` over `reps` runs after one warm-up, in ms.
pub(crate) fn time_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

/// As `time_ms` for a fallible stage: the first error ends the timing and is returned
/// (a failing call returns at once, and timing it would report a fake 0 ms).
pub fn time_ms_try<E: std::fmt::Display>(
    reps: usize,
    mut f: impl FnMut() -> Result<(), E>,
) -> Result<f64, String> {
    let mut err = None;
    let ms = time_ms(reps, || {
        if err.is_none() {
            if let Err(e) = f() {
                err = Some(e.to_string());
            }
        }
    });
    match err {
        Some(e) => Err(e),
        None => Ok(ms),
    }
}

/// A row for a stage that failed: `ms` and `throughput` are NaN (`null` in JSON, `failed`
/// in the table) and `params` holds the error.
pub fn failed_row(stage: &str, device: &str, size: &str, err: &str) -> BenchRow {
    BenchRow {
        stage: stage.into(),
        device: device.into(),
        size: size.into(),
        params: format!("FAILED: {err}"),
        ms: f64::NAN,
        throughput: f64::NAN,
        unit: String::new(),
    }
}

/// Device label for rows.
pub(crate) fn device_name(exec: &Exec) -> String {
    match exec {
        Exec::Gpu(g) => g.info.name.clone(),
        Exec::Cpu => "CPU".into(),
    }
}

/// A deterministic sonar-like test frame: speckled background with bright blobs.
pub fn synthetic_sonar(width: usize, height: usize, seed: u64) -> crate::image::Gray8 {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut img = crate::image::Gray8::new(width, height).expect("bench size");
    for v in img.data.iter_mut() {
        // Rayleigh-like speckle.
        let u: f64 = rng.gen_range(1e-6..1.0);
        *v = ((-2.0 * u.ln()).sqrt() * 40.0).min(255.0) as u8;
    }
    for _ in 0..(width * height / 6000).max(3) {
        let (cx, cy) = (
            rng.gen_range(0..width) as i64,
            rng.gen_range(0..height) as i64,
        );
        let r = rng.gen_range(2..9) as i64;
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                if (x - cx).pow(2) + (y - cy).pow(2) <= r * r
                    && x >= 0
                    && y >= 0
                    && (x as usize) < width
                    && (y as usize) < height
                {
                    let v = img.get(x as usize, y as usize);
                    img.set(x as usize, y as usize, v.saturating_add(150));
                }
            }
        }
    }
    img
}

/// Median GPU time of every front-end pass over `reps` timed runs after one warm-up
/// (timestamp queries), in pass order; `None` when the adapter has no timestamps.
fn pass_medians(
    g: &std::sync::Arc<crate::gpu::Gpu>,
    img: &crate::image::Gray8,
    p: &crate::frontend::FrontEndParams,
    stages: crate::gpu::kernels::frontend::Stages,
    reps: usize,
) -> Option<Vec<(&'static str, f64)>> {
    use crate::frontend::Readback;
    let mut fe = crate::gpu::kernels::frontend::GpuFrontEnd::new(g.clone());
    if !fe.enable_timing() {
        return None;
    }
    let mut per_pass: Vec<(&'static str, Vec<f64>)> = Vec::new();
    for rep in 0..reps.max(1) + 1 {
        if fe.run(img, p, Readback::default(), stages).is_err() {
            break;
        }
        if rep == 0 {
            continue;
        }
        for (i, (name, ms)) in fe.last_pass_ms.iter().enumerate() {
            if per_pass.len() <= i {
                per_pass.push((name, Vec::new()));
            }
            per_pass[i].1.push(*ms);
        }
    }
    Some(
        per_pass
            .into_iter()
            .map(|(name, mut v)| {
                v.sort_by(|a, b| a.total_cmp(b));
                (name, v[v.len() / 2])
            })
            .collect(),
    )
}

/// Front-end stages: median 5×5 alone and the whole front end (upload → blob list).
pub(crate) fn frontend_rows(exec: &Exec, cfg: &BenchConfig) -> Vec<BenchRow> {
    use crate::frontend::{FrontEnd, FrontEndParams, Readback};
    let img = synthetic_sonar(cfg.width, cfg.height, 1);
    let px = (cfg.width * cfg.height) as f64;
    let size = format!("{}x{}", cfg.width, cfg.height);
    let mut rows = Vec::new();
    let dev = device_name(exec);
    let mut row = |stage: &str, params: String, ms: Result<f64, String>| {
        rows.push(match ms {
            Ok(ms) => BenchRow {
                stage: stage.into(),
                device: dev.clone(),
                size: size.clone(),
                params,
                ms,
                throughput: px / (ms.max(1e-9) * 1e-3),
                unit: "px/s".into(),
            },
            Err(e) => failed_row(stage, &dev, &size, &e),
        })
    };
    for k in [3u32, 5, 7] {
        let p = FrontEndParams {
            median: k,
            ..Default::default()
        };
        let ms = match exec {
            Exec::Gpu(g) => {
                let mut fe = crate::gpu::kernels::frontend::GpuFrontEnd::new(g.clone());
                let stages = crate::gpu::kernels::frontend::Stages::MedianOnly;
                time_ms_try(cfg.reps, || {
                    fe.run(&img, &p, Readback::default(), stages).map(|_| ())
                })
            }
            Exec::Cpu => Ok(time_ms(cfg.reps, || {
                let _ = crate::cpu::median::median(&img, k);
            })),
        };
        row("sonar.median", format!("k={k}, upload+read-back"), ms);
    }
    // The median pass alone (GPU timestamps): what the upload, submit and read-back add to
    // the k = 5 row above is the difference.
    if let Exec::Gpu(g) = exec {
        let p = FrontEndParams {
            median: 5,
            ..Default::default()
        };
        let stages = crate::gpu::kernels::frontend::Stages::MedianOnly;
        if let Some(passes) = pass_medians(g, &img, &p, stages, cfg.reps) {
            let ms = passes
                .iter()
                .find(|(n, _)| *n == "median")
                .map(|x| x.1)
                .ok_or_else(|| "no median pass timestamps".to_string());
            row("sonar.median.kernel", "GPU timestamps, k=5".into(), ms);
        }
    }
    let p = FrontEndParams::default();
    let mut fe = FrontEnd::new(exec);
    let ms = time_ms_try(cfg.reps, || {
        fe.run(&img, &p, Readback::default()).map(|_| ())
    });
    row(
        "sonar.frontend",
        format!("median k={} low=97% high=99%, upload→blob list", p.median),
        ms,
    );
    // Per-pass GPU time from timestamp queries, where the adapter has them.
    if let Exec::Gpu(g) = exec {
        let stages = crate::gpu::kernels::frontend::Stages::All;
        if let Some(per_pass) = pass_medians(g, &img, &p, stages, cfg.reps) {
            let mut total = 0.0;
            for (name, ms) in per_pass {
                total += ms;
                row(
                    &format!("sonar.{name}"),
                    "GPU timestamps, k=5".into(),
                    Ok(ms),
                );
            }
            if total > 0.0 {
                row(
                    "sonar.passes_total",
                    "sum of GPU pass times".into(),
                    Ok(total),
                );
            }
        }
    }
    rows
}

/// Every stage vigil has, in pipeline order.
pub fn run_all(exec: &Exec, cfg: &BenchConfig) -> Vec<BenchRow> {
    let mut rows = Vec::new();
    rows.extend(frontend_rows(exec, cfg));
    rows.extend(stereo_rows(exec, cfg.reps));
    rows.extend(cml_rows(cfg.reps));
    rows.extend(logpolar_rows(exec, cfg));
    rows.extend(segment_rows(cfg.reps));
    rows.extend(matrix_rows(cfg.reps));
    rows.extend(vista_rows(exec, cfg));
    rows.extend(throughput_rows(exec, cfg));
    rows
}

/// Frames in a throughput sequence: 100, or `VIGIL_BENCH_SEQ` (≥ 1) when set.
pub(crate) fn seq_frames() -> usize {
    std::env::var("VIGIL_BENCH_SEQ")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n >= 1)
        .unwrap_or(100)
}

/// Throughput rows (`*.seq`): frames/s over a sequence of [`seq_frames`] distinct
/// frames (prepared before the clock starts), run back to back through one reused
/// pipeline, beside the latency rows (median of single calls). Sonar front end
/// (synthetic sonar frames, seeds 1…N; two frames in flight unless `VIGIL_OVERLAP=0`), SAD D = 32 (synthetic pairs, seeds 1…N) and the
/// whole VISTA frame at k = 12 (a simulated approach from 60 m to 20 m in N frames,
/// one tracker). `ms` is
/// the mean time per frame (total / N). A failing frame ends the sequence and the row
/// reads `failed`.
pub(crate) fn throughput_rows(exec: &Exec, cfg: &BenchConfig) -> Vec<BenchRow> {
    use crate::frontend::{FrontEnd, FrontEndParams};
    let n = seq_frames();
    let dev = device_name(exec);
    let size = format!("{}x{}", cfg.width, cfg.height);
    let mut rows = Vec::new();
    let mut row = |stage: &str, params: String, total_ms: Result<f64, String>| {
        rows.push(match total_ms {
            Ok(t) => BenchRow {
                stage: stage.into(),
                device: dev.clone(),
                size: size.clone(),
                params,
                ms: t / n as f64,
                throughput: n as f64 / (t.max(1e-9) * 1e-3),
                unit: "frames/s".into(),
            },
            Err(e) => failed_row(stage, &dev, &size, &e),
        })
    };
    let timed = |f: &mut dyn FnMut(usize) -> Result<(), String>| -> Result<f64, String> {
        f(0)?; // warm-up (pipelines, buffers) on the first frame
        let s = Instant::now();
        for i in 0..n {
            f(i)?;
        }
        Ok(s.elapsed().as_secs_f64() * 1e3)
    };
    // Sonar front end.
    let frames: Vec<_> = (0..n)
        .map(|i| synthetic_sonar(cfg.width, cfg.height, 1 + i as u64))
        .collect();
    let p = FrontEndParams::default();
    let mut fe = FrontEnd::new(exec);
    let overlap = crate::frontend::overlap_enabled();
    let t = frontend_seq_ms(&mut fe, &frames, &p, overlap).map_err(|e| e.to_string());
    row(
        "sonar.frontend.seq",
        format!(
            "{n} frames, median k={}, upload→blob list, overlap {}",
            p.median,
            if overlap { "on" } else { "off" }
        ),
        t,
    );
    drop(frames);
    // SAD D = 32.
    let pairs: Vec<_> = (0..n)
        .map(|i| synthetic_stereo(cfg.width, cfg.height, 6, 1 + i as u64))
        .collect();
    let sp = crate::stereo::SadParams {
        num_disp: 32,
        block: 9,
        ..Default::default()
    };
    let mut m = crate::stereo::StereoMatcher::new(exec);
    let t = timed(&mut |i| {
        m.compute(&pairs[i].0, &pairs[i].1, &sp)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    row(
        "stereo.sad.seq",
        format!("{n} frames, nd=32 block=9, upload+read-back"),
        t,
    );
    drop(pairs);
    // Whole VISTA frame, k = 12, on a simulated flight.
    let t = vista_seq_ms(exec, cfg, n);
    row(
        "vista.total.seq",
        format!("{n} frames, k=12 nd=32, one tracker"),
        t,
    );
    rows
}

/// The sonar front end over `frames` back to back (after a warm-up frame); with `overlap`,
/// frame i + 1 is submitted before frame i is collected (two frames in flight).
fn frontend_seq_ms(
    fe: &mut crate::frontend::FrontEnd,
    frames: &[crate::image::Gray8],
    p: &crate::frontend::FrontEndParams,
    overlap: bool,
) -> Result<f64, crate::frontend::FrontEndError> {
    let rb = crate::frontend::Readback::default();
    if let Some(f) = frames.first() {
        fe.run(f, p, rb)?; // warm-up (pipelines, buffers)
    }
    let s = Instant::now();
    if overlap {
        let mut next = frames.first().map(|f| fe.submit(f, p, rb)).transpose()?;
        for i in 0..frames.len() {
            let cur = next.take().expect("submitted");
            if let Some(f) = frames.get(i + 1) {
                next = Some(fe.submit(f, p, rb)?);
            }
            fe.collect(cur)?;
        }
    } else {
        for f in frames {
            fe.run(f, p, rb)?;
        }
    }
    Ok(s.elapsed().as_secs_f64() * 1e3)
}

fn vista_seq_ms(exec: &Exec, cfg: &BenchConfig, n: usize) -> Result<f64, String> {
    use crate::pipeline::vista::{VistaParams, VistaPipeline};
    use crate::vista::obstacles::StereoGeometry;
    use crate::vista::sim::{Flight, FlightParams};
    use crate::vista::tracker::Tracker;
    // The approach from 60 m to 20 m in n frames (the frame rate follows).
    let d = FlightParams::default();
    let fp = FlightParams {
        start_range: 60.0,
        fps: d.speed * n as f64 / 40.0,
        frames: Some(n),
        ..d
    }
    .scaled(cfg.width, cfg.height);
    let flight = Flight::new(fp).map_err(|e| e.to_string())?;
    let frames: Vec<_> = (0..n)
        .map(|k| (flight.render(k), flight.truth(k)))
        .collect();
    let geo = StereoGeometry {
        f: flight.calib.f,
        cx: flight.calib.cx,
        cy: flight.calib.cy,
        baseline: flight.calib.baseline,
    };
    let mut p = VistaParams::for_width(cfg.width);
    p.partition.k = Some(12);
    let mut pipe = VistaPipeline::new(exec);
    let mut run = |tracker: &mut Tracker, k: usize| -> Result<(), String> {
        let ((l, r), truth) = &frames[k];
        pipe.process(l, r, &geo, &truth.pose, truth.t, &p, tracker)
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    let mut warm = Tracker::new(p.tracker).map_err(|e| e.to_string())?;
    run(&mut warm, 0)?;
    let mut tracker = Tracker::new(p.tracker).map_err(|e| e.to_string())?;
    let s = Instant::now();
    for k in 0..n {
        run(&mut tracker, k)?;
    }
    Ok(s.elapsed().as_secs_f64() * 1e3)
}

/// VISTA rows: every stage of the whole pipeline on a simulated frame (32 disparities)
/// at k = 12, and the total for k = 4 … 24, see [`vista_timings`].
pub(crate) fn vista_rows(exec: &Exec, cfg: &BenchConfig) -> Vec<BenchRow> {
    let dev = device_name(exec);
    let size = format!("{}x{}", cfg.width, cfg.height);
    let ks = [4, 8, 12, 16, 24];
    let ts = match vista_timings(exec, cfg.width, cfg.height, &ks, cfg.reps) {
        Ok(ts) => ts,
        // Reported, not dropped: a missing row would read as "no VISTA stage".
        Err(e) => return vec![failed_row("vista.total", &dev, &size, &e.to_string())],
    };
    let mut rows = Vec::new();
    let row = |stage: &str, params: String, ms: f64| BenchRow {
        stage: stage.into(),
        device: dev.clone(),
        size: size.clone(),
        params,
        ms,
        throughput: 1e3 / ms.max(1e-9),
        unit: "frames/s".into(),
    };
    if let Some(t) = ts.iter().find(|t| t.k == 12) {
        let s = &t.timing;
        for (name, ms) in [
            ("vista.stereo", s.stereo),
            ("vista.fovea", s.fovea),
            ("vista.graph", s.graph),
            ("vista.partition", s.partition),
            ("vista.obstacles", s.obstacles),
            ("vista.tracking", s.tracking),
        ] {
            rows.push(row(
                name,
                format!("k=12 nd=32 share={:.0}%", 100.0 * ms / s.total.max(1e-9)),
                ms,
            ));
        }
    }
    for t in &ts {
        rows.push(row(
            "vista.total",
            format!("k={} nd=32", t.k),
            t.timing.total,
        ));
    }
    rows
}

/// Stereo SAD rows (see `stereo`).
pub fn stereo_rows(exec: &Exec, reps: usize) -> Vec<BenchRow> {
    stereo::rows(exec, reps)
}

/// The table as text.
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = format!(
        "{:<22} {:>10} {:>14}  {:<10} {:<30} {}\n",
        "stage", "ms", "throughput", "size", "device", "params"
    );
    for r in rows {
        if r.ms.is_nan() {
            s.push_str(&format!(
                "{:<22} {:>10} {:>14}  {:<10} {:<30} {}\n",
                r.stage, "failed", "-", r.size, r.device, r.params
            ));
            continue;
        }
        s.push_str(&format!(
            "{:<22} {:>10.3} {:>10.3e} {:<3}  {:<10} {:<30} {}\n",
            r.stage, r.ms, r.throughput, r.unit, r.size, r.device, r.params
        ));
    }
    s
}
