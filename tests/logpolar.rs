//! Log-polar foveation: GPU records equal the CPU twin's exactly (medians and sums), the
//! statistics are right on images with known answers, and bad input is a clear error.

mod common;

use rand::{Rng, SeedableRng};
use vigil::gpu::Exec;
use vigil::image::{Gray8, GrayF32};
use vigil::vista::fovea::{Foveator, LogPolarGeometry, LogPolarTables, Stat, NO_SECTOR};

fn random_pair(w: usize, h: usize, seed: u64) -> (Gray8, GrayF32) {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let img = Gray8::from_vec(w, h, (0..w * h).map(|_| rng.gen()).collect()).unwrap();
    let disp = GrayF32::from_vec(
        w,
        h,
        (0..w * h)
            .map(|_| match rng.gen_range(0..10) {
                0 => f32::NAN,
                1 => -1.0,
                2 => f32::INFINITY,
                3 => rng.gen_range(0..64) as f32, // integers: many ties
                4 => rng.gen_range(0..128) as f32 / 32.0, // exact ties for round-half-even
                _ => rng.gen_range(0.0..64.0f32),
            })
            .collect(),
    )
    .unwrap();
    (img, disp)
}

fn geometries() -> Vec<(usize, usize, LogPolarGeometry)> {
    let g = LogPolarGeometry::new;
    vec![
        (640, 480, g(64, 128)),
        (97, 61, g(16, 32)),
        (
            101,
            77,
            LogPolarGeometry {
                centre: Some((30.2, 50.7)),
                max_radius: Some(80.0), // beyond the edges: border-sampled sectors
                ..g(20, 48)
            },
        ),
        (
            64,
            64,
            LogPolarGeometry {
                fovea_radius: 0.7, // tiny fovea: many empty, sampled sectors
                ..g(24, 64)
            },
        ),
        (33, 17, g(1, 5)),
        (40, 40, g(6, 1)),
    ]
}

#[test]
fn gpu_records_equal_cpu_exactly() {
    let Some(gpu) = common::gpu() else { return };
    let mut fg = Foveator::new(&Exec::Gpu(gpu));
    let mut fc = Foveator::new(&Exec::Cpu);
    for (i, (w, h, geo)) in geometries().into_iter().enumerate() {
        let (img, disp) = random_pair(w, h, i as u64 + 3);
        for stat in [Stat::Median, Stat::Mean] {
            let a = fg.records(&img, &disp, &geo, stat).unwrap();
            let b = fc.records(&img, &disp, &geo, stat).unwrap();
            assert_eq!(a.len(), geo.sectors() * 4);
            let bad = a.iter().zip(&b).position(|(x, y)| x != y);
            assert!(
                bad.is_none(),
                "{w}x{h} {geo:?} {stat:?}: first difference at word {bad:?}"
            );
            let fa = fg.foveate(&img, &disp, &geo, stat).unwrap();
            let fb = fc.foveate(&img, &disp, &geo, stat).unwrap();
            // NaN ≠ NaN: compare bit patterns.
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fa.intensity), bits(&fb.intensity));
            assert_eq!(bits(&fa.disparity), bits(&fb.disparity));
        }
    }
}

fn dominant_bin_pair(w: usize, h: usize) -> (Gray8, GrayF32) {
    let mut img = Gray8::new(w, h).unwrap();
    let mut disp = GrayF32::new(w, h).unwrap();
    for p in 0..w * h {
        let odd = p % 97 == 0;
        img.data[p] = if odd { 255 } else { 0 };
        disp.data[p] = if odd { 40.0 } else { 5.0 };
    }
    (img, disp)
}

/// Large sectors whose values nearly all fall into one digit bin. Up to the llvmpipe limit
/// the GPU runs them exactly; above it (~70 k pixels in one sector, where the shader's
/// 16-bit packed bins must be flushed in chunks) llvmpipe's loop limiter would cut the
/// loops short, so the Foveator says so and runs the CPU twin; other adapters run it.
#[test]
fn large_sectors_and_the_llvmpipe_loop_limit() {
    let Some(gpu) = common::gpu() else { return };
    for (w, r, wedges) in [(200, 99.0, 4), (300, 149.0, 1)] {
        let geo = LogPolarGeometry {
            fovea_radius: r,
            ..LogPolarGeometry::new(1, wedges)
        };
        let (img, disp) = dominant_bin_pair(w, w);
        let t = LogPolarTables::build(w, w, &geo).unwrap();
        let big = *t.counts.iter().max().unwrap() as usize;
        let mut fg = Foveator::new(&Exec::Gpu(gpu.clone()));
        let why = fg.cpu_fallback(w, w, &geo).unwrap();
        let llvmpipe = gpu.info.device_type == wgpu::DeviceType::Cpu;
        let limit = vigil::gpu::kernels::logpolar::LLVMPIPE_MAX_SECTOR;
        assert_eq!(why.is_some(), llvmpipe && big > limit, "{big} px: {why:?}");
        for stat in [Stat::Median, Stat::Mean] {
            let a = fg.records(&img, &disp, &geo, stat).unwrap();
            let b = Foveator::new(&Exec::Cpu)
                .records(&img, &disp, &geo, stat)
                .unwrap();
            assert_eq!(a, b, "{big} px {stat:?}");
        }
        let f = fg.foveate(&img, &disp, &geo, Stat::Median).unwrap();
        assert_eq!((f.intensity[0], f.disparity[0]), (0.0, 5.0));
    }
}

#[test]
fn repeated_frames_reuse_pipeline_and_tables() {
    let Some(gpu) = common::gpu() else { return };
    let mut f = Foveator::new(&Exec::Gpu(gpu.clone()));
    let geo = LogPolarGeometry::new(8, 16);
    let (img, disp) = random_pair(50, 40, 1);
    f.foveate(&img, &disp, &geo, Stat::Median).unwrap();
    let t1 = f.tables(50, 40, &geo).unwrap();
    let pipelines = gpu.cached_pipelines();
    for s in 0..3 {
        let (img, disp) = random_pair(50, 40, 10 + s);
        f.foveate(&img, &disp, &geo, Stat::Median).unwrap();
    }
    assert_eq!(gpu.cached_pipelines(), pipelines);
    assert_eq!(f.tables(50, 40, &geo).unwrap().id, t1.id);
}

/// Known answers, on whichever backend this machine has (and always on the CPU).
#[test]
fn statistics_on_known_images() {
    let mut execs = vec![Exec::Cpu];
    if let Some(g) = common::gpu() {
        execs.push(Exec::Gpu(g));
    }
    let (w, h) = (120, 90);
    let geo = LogPolarGeometry::new(10, 24);
    let t = LogPolarTables::build(w, h, &geo).unwrap();
    // Intensity: left half 40, right half 200; disparity: 7.25 above the centre row,
    // invalid (NaN) below it; sectors straddling the vertical axis get mixed lists.
    let mut img = Gray8::new(w, h).unwrap();
    let mut disp = GrayF32::new(w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            img.set(x, y, if x < w / 2 { 40 } else { 200 });
            disp.set(x, y, if y < h / 2 { 7.25 } else { f32::NAN });
        }
    }
    for exec in &execs {
        let mut f = Foveator::new(exec);
        let med = f.foveate(&img, &disp, &geo, Stat::Median).unwrap();
        let mean = f.foveate(&img, &disp, &geo, Stat::Mean).unwrap();
        for s in 0..t.sectors() {
            let list = &t.pixels[t.offsets[s] as usize..t.offsets[s + 1] as usize];
            let mut iv: Vec<u8> = list.iter().map(|&p| img.data[p as usize]).collect();
            iv.sort();
            assert_eq!(
                med.intensity[s],
                iv[(iv.len() - 1) / 2] as f32,
                "sector {s}"
            );
            let sum: f64 = iv.iter().map(|&v| v as f64).sum();
            assert_eq!(mean.intensity[s], (sum / iv.len() as f64) as f32);
            let valid = list
                .iter()
                .filter(|&&p| !disp.data[p as usize].is_nan())
                .count();
            assert_eq!(med.valid[s] as usize, valid);
            if valid == 0 {
                assert!(med.disparity[s].is_nan() && mean.disparity[s].is_nan());
            } else {
                assert_eq!(med.disparity[s], 7.25);
                assert_eq!(mean.disparity[s], 7.25);
            }
        }
        // The inverse map paints each pixel with its sector's value.
        let back = med.intensity_image(&t);
        for (p, &s) in t.sector_of_pixel.iter().enumerate() {
            if s == NO_SECTOR {
                assert_eq!(back.data[p], 0);
            } else {
                assert_eq!(back.data[p] as f32, med.intensity[s as usize]);
            }
        }
        let dimg = med.disparity_image(&t, Some(7.25));
        assert_eq!(dimg.data[(h / 4) * w + w / 2], 255);
        assert_eq!(dimg.data[(3 * h / 4) * w + w / 2], 0);
    }
}

#[test]
fn mismatched_sizes_and_bad_geometry_are_errors() {
    let mut execs = vec![Exec::Cpu];
    if let Some(g) = common::gpu() {
        execs.push(Exec::Gpu(g));
    }
    for exec in &execs {
        let mut f = Foveator::new(exec);
        let img = Gray8::new(40, 30).unwrap();
        let disp = GrayF32::new(40, 31).unwrap();
        let e = f
            .foveate(&img, &disp, &LogPolarGeometry::new(4, 8), Stat::Median)
            .unwrap_err()
            .to_string();
        assert!(e.contains("disparity") && e.contains("40x31"), "{e}");
        let disp = GrayF32::new(40, 30).unwrap();
        for (g, want) in [
            (LogPolarGeometry::new(0, 8), "rings"),
            (LogPolarGeometry::new(4, 0), "wedges"),
            (
                LogPolarGeometry {
                    fovea_radius: 16.0,
                    ..LogPolarGeometry::new(4, 8)
                },
                "larger than the image",
            ),
            (
                LogPolarGeometry {
                    centre: Some((41.0, 10.0)),
                    ..LogPolarGeometry::new(4, 8)
                },
                "centre outside the image",
            ),
        ] {
            let e = f
                .foveate(&img, &disp, &g, Stat::Median)
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{g:?}: {e}");
        }
    }
}

#[test]
fn params_size_matches_wgsl() {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    let src = vigil::gpu::kernels::logpolar::source();
    let module = naga::front::wgsl::parse_str(&src).unwrap();
    Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .unwrap();
    let ty = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some("LogPolarParams"))
        .map(|(h, _)| h)
        .expect("LogPolarParams in WGSL");
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).unwrap();
    assert_eq!(
        layouter[ty].size as usize,
        std::mem::size_of::<vigil::gpu::kernels::logpolar::LogPolarParams>()
    );
}

/// `vigil stereo segment` end to end on a synthetic scene (precomputed disparity, CPU
/// reference so it runs everywhere), and its bad-input errors.
#[test]
fn cli_stereo_segment_writes_outputs_and_rejects_bad_input() {
    let dir = std::env::temp_dir().join(format!("vigil-cli-segment-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (img, disp) = vigil::vista::fovea::synthetic_scene(160, 120, 4, 5);
    let left = dir.join("left.png");
    img.save(&left).unwrap();
    let dfile = dir.join("disp.pfm");
    vigil::stereo::io::write_pfm(&dfile, 160, 120, &disp.data).unwrap();
    let run = |extra: &[&str]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_vigil"));
        c.env("VIGIL_FORCE_CPU", "1")
            .args(["stereo", "segment", "--left"])
            .arg(&left);
        c.arg("--disp")
            .arg(&dfile)
            .args(["--rings", "16", "--wedges", "32"]);
        c.args(extra);
        c.output().unwrap()
    };
    let out = dir.join("out");
    let json = dir.join("summary.json");
    let o = run(&[
        "--k",
        "4",
        "--min-region",
        "8",
        "--out",
        out.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8_lossy(&o.stdout);
    assert!(
        line.starts_with("stereo segment:") && line.contains("regions=4"),
        "{line}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["regions"], 4);
    let csv = std::fs::read_to_string(out.join("regions.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);
    assert!(csv.starts_with(vigil::vista::segment::CSV_HEADER));
    let sectors: usize = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(sectors, 16 * 32);
    for f in [
        "fovea_intensity.png",
        "fovea_disparity.png",
        "regions.png",
        "cortical.png",
    ] {
        let g = Gray8::load(out.join(f)).unwrap();
        assert!(g.width > 0, "{f}");
    }
    // k larger than the node count, a fovea larger than the image, zero rings.
    for (extra, want) in [
        (vec!["--k", "600"], "600 regions requested"),
        (vec!["--fovea", "100"], "larger than the image"),
        (vec!["--rings", "0"], "rings"),
    ] {
        let mut a = extra.clone();
        a.extend(["--out", out.to_str().unwrap()]);
        let o = run(&a);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{extra:?}: {err}");
    }
}
