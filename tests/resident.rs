//! The resident GPU frame path of VISTA (issue 13): one submit and one read-back per frame
//! at 640×480, results identical to the CPU reference, and with a calibration that needs
//! rectification the fovea and the panels take the rectified left image.

mod common;

use vigil::gpu::{Exec, GpuCounters};
use vigil::image::{Gray8, GrayF32};
use vigil::pipeline::vista::{FrameOutput, VistaParams, VistaPipeline};
use vigil::stereo::{Calibration, Rectification};
use vigil::vista::fovea::Foveator;
use vigil::vista::obstacles::{CameraPose, StereoGeometry};
use vigil::vista::sim::{Flight, FlightParams};
use vigil::vista::tracker::Tracker;

fn flight(w: usize, h: usize, frames: usize) -> Flight {
    let fp = FlightParams {
        start_range: 30.0,
        frames: Some(frames),
        ..FlightParams::default()
    }
    .scaled(w, h);
    Flight::new(fp).unwrap()
}

fn geo(f: &Flight) -> StereoGeometry {
    StereoGeometry {
        f: f.calib.f,
        cx: f.calib.cx,
        cy: f.calib.cy,
        baseline: f.calib.baseline,
    }
}

/// Two foveas bit for bit: sector intensities, disparities and valid counts.
fn same_fovea(a: &vigil::vista::fovea::Fovea, b: &vigil::vista::fovea::Fovea, what: &str) {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.intensity), bits(&b.intensity), "{what} intensity");
    assert_eq!(bits(&a.disparity), bits(&b.disparity), "{what} disparity");
    assert_eq!(a.valid, b.valid, "{what} valid counts");
}

fn same_output(a: &FrameOutput, b: &FrameOutput, what: &str) {
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&a.disparity.data),
        bits(&b.disparity.data),
        "{what}: disparity"
    );
    assert_eq!(
        bits(&a.disparity.confidence),
        bits(&b.disparity.confidence),
        "{what}: confidence"
    );
    same_fovea(&a.fovea, &b.fovea, &format!("{what}: fovea"));
    assert_eq!(a.labels, b.labels, "{what}: labels");
    assert_eq!(a.rectified_left, b.rectified_left, "{what}: rectified left");
    let obs = |o: &FrameOutput| vigil::app::vista_io::obstacle_csv_rows(0, &o.obstacles);
    assert_eq!(obs(a), obs(b), "{what}: obstacles");
    assert_eq!(
        a.extra.is_some(),
        b.extra.is_some(),
        "{what}: extra fovea present"
    );
    if let (Some(x), Some(y)) = (&a.extra, &b.extra) {
        assert_eq!(x.centre, y.centre, "{what}: extra fovea centre");
        same_fovea(&x.fovea, &y.fovea, &format!("{what}: extra fovea"));
        assert_eq!(x.labels, y.labels, "{what}: extra fovea labels");
        assert_eq!((x.kept, x.replaced), (y.kept, y.replaced), "{what}: merge");
    }
    assert_eq!(
        a.detections.measurements, b.detections.measurements,
        "{what}: the tracker's measurements"
    );
}

/// One frame through the resident GPU pipeline (asserting exactly one submit and one
/// read-back) and through the CPU reference, with every output compared; returns the GPU's.
#[allow(clippy::too_many_arguments)]
fn resident_frame_matches_cpu(
    g: &vigil::gpu::Gpu,
    (gp, gt): (&mut VistaPipeline, &mut Tracker),
    (cp, ct): (&mut VistaPipeline, &mut Tracker),
    l: &Gray8,
    r: &Gray8,
    geo: &StereoGeometry,
    tr: &vigil::vista::sim::FrameTruth,
    params: &VistaParams,
    what: &str,
) -> FrameOutput {
    let c0: GpuCounters = g.counters();
    let go = gp.process(l, r, geo, &tr.pose, tr.t, params, gt).unwrap();
    assert_eq!(
        g.counters() - c0,
        GpuCounters {
            submits: 1,
            readbacks: 1
        },
        "{what}: submits and read-backs"
    );
    let co = cp.process(l, r, geo, &tr.pose, tr.t, params, ct).unwrap();
    same_output(&go, &co, what);
    go
}

/// 640×480 frames: every frame after the first is exactly one submit and one read-back
/// (the first one too: uploads are queue writes), and GPU == CPU on every output.
#[test]
fn vista_frame_is_one_submit_and_one_readback() {
    if common::gpu().is_none() {
        return;
    }
    // A context of its own: the counters must not see the other tests' work.
    let g = std::sync::Arc::new(vigil::gpu::Gpu::new().unwrap());
    let f = flight(640, 480, 3);
    let geo = geo(&f);
    let params = VistaParams::for_width(640);
    let exec = Exec::Gpu(g.clone());
    let mut gp = VistaPipeline::new(&exec);
    let timed = gp.time_gpu_passes(true);
    let mut cp = VistaPipeline::new(&Exec::Cpu);
    // The two-stage path (matcher, then foveator) for comparison.
    let mut sp = VistaPipeline::new(&exec);
    sp.set_resident(false);
    let (mut gt, mut ct, mut st) = (
        Tracker::new(params.tracker).unwrap(),
        Tracker::new(params.tracker).unwrap(),
        Tracker::new(params.tracker).unwrap(),
    );
    for k in 0..f.len() {
        let (l, r) = f.render(k);
        let tr = f.truth(k);
        let go = resident_frame_matches_cpu(
            &g,
            (&mut gp, &mut gt),
            (&mut cp, &mut ct),
            &l,
            &r,
            &geo,
            &tr,
            &params,
            &format!("frame {k}"),
        );
        assert!(go.rectified_left.is_none());
        let c1 = g.counters();
        let so = sp
            .process(&l, &r, &geo, &tr.pose, tr.t, &params, &mut st)
            .unwrap();
        let d2 = g.counters() - c1;
        assert_eq!(
            d2,
            GpuCounters {
                submits: 2,
                readbacks: 2
            },
            "frame {k}: the two-stage path"
        );
        same_output(&go, &so, &format!("frame {k}, two-stage"));
        let times = gp.gpu_pass_times();
        if timed {
            let names: Vec<&str> = times.iter().map(|t| t.pass).collect();
            assert_eq!(
                names,
                [
                    "vigil.sad.prefilter",
                    "vigil.sad.match",
                    "vigil.sad.check",
                    "vigil.logpolar.gather",
                    "vigil.logpolar.select"
                ],
                "frame {k}"
            );
            assert!(times.iter().all(|t| t.ms.is_finite() && t.ms >= 0.0));
        }
        eprintln!(
            "frame {k}: resident stereo+fovea {:.1} ms (total {:.1}); two-stage {:.1} ms (total {:.1}); GPU passes {:?}",
            go.timing.stereo + go.timing.fovea,
            go.timing.total,
            so.timing.stereo + so.timing.fovea,
            so.timing.total,
            times
                .iter()
                .map(|t| format!("{} {:.2} ms", t.pass, t.ms))
                .collect::<Vec<_>>()
        );
    }
}

/// With the extra fovea (issue 11) on a sign 2.5 m above the flight line: once its track
/// is a confirmed collision obstacle the extra fovea is recorded into the same encoder
/// (still one submit and one read-back per frame), and every output, the extra fovea's
/// included, equals the CPU reference's.
#[test]
fn extra_fovea_stays_one_submit_and_matches_the_cpu() {
    if common::gpu().is_none() {
        return;
    }
    let g = std::sync::Arc::new(vigil::gpu::Gpu::new().unwrap());
    let fp = FlightParams {
        start_range: 24.0,
        end_range: 12.0,
        frames: Some(8),
        altitude: 3.5,
        ..FlightParams::default()
    }
    .scaled(640, 480);
    let f = Flight::new(fp).unwrap();
    let geo = geo(&f);
    let mut params = VistaParams::for_width(640);
    params.focus.extra_fovea = true;
    let exec = Exec::Gpu(g.clone());
    let mut gp = VistaPipeline::new(&exec);
    let mut cp = VistaPipeline::new(&Exec::Cpu);
    let (mut gt, mut ct) = (
        Tracker::new(params.tracker).unwrap(),
        Tracker::new(params.tracker).unwrap(),
    );
    let mut with_extra = 0;
    for k in 0..f.len() {
        let (l, r) = f.render(k);
        let tr = f.truth(k);
        let go = resident_frame_matches_cpu(
            &g,
            (&mut gp, &mut gt),
            (&mut cp, &mut ct),
            &l,
            &r,
            &geo,
            &tr,
            &params,
            &format!("extra fovea, frame {k}"),
        );
        if let Some(x) = &go.extra {
            with_extra += 1;
            // The main fovea stays on the flight line; the extra one is on the sign, above it.
            assert!(
                x.centre.1 < go.fovea_centre.1 - 40.0,
                "frame {k}: {:?}",
                x.centre
            );
        }
        eprintln!(
            "frame {k}: focus {:?} {:?}, obstacles {:?}, extra {:?}, extra stages {:.2} ms, total {:.1} ms",
            go.focus,
            go.fovea_centre,
            go.obstacles.iter().map(|o| (o.position, o.confidence, o.collision)).collect::<Vec<_>>(),
            go.extra.as_ref().map(|x| (x.centre, x.kept, x.replaced)),
            go.timing.extra,
            go.timing.total
        );
    }
    assert!(
        with_extra >= 2,
        "the extra fovea ran on {with_extra} of 5 frames"
    );
}

/// A calibration that needs rectification (rotated, distorted cameras), 160×120.
#[allow(non_snake_case)]
fn raw_calibration() -> Calibration {
    let R = glam::DMat3::from_axis_angle(glam::DVec3::new(0.3, -1.0, 0.2).normalize(), 0.03);
    Calibration {
        width: 160,
        height: 120,
        left: vigil::stereo::Camera {
            fx: 150.0,
            fy: 151.0,
            cx: 78.0,
            cy: 61.0,
            dist: [-0.08, 0.01, 0.0005, -0.0003, 0.0],
        },
        right: vigil::stereo::Camera {
            fx: 152.0,
            fy: 150.0,
            cx: 81.0,
            cy: 59.0,
            dist: [0.03, 0.0, 0.0, 0.0, 0.0],
        },
        R: R.transpose().to_cols_array_2d(),
        T: [-0.2, 0.002, 0.001],
    }
}

fn rectified_frame(
    exec: &Exec,
    rc: &Rectification,
    pose: &CameraPose,
    l: &Gray8,
    r: &Gray8,
) -> FrameOutput {
    let geo = StereoGeometry {
        f: rc.f,
        cx: rc.cx,
        cy: rc.cy,
        baseline: rc.baseline,
    };
    let mut params = VistaParams::for_width(rc.width);
    params.partition.k = Some(4);
    params.partition.min_region = 8;
    let mut pipe = VistaPipeline::new(exec);
    pipe.set_rectification(Some(rc.clone()));
    let mut tracker = Tracker::new(params.tracker).unwrap();
    pipe.process(l, r, &geo, pose, 0.0, &params, &mut tracker)
        .unwrap()
}

/// With a calibration that needs rectification, the library path foveates (and
/// [`FrameOutput::left`] hands the panels) the rectified left image — the one the
/// disparity belongs to — not the raw one.
#[test]
fn rectified_library_path_foveates_the_rectified_left() {
    let rc = raw_calibration().rectify();
    let f = flight(160, 120, 1);
    let (l, r) = f.render(0);
    let pose = f.truth(0).pose;
    let (lr, _) = vigil::cpu::rectify::rectify_pair(&rc, &l, &r).unwrap();
    assert_ne!(lr.data, l.data, "the calibration must change the image");
    let mut outs = vec![("CPU", rectified_frame(&Exec::Cpu, &rc, &pose, &l, &r))];
    if let Some(g) = common::gpu() {
        outs.push(("GPU", rectified_frame(&Exec::Gpu(g), &rc, &pose, &l, &r)));
    }
    let params = VistaParams::for_width(160);
    let mut fov = Foveator::new(&Exec::Cpu);
    for (what, out) in &outs {
        assert_eq!(
            out.rectified_left.as_ref(),
            Some(&lr),
            "{what}: rectified left"
        );
        assert_eq!(out.left(&l), &lr, "{what}: the panels' left image");
        let d = GrayF32::from_vec(160, 120, out.disparity.data.clone()).unwrap();
        let tables = fov.tables(160, 120, &params.fovea).unwrap();
        assert_eq!(tables.width, 160);
        let want = fov.foveate(&lr, &d, &params.fovea, params.stat).unwrap();
        let raw = fov.foveate(&l, &d, &params.fovea, params.stat).unwrap();
        assert_eq!(
            out.fovea.intensity, want.intensity,
            "{what}: fovea of the rectified left"
        );
        assert_ne!(
            out.fovea.intensity, raw.intensity,
            "{what}: the raw left's fovea differs (else this test shows nothing)"
        );
    }
    if outs.len() == 2 {
        same_output(&outs[0].1, &outs[1].1, "rectified GPU vs CPU");
    }
}

/// The read-back ring: several read-backs in flight, read in any order, slots reused for
/// smaller and larger read-backs, and one counted read-back each.
#[test]
fn readback_ring_reuses_slots_and_reads_in_any_order() {
    if common::gpu().is_none() {
        return;
    }
    let g = std::sync::Arc::new(vigil::gpu::Gpu::new().unwrap());
    let mut ring = vigil::gpu::ReadbackRing::new(g.clone(), "test.ring");
    use vigil::wgpu::BufferUsages as U;
    for (round, sizes) in [[4096usize, 4, 1000], [16, 5000, 2]].iter().enumerate() {
        let c0 = g.counters();
        let mut pending = Vec::new();
        for (i, &n) in sizes.iter().enumerate() {
            let data: Vec<u32> = (0..n as u32)
                .map(|v| v * 7 + (round * 10 + i) as u32)
                .collect();
            let src = g.buffer("test.src", n as u64 * 4, U::COPY_SRC | U::COPY_DST);
            g.queue.write_buffer(&src, 0, bytemuck::cast_slice(&data));
            let mut enc = g.encoder("test");
            let t = ring
                .stage(&mut enc, &[(&src, 0, n as u64 * 4), (&src, 0, 4)])
                .unwrap();
            let idx = g.submit(enc.finish());
            ring.map(&t, idx);
            pending.push((t, data, src));
        }
        // Newest first; every other one decoded in place (`read_with`).
        while let Some((t, data, _src)) = pending.pop() {
            if pending.len() % 2 == 0 {
                let out = ring.read(t).unwrap();
                assert_eq!(out.len(), 2);
                assert_eq!(bytemuck::cast_slice::<u8, u32>(&out[0]), &data[..]);
                assert_eq!(bytemuck::cast_slice::<u8, u32>(&out[1]), &data[..1]);
            } else {
                let (n, a, b) = ring
                    .read_with(t, |out| {
                        (
                            out.len(),
                            vigil::gpu::to_vec_of::<u32>(out[0]),
                            vigil::gpu::to_vec_of::<u32>(out[1]),
                        )
                    })
                    .unwrap();
                assert_eq!((n, &a[..], &b[..]), (2, &data[..], &data[..1]));
            }
        }
        assert_eq!(
            g.counters() - c0,
            GpuCounters {
                submits: 3,
                readbacks: 3
            }
        );
        assert_eq!(ring.slots(), 3, "round {round}: slots are reused");
    }
    // Tickets dropped unread (mapped or never mapped) give their slots back: 20 abandoned
    // frames do not grow the ring beyond what was in flight at once.
    let src = g.buffer("test.src", 256, U::COPY_SRC | U::COPY_DST);
    for i in 0..20 {
        let mut enc = g.encoder("test");
        let t = ring.stage(&mut enc, &[(&src, 0, 256)]).unwrap();
        let idx = g.submit(enc.finish());
        if i % 2 == 0 {
            ring.map(&t, idx);
        }
        drop(t);
        g.device
            .poll(vigil::wgpu::PollType::wait_indefinitely())
            .unwrap();
    }
    assert!(
        ring.slots() <= 4,
        "{} slots after 20 abandoned read-backs",
        ring.slots()
    );
    // And a read after them still reads the right bytes.
    let data: Vec<u32> = (0..64).collect();
    g.queue.write_buffer(&src, 0, bytemuck::cast_slice(&data));
    let mut enc = g.encoder("test");
    let t = ring.stage(&mut enc, &[(&src, 0, 256)]).unwrap();
    let idx = g.submit(enc.finish());
    ring.map(&t, idx);
    let out = ring.read(t).unwrap();
    assert_eq!(bytemuck::cast_slice::<u8, u32>(&out[0]), &data[..]);
    // A region that is not a multiple of 4 bytes is an error, not a panic.
    let src = g.buffer("test.src", 64, U::COPY_SRC);
    let mut enc = g.encoder("test");
    let e = ring
        .stage(&mut enc, &[(&src, 0, 6)])
        .unwrap_err()
        .to_string();
    assert!(e.contains("multiples of 4"), "{e}");
}
