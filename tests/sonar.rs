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
    assert!(
        rows.len() >= 3,
        "expected several rock returns, got {}",
        rows.len()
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
    let s = segment_file(&sidecar, BlobOptions::default(), |img| {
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
    ] {
        let mut a = vec!["sonar", "segment", g.as_str(), "--out", o.as_str()];
        a.extend(args.iter().copied());
        let r = vigil(&a);
        assert!(!r.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
