//! The reliability probe list (issue 12): each bad or edge input that used to give a silent
//! wrong answer, a lost or overwritten output, a panic or an abort, with the behaviour it
//! has now. Every test here failed before its fix. README "Reliability" lists them.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use vigil::image::Gray8;

fn vigil() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vigil"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vigil-rel-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// No panic (101) and no abort (134) — the status of every probe.
fn no_crash(o: &Output) {
    let c = o.status.code();
    assert!(
        c == Some(0) || c == Some(1),
        "exit {c:?} (expected 0 or 1): {}",
        stderr(o)
    );
}

/// A small textured stereo pair (right = left shifted by 4 px) written as PNGs.
fn pair(dir: &Path) -> (PathBuf, PathBuf) {
    let (w, h) = (64, 48);
    let mut l = Gray8::new(w, h).unwrap();
    let mut r = Gray8::new(w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            let v =
                |x: usize| ((x * 37 + y * 91) % 251) as u8 ^ (((x / 3 + y / 2) * 17) % 256) as u8;
            l.set(x, y, v(x));
            r.set(x, y, v(x + 4));
        }
    }
    let (lp, rp) = (dir.join("left.png"), dir.join("right.png"));
    l.save(&lp).unwrap();
    r.save(&rp).unwrap();
    (lp, rp)
}

// ---- 1. a failing sensor in the closed loop ---------------------------------------------

#[test]
fn probe_matrix_vista_failed_frames_abort_and_are_counted() {
    let d = tmp("m16");
    let json = d.join("s.json");
    let o = vigil()
        .args([
            "matrix",
            "sim",
            "--source",
            "vista",
            "--vista-width",
            "16",
            "--out",
        ])
        .arg(d.join("out"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    no_crash(&o);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("outcome=completed"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["outcome"], "aborted");
    assert!(v["sensor_failures"].as_u64().unwrap() >= 1, "{v}");
    assert!(
        stderr(&o).contains("sensing step(s) failed"),
        "{}",
        stderr(&o)
    );
    // Everything else is still written.
    for f in ["trajectory.csv", "events.csv", "top_view.png"] {
        assert!(d.join("out").join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&d).ok();
}

// ---- 3. output integrity -----------------------------------------------------------------

#[test]
fn probe_closed_stdout_does_not_panic_and_still_writes_json() {
    let d = tmp("pipe");
    let json = d.join("s.json");
    let mut child = vigil()
        .args(["matrix", "sim", "--out"])
        .arg(d.join("out"))
        .arg("--json")
        .arg(&json)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // `| head -0`: the reader is gone before the first line
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["command"], "matrix sim");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn probe_json_or_preview_naming_another_output_is_rejected() {
    let d = tmp("coll");
    let (l, r) = pair(&d);
    let before = std::fs::read(&l).unwrap();
    let disp = d.join("d.pfm");
    let cases: Vec<Vec<std::ffi::OsString>> = vec![
        vec!["--json".into(), disp.clone().into()],
        vec!["--preview".into(), disp.clone().into()],
        vec!["--preview".into(), l.clone().into()],
        vec![
            "--ply".into(),
            d.join("right.png").into(),
            "--focal".into(),
            "50".into(),
            "--baseline".into(),
            "0.1".into(),
        ],
    ];
    for extra in cases {
        let o = vigil()
            .args(["stereo", "disparity", "--max-disp", "16", "--left"])
            .arg(&l)
            .arg("--right")
            .arg(&r)
            .arg("--out")
            .arg(&disp)
            .args(&extra)
            .output()
            .unwrap();
        no_crash(&o);
        assert_eq!(o.status.code(), Some(1), "{extra:?} was accepted");
        let e = stderr(&o);
        assert!(
            e.contains("used both as") || e.contains("would overwrite"),
            "{e}"
        );
        assert!(
            !disp.exists(),
            "{extra:?}: computed and wrote before rejecting"
        );
    }
    assert_eq!(
        std::fs::read(&l).unwrap(),
        before,
        "the input was overwritten"
    );
    assert!(r.exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn probe_out_equal_to_the_input_folder_is_rejected() {
    let d = tmp("outin");
    let frames = d.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for f in [
        "frame_0000.png",
        "frame_0000.toml",
        "frame_0001.png",
        "frame_0001.toml",
    ] {
        std::fs::copy(
            common::asset(&format!("sonar/sim_tank/{f}")),
            frames.join(f),
        )
        .unwrap();
    }
    for out in [frames.clone(), frames.join("sub")] {
        let o = vigil()
            .args(["sonar", "segment"])
            .arg(&frames)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        no_crash(&o);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(stderr(&o).contains("input folder"), "{}", stderr(&o));
    }
    assert_eq!(
        std::fs::read_dir(&frames).unwrap().count(),
        4,
        "files were added"
    );
    // `sonar segment` with the same --json as a blob CSV is rejected too.
    let out = d.join("out");
    let o = vigil()
        .args(["sonar", "segment"])
        .arg(&frames)
        .arg("--out")
        .arg(&out)
        .arg("--json")
        .arg(out.join("frame_0000.csv"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("used both as"), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).ok();
}

/// `cml run`, `vista run` and `sim stereo` plan every output before any work: `--json`
/// naming another output and `--out` equal to or inside the input folder are refused, and
/// nothing is written.
#[test]
fn probe_cml_vista_sim_outputs_are_planned_before_any_work() {
    let d = tmp("plan3");
    let count = |p: &Path| std::fs::read_dir(p).map(|r| r.count()).unwrap_or(0);
    // cml run: a two-frame copy of the simulated tank
    let seq = d.join("tank");
    std::fs::create_dir_all(&seq).unwrap();
    for f in [
        "frame_0000.png",
        "frame_0000.toml",
        "frame_0001.png",
        "frame_0001.toml",
    ] {
        std::fs::copy(common::asset(&format!("sonar/sim_tank/{f}")), seq.join(f)).unwrap();
    }
    let out = d.join("cml");
    for (o_dir, json, needle) in [
        (out.clone(), Some(out.join("map.json")), "used both as"),
        (
            out.clone(),
            Some(out.join("./obstacles/../trajectory.csv")),
            "used both as",
        ),
        (seq.clone(), None, "would overwrite"),
        (seq.join("out"), None, "would overwrite"),
    ] {
        let mut c = vigil();
        c.args(["cml", "run"]).arg(&seq).arg("--out").arg(&o_dir);
        if let Some(j) = &json {
            c.arg("--json").arg(j);
        }
        let o = c.output().unwrap();
        no_crash(&o);
        assert_eq!(
            o.status.code(),
            Some(1),
            "{o_dir:?} {json:?}: {}",
            stderr(&o)
        );
        assert!(stderr(&o).contains(needle), "{}", stderr(&o));
        assert_eq!(count(&out), 0, "cml run wrote before rejecting");
        assert_eq!(count(&seq), 4, "cml run wrote into its input folder");
    }
    // sim stereo: a tiny flight; `--json` naming poses.csv or a frame is refused unrendered.
    let flight = d.join("flight");
    for name in ["poses.csv", "left/000001.png"] {
        let o = vigil()
            .args([
                "sim", "stereo", "--width", "64", "--height", "48", "--frames", "2",
            ])
            .arg("--out")
            .arg(&flight)
            .arg("--json")
            .arg(flight.join(name))
            .output()
            .unwrap();
        no_crash(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains("used both as"), "{}", stderr(&o));
        assert!(!flight.join("poses.csv").exists() && !flight.join("left/000000.png").exists());
    }
    let o = vigil()
        .args([
            "sim", "stereo", "--width", "64", "--height", "48", "--frames", "2",
        ])
        .args(["--clutter", "2", "--out"])
        .arg(&flight)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let files = count(&flight);
    // vista run: --json naming obstacles.csv or a panel, --out equal to / inside the sequence
    let vout = d.join("vista");
    for (o_dir, json, needle) in [
        (
            vout.clone(),
            Some(vout.join("obstacles.csv")),
            "used both as",
        ),
        (
            vout.clone(),
            Some(vout.join("fig7_000001.png")),
            "used both as",
        ),
        (
            vout.clone(),
            Some(flight.join("poses.csv")),
            "would overwrite",
        ),
        (flight.clone(), None, "would overwrite"),
        (flight.join("left"), None, "would overwrite"),
    ] {
        let mut c = vigil();
        c.args(["vista", "run"])
            .arg(&flight)
            .arg("--out")
            .arg(&o_dir);
        if let Some(j) = &json {
            c.arg("--json").arg(j);
        }
        let o = c.output().unwrap();
        no_crash(&o);
        assert_eq!(
            o.status.code(),
            Some(1),
            "{o_dir:?} {json:?}: {}",
            stderr(&o)
        );
        assert!(stderr(&o).contains(needle), "{}", stderr(&o));
        assert_eq!(count(&vout), 0, "vista run wrote before rejecting");
        assert_eq!(
            count(&flight),
            files,
            "vista run wrote into its input folder"
        );
    }
    std::fs::remove_dir_all(&d).ok();
}

#[cfg(unix)]
#[test]
fn probe_disk_full_is_a_clean_write_error_without_truncated_files() {
    // RLIMIT_FSIZE makes every write beyond 4 KiB fail (EFBIG), like a full disk; SIGXFSZ is
    // ignored so the write returns the error instead of killing the process.
    let d = tmp("full");
    let (l, r) = pair(&d);
    let disp = d.join("d.pfm"); // 64 × 48 × 4 bytes > 4 KiB
    let cmd = format!(
        "trap '' XFSZ; ulimit -f 8; exec '{}' stereo disparity --max-disp 16 --left '{}' --right '{}' --out '{}'",
        env!("CARGO_BIN_EXE_vigil"),
        l.display(),
        r.display(),
        disp.display()
    );
    let o = Command::new("sh").arg("-c").arg(&cmd).output().unwrap();
    no_crash(&o);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("cannot write") && e.contains("d.pfm"), "{e}");
    assert!(!e.contains("cannot read"), "{e}");
    let left: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(!disp.exists(), "a truncated d.pfm was left: {left:?}");
    assert!(left.iter().all(|n| !n.contains("vigil-tmp")), "{left:?}");
    std::fs::remove_dir_all(&d).ok();
}

// ---- 6. validation -------------------------------------------------------------------------

#[test]
fn probe_stereo_argument_errors_name_the_right_option() {
    let d = tmp("args");
    let (l, r) = pair(&d);
    let o = vigil()
        .args([
            "stereo",
            "disparity",
            "--min-disp",
            "100",
            "--max-disp",
            "16",
            "--left",
        ])
        .arg(&l)
        .arg("--right")
        .arg(&r)
        .arg("--out")
        .arg(d.join("x.pfm"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("min_disp"), "{}", stderr(&o));
    let o = vigil()
        .args(["sim", "stereo", "--width", "0", "--out"])
        .arg(d.join("s"))
        .output()
        .unwrap();
    no_crash(&o);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("--width") && !e.contains("baseline"), "{e}");
    // An 8-bit image given as --disp is refused.
    let o = vigil()
        .args(["stereo", "eval", "--disp"])
        .arg(&l)
        .arg("--gt")
        .arg(&l)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("8-bit PNG is not a disparity map"),
        "{}",
        stderr(&o)
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn probe_error_chains_are_not_repeated() {
    let o = vigil()
        .args([
            "stereo",
            "disparity",
            "--left",
            "/nonexistent/l.png",
            "--right",
            "/nonexistent/r.png",
            "--out",
            "/tmp/x.pfm",
        ])
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
}

/// An EKF (stochastic map) error wrapped by the tracker and the CML pipeline, and a
/// foveation error wrapped by the segmentation and VISTA: a chain printer (`{:#}`, as
/// `vigil demo` uses) says each cause once (it said the map's message three times).
#[test]
fn probe_ekf_and_vista_error_chains_say_each_cause_once() {
    use vigil::pipeline::cml::CmlError;
    use vigil::slam::SlamError;
    use vigil::track::TrackError;
    let e = CmlError::Track {
        frame: 3,
        t: 0.3,
        error: TrackError::from(SlamError::NonFinite {
            field: "observation x".into(),
        }),
    };
    let s = format!("{:#}", anyhow::Error::new(e));
    assert_eq!(
        s, "frame 3 (t = 0.3 s): stochastic map: non-finite value in observation x",
        "{s}"
    );
    let e = vigil::pipeline::vista::VistaError::from(vigil::vista::segment::SegmentError::from(
        vigil::vista::fovea::FoveaError::Geometry {
            field: "rings",
            value: 0.0,
            reason: "must be ≥ 1".into(),
        },
    ));
    let s = format!("{:#}", anyhow::Error::new(e));
    assert_eq!(s.matches("must be ≥ 1").count(), 1, "{s}");
}

#[test]
fn probe_headless_gpu_commands_print_no_wayland_noise() {
    let o = vigil()
        .arg("info")
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(!stderr(&o).contains("XDG_RUNTIME_DIR"), "{}", stderr(&o));
}

#[test]
fn probe_pfm_scale_zero_and_sidecar_ranges_are_errors() {
    let d = tmp("val");
    let p = d.join("z.pfm");
    let mut b = b"Pf\n2 1\n0\n".to_vec();
    b.extend_from_slice(&[0u8; 8]);
    std::fs::write(&p, b).unwrap();
    let e = vigil::stereo::io::read_pfm(&p).unwrap_err().to_string();
    assert!(e.contains("scale") && e.contains("z.pfm"), "{e}");
    let good = std::fs::read_to_string(common::asset("sonar/sim_tank/frame_0000.toml")).unwrap();
    let s = d.join("f.toml");
    let huge = good
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("range_max") {
                "range_max = 1e300".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let e = vigil::sonar::FrameMeta::parse(&huge, &s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("range_max") && e.contains("out of range"), "{e}");
    let typed = huge.replace("range_max = 1e300", "range_max = \"far\"");
    let e = vigil::sonar::FrameMeta::parse(&typed, &s)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("range_max"),
        "TOML type error must name the key: {e}"
    );
    let ss = std::fs::read_to_string(common::asset("sonar/b002_crop.toml")).unwrap();
    let high = ss.replace("altitude = 0.0", "altitude = 1000.0");
    let e = vigil::sonar::FrameMeta::parse(&high, &s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("altitude") && e.contains("slant range"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

fn yaml(m: &str, d: &str, t: &str, rows: &str) -> String {
    format!(
        "%YAML:1.0\n---\nimage_width: 64\nimage_height: 48\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {m} ]\nD1: !!opencv-matrix\n   rows: 1\n   cols: {rows}\n   dt: d\n   data: [ {d} ]\nM2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 50., 0., 32., 0., 50., 24., 0., 0., 1. ]\nD2: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\nR: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ {t} ]\n"
    )
}

#[test]
fn probe_opencv_yaml_is_checked_not_truncated() {
    use vigil::stereo::Calibration;
    let p = Path::new("c.yml");
    let m = "50., 0., 32., 0., 50., 24., 0., 0., 1.";
    let d5 = "0.01, 0., 0., 0., 0.";
    let t = "-0.1, 0., 0.";
    let ok = Calibration::from_opencv_yaml(&yaml(m, d5, t, "5"), p).unwrap();
    assert_eq!(ok.left.dist[0], 0.01);
    // 8 coefficients with zero rational terms are fine; non-zero ones are refused.
    let d8z = "0.01, 0., 0., 0., 0., 0., 0., 0.";
    assert!(Calibration::from_opencv_yaml(&yaml(m, d8z, t, "8"), p).is_ok());
    for (what, text) in [
        (
            "8 coefficients",
            yaml(m, "0.01, 0., 0., 0., 0., 0.2, 0., 0.", t, "8"),
        ),
        (
            "14 coefficients",
            yaml(
                m,
                "0.01, 0., 0., 0., 0., 0., 0., 0., 0., 0., 0., 0., 0.1, 0.",
                t,
                "14",
            ),
        ),
        ("rows x cols", yaml(m, d5, t, "4")),
        (
            "skew",
            yaml("50., 0.5, 32., 0., 50., 24., 0., 0., 1.", d5, t, "5"),
        ),
        (
            "bottom row",
            yaml("50., 0., 32., 0., 50., 24., 0., 0., 2.", d5, t, "5"),
        ),
        ("vertical baseline", yaml(m, d5, "0., -0.1, 0.", "5")),
        ("positive x baseline", yaml(m, d5, "0.1, 0., 0.", "5")),
    ] {
        let e = Calibration::from_opencv_yaml(&text, p);
        assert!(e.is_err(), "{what} was accepted");
        let e = e.unwrap_err().to_string();
        assert!(e.contains("c.yml"), "{what}: {e}");
    }
}

// ---- 7. bounds -----------------------------------------------------------------------------

#[test]
fn probe_runs_that_cannot_finish_are_rejected_up_front() {
    let d = tmp("bounds");
    for (args, key) in [
        (vec!["sim", "sonar", "--clutter", "1e9"], "--clutter"),
        (vec!["sim", "sonar", "--frames", "100000000"], "--frames"),
    ] {
        let t = std::time::Instant::now();
        let o = vigil()
            .args(&args)
            .arg("--out")
            .arg(d.join("s"))
            .output()
            .unwrap();
        no_crash(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        assert!(stderr(&o).contains(key), "{}", stderr(&o));
        assert!(
            t.elapsed().as_secs() < 20,
            "{args:?} was not rejected up front"
        );
    }
    let (l, r) = pair(&d);
    let o = vigil()
        .args([
            "stereo",
            "segment",
            "--mode",
            "exact",
            "--rings",
            "128",
            "--wedges",
            "256",
            "--max-disp",
            "16",
            "--left",
        ])
        .arg(&l)
        .arg("--right")
        .arg(&r)
        .arg("--out")
        .arg(d.join("seg"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("max-flows"), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn probe_a_failing_bench_stage_is_not_timed_as_zero() {
    let r = vigil::bench::time_ms_try(3, || Err::<(), _>("device limit"));
    assert_eq!(r, Err("device limit".to_string()));
    let row = vigil::bench::failed_row("sonar.frontend", "x", "8000x8000", "device limit");
    let t = vigil::bench::table(&[row]);
    assert!(
        t.contains("failed") && !t.contains("inf") && !t.contains("0.000"),
        "{t}"
    );
}

// ---- 8. GPU limits and host devices --------------------------------------------------------

/// A device with a 1 MiB storage binding limit (the adapter's own device, limits lowered),
/// wrapped as a host device would be.
fn small_limit_gpu() -> Option<vigil::gpu::Gpu> {
    common::gpu()?;
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    let instance = wgpu::Instance::new(desc);
    let adapter =
        pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .ok()?;
    let mut limits = adapter.limits();
    limits.max_storage_buffer_binding_size = 1 << 20;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("host"),
        required_limits: limits,
        ..Default::default()
    }))
    .unwrap();
    let g = vigil::gpu::Gpu::from_device(device, queue);
    assert_eq!(
        g.info.name,
        adapter.get_info().name,
        "from_device lost the adapter name"
    );
    assert_eq!(g.info.device_type, adapter.get_info().device_type);
    Some(g)
}

#[test]
fn probe_frame_beyond_a_device_limit_runs_on_the_cpu() {
    use vigil::frontend::{FrontEnd, FrontEndParams, Readback};
    let Some(g) = small_limit_gpu() else { return };
    let exec = vigil::gpu::Exec::Gpu(std::sync::Arc::new(g));
    let mut fe = FrontEnd::new(&exec);
    let img = vigil::bench::synthetic_sonar(640, 480, 3); // 1.2 MB per-pixel buffer > 1 MiB
    let rb = Readback {
        filtered: false,
        labels: true,
    };
    let p = FrontEndParams::default();
    let out = fe.run(&img, &p, rb).unwrap();
    let cpu = vigil::cpu::frontend::run(&img, &p, rb).unwrap();
    assert_eq!(out.components, cpu.components);
    assert_eq!(out.labels, cpu.labels);
    assert_eq!(fe.cpu_fallback_frames(), 1);
}

#[test]
fn probe_stereo_pair_beyond_a_device_limit_runs_on_the_cpu() {
    use vigil::stereo::disparity::{SadParams, StereoMatcher};
    let Some(g) = small_limit_gpu() else { return };
    let exec = vigil::gpu::Exec::Gpu(std::sync::Arc::new(g));
    // 640×480: the 1.2 MB SAD per-pixel buffer exceeds the 1 MiB binding limit
    let (w, h) = (640, 480);
    let mut l = Gray8::new(w, h).unwrap();
    let mut r = Gray8::new(w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            let v =
                |x: usize| ((x * 37 + y * 91) % 251) as u8 ^ (((x / 3 + y / 2) * 17) % 256) as u8;
            l.set(x, y, v(x));
            r.set(x, y, v(x + 7));
        }
    }
    let p = SadParams::default();
    let mut m = StereoMatcher::new(&exec);
    let got = m.compute(&l, &r, &p).unwrap();
    let cpu = StereoMatcher::new(&vigil::gpu::Exec::Cpu)
        .compute(&l, &r, &p)
        .unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    assert_eq!(bits(&got.data), bits(&cpu.data));
    assert_eq!(bits(&got.confidence), bits(&cpu.confidence));
    assert_eq!(m.cpu_fallback_frames(), 1);
    // a small pair still runs on the GPU
    let (ls, rs) = (
        l.crop(0, 0, 256, 128).unwrap(),
        r.crop(0, 0, 256, 128).unwrap(),
    );
    let small = m.compute(&ls, &rs, &p).unwrap();
    assert_eq!(m.cpu_fallback_frames(), 1);
    let cpu_small = StereoMatcher::new(&vigil::gpu::Exec::Cpu)
        .compute(&ls, &rs, &p)
        .unwrap();
    assert_eq!(bits(&small.data), bits(&cpu_small.data));
}

#[test]
fn probe_fovea_frame_beyond_a_device_limit_runs_on_the_cpu() {
    use vigil::vista::fovea::{Foveator, LogPolarGeometry, Stat};
    let Some(g) = small_limit_gpu() else { return };
    let exec = vigil::gpu::Exec::Gpu(std::sync::Arc::new(g));
    // 640×480: the 1.2 MB disparity buffer exceeds the 1 MiB binding limit
    let (w, h) = (640, 480);
    let mut img = Gray8::new(w, h).unwrap();
    let mut disp = vigil::image::GrayF32::new(w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            img.set(x, y, ((x * 31 + y * 17) % 256) as u8);
            disp.set(x, y, ((x * 7 + y * 3) % 64) as f32 * 0.5);
        }
    }
    let geo = LogPolarGeometry::new(64, 128);
    let mut f = Foveator::new(&exec);
    let got = f.records(&img, &disp, &geo, Stat::Median).unwrap();
    let cpu = Foveator::new(&vigil::gpu::Exec::Cpu)
        .records(&img, &disp, &geo, Stat::Median)
        .unwrap();
    assert_eq!(got, cpu);
    assert_eq!(f.cpu_fallback_frames(), 1);
}

// ---- GPU test helpers ------------------------------------------------------------------------

/// Run by `probe_gpu_tests_fail_or_say_skipped` in a child process with no Vulkan driver.
#[test]
fn gpu_helper_child() {
    if std::env::var("VIGIL_REL_CHILD").is_err() {
        return;
    }
    let _ = common::gpu();
}

#[test]
fn probe_gpu_tests_fail_or_say_skipped_without_an_adapter() {
    let exe = std::env::current_exe().unwrap();
    let run = |require: bool| {
        let mut c = Command::new(&exe);
        c.args([
            "--exact",
            "gpu_helper_child",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("VIGIL_REL_CHILD", "1")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json");
        if require {
            c.env("VIGIL_REQUIRE_GPU", "1");
        } else {
            c.env_remove("VIGIL_REQUIRE_GPU");
        }
        c.output().unwrap()
    };
    let strict = run(true);
    assert!(
        !strict.status.success(),
        "VIGIL_REQUIRE_GPU=1 without an adapter passed"
    );
    let lax = run(false);
    assert!(lax.status.success(), "{}", stderr(&lax));
    let all = format!("{}{}", stderr(&lax), String::from_utf8_lossy(&lax.stdout));
    assert!(all.contains("gpu_helper_child: SKIPPED"), "{all}");
}

// ---- 2. the component cap ------------------------------------------------------------------

#[test]
fn probe_component_overflow_is_reported_and_deterministic() {
    use rand::{Rng, SeedableRng};
    let d = tmp("cap");
    let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
    let img = Gray8::from_vec(641, 479, (0..641 * 479).map(|_| rng.gen()).collect()).unwrap();
    let p = d.join("noise.png");
    img.save(&p).unwrap();
    let mut csvs = Vec::new();
    for run in 0..2 {
        let out = d.join(format!("out{run}"));
        let json = d.join(format!("s{run}.json"));
        let o = vigil()
            .args([
                "sonar",
                "segment",
                "--median",
                "1",
                "--low",
                "180",
                "--high",
                "250",
                "--keep-border",
            ])
            .arg(&p)
            .arg("--out")
            .arg(&out)
            .arg("--json")
            .arg(&json)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("more than 1024 components"),
            "{}",
            stderr(&o)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["overflow"], true);
        assert_eq!(v["overflow_frames"].as_array().unwrap().len(), 1);
        csvs.push(std::fs::read(out.join("noise.csv")).unwrap());
    }
    assert_eq!(csvs[0], csvs[1], "the kept blob set changed between runs");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn probe_cpu_fallback_is_said_once() {
    let d = tmp("demo");
    let o = vigil()
        .args(["demo", "--assets"])
        .arg(common::asset(""))
        .arg("--out")
        .arg(d.join("out"))
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .env_remove("VIGIL_REQUIRE_GPU")
        .output()
        .unwrap();
    no_crash(&o);
    let e = stderr(&o);
    assert_eq!(
        e.matches("running the CPU reference kernels").count(),
        1,
        "{e}"
    );
    std::fs::remove_dir_all(&d).ok();
}
