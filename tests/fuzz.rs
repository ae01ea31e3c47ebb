//! Fuzzing harness on the stable toolchain: a seeded mutation loop over valid examples (the
//! bundled `assets/` and small generated files) for every parser and loader.
//!
//! Property, for every case: no panic, no case slower than [`CASE_BOUND`], and either an
//! error whose message names the file, or a result that passes the target's validity
//! checks (finite numbers, consistent sizes, a usable calibration, …).
//!
//! * `cargo test --test fuzz` runs [`DEFAULT_CASES`] cases per target with a fixed seed.
//! * `VIGIL_FUZZ_CASES=1000000` runs that many per target; `VIGIL_FUZZ_SEED` changes the
//!   seed; `VIGIL_FUZZ_TARGET=name` runs only the targets whose name contains `name`.
//! * Every file in `tests/fuzz/<target>/` is replayed first (the regression corpus). A
//!   failing case is written there as `crash-<seed>-<case>` so it stays a regression case.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const DEFAULT_CASES: usize = 20_000;
const CASE_BOUND: Duration = Duration::from_secs(10);
const MAX_LEN: usize = 1 << 16;

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn asset(rel: &str) -> Vec<u8> {
    std::fs::read(manifest().join("assets").join(rel)).unwrap()
}

/// Tokens that break parsers: special floats, extremes, separators, type changes.
const TOKENS: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "1e-300",
    "0",
    "-0",
    "-1",
    "1",
    "2",
    "0.0",
    "1e9",
    "-1e9",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999",
    "65535",
    "65536",
    "\"x\"",
    "[]",
    "{}",
    "[1, 2]",
    "true",
    "\n",
    "=",
    ",",
    ":",
    "[",
    "]",
    "\"",
    "#",
    " ",
    "\t",
    "\r\n",
    "-",
    ".",
    "e",
    "0x10",
    "1.5",
    "-5",
    "100000",
];

fn is_num_byte(b: u8) -> bool {
    b.is_ascii_digit() || b == b'.' || b == b'-' || b == b'+' || b == b'e'
}

/// One mutated case from the seeds.
fn mutate(rng: &mut Pcg64, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut v = seeds[rng.gen_range(0..seeds.len())].clone();
    let ops = rng.gen_range(1..=4);
    for _ in 0..ops {
        let n = v.len();
        match rng.gen_range(0..9) {
            0 if n > 0 => {
                let i = rng.gen_range(0..n);
                v[i] ^= 1 << rng.gen_range(0..8);
            }
            1 if n > 0 => {
                let i = rng.gen_range(0..n);
                v[i] = *b"\x00\xff\n\"[=,-.0 9"
                    .get(rng.gen_range(0..13))
                    .unwrap_or(&rng.gen());
            }
            2 if n > 0 => {
                let i = rng.gen_range(0..n);
                let l = rng.gen_range(1..=16.min(n - i));
                v.drain(i..i + l);
            }
            3 if n > 0 => {
                let i = rng.gen_range(0..n);
                let l = rng.gen_range(1..=64.min(n - i));
                let chunk = v[i..i + l].to_vec();
                let at = rng.gen_range(0..=v.len());
                v.splice(at..at, chunk);
            }
            4 => {
                let t = TOKENS[rng.gen_range(0..TOKENS.len())].as_bytes();
                let at = rng.gen_range(0..=n);
                v.splice(at..at, t.iter().copied());
            }
            5 | 6 if n > 0 => {
                // Replace a number (the most productive mutation for validation bugs).
                let starts: Vec<usize> = (0..n)
                    .filter(|&i| v[i].is_ascii_digit() && (i == 0 || !is_num_byte(v[i - 1])))
                    .collect();
                if let Some(&s) = starts.get(rng.gen_range(0..starts.len().max(1))) {
                    let mut e = s;
                    while e < n && is_num_byte(v[e]) {
                        e += 1;
                    }
                    let s = if s > 0 && v[s - 1] == b'-' { s - 1 } else { s };
                    let t = TOKENS[rng.gen_range(0..21)].as_bytes();
                    v.splice(s..e, t.iter().copied());
                }
            }
            7 if n > 0 => v.truncate(rng.gen_range(0..n)),
            8 => {
                // Splice a line of another seed in.
                let o = &seeds[rng.gen_range(0..seeds.len())];
                if !o.is_empty() {
                    let i = rng.gen_range(0..o.len());
                    let e = o[i..]
                        .iter()
                        .position(|&b| b == b'\n')
                        .map_or(o.len(), |p| i + p + 1);
                    let at = rng.gen_range(0..=v.len());
                    v.splice(at..at, o[i..e].iter().copied());
                }
            }
            _ => {}
        }
    }
    v.truncate(MAX_LEN);
    v
}

/// What a target does with one input written to `path`: `Ok` after its validity checks
/// passed (they panic otherwise), `Err(message)` for a parser error.
type Run = dyn Fn(&Path) -> Result<(), String> + Sync;

struct Target {
    name: &'static str,
    /// File name the case is written to (inside a per-target folder).
    file: &'static str,
    seeds: Vec<Vec<u8>>,
    run: Box<Run>,
}

fn cases() -> usize {
    std::env::var("VIGIL_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_CASES)
}

fn seed() -> u64 {
    std::env::var("VIGIL_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5EED_F022)
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "panic".into())
}

/// Runs one case; `Err` describes a property violation.
fn one(t: &Target, path: &Path, data: &[u8]) -> Result<bool, String> {
    std::fs::write(path, data).unwrap();
    let clock = Instant::now();
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (t.run)(path)));
    let took = clock.elapsed();
    if took > CASE_BOUND {
        return Err(format!("took {took:?} (bound {CASE_BOUND:?})"));
    }
    match r {
        Err(p) => {
            let m = panic_message(&*p);
            let short: String = m.chars().take(400).collect();
            Err(format!("panicked: {short}"))
        }
        Ok(Ok(())) => Ok(true),
        Ok(Err(msg)) => {
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            let dir = path
                .parent()
                .unwrap()
                .file_name()
                .unwrap()
                .to_string_lossy()
                .to_string();
            if msg.trim().is_empty() {
                Err("empty error message".into())
            } else if !(msg.contains(&name) || msg.contains(&dir)) {
                Err(format!("error does not name the file {name}: {msg}"))
            } else {
                Ok(false)
            }
        }
    }
}

fn fuzz(t: Target) {
    if let Ok(f) = std::env::var("VIGIL_FUZZ_TARGET") {
        if !t.name.contains(&f) {
            return;
        }
    }
    // tmpfs when there is one: a case is written and read back every time.
    let base = if Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let dir = base.join(format!("vigil-fuzz-{}-{}", t.name, std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(t.file);
    let corpus = manifest().join("tests/fuzz").join(t.name);
    // Quiet panics: they are caught and reported per case.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut failures = Vec::new();
    // Seeds must be valid and the regression corpus must pass.
    let mut replay: Vec<(String, Vec<u8>)> = t
        .seeds
        .iter()
        .enumerate()
        .map(|(i, s)| (format!("seed {i}"), s.clone()))
        .collect();
    if let Ok(rd) = std::fs::read_dir(&corpus) {
        let mut files: Vec<PathBuf> = rd.map(|e| e.unwrap().path()).collect();
        files.sort();
        for f in files {
            replay.push((f.display().to_string(), std::fs::read(&f).unwrap()));
        }
    }
    for (what, data) in &replay {
        match one(&t, &path, data) {
            Ok(valid) => {
                if what.starts_with("seed") && !valid {
                    failures.push(format!("{what} is not accepted: {:?}", (t.run)(&path)));
                }
            }
            Err(e) => failures.push(format!("{what}: {e}")),
        }
    }
    let n = cases();
    let s = seed();
    let mut rng = Pcg64::seed_from_u64(s ^ fxhash(t.name));
    let (mut valid, mut errors) = (0usize, 0usize);
    let clock = Instant::now();
    for k in 0..n {
        let data = mutate(&mut rng, &t.seeds);
        match one(&t, &path, &data) {
            Ok(true) => valid += 1,
            Ok(false) => errors += 1,
            Err(e) => {
                std::fs::create_dir_all(&corpus).unwrap();
                let keep = corpus.join(format!("crash-{s:x}-{k}"));
                std::fs::write(&keep, &data).unwrap();
                failures.push(format!("case {k} (kept as {}): {e}", keep.display()));
                if failures.len() > 20 {
                    break;
                }
            }
        }
    }
    std::panic::set_hook(hook);
    eprintln!(
        "fuzz {}: {} cases (seed {s:#x}) in {:.1} s: {valid} valid, {errors} clear errors, {} failures; {} regression/seed inputs replayed",
        t.name,
        valid + errors + failures.len(),
        clock.elapsed().as_secs_f64(),
        failures.len(),
        replay.len()
    );
    std::fs::remove_dir_all(&dir).ok();
    assert!(failures.is_empty(), "{}:\n{}", t.name, failures.join("\n"));
}

fn fxhash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

/// Fails when the Debug form holds a NaN or infinite number (quoted strings do not count).
fn finite_debug(what: &str, s: &str) {
    let mut in_str = false;
    let mut tok = String::new();
    let mut bad = None;
    for ch in s.chars().chain(std::iter::once(' ')) {
        if ch == '"' {
            in_str = !in_str;
            tok.clear();
            continue;
        }
        if in_str {
            continue;
        }
        if ch.is_alphanumeric() || ch == '.' || ch == '-' || ch == '_' {
            tok.push(ch);
        } else {
            if matches!(tok.as_str(), "NaN" | "inf" | "-inf") {
                bad = Some(tok.clone());
            }
            tok.clear();
        }
    }
    if let Some(b) = bad {
        let short: String = s.chars().take(300).collect();
        panic!("{what}: accepted the non-finite value {b}: {short}");
    }
}

// ---- targets ------------------------------------------------------------------------------

#[test]
fn fuzz_sonar_sidecar() {
    use vigil::sonar::FrameMeta;
    fuzz(Target {
        name: "sidecar",
        file: "frame.toml",
        seeds: vec![
            asset("sonar/b002_crop.toml"),
            asset("sonar/sim_tank/frame_0000.toml"),
        ],
        run: Box::new(|p| {
            let m = FrameMeta::load(p).map_err(|e| e.to_string())?;
            let g = &m.geometry;
            assert!(g.width() > 0 && g.height() > 0, "{m:?}");
            finite_debug("sidecar", &format!("{m:?}"));
            // What is accepted must survive its own writer.
            let back = FrameMeta::parse(&m.to_toml(), p)
                .unwrap_or_else(|e| panic!("re-reading the written sidecar failed: {e}"));
            assert_eq!(back.geometry.width(), g.width());
            Ok(())
        }),
    });
}

#[test]
fn fuzz_sequence_settings() {
    use vigil::sonar::sim::SequenceSettings;
    fuzz(Target {
        name: "sequence_toml",
        file: "sequence.toml",
        seeds: vec![asset("sonar/sim_tank/sequence.toml")],
        run: Box::new(|p| {
            // Value checks (sigma_range = nan, p_d = 2, …) belong to the CML settings
            // validation (issue 12 item 6, cml-est); this target checks the loader itself.
            let _ = SequenceSettings::load(p.parent().unwrap()).map_err(|e| e.to_string())?;
            Ok(())
        }),
    });
}

#[test]
fn fuzz_sonar_truth_json() {
    fuzz(Target {
        name: "sonar_truth_json",
        file: "truth.json",
        seeds: vec![asset("sonar/sim_tank/truth.json")],
        run: Box::new(|p| {
            let t = vigil::sonar::SonarTruth::load(p).map_err(|e| e.to_string())?;
            finite_debug("truth.json", &format!("{t:?}"));
            Ok(())
        }),
    });
}

/// The bundled calibration at 40 × 30 pixels (remap tables stay small).
fn small_calib() -> Vec<u8> {
    String::from_utf8(asset("vista/flight_sign/calib.toml"))
        .unwrap()
        .replace("image_size = [320, 240]", "image_size = [40, 30]")
        .into_bytes()
}

fn calib_check(c: &vigil::stereo::Calibration) {
    finite_debug("calibration", &format!("{c:?}"));
    // Rectification builds width × height remap tables; the seeds use a small image size
    // so that this stays fast (see `small_calib`).
    let r = c.rectify();
    finite_debug(
        "rectification",
        &format!(
            "{:?} {:?} {} {} {} {}",
            r.R1, r.R2, r.f, r.cx, r.cy, r.baseline
        ),
    );
    assert!(
        r.f > 0.0 && r.baseline > 0.0,
        "rectified f {} baseline {}",
        r.f,
        r.baseline
    );
}

#[test]
fn fuzz_calibration_toml() {
    fuzz(Target {
        name: "calib_toml",
        file: "calib.toml",
        seeds: vec![small_calib()],
        run: Box::new(|p| {
            let c = vigil::stereo::Calibration::load(p).map_err(|e| e.to_string())?;
            calib_check(&c);
            Ok(())
        }),
    });
}

fn opencv_yaml_seed() -> Vec<u8> {
    let m = "[ 317.5, 0., 159.5, 0., 317.5, 119.5, 0., 0., 1. ]";
    let d = "[ -0.05, 0.01, 0.001, -0.0005, 0. ]";
    format!(
        "%YAML:1.0\n---\nimage_width: 40\nimage_height: 30\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {m}\nD1: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: {d}\nM2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: {m}\nD2: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: {d}\nR: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0.,\n       0., 1., 0.,\n       0., 0., 1. ]\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -0.4, 0.002, 0.001 ]\n"
    )
    .into_bytes()
}

#[test]
fn fuzz_calibration_opencv_yaml() {
    fuzz(Target {
        name: "calib_yaml",
        file: "calib.yml",
        seeds: vec![opencv_yaml_seed()],
        run: Box::new(|p| {
            let c = vigil::stereo::Calibration::load(p).map_err(|e| e.to_string())?;
            calib_check(&c);
            Ok(())
        }),
    });
}

#[test]
fn fuzz_vista_sequence_calib() {
    fuzz(Target {
        name: "vista_calib",
        file: "calib.toml",
        seeds: vec![small_calib()],
        run: Box::new(|p| {
            let (c, s, _) =
                vigil::vista::sim::sequence::read_calib(p).map_err(|e| e.to_string())?;
            calib_check(&c);
            finite_debug("vista calib", &format!("{s:?}"));
            Ok(())
        }),
    });
}

fn pfm_seed(w: usize, h: usize, big_endian: bool) -> Vec<u8> {
    let scale = if big_endian { "1.0" } else { "-1.0" };
    let mut out = format!("Pf\n{w} {h}\n{scale}\n").into_bytes();
    for i in 0..w * h {
        let v = if i % 7 == 3 {
            f32::INFINITY
        } else {
            i as f32 * 0.25
        };
        out.extend_from_slice(&if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        });
    }
    out
}

#[test]
fn fuzz_pfm_disparity() {
    fuzz(Target {
        name: "pfm",
        file: "disp.pfm",
        seeds: vec![pfm_seed(5, 4, false), pfm_seed(3, 2, true)],
        run: Box::new(|p| {
            let (w, h, d) = vigil::stereo::io::load(p, 16.0, true).map_err(|e| e.to_string())?;
            assert_eq!(d.len(), w * h);
            assert!(
                d.iter().all(|v| !v.is_nan()),
                "NaN must become invalid (inf)"
            );
            Ok(())
        }),
    });
}

fn png16_seed() -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!("vigil-fuzz-seed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("seed16.png");
    let data: Vec<u16> = (0..6 * 5).map(|i| (i * 37 % 1024) as u16).collect();
    vigil::image::save_gray16(&p, 6, 5, &data).unwrap();
    let b = std::fs::read(&p).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    b
}

#[test]
fn fuzz_png16_disparity() {
    fuzz(Target {
        name: "png16",
        file: "disp.png",
        seeds: vec![png16_seed()],
        run: Box::new(|p| {
            let (w, h, d) = vigil::stereo::io::load(p, 16.0, true).map_err(|e| e.to_string())?;
            assert_eq!(d.len(), w * h);
            assert!(d.iter().all(|v| !v.is_nan()));
            Ok(())
        }),
    });
}

const OBS_SEED: &str = "time,x,y,size,phi1,target\n0,1.5,2.0,0.4,0.1,0\n0,3.0,-1.0,0.2,0.3,-1\n1,1.4,2.1,0.4,0.1,0\n2,,\n3,1.3,2.2,0.5,0.2,1\n";
const OBS_SEED2: &str = "time,x,y\n0.5,1,2\n1.0,1.1,2.1\n1.0,5,5\n";

#[test]
fn fuzz_observation_csv() {
    fuzz(Target {
        name: "observations_csv",
        file: "obs.csv",
        seeds: vec![OBS_SEED.into(), OBS_SEED2.into()],
        run: Box::new(|p| {
            let (frames, labels) =
                vigil::app::cml_io::read_observations_csv(p, true).map_err(|e| e.to_string())?;
            assert_eq!(frames.len(), labels.len());
            finite_debug("observations", &format!("{frames:?}"));
            Ok(())
        }),
    });
}

#[test]
fn fuzz_odometry_csv() {
    let dir = std::env::temp_dir().join(format!("vigil-fuzz-odoframes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let obs = dir.join("obs.csv");
    std::fs::write(&obs, OBS_SEED).unwrap();
    let (frames, _) = vigil::app::cml_io::read_observations_csv(&obs, true).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    fuzz(Target {
        name: "odometry_csv",
        file: "odo.csv",
        seeds: vec![
            b"time,dx,dy,dpsi\n1,0.1,0,0\n2,0.1,0.01,0.02\n3,0.2,0,-0.01\n".to_vec(),
            b"time,dx,dy,dpsi,q_xx,q_yy,q_psi\n1,0.1,0,0,0.01,0.01,0.001\n".to_vec(),
        ],
        run: Box::new(move |p| {
            let mut f = frames.clone();
            let st = vigil::app::cml_io::read_odometry_csv(p, &mut f).map_err(|e| e.to_string())?;
            // Each frame takes at most one (composed) odometry: duplicate times are rejected
            // by the reader (issue 12 item 6), so more attached than frames is a defect. The
            // cases that showed it are in tests/fuzz/odometry_csv.
            let attached = f.iter().filter(|o| o.odometry.is_some()).count();
            assert_eq!(st.frames_with_odometry, attached, "{st:?}");
            assert!(
                st.frames_with_odometry + st.frames_without_odometry <= f.len(),
                "odometry attached to more than the {} frames: {st:?}",
                f.len()
            );
            finite_debug("odometry", &format!("{f:?}"));
            Ok(())
        }),
    });
}

#[test]
fn fuzz_vista_poses() {
    fuzz(Target {
        name: "poses_csv",
        file: "poses.csv",
        seeds: vec![asset("vista/flight_sign/poses.csv")],
        run: Box::new(|p| {
            let v = vigil::vista::sim::sequence::read_poses(p).map_err(|e| e.to_string())?;
            finite_debug("poses", &format!("{v:?}"));
            Ok(())
        }),
    });
}

#[test]
fn fuzz_vista_truth_json() {
    fuzz(Target {
        name: "vista_truth_json",
        file: "truth.json",
        seeds: vec![asset("vista/flight_sign/truth.json")],
        run: Box::new(|p| {
            let t = vigil::vista::sim::sequence::read_truth(p).map_err(|e| e.to_string())?;
            finite_debug("vista truth.json", &format!("{:?}", t.params));
            Ok(())
        }),
    });
}

/// MATRIX has no config file: its configuration is the [`Scenario`] struct. This target
/// writes the story scenario's numbers as `key = value` lines, mutates them, parses them
/// back into the struct and runs `sim::run` (time-capped) on whatever `validate` accepts.
#[test]
fn fuzz_matrix_config() {
    use vigil::matrix::app::PlannerKind;
    use vigil::matrix::sim;
    let base = sim::story_scenario(PlannerKind::Rrt);
    let seed_text = format!(
        "dt = {}\nt_max = {}\nsense_period = {}\nsensing_range = {}\ntracking_allowance = {}\nv_max = {}\nturn_rate_max = {}\na_max = {}\nclimb_rate_max = {}\nmargin = {}\n",
        base.config.dt,
        base.config.t_max,
        base.config.sense_period,
        base.config.sensing_range,
        base.config.tracking_allowance,
        base.config.limits.v_max,
        base.config.limits.turn_rate_max,
        base.config.limits.a_max,
        base.config.limits.climb_rate_max,
        base.config.app.margin,
    );
    fuzz(Target {
        name: "matrix_config",
        file: "matrix.cfg",
        seeds: vec![seed_text.into_bytes()],
        run: Box::new(move |p| {
            let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
            let mut s = base.clone();
            for line in text.lines().filter(|l| !l.trim().is_empty()) {
                let (k, v) = line
                    .split_once('=')
                    .ok_or_else(|| format!("{}: line {line:?} has no '='", p.display()))?;
                let v: f64 = v
                    .trim()
                    .parse()
                    .map_err(|_| format!("{}: {}: {v:?} is not a number", p.display(), k.trim()))?;
                let c = &mut s.config;
                match k.trim() {
                    "dt" => c.dt = v,
                    "t_max" => c.t_max = v,
                    "sense_period" => c.sense_period = v,
                    "sensing_range" => c.sensing_range = v,
                    "tracking_allowance" => c.tracking_allowance = v,
                    "v_max" => c.limits.v_max = v,
                    "turn_rate_max" => c.limits.turn_rate_max = v,
                    "a_max" => c.limits.a_max = v,
                    "climb_rate_max" => c.limits.climb_rate_max = v,
                    "margin" => c.app.margin = v,
                    other => return Err(format!("{}: unknown key {other:?}", p.display())),
                }
            }
            s.config
                .validate()
                .map_err(|e| format!("{}: {e}", p.display()))?;
            // Bounded run: the number of steps is what `validate` must keep finite.
            let steps = s.config.t_max / s.config.dt;
            assert!(
                steps.is_finite() && steps <= 10_000_000.0,
                "validate accepted {steps} steps"
            );
            if s.config.t_max / s.config.dt <= 100.0 {
                let r = sim::run_ground_truth(&s).map_err(|e| format!("{}: {e}", p.display()))?;
                assert!(r.rows.iter().all(|row| row.p.iter().all(|v| v.is_finite())));
            }
            Ok(())
        }),
    });
}
