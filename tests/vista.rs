//! VISTA end to end on simulated flights (SPEC 2.4–2.5).

use vigil::gpu::Exec;
use vigil::pipeline::vista::{evaluate, score, FlightScore, VistaParams, VistaPipeline};
use vigil::vista::obstacles::StereoGeometry;
use vigil::vista::sim::{Flight, FlightParams, ObstacleKind};
use vigil::vista::tracker::Tracker;

fn fly(p: FlightParams, exec: &Exec, verbose: bool) -> FlightScore {
    let f = Flight::new(p).unwrap();
    let geo = StereoGeometry {
        f: f.calib.f,
        cx: f.calib.cx,
        cy: f.calib.cy,
        baseline: f.calib.baseline,
    };
    let params = VistaParams::for_width(f.calib.width);
    let mut pipe = VistaPipeline::new(exec);
    let mut tracker = Tracker::new(params.tracker).unwrap();
    let mut rows = Vec::new();
    let mut alarms = 0;
    for k in 0..f.len() {
        let t0 = std::time::Instant::now();
        let (l, r) = f.render(k);
        let tr = t0.elapsed().as_secs_f64() * 1e3;
        let truth = f.truth(k);
        let out = pipe
            .process(&l, &r, &geo, &truth.pose, truth.t, &params, &mut tracker)
            .unwrap();
        if out.nearest().is_some() {
            alarms += 1;
        }
        let row = evaluate(&truth, out.nearest(), &geo);
        if verbose {
            println!(
                "k={k} render {tr:.0} ms pipe {:.0} ms (st {:.0} fv {:.0} pa {:.0}) regions {} meas {} obs {} coll {} row {:?}",
                out.timing.total, out.timing.stereo, out.timing.fovea, out.timing.partition,
                out.k, out.detections.measurements.len(), out.obstacles.len(),
                out.obstacles.iter().filter(|o| o.collision).count(), row.as_ref().map(|r| (r.range, r.error, r.bound, r.is_target))
            );
            println!(
                "   cuts {:?}",
                out.cuts
                    .iter()
                    .map(|c| (c * 100.0).round() / 100.0)
                    .collect::<Vec<_>>()
            );
            let tables = pipe.tables().unwrap();
            let panel =
                vigil::pipeline::vista::figure7_panel(&l, &out, &tables, &truth.pose, &geo, 32.0);
            panel
                .save_png(&std::env::temp_dir().join(format!("vista_fig7_{k}.png")))
                .unwrap();
            if std::env::var("VIGIL_VISTA_DUMP").is_ok() && k == 6 {
                for y in 110..131 {
                    let mut line = String::new();
                    for x in 148..173 {
                        let d = out.disparity.get(x, y);
                        line.push_str(&if d.is_finite() {
                            format!("{:4.1}", d)
                        } else {
                            "   .".into()
                        });
                    }
                    let mut li = String::new();
                    for x in 148..173 {
                        li.push_str(&format!("{:4}", l.get(x, y)));
                    }
                    println!("D {y}: {line}");
                    println!("I {y}: {li}");
                }
            }
            for st in &out.detections.regions {
                println!(
                    "   reg {} n={} b={} bv={} dmed={:.2} var={:.2} I={:.0} uv=({:.0},{:.0}) {:?} area={:.0}",
                    st.label,
                    st.sectors,
                    st.boundary,
                    st.boundary_valid,
                    st.d_median,
                    st.d_var,
                    st.intensity,
                    st.u,
                    st.v,
                    st.verdict, st.area
                );
            }
            for m in &out.detections.measurements {
                println!(
                    "   meas c=({:.1},{:.1},{:.1}) d={:.2} I={:.0} img=({:.0},{:.0})",
                    m.centre[0],
                    m.centre[1],
                    m.centre[2],
                    m.disparity,
                    m.intensity,
                    m.image[0],
                    m.image[1]
                );
            }
        }
        if let Some(r) = row {
            rows.push(r);
        }
    }
    if rows.is_empty() {
        score(&[], f.len(), alarms)
    } else {
        score(&rows, f.len(), 0)
    }
}

/// A flight like the paper's at 320×240 (b·f kept at 127 m·px): from 45 m to 50 ft in
/// `frames` frames.
fn flight(
    obstacle: ObstacleKind,
    heading: f64,
    speed: f64,
    seed: u64,
    brightness: f64,
) -> FlightParams {
    let frames = 13;
    let step = (45.0 - 15.24) / (frames - 1) as f64;
    FlightParams {
        obstacle,
        heading_deg: heading,
        speed,
        fps: speed / step,
        start_range: 45.0,
        frames: Some(frames),
        seed,
        brightness,
        ..FlightParams::default()
    }
    .scaled(320, 240)
}

fn verbose() -> bool {
    std::env::var("VIGIL_VISTA_VERBOSE").is_ok()
}

fn check_flight(p: FlightParams) {
    let s = fly(p.clone(), &Exec::Cpu, verbose());
    println!(
        "{} heading {} speed {}: first detection {:?}, nearest correct {}/{}, within 2Δr {}/{} ({:.0} %), error at {:.1} m: {:.2} m (2Δr {:.2} m)",
        p.obstacle.name(), p.heading_deg, p.speed, s.first_detection, s.nearest_correct, s.after_first,
        s.within_bound, s.after_first, 100.0 * s.within_fraction(), s.range_50ft, s.error_50ft, s.bound_50ft
    );
    assert!(s.first_detection.is_some(), "never detected: {s:?}");
    assert_eq!(s.nearest_correct, s.after_first, "{s:?}");
    assert!(s.within_fraction() >= 0.9, "{s:?}");
}

#[test]
fn flight1_sign_north() {
    check_flight(flight(ObstacleKind::Sign, 0.0, 4.0, 1, 1.0));
}

#[test]
fn flight2_pole_east() {
    check_flight(flight(ObstacleKind::Pole, 90.0, 5.0, 2, 0.8));
}

#[test]
fn flight3_pole_south() {
    check_flight(flight(ObstacleKind::Pole, 180.0, 3.0, 3, 1.1));
}

#[test]
fn flight4_sign_west() {
    check_flight(flight(ObstacleKind::Sign, 270.0, 6.0, 4, 0.7));
}

#[test]
fn flight5_sign_northeast() {
    check_flight(flight(ObstacleKind::Sign, 45.0, 4.5, 5, 0.9));
}

#[test]
fn obstacle_free_flight_has_no_alarm() {
    let s = fly(
        flight(ObstacleKind::None, 0.0, 4.0, 6, 1.0),
        &Exec::Cpu,
        verbose(),
    );
    println!(
        "obstacle-free: {} frames, {} false alarms",
        s.frames, s.false_alarms
    );
    assert_eq!(s.false_alarms, 0, "{s:?}");
}

/// `vigil vista run` on the bundled flight: the files it writes and the evaluation.
#[test]
fn run_sequence_on_bundled_flight() {
    use vigil::pipeline::vista::{run_sequence, RunOptions, OBSTACLE_CSV_HEADER};
    let seq = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/vista/flight_sign");
    let out = std::env::temp_dir().join(format!("vigil_vista_run_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let params = VistaParams::for_width(320);
    let opts = RunOptions {
        panel_every: 2,
        max_frames: None,
    };
    let r = run_sequence(&Exec::Cpu, &seq, &out, &params, &opts, |_, _| {}).unwrap();
    assert_eq!(r.frames, 5);
    let sc = r.score.unwrap();
    assert_eq!(sc.first_detection, Some(1), "{sc:?}");
    assert_eq!(sc.nearest_correct, sc.after_first);
    assert_eq!(sc.within_bound, sc.after_first);
    assert!(sc.error_50ft < sc.bound_50ft);
    let csv = std::fs::read_to_string(out.join("obstacles.csv")).unwrap();
    assert!(csv.starts_with(OBSTACLE_CSV_HEADER));
    // One nearest collision obstacle per frame from the first detection on.
    let nearest = csv
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(17) == Some("1"))
        .count();
    assert_eq!(nearest, 4);
    let eval = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    assert_eq!(eval.lines().count(), 6);
    for f in [
        "frames.csv",
        "eval.png",
        "fig7_000000.png",
        "fig7_000002.png",
        "fig7_000004.png",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    // A missing pose file is an error naming the file.
    let bad = out.join("bad_seq");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(seq.join("calib.toml"), bad.join("calib.toml")).unwrap();
    let e = run_sequence(&Exec::Cpu, &bad, &out.join("o2"), &params, &opts, |_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("poses.csv"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}
