//! VISTA acceptance suite on flights from the independent renderer
//! (`tests/common/flight_indep.rs`), run through `vigil vista run`'s library path with its
//! defaults (disparities from the calibration), scored by `vigil::vista::eval` against the
//! generic truth file.
//!
//! `cargo test` runs a small fixed subset (3 flights). `VIGIL_FULL_SUITE=1` runs all 48
//! flights plus vigil's own five simulated flights and checks every acceptance target;
//! `VIGIL_SUITE_FLIGHTS=a,b,…` picks flights by index (48–73: the fresh flights,
//! `flight_indep::fresh`; 74–109: the untouched flights, `flight_indep::untouched`, tuning
//! data since round 16; 110–145: the sealed flights, `flight_indep::sealed`, tuning data
//! since round 17; 146–181 and 182–217: the second and third sealed flights,
//! `flight_indep::sealed2` and `sealed3`, run only after a landing's settings are chosen);
//! `VIGIL_SUITE_HALF=tuning|held_out|fresh|untouched|sealed|sealed2|sealed3` one part. The report (per flight and distributions) is printed and written as JSON to
//! `$TMPDIR/vigil_vista_suite-<pid>/report.json`.

mod common;

use common::flight_indep::{self, FlightSpec, Kind, Scene};
use std::path::{Path, PathBuf};
use vigil::app::vista_io::{run_opened, RunOptions, RunResult};
use vigil::gpu::Exec;
use vigil::pipeline::vista::{disparities_for, VistaParams, DEFAULT_MIN_RANGE};
use vigil::vista::eval::median_and_p10;
use vigil::vista::sim::sequence::Sequence;

/// The parameters `vigil vista run` uses by default for a sequence.
fn cli_defaults(seq: &Sequence) -> VistaParams {
    let mut p = VistaParams::for_width(seq.calib.width);
    p.sad.num_disp = disparities_for(seq.calib.bf(), DEFAULT_MIN_RANGE, seq.calib.width);
    p
}

#[derive(Debug, Clone, serde::Serialize)]
struct FlightResult {
    /// One of the sets added after the acceptance suite (`FlightSpec::later`).
    #[serde(skip)]
    later: bool,
    candidates: usize,
    name: String,
    kind: String,
    held_out: bool,
    fresh: bool,
    untouched: bool,
    sealed: bool,
    sealed2: bool,
    sealed3: bool,
    frames: usize,
    bf: f64,
    disparities: u32,
    offset_lateral_m: f64,
    offset_vertical_m: f64,
    obstacles: usize,
    background: String,
    poses: String,
    target_frames: usize,
    first_detection_range_m: f64,
    /// Primary obstacle's first correct detection range (0 = never).
    primary_first_m: f64,
    within: usize,
    after_first: usize,
    within_fraction: f64,
    false_alarms: usize,
    wrong_nearest: usize,
    /// Frames whose nearest was withheld (a nearer unconfirmed track was measured).
    nearest_withheld: usize,
    ms_per_frame: f64,
    /// Mean ground-model time per frame (fit + separation), ms.
    ground_ms: f64,
    render_s: f64,
}

/// One folder per test process, so two suite runs at once (two engineers, or CI beside a
/// developer) never delete each other's flights.
fn root() -> PathBuf {
    std::env::temp_dir().join(format!("vigil_vista_suite-{}", std::process::id()))
}

/// The GPU (lavapipe in CI) when there is one, else the CPU reference kernels.
fn exec() -> Exec {
    common::gpu().map_or(Exec::Cpu, Exec::Gpu)
}

/// `VIGIL_SUITE_CACHE=DIR`: rendered flights are kept in DIR and reused by later runs
/// (the renderings are deterministic; only the pipeline's outputs are rewritten).
fn cache_dir() -> Option<PathBuf> {
    std::env::var_os("VIGIL_SUITE_CACHE")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
}

fn run_one(spec: &FlightSpec, exec: &Exec, max: Option<usize>) -> FlightResult {
    let scene = Scene::new(spec);
    let cache = cache_dir();
    let dir = match (&cache, max) {
        (Some(c), None) => c.join(&spec.name),
        (Some(c), Some(m)) => c.join(format!("{}_first{m}", spec.name)),
        (None, _) => root().join(&spec.name),
    };
    let w = if cache.is_some() {
        flight_indep::write_flight_cached(&scene, &dir, max)
    } else {
        flight_indep::write_flight(&scene, &dir, max)
    };
    let seq = Sequence::open(&dir).unwrap_or_else(|e| panic!("{}: {e}", spec.name));
    assert_eq!(seq.len(), w.frames);
    let params = cli_defaults(&seq);
    let opts = RunOptions {
        panel_every: 0,
        max_frames: None,
    };
    let r: RunResult = run_opened(exec, &seq, &dir.join("out"), &params, &opts, |_, _| {})
        .unwrap_or_else(|e| panic!("{}: {e}", spec.name));
    assert!(
        r.skipped.is_empty(),
        "{}: skipped {:?}",
        spec.name,
        r.skipped
    );
    let sc = r.score.clone().expect("the flight has a truth file");
    // frames.csv's `candidates`, `seen_through` and `nearest_withheld` columns add up to
    // the summary's candidate_measurements, seen_through_tracks and
    // nearest_withheld_frames; its frames with `nearest_by_extent` > 0 are
    // nearest_by_extent_frames.
    let frames_csv = std::fs::read_to_string(dir.join("out").join("frames.csv")).unwrap();
    let column = |name: &str| -> Vec<usize> {
        let mut lines = frames_csv.lines();
        let col = lines
            .next()
            .unwrap()
            .split(',')
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("frames.csv has a {name} column"));
        lines
            .filter_map(|l| l.split(',').nth(col).and_then(|v| v.parse::<usize>().ok()))
            .collect()
    };
    let column_sum = |name: &str| -> usize { column(name).iter().sum() };
    assert_eq!(
        column_sum("candidates"),
        r.candidate_measurements,
        "{}",
        spec.name
    );
    assert_eq!(
        column_sum("seen_through"),
        r.seen_through_tracks,
        "{}",
        spec.name
    );
    assert_eq!(
        column_sum("nearest_withheld"),
        r.nearest_withheld_frames,
        "{}",
        spec.name
    );
    // nearest_by_extent counts reports per frame; the summary counts frames with any
    let by_extent = column("nearest_by_extent");
    assert_eq!(
        by_extent.iter().filter(|&&n| n > 0).count(),
        r.nearest_by_extent_frames,
        "{}",
        spec.name
    );
    let primary = sc
        .detections
        .iter()
        .find(|d| d.id == 1)
        .map_or(0.0, |d| d.range);
    let res = FlightResult {
        name: spec.name.clone(),
        kind: spec.kind.name().into(),
        held_out: spec.held_out,
        fresh: spec.fresh,
        untouched: spec.untouched,
        sealed: spec.sealed,
        sealed2: spec.sealed2,
        sealed3: spec.sealed3,
        later: spec.later(),
        frames: r.frames,
        bf: seq.calib.bf(),
        disparities: r.disparities,
        offset_lateral_m: scene.offset.0,
        offset_vertical_m: scene.offset.1,
        obstacles: scene.obstacles,
        background: format!("{:?}", scene.background),
        poses: w.poses.into(),
        target_frames: sc.target_frames,
        first_detection_range_m: sc.first_detection_range,
        primary_first_m: primary,
        within: sc.within_bound,
        after_first: sc.after_first,
        within_fraction: sc.within_fraction(),
        false_alarms: sc.false_alarms,
        wrong_nearest: sc.wrong_nearest,
        nearest_withheld: r.nearest_withheld_frames,
        ms_per_frame: r.timing.total,
        ground_ms: r.timing.ground,
        candidates: r.candidate_measurements,
        render_s: w.render_s,
    };
    println!(
        "{:<10} {:>3}{} fr={:>2} bf={:>5.0} D={:>3} off=({:+.1},{:+.1}) n={} bg={:<9} poses={:<10} tgt={:>2} first={:>5.1} m primary={:>5.1} m within {:>2}/{:<2} ({:>5.1} %) FA={} wrong={} withheld={} {:.0} ms/frame",
        res.name,
        "",
        if res.held_out { "H" } else { "T" },
        res.frames,
        res.bf,
        res.disparities,
        res.offset_lateral_m,
        res.offset_vertical_m,
        res.obstacles,
        res.background,
        res.poses,
        res.target_frames,
        res.first_detection_range_m,
        res.primary_first_m,
        res.within,
        res.after_first,
        100.0 * res.within_fraction,
        res.false_alarms,
        res.wrong_nearest,
        res.nearest_withheld,
        res.ms_per_frame
    );
    if cache.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    res
}

#[derive(Debug, Clone, serde::Serialize)]
struct Summary {
    flights: usize,
    obstacle_flights_scored: usize,
    within_median: f64,
    within_p10: f64,
    sign_first_median_m: f64,
    pole_first_median_m: f64,
    first_median_by_kind: Vec<(String, f64, usize)>,
    free_flights: usize,
    free_frames: usize,
    free_false_alarms: usize,
    target_frames: usize,
    wrong_nearest: usize,
    wrong_nearest_fraction: f64,
    /// Frames whose nearest was withheld, over the flights.
    nearest_withheld: usize,
    ms_per_frame_median: f64,
    ground_ms_median: f64,
}

fn summarise(rs: &[FlightResult]) -> Summary {
    let obs: Vec<&FlightResult> = rs
        .iter()
        .filter(|r| r.kind != "free" && r.target_frames > 0)
        .collect();
    let (within_median, within_p10) =
        median_and_p10(&obs.iter().map(|r| r.within_fraction).collect::<Vec<_>>());
    let first = |k: &str| {
        let v: Vec<f64> = rs
            .iter()
            .filter(|r| r.kind == k)
            .map(|r| r.primary_first_m)
            .collect();
        (median_and_p10(&v).0, v.len())
    };
    let free: Vec<&FlightResult> = rs.iter().filter(|r| r.kind == "free").collect();
    let target_frames: usize = rs.iter().map(|r| r.target_frames).sum();
    let wrong: usize = rs.iter().map(|r| r.wrong_nearest).sum();
    Summary {
        flights: rs.len(),
        obstacle_flights_scored: obs.len(),
        within_median,
        within_p10,
        sign_first_median_m: first("sign").0,
        pole_first_median_m: first("pole").0,
        first_median_by_kind: ["sign", "pole", "mast", "tower", "tree", "wall"]
            .iter()
            .map(|k| {
                let (m, n) = first(k);
                (k.to_string(), m, n)
            })
            .filter(|(_, _, n)| *n > 0)
            .collect(),
        free_flights: free.len(),
        free_frames: free.iter().map(|r| r.frames).sum(),
        free_false_alarms: free.iter().map(|r| r.false_alarms).sum(),
        target_frames,
        wrong_nearest: wrong,
        wrong_nearest_fraction: wrong as f64 / target_frames.max(1) as f64,
        nearest_withheld: rs.iter().map(|r| r.nearest_withheld).sum(),
        ms_per_frame_median: median_and_p10(&rs.iter().map(|r| r.ms_per_frame).collect::<Vec<_>>())
            .0,
        ground_ms_median: median_and_p10(&rs.iter().map(|r| r.ground_ms).collect::<Vec<_>>()).0,
    }
}

fn print_summary(label: &str, s: &Summary) {
    println!(
        "[{label}] {} flights ({} scored obstacle flights): within 2Δr median {:.1} %, worst 10 % {:.1} %; first correct detection median: sign {:.1} m, pole {:.1} m; by kind {:?}; obstacle-free: {} flights, {} frames, {} false alarms; wrong nearest {}/{} target frames ({:.2} %); nearest withheld on {} frames; median {:.0} ms/frame (ground model {:.1} ms)",
        s.flights,
        s.obstacle_flights_scored,
        100.0 * s.within_median,
        100.0 * s.within_p10,
        s.sign_first_median_m,
        s.pole_first_median_m,
        s.first_median_by_kind,
        s.free_flights,
        s.free_frames,
        s.free_false_alarms,
        s.wrong_nearest,
        s.target_frames,
        100.0 * s.wrong_nearest_fraction,
        s.nearest_withheld,
        s.ms_per_frame_median,
        s.ground_ms_median
    );
}

/// vigil's own simulated flights (as `tests/vista.rs` flies them) written as sequences and
/// run with `vista run`'s defaults: every frame after the first detection correct and
/// within 2·Δr.
fn own_flights(exec: &Exec) -> Vec<(String, f64, usize, usize)> {
    use vigil::vista::sim::sequence::write_flight;
    use vigil::vista::sim::{Flight, FlightParams, ObstacleKind};
    let mut out = Vec::new();
    for (i, (kind, heading, speed, seed, bright)) in [
        (ObstacleKind::Sign, 0.0, 4.0, 1, 1.0),
        (ObstacleKind::Pole, 90.0, 5.0, 2, 0.8),
        (ObstacleKind::Pole, 180.0, 3.0, 3, 1.1),
        (ObstacleKind::Sign, 270.0, 6.0, 4, 0.7),
        (ObstacleKind::Sign, 45.0, 4.5, 5, 0.9),
    ]
    .into_iter()
    .enumerate()
    {
        let frames = 13;
        let step = (45.0 - 15.24) / (frames - 1) as f64;
        let p = FlightParams {
            obstacle: kind,
            heading_deg: heading,
            speed,
            fps: speed / step,
            start_range: 45.0,
            frames: Some(frames),
            seed,
            brightness: bright,
            ..FlightParams::default()
        }
        .scaled(320, 240);
        let dir = root().join(format!("own_{i}"));
        let _ = std::fs::remove_dir_all(&dir);
        write_flight(&Flight::new(p).unwrap(), &dir, |_| {}).unwrap();
        let seq = Sequence::open(&dir).unwrap();
        let params = cli_defaults(&seq);
        let opts = RunOptions {
            panel_every: 0,
            max_frames: None,
        };
        let r = run_opened(exec, &seq, &dir.join("out"), &params, &opts, |_, _| {}).unwrap();
        let sc = r.score.unwrap();
        println!(
            "own flight {i} ({}, D={}): first detection {:?}, within {}/{}, false alarms {}",
            kind.name(),
            r.disparities,
            sc.first_detection,
            sc.within_bound,
            sc.after_first,
            sc.false_alarms
        );
        out.push((
            format!("own_{i}_{}", kind.name()),
            sc.within_fraction(),
            sc.false_alarms,
            sc.after_first,
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
    out
}

fn write_report(path: &Path, v: &serde_json::Value) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, serde_json::to_string_pretty(v).unwrap()).unwrap();
    println!("report: {}", path.display());
}

/// The fixed `cargo test` subset: the first 8 frames (40 m → about 25 m) of a sign flight
/// and of an obstacle-free flight, both from the tuning half.
const SUBSET: [usize; 2] = [0, 36];

#[test]
fn suite_is_randomised_as_specified() {
    // The fresh, untouched and sealed flights follow the suite's 48 with their own names
    // and seeds.
    let all = flight_indep::all_flights();
    assert_eq!(all.len(), 218);
    let mut names: Vec<&str> = all.iter().map(|s| s.name.as_str()).collect();
    let mut seeds: Vec<u64> = all.iter().map(|s| s.seed).collect();
    names.sort_unstable();
    names.dedup();
    seeds.sort_unstable();
    seeds.dedup();
    assert_eq!((names.len(), seeds.len()), (218, 218));
    for (i, s) in all.iter().enumerate() {
        assert!(s.name.starts_with(&format!("{i:02}_")), "{}", s.name);
        assert_eq!(s.fresh, (48..74).contains(&i), "{}", s.name);
        assert_eq!(s.untouched, (74..110).contains(&i), "{}", s.name);
        assert_eq!(s.sealed, (110..146).contains(&i), "{}", s.name);
        assert_eq!(s.sealed2, (146..182).contains(&i), "{}", s.name);
        assert_eq!(s.sealed3, i >= 182, "{}", s.name);
        let extra = s.later();
        assert!(!extra || s.held_out, "{}", s.name);
        assert_eq!(
            [s.fresh, s.untouched, s.sealed, s.sealed2, s.sealed3]
                .iter()
                .filter(|&&b| b)
                .count(),
            usize::from(extra),
            "{}",
            s.name
        );
    }
    let specs = flight_indep::suite();
    assert!(specs.iter().filter(|s| s.kind != Kind::Free).count() >= 30);
    assert!(specs.iter().filter(|s| s.kind == Kind::Free).count() >= 10);
    let mut free_frames = 0;
    let mut n_obs = [0usize; 4];
    let (mut lat, mut vert) = (Vec::new(), Vec::new());
    let mut bf = Vec::new();
    for s in &specs {
        let sc = Scene::new(s);
        bf.push(sc.f * sc.baseline);
        if s.kind == Kind::Free {
            free_frames += sc.frames;
            continue;
        }
        n_obs[sc.obstacles] += 1;
        lat.push(sc.offset.0);
        vert.push(sc.offset.1);
        // The primary obstacle is the first truth box and reaches into the collision
        // volume (±3 m around the flight line, ±3 m laterally).
        let t = &sc.truth[0];
        assert!(
            t.centre.z - t.size.z / 2.0 <= sc.altitude + 3.0,
            "{}",
            s.name
        );
        assert!(
            t.centre.z + t.size.z / 2.0 >= sc.altitude - 3.0,
            "{}",
            s.name
        );
    }
    assert!(free_frames >= 200, "{free_frames} obstacle-free frames");
    assert!(n_obs[1] > 0 && n_obs[2] > 0 && n_obs[3] > 0, "{n_obs:?}");
    let span = |v: &[f64]| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(span(&lat) > 4.0 && span(&vert) > 4.0, "offsets not spread");
    assert!(span(&bf) > 80.0, "b·f not spread");
}

#[test]
fn independent_suite_subset() {
    let exec = exec();
    let specs = flight_indep::suite();
    let rs: Vec<FlightResult> = SUBSET
        .iter()
        .map(|&i| run_one(&specs[i], &exec, Some(8)))
        .collect();
    let s = summarise(&rs);
    print_summary("subset", &s);
    write_report(
        &root().join("report_subset.json"),
        &serde_json::json!({"flights": rs, "summary": s}),
    );
    // The disparity range follows the calibration: max(32, ⌈b·f / 8 m⌉ + 4).
    for r in &rs {
        assert_eq!(
            r.disparities,
            ((r.bf / 8.0).ceil() as u32 + 4).max(32),
            "{}",
            r.name
        );
    }
    // Targets the subset meets today (the full suite checks every acceptance target).
    let free = rs.iter().find(|r| r.kind == "free").unwrap();
    assert_eq!(free.false_alarms, 0, "{free:?}");
    assert_eq!(free.frames, 8);
    // The sign flight is scored on every frame (its detection numbers are printed above;
    // the full suite checks the acceptance targets, which depend on the algorithms).
    let sign = rs.iter().find(|r| r.kind == "sign").unwrap();
    assert_eq!(sign.target_frames, 8, "{sign:?}");
    assert_eq!(sign.frames, 8);
    // At 640 px the disparity's candidates are measurements: the sign 40 → 25 m ahead
    // gives some where the fovea's regions missed it, the obstacle-free flight none.
    assert!(sign.candidates > 0, "{sign:?}");
    assert_eq!(free.candidates, 0, "{free:?}");
}

#[test]
fn full_suite() {
    if std::env::var("VIGIL_FULL_SUITE")
        .map(|v| v != "1")
        .unwrap_or(true)
    {
        println!("set VIGIL_FULL_SUITE=1 to run the full suite");
        return;
    }
    let exec = exec();
    let specs = flight_indep::all_flights();
    // A selection that names nothing real is refused: a typo must not run (and pass)
    // another set than the one asked for.
    let pick: Option<Vec<usize>> = std::env::var("VIGIL_SUITE_FLIGHTS")
        .ok()
        .map(|v| flight_list("VIGIL_SUITE_FLIGHTS", &v, specs.len()));
    let half = std::env::var("VIGIL_SUITE_HALF").ok();
    const HALVES: [&str; 7] = [
        "tuning",
        "held_out",
        "fresh",
        "untouched",
        "sealed",
        "sealed2",
        "sealed3",
    ];
    if let Some(h) = half.as_deref().filter(|h| !HALVES.contains(h)) {
        panic!("VIGIL_SUITE_HALF: {h:?} is not one of {HALVES:?}");
    }
    // VIGIL_SUITE_FLIGHTS runs the listed flights in the listed order.
    let chosen: Vec<&FlightSpec> = match &pick {
        Some(p) => p.iter().filter_map(|&i| specs.get(i)).collect::<Vec<_>>(),
        None => specs.iter().collect::<Vec<_>>(),
    }
    .into_iter()
    .filter(|s| match half.as_deref() {
        Some("tuning") => !s.held_out,
        Some("held_out") => s.held_out && !s.later(),
        Some("fresh") => s.fresh,
        Some("untouched") => s.untouched,
        Some("sealed") => s.sealed,
        Some("sealed2") => s.sealed2,
        Some("sealed3") => s.sealed3,
        // The acceptance suite: flights 0–47 (the others only when named).
        _ => !s.later() || pick.is_some(),
    })
    .collect();
    assert!(!chosen.is_empty(), "no flight selected");
    let own = if half.is_none() {
        own_flights(&exec)
    } else {
        Vec::new()
    };
    let rs: Vec<FlightResult> = chosen.iter().map(|s| run_one(s, &exec, None)).collect();
    let all = summarise(&rs);
    let tuning: Vec<FlightResult> = rs.iter().filter(|r| !r.held_out).cloned().collect();
    let held: Vec<FlightResult> = rs
        .iter()
        .filter(|r| r.held_out && !r.later)
        .cloned()
        .collect();
    let fresh: Vec<FlightResult> = rs.iter().filter(|r| r.fresh).cloned().collect();
    let untouched: Vec<FlightResult> = rs.iter().filter(|r| r.untouched).cloned().collect();
    let (st, sh, sf) = (summarise(&tuning), summarise(&held), summarise(&fresh));
    let su = summarise(&untouched);
    let sealed: Vec<FlightResult> = rs.iter().filter(|r| r.sealed).cloned().collect();
    let ss = summarise(&sealed);
    let sealed2: Vec<FlightResult> = rs.iter().filter(|r| r.sealed2).cloned().collect();
    let ss2 = summarise(&sealed2);
    let sealed3: Vec<FlightResult> = rs.iter().filter(|r| r.sealed3).cloned().collect();
    let ss3 = summarise(&sealed3);
    print_summary("tuning half", &st);
    print_summary("held-out half", &sh);
    if !fresh.is_empty() {
        print_summary("fresh flights", &sf);
    }
    if !untouched.is_empty() {
        print_summary("untouched flights", &su);
    }
    if !sealed.is_empty() {
        print_summary("sealed flights", &ss);
    }
    if !sealed2.is_empty() {
        print_summary("second sealed flights", &ss2);
    }
    if !sealed3.is_empty() {
        print_summary("third sealed flights", &ss3);
    }
    print_summary("all", &all);
    write_report(
        &root().join("report.json"),
        &serde_json::json!({"flights": rs, "summary": all, "tuning": st, "held_out": sh, "fresh": sf, "untouched": su, "sealed": ss, "sealed2": ss2, "sealed3": ss3, "own": own}),
    );
    let mut missed = Vec::new();
    let mut check = |name: &str, ok: bool, v: String| {
        println!("target {name}: {v} {}", if ok { "met" } else { "MISSED" });
        if !ok {
            missed.push(format!("{name}: {v}"));
        }
    };
    check(
        "within median >= 90 %",
        all.within_median >= 0.9,
        format!("{:.1} %", 100.0 * all.within_median),
    );
    check(
        "within worst 10 % >= 80 %",
        all.within_p10 >= 0.8,
        format!("{:.1} %", 100.0 * all.within_p10),
    );
    check(
        "sign first detection median >= 30 m",
        all.sign_first_median_m >= 30.0,
        format!("{:.1} m", all.sign_first_median_m),
    );
    check(
        "pole first detection median >= 25 m",
        all.pole_first_median_m >= 25.0,
        format!("{:.1} m", all.pole_first_median_m),
    );
    check(
        "0 false alarms on obstacle-free flights",
        all.free_false_alarms == 0,
        format!("{} in {} frames", all.free_false_alarms, all.free_frames),
    );
    check(
        "wrong nearest <= 2 % of frames",
        all.wrong_nearest_fraction <= 0.02,
        format!("{:.2} %", 100.0 * all.wrong_nearest_fraction),
    );
    for (name, wf, fa, after) in &own {
        check(
            &format!("{name} 100 %"),
            *wf == 1.0 && *fa == 0 && *after > 0,
            format!("within {:.0} %, {fa} false alarms", 100.0 * wf),
        );
    }
    assert!(missed.is_empty(), "acceptance targets missed: {missed:#?}");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let q = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

/// `vigil vista run` on the bundled flight with a corrupt and a resized frame, the
/// calibration elsewhere (`--calib`), a generic truth file (`--truth`): the bad frames are
/// skipped and named, everything else is written, the exit status is 1; the summary says
/// which disparity count was used and why.
#[test]
fn vista_run_skips_bad_frames_and_reports_inputs() {
    let src = common::asset("vista/flight_sign");
    let d = root().join(format!("badframes_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let seq = d.join("seq");
    copy_dir(&src, &seq);
    // The calibration moves out of the folder.
    std::fs::rename(seq.join("calib.toml"), d.join("cam.toml")).unwrap();
    // The simulator truth is replaced by a generic truth file.
    let t = vigil::vista::sim::sequence::read_truth(&seq.join("truth.json")).unwrap();
    let obs = vigil::vista::sim::sequence::sim_truth_obstacles(&t.frames[0], &t.objects);
    std::fs::remove_file(seq.join("truth.json")).unwrap();
    vigil::vista::sim::sequence::write_truth_csv(&d.join("truth.csv"), &obs, &[]).unwrap();
    // Frame 2: corrupt; frame 3: resized.
    std::fs::write(seq.join("left/000002.png"), b"\x89PNG garbage").unwrap();
    let small = vigil::image::Gray8::new(100, 80).unwrap();
    small.save(seq.join("right/000003.png")).unwrap();
    let out = d.join("out");
    let json = d.join("summary.json");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["vista", "run"])
        .arg(&seq)
        .arg("--out")
        .arg(&out)
        .arg("--calib")
        .arg(d.join("cam.toml"))
        .arg("--truth")
        .arg(d.join("truth.csv"))
        .arg("--json")
        .arg(&json)
        .env("VIGIL_FORCE_CPU", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&st.stderr);
    assert_eq!(st.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("2 of 5 frames skipped"), "{stderr}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["skipped"], serde_json::json!([2, 3]), "{s}");
    assert_eq!(s["skipped_frames"], 2);
    let reasons = s["skipped_reasons"].to_string();
    assert!(
        reasons.contains("000002.png") && reasons.contains("000003.png"),
        "{reasons}"
    );
    // b·f = 127 m·px, r_min = 8 m: ⌈15.9⌉ + 4 = 20, raised to 32.
    assert_eq!(s["disparities"], 32, "{s}");
    assert_eq!(s["disparities_from"], "calibration");
    assert!(s["truth"].as_str().unwrap().ends_with("truth.csv"));
    assert_eq!(s["frames"], 5);
    // Everything else is written: 3 frames of obstacles, 5 rows of frames.csv and eval.csv.
    let frames = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    assert_eq!(frames.lines().count(), 6);
    assert!(frames.lines().nth(3).unwrap().ends_with(",1"));
    let eval = std::fs::read_to_string(out.join("eval.csv")).unwrap();
    assert_eq!(eval.lines().count(), 6);
    for f in ["obstacles.csv", "eval.png", "fig7_000004.png"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    // --disparities overrides, and the summary says so.
    std::fs::copy(src.join("left/000002.png"), seq.join("left/000002.png")).unwrap();
    std::fs::copy(src.join("right/000003.png"), seq.join("right/000003.png")).unwrap();
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["vista", "run"])
        .arg(&seq)
        .arg("--out")
        .arg(d.join("out2"))
        .arg("--calib")
        .arg(d.join("cam.toml"))
        .args(["--disparities", "40", "--panel-every", "0", "--json"])
        .arg(&json)
        .env("VIGIL_FORCE_CPU", "1")
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        (s["disparities"].clone(), s["disparities_from"].clone()),
        (40.into(), "flag".into())
    );
    assert_eq!(s["skipped_frames"], 0);
    // Without --calib the folder has no calib.toml: an error naming it.
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["vista", "run"])
        .arg(&seq)
        .arg("--out")
        .arg(d.join("out3"))
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&st.stderr).contains("calib.toml"));
    let _ = std::fs::remove_dir_all(&d);
}

/// The flight indices of a comma-separated list in variable `var`; an entry that is not
/// an index below `n` is refused with its name (a typo must not run another set).
fn flight_list(var: &str, list: &str, n: usize) -> Vec<usize> {
    list.split(',')
        .map(|x| match x.trim().parse::<usize>() {
            Ok(i) if i < n => i,
            _ => panic!("{var}: {x:?} is not a flight index (0–{})", n - 1),
        })
        .collect()
}

/// Per-frame diagnosis of where the chain loses the target (`VIGIL_SUITE_DIAG=a,b,…`
/// flight indices; nothing runs without it). For the frame's target it prints the
/// stage at which it is first lost: `sad` (under 30 % of its box's pixels carry a
/// disparity within max(1 px, 15 %) of the truth), `fovea` (fewer than 4 sectors in its
/// box with a disparity near the truth), `region:<verdict>` (no measurement matches it:
/// the verdict of the region holding most of its sectors), `track` (measured, no
/// confirmed track on it), `collision` (confirmed, outside the collision volume),
/// `nearest` (another report is the nearest collision obstacle), `error` (nearest, but
/// off by more than 2·Δr) or `ok`. Rendered flights are kept in `$TMPDIR` for reruns.
#[test]
fn suite_diagnose() {
    use vigil::app::vista_io::geometry;
    use vigil::pipeline::vista::VistaPipeline;
    use vigil::vista::eval::{evaluate_frame, match_obstacle, seen, EvalContext};
    use vigil::vista::tracker::Tracker;
    let Ok(list) = std::env::var("VIGIL_SUITE_DIAG") else {
        println!("set VIGIL_SUITE_DIAG=i,j,… to diagnose flights");
        return;
    };
    let exec = exec();
    let specs = flight_indep::all_flights();
    let mut losses: std::collections::BTreeMap<String, usize> = Default::default();
    let mut sad_stats: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    let mut scores = Vec::new();
    for i in flight_list("VIGIL_SUITE_DIAG", &list, specs.len()) {
        let spec = &specs[i];
        let scene = Scene::new(spec);
        // Kept for reruns: in VIGIL_SUITE_CACHE (shared with the suite's runs) or in one
        // folder per user under $TMPDIR.
        let dir = cache_dir()
            .unwrap_or_else(|| std::env::temp_dir().join("vigil_vista_diag"))
            .join(&spec.name);
        flight_indep::write_flight_cached(&scene, &dir, None);
        let seq = Sequence::open(&dir).unwrap();
        let mut params = cli_defaults(&seq);
        let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
        if let Some(k) = env("VIGIL_DIAG_K") {
            params.partition.k = Some(k as usize);
        }
        if let Some(g) = env("VIGIL_DIAG_SEG") {
            params.obstacles.sigma_seg_rel = g;
        }
        if let Some(g) = env("VIGIL_DIAG_PROMOTE") {
            params.tracker.promote = g;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT") {
            params.obstacles.collision_extent = g;
        }
        if let Some(g) = env("VIGIL_DIAG_SPLIT_AREA") {
            params.obstacles.split_min_area_px = g;
        }
        if let Some(g) = env("VIGIL_DIAG_SPLIT_TOL") {
            params.obstacles.split_tol = g;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_V") {
            params.obstacles.collision_extent_vertical = g;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_COLLISION") {
            params.tracker.extent_collision = g != 0.0;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_BRIDGE") {
            params.tracker.extent_bridge_m = g;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_UNION") {
            params.tracker.extent_union = g != 0.0;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_DEPTH") {
            params.tracker.extent_depth = g != 0.0;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_TRANSPARENT") {
            params.tracker.extent_transparent = g != 0.0;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_RANGE") {
            params.tracker.extent_range = g;
        }
        if let Some(g) = env("VIGIL_DIAG_EXTENT_SUPPORT") {
            params.tracker.extent_support = g;
        }
        if let Some(g) = env("VIGIL_DIAG_NEARER") {
            params.tracker.nearer_tentative = g;
        }
        if let Some(g) = env("VIGIL_DIAG_LAMBDA") {
            params.tracker.lambda = g;
        }
        if let Some(g) = env("VIGIL_DIAG_ABSORB") {
            params.tracker.absorb_gated = g != 0.0;
        }
        if let Some(g) = env("VIGIL_DIAG_COAST") {
            params.tracker.coast_frames = g as usize;
        }
        if let Some(g) = env("VIGIL_DIAG_GATE") {
            params.tracker.gate = g;
        }
        if let Some(g) = env("VIGIL_DIAG_IDIFF") {
            params.tracker.max_intensity_diff = g;
        }
        if let Some(m) = env("VIGIL_DIAG_SPLIT") {
            params.obstacles.split_min_sectors = m as usize;
        }
        if let Some(m) = env("VIGIL_DIAG_SPLIT_FAR_RANGE") {
            params.obstacles.split_far_range = m;
        }
        if let Some(m) = env("VIGIL_DIAG_SPLIT_FAR") {
            params.obstacles.split_far = m != 0.0;
        }
        if let Some(m) = env("VIGIL_DIAG_FILL") {
            params.sad.fill = (m != 0.0).then(|| VistaParams::panel_fill(seq.calib.width));
        }
        if let Some(m) = env("VIGIL_DIAG_MIN_FILL") {
            params.obstacles.min_fill = m;
        }
        if let Some(m) = env("VIGIL_DIAG_MINREGION") {
            params.partition.min_region = m as usize;
        }
        if let Some(m) = env("VIGIL_DIAG_RECENTRE") {
            params.focus.recentre_on_tracks = m != 0.0;
        }
        if let Some(m) = env("VIGIL_DIAG_EXTRA") {
            params.focus.extra_fovea = m != 0.0;
        }
        if let Some(m) = env("VIGIL_DIAG_SIGMA_I") {
            params.affinity.sigma_i = m;
        }
        if let Some(m) = env("VIGIL_DIAG_SIGMA_D") {
            params.affinity.sigma_d = m;
        }
        if let Some(m) = env("VIGIL_DIAG_MISSING") {
            params.affinity.missing_disparity = m;
        }
        if let Some(m) = env("VIGIL_DIAG_CAND_MEAS") {
            params.attention.measure = m != 0.0;
        }
        if let Some(m) = env("VIGIL_DIAG_ATTEND") {
            params.focus.attend = m != 0.0;
        }
        if let Some(m) = env("VIGIL_DIAG_ATTEND_CELLS") {
            params.attention.min_cells = m as usize;
        }
        if let Some(m) = env("VIGIL_DIAG_ATTEND_TRACKING") {
            params.focus.attend_while_tracking = m != 0.0;
        }
        if let Some(m) = env("VIGIL_DIAG_ATTEND_AREA") {
            params.attention.min_area_m2 = m;
        }
        if let Some(m) = env("VIGIL_DIAG_ATTEND_FRACTION") {
            params.attention.min_cell_fraction = m;
        }
        if let Some(m) = env("VIGIL_DIAG_EXTRA_KEEP") {
            params.focus.extra_keep_fraction = m;
        }
        if let Some(m) = env("VIGIL_DIAG_RECENTRE_FRACTION") {
            params.focus.recentre_fraction = m;
        }
        if let Some(m) = env("VIGIL_DIAG_MIN_DISPARITY") {
            params.obstacles.min_disparity = m;
        }
        if let Some(m) = env("VIGIL_DIAG_MERGE_TOL") {
            params.obstacles.merge_tol = m;
        }
        if let Some(m) = env("VIGIL_DIAG_VALID_FRACTION") {
            params.obstacles.min_valid_fraction = m;
        }
        if let Some(m) = env("VIGIL_DIAG_GROUND_FRACTION") {
            params.ground.ground_fraction = m;
        }
        if let Some(m) = env("VIGIL_DIAG_FOVEA_SCALE") {
            // Rings and wedges scaled together (sector-count thresholds left as they are).
            let g = params.fovea;
            params.fovea = vigil::vista::fovea::LogPolarGeometry {
                fovea_radius: g.fovea_radius,
                ..vigil::vista::fovea::LogPolarGeometry::new(
                    (g.rings as f64 * m).round() as usize,
                    (g.wedges as f64 * m).round() as usize,
                )
            };
        }
        let geo = geometry(&seq);
        let ctx = EvalContext {
            geo,
            width: seq.calib.width,
            height: seq.calib.height,
            collision: params.obstacles.collision,
        };
        let mut pipe = VistaPipeline::new(&exec);
        pipe.set_rectification(seq.rectification.clone());
        let mut tracker = Tracker::new(params.tracker).unwrap();
        let truth = seq.ground_truth.clone().unwrap();
        println!(
            "== {} bf={:.0} D={} off=({:+.1},{:+.1}) bg={:?}",
            spec.name,
            seq.calib.bf(),
            params.sad.num_disp,
            scene.offset.0,
            scene.offset.1,
            scene.background
        );
        let mut rows = Vec::new();
        let mut sad_checks = std::env::var("VIGIL_DIAG_SADCHECKS").ok().map(|_| {
            let mut m = vigil::stereo::StereoMatcher::new(&exec);
            m.set_rectification(seq.rectification.clone());
            m
        });
        for (k, truth_k) in truth.iter().enumerate().take(seq.len()) {
            let (t, pose) = seq.poses[k];
            let (l, r) = seq.pair(k).unwrap();
            let fo = pipe
                .process(&l, &r, &geo, &pose, t, &params, &mut tracker)
                .unwrap();
            let row = evaluate_frame(k, t, &pose, truth_k, fo.nearest().map(|o| o.position), &ctx);
            if let Ok(dir) = std::env::var("VIGIL_DIAG_DISPARITY_PGM") {
                // The frame's disparity as an 8-bit PGM (6 grey levels per px, 0 = none).
                let d = &fo.disparity;
                let mut pgm = format!("P5\n{} {}\n255\n", d.width, d.height).into_bytes();
                pgm.extend(d.data.iter().map(|&v| {
                    if v.is_finite() && v > 0.0 {
                        (v * 6.0).clamp(1.0, 255.0) as u8
                    } else {
                        0
                    }
                }));
                std::fs::write(format!("{dir}/{}_{k:02}.pgm", spec.name), pgm).unwrap();
            }
            rows.push(row.clone());
            let sn = seen(truth_k, &pose, &ctx);
            if std::env::var("VIGIL_DIAG_CANDIDATES").is_ok() {
                // This frame's candidates (the extra fovea of the next frame looks at the
                // first one off the main centre), each with the truth obstacle it is on.
                let cands = vigil::vista::attention::candidates(
                    &fo.disparity,
                    None,
                    fo.ground.plane.as_ref(),
                    &geo,
                    &pose,
                    &params.obstacles.collision,
                    &params.attention,
                );
                let desc: Vec<String> = cands
                    .iter()
                    .take(4)
                    .map(|c| {
                        let pw = nalgebra::Vector3::from(c.world);
                        let (s_, l_, h_) = pose.flight_frame(&pw);
                        let on = match_obstacle(&sn, &c.world, &pose, &geo)
                            .map_or("-".to_string(), |o| format!("{}#{}", o.kind, o.id));
                        format!(
                            "({:.0},{:.0}) s{s_:.1},l{l_:.1},h{h_:.1} c{} n{} {on}",
                            c.pixel.0, c.pixel.1, c.cells, c.samples
                        )
                    })
                    .collect();
                println!("     candidates {}: {}", cands.len(), desc.join(" | "));
            }
            let Some(tid) = row.target else {
                let ms: Vec<String> = fo
                    .detections
                    .measurements
                    .iter()
                    .map(|e| {
                        let r = fo.detections.regions.iter().find(|r| r.label == e.label);
                        format!(
                            "{:.1}m d={:.1} L{} n={} area={:.0}px² ell=({:.0}x{:.0}) bv={}/{} im=({:.0},{:.0}) ax=({:.1},{:.1},{:.1})",
                            e.range,
                            e.disparity,
                            e.label,
                            r.map_or(0, |r| r.sectors),
                            r.map_or(0.0, |r| r.area),
                            e.image[2],
                            e.image[3],
                            r.map_or(0, |r| r.boundary_inliers),
                            r.map_or(0, |r| r.boundary),
                            e.image[0],
                            e.image[1],
                            e.axes[0],
                            e.axes[1],
                            e.axes[2]
                        )
                    })
                    .collect();
                println!(
                    "  {k:>2} no target; nearest {:?} meas {ms:?}",
                    fo.nearest().map(|o| (o.range, o.position))
                );
                continue;
            };
            let tg = sn.iter().find(|o| o.id == tid).unwrap();
            let zc = pose
                .world_to_cam(&nalgebra::Vector3::from(tg.centre))
                .z
                .max(0.1);
            let d_true = geo.bf() / zc;
            let tol = (1.0f64).max(0.15 * d_true);
            let [u0, v0, u1, v1] = tg.bbox;
            // SAD pixels in the box.
            let (mut npx, mut nvalid, mut ngood) = (0usize, 0usize, 0usize);
            let dm = &fo.disparity;
            for y in
                (v0.ceil().max(0.0) as usize)..=(v1.floor().min(dm.height as f64 - 1.0) as usize)
            {
                for x in
                    (u0.ceil().max(0.0) as usize)..=(u1.floor().min(dm.width as f64 - 1.0) as usize)
                {
                    npx += 1;
                    let d = dm.data[y * dm.width + x] as f64;
                    if d.is_finite() && d >= 0.0 {
                        nvalid += 1;
                        if (d - d_true).abs() <= tol {
                            ngood += 1;
                        }
                    }
                }
            }
            // VIGIL_DIAG_SADCHECKS=1: which check of the matcher removes the box's pixels.
            if let Some(m) = sad_checks.as_mut() {
                let box_px = [u0, v0, u1, v1];
                let line = sad_check_line(m, &l, &r, &params.sad, &box_px, d_true, tol);
                let key = format!(
                    "{}:{:02}m",
                    spec.kind.name(),
                    (tg.range / 10.0).floor() * 10.0
                );
                let e = sad_stats
                    .entry(key)
                    .or_insert_with(|| vec![0.0; line.len() + 1]);
                e[0] += 1.0;
                for (a, b) in e[1..].iter_mut().zip(&line) {
                    *a += b;
                }
                let txt: Vec<String> = SAD_VARIANTS
                    .iter()
                    .zip(line.chunks(2))
                    .map(|(n, c)| format!("{n} {:.0}/{:.0}", 100.0 * c[1], 100.0 * c[0]))
                    .collect();
                println!("     sad checks (near/valid %): {}", txt.join(", "));
            }
            // Fovea sectors in the box.
            let tables = pipe.tables().unwrap();
            let mut sect = Vec::new();
            for s in 0..tables.sectors() {
                let (x, y) = tables.sector_centre(s);
                let (x, y) = (x - 0.5, y - 0.5);
                if x >= u0 && x <= u1 && y >= v0 && y <= v1 {
                    sect.push(s);
                }
            }
            let sgood = sect
                .iter()
                .filter(|&&s| {
                    let d = fo.fovea.disparity[s] as f64;
                    d.is_finite() && (d - d_true).abs() <= tol
                })
                .count();
            let mut lab: std::collections::BTreeMap<u32, usize> = Default::default();
            let labels = fo.detections.labels.as_ref().unwrap_or(&fo.labels);
            for &s in &sect {
                *lab.entry(labels[s]).or_default() += 1;
            }
            let mut labs: Vec<(u32, usize)> = lab.into_iter().collect();
            labs.sort_by_key(|x| std::cmp::Reverse(x.1));
            let lab_desc: Vec<String> = labs
                .iter()
                .take(3)
                .map(
                    |&(lb, n)| match fo.detections.regions.iter().find(|r| r.label == lb) {
                        Some(r) => format!(
                            "L{lb}:{n}/{}s {:?} d={:.1} bv={}/{} var={:.2}",
                            r.sectors, r.verdict, r.d_median, r.boundary_valid, r.boundary, r.d_var
                        ),
                        None if Some(lb) == fo.ground.ground_label => format!("L{lb}:{n} GROUND"),
                        None => format!("L{lb}:{n} merged"),
                    },
                )
                .collect();
            // The extra fovea's regions on the box (its own sector layout).
            if let Some(x) = fo.extra.as_ref() {
                let r_out = params
                    .fovea
                    .max_radius
                    .unwrap_or((seq.calib.width.min(seq.calib.height) / 2) as f64);
                let xg = vigil::vista::fovea::LogPolarGeometry {
                    centre: Some(x.centre),
                    max_radius: Some(r_out),
                    ..params.fovea
                };
                let xt = vigil::vista::fovea::LogPolarTables::build(
                    seq.calib.width,
                    seq.calib.height,
                    &xg,
                )
                .unwrap();
                let xl = x.detections.labels.as_ref().unwrap_or(&x.labels);
                let mut lab: std::collections::BTreeMap<u32, usize> = Default::default();
                for (s, &label) in xl.iter().enumerate().take(xt.sectors()) {
                    let (sx, sy) = xt.sector_centre(s);
                    let (sx, sy) = (sx - 0.5, sy - 0.5);
                    if sx >= u0 && sx <= u1 && sy >= v0 && sy <= v1 {
                        *lab.entry(label).or_default() += 1;
                    }
                }
                let mut labs: Vec<(u32, usize)> = lab.into_iter().collect();
                labs.sort_by_key(|x| std::cmp::Reverse(x.1));
                let desc: Vec<String> = labs
                    .iter()
                    .take(3)
                    .map(
                        |&(lb, n)| match x.detections.regions.iter().find(|r| r.label == lb) {
                            Some(r) => format!(
                                "L{lb}:{n}/{}s {:?} d={:.1} bv={}/{} var={:.2}",
                                r.sectors,
                                r.verdict,
                                r.d_median,
                                r.boundary_valid,
                                r.boundary,
                                r.d_var
                            ),
                            None => format!("L{lb}:{n} merged/ground"),
                        },
                    )
                    .collect();
                let xm: Vec<String> = x
                    .detections
                    .measurements
                    .iter()
                    .map(|e| {
                        let on = match_obstacle(&sn, &e.centre, &pose, &geo)
                            .map_or("-".to_string(), |o| format!("{}#{}", o.kind, o.id));
                        format!("{:.1}m {on}", e.range)
                    })
                    .collect();
                println!(
                    "     extra {:?}@({:.0},{:.0}) box sectors [{}] meas [{}]",
                    x.source,
                    x.centre.0,
                    x.centre.1,
                    desc.join("; "),
                    xm.join(", ")
                );
            }
            let meas =
                fo.detections.measurements.iter().find(|e| {
                    match_obstacle(&sn, &e.centre, &pose, &geo).map(|o| o.id) == Some(tid)
                });
            let conf = fo
                .obstacles
                .iter()
                .find(|o| match_obstacle(&sn, &o.position, &pose, &geo).map(|o| o.id) == Some(tid));
            let trk: Vec<String> = tracker
                .tracks
                .iter()
                .filter(|t| {
                    let q = t.position();
                    match_obstacle(&sn, &[q.x, q.y, q.z], &pose, &geo).map(|o| o.id) == Some(tid)
                })
                .map(|t| {
                    format!(
                        "#{}:{:.2}/h{}/a{}{}",
                        t.id,
                        t.confidence,
                        t.hits,
                        t.age,
                        if t.assigned.is_some() { "" } else { "-" }
                    )
                })
                .collect();
            let nmeas = fo
                .detections
                .measurements
                .iter()
                .filter(|e| match_obstacle(&sn, &e.centre, &pose, &geo).map(|o| o.id) == Some(tid))
                .map(|e| format!("{:.1}", e.range))
                .collect::<Vec<_>>()
                .join(",");
            let loss = if (ngood as f64) < 0.3 * npx as f64 {
                "sad".to_string()
            } else if sgood < 4 {
                "fovea".to_string()
            } else if meas.is_none() && conf.is_none() {
                let v = labs
                    .first()
                    .and_then(|&(lb, _)| fo.detections.regions.iter().find(|r| r.label == lb))
                    .map_or("merged/ground".to_string(), |r| format!("{:?}", r.verdict));
                format!("region:{v}")
            } else if conf.is_none() {
                "track".into()
            } else if !conf.unwrap().collision {
                "collision".into()
            } else if !row.is_target {
                "nearest".into()
            } else if !row.within {
                "error".into()
            } else {
                "ok".into()
            };
            *losses
                .entry(format!("{}:{}", spec.kind.name(), loss))
                .or_default() += 1;
            let wrong = fo
                .nearest()
                .filter(|_| !row.is_target)
                .map(|o| wrong_cause(o, tg, &sn, &pose, &geo));
            if let Some(w) = &wrong {
                *losses
                    .entry(format!("{}:wrong:{w}", spec.kind.name()))
                    .or_default() += 1;
            }
            println!(
                "  {k:>2} r={:>5.1} d*={:>5.1} box={:.0}x{:.0} sad {}/{}/{} fov {}/{} [{}] meas={} [{nmeas}] trk={trk:?} conf={} near={:?} {} err={:.2}/{:.2} truth@({}) focus={:?}{} -> {loss}",
                tg.range,
                d_true,
                u1 - u0,
                v1 - v0,
                ngood,
                nvalid,
                npx,
                sgood,
                sect.len(),
                lab_desc.join("; "),
                meas.map_or("-".into(), |e| {
                    let c = nalgebra::Vector3::from(e.centre);
                    let (s_, l_, h_) = pose.flight_frame(&c);
                    format!(
                        "{:.1}m@(s{s_:.1},l{l_:.1},h{h_:.1})e{:.2}",
                        e.range,
                        (c - nalgebra::Vector3::from(tg.centre)).norm()
                    )
                }),
                conf.map_or("-".into(), |o| {
                    let (s_, l_, h_) = pose.flight_frame(&nalgebra::Vector3::from(o.position));
                    format!(
                        "{:.1}m c{} @(s{s_:.1},l{l_:.1},h{h_:.1}) ax=({:.1},{:.1},{:.1})",
                        o.range, o.collision as u8, o.axes[0], o.axes[1], o.axes[2]
                    )
                }),
                row.matched,
                fo.nearest().or(fo.nearest_withheld.as_ref()).map_or(String::new(), |o| {
                    let (s_, l_, h_) = pose.flight_frame(&nalgebra::Vector3::from(o.position));
                    format!(
                        "{}@(s{s_:.1},l{l_:.1},h{h_:.1}) ax=({:.1},{:.1},{:.1}) c={:.2} m{}",
                        if o.nearest { "nearest" } else { "withheld_by" },
                        o.axes[0], o.axes[1], o.axes[2], o.confidence, o.misses_in_a_row
                    )
                }),
                row.error,
                row.bound,
                {
                    let (s_, l_, h_) = pose.flight_frame(&nalgebra::Vector3::from(tg.centre));
                    format!("s{s_:.1},l{l_:.1},h{h_:.1}")
                },
                fo.focus,
                fo.extra.as_ref().map_or(String::new(), |x| format!(
                    "+{:?}@({:.0},{:.0})k{}r{}",
                    x.source, x.centre.0, x.centre.1, x.kept, x.replaced
                ))
            );
            if let Some(w) = wrong {
                println!("     wrong nearest: {w}");
            }
        }
        let sc = vigil::vista::eval::score(&rows, rows.len(), 0);
        println!(
            "   score {}: first {:.1} m, within {}/{} ({:.1} %), wrong {}/{}, false alarms {}",
            spec.name,
            sc.first_detection_range,
            sc.within_bound,
            sc.after_first,
            100.0 * sc.within_fraction(),
            sc.wrong_nearest,
            sc.target_frames,
            sc.false_alarms
        );
        scores.push((spec.kind, sc));
    }
    let obs: Vec<f64> = scores
        .iter()
        .filter(|(k, s)| *k != Kind::Free && s.target_frames > 0)
        .map(|(_, s)| s.within_fraction())
        .collect();
    let (wm, wp) = median_and_p10(&obs);
    let wrong: usize = scores.iter().map(|(_, s)| s.wrong_nearest).sum();
    let tf: usize = scores.iter().map(|(_, s)| s.target_frames).sum();
    let fa_free: usize = scores
        .iter()
        .filter(|(k, _)| *k == Kind::Free)
        .map(|(_, s)| s.false_alarms)
        .sum();
    println!(
        "diag summary: within median {:.1} %, p10 {:.1} %; wrong {wrong}/{tf} ({:.2} %); free-flight alarms {fa_free}",
        100.0 * wm,
        100.0 * wp,
        100.0 * wrong as f64 / tf.max(1) as f64
    );
    println!("losses: {losses:?}");
    for (k, v) in &sad_stats {
        let n = v[0];
        let txt: Vec<String> = SAD_VARIANTS
            .iter()
            .zip(v[1..].chunks(2))
            .map(|(name, c)| format!("{name} {:.0}/{:.0}", 100.0 * c[1] / n, 100.0 * c[0] / n))
            .collect();
        println!(
            "sad checks {k} ({n} frames, mean near/valid % of box pixels): {}",
            txt.join(", ")
        );
    }
}

/// Matcher variants of the SAD-check attribution: the defaults, each check off alone,
/// all three off, and a 5×5 block (texture scaled with the area).
const SAD_VARIANTS: [&str; 7] = [
    "default",
    "no-texture",
    "no-unique",
    "no-lr",
    "none",
    "block5",
    "no-fill",
];

/// For each of [`SAD_VARIANTS`]: the fraction of the box's pixels with a valid disparity
/// and the fraction within `tol` of `d_true` (pairs, in that order).
fn sad_check_line(
    m: &mut vigil::stereo::StereoMatcher,
    l: &vigil::image::Gray8,
    r: &vigil::image::Gray8,
    base: &vigil::stereo::SadParams,
    bx: &[f64; 4],
    d_true: f64,
    tol: f64,
) -> Vec<f64> {
    let mut out = Vec::new();
    for v in 0..SAD_VARIANTS.len() {
        let mut p = base.clone();
        match v {
            1 => p.texture = 0,
            2 => p.uniqueness = 0,
            3 => p.lr_tol = None,
            4 => {
                p.texture = 0;
                p.uniqueness = 0;
                p.lr_tol = None;
            }
            5 => {
                p.texture = (p.texture as f64 * 25.0 / (p.block * p.block) as f64).round() as u32;
                p.block = 5;
            }
            6 => p.fill = None,
            _ => {}
        }
        let d = m.compute(l, r, &p).unwrap();
        let (mut n, mut valid, mut near) = (0usize, 0usize, 0usize);
        let [u0, v0, u1, v1] = *bx;
        for y in (v0.ceil().max(0.0) as usize)..=(v1.floor().min(d.height as f64 - 1.0) as usize) {
            for x in (u0.ceil().max(0.0) as usize)..=(u1.floor().min(d.width as f64 - 1.0) as usize)
            {
                n += 1;
                let q = d.data[y * d.width + x] as f64;
                if q.is_finite() {
                    valid += 1;
                    near += ((q - d_true).abs() <= tol) as usize;
                }
            }
        }
        let n = n.max(1) as f64;
        out.push(valid as f64 / n);
        out.push(near as f64 / n);
    }
    out
}

/// Why a wrong nearest obstacle `o` is not the frame's target `tg`: `other:<kind>` (it
/// is another truth obstacle), `ground` (its centre within 1 m of the ground), `post`
/// (at the target's range, below the target box in the image, within its columns — a
/// sign's post, when the truth leaves it out: `VIGIL_SUITE_NO_POST=1`), `behind` (farther than the target by more than 2·Δr: the background
/// beyond it), `front` (nearer by more than 2·Δr) or `beside` (at its range, off its
/// grown box).
fn wrong_cause(
    o: &vigil::vista::tracker::ObstacleReport,
    tg: &vigil::vista::eval::SeenObstacle,
    seen: &[vigil::vista::eval::SeenObstacle],
    pose: &vigil::vista::obstacles::CameraPose,
    geo: &vigil::vista::obstacles::StereoGeometry,
) -> String {
    use vigil::vista::eval::match_obstacle;
    if let Some(m) = match_obstacle(seen, &o.position, pose, geo) {
        return format!("other:{}", m.kind);
    }
    let (_, _, h) = pose.flight_frame(&nalgebra::Vector3::from(o.position));
    let z = pose.position[2] + h;
    if z < 1.0 {
        return "ground".into();
    }
    let bound = 2.0 * geo.delta_r(tg.range);
    let cam = pose.world_to_cam(&nalgebra::Vector3::from(o.position));
    let (u, v) = geo.project(&cam).unwrap_or((f64::NAN, f64::NAN));
    let [u0, v0, u1, _] = tg.bbox;
    let margin = 0.25 * (u1 - u0) + 3.0;
    if o.range > tg.range + bound {
        "behind".into()
    } else if o.range < tg.range - bound {
        "front".into()
    } else if v > v0 && u >= u0 - margin && u <= u1 + margin {
        "post".into()
    } else {
        "beside".into()
    }
}
