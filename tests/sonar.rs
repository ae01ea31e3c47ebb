//! Sonar frames and `vigil sonar segment`: the real side-scan crop under assets/, a polar
//! frame with known targets, and bad input in a batch.

use std::path::{Path, PathBuf};
use std::process::Command;
use vigil::frontend::{FrontEndParams, Level, Readback};
use vigil::image::Gray8;
use vigil::sonar::frame::{FrameMeta, Polar};
use vigil::sonar::segment::segment_file;
use vigil::sonar::{BlobOptions, Frame, Geometry, Sensor};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vigil-tests-sonar-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn vigil(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .env("VIGIL_PROGRESS", "0")
        .output()
        .expect("run vigil")
}

#[test]
fn segment_cli_on_real_crop() {
    let out = tmp("crop");
    let frame = assets().join("b002_crop.toml");
    let o = vigil(&[
        "sonar",
        "segment",
        frame.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--median",
        "7",
        "--low",
        "98%",
        "--high",
        "99.7%",
        "--min-area",
        "6",
        "--json",
        out.join("summary.json").to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.starts_with("sonar segment:"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("b002_crop.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        vigil::sonar::features::BLOB_CSV_HEADER
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    // The strong returns, derived here without vigil's front end: a brute-force 7×7
    // median (edges replicated), the 98 % / 99.7 % levels from their definition, 8-connected
    // flood fill, hysteresis, area ≥ 6, not touching the image border.
    let img = Gray8::load(assets().join("b002_crop.png")).unwrap();
    let expected = reference_blobs(&img, 7, 98.0, 99.7, 6);
    assert!(
        expected.len() >= 5,
        "the reference finds only {} returns",
        expected.len()
    );
    let found: Vec<[u64; 5]> = rows
        .iter()
        .map(|r| {
            [
                r[17] as u64,
                r[18] as u64,
                r[19] as u64,
                r[20] as u64,
                r[7] as u64,
            ]
        })
        .filter(|b| b[0] > 0 && b[1] > 0 && b[2] + 1 < 480 && b[3] + 1 < 360)
        .collect();
    let mut exp_sorted = expected.clone();
    exp_sorted.sort();
    let mut found_sorted = found.clone();
    found_sorted.sort();
    assert_eq!(
        found_sorted, exp_sorted,
        "blobs (bbox x0, y0, x1, y1, area) against the reference"
    );
    // The brightest reference return (largest area) is among them with its exact box.
    let biggest = expected.iter().max_by_key(|b| b[4]).unwrap();
    assert!(
        found.contains(biggest),
        "largest return {biggest:?} missing"
    );
    for r in &rows {
        // Port side-scan: y > 0, beyond the 4 m range offset; x within 36 pings × 0.1 m.
        assert!(r[2] > 4.0 && r[2] < 4.0 + 480.0 * 0.05, "y {}", r[2]);
        assert!(r[1] >= 0.0 && r[1] < 36.0, "x {}", r[1]);
        // area_m2 = area_px × 0.05 × 0.1 on a flat side-scan.
        assert!(
            (r[8] - r[7] * 0.005).abs() < 1e-6,
            "area {} vs {}",
            r[8],
            r[7]
        );
        assert!(r[7] >= 6.0);
    }
    let ov = Gray8::load(out.join("b002_crop_overlay.png")).unwrap();
    assert_eq!((ov.width, ov.height), (480, 360));
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(js["blobs"].as_u64().unwrap() as usize, rows.len());
    assert_eq!(js["failed"], 0);
}

/// A polar multibeam frame with two bright discs at known positions; speckle-free background.
fn polar_frame(dir: &Path) -> (PathBuf, Vec<[f64; 2]>) {
    let p = Polar::sector(0.0, 10.0, std::f64::consts::FRAC_PI_2, 120, 200);
    let g = Geometry::Polar(p);
    let targets = vec![[6.0, 1.5], [4.0, -2.0]];
    let mut img = Gray8::new(120, 200).unwrap();
    for j in 0..200 {
        for i in 0..120 {
            let [x, y] = g.pixel_to_head(i as f64, j as f64);
            let mut v = 20 + ((i * 31 + j * 17) % 23) as u8;
            for t in &targets {
                if (x - t[0]).hypot(y - t[1]) < 0.35 {
                    v = 240;
                }
            }
            img.set(i, j, v);
        }
    }
    let meta = FrameMeta {
        time: 1.0,
        sensor: Sensor::Multibeam,
        geometry: g,
        image: None,
        scan_duration: 0.0,
        sweep: vigil::sonar::frame::Sweep::LeftToRight,
    };
    (Frame::save(&meta, &img, dir, "polar").unwrap(), targets)
}

#[test]
fn polar_frame_blobs_land_on_targets_in_metres() {
    let d = tmp("polar");
    let (sidecar, targets) = polar_frame(&d);
    let params = FrontEndParams {
        median: 3,
        low: Level::Absolute(120),
        high: Level::Absolute(200),
        ..Default::default()
    };
    let s = segment_file(&sidecar, BlobOptions::default(), |img, _| {
        vigil::cpu::frontend::run(img, &params, Readback::default())
    })
    .unwrap();
    assert_eq!(s.blobs.len(), 2);
    for t in &targets {
        let b = s
            .blobs
            .iter()
            .min_by(|a, b| {
                let da = (a.pos[0] - t[0]).hypot(a.pos[1] - t[1]);
                let db = (b.pos[0] - t[0]).hypot(b.pos[1] - t[1]);
                da.total_cmp(&db)
            })
            .unwrap();
        // Within a cell: Δr = 0.05 m, r·Δθ ≤ 10·π/240 ≈ 0.13 m.
        assert!(
            (b.pos[0] - t[0]).hypot(b.pos[1] - t[1]) < 0.08,
            "{:?} vs {t:?}",
            b.pos
        );
        let a = std::f64::consts::PI * 0.35 * 0.35;
        assert!((b.area_m2 - a).abs() / a < 0.2, "area {} vs {a}", b.area_m2);
        assert!(
            (b.phi1 - 1.0 / std::f64::consts::TAU).abs() < 0.03,
            "φ1 {}",
            b.phi1
        );
    }
}

#[test]
fn segment_batch_continues_past_bad_files_and_fails() {
    let d = tmp("bad");
    let (good, _) = polar_frame(&d);
    let text = std::fs::read_to_string(&good).unwrap();
    // Bad sidecars: negative range, NaN, unknown sensor, size mismatch.
    let bad = [
        (
            "neg",
            text.replace("range_min = 0.0", "range_min = -2.0"),
            "geometry.range_min",
        ),
        (
            "nan",
            text.replace("range_max = 10.0", "range_max = nan"),
            "geometry.range_max",
        ),
        (
            "laser",
            text.replace("\"multibeam\"", "\"laser\""),
            "unknown sensor kind",
        ),
        (
            "size",
            text.replace("beams = 120", "beams = 121"),
            "geometry.beams",
        ),
    ];
    let mut args: Vec<String> = vec!["sonar".into(), "segment".into(), good.display().to_string()];
    for (name, t, _) in &bad {
        let p = d.join(format!("{name}.toml"));
        std::fs::write(&p, t).unwrap();
        args.push(p.display().to_string());
    }
    // A truncated PNG and a text file posing as an image (bare images).
    std::fs::write(d.join("trunc.png"), b"\x89PNG\r\n\x1a\n\0\0").unwrap();
    std::fs::write(d.join("notes.pgm"), b"hello").unwrap();
    args.push(d.join("trunc.png").display().to_string());
    args.push(d.join("notes.pgm").display().to_string());
    let out = d.join("out");
    args.extend(["--out".into(), out.display().to_string()]);
    args.extend([
        "--median".into(),
        "3".into(),
        "--low".into(),
        "120".into(),
        "--high".into(),
        "200".into(),
    ]);
    let refs: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let o = vigil(&refs);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "a batch with bad files must fail");
    for (name, _, field) in &bad {
        let line = stderr
            .lines()
            .find(|l| l.contains(&format!("{name}.toml")))
            .unwrap_or_else(|| panic!("no error for {name}: {stderr}"));
        assert!(line.contains(field), "{line}");
    }
    assert!(
        stderr.contains("trunc.png") && stderr.contains("notes.pgm"),
        "{stderr}"
    );
    assert!(
        stdout.contains("ok=1") && stdout.contains("failed=6"),
        "{stdout}"
    );
    // The good frame was still processed.
    assert!(out.join("polar.csv").exists() && out.join("polar_overlay.png").exists());
}

#[test]
fn bad_parameters_are_rejected_with_the_flag_named() {
    let d = tmp("params");
    let (good, _) = polar_frame(&d);
    let g = good.display().to_string();
    let o = d.join("o").display().to_string();
    for (args, needle) in [
        (vec!["--median", "4"], "median"),
        (vec!["--median", "17"], "median"),
        (vec!["--low", "99%", "--high", "97%"], "low"),
        (vec!["--low", "300"], "255"),
        (vec!["--detection", "cfar"], "--detection"),
        (vec!["--detection", "range:bands=0"], "bands"),
        (vec!["--detection", "range:low=3,high=2"], "high"),
        (vec!["--detection", "range:noise=NaN"], "noise"),
        (vec!["--detection", "range:floor=0"], "floor"),
        (vec!["--detection", "range:width=3"], "width"),
    ] {
        let mut a = vec!["sonar", "segment", g.as_str(), "--out", o.as_str()];
        a.extend(args.iter().copied());
        let r = vigil(&a);
        assert!(!r.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// Reference double threshold written from the definitions (no vigil code): returns
/// `[x0, y0, x1, y1, area]` of every kept component that does not touch the border.
fn reference_blobs(img: &Gray8, k: usize, low_p: f64, high_p: f64, min_area: u64) -> Vec<[u64; 5]> {
    let (w, h) = (img.width, img.height);
    let r = (k / 2) as i64;
    let mut f = vec![0u8; w * h];
    let mut win = Vec::with_capacity(k * k);
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            win.clear();
            for dy in -r..=r {
                for dx in -r..=r {
                    let xx = (x + dx).clamp(0, w as i64 - 1) as usize;
                    let yy = (y + dy).clamp(0, h as i64 - 1) as usize;
                    win.push(img.data[yy * w + xx]);
                }
            }
            win.sort_unstable();
            f[y as usize * w + x as usize] = win[win.len() / 2];
        }
    }
    let mut sorted = f.clone();
    sorted.sort_unstable();
    // Smallest v with count(≤ v) ≥ p/100 · N.
    let level = |p: f64| {
        let need = (p / 100.0 * (w * h) as f64).ceil() as usize;
        sorted[need.max(1) - 1]
    };
    let (hi, lo) = (level(high_p), level(low_p));
    let lo = lo.min(hi);
    let mut seen = vec![false; w * h];
    let mut out = Vec::new();
    for s in 0..w * h {
        if seen[s] || f[s] < lo {
            continue;
        }
        seen[s] = true;
        let mut stack = vec![s];
        let (mut b, mut area, mut seeded) = ([u64::MAX, u64::MAX, 0, 0], 0u64, false);
        while let Some(i) = stack.pop() {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            area += 1;
            seeded |= f[i] >= hi;
            b = [
                b[0].min(x as u64),
                b[1].min(y as u64),
                b[2].max(x as u64),
                b[3].max(y as u64),
            ];
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    if !seen[j] && f[j] >= lo {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        let border = b[0] == 0 || b[1] == 0 || b[2] as usize + 1 >= w || b[3] as usize + 1 >= h;
        if seeded && !border && area >= min_area {
            out.push([b[0], b[1], b[2], b[3], area]);
        }
    }
    out
}

#[test]
fn sweep_direction_is_read_validated_and_written() {
    let p = Path::new("frame_0001.toml");
    let base = "time = 2.0\nsensor = \"mechanical\"\nscan_duration = 2.0\n{sweep}\n[geometry]\nkind = \"polar\"\nrange_min = 0.0\nrange_max = 5.0\nbearing_start = 0.7854\nbearing_end = -0.7854\nbeams = 90\nrange_bins = 100\n";
    let parse = |sweep: &str| FrameMeta::parse(&base.replace("{sweep}", sweep), p);
    use vigil::sonar::frame::Sweep;
    let l2r = parse("").unwrap();
    assert_eq!(l2r.sweep, Sweep::LeftToRight);
    let r2l = parse("sweep = \"right_to_left\"").unwrap();
    assert_eq!(r2l.sweep, Sweep::RightToLeft);
    assert_eq!(
        parse("sweep = \"left_to_right\"").unwrap().sweep,
        Sweep::LeftToRight
    );
    // Column 0 is acquired first left→right and last right→left.
    assert!((l2r.column_time(0.0) - (2.0 + 2.0 * 0.5 / 90.0)).abs() < 1e-12);
    assert!((r2l.column_time(0.0) - (2.0 + 2.0 * 89.5 / 90.0)).abs() < 1e-12);
    assert!((r2l.column_time(89.0) - (2.0 + 2.0 * 0.5 / 90.0)).abs() < 1e-12);
    // Round trip through the sidecar text.
    let again = FrameMeta::parse(&r2l.to_toml(), p).unwrap();
    assert_eq!(again, r2l);
    assert_eq!(FrameMeta::parse(&l2r.to_toml(), p).unwrap(), l2r);
    // Anything else is an error naming the file, the key and the value.
    for bad in ["sweep = \"up\"", "sweep = \"\"", "sweep = \"leftright\""] {
        let e = parse(bad).unwrap_err().to_string();
        assert!(
            e.contains("frame_0001.toml") && e.contains("`sweep`") && e.contains("right_to_left"),
            "{bad}: {e}"
        );
    }
    let e = parse("sweep = 1").unwrap_err().to_string();
    assert!(e.contains("frame_0001.toml") && e.contains("sweep"), "{e}");
    // A negative scan duration is rejected and points at the sweep key.
    let neg = base
        .replace("scan_duration = 2.0", "scan_duration = -2.0")
        .replace("{sweep}", "");
    let e = FrameMeta::parse(&neg, p).unwrap_err().to_string();
    assert!(
        e.contains("frame_0001.toml")
            && e.contains("`scan_duration`")
            && e.contains("-2")
            && e.contains("right_to_left"),
        "{e}"
    );
}

#[test]
fn segment_cli_range_detection_on_real_crop() {
    // Range-normalised levels on the side-scan crop: bands run along the columns (the
    // slant range), so the per-band levels differ across the swath.
    let out = tmp("crop-range");
    let frame = assets().join("b002_crop.toml");
    let o = vigil(&[
        "sonar",
        "segment",
        frame.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--median",
        "7",
        "--detection",
        "range:bands=16,noise=50,low=1.1,high=1.2",
        "--min-area",
        "6",
        "--json",
        out.join("summary.json").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let n = js["blobs"].as_u64().unwrap();
    // The CPU twin with the columns axis gives the same blobs as the CLI (which takes the
    // axis from the side-scan geometry).
    let img = Gray8::load(assets().join("b002_crop.png")).unwrap();
    let p = FrontEndParams {
        median: 7,
        detection: vigil::frontend::Detection::parse("range:bands=16,noise=50,low=1.1,high=1.2")
            .unwrap()
            .for_geometry(&Frame::load(&frame).unwrap().meta.geometry),
        ..Default::default()
    };
    let cpu = vigil::cpu::frontend::run(&img, &p, Readback::default()).unwrap();
    let expect = cpu
        .components
        .iter()
        .filter(|c| c.area >= 6 && !c.touches_border(480, 360))
        .count() as u64;
    assert_eq!(n, expect);
    assert!(n >= 10, "{n} blobs");
    let lv = &cpu.band_levels;
    assert_eq!(lv.len(), 16);
    let (lo, hi) = (
        lv.iter().map(|l| l.0).min().unwrap(),
        lv.iter().map(|l| l.0).max().unwrap(),
    );
    assert!(hi - lo > 30, "band levels barely vary: {lv:?}");
}

/// `vigil sonar segment` over a folder overlaps frame i + 1's front end with frame i's
/// blobs, CSV and overlay; `VIGIL_OVERLAP=0` runs them one after the other. Every output
/// byte is the same, with a corrupt frame in the folder (reported in order, exit 1).
#[test]
fn segment_folder_overlap_changes_no_output() {
    let src = assets().join("sim_tank");
    let dir = tmp("overlap_in");
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap().path();
        std::fs::copy(&e, dir.join(e.file_name().unwrap())).unwrap();
    }
    std::fs::write(dir.join("frame_0003.png"), b"not a png").unwrap();
    let run = |overlap: &str| {
        let out = tmp(&format!("overlap_out{overlap}"));
        let js = out.join("s.json");
        let o = Command::new(env!("CARGO_BIN_EXE_vigil"))
            .args(["sonar", "segment", dir.to_str().unwrap(), "--out"])
            .arg(out.join("o"))
            .arg("--json")
            .arg(&js)
            .env("VIGIL_OVERLAP", overlap)
            .env("VIGIL_PROGRESS", "0")
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(1),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
        assert_eq!(
            (s["ok"].as_u64(), s["failed"].as_u64()),
            (Some(15), Some(1))
        );
        if vigil::gpu::context::require_gpu() {
            assert_eq!(s["backend"], "gpu");
        }
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(out.join("o"))
            .unwrap()
            .map(|e| {
                let p = e.unwrap().path();
                let name = p.file_name().unwrap().to_string_lossy().into_owned();
                (name, std::fs::read(&p).unwrap())
            })
            .collect();
        files.sort();
        (files, s["errors"].clone())
    };
    let (on, on_err) = run("1");
    let (off, off_err) = run("0");
    assert_eq!(on.len(), 30, "15 CSVs and 15 overlays");
    assert!(on == off, "outputs differ with the overlap on and off");
    assert_eq!(on_err, off_err);
    assert!(
        on_err[0].as_str().unwrap().contains("frame_0003"),
        "{on_err}"
    );
}
